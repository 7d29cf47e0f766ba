"""The base and feet paths of each case, and its touchdowns, drawn in the animation beside its robot
(``animate_cases(..., paths=...)``): what the PNG beside every plan shows (:mod:`rh_ddp.viz.plan_figure`), in 3-D.

Each path is a flat ribbon facing the camera (−y), a few millimetres wide per metre of robot, along the points'
whole motion, in the case's colour and unlit, so that it reads as a line of that colour from the default camera
(WebGL draws lines one pixel wide whatever their width, too thin to follow, hence triangles). Each touchdown is a
cross of two such bars at every traced point. One triangle mesh holds every path of a case and one every cross,
so a page of ten robots adds twenty small meshes.
"""

from __future__ import annotations

import meshcat
import meshcat.geometry as mg
import numpy as np

from ..errors import ShapeError
from .cases import hex_color

#: A path's width and a touchdown cross's size, as fractions of the robot's drawn height.
PATH_WIDTH = 0.012
MARK_SIZE = 0.12


class _Triangles(mg.Geometry):
    """A three.js BufferGeometry of separate triangles (three vertices each, no index): the index of every case's
    ribbons would be the same bytes, which the page would then store once and inflate asynchronously, and a page
    opened paused (``#t=``) after an asynchronous start is never captured by headless Chromium's
    ``--virtual-time-budget`` screenshots; each case's positions are its own."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        super().__init__()
        self.positions = np.asarray(vertices, dtype=np.float32)[np.asarray(faces, dtype=np.int64)].reshape(-1, 3)

    def lower(self, object_data):
        return {"uuid": self.uuid, "type": "BufferGeometry",
                "data": {"attributes": {"position": mg.pack_numpy_array(self.positions.T)}}}


class _OnTop(mg.Mesh):
    """A mesh drawn after every other (three.js's renderOrder 1, in the transparent pass) and without the depth
    test: a path inside or behind the robots (the base's runs through the body, and five semi-transparent robots
    overlaid hide what is behind them) stays in view."""

    def lower(self):
        data = super().lower()
        data["object"]["renderOrder"] = 1
        return data


def checked_paths(paths, configurations) -> dict:
    """{(method, label): points (T, P, 3)} cut to the rows of the drawn trajectory, after checking shapes."""
    if not paths:
        return {}
    checked = {}
    for method, cases in paths.items():
        for label, points in cases.items():
            q = configurations.get(method, {}).get(label)
            if q is None:
                raise ShapeError(f"paths are given for {method!r}, case {label!r}, which has no trajectory.")
            points = np.asarray(points, dtype=float)
            if not (points.ndim == 3 and points.shape[2] == 3 and len(points) >= len(q)):
                raise ShapeError(f"the paths of {method!r}, case {label!r} need points of shape (T, P, 3) with "
                                 f"T >= {len(q)} rows, got {points.shape}.")
            checked[method, label] = points[:len(q)]
    return checked


def _ribbon(points: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of a ribbon ``width`` wide along the polyline ``points`` (T, 3), in the plane facing −y:
    each point is offset both ways perpendicular to the path's direction there as seen from −y. Segments with a
    non-finite end are left out."""
    ahead = np.vstack([points[1:], points[-1:]])
    behind = np.vstack([points[:1], points[:-1]])
    tangent = (ahead - behind)[:, [0, 2]]
    length = np.linalg.norm(tangent, axis=1)
    tangent = np.where(length[:, None] > 1e-9, tangent / np.maximum(length, 1e-300)[:, None], [1.0, 0.0])
    normal = np.stack([-tangent[:, 1], np.zeros(len(points)), tangent[:, 0]], axis=1)  # (x, z) turned a quarter
    vertices = np.concatenate([points + 0.5 * width * normal, points - 0.5 * width * normal])
    vertices[~np.isfinite(vertices)] = 0.0  # unused; NaN would spoil three.js's bounding sphere, which culls
    n = len(points)
    finite = np.all(np.isfinite(points), axis=1)
    k = np.flatnonzero(finite[:-1] & finite[1:])
    faces = np.concatenate([np.stack([k, k + 1, n + k], axis=1), np.stack([k + 1, n + k + 1, n + k], axis=1)])
    return vertices, faces


def _cross(centre: np.ndarray, size: float, width: float) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of an × of two bars ``size`` long and ``width`` wide centred at ``centre``, facing −y."""
    half = 0.5 * size / np.sqrt(2.0)
    bars = [_ribbon(np.array([centre + [-half, 0.0, -half], centre + [half, 0.0, half]]), width),
            _ribbon(np.array([centre + [-half, 0.0, half], centre + [half, 0.0, -half]]), width)]
    return np.concatenate([bars[0][0], bars[1][0]]), np.concatenate([bars[0][1], bars[1][1] + len(bars[0][0])])


def _merged(parts) -> tuple[np.ndarray, np.ndarray]:
    vertices, faces, offset = [], [], 0
    for v, f in parts:
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    return np.concatenate(vertices), np.concatenate(faces)


def draw_paths(node: meshcat.Visualizer, points: np.ndarray, marks_at, colour, robot_height: float) -> None:
    """Under ``node``: every column of ``points`` (T, P, 3) as a ribbon ("paths"), and a cross at each point of
    every row in ``marks_at`` ("touchdowns"), in ``colour``; sizes relative to ``robot_height`` (m)."""
    width = PATH_WIDTH * robot_height
    material = mg.MeshBasicMaterial(color=hex_color(colour), side=2, transparent=True, depthTest=False,
                                    depthWrite=False)
    ribbons = [_ribbon(points[:, j], width) for j in range(points.shape[1])]
    if any(len(f) for _, f in ribbons):
        vertices, faces = _merged(ribbons)
        node["paths"].set_object(_OnTop(_Triangles(vertices, faces), material))
    crosses = [_cross(points[row, j], MARK_SIZE * robot_height, 1.5 * width)
               for row in marks_at if 0 <= row < len(points)
               for j in range(points.shape[1]) if np.all(np.isfinite(points[row, j]))]
    if crosses:
        vertices, faces = _merged(crosses)
        node["touchdowns"].set_object(_OnTop(_Triangles(vertices, faces), material))
