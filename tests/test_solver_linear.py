"""The solver on linear-quadratic problems, against exact solutions computed independently (lq_reference)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import rh_ddp
from rh_ddp import (AffineReset, DisturbanceSet, HybridProblem, LinearDynamics, QuadraticRunningCost,
                    QuadraticTerminalCost, ResetEvent, SolverOptions, double_integrator_problem, evaluate, solve)
from rh_ddp.solver import DDPSolver
from rh_ddp.rollout import Policy

from lq_reference import branch_lq, exact_minimax

DT = 0.01
F_DI = np.array([[1.0, DT], [0.0, 1.0]])
G_DI = np.array([[0.0], [DT]])
Q_DI, R_DI, QF_DI = np.diag([0.01, 0.01]), np.array([[2.5]]), np.diag([500.0, 1000.0])
#: the paper's RH-DDP, which these tests are about (the default, the epigraph: tests/test_robust_model.py)
LSE = SolverOptions(robust_model="lse")


def test_classical_ddp_is_exact_lqr_in_one_iteration():
    rng = np.random.default_rng(7)
    nx, nu, n = 3, 2, 60
    F = np.eye(nx) + 0.1 * rng.normal(size=(nx, nx))
    G = 0.1 * rng.normal(size=(nx, nu))
    Q, R, Qf = np.diag([1.0, 0.5, 0.2]), np.diag([0.3, 0.7]), 10 * np.eye(nx)
    x0 = rng.normal(size=nx)
    problem = HybridProblem.from_schedule(x0, LinearDynamics(F, G), QuadraticRunningCost(Q, R), QuadraticTerminalCost(Qf), n)
    result = solve(problem)
    exact, u_exact = branch_lq(F, G, Q, R, Qf, x0, n)
    first = result.history[0]
    assert first.accepted and first.step == 1.0
    assert math.isclose(first.worst_cost, exact, rel_tol=1e-9)
    assert np.allclose(result.us, u_exact, atol=1e-7)
    assert result.converged and result.iterations <= 2
    # the expected reduction of eq. (8a) is exact for an LQ problem
    initial = float(np.sum(rh_ddp.trajectory_costs(problem, *rh_ddp.simulate(
        problem, Policy.open_loop(problem, np.zeros((n, nu))), np.zeros((1, 1))))))
    assert math.isclose(initial - exact, first.expected_reduction, rel_tol=1e-8)


def test_hs_ddp_on_double_integrator_equals_lqr_with_affine_reset():
    x0 = (-0.4162, -1.2591)
    problem = double_integrator_problem(x0, robust=False)
    result = solve(problem)
    exact, u_pre = branch_lq(F_DI, G_DI, Q_DI, R_DI, QF_DI, x0, 1000, 800, np.eye(2), offsets=([0.0, 0.5],))
    assert result.converged
    assert math.isclose(result.worst_cost, exact, rel_tol=1e-9)
    assert np.allclose(result.us[:800], u_pre, atol=1e-7)
    assert math.isclose(exact, 229.04, abs_tol=0.01)  # the figure quoted in the README


@pytest.mark.parametrize("x0", [(-0.4162, -1.2591), (0.3, 0.8), (-1.0, 0.0)])
def test_rh_ddp_reaches_exact_minimax(x0):
    exact, lam = exact_minimax(F_DI, G_DI, Q_DI, R_DI, QF_DI, x0, 1000, 800, np.eye(2),
                               offsets=([0.0, 0.0], [0.0, 1.0]))  # 0.5 + d at d = -0.5 and d = 0.5
    problem = double_integrator_problem(x0)
    result = solve(problem, options=LSE)
    assert result.converged
    # closed loop through the reset on a grid over D: the worst case is within 0.2 % of the minimax ...
    grid = evaluate(problem, result.policy, problem.disturbance_set.grid(101))
    assert grid.worst_cost <= exact * 1.002
    # ... and, being the cost of an actual policy, not below it
    assert grid.worst_cost >= exact * (1 - 1e-9)
    if x0 == (-0.4162, -1.2591):
        assert math.isclose(exact, 321.02, abs_tol=0.01)


def test_rh_ddp_default_run_within_25_iterations():
    result = solve(double_integrator_problem(), options=LSE)
    assert result.converged and result.iterations <= 25


@st.composite
def linear_hybrid_problems(draw):
    seed = draw(st.integers(0, 2**31 - 1))
    nx = draw(st.integers(1, 4))
    nu = draw(st.integers(1, 3))
    nd = draw(st.integers(1, 4))
    v = draw(st.integers(2, 16))
    n = draw(st.integers(3, 25))
    m = draw(st.integers(1, n - 1))
    alpha = draw(st.sampled_from([0.01, 0.1, 1.0, 10.0, 100.0]))
    rule = draw(st.sampled_from(["tight", "paper"]))
    rng = np.random.default_rng(seed)
    F = np.eye(nx) + 0.3 * rng.normal(size=(nx, nx))
    G = rng.normal(size=(nx, nu))
    P = np.eye(nx) + 0.3 * rng.normal(size=(nx, nx))
    E = rng.normal(size=(nx, nd))
    # a random polytope containing 0: random points, recentred on their mean (0 is then inside the hull)
    V = rng.normal(size=(v, nd))
    V -= V.mean(axis=0)
    L = rng.normal(size=(nx, nx))
    Q = L @ L.T * 0.1
    R = np.eye(nu) * rng.uniform(0.1, 2.0)
    Qf = np.eye(nx) * rng.uniform(1.0, 10.0)
    problem = HybridProblem.from_schedule(rng.normal(size=nx), LinearDynamics(F, G), QuadraticRunningCost(Q, R),
                            QuadraticTerminalCost(Qf), n, [ResetEvent(m, AffineReset(P, E), DisturbanceSet(V))])
    us = rng.normal(size=(n, nu))
    return problem, us, alpha, rule


@given(linear_hybrid_problems())
def test_property_theorem1_one_full_step_raises_worst_case_by_at_most_log_v_over_alpha(case):
    """Theorem 1: backward pass + the full LQR step (ε = 1, no line search) from any feasible iterate."""
    problem, us, alpha, rule = case
    D = problem.disturbance_set.vertices
    solver = DDPSolver(problem, SolverOptions(beta_rule=rule))
    solver.alpha, solver.mu = alpha, 0.0
    cur = solver.set_candidate(Policy(np.zeros((problem.horizon + 1, problem.nx)), us,
                                      np.zeros((problem.horizon, problem.nu, problem.nx))))
    assert solver.backward_pass() is not None
    new = solver.try_step(1.0)
    assert np.all(np.isfinite(new.costs))
    bound = cur.J + math.log(len(D)) / alpha
    assert new.J <= bound + 1e-7 * (1 + abs(cur.J))


@given(linear_hybrid_problems())
def test_property_solver_never_returns_nan_and_accepted_steps_respect_theorem1(case):
    problem, us, alpha, rule = case
    result = solve(problem, warm_start=us, options=SolverOptions(beta_rule=rule, alpha0=alpha, alpha_max=max(alpha, 1e3),
                                                             max_iter=30, robust_model="lse"))  # Theorem 1's
    assert np.all(np.isfinite(result.xs)) and np.all(np.isfinite(result.us)) and np.all(np.isfinite(result.Ks))
    assert np.isfinite(result.worst_cost)
    for info in result.history:
        if info.accepted:
            assert info.reduction >= -math.log(len(result.vertices)) / info.alpha - 1e-9
    # the reported vertex costs are those of the returned policy in closed loop
    ev = evaluate(problem, result.policy, result.vertices)
    assert np.allclose(ev.costs, result.vertex_costs, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("rule", ["tight", "paper"])
@pytest.mark.slow
def test_adaptive_beta_reaches_the_minimax_with_either_rule(rule):
    """The adaptive β scale only changes the model of the step; the worst case it reaches is still the minimax."""
    x0 = (-0.4162, -1.2591)
    exact, _ = exact_minimax(F_DI, G_DI, Q_DI, R_DI, QF_DI, x0, 1000, 800, np.eye(2),
                             offsets=([0.0, 0.0], [0.0, 1.0]))
    problem = double_integrator_problem(x0)
    result = solve(problem, options=SolverOptions(beta_rule=rule, adaptive_beta=True, robust_model="lse"))
    assert np.all(np.isfinite(result.us)) and np.isfinite(result.worst_cost)
    assert exact * (1 - 1e-9) <= result.worst_cost <= exact * 1.002
    # every accepted iterate lowered the true worst case
    costs = [h.worst_cost for h in result.history if h.accepted]
    assert all(b <= a for a, b in zip(costs, costs[1:]))
