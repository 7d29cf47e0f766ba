r"""The planar two-link (compass) walker of the paper's section 5.2: a specification on :mod:`rh_ddp.legged`.

Model
-----
URDF ``rh_ddp.urdf/two_link_walker.urdf``, fixed base, moving in the world x–z plane, gravity :math:`g = 9.81`
m/s² along −z. Two prismatic joints place the hip, two revolute joints hang the legs from it.

=====================  ==========================================================================
q = [p_x, p_z, θ1, θ2]  hip position (m); stance-leg absolute angle; angle between the legs (rad)
v = [v_x, v_z, θ̇1, θ̇2]  their rates; the state is x = [q; v] (nx = 8)
u = [τ1, τ2]            torques of the joints ``stance_hip`` and ``swing_hip`` (on θ1 and θ2, N m)
=====================  ==========================================================================

Angle conventions (l = leg length):

- θ1 = 0: the stance leg points straight down. θ1 > 0 rotates it about +y, which moves its foot *backwards*:
  stance foot = hip + l (−sin θ1, −cos θ1). While walking forwards (+x) over a planted foot, θ1 grows.
- θ2 is the swing leg relative to the stance leg, about −y: the swing leg's absolute angle is θ1 − θ2 and
  swing foot = hip + l (−sin(θ1 − θ2), −cos(θ1 − θ2)). θ2 > 0 opens the swing foot forwards.
- Both feet at the same height with the legs apart (double support on flat ground) is θ1 − θ2 = −θ1, i.e.
  **2θ1 − θ2 = 0**, the paper's combination with the paper's sign. At heel strike of a forward step θ1 > 0 and
  θ2 ≈ 2θ1 > 0.

Physical parameters (those of the URDF; a test reads them back from Pinocchio): legs 1 m, 5 kg each, centre of
mass at mid-leg, slender-rod inertia m l²/12 about the axes across the leg; hip a 10 kg point-like mass (it only
translates); feet: points at the leg tips, frames ``stance_foot`` and ``swing_foot``.

The models (all of them :mod:`rh_ddp.legged`'s, contact type ``"planar_xz"``: rows x and z of a point contact)
-------------------------------------------------------------------------------------------------------------
- stance (eq. (1a)): :class:`~rh_ddp.legged.ContactDynamics` on ``stance_foot``, Baumgarte-stabilised
  (K_p = ω_b², K_d = 2 ω_b, ω_b = 20 rad/s: explicit Euler moves a planted foot by ½ Δt² vᵀ(∂²p/∂q²)v per step, the
  position term pulls it back), explicit Euler with Δt = 0.003 s, so q_{k+1} does not depend on u_k and the
  configuration at a time-triggered impact at m = 1 is fixed by x0.
- impact (eqs. (1b), (35)): :class:`~rh_ddp.legged.ImpactReset`, a rigid plastic impact of ``swing_foot``, then the
  leg relabelling (the new stance leg is the old swing leg)

  .. math:: q^+ = R q^-, \quad R = \mathrm{blkdiag}\Big(I_2, \begin{bmatrix} 1 & -1 \\ 0 & -1 \end{bmatrix}\Big)
            \quad (θ_1^+ = θ_1 - θ_2,\ θ_2^+ = -θ_2,\ \text{hip unchanged};\ R^2 = I)

  and the same R on v (:func:`~rh_ddp.legged.linear_relabelling`); then the paper's disturbance d = (d1, d2):
  v_x scaled by (0.8 + d1) and θ̇2 by (0.8 + d2) (:class:`~rh_ddp.legged.VelocityDisturbance`), and the "keep"
  projection onto the new stance foot, which with (v_x, θ̇2) held re-solves (v_z, θ̇1) from J_st v⁺ = 0 so that the
  new stance foot stays still. Even at d = 0 this removes energy (the 0.8).

``tests/reference_walker.py`` derives the same models by hand (the KKT systems and their implicit-function
derivatives); ``tests/test_legged_planar.py`` checks that the two agree to 1e-12.

The paper task (:func:`make_walker_problem`)
-------------------------------------------
x0 is one time step before heel strike (m = 1), from a simulated forward step (:func:`natural_step_x0`: previous
heel strike at θ1 = 0.2 rad, θ̇1 = 1.0 rad/s; passive stance leg, PD-driven swing leg; 236 steps, 0.71 s):
x0 ≈ [0.5795, 0.9833, 0.1832, 0.3687, 0.8365, −0.1556, 0.8508, 0.7784], swing foot 0.5 mm above the ground and
descending at 0.17 m/s, the hip moving forwards at 0.84 m/s. Horizon n = 300 (0.9 s). Stance modes anchored where
the stance foot stands in x0 (k < m) and where the swing foot touches down, at q0 + Δt v0 (k > m). Costs, no
factor ½: l = 1e-3 |u|², l_f = 100 (2θ1 − θ2)² + 100 v_x² + 100 (p_z − 1)² + 10 (v_z² + θ̇1² + θ̇2²): both feet down
and stopped as in the paper, plus an upright hip (without it, lying flat also puts both feet down with v_x = 0)
and the remaining velocities. A rollout falls when the hip goes below 0.7 m. D = [−0.2, 0.2]².

The swing scenario (``make_walker_problem("swing")``, beyond the paper)
----------------------------------------------------------------------
With m = 1 no control acts before the impact. The swing scenario starts in mid-swing, m = ``SWING_RESET_STEP``
steps before a time-triggered impact at step m, from the state m steps before touchdown on the same simulated
step (:func:`swing_x0`); the step's own controls from there (:func:`swing_warm_start`) bring the swing foot to
within 0.5 mm of the ground at x_m. The touchdown is a constraint, the swing foot's height at x_m zero
(:class:`~rh_ddp.legged.ContactHeightConstraint`, held by the solver's augmented Lagrangian to
``SWING_TOUCHDOWN_TOL`` = 1 mm or better); only that height is constrained (as in the classical compass gait the
swing foot passes below the ground mid-stance; that scuffing is ignored). The new stance foot lands where the
plan puts it, so the mode after the impact is velocity-level (no anchor, K_p = 0): it does not depend on where the
foot stands. Reset, D, costs and fall rule as in the paper scenario, the running cost now also pricing the m
pre-impact controls; horizon n = m + ``SWING_POST_IMPACT_STEPS`` (the paper's 0.9 s after the impact).

The steps scenario (:func:`make_walker_steps_problem`, beyond the paper)
------------------------------------------------------------------------
K heel strikes from the swing scenario's x0, a natural step apart, then the paper's stop: each touchdown the
constraint :class:`TouchdownConstraint` (the swing foot on the ground a natural step's length ahead of the stance
foot; the height alone is also met with the legs together), each heel strike followed by its own disturbance
d_j ∈ D. Its warm start is built step by step (:func:`step_by_step_start`): each step solved on its own from where
the previous one ended, warm-started from its solution, so that the same step repeated carries the walker over any
number of heel strikes.

``examples/two_link_walker.toml`` is the paper task as an ordinary config of :mod:`rh_ddp.config`; the form of
earlier versions, ``[robot] builtin = "two_link_walker"``, is read by :mod:`rh_ddp.robots.two_link_walker_builtin`.
"""

from __future__ import annotations

import functools
import importlib.resources
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from rh_ddp.errors import ProblemDefinitionError
from rh_ddp.legged import (BAUMGARTE_OMEGA, PLANAR_XZ, ContactDynamics, ContactHeightConstraint, ImpactReset,
                           ManifoldRunningCost, ManifoldTerminalCost, MultibodyState, RobotModel,
                           VelocityDisturbance, fall_rule, legged_problem, linear_relabelling, load_robot)
from rh_ddp.problem import (DisturbanceSet, HybridProblem, ResetEvent, StateConstraint, StepConstraint,
                            as_finite_array)
from rh_ddp.rollout import Policy

# Paper section 5.2.
DT = 0.003
#: The paper's explicit Euler step (q_{k+1} = q_k + Δt v_k): this module reproduces the paper's setup, whose impact at
#: m = 1 is fixed by x0 (the semi-implicit default of :class:`~rh_ddp.legged.ContactDynamics` would let u_0 move it).
INTEGRATOR = "euler"
#: Nominal factor on v_x and θ̇2 at the impact; the disturbance adds d1 and d2 to it.
NOMINAL_VELOCITY_FACTOR = 0.8

# Physical parameters as written in the URDF (tests check Pinocchio reads the same).
LEG_LENGTH = 1.0
LEG_MASS = 5.0
HIP_MASS = 10.0
GRAVITY = 9.81

NQ = NV = 4
NX, NU, ND = 8, 2, 2
STANCE_FOOT, SWING_FOOT = "stance_foot", "swing_foot"
#: The hip's frame: its height is p_z, which the fall rule watches.
HIP_FRAME = "hip"
ACTUATED_JOINTS = ("stance_hip", "swing_hip")
#: Leg relabelling on q and on v: θ1+ = θ1 − θ2, θ2+ = −θ2, hip unchanged. R @ R = I.
RELABEL = np.array([[1.0, 0.0, 0.0, 0.0],
                    [0.0, 1.0, 0.0, 0.0],
                    [0.0, 0.0, 1.0, -1.0],
                    [0.0, 0.0, 0.0, -1.0]])
#: The feet's names after the relabelling: the swing foot that touched down is the new stance foot.
RELABEL_FRAMES = {SWING_FOOT: STANCE_FOOT, STANCE_FOOT: SWING_FOOT}
#: Velocity coordinates (after the relabelling) the disturbance scales: v_x (d1) and θ̇2 (d2).
DISTURBED_COORDINATES = (0, 3)


def default_urdf_path() -> str:
    """Filesystem path of the packaged walker URDF."""
    return str(importlib.resources.files("rh_ddp.urdf") / "two_link_walker.urdf")


@functools.cache
def robot() -> RobotModel:
    """The walker's Pinocchio model (fixed base: the hip's prismatic joints are in the URDF), loaded once."""
    return load_robot(default_urdf_path(), floating_base=False)


def relabelling():
    """x ↦ blkdiag(R, R) x, the legs' roles swapped."""
    return linear_relabelling(robot().model, RELABEL)


def disturbance(nominal_factor: float = NOMINAL_VELOCITY_FACTOR) -> VelocityDisturbance:
    """d1 scales v_x, d2 scales θ̇2, each about ``nominal_factor``."""
    return VelocityDisturbance(coordinates=list(DISTURBED_COORDINATES), kinds="scale", nominal=nominal_factor)


def stance_mode(anchor=(0.0, 0.0), dt: float = DT, baumgarte_omega: float = BAUMGARTE_OMEGA) -> ContactDynamics:
    """Single support on ``stance_foot`` anchored at the world (x, z) point ``anchor``; ``anchor=None``: the
    velocity-level mode (K_p = 0, the foot held still wherever it is)."""
    return ContactDynamics(robot().model, [STANCE_FOOT], anchors=None if anchor is None else [anchor], dt=dt,
                           actuation=list(ACTUATED_JOINTS), baumgarte_omega=baumgarte_omega, contact_type=PLANAR_XZ,
                           integrator=INTEGRATOR)


def stance_mode_for(x, dt: float = DT, baumgarte_omega: float = BAUMGARTE_OMEGA) -> ContactDynamics:
    """The stance mode whose anchor is the stance foot's current ground point in state x."""
    return stance_mode(foot_positions(x)[0], dt, baumgarte_omega)


def impact_reset(nominal_factor: float = NOMINAL_VELOCITY_FACTOR) -> ImpactReset:
    """The swing foot's rigid impact, the relabelling and the paper's disturbance with its projection (nd = 2)."""
    return ImpactReset(robot().model, [SWING_FOOT], disturbance(nominal_factor), relabel=relabelling(),
                       projection_frames=[STANCE_FOOT], projection="keep", contact_type=PLANAR_XZ)


def relabel_state(x) -> np.ndarray:
    """[R q; R v]: the same physical state with the legs' roles swapped (no impact)."""
    return relabelling().apply(as_finite_array(x, (NX,), "x"))


def rigid_impact(x) -> np.ndarray:
    """The physical heel strike of state x, relabelled: the rigid impact (eq. (35)) without the disturbance map
    (no 0.8 factor), then [R q; R v̂]."""
    q, v = as_finite_array(x, (NX,), "x")[:NQ], np.asarray(x, dtype=float)[NQ:]
    return relabel_state(np.concatenate([q, impact_reset().impact_velocity(q, v)]))


# -- kinematics and energies, for tests, demos and figures -------------------------------------------------------
@functools.cache
def _data():
    return robot().model.createData()


def hip_height(xs) -> np.ndarray:
    """p_z of a state (nx,) or of every row of a trajectory (..., nx)."""
    return np.asarray(xs, dtype=float)[..., 1]


def foot_positions(x) -> tuple[np.ndarray, np.ndarray]:
    """World (x, z) positions of the stance and swing feet in state x."""
    model, data = robot().model, _data()
    pin.framesForwardKinematics(model, data, as_finite_array(x, (NX,), "x")[:NQ])
    return tuple(data.oMf[model.getFrameId(f)].translation[[0, 2]].copy() for f in (STANCE_FOOT, SWING_FOOT))


def foot_velocities(x) -> tuple[np.ndarray, np.ndarray]:
    """World (x, z) velocities of the stance and swing feet in state x."""
    model, data = robot().model, _data()
    x = as_finite_array(x, (NX,), "x")
    pin.forwardKinematics(model, data, x[:NQ], x[NQ:])
    pin.updateFramePlacements(model, data)
    return tuple(pin.getFrameVelocity(model, data, model.getFrameId(f), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
                 .linear[[0, 2]].copy() for f in (STANCE_FOOT, SWING_FOOT))


def swing_foot_height(x) -> float:
    """z of the swing foot (the ground is z = 0)."""
    return float(foot_positions(x)[1][1])


def kinetic_energy(x) -> float:
    """½ vᵀ M(q) v (J)."""
    x = as_finite_array(x, (NX,), "x")
    return float(pin.computeKineticEnergy(robot().model, _data(), x[:NQ], x[NQ:]))


def potential_energy(x) -> float:
    """m g z_com relative to z = 0 (J)."""
    return float(pin.computePotentialEnergy(robot().model, _data(), as_finite_array(x, (NX,), "x")[:NQ]))


def angular_momentum_about(x, point_xz) -> float:
    """y component of the walker's angular momentum about a world point (x, z) (kg m²/s)."""
    x = as_finite_array(x, (NX,), "x")
    data = _data()
    h_com = pin.computeCentroidalMomentum(robot().model, data, x[:NQ], x[NQ:])  # about the centre of mass
    lever = data.com[0] - np.array([point_xz[0], 0.0, point_xz[1]])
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
#: The costs' reference x_ref = (·, l, 0, ..., 0): the hip at leg height (p_x is not weighed).
X_REF = np.array([0.0, LEG_LENGTH, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])


def _touchdown_correction(x, dt: float) -> np.ndarray:
    """x with θ2 adjusted (Newton, a few 1e-4 rad) so that the swing foot is exactly on the ground (z = 0) at
    q + Δt v, the configuration of the next explicit-Euler step: the impact at m = 1 is then exactly at touchdown.
    Only θ2 moves, so the stance foot and every velocity are untouched."""
    height = ContactHeightConstraint(robot().model, [SWING_FOOT])
    x = x.copy()
    for _ in range(20):
        x_next = np.concatenate([x[:NQ] + dt * x[NQ:], x[NQ:]])
        z = height.value(x_next)[0]
        if abs(z) < 1e-13:
            break
        x[3] -= z / height.jacobian(x_next)[0, 3]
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
       The physical impact (:func:`rigid_impact`: no disturbance, no 0.8 factor) and the relabelling give the start
       of the next step: the new stance foot ahead, the hip moving forwards.
    2. That step is simulated with the stance dynamics: the stance leg passive (τ1 = 0), the swing leg driven by a
       PD on its absolute angle θ1 − θ2 towards −(angle + SWING_LEAD), slightly ahead so that the foot clears the
       ground at the end of the step.
    3. The step ends when the swing foot, ahead of the hip and above the ground, would go below it at the next
       step; that state, with θ2 corrected so the next configuration touches exactly (:func:`_touchdown_correction`),
       is x0. Its swing foot is just above the ground and descending, the hip moving forwards.
    """
    q = np.array([np.sin(angle), np.cos(angle), angle, 2.0 * angle])
    v = np.array([np.cos(angle) * rate, -np.sin(angle) * rate, rate, 0.0])
    start = rigid_impact(np.concatenate([q, v]))
    dynamics = stance_mode_for(start, dt=dt)
    x, xs, us = start, [start], []
    for _ in range(int(round(max_time / dt))):
        u = _natural_swing_control(x, angle)
        x_next = dynamics.step(x, u)
        swing_foot = foot_positions(x)[1]
        if x[2] > 0.0 and swing_foot[0] > x[0] and swing_foot[1] > 0.0 and swing_foot_height(x_next) <= 0.0:
            x0 = _touchdown_correction(x, dt)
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
        raise ProblemDefinitionError(f"the swing scenario's impact step m must be an integer in [2, {N}], got "
                                     f"{reset_step}.")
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
    m = problem.reset_steps[0]
    start = swing_x0(m) if start is None else start
    us = np.zeros((problem.horizon, NU))
    us[:m] = start.us
    us[m] = 0.0
    return us


def make_walker_problem(scenario: str = "paper", *, robust: bool = True, horizon: int | None = None,
                        weights: dict | None = None, d_bound: float = PAPER_D_BOUND, x0=None,
                        reset_step: int | None = None) -> HybridProblem:
    """The walker task as a HybridProblem: come to rest standing upright with both feet down, under the disturbed
    impact. ``scenario`` is one of ``WALKER_SCENARIOS`` (module docstring): ``"paper"`` from one step before heel
    strike (m = 1, x0 :func:`natural_step_x0` or the given one, which must be one Euler step before touchdown),
    ``"swing"`` from mid-swing (m = ``reset_step``, default ``SWING_RESET_STEP``; x0 :func:`swing_x0` or the given
    one; the touchdown a constraint). D = [−d_bound, d_bound]² (``robust=False``: D = {0}, HS-DDP's problem);
    l = r |u|², l_f of :func:`terminal_weight_matrix` about ``X_REF`` with the weights of ``PAPER_WEIGHTS``
    (overridable); horizon ``PAPER_HORIZON``, or m + ``SWING_POST_IMPACT_STEPS``, by default."""
    if scenario not in WALKER_SCENARIOS:
        raise ProblemDefinitionError(f"unknown walker scenario {scenario!r}; known: "
                                     f"{', '.join(map(repr, WALKER_SCENARIOS))}.")
    if scenario == "paper" and reset_step not in (None, 1):
        raise ProblemDefinitionError(f"the paper scenario has its impact at m = 1, got reset_step = {reset_step}.")
    w = dict(PAPER_WEIGHTS)
    if weights:
        unknown = sorted(set(weights) - set(w))
        if unknown:
            raise ProblemDefinitionError(f"unknown walker weight(s) {unknown}; known: {sorted(w)}.")
        w.update(weights)
    if scenario == "paper":
        m = 1
        x0 = natural_step_x0().x0 if x0 is None else x0
        horizon = PAPER_HORIZON if horizon is None else horizon
    else:
        m = SWING_RESET_STEP if reset_step is None else reset_step
        if int(m) != m or m < 2:
            raise ProblemDefinitionError(f"the swing scenario's impact step m must be an integer >= 2, got {m}.")
        m = int(m)
        x0 = swing_x0(m).x0 if x0 is None else x0
        horizon = m + SWING_POST_IMPACT_STEPS if horizon is None else horizon
    return legged_problem(
        robot(), contacts_before=[STANCE_FOOT], contacts_after=[SWING_FOOT], impact_frames=[SWING_FOOT],
        contacts_after_relabel=[RELABEL_FRAMES[SWING_FOOT]], relabel=relabelling(), disturbance=disturbance(),
        projection="keep", d_lower=[-d_bound] * ND, d_upper=[d_bound] * ND, robust=robust,
        x0=as_finite_array(x0, (NX,), "x0"), horizon=horizon, dt=DT, reset_step=m,
        Q=np.zeros((NX, NX)), R=w["torque"] * np.eye(NU), Qf=terminal_weight_matrix(w), x_ref=X_REF,
        anchors_before="x0", anchors_after=None,  # m = 1: at the touchdown point; m >= 2: velocity-level
        touchdown_constraint=scenario == "swing", actuation=list(ACTUATED_JOINTS), contact_type=PLANAR_XZ,
        integrator=INTEGRATOR)


def falls(xs, threshold: float = FALL_HIP_HEIGHT) -> np.ndarray:
    """Whether each trajectory (..., n+1, nx) has the hip below ``threshold`` at any time (or a non-finite
    state)."""
    return fall_rule(robot().model, min_frame_heights={HIP_FRAME: threshold})(xs)


def visual():
    """The walker to draw (:class:`rh_ddp.viz.meshcat.RobotVisual`), undoing the relabelling at each reset."""
    from rh_ddp.viz.meshcat import RobotVisual

    inverse = np.linalg.inv(RELABEL)
    return RobotVisual.from_urdf(default_urdf_path(), relabel=lambda q: inverse @ q)


#: Steps scenario (several uncertain impacts, issue 14): the first impact at SWING_RESET_STEP as in the swing
#: scenario, each next one a natural step later (the simulated step's length, from just after a heel strike to
#: touchdown), and SWING_POST_IMPACT_STEPS after the last one.
STEPS_DEFAULT = 2
#: The warm start's step-by-step solves (:func:`walker_steps_warm_start`): the weight of the periodic step's
#: pre-impact velocity (each step is to meet its touchdown moving as the first step does) and each solve's
#: iteration cap.
PERIODIC_VELOCITY_WEIGHT = 10.0
WARM_START_MAX_ITER = 100


class TouchdownConstraint(StateConstraint):
    """g(x) = [z of the swing foot; x of the swing foot − x of the stance foot − step_length] (m): the swing foot
    on the ground a step length ahead of the stance foot, so that a heel strike is a step of that length (the
    swing foot's height alone is also met with both legs together, a shuffle in place). Its Jacobian is in
    tangent coordinates (2, ndx), the velocity columns zero."""

    ng = 2

    def __init__(self, step_length: float):
        self.step_length = float(step_length)
        self.model = robot().model
        self.data = self.model.createData()
        self.feet = [self.model.getFrameId(f) for f in (STANCE_FOOT, SWING_FOOT)]

    def value(self, x):
        pin.framesForwardKinematics(self.model, self.data, np.asarray(x, dtype=float)[:NQ])
        stance, swing = (self.data.oMf[f].translation for f in self.feet)
        return np.array([swing[2], swing[0] - stance[0] - self.step_length])

    def jacobian(self, x):
        pin.computeJointJacobians(self.model, self.data, np.asarray(x, dtype=float)[:NQ])
        pin.updateFramePlacements(self.model, self.data)
        stance, swing = (pin.getFrameJacobian(self.model, self.data, f, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
                         for f in self.feet)
        G = np.zeros((2, NX))
        G[0, :NV], G[1, :NV] = swing[2], swing[0] - stance[0]
        return G


def natural_step_length() -> float:
    """The natural step's length (m): how far ahead of the stance foot its swing foot touches down (at the
    configuration q0 + Δt v0 of the paper's x0, where it is exactly on the ground)."""
    x0 = natural_step_x0().x0
    stance, swing = foot_positions(np.concatenate([x0[:NQ] + DT * x0[NQ:], x0[NQ:]]))
    return float(swing[0] - stance[0])


def make_walker_steps_problem(steps: int = STEPS_DEFAULT, *, robust: bool = True, d_bound: float = PAPER_D_BOUND,
                              weights: dict | None = None, step_length: float | None = None) -> HybridProblem:
    """K = ``steps`` consecutive steps from the swing scenario's x0, then the paper's stop: each swing planned with
    its touchdown constraint (:class:`TouchdownConstraint`: the swing foot on the ground ``step_length`` ahead of
    the stance foot at x_m, by default the natural step's, :func:`natural_step_length`), each heel strike followed
    by the paper's disturbance, d_j ∈ [−d_bound, d_bound]² independently at each impact (``robust=False``: D = {0}
    at every one, HS-DDP's problem). The stance modes after each impact are velocity-level (the foot lands where
    the plan puts it); l = r|u|² over every step, l_f the paper's. The scenario tree has 4^K leaves."""
    K = int(steps)
    if K != steps or K < 1:
        raise ProblemDefinitionError(f"the steps scenario needs a whole number of steps >= 1, got {steps}.")
    length = natural_step_length() if step_length is None else float(step_length)
    if not (np.isfinite(length) and 0.0 < length < 2.0 * LEG_LENGTH):
        raise ProblemDefinitionError(f"the steps scenario's step length must lie in (0, {2.0 * LEG_LENGTH}) m "
                                     f"(the legs' reach), got {step_length}.")
    w = dict(PAPER_WEIGHTS, **(weights or {}))
    start = swing_x0(SWING_RESET_STEP)
    step_nodes = len(start.step.xs) + 1  # x_{m+1} .. the next pre-impact state: one natural step, then the reset
    impacts = [SWING_RESET_STEP + j * step_nodes for j in range(K)]
    horizon = impacts[-1] + SWING_POST_IMPACT_STEPS
    model = robot().model
    state = MultibodyState(model)
    D = DisturbanceSet.box([-d_bound] * ND, [d_bound] * ND) if robust else DisturbanceSet.nominal(ND)
    running = ManifoldRunningCost(state, np.zeros((NX, NX)), w["torque"] * np.eye(NU), X_REF)
    terminal = ManifoldTerminalCost(state, terminal_weight_matrix(w), X_REF)
    touchdowns = [StepConstraint(m, TouchdownConstraint(length)) for m in impacts]
    modes = [stance_mode_for(start.x0)] + [stance_mode(anchor=None)] * K
    return HybridProblem.from_schedule(start.x0, modes, running, terminal, horizon,
                                       [ResetEvent(m, impact_reset(), D) for m in impacts], constraints=touchdowns)


@dataclass
class StepByStepStart:
    """The steps scenario's warm start as :func:`walker_steps_warm_start` built it: the policy over the whole
    horizon, and each piece's solve (None for the first step, the natural step's own controls)."""

    policy: Policy
    pieces: list


def walker_steps_warm_start(problem: HybridProblem, max_iter: int = WARM_START_MAX_ITER) -> Policy:
    """A :class:`~rh_ddp.rollout.Policy` over the whole horizon of :func:`make_walker_steps_problem`, built step by
    step at d = 0 (:func:`step_by_step_start`)."""
    return step_by_step_start(problem, max_iter).policy


def step_by_step_start(problem: HybridProblem, max_iter: int = WARM_START_MAX_ITER) -> StepByStepStart:
    """The steps scenario's warm start built one step at a time, at d = 0, so that it walks for any number of steps.

    1. The first step is the swing scenario's: the natural step's controls up to the first impact
       (:func:`swing_x0`), which bring the swing foot to the ground a natural step ahead.
    2. Each next step j is solved on its own by HS-DDP from the state just after heel strike j − 1 (the nominal
       reset): the problem's own nodes up to impact j, its touchdown constraint there, and a terminal cost on the
       pre-impact velocity of step 1 (weight ``PERIODIC_VELOCITY_WEIGHT``), so that every step meets its heel
       strike as the first one does: the same step repeated. Step 2 starts from the natural step's swing law
       rolled out, every later step from the previous step's solution (the steps have the same length).
    3. After the last impact, the stop: the problem's own terminal cost over the remaining nodes, from zeros.

    The pieces' trajectories and gains are laid end to end, the reset nodes' controls and gains zero: rolled out
    under d = 0 the policy reproduces every piece's trajectory (the same nodes from the same states).
    """
    from rh_ddp.solver import SolverOptions, solve  # (the solver is not needed to build the problems)

    nominal = problem.nominal()
    n, resets = problem.horizon, list(problem.reset_steps)
    xs, us, Ks = np.zeros((n + 1, NX)), np.zeros((n, NU)), np.zeros((n, NU, NX))
    first = swing_x0(resets[0])
    xs[0] = nominal.x0
    for k in range(resets[0]):
        us[k] = first.us[k]
        xs[k + 1] = nominal.nodes[k].dynamics.step(xs[k], us[k])
    target = xs[resets[0]].copy()  # the periodic step's pre-impact state (its velocity is tracked)
    periodic = ManifoldTerminalCost(MultibodyState(robot().model),
                                    np.diag([0.0] * NQ + [PERIODIC_VELOCITY_WEIGHT] * NV), target)
    pieces, previous = [None], None
    bounds = resets + [n]
    for j, (m, end) in enumerate(zip(bounds[:-1], bounds[1:])):
        xs[m + 1] = nominal.nodes[m].reset.apply(xs[m], np.zeros(nominal.nodes[m].disturbances.nd))
        last = end == n
        piece = HybridProblem(xs[m + 1], nominal.nodes[m + 1:end], nominal.terminal_cost if last else periodic,
                              [] if last else [StepConstraint(end - m - 1, c.constraint)
                                               for c in problem.constraints if c.step == end])
        if last or previous is None:
            warm = np.zeros((piece.horizon, NU)) if last else _natural_swing_controls(piece)
        else:
            warm = previous.us
        result = solve(piece, warm_start=warm, options=SolverOptions(max_iter=max_iter))
        xs[m + 1:end + 1], us[m + 1:end], Ks[m + 1:end] = result.xs, result.us, result.Ks
        pieces.append(result)
        previous = result
    return StepByStepStart(Policy(xs, us, Ks), pieces)


def _natural_swing_controls(piece: HybridProblem) -> np.ndarray:
    """The natural step's swing law (τ1 = 0, a PD on the swing leg) rolled out over a piece without resets."""
    us = np.zeros((piece.horizon, NU))
    x = piece.x0.copy()
    for k, node in enumerate(piece.nodes):
        us[k] = _natural_swing_control(x)
        x = node.dynamics.step(x, us[k])
    return us
