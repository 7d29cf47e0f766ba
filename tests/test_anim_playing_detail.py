"""The lighter level of detail drawn while the animation plays (animate_cases(playing_detail=True)): each mesh's
"while_playing" child holds fewer triangles in the same colour; in headless Chromium the page draws those while
playing and the full meshes when paused."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
import umsgpack

from browser import chromium_or_skip, open_page
from rh_ddp.viz import mesh_buffers
from rh_ddp.viz import meshcat as mc
from rh_ddp.viz.robot_visual import PLAYING_NODE

_VISIBLE_TRIANGLES = """(function () { var n = 0; viewer.scene.traverse(function (o) {
  var shown = o.visible; for (var p = o.parent; p; p = p.parent) shown = shown && p.visible;
  if (o.isMesh && shown && /visuals/.test(o.parent.name + (o.parent.parent ? o.parent.parent.name : "")))
    n += o.geometry.index.count / 3;
}); return n; })()"""


@pytest.fixture(scope="module")
def robot():
    return pytest.importorskip("example_robot_data").load("solo12")


def meshes(vis) -> dict[str, tuple[int, int]]:
    """{node path: (bytes of its triangle indices, colour)} of every triangle buffer the scene sends."""
    out = {}
    for kind, path, data in vis.window.commands:
        if kind == "set_object":
            command = umsgpack.unpackb(data)["object"]
            geometry = command["geometries"][0]
            if geometry["type"] == "BufferGeometry":
                out[path] = (len(geometry["data"]["index"]["array"].data), command["materials"][0]["color"])
    return out


def test_each_mesh_has_a_lighter_child_in_its_colour(robot):
    xs = np.tile(np.asarray(robot.q0), (3, 1))
    found = meshes(mc.animate_cases(robot, {"m": {"a": xs}}, 0.01, title=None))
    light = {path: value for path, value in found.items() if path.endswith("/" + PLAYING_NODE)}
    assert light and len(light) == len(found) - len(light)
    for path, (size, colour) in light.items():
        full_size, full_colour = found[path[: -len(PLAYING_NODE) - 1]]
        assert colour == full_colour and size < full_size
    plain = meshes(mc.animate_cases(robot, {"m": {"a": xs}}, 0.01, title=None, playing_detail=False))
    assert not any(path.endswith(PLAYING_NODE) for path in plain)


@pytest.mark.slow
def test_the_page_draws_fewer_triangles_while_playing(robot, tmp_path):
    chromium = chromium_or_skip()
    xs = np.tile(np.asarray(robot.q0), (3, 1))
    page = mc.write_html(tmp_path / "p.html", mc.animate_cases(robot, {"m": {"a": xs, "b": xs}}, 0.01))

    async def triangles():
        async with open_page(chromium, page.resolve().as_uri(), (640, 360)) as tab:
            await tab.wait_for("typeof viewer !== 'undefined' && viewer.animator.actions.length > 0")
            counts = {}
            for state in ("play", "pause", "play"):
                await tab.evaluate(f"viewer.animator.{state}(); 0")
                await asyncio.sleep(0.5)  # the swap happens on the next animation frame
                counts.setdefault(state, []).append(await tab.evaluate(_VISIBLE_TRIANGLES))
            return counts

    counts = asyncio.run(triangles())
    full = mesh_buffers.robot_buffers(robot.visual_model)
    light = mesh_buffers.robot_buffers(robot.visual_model, mc.PLAYING_TRIANGLES)
    drawn_full = 2 * sum(len(b.faces) for b in full.values())  # two robots
    drawn_light = 2 * sum(min(len(light[name].faces), len(b.faces)) for name, b in full.items())
    assert counts == {"play": [drawn_light, drawn_light], "pause": [drawn_full]}, (counts, drawn_light, drawn_full)
    assert drawn_light < 0.5 * drawn_full
