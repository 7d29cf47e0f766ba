"""rh_ddp.verify: the search over all of D finds a d between the vertices where a limit breaks, the refinement adds
it as a scenario the solvers plan for, and the same input gives the same points; rh_ddp.lower_bound counts only
converged, feasible vertex solves (an infeasible one makes the bound an estimate)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rh_ddp import lower_bound
from rh_ddp.closed_loop_limits import Limit
from rh_ddp.double_integrator import double_integrator_problem
from rh_ddp.solver import SolverOptions, SolverStatus, solve
from rh_ddp.verify import refinement_point, verify, with_scenario

RESETS = (30, 60)
PEAK = np.array([0.13, -0.21])  # inside D = [-0.5, 0.5]^2, on no grid line of a 3 x 3 grid


def _problem():
    return double_integrator_problem(horizon=90, reset_steps=list(RESETS))


def _peak_limit(bound: float = 0.5) -> Limit:
    """A limit measured on the rollout: exp(-|jump - 0.5 - d*|^2 / 0.1^2) of the velocity jumps at the two resets,
    which is largest (1) where the realised d is d*, between the vertices, and about 0 at every grid point."""

    def measure(r):
        jumps = np.stack([r.xs[:, m + 1, 1] - r.xs[:, m, 1] - 0.5 for m in RESETS], axis=1)
        value = np.exp(-np.sum((jumps - PEAK) ** 2, axis=1) / 0.1 ** 2)
        return value, np.full(len(value), RESETS[0])

    return Limit("peak", "peak", bound, True, 1e-3, "a test", measure)


@pytest.fixture(scope="module")
def planned():
    problem = _problem()
    return problem, solve(problem, options=SolverOptions(max_iter=30))


def test_a_d_between_the_vertices_that_breaks_a_limit_is_found_and_added(planned):
    problem, result = planned
    grid = problem.disturbance_set.grid(3)
    limit = _peak_limit()
    found = verify(problem, result.policy, [limit], grid)
    assert np.all(found.values["peak"][:len(grid)] < limit.bound)  # the grid (and every vertex) sees nothing
    (broken, value, d, _step), = found.violations()
    assert broken is limit and value > limit.bound and found.points_tried > len(grid)
    assert not any(np.allclose(d, g) for g in grid) and np.all(np.abs(d) < 0.5)
    np.testing.assert_array_equal(refinement_point(found, result.worst_cost), d)

    refined = with_scenario(problem, d)
    scenarios = refined.scenario_vertices()
    assert scenarios.shape == (9, 2) and any(np.allclose(s, d) for s in scenarios)  # 3 x 3: each reset's d added
    again = solve(refined, warm_start=result.trajectory_policy, options=SolverOptions(max_iter=30))
    assert any(np.allclose(v, d) for v in again.vertices)  # the solve plans for the scenario added
    assert with_scenario(refined, d) is None  # already a scenario: nothing more to add


def test_the_same_input_gives_the_same_points(planned):
    problem, result = planned
    grid = problem.disturbance_set.grid(3)
    a = verify(problem, result.policy, [_peak_limit()], grid)
    b = verify(problem, result.policy, [_peak_limit()], grid)
    np.testing.assert_array_equal(a.ds, b.ds)
    np.testing.assert_array_equal(a.costs, b.costs)


def test_every_point_tried_is_inside_d_and_the_worst_cost_is_their_maximum(planned):
    problem, result = planned
    found = verify(problem, result.policy, [], problem.disturbance_set.grid(3))
    assert np.all(np.abs(found.ds) <= 0.5 + 1e-12)
    from rh_ddp.rollout import evaluate

    costs = evaluate(problem, result.policy, found.ds).costs
    np.testing.assert_array_equal(costs, found.costs)
    worst = found.worst_cost()
    assert worst["cost"] == costs.max() and worst["d"] == found.ds[np.argmax(costs)].tolist()
    assert worst["points_tried"] == len(found.ds)


def test_the_cost_found_at_a_point_is_that_points_own_rollout(planned):
    """Verification.cost_at (the nominal cost the tie-break and the report read from the verification): the cost of
    the policy rolled out at that d alone, and None at a d the verification did not try."""
    from rh_ddp.rollout import evaluate

    problem, result = planned
    found = verify(problem, result.policy, [_peak_limit()], problem.disturbance_set.grid(3))
    for d in (np.zeros(2), np.array([0.5, -0.5]), found.ds[-1]):
        alone = float(evaluate(problem, result.policy, d[None]).costs[0])
        assert found.cost_at(d) == pytest.approx(alone, rel=1e-12)
    assert found.cost_at(np.array([0.123456, 0.0])) is None


def test_a_limit_that_holds_everywhere_asks_for_no_refinement(planned):
    problem, result = planned
    found = verify(problem, result.policy, [_peak_limit(bound=2.0)], problem.disturbance_set.grid(3))
    assert found.violations() == []
    assert refinement_point(found, found.worst_cost()["cost"]) is None
    # a verified worst cost more than COST_TOLERANCE above the plan's own worst case asks for its d
    d = refinement_point(found, 0.5 * found.worst_cost()["cost"])
    np.testing.assert_array_equal(d, found.worst_cost()["d"])


# -- the honest bound --------------------------------------------------------------------------------------------
def _small():
    return double_integrator_problem(horizon=60, reset_step=30)


def test_a_vertex_solve_that_ends_infeasible_does_not_enter_the_bound(monkeypatch):
    problem = _small()
    real = lower_bound.solve

    def infeasible_at_the_first_vertex(known, warm_start=None, options=None):
        result = real(known, warm_start=warm_start, options=options)
        if np.allclose(known.reset_node(0).reset.offset, problem.scenario_vertices()[0]):
            # converged as the solver says, but a step constraint broken, and cheaper than any honest solve
            return dataclasses.replace(result, worst_cost=result.worst_cost - 100.0, constraint_violation=1e-2)
        return result

    honest = lower_bound.vertex_bounds(problem, [np.zeros((60, 1))])
    monkeypatch.setattr(lower_bound, "solve", infeasible_at_the_first_vertex)
    found = lower_bound.vertex_bounds(problem, [np.zeros((60, 1))])
    assert honest.is_bound and honest.kind == "bound"
    assert found.exact.tolist() == [False, True] and found.kind == "estimate" and not found.is_bound
    # the vertex with no converged, feasible solve keeps only an estimate (the least cost found), never counted
    # as exact
    assert found.costs[0] == honest.costs[0] - 100.0 and found.costs[1] == honest.costs[1]


def test_an_unconverged_vertex_solve_leaves_an_estimate_even_from_a_feasible_warm_start():
    problem = _small()
    optimum = solve(problem.with_fixed_disturbance(problem.scenario_vertices()[1]), options=SolverOptions())
    stopped = lower_bound.vertex_bounds(problem, [np.zeros((60, 1))], SolverOptions(max_iter=0))
    assert not stopped.exact.any() and stopped.kind == "estimate"  # controls bring no cost of their own
    from_policy = lower_bound.vertex_bounds(problem, [optimum.policy], SolverOptions(max_iter=0))
    # the warm start's own cost at each vertex is a policy that exists: an upper bound on V*(d), so without a
    # converged solve the vertex is an estimate (the zoo's Bolt landing: a diverging warm start's 5.8e7 at a vertex
    # was reported as "the bound", where a plan knowing d does 17)
    assert not from_policy.exact.any() and from_policy.kind == "estimate"
    from rh_ddp.rollout import evaluate

    own = [evaluate(problem.with_fixed_disturbance(d), optimum.policy, np.zeros((1, 1))).costs[0]
           for d in problem.scenario_vertices()]
    np.testing.assert_allclose(from_policy.costs, own, rtol=1e-12)


def test_the_solver_status_of_a_stopped_solve_is_not_converged():
    result = solve(_small(), options=SolverOptions(max_iter=0))
    assert result.status is not SolverStatus.CONVERGED
