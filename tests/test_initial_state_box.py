"""The initial-state box (rh_ddp/initial_state_box.py): the robust solve's worst case over (the box's starts) × (the
tree's leaves), every start under the same laws, checked against an independent minimax on the double integrator;
the compiled rollout against the generic one from per-row starts; the refusals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize

from rh_ddp.double_integrator import double_integrator_problem
from rh_ddp.errors import OptionError, ProblemDefinitionError, RhDdpError
from rh_ddp.initial_state_box import InitialStateBox
from rh_ddp.rollout import LinearQuadraticRollout, Policy, simulate, trajectory_costs
from rh_ddp.solver import SolverOptions
from rh_ddp.solvers.entry import solve, warm_policy
from rh_ddp.solvers.epigraph import ScenarioTreeSolver

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
DT, N, M = 0.1, 20, 14
A = np.array([[1.0, DT], [0.0, 1.0]])
B = np.array([[0.0], [DT]])
Q, R, QF = np.diag([0.01, 0.01]), np.array([[2.5]]), np.diag([500.0, 1000.0])
X0 = np.array([-0.4162, -1.2591])
LO, HI = np.array([-0.05, -0.1]), np.array([0.05, 0.1])


def small_problem(box=True):
    p = double_integrator_problem(X0, dt=DT, horizon=N, reset_step=M)
    return p.with_x0_box(InitialStateBox(LO, HI)) if box else p


def lqr_gains():
    """The finite-horizon LQR gains of x' = Ax + Bu, l = x'Qx + u'Ru, l_f = x'Q_f x, the reset (x⁺ = x⁻ + c + E d)
    passing V_xx through: what every branch of the tree's Riccati recursion gives on a linear-quadratic problem."""
    P, K = QF.copy(), np.zeros((N, 1, 2))
    for k in range(N - 1, -1, -1):
        if k == M:
            continue
        K[k] = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ A + A.T @ P @ B @ K[k]
    return K


def tree_rollouts(z, K):
    """Every (start, d) row's states (N+1, 2) and controls (N,) under the tree policy z = (ū before the reset, ū
    after it for d = -0.5, for d = +0.5), u = ū + K (x − x̄) with x̄ the rollout of ū from x0 (δ = 0) under the same
    d: written out from the problem's definition, independently of the package."""
    pre, post = z[:M], z[M:].reshape(2, N - M - 1)
    starts = [np.zeros(2)] + [np.array([a, b]) for a in (LO[0], HI[0]) for b in (LO[1], HI[1])]
    out = []
    for j, d in enumerate((-0.5, 0.5)):
        ubar = np.concatenate([pre, [0.0], post[j]])
        xbar = [X0.copy()]
        for k in range(N):
            x = xbar[-1]
            xbar.append(x + np.array([0.0, 0.5 + d]) if k == M else A @ x + B[:, 0] * ubar[k])
        for delta in starts:
            xs, us = [X0 + delta], np.zeros(N)
            for k in range(N):
                x = xs[-1]
                if k == M:
                    xs.append(x + np.array([0.0, 0.5 + d]))
                    continue
                us[k] = ubar[k] + K[k, 0] @ (x - xbar[k])
                xs.append(A @ x + B[:, 0] * us[k])
            out.append((np.array(xs), us))
    return out


def row_quadratics(K, nz):
    """Each row's cost as z'H z + g'z + c: the rollouts are affine in z (read off at z = 0 and z = e_j)."""
    base = tree_rollouts(np.zeros(nz), K)
    cols = [tree_rollouts(np.eye(nz)[j], K) for j in range(nz)]
    out = []
    for i, (x0s, u0s) in enumerate(base):
        Fx = np.stack([cols[j][i][0] - x0s for j in range(nz)], axis=-1)   # (N+1, 2, nz)
        Fu = np.stack([cols[j][i][1] - u0s for j in range(nz)], axis=-1)   # (N, nz)
        W = [Q if k != M else np.zeros((2, 2)) for k in range(N)] + [QF]
        r = np.array([R[0, 0] if k != M else 0.0 for k in range(N)])
        H = sum(Fx[k].T @ W[k] @ Fx[k] for k in range(N + 1)) + (Fu.T * r) @ Fu
        g = 2 * sum(Fx[k].T @ W[k] @ x0s[k] for k in range(N + 1)) + 2 * (Fu.T * r) @ u0s
        c = sum(x0s[k] @ W[k] @ x0s[k] for k in range(N + 1)) + r @ (u0s * u0s)
        out.append((H, g, c))
    return out


def minimax_reference():
    """min over the tree's feed-forwards z of the max over its rows of the convex quadratics J_i(z), by its dual
    max over the simplex of min_z Σ λ_i J_i(z) = c̄ − ¼ ḡ'H̄⁻¹ḡ (strong duality), SLSQP on the 10 weights; the primal
    z*(λ*) must reach the same value."""
    K = lqr_gains()
    nz = M + 2 * (N - M - 1)
    quads = row_quadratics(K, nz)
    H, g, c = (np.array([q[i] for q in quads]) for i in range(3))

    def dual(lam):
        Hb, gb = np.tensordot(lam, H, 1), lam @ g
        return lam @ c - 0.25 * gb @ np.linalg.solve(Hb, gb)

    n = len(quads)
    res = minimize(lambda lam: -dual(lam), np.full(n, 1.0 / n), method="SLSQP", bounds=[(0, 1)] * n,
                   constraints=[{"type": "eq", "fun": lambda lam: lam.sum() - 1.0}],
                   options={"ftol": 1e-15, "maxiter": 1000})
    lam = res.x
    z = -0.5 * np.linalg.solve(np.tensordot(lam, H, 1), lam @ g)
    primal = max(z @ H[i] @ z + g[i] @ z + c[i] for i in range(n))
    assert -res.fun <= primal <= -res.fun * (1 + 1e-7)
    return -res.fun, primal


def test_robust_worst_case_over_starts_and_leaves_matches_an_independent_minimax():
    p = small_problem()
    opts = SolverOptions(tol=1e-12, max_iter=300, policy="trajectory")
    warm, _ = warm_policy(p, None)
    solver = ScenarioTreeSolver(p, opts)
    solver.solve(warm)
    lower, upper = minimax_reference()  # the optimum lies between the dual's value and the primal's
    assert solver.copies == 5 and solver.tree.num_leaves == 10
    print(solver.tree_worst_cost, lower, upper)
    assert lower * (1 - 1e-9) <= solver.tree_worst_cost <= upper * (1 + 1e-9)
    reference = lower
    # the box is seen: without it the worst case over the leaves alone is lower
    plain = ScenarioTreeSolver(small_problem(box=False), opts)
    plain.solve(warm_policy(small_problem(box=False), None)[0])
    assert plain.tree_worst_cost < reference - 1e-3


def test_result_reports_each_row_start_and_its_closed_loop_cost():
    p = small_problem()
    result = solve(p, options=SolverOptions(tol=1e-10, max_iter=200))
    assert result.vertex_x0_deltas.shape == (10, 2)
    assert len(result.vertices) == 10
    starts = p.start_states(result.vertex_x0_deltas)
    X, U = simulate(p, result.policy, result.vertices, starts=starts)
    assert np.allclose(trajectory_costs(p, X, U), result.vertex_costs, rtol=1e-10)
    assert result.worst_cost == pytest.approx(result.vertex_costs.max())


def test_compiled_rollout_from_per_row_starts_matches_the_generic_one():
    p = small_problem()
    rng = np.random.default_rng(1)
    policy = Policy(rng.standard_normal((N + 1, 2)), rng.standard_normal((N, 1)), rng.standard_normal((N, 1, 2)))
    ds = np.array([[-0.5], [0.5], [0.1]])
    starts = p.start_states(rng.uniform(LO, HI, (3, 2)))
    fast = LinearQuadraticRollout.for_problem(p)
    X, U, costs = fast(policy, ds, None, 0.0, np.ascontiguousarray(starts))
    Xg, Ug = simulate(p, policy, ds, starts=starts)
    assert np.allclose(X, Xg, atol=1e-12) and np.allclose(U, Ug, atol=1e-12)
    assert np.allclose(costs, trajectory_costs(p, Xg, Ug), rtol=1e-12)


def test_no_box_and_a_zero_width_box_leave_the_problem_unchanged():
    p = small_problem(box=False)
    assert p.x0_box is None
    assert p.with_x0_box(InitialStateBox(np.zeros(2), np.zeros(2))).x0_box is None
    assert small_problem().nominal().x0_box is None          # HS-DDP plans x0 as given
    assert small_problem().with_fixed_disturbance([0.5]).x0_box is not None


def test_log_sum_exp_model_refuses_a_box():
    with pytest.raises(OptionError, match="epigraph"):
        solve(small_problem(), options=SolverOptions(robust_model="lse", max_iter=2))


@pytest.mark.parametrize("lower, upper, match", [
    ([0.1, 0.0], [0.2, 0.1], "contain"), ([-0.1], [0.1, 0.2], "equal length"), ([np.nan, 0], [0, 0], "NaN|finite")])
def test_bad_boxes_are_refused(lower, upper, match):
    with pytest.raises(RhDdpError, match=match):
        InitialStateBox(lower, upper)


def test_a_box_of_the_wrong_size_is_refused():
    with pytest.raises(ProblemDefinitionError, match="ndx = 2"):
        small_problem(box=False).with_x0_box(InitialStateBox([-0.1], [0.1]))


def feed_forward_gradients_match_central_differences(problem, warm, h: float, rtol: float):
    """The backward pass's M (rows × rows) against central differences: along row q's feed-forward step κ^(q) (with
    the pass's gains), the derivative of row r's closed-loop cost (its merit, with the constraints' terms on δ = 0
    rows) is g_r'κ^(q) = −M_rq, every row from its own start under the same laws. The iterate is rolled out with the
    gains the pass returns (they depend on the δ = 0 rows alone, which a change of gains leaves as they are), so the
    derivatives are taken where the costs are."""
    solver = ScenarioTreeSolver(problem, SolverOptions())
    L = solver.tree.num_leaves
    it = solver.rollout([warm.xs] * L, [warm.us] * L, np.repeat(warm.Ks[None], L, axis=0))
    gains = solver.backward_pass(it)[0]
    for _ in range(6):  # (control bounds: which components Box-DDP clamps depends on every row's gradient)
        it = solver.rollout(it.X, it.U, gains)
        Ks, kap, M = solver.backward_pass(it)
        if np.array_equal(Ks, gains):
            break
        gains = Ks
    assert np.array_equal(Ks, gains)
    assert np.abs(M).max() > 0
    for q in range(L):
        step = solver.step_of(kap, np.eye(L)[q])  # κ^(q) on q's branches, zero on the others
        up = solver.rollout(it.X, it.U, Ks, step, h).costs
        down = solver.rollout(it.X, it.U, Ks, step, -h).costs
        assert np.allclose((up - down) / (2 * h), -M[:, q], rtol=rtol, atol=rtol * np.abs(M).max())


def test_every_start_rows_gradient_matches_central_differences_on_the_double_integrator():
    p = small_problem()
    feed_forward_gradients_match_central_differences(p, warm_policy(p, np.full((N, 1), 0.3))[0], 1e-3, 1e-7)


def test_a_start_whose_control_is_clamped_has_no_gradient_there():
    """Control bounds the starts' rows reach and their reference rows do not: the clamped controls move with
    neither the step nor the feedback, which the gradients must know."""
    p = double_integrator_problem(X0, dt=DT, horizon=N, reset_step=M, u_max=0.32).with_x0_box(
        InitialStateBox(LO, HI))
    warm = warm_policy(p, np.full((N, 1), 0.3))[0]
    solver = ScenarioTreeSolver(p)
    L = solver.tree.num_leaves
    it = solver.rollout([warm.xs] * L, [warm.us] * L, np.repeat(warm.Ks[None], L, axis=0))
    it = solver.rollout(it.X, it.U, solver.backward_pass(it)[0])
    clamped = np.abs(it.U) == 0.32
    assert clamped.any() and not clamped[solver.ref_rows].any()
    feed_forward_gradients_match_central_differences(p, warm, 1e-6, 1e-6)


def test_every_start_rows_gradient_matches_central_differences_on_the_manifold():
    """A floating base (Solo12's landing, shortened): the starts x0 ⊕ δ by pin.integrate, the Jacobians per start."""
    from rh_ddp.config import parse_config

    text = (EXAMPLES / "solo12_landing.toml").read_text().replace("horizon = 72", "horizon = 16").replace(
        "lift_to_touchdown = true", "lift_to_touchdown = true\nuncertainty = { base_position = [0.0, 0.0, 0.004], "
        "base_angular_velocity = [0.0, 0.05, 0.0] }")
    config = parse_config(text, base_dir=EXAMPLES)
    p = config.problem
    assert len(p.x0_box.free) == 2
    warm = warm_policy(p, config.warm_start(p))[0]
    feed_forward_gradients_match_central_differences(p, warm, 1e-5, 1e-5)


def test_verification_searches_the_product_of_d_and_the_box_and_refinement_adds_a_start():
    from rh_ddp.verify import refinement_point, verify, with_scenario

    p = small_problem()
    plain = small_problem(box=False)
    result = solve(plain, options=SolverOptions(tol=1e-10, max_iter=200))  # planned without the box
    grid = p.disturbance_set.grid(5)
    found = verify(p, result.policy, [], grid)
    assert found.deltas.shape == (found.points_tried, 2)
    assert found.points_tried > 5 * 5  # the grid at δ = 0 and at each of the 4 vertices, then edges, interior, ascent
    assert np.all(found.deltas >= LO - 1e-15) and np.all(found.deltas <= HI + 1e-15)
    worst = found.worst_cost()
    at_zero = verify(plain, result.policy, [], grid).worst_cost()["cost"]
    assert worst["cost"] > at_zero * 1.01 and np.any(np.array(worst["x0_delta"]) != 0)
    # the cost is convex in (d, δ) for a linear policy: its worst is at a corner of the product
    assert np.all(np.isin(np.round(worst["x0_delta"], 12), np.round(np.concatenate([LO, HI]), 12)))
    point = refinement_point(found, at_zero)  # above the plan's own worst case: the worst point, d then δ
    assert np.array_equal(point, np.concatenate([worst["d"], worst["x0_delta"]]))
    assert with_scenario(p, point) is None        # a vertex of D and of the box: a scenario already
    refined = with_scenario(p, np.array([0.5, 0.01, 0.0]))  # δ inside the box: a start of its own
    assert np.allclose(refined.x0_box.starts()[-1], [0.01, 0.0]) and len(refined.x0_box.starts()) == 6
    assert ScenarioTreeSolver(refined).copies == 6


def test_result_file_keeps_each_rows_start_and_is_checked_against_the_box(tmp_path):
    from rh_ddp.outputs import ResultFileError
    from rh_ddp.io import check_matches_problem, load_result, save_result

    p = small_problem()
    result = solve(p, options=SolverOptions(tol=1e-8, max_iter=50))
    path = save_result(tmp_path / "box.npz", result)
    loaded, _ = load_result(path)
    assert np.array_equal(loaded.vertex_x0_deltas, result.vertex_x0_deltas)
    check_matches_problem(path, "rh-ddp", "", loaded, p)
    with pytest.raises(ResultFileError, match="no initial-state box"):
        check_matches_problem(path, "rh-ddp", "", loaded, small_problem(box=False))
    narrow = small_problem(box=False).with_x0_box(InitialStateBox(LO / 2, HI / 2))
    with pytest.raises(ResultFileError, match="outside"):
        check_matches_problem(path, "rh-ddp", "", loaded, narrow)


def test_config_declares_the_box_by_named_blocks():
    from rh_ddp.config import parse_config
    from rh_ddp.initial_state_box import tangent_names

    text = (EXAMPLES / "solo12_landing.toml").read_text().replace(
        "lift_to_touchdown = true", "lift_to_touchdown = true\nuncertainty = { base_position = [0.0, 0.0, 0.005], "
        "base_linear_velocity = { lower = [0.0, 0.0, -0.05], upper = [0.0, 0.0, 0.02] }, "
        "joints = [0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0] }")
    config = parse_config(text, base_dir=EXAMPLES)
    box = config.problem.x0_box
    names = tangent_names(config.problem.state)
    free = [names[i] for i in box.free]
    assert free == ["base_position[z]", "FL_HAA", "base_linear_velocity[z]"]
    z = names.index("base_linear_velocity[z]")
    assert (box.lower[z], box.upper[z]) == (-0.05, 0.02)
    assert box.upper[names.index("FL_HAA")] == 0.01
    assert config.nominal_problem.x0_box is None  # HS-DDP plans x0 as given
    with pytest.raises(ProblemDefinitionError, match="at most 6"):
        InitialStateBox(-np.ones(7), np.ones(7))
