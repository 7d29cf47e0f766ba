"""Contact forces along closed-loop rollouts: one array per set of rollouts, in world axes, every contact frame.

The frames are :func:`contact_frames`: every frame that is in contact at some node of the problem (the union of
the stance modes' ``contact_frames``), in the order they first appear along the horizon. :func:`forces_along`
gives, for rollouts xs (g, n+1, nx) and us (g, n, nu),

    F[i, k, j] = the linear force (N, world axes, z the normal of a level ground) that frame j exerts on the robot
                 at control node k of rollout i, from the mode's constraint dynamics (``contact_forces(x_k, u_k)``
                 of :class:`rh_ddp.legged.ContactDynamics`),

an array (g, n, frames, 3), with the mask ``in_contact`` (g, n, frames) of the entries that are a contact's force.
A "3d" contact stores its force row; a "6d" contact its force part (the first three of force and torque); a
planar (x, z) contact (fx, 0, fz). F is zero where the frame is not in contact at node k, at reset nodes (they
have no control), and from the first node of a rollout whose state, control or forces are not finite on: a
diverged rollout holds no forces after it diverged (its states are NaN from there on, so nothing is lost), and the
array never holds NaN.

:func:`frame_positions_along` gives the world positions of the same frames along the rollouts' states (from the
modes' Pinocchio model, ``framesForwardKinematics``): where :mod:`rh_ddp.viz.meshcat` draws each force's arrow.
"""

from __future__ import annotations

import numpy as np


def _stance_modes(problem):
    """(segment, mode) for each run of control nodes whose mode has contacts with forces."""
    for seg in problem.segments:
        mode = seg.node.dynamics if seg.node.has_control else None
        if getattr(mode, "contact_forces", None) is not None and getattr(mode, "contact_frames", ()):
            yield seg, mode


def contact_frames(problem) -> list[str]:
    """Every frame in contact at some node of ``problem``, in order of first appearance; [] without contacts."""
    return list(dict.fromkeys(f for _, mode in _stance_modes(problem) for f in mode.contact_frames))


def _linear_forces(mode, x, u) -> np.ndarray:
    """The mode's contact forces at (x, u) as (contacts, 3) linear forces in world axes."""
    f = np.asarray(mode.contact_forces(x, u), dtype=float)
    if mode.contact_type == "planar_xz":  # (fx, fz): the plane's y force is zero
        return np.stack([f[:, 0], np.zeros(len(f)), f[:, 1]], axis=1)
    return f[:, :3]  # "3d": the force; "6d": its force part


def _linear_forces_along(mode, xs: np.ndarray, us: np.ndarray) -> np.ndarray:
    """The mode's contact forces (g, L, contacts, 3) at the states xs (g, L, nx) and controls us (g, L, nu), as
    :func:`_linear_forces`, NaN where a node's state or control is not finite: one call over every node where the
    mode has ``contact_forces_along`` in world axes ("3d", "planar_xz": :class:`rh_ddp.legged.ContactDynamics`,
    compiled where its node serves), else node by node."""
    g, L = us.shape[:2]
    contacts = len(mode.contact_frames)
    along = getattr(mode, "contact_forces_along", None)
    if along is not None and mode.contact_type in ("3d", "planar_xz"):
        with np.errstate(all="ignore"):
            flat = np.asarray(along(xs.reshape(g * L, -1), us.reshape(g * L, -1)), dtype=float)
        if mode.contact_type == "planar_xz":
            f = flat.reshape(g, L, contacts, 2)
            return np.stack([f[..., 0], np.zeros_like(f[..., 0]), f[..., 1]], axis=-1)
        return flat.reshape(g, L, contacts, 3)
    out = np.full((g, L, contacts, 3), np.nan)
    finite = np.all(np.isfinite(xs), axis=2) & np.all(np.isfinite(us), axis=2)
    for i, k in zip(*np.nonzero(finite)):
        out[i, k] = _linear_forces(mode, xs[i, k], us[i, k])
    return out


def forces_along(problem, xs: np.ndarray, us: np.ndarray, frames=None) -> tuple[np.ndarray, np.ndarray]:
    """(F, in_contact): the contact forces (g, n, len(frames), 3) of rollouts xs (g, n+1, nx), us (g, n, nu) and
    the mask (g, n, len(frames)) of the entries that are a contact's force (module docstring). ``frames``: the
    frames' order (default :func:`contact_frames`); a frame of a mode missing from it is an error (KeyError).
    Each stance segment's forces over every rollout come from one call (:func:`_linear_forces_along`); a rollout's
    entries from its first node whose state, control or forces are not finite on are zero."""
    xs, us = np.asarray(xs, dtype=float), np.asarray(us, dtype=float)
    frames = contact_frames(problem) if frames is None else list(frames)
    column = {f: j for j, f in enumerate(frames)}
    g, n = us.shape[:2]
    forces = np.zeros((g, n, len(frames), 3))
    in_contact = np.zeros((g, n, len(frames)), dtype=bool)
    modes = [(seg, mode, [column[f] for f in mode.contact_frames]) for seg, mode in _stance_modes(problem)]
    bad = ~(np.all(np.isfinite(xs[:, :n]), axis=2) & np.all(np.isfinite(us), axis=2))  # (g, n)
    segment_forces = []
    for seg, mode, columns in modes:
        f = _linear_forces_along(mode, xs[:, seg.lo:seg.hi], us[:, seg.lo:seg.hi])
        bad[:, seg.lo:seg.hi] |= ~np.all(np.isfinite(f), axis=(2, 3))
        segment_forces.append((seg.lo, seg.hi, columns, f))
    end = np.where(bad.any(axis=1), np.argmax(bad, axis=1), n)  # each rollout's first node that is not finite
    for lo, hi, columns, f in segment_forces:
        keep = np.arange(lo, hi)[None, :] < end[:, None]  # (g, hi - lo)
        rows, ks = np.nonzero(keep)
        for j, c in enumerate(columns):
            forces[rows, lo + ks, c] = f[rows, ks, j]
            in_contact[rows, lo + ks, c] = True
    return forces, in_contact


def frame_positions_along(problem, xs: np.ndarray, frames) -> np.ndarray:
    """World positions (..., len(frames), 3) of ``frames`` at the states xs (..., nx), from the Pinocchio model of
    the problem's stance modes; NaN where a state is not finite."""
    from .legged import frame_positions

    model = next(mode.model for _, mode in _stance_modes(problem))
    nq = model.nq
    xs = np.asarray(xs, dtype=float)
    flat = xs.reshape(-1, xs.shape[-1])
    out = np.full((len(flat), len(frames), 3), np.nan)
    data = model.createData()
    for r, x in enumerate(flat):
        if np.all(np.isfinite(x[:nq])):
            out[r] = frame_positions(model, x[:nq], frames, data)
    return out.reshape(xs.shape[:-1] + (len(frames), 3))


def robot_weight(problem) -> float:
    """m g (N) of the problem's robot (:func:`rh_ddp.legged.robot_weight` of its stance modes' model)."""
    from .legged import robot_weight as weight_of

    return weight_of(next(mode.model for _, mode in _stance_modes(problem)))
