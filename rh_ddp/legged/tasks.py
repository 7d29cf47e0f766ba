"""What the robot modules (``robots/``) and the configs (:mod:`rh_ddp.config`) share to set a task up: the joint-PD
warm start (:func:`pd_warm_start`) with gains the Euler step holds (:func:`stable_pd_gains`), zero-torque motions
(:func:`zero_torque_motion`, :func:`lift_to_touchdown`) and the inverse kinematics that lifts swing feet
(:func:`raise_frames`)."""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
import pinocchio as pin

from ..problem import DynamicsModel, HybridProblem
from .contacts import PLANAR_XZ, XZ_AXES, independent_rows
from .dynamics import ContactDynamics
from .model import LWA, actuation_matrix, as_pin_model, frame_id, frame_positions, has_free_flyer
from .statics import static_torques


#: ``gains = "auto"`` of :func:`pd_warm_start`: each actuated joint a damped oscillator about the reference, of this
#: natural frequency (rad/s) and damping ratio on its own inertia in each mode (:func:`inertia_scaled_gains`).
#: On Solo12's stance (joint inertias 0.007-0.03 kg m^2) these are about the (10, 0.3) its configs give.
AUTO_PD_FREQUENCY = 25.0
AUTO_PD_DAMPING = 0.375


def pd_warm_start(model: pin.Model, actuation, q_ref, u_ref, gains="auto") -> Callable[[HybridProblem], np.ndarray]:
    """warm_start(problem) -> controls (n, nu) of a nominal (d = 0) rollout: zero before the first impact, then
    a feed-forward plus a PD on the actuated coordinates towards q_ref, u = u_ff + K_p Bᵀ(q_ref ⊖ q) − K_d Bᵀv (the
    joint error taken on the manifold and projected on the actuated coordinates by Bᵀ).

    ``gains`` = (k_p, k_d): those gains on every joint, about u_ff = u_ref in every mode. ``gains`` = "auto" (the
    default): in each mode, u_ff is the torque that holds q_ref at rest on that mode's contacts
    (:func:`rh_ddp.legged.statics.static_torques`; u_ref in a mode without contacts), so that one stance leg
    carries the whole robot where it stands alone, and the gains are :func:`inertia_scaled_gains`, the same
    oscillator on a 2 kg quadruped's joints as on a 50 kg biped's. Either way the gains are capped per joint and
    mode where the Euler step could not hold them (:func:`stable_pd_gains`: a foot that lifts off swings a light
    leg, on which a stance leg's damping diverges), and the controls clipped to each node's control bounds (the
    torque limits), as the solver's rollout clips them. A rollout that goes non-finite keeps the controls so far
    (the solver's rollout then reports where)."""
    model = as_pin_model(model)
    B = actuation_matrix(model, actuation)
    q_ref, u_ref = np.asarray(q_ref, dtype=float), np.asarray(u_ref, dtype=float)
    auto = isinstance(gains, str)
    mode_pd_gains(None, None, B, gains)  # checks the form of gains

    def mode_law(mode, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u_ff, k_p, k_d) of ``mode``, from its first state's configuration q."""
        u_ff = (static_torques(model, q_ref, mode.contact_frames, actuation, mode.contact_type)
                if auto and mode.contact_frames else u_ref)
        return (u_ff,) + mode_pd_gains(mode, q, B, gains)

    def warm_start(problem: HybridProblem) -> np.ndarray:
        nq = model.nq
        us = np.zeros((problem.horizon, problem.nu))
        x, after_impact, mode_laws = problem.x0, False, {}
        for k, node in enumerate(problem.nodes):
            if not np.all(np.isfinite(x)):
                break
            if not node.has_control:
                x = node.reset.apply(x, np.zeros(node.reset.nd))
                after_impact = True
                continue
            if after_impact:
                q, v = x[:nq], x[nq:]
                if id(node) not in mode_laws:  # each mode's law at its first state
                    mode_laws[id(node)] = mode_law(node.dynamics, q)
                u_ff, kp_j, kd_j = mode_laws[id(node)]
                us[k] = u_ff + kp_j * (B.T @ pin.difference(model, q, q_ref)) - kd_j * (B.T @ v)
                if node.control_bounds is not None:
                    us[k] = np.clip(us[k], *node.control_bounds.for_nu(problem.nu, f"node {k}"))
            x = node.dynamics.step(x, us[k])
        return us

    return warm_start


def mode_pd_gains(mode: "ContactDynamics", q, B: np.ndarray, gains) -> tuple[np.ndarray, np.ndarray]:
    """(k_p, k_d) (nu,) of :func:`pd_warm_start`'s PD in ``mode`` at q: ``gains`` (k_p, k_d) on every joint, or
    "auto" (:func:`inertia_scaled_gains`), capped where the mode's Euler step could not hold them
    (:func:`stable_pd_gains`). With mode None, only checks the form of ``gains``."""
    if isinstance(gains, str):
        if gains != "auto":
            raise ValueError(f"gains must be (kp, kd) or 'auto', got {gains!r}")
        return None if mode is None else stable_pd_gains(mode, q, B, *inertia_scaled_gains(mode, q, B))
    kp, kd = (float(g) for g in gains)
    return None if mode is None else stable_pd_gains(mode, q, B, kp, kd)


def joint_inverse_inertia(mode: "ContactDynamics", q, B: np.ndarray) -> np.ndarray:
    """W = Bᵀ M_c⁻¹ B (nu, nu), the actuated joints' inverse inertia at q under the mode's contacts, with
    M_c⁻¹ = M⁻¹ − M⁻¹Jᵀ(JM⁻¹Jᵀ)⁺JM⁻¹: a torque on a stance leg moves the body, on a swing leg only that leg."""
    model = mode.model
    data = model.createData()
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    Minv = np.linalg.inv(M)
    if mode.contact_frames:
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        rows = {"3d": [0, 1, 2], "6d": list(range(6)), PLANAR_XZ: XZ_AXES}[mode.contact_type]
        J = np.vstack([pin.getFrameJacobian(model, data, frame_id(model, f), LWA)[rows] for f in mode.contact_frames])
        J = independent_rows(J)[0]          # Solo8's feet: dependent rows (legs that cannot move sideways)
        MJ = Minv @ J.T
        Minv = Minv - MJ @ np.linalg.pinv(J @ MJ) @ MJ.T
    W = B.T @ Minv @ B
    return 0.5 * (W + W.T)


def inertia_scaled_gains(mode: "ContactDynamics", q, B: np.ndarray, frequency: float = AUTO_PD_FREQUENCY,
                         damping_ratio: float = AUTO_PD_DAMPING) -> tuple[np.ndarray, np.ndarray]:
    """(k_p, k_d) (nu,) per actuated joint: k_p,j = ω² m_j and k_d,j = 2 ζ ω m_j, with m_j = 1 / W_jj the joint's
    own inertia at q under the mode's contacts (:func:`joint_inverse_inertia`): alone, each joint would ring at ω
    with damping ratio ζ about its reference. Their ratio k_p / k_d = ω / (2ζ) is the same on every joint, as
    :func:`stable_pd_gains` needs."""
    m = 1.0 / np.maximum(np.diag(joint_inverse_inertia(mode, q, B)), 1e-300)
    return frequency ** 2 * m, 2.0 * damping_ratio * frequency * m


def stable_pd_gains(mode: "ContactDynamics", q, B: np.ndarray, kp, kd) -> tuple[np.ndarray, np.ndarray]:
    r"""Per actuated joint, PD gains (k_p,j, k_d,j) that the Euler step of ``mode`` holds at q; ``kp``, ``kd`` are
    numbers, or (nu,) arrays with the same ratio k_p,j / k_d,j on every joint.

    Under the mode's contacts the joints' inverse inertia is W = Bᵀ M_c⁻¹ B (:func:`joint_inverse_inertia`), and
    the step maps the joint errors and velocities by
    v⁺ = v − Δt W (K_p e + K_d v) and e⁺ = e + Δt v (explicit) or e + Δt v⁺ (semi-implicit). With K_p = c K_d it
    decouples along the eigenvectors of W K_d (real, ≥ 0): for an eigenvalue μ, a = Δt μ and b = c Δt a, and
    the characteristic polynomial is z² − (2 − a) z + 1 − a + b (explicit), stable (Jury) for 0 < b < a < 2 + b/2,
    or z² − (2 − a − b) z + 1 − a (semi-implicit), stable for 0 < a < 2 and 0 < b < 4 − 2a. The given gains are
    kept (exactly) when they are stable with a margin: explicit a ≤ 1.9 + b/2 and c Δt ≤ 1/2; semi-implicit a ≤ 1.9
    and b ≤ 0.95 (4 − 2a). Otherwise each k_d,j is capped at 1/(Δt W_jj) (a light swing leg's own inertia), all
    are then scaled so that the largest a is at most 1, and k_p,j = c k_d,j with c = min(k_p/k_d, 1/(2Δt)): then
    b ≤ a/2 ≤ 1/2, stable under both steps. Without damping (k_d = 0) no stiffness is stable under explicit Euler
    (and only marginally under the semi-implicit step), and the gains are returned as given."""
    nu = B.shape[1]
    kp, kd = np.broadcast_to(np.asarray(kp, dtype=float), (nu,)), np.broadcast_to(np.asarray(kd, dtype=float), (nu,))
    given = kp.copy(), kd.copy()
    if not np.all(kd > 0):
        return given
    W = joint_inverse_inertia(mode, q, B)
    dt, c = mode.dt, float(kp[0] / kd[0])
    root = np.sqrt(kd)
    a = dt * float(np.linalg.eigvalsh(root[:, None] * W * root[None]).max())
    b = c * dt * a
    if getattr(mode, "integrator", "euler") == "semi_implicit":
        if a <= 1.9 and b <= 0.95 * (4.0 - 2.0 * a):
            return given
    elif c * dt <= 0.5 and a <= 1.9 + 0.5 * b:
        return given
    kd_j = np.minimum(kd, 1.0 / np.maximum(dt * np.diag(W), 1e-300))
    root = np.sqrt(kd_j)
    a = dt * float(np.linalg.eigvalsh(root[:, None] * W * root[None]).max())
    if a > 1.0:
        kd_j = kd_j / a
    return min(c, 0.5 / dt) * kd_j, kd_j


def zero_torque_motion(mode: DynamicsModel, x0, steps: int) -> tuple[np.ndarray, int | None]:
    """(x_steps, None), the zero-torque motion from x0 in ``mode``; or (the last state, k) if the state goes
    non-finite at step k (1-based), where the motion stops."""
    x, u = np.asarray(x0, dtype=float), np.zeros(mode.nu)
    with np.errstate(all="ignore"):
        for k in range(steps):
            x = mode.step(x, u)
            if not np.all(np.isfinite(x)):
                return x, k + 1
    return x, None


def lift_to_touchdown(model: pin.Model, x0, frames: Sequence[str], steps: int, ground_height: float = 0.0,
                      **mode_options) -> tuple[np.ndarray, int | None]:
    """(x0 with its free-flyer base raised so that the zero-torque flight from it brings the mean height of
    ``frames`` to ``ground_height`` exactly at step ``steps``, None); the flight is invariant to a vertical
    translation, so one flight gives the lift. (x0, k) if the flight goes non-finite at step k. ``mode_options``:
    those of :class:`ContactDynamics` (dt, actuation, baumgarte_omega, contact_type)."""
    model = as_pin_model(model)
    flight = ContactDynamics(model, (), anchors=None, **mode_options)
    x, failed = zero_torque_motion(flight, x0, steps)
    lifted = np.array(x0, dtype=float)
    if failed is None:
        lifted[2] += ground_height - frame_positions(model, x[:model.nq], frames)[:, 2].mean()
    return lifted, failed


def raise_frames(model: pin.Model, q, frames: Sequence[str], fixed_frames: Sequence[str], height: float,
                 contact_type: str = "3d", iterations: int = 50, damping: float = 1e-10,
                 tol: float = 1e-10) -> tuple[np.ndarray, str | None]:
    """(q with each frame of ``frames`` at z = ``height`` and its x, y (and, for 6-D contacts, its orientation)
    where they were, None): inverse kinematics by damped Gauss–Newton on the joints that move ``frames`` but move
    no frame of ``fixed_frames`` and are not a free-flyer root, so the base and the fixed frames stay exactly
    where they are. A leg with fewer such joints than the rows of its frame's task (Solo8's two joints against
    x, y, z) is asked for its height alone. (q as reached, the reason in a few words) when the heights are not
    reached to 1e-7 m, or a joint leaves its URDF limits.

    Gauss–Newton: δq = −Jᵀ(J Jᵀ + λI)⁻¹ e on the selected joints' columns of the frames' Jacobians (world-aligned,
    at the frames), stepped on the manifold by ``pin.integrate``."""
    model = as_pin_model(model)
    q = np.array(q, dtype=float)
    data = model.createData()
    if not frames:
        return q, None
    ids = [frame_id(model, f) for f in frames]
    fixed_joints = set()
    for f in fixed_frames:
        fixed_joints |= set(model.supports[model.frames[frame_id(model, f)].parentJoint])
    root = 1 if has_free_flyer(model) else None
    pin.framesForwardKinematics(model, data, q)
    targets, columns, rows = [], [], []
    for name, fid in zip(frames, ids):
        joints = [j for j in model.supports[model.frames[fid].parentJoint]
                  if j != 0 and j != root and j not in fixed_joints]
        cols = [i for j in joints for i in range(model.joints[j].idx_v, model.joints[j].idx_v + model.joints[j].nv)]
        if not cols:
            return q, f"no joint moves {name!r} without moving the base or a frame of the stance"
        task = {"6d": [0, 1, 2, 3, 4, 5], "planar_xz": [0, 2]}.get(contact_type, [0, 1, 2])
        rows.append(task if len(cols) >= len(task) else [2])
        placement = data.oMf[fid].copy()
        placement.translation[2] = height
        targets.append(placement)
        columns.extend(cols)
    columns = sorted(set(columns))

    def errors():
        pin.framesForwardKinematics(model, data, q)
        out = []
        for fid, target, task in zip(ids, targets, rows):
            now = data.oMf[fid]
            e = np.concatenate([now.translation - target.translation,
                                pin.log3(now.rotation @ target.rotation.T)])  # world-aligned, as the Jacobian
            out.append(e[task])
        return out

    for _ in range(iterations):
        e = errors()
        if max(float(np.abs(r).max()) for r in e) < tol:
            break
        pin.computeJointJacobians(model, data, q)
        J = np.vstack([pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[task][:, columns]
                       for fid, task in zip(ids, rows)])
        e = np.concatenate(e)
        step = np.zeros(model.nv)
        step[columns] = -J.T @ np.linalg.solve(J @ J.T + damping * np.eye(len(e)), e)
        q = pin.integrate(model, q, step)
        if not np.all(np.isfinite(q)):
            return q, "the inverse kinematics diverged"
    pin.framesForwardKinematics(model, data, q)
    reached = [data.oMf[fid].translation[2] for fid in ids]
    worst = int(np.argmax(np.abs(np.array(reached) - height)))
    if abs(reached[worst] - height) > 1e-7:
        return q, (f"{frames[worst]!r} gets no higher than z = {reached[worst]:.4g} m (the leg's joints cannot "
                   f"reach z = {height:.4g} m)")
    for j in range(1, model.njoints):
        joint = model.joints[j]
        if joint.nq != joint.nv or joint.idx_v not in columns:
            continue
        lo, hi = model.lowerPositionLimit[joint.idx_q], model.upperPositionLimit[joint.idx_q]
        value = q[joint.idx_q]
        if (np.isfinite(lo) and value < lo - 1e-9) or (np.isfinite(hi) and value > hi + 1e-9):
            return q, f"joint {model.names[j]!r} would leave its limits [{lo:.4g}, {hi:.4g}] (at {value:.4g})"
    return q, None
