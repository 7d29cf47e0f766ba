r"""The two-link walker derived by hand: the independent reference the product's walker is checked against.

:mod:`rh_ddp.robots.two_link_walker` builds the walker on the general :mod:`rh_ddp.legged` models
(``contact_type="planar_xz"``). This module is the hand-written derivation it replaced (the stance KKT system, the
swing-foot impact, the relabelling and the paper's disturbance map, each with its analytic Jacobians from
Pinocchio's derivatives by the implicit-function theorem), kept under ``tests/`` as a second, independent
implementation: ``tests/test_walker_model.py`` checks it against finite differences and Pinocchio's own
constraint and impulse dynamics, ``tests/test_legged_planar.py`` checks that the product equals it (1e-12).
Only the models are its own; the task (x0, horizon, D, weights) is the product's.

Stance dynamics (the continuous mode, eq. (1a))
-----------------------------------------------
The stance foot is a bilateral point contact with 2 components (x and z of its world position p_st(q); the
model has no motion along y). With the contact Jacobian J = ∂p_st/∂q (x–z rows of the LOCAL_WORLD_ALIGNED frame
Jacobian), the KKT system of the paper is

.. math::

    M(q)\,\ddot q - J^\top \lambda = B u - h(q, v), \qquad
    J \ddot q = -\dot J v - K_d\, J v - K_p\, (p_{st}(q) - a)

with h the nonlinear effects (Coriolis, centrifugal, gravity), λ the ground force on the foot (world axes), and a
Baumgarte stabilisation on the right: the contact point's acceleration is asked to be
:math:`-K_d \dot e - K_p e` for the position error :math:`e = p_{st} - a` from the foot's anchor point a on the
ground, with :math:`K_p = ω_b^2`, :math:`K_d = 2 ω_b` (critically damped), ω_b = 20 rad/s by default.

Why Baumgarte with a *position* term: explicit Euler moves the foot by :math:`\tfrac12 Δt^2 v^\top (∂^2 p/∂q^2) v`
every step even when the foot velocity J v is held at zero (the centripetal term of the rotation about the
foot, :math:`\tfrac12 Δt^2 l θ̇_1^2` ≈ 1.8e-5 m per step at θ̇1 = 2 rad/s), which adds up to millimetres over a
1.5 s horizon. A velocity term alone cannot see that error; the position term pulls it back, leaving a steady
offset of about K_d b / K_p = 2 b / ω_b for the drift rate b = Δt l θ̇1² / 2, i.e. Δt l θ̇1² / ω_b: 0.6 mm at
θ̇1 = 2 rad/s, 0.1 mm at 0.8 rad/s (the test's 1.5 s stance: 0.09 mm, against 0.65 mm without Baumgarte).
Discretised with Δt = 0.003 s the error dynamics stay near critically damped (both eigenvalues of the Euler
step ≈ 1 − ω_b Δt = 0.94); much stiffer gains would make f_x stiff for no gain in accuracy that matters here.
The anchor a is a parameter of the mode (the planted foot's ground point), like the second placement of a
Pinocchio anchor constraint; :func:`stance_mode_for` builds the mode whose anchor is the current stance foot.

Time discretisation, explicit Euler as in the paper, Δt = 0.003 s:

.. math:: q_{k+1} = q_k + Δt\, v_k, \qquad v_{k+1} = v_k + Δt\, \ddot q(q_k, v_k, u_k).

Explicit (rather than semi-implicit) Euler because then q_{k+1} does not depend on u_k: the configuration at the
time-triggered impact (m = 1) is fixed by x0 alone, so the swing foot touches the ground there whatever the
solver does with u_0 (with semi-implicit Euler it would not, by O(Δt²)).

Derivatives, analytic, by the implicit-function theorem on the KKT residuals
:math:`R_1 = \mathrm{RNEA}(q, v, \ddot q) - J^\top λ - B u` and
:math:`R_2 = a_{st}(q, v, \ddot q) + K_d J v + K_p (p_{st} - a)`, where a_st is the foot's classical acceleration:

.. math:: \begin{bmatrix} M & -J^\top \\ J & 0 \end{bmatrix}
          \begin{bmatrix} \partial \ddot q \\ \partial λ \end{bmatrix} = -\begin{bmatrix} \partial R_1 \\ \partial R_2 \end{bmatrix}

- ∂R1/∂q, ∂R1/∂v: ``pin.computeRNEADerivatives`` with λ as an external force on the stance-leg joint, expressed
  in that joint's frame (Pinocchio holds it constant there), plus the term that keeps λ fixed in *world* axes
  while the joint rotates: ∂f_local/∂q = [F]× J_ω and [r]×[F]× J_ω for F = Rᵀλ, r the foot in the joint frame,
  J_ω the joint's local angular Jacobian.
- ∂R2: ``pin.getFrameAccelerationDerivatives`` and ``pin.getFrameVelocityDerivatives`` in the LOCAL frame give
  the derivatives of the foot's spatial acceleration a and velocity (ν, ω); the classical acceleration is
  c = a + ω × ν, so ∂c = ∂a + [ω]× ∂ν − [ν]× ∂ω, and rotating to world axes adds −R [c]× J_ω ∂q.
  (Pinocchio 4.1's LOCAL_WORLD_ALIGNED versions of these derivatives are not the plain partials of the
  world-aligned point velocity: they are nonzero along the hip's prismatic coordinates. Hence the LOCAL route.)

Impact reset (eq. (1b), (35))
-----------------------------
At the reset the swing foot hits the ground. Rigid, plastic impact (eq. (35)): q is unchanged and

.. math:: \begin{bmatrix} M & -J_{sw}^\top \\ J_{sw} & 0 \end{bmatrix}
          \begin{bmatrix} \hat v^+ \\ Λ \end{bmatrix} = \begin{bmatrix} M v^- \\ 0 \end{bmatrix}

(``pin.impulseDynamics`` with the 2-row swing-foot Jacobian); the impulse Λ acts at the swing foot only, so the
angular momentum about that foot is conserved and kinetic energy is lost. Then the legs are relabelled, the new
stance leg being the old swing leg:

.. math:: q^+ = R q^-, \quad R = \mathrm{blkdiag}\Big(I_2, \begin{bmatrix} 1 & -1 \\ 0 & -1 \end{bmatrix}\Big)
          \quad (θ_1^+ = θ_1 - θ_2,\ θ_2^+ = -θ_2,\ \text{hip unchanged};\ R^2 = I).

Finally the disturbance d = (d1, d2) (paper): v_x is scaled by (0.8 + d1), θ̇2 by (0.8 + d2), and (v_z, θ̇1) are
re-solved from J_st(q⁺) v⁺ = 0 so that the new stance foot stays still: with the stance foot depending on
(p_x, p_z, θ1) only, θ̇1 = v_x / (l cos θ1) and v_z = −l sin θ1 θ̇1. Even at d = 0 this removes energy (the 0.8).

Its Jacobians: ∂v̂⁺ from the same implicit-function argument on
:math:`S_1 = M (\hat v^+ - v^-) - J_{sw}^\top Λ`, :math:`S_2 = J_{sw} \hat v^+` (``pin.computeRNEADerivatives`` at
zero velocity minus ``pin.computeGeneralizedGravityDerivatives`` gives ∂(M w)/∂q; the rotating-impulse term as
above; ``pin.getFrameVelocityDerivatives`` (LOCAL, rotated) gives ∂(J_sw w)/∂q), then the chain rule through R and the
disturbance map (whose re-solve differentiates J_st(q⁺) v⁺ = 0, again by ``pin.getFrameVelocityDerivatives``).

The models keep a Pinocchio ``Data`` as scratch space; one instance must not be shared between threads.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from rh_ddp.costs import QuadraticRunningCost, QuadraticTerminalCost
from rh_ddp.errors import ModelLoadError, ShapeError
from rh_ddp.legged import BAUMGARTE_OMEGA
from rh_ddp.problem import (DynamicsModel, HybridProblem, ResetEvent, ResetModel, StateConstraint, StepConstraint,
                            as_finite_array)
from rh_ddp.robots import two_link_walker as walker
from rh_ddp.robots.two_link_walker import (DT, ND, NOMINAL_VELOCITY_FACTOR, NQ, NU, NV, NX, RELABEL, STANCE_FOOT,
                                           SWING_FOOT, default_urdf_path)

#: Rows x and z of a 3-vector (the model has no motion along y).
_XZ = [0, 2]
#: Generalised-force selection: u = (τ1, τ2) acts on θ1 and θ2.
B_INPUT = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
#: After the impact, (v_x, θ̇2) are scaled by the disturbance ("free" coordinates); (v_z, θ̇1) are re-solved.
_FREE, _DEPENDENT = [0, 3], [1, 2]

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass
class WalkerModel:
    """The Pinocchio model of the walker and the ids a spec needs."""

    model: pin.Model
    stance_foot_id: int
    swing_foot_id: int
    stance_joint_id: int
    swing_joint_id: int
    urdf_path: str


def load_walker_model(urdf_path: str | os.PathLike | None = None) -> WalkerModel:
    """Build the Pinocchio model from the URDF (the packaged one by default); ModelLoadError if that fails."""
    path = default_urdf_path() if urdf_path is None else os.fspath(urdf_path)
    if not os.path.isfile(path):
        raise ModelLoadError(f"the walker URDF {path!r} does not exist.")
    try:
        model = pin.buildModelFromUrdf(path)
    except (RuntimeError, ValueError) as exc:
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelLoadError(f"the walker URDF {path!r} could not be parsed ({first_line}).") from None
    if (model.nq, model.nv) != (NQ, NV):
        raise ModelLoadError(
            f"the walker URDF {path!r} has nq = {model.nq}, nv = {model.nv}; the walker needs 4 and 4 "
            "(hip_x, hip_z prismatic, then two revolute leg joints).")
    ids = {}
    for name in (STANCE_FOOT, SWING_FOOT):
        if not model.existFrame(name):
            raise ModelLoadError(f"the walker URDF {path!r} has no frame named {name!r}.")
        ids[name] = model.getFrameId(name)
    stance_joint = model.frames[ids[STANCE_FOOT]].parentJoint
    swing_joint = model.frames[ids[SWING_FOOT]].parentJoint
    return WalkerModel(model, ids[STANCE_FOOT], ids[SWING_FOOT], stance_joint, swing_joint, path)


def _split_state(x, name="x") -> tuple[np.ndarray, np.ndarray]:
    x = as_finite_array(x, (NX,), name)
    return x[:NQ].copy(), x[NQ:].copy()


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


class _WalkerKinematics:
    """Pinocchio quantities shared by the stance mode, the impact and the helpers (one Data as scratch)."""

    def __init__(self, urdf_path=None):
        self.walker = load_walker_model(urdf_path)
        self.model = self.walker.model
        self.data = self.model.createData()
        self.gravity_data = self.model.createData()

    def point_jacobian(self, q: np.ndarray, frame_id: int) -> np.ndarray:
        """(2, nv) Jacobian of the frame's world (x, z) position; also leaves the kinematics of q in data."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return pin.getFrameJacobian(self.model, self.data, frame_id, LWA)[_XZ].copy()

    def point_position(self, q: np.ndarray, frame_id: int) -> np.ndarray:
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[frame_id].translation[_XZ].copy()

    def point_motion_derivatives(self, q, v, a, frame_id: int):
        """Derivatives of the frame point's world (x, z) velocity J v and classical acceleration J a + J̇ v.

        Returns (vel_dq, vel_dv, acc_dq, acc_dv), each (2, nv). Pinocchio's LOCAL derivatives are used and
        rotated here (Pinocchio's LOCAL_WORLD_ALIGNED velocity derivatives are not the plain partial derivatives
        of the world-aligned point velocity, which is what the KKT residual needs): for a local quantity y,
        ∂(R y)/∂q = R (∂y/∂q − [y]× J_ω), J_ω the frame's local angular Jacobian. The classical acceleration
        in the frame is c = a_lin + ω × ν, so ∂c = ∂a_lin + [ω]× ∂ν − [ν]× ∂ω.
        """
        model, data, local = self.model, self.data, pin.ReferenceFrame.LOCAL
        pin.forwardKinematics(model, data, q, v, a)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        rotation = data.oMf[frame_id].rotation.copy()
        J_angular = pin.getFrameJacobian(model, data, frame_id, local)[3:].copy()
        twist = pin.getFrameVelocity(model, data, frame_id, local)
        lin_vel, ang_vel = twist.linear.copy(), twist.angular.copy()
        lin_acc = pin.getFrameAcceleration(model, data, frame_id, local).linear.copy()
        classical = lin_acc + np.cross(ang_vel, lin_vel)
        pin.computeForwardKinematicsDerivatives(model, data, q, v, a)
        v_dq, v_dv = (m.copy() for m in pin.getFrameVelocityDerivatives(model, data, frame_id, local))
        _, a_dq, a_dv, _ = (m.copy() for m in pin.getFrameAccelerationDerivatives(model, data, frame_id, local))
        c_dq = a_dq[:3] + _skew(ang_vel) @ v_dq[:3] - _skew(lin_vel) @ v_dq[3:]
        c_dv = a_dv[:3] + _skew(ang_vel) @ v_dv[:3] - _skew(lin_vel) @ v_dv[3:]
        vel_dq = rotation @ (v_dq[:3] - _skew(lin_vel) @ J_angular)
        vel_dv = rotation @ v_dv[:3]
        acc_dq = rotation @ (c_dq - _skew(classical) @ J_angular)
        acc_dv = rotation @ c_dv
        return vel_dq[_XZ], vel_dv[_XZ], acc_dq[_XZ], acc_dv[_XZ]

    def point_velocity_dq(self, q: np.ndarray, w: np.ndarray, frame_id: int) -> np.ndarray:
        """∂(J(q) w)/∂q, (2, nv): the derivative of the point's world velocity at generalised velocity w."""
        return self.point_motion_derivatives(q, w, np.zeros(NV), frame_id)[0]

    def world_force_rotation_term(self, q: np.ndarray, frame_id: int, force_xz: np.ndarray):
        """The external force of λ (world x–z, applied at the frame's point) in its joint's local frame, and the
        extra ∂(Jᵀλ)/∂q that appears because λ stays fixed in world axes while the joint frame rotates.

        Returns (joint_id, pin.Force in the joint frame, J_jointᵀ ∂f_local/∂q of shape (nv, nv)).
        """
        frame = self.model.frames[frame_id]
        joint_id = frame.parentJoint
        pin.computeJointJacobians(self.model, self.data, q)
        rotation = self.data.oMi[joint_id].rotation
        point_in_joint = frame.placement.translation
        force_world = np.array([force_xz[0], 0.0, force_xz[1]])
        force_local = rotation.T @ force_world
        f_local = pin.Force(force_local, np.cross(point_in_joint, force_local))
        J_local = pin.getJointJacobian(self.model, self.data, joint_id, pin.ReferenceFrame.LOCAL)
        J_angular = J_local[3:]
        # d(Rᵀ λ)/dq_k = −ω_k × (Rᵀ λ) = [F]× ω_k, ω_k the k-th column of the local angular Jacobian.
        dF_dq = _skew(force_local) @ J_angular
        df_local_dq = np.vstack([dF_dq, _skew(point_in_joint) @ dF_dq])
        return joint_id, f_local, J_local.T @ df_local_dq

    def external_forces(self, joint_id: int, f_local: pin.Force):
        fext = pin.StdVec_Force()
        for j in range(self.model.njoints):
            fext.append(f_local if j == joint_id else pin.Force.Zero())
        return fext


class WalkerStanceDynamics(DynamicsModel):
    """Single-support stance dynamics, the KKT system of section 5.2 with Baumgarte terms, explicit Euler.

    ``anchor`` is the (x, z) ground point of the planted stance foot; the Baumgarte position term pulls the foot
    to it. ``baumgarte_omega`` = ω_b (rad/s) sets K_p = ω_b², K_d = 2 ω_b.

    ``anchor=None`` gives the *velocity-level* mode (K_p = 0, no anchor): J q̈ = −J̇ v − K_d J v holds the foot
    still wherever it is, so the dynamics do not depend on where the foot was planted. The swing scenario uses it
    after the impact, whose touchdown point depends on the controls (module docstring, "The swing scenario").
    """

    nx, nu = NX, NU

    def __init__(self, anchor=(0.0, 0.0), dt: float = DT, baumgarte_omega: float = BAUMGARTE_OMEGA,
                 urdf_path=None):
        self.kin = _WalkerKinematics(urdf_path)
        self.anchor = None if anchor is None else as_finite_array(anchor, (2,), "the stance-foot anchor")
        if not dt > 0:
            raise ShapeError(f"the time step dt must be positive, got {dt}.")
        if not baumgarte_omega >= 0:
            raise ShapeError(f"the Baumgarte frequency must be >= 0, got {baumgarte_omega}.")
        self.dt = float(dt)
        self.Kp = 0.0 if self.anchor is None else float(baumgarte_omega) ** 2
        self.Kd = 2.0 * float(baumgarte_omega)

    # -- continuous dynamics ------------------------------------------------------------------------------
    def _contact_terms(self, q, v):
        """J (2, nv) and the KKT right-hand side's drift γ with J q̈ = −γ (J̇ v plus the Baumgarte terms)."""
        model, data, fid = self.kin.model, self.kin.data, self.kin.walker.stance_foot_id
        pin.forwardKinematics(model, data, q, v, np.zeros(NV))
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J = pin.getFrameJacobian(model, data, fid, LWA)[_XZ].copy()
        # Classical acceleration of the foot at q̈ = 0 is J̇ v.
        Jdot_v = pin.getFrameClassicalAcceleration(model, data, fid, LWA).linear[_XZ].copy()
        gamma = Jdot_v + self.Kd * (J @ v)
        if self.anchor is not None:
            gamma = gamma + self.Kp * (data.oMf[fid].translation[_XZ] - self.anchor)
        return J, gamma

    def acceleration(self, q: np.ndarray, v: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q̈, λ): joint accelerations and the world (x, z) ground force on the stance foot."""
        J, gamma = self._contact_terms(q, v)
        qdd = pin.forwardDynamics(self.kin.model, self.kin.data, q, v, B_INPUT @ u, J, gamma)
        return qdd.copy(), self.kin.data.lambda_c.copy()

    def step(self, x, u):
        q, v = _split_state(x)
        u = as_finite_array(u, (NU,), "u")
        qdd, _ = self.acceleration(q, v, u)
        return np.concatenate([q + self.dt * v, v + self.dt * qdd])

    # -- analytic derivatives -----------------------------------------------------------------------------
    def kkt_derivatives(self, q, v, u):
        """(q̈, λ, ∂(q̈, λ)/∂(q, v, u)) by the implicit-function theorem on the KKT residuals (module docstring).

        The last is (nv + 2, nv + nv + nu): rows q̈ then λ, columns q, v, u. (The term that keeps λ fixed in
        world axes lies in range(Jᵀ), so it moves λ's derivative only, not q̈'s.)
        """
        kin = self.kin
        model, data, fid = kin.model, kin.data, kin.walker.stance_foot_id
        qdd, lam = self.acceleration(q, v, u)
        J, _ = self._contact_terms(q, v)

        # ∂R1 = ∂[RNEA(q, v, q̈) − Jᵀλ]: RNEA derivatives with λ as a joint-frame external force, then the
        # correction for λ being constant in world axes.
        joint_id, f_local, rotation_term = kin.world_force_rotation_term(q, fid, lam)
        # (the returned arrays alias data.dtau_dq / dtau_dv, which later calls overwrite: copy them)
        dtau_dq, dtau_dv, _ = (m.copy() for m in pin.computeRNEADerivatives(
            model, data, q, v, qdd, kin.external_forces(joint_id, f_local)))
        R1_q = dtau_dq - rotation_term
        R1_v = dtau_dv

        # ∂R2 = ∂[a_st + K_d J v + K_p (p − a)], a_st the foot's classical acceleration.
        vel_dq, _, acc_dq, acc_dv = kin.point_motion_derivatives(q, v, qdd, fid)
        R2_q = acc_dq + self.Kd * vel_dq + self.Kp * J
        R2_v = acc_dv + self.Kd * J

        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle
        kkt = np.block([[M, -J.T], [J, np.zeros((2, 2))]])
        rhs = -np.block([[R1_q, R1_v, -B_INPUT], [R2_q, R2_v, np.zeros((2, NU))]])
        return qdd, lam, np.linalg.solve(kkt, rhs)

    def acceleration_derivatives(self, q, v, u):
        """(q̈, ∂q̈/∂q, ∂q̈/∂v, ∂q̈/∂u)."""
        qdd, _, sol = self.kkt_derivatives(q, v, u)
        sol = sol[:NV]
        return qdd, sol[:, :NV], sol[:, NV:2 * NV], sol[:, 2 * NV:]

    def jacobians(self, x, u):
        q, v = _split_state(x)
        u = as_finite_array(u, (NU,), "u")
        _, qdd_q, qdd_v, qdd_u = self.acceleration_derivatives(q, v, u)
        dt, I = self.dt, np.eye(NV)
        f_x = np.block([[I, dt * I], [dt * qdd_q, I + dt * qdd_v]])
        f_u = np.vstack([np.zeros((NV, NU)), dt * qdd_u])
        return f_x, f_u


class WalkerImpactReset(ResetModel):
    """Swing-foot impact (eq. (35)), leg relabelling and the paper's velocity disturbance, nd = 2."""

    nx, nd = NX, ND

    def __init__(self, urdf_path=None, nominal_factor: float = NOMINAL_VELOCITY_FACTOR):
        self.kin = _WalkerKinematics(urdf_path)
        self.nominal_factor = float(nominal_factor)

    def impact_velocity(self, q, v_minus) -> tuple[np.ndarray, np.ndarray]:
        """(v̂⁺, Λ): post-impact velocity (before relabelling) and the swing-foot impulse (world x, z)."""
        kin = self.kin
        J_sw = kin.point_jacobian(q, kin.walker.swing_foot_id)
        v_hat = pin.impulseDynamics(kin.model, kin.data, q, v_minus, J_sw)
        return v_hat.copy(), kin.data.impulse_c.copy()

    def _disturbed_velocity(self, q_plus, v_relabelled, d):
        """v⁺ with (v_x, θ̇2) scaled by (0.8 + d) and (v_z, θ̇1) re-solved from J_st(q⁺) v⁺ = 0."""
        kin = self.kin
        J_st = kin.point_jacobian(q_plus, kin.walker.stance_foot_id)
        scale = self.nominal_factor + d
        v_plus = np.zeros(NV)
        v_plus[_FREE] = scale * v_relabelled[_FREE]
        v_plus[_DEPENDENT] = np.linalg.solve(J_st[:, _DEPENDENT], -J_st[:, _FREE] @ v_plus[_FREE])
        return v_plus, J_st, scale

    def apply(self, x, d):
        q, v_minus = _split_state(x)
        d = as_finite_array(d, (ND,), "d")
        v_hat, _ = self.impact_velocity(q, v_minus)
        q_plus = RELABEL @ q
        v_plus, _, _ = self._disturbed_velocity(q_plus, RELABEL @ v_hat, d)
        return np.concatenate([q_plus, v_plus])

    def impact_kkt_derivatives(self, q, v_minus):
        """(v̂⁺, Λ, ∂(v̂⁺, Λ)/∂(q, v⁻)) from the impact KKT (module docstring); the last is (nv + 2, 2 nv)."""
        kin = self.kin
        model, data, fid = kin.model, kin.data, kin.walker.swing_foot_id
        v_hat, impulse = self.impact_velocity(q, v_minus)
        J_sw = kin.point_jacobian(q, fid)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T

        # ∂S1/∂q = ∂(M(q) w)/∂q − ∂(J_swᵀ Λ)/∂q with w = v̂⁺ − v⁻: RNEA at zero velocity and acceleration w is
        # M w + g(q), so subtract the gravity derivative; Λ enters as an external force as in the stance mode.
        joint_id, f_local, rotation_term = kin.world_force_rotation_term(q, fid, impulse)
        dtau_dq = pin.computeRNEADerivatives(model, data, q, np.zeros(NV), v_hat - v_minus,
                                             kin.external_forces(joint_id, f_local))[0].copy()
        dgravity_dq = pin.computeGeneralizedGravityDerivatives(model, kin.gravity_data, q).copy()
        S1_q = dtau_dq - dgravity_dq - rotation_term
        S1_v = -M
        S2_q = kin.point_velocity_dq(q, v_hat, fid)
        kkt = np.block([[M, -J_sw.T], [J_sw, np.zeros((2, 2))]])
        rhs = -np.block([[S1_q, S1_v], [S2_q, np.zeros((2, NV))]])
        return v_hat, impulse, np.linalg.solve(kkt, rhs)

    def impact_derivatives(self, q, v_minus):
        """(v̂⁺, ∂v̂⁺/∂q, ∂v̂⁺/∂v⁻)."""
        v_hat, _, sol = self.impact_kkt_derivatives(q, v_minus)
        return v_hat, sol[:NV, :NV], sol[:NV, NV:]

    def jacobians(self, x, d):
        q, v_minus = _split_state(x)
        d = as_finite_array(d, (ND,), "d")
        kin = self.kin
        v_hat, vhat_q, vhat_v = self.impact_derivatives(q, v_minus)
        q_plus = RELABEL @ q
        v_rel = RELABEL @ v_hat
        vrel_q, vrel_v = RELABEL @ vhat_q, RELABEL @ vhat_v
        v_plus, J_st, scale = self._disturbed_velocity(q_plus, v_rel, d)

        # Free coordinates: v⁺_f = diag(0.8 + d) v_rel,f.
        free_q = scale[:, None] * vrel_q[_FREE]
        free_v = scale[:, None] * vrel_v[_FREE]
        free_d = np.diag(v_rel[_FREE])
        # Dependent coordinates from J_st(q⁺) v⁺ = 0: J_dep ∂v⁺_dep = −J_free ∂v⁺_f − ∂(J_st w)/∂q⁺|_{w=v⁺} ∂q⁺.
        J_dep_inv = np.linalg.inv(J_st[:, _DEPENDENT])
        J_free = J_st[:, _FREE]
        constraint_q = kin.point_velocity_dq(q_plus, v_plus, kin.walker.stance_foot_id) @ RELABEL
        dep_q = -J_dep_inv @ (J_free @ free_q + constraint_q)
        dep_v = -J_dep_inv @ (J_free @ free_v)
        dep_d = -J_dep_inv @ (J_free @ free_d)

        vplus_q, vplus_v, vplus_d = np.zeros((NV, NV)), np.zeros((NV, NV)), np.zeros((NV, ND))
        vplus_q[_FREE], vplus_v[_FREE], vplus_d[_FREE] = free_q, free_v, free_d
        vplus_q[_DEPENDENT], vplus_v[_DEPENDENT], vplus_d[_DEPENDENT] = dep_q, dep_v, dep_d
        P_x = np.block([[RELABEL, np.zeros((NV, NV))], [vplus_q, vplus_v]])
        P_d = np.vstack([np.zeros((NV, ND)), vplus_d])
        return P_x, P_d


def relabel_state(x) -> np.ndarray:
    """[R q; R v]: the same physical state with the legs' roles swapped (no impact)."""
    q, v = _split_state(x)
    return np.concatenate([RELABEL @ q, RELABEL @ v])


def stance_mode_for(x, **kwargs) -> WalkerStanceDynamics:
    """The stance mode whose anchor is the stance foot's current ground point in state x."""
    kin = _WalkerKinematics(kwargs.get("urdf_path"))
    q, _ = _split_state(x)
    return WalkerStanceDynamics(anchor=kin.point_position(q, kin.walker.stance_foot_id), **kwargs)


class SwingFootHeight(StateConstraint):
    """g(x) = z of the ``swing_foot`` frame in world (m), ng = 1: the touchdown (switching-surface) condition.

    g_x = [J_z(q), 0] (1, nx), J_z the z row of the frame's LOCAL_WORLD_ALIGNED Jacobian (the height depends on q
    only). Keeps its own Pinocchio Data, like the models.
    """

    ng = 1

    def __init__(self, urdf_path=None):
        self.kin = _WalkerKinematics(urdf_path)

    def value(self, x):
        q, _ = _split_state(x)
        return self.kin.point_position(q, self.kin.walker.swing_foot_id)[1:]

    def jacobian(self, x):
        q, _ = _split_state(x)
        g_x = np.zeros((1, NX))
        g_x[0, :NQ] = self.kin.point_jacobian(q, self.kin.walker.swing_foot_id)[1]
        return g_x


def make_walker_problem(scenario: str = "paper", *, robust: bool = True, horizon: int | None = None,
                        weights: dict | None = None, d_bound: float = walker.PAPER_D_BOUND, x0=None,
                        reset_step: int | None = None) -> HybridProblem:
    """:func:`rh_ddp.robots.two_link_walker.make_walker_problem`'s task (same arguments, x0, horizon, m, D and
    weights) on this module's models: stance anchored at the stance foot in x0 before the impact; after it
    anchored at the touchdown point q0 + Δt v0 (paper, m = 1) or velocity-level with the touchdown constraint
    :class:`SwingFootHeight` at x_m (swing); core quadratic costs l = r |u|², l_f about x_ref."""
    task = walker.make_walker_problem(scenario, robust=robust, horizon=horizon, weights=weights, d_bound=d_bound,
                                      x0=x0, reset_step=reset_step)
    (event,) = task.reset_schedule()
    w = dict(walker.PAPER_WEIGHTS, **(weights or {}))
    kin = _WalkerKinematics()
    q0, v0 = task.x0[:NQ], task.x0[NQ:]
    before = WalkerStanceDynamics(anchor=kin.point_position(q0, kin.walker.stance_foot_id))
    if scenario == "paper":
        after = WalkerStanceDynamics(anchor=kin.point_position(q0 + DT * v0, kin.walker.swing_foot_id))
        constraints = []
    else:
        after = WalkerStanceDynamics(anchor=None)
        constraints = [StepConstraint(event.step, SwingFootHeight())]
    return HybridProblem.from_schedule(
        x0=task.x0, dynamics=[before, after],
        running_cost=QuadraticRunningCost(np.zeros((NX, NX)), w["torque"] * np.eye(NU)),
        terminal_cost=QuadraticTerminalCost(walker.terminal_weight_matrix(w), walker.X_REF),
        horizon=task.horizon, resets=[ResetEvent(event.step, WalkerImpactReset(), event.disturbances)],
        constraints=constraints)
