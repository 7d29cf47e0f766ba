r"""Feedback that does not act on motions the plan's contacts forbid: the stance gains' velocity part projected off the
stance contacts' velocity, the default of every plan (``[solver] feedback``, :func:`rh_ddp.plan.executable`).

In a stance mode the plan's contacts are rigid (Baumgarte-stabilised): from a post-impact state its rollouts never
move a foot in contact, so the part of a gain K_k that acts on a stance foot's velocity is never exercised by any
rollout the solver or the verification makes, and nothing bounds it. A robot's feet and a simulator's soft contacts
do move (MuJoCo's feet keep sinking into the ground for a few milliseconds after the touchdown, and bounce), and
that part of the gain then acts: on the zoo's ANYmal landing RH-DDP's stance law answered a stance foot's velocity
with hundreds of N·m per m/s, pulled the hind feet off MuJoCo's ground and fell at every d, while the same plan with
that part removed lands everywhere (docs/mujoco.md).

At a stance node k with joint-space mass matrix M at x̄_k, for a Jacobian A let A⁺ = M⁻¹Aᵀ(A M⁻¹ Aᵀ)⁺ (the motion
of least kinetic energy that moves A's rows at a given rate, :func:`rh_ddp.legged.contacts.least_energy_inverse`,
of A's own rank where its rows are dependent):

- J, the rows the mode constrains (linear world-aligned rows of a point contact, the x and z rows of a planar one,
  all six local rows of a flat one); P = J⁺ J is the projection a plastic impact removes (v⁺ = (I − P) v⁻);
- J_p, the contact *points'* linear rows (a flat sole's three local linear rows, not its rotation): δq ↦ J_p δq is,
  to first order, how far a configuration error δq = q ⊖ q̄ (the plan's tangent-space difference) moves the contact
  points off where the plan holds them (a foot sunk into a soft ground, or slipped);
- :func:`contact_velocity_gains`: per stance node ‖K_v J⁺‖₂ (N·m per m/s of contact velocity), ‖K_q J_p⁺‖₂ (N·m
  per m of contact-point displacement), and ‖K_v N‖₂ (N·m per unit of a velocity the contacts allow, N an
  orthonormal basis of J's null space);
- :func:`without_contact_velocity_feedback`: the policy with K_v replaced by K_v (I − P) at every stance node: the
  law fed the measured velocity with the contacts' part removed, as the plan's own impact would leave it. On the
  velocities the contacts allow (J's null space) the law is the solver's; P is a projection, so doing it twice
  changes nothing. :func:`contact_consistent` does it to a solve's result. The plan's own rollouts hardly move a
  stance foot, so there the law changes little; a disturbance that moves one (a post-impact velocity scaled with
  the feet on the ground) is where it changes, and the verification over D judges the policy as stored.

Only the velocity part. The position part's answer to a contact point's displacement is never exercised by the
plan's rollouts either, but it is also the law's answer to a ground higher or lower than planned (the feet then
touch down off the plan's contact points, and the base must still come to its target height): projected off too,
it took RH-DDP's ANYmal landing in MuJoCo from the costliest of the two methods to within a few per cent of HS-DDP
on the plan's ground, and made both far costlier on a ground raised or lowered by 2 cm (and a flat sole's
orientation projected too cost TALOS's landing far more: a sole that tilts is rolling about its edge, which its
ankles must answer). ``python -m benchmarks.mujoco_mechanism`` measures it; docs/mujoco.md has the numbers.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
from scipy.linalg import null_space

from ..constraints import AugmentedLagrangian
from ..rollout import Policy, evaluate, hold_finite
from .contacts import least_energy_inverse
from .model import LWA


def stance_nodes(problem):
    """(k, contact frames, contact type) of every stage node whose mode holds contacts."""
    for seg in problem.segments:
        if not seg.node.has_control:
            continue
        frames = list(getattr(seg.node.dynamics, "contact_frames", ()))
        if frames:
            for k in range(seg.lo, seg.hi):
                yield k, frames, getattr(seg.node.dynamics, "contact_type", "3d")


def contact_jacobian(model: pin.Model, data: pin.Data, q: np.ndarray, frames, contact_type: str) -> np.ndarray:
    """The rows of the frames' Jacobians a mode of ``contact_type`` constrains, stacked."""
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    rows = []
    for f in frames:
        fid = model.getFrameId(f)
        if contact_type == "6d":
            rows.append(pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL))
        else:
            J = pin.getFrameJacobian(model, data, fid, LWA)[:3]
            rows.append(J[[0, 2]] if contact_type == "planar_xz" else J)
    return np.vstack(rows)


def contact_point_rows(J: np.ndarray, contact_type: str) -> np.ndarray:
    """The rows of a stacked :func:`contact_jacobian` that move the contact points: all of them for point contacts,
    the three linear (local) rows of each flat contact's six."""
    if contact_type != "6d":
        return J
    return np.vstack([J[i:i + 3] for i in range(0, J.shape[0], 6)])


def _mass_matrix(model: pin.Model, data: pin.Data, q: np.ndarray) -> np.ndarray:
    M = pin.crba(model, data, q)
    return np.triu(M) + np.triu(M, 1).T


def contact_velocity_maps(model: pin.Model, q: np.ndarray, frames, contact_type: str):
    """(J⁺ (nv, rows), N (nv, nv − rank), P (nv, nv)) at configuration q (module docstring)."""
    data = model.createData()
    M = _mass_matrix(model, data, q)
    J = contact_jacobian(model, data, q, frames, contact_type)
    J_plus = least_energy_inverse(M, J)
    return J_plus, null_space(J), J_plus @ J


def contact_position_maps(model: pin.Model, q: np.ndarray, frames, contact_type: str):
    """(J_p⁺ (nv, rows), P_p = J_p⁺ J_p (nv, nv)) at configuration q: the least-energy configuration change that
    moves the contact points, and the projection of a configuration error onto it (module docstring)."""
    data = model.createData()
    M = _mass_matrix(model, data, q)
    J_p = contact_point_rows(contact_jacobian(model, data, q, frames, contact_type), contact_type)
    J_p_plus = least_energy_inverse(M, J_p)
    return J_p_plus, J_p_plus @ J_p


def _leaves(policy):
    """[(xs (n+1, nx), Ks (n, nu, ndx))] of a policy: one for a trajectory with gains, one per leaf of an adaptive
    policy (views: writing into a leaf's Ks writes into the policy's)."""
    xs, Ks = np.asarray(policy.xs), np.asarray(policy.Ks)
    return [(xs, Ks)] if Ks.ndim == 3 else [(xs[i], Ks[i]) for i in range(Ks.shape[0])]


def contact_velocity_gains(problem, policy) -> dict:
    """Per stance node k (over the leaves of an adaptive policy, the largest): ``steps`` (s,), ``on_contacts`` (s,)
    ‖K_v J⁺‖₂, ``on_positions`` (s,) ‖K_q J_p⁺‖₂ and ``on_motion`` (s,) ‖K_v N‖₂ (module docstring)."""
    model, nq, nv = problem.state.model, problem.state.nq, problem.state.nv
    nodes = list(stance_nodes(problem))
    on_contacts, on_positions, on_motion = (np.zeros(len(nodes)) for _ in range(3))
    for xs, Ks in _leaves(policy):
        for i, (k, frames, kind) in enumerate(nodes):
            J_plus, N, _ = contact_velocity_maps(model, xs[k][:nq], frames, kind)
            J_p_plus, _ = contact_position_maps(model, xs[k][:nq], frames, kind)
            Kq, Kv = Ks[k][:, :nv], Ks[k][:, nv:]
            on_contacts[i] = max(on_contacts[i], np.linalg.norm(Kv @ J_plus, 2))
            on_positions[i] = max(on_positions[i], np.linalg.norm(Kq @ J_p_plus, 2))
            on_motion[i] = max(on_motion[i], np.linalg.norm(Kv @ N, 2) if N.size else 0.0)
    return {"steps": np.array([k for k, _, _ in nodes], dtype=int), "on_contacts": on_contacts,
            "on_positions": on_positions, "on_motion": on_motion}


def off_contact_velocity(model: pin.Model, q: np.ndarray, K: np.ndarray, frames, contact_type: str) -> np.ndarray:
    """The gain K (nu, 2 nv) with its velocity part K_v replaced by K_v (I − P), P = J⁺J at configuration q
    (module docstring): the rule every stance node's gains get."""
    nv = model.nv
    _, _, P = contact_velocity_maps(model, q, frames, contact_type)
    out = np.array(K, dtype=float, copy=True)
    out[:, nv:] = out[:, nv:] @ (np.eye(nv) - P)
    return out


def without_contact_velocity_feedback(problem, policy):
    """A copy of ``policy`` with K_v (I − P) for K_v at every stance node (module docstring)."""
    model, nq = problem.state.model, problem.state.nq
    out = dataclasses.replace(policy, Ks=np.array(policy.Ks, dtype=float, copy=True))
    for xs, Ks in _leaves(out):
        for k, frames, kind in stance_nodes(problem):
            Ks[k] = off_contact_velocity(model, xs[k][:nq], Ks[k], frames, kind)
    return out


def contact_consistent(problem, result):
    """``result`` (a :class:`rh_ddp.solver.SolveResult`, solved on ``problem``) with every policy it holds, its gains
    ``Ks`` and its adaptive policy's, given :func:`without_contact_velocity_feedback`, and its closed-loop fields
    those of the new policy (:func:`closed_loop_fields`); the same result when ``problem`` has no stance node."""
    if not any(True for _ in stance_nodes(problem)):
        return result
    trajectory = without_contact_velocity_feedback(problem, Policy(result.xs, result.us, result.Ks))
    adaptive = None if result.adaptive_policy is None else \
        without_contact_velocity_feedback(problem, result.adaptive_policy)
    return closed_loop_fields(problem, dataclasses.replace(result, Ks=trajectory.Ks, adaptive_policy=adaptive))


def closed_loop_fields(problem, result):
    """``result`` with the fields a solver computes from its policy's closed loop at its vertices on ``problem``
    (``vertex_costs``, ``vertex_xs``, ``worst_cost``, ``worst_vertex``, ``constraint_violation``) computed again for
    the policy it now holds: a result whose gains were changed after the solve reports what the stored policy does
    (the references xs, us, which define it, are kept)."""
    deltas = result.vertex_x0_deltas  # (an initial-state box: each row from its own start, x0 ⊕ δ)
    ev = evaluate(problem, result.policy, result.vertices, deltas)
    costs = np.asarray(ev.costs, dtype=float)
    worst = int(np.argmax(np.where(np.isnan(costs), np.inf, costs)))
    held, _ = hold_finite(ev.xs, ev.us)
    own = held if deltas is None else held[np.all(deltas == 0.0, axis=1)]  # the constraints: on the δ = 0 rows
    violation = AugmentedLagrangian(problem).violation(own) if problem.constraints else 0.0
    return dataclasses.replace(result, vertex_costs=costs, vertex_xs=held, worst_cost=float(costs[worst]),
                               worst_vertex=worst, constraint_violation=float(violation))
