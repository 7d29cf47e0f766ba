"""The comb-tree minimax solver over grounds of uncertain height (rh_ddp.solvers.event_tree): it agrees with the
independent reference of tests/test_event_reference.py (SLSQP on the epigraph NLP), its returned policy rolled out
event-triggered over a dense grid of grounds (interior ones included) has its worst case where the solver says, the
saltation-aware derivatives are what make it converge, and its statuses say what happened."""

import numpy as np
import pytest

from rh_ddp.costs import QuadraticTerminalCost
from rh_ddp.events.hopper import HopperFlight, hopper_landing
from rh_ddp.events.problem import TouchdownProblem
from rh_ddp.events.reference import epigraph_reference, interval_values
from rh_ddp.events.rollout import event_rollout
from rh_ddp.solvers.base import SolverOptions, SolverStatus
from rh_ddp.solvers.event_tree import EventTreeSolver

GROUNDS = np.linspace(-0.02, 0.02, 5)
OPTIONS = SolverOptions(max_iter=100, tol=1e-12)


@pytest.fixture(scope="module")
def solved():
    problem = hopper_landing()
    result = EventTreeSolver(problem, GROUNDS, OPTIONS).solve()
    return problem, result, epigraph_reference(problem, GROUNDS)


def test_solver_agrees_with_the_independent_reference(solved):
    problem, result, ref = solved
    assert result.status is SolverStatus.CONVERGED, result.message
    assert ref.success, ref.message
    assert result.worst_cost == pytest.approx(ref.worst_cost, rel=1e-8)
    assert np.allclose(result.costs, ref.costs, rtol=1e-7)  # the inactive leaves too (their branches refined)
    assert result.touchdown_indices == ref.touchdown_indices
    assert result.worst_ground == GROUNDS[0] and result.weights[0] == pytest.approx(1.0)
    active = max(result.touchdown_indices) + 1  # the flight controls some ground still uses
    assert np.allclose(result.policy.pre.us[:active], ref.flight_us[:active], atol=1e-4 * np.abs(ref.flight_us).max())


def test_returned_policy_over_a_dense_grid_of_grounds(solved):
    problem, result, ref = solved
    grid = np.linspace(GROUNDS[0], GROUNDS[-1], 81)
    rolls = [event_rollout(problem, result.policy, h) for h in grid]
    costs = np.array([r.cost for r in rolls])
    assert costs.max() <= result.worst_cost * (1 + 1e-9)
    assert grid[int(costs.argmax())] == GROUNDS[0]
    assert len({r.touchdown_index for r in rolls}) >= 3
    # each interior ground, following the interpolated stance law, within 1e-6 of its own best stance (T10)
    best, _ = interval_values(problem, result.policy.pre.us, grid)
    assert np.all(costs >= best * (1 - 1e-12))
    assert np.max((costs - best) / best) < 1e-6


def test_the_touchdown_time_derivatives_are_what_converge(monkeypatch):
    """Without τ's gradients (the touchdown's Jacobians at a fixed touchdown time) the model is wrong at the
    touchdown and the solve does not reach the optimum within the same budget."""
    import rh_ddp.events.touchdown as touchdown
    problem = hopper_landing()
    exact = EventTreeSolver(problem, GROUNDS, OPTIONS).solve()
    monkeypatch.setattr(touchdown, "touchdown_fraction_gradients",
                        lambda g_x, jac, dt: (0.0 * g_x, np.zeros(jac.f_u.shape[1])))
    blind = EventTreeSolver(problem, GROUNDS, SolverOptions(max_iter=exact.iterations, tol=1e-12)).solve()
    assert blind.status is not SolverStatus.CONVERGED
    assert blind.worst_cost > exact.worst_cost * (1 + 1e-6)


def test_statuses_say_what_happened():
    problem = hopper_landing()
    short = EventTreeSolver(problem, GROUNDS, SolverOptions(max_iter=3, tol=1e-12)).solve()
    assert short.status is SolverStatus.MAX_ITERATIONS and short.iterations == 3
    assert "3 iterations" in short.message
    none = EventTreeSolver(problem, GROUNDS, SolverOptions(max_iter=0)).solve()  # no budget: the start itself
    assert none.status is SolverStatus.MAX_ITERATIONS and none.iterations == 0 and none.history == []
    start = EventTreeSolver(problem, GROUNDS).initial_policy()
    assert none.worst_cost == max(event_rollout(problem, start.scenario(s), h).cost for s, h in enumerate(GROUNDS))
    unreachable = EventTreeSolver(hopper_landing(pre_steps=4), GROUNDS, OPTIONS).solve()
    assert unreachable.status is SolverStatus.FAILED
    assert "does not reach the grounds" in unreachable.message and np.isinf(unreachable.worst_cost)
    np.testing.assert_array_equal(unreachable.weights, np.full(len(GROUNDS), 1.0 / len(GROUNDS)))  # no QP ran
    with pytest.raises(ValueError, match="repeat"):
        EventTreeSolver(problem, [0.0, 0.0])
    with pytest.raises(ValueError, match="must start in flight"):
        EventTreeSolver(problem, [0.0, 0.2])
    for bad in ([], [[0.0, 0.01]], [0.0, np.nan], [np.inf]):
        with pytest.raises(ValueError, match="non-empty list of finite heights"):
            EventTreeSolver(problem, bad)


def test_two_grounds_balanced_at_the_optimum():
    """A task that asks for a body height fixed in the world (0.2459 m) as well as above the foot (0.25 m): both
    ends of the interval are worst, the QP over the leaves' weights balances them, and the reference agrees."""
    problem = hopper_landing()
    leg, body = np.array([1.0, -1.0, 0, 0]), np.array([1.0, 0, 0, 0])
    speed = np.array([0, 0, 1.0, 0])
    Qf = 100 * np.outer(leg, leg) + 10 * np.outer(speed, speed) + 300 * np.outer(body, body)
    x_ref = np.linalg.lstsq(Qf, 100 * leg * 0.25 + 300 * body * 0.2459, rcond=None)[0]
    problem.terminal_cost = QuadraticTerminalCost(Qf, x_ref=x_ref)
    grounds = np.array([-0.02, 0.0, 0.02])
    result = EventTreeSolver(problem, grounds, OPTIONS).solve()
    ref = epigraph_reference(problem, grounds)
    assert result.status is SolverStatus.CONVERGED, result.message
    assert ref.success, ref.message
    assert result.worst_cost == pytest.approx(ref.worst_cost, rel=1e-8)
    assert result.weights[0] > 1e-2 and result.weights[2] > 1e-2
    assert result.costs[0] == pytest.approx(result.costs[2], rel=1e-9)
    assert np.allclose(result.costs, ref.costs, rtol=1e-7)


class DraggedFlight(HopperFlight):
    """The hopper's flight with quadratic air drag on the body and a nonlinear leg term: nonlinear dynamics before
    the touchdown (the solver's Hessians are then Gauss–Newton, not exact)."""

    drag = 2.0

    def acceleration(self, x, u):
        a = super().acceleration(x, u)
        a[0] -= self.drag * x[2] * abs(x[2])
        a[1] -= 0.5 * np.sin(8 * (x[0] - x[1]))
        return a

    def acceleration_jacobians(self, x, u):
        a_x, a_u = super().acceleration_jacobians(x, u)
        a_x = a_x.copy()
        a_x[0, 2] -= 2 * self.drag * abs(x[2])
        c = 4.0 * np.cos(8 * (x[0] - x[1]))
        a_x[1, 0] -= c
        a_x[1, 1] += c
        return a_x, a_u


def test_nonlinear_flight_dynamics_agree_with_the_reference():
    mode = DraggedFlight()
    x, u = np.array([0.41, 0.09, -0.7, -0.9]), np.array([2.0])
    a_x, _ = mode.acceleration_jacobians(x, u)
    fd = np.array([(mode.acceleration(x + e, u) - mode.acceleration(x - e, u)) / 2e-7 for e in 1e-7 * np.eye(4)]).T
    assert np.allclose(a_x, fd, atol=1e-7)
    base = hopper_landing()
    problem = TouchdownProblem(mode, base.stance, base.foot, base.reset, base.dt, base.x0, base.flight_cost,
                               base.stance_cost, base.terminal_cost, base.pre_steps, base.post_steps)
    result = EventTreeSolver(problem, GROUNDS, OPTIONS).solve()
    ref = epigraph_reference(problem, GROUNDS)
    assert result.status is SolverStatus.CONVERGED, result.message
    assert ref.success, ref.message
    assert result.worst_cost == pytest.approx(ref.worst_cost, rel=1e-8)
    assert result.touchdown_indices == ref.touchdown_indices


def test_the_plan_for_the_nominal_ground_alone_does_worse_over_the_interval(solved):
    problem, result, _ = solved
    nominal = EventTreeSolver(problem, [0.0], OPTIONS).solve()
    assert nominal.status is SolverStatus.CONVERGED
    grid = np.linspace(GROUNDS[0], GROUNDS[-1], 41)
    worst_nominal = max(event_rollout(problem, nominal.policy, h).cost for h in grid)
    assert nominal.worst_cost < result.worst_cost < worst_nominal


def test_a_warm_start_from_the_result_stays_there_and_solves_are_repeatable(solved):
    problem, result, _ = solved
    again = EventTreeSolver(problem, GROUNDS, OPTIONS).solve(result.policy)
    assert again.status is SolverStatus.CONVERGED and again.iterations <= 2
    assert np.allclose(again.costs, result.costs, rtol=1e-10)
    assert again.worst_cost <= result.worst_cost * (1 + 1e-12)
    with pytest.raises(ValueError, match="other grounds"):
        EventTreeSolver(problem, GROUNDS[:3], OPTIONS).solve(result.policy)
    fresh = EventTreeSolver(problem, GROUNDS, OPTIONS).solve()
    assert np.array_equal(fresh.costs, result.costs) and fresh.iterations == result.iterations
