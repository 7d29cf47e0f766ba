"""Several uncertain impacts (issue 14): the scenario-tree solver against exact minimax solutions computed without
it (tests/tree_lq_reference.py: a dense dual over the leaves' weights), its gradients against central finite
differences on a nonlinear model, its QP against enumeration, and the one-trajectory policy it returns checked by
closed-loop rollouts through every leaf."""

import itertools
import json
import math

import numpy as np
import pytest

from rh_ddp import (AffineReset, DDPSolver, DisturbanceSet, HybridProblem, LinearDynamics, ProblemDefinitionError,
                    QuadraticRunningCost, QuadraticTerminalCost, ResetEvent, ScenarioTreeSolver, SolverOptions,
                    ControlBounds, double_integrator_problem, evaluate, solve)
from rh_ddp.cli import main
from rh_ddp.problem import LinearStateConstraint, StepConstraint
from rh_ddp.scenario_tree import ScenarioTree
from rh_ddp.solvers.simplex_qp import simplex_qp
from test_fast_path import KickReset, PendulumDynamics
from tree_lq_reference import leaf_quadratic, tree_minimax

DEFAULT_X0 = (-0.4162, -1.2591)


def _walk(boxes=((-0.2, 0.4), (-0.2, 0.4)), n=40, steps=(12, 27)):
    """A double integrator with a mode of its own between resets, each reset kicking the velocity by c_j + d_j."""
    F, G = [[1.0, 0.05], [0.0, 1.0]], [[0.0], [0.05]]
    modes = [LinearDynamics(F, G, c=[0.0, -0.01 * j]) for j in range(len(steps) + 1)]
    kicks = (0.5, -0.3, 0.2)
    schedule = [ResetEvent(m, AffineReset(np.eye(2), [[0.0], [1.0]], c=[0.0, kicks[j]]),
                           DisturbanceSet.box([box[0]], [box[1]]) if box else DisturbanceSet.nominal(1))
                for j, (m, box) in enumerate(zip(steps, boxes))]
    return HybridProblem.from_schedule(np.array([-1.0, 0.3]), modes, QuadraticRunningCost(np.diag([1.0, 0.1]), [[0.2]]),
                                       QuadraticTerminalCost(np.diag([50.0, 20.0])), n, schedule)


def _pendulum(n=60, steps=(20, 40)):
    box = DisturbanceSet.box([-0.3], [0.3])
    return HybridProblem.from_schedule(np.array([1.0, 0.0]), PendulumDynamics(),
                                       QuadraticRunningCost(np.diag([1.0, 0.1]), [[0.05]]),
                                       QuadraticTerminalCost(np.diag([50.0, 10.0])), n,
                                       [ResetEvent(m, KickReset(), box) for m in steps])


# -- the exact check of issue 14: the double integrator with two resets ------------------------------------

@pytest.mark.parametrize("x0, steps", [(DEFAULT_X0, (400, 800)), ((0.5, 0.3), (400, 800)),
                                       ((0.2, -0.5), (300, 700))])
@pytest.mark.slow
def test_double_integrator_with_two_resets_reaches_the_exact_tree_minimax(x0, steps):
    """Slow (marked slow, run in CI): the exact tree minimax (tests/tree_lq_reference.py) and a tree solve per case,
    compared to tight tolerance."""
    problem = double_integrator_problem(x0, reset_steps=steps)
    exact, lam, _ = tree_minimax(problem)
    hs = solve(problem.nominal())
    result = solve(problem, warm_start=hs)
    assert result.converged, result.message
    assert result.vertices.shape == (4, 2)
    # the returned one-trajectory policy, rolled out closed loop under every leaf, is the tree optimum
    leaves = evaluate(problem, result.policy, problem.scenario_vertices())
    assert leaves.costs.max() == pytest.approx(result.worst_cost, rel=1e-12)
    assert result.worst_cost == pytest.approx(exact, rel=1e-8)
    # every leaf the dual weighs is active (equal costs): the balance only the minimax gives
    active = lam > 1e-6
    assert np.ptp(result.vertex_costs[active]) <= 1e-6 * exact


@pytest.mark.slow
def test_double_integrator_at_a_random_x0_and_reset_pair():
    rng = np.random.default_rng(20261217)  # the draw is fixed so that CI is reproducible
    x0 = tuple(rng.uniform(-1.5, 1.5, 2))
    m1 = int(rng.integers(300, 600))
    m2 = int(rng.integers(m1 + 50, 950))
    problem = double_integrator_problem(x0, reset_steps=(m1, m2))
    exact, _, _ = tree_minimax(problem)
    result = solve(problem)  # from zero controls, as the demo does
    assert result.converged, result.message
    assert result.worst_cost == pytest.approx(exact, rel=1e-8)


def test_issue_example_numbers_and_hs_ddp_is_the_nominal_lq_policy():
    problem = double_integrator_problem(DEFAULT_X0, reset_steps=(400, 800))
    hs = solve(problem.nominal())
    H, g, c = leaf_quadratic(problem, np.zeros(2))
    stage = [k for k, node in enumerate(problem.nodes) if node.has_control]
    u = -np.linalg.solve(H[np.ix_(stage, stage)], g[stage])
    assert hs.worst_cost == pytest.approx(u @ H[np.ix_(stage, stage)] @ u + 2 * g[stage] @ u + c, rel=1e-9)
    assert np.allclose(hs.us[stage, 0], u, atol=1e-7)
    worst_hs = evaluate(problem, hs.policy, problem.scenario_vertices()).costs.max()
    assert worst_hs == pytest.approx(398.0617316, rel=1e-8)   # the issue's figure, HS-DDP's worst leaf
    rh = solve(problem)                                      # from zero controls, as the demo does
    assert rh.converged and rh.worst_cost == pytest.approx(337.1980593508, rel=1e-9)


@pytest.mark.parametrize("boxes", [((-0.2, 0.4), (-0.2, 0.4)), ((-0.3, 0.1), None, (-0.2, 0.2))])
def test_modes_and_a_certain_reset_between_the_uncertain_ones(boxes):
    problem = _walk(boxes, n=50, steps=(12, 27, 38)[:len(boxes)])
    exact, _, _ = tree_minimax(problem)
    result = solve(problem)
    assert result.converged, result.message
    assert result.worst_cost == pytest.approx(exact, rel=1e-8)
    assert result.vertices.shape[0] == 4
    for k in problem.reset_steps:
        assert np.all(result.Ks[k] == 0.0) and np.all(result.us[k] == 0.0)


def test_three_uncertain_resets_tree_is_exact_and_one_trajectory_says_what_it_loses():
    """Between the second and third resets four branches live in a 2-D state: one trajectory with gains can give
    each its own control only in the least-squares sense, and the result says so."""
    problem = _walk(((-0.2, 0.4), (-0.1, 0.3), (-0.3, 0.0)), n=50, steps=(12, 27, 38))
    exact, _, _ = tree_minimax(problem)
    solver = ScenarioTreeSolver(problem)
    result = solver.solve(solve(problem.nominal()).policy)
    assert result.converged, result.message
    assert result.vertices.shape[0] == 8
    assert solver.tree_worst_cost == pytest.approx(exact, rel=1e-8)
    leaves = evaluate(problem, result.policy, problem.scenario_vertices())
    assert result.worst_cost == pytest.approx(leaves.costs.max(), rel=1e-12)
    assert exact * (1 - 1e-9) <= result.worst_cost <= exact * 1.001
    assert f"against the tree policy's {solver.tree_worst_cost:.6g}" in result.message


def test_several_uncertain_resets_go_to_the_tree_and_ddp_solver_still_refuses_them():
    problem = _walk()
    with pytest.raises(ProblemDefinitionError, match="rh_ddp.solve, which plans through several"):
        DDPSolver(problem)


def test_the_tree_holds_control_bounds_on_every_leaf():
    """Two uncertain resets (400, 800) and |u| <= U: a bound that never binds gives the unbounded solve's numbers;
    one that binds is held on every leaf's rollout, costs at least the unbounded minimax, and keeps the one
    trajectory with gains at least as good as HS-DDP's plan on the leaves."""
    free = double_integrator_problem(reset_steps=(400, 800))
    hs = solve(free.nominal())
    unbounded = solve(free, warm_start=hs)
    loose = free.with_control_bounds(ControlBounds.symmetric(100.0))
    same = solve(loose, warm_start=hs)
    assert same.worst_cost == pytest.approx(unbounded.worst_cost, rel=1e-10) and same.iterations == unbounded.iterations
    U = 0.45
    tight = free.with_control_bounds(ControlBounds.symmetric(U))
    hs_tight = solve(tight.nominal())
    held = solve(tight, warm_start=hs_tight)
    leaves = evaluate(tight, held.policy, tight.scenario_vertices())
    assert np.abs(leaves.us).max() <= U and np.abs(unbounded.vertex_xs).max() > 0
    assert np.abs(evaluate(free, unbounded.policy, free.scenario_vertices()).us).max() > U  # the bound binds
    assert held.status.value == "converged", held.message
    assert leaves.worst_cost >= unbounded.worst_cost * (1 - 1e-9)
    assert leaves.worst_cost <= evaluate(tight, hs_tight.policy, tight.scenario_vertices()).worst_cost


@pytest.mark.parametrize("where", ["resets", "terminal"])
def test_step_constraints_hold_on_every_branch_at_the_exact_constrained_minimax(where):
    """A switching surface before each uncertain reset (the position at 0.2, on each branch's own state) or a
    terminal equality on every leaf, against the dense constrained dual."""
    problem = _walk(n=45, steps=(12, 27))
    if where == "resets":
        constraints = [StepConstraint(m, LinearStateConstraint([[1.0, 0.0]], [0.2])) for m in (12, 27)]
    else:
        constraints = [StepConstraint(45, LinearStateConstraint([[1.0, 0.0]], [0.0]))]
    problem = HybridProblem(problem.x0, problem.nodes, problem.terminal_cost, constraints)
    exact, _, _ = tree_minimax(problem)
    result = solve(problem, options=SolverOptions(tol=1e-12))
    assert result.converged, result.message
    assert result.constraint_violation <= 1e-4 and "constraints held" in result.message
    leaves = evaluate(problem, result.policy, problem.scenario_vertices())
    for sc in constraints:  # every leaf, closed loop: its branch's state is on the surface
        assert np.max(np.abs(leaves.xs[:, sc.step, 0] - sc.constraint.h[0])) <= 1e-4
    assert result.worst_cost == pytest.approx(exact, rel=2e-4)   # the penalty's 1/ρ left on the constraint


def test_same_input_same_output():
    a = solve(_walk())
    b = solve(_walk())
    assert a.worst_cost == b.worst_cost and np.array_equal(a.Ks, b.Ks) and np.array_equal(a.vertex_costs, b.vertex_costs)


def test_per_leaf_optima_are_the_exact_plans_that_know_every_d_and_bound_the_tree_minimax():
    from rh_ddp import vertex_optimal_costs

    problem = _walk()
    optima = vertex_optimal_costs(problem, [np.zeros((problem.horizon, 1))])
    stage = [k for k, node in enumerate(problem.nodes) if node.has_control]
    for leaf, value in zip(problem.scenario_vertices(), optima):
        H, g, c = leaf_quadratic(problem, leaf)
        H, g = H[np.ix_(stage, stage)], g[stage]
        assert value == pytest.approx(c - g @ np.linalg.solve(H, g), rel=1e-9)
    assert len(optima) == 4 and max(optima) <= tree_minimax(problem)[0] * (1 + 1e-12)


# -- the backward pass: gradients of every leaf against central finite differences, nonlinear model ------

def test_leaf_gradients_match_central_differences_on_a_nonlinear_model():
    problem = _pendulum()
    warm = solve(problem.nominal(), options=SolverOptions(max_iter=3))  # an arbitrary, not optimal, policy
    solver = ScenarioTreeSolver(problem)
    L = solver.tree.num_leaves
    it = solver.rollout([warm.xs] * L, [warm.us] * L, np.repeat(warm.Ks[None], L, axis=0))
    solver.lam = np.array([0.1, 0.2, 0.3, 0.4])
    Ks, kap, M = solver.backward_pass(it)
    h = 1e-5
    for m in range(L):  # the direction of leaf m's own step, on the branches of its path
        weights = np.eye(L)[m]
        step = solver.step_of(kap, weights)
        plus = solver.rollout(it.X, it.U, Ks, step, h).costs
        minus = solver.rollout(it.X, it.U, Ks, step, -h).costs
        slope = (plus - minus) / (2 * h)
        # dJ_r/dε along κ^(m) is g_r'δπ_m = -M_rm for every leaf r
        assert np.allclose(slope, -M[:, m], rtol=1e-6, atol=1e-7 * np.abs(M).max())
    assert np.allclose(M, M.T, rtol=1e-10, atol=1e-12 * np.abs(M).max())
    # a step with the new gains and ε = 0 leaves every leaf where it is
    same = solver.rollout(it.X, it.U, Ks, solver.step_of(kap, np.full(L, 0.25)), 0.0)
    assert np.allclose(same.X, it.X, atol=1e-13)


def test_a_nonlinear_problem_decreases_its_worst_leaf_monotonically_and_the_policy_reproduces_the_tree():
    problem = _pendulum()
    hs = solve(problem.nominal())
    worst_hs = evaluate(problem, hs.policy, problem.scenario_vertices()).costs.max()
    costs = []
    result = solve(problem, warm_start=hs, callback=lambda info: costs.append(info.worst_cost))
    assert result.converged, result.message
    assert result.worst_cost < worst_hs
    assert all(b <= a for a, b in zip(costs, costs[1:]))
    # the per-leaf optima (each d known in advance) bound every policy's worst case from below
    optima = [solve(problem.with_fixed_disturbance(v[:1], 0).with_fixed_disturbance(v[1:], 1), warm_start=hs).worst_cost
              for v in problem.scenario_vertices()]
    assert result.worst_cost >= max(optima) * (1 - 1e-9)
    # two branches between the resets, two vertices each: one trajectory with gains reproduces the tree exactly
    assert "one trajectory with gains has worst case" not in result.message


# -- the QP over the leaves' weights -----------------------------------------------------------------------

def _enumerated(M, c):
    """max over the simplex of c'λ − ½λ'Mλ by trying every support."""
    best, arg = -math.inf, None
    L = len(c)
    for r in range(1, L + 1):
        for S in itertools.combinations(range(L), r):
            S = list(S)
            kkt = np.block([[M[np.ix_(S, S)], np.ones((r, 1))], [np.ones((1, r)), np.zeros((1, 1))]])
            sol = np.linalg.lstsq(kkt, np.append(c[S], 1.0), rcond=None)[0]
            lam = np.zeros(L)
            lam[S] = sol[:-1]
            if np.all(lam >= -1e-12):
                lam = np.maximum(lam, 0) / np.maximum(lam, 0).sum()
                value = c @ lam - 0.5 * lam @ M @ lam
                if value > best:
                    best, arg = value, lam
    return best, arg


@pytest.mark.parametrize("seed", range(40))
def test_simplex_qp_equals_enumeration(seed):
    rng = np.random.default_rng(seed)
    L = int(rng.integers(1, 7))
    rank = int(rng.integers(1, L + 1))
    G = rng.normal(size=(L, rank)) * 10.0 ** rng.uniform(-2, 2)
    M = G @ G.T
    c = rng.normal(size=L) * 10.0 ** rng.uniform(-2, 2)
    lam = simplex_qp(M, c)
    assert np.all(lam >= 0) and lam.sum() == pytest.approx(1.0, abs=1e-12)
    best, _ = _enumerated(M, c)
    assert c @ lam - 0.5 * lam @ M @ lam == pytest.approx(best, rel=1e-9, abs=1e-9 * (1 + np.abs(c).max()))


def test_simplex_qp_answers_the_worst_leaf_where_the_curvature_overflowed():
    """A leaf astronomically far off (a warm start that breaks a limit by orders of magnitude) can overflow
    M = GᵀH⁻¹G; the QP then has no answer, and the active set used to drop every leaf and fail on an empty index."""
    M = np.array([[np.inf, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, np.nan]])
    np.testing.assert_array_equal(simplex_qp(M, np.array([1.0, 5.0, 2.0])), [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(simplex_qp(np.eye(2), np.array([np.nan, -1.0])), [0.0, 1.0])


def test_the_tree_of_a_problem():
    tree = ScenarioTree(_walk(((-0.2, 0.4), None, (-0.2, 0.2)), n=50, steps=(12, 27, 38)))
    assert tree.junctions == [12, 38] and tree.sizes == [2, 2] and tree.num_leaves == 4
    assert tree.levels == [(0, 12), (13, 38), (39, 50)]
    assert [len(tree.branches(j)) for j in range(3)] == [1, 2, 4]
    assert all(seg.lo >= 13 and seg.hi <= 38 for seg in tree.segments[1]) and \
        any(not seg.node.has_control for seg in tree.segments[1])  # the certain reset at 27 inside a branch


# -- the demo ----------------------------------------------------------------------------------------------

def test_demo_with_two_resets_reports_every_leaf(tmp_path, capsys):
    code = main(["demo", "double-integrator", "--reset-steps", "400", "800", "--json", "--out", str(tmp_path)])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    p = report["problem"]
    assert p["reset_steps"] == [400, 800] and p["reset_step"] == 400 and p["leaves"] == 4
    problem = double_integrator_problem(DEFAULT_X0, reset_steps=(400, 800))
    rh, hs = report["results"]["rh-ddp"], report["results"]["hs-ddp"]
    assert rh["worst_cost"] == pytest.approx(337.1980593508, rel=1e-9)
    assert hs["worst_cost"] == pytest.approx(398.0617316, rel=1e-8)
    assert rh["vertex_costs"] == pytest.approx([337.1980593508] * 4, rel=1e-8)
    assert rh["final_alpha"] is None and hs["final_alpha"] == 1e4  # the tree solver has no α (JSON: null)
    grid = np.array(report["grid"]["d"])
    assert grid.shape == (441, 2)
    for leaf in problem.scenario_vertices():  # the grid holds every combination of vertices
        assert np.any(np.all(np.isclose(grid, leaf), axis=1))
    assert max(report["grid"]["rh-ddp"]) == rh["worst_cost"]
    i0 = int(np.argmin(np.abs(grid).sum(axis=1)))
    assert np.all(grid[i0] == 0.0) and rh["nominal_cost"] == report["grid"]["rh-ddp"][i0]
    assert set(report["figures"]) == {"cost_over_d", "phase"}


def test_demo_two_resets_within_a_torque_limit(tmp_path, capsys):
    """--reset-steps 400 800 --u-max 0.5: both methods hold |u| <= 0.5 on every grid rollout, RH-DDP (the tree, from
    HS-DDP's plan) below HS-DDP's worst case."""
    code = main(["demo", "double-integrator", "--reset-steps", "400", "800", "--u-max", "0.5", "--json",
                 "--out", str(tmp_path / "out")])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    hs, rh = report["results"]["hs-ddp"], report["results"]["rh-ddp"]
    assert report["problem"]["u_max"] == 0.5 and report["problem"]["reset_steps"] == [400, 800]
    assert hs["max_control"] <= 0.5 and rh["max_control"] <= 0.5 and rh["max_control"] > 0.49
    assert rh["worst_cost"] < hs["worst_cost"] and rh["status"] == "converged"


@pytest.mark.parametrize("argv, message", [
    (["--reset-steps", "800", "400"], "must be increasing"),
    (["--reset-steps", "400", "400"], "must be increasing"),
    (["--reset-steps", "0", "400"], "each step must lie in 1..998"),
    (["--reset-steps", "400", "999"], "each step must lie in 1..998"),
    (["--reset-steps"], "expected at least one argument"),
])
def test_demo_refuses_bad_reset_steps(tmp_path, capsys, argv, message):
    code = main(["demo", "double-integrator", *argv, "--out", str(tmp_path / "out")])
    assert code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


# -- failures --------------------------------------------------------------------------------------------------

def test_nan_from_the_model_is_named_and_never_in_the_result():
    from test_model_failures import NaNAfter

    box = DisturbanceSet.box([-0.2], [0.2])
    reset = AffineReset(np.eye(2), [[0.0], [1.0]])
    problem = HybridProblem.from_schedule(np.array([-2.0, 1.0]), NaNAfter(-1.0),
                                          QuadraticRunningCost(0.1 * np.eye(2), [[0.01]]),
                                          QuadraticTerminalCost(10.0 * np.eye(2)), 20,
                                          [ResetEvent(m, reset, box) for m in (6, 13)])
    result = solve(problem)
    assert result.status.value == "failed"
    assert result.message.startswith("the rollout of the initial controls gives NaN or Inf: ")
    assert "NaNAfter" in result.message and "step" in result.message
    for array in (result.xs, result.us, result.Ks, result.vertex_xs):
        assert np.all(np.isfinite(array))
    assert math.isinf(result.worst_cost) and np.any(np.isinf(result.vertex_costs))
    # no iteration was done, and without constraints there are no multipliers and no penalty (as DDPSolver's)
    assert result.iterations == 0 and result.history == []
    assert result.multipliers is None and result.penalty == 0.0


def test_derivatives_from_a_node_on_are_the_whole_trajectorys_there():
    """What lets each leaf be differentiated only where it stands for its branch (and a vertex only after its
    reset): the rows from lo on are the same numbers, the rows before it zero, the resets before it left out."""
    problem = _pendulum()
    solver = DDPSolver(problem.nominal())
    rng = np.random.default_rng(5)
    xs, us = rng.normal(size=(61, 2)), rng.normal(size=(60, 1))
    d = np.array([0.1, -0.2])
    whole = solver.compute_derivatives(xs, us, d)
    part = solver.compute_derivatives(xs, us, d, lo=40)
    for name in ("f_x", "f_u", "l_x", "l_u"):
        assert np.array_equal(getattr(part, name)[40:], getattr(whole, name)[40:])
        assert not np.any(getattr(part, name)[:40])
    assert np.array_equal(part.V_x, whole.V_x) and np.array_equal(part.V_xx, whole.V_xx)
    assert sorted(whole.resets) == [20, 40] and sorted(part.resets) == [40]
    assert all(np.array_equal(a, b) for a, b in zip(part.resets[40], whole.resets[40]))
