"""rh_ddp.events.limits: the robot's joint and touchdown speed limits in the events layer. Their margins' Jacobian
and the penalty's gradient against central differences on Solo12's Euclidean chart (off-nominal states, limits
violated and not), the sum of contact costs, and the config's limits carried into the touchdown problem (every
running cost and the pre-impact state), or left out where the config switches them off."""

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("example_robot_data")

from rh_ddp.config import load_config  # noqa: E402
from rh_ddp.events import EventPolicy, event_rollout, rollout_gradient  # noqa: E402
from rh_ddp.events.legged_landing import landing_from_config  # noqa: E402
from rh_ddp.events.limits import ContactCosts, PreImpactSpeedLimits, contact_costs  # noqa: E402
from rh_ddp.events.multibody import LevelFeetCost, euclidean_floating_base  # noqa: E402
from rh_ddp.legged.robot import load_example_robot  # noqa: E402
from rh_ddp.speed_limits import SPEED_LIMIT_MARGIN, StateSpeedPenalty  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
FEET = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]


@pytest.fixture(scope="module")
def model():
    return euclidean_floating_base(load_example_robot("solo12").urdf)


def _state(model, speed, seed):
    rng = np.random.default_rng(seed)
    q = 0.3 * rng.standard_normal(model.nv)
    q[2] += 0.3
    return np.concatenate([q, speed * rng.standard_normal(model.nv)])


def _limits(model, touchdown=1.0, joint=4.0):
    joints = np.full(model.nv, np.inf)
    joints[6:] = joint
    return PreImpactSpeedLimits(model, FEET, joints, touchdown)


def _central(f, x, h=1e-6):
    cols = []
    for i in range(len(x)):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((np.atleast_1d(f(x + e)) - np.atleast_1d(f(x - e))) / (2 * h))
    return np.array(cols).T


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_margins_jacobian_matches_central_differences(model, seed):
    limits = _limits(model)
    x = _state(model, 3.0, seed)
    z, z_x = limits.margins(x, derivatives=True)
    assert z.shape == (12 + 4,) and z_x.shape == (16, 2 * model.nv)
    fd = _central(lambda y: limits.margins(y)[0], x)
    assert np.abs(z_x - fd).max() < 1e-6 * max(1.0, np.abs(fd).max())


@pytest.mark.parametrize("seed", [3, 4])
def test_the_penalty_gradient_matches_central_differences_where_limits_break(model, seed):
    limits = _limits(model)
    x = _state(model, 3.0, seed)
    assert (limits.margins(x)[0] < 0).sum() >= 3  # several rows violated, joints and feet
    g, H = limits.derivatives(x)
    fd = _central(limits.value, x)[0]
    assert np.abs(g - fd).max() < 1e-5 * max(1.0, np.abs(fd).max())
    assert np.allclose(H, H.T) and np.linalg.eigvalsh(H).min() > -1e-9  # Gauss–Newton: symmetric, PSD


def test_nothing_is_paid_where_every_limit_holds_with_its_margin(model):
    limits = _limits(model, touchdown=50.0, joint=100.0)
    x = _state(model, 0.5, 5)
    assert limits.margins(x)[0].min() > 0
    assert limits.value(x) == 0.0
    g, H = limits.derivatives(x)
    assert not g.any() and not H.any()


def test_the_touchdown_margin_is_the_shrunk_limit_on_the_foot_speed(model):
    """A state moving the base straight down at 3 m/s with the legs still: every foot falls at 3 m/s, z = ((1 − ε)
    s − 3) / s."""
    limits = PreImpactSpeedLimits(model, FEET, None, 2.0)
    x = np.zeros(2 * model.nv)
    x[2], x[model.nv + 2] = 0.3, -3.0
    assert np.allclose(limits.margins(x)[0], ((1 - SPEED_LIMIT_MARGIN) * 2.0 - 3.0) / 2.0, atol=1e-12)


def test_contact_costs_sum_and_drop_what_holds_nothing(model):
    level = LevelFeetCost(model, FEET, 1e3)
    speeds = _limits(model)
    x = _state(model, 3.0, 6)
    both = contact_costs(level, speeds)
    assert isinstance(both, ContactCosts)
    assert both.value(x) == pytest.approx(level.value(x) + speeds.value(x), rel=1e-14)
    g, H = both.derivatives(x)
    assert np.allclose(g, level.derivatives(x)[0] + speeds.derivatives(x)[0], atol=0, rtol=1e-14)
    assert contact_costs(level, PreImpactSpeedLimits(model, FEET)) is level  # limits that hold nothing dropped
    assert contact_costs(None, None) is None


def test_the_configs_speed_limits_reach_every_period_and_the_pre_impact_state():
    config = load_config(EXAMPLES / "solo12_landing.toml")
    L = landing_from_config(config, post_steps=4)
    assert isinstance(L.problem.flight_cost, StateSpeedPenalty)
    assert isinstance(L.problem.stance_cost, StateSpeedPenalty)
    assert np.array_equal(L.problem.flight_cost.limits, config.joint_speed_limits[6:])
    assert L.speed_limits.touchdown_limit == config.max_touchdown_speed
    assert isinstance(L.problem.contact_cost, ContactCosts) and L.speed_limits in L.problem.contact_cost.costs
    assert L.level_feet_weight > 0


def test_a_config_that_switches_the_speed_limits_off_gets_none(tmp_path):
    text = (EXAMPLES / "solo12_landing.toml").read_text()
    path = tmp_path / "off.toml"
    path.write_text(text.replace("[limits]", "[limits]\njoint_speed = false\nmax_touchdown_speed = false", 1)
                    if "[limits]" in text else text + "\n[limits]\njoint_speed = false\nmax_touchdown_speed = false\n")
    config = load_config(path)
    L = landing_from_config(config, post_steps=4)
    assert L.speed_limits is None
    assert not isinstance(L.problem.flight_cost, StateSpeedPenalty)
    assert isinstance(L.problem.contact_cost, LevelFeetCost)


def test_the_event_triggered_gradient_holds_through_a_violated_touchdown_limit():
    """The whole event-triggered rollout's ∂J/∂ū of the touchdown period against central differences, with the
    touchdown speed limit set below the feet's arrival speed so that its rows are active at x⁻."""
    config = load_config(EXAMPLES / "solo12_landing.toml")
    L = landing_from_config(config, post_steps=3)
    L.speed_limits.touchdown_limit = 0.5
    pre, post = L.pd_laws()
    pre.us[:] = np.random.default_rng(0).normal(scale=0.3, size=pre.us.shape)  # feet at odd heights: one lowest
    policy = EventPolicy(pre, post)
    ground = L.ground - 0.007
    roll, grad = rollout_gradient(L.problem, policy, ground)
    assert 0.05 < roll.touchdown.tau < 0.95
    assert (L.speed_limits.margins(roll.touchdown.x_minus)[0] < 0).any()
    k = roll.touchdown_index
    for node in (k - 1, k):
        for j in range(L.problem.nu):
            def cost(h, node=node, j=j):
                u = pre.us.copy()
                u[node, j] += h
                return event_rollout(L.problem, EventPolicy(type(pre)(pre.xs, u, pre.Ks), post), ground).cost
            fd = (cost(1e-6) - cost(-1e-6)) / 2e-6
            assert abs(grad.pre_us[node, j] - fd) < 1e-5 * max(1.0, abs(fd))


def test_the_reported_speeds_agree_with_the_free_flyer_model():
    """LeggedLanding.touchdown_speed and joint_speed_ratio on chart states against the fixed-step layer's own
    measures (rh_ddp.speed_limits) on the same states mapped to the config's free-flyer model."""
    from rh_ddp.speed_limits import joint_speed_ratio, touchdown_speeds

    config = load_config(EXAMPLES / "solo12_landing.toml")
    L = landing_from_config(config, post_steps=3)
    free = config.nominal_problem.nodes[0].dynamics.model
    xs = np.array([_state(L.problem.foot.model, 3.0, seed) for seed in (7, 8, 9)])
    ff = L.chart.trajectory_to_free_flyer(xs)
    feet = list(config.nominal_problem.reset_node(0).reset.contact_frames)
    for x, y in zip(xs, ff):
        expected = touchdown_speeds(free, y[None, None], [0], lambda j: feet)[0, 0]
        assert L.touchdown_speed(x) == pytest.approx(expected, rel=1e-10)
    assert L.joint_speed_ratio(xs) == pytest.approx(joint_speed_ratio(ff, free.nq, config.joint_speed_limits),
                                                    rel=1e-12)


def test_the_configs_contact_force_limits_reach_every_stance_period():
    """[limits] contact_forces (on in the example): the stance cost holds the friction cone and the least normal
    force by RH-DDP's exterior penalty on the stance mode's contact dynamics (the force-free problem does not), its
    gradient against central differences on the chart at a stance state and torques where the feet pull and slip."""
    from rh_ddp.legged.force_limits import ContactForcePenalty

    config = load_config(EXAMPLES / "solo12_landing.toml")
    L = landing_from_config(config, post_steps=3)

    def penalty(cost):
        while not isinstance(cost, ContactForcePenalty):
            if not hasattr(cost, "base"):
                return None
            cost = cost.base
        return cost

    cost = penalty(L.problem.stance_cost)
    assert cost.limits == config.contact_force_limits and cost.mode is L.stance.contacts
    assert penalty(L.force_free_problem.stance_cost) is None
    assert L.force_free_problem.flight_cost is L.problem.flight_cost
    pre, post = L.pd_laws()
    y = event_rollout(L.problem, EventPolicy(pre, post), L.ground).xs_post[1].copy()
    rng = np.random.default_rng(2)
    y[L.problem.nx // 2:] += 0.5 * rng.standard_normal(L.problem.nx // 2)
    u = 2.5 * rng.standard_normal(L.problem.nu)
    assert (cost.scaled_margins(y, u) < 0).sum() >= 2  # some rows violated: the penalty acts
    stance = L.problem.stance_cost
    d = L.problem.running_derivatives(True, y, u)
    fd_x = _central(lambda z: stance.value(z, u), y)[0]
    fd_u = _central(lambda w: stance.value(y, w), u)[0]
    scale = max(1.0, np.abs(fd_x).max(), np.abs(fd_u).max())
    assert np.abs(d.l_x - fd_x).max() / scale < 1e-6
    assert np.abs(d.l_u - fd_u).max() / scale < 1e-6


def test_a_config_without_contact_force_limits_has_no_force_free_problem(tmp_path):
    text = (EXAMPLES / "solo12_landing.toml").read_text()
    path = tmp_path / "off.toml"
    path.write_text(text.replace("[limits]", "[limits]\ncontact_forces = false", 1) if "[limits]" in text
                    else text + "\n[limits]\ncontact_forces = false\n")
    config = load_config(path)
    assert config.contact_force_limits is None
    L = landing_from_config(config, post_steps=3)
    assert L.force_free_problem is None


def test_solve_grounds_solves_without_the_force_limits_first():
    """The force-free problem's solve, then the penalised one from its plan: the result counts both."""
    from rh_ddp.events.solo12_terrain import pd_warm_start, solve_grounds
    from rh_ddp.solvers.base import SolverOptions
    from rh_ddp.solvers.event_tree import EventTreeSolver

    config = load_config(EXAMPLES / "solo12_landing.toml")
    L = landing_from_config(config, post_steps=3)
    init = pd_warm_start(L)
    free = EventTreeSolver(L.force_free_problem, np.array([L.ground]), SolverOptions(max_iter=2)).solve(
        type(init)(np.array([L.ground]), init.pre, list(init.posts)))
    result = solve_grounds(L, [0.0], init, 2)
    assert "without the contact-force limits" in result.message
    assert result.iterations >= free.iterations and len(result.history) >= len(free.history)
    assert result.history[:len(free.history)] == free.history  # the same first solve, deterministic


def test_the_task_problem_leaves_every_limits_penalty_out():
    """LeggedLanding.task_problem, what a MuJoCo run is costed by: the same rollouts as the plan's problem, its
    running costs without the speed and contact-force penalties, its contact cost the feet's spread alone; on a
    rollout that breaks the limits it costs less by exactly the penalties."""
    from rh_ddp.costs import PenalisedCost

    config = load_config(EXAMPLES / "solo12_landing.toml")
    L = landing_from_config(config, post_steps=3)
    T = L.task_problem
    assert not isinstance(T.flight_cost, PenalisedCost) and not isinstance(T.stance_cost, PenalisedCost)
    assert isinstance(T.contact_cost, LevelFeetCost)
    pre, post = L.pd_laws()
    pre.us[:] = np.random.default_rng(5).normal(scale=1.5, size=pre.us.shape)  # legs whipped: limits broken
    policy = EventPolicy(pre, post)
    full, task = event_rollout(L.problem, policy, L.ground), event_rollout(T, policy, L.ground)
    np.testing.assert_array_equal(full.xs_post, task.xs_post)
    speeds = L.speed_limits.value(full.touchdown.x_minus)
    assert speeds > 0 and task.cost < full.cost - 0.5 * speeds
