"""The walker's paper task (rh_ddp.robots.two_link_walker.make_walker_problem): x0, modes, costs, and that
HS-DDP stops the walker without a fall."""

from __future__ import annotations

import numpy as np
import pytest

from rh_ddp import DisturbanceSet, Policy, SolverOptions, evaluate, solve
from rh_ddp.robots import two_link_walker as walker


@pytest.fixture(scope="module")
def step():
    return walker.natural_step_x0()


@pytest.fixture(scope="module")
def problem(step):
    return walker.make_walker_problem(x0=step.x0)


def test_x0_is_one_step_before_touchdown_of_a_forward_step(step):
    x0 = step.x0
    stance_foot, swing_foot = walker.foot_positions(x0)
    stance_velocity, swing_velocity = walker.foot_velocities(x0)
    assert abs(stance_foot[1]) < 1e-3 and np.abs(stance_velocity).max() < 1e-2  # planted
    assert 0.0 < swing_foot[1] < 5e-3 and swing_velocity[1] < 0.0  # just above the ground, descending
    assert swing_foot[0] > x0[0] > stance_foot[0]  # swing foot ahead of the hip, stance foot behind
    assert x0[4] > 0.3  # the hip moves forwards
    assert 2 * x0[2] - x0[3] == pytest.approx(0.0, abs=0.01)  # nearly double support: the feet almost level
    assert abs(step.theta2_correction) < 1e-2
    # the simulated step went forwards from the previous touchdown, stance foot fixed
    assert step.xs[0, 0] < x0[0] and np.all(walker.hip_height(step.xs) > 0.9)


def test_touchdown_at_m_1_whatever_the_first_control(problem):
    x0 = problem.x0
    for u0 in (np.zeros(2), np.array([30.0, -30.0])):
        x1 = problem.modes[0].step(x0, u0)
        assert walker.swing_foot_height(x1) == pytest.approx(0.0, abs=1e-12)


def test_problem_structure(problem):
    assert problem.horizon == walker.PAPER_HORIZON and problem.nx == 8 and problem.nu == 2
    (event,) = problem.reset_schedule()
    assert event.step == 1
    assert np.array_equal(np.sort(event.disturbances.vertices, axis=0),
                          np.sort(np.array([[-0.2, -0.2], [-0.2, 0.2], [0.2, -0.2], [0.2, 0.2]]), axis=0))
    x1 = problem.modes[0].step(problem.x0, np.zeros(2))
    assert problem.modes[0].anchors[0] == pytest.approx(walker.foot_positions(problem.x0)[0])
    x2 = event.reset.apply(x1, np.array([0.2, -0.1]))
    # after the reset the new stance foot stands exactly at the anchor of the second mode
    assert walker.foot_positions(x2)[0] == pytest.approx(problem.modes[1].anchors[0], abs=1e-12)
    nominal = walker.make_walker_problem(x0=problem.x0, robust=False)
    assert nominal.disturbance_set.is_nominal
    with pytest.raises(ValueError, match="scenario"):
        walker.make_walker_problem("sideways", x0=problem.x0)
    with pytest.raises(ValueError, match="weight"):
        walker.make_walker_problem(x0=problem.x0, weights={"torso": 1.0})


def test_terminal_cost_rewards_upright_double_support_not_lying_flat(problem):
    cost = problem.terminal_cost
    upright = np.array([0.7, 1.0, 0.0, 0.0, 0, 0, 0, 0])
    double_support = np.array([0.7, np.cos(0.2), 0.2, 0.4, 0, 0, 0, 0])
    feet_uneven = np.array([0.7, np.cos(0.2), 0.2, 0.3, 0, 0, 0, 0])
    lying_flat = np.array([0.7, 0.0, np.pi / 2, np.pi, 0, 0, 0, 0])  # both feet "on the ground", v_x = 0
    assert cost.value(upright) == pytest.approx(0.0)
    assert cost.value(double_support) < cost.value(feet_uneven)
    assert cost.value(lying_flat) >= walker.PAPER_WEIGHTS["hip_height"] * 0.99
    moving = upright.copy()
    moving[4] = 0.1
    assert cost.value(moving) == pytest.approx(walker.PAPER_WEIGHTS["forward_velocity"] * 0.01)


def test_hs_ddp_stops_the_walker_without_falling(problem):
    nominal = problem.with_disturbances(DisturbanceSet.nominal(2))
    result = solve(nominal, options=SolverOptions(max_iter=50))
    assert result.converged
    vertices = problem.disturbance_set.vertices
    closed_loop = evaluate(problem, result.policy, vertices)
    open_loop = evaluate(problem, Policy.open_loop(problem, np.zeros((problem.horizon, 2))), vertices)
    assert not walker.falls(closed_loop.xs).any()
    assert closed_loop.worst_cost < 0.1 * open_loop.worst_cost
    final = result.xs[-1]
    assert abs(2 * final[2] - final[3]) < 0.1 and abs(final[4]) < 0.05 and final[1] > 0.99
