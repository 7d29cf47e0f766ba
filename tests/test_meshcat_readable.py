"""The animation reads in an ordinary window: every label inside the picture, a time readout, d explained.

In headless Chromium at 1280×800 (a laptop screen, narrower than the 16:9 the scene is framed for in Python) and at
a square 800×800, the walker's animation is opened through the DevTools protocol; each text billboard (the rows'
method names, the columns' headers, the title, the lines saying what d does) and each ground strip is projected
through the page's own camera, and must fall inside the window and clear of the "Open Controls" bar and of the time
readout. The readout
says the animation's time, follows ``#t=`` and moves while playing.
"""

from __future__ import annotations

import asyncio
import json
import re

import numpy as np
import pytest

from browser import chromium_or_skip, open_page, screenshot
from rh_ddp import SolverOptions, solve
from rh_ddp.robots import two_link_walker as walker
from rh_ddp.viz import meshcat as mc
from rh_ddp.viz.disturbance_text import describe_disturbances, velocity_coordinate_names

HORIZON = 60


@pytest.fixture(scope="module")
def chromium() -> str:
    return chromium_or_skip()


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    step = walker.natural_step_x0()
    problem = walker.make_walker_problem(x0=step.x0, horizon=HORIZON)
    options = SolverOptions(max_iter=2)
    results = {"hs-ddp": solve(walker.make_walker_problem(x0=step.x0, horizon=HORIZON, robust=False),
                               options=options),
               "rh-ddp": solve(problem, options=options)}
    vis = mc.animate_results(problem, results, walker.visual(), layout="grid")  # the grid's labels and headers
    return mc.write_html(tmp_path_factory.mktemp("readable") / "walker.html", vis), problem


_BILLBOARD_BOXES = """(function () {
  var THREE = MeshCat.THREE, camera = viewer.camera, out = [];
  viewer.scene.updateMatrixWorld(true);
  camera.updateMatrixWorld(true);
  camera.updateProjectionMatrix();
  viewer.scene.traverse(function (o) {
    // the text billboards (planes) and the ground strips (the boxes of the nodes called "ground")
    var text = o.geometry && o.geometry.type === "PlaneGeometry", ground = o.parent && o.parent.name === "ground";
    if (!o.isMesh || !(text || ground)) return;
    var box = new THREE.Box3().setFromObject(o), lo = [Infinity, Infinity], hi = [-Infinity, -Infinity];
    [box.min.x, box.max.x].forEach(function (x) { [box.min.y, box.max.y].forEach(function (y) {
      [box.min.z, box.max.z].forEach(function (z) {
        var p = new THREE.Vector3(x, y, z).project(camera);
        var px = [(p.x + 1) / 2 * window.innerWidth, (1 - p.y) / 2 * window.innerHeight];
        lo = [Math.min(lo[0], px[0]), Math.min(lo[1], px[1])];
        hi = [Math.max(hi[0], px[0]), Math.max(hi[1], px[1])];
      }); }); });
    var path = [], node = o;
    while (node && node.name !== "meshcat") { if (node.name && node.name !== "<object>") path.unshift(node.name); node = node.parent; }
    out.push({path: path.join("/"), lo: lo, hi: hi});
  });
  function rect(element) { var r = element.getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom]; }
  var controls = document.querySelector(".dg.main .close-button");
  return JSON.stringify({billboards: out, width: window.innerWidth, height: window.innerHeight,
                         controls: controls ? rect(controls) : null,
                         readout: document.getElementById("rh-ddp-time") ?
                                  rect(document.getElementById("rh-ddp-time")) : null});
})()"""

_LOADED = "typeof viewer !== 'undefined' && viewer.animator.actions.length > 0"
_READY = _LOADED + " && document.getElementById('rh-ddp-time') !== null"


async def layout(chromium: str, url: str, window: tuple[int, int]) -> dict:
    async with open_page(chromium, url, window) as tab:
        await tab.wait_for(_LOADED, what="the page did not load its animation")
        await asyncio.sleep(0.3)
        return json.loads(await tab.evaluate(_BILLBOARD_BOXES))


def overlaps(a, b) -> bool:
    """Do the rectangles [left, top, right, bottom] a and b overlap?"""
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


@pytest.mark.parametrize("window", [(1280, 800), (800, 800)])
@pytest.mark.slow
def test_every_label_is_inside_the_window(chromium, page, window):
    html, problem = page
    found = asyncio.run(layout(chromium, html.resolve().as_uri() + "#t=0.1", window))
    assert (found["width"], found["height"]) == window
    billboards = found["billboards"]
    for b in billboards:
        (left, top), (right, bottom) = b["lo"], b["hi"]
        assert 0 <= left and right <= window[0] and 0 <= top and bottom <= window[1], b
        box = [left, top, right, bottom]
        assert found["readout"] is None or not overlaps(box, found["readout"]), (b, found["readout"])
        assert found["controls"] is not None and not overlaps(box, found["controls"]), (b, found["controls"])
    kinds = [b["path"].rsplit("/", 1)[1] if b["path"].startswith("rh_ddp/rows/") else b["path"].split("/")[1]
             for b in billboards]
    # two method names and ground strips, five headers, the title, one line per component of d
    assert sorted(kinds) == sorted(["label"] * 2 + ["ground"] * 2 + ["headers"] * 5 + ["title"]
                                   + ["notes"] * problem.nd), kinds
    # and the scene fills the window: the labels span most of its width (the camera is not simply far away)
    assert max(b["hi"][0] for b in billboards) - min(b["lo"][0] for b in billboards) > 0.8 * window[0]


@pytest.mark.slow
def test_ground_strips_are_inside_the_window_when_the_headers_are_narrow(chromium, tmp_path):
    """With one-letter headers the ground strips, which reach half a column gap past the last robot, are the
    scene's right edge."""
    robot = walker.visual()
    xs = np.tile([0.0, 1.0, 0.2, 0.4], (5, 1))
    vis = mc.animate_cases(robot, {"m": {"a": xs, "b": xs + [0.3, 0, 0, 0]}}, 0.01, title=None, layout="grid")
    html = mc.write_html(tmp_path / "narrow.html", vis)
    found = asyncio.run(layout(chromium, html.resolve().as_uri(), (1280, 800)))
    (ground,) = [b for b in found["billboards"] if b["path"].endswith("/ground")]
    headers = [b for b in found["billboards"] if "/headers/" in b["path"]]
    assert ground["hi"][0] > max(h["hi"][0] for h in headers)  # the ground is the rightmost thing drawn
    assert 0 <= ground["lo"][0] and ground["hi"][0] <= 1280 and ground["hi"][1] <= 800, ground


@pytest.mark.slow
def test_labels_reach_the_edges_of_the_screenshot_but_not_past_them(chromium, page):
    """The same from the pixels: the leftmost text (a method's name) and the rightmost header stop short of the
    picture's edges, where the background's gradient is all there is."""
    html, _ = page
    image = screenshot(chromium, html, "#t=0.1", budget_ms=1500, window=(1280, 800))
    dark = image.max(axis=2) < 90  # the text is near black; the background and the ground are light
    columns = np.flatnonzero(dark[40:].any(axis=0))  # below the readout and the controls' bar
    assert columns.size and columns[0] > 8 and columns[-1] < 1280 - 8, (columns[:1], columns[-1:])


async def readout_texts(chromium: str, url: str, samples: int = 1, interval: float = 0.0) -> list[str]:
    async with open_page(chromium, url, (1280, 800)) as tab:
        await tab.wait_for(_READY, timeout=20, what="the page has no time readout")
        out = []
        for _ in range(samples):
            await asyncio.sleep(interval or 0.2)
            out.append(await tab.evaluate("document.getElementById('rh-ddp-time').textContent"))
        assert await tab.evaluate("document.getElementById('rh-ddp-time').hidden") is False
        return out


@pytest.mark.slow
def test_time_readout_follows_the_fragment_and_playback(chromium, page):
    """Slow (marked slow, run in CI): headless Chromium loads the page several times and waits through playback."""
    html, _ = page
    url = html.resolve().as_uri()
    assert asyncio.run(readout_texts(chromium, url + "#t=0.12")) == ["t = 0.120 s"]
    # after the motion's last step (HORIZON steps of dt) the final pose is held
    assert asyncio.run(readout_texts(chromium, url + "#t=0.35")) == [f"t = {HORIZON * walker.DT:.3f} s (final pose held)"]
    # playing: over more than one loop (the motion, 0.18 s, then 0.8 s held) it reads several times, some moving
    playing = asyncio.run(readout_texts(chromium, url, samples=25, interval=0.05))  # steps shorter than 0.18 s
    assert all(re.fullmatch(r"t = \d\.\d{3} s( \(final pose held\))?", text) for text in playing), playing
    assert len(set(playing)) >= 2 and any("held" not in text for text in playing), playing


def test_d_is_explained_for_the_walker_and_a_floating_base():
    step = walker.natural_step_x0()
    assert describe_disturbances(walker.make_walker_problem(x0=step.x0, horizon=10)) == [
        "d1 scales hip_x velocity by (0.8 + d1)", "d2 scales swing_hip velocity by (0.8 + d2)"]
    from rh_ddp import legged

    model = pytest.importorskip("example_robot_data").load("solo12").model
    names = velocity_coordinate_names(model)
    assert names[:6] == ["base v_x", "base v_y", "base v_z", "base ω_x", "base ω_y", "base ω_z"]
    assert names[6] == f"{model.names[2]} velocity"
    from rh_ddp.viz.disturbance_text import describe_velocity_disturbance

    disturbance = legged.VelocityDisturbance([[2], [0, 1], [6]], ["scale", "offset", "offset"], [1.0, 0.0, 0.5])
    assert describe_velocity_disturbance(disturbance, model) == [
        "d1 scales base v_z by (1 + d1)", "d2 offsets base v_x and base v_y by d2",
        f"d3 offsets {model.names[2]} velocity by 0.5 + d3"]
