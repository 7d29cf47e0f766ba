"""The walker over several uncertain heel strikes (``make_walker_steps_problem``): what the problem is, built from
the swing scenario's pieces, and that its warm start walks into each touchdown (nothing is solved here; the
solves are ``python -m benchmarks.walker_steps``)."""

import numpy as np
import pytest

from rh_ddp import ProblemDefinitionError
from rh_ddp.robots import two_link_walker as W
from rh_ddp.rollout import Policy, simulate


@pytest.fixture(scope="module")
def two_steps():
    return W.make_walker_steps_problem(2)


def test_two_steps_have_two_uncertain_impacts_a_natural_step_apart(two_steps):
    p = two_steps
    step = len(W.swing_x0(W.SWING_RESET_STEP).step.xs) + 1
    assert p.reset_steps == [W.SWING_RESET_STEP, W.SWING_RESET_STEP + step]
    assert p.horizon == p.reset_steps[-1] + W.SWING_POST_IMPACT_STEPS
    assert len(p.uncertain_resets) == 2 and p.scenario_vertices().shape == (16, 4)  # 4^K leaves, d of 2K
    assert [c.step for c in p.constraints] == p.reset_steps  # a touchdown constraint before each impact
    np.testing.assert_array_equal(p.x0, W.swing_x0(W.SWING_RESET_STEP).x0)
    # the first step is the swing scenario's, node for node
    swing = W.make_walker_problem("swing")
    x, u, d = p.x0 + 1e-3, np.array([0.3, -0.2]), np.array([0.1, -0.15])
    np.testing.assert_allclose(p.nodes[0].dynamics.step(x, u), swing.nodes[0].dynamics.step(x, u), rtol=0, atol=1e-14)
    m = p.reset_steps[0]
    np.testing.assert_allclose(p.nodes[m].reset.apply(x, d), swing.nodes[m].reset.apply(x, d), rtol=0, atol=1e-14)


def test_the_warm_start_walks_into_each_touchdown(two_steps):
    p = two_steps
    us = W.walker_steps_warm_start(p)
    X, _ = simulate(p.nominal(), Policy(np.tile(p.x0, (p.horizon + 1, 1)), us, np.zeros((p.horizon, 2, 8))),
                    np.zeros((1, 4)))
    heights = [W.swing_foot_height(X[0, m]) for m in p.reset_steps]
    assert abs(heights[0]) < 1e-3 and abs(heights[1]) < 0.03  # the plan's constraints close the rest
    assert np.all(W.hip_height(X[0, :p.reset_steps[-1] + 1]) > W.FALL_HIP_HEIGHT)  # upright through both steps
    assert np.all(us[p.reset_steps] == 0.0)


def test_a_nominal_problem_and_bad_step_counts():
    assert W.make_walker_steps_problem(3, robust=False).uncertain_resets == []
    with pytest.raises(ProblemDefinitionError, match="whole number of steps >= 1, got 1.5"):
        W.make_walker_steps_problem(1.5)
