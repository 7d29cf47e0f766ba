"""A fixed-step plan executed event-triggered (rh_ddp.events.fixed_step): the charted law is the plan's own law on
the chart's states, the waiting rows follow the plan's touchdown state on the manifold, an adaptive policy's law at
d = 0 is its vertices' blend, and the Solo12 landing's HS-DDP plan, run event-triggered on its own ground, touches
down where the fixed-step plan put its impact and costs what it costs there."""

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("example_robot_data")

from rh_ddp.adaptive_policy import ImpactAdaptivePolicy  # noqa: E402
from rh_ddp.config import load_config  # noqa: E402
from rh_ddp.events import event_rollout  # noqa: E402
from rh_ddp.events.fixed_step import ChartedLaw, fixed_step_event_policy, nominal_trajectory  # noqa: E402
from rh_ddp.events.legged_landing import landing_from_config  # noqa: E402
from rh_ddp.rollout import Policy, evaluate  # noqa: E402
from rh_ddp.solver import SolverOptions, solve  # noqa: E402
from rh_ddp.state import EuclideanState  # noqa: E402

CONFIG = Path(__file__).resolve().parents[1] / "examples" / "solo12_landing.toml"


@pytest.fixture(scope="module")
def solo():
    config = load_config(CONFIG)
    landing = landing_from_config(config)
    hs = solve(config.nominal_problem, warm_start=config.warm_start(config.problem),
               options=SolverOptions(max_iter=60))
    return config, landing, hs


def test_the_charted_law_is_the_plans_own_law(solo):
    config, landing, hs = solo
    state, m = config.problem.state, config.problem.reset_steps[0]
    p = landing.problem
    policy = fixed_step_event_policy(hs.policy.xs, hs.policy.us, hs.policy.Ks, m, p.pre_steps, p.post_steps, p.dt,
                                     state=state, chart=landing.chart)
    assert isinstance(policy.pre, ChartedLaw) and policy.pre.steps == p.pre_steps
    assert policy.posts[0].steps == p.post_steps
    rng = np.random.default_rng(0)
    for k in (0, m - 1):
        x = landing.chart.from_free_flyer(hs.policy.xs[k]) + 0.05 * rng.normal(size=p.nx)
        own = hs.policy.us[k] + hs.policy.Ks[k] @ state.difference(hs.policy.xs[k], landing.chart.to_free_flyer(x))
        assert np.allclose(policy.pre.control(k, x), own, atol=1e-12)
    y = landing.chart.from_free_flyer(hs.policy.xs[m + 3])
    assert np.allclose(policy.posts[0].control(2, y), hs.policy.us[m + 3], atol=1e-9)
    # the waiting rows: the plan's touchdown state carried on at its velocity, on the manifold
    x_m, nq, nv = hs.policy.xs[m], state.nq, state.nv
    for w in (0, 3):
        expected = state.integrate(x_m, np.concatenate([w * p.dt * x_m[nq:], np.zeros(nv)]))
        assert np.allclose(policy.pre.xs[m + w], expected, atol=1e-12)
        assert np.array_equal(policy.pre.us[m + w], hs.policy.us[m - 1])


def test_the_hs_plan_event_triggered_touches_down_where_it_planned_its_impact(solo):
    config, landing, hs = solo
    m = config.problem.reset_steps[0]
    p = landing.problem
    policy = fixed_step_event_policy(hs.policy.xs, hs.policy.us, hs.policy.Ks, m, p.pre_steps, p.post_steps, p.dt,
                                     state=config.problem.state, chart=landing.chart)
    roll = event_rollout(landing.problem, policy, landing.ground)
    assert abs(roll.touchdown_time - m) < 0.01  # x_m, the plan's pre-impact state, is on the ground
    # the same motion costed by (T7) in the chart: within 1 % of the fixed-step plan's own cost at d = 0
    fixed = float(evaluate(config.problem, hs.policy, np.zeros((1, config.problem.nd))).costs[0])
    assert abs(roll.cost - fixed) < 0.01 * fixed


def test_an_adaptive_policys_law_at_d_zero_is_its_vertices_blend():
    rng = np.random.default_rng(1)
    n, nx, nu = 6, 4, 1
    vertices = np.array([[-1.0, -1.0], [-1.0, 1.0], [1.0, -1.0], [1.0, 1.0]])
    xs, us, Ks = rng.normal(size=(4, n + 1, nx)), rng.normal(size=(4, n, nu)), rng.normal(size=(4, n, nu, nx))
    adaptive = ImpactAdaptivePolicy(xs, us, Ks, [2], [vertices])
    bx, bu, bK = nominal_trajectory(adaptive, EuclideanState(nx))
    assert np.allclose(bx, xs.mean(axis=0)) and np.allclose(bu, us.mean(axis=0)) and np.allclose(bK, Ks.mean(axis=0))
    one = Policy(xs[0], us[0], Ks[0])
    assert nominal_trajectory(one, EuclideanState(nx))[0] is one.xs
    with pytest.raises(ValueError, match="one touchdown"):
        nominal_trajectory(ImpactAdaptivePolicy(np.tile(xs, (4, 1, 1)), np.tile(us, (4, 1, 1)),
                                                np.tile(Ks, (4, 1, 1, 1)), [2, 4], [vertices, vertices]),
                           EuclideanState(nx))
