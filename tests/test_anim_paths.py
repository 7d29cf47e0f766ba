"""The base and feet paths and the touchdown crosses in the 3-D page (rh_ddp.viz.paths), as in the PNG beside a plan.

- The ribbon of a path runs along its points, ``PATH_WIDTH`` of the robot's height wide, perpendicular to the
  path as seen from the side, and leaves out every segment with a non-finite end.
- ``animate_results`` on a real plan (Solo12 landing, a few iterations) traces, for each method and case, the base
  and every contact frame along that case's closed-loop rollout, and crosses them at the touchdown.
- In headless Chromium, with the robots and the legend hidden, the pixels of each lane's colour lie along that
  lane's path (a straight path across the picture, one colour per lane), and a touchdown cross is drawn.
"""

from __future__ import annotations

import numpy as np
import pytest
import umsgpack

from browser import chromium_or_skip, screenshot
from rh_ddp.viz import meshcat as mc
from rh_ddp.viz import paths as vp

WINDOW = (960, 540)


def test_a_ribbon_follows_its_points_and_skips_what_is_not_finite():
    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [np.nan, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 0.0, 1.0]])
    vertices, faces = vp._ribbon(points, 0.1)
    n = len(points)
    assert np.all(np.isfinite(vertices))
    # the two edges of the ribbon straddle each finite point, width apart, perpendicular to the path (seen from -y)
    finite = np.all(np.isfinite(points), axis=1)
    np.testing.assert_allclose((vertices[:n] + vertices[n:])[finite] / 2, points[finite], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(vertices[:n] - vertices[n:], axis=1)[finite], 0.1, atol=1e-12)
    np.testing.assert_allclose(vertices[0] - vertices[n], [0.0, 0.0, 0.1], atol=1e-12)  # along x: offset in z
    # segments 0-1 and 3-4 only (two triangles each): none touches the NaN point
    assert faces.shape == (4, 3) and 2 not in faces and (2 + n) not in faces


def test_paths_of_a_case_that_has_no_trajectory_are_one_sentence():
    from rh_ddp.errors import ShapeError

    with pytest.raises(ShapeError, match="paths are given for 'm', case 'z'"):
        vp.checked_paths({"m": {"z": np.zeros((3, 1, 3))}}, {"m": {"a": np.zeros((3, 1))}})
    with pytest.raises(ShapeError, match=r"need points of shape \(T, P, 3\)"):
        vp.checked_paths({"m": {"a": np.zeros((2, 1, 3))}}, {"m": {"a": np.zeros((3, 1))}})


def set_objects(vis, suffix: str) -> dict[str, dict]:
    return {path: umsgpack.unpackb(data) for kind, path, data in vis.window.commands
            if kind == "set_object" and path.endswith(suffix)}


def triangles(command: dict) -> np.ndarray:
    """The (triangles, 3, 3) corners a path mesh sends (three vertices a triangle, no index)."""
    data = command["object"]["geometries"][0]["data"]
    assert "index" not in data
    return np.frombuffer(data["attributes"]["position"]["array"].data, dtype=np.float32).reshape(-1, 3, 3)


@pytest.mark.slow
def test_animate_results_traces_the_base_and_the_feet_of_every_rollout():
    example_robot_data = pytest.importorskip("example_robot_data")
    from rh_ddp import plan
    from rh_ddp.config import parse_config
    from rh_ddp.contact_forces import contact_frames, frame_positions_along
    from rh_ddp.rollout import animated_disturbances, evaluate

    text = """
[robot]
name = "solo12"
[contacts]
before = []
after = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]
impact = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]
ground_height = "feet"
[disturbance]
coordinates = [[2]]
kinds = ["scale"]
nominal = [1.0]
lower = [-0.3]
upper = [0.3]
[timing]
dt = 0.01
horizon = 12
reset_step = 4
[initial_state]
configuration = "standing"
lift_to_touchdown = true
[solver]
max_iter = 2
[evaluation]
grid = 2
lower_bound = false
"""
    config = parse_config(text, base_dir=".", source="solo12.toml")
    results = plan.solve_config(config)
    problem = config.problem
    robot = example_robot_data.load("solo12")
    vis = mc.animate_results(problem, results, robot, dt=config.dt, meshes="files")
    from rh_ddp.viz.robot_visual import as_robot, geometry_bounds

    lo, hi = geometry_bounds(as_robot(robot), problem.x0[None, :robot.model.nq])
    height = float(hi[2] - lo[2])  # what the page sizes its paths by: the first robot's first pose (x0)
    ribbons, crosses = set_objects(vis, "/paths"), set_objects(vis, "/touchdowns")
    ds = animated_disturbances(problem)
    assert len(ribbons) == len(crosses) == 2 * len(ds)  # every method, every case
    traced = [robot.model.names[1]] + contact_frames(problem)
    assert len(traced) == 5  # the base and four feet
    for method, result in results.items():
        evaluation = evaluate(problem, result.policy, ds)
        for d, xs in zip(evaluation.ds, evaluation.xs):
            points = frame_positions_along(problem, xs, traced)  # (n+1, 5, 3)
            (path,) = [p for p in ribbons if f"_{mc._slug(method)}/" in p and f"_{mc._slug(mc.case_label(d))}/" in p]
            # one ribbon per traced point after the other, along that point's path (test above: the ribbon)
            sent = triangles(ribbons[path])
            wanted = [vp._ribbon(points[:, j], vp.PATH_WIDTH * height) for j in range(len(traced))]
            np.testing.assert_allclose(sent, np.concatenate([v[f] for v, f in wanted]), atol=1e-5)
            # every segment of every path is drawn (the rollouts are finite): two triangles each
            assert len(sent) == 2 * len(traced) * (len(xs) - 1)
            # one cross (two bars of two triangles) per traced point at the touchdown, centred on it
            marks = triangles(crosses[path[: -len("/paths")] + "/touchdowns"])
            (m,) = problem.reset_steps
            np.testing.assert_allclose(marks.reshape(len(traced), 12, 3).mean(axis=1), points[m], atol=1e-5)


@pytest.fixture(scope="module")
def chromium() -> str:
    return chromium_or_skip()


@pytest.mark.slow
def test_each_lanes_path_is_drawn_in_its_colour(chromium, tmp_path):
    """Two lanes of the walker, one case each in its own colour, a straight path per case rising across the robot's
    box (drawn over everything): with the robots and the legend hidden, the pixels of each colour lie on a line."""
    from rh_ddp.robots import two_link_walker as walker
    from rh_ddp.viz.robot_visual import geometry_bounds

    robot = walker.visual()
    xs = np.tile([0.0, 1.0, 0.2, 0.4], (20, 1))
    lo, hi = geometry_bounds(robot, xs[:1, :4])
    line = np.linspace(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo), 20)[:, None, :]  # (T, 1, 3), corner to corner
    colours = {"a": (0.122, 0.467, 0.706), "b": (1.000, 0.498, 0.055)}
    vis = mc.animate_cases(robot, {"one": {"a": xs}, "two": {"b": xs}}, 0.01, case_colors=colours, title=None,
                           paths={"one": {"a": line}, "two": {"b": line}}, touchdowns=(10,))
    vis["rh_ddp/headers"].set_property("visible", False)
    for kind, path, _ in list(vis.window.commands):
        if kind == "set_object" and "/visuals/" in path:
            vis[path].set_property("visible", False)
    image = screenshot(chromium, mc.write_html(tmp_path / "paths.html", vis), window=WINDOW)
    for colour in colours.values():
        rows, columns = np.nonzero(np.abs(image - 255 * np.asarray(colour)).max(axis=2) < 30)
        assert len(rows) > 100, colour  # a line, not a speck
        # on one straight line across the picture: rows rise as columns go right, tightly
        slope, offset = np.polyfit(columns, rows, 1)
        assert slope < -0.1 and columns.max() - columns.min() > 40, (slope, columns.min(), columns.max())
        residual = np.abs(rows - (slope * columns + offset))
        assert np.percentile(residual, 80) < 6, np.percentile(residual, 80)
    # the two lanes stand one above the other: the first's colour above the second's
    a = np.nonzero(np.abs(image - 255 * np.asarray(colours["a"])).max(axis=2) < 30)[0]
    b = np.nonzero(np.abs(image - 255 * np.asarray(colours["b"])).max(axis=2) < 30)[0]
    assert a.mean() < b.mean()
