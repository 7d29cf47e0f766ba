"""Control bounds held by the comb-tree minimax (rh_ddp.solvers.event_tree, docs/design-terrain.md eq. (T16)): on
the hopper with a bound that is active, on the trunk (several leaves on a node) or on the branches, the solver and the
independent reference (SLSQP with the bounds, each inner stance minimum over the box) agree on the bounded robust
optimum; the bound holds at every node of every scenario's rollout, with the policy's own controls on the planned
grounds (no projection needed); the gains and feed-forwards of clamped components are zero; a box that never binds
gives the unbounded solve to the bit; and the event-triggered gradient through clamped controls matches central
differences."""

import numpy as np
import pytest

from rh_ddp.events.hopper import hopper_landing
from rh_ddp.events.policy import EventPolicy, FeedbackLaw
from rh_ddp.events.reference import epigraph_reference
from rh_ddp.events.rollout import event_rollout, rollout_gradient
from rh_ddp.solvers.base import SolverOptions, SolverStatus
from rh_ddp.solvers import event_tree
from rh_ddp.solvers.event_tree import EventTreeSolver, TreeIterate, TreeStep, branch_backward_pass, tree_backward_pass

GROUNDS = np.linspace(-0.02, 0.02, 5)
OPTIONS = SolverOptions(max_iter=100, tol=1e-12)
UNBOUNDED_WORST = 0.10028824932439283  # tests/test_event_tree.py's optimum, python -m rh_ddp.events.report
# the leg pushes only (u ≥ 0): active on the trunk, where the unbounded optimum pulls before the touchdown; and at
# most 28 N: active on the first stance periods of every branch, where it asks up to 38 N
BOUNDS = {"trunk": (0.0, np.inf), "branches": (0.0, 28.0)}


@pytest.fixture(scope="module", params=sorted(BOUNDS))
def solved(request):
    problem = hopper_landing(control_bounds=BOUNDS[request.param])
    solver = EventTreeSolver(problem, GROUNDS, OPTIONS)
    return request.param, problem, solver, solver.solve(), epigraph_reference(problem, GROUNDS)


def _at_bound(problem, us):
    return (us <= problem.u_lower) | (us >= problem.u_upper)


def test_bounded_solve_agrees_with_the_independent_reference(solved):
    where, problem, _, result, ref = solved
    assert result.status is SolverStatus.CONVERGED, result.message
    assert ref.success, ref.message
    assert result.worst_cost == pytest.approx(ref.worst_cost, rel=1e-8)
    assert np.allclose(result.costs, ref.costs, rtol=1e-7)
    assert result.touchdown_indices == ref.touchdown_indices
    assert result.worst_cost > UNBOUNDED_WORST * (1 + 1e-6)  # the bound costs something: it is active
    active = max(result.touchdown_indices) + 1
    assert np.allclose(result.policy.pre.us[:active], ref.flight_us[:active], atol=1e-4 * np.abs(ref.flight_us).max())
    on_trunk = _at_bound(problem, result.policy.pre.us[:active]).sum()
    on_branches = sum(_at_bound(problem, b.us).sum() for b in result.policy.posts)
    assert (on_trunk if where == "trunk" else on_branches) >= 2
    # SLSQP's optimum is at the same bounds (to its own rounding: it stops within 1e-16 of a bound)
    near = (ref.flight_us[:active] <= problem.u_lower + 1e-9) | (ref.flight_us[:active] >= problem.u_upper - 1e-9)
    assert np.array_equal(near, _at_bound(problem, result.policy.pre.us[:active]))


def test_the_bound_holds_at_every_node_of_every_rollout(solved):
    _, problem, _, result, _ = solved
    lo, hi = problem.u_lower, problem.u_upper
    unprojected = problem.with_control_bounds(None)
    for s, h in enumerate(GROUNDS):  # the policy's own controls on its planned grounds: no projection needed
        roll = event_rollout(unprojected, result.policy, h)
        us = np.vstack([roll.us_pre, roll.us_post])
        assert np.all(us >= lo - 1e-12) and np.all(us <= hi + 1e-12)
        assert roll.cost == pytest.approx(result.costs[s], rel=1e-12)
    for h in np.linspace(GROUNDS[0], GROUNDS[-1], 33):  # and between them, as executed
        roll = event_rollout(problem, result.policy, h)
        us = np.vstack([roll.us_pre, roll.us_post])
        assert np.isfinite(roll.cost) and np.all(us >= lo) and np.all(us <= hi)


def test_gains_and_feed_forwards_are_zero_on_clamped_components(solved):
    where, problem, solver, result, _ = solved
    it = TreeIterate(problem, result.grounds, result.policy.pre, list(result.policy.posts))
    trunk, branches = it.reference_policy()
    step = tree_backward_pass(problem, it, trunk, branches, result.weights, solver.mu)
    clamped = step.trunk_clamped
    if where == "trunk":
        assert clamped.sum() >= 2
    assert np.all(step.trunk_K[clamped] == 0.0)
    assert np.all(step.trunk_kappas[:, clamped] == 0.0)
    assert np.any(step.trunk_K[~clamped] != 0.0)
    n_branch = 0
    for K, kappa, kappa0, c in zip(step.branch_K, step.branch_kappa, step.branch_kappa0, step.branch_clamped):
        assert np.all(K[c] == 0.0) and np.all(kappa[c] == 0.0)
        assert np.all(np.abs(kappa0) < 1e-9)  # at the optimum every clamped component is at its bound
        n_branch += int(c.sum())
    if where == "branches":
        assert n_branch >= 2
    assert step.clamped_set_holds(result.weights, 0.0)
    # the branches returned for execution keep the feedback on the components held at the bound: the Riccati
    # gains without the box along the same rollout (the solve's zero rows would leave them open loop between the
    # planned grounds)
    unbounded = problem.with_control_bounds(None)
    for post, roll in zip(result.policy.posts, it.rolls):
        if _at_bound(problem, roll.us_post).any():
            assert np.array_equal(post.Ks, branch_backward_pass(unbounded, roll, 1.0, OPTIONS.reg_init).Ks)
            assert np.all(post.Ks[:, 0] != 0.0)


def test_a_box_that_never_binds_gives_the_unbounded_solve_to_the_bit():
    free = EventTreeSolver(hopper_landing(), GROUNDS, OPTIONS).solve()
    wide = EventTreeSolver(hopper_landing(control_bounds=(-1e9, 1e9)), GROUNDS, OPTIONS).solve()
    assert free.worst_cost == pytest.approx(UNBOUNDED_WORST, rel=1e-12)
    assert wide.iterations == free.iterations and wide.status is free.status
    assert np.array_equal(wide.costs, free.costs)
    for a, b in [(wide.policy.pre, free.policy.pre)] + list(zip(wide.policy.posts, free.policy.posts)):
        assert np.array_equal(a.us, b.us) and np.array_equal(a.Ks, b.Ks) and np.array_equal(a.xs, b.xs)


def test_event_triggered_gradient_through_clamped_controls():
    """(T8) with the box: a component the projection moves does not depend on the law; ∂J/∂ū, ∂J/∂K and ∂J/∂x0
    against central differences of the whole rollout, with controls well outside, inside and the feedback acting."""
    problem = hopper_landing(control_bounds=(-0.5, 30.0))
    rng = np.random.default_rng(3)
    pre_us = rng.uniform(-1.0, 1.0, size=(problem.pre_steps, 1))   # about half below −0.5: clamped
    post_us = np.linspace(40.0, 8.0, problem.post_steps)[:, None]  # the first ones above 30: clamped
    pre = FeedbackLaw(np.tile(problem.x0, (problem.pre_steps, 1)), pre_us,
                      rng.normal(scale=0.5, size=(problem.pre_steps, 1, problem.nx)))
    post = FeedbackLaw(np.zeros((problem.post_steps, problem.nx)), post_us,
                       rng.normal(scale=2.0, size=(problem.post_steps, 1, problem.nx)))
    ground = -0.007
    roll, grad = rollout_gradient(problem, EventPolicy(pre, post), ground)
    assert roll.clamped_pre.any() and roll.clamped_post.any() and not roll.clamped_post.all()
    eps = 1e-6

    def cost(pre_law, post_law, x0=None):
        return event_rollout(problem, EventPolicy(pre_law, post_law), ground, x0).cost

    def fd(shift):
        return (shift(eps) - shift(-eps)) / (2 * eps)

    k_td = roll.touchdown_index
    for k in range(k_td + 1):
        def shifted_pre(d, k=k):
            us = pre.us.copy()
            us[k] += d
            return cost(FeedbackLaw(pre.xs, us, pre.Ks), post)
        assert grad.pre_us[k, 0] == pytest.approx(fd(shifted_pre), rel=1e-5, abs=1e-8)
        if roll.clamped_pre[k, 0]:
            assert grad.pre_us[k, 0] == 0.0
    for j in range(problem.post_steps):
        def shifted_post(d, j=j):
            us = post.us.copy()
            us[j] += d
            return cost(pre, FeedbackLaw(post.xs, us, post.Ks))

        def shifted_gain(d, j=j):
            Ks = post.Ks.copy()
            Ks[j, 0, 0] += d
            return cost(pre, FeedbackLaw(post.xs, post.us, Ks))
        assert grad.post_us[j, 0] == pytest.approx(fd(shifted_post), rel=1e-5, abs=1e-8)
        assert grad.post_Ks[j, 0, 0] == pytest.approx(fd(shifted_gain), rel=1e-5, abs=1e-8)
    fd_x0 = np.array([fd(lambda d, e=e: cost(pre, post, problem.x0 + d * e)) for e in np.eye(problem.nx)])
    assert np.allclose(grad.x0, fd_x0, rtol=1e-5, atol=1e-7)


def test_bad_control_bounds_are_refused():
    with pytest.raises(ValueError, match="below its upper bound"):
        hopper_landing(control_bounds=(1.0, 1.0))
    with pytest.raises(ValueError, match="each 1 numbers"):
        hopper_landing(control_bounds=([0.0, 0.0], [1.0, 1.0]))
    with pytest.raises(ValueError, match="each 1 numbers"):
        hopper_landing(control_bounds=(np.nan, 1.0))


def test_the_clamped_set_is_checked_against_the_qps_weights():
    """(T14) with bounds: a component clamped at its lower bound for the weights of the pass is stationary only if
    the λ*-weighted gradient still pushes it out (the bound's multiplier ≥ 0); two leaves pulling either way."""
    S, N, nu, nx = 2, 1, 1, 2
    clamped, at_lower = np.ones((N, nu), dtype=bool), np.ones((N, nu), dtype=bool)
    Q_u = np.array([[[1.0]], [[-3.0]]])  # leaf 0 pushes below the lower bound, leaf 1 up into the box
    step = TreeStep(np.zeros((N, nu, nx)), np.zeros((S, N, nu)), [], [], np.eye(S), np.zeros((N, nu)), [],
                    np.zeros(S), 0.0, clamped, at_lower, Q_u, [], np.arange(S))
    assert step.clamped_set_holds(np.array([1.0, 0.0]), 0.0)
    assert step.clamped_set_holds(np.array([0.75, 0.25]), 0.0)   # 0.75 − 0.75 = 0: a zero multiplier
    assert not step.clamped_set_holds(np.array([0.5, 0.5]), 0.0)
    step.trunk_at_lower[:] = False                                  # the same gradients at the upper bound
    assert step.clamped_set_holds(np.array([0.5, 0.5]), 0.0)
    assert not step.clamped_set_holds(np.array([1.0, 0.0]), 0.0)


def test_a_decrease_that_vanishes_only_under_regularisation_is_not_convergence(monkeypatch):
    """With u ≤ 25 N the solve from zero controls drives the lowest ground's touchdown onto a period boundary (the
    cost kink). Without the piece on the boundary's other side in the model (eq. (T17) switched off), the line
    search then raises μ until Δ, which shrinks with μ, passes (T14). Judged at reg_init, Δ is not small: failed,
    the message says why."""
    monkeypatch.setattr(event_tree, "KINK_WINDOW", 0.0)
    result = EventTreeSolver(hopper_landing(control_bounds=(-np.inf, 25.0)), GROUNDS, OPTIONS).solve()
    assert result.status is SolverStatus.FAILED
    assert "only at regularisation" in result.message and "kink" in result.message
    check_history(result)


def check_history(result):
    """Every record of a solve says what its iteration did: no negative decrease, step or reduction; a step taken
    (ε > 0) is accepted and a reduction is only a step's; a record without a step is not accepted, except the last
    one of a converged solve (the stationary iterate itself)."""
    assert result.history, "the solve kept no record"
    for i, h in enumerate(result.history):
        assert h.expected_reduction >= 0.0 and h.step >= 0.0 and h.reduction >= 0.0, h
        if h.step > 0.0:
            assert h.accepted, h
        else:
            assert h.reduction == 0.0, h
            last_converged = i == len(result.history) - 1 and result.status is SolverStatus.CONVERGED
            assert h.accepted == last_converged, h


@pytest.mark.parametrize("bounds, max_iter", [(None, 100), ((0.0, 28.0), 100), ((0.0, np.inf), 100), ((0.0, 28.0), 5)])
def test_every_record_of_the_history_says_what_its_iteration_did(bounds, max_iter):
    result = EventTreeSolver(hopper_landing(control_bounds=bounds), GROUNDS,
                             SolverOptions(max_iter=max_iter, tol=1e-12)).solve()
    assert (result.status is SolverStatus.CONVERGED) == (max_iter == 100), result.message
    check_history(result)


def test_an_optimum_on_a_period_boundary_is_found_and_agrees_with_the_independent_reference():
    """The same solve with eq. (T17): the lowest ground's touchdown at the optimum sits on a period boundary (the
    reference, SLSQP over the controls, puts it at τ = 0 of the next period, the solver at τ = 1 of this one: the
    same contact), and the minimax with both pieces of that ground's cost converges to the reference's optimum."""
    problem = hopper_landing(control_bounds=(-np.inf, 25.0))
    result = EventTreeSolver(problem, GROUNDS, OPTIONS).solve()
    ref = epigraph_reference(problem, GROUNDS)
    assert ref.success, ref.message
    assert result.status is SolverStatus.CONVERGED, result.message
    check_history(result)  # its solve repeats a backward pass whose clamped set λ* does not hold (eq. (T16))
    assert result.worst_cost == pytest.approx(ref.worst_cost, rel=1e-8)
    assert np.allclose(result.costs, ref.costs, rtol=1e-6)
    times = np.array(result.touchdown_indices) + np.array(result.touchdown_fractions)
    on_boundary = np.abs(times - np.round(times)) < event_tree.KINK_WINDOW
    assert on_boundary[0] and not on_boundary[1:].any()
    assert round(times[0]) in (ref.touchdown_indices[0], ref.touchdown_indices[0] + 1)  # the boundary it sits on
    assert result.touchdown_indices[1:] == ref.touchdown_indices[1:]
