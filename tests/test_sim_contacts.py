"""MuJoCo's contacts read at every sub-step from MjData's arrays at once (rh_ddp.sim.run.ContactStepper.record_contacts):
the same numbers as reading them contact by contact with mj_contactForce, on a gait whose feet stand, slip, lift off
and touch down."""

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from rh_ddp.config import load_config  # noqa: E402
from rh_ddp.rollout import Policy  # noqa: E402
from rh_ddp.sim.model import build_sim_model, ground_height_of, robot_urdf  # noqa: E402
from rh_ddp.sim.run import DIVERGED_SPEED, LIFT_OFF_HEIGHT, PolicyRunner  # noqa: E402


class ContactByContact(PolicyRunner):
    """The reference: MuJoCo stepped and each contact read by itself with mj_contactForce at every sub-step, as
    rh-ddp simulate first did; the measures folded into the run once per control period."""

    def run(self, d, terrain_offset=0.0):
        self._slip, self._seen = {}, []
        return super().run(d, terrain_offset)

    def _lifted_off(self, data, r):
        # the spheres of reset r whose centres are LIFT_OFF_HEIGHT above the ground, read from MjData's geom_xpos
        top = self.sim.ground_height + self.sim.terrain_offset + LIFT_OFF_HEIGHT
        return {g for g in self.impacting[r] if data.geom_xpos[g][2] > top}

    def arm(self, data, r):
        if r < len(self.resets):
            self._off = self._lifted_off(data, r)

    def period(self, data, r, due=False):
        m_model = self.sim.mj_model
        for j in range(self.sim.substeps):
            mujoco.mj_step(m_model, data)
            if not (np.isfinite(data.qvel).all() and np.abs(data.qvel).max() < DIVERGED_SPEED):
                return False, j, True
            hits = self._read(data)
            if r < len(self.resets):
                if hits & (self.impacting[r] if due else self._off):
                    return True, j + 1, False
                self._off |= self._lifted_off(data, r)
        return False, self.sim.substeps, False

    def _read(self, data):
        seen = {"speed": float(np.abs(data.qvel[self.actuated_dofs]).max()), "pen": 0.0, "f_n": 0.0, "use": 0.0,
                "slip": 0.0}
        hits = set()
        force = np.zeros(6)
        for i in range(data.ncon):
            c = data.contact[i]
            if c.geom1 in self.ground_geoms:
                g = c.geom2
            elif c.geom2 in self.ground_geoms:
                g = c.geom1
            else:
                continue
            hits.add(int(g))
            seen["pen"] = max(seen["pen"], float(-c.dist))
            mujoco.mj_contactForce(self.sim.mj_model, data, i, force)
            f_n, f_t = float(force[0]), float(np.hypot(force[1], force[2]))
            seen["f_n"] = max(seen["f_n"], f_n)
            if f_n > 1e-9:
                seen["use"] = max(seen["use"], f_t / (self.sim.friction * f_n))
        for g in hits:
            p = data.geom_xpos[g]
            start = self._slip.setdefault(g, p[:2].copy())
            seen["slip"] = max(seen["slip"], float(np.linalg.norm(p[:2] - start)))
        for g in list(self._slip):
            if g not in hits:
                del self._slip[g]
        self._seen.append(seen)
        return hits

    def record_contacts(self, out, slip_start, rows, speeds):
        for seen in self._seen:
            out.peak_joint_speed = max(out.peak_joint_speed, seen["speed"])
            out.penetration = max(out.penetration, seen["pen"])
            out.peak_normal_force = max(out.peak_normal_force, seen["f_n"])
            out.friction_use = max(out.friction_use, seen["use"])
            out.slip = max(out.slip, seen["slip"])
        self._seen = []


@pytest.fixture(scope="module")
def trot():
    config = load_config("examples/solo12_trot.toml")
    problem = config.problem
    sim = build_sim_model(problem, problem.state.model, robot_urdf(config.text, config.base_dir),
                          ground_height=ground_height_of(problem, config.text), friction=config.friction,
                          dt=config.dt)
    return problem, sim, Policy.open_loop(problem, config.warm_start(problem))




@pytest.mark.parametrize("offset", [0.0, -0.01])
def test_contacts_read_at_once_give_the_numbers_read_one_by_one(trot, offset):
    problem, sim, policy = trot
    d = problem.disturbance_set.vertices[-1]
    fast = PolicyRunner(sim, problem, policy).run(d, offset)
    slow = ContactByContact(sim, problem, policy).run(d, offset)
    assert fast.touchdown_times and fast.touchdown_times == slow.touchdown_times
    assert fast.touchdown_steps == slow.touchdown_steps and fast.diverged == slow.diverged
    for name in ("xs", "us", "physical_xs"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))
    for name in ("slip", "penetration", "peak_normal_force", "friction_use", "peak_joint_speed", "touchdown_speed"):
        assert getattr(fast, name) == pytest.approx(getattr(slow, name), rel=1e-12, abs=0.0), name
    assert fast.slip > 0 and fast.peak_normal_force > 0 and fast.friction_use > 0


def _period_from(trot, base_height: float, base_speed: float, due: bool):
    """One control period of the trot's second reset (FR/HL strike) from x0 with the base raised by ``base_height``
    and moving down at ``base_speed``, armed from that state: (touched, sub-steps)."""
    problem, sim, policy = trot
    runner = PolicyRunner(sim, problem, policy)
    sim.set_ground(sim.ground_height)
    data = sim.new_data()
    x = problem.x0.copy()
    x[2] += base_height
    x[problem.state.nq + 2] = -base_speed
    runner._set(data, x, None)
    mujoco.mj_forward(sim.mj_model, data)
    runner.arm(data, 1)
    touched, steps, _ = runner.period(data, 1, due)
    return touched, steps


def test_a_foot_in_the_stance_it_leaves_is_no_touchdown_until_it_lifts_off(trot):
    """The trot's FR/HL stand on the ground when FL/HR touch down (the first reset) and strike at the second: their
    contact counts as its touchdown only after their spheres rose LIFT_OFF_HEIGHT above the ground (a chatter below
    that is the stance still), or once the plan's touchdown step has come (a foot that never left the ground)."""
    sub = trot[1].substeps
    # standing: on the ground all period long, and not a touchdown
    assert _period_from(trot, 0.0, 0.0, due=False) == (False, sub)
    # a bounce below the lift-off height, coming back down within the period: still not a touchdown
    assert _period_from(trot, 0.5 * LIFT_OFF_HEIGHT, 1.0, due=False) == (False, sub)
    # lifted off (above the height) and coming down: the touchdown, within the period
    touched, steps = _period_from(trot, 1.5 * LIFT_OFF_HEIGHT, 1.0, due=False)
    assert touched and steps < sub
    # the plan's touchdown step has come and the foot is down: its touchdown, at the first sub-step
    assert _period_from(trot, 0.0, 0.0, due=True) == (True, 1)
