"""``lower_bound.vertex_optimal_costs`` itself (issue 19's mutation run: every mutant of it survived the tests of
the lower bound, which solve ``with_fixed_disturbance`` directly): the per-vertex optima equal the exact LQ ones,
a single warm start and a list are both accepted, the least cost over the warm starts is kept vertex by vertex,
and the uncertain reset is found when a nominal reset comes first."""

import math

import numpy as np

from rh_ddp import SolverOptions, double_integrator_problem, solve
from rh_ddp.costs import QuadraticRunningCost, QuadraticTerminalCost
from rh_ddp.lower_bound import vertex_optimal_costs
from rh_ddp.problem import AffineReset, DisturbanceSet, HybridProblem, LinearDynamics, ResetEvent
from rh_ddp.rollout import Policy, evaluate

from lq_reference import branch_lq
from test_solver_linear import F_DI, G_DI, Q_DI, QF_DI, R_DI

X0 = (-0.4162, -1.2591)


def test_vertex_optimal_costs_are_the_exact_lq_optima_from_one_warm_start_or_a_list():
    problem = double_integrator_problem(X0)
    exact = [branch_lq(F_DI, G_DI, Q_DI, R_DI, QF_DI, X0, 1000, 800, np.eye(2), offsets=([0.0, 0.5 + d],))[0]
             for d in (-0.5, 0.5)]
    one = vertex_optimal_costs(problem, np.zeros((1000, 1)))        # one warm start, not in a list
    several = vertex_optimal_costs(problem, [np.zeros((1000, 1)), solve(problem).us])
    assert one.shape == several.shape == (2,)
    assert np.allclose(one, exact, rtol=1e-9) and np.allclose(several, exact, rtol=1e-9)


def test_the_least_cost_over_the_warm_starts_is_kept_for_each_vertex():
    # With no iteration allowed each "optimum" is its warm start's cost, so the rule min over warm starts is seen
    # exactly: two control sequences, each the better one at a different vertex.
    problem = double_integrator_problem(X0, horizon=40, reset_step=30)
    U1, U2 = np.zeros((40, 1)), np.zeros((40, 1))
    U2[31:] = 2.0  # pushing after the reset: better after no velocity jump (d = -0.5), worse after the full one
    d = problem.disturbance_set.vertices
    c1 = evaluate(problem, Policy.open_loop(problem, U1), d).costs
    c2 = evaluate(problem, Policy.open_loop(problem, U2), d).costs
    assert (c1 < c2).any() and (c2 < c1).any()
    costs = vertex_optimal_costs(problem, [U1, U2], SolverOptions(max_iter=0))
    assert np.allclose(costs, np.minimum(c1, c2), rtol=1e-12)


def _two_resets(first_uncertain: bool):
    """x0 -> a reset at step 3 -> a reset at step 12, horizon 20; one of them uncertain, the other D = {0}."""
    dyn = LinearDynamics([[1.0, 0.1], [0.0, 1.0]], [[0.0], [0.1]])
    reset = AffineReset(np.eye(2), [[0.0], [1.0]], c=[0.0, 0.3])
    uncertain, nominal = DisturbanceSet.box([-0.4], [0.4]), DisturbanceSet.nominal(1)
    return HybridProblem.from_schedule(
        x0=np.array([0.5, -0.2]), dynamics=dyn, running_cost=QuadraticRunningCost(np.diag([0.1, 0.1]), [[1.0]]),
        terminal_cost=QuadraticTerminalCost(np.diag([50.0, 20.0])), horizon=20,
        resets=[ResetEvent(3, reset, uncertain if first_uncertain else nominal),
                ResetEvent(12, reset, nominal if first_uncertain else uncertain)])


def test_the_uncertain_reset_is_found_when_a_nominal_one_comes_first():
    for first_uncertain, index in ((False, 1), (True, 0)):
        problem = _two_resets(first_uncertain)
        costs = vertex_optimal_costs(problem, None)
        expected = [solve(problem.with_fixed_disturbance(d, index)).worst_cost for d in (np.array([-0.4]),
                                                                                     np.array([0.4]))]
        assert costs.shape == (2,)
        assert np.allclose(costs, expected, rtol=1e-12)
        assert not math.isclose(expected[0], expected[1], rel_tol=1e-3)  # the two vertices do differ


def test_each_vertex_reports_its_own_cost_as_it_is_found():
    """``on_vertex`` (the progress display's worst-so-far) is called once per vertex, in order, with that vertex's
    cost: not the first vertex's each time (a survivor of the coverage-chosen mutation run, costs[-1] -> costs[0])."""
    problem = double_integrator_problem(X0, horizon=40, reset_step=30)
    seen = []
    costs = vertex_optimal_costs(problem, np.zeros((40, 1)), on_vertex=seen.append)
    assert len(seen) == len(costs) == 2 and costs[0] != costs[1]
    assert seen == costs.tolist()


def test_a_warm_starts_own_cost_enters_only_if_its_rollout_meets_every_step_constraint(monkeypatch):
    """A vertex solve that converges above its warm-start policy is lowered to the policy's own cost only when the
    policy's rollout meets every step constraint (within ConstraintOptions.tol): met at the reset step, the policy's
    cost; 0.1 off, the solve's (survivors of the coverage-chosen mutation run: the constraint loop run zero times,
    its test negated)."""
    from rh_ddp import LinearStateConstraint, StepConstraint
    from rh_ddp.rollout import simulate

    problem = double_integrator_problem(horizon=60, reset_step=30)
    optimum = solve(problem.with_fixed_disturbance(problem.scenario_vertices()[1]))
    X, _ = simulate(problem, optimum.policy, np.zeros((1, 1)))
    G = np.array([[1.0, 0.0]])
    x_m = G @ X[0, 30]  # the pre-reset position: the same under every d

    def constrained(h):
        return HybridProblem(problem.x0, problem.nodes, problem.terminal_cost,
                             [StepConstraint(30, LinearStateConstraint(G, h))])

    own = _own_costs(problem, optimum.policy)
    met = _bound_of(constrained(x_m), optimum.policy, monkeypatch)
    assert met.exact.all() and np.allclose(met.costs, own, rtol=1e-12)
    broken = _bound_of(constrained(x_m + 0.1), optimum.policy, monkeypatch)
    assert broken.exact.all() and np.allclose(broken.costs, own + ABOVE, rtol=1e-12)


#: How far above its warm start's own cost :func:`_bound_of`'s vertex solves converge.
ABOVE = 1.0


def _own_costs(problem, policy):
    return np.array([evaluate(problem.with_fixed_disturbance(d), policy, np.zeros((1, 1))).costs[0]
                     for d in problem.scenario_vertices()])


def _bound_of(problem, policy, monkeypatch):
    """vertex_bounds from ``policy`` with each vertex solve stopped at once and reported converged, ABOVE above the
    policy's own cost: the vertex is exact, and the warm start's feasibility decides which of the two is kept."""
    import dataclasses

    from rh_ddp import SolverStatus
    from rh_ddp import lower_bound

    real = lower_bound.solve

    def converged_above(known, warm_start=None, options=None):
        result = real(known, warm_start=warm_start, options=SolverOptions(max_iter=0))
        return dataclasses.replace(result, status=SolverStatus.CONVERGED, worst_cost=result.worst_cost + ABOVE,
                                   constraint_violation=0.0)

    with monkeypatch.context() as patched:
        patched.setattr(lower_bound, "solve", converged_above)
        return lower_bound.vertex_bounds(problem, [policy])


def test_a_violation_of_exactly_the_tolerance_is_within_it(monkeypatch):
    """"Within ConstraintOptions.tol" includes the tolerance itself, for the warm start's own rollout (|g| = tol
    exactly: a zero row and h = -tol) and for a converged vertex solve reporting a violation of exactly tol (the
    boundary survivors of the coverage-chosen mutation run, <= -> <, > -> >=)."""
    import dataclasses

    from rh_ddp import LinearStateConstraint, StepConstraint
    from rh_ddp import lower_bound
    from rh_ddp.constraints import ConstraintOptions

    problem = double_integrator_problem(horizon=60, reset_step=30)
    optimum = solve(problem.with_fixed_disturbance(problem.scenario_vertices()[1]))
    tol = ConstraintOptions.tol
    at_tol = HybridProblem(problem.x0, problem.nodes, problem.terminal_cost,
                           [StepConstraint(30, LinearStateConstraint(np.zeros((1, 2)), np.array([-tol])))])
    assert np.allclose(_bound_of(at_tol, optimum.policy, monkeypatch).costs, _own_costs(problem, optimum.policy),
                       rtol=1e-12)

    real = lower_bound.solve

    def converged_at_tol(known, warm_start=None, options=None):
        result = real(known, warm_start=warm_start, options=options)
        assert result.converged
        return dataclasses.replace(result, constraint_violation=tol)

    monkeypatch.setattr(lower_bound, "solve", converged_at_tol)
    assert lower_bound.vertex_bounds(problem, [np.zeros((60, 1))]).exact.all()  # controls: only the solve counts
