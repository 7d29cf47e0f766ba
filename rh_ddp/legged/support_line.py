r"""The angular momentum that no contact force can change: about the support line of point feet.

A contact force acts at its contact point, so its moment about an axis through the contact points is zero when
the axis passes through every one of them. With point contacts (``"3d"``) that lie on one line (a point-foot
biped's two feet, a quadruped's diagonal pair) the robot's angular momentum about that line changes only by the
moment of gravity, whatever the joint torques and contact forces do:

.. math::  \dot L_a = a \cdot \big((c - p) \times m g\big), \qquad L_a = a \cdot \big(L_c + m (c - p) \times \dot c\big)

(a the line's unit direction, p a point on it, c the centre of mass, L_c the angular momentum about it, feet at
rest). With one point contact every axis through it is such an axis; flat contacts (``"6d"``) exert moments, and
there is none. A disturbance of the velocity after an impact onto such a support changes L_a, and a plan can take
that change back only by moving its centre of mass across the line so that gravity does it (the capture point of
an inverted pendulum of height h moves by ΔL_a / (m √(g h))), or by spinning a body against the rest of the robot
(which the posture's range limits). :func:`injected_line_momentum` measures that change over D for each uncertain
impact whose contacts after it form such a support: why a point-foot biped's landing is far harder to make robust
than a quadruped's (docs/zoo.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .model import frame_id

#: Point contacts whose positions' second singular value (m) is at most this lie on one line.
COLLINEAR_TOLERANCE = 1e-6


def free_axes(points: np.ndarray, contact_type: str = "3d",
              tol: float = COLLINEAR_TOLERANCE) -> tuple[np.ndarray, np.ndarray]:
    """(p, A): a point p on the support and the unit axes A (k, 3) through p about which no force at ``points``
    (n, 3) exerts a moment: every axis (k = 3) for one point contact, the line's direction (k = 1) for collinear
    point contacts, none (k = 0) otherwise or for flat or planar contacts (which exert moments or are not 3-D)."""
    points = np.atleast_2d(np.asarray(points, dtype=float))
    p = points.mean(axis=0)
    if contact_type != "3d" or points.shape[0] == 0:
        return p, np.zeros((0, 3))
    s, vt = np.linalg.svd(points - p)[1:]
    if s.size == 0 or s[0] <= tol:
        return p, np.eye(3)
    if s.size < 2 or s[1] <= tol:
        axis = vt[0] * np.sign(vt[0][np.argmax(np.abs(vt[0]))])  # its largest component positive: one sign a line
        return p, axis[None, :]
    return p, np.zeros((0, 3))


def momentum_about(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, point: np.ndarray) -> np.ndarray:
    """The robot's angular momentum (3,) about the fixed ``point`` (world axes): L_c + m (c − p) × ċ."""
    hg = pin.computeCentroidalMomentum(model, data, q, v)
    c = pin.centerOfMass(model, data, q)
    return np.asarray(hg.angular) + np.cross(c - point, np.asarray(hg.linear))


@dataclass(frozen=True)
class LineMomentum:
    """What D does to the momentum about the free axes after one impact: the step ``m`` of the reset, the
    contacts after it, the ``axes`` (k, 3) and point on them, the momentum about each axis just before the impact
    (``before``, k; the impact's impulses act at the contacts, so the nominal impact keeps it), the nominal momentum
    after the impact (k,), its change under each of ``ds`` (b, k), and the pendulum height h of the centre of mass
    above the support (m), with which ``capture_shift`` (b, k) = ΔL / (m √(g h)) is how far (m) each d moves the
    capture point across the line."""

    step: int
    frames: tuple[str, ...]
    point: np.ndarray
    axes: np.ndarray
    before: np.ndarray
    nominal: np.ndarray
    ds: np.ndarray
    change: np.ndarray
    mass: float
    height: float
    gravity: float

    @property
    def capture_shift(self) -> np.ndarray:
        return self.change / (self.mass * np.sqrt(self.gravity * self.height))

    def largest(self) -> tuple[float, np.ndarray]:
        """(the largest |ΔL| over ``ds`` and axes, the d where it is)."""
        i = int(np.argmax(np.max(np.abs(self.change), axis=1)))
        return float(np.max(np.abs(self.change[i]))), self.ds[i]


def injected_line_momentum(problem, xs: np.ndarray, ds: np.ndarray | None = None) -> list[LineMomentum]:
    """For each uncertain reset of ``problem`` whose next stage's contacts have free axes (:func:`free_axes`),
    the change of the momentum about them that each d of ``ds`` (b, nd; default the vertices of D) makes right
    after the impact from the pre-impact state ``xs[m]`` (a plan's nominal trajectory; other resets' columns of d
    at their value in each row). Empty for a problem without such a support."""
    ds = problem.disturbance_set.vertices if ds is None else np.atleast_2d(np.asarray(ds, dtype=float))
    found = []
    for seg in problem.uncertain_resets:
        after = problem.nodes[seg.lo + 1] if seg.lo + 1 < problem.horizon else None
        mode = getattr(after, "dynamics", None)
        frames = tuple(getattr(mode, "contact_frames", ()) or ())
        if not frames:
            continue
        model = mode.model
        data = model.createData()
        x_m = np.asarray(xs[seg.lo], dtype=float)
        pin.framesForwardKinematics(model, data, x_m[:model.nq])
        points = np.array([data.oMf[frame_id(model, f)].translation for f in frames])
        p, axes = free_axes(points, mode.contact_type)
        if axes.shape[0] == 0:
            continue
        rows = np.vstack([np.zeros((1, ds.shape[1])), ds])[:, seg.columns]
        after_states = seg.node.propagate(np.tile(x_m, (rows.shape[0], 1)), None, rows)
        L = np.array([axes @ momentum_about(model, data, x[:model.nq], x[model.nq:], p) for x in after_states])
        before = axes @ momentum_about(model, data, x_m[:model.nq], x_m[model.nq:], p)
        c = pin.centerOfMass(model, data, x_m[:model.nq])
        g = np.asarray(model.gravity.linear)
        gn = float(np.linalg.norm(g))
        height = float(abs((c - p) @ g) / gn) if gn > 0 else 0.0
        found.append(LineMomentum(seg.lo, frames, p, axes, before, L[0], ds, L[1:] - L[0],
                                  float(pin.computeTotalMass(model)), height, gn))
    return found


def line_momentum_records(problem, xs: np.ndarray, ds: np.ndarray) -> list[dict]:
    """:func:`injected_line_momentum` over ``ds`` as the report's JSON records, one per such impact: ``step``,
    ``frames``, ``momentum`` (about the line after the nominal impact, kg m²/s), ``largest_change`` and the d
    where it is (``at``), ``crossing_speed`` (ΔL / (m h), m/s) and ``capture_shift`` (m), the largest over ``ds``
    and the free axes."""
    records = []
    for lm in injected_line_momentum(problem, xs, ds):
        largest, at = lm.largest()
        records.append({"step": lm.step, "frames": list(lm.frames), "axes": lm.axes.tolist(),
                        "momentum": lm.nominal.tolist(), "largest_change": largest, "at": at.tolist(),
                        "crossing_speed": largest / (lm.mass * lm.height) if lm.height > 0 else float("inf"),
                        "capture_shift": float(np.max(np.abs(lm.capture_shift)))})
    return records
