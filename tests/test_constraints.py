"""Switching-surface and terminal equality constraints by augmented Lagrangian, against exact KKT solutions."""

import math

import numpy as np
import pytest

from rh_ddp import (LinearStateConstraint, StepConstraint, double_integrator_problem, evaluate, solve)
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
    result = solve(problem)
    assert result.converged, result.message
    assert result.constraint_violation <= 1e-4
    ev = evaluate(problem, result.policy, problem.disturbance_set.vertices)
    assert np.all(np.abs(ev.xs[:, 800, 0] + 0.9) <= 1e-4)
    assert np.all(np.abs(ev.xs[:, 1000, 0]) <= 1e-4)
    # the reported cost is eq. (2), without the augmented-Lagrangian terms
    assert np.allclose(ev.costs, result.vertex_costs, rtol=1e-10)


def test_constraint_at_an_ordinary_step_is_rejected():
    problem = with_constraints(double_integrator_problem(X0), [StepConstraint(500, LinearStateConstraint([[1.0, 0.0]]))])
    with pytest.raises(ProblemDefinitionError, match="neither at a reset step"):
        solve(problem)
