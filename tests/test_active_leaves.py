"""The scenario tree over the leaves that decide the worst case (``SolverOptions.scenarios`` "active",
rh_ddp.solvers.active_leaves): the reduced tree's structure, its solve against the full tree's where every leaf is
held, constraint generation against the exact minimax of the whole tree (tests/tree_lq_reference.py), and its
result checked by closed-loop rollouts under every leaf, not only those its last tree held."""

import numpy as np
import pytest

from rh_ddp import DisturbanceSet, SolverOptions, double_integrator_problem, evaluate, solve
from rh_ddp.errors import OptionError, ShapeError
from rh_ddp.initial_state_box import InitialStateBox
from rh_ddp.problem import HybridProblem, LinearStateConstraint, StepConstraint
from rh_ddp.solvers import active_leaves
from rh_ddp.solvers.active_leaves import carried_multipliers, next_leaves, solve_active
from rh_ddp.solvers.entry import warm_policy
from rh_ddp.solvers.epigraph import ScenarioTree, ScenarioTreeSolver, every_path
from test_scenario_tree import _walk
from tree_lq_reference import tree_minimax


def _three_point(n=50, steps=(12, 27, 38)):
    """_walk's three resets, each set {lo, mid, hi} on a line: the middle point is inside the interval, so by
    convexity of the LQ cost-to-go in the post-impact state it is never strictly the worst: 27 leaves of which at
    most the 8 combinations of ends decide the minimax."""
    problem = _walk(((-0.2, 0.4), (-0.1, 0.3), (-0.3, 0.0)), n=n, steps=steps)
    for i, (lo, hi) in enumerate(((-0.2, 0.4), (-0.1, 0.3), (-0.3, 0.0))):
        problem = problem.with_disturbances(DisturbanceSet(np.array([[lo], [0.3 * lo + 0.7 * hi], [hi]])), reset=i)
    return problem


def test_a_reduced_tree_holds_the_branches_of_its_paths():
    problem = _three_point()
    paths = np.array([[0, 0, 2], [0, 1, 0], [0, 1, 1], [2, 2, 2]])
    tree = ScenarioTree(problem, paths=paths)
    assert tree.reduced and tree.num_leaves == 4 and tree.sizes == [3, 3, 3]
    assert tree.index.tolist() == [2, 3, 4, 26]
    assert tree.branches(0) == [slice(0, 4)]
    assert tree.branches(1) == [slice(0, 3), slice(3, 4)]                 # prefixes (0,), (2,)
    assert tree.branches(2) == [slice(0, 1), slice(1, 3), slice(3, 4)]    # (0, 0), (0, 1), (2, 2)
    assert tree.branches(3) == [slice(i, i + 1) for i in range(4)]
    assert [tree.branch_of[2][r] for r in range(4)] == [0, 1, 1, 2]
    assert tree.children(2) == [[0, 1], [2]] and tree.children(1) == [[0, 1]]
    assert [tree.first_level(r) for r in range(4)] == [0, 2, 3, 1]
    # the tree's weighted sum of a per-leaf quantity over each branch, against a loop over the leaves
    per_leaf = np.arange(4 * (problem.horizon) * 1, dtype=float).reshape(4, problem.horizon, 1)
    lam = np.array([0.1, 0.2, 0.3, 0.4])
    lo, hi = tree.levels[2]
    combined = tree.combine(2, per_leaf, lam)
    for r in range(4):
        same = [q for q in range(4) if tree.branch_of[2][q] == tree.branch_of[2][r]]
        np.testing.assert_allclose(combined[r], sum(lam[q] * per_leaf[q, lo:hi] for q in same))
    # with copies, each path is consecutive rows of the same branches
    two = ScenarioTree(problem, copies=2, paths=paths)
    assert two.num_leaves == 8 and two.branches(2) == [slice(0, 2), slice(2, 6), slice(6, 8)]


@pytest.mark.parametrize("paths, what", [(np.array([[0, 1, 0], [0, 0, 2]]), "sorted"),
                                         (np.array([[0, 1, 0], [0, 1, 0]]), "distinct"),
                                         (np.array([[0, 3, 0]]), "outside"),
                                         (np.array([[0, 1]]), "shape"),
                                         (np.array([[0.0, 1.0, 0.0]]), "integer"),
                                         (np.zeros((0, 3), dtype=int), "non-empty")])
def test_a_reduced_tree_refuses_paths_that_are_no_tree(paths, what):
    with pytest.raises(ShapeError, match="a reduced tree's paths"):
        ScenarioTree(_three_point(), paths=paths)


def test_the_full_tree_given_as_paths_is_the_full_tree_bit_for_bit():
    problem = _walk(((-0.2, 0.4), (-0.1, 0.3), (-0.3, 0.0)), n=50, steps=(12, 27, 38))
    warm = solve(problem.nominal()).policy
    full = ScenarioTreeSolver(problem, SolverOptions(policy="trajectory")).solve(warm)
    paths = ScenarioTreeSolver(problem, SolverOptions(policy="trajectory"),
                               paths=every_path([2, 2, 2])).solve(warm)
    assert paths.iterations == full.iterations
    np.testing.assert_array_equal(paths.vertex_costs, full.vertex_costs)
    np.testing.assert_array_equal(paths.Ks, full.Ks)


def test_a_reduced_tree_plans_its_own_leaves_only():
    """The minimax over a subset of the leaves: its result's leaves are those paths' vertex combinations, and its
    tree policy's worst case over them is at most the full tree's over all (fewer leaves in the max)."""
    problem = _three_point()
    warm = solve(problem.nominal()).policy
    paths = np.array([[0, 0, 0], [0, 2, 2], [2, 0, 2], [2, 2, 0]])
    solver = ScenarioTreeSolver(problem, SolverOptions(), paths=paths)
    result = solver.solve(warm)
    assert result.converged, result.message
    np.testing.assert_array_equal(result.vertices, problem.scenario_vertices()[[0, 8, 20, 24]])
    leaves = evaluate(problem, result.policy, result.vertices)
    assert leaves.costs.max() == pytest.approx(result.worst_cost, rel=1e-12)
    assert "a reduced tree has no adaptive policy" in result.message
    exact, _, _ = tree_minimax(problem)
    assert solver.tree_worst_cost <= exact * (1 + 1e-9)  # (the tree policy's; one trajectory with gains may lose)


def test_constraint_generation_reaches_the_whole_trees_minimax_with_fewer_leaves():
    problem = _three_point()
    exact, lam, _ = tree_minimax(problem)
    assert np.count_nonzero(lam > 1e-6) <= 8
    hs = solve(problem.nominal())
    full = solve(problem, warm_start=hs, options=SolverOptions(policy="trajectory"))
    result = solve(problem, warm_start=hs, options=SolverOptions(scenarios="active"))
    assert result.converged, result.message
    # its costs are over every leaf, from closed-loop rollouts of the policy it returns
    assert result.vertices.shape == (27, 3)
    leaves = evaluate(problem, result.policy, problem.scenario_vertices())
    np.testing.assert_allclose(result.vertex_costs, leaves.costs, rtol=1e-12)
    assert result.worst_cost == pytest.approx(leaves.costs.max(), rel=1e-12)
    assert result.worst_vertex == int(np.argmax(leaves.costs))
    # the minimax of all 27 leaves, as the full tree finds it, from a tree of fewer
    assert exact * (1 - 1e-9) <= result.worst_cost <= full.worst_cost * (1 + active_leaves.ACTIVE_TOLERANCE)
    held = int(result.message.split(" of 27 leaves in the tree of round")[0].rsplit("(", 1)[1])
    assert held < 27


def test_leaves_left_out_at_the_round_cap_are_said_and_the_status_is_not_converged(monkeypatch):
    monkeypatch.setattr(active_leaves, "ACTIVE_ROUNDS", 3)
    monkeypatch.setattr(active_leaves, "ACTIVE_TOLERANCE", -1.0)  # every leaf left out counts as above the worst
    problem = _three_point()
    hs = solve(problem.nominal())
    result = solve(problem, warm_start=hs, options=SolverOptions(scenarios="active"))
    assert result.status.value == "max-iterations"
    assert "stopped at the round cap with 15 leaves outside the tree" in result.message
    assert "12 of 27 leaves in the tree of round 3, 3 round(s)" in result.message
    leaves = evaluate(problem, result.policy, problem.scenario_vertices())
    assert result.worst_cost == pytest.approx(leaves.costs.max(), rel=1e-12)


def test_a_policy_worse_than_the_warm_start_over_every_leaf_is_not_returned(monkeypatch):
    """One round of four leaves: its policy, optimal over them, does worse than HS-DDP's over all 27, so the
    warm start is returned, failed, with both numbers."""
    monkeypatch.setattr(active_leaves, "ACTIVE_ROUNDS", 1)
    problem = _three_point()
    hs = solve(problem.nominal())
    result = solve(problem, warm_start=hs, options=SolverOptions(scenarios="active"))
    assert result.status.value == "failed"
    assert "no reduced tree's policy did better over every leaf than the warm start" in result.message
    np.testing.assert_array_equal(result.us, hs.us)
    np.testing.assert_array_equal(result.Ks, hs.Ks)
    worst_hs = evaluate(problem, hs.policy, problem.scenario_vertices()).costs.max()
    assert result.worst_cost == pytest.approx(worst_hs, rel=1e-12)
    assert f"({worst_hs:.6g}; the last, of 4 of 27 leaves, 1 round(s): " in result.message


def test_the_iteration_cap_counts_every_round():
    problem = _three_point()
    result = solve(problem, warm_start=solve(problem.nominal()),
                   options=SolverOptions(scenarios="active", max_iter=3))
    assert result.iterations <= 3 and len(result.history) == result.iterations
    assert not result.converged


def test_a_leaf_that_breaks_a_constraint_joins_the_tree_before_a_costlier_one():
    eligible = np.array([True, True, True, False, True])
    costs = np.array([5.0, 9.0, np.inf, 99.0, np.nan])
    broken = np.array([1e-3, 0.0, 0.0, 0.0, 2e-3])
    assert np.flatnonzero(next_leaves(eligible, costs, broken, 2)).tolist() == [0, 4]
    assert np.flatnonzero(next_leaves(eligible, costs, np.zeros(5), 2)).tolist() == [1, 2]  # +inf first
    assert np.flatnonzero(next_leaves(eligible, costs, np.zeros(5), 9)).tolist() == [0, 1, 2, 4]


def test_each_new_branch_resumes_from_the_branch_with_the_longest_shared_prefix():
    problem = _three_point()
    old = ScenarioTree(problem, paths=np.array([[0, 0, 0], [2, 1, 0]]))
    new = ScenarioTree(problem, paths=np.array([[0, 0, 1], [0, 2, 0], [1, 0, 0], [2, 1, 2], [2, 2, 2]]))
    lams = [np.array([[1.0], [2.0]]), np.array([[10.0], [20.0]])]  # constraints on levels 2 and 1
    level2, level1 = carried_multipliers(lams, [2, 1], old, new)
    # level 2 prefixes (0,0) (0,2) (1,0) (2,1) (2,2): from (0,0), (0,0), (0,0) [none shared: the first], (2,1), (2,1)
    assert level2[:, 0].tolist() == [1.0, 1.0, 1.0, 2.0, 2.0]
    assert level1[:, 0].tolist() == [10.0, 10.0, 20.0]                  # (0,), (1,) [the first], (2,)


def test_a_constrained_problem_holds_its_constraints_on_every_leaf():
    """A terminal equality on every leaf: the leaves the last tree leaves out meet it only through the gains, so
    a leaf that breaks it joins the tree; the result's violation is over every leaf."""
    p = _three_point()
    c = LinearStateConstraint([[1.0, 0.0]], [0.0])
    problem = HybridProblem(p.x0, p.nodes, p.terminal_cost, [StepConstraint(p.horizon, c)])
    result = solve(problem, warm_start=solve(problem.nominal()), options=SolverOptions(scenarios="active"))
    leaves = evaluate(problem, result.policy, problem.scenario_vertices())
    assert result.constraint_violation == pytest.approx(np.abs(leaves.xs[:, -1, 0]).max(), rel=1e-9, abs=1e-15)
    assert result.converged, result.message
    assert result.constraint_violation <= 1e-4


def test_the_options_refuse_what_a_reduced_tree_cannot_do():
    with pytest.raises(OptionError, match="scenarios must be one of all, active"):
        SolverOptions(scenarios="some")
    with pytest.raises(OptionError, match="takes no nominal_weight"):
        SolverOptions(scenarios="active", nominal_weight=0.3)
    with pytest.raises(OptionError, match="returns one trajectory with gains"):
        SolverOptions(scenarios="active", policy="adaptive")
    one = double_integrator_problem()
    with pytest.raises(OptionError, match="reduces the epigraph form's scenario tree"):
        solve(one, options=SolverOptions(scenarios="active", robust_model="lse"))
    boxed = _three_point().with_x0_box(InitialStateBox([-0.01, 0.0], [0.01, 0.0]))
    warm, _ = warm_policy(boxed, None)
    with pytest.raises(OptionError, match="does not take an initial-state box"):
        solve_active(boxed, warm, None, SolverOptions(scenarios="active"))


def test_a_diverged_leaf_s_violation_is_measured_at_its_held_states():
    """A rollout that diverged (NaN states from some step on) reaches the constraints' models only as its states
    held from the last finite one: a legged model refuses a non-finite state (ShapeError), which stopped a TALOS
    plan after 504 s."""
    from rh_ddp.solvers.active_leaves import leaf_violations

    p = _three_point()
    c = LinearStateConstraint([[1.0, 0.0]], [0.0])

    class Refusing(LinearStateConstraint):
        def value(self, x):
            if not np.all(np.isfinite(x)):
                raise ShapeError("x contains NaN or Inf.")
            return super().value(x)

    problem = HybridProblem(p.x0, p.nodes, p.terminal_cost, [StepConstraint(p.horizon, Refusing(c.G, c.h))])
    solver = ScenarioTreeSolver(problem, paths=every_path([3, 3, 3])[:2])
    X = np.ones((2, problem.horizon + 1, 2))
    X[1, 30:] = np.nan
    X[1, :30, 0] = 0.25
    assert leaf_violations(solver, X).tolist() == [1.0, 0.25]



def test_the_returned_policys_constraints_are_judged_over_every_leaf_by_the_trees_rule(monkeypatch):
    """The reduced trees' result is judged as the full tree's is (rh_ddp.solvers.base.executed_outcome: a converged
    solve whose policy breaks a constraint beyond the tolerance is constraints-violated), on the violation over
    every leaf, not only the tree's."""
    from rh_ddp.solvers import base

    seen = []
    real = base.executed_outcome

    def judged(status, message, violation, tol):
        seen.append((violation, tol))
        return real(status, message, violation, tol)

    monkeypatch.setattr(active_leaves, "executed_outcome", judged)
    p = _three_point()
    c = LinearStateConstraint([[1.0, 0.0]], [0.0])
    problem = HybridProblem(p.x0, p.nodes, p.terminal_cost, [StepConstraint(p.horizon, c)])
    result = solve(problem, warm_start=solve(problem.nominal()), options=SolverOptions(scenarios="active"))
    leaves = evaluate(problem, result.policy, problem.scenario_vertices())
    assert seen and seen[-1][1] == 1e-4
    assert seen[-1][0] == pytest.approx(np.abs(leaves.xs[:, -1, 0]).max(), rel=1e-9, abs=1e-15)
