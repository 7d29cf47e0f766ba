"""The policy that adapts to the impact (issue 17, rh_ddp.adaptive_policy): its weights are the barycentric
coordinates of the d that explains the measured post-impact state (on a linear reset and on a floating base's
impact), it is the scenario tree's own policy at every vertex, its closed-loop rollout through the reset equals an
independent loop written here, it survives a result file, and ``policy = "auto"`` chooses it only where one
trajectory with gains does worse."""

import math
from pathlib import Path

import numpy as np
import pytest

from rh_ddp import (AffineReset, DisturbanceSet, HybridProblem, LinearDynamics, OptionError, QuadraticRunningCost,
                    QuadraticTerminalCost, ResetEvent, SolverOptions, double_integrator_problem, evaluate, simulate,
                    solve, trajectory_costs)
from rh_ddp.adaptive_policy import ImpactAdaptivePolicy, vertex_weights
from rh_ddp.vertex_blend import VertexBlend, affine_rank, box_of, multilinear_weights
from rh_ddp.io import ResultFileError, load_result, result_arrays, result_from_arrays, save_result
from rh_ddp.state import EuclideanState
from test_scenario_tree import _pendulum


def _box_reset_problem(n=30, m=10):
    """A double integrator whose reset adds E d with a two-dimensional d in a box (four vertices)."""
    E = np.array([[0.05, 0.0], [1.0, 0.5]])
    return HybridProblem.from_schedule(
        np.array([-1.0, 0.4]), LinearDynamics([[1.0, 0.05], [0.0, 1.0]], [[0.0], [0.05]]),
        QuadraticRunningCost(np.diag([1.0, 0.1]), [[0.1]]), QuadraticTerminalCost(np.diag([40.0, 10.0])), n,
        [ResetEvent(m, AffineReset(np.eye(2), E), DisturbanceSet.box([-0.3, -0.2], [0.4, 0.2]))])


def test_weights_are_the_barycentric_coordinates_of_the_disturbance_on_a_box():
    problem = _box_reset_problem()
    seg = problem.uncertain_resets[0]
    vertices = seg.node.disturbances.vertices
    rng = np.random.default_rng(3)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    d = lo + (hi - lo) * rng.random((50, 2))
    x_before = rng.normal(size=(50, 2))
    x_after = seg.node.propagate(x_before, None, d)
    box = VertexBlend(vertices)
    assert box.box is not None
    lam = vertex_weights(EuclideanState(2), seg.node.propagate, vertices, x_before, x_after, box)
    assert np.all(lam >= -1e-12) and np.allclose(lam.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(lam @ vertices, d, atol=1e-7)
    # at a vertex the weight is that vertex's alone; at the centre of the box the least-norm weights are equal
    at_vertices = vertex_weights(EuclideanState(2), seg.node.propagate, vertices, x_before[:4],
                                 seg.node.propagate(x_before[:4], None, vertices), box)
    np.testing.assert_allclose(at_vertices, np.eye(4), atol=1e-7)
    centre = vertex_weights(EuclideanState(2), seg.node.propagate, vertices, x_before[:1],
                            seg.node.propagate(x_before[:1], None, vertices.mean(axis=0, keepdims=True)), box)
    np.testing.assert_allclose(centre, np.full((1, 4), 0.25), atol=1e-6)
    # a measurement outside the hull (d beyond D) is projected onto it: weights still on the simplex
    outside = vertex_weights(EuclideanState(2), seg.node.propagate, vertices, x_before[:1],
                             seg.node.propagate(x_before[:1], None, 3.0 * hi[None]), box)
    np.testing.assert_allclose(outside, [[0.0, 0.0, 0.0, 1.0]], atol=1e-9)  # the nearest corner
    assert np.all(outside >= -1e-12) and outside.sum() == pytest.approx(1.0)
    # a diverged rollout stays diverged
    nan = vertex_weights(EuclideanState(2), seg.node.propagate, vertices, np.full((1, 2), np.nan), x_after[:1], box)
    assert np.isnan(nan).all()


def test_a_vertex_whose_impact_is_singular_from_the_measured_state_gets_no_weight():
    """R(x⁻, d_i) not finite for some vertices (a contact singular from x⁻ under them): the weights are those of
    the finite ones; with one left, all its own; with none, NaN (the rollout is marked diverged)."""
    vertices = np.array([[0.0], [1.0], [2.0]])

    def propagate(x, u, d, singular=()):
        out = x + d
        for i in singular:
            out[np.isclose(d[:, 0], vertices[i, 0])] = np.nan
        return out

    x_before, x_after = np.zeros((1, 1)), np.array([[0.5]])
    state = EuclideanState(1)
    lam = vertex_weights(state, propagate, vertices, x_before, x_after)  # (three points on a line: not unique)
    assert np.all(lam >= 0) and lam.sum() == pytest.approx(1.0) and (lam @ vertices)[0, 0] == pytest.approx(0.5)
    lam = vertex_weights(state, lambda x, u, d: propagate(x, u, d, (0,)), vertices, x_before, x_after)
    np.testing.assert_allclose(lam, [[0.0, 1.0, 0.0]], atol=1e-9)          # 0.5 projected onto [1, 2]
    lam = vertex_weights(state, lambda x, u, d: propagate(x, u, d, (0, 2)), vertices, x_before, x_after)
    np.testing.assert_array_equal(lam, [[0.0, 1.0, 0.0]])
    lam = vertex_weights(state, lambda x, u, d: propagate(x, u, d, (0, 1, 2)), vertices, x_before, x_after)
    assert np.isnan(lam).all()


def test_box_detection_and_multilinear_weights():
    lo, hi = np.array([-0.3, -0.2]), np.array([0.4, 0.2])
    corners = DisturbanceSet.box(lo, hi).vertices
    box = box_of(corners)
    np.testing.assert_array_equal(box[0], lo)
    np.testing.assert_array_equal(box[1], hi)
    assert box_of(corners[::-1]) is None                     # another order is not the box's
    assert box_of(np.vstack([corners[:3], [[0.0, 0.0]]])) is None
    assert box_of(np.array([[0.0], [0.0]])) is None           # a degenerate interval
    w = multilinear_weights(corners, box)
    np.testing.assert_allclose(w, np.eye(4), atol=1e-15)
    rng = np.random.default_rng(1)
    d = lo + (hi - lo) * rng.random((20, 2))
    w = multilinear_weights(d, box)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    np.testing.assert_allclose(w @ corners, d, atol=1e-14)


def test_weights_on_a_floating_base_impact_recover_the_disturbance():
    """Solo12's landing impact (the contact impulse, then d scaling the base's v_z and v_x): from a pre-impact
    state off the plan and a d inside D, the weights' d is that d (the reset is affine in d at a fixed x⁻)."""
    from rh_ddp.config import load_config

    config = load_config("examples/solo12_landing.toml")
    problem = config.problem
    seg = problem.uncertain_resets[0]
    vertices = seg.node.disturbances.vertices
    rng = np.random.default_rng(0)
    nq = problem.nx - problem.ndx // 2
    x = np.tile(problem.x0, (6, 1))
    x[:, nq:] += 0.3 * rng.normal(size=(6, problem.ndx // 2))   # off-nominal velocities
    x[:, 7:nq] += 0.05 * rng.normal(size=(6, nq - 7))          # joints off the plan (the feet off their anchors)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    d = lo + (hi - lo) * rng.random((6, vertices.shape[1]))
    x_after = seg.node.propagate(x, None, d)
    for given in (None, VertexBlend(vertices)):  # the multilinear weights of its d, the blend built there or given
        lam = vertex_weights(problem.state, seg.node.propagate, vertices, x, x_after, given)
        np.testing.assert_allclose(lam @ vertices, d, atol=1e-6)


def _tree_result(problem, policy="adaptive"):
    hs = solve(problem.nominal())
    return solve(problem, warm_start=hs, options=SolverOptions(robust_model="epigraph", policy=policy))


@pytest.mark.slow
def test_at_every_vertex_the_adaptive_policy_is_the_leafs_own_law():
    problem = _pendulum()
    result = _tree_result(problem)
    assert result.policy_kind == "adaptive"
    adaptive = result.adaptive_policy
    leaves = problem.scenario_vertices()
    blended = evaluate(problem, adaptive, leaves)
    own = [evaluate(problem, adaptive.leaf_policy(i), leaves[i:i + 1]).costs[0] for i in range(len(leaves))]
    np.testing.assert_allclose(blended.costs, own, rtol=1e-10)
    np.testing.assert_allclose(result.vertex_costs, blended.costs, rtol=1e-12)
    assert result.worst_cost == pytest.approx(blended.costs.max(), rel=1e-12)
    # before the first uncertain reset every leaf shares its controls
    m = problem.uncertain_resets[0].lo
    np.testing.assert_array_equal(blended.us[:, :m], np.repeat(blended.us[:1, :m], len(leaves), axis=0))


def test_the_closed_loop_rollout_equals_an_independent_loop():
    """One uncertain reset of a scalar d: λ = (d − d_0)/(d_1 − d_0) known in closed form, and the control the law
    of the blended references and gains; written here without rh_ddp's rollout."""
    problem = double_integrator_problem((0.3, -0.8))
    seg = problem.uncertain_resets[0]
    n, m = problem.horizon, seg.lo
    # references and gains of two leaves that differ after the reset (a solved DI's gains would not: LQ gains do not
    # depend on d, and then a blend of the laws and the law of the blends agree)
    rng = np.random.default_rng(7)
    xs, us, Ks = rng.normal(size=(2, n + 1, 2)), 0.1 * rng.normal(size=(2, n, 1)), 0.05 * rng.normal(size=(2, n, 1, 2))
    xs[1, :m + 1], us[1, :m], Ks[1, :m] = xs[0, :m + 1], us[0, :m], Ks[0, :m]
    adaptive = ImpactAdaptivePolicy(xs, us, Ks, [m], [seg.node.disturbances.vertices])
    (d0,), (d1,) = adaptive.vertex_sets[0]
    for d in (-0.37, 0.05, 0.21, 0.5):
        x = problem.x0.copy()
        xs, us = [x], []
        lam = None
        for k in range(problem.horizon):
            node = problem.nodes[k]
            if not node.has_control:
                x = node.propagate(x[None], None, np.array([[d]]))[0]
                lam = np.array([(d1 - d) / (d1 - d0), (d - d0) / (d1 - d0)])
                us.append(np.zeros(problem.nu))
            else:
                if lam is None:
                    u = adaptive.us[0, k] + adaptive.Ks[0, k] @ (x - adaptive.xs[0, k])
                else:  # the blend of the two vertices' references and gains
                    x_ref = lam[0] * adaptive.xs[0, k] + lam[1] * adaptive.xs[1, k]
                    u_ref = lam[0] * adaptive.us[0, k] + lam[1] * adaptive.us[1, k]
                    u = u_ref + (lam[0] * adaptive.Ks[0, k] + lam[1] * adaptive.Ks[1, k]) @ (x - x_ref)
                us.append(u)
                x = node.propagate(x[None], u[None], None)[0]
            xs.append(x)
        X, U = simulate(problem, adaptive, np.array([[d]]))
        np.testing.assert_allclose(X[0], np.array(xs), atol=1e-10)
        np.testing.assert_allclose(U[0], np.array(us), atol=1e-10)
        assert seg.lo < problem.horizon


def test_the_double_integrator_keeps_one_trajectory_under_auto_and_its_numbers():
    """A linear-quadratic reset: one trajectory with gains reproduces the tree, so "auto" keeps it (and the
    exact minimax), and says so."""
    problem = double_integrator_problem()
    auto = _tree_result(problem, "auto")
    trajectory = _tree_result(problem, "trajectory")
    assert auto.policy_kind == "trajectory" and auto.adaptive_policy is None
    assert auto.worst_cost == trajectory.worst_cost
    assert "one trajectory with gains is enough (policy 'auto'" in auto.message
    adaptive = _tree_result(problem, "adaptive")
    ds = problem.disturbance_set.grid(21)
    np.testing.assert_allclose(evaluate(problem, adaptive.policy, ds).costs,
                               evaluate(problem, trajectory.policy, ds).costs, rtol=1e-6)


@pytest.mark.slow
def test_a_plan_chooses_the_adaptive_policy_where_one_trajectory_does_worse(tmp_path):
    """Bolt's step (the zoo's): one trajectory with gains cannot follow the tree (20.35 on the checks), so the
    plan's default policy "auto" returns the adaptive one, says so, evaluates it over the grid (interior points
    included) without a fall, and stores it: ``show`` rolls the stored policy out to the same costs.

    Slow (marked slow, run in CI): a whole plan of Bolt's step (both solves, the tree, the verification), then show
    from the stored file."""
    import json

    from rh_ddp.cli import main
    from rh_ddp.plan import load_plan_results

    out = tmp_path / "bolt.npz"
    # the zoo's config without scenario refinement (a refined tree can make one trajectory enough: what is checked
    # here is the choice on the vertices' tree); written, but not converged: Bolt's step pulls on the ground (its
    # contact forces are measured, not held), and a plan that breaks a limit in force exits 3
    cfg = tmp_path / "bolt_step.toml"
    cfg.write_text(Path("examples/zoo/bolt_step.toml").read_text().replace("[evaluation]\n",
                                                                           "[evaluation]\nrefine_rounds = 0\n"))
    assert main(["plan", str(cfg), "--out", str(out), "--json"]) == 3
    results, metadata = load_plan_results(out)
    report = metadata["report"]
    rh = report["results"]["rh-ddp"]
    assert rh["policy"] == "adaptive" and report["results"]["hs-ddp"].get("policy", "trajectory") == "trajectory"
    assert "the policy adapts to the impact (policy 'auto'" in rh["message"]
    assert rh["falls"] == 0
    assert rh["worst_cost"] < report["results"]["hs-ddp"]["worst_cost"]
    assert results["rh-ddp"].policy_kind == "adaptive"
    # the grid's worst case is the stored policy's, rolled out again from the file
    from rh_ddp.config import load_config

    problem = load_config("examples/zoo/bolt_step.toml").problem
    ds = np.array(report["grid"]["d"])
    again = evaluate(problem, results["rh-ddp"].policy, ds)
    assert again.worst_cost == pytest.approx(rh["worst_cost"], rel=1e-12)
    # the worst vertex's own law alone (what a warm start from this result follows) does worse off its vertex
    one = evaluate(problem, results["rh-ddp"].trajectory_policy, ds)
    assert one.worst_cost > again.worst_cost


def test_an_adaptive_result_survives_its_file_and_refuses_damage(tmp_path):
    problem = _pendulum()
    result = _tree_result(problem)
    path = save_result(tmp_path / "r.npz", result)
    loaded, _ = load_result(path)
    assert loaded.policy_kind == "adaptive"
    for name in ("xs", "us", "Ks"):
        np.testing.assert_array_equal(getattr(loaded.adaptive_policy, name), getattr(result.adaptive_policy, name))
    assert loaded.adaptive_policy.reset_steps == result.adaptive_policy.reset_steps
    ds = problem.disturbance_set.grid(3)
    np.testing.assert_array_equal(evaluate(problem, loaded.policy, ds).costs,
                                  evaluate(problem, result.policy, ds).costs)
    arrays = result_arrays(result)
    arrays["adaptive_us"] = arrays["adaptive_us"][:, :-1]
    with pytest.raises(ResultFileError, match="adaptive_us"):
        result_from_arrays(arrays)
    arrays = result_arrays(result)
    arrays["adaptive_reset_steps"] = np.array([5, 3])
    with pytest.raises(ResultFileError, match="adaptive_reset_steps"):
        result_from_arrays(arrays)
    arrays = result_arrays(result)
    arrays["adaptive_Ks"] = arrays["adaptive_Ks"].copy()
    arrays["adaptive_Ks"][0, 0, 0, 0] = np.nan
    with pytest.raises(ResultFileError, match="adaptive_Ks"):
        result_from_arrays(arrays)


def test_an_adaptive_result_with_a_nominal_weight_survives_its_file(tmp_path):
    """A nominal weight adds d = 0 to each uncertain reset's set, so the adaptive policy holds more leaves than the
    result's vertices (the vertex combinations the worst case is over: 9 against 4 on the two-reset pendulum). The
    file loads (it was refused: "vertices are not the 9 combinations"), the loaded policy rolls out to the same
    costs, and the result's own law is its worst vertex's leaf."""
    problem = _pendulum()
    hs = solve(problem.nominal())
    result = solve(problem, warm_start=hs, options=SolverOptions(policy="adaptive", nominal_weight=0.1))
    adaptive = result.adaptive_policy
    assert len(result.vertices) == 4 and [len(v) for v in adaptive.vertex_sets] == [3, 3]
    loaded, _ = load_result(save_result(tmp_path / "r.npz", result))
    assert loaded.policy_kind == "adaptive"
    ds = problem.disturbance_set.grid(3)
    np.testing.assert_array_equal(evaluate(problem, loaded.policy, ds).costs, evaluate(problem, result.policy, ds).costs)
    leaf = adaptive.leaf_of(result.worst_d)
    np.testing.assert_array_equal(result.trajectory_policy.Ks, adaptive.Ks[leaf])
    arrays = result_arrays(result)
    arrays["vertices"] = arrays["vertices"] * 2.0  # a vertex no leaf of the policy holds
    with pytest.raises(ResultFileError, match="none of the 9 combinations"):
        result_from_arrays(arrays)


def _planned_then_uncertain_problem(n=30):
    """The box-reset double integrator with a reset before it planned as it comes: its box of zero width is one
    scenario, so the tree has the four leaves of the second reset, and every scenario has four components."""
    E = np.array([[0.05, 0.0], [1.0, 0.5]])
    return HybridProblem.from_schedule(
        np.array([-1.0, 0.4]), LinearDynamics([[1.0, 0.05], [0.0, 1.0]], [[0.0], [0.05]]),
        QuadraticRunningCost(np.diag([1.0, 0.1]), [[0.1]]), QuadraticTerminalCost(np.diag([40.0, 10.0])), n,
        [ResetEvent(5, AffineReset(np.eye(2), E), DisturbanceSet.box([0.0, 0.0], [0.0, 0.0])),
         ResetEvent(12, AffineReset(np.eye(2), E), DisturbanceSet.box([-0.3, -0.2], [0.4, 0.2]))])


def test_a_reset_planned_as_it_comes_is_a_level_of_one_branch_and_survives_the_file(tmp_path):
    """The adaptive policy holds every reset that reads a disturbance, the planned one with its single vertex
    (its weight is always 1), so its leaves are the result's vertices, component by component, and the file loads
    (it refused: two components against four)."""
    problem = _planned_then_uncertain_problem()
    assert len(problem.uncertain_resets) == 1 and len(problem.disturbed_resets) == 2 and problem.nd == 4
    result = _tree_result(problem)
    adaptive = result.adaptive_policy
    assert adaptive.reset_steps == (5, 12) and [len(v) for v in adaptive.vertex_sets] == [1, 4]
    leaves = problem.scenario_vertices()
    blended = evaluate(problem, adaptive, leaves)
    own = [evaluate(problem, adaptive.leaf_policy(i), leaves[i:i + 1]).costs[0] for i in range(len(leaves))]
    np.testing.assert_allclose(blended.costs, own, rtol=1e-10)
    loaded, _ = load_result(save_result(tmp_path / "r.npz", result))
    assert loaded.adaptive_policy.reset_steps == (5, 12)
    ds = problem.disturbance_set.grid(3)
    assert ds.shape == (9, 4)
    np.testing.assert_array_equal(evaluate(problem, loaded.policy, ds).costs, evaluate(problem, result.policy, ds).costs)


def test_a_warm_start_from_an_adaptive_result_is_its_worst_vertex_law():
    problem = _pendulum()
    result = _tree_result(problem)
    again = solve(problem.nominal(), warm_start=result)
    assert math.isfinite(again.worst_cost)
    np.testing.assert_array_equal(result.trajectory_policy.Ks,
                                  result.adaptive_policy.Ks[result.worst_vertex])


def test_policy_options_are_checked():
    with pytest.raises(OptionError, match="policy must be one of"):
        SolverOptions(policy="blend")
    problem = double_integrator_problem()
    with pytest.raises(OptionError, match="epigraph"):
        solve(problem, options=SolverOptions(policy="adaptive", robust_model="lse"))
    # without an uncertain reset there is nothing to adapt to: the option is harmless
    assert solve(problem.nominal(), options=SolverOptions(policy="adaptive")).policy_kind == "trajectory"


def test_a_bad_adaptive_policy_is_one_sentence():
    from rh_ddp.errors import ShapeError

    with pytest.raises(ShapeError, match="do not fit"):
        ImpactAdaptivePolicy(np.zeros((3, 11, 2)), np.zeros((3, 10, 1)), np.zeros((3, 10, 1, 2)), [4],
                             [np.array([[0.0], [1.0]])])
    # each array of the wrong rank alone (one trajectory's arrays where one a leaf is wanted)
    xs, us, Ks = np.zeros((2, 11, 2)), np.zeros((2, 10, 1)), np.zeros((2, 10, 1, 2))
    for bad in ((xs[0], us, Ks), (xs, us[0], Ks), (xs, us, Ks[0])):
        with pytest.raises(ShapeError, match=r"needs xs \(L, n\+1, nx\)"):
            ImpactAdaptivePolicy(*bad, [4], [np.array([[0.0], [1.0]])])
    ImpactAdaptivePolicy(xs, us, Ks, [4], [np.array([[0.0], [1.0]])])  # and these fit


def test_rollout_costs_of_the_adaptive_policy_are_its_trajectory_costs():
    problem = _pendulum()
    result = _tree_result(problem)
    ds = problem.disturbance_set.grid(3)
    X, U = simulate(problem, result.policy, ds)
    np.testing.assert_array_equal(trajectory_costs(problem, X, U), evaluate(problem, result.policy, ds).costs)


def test_each_leaf_is_found_by_its_scenario_and_warm_starts_its_bound():
    from rh_ddp import vertex_optimal_costs

    problem = _pendulum()
    result = _tree_result(problem)
    adaptive = result.adaptive_policy
    leaves = problem.scenario_vertices()
    assert [adaptive.leaf_of(d) for d in leaves] == list(range(len(leaves)))
    assert adaptive.leaf_of(np.zeros(leaves.shape[1])) is None        # d = 0 is no leaf
    assert adaptive.leaf_of(leaves[0][:1]) is None                    # a scenario of another problem
    # the bound from the adaptive result: each leaf from its own law, never above the tree's leaf costs
    bound = vertex_optimal_costs(problem, [result])
    assert np.all(bound <= result.vertex_costs * (1 + 1e-9))
    # the same numbers as a solve of each leaf from its own law, bit for bit
    for i in range(len(leaves)):
        assert bound[i] == vertex_optimal_costs(problem, [adaptive.leaf_policy(i)])[i]


def test_a_config_names_a_bad_policy_in_one_sentence():
    from pathlib import Path

    from rh_ddp.config import ConfigError, parse_config

    text = Path("examples/zoo/bolt_step.toml").read_text().replace("[evaluation]", '[solver.rh]\npolicy = "blend"\n\n[evaluation]')
    with pytest.raises(ConfigError, match=r"\[solver.rh\] policy must be one of auto, trajectory, adaptive"):
        parse_config(text, base_dir=Path("examples/zoo"))


def test_a_box_with_points_inside_is_blended_by_its_triangulation_locally_and_exactly():
    """A box's corners with points inside (the refinement's scenarios, a nominal weight's d = 0) have many convex
    combinations for one d; rh_ddp.vertex_blend.VertexBlend takes the barycentric ones of d's simplex of
    the Delaunay triangulation: e_i at each point, d reproduced, a d on an edge of D weighed by that edge's two
    corners alone (the least-norm weights put some on the far corners and the centre), continuous; on a line, the
    interval's two ends."""
    V = np.array([[-0.3, -0.3], [-0.3, 0.3], [0.3, -0.3], [0.3, 0.3], [0.0, 0.0], [-0.3, -0.225]])
    rng = np.random.default_rng(3)
    d = np.vstack([V, rng.uniform(-0.3, 0.3, (40, 2)), [[-0.3, 0.1], [0.3, 0.05], [0.2, -0.3]]])
    blend = VertexBlend(V)
    assert not blend.unique and blend.box is None
    w = blend.weights(d, np.full((len(d), len(V)), np.nan))
    assert np.all(w >= 0) and np.allclose(w.sum(axis=1), 1.0)
    np.testing.assert_allclose(w[:len(V)], np.eye(len(V)), atol=1e-12)
    np.testing.assert_allclose(w @ V, d, atol=1e-12)
    on_edge = {(-0.3, 0.1): {1, 5}, (0.3, 0.05): {2, 3}, (0.2, -0.3): {0, 2}}  # the corners (and point) on that edge
    for row, (point, ends) in zip(w[-3:], on_edge.items()):
        assert set(np.flatnonzero(row > 1e-12)) <= ends, (point, row)
    inside = slice(len(V), len(V) + 40)
    near = blend.weights(d[inside] + 1e-9, np.zeros((40, len(V))))
    assert np.abs(near - w[inside]).max() < 1e-6  # continuous inside
    line = np.array([[0.0, 0.1], [0.0, -0.2], [0.0, 0.3], [0.0, 0.0]])
    assert affine_rank(line) == 1
    np.testing.assert_allclose(VertexBlend(line).weights(np.array([[0.0, 0.05], [0.0, -0.1]]), np.zeros((2, 4))),
                               [[0.5, 0, 0, 0.5], [0, 0.5, 0, 0.5]], atol=1e-12)


def test_the_measured_impact_on_an_edge_of_a_box_with_its_centre_blends_that_edges_corners_alone():
    """vertex_weights with the box's corners and its centre (a nominal weight's leaf): the measured post-impact state
    of a d on an edge is explained by that edge's two corners (it was spread over the far corners and the centre
    by the least-norm weights); at the centre, the centre's own law."""
    corners = DisturbanceSet.box([-0.3, -0.3], [0.3, 0.3]).vertices
    vertices = np.vstack([corners, [[0.0, 0.0]]])
    state = EuclideanState(2)
    x_before = np.zeros((3, 2))
    d = np.array([[-0.3, 0.1], [0.0, 0.0], [0.15, 0.3]])
    lam = vertex_weights(state, lambda x, u, dd: x + dd, vertices, x_before, x_before + d)
    np.testing.assert_allclose(lam @ vertices, d, atol=1e-9)
    assert set(np.flatnonzero(lam[0] > 1e-9)) == {0, 1}     # (-0.3, ±0.3)
    np.testing.assert_allclose(lam[1], np.eye(5)[4], atol=1e-9)
    assert set(np.flatnonzero(lam[2] > 1e-9)) == {1, 3}     # (±0.3, 0.3)


def test_a_stored_adaptive_policy_fits_its_config_with_the_points_it_added_inside_d():
    """rh_ddp.io.check_matches_problem (rh-ddp show, simulate): each vertex set of a stored adaptive policy holds
    the config's vertices, and may hold points inside their box that the plan added (a refinement's scenario, a
    nominal weight's d = 0: show refused a refined Solo12 landing); a set missing a vertex, or with a point outside
    the box, does not belong to the config."""
    from rh_ddp.io import check_matches_problem
    problem = _pendulum()
    hs = solve(problem.nominal())
    result = solve(problem, warm_start=hs, options=SolverOptions(policy="adaptive", nominal_weight=0.1))
    assert [len(v) for v in result.adaptive_policy.vertex_sets] == [3, 3]   # each reset's 2 vertices and d = 0
    check_matches_problem("r.npz", "rh-ddp", "", result, problem)
    sets = result.adaptive_policy.vertex_sets
    for damaged in ([sets[0][1:], sets[1]], [sets[0] * np.array([[1.0], [1.0], [0.0]]) + np.array([[0.0], [0.0], [9.0]]),
                                             sets[1]]):
        result.adaptive_policy.vertex_sets = damaged
        with pytest.raises(ResultFileError, match="adaptive_vertices_0 .* does not hold the vertex set"):
            check_matches_problem("r.npz", "rh-ddp", "", result, problem)


def test_a_policy_triangulates_each_vertex_set_once_not_at_every_reset(monkeypatch):
    """The blend depends on the vertex set alone: an adaptive policy builds it when it is made, and its rollouts'
    resets only ask it for weights (a Delaunay triangulation at every reset of every rollout batch was the hot
    path's waste). A set that is a simplex keeps the nearest convex combination, which is unique there."""
    import types

    import scipy.spatial

    built = []
    real = scipy.spatial.Delaunay
    monkeypatch.setattr(scipy.spatial, "Delaunay", lambda *a, **k: built.append(1) or real(*a, **k))
    corners = DisturbanceSet.box([-0.3, -0.3], [0.3, 0.3]).vertices
    vertices = np.vstack([corners, [[0.0, 0.0]]])
    n, L = 3, 5
    policy = ImpactAdaptivePolicy(np.zeros((L, n + 1, 2)), np.zeros((L, n, 1)), np.zeros((L, n, 1, 2)), [1],
                                  [vertices])
    assert len(built) == 1
    seg = types.SimpleNamespace(lo=1, node=types.SimpleNamespace(propagate=lambda x, u, dd: x + dd))
    d = np.array([[-0.3, 0.1], [0.1, 0.2]])
    for _ in range(3):
        lam = policy.after_reset(EuclideanState(2), seg, np.zeros((2, 2)), d, np.ones((2, 1)))
        np.testing.assert_allclose(lam @ vertices, d, atol=1e-9)
    assert len(built) == 1
    triangle = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    blend = VertexBlend(triangle)
    assert blend.unique and blend.box is None
    given = np.array([[0.2, 0.3, 0.5]])
    np.testing.assert_array_equal(blend.weights(given @ triangle, given), given)
