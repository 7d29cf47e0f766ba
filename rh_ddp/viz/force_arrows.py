"""Contact forces drawn as arrows from the feet, keyframed with the robots (``animate_cases(..., forces=...)``)."""

from __future__ import annotations

import math

import meshcat
import meshcat.animation
import meshcat.geometry as mg
import meshcat.transformations as mtf
import numpy as np

from ..errors import ShapeError
from .cases import hex_color

#: The length of the arrow of a force equal to the robot's weight, as a fraction of the robot's height.
WEIGHT_LENGTH = 0.5
#: The colour of the force arrows (magenta: none of the cases' colours).
ARROW_COLOR = (0.80, 0.0, 0.65)
#: An arrow's head is this fraction of its length; its shaft is a cylinder, the head a cone.
_ARROW_HEAD = 0.25
#: A hidden arrow is scaled to nothing (not to zero: three.js inverts the matrix for the normals).
_HIDDEN_SCALE = 1e-9


def checked_arrows(forces, configurations, weight) -> dict:
    """{(method, label): (positions, forces)} cut to the rows of the drawn trajectory, after checking shapes."""
    if not forces:
        return {}
    if not (isinstance(weight, (int, float)) and math.isfinite(weight) and weight > 0):
        raise ShapeError(f"contact forces are drawn to the robot's weight, which must be a positive number of "
                         f"newtons, got {weight!r}.")
    arrows = {}
    for method, cases in forces.items():
        for label, (positions, vectors) in cases.items():
            q = configurations.get(method, {}).get(label)
            if q is None:
                raise ShapeError(f"contact forces are given for {method!r}, case {label!r}, which has no trajectory.")
            positions, vectors = np.asarray(positions, dtype=float), np.asarray(vectors, dtype=float)
            if not (positions.ndim == 3 and positions.shape[2] == 3 and vectors.shape == positions.shape
                    and len(positions) >= len(q)):
                raise ShapeError(f"the contact forces of {method!r}, case {label!r} need positions and forces of one "
                                 f"shape (T, frames, 3) with T >= {len(q)} rows, got {positions.shape} and "
                                 f"{vectors.shape}.")
            arrows[method, label] = (positions[:len(q)], vectors[:len(q)])
    return arrows


def _arrow_keyframe(force, position, force_scale: float) -> tuple[list[float], list[float], list[float]]:
    """(position, quaternion [x, y, z, w], scale) of an arrow node whose local +y (a unit arrow's axis) is turned
    along ``force`` and stretched to force_scale |force|; hidden (scaled to nothing) for a zero force or a
    non-finite position."""
    length = force_scale * float(np.linalg.norm(force))
    if not (length > 0 and np.all(np.isfinite(position)) and math.isfinite(length)):
        at = [float(c) for c in position] if np.all(np.isfinite(position)) else [0.0, 0.0, 0.0]
        return at, [0.0, 0.0, 0.0, 1.0], [_HIDDEN_SCALE] * 3
    direction = np.asarray(force, dtype=float) / np.linalg.norm(force)
    # the shortest rotation taking +y to the direction: about y x direction by the angle between them
    axis = np.cross([0.0, 1.0, 0.0], direction)
    cos = float(direction[1])
    if np.linalg.norm(axis) < 1e-12:
        quaternion = [0.0, 0.0, 0.0, 1.0] if cos > 0 else [1.0, 0.0, 0.0, 0.0]  # straight down: half a turn about x
    else:
        half = 0.5 * math.acos(max(-1.0, min(1.0, cos)))
        x, y, z = math.sin(half) * axis / np.linalg.norm(axis)
        quaternion = [float(x), float(y), float(z), math.cos(half)]
    return [float(c) for c in position], quaternion, [1.0, length, 1.0]


def draw_arrows(node: meshcat.Visualizer, animation, positions: np.ndarray, vectors: np.ndarray, rows: list[int],
                 end_frame: float, force_scale: float, radius: float) -> None:
    """One arrow per frame (column of positions/vectors) under ``node``: a unit arrow along its local +y (a shaft
    cylinder and a cone head), in a node whose position, quaternion and scale are keyframed at ``rows`` (and held
    at ``end_frame``). meshcat's AnimationFrameVisualizer.set_transform records only position and quaternion, so
    the scale track, which carries the force's magnitude, is written into the clip directly, at every keyframe."""
    material = mg.MeshLambertMaterial(color=hex_color(ARROW_COLOR))
    shaft, head = 1.0 - _ARROW_HEAD, _ARROW_HEAD
    for j in range(positions.shape[1]):
        arrow = node[str(j)]
        # three.js cylinders stand along their local y, centred: shift them to span [0, shaft] and [shaft, 1]
        arrow["shaft"].set_object(mg.Cylinder(shaft, radius), material)
        arrow["shaft"].set_transform(mtf.translation_matrix([0.0, shaft / 2, 0.0]))
        arrow["head"].set_object(mg.Cylinder(head, radiusTop=0.0, radiusBottom=2.5 * radius), material)
        arrow["head"].set_transform(mtf.translation_matrix([0.0, shaft + head / 2, 0.0]))
        clip = meshcat.animation.AnimationFrameVisualizer(animation, arrow.path, 0).get_clip()
        last = len(positions) - 1
        for frame, row in [(row, min(row, last)) for row in rows] + [(end_frame, last)]:
            position, quaternion, scale = _arrow_keyframe(vectors[row, j], positions[row, j], force_scale)
            clip.set_property(frame, "position", "vector3", position)
            clip.set_property(frame, "quaternion", "quaternion", quaternion)
            clip.set_property(frame, "scale", "vector3", scale)
