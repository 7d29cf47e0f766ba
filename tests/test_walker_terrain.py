"""The two-link walker's step onto ground of uncertain height (rh_ddp.robots.two_link_walker_terrain, the demo
scenario ``terrain``): its touchdown problem, the exact derivatives through its guard and heel strike against central
differences off-nominal, a fixed-step plan executed event-triggered, and the walker's event plans in MuJoCo through
the legs' relabelling."""

import json
import subprocess
import sys

import numpy as np
import pytest

from rh_ddp.events import GroundGuard, event_rollout, touchdown_step
from rh_ddp.events.multibody import RigidImpact
from rh_ddp.events.fixed_step import fixed_step_event_policy
from rh_ddp.numdiff import central_difference
from rh_ddp.robots import two_link_walker as walker
from rh_ddp.robots import two_link_walker_terrain as terrain

from event_gradient_check import check_event_gradient


@pytest.fixture(scope="module")
def step():
    return terrain.terrain_step()


def _relative(a, b):
    return np.abs(a - b).max() / max(1.0, np.abs(b).max())


def test_the_problem_starts_where_the_swing_scenario_does(step):
    p = step.problem
    assert np.array_equal(p.x0, walker.swing_x0().x0)
    assert p.pre_steps == walker.SWING_RESET_STEP + terrain.EXTRA_FLIGHT_STEPS
    assert p.post_steps == walker.SWING_POST_IMPACT_STEPS - 1
    assert abs(step.clearance - walker.swing_foot_height(p.x0)) < 1e-15
    assert terrain.TERRAIN_OFFSET < step.clearance  # every default ground lies below the foot at x0


def test_the_natural_swing_law_is_the_natural_steps_pd(step):
    law = step.natural_swing_law()
    rng = np.random.default_rng(0)
    for k in (0, 17, law.steps - 1):
        x = rng.normal(size=walker.NX)
        assert np.allclose(law.control(k, x), walker._natural_swing_control(x), atol=1e-12)


def test_the_heel_strike_relabels_by_one_matrix(step):
    L = step.problem.reset.relabelling_matrix()
    R = walker.RELABEL
    assert np.array_equal(L, np.block([[R, np.zeros((4, 4))], [np.zeros((4, 4)), R]]))
    x = walker.swing_x0().step.x0  # just before the natural step's touchdown
    assert np.allclose(step.problem.reset.apply(x), walker.rigid_impact(x), atol=1e-10)  # physical: no 0.8 factor
    erd = pytest.importorskip("example_robot_data")
    assert RigidImpact(erd.load("solo12").model, ["FL_FOOT"]).relabelling_matrix() is None


@pytest.mark.parametrize("seed", [0, 1])
def test_touchdown_period_jacobians_through_the_heel_strike(step, seed):
    """The discrete saltation (T5a) through the swing foot's guard, the rigid heel strike and the relabelling, at an
    off-nominal state (legs and hip moving, torques on), against central differences."""
    p = step.problem
    rng = np.random.default_rng(seed)
    x = p.x0 + np.concatenate([rng.uniform(-0.02, 0.02, 4), rng.normal(scale=0.2, size=4)])
    u = rng.normal(scale=3.0, size=2)
    mid = p.flight.acceleration(x, u)  # (only to check the state moves)
    assert np.all(np.isfinite(mid))
    from rh_ddp.events.mode import semi_implicit_step
    z = p.foot.value(semi_implicit_step(p.flight, x, u, 0.45 * p.dt))
    if not p.foot.value(x) > z:  # the foot must be descending through the ground within the period
        x[7] -= 2.0
        z = p.foot.value(semi_implicit_step(p.flight, x, u, 0.45 * p.dt))
    guard = GroundGuard(p.foot, z)
    td = touchdown_step(p.flight, p.stance, guard, p.reset, x, u, p.dt)
    assert 0.3 < td.tau < 0.6

    def plus(xx, uu):
        return touchdown_step(p.flight, p.stance, guard, p.reset, xx, uu, p.dt).x_plus

    assert _relative(td.A_plus, central_difference(lambda xx: plus(xx, u), x)) < 1e-6
    assert _relative(td.B_plus, central_difference(lambda uu: plus(x, uu), u)) < 1e-6


def test_event_triggered_gradient_through_the_walkers_touchdown(step):
    """∂J/∂x0 and ∂J/∂ū of the touchdown period and the one before it, against central differences of the whole
    event-triggered rollout, on a ground below the nominal one."""
    check_event_gradient(step.problem, step.warm_start().scenario(0), -0.004)


def test_a_fixed_step_plan_executed_event_triggered():
    """Rows before the reset node by the clock, the waiting rows after it toward the plan's touchdown state carried
    on at its velocity, the stance rows from the post-impact node; mis-sized plans are refused."""
    rng = np.random.default_rng(2)
    n, m, nx, nu, dt = 12, 5, 4, 1, 0.1
    xs, us, Ks = rng.normal(size=(n + 1, nx)), rng.normal(size=(n, nu)), rng.normal(size=(n, nu, nx))
    policy = fixed_step_event_policy(xs, us, Ks, m, pre_steps=8, post_steps=4, dt=dt)
    pre, post = policy.pre, policy.posts[0]
    assert pre.steps == 8 and post.steps == 4
    assert np.array_equal(pre.xs[:m], xs[:m]) and np.array_equal(pre.us[:m], us[:m])
    for w, k in enumerate(range(m, 8)):
        assert np.allclose(pre.xs[k], np.concatenate([xs[m, :2] + w * dt * xs[m, 2:], xs[m, 2:]]))
        assert np.array_equal(pre.us[k], us[m - 1]) and np.array_equal(pre.Ks[k], Ks[m - 1])
    assert np.array_equal(post.xs, xs[m + 1:m + 5]) and np.array_equal(post.Ks, Ks[m + 1:m + 5])
    with pytest.raises(ValueError, match="do not fit"):
        fixed_step_event_policy(xs, us, Ks, m, pre_steps=8, post_steps=n - m, dt=dt)
    with pytest.raises(ValueError, match="vector-space"):
        fixed_step_event_policy(xs, us, Ks[..., :3], m, pre_steps=8, post_steps=4, dt=dt)


def test_the_natural_step_lands_on_every_ground_of_the_interval(step):
    policy = step.warm_start()
    times = []
    for h in (-terrain.TERRAIN_OFFSET, 0.0, terrain.TERRAIN_OFFSET):
        roll = event_rollout(step.problem, policy, h)
        assert roll.touchdown_index is not None
        assert abs(step.problem.foot.value(roll.touchdown.x_minus) - h) < 1e-12
        times.append(roll.touchdown_time)
    assert times[0] > times[1] > times[2]  # a lower ground is met later


# -- MuJoCo ----------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sim():
    pytest.importorskip("mujoco")
    from rh_ddp.demos.walker_terrain import sim_model
    return sim_model()


def test_the_walkers_event_plan_in_mujoco_follows_the_model(step, sim):
    """The natural step's law in MuJoCo (the chart and motor map checked first) touches down within two periods of
    the model's on three grounds (MuJoCo's later, as on Solo12: docs/design-terrain.md), measures the ground to
    0.2 mm, and once MuJoCo's soft contact has stopped the new stance foot its stance samples (relabelled) stay
    within 0.1 of the model's (about 0.04 measured); with the relabelling ignored the controller reads the wrong legs
    and the gap stays near 1."""
    from rh_ddp.sim.event_policy import EventPolicyRunner, sim_to_model_gap
    policy = step.warm_start()
    runner = EventPolicyRunner(sim, step, policy)
    for h in (-0.008, 0.0, 0.008):
        run = runner.run(h)
        roll = event_rollout(step.problem, policy, h)
        assert run.touchdown_index is not None and not run.diverged
        assert 0.0 < run.touchdown_time - roll.touchdown_time < 2.0
        assert abs(run.measured_ground - h) < 2e-4
        gap = sim_to_model_gap(run, roll)
        assert max(gap.per_stance_period[10:40]) < 0.1
    wrong = EventPolicyRunner(sim, step, policy, check=False)
    wrong.relabel = np.eye(walker.NX)
    run = wrong.run(0.0)
    gap = sim_to_model_gap(run, event_rollout(step.problem, policy, 0.0))
    assert run.diverged or min(gap.per_stance_period[10:40]) > 0.5


def test_motor_torques_through_the_relabelling_round_trip(step, sim):
    from rh_ddp.sim.event_policy import EventPolicyRunner
    runner = EventPolicyRunner(sim, step, step.warm_start(), check=False)
    data = sim.new_data()
    u = np.array([1.5, -0.7])
    data.ctrl[:] = runner.motor_torques(u, relabelled=True)
    assert np.allclose(runner._applied(data, relabelled=True), u)
    # θ1 after the swap is the old θ1 − θ2, θ2 the old −θ2: τ on the physical joints is Rᵀ w
    tau = np.zeros(4)
    tau[sim.actuator_dofs] = data.ctrl
    assert np.allclose(tau[2:], walker.RELABEL[2:, 2:].T @ u)


def test_the_nominal_plans_optimum_on_a_period_boundary_converges_and_is_stationary_on_both_sides(step):
    """The walker's HS-DDP by contact (nominal ground) has its optimum where the heel strike sits on a period
    boundary, a kink of the cost in the controls; without eq. (T17) the solve stopped there, failed, after 42
    iterations. With both pieces in the model it converges, and independently of the solver's model: the two
    one-sided gradients in the feed-forwards (policy_gradient along the event-triggered rollout and along the piece
    held across the boundary: each checked against central differences in tests/test_event_rollout.py) have the
    origin in their convex hull (to 1 % of the smaller one), the first-order condition of the max of the two
    pieces, while neither alone vanishes."""
    from rh_ddp.events import EventPolicy, continued_rollout, policy_gradient
    from rh_ddp.solvers import event_tree
    from rh_ddp.solvers.base import SolverOptions, SolverStatus
    from rh_ddp.solvers.simplex_qp import simplex_qp

    result = event_tree.EventTreeSolver(step.problem, [0.0], SolverOptions(max_iter=200)).solve(step.warm_start())
    assert result.status is SolverStatus.CONVERGED, result.message
    k, tau = result.touchdown_indices[0], result.touchdown_fractions[0]
    assert min(tau, 1.0 - tau) < event_tree.KINK_WINDOW
    policy = EventPolicy(result.policy.pre, result.policy.posts[0])
    real = event_rollout(step.problem, policy, 0.0)
    other = continued_rollout(step.problem, policy, 0.0, k + 1 if tau > 0.5 else k - 1, 0.0 if tau > 0.5 else 1.0)
    assert other.cost == pytest.approx(real.cost, rel=1e-9)

    def feed_forwards(roll):
        g = policy_gradient(step.problem, policy, roll)
        return np.concatenate([g.pre_us.ravel(), g.post_us.ravel()])

    G = np.array([feed_forwards(real), feed_forwards(other)])
    lam = simplex_qp(G @ G.T, np.zeros(2))  # the convex hull's point nearest the origin
    nearest = lam @ G
    # both pieces are needed: each gradient alone is a hundred times and more farther from zero than their hull
    # (measured: 0.29 on the contact's own side, 3.1e-3 on the other, the hull 2.5e-6 away)
    assert np.linalg.norm(nearest) < 1e-2 * np.linalg.norm(G, axis=1).min()
    assert lam.min() > 1e-3


# -- the demo -------------------------------------------------------------------------------------------------------
def test_the_terrain_scenario_reports_every_plan(tmp_path):
    from rh_ddp.demos import walker_demo, walker_terrain
    html = tmp_path / "out" / "walker_terrain.html"
    report = walker_demo.run(scenario="terrain", max_iter=2, out_dir=tmp_path / "out", html=html)
    assert report["html"] == str(html) and html.stat().st_size > 10_000
    assert "animation:" in walker_demo.format_report(report)
    assert report["problem"]["scenario"] == "terrain"
    assert set(report["results"]) == {key for key, _ in walker_terrain.PLANS}
    for key, r in report["results"].items():
        assert len(report["grounds"][key]) == walker_terrain.EVALUATED_GROUNDS
        assert r["worst_cost"] == max(row["cost"] for row in report["grounds"][key])
        assert r["status"] == "max-iterations"  # two iterations converge nothing: the status says so
    assert report["per_ground"]["kind"] == "estimate"
    text = walker_demo.format_report(report)
    assert "RH-terrain" in text and "per-ground estimate" in text
    assert (tmp_path / "out" / "fig_cost_over_ground.png").is_file()
    json.dumps({k: v for k, v in report.items() if not k.startswith("_")})


@pytest.mark.parametrize("args, named", [
    (["--beta-scale", "fixed"], "--beta-scale"), (["--meshcat"], "--meshcat"), (["--steps", "3"], "--steps")])
def test_the_terrain_scenario_refuses_options_it_has_no_use_for(tmp_path, args, named):
    out = subprocess.run([sys.executable, "-P", "-m", "rh_ddp.cli", "demo", "walker", "--scenario", "terrain",
                          "--out", str(tmp_path / "o"), *args], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 2
    assert named in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("offset", [0.0, -0.01, 0.02, float("nan"), "a"])
def test_a_terrain_offset_the_walker_cannot_start_above_is_refused(offset):
    from rh_ddp.demos.walker_terrain import check_offset
    from rh_ddp.errors import OptionError
    with pytest.raises(OptionError, match="terrain offset"):
        check_offset(offset)


def test_an_existing_animation_is_kept_without_force(tmp_path):
    from rh_ddp.demos import walker_terrain
    from rh_ddp.outputs import OutputError
    html = tmp_path / "a.html"
    html.write_text("mine")
    with pytest.raises(OutputError, match="a.html"):
        walker_terrain.run(max_iter=1, out_dir=tmp_path / "out", html=html)
    assert html.read_text() == "mine" and not (tmp_path / "out" / "fig_cost_over_ground.png").exists()
