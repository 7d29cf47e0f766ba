"""A legged landing from a config, as a touchdown problem of the events layer: the config's robot, x0, costs, dt
and horizon, with the touchdown triggered where the lowest foot meets the ground instead of at the config's reset
step (docs/design-terrain.md, "The legged robot").

The config's problem (:func:`rh_ddp.config.load_config`) is a fixed-step landing on a free-flyer model: flight
from x0 for ``reset_step`` nodes, the impact onto the config's impact feet, stance on its after-impact feet to the
horizon; or a step (a trot's: ``[contacts] before`` on the ground from the start), whose mode before the touchdown
holds those feet as the stance mode holds its own, the impact then holding every after-impact foot (the held ones
stay, the touching-down ones stop). Here the same robot is rebuilt on the Euclidean base chart (:mod:`rh_ddp.events.multibody`), x0 and the
references mapped through :class:`~rh_ddp.events.multibody.EulerBaseChart`, the quadratic state and control
weights kept (diagonal, each coordinate's weight on its chart coordinate: the base orientation's on the Z–Y–X
angles, the base velocities' on the chart's rates, which agree with the free-flyer's tangent coordinates to first
order at a level base), and the flight periods allowed beyond the config's reset step by ``extra_flight_steps``
(a lower ground lands later). The stance phase lasts the config's post-impact nodes, counted from the contact.
The config's fall rule is applied to the rollouts mapped back to the free-flyer model. The config's
``touchdown_constraint`` (every impact foot on the ground at the impact) becomes a penalty on the feet's spread at
the contact (:class:`~rh_ddp.events.multibody.LevelFeetCost`): the touchdown fires at the lowest foot, and all the
impact feet are stopped there, so a foot left above the ground would be held in the air.

The config's torque bounds (its ``[limits]``, :attr:`rh_ddp.problem.HybridProblem.u_bounds`) are the touchdown
problem's control box, held by the comb-tree solver in every period, flight and stance (docs/design-terrain.md,
eq. (T16)). Its joint speed limits are held on every period's state and on the pre-impact state, and its touchdown
speed limit on every impact foot at the contact (:mod:`rh_ddp.events.limits`, the fixed-step plans' penalties),
and its contact-force limits (``[limits] contact_forces``: the friction cone and the least normal force) on every
stance period by RH-DDP's exterior penalty (:class:`rh_ddp.legged.ContactForcePenalty` on the stance mode's contact
dynamics); ``force_free_problem`` is the same problem without them, which a solve meets first. Not carried over:
frame-target costs.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..config.sections import SolverSection, TerrainSection
from ..costs import QuadraticRunningCost, QuadraticTerminalCost
from ..legged.force_limits import ContactForcePenalty
from ..legged.robot import load_example_robot
from ..legged.tasks import mode_pd_gains
from ..penalties import task_cost
from ..speed_limits import frame_velocities, joint_speed_ratio
from .limits import PreImpactSpeedLimits, contact_costs, with_joint_speed_limits
from .multibody import (BASE_CHAIN, EulerBaseChart, FlightDynamics, LevelFeetCost, LowestFootHeight, RigidImpact,
                        StanceDynamics, euclidean_floating_base)
from .policy import BranchedEventPolicy, FeedbackLaw
from .problem import TouchdownProblem
from .rollout import EventRollout, event_rollout


@dataclass
class LeggedLanding:
    """The touchdown problem built from a config, the chart to the config's free-flyer model, the feet's ground
    height (the foot frames' z when they stand on the nominal ground), the fall rule on Euclidean trajectories, the
    stance mode (for its contact forces), the torque limits of the config (None: none; the problem's control box
    when given), the PD warm start, the weight of the feet's spread at the contact (0: not costed) and the speed
    limits held at the pre-impact state (None: none), the same problem without the contact-force limits (None:
    the config holds none) and the task's own (every limit's penalty taken off, the feet's spread kept: the cost a
    run in MuJoCo is measured by, as ``rh-ddp simulate`` leaves the limits' penalties out), and the feet on the
    ground before the touchdown (``held_feet``: a step, e.g. a trot's stance pair, whose mode before the touchdown is
    :class:`~rh_ddp.events.multibody.StanceDynamics` on them; empty: a landing from free flight)."""

    problem: TouchdownProblem
    chart: EulerBaseChart
    ground: float
    stance: StanceDynamics
    falls_free_flyer: Callable | None
    torque_limit: np.ndarray | None
    pd_gains: tuple[np.ndarray, np.ndarray]  # (k_p, k_d) per actuated joint
    x_ref: np.ndarray
    u_ref: np.ndarray
    level_feet_weight: float = 0.0
    speed_limits: PreImpactSpeedLimits | None = None
    force_free_problem: TouchdownProblem | None = None
    task_problem: TouchdownProblem | None = None
    held_feet: tuple = ()

    def falls(self, roll: EventRollout) -> bool:
        """The config's fall rule on the rollout (flight and stance states), mapped to the free-flyer model; a
        rollout that never lands counts as a fall."""
        if roll.touchdown_index is None:
            return True
        if self.falls_free_flyer is None:
            return False
        xs = np.vstack([roll.xs_pre, roll.xs_post])
        return bool(self.falls_free_flyer(self.chart.trajectory_to_free_flyer(xs)[None])[0])

    def touchdown_speed(self, x: np.ndarray) -> float:
        """The largest speed (m/s, world-aligned linear velocity) of an impact foot at the chart state x."""
        foot = self.problem.foot
        return float(np.linalg.norm(frame_velocities(foot.model, foot.data, foot.fids, x), axis=1).max())

    def joint_speed_ratio(self, xs: np.ndarray) -> float:
        """max |v_j| / w_j over the chart states xs and the joints with a speed limit (nan: none held)."""
        if self.speed_limits is None:
            return float("nan")
        nv = self.problem.nx // 2
        limits = np.full(nv, np.inf)
        limits[self.speed_limits.joints] = self.speed_limits.joint_limits
        return joint_speed_ratio(xs, nv, limits)

    def joint_pd_gains(self) -> np.ndarray:
        """K (nu, nx) of the config's PD law on the joints, u = k_p (q_ref − q) − k_d v as u = K (x − x_ref) with
        zero joint velocity in x_ref; zero on the base."""
        p = self.problem
        nb, nv = len(BASE_CHAIN), p.nx // 2
        kp, kd = (np.broadcast_to(np.asarray(g, dtype=float), (p.nu,)) for g in self.pd_gains)
        K = np.zeros((p.nu, p.nx))
        K[:, nb:nv] = -np.diag(kp)
        K[:, nv + nb:] = -np.diag(kd)
        return K

    def waiting_for_the_ground(self, policy: BranchedEventPolicy, last: int) -> BranchedEventPolicy:
        """``policy`` with its flight law after period ``last`` (the last period in which a planned ground touches
        down) waiting for the contact. No planned ground reaches those periods, so the solve gives them no step and
        no gains (eqs. (T11)–(T13) run to the last touchdown period) and they keep what an earlier iterate left
        there; a ground lower than every planned one, or a touchdown that MuJoCo or a robot makes later than the
        plan's model, executes them (docs/design-terrain.md, "Waiting for the ground"):

        - from free flight, the posture of the lowest planned ground's touchdown: zero feed-forward (the joints need
          no torque to keep their posture in free fall) and the config's joint PD gains about that pre-impact
          state's joint positions at rest;
        - on a step's held feet, period ``last``'s law continued: its feed-forward and gains held (the held legs
          keep bearing the robot, the swing goes on to the ground), its reference carried on by the model's flight
          step under that feed-forward, so that on it no gain acts.

        On the planned grounds nothing changes."""
        pre = policy.pre
        if last + 1 >= pre.steps:
            return policy
        p = self.problem
        xs, us, Ks = pre.xs.copy(), pre.us.copy(), pre.Ks.copy()
        if self.held_feet:
            for k in range(last + 1, pre.steps):
                xs[k] = p.flight_step(xs[k - 1], p.clamp(us[last]))
                us[k], Ks[k] = us[last], Ks[last]
        else:
            lowest = event_rollout(p, policy.scenario(int(np.argmin(policy.grounds))), float(np.min(policy.grounds)))
            posture = lowest.touchdown.x_minus.copy()
            posture[p.nx // 2 + len(BASE_CHAIN):] = 0.0  # the joints at rest
            xs[last + 1:], us[last + 1:], Ks[last + 1:] = posture, 0.0, self.joint_pd_gains()
        return BranchedEventPolicy(policy.grounds, FeedbackLaw(xs, us, Ks), list(policy.posts))

    def pd_laws(self) -> tuple[FeedbackLaw, FeedbackLaw]:
        """The config's PD warm start as affine laws: zero torque in free flight (the config lifts x0 so that the
        zero-torque fall lands at its reset step), then u = u_ref + k_p (q_ref − q) − k_d v on the joints: the fixed-step plan's
        PD warm start (:func:`rh_ddp.legged.tasks.pd_warm_start`), a step's included (its held legs give way
        under zero torque until the lifted feet meet the ground)."""
        p = self.problem
        K = self.joint_pd_gains()
        pre = FeedbackLaw.open_loop(np.zeros((p.pre_steps, p.nu)), p.nx)
        post = FeedbackLaw(np.tile(self.x_ref, (p.post_steps, 1)), np.tile(self.u_ref, (p.post_steps, 1)),
                           np.tile(K, (p.post_steps, 1, 1)))
        return pre, post


def _level_feet(model, feet, doc: dict, weight: float | None):
    """The contact cost of the feet's spread, or None (weight 0, or no ``touchdown_constraint`` in the config)."""
    if weight is None:
        weight = LEVEL_FEET_WEIGHT if doc.get("contacts", {}).get("touchdown_constraint", False) else 0.0
    return LevelFeetCost(model, feet, weight) if weight > 0 and len(feet) > 1 else None


def _quadratic_weights(cost, source: str):
    """(Q, R or None, x_ref, u_ref or None) of a config's cost, through its penalty wrappers (``base``)."""
    while not hasattr(cost, "Q") and not hasattr(cost, "Qf"):
        if not hasattr(cost, "base"):
            raise ValueError(f"{source}: the cost {type(cost).__name__} is not a quadratic state cost.")
        cost = cost.base
    if getattr(cost, "frame_terms", None):
        raise ValueError(f"{source}: [costs] frame targets are not carried by the legged touchdown problem.")
    Q = cost.Q if hasattr(cost, "Q") else cost.Qf
    if not np.array_equal(Q, np.diag(np.diag(Q))):
        raise ValueError(f"{source}: [costs] state weights that are not diagonal cannot be carried to the Euler "
                         f"chart.")
    return Q, getattr(cost, "R", None), cost.x_ref, getattr(cost, "u_ref", None)


#: The weight of :class:`~rh_ddp.events.multibody.LevelFeetCost` (per m²) that stands in for a config's
#: ``touchdown_constraint``: one foot 1 mm above three level ones costs 0.075.
LEVEL_FEET_WEIGHT = 1e5


def landing_from_config(config, extra_flight_steps: int = TerrainSection.extra_flight_steps,
                        post_steps: int | None = None, level_feet_weight: float | None = None) -> LeggedLanding:
    """The legged touchdown problem of a config with one impact from free flight (a landing), on the robot of
    ``[robot] name`` (example-robot-data). ``post_steps``: the stance periods after the contact (default the
    config's nodes after its impact; fewer for a quick check). ``level_feet_weight``: the weight of the feet's
    spread at the contact (:class:`~rh_ddp.events.multibody.LevelFeetCost`), by default :data:`LEVEL_FEET_WEIGHT`
    when the config holds ``[contacts] touchdown_constraint``, else 0 (no such cost)."""
    nominal = config.nominal_problem
    if len(nominal.reset_steps) != 1:
        raise ValueError(f"{config.source}: the touchdown problem needs exactly one impact, the config has "
                         f"{len(nominal.reset_steps)}.")
    m = int(nominal.reset_steps[0])
    flight_node, stance_node = nominal.nodes[0], nominal.nodes[m + 1]
    held = list(flight_node.dynamics.contact_frames)  # the feet on the ground before the touchdown (a step)
    missing = [f for f in held if f not in stance_node.dynamics.contact_frames]
    if missing:
        raise ValueError(f"{config.source}: the foot {missing[0]!r} of [contacts] before is not in [contacts] after: "
                         f"the touchdown problem keeps the feet on the ground through the touchdown.")
    doc = tomllib.loads(config.text)
    name = doc.get("robot", {}).get("name")
    if name is None:
        raise ValueError(f"{config.source}: [robot] name (an example-robot-data robot) is needed for the Euclidean "
                         f"base chart.")
    free = flight_node.dynamics.model
    model = euclidean_floating_base(load_example_robot(name).urdf)
    chart = EulerBaseChart(free, model)
    impact = nominal.reset_node(0).reset
    feet = [f for f in impact.contact_frames if f not in held]  # the touching-down feet (every one, from flight)
    stance_frames = list(stance_node.dynamics.contact_frames)
    dt = float(config.dt)
    omega = stance_node.dynamics.Kd / 2.0
    contact_type = stance_node.dynamics.contact_type
    flight = StanceDynamics(model, held, dt=dt, baumgarte_omega=omega, contact_type=contact_type) if held else \
        FlightDynamics(model)
    stance = StanceDynamics(model, stance_frames, dt=dt, baumgarte_omega=omega, contact_type=contact_type)
    Q, R, x_ref_ff, u_ref = _quadratic_weights(flight_node.cost, config.source)
    Q_s, R_s, _, u_ref_s = _quadratic_weights(stance_node.cost, config.source)
    Qf, _, xf_ref_ff, _ = _quadratic_weights(nominal.terminal_cost, config.source)
    x_ref, xf_ref = chart.from_free_flyer(x_ref_ff), chart.from_free_flyer(xf_ref_ff)
    box = _control_box(nominal, config.source)
    joint_limits = config.joint_speed_limits
    nv = model.nv
    flight_cost = QuadraticRunningCost(Q, R, x_ref=x_ref, u_ref=u_ref)
    stance_cost = QuadraticRunningCost(Q_s, R_s, x_ref=x_ref, u_ref=u_ref_s)
    forced = None if config.contact_force_limits is None else \
        ContactForcePenalty(stance_cost, stance.contacts, config.contact_force_limits)
    # a step's feet on the ground before the touchdown hold the same limits
    forced_flight = None if forced is None or not held else \
        ContactForcePenalty(flight_cost, flight.contacts, config.contact_force_limits)
    if joint_limits is not None:
        flight_cost = with_joint_speed_limits(flight_cost, nv, joint_limits)
        stance_cost = with_joint_speed_limits(stance_cost, nv, joint_limits)
        forced = None if forced is None else with_joint_speed_limits(forced, nv, joint_limits)
        forced_flight = None if forced_flight is None else with_joint_speed_limits(forced_flight, nv, joint_limits)
    speeds = PreImpactSpeedLimits(model, feet, joint_limits, config.max_touchdown_speed)
    level = _level_feet(model, feet, doc, level_feet_weight)
    # the impact onto every foot on the ground after it: the touching-down feet stop, the held ones stay held
    free = TouchdownProblem(flight, stance, LowestFootHeight(model, feet), RigidImpact(model, stance_frames), dt,
                               chart.from_free_flyer(nominal.x0), flight_cost, stance_cost,
                               QuadraticTerminalCost(Qf, x_ref=xf_ref), m + int(extra_flight_steps),
                               nominal.horizon - m - 1 if post_steps is None else int(post_steps),
                               contact_costs(level, speeds),
                               control_bounds=box)
    # [limits] contact_forces on the stance periods (RH-DDP's exterior penalty), solved after the problem without
    # them (:func:`rh_ddp.events.solo12_terrain.solve_grounds`)
    limited = {name: cost for name, cost in (("stance_cost", forced), ("flight_cost", forced_flight))
               if cost is not None}
    problem = free.with_costs(**limited) if limited else free
    torque = None if box is None else np.maximum(np.abs(box[0]), np.abs(box[1]))
    gains = SolverSection.read(doc, config.source)[0].warm_start_gains
    if isinstance(gains, str):  # "auto": per joint, as the fixed-step plan's PD has them in its mode after the impact
        gains = mode_pd_gains(stance_node.dynamics, nominal.x0[:stance_node.dynamics.model.nq], stance_node.dynamics.B, gains)
    return LeggedLanding(problem, chart, float(config.ground_height), stance, config.falls,
                         None if torque is None or not np.all(np.isfinite(torque)) else torque,
                         gains, x_ref, np.asarray(u_ref_s, dtype=float),
                         0.0 if level is None else level.weight, speeds if speeds.holds_anything else None,
                         None if forced is None else free,
                         problem.with_costs(flight_cost=task_cost(problem.flight_cost),
                                            stance_cost=task_cost(problem.stance_cost), contact_cost=level),
                         held_feet=tuple(held))


def _control_box(nominal, source: str) -> tuple[np.ndarray, np.ndarray] | None:
    """The config's control bounds as one box for every period, None without any: the same on every node that
    has a control (the reset nodes' rows are ±inf and carry none)."""
    if nominal.u_bounds is None:
        return None
    lo, hi = (np.asarray(b, dtype=float) for b in nominal.u_bounds)
    rows = [k for k, node in enumerate(nominal.nodes) if node.has_control]
    if not (np.all(lo[rows] == lo[rows[0]]) and np.all(hi[rows] == hi[rows[0]])):
        raise ValueError(f"{source}: the control bounds differ between nodes; the touchdown problem holds one box "
                         f"for every period.")
    return lo[rows[0]].copy(), hi[rows[0]].copy()
