"""A policy executed in MuJoCo (rh_ddp.sim.run): flight against the plan's own rollout, touchdown from MuJoCo's
contacts, the disturbance applied there."""

import numpy as np
import pytest

pytest.importorskip("mujoco")

from rh_ddp.config import load_config  # noqa: E402
from rh_ddp.rollout import Policy, evaluate  # noqa: E402
from rh_ddp.sim.model import (FOOT_RADIUS, build_sim_model, check_against_pinocchio, ground_height_of,  # noqa: E402
                              robot_urdf)
from rh_ddp.sim.run import PolicyRunner  # noqa: E402

#: MuJoCo (0.5 ms steps) against the plan's 10 ms steps, the same controls, over the 0.12 s of Solo12's flight: the
#: plan's integrator's own error (measured below 6e-3 in the state norm).
FLIGHT_TOL = 1e-2


@pytest.fixture(scope="module")
def solo():
    config = load_config("examples/solo12_landing.toml")
    problem = config.problem
    sim = build_sim_model(problem, problem.state.model, robot_urdf(config.text, config.base_dir),
                          ground_height=ground_height_of(problem, config.text), friction=config.friction,
                          dt=config.dt)
    check_against_pinocchio(sim, samples=2)
    policy = Policy.open_loop(problem, config.warm_start(problem))  # the PD warm start's controls, zero gains
    return config, problem, sim, policy


def test_flight_follows_the_plans_rollout(solo):
    config, problem, sim, policy = solo
    run = PolicyRunner(sim, problem, policy).run(np.zeros(problem.nd))
    plan = evaluate(problem, policy, np.zeros((1, problem.nd))).xs[0]
    m = problem.reset_steps[0]
    # the flight both run: the states before MuJoCo's touchdown step (the state it records at that step is the
    # touchdown's, in contact; the semi-implicit step falls g Δt²/2 further per step than the exact flight, so the
    # plan's feet reach the ground at m and MuJoCo's a few milliseconds later)
    steps = min(m, run.touchdown_steps[0])
    gap = np.linalg.norm(problem.state.difference(plan[:steps], run.xs[:steps]), axis=1)
    assert gap.max() < FLIGHT_TOL
    assert abs(run.touchdown_steps[0] - m) <= 1  # the plan's touchdown at m, MuJoCo's within a step of it


def _lowest_impacting_height(sim, problem, x):
    from rh_ddp.legged import frame_positions

    return frame_positions(problem.state.model, x[:problem.state.nq], sim.frames)[:, 2].min()


def test_touchdown_comes_from_contact_and_the_disturbance_is_applied_there(solo):
    config, problem, sim, policy = solo
    runner = PolicyRunner(sim, problem, policy)
    d = problem.disturbance_set.vertices[-1]  # (+0.3, +0.3): the base's v_z and v_x scaled by 1.3
    zero, hit = runner.run(np.zeros(problem.nd)), runner.run(d)
    m = problem.reset_steps[0]
    # nothing differs before the touchdown, and the touchdown is where a foot sphere reaches the ground
    np.testing.assert_array_equal(zero.xs[:m + 1], hit.xs[:m + 1])
    assert zero.touchdown_times == hit.touchdown_times
    height = _lowest_impacting_height(sim, problem, hit.xs[m]) - sim.ground_height
    # within a sub-step's travel of the plan's ground (spheres of FOOT_RADIUS; the feet come down at up to 2.5 m/s)
    assert -2.5 * sim.dt / sim.substeps < height <= 1e-9 + 0.5e-3
    # just after it: the velocity differs by R(x⁻, d) - R(x⁻, 0), the plan's reset from the measured state
    reset = next(s for s in problem.segments if not s.node.has_control).node.reset
    nq = problem.state.nq
    x = hit.xs[m]
    expected = reset.apply(x, d)[nq:] - reset.apply(x, np.zeros(2))[nq:]
    np.testing.assert_allclose(hit.xs[m + 1, nq:] - zero.xs[m + 1, nq:], expected, atol=1e-12)
    # the disturbed coordinates (base v_z and v_x) scaled by 1.3 after the plan's impact, the legs adjusted to it
    v_hat = reset.impact_velocity(x[:nq], x[nq:])
    np.testing.assert_allclose(expected[[2, 0]], 0.3 * v_hat[[2, 0]], rtol=1e-9)


def test_the_plans_impact_of_the_measured_pre_impact_state_is_kept_and_costed_beside_mujocos(solo):
    """X[m+1] is MuJoCo's state at the detected touchdown (its feet still moving); the record's cost is MuJoCo's
    samples', ``cost_plan_impact`` the same with the plan's impact of MuJoCo's pre-impact state there, R(x⁻, d)."""
    from rh_ddp.sim.report import run_record, task_costs, with_plan_impact

    config, problem, sim, policy = solo
    d = problem.disturbance_set.vertices[0]
    run = PolicyRunner(sim, problem, policy).run(d)
    m = problem.reset_steps[0]
    reset = next(s for s in problem.segments if not s.node.has_control).node.reset
    assert list(run.impact_states) == [m + 1]
    np.testing.assert_allclose(run.impact_states[m + 1], reset.apply(run.xs[m], d), rtol=1e-12, atol=1e-12)
    costed = with_plan_impact(run)
    rows = np.arange(len(run.xs)) != m + 1
    np.testing.assert_array_equal(costed[rows], run.xs[rows])
    np.testing.assert_array_equal(costed[m + 1], run.impact_states[m + 1])
    # the impact stops the feet in the plan's model, not yet in MuJoCo's at the detected touchdown
    assert not np.allclose(costed[m + 1], run.xs[m + 1], atol=1e-3)
    record = run_record(problem, config.falls, run, evaluate(problem, policy, d[None]).xs[0])
    assert record["cost_plan_impact"] == pytest.approx(task_costs(problem, costed[None], run.us[None])[0],
                                                       rel=1e-12)
    assert record["cost"] == pytest.approx(task_costs(problem, run.xs[None], run.us[None])[0], rel=1e-12)
    assert record["cost"] != record["cost_plan_impact"]


def test_terrain_offset_moves_the_touchdown(solo):
    config, problem, sim, policy = solo
    runner = PolicyRunner(sim, problem, policy)
    zero, raised = runner.run(np.zeros(problem.nd)), runner.run(np.zeros(problem.nd), 0.02)
    lowered = runner.run(np.zeros(problem.nd), -0.02)
    assert raised.touchdown_times[0] < zero.touchdown_times[0] < lowered.touchdown_times[0]
    assert sim.new_data().mocap_pos[0, 2] == pytest.approx(sim.ground_height - FOOT_RADIUS - 0.02)
    # a raised terrain: the touchdown comes when the lowest impacting frame reaches it, within a sub-step's travel
    m = problem.reset_steps[0]
    height = _lowest_impacting_height(sim, problem, raised.xs[m]) - sim.ground_height
    assert 0.02 - 1e-3 < height <= 0.02 + 1e-9


def test_an_adaptive_policy_runs_from_its_measured_touchdown(solo):
    """An adaptive policy whose leaves all hold one trajectory's law does in MuJoCo what that law does; with the
    leaves' feed-forward apart, the blend its measured touchdown gives decides the controls after it."""
    from rh_ddp.adaptive_policy import ImpactAdaptivePolicy

    config, problem, sim, policy = solo
    seg = next(s for s in problem.segments if not s.node.has_control)
    vertices = seg.node.disturbances.vertices
    L = len(vertices)
    tile = lambda a: np.repeat(a[None], L, axis=0)  # noqa: E731
    same = ImpactAdaptivePolicy(tile(policy.xs), tile(policy.us), tile(policy.Ks), [seg.lo], [vertices])
    d = 0.5 * vertices[-1]
    plain, adaptive = PolicyRunner(sim, problem, policy).run(d), PolicyRunner(sim, problem, same).run(d)
    np.testing.assert_allclose(adaptive.xs, plain.xs, atol=1e-9)
    # leaf i's post-impact feed-forward offset by i: the controls after the touchdown are the blend's
    us = tile(policy.us).copy()
    us[:, seg.lo + 1:] += np.arange(L)[:, None, None]
    apart = ImpactAdaptivePolicy(tile(policy.xs), us, tile(policy.Ks), [seg.lo], [vertices])
    run = PolicyRunner(sim, problem, apart).run(d)
    m = seg.lo
    offset = run.us[m + 1] - policy.us[m + 1]
    # (the example holds Solo12's 2.7 N·m by default: a joint whose control the blend takes past it is clipped)
    free = np.abs(policy.us[m + 1] + 2.25) <= 2.7
    assert free.sum() >= 6 and np.all(np.abs(run.us[m + 1]) <= 2.7 + 1e-12)
    offset = offset[free]
    # d = (0.15, 0.15) in [-0.3, 0.3]^2: the multilinear weights (1/16, 3/16, 3/16, 9/16) of the corners, offsets
    # 0, 1, 2, 3: 2.25
    np.testing.assert_allclose(offset, 2.25, rtol=1e-6)


def test_a_late_touchdown_waits_on_the_law_toward_the_plans_touchdown_state(solo):
    """While MuJoCo's touchdown is later than the plan's step m, the last pre-impact law feeds back toward x̄_m (the
    plan's state now), not toward x̄_{m−1}, a period in the past: a gain on the base's vertical velocity, which the
    plan's own last flight step changes by g·dt, adds nothing while the robot follows the plan."""
    config, problem, sim, policy = solo
    m, nv = problem.reset_steps[0], problem.state.nv
    Ks = policy.Ks.copy()
    Ks[m - 1][:, nv + 2] = 20.0  # N·m per m/s of base vertical velocity, on every joint
    gained = Policy(policy.xs, policy.us, Ks)
    plain, fed_back = (PolicyRunner(sim, problem, p).run(np.zeros(problem.nd)) for p in (policy, gained))
    assert plain.touchdown_times[0] > m * sim.dt + 1e-3  # MuJoCo's touchdown comes during a waiting period
    assert fed_back.touchdown_times == plain.touchdown_times
    np.testing.assert_allclose(fed_back.xs, plain.xs, atol=1e-8)


def test_a_late_touchdown_follows_the_plans_arrival_carried_on(solo):
    """Each waiting period moves the waiting law's reference on along the plan's touchdown velocity: after w periods
    it is x̄_m ⊕ (w Δt v̄_m, 0), so that a foot the ground is not under yet keeps coming down at its planned speed
    (a reference held at x̄_m held it hovering above a lowered ground)."""
    config, problem, sim, policy = solo
    runner = PolicyRunner(sim, problem, policy)
    m, nq, nv = problem.reset_steps[0], problem.state.nq, problem.state.nv
    x_m = policy.xs[m]
    np.testing.assert_array_equal(runner._waiting_law(0, 0).xs[m - 1], x_m)
    for w in (1, 3):
        ref = runner._waiting_law(w, 0).xs[m - 1]
        moved = problem.state.integrate(x_m, np.concatenate([w * sim.dt * x_m[nq:], np.zeros(nv)]))
        np.testing.assert_allclose(ref, moved, atol=1e-14)
        np.testing.assert_array_equal(ref[nq:], x_m[nq:])  # the velocity is the plan's touchdown velocity
        # the feet the reset strikes are lower by w Δt times their planned downward speed (to first order)
        lower = _lowest_impacting_height(sim, problem, x_m) - _lowest_impacting_height(sim, problem, ref)
        assert lower > 0.0
    # the rest of the plan is untouched
    untouched = np.ones(problem.horizon + 1, dtype=bool)
    untouched[m - 1] = False
    np.testing.assert_array_equal(runner._waiting_law(3, 0).xs[untouched], policy.xs[untouched])
