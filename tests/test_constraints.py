"""Switching-surface and terminal equality constraints by augmented Lagrangian, against exact KKT solutions."""

import math

import numpy as np
import pytest

from rh_ddp import (LinearStateConstraint, SolverOptions, StepConstraint, double_integrator_problem, evaluate, solve)
from rh_ddp.errors import ProblemDefinitionError

from lq_reference import branch_lq

DT = 0.01
F = np.array([[1.0, DT], [0.0, 1.0]])
G = np.array([[0.0], [DT]])
Q, R, QF = np.diag([0.01, 0.01]), np.array([[2.5]]), np.diag([500.0, 1000.0])
X0 = (-0.4162, -1.2591)


def with_constraints(problem, constraints):
    return type(problem)(problem.x0, problem.nodes, problem.terminal_cost, constraints)


def test_hs_ddp_with_switching_surface_equals_kkt():
    # the jump must happen at position -1.0 with velocity 0 (a linear "switching surface" on x_m)
    C, h = np.eye(2), np.array([-1.0, 0.0])
    problem = with_constraints(double_integrator_problem(X0, robust=False), [StepConstraint(800, LinearStateConstraint(C, h))])
    result = solve(problem)
    exact, u_pre = branch_lq(F, G, Q, R, QF, X0, 1000, 800, np.eye(2), offsets=([0.0, 0.5],), at_reset=(C, h))
    assert result.converged, result.message
    assert result.constraint_violation <= 1e-4
    assert np.allclose(result.xs[800], h, atol=1e-4)
    assert math.isclose(result.worst_cost, exact, rel_tol=1e-4)
    assert result.worst_cost > 229.04  # the constraint costs something


def test_rh_ddp_with_switching_surface_and_terminal_constraint():
    C, h = np.array([[1.0, 0.0]]), np.array([-0.9])     # position at the jump
    Cf, hf = np.array([[1.0, 0.0]]), np.array([0.0])    # end at the origin's position, whatever d
    problem = with_constraints(double_integrator_problem(X0),
                               [StepConstraint(800, LinearStateConstraint(C, h)),
                                StepConstraint(1000, LinearStateConstraint(Cf, hf))])
    result = solve(problem, options=SolverOptions(robust_model="lse"))  # the paper's RH-DDP with its AL loop
    assert result.converged, result.message
    assert result.constraint_violation <= 1e-4
    ev = evaluate(problem, result.policy, problem.disturbance_set.vertices)
    assert np.all(np.abs(ev.xs[:, 800, 0] + 0.9) <= 1e-4)
    assert np.all(np.abs(ev.xs[:, 1000, 0]) <= 1e-4)
    # the reported cost is eq. (2), without the augmented-Lagrangian terms
    assert np.allclose(ev.costs, result.vertex_costs, rtol=1e-10)


def test_a_constraint_on_the_given_initial_state_is_rejected():
    problem = with_constraints(double_integrator_problem(X0), [StepConstraint(0, LinearStateConstraint([[1.0, 0.0]]))])
    with pytest.raises(ProblemDefinitionError, match="must be at a step 1..n = 1000"):
        solve(problem)


def _dense_lq_with_equality(x0, step, C, h, n=1000, m=800, offset=(0.0, 0.5)):
    """The nominal double integrator (reset x+ = x + offset at m) with C x_step = h, solved as one dense
    equality-constrained QP in the controls (states written out as affine functions of u): its value."""
    a = np.zeros((n + 1, 2))
    S = np.zeros((n + 1, 2, n))  # x_k = a_k + S_k u
    a[0] = x0
    for k in range(n):
        if k == m:
            a[k + 1], S[k + 1] = a[k] + np.asarray(offset), S[k]
        else:
            a[k + 1], S[k + 1] = F @ a[k], F @ S[k]
            S[k + 1][:, k] += G[:, 0]
    w = np.array([[Q[0, 0], Q[1, 1]]] * (n + 1))
    w[m], w[n] = 0.0, (QF[0, 0], QF[1, 1])       # eq. (2): no stage cost at m; the terminal weight at n
    Sf, af, wf = S.transpose(0, 1, 2).reshape(-1, n), a.reshape(-1), w.reshape(-1)
    H = 2 * Sf.T @ (wf[:, None] * Sf) + 2 * R[0, 0] * np.eye(n)
    H[m, m] = 1.0                                # u_m acts on nothing (the reset takes no input): fixed at 0
    g = 2 * Sf.T @ (wf * af)
    g[m] = 0.0
    A = np.atleast_2d(C) @ S[step]
    rhs = np.atleast_1d(h) - np.atleast_2d(C) @ a[step]
    kkt = np.block([[H, A.T], [A, np.zeros((A.shape[0], A.shape[0]))]])
    u = np.linalg.solve(kkt, np.concatenate([-g, rhs]))[:n]
    u[m] = 0.0
    x = a + S @ u
    return float(np.sum(w * x * x) + R[0, 0] * np.sum(np.delete(u, m) ** 2)), x


@pytest.mark.parametrize("step", [500, 950])
def test_hs_ddp_with_a_constraint_between_resets_equals_the_dense_kkt_solution(step):
    """A constraint at an ordinary step (a swing foot's height at mid-swing), before and after the reset: the
    problem's segments are cut there and the backward pass adds the term to V at that step."""
    C, h = np.array([[1.0, 0.0]]), np.array([-0.7])
    problem = with_constraints(double_integrator_problem(X0, robust=False), [StepConstraint(step, LinearStateConstraint(C, h))])
    assert any(seg.lo == step for seg in problem.segments) and len(problem.modes) == 2
    result = solve(problem)
    exact, x = _dense_lq_with_equality(X0, step, C, h)
    assert abs(x[step, 0] + 0.7) < 1e-9
    assert result.converged, result.message
    assert abs(result.xs[step, 0] + 0.7) <= 1e-4
    assert math.isclose(result.worst_cost, exact, rel_tol=1e-4)  # the augmented Lagrangian's tolerance, as above
    unconstrained = solve(double_integrator_problem(X0, robust=False)).worst_cost
    assert result.worst_cost > unconstrained + 1.0  # the constraint binds


def test_the_tree_holds_a_constraint_between_two_resets_on_every_leaf():
    """Two uncertain resets (400, 800) and x_600's position fixed: each branch after the first reset meets it at
    its own state (one multiplier per branch), and the one policy reproduces every leaf in closed loop."""
    C, h = np.array([[1.0, 0.0]]), np.array([-0.5])
    base = double_integrator_problem(X0, reset_steps=(400, 800))
    problem = with_constraints(base, [StepConstraint(600, LinearStateConstraint(C, h))])
    result = solve(problem)
    assert result.converged, result.message
    ev = evaluate(problem, result.policy, problem.disturbance_set.vertices)
    assert np.all(np.abs(ev.xs[:, 600, 0] + 0.5) <= 1e-4)
    # the branches reached x_600 differently: the constraint was met by each on its own
    assert np.ptp(ev.xs[:, 599, 1]) > 1e-3
    assert result.worst_cost > solve(base).worst_cost
