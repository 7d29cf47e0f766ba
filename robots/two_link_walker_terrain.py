r"""The two-link walker's step onto ground of uncertain height (issue 35): the swing scenario of
:mod:`rh_ddp.robots.two_link_walker` with its heel strike triggered where the swing foot meets the ground, as a
touchdown problem of :mod:`rh_ddp.events` (docs/design-terrain.md, "The walker's terrain step").

The walker starts where the swing scenario does (:func:`~rh_ddp.robots.two_link_walker.swing_x0`: mid-swing,
m = 150 periods of Δt = 3 ms before the natural step's touchdown, its swing foot 13.1 mm above the ground and
descending) and steps onto ground at height h ∈ [−δ, +δ] (:data:`TERRAIN_OFFSET` δ = 1 cm; the step up is bounded
by the foot's height at x0, which it must start above). Both contact modes are single support on the stance foot
(:class:`rh_ddp.events.multibody.StanceDynamics` on ``stance_foot``, planar x–z contact, the foot held at the
velocity level wherever it stands, the Baumgarte damping kept): before the touchdown on the old stance foot, after
it on the new one, which the heel strike's relabelling makes ``stance_foot`` again. The guard is the swing foot's
height (:class:`~rh_ddp.events.multibody.LowestFootHeight` of ``swing_foot``); the reset is the swing scenario's
heel strike at d = 0 (:func:`~rh_ddp.robots.two_link_walker.impact_reset`: the rigid impact, the 0.8 factors on
v_x and θ̇2, the "keep" projection, the relabelling; :class:`~rh_ddp.events.multibody.ImpactAt`). The costs are the
swing scenario's: r |u|² per period (r = 1e-3) in both modes, and its terminal cost (both feet down and at rest,
the hip upright) :data:`POST_STEPS` periods after the contact, the same number of stance periods as the swing
scenario's nodes after its reset node. The flight periods run up to :data:`EXTRA_FLIGHT_STEPS` beyond m (a lower
ground is met later). The events layer integrates each mode by the package's semi-implicit step; the fixed-step
walker by explicit Euler (the paper's), so a fixed-step plan executed here (:meth:`WalkerTerrainStep.event_policy`)
meets a model that differs from its own by O(Δt).

A rollout falls when the hip goes below :data:`~rh_ddp.robots.two_link_walker.FALL_HIP_HEIGHT` at any sample, or
when the swing foot never meets its ground within the flight periods.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rh_ddp.costs import QuadraticRunningCost, QuadraticTerminalCost
from rh_ddp.events.multibody import ImpactAt, LowestFootHeight, StanceDynamics, VectorSpaceChart
from rh_ddp.events.fixed_step import fixed_step_event_policy
from rh_ddp.events.policy import BranchedEventPolicy, FeedbackLaw
from rh_ddp.events.problem import TouchdownProblem
from rh_ddp.legged import PLANAR_XZ

from . import two_link_walker as walker

#: The ground's default half-range δ (m): h ∈ [−δ, +δ] about the nominal ground z = 0.
TERRAIN_OFFSET = 0.01
#: Flight periods allowed beyond the swing scenario's touchdown step m.
EXTRA_FLIGHT_STEPS = 40
#: The heel strike's factor on v_x and θ̇2 (the swing scenario's 0.8 + d at d = (0.2, 0.2), a vertex of its D): 1,
#: the rigid impact as physics has it, which removes no more energy than MuJoCo's contact does.
PHYSICAL_FACTOR = 1.0
#: Stance periods after the contact: the swing scenario's nodes after its reset node (m + 1 … n − 1).
POST_STEPS = walker.SWING_POST_IMPACT_STEPS - 1


@dataclass
class WalkerTerrainStep:
    """The touchdown problem of the terrain step, the swing scenario's start it was built from, the chart of the
    walker's coordinates (the identity: its model is a vector space) and the nominal ground's height (z = 0)."""

    problem: TouchdownProblem
    start: walker.SwingStart
    chart: VectorSpaceChart
    ground: float = 0.0

    @property
    def clearance(self) -> float:
        """The swing foot's height at x0 (m): every ground must lie below it."""
        return float(self.problem.foot.value(self.problem.x0))

    def falls(self, roll) -> bool:
        """The walker's fall rule on the samples of a rollout (its flight samples ``xs_pre`` and stance samples
        ``xs_post``: an :class:`~rh_ddp.events.rollout.EventRollout`, or a MuJoCo run of
        :mod:`rh_ddp.sim.event_policy`); a rollout whose foot never meets its ground falls."""
        if roll.touchdown_index is None:
            return True
        return bool(walker.falls(np.vstack([roll.xs_pre, roll.xs_post])[None])[0])

    def natural_swing_law(self) -> FeedbackLaw:
        """The natural step's swing-leg PD (:func:`~rh_ddp.robots.two_link_walker.natural_step_x0`: τ1 = 0, τ2 a PD
        on the swing leg's absolute angle θ1 − θ2) as an affine law on every flight period."""
        kp, kd = walker.SWING_KP, walker.SWING_KD
        K = np.zeros((walker.NU, walker.NX))
        K[1, 2], K[1, 3], K[1, 6], K[1, 7] = kp, -kp, kd, -kd
        u0 = np.array([0.0, kp * (walker.PREVIOUS_STEP_ANGLE + walker.SWING_LEAD)])
        T = self.problem.pre_steps
        return FeedbackLaw(np.zeros((T, walker.NX)), np.tile(u0, (T, 1)), np.tile(K, (T, 1, 1)))

    def warm_start(self, grounds=(0.0,)) -> BranchedEventPolicy:
        """The natural swing law as the trunk and zero torques after the contact on every ground (the swing
        scenario's warm start: the natural step's controls up to the impact, zeros after)."""
        grounds = np.asarray(grounds, dtype=float)
        post = FeedbackLaw.open_loop(np.zeros((self.problem.post_steps, walker.NU)), walker.NX)
        return BranchedEventPolicy(grounds, self.natural_swing_law(), [post] * len(grounds))

    def event_policy(self, policy, reset_step: int) -> BranchedEventPolicy:
        """A fixed-step plan of the swing scenario (a :class:`rh_ddp.rollout.Policy` with its reset node at
        ``reset_step``) executed event-triggered (:func:`rh_ddp.events.fixed_step.fixed_step_event_policy`)."""
        return fixed_step_event_policy(policy.xs, policy.us, policy.Ks, reset_step, self.problem.pre_steps,
                                       self.problem.post_steps, self.problem.dt)


def terrain_step(u_max: float | None = None, extra_flight_steps: int = EXTRA_FLIGHT_STEPS,
                 reset_step: int = walker.SWING_RESET_STEP) -> WalkerTerrainStep:
    """The terrain step (module docstring) from the swing scenario's x0 ``reset_step`` periods before the natural
    touchdown; ``u_max``: both joints' torque bound |u_j| ≤ u_max (N m) on every period, held by the comb-tree
    solver (docs/design-terrain.md, eq. (T16))."""
    model, dt = walker.robot().model, walker.DT
    mode = StanceDynamics(model, [walker.STANCE_FOOT], dt=dt, actuation=list(walker.ACTUATED_JOINTS),
                          contact_type=PLANAR_XZ)
    running = QuadraticRunningCost(np.zeros((walker.NX, walker.NX)), walker.PAPER_WEIGHTS["torque"] * np.eye(walker.NU),
                                   x_ref=walker.X_REF)
    terminal = QuadraticTerminalCost(walker.terminal_weight_matrix(walker.PAPER_WEIGHTS), x_ref=walker.X_REF)
    start = walker.swing_x0(reset_step)
    box = None if u_max is None else (np.full(walker.NU, -float(u_max)), np.full(walker.NU, float(u_max)))
    problem = TouchdownProblem(mode, mode, LowestFootHeight(model, [walker.SWING_FOOT]),
                               ImpactAt(walker.impact_reset(PHYSICAL_FACTOR), np.zeros(walker.ND)), dt, start.x0, running, running,
                               terminal, start.reset_step + int(extra_flight_steps), POST_STEPS,
                               control_bounds=box)
    return WalkerTerrainStep(problem, start, VectorSpaceChart(model))
