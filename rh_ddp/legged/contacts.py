"""Contacts: their types and rows, Pinocchio's rigid constraint models for them, their anchors, which point contacts
are redundant (their independent rows), the clause that names singular contacts in a report, and what the ground
can give a contact (:class:`ContactForceLimits`, the rows :func:`contact_cone_rows` of its friction pyramid)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pinocchio as pin

from ..errors import ProblemDefinitionError, ShapeError
from ..problem import as_finite_array
from .model import LOCAL, LWA, frame_id


_CONTACT_TYPES = {"3d": (pin.ContactType.CONTACT_3D, 3), "6d": (pin.ContactType.CONTACT_6D, 6)}
#: A planar robot's point contact: rows x and z of the 3-D point contact, world axes
#: (:mod:`rh_ddp.legged.point_rows`).
PLANAR_XZ = "planar_xz"
#: Every contact type the models accept, with the number of constraint rows per contact.
CONTACT_ROWS = {"3d": 3, "6d": 6, PLANAR_XZ: 2}
#: The world axes (x, z) a planar contact constrains.
XZ_AXES = [0, 2]
#: Default Baumgarte natural frequency ω_b (rad/s); with Δt = 0.01 the contact-error step 1 − ω_b Δt stays > 0.
BAUMGARTE_OMEGA = 20.0


def constraint_set(model, frames, contact_type, reference_frame, anchors, kp, kd):
    """Pinocchio rigid constraint models (and datas) for contacts at ``frames`` anchored at ``anchors`` (world SE3
    placements; identity where K_p = 0 makes them irrelevant)."""
    ctype, _ = _CONTACT_TYPES[contact_type]
    models = pin.StdVec_RigidConstraintModel()
    for j, name in enumerate(frames):
        frame = model.frames[frame_id(model, name)]
        anchor = pin.SE3.Identity() if anchors is None else anchors[j]
        cm = pin.RigidConstraintModel(ctype, model, frame.parentJoint, frame.placement, 0, anchor, reference_frame)
        cm.setBaumgarteCorrectorParameters(pin.BaumgarteCorrectorParameters(float(kp), float(kd)))
        cm.name = name
        models.append(cm)
    datas = pin.StdVec_RigidConstraintData()
    for cm in models:
        datas.append(cm.createData())
    return models, datas


def as_anchor(value, contact_type: str, name: str) -> pin.SE3:
    if contact_type == PLANAR_XZ:
        return _as_planar_anchor(value, name)
    if isinstance(value, pin.SE3):
        return value.copy()
    arr = np.asarray(value, dtype=float)
    if arr.shape == (3,) and contact_type == "3d":
        return pin.SE3(np.eye(3), as_finite_array(arr, (3,), name))
    if arr.shape == (4, 4):
        return pin.SE3(as_finite_array(arr, (4, 4), name))
    want = "a 3-vector or a pin.SE3" if contact_type == "3d" else "a pin.SE3 or a 4x4 homogeneous matrix"
    raise ShapeError(f"{name} must be {want}, got shape {arr.shape}.")


def _as_planar_anchor(value, name: str) -> np.ndarray:
    """The world (x, z) ground point of a planar contact from (x, z), a world point (x, y, z) or a placement."""
    if isinstance(value, pin.SE3):
        return value.translation[XZ_AXES].copy()
    arr = np.asarray(value, dtype=float)
    if arr.shape == (2,):
        return as_finite_array(arr, (2,), name)
    if arr.shape == (3,):
        return as_finite_array(arr, (3,), name)[XZ_AXES].copy()
    if arr.shape == (4, 4):
        return as_finite_array(arr, (4, 4), name)[:3, 3][XZ_AXES].copy()
    raise ShapeError(f"{name} must be an (x, z) point, a world point (x, y, z) or a pin.SE3, got shape {arr.shape}.")


def anchor_point(anchor, contact_type: str) -> np.ndarray:
    """A point contact's anchor (a placement, or a planar (x, z) point) as a world point (planar: at y = 0)."""
    if contact_type == PLANAR_XZ:
        return np.array([anchor[0], 0.0, anchor[1]])
    return anchor.translation.copy()


def contact_reference_frame(contact_type: str, given):
    """The axes of Pinocchio's contact models: ``given``, else LOCAL for 6-D contacts (whose derivatives Pinocchio
    4.1 gets right only there, see :class:`ContactDynamics`) and LOCAL_WORLD_ALIGNED for point contacts."""
    if given is not None:
        if given not in (LOCAL, LWA):
            raise ProblemDefinitionError(f"reference_frame must be pin.ReferenceFrame.LOCAL or LOCAL_WORLD_ALIGNED, "
                                         f"got {given!r}.")
        return given
    return LOCAL if contact_type == "6d" else LWA


#: A contact row whose component independent of the rows already kept is smaller than this (relative to the largest
#: Jacobian entry) is dropped as redundant. Near a configuration where a set of contacts loses rank (Solo8's feet
#: coplanar under a level base) the rigid-contact model is ill-conditioned whatever is done: this threshold trades a
#: violation of ~1e-7 |v| of the dropped row against KKT systems conditioned like 1/threshold².
RANK_TOL = 1e-7


def greedy_independent_rows(jacobians: Sequence[np.ndarray], axes: Sequence[int]) -> list[list[int]]:
    """Rows (per frame, among world ``axes``) of the (3, nv) point Jacobians to keep: independent, spanning the same
    row space. Taken greedily, z (the normal) of every frame first, then x, then y, so that what is dropped is a
    redundant tangential row where there is one."""
    nv = jacobians[0].shape[1] if len(jacobians) else 0
    scale = max([1.0] + [float(np.abs(J).max()) for J in jacobians])
    kept, basis = [[] for _ in jacobians], np.zeros((0, nv))
    for axis in sorted(axes, key=[2, 0, 1].index):
        for i, J in enumerate(jacobians):
            residual = J[axis] - basis.T @ (basis @ J[axis])
            norm = np.linalg.norm(residual)
            if norm > RANK_TOL * scale:
                basis = np.vstack([basis, residual / norm])
                kept[i].append(axis)
    return [sorted(r) for r in kept]


def independent_rows(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T A, T): rows spanning A's row space, independent, and the (rank, rows) map T to them; A itself and the
    identity where A's rows are independent. Where they are not (Solo8's four feet: rank 10 or 11 of 12), T is an
    orthonormal basis of A's column space, the rank the number of A's singular values above :data:`RANK_TOL` times
    its largest entry (at least 1): the tolerance and scale :func:`greedy_independent_rows` judges a row's
    independent part by. What depends on A's row space only (a projection, a constrained inverse inertia) is then computed on
    T A: a pseudo-inverse of A M⁻¹ Aᵀ itself keeps its rounding-level singular values (1e-15 of the largest on
    Solo8's landing) and returns directions of size 1/√1e-15 in place of zero."""
    if A.shape[0] == 0:
        return A, np.eye(0)
    U, s, _ = np.linalg.svd(A, full_matrices=False)
    rank = int(np.sum(s > RANK_TOL * max(1.0, float(np.abs(A).max()))))
    if rank == A.shape[0]:
        return A, np.eye(A.shape[0])
    T = U[:, :rank].T
    return T @ A, T


def least_energy_inverse(M: np.ndarray, A: np.ndarray) -> np.ndarray:
    """A⁺ = M⁻¹Aᵀ(A M⁻¹ Aᵀ)⁺ (nv, rows): the motion of least kinetic energy (mass matrix M) that moves the rows of
    the Jacobian A at given rates; A⁺A is the M-orthogonal projection onto the motions A sees. Of A's own rank
    (:func:`independent_rows`) where its rows are dependent."""
    A_r, T = independent_rows(A)
    MiArt = np.linalg.solve(M, A_r.T)
    inverse = MiArt @ np.linalg.pinv(A_r @ MiArt)
    return inverse if A_r is A else inverse @ T


def _generic_configuration(model: pin.Model) -> np.ndarray:
    """A fixed pseudo-random configuration, away from the special postures (straight legs, zero angles, a level
    base) at which a set of contacts can lose rank by accident: ranks taken there are the robot's structural ones."""
    rng = np.random.default_rng(20240611)
    return pin.integrate(model, pin.neutral(model), 0.5 * rng.standard_normal(model.nv))


def point_contacts_redundant(model: pin.Model, frames: Sequence[str], axes: Sequence[int]) -> bool:
    """Whether point contacts at ``frames`` (constraining world ``axes``) have a rank-deficient stacked Jacobian at
    a generic configuration (structurally: legs that cannot move sideways, contacts on the same body...)."""
    data = model.createData()
    pin.computeJointJacobians(model, data, _generic_configuration(model))
    pin.updateFramePlacements(model, data)
    jacobians = [pin.getFrameJacobian(model, data, frame_id(model, f), LWA)[:3] for f in frames]
    return any(len(r) < len(axes) for r in greedy_independent_rows(jacobians, axes))


def check_flat_contact_rank(model: pin.Model, frames: Sequence[str]) -> None:
    """6-D contacts must be independent: ProblemDefinitionError naming the rank otherwise (a redundant set of flat
    contacts, e.g. a quadruped on four flat feet, 24 rows for nv = 18, makes Pinocchio's 6-D contact systems
    singular)."""
    if not frames:
        return
    data = model.createData()
    pin.computeJointJacobians(model, data, _generic_configuration(model))
    pin.updateFramePlacements(model, data)
    J = np.vstack([pin.getFrameJacobian(model, data, frame_id(model, f), LOCAL) for f in frames])
    s = np.linalg.svd(J, compute_uv=False)
    rank = int(np.sum(s > RANK_TOL * max(1.0, float(s[0]))))
    if rank < J.shape[0]:
        raise ProblemDefinitionError(
            f"the 6-D contacts {list(frames)} are redundant for this robot (their {J.shape[0]} constraint rows have "
            f"rank {rank}: its joints cannot move the frames' six coordinates independently); use contact type "
            f"'3d' (point contacts, whose redundant rows are dropped) or fewer flat contacts.")


def singular_contacts_clause(model: pin.Model, frames: Sequence[str], contact_type: str, q) -> str | None:
    """For a report of a model that returned NaN at configuration q: a clause naming the contacts if their stacked
    Jacobian is rank-deficient there (planar and point contacts count their independent world rows, which is what
    their models solve with), else None."""
    if not frames:
        return None
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    if contact_type == "6d":
        J = np.vstack([pin.getFrameJacobian(model, data, frame_id(model, f), LOCAL) for f in frames])
        s = np.linalg.svd(J, compute_uv=False)
        rank, rows = int(np.sum(s > RANK_TOL * max(1.0, float(s[0])))), J.shape[0]
    else:
        axes = list(XZ_AXES) if contact_type == PLANAR_XZ else [0, 1, 2]
        full = [pin.getFrameJacobian(model, data, frame_id(model, f), LWA)[:3] for f in frames]
        rank, rows = sum(len(r) for r in greedy_independent_rows(full, axes)), len(axes) * len(frames)
    if rank == rows:
        return None
    return (f"the contacts {list(frames)} are singular there (their {rows} constraint rows have rank {rank}): check "
            f"the contact frames, or a leg stretched straight at x")


@dataclass(frozen=True)
class ContactForceLimits:
    """What the ground can give: each contact's normal force at least ``min_normal_force`` (N) and its tangential
    force within the friction cone |f_t| ≤ μ f_n, μ = ``friction``."""

    friction: float = 0.7
    min_normal_force: float = 0.0


def contact_cone_rows(contact_type: str, limits: ContactForceLimits,
                      apex: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    r"""(C, c) with g = C f + c ≥ 0 the limits on one contact's force f (its rows as
    :meth:`ContactDynamics.contact_force_derivatives` gives them): f_n − f_min ≥ 0 and the friction pyramid
    μ' (f_n − a) ± f_t,i ≥ 0, its apex at the normal force a = ``apex`` (0: the cone's own). In 3-D (and on a flat
    6-D sole, its force part) the pyramid's four faces are inscribed in the cone, μ' = μ/√2, so that meeting them
    meets |f_t| ≤ μ f_n; in the plane f_t is one component, μ' = μ."""
    mu, f_min, a = float(limits.friction), float(limits.min_normal_force), float(apex)
    if contact_type == PLANAR_XZ:  # (f_x, f_z)
        C = np.array([[0.0, 1.0], [-1.0, mu], [1.0, mu]])
        return C, np.array([-f_min, -mu * a, -mu * a])
    m = mu / math.sqrt(2.0)
    C = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, m], [1.0, 0.0, m], [0.0, -1.0, m], [0.0, 1.0, m]])
    if contact_type == "6d":  # the torque part is free (no centre-of-pressure limits)
        C = np.hstack([C, np.zeros((5, 3))])
    return C, np.array([-f_min, -m * a, -m * a, -m * a, -m * a])
