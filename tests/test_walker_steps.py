"""The walker over several uncertain heel strikes (``make_walker_steps_problem``): what the problem is, built from
the swing scenario's pieces, its touchdown constraint (a step of the planned length, not a shuffle), and that its
warm start, built one step at a time, walks into each touchdown for any K (the whole solves are
``python -m benchmarks.walker_steps``)."""

import numpy as np
import pytest

from rh_ddp import ProblemDefinitionError
from rh_ddp.robots import two_link_walker as W
from rh_ddp.rollout import simulate


@pytest.fixture(scope="module")
def two_steps():
    return W.make_walker_steps_problem(2)


@pytest.fixture(scope="module")
def three_steps():
    problem = W.make_walker_steps_problem(3)
    return problem, W.step_by_step_start(problem)


def test_two_steps_have_two_uncertain_impacts_a_natural_step_apart(two_steps):
    p = two_steps
    step = len(W.swing_x0(W.SWING_RESET_STEP).step.xs) + 1
    assert p.reset_steps == [W.SWING_RESET_STEP, W.SWING_RESET_STEP + step]
    assert p.horizon == p.reset_steps[-1] + W.SWING_POST_IMPACT_STEPS
    assert len(p.uncertain_resets) == 2 and p.scenario_vertices().shape == (16, 4)  # 4^K leaves, d of 2K
    assert [c.step for c in p.constraints] == p.reset_steps  # a touchdown constraint before each impact
    assert all(c.constraint.step_length == W.natural_step_length() for c in p.constraints)
    np.testing.assert_array_equal(p.x0, W.swing_x0(W.SWING_RESET_STEP).x0)
    # the first step is the swing scenario's, node for node
    swing = W.make_walker_problem("swing")
    x, u, d = p.x0 + 1e-3, np.array([0.3, -0.2]), np.array([0.1, -0.15])
    np.testing.assert_allclose(p.nodes[0].dynamics.step(x, u), swing.nodes[0].dynamics.step(x, u), rtol=0, atol=1e-14)
    m = p.reset_steps[0]
    np.testing.assert_allclose(p.nodes[m].reset.apply(x, d), swing.nodes[m].reset.apply(x, d), rtol=0, atol=1e-14)


def test_the_natural_step_is_a_step_of_its_length():
    L = W.natural_step_length()
    x0 = W.natural_step_x0().x0
    touchdown = np.concatenate([x0[:4] + W.DT * x0[4:], x0[4:]])
    np.testing.assert_allclose(W.TouchdownConstraint(L).value(touchdown), [0.0, 0.0], atol=1e-12)
    # both feet down (the stance foot within the stance mode's drift, 1e-8 m): L = 2 l sin θ1 with θ2 = 2 θ1
    np.testing.assert_allclose(L, 2 * W.LEG_LENGTH * np.sin(touchdown[3] / 2), rtol=1e-6)


def test_the_touchdown_constraint_refuses_a_shuffle():
    """Both legs together, upright, meet the swing foot's height but not the step: the constraint says a step
    length short, so that no plan can meet a heel strike in place."""
    L = W.natural_step_length()
    together = np.array([0.3, 1.0, 0.0, 0.0, 0.1, 0.0, 0.1, 0.0])
    np.testing.assert_allclose(W.TouchdownConstraint(L).value(together), [0.0, -L], atol=1e-12)


@pytest.mark.parametrize("x", [
    np.array([0.58, 0.983, 0.186, 0.371, 0.84, -0.16, 0.86, 0.78]),     # at a touchdown
    np.array([-0.3, 0.7, -0.4, 1.1, 2.0, 0.5, -1.0, 3.0]),              # far from one (off-nominal)
])
def test_the_touchdown_jacobian_is_central_finite_differences(x):
    c, eps = W.TouchdownConstraint(0.35), 1e-6
    G = c.jacobian(x)
    fd = np.column_stack([(c.value(x + eps * e) - c.value(x - eps * e)) / (2 * eps) for e in np.eye(8)])
    assert G.shape == (2, 8)
    np.testing.assert_allclose(G, fd, rtol=0, atol=1e-8)


def test_the_warm_start_lands_each_heel_strike_at_its_planned_step(three_steps):
    """K = 3: rolled out at d = 0 through the nominal resets, the step-by-step warm start reproduces its pieces and
    puts the swing foot on the ground a step length ahead at every impact (the first within the natural step's
    own 0.5 mm and 3 mm, the solved ones within the solver's tolerance), upright all the way."""
    p, start = three_steps
    X, _ = simulate(p.nominal(), start.policy, np.zeros((1, 6)))
    np.testing.assert_allclose(X[0], start.policy.xs, rtol=0, atol=1e-9)
    g = np.array([c.constraint.value(X[0, c.step]) for c in p.constraints])
    assert np.all(np.abs(g[0]) < 3e-3) and np.all(np.abs(g[1:]) < 1e-3), g
    assert np.all(W.hip_height(X[0]) > 0.95)  # walking upright, then standing: never near a fall
    assert np.all(start.policy.us[p.reset_steps] == 0.0) and np.all(start.policy.Ks[p.reset_steps] == 0.0)


def test_the_warm_start_is_built_one_step_at_a_time(three_steps):
    """The first step is the natural step's controls; every next piece starts where the previous one ended, through
    the nominal reset, and is solved (converged) on the problem's own nodes; the same step repeated meets each
    heel strike at about the first step's pre-impact velocity."""
    p, start = three_steps
    m = p.reset_steps
    assert start.pieces[0] is None and len(start.pieces) == len(m) + 1
    np.testing.assert_array_equal(start.policy.us[:m[0]], W.swing_x0(m[0]).us)
    ends = m[1:] + [p.horizon]
    for j, (piece, end) in enumerate(zip(start.pieces[1:], ends)):
        lo = m[j] + 1
        assert piece.status.value == "converged" and piece.xs.shape == (end - lo + 1, 8)
        np.testing.assert_array_equal(piece.xs[0], p.nominal().nodes[m[j]].reset.apply(start.policy.xs[m[j]],
                                                                                         np.zeros(2)))
        np.testing.assert_array_equal(start.policy.us[lo:end], piece.us)
    v_first = start.policy.xs[m[0], 4:]
    for k in m[1:]:
        np.testing.assert_allclose(start.policy.xs[k, 4:], v_first, atol=0.15)


def test_a_nominal_problem_and_bad_step_counts_and_lengths():
    assert W.make_walker_steps_problem(3, robust=False).uncertain_resets == []
    with pytest.raises(ProblemDefinitionError, match="whole number of steps >= 1, got 1.5"):
        W.make_walker_steps_problem(1.5)
    for bad in (0.0, -0.1, 2.0, float("nan")):
        with pytest.raises(ProblemDefinitionError, match="step length must lie in"):
            W.make_walker_steps_problem(2, step_length=bad)


def test_hs_ddp_walks_three_steps_from_the_warm_start(three_steps):
    """HS-DDP from the step-by-step warm start (a few seconds at K = 3): converged, every heel strike a step of the
    planned length, and its policy walks every leaf of D^3 in closed loop through the full resets without a fall
    (the robust comparison is ``python -m benchmarks.walker_steps --steps 3``)."""
    from rh_ddp.rollout import evaluate
    from rh_ddp.solver import SolverOptions, solve

    p, start = three_steps
    hs = solve(p.nominal(), warm_start=start.policy, options=SolverOptions(max_iter=60))
    assert hs.status.value == "converged" and hs.constraint_violation <= 1e-4
    for c in p.constraints:
        assert np.all(np.abs(c.constraint.value(hs.xs[c.step])) <= 1e-4)
    leaves = p.scenario_vertices()
    closed_loop = evaluate(p, hs.policy, leaves)
    assert leaves.shape == (64, 6) and not np.any(W.falls(closed_loop.xs))
    assert np.all(np.isfinite(closed_loop.costs))


@pytest.mark.slow
def test_rh_ddp_over_the_active_leaves_walks_three_steps_below_hs_ddp(three_steps):
    """RH-DDP over reduced trees (``scenarios = "active"``, rh_ddp.solvers.active_leaves) from HS-DDP's plan: it
    converges from fewer than the 64 leaves, every touchdown held on every leaf, and over the 3^6 grid of D^3 (every
    leaf, the centre and the midpoints) in closed loop through the full resets it falls nowhere and its worst case
    is below HS-DDP's and at most the full tree's (118.979, docs/walker.md: 192 s, against some 6 s here).

    Slow (marked slow, run in CI): a K = 3 walker solve, a few rounds of trees of up to 10 leaves of 925 nodes."""
    from rh_ddp.rollout import evaluate
    from rh_ddp.solver import SolverOptions, solve

    p, start = three_steps
    hs = solve(p.nominal(), warm_start=start.policy)
    rh = solve(p, warm_start=hs, options=SolverOptions(scenarios="active"))
    assert rh.status.value == "converged", rh.message
    held = int(rh.message.split(" of 64 leaves in the tree of round")[0].rsplit("(", 1)[1])
    assert held < 64
    assert rh.vertices.shape == (64, 6) and rh.constraint_violation <= 1e-4
    grid = p.disturbance_set.grid(3)
    closed = {name: evaluate(p, r.policy, grid) for name, r in (("hs", hs), ("rh", rh))}
    assert not np.any(W.falls(closed["rh"].xs)) and not np.any(W.falls(closed["hs"].xs))
    assert closed["rh"].costs.max() < closed["hs"].costs.max()
    assert closed["rh"].costs.max() <= 118.979

