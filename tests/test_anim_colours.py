"""Each case's robots in the case's colour, whatever the meshes' own materials: a1 (example-robot-data), whose
Collada meshes carry their own blue-grey and black materials, in headless Chromium.

Three cases of a1 standing are drawn side by side with no headers (so that the only coloured things in the picture
are the robots) and compared with the same page with the robots hidden: the pixels that differ are the robots'.
In each column of the picture, most of the robot's pixels must be of its case's hue (the lane colour, shaded), and
few of another case's; the meshes' own colours, or one colour for all, fail this.
"""

from __future__ import annotations

import colorsys

import numpy as np
import pytest

from browser import chromium_or_skip, screenshot
from rh_ddp.viz import meshcat as mc

WINDOW = (800, 450)
CASES = {"a": (0.122, 0.467, 0.706), "b": (1.000, 0.498, 0.055), "c": (0.173, 0.627, 0.173)}  # blue, orange, green


@pytest.fixture(scope="module")
def chromium() -> str:
    return chromium_or_skip()


@pytest.fixture(scope="module")
def pictures(chromium, tmp_path_factory):
    example_robot_data = pytest.importorskip("example_robot_data")
    robot = example_robot_data.load("a1")
    xs = np.tile(np.asarray(robot.q0), (3, 1))
    directory = tmp_path_factory.mktemp("colours")
    vis = mc.animate_cases(robot, {"m": {label: xs for label in CASES}}, 0.01, case_colors=CASES, title=None,
                           layout="grid")
    vis["rh_ddp/headers"].set_property("visible", False)
    drawn = mc.write_html(directory / "drawn.html", vis)
    for kind, path, _ in list(vis.window.commands):
        if kind == "set_object" and "/visuals/" in path:
            vis[path].set_property("visible", False)
    hidden = mc.write_html(directory / "hidden.html", vis)
    return screenshot(chromium, drawn, window=WINDOW), screenshot(chromium, hidden, window=WINDOW)


def hue(rgb: np.ndarray) -> np.ndarray:
    return np.array([colorsys.rgb_to_hsv(*(p / 255.0))[0] for p in rgb])


def hue_distance(a, b):
    d = np.abs(np.asarray(a) - b) % 1.0
    return np.minimum(d, 1.0 - d)


def columns(mask: np.ndarray) -> list[tuple[int, int]]:
    """The runs of picture columns that hold robot pixels, left to right."""
    occupied = np.flatnonzero(mask.sum(axis=0) > 2)
    splits = np.flatnonzero(np.diff(occupied) > 10)
    return [(int(run[0]), int(run[-1]) + 1) for run in np.split(occupied, splits + 1)]


@pytest.mark.slow
def test_each_robot_is_drawn_in_its_case_colour(pictures):
    drawn, hidden = pictures
    robot = np.abs(drawn - hidden).max(axis=2) > 40
    runs = columns(robot)
    assert len(runs) == len(CASES), runs
    lane_hues = {label: colorsys.rgb_to_hsv(*rgb)[0] for label, rgb in CASES.items()}
    for (left, right), (label, lane_hue) in zip(runs, lane_hues.items()):
        pixels = drawn[:, left:right][robot[:, left:right]]
        assert len(pixels) > 300, (label, len(pixels))  # a robot, not a speck
        chroma = pixels.max(axis=1) - pixels.min(axis=1)
        hues = hue(pixels)
        own = (chroma > 40) & (hue_distance(hues, lane_hue) < 0.06)
        other = (chroma > 40) & np.any([hue_distance(hues, h) < 0.06 for k, h in lane_hues.items() if k != label],
                                       axis=0)
        assert own.mean() > 0.6, (label, own.mean())
        assert other.mean() < 0.05, (label, other.mean())
