"""The camera framed on the robots: in headless Chromium, the robots of a plan's page (two methods, d = 0 and four
vertices, a title and two lines of notes, 16:9) fill most of the picture in the default layout (the overlay), and
as much as five columns side by side allow in the grid.

The same page is drawn twice, with the robots shown and hidden: the pixels that differ are the robots'. Their box
must span at least OVERLAY_SPAN of the picture's height in the overlay layout (every case at one place, the title,
legend and notes beside the rows: the height binds), and GRID_SPAN of its width and height in the grid (the width
binds), where the robots before the camera was framed on them spanned about a third of the height (issue 32).
"""

from __future__ import annotations

import numpy as np
import pytest

from browser import chromium_or_skip, screenshot
from rh_ddp.viz import meshcat as mc

WINDOW = (960, 540)
GRID_SPAN = (0.75, 0.38)      # (width, height) fractions of the picture
OVERLAY_SPAN = 0.58           # height fraction
NOTES = ("d1 scales base v_z by (1 + d1)", "d2 scales base v_x by (1 + d2)")


@pytest.fixture(scope="module")
def chromium() -> str:
    return chromium_or_skip()


def robot_box(chromium, directory, robot, layout: str | None) -> tuple[float, float]:
    """(width, height) of the box around the robots' pixels, as fractions of the picture."""
    xs = np.tile(np.asarray(robot.q0), (3, 1))
    cases = {mc.NOMINAL_LABEL: xs, **{f"d = ({a:+.2f}, {b:+.2f})": xs for a in (-0.3, 0.3) for b in (-0.3, 0.3)}}
    vis = mc.animate_cases(robot, {"hs-ddp": cases, "rh-ddp": cases}, 0.01, title="solo12: closed loop",
                           notes=NOTES, layout=layout)
    drawn = mc.write_html(directory / f"{layout}.html", vis)
    for kind, path, _ in list(vis.window.commands):
        if kind == "set_object" and "/visuals/" in path:
            vis[path].set_property("visible", False)
    hidden = mc.write_html(directory / f"{layout}_hidden.html", vis)
    shown, empty = screenshot(chromium, drawn, window=WINDOW), screenshot(chromium, hidden, window=WINDOW)
    rows, columns = np.nonzero(np.abs(shown - empty).max(axis=2) > 40)
    assert len(rows) > 1000, "no robot drawn"
    return (columns.max() - columns.min() + 1) / WINDOW[0], (rows.max() - rows.min() + 1) / WINDOW[1]


@pytest.mark.slow
@pytest.mark.parametrize("layout", [None, "grid"])
def test_the_robots_fill_most_of_the_picture(chromium, tmp_path, layout):
    """None: the default layout, the overlay (rh_ddp.viz.layout.DEFAULT_LAYOUT)."""
    example_robot_data = pytest.importorskip("example_robot_data")
    width, height = robot_box(chromium, tmp_path, example_robot_data.load("solo12"), layout)
    if layout == "grid":
        assert width >= GRID_SPAN[0] and height >= GRID_SPAN[1], (width, height)
    else:
        assert height >= OVERLAY_SPAN, (width, height)
    print(f"{layout or 'default'}: the robots span {width:.2f} of the width, {height:.2f} of the height")


def test_an_unknown_layout_is_one_sentence():
    from rh_ddp.errors import ShapeError

    with pytest.raises(ShapeError, match="layout must be 'grid' or 'overlay'"):
        mc.animate_cases("/nonexistent.urdf", {"m": {"a": np.zeros((2, 1))}}, 0.01, layout="tiles")
