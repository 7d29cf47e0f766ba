r"""An event-triggered plan of :mod:`rh_ddp.events` executed in MuJoCo as a robot would run it: the trunk (flight)
law by the clock until MuJoCo reports the first foot contact, then the post-impact law of the ground measured there,
its periods restarting at the contact (docs/design-terrain.md, "Time convention").

**The state.** At each control instant the controller reads MuJoCo's (qpos, qvel), maps it to Pinocchio's
free-flyer state by the plan's joint map (:class:`rh_ddp.sim.joint_map.JointMap`, joints matched by name) and then
to the events layer's Euclidean base chart (:meth:`rh_ddp.events.multibody.EulerBaseChart.from_free_flyer`: the base
orientation as Z–Y–X angles, the base's LOCAL twist as the chain's rates). :meth:`EventPolicyRunner.check_chart`
checks the whole chain (chart → free flyer → MuJoCo) against the events layer's own model: every impact foot's
position and velocity and the joints' free-flight accelerations under random torques, at random states, so a wrong
joint map, chart or motor map is refused before a run.

**The loop.** The flight law u_k = ū_k + K_k (x_k − x̄_k) at k = 0, 1, … from the measured chart state x_k, held
over the period's MuJoCo sub-steps (zero-order hold). The touchdown is MuJoCo's: the first sub-step at which a
sphere of an impact foot touches the terrain (:class:`rh_ddp.sim.run.ContactStepper`, the detection
``rh-ddp simulate`` uses). There the controller

1. *measures the ground* as the height of the lowest impact foot at the sub-step its contact is sensed (the centre
   of its sphere, which is its frame: the events layer's :class:`~rh_ddp.events.multibody.LowestFootHeight`), as a
   robot knows where its foot touched from its kinematics at the contact, not from a terrain map. MuJoCo's sphere
   touches when its centre reaches the ground, so the measurement is the true ground less how far the foot went in
   within that sub-step (its speed times 0.5 ms at most). The terrain offset itself is never read by the
   controller; the run records it beside the measurement;
2. *switches to the post-impact law* of that measured ground, :meth:`BranchedEventPolicy.post_law` (interpolated
   between the planned grounds that bracket it), indexed from the contact: w_j = w̄_j + K⁺_j (y_j − ȳ_j),
   j = 0 … N⁺ − 1, a new control period starting at the detected sub-step (MuJoCo's 0.5 ms detection stands in for
   the plan's sub-step fraction τ), and the terminal state y_{N⁺} N⁺ periods after the contact.

MuJoCo's motors clamp each torque to the plan's bound (their ``ctrlrange``), so MuJoCo executes the plan with its
torques saturated at the actuators' limits; the run keeps the commanded torques (``us_commanded``) and the applied
ones (``us_pre``, ``us_post``).

**What is compared** (:func:`run_cost`, :func:`sim_to_model_gap`): the cost (T7) as the plan computes it
(:class:`rh_ddp.events.problem.TouchdownProblem`'s flight cost at the flight samples, the touchdown period's weighted by
the fraction τ of it spent before MuJoCo's contact, the contact cost at the measured pre-impact state, the stance and
terminal costs at the stance samples; the callers pass the landing's ``task_problem``, whose costs leave the limits'
penalties out, as ``rh-ddp simulate`` does), and the state gap to the plan's own event-triggered rollout on the same
ground (:func:`rh_ddp.events.rollout.event_rollout`), the flight samples aligned by the clock and the stance samples by
the time since each one's own contact. MuJoCo's first stance sample y_0 is its state at the detected contact, whose feet
still move at their pre-impact speed (its soft contact stops them over the next milliseconds), where the plan's y_0 is
the state its rigid impact leaves; ``cost_plan_impact`` is the cost with that one sample replaced by the plan's impact
of MuJoCo's measured pre-impact state, and the gaps are given over the flight, over the stance, and over the stance from
one period after the contact on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
import pinocchio as pin

from ..legged.model import LWA
from .model import CHECK_TOL, SimModel, SimModelError
from .run import ContactStepper, SimRun


@dataclass
class EventSimRun:
    """One MuJoCo run of an event-triggered policy on the terrain ``ground`` (m, world z of the foot frames on it):
    the chart states at the flight control instants ``xs_pre`` (k_td + 1, nx) and the applied controls ``us_pre``;
    the touchdown period ``touchdown_index`` (None: no contact within the flight law's periods, or MuJoCo diverged
    first) and the fraction ``touchdown_fraction`` of it before the contact (sub-steps taken / sub-steps a period);
    the measured pre-impact state ``x_minus`` and the ground measured there; the stance samples ``xs_post``
    (N⁺ + 1, nx), y_0 at the contact, and their controls ``us_post``; the commanded torques of every period
    (``us_commanded``, before MuJoCo's motors clamp them); the contact measures (``measures``, a
    :class:`rh_ddp.sim.run.SimRun` whose trajectory fields are the same samples in free-flyer coordinates), and the
    impact feet's normal forces at every stance sub-step (``stance_normal_forces``, 0 for a foot off the ground)."""

    ground: float
    xs_pre: np.ndarray
    us_pre: np.ndarray
    touchdown_index: int | None
    touchdown_fraction: float
    x_minus: np.ndarray | None
    measured_ground: float
    xs_post: np.ndarray
    us_post: np.ndarray
    us_commanded: np.ndarray
    measures: SimRun
    diverged: bool = False
    stance_normal_forces: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (sub-steps, impact feet)

    @property
    def touchdown_time(self) -> float | None:
        """(k_td + τ) in periods from x0, None without a touchdown."""
        return None if self.touchdown_index is None else self.touchdown_index + self.touchdown_fraction


class EventPolicyRunner(ContactStepper):
    """Runs an event-triggered policy (``policy.pre``, ``policy.post_law(measured ground)``: an
    :class:`rh_ddp.events.policy.BranchedEventPolicy` or :class:`~rh_ddp.events.policy.EventPolicy`) of the
    landing ``landing`` (its ``problem``, ``chart`` and ``ground``: :class:`rh_ddp.events.legged_landing.LeggedLanding`,
    or :class:`rh_ddp.robots.two_link_walker_terrain.WalkerTerrainStep`) in the MuJoCo model ``sim`` of the same
    robot (:func:`rh_ddp.sim.replay.sim_model_of`). ``check``: run :meth:`check_chart` first.

    A reset that renames the state's coordinates (the walker's legs swapping roles:
    :meth:`rh_ddp.events.reset.Reset.relabelling_matrix` L) is undone by the controller after the contact, as
    ``rh-ddp simulate`` does for a fixed-step plan: the stance law reads L x of the measured physical state x, and its
    torques w, generalised forces on the renamed coordinates, reach the motors as L_vᵀ w (L_v: L's velocity block)."""

    def __init__(self, sim: SimModel, landing, policy, *, check: bool = True):
        feet = list(landing.problem.foot.frames)
        missing = [f for f in feet if f not in sim.frame_geoms]
        if missing:
            raise SimModelError(f"the MuJoCo model has no contact sphere at the impact foot {missing[0]!r}.")
        if abs(sim.ground_height - landing.ground) > 1e-12:
            raise SimModelError(f"the MuJoCo model's ground is at {sim.ground_height:g} m and the landing's at "
                                f"{landing.ground:g} m.")
        super().__init__(sim, [{g for f in feet for g in sim.frame_geoms[f]}])
        self.landing, self.problem, self.chart, self.policy = landing, landing.problem, landing.chart, policy
        self.nb = sim.pin_model.nv - self.problem.nu  # the base's velocity coordinates (6), unactuated
        if sorted(np.asarray(sim.actuator_dofs).tolist()) != list(range(self.nb, sim.pin_model.nv)):
            raise SimModelError("the MuJoCo model's motors are not on the joints the events layer's controls drive "
                                "(every joint after the base).")
        self._free = sim.pin_model.createData()
        self.relabel = self.problem.reset.relabelling_matrix()
        # after a relabelling: the stance torques' generalised forces on the physical coordinates (L_vᵀ), and back
        self._stance_forces = self._stance_torques = None
        if self.relabel is not None:
            nv = sim.pin_model.nv
            self._stance_forces = self.relabel[nv:, nv:].T
            self._stance_torques = np.linalg.inv(self._stance_forces)
            if np.abs(self._stance_forces[:self.nb, self.nb:]).max() > 1e-12:
                raise SimModelError("after the impact's relabelling the plan's torques act on coordinates that have no "
                                    "motor: rh-ddp simulate cannot apply them as motor torques.")
        if check:
            self.check_chart()

    # -- coordinates --------------------------------------------------------------------------------------------------
    def measure(self, data, relabelled: bool = False) -> np.ndarray:
        """MuJoCo's state as the events layer's chart state (nx = 2 nv); ``relabelled``: renamed by the reset's
        relabelling (the stance law's coordinates)."""
        x = self.chart.from_free_flyer(self.sim.joint_map.from_mujoco(data.qpos, data.qvel))
        return self.relabel @ x if relabelled and self.relabel is not None else x

    def place(self, data, x: np.ndarray) -> None:
        """Set MuJoCo's state to the chart state ``x`` (and compute its kinematics and sensors)."""
        data.qpos[:], data.qvel[:] = self.sim.joint_map.to_mujoco(self.chart.to_free_flyer(x))
        mujoco.mj_forward(self.sim.mj_model, data)

    def motor_torques(self, u: np.ndarray, relabelled: bool = False) -> np.ndarray:
        """MuJoCo's ``ctrl`` for the events layer's control u (the torques on the joints after the base; with
        ``relabelled``, on the coordinates the reset renamed)."""
        tau = np.zeros(self.sim.pin_model.nv)
        tau[self.nb:] = u
        if relabelled and self._stance_forces is not None:
            tau = self._stance_forces @ tau
        return tau[self.sim.actuator_dofs]

    def check_chart(self, samples: int = 3, seed: int = 0, tol: float = CHECK_TOL) -> float:
        """The chart → free flyer → MuJoCo chain against the events layer's model, at x0 and ``samples`` random
        states around it: each impact foot's position and velocity in MuJoCo (its site) and in the Euclidean model
        (its frame, LOCAL_WORLD_ALIGNED), the round trip MuJoCo → chart, and the joints' free-flight accelerations
        under random torques through :meth:`motor_torques` (MuJoCo's without contacts or torque limits against the
        events layer's flight mode: the torques reach the joints the plan means, on the same inertias).
        SimModelError naming what differs by more than ``tol`` (relative); returns the largest difference."""
        rng = np.random.default_rng(seed)
        p = self.problem
        data = mujoco.MjData(self.sim.mj_model)
        worst = 0.0
        states = [p.x0] + [p.x0 + np.concatenate([0.2 * rng.standard_normal(p.nx // 2),
                                                   rng.standard_normal(p.nx // 2)]) for _ in range(samples)]
        for x in states:
            self.place(data, x)
            scale = 1.0 + np.abs(x).max()
            worst = max(worst, self._check_feet(data, x, scale, tol))
            back = np.abs(self.measure(data) - x).max() / scale
            worst = max(worst, back)
            if not back <= tol:
                raise SimModelError(f"MuJoCo's state read back into the chart differs from the state set by {back:.3g} "
                                    f"(relative; tolerance {tol:g}).")
        for x in states:  # the kinematics first: a wrong joint map is named as one
            self.place(data, x)
            worst = max(worst, self._check_accelerations(data, x, rng.standard_normal(p.nu), tol))
        return worst

    def _check_feet(self, data, x, scale: float, tol: float) -> float:
        p = self.problem
        model, pdata, nv = p.foot.model, p.foot.data, p.nx // 2
        pin.forwardKinematics(model, pdata, x[:nv], x[nv:])
        pin.updateFramePlacements(model, pdata)
        velocity, worst = np.zeros(6), 0.0
        for frame, fid in zip(p.foot.frames, p.foot.fids):
            site = self.sim.frame_sites[frame]
            mujoco.mj_objectVelocity(self.sim.mj_model, data, mujoco.mjtObj.mjOBJ_SITE, site, velocity, 0)
            position = np.abs(data.site_xpos[site] - pdata.oMf[fid].translation).max() / scale
            speed = np.abs(velocity[3:] - pin.getFrameVelocity(model, pdata, fid, LWA).linear).max() / scale
            worst = max(worst, position, speed)
            if not (position <= tol and speed <= tol):
                raise SimModelError(f"the MuJoCo model's foot {frame!r} is not where the events layer's chart puts it "
                                    f"(position {position:.3g}, velocity {speed:.3g}, relative; tolerance {tol:g}): "
                                    f"the joint map or the chart is wrong.")
        return worst

    def _check_accelerations(self, data, x, u, tol: float) -> float:
        m, p = self.sim.mj_model, self.problem
        saved_flags, saved_limits = m.opt.disableflags, m.actuator_ctrllimited.copy()
        m.opt.disableflags = saved_flags | int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        m.actuator_ctrllimited[:] = 0
        try:
            data.ctrl[:] = self.motor_torques(u)
            mujoco.mj_forward(m, data)
            joints = self.sim.joint_map.dof_of_velocity()[self.nb:]
            nv, tau = p.nx // 2, np.zeros(p.nx // 2)  # the robot without contacts: Pinocchio's ABA of the same torques
            tau[self.nb:] = u
            a = pin.aba(p.foot.model, p.foot.data, x[:nv], x[nv:], tau)[self.nb:]
            diff = np.abs(data.qacc[joints] - a).max() / (1.0 + np.abs(a).max())
        finally:
            m.opt.disableflags, m.actuator_ctrllimited[:] = saved_flags, saved_limits
            data.ctrl[:] = 0.0
        if not diff <= tol:
            raise SimModelError(f"under the same torques MuJoCo's free-flight joint accelerations differ from the events "
                                f"layer's by {diff:.3g} (relative; tolerance {tol:g}): the motors' map or the model is "
                                f"wrong.")
        return float(diff)

    # -- one run ------------------------------------------------------------------------------------------------------
    def run(self, terrain_offset: float = 0.0) -> EventSimRun:
        """The policy from the plan's x0 onto the terrain ``terrain_offset`` (m) above the plan's ground (module
        docstring)."""
        sim, p = self.sim, self.problem
        sim.set_ground(sim.ground_height + terrain_offset)
        data = sim.new_data()
        self.place(data, p.x0)
        self.arm(data, 0)
        measures = SimRun(np.empty((0, sim.joint_map.nq + sim.joint_map.nv)), np.empty((0, p.nu)),
                          np.empty((0, sim.joint_map.nq + sim.joint_map.nv)))
        slip_start = np.full((len(self.sensors.geoms), 2), np.nan)
        xs, us, commanded = [], [], []
        ground = sim.ground_height + sim.terrain_offset
        steps_pre = min(self.policy.pre.steps, p.pre_steps)
        for k in range(steps_pre):
            x = self.measure(data)
            xs.append(x)
            touched, steps, diverged = self._hold(data, self.policy.pre.control(k, x), 0, measures, slip_start,
                                                  us, commanded)
            if diverged:
                return self._finish(ground, xs, us, None, 0.0, None, math.nan, [], [], commanded, measures, True)
            if touched:
                x_minus = self.measure(data)
                measures.touchdown_times.append(float(data.time))
                measures.touchdown_steps.append(k)
                measures.touchdown_speed = self.impact_speed(data, self.impacting[0])
                measured = float(self.impacting_heights(self.rows[steps - 1], 0).min())
                ys, ws, diverged, forces = self._stance(data, self.policy.post_law(measured), measures, slip_start,
                                                        commanded)
                out = self._finish(ground, xs, us, k, steps / sim.substeps, x_minus, measured, ys, ws, commanded,
                                   measures, diverged)
                out.stance_normal_forces = forces
                return out
        measures.missed_touchdown = True
        return self._finish(ground, xs, us, None, 0.0, None, math.nan, [], [], commanded, measures, False)

    def _hold(self, data, u, r: int, measures: SimRun, slip_start, applied: list, commanded: list):
        """One control period with u held (the motors clamp it) before the touchdown (r = 0) or after it (r = 1, in
        the relabelled coordinates): (touched, sub-steps taken, diverged)."""
        commanded.append(np.asarray(u, dtype=float))
        data.ctrl[:] = self.motor_torques(u, relabelled=r == 1)
        applied.append(self._applied(data, relabelled=r == 1))
        touched, steps, diverged = self.period(data, r)
        self.record_contacts(measures, slip_start, self.rows[:steps], self.speeds[:steps])
        return touched, steps, diverged

    def _applied(self, data, relabelled: bool = False) -> np.ndarray:
        """The torques MuJoCo's motors apply for the present ``ctrl``, in the events layer's control order (with
        ``relabelled``, on the renamed coordinates: the inverse of :meth:`motor_torques`'s map)."""
        ctrl = np.array(data.ctrl, dtype=float)
        limited = self.sim.mj_model.actuator_ctrllimited.astype(bool)
        lo, hi = self.sim.mj_model.actuator_ctrlrange.T
        ctrl[limited] = np.clip(ctrl[limited], lo[limited], hi[limited])
        tau = np.zeros(self.sim.pin_model.nv)
        tau[self.sim.actuator_dofs] = ctrl
        if relabelled and self._stance_torques is not None:
            tau = self._stance_torques @ tau
        return tau[self.nb:]

    def _stance(self, data, post, measures: SimRun, slip_start, commanded: list):
        """The post-impact law from the contact, its periods counted from there: (y_0 … y_{N⁺}, w_0 … w_{N⁺−1},
        diverged, the impact feet's normal forces (sub-steps, feet))."""
        ys, ws, forces = [], [], []
        for j in range(self.problem.post_steps):
            y = self.measure(data, relabelled=True)
            ys.append(y)
            _, steps, diverged = self._hold(data, post.control(j, y), 1, measures, slip_start, ws, commanded)
            forces.append(self.impacting_normal_forces(self.rows[:steps], 0))
            if diverged:
                return ys, ws, True, np.vstack(forces)
        ys.append(self.measure(data, relabelled=True))
        return ys, ws, False, np.vstack(forces)

    def _finish(self, ground, xs, us, k_td, tau, x_minus, measured, ys, ws, commanded, measures, diverged):
        nx, nu = self.problem.nx, self.problem.nu
        xs_post = np.array(ys).reshape(-1, nx)
        samples = np.vstack([np.array(xs).reshape(-1, nx), xs_post])
        measures.xs = self.chart.trajectory_to_free_flyer(samples)
        physical = samples if self.relabel is None else \
            np.vstack([np.array(xs).reshape(-1, nx), np.linalg.solve(self.relabel, xs_post.T).T])
        measures.physical_xs = self.chart.trajectory_to_free_flyer(physical)
        measures.us = np.vstack([np.array(us).reshape(-1, nu), np.array(ws).reshape(-1, nu)])
        measures.diverged = bool(diverged)
        pre_len = len(xs) if k_td is None else k_td + 1
        return EventSimRun(float(ground), np.array(xs).reshape(-1, nx)[:pre_len], np.array(us).reshape(-1, nu),
                           k_td, float(tau), x_minus, float(measured), xs_post, np.array(ws).reshape(-1, nu),
                           np.array(commanded).reshape(-1, nu), measures, bool(diverged))


# -- what the run did, against the plan -----------------------------------------------------------------------------
def completed(run: EventSimRun, post_steps: int) -> bool:
    """Whether the run touched down and ran every stance period without diverging."""
    return run.touchdown_index is not None and not run.diverged and len(run.xs_post) == post_steps + 1


def fell(landing, run: EventSimRun) -> bool:
    """A fall: MuJoCo diverged, no contact came within the flight law's periods, or the config's fall rule on the
    samples (:meth:`rh_ddp.events.legged_landing.LeggedLanding.falls`)."""
    return run.diverged or run.touchdown_index is None or landing.falls(run)


def cost_terms(problem, run: EventSimRun, plan_impact: bool = False) -> dict:
    """The cost (T7) of the run as the plan computes it (module docstring), with the applied torques, by part:
    ``flight`` (the periods before the touchdown period), ``touchdown`` (that period's flight cost weighted by τ, and
    the contact cost at the measured x⁻), ``first_stance`` (the stance cost at y_0, MuJoCo's state at the contact),
    ``stance`` (the other stance periods) and ``terminal``. With ``plan_impact`` y_0 is replaced by the plan's impact of
    the measured pre-impact state. Every part +inf for a run that did not complete (:func:`completed`)."""
    names = ("flight", "touchdown", "first_stance", "stance", "terminal")
    if not completed(run, problem.post_steps):
        return dict.fromkeys(names, math.inf)
    k = run.touchdown_index
    ys = np.array(run.xs_post, copy=True)
    if plan_impact:
        ys[0] = problem.reset.apply(run.x_minus)
    with np.errstate(all="ignore"):
        touchdown = run.touchdown_fraction * problem.running_cost(False, run.xs_pre[k], run.us_pre[k])
        if problem.contact_cost is not None:
            touchdown += float(problem.contact_cost.value(run.x_minus))
        parts = (sum(problem.running_cost(False, x, u) for x, u in zip(run.xs_pre[:k], run.us_pre[:k])), touchdown,
                 problem.running_cost(True, ys[0], run.us_post[0]),
                 sum(problem.running_cost(True, y, w) for y, w in zip(ys[1:-1], run.us_post[1:])),
                 problem.terminal(ys[-1]))
    return {n: float(v) if math.isfinite(v) else math.inf for n, v in zip(names, parts)}


def run_cost(problem, run: EventSimRun, plan_impact: bool = False) -> float:
    """The cost (T7) of the run as the plan computes it: the sum of :func:`cost_terms` (+inf for a run that did not
    complete or whose samples are not finite)."""
    total = sum(cost_terms(problem, run, plan_impact).values())
    return float(total) if math.isfinite(total) else math.inf


@dataclass
class Gap:
    """The largest chart-state distance ‖x_MuJoCo − x_plan‖ between a run and the plan's rollout on the same ground:
    over the flight samples both have (aligned by the clock), over the stance samples (aligned from each one's own
    contact), and over the stance from ``after`` periods after the contact on; with the configuration alone
    (``*_q``) beside it. +inf where one has samples the other lacks for lack of a finite state."""

    flight: float
    stance: float
    stance_after: float
    flight_q: float
    stance_q: float
    after: int = 1
    per_stance_period: list = field(default_factory=list)


def sim_to_model_gap(run: EventSimRun, roll, after: int = 1) -> Gap:
    """:class:`Gap` between the MuJoCo run ``run`` and the plan's event-triggered rollout ``roll``
    (:class:`rh_ddp.events.rollout.EventRollout`) on the same ground."""
    nv = run.xs_pre.shape[1] // 2 if len(run.xs_pre) else roll.xs_pre.shape[1] // 2
    k = min(len(run.xs_pre), len(roll.xs_pre))

    def dist(a, b, cols=slice(None)):
        return np.linalg.norm(a[:, cols] - b[:, cols], axis=1) if len(a) else np.zeros(0)

    flight, flight_q = dist(run.xs_pre[:k], roll.xs_pre[:k]), dist(run.xs_pre[:k], roll.xs_pre[:k], slice(0, nv))
    if roll.touchdown_index is None or run.touchdown_index is None:
        missing = (roll.touchdown_index is None) != (run.touchdown_index is None)
        inf = math.inf if missing else 0.0
        return Gap(_max(flight), inf, inf, _max(flight_q), inf, after, [])
    j = min(len(run.xs_post), len(roll.xs_post))
    stance = dist(run.xs_post[:j], roll.xs_post[:j])
    stance_q = dist(run.xs_post[:j], roll.xs_post[:j], slice(0, nv))
    short = j < len(roll.xs_post)
    inf_if_short = math.inf if short else 0.0
    return Gap(_max(flight), max(_max(stance), inf_if_short), max(_max(stance[after:]), inf_if_short),
               _max(flight_q), max(_max(stance_q), inf_if_short), after, stance.tolist())


def _max(values) -> float:
    values = np.asarray(values, dtype=float)
    if not len(values):
        return 0.0
    return float(values.max()) if np.all(np.isfinite(values)) else math.inf
