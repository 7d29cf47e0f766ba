"""Meshcat animations of solved legged problems: closed-loop gaits under every disturbance vertex, side by side.

What it draws: for each method (e.g. HS-DDP and RH-DDP) a lane on its own ground tile, labelled with the method's
name; in each lane one robot per case (every disturbance vertex and the nominal d = 0), each case in its own colour,
drawn over one another semi-transparent beside a colour legend (the "overlay" layout, the default) or side by side
under column headers ("grid"; :mod:`rh_ddp.viz.layout`), with each rollout's base and feet paths and touchdowns
(:mod:`rh_ddp.viz.paths`). Playback is at real time (keyframe
k at time k·Δt), loops, and holds the final pose for a moment before each repeat. The camera looks at the scene
from the side (−y, slightly above), framed on the robots (:mod:`rh_ddp.viz.camera`).

Entry points (this module is the one to import; the parts live beside it, one concept a file):

- :func:`animate_cases` draws generic trajectories ``{method: {case label: xs (T, nx)}}`` of any robot that
  Pinocchio can load (the configuration is the first nq entries of each state; a floating-base robot from
  example-robot-data works the same way through :class:`RobotVisual`, :mod:`rh_ddp.viz.robot_visual`). It returns
  a ``meshcat.Visualizer`` recording into memory (:mod:`rh_ddp.viz.scene`).
- :func:`animate_results` rolls solved policies out with :func:`rh_ddp.evaluate` under the vertices of a
  problem's disturbance set and d = 0, undoes the legs' relabelling at the reset for display, and calls
  :func:`animate_cases`.
- :func:`write_html` (:mod:`rh_ddp.viz.html_page`) writes one self-contained HTML file that plays offline in any
  browser. ``file.html#t=0.4`` opens it paused at t = 0.4 s.
- :func:`start_live_viewer` / :func:`serve` (:mod:`rh_ddp.viz.live_viewer`) run a live Meshcat server bound to
  127.0.0.1 only.
"""

from __future__ import annotations

import math
import re
from typing import Mapping, Sequence

import meshcat
import meshcat.animation
import meshcat.geometry as mg
import meshcat.transformations as mtf
import numpy as np

from ..errors import ModelLoadError, ShapeError
from .billboards import billboard, swatch_label_image, text_image
from .camera import FRAME_MARGINS, camera_distance, frame_camera, light_background
from .cases import (CASE_COLORS, METHOD_DISPLAY_NAMES, NOMINAL_COLOR, NOMINAL_LABEL, case_label, display_name,
                    hex_color, label_colors)
from .force_arrows import ARROW_COLOR, WEIGHT_LENGTH, checked_arrows, draw_arrows
from .layout import DEFAULT_LAYOUT, LAYOUTS, checked_layout, current_layout, page_layout
from .html_page import scene_html, shared_payload_commands, write_html
from .live_viewer import LOOPBACK, LiveViewer, serve, start_live_viewer
from .mesh_buffers import robot_buffers
from .paths import checked_paths, draw_paths
from .robot_visual import (KeyframeWriter, LaneVisualizer, RobotVisual, as_robot, decompose_transform,
                           geometry_bounds, robot_name)
from .scene import SceneRecorder, offline_visualizer

#: The names importable from here, as before the split (the animation's own and its parts').
__all__ = ["ARROW_COLOR", "CASE_COLORS", "DEFAULT_LAYOUT", "LAYOUTS", "LOOPBACK", "METHOD_DISPLAY_NAMES", "NOMINAL_COLOR", "NOMINAL_LABEL",
           "OVERLAY_OPACITY", "PLAYING_TRIANGLES", "WEIGHT_LENGTH", "LiveViewer", "RobotVisual", "SceneRecorder", "animate_cases", "animate_results",
           "camera_distance", "case_label", "decompose_transform", "display_trajectories", "offline_visualizer",
           "page_layout", "robot_name", "rollout_paths", "scene_html", "serve", "shared_payload_commands", "start_live_viewer", "write_html"]

_ROOT = "rh_ddp"                 # every node this module draws lives under /meshcat/rh_ddp
_GROUND_COLOR = (0.80, 0.80, 0.78)
_GROUND_THICKNESS = 0.03


def _finite_prefix(xs: np.ndarray) -> np.ndarray:
    """The rows before the first non-finite one: a diverged rollout is shown up to where it is still defined."""
    bad = ~np.all(np.isfinite(xs), axis=1)
    return xs[: int(np.argmax(bad))] if bad.any() else xs


def _slug(text: str) -> str:
    """A Meshcat path segment for a label (paths split on '/', and the GUI shows the names)."""
    return re.sub(r"[^A-Za-z0-9_.=+-]+", "_", text).strip("_") or "case"


# -- the animation -------------------------------------------------------------------------------------------------
def animate_cases(robot, trajectories: Mapping[str, Mapping[str, np.ndarray]], dt: float, *,
                  case_colors: Mapping[str, tuple] | None = None, fps: float = 60.0, hold: float = 0.8,
                  column_gap: float | None = None, row_gap: float | None = None, ground_height: float | None = 0.0,
                  title: str | None = "Closed loop under each impact disturbance d",
                  notes: Sequence[str] = (),
                  aspect: float = 16 / 9, field_of_view: float = 30.0, elevation: float = 6.0,
                  forces: Mapping[str, Mapping[str, tuple[np.ndarray, np.ndarray]]] | None = None,
                  weight: float | None = None, meshes: str = "buffers", layout: str | None = None,
                  playing_detail: bool = True,
                  paths: Mapping[str, Mapping[str, np.ndarray]] | None = None, touchdowns: Sequence[int] = (),
                  vis: meshcat.Visualizer | None = None) -> meshcat.Visualizer:
    """Animate ``trajectories[method][case] = xs`` (T, nx) of ``robot``, one robot per (method, case).

    The robots are seen from the side: one row per method (top to bottom in the order given), on its own ground
    strip, with the method's name at its left. In the "overlay" layout (the default) every case of a row stands at
    one place, semi-transparent, the legend right of the rows; in the "grid" one column per case, headed by the
    case's label and the colour its robots are drawn in, as wide as the robots' motion needs.

    Parameters:
        robot: a URDF path, a :class:`RobotVisual`, or an object with Pinocchio ``model`` and ``visual_model``
            (example-robot-data's robots). The configuration drawn at step k is ``xs[k, :model.nq]``.
        trajectories: method name -> case label -> states. A trajectory is drawn up to its first non-finite row.
        dt: time between rows of xs (s). Keyframes are taken every ``round(1 / (fps dt))`` rows at their true
            times, so playback is at real time.
        case_colors: case label -> RGB in [0, 1]; by default the label :data:`NOMINAL_LABEL` is dark grey and
            the others take :data:`CASE_COLORS` in order of first appearance.
        hold: seconds the final pose is held before the animation repeats.
        column_gap, row_gap: free space between columns and between rows (m); by default a fifth of the widest
            column and a third of the tallest row, so that the robots, not the space between them, fill the view
            whatever the robot's size.
        ground_height: z of the ground strips' top face, or None for no ground.
        title: a line of text above the grid, or None.
        notes: lines of text below the grid (:func:`animate_results` says there what each component of d does).
        aspect, field_of_view, elevation: the window aspect ratio the camera distance is computed for (the HTML
            page recomputes it for the browser window's), the vertical field of view and the camera's elevation
            above the horizontal (degrees).
        forces: method -> case label -> (positions, forces), each (T, frames, 3) in world axes, row k beside
            ``xs[k]``: each force drawn as an arrow from its position along it (:func:`_arrow_keyframes`), of
            length :data:`WEIGHT_LENGTH` times the robot's height per ``weight`` newtons, hidden where the force is
            zero or the position is not finite. A notes line says the scale.
        weight: the robot's weight m g (N), with ``forces``.
        meshes: "buffers" (each mesh file converted once into a decimated triangle buffer that every robot of the
            page shares, shaded from its materials: :mod:`rh_ddp.viz.mesh_buffers`) or "files" (the files as they
            are, parsed by the viewer's own loaders for every robot: slow for large Collada meshes). Either way each
            mesh is drawn in its case's colour.
        layout: "overlay" (every case of a method drawn at one place, over one another, semi-transparent
            (:data:`OVERLAY_OPACITY`), the title, colour legend and notes in a column right of the rows: the robots
            are as large as the window's height allows and the centimetres by which the cases part are seen
            directly) or "grid" (one column per case, headed by its label); None: :func:`current_layout`
            (:data:`DEFAULT_LAYOUT`, or what an enclosing :func:`page_layout` chose, :mod:`rh_ddp.viz.layout`).
        playing_detail: with "buffers", also send each mesh decimated to about :data:`PLAYING_TRIANGLES` a
            robot, which the page draws while the animation plays (the full buffers when paused or seeking), so
            that software rendering plays more frames a second.
        paths: method -> case label -> points (T, P, 3) in world axes, row k beside ``xs[k]`` (e.g. the base and
            the contact frames): each point's whole path drawn as a line in the case's colour beside its robot,
            a cross at each point of every row in ``touchdowns`` (e.g. the problem's reset steps), sizes relative
            to the robot's height (:mod:`rh_ddp.viz.paths`). :func:`animate_results` traces the base and the feet.
        vis: draw into this visualizer (e.g. one connected to your own server); by default a new
            :func:`offline_visualizer`, ready for :func:`write_html` and :func:`start_live_viewer`.

    Returns the visualizer, with the animation set to play on load and loop.
    """
    layout = current_layout() if layout is None else checked_layout(layout)
    robot = as_robot(robot)
    if robot.visual_model.ngeoms == 0:
        raise ModelLoadError(f"the robot model {robot.model.name!r} has no visual geometry to draw.")
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ShapeError(f"the time step dt must be a positive number of seconds, got {dt!r}.")
    if not trajectories or not any(trajectories.values()):
        raise ShapeError("there is nothing to animate: trajectories must map at least one method to at least "
                         "one case.")
    nq = robot.model.nq
    configurations: dict[str, dict[str, np.ndarray]] = {}
    for method, cases in trajectories.items():
        configurations[method] = {}
        for label, xs in cases.items():
            xs = np.asarray(xs, dtype=float)
            if xs.ndim != 2 or xs.shape[1] < nq:
                raise ShapeError(f"the trajectory of {method!r}, case {label!r} must have shape (T, nx) with "
                                 f"nx >= nq = {nq}, got {xs.shape}.")
            xs = _finite_prefix(xs)
            if len(xs) == 0:
                raise ShapeError(f"the trajectory of {method!r}, case {label!r} has no finite state to draw.")
            configurations[method][label] = xs[:, :nq]
    arrows = checked_arrows(forces, configurations, weight)
    traced = checked_paths(paths, configurations)
    if meshes not in ("buffers", "files"):
        raise ShapeError(f"meshes must be 'buffers' or 'files', got {meshes!r}.")

    methods = list(configurations)
    labels = list(dict.fromkeys(label for cases in configurations.values() for label in cases))
    buffers = robot_buffers(robot.visual_model) if meshes == "buffers" else {}
    playing = robot_buffers(robot.visual_model, PLAYING_TRIANGLES) if meshes == "buffers" and playing_detail else {}
    colors = label_colors(labels, case_colors)
    vis = offline_visualizer() if vis is None else vis
    root = vis[_ROOT]

    # Keyframe rows: every `stride`-th, and always the last, at time k dt.
    stride = max(1, int(round(1.0 / (fps * dt))))
    n_rows = max(len(q) for cases in configurations.values() for q in cases.values())
    rows = sorted(set(range(0, n_rows, stride)) | {n_rows - 1})
    end_frame = (n_rows - 1) + hold / dt  # every clip lasts as long, so they loop together

    # Bounding boxes of each robot's geometry over its motion, then the grid: column c spans the x-range of
    # its case in every method, row r the z-range of its method in every case (and its ground).
    bounds = {(method, label): geometry_bounds(robot, q[_rows_within(rows, len(q))])
              for method, cases in configurations.items() for label, q in cases.items()}
    # the robot's height: of the box around the geometry of its first drawn pose, each part padded by its bounding
    # sphere (geometry_bounds); arrows, paths and marks are sized by it
    first_method, first_label = next(iter(arrows or traced or bounds))
    lo, hi = geometry_bounds(robot, configurations[first_method][first_label][:1])
    height = float(hi[2] - lo[2])
    if arrows:
        # newtons to metres: the weight is WEIGHT_LENGTH of the robot's height
        force_scale = WEIGHT_LENGTH * height / weight
        notes = list(notes) + [f"arrows: contact forces; the robot's weight m g = {weight:.3g} N is drawn "
                               f"{WEIGHT_LENGTH * height:.3g} m long ({WEIGHT_LENGTH:g} of the robot's drawn height)"]
        for key, (positions, vectors) in arrows.items():  # the column and row hold every arrow's tip too
            at = _rows_within(rows, len(positions))
            ends = np.concatenate([positions[at], positions[at] + force_scale * vectors[at]]).reshape(-1, 3)
            ends = ends[np.all(np.isfinite(ends), axis=1)]
            if len(ends):
                lo, hi = bounds[key]
                bounds[key] = (np.minimum(lo, ends.min(axis=0)), np.maximum(hi, ends.max(axis=0)))
    column_gap, row_gap = _gaps(bounds, column_gap, row_gap, 0.2 if layout == "overlay" else 0.35)
    column_shift, column_span, left = {}, {}, 0.0
    for label in labels:
        in_column = [b for (m, c), b in bounds.items() if c == label or layout == "overlay"]
        lo, hi = min(b[0][0] for b in in_column), max(b[1][0] for b in in_column)
        if layout == "overlay":  # one column for all
            column_shift[label], column_span[label] = -lo, (0.0, hi - lo)
            continue
        column_shift[label] = left - lo
        column_span[label] = (left, left + hi - lo)
        left += hi - lo + column_gap
    row_shift, row_span, top = {}, {}, 0.0
    for method in methods:
        lo = min(b[0][2] for (m, c), b in bounds.items() if m == method)
        hi = max(b[1][2] for (m, c), b in bounds.items() if m == method)
        if ground_height is not None:
            lo = min(lo, ground_height - _GROUND_THICKNESS)
        row_shift[method] = top - hi
        row_span[method] = (top - (hi - lo), top)
        top -= hi - lo + row_gap
    depth_lo = min(b[0][1] for b in bounds.values())
    depth_hi = max(b[1][1] for b in bounds.values())
    grid_left, grid_right = min(s[0] for s in column_span.values()), max(s[1] for s in column_span.values())
    grid_bottom, grid_top = row_span[methods[-1]][0], row_span[methods[0]][1]
    # Text sizes follow the size of one robot, so labels read the same for a small or a large robot.
    text_height = 0.16 * max(row_span[m][1] - row_span[m][0] for m in methods)

    opacity = OVERLAY_OPACITY if layout == "overlay" and len(labels) > 1 else 1.0
    animation = meshcat.animation.Animation(default_framerate=1.0 / dt)
    # The ground strips reach past the grid by half a column gap (and 0.1 m in depth): the scene's box holds them.
    ground_margin = np.array([0.5 * column_gap, 0.1]) if ground_height is not None else np.zeros(2)
    scene_left = grid_left - ground_margin[0]
    for row_index, method in enumerate(methods):
        row_node = f"{_ROOT}/rows/{row_index}_{_slug(method)}"
        for column_index, label in enumerate(labels):
            if label not in configurations[method]:
                continue
            q = configurations[method][label]
            node_name = f"{row_node}/{column_index}_{_slug(label)}"
            viz = LaneVisualizer(robot.model, robot.visual_model, buffers, playing)
            viz.initViewer(viewer=vis)
            viz.loadViewerModel(rootNodeName=node_name, visual_color=list(colors[label]) + [opacity])
            vis[node_name].set_transform(mtf.translation_matrix([column_shift[label], 0.0, row_shift[method]]))
            # Pinocchio places the geometry; the writer turns its set_transform calls into keyframes.
            for row in rows:
                viz.viewer = KeyframeWriter(animation, vis.path, row)
                viz.display(q[min(row, len(q) - 1)])
            viz.viewer = KeyframeWriter(animation, vis.path, end_frame)
            viz.display(q[-1])
            viz.viewer = vis
            if (method, label) in traced:
                draw_paths(vis[node_name], traced[method, label], touchdowns, colors[label], height)
            if (method, label) in arrows:
                draw_arrows(vis[node_name]["forces"], animation, *arrows[method, label], rows, end_frame,
                             force_scale, 0.015 * height)
        if ground_height is not None:
            margin = ground_margin
            size = [grid_right - grid_left + 2 * margin[0], depth_hi - depth_lo + 2 * margin[1], _GROUND_THICKNESS]
            centre = [(grid_left + grid_right) / 2, (depth_lo + depth_hi) / 2,
                      ground_height + row_shift[method] - _GROUND_THICKNESS / 2]
            vis[row_node]["ground"].set_object(mg.Box(size), mg.MeshPhongMaterial(color=hex_color(_GROUND_COLOR)))
            vis[row_node]["ground"].set_transform(mtf.translation_matrix(centre))
        # The method's name left of its row, reading upwards, vertically centred on it, in front of everything.
        image = text_image(display_name(method))
        row_height = row_span[method][1] - row_span[method][0]
        thickness = min(text_height, 0.95 * row_height * image.size[1] / image.size[0])
        centre = [grid_left - ground_margin[0] - 0.3 * text_height - thickness / 2, depth_lo - 0.05,
                  sum(row_span[method]) / 2]
        billboard(vis[row_node]["label"], image, thickness, centre, vertical=True)
        scene_left = min(scene_left, centre[0] - thickness / 2)

    # Each column's header: its colour and its case label, above the top row, no wider than the column; overlaid,
    # the legend: one line per case right of the rows, from their top down.
    header_z = grid_top + 0.5 * text_height
    header_top = header_z
    scene_right = grid_right + ground_margin[0]
    panel_bottom = grid_bottom
    if layout == "overlay":
        scene_right, panel_bottom = _side_panel(root, labels, colors, title, notes, scene_right + 0.5 * text_height,
                                                grid_top, PANEL_TEXT * text_height, depth_lo - 0.05)
        header_top, title, notes = grid_top, None, ()
    for column_index, label in enumerate(labels if layout == "grid" else ()):
        image = swatch_label_image(label, colors[label])
        span = column_span[label]
        pitch = span[1] - span[0] + column_gap
        height = min(0.8 * text_height, 0.95 * pitch * image.size[1] / image.size[0])
        width = billboard(root["headers"][f"{column_index}_{_slug(label)}"], image, height,
                           [(span[0] + span[1]) / 2, depth_lo - 0.05, header_z + height / 2])
        scene_right = max(scene_right, (span[0] + span[1]) / 2 + width / 2)
        scene_left = min(scene_left, (span[0] + span[1]) / 2 - width / 2)
        header_top = max(header_top, header_z + height)
    if title:
        image = text_image(title, bold=False)
        height = min(0.8 * text_height, (scene_right - scene_left) * image.size[1] / image.size[0])
        billboard(root["title"], image, height, [(scene_left + scene_right) / 2, depth_lo - 0.05,
                                                  header_top + 0.4 * height + height / 2])
        header_top += 1.4 * height

    scene_bottom = min(grid_bottom, panel_bottom)
    if notes:
        # One line each, centred under the grid, as tall as the headers at most and no wider than the scene.
        images = [text_image(line, bold=False) for line in notes]
        height = min([0.8 * text_height] + [(scene_right - scene_left) * im.size[1] / im.size[0] for im in images])
        for index, (line, image) in enumerate(zip(notes, images)):
            scene_bottom -= (0.6 if index == 0 else 0.35) * height + height
            billboard(root["notes"][f"{index}_{_slug(line)}"], image, height,
                       [(scene_left + scene_right) / 2, depth_lo - 0.05, scene_bottom + height / 2])

    # The billboards stand 5 cm in front of the robots: the box holds them too.
    scene_lo = np.array([scene_left, min(depth_lo - 0.05, depth_lo - ground_margin[1]), scene_bottom])
    scene_hi = np.array([scene_right, depth_hi + ground_margin[1], header_top])
    # Centre the scene on the origin: the orbit controls turn about (and the camera looks at) the origin.
    root.set_transform(mtf.translation_matrix(-(scene_lo + scene_hi) / 2))
    half_extent = (scene_hi - scene_lo) / 2
    frame_camera(vis, half_extent, aspect, field_of_view, elevation)
    if isinstance(vis.window, SceneRecorder):
        vis.window.view = {"half_extent": [float(h) for h in half_extent], "field_of_view": float(field_of_view),
                           "elevation": float(elevation), "margins": list(FRAME_MARGINS),
                           "motion_end": float((n_rows - 1) * dt)}
    light_background(vis)
    vis.set_animation(animation, play=True, repetitions=float("inf"))
    return vis


#: Triangles a robot while the animation plays (``playing_detail``), against ROBOT_TRIANGLES when paused.
PLAYING_TRIANGLES = 3_000


#: The opacity of the robots in the "overlay" layout, where every case of a method is drawn at one place.
OVERLAY_OPACITY = 0.45


#: The overlay's side panel: the height of its lines as a fraction of the grid's text height, and the characters
#: a line of its title or notes holds before it is wrapped (so that the panel stays narrower than the robots' rows).
PANEL_TEXT = 0.6
PANEL_LINE_CHARACTERS = 44


def _side_panel(root, labels, colors, title, notes, left: float, top: float, height: float,
                depth: float) -> tuple[float, float]:
    """The overlay's column right of the rows, left-aligned at x = ``left`` from z = ``top`` down: the title
    (``root["title"]``), one swatch-and-label line per case (``root["headers"]``), then the notes
    (``root["notes"]``), long lines wrapped; returns the x of the widest line's right end and the z of the last
    line's bottom."""
    import textwrap

    def wrapped(text: str) -> list[str]:
        return textwrap.wrap(text, PANEL_LINE_CHARACTERS, break_long_words=False) or [text]

    blocks = [  # (node, image, relative height) per line; a larger gap between blocks than between lines
        [(root["title"][str(i)], text_image(line, bold=False, line_height=True), 1.0) for i, line in enumerate(wrapped(title or ""))
         if title],
        [(root["headers"][f"{index}_{_slug(label)}"], swatch_label_image(label, colors[label]), 1.0)
         for index, label in enumerate(labels)],
        [(root["notes"][f"{index}_{_slug(text)}"], text_image(text, bold=False, line_height=True), 0.85)
         for index, text in enumerate(part for line in notes for part in wrapped(line))],
    ]
    right, z, first = left, top, True
    for block in filter(None, blocks):
        for index, (node, image, scale) in enumerate(block):
            line_height = scale * height
            z -= (0.0 if first else 0.2 * height if index else 0.7 * height) + line_height
            width = line_height * image.size[0] / image.size[1]
            billboard(node, image, line_height, [left + width / 2, depth, z + line_height / 2])
            right, first = max(right, left + width), False
    return right, z


def _gaps(bounds, column_gap: float | None, row_gap: float | None, row_fraction: float) -> tuple[float, float]:
    """The gaps between columns and rows: as given, or a fifth of the widest robot box and ``row_fraction`` of the
    tallest (``bounds``: (method, label) -> (lo, hi) of its geometry over its motion)."""
    extent = np.max([hi - lo for lo, hi in bounds.values()], axis=0)
    return (0.2 * float(extent[0]) if column_gap is None else float(column_gap),
            row_fraction * float(extent[2]) if row_gap is None else float(row_gap))


def _rows_within(rows: list[int], length: int) -> list[int]:
    return [r for r in rows if r < length] or [length - 1]


def _display_rollouts(problem, results: Mapping[str, object], ds=None):
    """(ds, {method: Evaluation}): the closed-loop rollouts the animation draws (default ds: d = 0 then the
    non-zero vertices of the problem's disturbance set)."""
    from ..rollout import animated_disturbances, evaluate

    if not problem.reset_steps:
        raise ShapeError("the problem has no reset node: there are no disturbance vertices to animate.")
    ds = animated_disturbances(problem) if ds is None else np.atleast_2d(np.asarray(ds, dtype=float))
    return ds, {method: evaluate(problem, getattr(result, "policy", result), ds)  # a SolveResult or a Policy
                for method, result in results.items()}


def _relabelled(problem, xs: np.ndarray, robot: RobotVisual) -> np.ndarray:
    """The states xs with the configuration after each reset mapped back through ``robot.relabel``."""
    xs = xs.copy()
    if robot.relabel is not None:
        nq = robot.model.nq
        # x_{m+1} = P(x_m; d) is the first state in the new labelling; after j resets, undo j relabellings.
        for step in problem.reset_steps:
            for k in range(step + 1, len(xs)):
                if np.all(np.isfinite(xs[k, :nq])):
                    xs[k, :nq] = robot.relabel(xs[k, :nq])
    return xs


def display_trajectories(problem, results: Mapping[str, object], robot: RobotVisual,
                         ds=None) -> dict[str, dict[str, np.ndarray]]:
    """Closed-loop rollouts of each result's policy under ``ds`` (default: d = 0 then the vertices of the
    problem's disturbance set), with the configuration after each reset mapped back through
    ``robot.relabel`` so that each drawn link stays the same physical link. Returns {method: {label: xs}}."""
    return _drawn_trajectories(problem, _display_rollouts(problem, results, ds)[1], robot)


def _drawn_trajectories(problem, evaluations, robot: RobotVisual) -> dict[str, dict[str, np.ndarray]]:
    """{method: {case label: xs}} of the evaluations' rollouts, relabelled for drawing (:func:`_relabelled`)."""
    return {method: {case_label(d): _relabelled(problem, xs, robot) for d, xs in zip(ev.ds, ev.xs)}
            for method, ev in evaluations.items()}


def animate_results(problem, results: Mapping[str, object], robot, *, ds=None, dt: float | None = None,
                    contact_forces=None, paths: bool = True, **options) -> meshcat.Visualizer:
    """Animate solved policies, e.g. ``{"hs-ddp": result_hs, "rh-ddp": result_rh}``, in closed loop under d = 0
    and every vertex of ``problem``'s disturbance set (or the rows of ``ds``), one lane per method.

    ``robot``: what :func:`animate_cases` draws (a :class:`RobotVisual`, e.g. a robot module's ``visual()``, a URDF
    path or an example-robot-data robot); ``dt`` defaults to the first mode's ``dt`` attribute. Below the grid,
    one line per component of d says what it does ("d1 scales base v_z by (1 + d1)",
    :func:`rh_ddp.viz.disturbance_text.describe_disturbances`) unless ``notes`` is given. Other keyword options go
    to :func:`animate_cases`.

    ``contact_forces``: a :class:`rh_ddp.io.ContactForceRecord` of these rollouts (its cases are the rows of
    ``ds``, the default; :func:`rh_ddp.plan.animated_forces`): each force is drawn as an arrow from its frame,
    whose position comes from the rollout's state (Pinocchio's ``framesForwardKinematics`` on the stance modes'
    model, before the relabelling, so the arrow stays at the physical foot). The force of control node k is drawn
    at state k, and the final state holds the last node's.

    ``paths``: draw each rollout's base (root joint) and contact-frame paths beside its robot, a cross at each at
    every touchdown (the states x_m before each reset), as the figure beside every plan does
    (:func:`rollout_paths`); a problem without contact frames has none.
    """
    from ..contact_forces import frame_positions_along, robot_weight
    from .disturbance_text import describe_disturbances

    robot = as_robot(robot)
    if dt is None:
        dt = getattr(next(node for node in problem.nodes if node.has_control).dynamics, "dt", None)
        if dt is None:
            raise ShapeError("the problem's dynamics have no `dt` attribute: pass dt (seconds per step).")
    options.setdefault("notes", describe_disturbances(problem))
    if contact_forces is not None and ds is None:
        ds = contact_forces.cases
    ds, evaluations = _display_rollouts(problem, results, ds)
    trajectories = _drawn_trajectories(problem, evaluations, robot)
    arrows = None
    if contact_forces is not None:
        arrows = {}
        for method, ev in evaluations.items():
            forces = contact_forces.forces[method]
            if forces.shape[0] != len(ev.ds):
                raise ShapeError(f"the contact forces of {method!r} are for {forces.shape[0]} cases, the animation "
                                 f"draws {len(ev.ds)}.")
            positions = frame_positions_along(problem, ev.xs, contact_forces.frames)  # (cases, n+1, frames, 3)
            held = np.concatenate([forces, forces[:, -1:]], axis=1)  # state n holds node n-1's force
            arrows[method] = {case_label(d): (p, f) for d, p, f in zip(ev.ds, positions, held)}
        options.setdefault("weight", robot_weight(problem))
    if paths:
        options.setdefault("paths", rollout_paths(problem, evaluations))
        options.setdefault("touchdowns", tuple(problem.reset_steps))
    return animate_cases(robot, trajectories, float(dt), forces=arrows, **options)


def rollout_paths(problem, evaluations) -> dict[str, dict[str, np.ndarray]] | None:
    """{method: {case label: (n+1, 1 + frames, 3)}}: the world positions of the base (the root joint's frame) and
    of every contact frame along each rollout of ``evaluations`` ({method: Evaluation}), from the problem's model
    before the relabelling (the physical feet, as the drawn robot's); None without contact frames."""
    from ..contact_forces import contact_frames, frame_positions_along
    from .gait_overlay import problem_model, root_frame

    frames = contact_frames(problem)
    if not frames:
        return None
    traced = [root_frame(problem_model(problem))] + list(frames)
    return {method: {case_label(d): points for d, points in zip(ev.ds, frame_positions_along(problem, ev.xs, traced))}
            for method, ev in evaluations.items()}
