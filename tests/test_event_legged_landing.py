"""The Solo12 landing of examples/solo12_landing.toml as a touchdown problem of the events layer, on a shortened
stance phase: the config's start and references carried to the Euclidean base chart, the PD warm start landing on
every ground of ±2 cm, the event-triggered gradient through the multibody touchdown against central differences,
and a few comb-tree iterations lowering the worst case."""

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("example_robot_data")

from rh_ddp.config import load_config  # noqa: E402
from rh_ddp.events import BranchedEventPolicy, EventPolicy, event_rollout, rollout_gradient  # noqa: E402
from rh_ddp.events.legged_landing import landing_from_config  # noqa: E402
from rh_ddp.solvers.base import SolverOptions  # noqa: E402
from rh_ddp.solvers.event_tree import EventTreeSolver  # noqa: E402

from event_gradient_check import check_event_gradient  # noqa: E402

CONFIG = Path(__file__).resolve().parents[1] / "examples" / "solo12_landing.toml"


@pytest.fixture(scope="module")
def landing():
    config = load_config(CONFIG)
    return config, landing_from_config(config, post_steps=4)


def test_start_and_references_carried_to_the_chart(landing):
    config, L = landing
    x0 = config.nominal_problem.x0
    assert np.allclose(L.chart.to_free_flyer(L.problem.x0), x0, atol=1e-12)
    assert L.problem.foot.value(L.problem.x0) > L.ground + 0.02  # in flight above the highest ground
    assert L.torque_limit is not None and np.all(L.torque_limit > 0)


@pytest.mark.parametrize("offset", [-0.02, 0.0, 0.013, 0.02])
def test_pd_warm_start_lands_on_every_ground(landing, offset):
    _, L = landing
    pre, post = L.pd_laws()
    roll = event_rollout(L.problem, EventPolicy(pre, post), L.ground + offset)
    assert roll.touchdown_index is not None and np.isfinite(roll.cost)
    assert abs(L.problem.foot.value(roll.touchdown.x_minus) - (L.ground + offset)) < 1e-12
    assert not L.falls(roll)


def test_event_triggered_gradient_through_the_multibody_touchdown(landing):
    """∂J/∂x0 and ∂J/∂ū of the touchdown period and the one before it, against central differences of the whole
    event-triggered rollout, on a ground the touchdown meets mid-period."""
    _, L = landing
    p = L.problem
    pre, post = L.pd_laws()
    rng = np.random.default_rng(0)
    pre.us[:] = rng.normal(scale=0.3, size=pre.us.shape)  # off the warm start: legs moving, feet at odd heights
    check_event_gradient(p, EventPolicy(pre, post), L.ground - 0.007)


def test_a_few_comb_tree_iterations_lower_the_worst_case(landing):
    _, L = landing
    grounds = L.ground + np.array([-0.02, 0.02])
    pre, post = L.pd_laws()
    init = BranchedEventPolicy(grounds, pre, [post, post])
    start = max(event_rollout(L.problem, init.scenario(s), h).cost for s, h in enumerate(grounds))
    result = EventTreeSolver(L.problem, grounds, SolverOptions(max_iter=6)).solve(init)
    assert result.worst_cost < 0.9 * start
    again = [event_rollout(L.problem, result.policy.scenario(s), h).cost for s, h in enumerate(grounds)]
    assert np.allclose(again, result.costs, rtol=1e-12)


def test_the_problem_holds_the_configs_torque_box(landing):
    """The config's [limits] torque bound is the touchdown problem's control box (one source: the config's
    u_bounds), and every event-triggered rollout projects onto it; u_limit clips a plan made without it."""
    config, L = landing
    lo, hi = config.nominal_problem.u_bounds
    assert np.array_equal(L.problem.u_upper, hi[0]) and np.array_equal(L.problem.u_lower, lo[0])
    assert np.array_equal(L.torque_limit, hi[0])
    pre, post = L.pd_laws()
    policy = EventPolicy(pre, post)
    ground = L.ground - 0.02
    unbounded = L.problem.with_control_bounds(None)
    free = event_rollout(unbounded, policy, ground)
    assert np.abs(free.us_post).max() > L.torque_limit.max()  # the PD asks for more than the bound
    held = event_rollout(L.problem, policy, ground)
    assert np.all(np.abs(np.vstack([held.us_pre, held.us_post])) <= L.torque_limit)
    assert held.clamped_post.any() and not free.clamped_post.any()
    clipped = event_rollout(unbounded, policy, ground, u_limit=L.torque_limit)
    assert clipped.cost == held.cost
    same = event_rollout(unbounded, policy, ground, u_limit=np.full(L.problem.nu, 1e6))
    assert same.cost == free.cost
    with pytest.raises(ValueError, match="positive"):
        event_rollout(L.problem, policy, ground, u_limit=np.zeros(L.problem.nu))


def test_event_triggered_gradient_with_the_level_feet_cost(landing):
    """The contact cost at x⁻ enters (T8) through ∂x⁻/∂(x_k, u_k): ∂J/∂x0 against central differences."""
    config, _ = landing
    L = landing_from_config(config, post_steps=3, level_feet_weight=1e4)
    assert L.problem.contact_cost is not None
    p = L.problem
    pre, post = L.pd_laws()
    pre.us[:] = np.random.default_rng(1).normal(scale=0.3, size=pre.us.shape)
    policy = EventPolicy(pre, post)
    ground = L.ground - 0.004
    roll, grad = rollout_gradient(p, policy, ground)
    assert p.contact_cost.value(roll.touchdown.x_minus) > 1e-3  # the feet are not level: the term acts
    eps = 1e-6
    fd = np.array([(event_rollout(p, policy, ground, p.x0 + eps * e).cost
                    - event_rollout(p, policy, ground, p.x0 - eps * e).cost) / (2 * eps) for e in np.eye(p.nx)])
    assert np.abs(grad.x0 - fd).max() < 1e-5 * max(1.0, np.abs(fd).max())


def _waiting(L, pre, post, grounds):
    """(the policy of ``pre`` and ``post`` on ``grounds``, the last period a planned ground touches down in, its
    waiting policy), the planned grounds' rollouts checked unchanged by the waiting law."""
    p = L.problem
    policy = BranchedEventPolicy(grounds, pre, [post] * len(grounds))
    rolls = [event_rollout(p, policy.scenario(s), h) for s, h in enumerate(grounds)]
    last = max(r.touchdown_index for r in rolls)
    waiting = L.waiting_for_the_ground(policy, last)
    for s, h in enumerate(grounds):
        assert event_rollout(p, waiting.scenario(s), h).cost == rolls[s].cost
    np.testing.assert_array_equal(waiting.pre.us[:last + 1], pre.us[:last + 1])
    lower = event_rollout(p, waiting.scenario(0), L.ground - 0.02)
    assert lower.touchdown_index > last and not L.falls(lower)  # a lower ground lands in a waiting period
    return rolls, last, waiting


def test_periods_no_planned_ground_reaches_wait_in_the_landing_posture(landing):
    """LeggedLanding.waiting_for_the_ground from free flight: after the last planned touchdown period the flight law
    holds the lowest planned ground's pre-impact joint posture at rest under the config's PD gains, with zero
    feed-forward; the planned grounds' rollouts do not change; a lower ground lands in a waiting period."""
    _, L = landing
    p = L.problem
    pre, post = L.pd_laws()
    rng = np.random.default_rng(1)
    pre.us[:] = rng.normal(scale=0.2, size=pre.us.shape)  # what an iterate might leave in unreached periods
    rolls, last, waiting = _waiting(L, pre, post, L.ground + np.array([-0.01, 0.01]))
    nv, K = p.nx // 2, L.joint_pd_gains()
    posture = rolls[0].touchdown.x_minus
    for k in range(last + 1, p.pre_steps):
        assert not waiting.pre.us[k].any()
        np.testing.assert_array_equal(waiting.pre.Ks[k], K)
        np.testing.assert_array_equal(waiting.pre.xs[k][6:nv], posture[6:nv])
        assert not waiting.pre.xs[k][nv + 6:].any()
    # u = K (x − x̄) at a waiting period: joint torques toward the posture, nothing on the base
    x = waiting.pre.xs[last + 1].copy()
    x[7] += 0.1
    assert np.allclose(waiting.pre.control(last + 1, x), K @ (x - waiting.pre.xs[last + 1]))
    assert waiting.pre.control(last + 1, x)[1] == pytest.approx(-L.pd_gains[0] * 0.1)


@pytest.fixture(scope="module")
def step():
    return landing_from_config(load_config(CONFIG.parent / "zoo" / "solo12_trot.toml"), post_steps=4)


def test_a_steps_periods_no_planned_ground_reaches_continue_the_last_planned_period(step):
    """LeggedLanding.waiting_for_the_ground on a step (the trot's stance pair held): after the last planned
    touchdown period the flight law continues that period's law (its feed-forward and gains held, its reference
    the model's flight continuation under that feed-forward); the planned grounds' rollouts do not change; a lower
    ground lands in a waiting period."""
    L = step
    p = L.problem
    pre, post = L.pd_laws()
    rng = np.random.default_rng(1)
    pre.us[:] = rng.normal(scale=0.2, size=pre.us.shape)  # what an iterate might leave in unreached periods
    x = p.x0  # the trunk's references on its own flight, and gains that differ from period to period
    for k in range(pre.steps):
        pre.xs[k], pre.Ks[k] = x, (1.0 + 0.1 * k) * L.joint_pd_gains()
        x = p.flight_step(x, p.clamp(pre.us[k]))
    _, last, waiting = _waiting(L, pre, post, L.ground + np.array([0.005, 0.015]))  # the swing feet start 3 cm up
    for k in range(last + 1, p.pre_steps):
        np.testing.assert_array_equal(waiting.pre.us[k], pre.us[last])
        np.testing.assert_array_equal(waiting.pre.Ks[k], pre.Ks[last])
        np.testing.assert_allclose(waiting.pre.xs[k], p.flight_step(waiting.pre.xs[k - 1], p.clamp(pre.us[last])),
                                   rtol=0, atol=1e-12)
    np.testing.assert_array_equal(waiting.pre.Ks[:last + 1], pre.Ks[:last + 1])
    np.testing.assert_array_equal(waiting.pre.xs[:last + 1], pre.xs[:last + 1])


def test_auto_pd_gains_are_the_fixed_step_plans_own_in_its_mode_after_the_impact():
    """With warm_start_gains "auto" the touchdown problem's joint PD is, joint by joint, the gains the fixed-step
    plan's PD warm start uses in its first mode after the impact (rh_ddp.legged.mode_pd_gains), on the base
    nothing; with the config's [10, 0.3] every joint has those."""
    from rh_ddp.config import parse_config
    from rh_ddp.legged import mode_pd_gains

    text = CONFIG.read_text().replace("warm_start_gains = [10.0, 0.3]", 'warm_start_gains = "auto"')
    assert 'warm_start_gains = "auto"' in text
    config = parse_config(text, base_dir=CONFIG.parent, source=str(CONFIG))
    L = landing_from_config(config, post_steps=4)
    stance = config.nominal_problem.nodes[int(config.nominal_problem.reset_steps[0]) + 1].dynamics
    kp, kd = mode_pd_gains(stance, config.nominal_problem.x0[:19], stance.B, "auto")
    K = L.joint_pd_gains()
    nv = L.problem.nx // 2
    np.testing.assert_array_equal(K[:, 6:nv], -np.diag(kp))
    np.testing.assert_array_equal(K[:, nv + 6:], -np.diag(kd))
    assert np.all(K[:, :6] == 0) and np.all(K[:, nv:nv + 6] == 0) and len(set(np.round(kp, 9))) > 1
    fixed = landing_from_config(load_config(CONFIG), post_steps=4).joint_pd_gains()
    np.testing.assert_array_equal(fixed[:, 6:nv], -10.0 * np.eye(12))


def test_the_level_feet_cost_follows_the_configs_touchdown_constraint():
    """The feet's spread is costed at the contact with ``[contacts] touchdown_constraint = true`` and not without it
    (its default, false)."""
    from rh_ddp.config import parse_config

    text = CONFIG.read_text()
    assert "touchdown_constraint = true" in text
    with_it = landing_from_config(parse_config(text, base_dir=CONFIG.parent, source=str(CONFIG)), post_steps=3)
    without = landing_from_config(parse_config("\n".join(line for line in text.splitlines()
                                                          if not line.startswith("touchdown_constraint")),
                                               base_dir=CONFIG.parent, source=str(CONFIG)), post_steps=3)
    # the task's own contact cost (the limits' penalties left out): the level-feet cost, or none
    assert type(with_it.task_problem.contact_cost).__name__ == "LevelFeetCost"
    assert without.task_problem.contact_cost is None


@pytest.mark.parametrize("config", ["solo12_landing.toml", "zoo/solo12_trot.toml"])
def test_the_level_feet_cost_is_the_documented_weight_times_the_impact_feets_spread(config):
    """w Σ (z_i − z̄)² over the feet that impact (four on the landing, the swing pair of the trot), w the documented
    LEVEL_FEET_WEIGHT (one foot 1 mm above three level ones: 0.075), z_i from Pinocchio's frame placements at a
    state whose feet are not level."""
    import pinocchio as pin

    from rh_ddp.events.legged_landing import LEVEL_FEET_WEIGHT

    L = landing_from_config(load_config(CONFIG.parent / config), post_steps=3)
    cost, p = L.task_problem.contact_cost, L.problem
    feet = list(p.foot.frames)
    assert len(feet) == (4 if config == "solo12_landing.toml" else 2)
    x = p.x0.copy()
    x[6:p.nx // 2] += np.random.default_rng(0).normal(scale=0.1, size=p.nx // 2 - 6)  # the joints moved
    model = p.foot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, x[:model.nv])
    z = np.array([data.oMf[model.getFrameId(f)].translation[2] for f in feet])
    assert np.ptp(z) > 1e-3
    assert cost.value(x) == pytest.approx(LEVEL_FEET_WEIGHT * np.sum((z - z.mean()) ** 2), rel=1e-12)
    assert LEVEL_FEET_WEIGHT * (0.75e-3 ** 2 + 3 * 0.25e-3 ** 2) == pytest.approx(0.075)


def test_the_stance_lasts_the_configs_periods_after_the_impact_by_default():
    """Without ``post_steps`` the touchdown problem's stance has the config's horizon less the reset step less the
    impact node: examples/solo12_landing.toml's 72 and 12, 59 periods (as ``rh-ddp simulate`` reports them)."""
    config = load_config(CONFIG)
    L = landing_from_config(config)
    assert L.problem.post_steps == 72 - 12 - 1 == 59
    assert L.problem.pre_steps == 12 + 6  # the reset step and [terrain] extra_flight_steps' default
