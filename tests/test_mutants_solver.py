"""Failure reports and warm-start checks that issue 19's mutation run found untested: a terminal cost whose gradient
alone is NaN, a running cost that turns NaN from a finite state (named as the running cost, not the dynamics), and a
warm-start policy of which only xs or only Ks has the wrong shape."""

import numpy as np
import pytest

from rh_ddp import SolverOptions, double_integrator_problem, solve
from rh_ddp.costs import QuadraticRunningCost, QuadraticTerminalCost
from rh_ddp.errors import ShapeError
from rh_ddp.rollout import Policy, first_non_finite, simulate

N, M = 20, 12


def _problem(running_cost=None, terminal_cost=None):
    base = double_integrator_problem(horizon=N, reset_step=M)
    made = {}  # one new node per old one, so that segments stay segments
    nodes = [node if not node.has_control or running_cost is None else
             made.setdefault(id(node), type(node)(node.dynamics, running_cost, node.control_bounds))
             for node in base.nodes]
    return type(base)(base.x0, nodes, terminal_cost or base.terminal_cost, base.constraints)


class NaNGradientTerminal(QuadraticTerminalCost):
    def derivatives(self, x):
        g, H = super().derivatives(x)
        return np.full_like(g, np.nan), H  # the Hessian stays finite


def test_a_terminal_cost_with_a_nan_gradient_and_a_finite_hessian_is_named():
    problem = _problem(terminal_cost=NaNGradientTerminal(np.diag([500.0, 1000.0])))
    result = solve(problem, options=SolverOptions(robust_model="lse"))  # the paper's RH-DDP (solvers/lse.py)
    assert result.status.value == "failed"
    assert "terminal cost's derivatives are NaN or Inf" in result.message


class NaNAboveControl(QuadraticRunningCost):
    def value(self, x, u):
        v = super().value(x, u)
        return np.where(np.asarray(u)[..., 0] > 50.0, np.nan, v)


def test_a_running_cost_that_turns_nan_is_named_as_the_running_cost():
    problem = _problem(running_cost=NaNAboveControl(np.diag([0.01, 0.01]), [[2.5]]))
    us = np.zeros((N, 1))
    us[5] = 100.0
    X, U = simulate(problem, Policy.open_loop(problem, us), problem.disturbance_set.vertices)
    node = first_non_finite(problem, X, U, problem.disturbance_set.vertices)
    assert node is not None and node.step == 5
    assert node.what.startswith("the running cost at step 5 is NaN or Inf")


@pytest.mark.parametrize("wrong", ["xs", "Ks"])
def test_a_warm_start_policy_with_one_wrong_shape_is_refused(wrong):
    problem = double_integrator_problem(horizon=N, reset_step=M)
    xs, us, Ks = np.zeros((N + 1, 2)), np.zeros((N, 1)), np.zeros((N, 1, 2))
    if wrong == "xs":
        xs = np.zeros((N + 1, 3))
    else:
        Ks = np.zeros((N, 1, 3))
    with pytest.raises(ShapeError, match="warm-start policy"):
        solve(problem, warm_start=Policy(xs, us, Ks))
