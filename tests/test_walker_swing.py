"""The walker's swing scenario (make_walker_problem("swing")): the touchdown constraint and its Jacobian, the
scenario's structure, the anchor-free stance mode after the impact, and (once the solver handles
``problem.constraints``) solves that hold the touchdown to 1 mm without falls."""

from __future__ import annotations

import numpy as np
import pytest

from rh_ddp import DisturbanceSet, Policy, SolverOptions, evaluate, solve
from rh_ddp.numdiff import NumDiffDynamics, central_difference
from rh_ddp.legged import ContactHeightConstraint
from rh_ddp.problem import StepConstraint
from rh_ddp.robots import two_link_walker as walker

import reference_walker as reference

FD_STEP = 1e-6


def relative_error(A, A_fd) -> float:
    return float(np.linalg.norm(A - A_fd) / max(np.linalg.norm(A_fd), 1.0))


@pytest.fixture(scope="module")
def start():
    return walker.swing_x0()


@pytest.fixture(scope="module")
def problem(start):
    return walker.make_walker_problem("swing")


def stance_foot_drift(xs, m) -> float:
    """Largest movement of the stance foot within each mode: from x_0 for k <= m, from x_{m+1} for k > m."""
    feet = np.array([walker.foot_positions(x)[0] for x in xs])
    return float(max(np.abs(feet[:m + 1] - feet[0]).max(), np.abs(feet[m + 1:] - feet[m + 1]).max()))


# -- the touchdown constraint ------------------------------------------------------------------------------

def anchor_of(mode):
    """The (x, z) anchor of a stance mode of either implementation (None: velocity-level)."""
    if hasattr(mode, "anchors"):
        return None if mode.anchors is None else mode.anchors[0]
    return mode.anchor


@pytest.mark.parametrize("implementation", ["product", "reference"])
def test_swing_foot_height_value_and_jacobian_match_finite_differences(start, implementation):
    g = (ContactHeightConstraint(walker.robot().model, [walker.SWING_FOOT]) if implementation == "product"
         else reference.SwingFootHeight())
    rng = np.random.default_rng(4)
    states = [start.x0, start.step.x0] + [np.concatenate([
        [rng.uniform(-1, 1), rng.uniform(0.7, 1.1), rng.uniform(-0.6, 0.6), rng.uniform(-1.2, 1.2)],
        rng.normal(size=4)]) for _ in range(5)]
    for x in states:
        value = g.value(x)
        assert value.shape == (1,) and value[0] == pytest.approx(walker.swing_foot_height(x), abs=1e-14)
        g_x = g.jacobian(x)
        assert g_x.shape == (1, walker.NX) and np.all(g_x[:, walker.NQ:] == 0.0)
        assert relative_error(g_x, central_difference(g.value, x, FD_STEP)) < 1e-8
    # the paper's x0 touches down at the next Euler step
    x0 = start.step.x0
    q1 = x0[:4] + walker.DT * x0[4:]
    assert g.value(np.concatenate([q1, x0[4:]]))[0] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("implementation", ["product", "reference"])
def test_velocity_level_stance_mode_jacobians_match_finite_differences(start, implementation):
    product = implementation == "product"
    mode = walker.stance_mode(anchor=None) if product else reference.WalkerStanceDynamics(anchor=None)
    assert mode.Kp == 0.0 and anchor_of(mode) is None
    fd = NumDiffDynamics(mode, FD_STEP)
    impact = walker.impact_reset() if product else reference.WalkerImpactReset()
    x_plus = impact.apply(start.step.x0, np.array([0.1, -0.2]))
    for x, u in ((start.x0, np.array([3.0, -8.0])), (x_plus, np.array([-5.0, 2.0]))):
        f_x, f_u = mode.jacobians(x, u)
        g_x, g_u = fd.jacobians(x, u)
        assert relative_error(f_x, g_x) < 1e-5 and relative_error(f_u, g_u) < 1e-5
    # it does not depend on where the foot stands: shifting the whole robot shifts the step
    shift = np.zeros(walker.NX)
    shift[0] = 0.37
    assert mode.step(x_plus + shift, np.ones(2)) == pytest.approx(mode.step(x_plus, np.ones(2)) + shift, abs=1e-12)


# -- the scenario ------------------------------------------------------------------------------------------

def test_swing_x0_is_mid_swing_of_the_natural_step(start):
    m = walker.SWING_RESET_STEP
    assert start.reset_step == m >= 20 and m * walker.DT >= 0.06
    N = len(start.step.xs) - 1
    assert np.array_equal(start.x0, start.step.xs[N + 1 - m])  # the same simulated step as the paper's x0
    stance_foot, swing_foot = walker.foot_positions(start.x0)
    assert abs(stance_foot[1]) < 1e-3 and swing_foot[1] > 5e-3  # mid-swing: the swing foot well above ground
    assert start.us.shape == (m, 2)


def test_swing_problem_structure(problem, start):
    m = walker.SWING_RESET_STEP
    assert "swing" in walker.WALKER_SCENARIOS and "paper" in walker.WALKER_SCENARIOS
    assert problem.horizon == m + walker.SWING_POST_IMPACT_STEPS
    (event,) = problem.reset_schedule()
    assert event.step == m
    np.testing.assert_array_equal(np.sort(event.disturbances.vertices, axis=0),
                                  np.sort(np.array([[-0.2, -0.2], [-0.2, 0.2], [0.2, -0.2], [0.2, 0.2]]), axis=0))
    (constraint,) = problem.constraints
    assert isinstance(constraint, StepConstraint) and constraint.step == m
    assert isinstance(constraint.constraint, ContactHeightConstraint)
    assert constraint.constraint.frames == [walker.SWING_FOOT]  # the swing foot's height
    assert anchor_of(problem.modes[0]) == pytest.approx(walker.foot_positions(problem.x0)[0])
    assert anchor_of(problem.modes[1]) is None
    paper = walker.make_walker_problem("paper")
    assert np.array_equal(problem.terminal_cost.Q, paper.terminal_cost.Q)
    assert np.array_equal(problem.nodes[0].cost.R, paper.nodes[0].cost.R)
    # the natural step's controls bring the swing foot to the ground at x_m (within half a millimetre)
    warm = Policy.open_loop(problem, walker.swing_warm_start(problem, start))
    assert abs(constraint.constraint.value(warm.xs[m])[0]) < 1e-3
    short = walker.make_walker_problem("swing", reset_step=25, robust=False)
    assert short.reset_steps[0] == 25 and short.horizon == 25 + walker.SWING_POST_IMPACT_STEPS
    assert short.disturbance_set.is_nominal
    with pytest.raises(ValueError, match="impact step"):
        walker.make_walker_problem("swing", reset_step=1)
    with pytest.raises(ValueError, match="m = 1"):
        walker.make_walker_problem("paper", reset_step=30)


def test_new_stance_foot_starts_where_the_swing_foot_touched_down(problem, start):
    """The natural controls, then zeros (the walker then topples forwards, unpowered): the anchored mode before
    the impact and the anchor-free one after it keep their stance foot within 1 mm of where it stood (x_0) or
    touched down (x_{m+1}) over the 0.3 s after the impact, before the fall gets fast."""
    m = problem.reset_steps[0]
    us = walker.swing_warm_start(problem, start)
    X = evaluate(problem, Policy.open_loop(problem, us), problem.disturbance_set.vertices).xs
    for xs in X:
        assert walker.foot_positions(xs[m + 1])[0] == pytest.approx(walker.foot_positions(xs[m])[1], abs=1e-12)
        assert stance_foot_drift(xs[:m + 101], m) < 1e-3


# -- solves (the augmented Lagrangian in rh_ddp.constraints) -----------------------------------------------

@pytest.fixture(scope="module")
def hs_solution(problem, start):
    nominal = problem.with_disturbances(DisturbanceSet.nominal(2))
    return solve(nominal, warm_start=walker.swing_warm_start(problem, start), options=SolverOptions(max_iter=100))


def check_solution(problem, result):
    m = problem.reset_steps[0]
    assert result.constraint_violation <= walker.SWING_TOUCHDOWN_TOL
    closed_loop = evaluate(problem, result.policy, problem.disturbance_set.vertices)
    assert not walker.falls(closed_loop.xs).any()
    for xs in closed_loop.xs:
        assert abs(walker.swing_foot_height(xs[m])) <= walker.SWING_TOUCHDOWN_TOL
        assert stance_foot_drift(xs, m) < 1e-3


#: The swing scenario's numbers as the hand-written walker gave them (commit 1f77403; the README's HS 19.952,
#: RH 15.838, the worst cases over D at d = (-0.2, -0.2)), to 1e-9 relative: these solves are the demo's.
GOLDEN_REL = 1e-9
GOLDEN_HS_NOMINAL, GOLDEN_HS_WORST, GOLDEN_RH_WORST = 5.129815945219944, 19.95227007162527, 15.838245523228792
GOLDEN_ITERATIONS = {"hs-ddp": 14, "rh-ddp": 56}


def test_hs_ddp_holds_the_touchdown_and_stops_without_falling(problem, hs_solution):
    assert hs_solution.converged, hs_solution.message
    assert hs_solution.iterations == GOLDEN_ITERATIONS["hs-ddp"]
    assert hs_solution.worst_cost == pytest.approx(GOLDEN_HS_NOMINAL, rel=GOLDEN_REL)
    check_solution(problem, hs_solution)
    final = hs_solution.xs[-1]
    assert abs(2 * final[2] - final[3]) < 0.1 and abs(final[4]) < 0.05 and final[1] > 0.99


@pytest.mark.slow
def test_rh_ddp_holds_the_touchdown_without_falling(problem, hs_solution):
    """RH-DDP warm-started from HS-DDP's result (policy and multipliers), with the adaptive β scale: it holds the
    touchdown, nothing falls, and its worst case over the vertices is at least 5 % below HS-DDP's."""
    result = solve(problem, warm_start=hs_solution, options=SolverOptions(max_iter=120, adaptive_beta=True,
                                                                          robust_model="lse"))  # the demo's
    assert result.converged, result.message
    check_solution(problem, result)
    hs_vertices = evaluate(problem, hs_solution.policy, problem.disturbance_set.vertices).costs
    assert result.worst_cost <= 0.95 * hs_vertices.max()
    assert result.iterations == GOLDEN_ITERATIONS["rh-ddp"]
    assert result.worst_cost == pytest.approx(GOLDEN_RH_WORST, rel=GOLDEN_REL)
    assert hs_vertices.max() == pytest.approx(GOLDEN_HS_WORST, rel=GOLDEN_REL)
