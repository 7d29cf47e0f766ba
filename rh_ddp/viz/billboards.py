"""Text in the 3-D scene: labels, case headers and notes drawn as textured planes facing the camera."""

from __future__ import annotations

import io
import math

import meshcat
import meshcat.geometry as mg
import meshcat.transformations as mtf

_TEXT_PIXELS = 72                # font size of the text textures: large, so labels stay sharp when zoomed


class _PlaneGeometry(mg.Geometry):
    """three.js PlaneGeometry (meshcat 0.3.2 has no plane): a width × height rectangle in its local x–y plane."""

    def __init__(self, width: float, height: float):
        super().__init__()
        self.width, self.height = float(width), float(height)

    def lower(self, object_data):
        return {"uuid": self.uuid, "type": "PlaneGeometry", "width": self.width, "height": self.height}


def _font(size: int, bold: bool = False):
    """DejaVu Sans (shipped with matplotlib, so no system font is needed) at ``size`` pixels."""
    from matplotlib import font_manager
    from PIL import ImageFont

    props = font_manager.FontProperties(family="DejaVu Sans", weight="bold" if bold else "normal")
    return ImageFont.truetype(font_manager.findfont(props), size)


def _png(image) -> bytes:
    buffer = io.BytesIO()
    image.save(buffer, format="PNG")
    return buffer.getvalue()


def text_image(text: str, bold: bool = True, line_height: bool = False):
    """A tight, transparent PNG of one line of dark text. ``line_height``: as tall as any line of the font (its
    ascenders and descenders), not only as this text's letters, so that the lines of a wrapped text drawn at one
    height show their letters at one size."""
    from PIL import Image, ImageDraw

    font = _font(_TEXT_PIXELS, bold)
    left, top, right, bottom = font.getbbox(text)
    if line_height:
        _, top, _, bottom = font.getbbox("Ag|_(" + text)
    pad = _TEXT_PIXELS // 8
    image = Image.new("RGBA", (right - left + 2 * pad, bottom - top + 2 * pad), (255, 255, 255, 0))
    ImageDraw.Draw(image).text((pad - left, pad - top), text, font=font, fill=(20, 20, 20, 255))
    return image


def swatch_label_image(label: str, rgb):
    """A case's header: a colour swatch (the colour of its robots) and its label, on a light panel."""
    from PIL import Image, ImageDraw

    font = _font(_TEXT_PIXELS)
    swatch, gap = _TEXT_PIXELS, _TEXT_PIXELS // 3
    left, top, right, bottom = font.getbbox(label)
    width = gap + swatch + gap + (right - left) + gap
    height = int(1.15 * _TEXT_PIXELS)
    image = Image.new("RGBA", (width, height), (255, 255, 255, 0))
    draw = ImageDraw.Draw(image)
    y = (height - swatch) // 2
    draw.rectangle([gap, y, gap + swatch, y + swatch], fill=tuple(int(round(255 * c)) for c in rgb[:3]) + (255,))
    draw.text((2 * gap + swatch - left, height // 2), label, font=font, fill=(20, 20, 20, 255), anchor="lm")
    return image


def billboard(vis: meshcat.Visualizer, image, height: float, centre, vertical: bool = False) -> float:
    """Draw ``image`` on a plane ``height`` m tall centred at ``centre``, facing −y (the camera); returns its width.
    ``vertical``: turned a quarter turn, so that its text reads upwards (a row's name beside the row, which then
    takes ``height`` of the scene's width, not the text's length).

    The material is unlit (MeshBasicMaterial), so the text keeps its colours whatever the lights.
    """
    width = height * image.size[0] / image.size[1]
    texture = mg.ImageTexture(image=mg.PngImage(_png(image)))
    material = mg.MeshBasicMaterial(map=texture, transparent=True, side=2)
    vis.set_object(_PlaneGeometry(width, height), material)
    # The plane's normal is its local +z; rotating +90° about x turns it to −y and its local y (text up) to +z;
    # a further −90° about y turns its text's direction (local x) from +x to +z.
    placement = mtf.translation_matrix(centre)
    if vertical:
        placement = placement @ mtf.rotation_matrix(-math.pi / 2, [0, 1, 0])
    vis.set_transform(placement @ mtf.rotation_matrix(math.pi / 2, [1, 0, 0]))
    return width
