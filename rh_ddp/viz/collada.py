"""Collada (.dae) meshes that Meshcat's viewer can draw: texture coordinates dropped where only some parts have them.

Meshcat's viewer loads a .dae file with three.js's ColladaLoader and merges every geometry of it into one
(BufferGeometryUtils.mergeBufferGeometries). The merge needs every part to carry the same attributes; a file whose
parts have texture coordinates (a ``TEXCOORD`` input, the ``uv`` attribute) in some primitives and not in others
fails ("mergeBufferGeometries() failed with geometry at index 2. Make sure all geometries have the same number of
attributes") and the object is drawn with no mesh at all: ANYmal's base (example-robot-data's anymal_base.dae).

:func:`viewer_loadable_collada` removes the texture coordinates from such a file, and only from such a file: the
``TEXCOORD`` inputs and their column of every primitive's index list (``<p>``), the other inputs' offsets moved
down. Positions, normals and materials are untouched, so the shape and its shading are the same; a texture image,
which the drawing could only have shown on the parts that had coordinates, is no longer mapped. A file whose parts
all agree is returned unchanged (byte for byte), so a mesh embedded once per page stays shared.

The file is edited as text, primitive by primitive, rather than parsed and written back: everything outside the
edited primitives keeps its exact bytes.
"""

from __future__ import annotations

import re

_PRIMITIVE = re.compile(r"<(triangles|polylist|polygons|trifans|tristrips|lines|linestrips)\b[^>]*>.*?</\1\s*>",
                        re.DOTALL)
_INPUT = re.compile(r"<input\b[^>]*/>")
_ATTRIBUTE = re.compile(r'(\w+)\s*=\s*"([^"]*)"')
_INDICES = re.compile(r"(<p\b[^>]*>)(.*?)(</p\s*>)", re.DOTALL)


def _inputs(primitive: str) -> list[tuple[str, dict]]:
    return [(m.group(0), dict(_ATTRIBUTE.findall(m.group(0)))) for m in _INPUT.finditer(primitive)]


def _has_uv(primitive: str) -> bool:
    return any(attributes.get("semantic") == "TEXCOORD" for _, attributes in _inputs(primitive))


def viewer_loadable_collada(text: str) -> str:
    """``text`` with its texture coordinates removed if only some of its primitives have them, else ``text``."""
    primitives = [m.group(0) for m in _PRIMITIVE.finditer(text)]
    with_uv = [_has_uv(p) for p in primitives]
    if not any(with_uv) or all(with_uv):
        return text
    return _PRIMITIVE.sub(lambda m: _without_uv(m.group(0)), text)


def _without_uv(primitive: str) -> str:
    inputs = _inputs(primitive)
    if not any(attributes.get("semantic") == "TEXCOORD" for _, attributes in inputs):
        return primitive
    offsets = {int(attributes.get("offset", 0)) for _, attributes in inputs}
    stride = max(offsets) + 1
    kept = {int(a.get("offset", 0)) for _, a in inputs if a.get("semantic") != "TEXCOORD"}
    dropped = sorted(offsets - kept)  # columns only texture coordinates index (a shared column stays)
    renumber = {old: old - sum(d < old for d in dropped) for old in kept}

    def edit_input(match: re.Match) -> str:
        tag = match.group(0)
        attributes = dict(_ATTRIBUTE.findall(tag))
        if attributes.get("semantic") == "TEXCOORD":
            return ""
        if "offset" in attributes:
            return re.sub(r'offset\s*=\s*"[^"]*"', f'offset="{renumber[int(attributes["offset"])]}"', tag)
        return tag

    def edit_indices(match: re.Match) -> str:
        numbers = match.group(2).split()
        if len(numbers) % stride:
            raise ValueError(f"a Collada index list of {len(numbers)} numbers is not a multiple of its {stride} "
                             "inputs' stride")
        keep = [c for c in range(stride) if c not in dropped]
        rows = (numbers[i:i + stride] for i in range(0, len(numbers), stride))
        return match.group(1) + " ".join(row[c] for row in rows for c in keep) + match.group(3)

    edited = _INPUT.sub(edit_input, primitive)
    return _INDICES.sub(edit_indices, edited) if dropped else edited
