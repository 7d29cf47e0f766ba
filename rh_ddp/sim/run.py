r"""A stored policy executed in MuJoCo as the robot would run it.

**The control loop.** At the plan's control rate (its dt) the controller measures MuJoCo's state, maps it to
Pinocchio's coordinates (:class:`rh_ddp.sim.joint_map.JointMap`, then any relabelling of the resets already passed:
the plan's coordinates), and computes the plan's law u = ū_k + K_k (x ⊖ x̄_k) with the plan's state difference
(:meth:`rh_ddp.legged.MultibodyState.difference`), or the adaptive policy's blend
(:class:`rh_ddp.adaptive_policy.ImpactAdaptivePolicy`), clipped to the plan's torque limits at k. The torque is held
over the MuJoCo sub-steps of the period (zero-order hold).

**Touchdown** is detected from MuJoCo's contacts, not from the planned step: the first sub-step at which a sphere
of a frame the next reset strikes (a frame in contact after it and not before) touches the ground *after it has
been off it* since the previous reset (or the start). A trot's feet that lift off at one reset and strike at the next
stand on the ground when the first happens: their contact then is the stance they are leaving, not the touchdown
(counted as one, it skipped the whole swing); "off" is its sphere :data:`LIFT_OFF_HEIGHT` above the ground, so that
a foot that skims or chatters on its stance (MuJoCo's soft contact breaks and remakes for a sub-step) has not yet
lifted off. A foot that has not left the ground when the plan's touchdown step
comes has its touchdown then (it stayed down: the plan's time). Then:

1. the impact disturbance d of that reset is applied to MuJoCo's velocity *relative to the nominal*, as the plan's
   reset model defines it: MuJoCo's velocity gets R(x⁻, d) − R(x⁻, 0) added, the difference the plan's own reset
   (impact, relabelling, disturbance — e.g. :class:`rh_ddp.legged.VelocityDisturbance`'s scale or offset of
   chosen velocity coordinates — and its projection onto the contacts) makes between the disturbed and the
   nominal post-impact state from the measured pre-impact state x⁻. So d = 0 changes nothing, MuJoCo's own
   contact resolves the impact itself, and the disturbance keeps the new contacts' velocities as the plan's
   projection does (a scaled base velocity with the legs adjusted to it);
2. the time index is re-aligned: the controller continues at once with the post-impact law k = m + 1 (a new
   control period starts at the detected touchdown). A touchdown earlier than planned skips the steps k+1..m (their
   rows of the sampled trajectory hold the touchdown state and the last control); a later one runs the last
   pre-impact law (ū_{m−1}, K_{m−1}) until it comes, its feedback toward the plan's touchdown state carried on at
   the plan's touchdown velocity: after w waiting periods toward x̄_m ⊕ (w Δt v̄_m, 0), the configuration moved on
   at v̄_m with the velocity v̄_m (:meth:`PolicyRunner._waiting_law`). So a foot that finds no ground where the plan
   put it keeps coming down at its planned speed until it finds it (held at x̄_m, the feedback kept it hovering
   above a lowered ground), and at w = 0 the law is the one toward the plan's state at the present time (toward its
   own x̄_{m−1}, a period in the past, the feedback would pull the robot back along the plan's last step, which on
   the plans' stiff last flight gains flung the legs up). That waiting time is not a step of the sampled
   trajectory;
3. an adaptive policy takes its weights from the state it measured just before (1) and, for just after it, the
   plan's impact from that state with the velocity jump of (1) added (:meth:`PolicyRunner._post_impact_estimate`:
   MuJoCo's soft contact stops the feet over a few ms, so its state at the detected touchdown is not yet a
   post-impact state).

**The sampled trajectory** X (n+1, nx), U (n, nu), in the plan's coordinates: X[k] the state at which control k
was computed, X[m] the state at the detected touchdown, X[m+1] the state just after the disturbance, X[n] the final
state; U zero at reset nodes; NaN rows from where MuJoCo's state stopped being finite (or no touchdown came within
the horizon) to the end. Beside it, per reset reached, the plan's own post-impact state of MuJoCo's measured
pre-impact state, R(x⁻, d) (``impact_states``): X[m+1] is MuJoCo's state at the detected touchdown, whose feet
still move at their pre-impact speed (MuJoCo's soft contact stops them over the next milliseconds), where the plan's
x_{m+1} is the state its instantaneous impact leaves. Costing and comparing them is :mod:`rh_ddp.sim.report`'s.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import mujoco
import numpy as np

from ..state import carried_on
from .model import SimModel, SphereSensors

#: A MuJoCo state with a velocity above this (m/s or rad/s) has diverged.
DIVERGED_SPEED = 1e3
#: m: how far above the ground a sphere a reset strikes must have risen since the previous reset before its contact
#: counts as that reset's touchdown (module docstring).
LIFT_OFF_HEIGHT = 0.005


@dataclass
class SimRun:
    """One MuJoCo rollout of a policy under a disturbance d and a terrain offset (module docstring)."""

    xs: np.ndarray
    us: np.ndarray
    physical_xs: np.ndarray          # the same samples before any relabelling: MuJoCo's state in Pinocchio's q, v
    touchdown_times: list = field(default_factory=list)  # s, one per reset reached
    touchdown_steps: list = field(default_factory=list)  # the control index the touchdown came in
    impact_states: dict = field(default_factory=dict)    # m + 1 -> R(x⁻, d), plan coordinates (module docstring)
    touchdown_speed: float = 0.0     # the largest speed (m/s) of an impacting frame at a detected touchdown
    slip: float = 0.0                # the largest horizontal travel (m) of a frame while it stays on the ground
    penetration: float = 0.0         # the deepest sphere-ground penetration (m)
    peak_normal_force: float = 0.0   # N, one contact
    friction_use: float = 0.0        # max |f_t| / (μ f_n) over contacts pushing on the ground
    peak_joint_speed: float = 0.0    # rad/s (or m/s), actuated joints
    diverged: bool = False
    missed_touchdown: bool = False


def _plan_relabel_matrices(problem) -> list:
    """For each reset node in order: its relabelling as a matrix L (x ↦ L x, (nx, nx)), or None without one. A
    relabelling that is not linear is refused (MuJoCo's state is physical: the controller must map it)."""
    from .model import SimModelError

    out = []
    rng = np.random.default_rng(0)
    for seg in problem.segments:
        if seg.node.has_control:
            continue
        relabel = getattr(seg.node.reset, "relabel", None)
        if relabel is None:
            out.append(None)
            continue
        x = rng.standard_normal(problem.nx)
        L = np.asarray(relabel.jacobian(x), dtype=float)
        if L.shape != (problem.nx, problem.nx) or not np.allclose(relabel.apply(x), L @ x, atol=1e-12):
            raise SimModelError("the plan relabels its state at an impact by a map that is not linear on x: "
                                "rh-ddp simulate cannot map MuJoCo's physical state into its coordinates.")
        out.append(L)
    return out


class ContactStepper:
    """MuJoCo's sub-steps of a control period under a held control, with what a runner needs around them: the
    touchdown detection from the contacts of the spheres each impact strikes (``impacting``: one set of sphere geoms
    per impact, in order; module docstring, "Touchdown"), the divergence check, and the contact measures of a
    :class:`SimRun` (slip, penetration, normal force, friction use, joint speed, touchdown speed). Shared by
    :class:`PolicyRunner` and the event-triggered runner of :mod:`rh_ddp.sim.event_policy`."""

    def __init__(self, sim: SimModel, impacting: list):
        self.sim = sim
        self.impacting = [set(geoms) for geoms in impacting]
        self.sensors = SphereSensors.of(sim.mj_model, [g for gs in sim.frame_geoms.values() for g in gs])
        # the contact-count columns of the spheres each reset strikes
        self._impacting_found = [self.sensors.found[np.isin(self.sensors.geoms, sorted(geoms))]
                                 for geoms in self.impacting]
        self._impacting_z = [self.sensors.position[np.isin(self.sensors.geoms, sorted(geoms)), 2]
                             for geoms in self.impacting]  # their centres' heights
        self._armed = np.zeros(0, dtype=bool)  # per sphere the next reset strikes: lifted off since the last reset
        self._lifted = 0.0                     # the height of a sphere's centre that is lifted off (``arm``)
        self.rows = np.empty((sim.substeps, sim.mj_model.nsensordata))  # one control period's sensor readings
        self.speeds = np.empty((sim.substeps, sim.mj_model.nv))         # and |qvel|
        self.ground_geoms = sim.ground_geoms
        self.actuated_dofs = sim.joint_map.dof_of_velocity()[sim.actuator_dofs]  # MuJoCo's dofs of the motors

    def impact_speed(self, data, geoms: set[int]) -> float:
        """The largest speed (m/s) of a contact frame that carries one of the spheres ``geoms``, now."""
        speed = 0.0
        velocity = np.zeros(6)
        for f, gs in self.sim.frame_geoms.items():
            if set(gs) & geoms:
                mujoco.mj_objectVelocity(self.sim.mj_model, data, mujoco.mjtObj.mjOBJ_SITE, self.sim.frame_sites[f],
                                         velocity, 0)
                speed = max(speed, float(np.linalg.norm(velocity[3:])))
        return speed

    def impacting_heights(self, row: np.ndarray, r: int) -> np.ndarray:
        """The heights of the centres of reset ``r``'s spheres (their frames, for point feet) in one sub-step's
        sensor readings ``row`` (one row of ``rows``)."""
        return row[self._impacting_z[r]]

    def impacting_normal_forces(self, rows: np.ndarray, r: int) -> np.ndarray:
        """(t, spheres): the normal force on each of reset ``r``'s spheres at each sub-step of ``rows`` (0 off the
        ground)."""
        S = self.sensors
        mine = np.isin(S.geoms, sorted(self.impacting[r]))
        on = rows[:, S.found[mine]] > 0
        return np.where(on, rows[:, S.force[mine, 0]], 0.0)

    def arm(self, data, r: int) -> None:
        """Start waiting for reset ``r``'s touchdown from MuJoCo's present state (its sensors computed): a sphere it
        strikes that is not :data:`LIFT_OFF_HEIGHT` above the ground now (a foot still in the stance it leaves)
        counts only once it has been (module docstring)."""
        self._lifted = self.sim.ground_height + self.sim.terrain_offset + LIFT_OFF_HEIGHT
        if r < len(self.impacting):
            self._armed = data.sensordata[self._impacting_z[r]] > self._lifted

    def period(self, data, r: int, due: bool = False) -> tuple[bool, int, bool]:
        """MuJoCo's sub-steps of one control period, the control held: (whether the touchdown of reset ``r`` came, the
        sub-steps taken whose readings ``rows`` and ``speeds`` hold, whether MuJoCo's state diverged). Stops at
        the touchdown's sub-step, and before reading the sub-step at which the state diverged. A touchdown is a
        sphere of the reset on the ground after it was seen off it (``arm``); once the plan's touchdown step has
        come (``due``), any sphere of the reset on the ground."""
        m_model, rows, speeds = self.sim.mj_model, self.rows, self.speeds
        found = self._impacting_found[r] if r < len(self.impacting) else None
        z = self._impacting_z[r] if found is not None else None
        armed, lifted = self._armed, self._lifted
        for j in range(self.sim.substeps):
            mujoco.mj_step(m_model, data)
            np.abs(data.qvel, out=speeds[j])
            if not speeds[j].max() < DIVERGED_SPEED:  # NaN too
                return False, j, True
            rows[j] = data.sensordata
            if found is not None:
                on = rows[j, found] > 0
                if (on & (armed | due)).any():
                    return True, j + 1, False
                armed |= rows[j, z] > lifted
        return False, self.sim.substeps, False

    def record_contacts(self, out: SimRun, slip_start: np.ndarray, rows: np.ndarray, speeds: np.ndarray) -> None:
        """The contact measures of ``out`` over the sub-steps ``rows`` (t, sensors) of a control period, read from
        the spheres' sensors (:class:`rh_ddp.sim.model.SphereSensors`: the contacts MuJoCo resolved at each
        sub-step, the forces ``mj_contactForce`` gives) at once rather than contact by contact at each sub-step;
        ``speeds`` (t, nv): |qvel| after each; ``slip_start`` (spheres, 2): where each sphere on the ground touched
        it (NaN for one off it), carried from one period to the next."""
        if not len(rows):
            return
        out.peak_joint_speed = max(out.peak_joint_speed, float(speeds[:, self.actuated_dofs].max()))
        S = self.sensors
        on = rows[:, S.found] > 0                                    # (t, spheres)
        if on.any():
            force = rows[:, S.force]                                 # (t, spheres, 3): normal, two tangents
            f_n, f_t = force[..., 0][on], np.hypot(force[..., 1], force[..., 2])[on]
            out.penetration = max(out.penetration, float(-rows[:, S.dist][on].min()))
            out.peak_normal_force = max(out.peak_normal_force, float(f_n.max()))
            pushing = f_n > 1e-9
            if pushing.any():
                out.friction_use = max(out.friction_use,
                                       float((f_t[pushing] / (self.sim.friction * f_n[pushing])).max()))
        # slip: horizontal travel of a sphere's centre since it touched down
        was_on = ~np.isnan(slip_start[:, 0])
        if not (on.any() or was_on.any()):
            return
        position = rows[:, S.position[:, :2]]                        # (t, spheres, 2)
        touches = on & ~np.vstack([was_on[None], on[:-1]])            # the sub-steps a sphere touches down at
        last = np.maximum.accumulate(np.where(touches, np.arange(len(rows))[:, None], -1), axis=0)
        spheres = np.arange(on.shape[1])
        origin = np.where((last >= 0)[..., None], position[np.maximum(last, 0), spheres], slip_start[None])
        if on.any():
            out.slip = max(out.slip, float(np.linalg.norm(position[on] - origin[on], axis=1).max()))
        slip_start[:] = np.where(on[-1][:, None], origin[-1], np.nan)


class PolicyRunner(ContactStepper):
    """Runs one policy of a plan in a :class:`SimModel` (module docstring)."""

    def __init__(self, sim: SimModel, problem, policy):
        self.problem, self.policy = problem, policy
        self.state = problem.state
        self.adapts = hasattr(policy, "after_reset")
        self.resets = [seg for seg in problem.segments if not seg.node.has_control]
        self.relabels = _plan_relabel_matrices(problem)
        super().__init__(sim, [self._impacting_geoms(seg, sim) for seg in self.resets])
        self.B = next(seg.node.dynamics.B for seg in problem.segments if seg.node.has_control)
        self._check_relabelled_actuation()

    def _check_relabelled_actuation(self) -> None:
        """After a relabelling the plan's torques act on relabelled coordinates: they must still be motor torques."""
        from .model import SimModelError

        nq, unactuated = self.state.nq, np.setdiff1d(np.arange(self.state.nv), self.sim.actuator_dofs)
        L = None
        for Lr in self.relabels:
            L = L if Lr is None else (Lr if L is None else Lr @ L)
            if L is not None and np.abs((L[nq:, nq:].T @ self.B)[unactuated]).max(initial=0.0) > 1e-12:
                raise SimModelError("after a relabelling of the plan, its controls drive joints that have no motor: "
                                    "rh-ddp simulate cannot apply them as motor torques.")

    def _impacting_geoms(self, seg, sim: SimModel) -> set[int]:
        before = set()
        for s in self.problem.segments:
            if s.hi == seg.lo and s.node.has_control:
                before = set(getattr(s.node.dynamics, "contact_frames", ()))
        after = list(getattr(seg.node.reset, "contact_frames", ()))
        frames = [f for f in after if f not in before] or after
        return {g for f in frames if f in sim.frame_geoms for g in sim.frame_geoms[f]}

    # -- coordinates ------------------------------------------------------------------------------------------------
    def _measure(self, data, L) -> np.ndarray:
        x = self.sim.joint_map.from_mujoco(data.qpos, data.qvel)
        return x if L is None else L @ x

    def _set(self, data, x_plan, L) -> None:
        x = x_plan if L is None else np.linalg.solve(L, x_plan)
        data.qpos[:], data.qvel[:] = self.sim.joint_map.to_mujoco(x)

    def _ctrl(self, u, L) -> np.ndarray:
        """The motor torques of the plan's control u: B u on the plan's velocity coordinates, L_vᵀ B u on MuJoCo's
        (the power u·v is the same in both)."""
        tau = self.B @ u
        if L is not None:
            tau = L[self.state.nq:, self.state.nq:].T @ tau
        return tau[self.sim.actuator_dofs]

    def _waiting_law(self, periods: int, r: int):
        """The law run in the ``periods``-th control period (0, 1, …) after the plan's touchdown step m of reset
        ``r`` while its touchdown is late: the policy with its reference at m − 1 moved to the plan's touchdown
        state carried on at its own velocity, x̄_m ⊕ (periods Δt v̄_m, 0) (module docstring), so that
        ū_{m−1} + K_{m−1} (x ⊖ ·) feeds back toward the plan's arrival continued. Only that row moves: the law
        reads no other while it waits."""
        policy = self.policy
        m = self.resets[r].lo
        xs = np.array(policy.xs, dtype=float, copy=True)
        if m >= 1:
            xs[..., m - 1, :] = carried_on(self.state, policy.xs[..., m, :], periods, self.sim.dt)
        return dataclasses.replace(policy, xs=xs)

    def _law(self, k: int, x: np.ndarray, weights, policy=None) -> np.ndarray:
        policy = self.policy if policy is None else policy
        if k < 0:  # waiting at a reset on step 0: the plan has no control before it
            return np.zeros(self.problem.nu)
        if self.adapts:
            u = policy.control(self.state, k, x[None], weights)[0]
        else:
            u = policy.us[k] + policy.Ks[k] @ self.state.difference(policy.xs[k], x)
        bounds = self.problem.u_bounds
        if bounds is not None:
            u = np.clip(u, bounds[0][k], bounds[1][k])
        return u

    # -- one rollout ---------------------------------------------------------------------------------------------
    def run(self, d: np.ndarray, terrain_offset: float = 0.0) -> SimRun:
        sim, problem = self.sim, self.problem
        m_model = sim.mj_model
        n, nx, nu = problem.horizon, problem.nx, problem.nu
        d = np.asarray(d, dtype=float).reshape(-1)
        sim.set_ground(sim.ground_height + terrain_offset)
        data = sim.new_data()
        X, U = np.full((n + 1, nx), np.nan), np.zeros((n, nu))
        out = SimRun(X, U, np.full((n + 1, nx), np.nan))
        P = out.physical_xs
        L = None  # the product of the relabellings passed so far
        self._set(data, problem.x0, L)
        mujoco.mj_forward(m_model, data)
        self.arm(data, 0)
        weights = self.policy.start(1) if self.adapts else None
        k, r, waited = 0, 0, 0
        slip_start = np.full((len(self.sensors.geoms), 2), np.nan)  # where each sphere on the ground touched it
        while k < n:
            x = self._measure(data, L)
            next_reset = self.resets[r].lo if r < len(self.resets) else None
            waiting = next_reset is not None and k == next_reset
            k_law = k - 1 if waiting else k
            if waiting:
                waited += 1
                if waited > n:  # no touchdown within a horizon's time
                    out.missed_touchdown = True
                    X[k:], P[k:] = np.nan, np.nan
                    return out
            else:
                X[k], P[k] = x, self._measure(data, None)
            u = self._law(k_law, x, weights, self._waiting_law(waited - 1, r) if waiting else None)
            if not waiting:
                U[k] = u
            data.ctrl[:] = self._ctrl(u, L)
            touched, steps, diverged = self.period(data, r, waiting)
            self.record_contacts(out, slip_start, self.rows[:steps], self.speeds[:steps])
            if diverged:
                out.diverged = True
                X[k + 1:], P[k + 1:] = np.nan, np.nan
                return out
            if not touched:
                if not waiting:
                    k += 1
                continue
            # the detected touchdown of reset r
            seg = self.resets[r]
            m = seg.lo
            out.touchdown_times.append(float(data.time))
            out.touchdown_steps.append(int(k))
            out.touchdown_speed = max(out.touchdown_speed, self.impact_speed(data, self.impacting[r]))
            x_pre = self._measure(data, L)
            X[min(k + 1, m):m + 1] = x_pre  # the skipped steps of an early touchdown, or x_m of a late one
            P[min(k + 1, m):m + 1] = self._measure(data, None)
            if k + 1 < m:
                U[k + 1:m] = u
            out.impact_states[m + 1] = np.asarray(seg.node.reset.apply(x_pre, d[seg.columns]), dtype=float)
            x_post, L_after = self._disturbed(seg, x_pre, d[seg.columns], L, r)
            self._set(data, x_post, L_after)
            mujoco.mj_forward(m_model, data)
            self.arm(data, r + 1)
            L = L_after
            X[m + 1], P[m + 1] = x_post, self._measure(data, None)
            if self.adapts:
                seen = self._post_impact_estimate(seg, x_pre, x_post)
                weights = self.policy.after_reset(self.state, seg, x_pre[None], seen[None], weights)
            k, r, waited = m + 1, r + 1, 0
        X[n], P[n] = self._measure(data, L), self._measure(data, None)
        return out

    def _disturbed(self, seg, x_pre: np.ndarray, d: np.ndarray, L, r: int):
        """(the plan-coordinate state after the disturbance, the relabelling product after this reset): x⁻ (relabelled
        if the reset relabels) with its velocity plus R(x⁻, d) − R(x⁻, 0), the plan's reset's own difference between
        the disturbed and the nominal post-impact state (module docstring)."""
        reset = seg.node.reset
        nq = self.state.nq
        delta = reset.apply(x_pre, d)[nq:] - reset.apply(x_pre, np.zeros_like(d))[nq:]
        Lr = self.relabels[r]
        x_post = x_pre.copy() if Lr is None else Lr @ x_pre
        x_post[nq:] += delta
        L_after = L if Lr is None else (Lr if L is None else Lr @ L)
        return x_post, L_after

    def _post_impact_estimate(self, seg, x_pre: np.ndarray, x_post: np.ndarray) -> np.ndarray:
        """What an adaptive policy is told it measured just after the impact: the plan's impact R(x⁻, 0) from the
        measured x⁻ with the velocity jump MuJoCo received at the touchdown (x⁺ − x⁻, the disturbance) added, which
        is R(x⁻, d). At
        the detected touchdown MuJoCo's soft contact has not yet stopped the feet (it takes a few ms), so MuJoCo's
        raw x⁺ would be read as a disturbance far outside D; the policy assumes it knows R (its docstring)."""
        reset = seg.node.reset
        nominal = reset.apply(x_pre, np.zeros(reset.nd))
        seen = nominal.copy()
        nq = self.state.nq
        seen[nq:] += x_post[nq:] - (x_pre if reset.relabel is None else
                                    np.asarray(reset.relabel.apply(x_pre), dtype=float))[nq:]
        return seen
