r"""The planar two-link (compass) walker of the paper's section 5.2, on Pinocchio.

Model
-----
URDF ``rh_ddp.urdf/two_link_walker.urdf``, moving in the world x–z plane, gravity :math:`g = 9.81` m/s² along −z.
The kinematic tree is rooted at the hip: two prismatic joints place the hip, two revolute joints hang the legs
from it.

=====================  ==========================================================================
q = [p_x, p_z, θ1, θ2]  hip position (m); stance-leg absolute angle; angle between the legs (rad)
v = [v_x, v_z, θ̇1, θ̇2]  their rates; the state is x = [q; v] (nx = 8)
u = [τ1, τ2]            generalised torques on θ1 and θ2 (N m): τ = B u, B = [0 0; 0 0; 1 0; 0 1]
=====================  ==========================================================================

Angle conventions (l = leg length):

- θ1 = 0: the stance leg points straight down. θ1 > 0 rotates it about +y, which moves its foot *backwards*:
  stance foot = hip + l (−sin θ1, −cos θ1). While walking forwards (+x) over a planted foot, θ1 grows.
- θ2 is the swing leg relative to the stance leg, about −y: the swing leg's absolute angle is θ1 − θ2 and
  swing foot = hip + l (−sin(θ1 − θ2), −cos(θ1 − θ2)). θ2 > 0 opens the swing foot forwards.
- Both feet at the same height with the legs apart (double support on flat ground) is θ1 − θ2 = −θ1, i.e.
  **2θ1 − θ2 = 0**, the paper's combination with the paper's sign. At heel strike of a forward step θ1 > 0 and
  θ2 ≈ 2θ1 > 0.

Physical parameters (those of the URDF; a test reads them back from Pinocchio):

- legs: length 1 m, mass 5 kg each, centre of mass at mid-leg, slender-rod inertia m l²/12 = 0.4167 kg m² about
  the axes across the leg (0.001 kg m² about the leg's own axis, a 2 cm radius rod);
- hip: point-like mass 10 kg with the inertia of a 0.1 m solid sphere, 0.04 kg m² (it only translates, so this
  inertia never enters the dynamics); total mass 20 kg;
- feet: points at the leg tips, frames ``stance_foot`` (end of leg 1) and ``swing_foot`` (end of leg 2);
- visual geometry: cylinders for the legs (radius 2 cm), a 0.1 m sphere for the hip, 3 cm spheres at the feet.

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

The paper task (:func:`make_walker_problem`)
-------------------------------------------
x0 is one time step before heel strike (m = 1), from a simulated forward step (:func:`natural_step_x0`: previous
heel strike at θ1 = 0.2 rad, θ̇1 = 1.0 rad/s; passive stance leg, PD-driven swing leg; 236 steps, 0.71 s):
x0 ≈ [0.5795, 0.9833, 0.1832, 0.3687, 0.8365, −0.1556, 0.8508, 0.7784], swing foot 0.5 mm above the ground and
descending at 0.17 m/s, the hip moving forwards at 0.84 m/s. Horizon n = 300 (0.9 s). Costs, no factor ½:
l = 1e-3 |u|², l_f = 100 (2θ1 − θ2)² + 100 v_x² + 100 (p_z − 1)² + 10 (v_z² + θ̇1² + θ̇2²): both feet down and
stopped as in the paper, plus an upright hip (without it, lying flat also puts both feet down with v_x = 0) and
the remaining velocities. A rollout falls when the hip goes below 0.7 m.

The swing scenario (``make_walker_problem("swing")``, beyond the paper)
----------------------------------------------------------------------
With m = 1 no control acts before the impact, so a robust plan cannot shape the pre-impact state (as the paper's
double integrator slows down before its jump). The swing scenario starts in mid-swing, m = ``SWING_RESET_STEP``
steps (Δt each) before a time-triggered impact at step m:

- x0 (:func:`swing_x0`): the state m steps before touchdown on the same simulated forward step as the paper's x0
  (:func:`natural_step_x0`, reused), x0 = s_{N+1−m}; the natural step's controls from there
  (:func:`swing_warm_start`) bring the swing foot to within 0.5 mm of the ground at x_m.
- touchdown: ``StepConstraint(m, SwingFootHeight())``, g(x_m) = z of the swing foot at the pre-impact state,
  held by the solver's augmented Lagrangian to ``SWING_TOUCHDOWN_TOL`` = 1 mm or better. With explicit Euler,
  q_m = q_{m−1} + Δt v_{m−1} depends on the controls up to u_{m−2}. Only the height at step m is constrained: as in
  the classical compass-gait model (equal legs, no knees), the swing foot passes below the ground around
  mid-stance (the natural step's does, by up to 7 mm, before x0 for m <= 150) and may do so before x_m; that
  scuffing is ignored.
- modes: before the impact, the anchored stance mode (anchor: the stance foot in x0). After it, the new stance
  foot is where the swing foot touched down, which now depends on the controls (by centimetres along x as the
  plan changes its step). An anchor fixed at the nominal touchdown point would make the Baumgarte position term
  pull the foot across the ground to it, a force no ground exerts; so after the impact the mode is
  velocity-level only (``WalkerStanceDynamics(anchor=None)``: K_p = 0, J q̈ = −J̇ v − K_d J v): the dynamics do
  not depend on where the foot stands, and the foot stays where it touched down up to the explicit-Euler drift
  (½ Δt² ∂²p[v, v] per step, which no position term now pulls back): 0.09 mm over the paper's 0.9 s post-impact
  horizon along its HS-DDP solution, tested below 1 mm along solved swing trajectories.
- reset, D = [−0.2, 0.2]², costs and fall rule: as in the paper scenario; the running cost l = r |u|² now also
  prices the m pre-impact controls. Horizon n = m + ``SWING_POST_IMPACT_STEPS`` (the paper's 299 post-impact
  steps, 0.9 s).

The models keep a Pinocchio ``Data`` as scratch space, so their outputs depend only on their inputs, but one
instance must not be shared between threads.
"""

from __future__ import annotations

import importlib.resources
import os
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from rh_ddp.costs import QuadraticRunningCost, QuadraticTerminalCost
from rh_ddp.errors import ModelLoadError, ShapeError
from rh_ddp.problem import (DisturbanceSet, DynamicsModel, HybridProblem, ResetEvent, ResetModel, StateConstraint,
                            StepConstraint, as_finite_array)

# Paper section 5.2.
DT = 0.003
#: Nominal factor on v_x and θ̇2 at the impact; the disturbance adds d1 and d2 to it.
NOMINAL_VELOCITY_FACTOR = 0.8
#: Baumgarte natural frequency ω_b (rad/s): K_p = ω_b², K_d = 2 ω_b.
BAUMGARTE_OMEGA = 20.0

# Physical parameters as written in the URDF (tests check Pinocchio reads the same).
LEG_LENGTH = 1.0
LEG_MASS = 5.0
HIP_MASS = 10.0
GRAVITY = 9.81

NQ = NV = 4
NX, NU, ND = 8, 2, 2
STANCE_FOOT, SWING_FOOT = "stance_foot", "swing_foot"

#: Rows x and z of a 3-vector (the model has no motion along y).
_XZ = [0, 2]
#: Generalised-force selection: u = (τ1, τ2) acts on θ1 and θ2.
B_INPUT = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
#: Leg relabelling on q and on v: θ1+ = θ1 − θ2, θ2+ = −θ2, hip unchanged. R @ R = I.
RELABEL = np.array([[1.0, 0.0, 0.0, 0.0],
                    [0.0, 1.0, 0.0, 0.0],
                    [0.0, 0.0, 1.0, -1.0],
                    [0.0, 0.0, 0.0, -1.0]])
#: After the impact, (v_x, θ̇2) are scaled by the disturbance ("free" coordinates); (v_z, θ̇1) are re-solved.
_FREE, _DEPENDENT = [0, 3], [1, 2]

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def default_urdf_path() -> str:
    """Filesystem path of the packaged walker URDF."""
    return str(importlib.resources.files("rh_ddp.urdf") / "two_link_walker.urdf")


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


# -- helpers for demos and evaluation -----------------------------------------------------------------------
_HELPER_KINEMATICS: _WalkerKinematics | None = None


def _helper_kinematics() -> _WalkerKinematics:
    global _HELPER_KINEMATICS
    if _HELPER_KINEMATICS is None:
        _HELPER_KINEMATICS = _WalkerKinematics()
    return _HELPER_KINEMATICS


def hip_height(xs) -> np.ndarray:
    """p_z of a state (nx,) or of every row of a trajectory (..., nx)."""
    return np.asarray(xs, dtype=float)[..., 1]


def foot_positions(x) -> tuple[np.ndarray, np.ndarray]:
    """World (x, z) positions of the stance and swing feet in state x."""
    kin = _helper_kinematics()
    q, _ = _split_state(x)
    pin.framesForwardKinematics(kin.model, kin.data, q)
    return (kin.data.oMf[kin.walker.stance_foot_id].translation[_XZ].copy(),
            kin.data.oMf[kin.walker.swing_foot_id].translation[_XZ].copy())


def foot_velocities(x) -> tuple[np.ndarray, np.ndarray]:
    """World (x, z) velocities of the stance and swing feet in state x."""
    kin = _helper_kinematics()
    q, v = _split_state(x)
    return (kin.point_jacobian(q, kin.walker.stance_foot_id) @ v,
            kin.point_jacobian(q, kin.walker.swing_foot_id) @ v)


def swing_foot_height(x) -> float:
    """z of the swing foot (the ground is z = 0)."""
    return float(foot_positions(x)[1][1])


def kinetic_energy(x) -> float:
    """½ vᵀ M(q) v (J)."""
    kin = _helper_kinematics()
    q, v = _split_state(x)
    return float(pin.computeKineticEnergy(kin.model, kin.data, q, v))


def potential_energy(x) -> float:
    """m g z_com relative to z = 0 (J)."""
    kin = _helper_kinematics()
    q, _ = _split_state(x)
    return float(pin.computePotentialEnergy(kin.model, kin.data, q))


def angular_momentum_about(x, point_xz) -> float:
    """y component of the walker's angular momentum about a world point (x, z) (kg m²/s)."""
    kin = _helper_kinematics()
    q, v = _split_state(x)
    h_com = pin.computeCentroidalMomentum(kin.model, kin.data, q, v)  # about the centre of mass
    com = kin.data.com[0]
    lever = com - np.array([point_xz[0], 0.0, point_xz[1]])
    return float((h_com.angular + np.cross(lever, h_com.linear))[1])


# -- the paper's task: come to a stop after an uncertain heel strike (section 5.2) ---------------------------
#: A closed-loop rollout counts as a fall when the hip drops below this height (m) at any time.
FALL_HIP_HEIGHT = 0.7
#: The paper's disturbance box D = [-0.2, 0.2]².
PAPER_D_BOUND = 0.2

#: The step the walker is in when the problem starts (see :func:`natural_step_x0`): the previous heel strike
#: happened at half step angle PREVIOUS_STEP_ANGLE (rad) with stance-leg rate PREVIOUS_STEP_RATE (rad/s).
PREVIOUS_STEP_ANGLE = 0.2
PREVIOUS_STEP_RATE = 1.0
#: Swing-leg PD used to take that step: it drives the swing leg's absolute angle θ1 − θ2 to −(angle + lead).
SWING_KP, SWING_KD, SWING_LEAD = 200.0, 30.0, 0.02

#: Horizon and weights of the paper scenario (l = running, l_f = terminal; no factor 1/2, as in the paper).
PAPER_HORIZON = 300                 # 0.9 s at Δt = 0.003 s, the reset at m = 1
PAPER_WEIGHTS = {
    "torque": 1e-3,                 # l = r |u|²
    "double_support": 100.0,        # (2θ1 − θ2)²: both feet on the ground (the paper's term)
    "forward_velocity": 100.0,      # v_x² (the paper's term)
    "hip_height": 100.0,            # (p_z − l)²: upright, so lying flat is not a stop (not in the paper)
    "other_velocities": 10.0,       # v_z², θ̇1², θ̇2²: come to rest (not in the paper)
}


def _touchdown_correction(x, kin: _WalkerKinematics, dt: float) -> np.ndarray:
    """x with θ2 adjusted (Newton, a few 1e-4 rad) so that the swing foot is exactly on the ground (z = 0) at
    q + Δt v, the configuration of the next explicit-Euler step: the impact at m = 1 is then exactly at touchdown.
    Only θ2 moves, so the stance foot and every velocity are untouched."""
    x = x.copy()
    for _ in range(20):
        q_next = x[:NQ] + dt * x[NQ:]
        height = kin.point_position(q_next, kin.walker.swing_foot_id)[1]
        if abs(height) < 1e-13:
            break
        slope = kin.point_jacobian(q_next, kin.walker.swing_foot_id)[1, 3]
        x[3] -= height / slope
    return x


@dataclass
class NaturalStep:
    """How x0 was obtained: the simulated step (xs, us) and the state one step before touchdown."""

    x0: np.ndarray
    xs: np.ndarray
    us: np.ndarray
    start: np.ndarray   # just after the previous heel strike
    theta2_correction: float


def natural_step_x0(angle: float = PREVIOUS_STEP_ANGLE, rate: float = PREVIOUS_STEP_RATE, dt: float = DT,
                    max_time: float = 2.0) -> NaturalStep:
    """A state one time step before heel strike, taken from a simulated forward step.

    1. A previous heel strike of a symmetric step: stance foot at the origin, θ1 = angle, θ2 = 2·angle (both feet
       down), hip vaulting forwards at θ̇1 = rate over the still stance foot, swing leg at rest relative to it.
       The rigid impact (eq. (35), no disturbance, no 0.8 factor: this is the physical impact) and the
       relabelling give the start of the next step: the new stance foot ahead, the hip moving forwards.
    2. That step is simulated with the stance dynamics: the stance leg passive (τ1 = 0), the swing leg driven by a
       PD on its absolute angle θ1 − θ2 towards −(angle + SWING_LEAD), slightly ahead so that the foot clears the
       ground at the end of the step. (As in every compass-gait model with equal legs, the swing foot passes
       below the ground around mid-stance; that scuffing is ignored.)
    3. The step ends when the swing foot, ahead of the hip and above the ground, would go below it at the next
       step; that state, with θ2 corrected so the next configuration touches exactly (:func:`_touchdown_correction`),
       is x0. Its swing foot is just above the ground and descending, the hip moving forwards.
    """
    kin = _helper_kinematics()
    q = np.array([np.sin(angle), np.cos(angle), angle, 2.0 * angle])
    v = np.array([np.cos(angle) * rate, -np.sin(angle) * rate, rate, 0.0])
    impact = WalkerImpactReset()
    v_hat, _ = impact.impact_velocity(q, v)
    start = relabel_state(np.concatenate([q, v_hat]))
    dynamics = stance_mode_for(start, dt=dt)
    x, xs, us = start, [start], []
    for _ in range(int(round(max_time / dt))):
        u = _natural_swing_control(x, angle)
        x_next = dynamics.step(x, u)
        stance_foot, swing_foot = foot_positions(x)
        if x[2] > 0.0 and swing_foot[0] > x[0] and swing_foot[1] > 0.0 and swing_foot_height(x_next) <= 0.0:
            x0 = _touchdown_correction(x, kin, dt)
            return NaturalStep(x0, np.array(xs), np.array(us), start, float(x0[3] - x[3]))
        x = x_next
        xs.append(x)
        us.append(u)
    raise RuntimeError(f"the simulated step did not reach touchdown within {max_time} s (angle {angle}, rate {rate}).")


def terminal_weight_matrix(weights: dict) -> np.ndarray:
    """Q_f with l_f = w_ds (2θ1 − θ2)² + w_vx v_x² + w_h (p_z − l)² + w_v (v_z² + θ̇1² + θ̇2²) (x_ref carries l)."""
    double_support = np.zeros(NX)
    double_support[2], double_support[3] = 2.0, -1.0
    Qf = weights["double_support"] * np.outer(double_support, double_support)
    Qf[4, 4] += weights["forward_velocity"]
    Qf[1, 1] += weights["hip_height"]
    for i in (5, 6, 7):
        Qf[i, i] += weights["other_velocities"]
    return Qf


#: The walker scenarios :func:`make_walker_problem` accepts (the CLI's ``--scenario`` choices).
WALKER_SCENARIOS = ("paper", "swing")

#: Swing scenario: default impact step m (steps of Δt from x0 to the pre-impact state x_m), the number of steps
#: after the impact (the paper's: its n = 300 with m = 1 leaves 299, k = m+1..n), so n = m + SWING_POST_IMPACT_STEPS,
#: and the touchdown tolerance |g(x_m)| the constraint is to be held to (m).
#: m = 150 (0.45 s, x0 37 % into the natural step): shaping the pre-impact state with torques priced by r |u|²
#: costs about 1/m for the same change, and in trials RH-DDP's worst-case gain over HS-DDP on D's grid grew with m:
#: ~2 % at m = 40, ~5.5 % at m = 100, ~20 % at m = 150 (the same cost, D and fall rule throughout).
SWING_RESET_STEP = 150
SWING_POST_IMPACT_STEPS = PAPER_HORIZON - 1
SWING_TOUCHDOWN_TOL = 1e-3


@dataclass
class SwingStart:
    """How the swing scenario's x0 was obtained: the natural step's state m steps before its touchdown."""

    x0: np.ndarray
    reset_step: int
    us: np.ndarray          # (m, nu): the natural step's controls from x0 (the PD swing, τ1 = 0)
    step: NaturalStep


def swing_x0(reset_step: int = SWING_RESET_STEP) -> SwingStart:
    """x0 for the swing scenario: the state ``reset_step`` (m) steps before touchdown on the simulated forward step
    of :func:`natural_step_x0` (the same simulation, reused), and the m controls that step applied from there.

    With the natural step's states s_0..s_N (s_N the last with the swing foot above the ground; the paper's x0 is
    s_N with θ2 corrected), x0 = s_{N+1-m}: under the natural controls, x_m = s_{N+1}, the first state with the
    swing foot at or just below the ground (uncorrected, within a fraction of a millimetre). The last control,
    from s_N, was not recorded by the simulation and is recomputed from the same PD law.
    """
    step = natural_step_x0()
    N = len(step.xs) - 1
    m = int(reset_step)
    if m != reset_step or not 2 <= m <= N:
        raise ValueError(f"the swing scenario's impact step m must be an integer in [2, {N}], got {reset_step}.")
    x0 = step.xs[N + 1 - m].copy()
    us = np.vstack([step.us[N + 1 - m:], _natural_swing_control(step.xs[N])[None]])
    return SwingStart(x0, m, us, step)


def _natural_swing_control(x, angle: float = PREVIOUS_STEP_ANGLE) -> np.ndarray:
    """The natural step's control: τ1 = 0, τ2 a PD on the swing leg's absolute angle (see natural_step_x0)."""
    swing_angle, swing_rate = x[2] - x[3], x[6] - x[7]
    # τ2 is the generalised force on θ2, and ∂(θ1 − θ2)/∂θ2 = −1
    return np.array([0.0, -(SWING_KP * (-(angle + SWING_LEAD) - swing_angle) - SWING_KD * swing_rate)])


def swing_warm_start(problem: HybridProblem, start: SwingStart | None = None) -> np.ndarray:
    """(n, nu) warm start for the swing scenario: the natural step's controls up to the impact, zeros after."""
    m = problem.events[0].step
    start = swing_x0(m) if start is None else start
    us = np.zeros((problem.horizon, NU))
    us[:m] = start.us
    us[m] = 0.0
    return us


def make_walker_problem(scenario: str = "paper", *, robust: bool = True, horizon: int | None = None,
                        weights: dict | None = None, d_bound: float = PAPER_D_BOUND, x0=None,
                        reset_step: int | None = None):
    """The walker task as a HybridProblem: come to rest standing upright with both feet down, under the disturbed
    impact. ``scenario`` is one of ``WALKER_SCENARIOS``.

    ``"paper"`` (section 5.2): from one step before heel strike (m = 1).

    - x0: :func:`natural_step_x0` (or the given one, which must be one Euler step before touchdown).
    - modes: stance dynamics with the stance foot anchored where it stands in x0 (k = 0), then, after the
      reset at m = 1, anchored where the swing foot touches down, at q0 + Δt v0 (k >= 2).
    - horizon ``PAPER_HORIZON`` steps (0.9 s) by default.

    ``"swing"`` (beyond the paper): from mid-swing, m = ``reset_step`` (default ``SWING_RESET_STEP``) steps before
    a time-triggered impact at step m, with the touchdown condition as a constraint (module docstring).

    - x0: :func:`swing_x0` (or the given one).
    - constraints: ``StepConstraint(m, SwingFootHeight())``, swing-foot height 0 at the pre-impact state x_m.
    - modes: stance anchored where the stance foot stands in x0 (k < m), then the velocity-level stance mode
      (``WalkerStanceDynamics(anchor=None)``): the new stance foot stays where it touched down, wherever that is.
    - horizon m + ``SWING_POST_IMPACT_STEPS`` by default (the paper's 0.9 s after the impact).

    Both: reset :class:`WalkerImpactReset`, D = [−d_bound, d_bound]² (``robust=False``: D = {0}, HS-DDP's
    problem); l = r |u|², l_f of :func:`terminal_weight_matrix` about x_ref = (·, l, 0, 0, 0, 0, 0, 0) with the
    weights of ``PAPER_WEIGHTS`` (overridable).
    """
    if scenario not in WALKER_SCENARIOS:
        raise ValueError(f"unknown walker scenario {scenario!r}; known: {', '.join(map(repr, WALKER_SCENARIOS))}.")
    if scenario == "paper" and reset_step not in (None, 1):
        raise ValueError(f"the paper scenario has its impact at m = 1, got reset_step = {reset_step}.")
    w = dict(PAPER_WEIGHTS)
    if weights:
        unknown = sorted(set(weights) - set(w))
        if unknown:
            raise ValueError(f"unknown walker weight(s) {unknown}; known: {sorted(w)}.")
        w.update(weights)
    kin = _helper_kinematics()
    D = DisturbanceSet.box([-d_bound] * 2, [d_bound] * 2) if robust else DisturbanceSet.nominal(ND)
    x_ref = np.zeros(NX)
    x_ref[1] = LEG_LENGTH
    if scenario == "paper":
        m = 1
        x0 = natural_step_x0().x0 if x0 is None else as_finite_array(x0, (NX,), "x0")
        q0, v0 = x0[:NQ], x0[NQ:]
        touchdown = kin.point_position(q0 + DT * v0, kin.walker.swing_foot_id)
        after = WalkerStanceDynamics(anchor=touchdown)
        constraints = []
        horizon = PAPER_HORIZON if horizon is None else horizon
    else:
        m = SWING_RESET_STEP if reset_step is None else reset_step
        if int(m) != m or m < 2:
            raise ValueError(f"the swing scenario's impact step m must be an integer >= 2, got {m}.")
        m = int(m)
        x0 = swing_x0(m).x0 if x0 is None else as_finite_array(x0, (NX,), "x0")
        after = WalkerStanceDynamics(anchor=None)
        constraints = [StepConstraint(m, SwingFootHeight())]
        horizon = m + SWING_POST_IMPACT_STEPS if horizon is None else horizon
    before = WalkerStanceDynamics(anchor=kin.point_position(x0[:NQ], kin.walker.stance_foot_id))
    return HybridProblem(
        x0=x0,
        dynamics=[before, after],
        running_cost=QuadraticRunningCost(np.zeros((NX, NX)), w["torque"] * np.eye(NU)),
        terminal_cost=QuadraticTerminalCost(terminal_weight_matrix(w), x_ref),
        horizon=horizon,
        events=[ResetEvent(m, WalkerImpactReset(), D)],
        constraints=constraints,
    )


def falls(xs, threshold: float = FALL_HIP_HEIGHT) -> np.ndarray:
    """Whether each trajectory (..., n+1, nx) has the hip below ``threshold`` at any time."""
    return np.asarray(hip_height(xs) < threshold).any(axis=-1)
