"""``rh-ddp demo walker --u-max U`` (issue 15): the walker's torque limit reaches every control node of the problem,
and the paper task meets 15 N·m (the unlimited plans ask up to 20.6 N·m): HS-DDP's
limited plan converges, holds |u_j| <= 15 in every closed-loop rollout at the vertices and does not fall. (RH-DDP's
limited solve takes minutes; the README's table is what the full demo prints. The flag's validation, a positive
number and not with the steps scenario, is in tests/test_walker_steps_demo.py with the other flags'.)"""

import numpy as np
import pytest

from rh_ddp import SolverOptions, evaluate, solve
from rh_ddp.demos import walker_demo

LIMIT = 15.0  # N·m, the README's


@pytest.mark.parametrize("scenario", ["paper", "swing"])
def test_the_limit_bounds_every_control_node(scenario):
    problem = walker_demo.make_walker(scenario, u_max=LIMIT)
    stages = [node for node in problem.nodes if node.has_control]
    assert stages and all(node.control_bounds is not None for node in stages)
    for node in stages:
        np.testing.assert_array_equal(node.control_bounds.lower, -LIMIT)
        np.testing.assert_array_equal(node.control_bounds.upper, LIMIT)
    assert walker_demo.make_walker(scenario).u_bounds is None


def test_the_paper_task_meets_the_limit():
    problem = walker_demo.make_walker("paper", u_max=LIMIT)
    hs = solve(problem.nominal(), options=SolverOptions(max_iter=200))
    assert hs.status.value == "converged"
    unlimited = walker_demo.make_walker("paper")
    free = solve(unlimited.nominal(), options=SolverOptions(max_iter=200))
    vertices = problem.disturbance_set.vertices
    # the limit binds: the unlimited plan's feedback asks more under the disturbances
    assert np.abs(evaluate(unlimited, free.policy, vertices).us).max() > LIMIT
    closed = evaluate(problem, hs.policy, vertices)
    assert np.abs(closed.us).max() <= LIMIT * (1 + 1e-12)
    assert np.abs(closed.us).max() >= LIMIT * (1 - 1e-9)  # and it is used to the full
    assert not np.any(walker_demo._walker().falls(closed.xs))
