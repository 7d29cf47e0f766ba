"""Control limits (issue 15): the box QP, Box-DDP in both solvers, clamped rollouts, and the double integrator's
exact references with |u| <= U (tests/box_lq_reference.py, computed without the solver)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import box_lq_reference as exact
import reference_kernels as reference
from rh_ddp import (ControlBounds, SolverOptions, DisturbanceSet, HybridProblem, LinearDynamics, Policy, ProblemDefinitionError,
                    QuadraticRunningCost, QuadraticTerminalCost, ResetEvent, StageNode, AffineReset, evaluate,
                    simulate, solve)
from rh_ddp.double_integrator import DEFAULT_X0, double_integrator_problem
from rh_ddp.kernels import box_qp, dims
from rh_ddp.rollout import LinearQuadraticRollout


# -- the box QP ---------------------------------------------------------------------------------------------------

def _random_box_qp(seed: int, nu: int):
    rng = np.random.default_rng(seed)
    W = rng.normal(size=(nu, nu))
    H = W @ W.T + 0.1 * np.eye(nu)
    g = rng.normal(size=nu) * 3.0
    lo = -rng.uniform(0.05, 1.0, nu)
    hi = rng.uniform(0.05, 1.0, nu)
    lo[rng.random(nu) < 0.2] = -np.inf  # some components bounded on one side only
    hi[rng.random(nu) < 0.2] = np.inf
    return H, g, lo, hi


@pytest.mark.parametrize("nu", [1, 2, 3, 5])
@pytest.mark.parametrize("seed", range(12))
def test_box_qp_finds_the_exact_minimiser_and_its_free_set(seed, nu):
    H, g, lo, hi = _random_box_qp(seed, nu)
    x = np.clip(np.zeros(nu), lo, hi)
    free = np.ones(nu, dtype=np.bool_)
    box_qp(H, g, lo, hi, x, free, np.zeros((nu, nu)), dims(nu))
    want = reference.box_qp_exact(H, g, lo, hi)
    np.testing.assert_allclose(x, want, atol=1e-10)
    grad = H @ x + g
    at_lo, at_hi = x <= lo, x >= hi
    np.testing.assert_array_equal(free, ~((at_lo & (grad > 0)) | (at_hi & (grad < 0))))
    assert np.all(np.abs(grad[free]) < 1e-9)  # KKT: stationary on the free components


def test_box_qp_with_an_inactive_box_is_the_newton_step():
    H, g, _, _ = _random_box_qp(3, 4)
    x = np.zeros(4)
    free = np.ones(4, dtype=np.bool_)
    inf = np.full(4, np.inf)
    box_qp(H, g, -inf, inf, x, free, np.zeros((4, 4)), dims(4))
    np.testing.assert_allclose(x, -np.linalg.solve(H, g), rtol=1e-12)
    assert free.all()


# -- the problem's bounds -----------------------------------------------------------------------------------------

def test_control_bounds_are_checked_in_one_sentence_naming_what_is_wrong():
    with pytest.raises(ProblemDefinitionError, match="component 1 has lower 2 above upper 1"):
        _two_input_problem(ControlBounds([0.0, 2.0], [1.0, 1.0]), robust=False)
    with pytest.raises(ProblemDefinitionError, match=r"lower control bound at steps 0\.\.799 has 2 entries; the "
                                                     r"controls have nu = 1"):
        double_integrator_problem().with_control_bounds(ControlBounds([-1.0, -1.0], [1.0, 1.0]))
    with pytest.raises(ProblemDefinitionError, match="a control limit must be positive, got 0"):
        ControlBounds.symmetric(0.0)
    with pytest.raises(ProblemDefinitionError, match="the lower control bound contains NaN"):
        ControlBounds([np.nan], [1.0])
    with pytest.raises(ProblemDefinitionError, match="control_bounds must be a ControlBounds"):
        StageNode(LinearDynamics(np.eye(2), np.ones((2, 1))), QuadraticRunningCost(np.eye(2), np.eye(1)), (-1, 1))


def test_bounds_stack_over_stage_nodes_and_survive_derived_problems():
    p = double_integrator_problem(u_max=0.5)
    lower, upper = p.u_bounds
    assert lower.shape == upper.shape == (p.horizon, 1)
    assert np.all(upper[np.arange(p.horizon) != p.reset_steps[0]] == 0.5)
    assert upper[p.reset_steps[0]] == np.inf  # a reset node takes no control
    for derived in (p.nominal(), p.with_x0([0.1, 0.2]), p.with_fixed_disturbance([0.3])):
        np.testing.assert_array_equal(derived.u_bounds[1], upper)
    assert p.with_control_bounds(None).u_bounds is None
    assert double_integrator_problem().u_bounds is None


# -- rollouts clamp -----------------------------------------------------------------------------------------------

def test_every_rollout_clamps_its_controls_and_the_compiled_rollout_agrees_with_the_generic_one():
    p = double_integrator_problem(u_max=0.3)
    rng = np.random.default_rng(0)
    n = p.horizon
    policy = Policy(np.tile(p.x0, (n + 1, 1)) + rng.normal(size=(n + 1, 2)), rng.normal(size=(n, 1)),
                    5.0 * rng.normal(size=(n, 1, 2)))
    kappas = rng.normal(size=(n, 1))
    ds = p.disturbance_set.grid(7)
    X, U = simulate(p, policy, ds, kappas, 0.5)
    assert np.max(np.abs(U)) == pytest.approx(0.3, abs=0)  # the bound is reached, never passed
    fast = LinearQuadraticRollout.for_problem(p)
    Xf, Uf, costs = fast(policy, ds, kappas, 0.5)
    np.testing.assert_allclose(Uf, U, rtol=0, atol=1e-12)
    np.testing.assert_allclose(Xf, X, rtol=1e-12, atol=1e-12)


def test_inactive_bounds_give_the_unbounded_solves_bit_for_bit():
    free, boxed = double_integrator_problem(), double_integrator_problem(u_max=100.0)
    for a, b in ((free.nominal(), boxed.nominal()), (free, boxed)):
        ra, rb = solve(a), solve(b)
        np.testing.assert_array_equal(ra.xs, rb.xs)
        np.testing.assert_array_equal(ra.Ks, rb.Ks)
        assert ra.worst_cost == rb.worst_cost and ra.iterations == rb.iterations


# -- Box-DDP against the numpy oracle ----------------------------------------------------------------------------

def _two_input_problem(bounds: ControlBounds, robust: bool) -> HybridProblem:
    """A 3-state, 2-input linear system with a reset: the box QP has more than one component."""
    dt = 0.02
    F = np.eye(3) + dt * np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-0.5, -0.3, -0.2]])
    G = dt * np.array([[0.0, 0.0], [1.0, 0.3], [0.2, 1.0]])
    D = DisturbanceSet.box([-0.3], [0.3]) if robust else DisturbanceSet.nominal(1)
    reset = AffineReset(np.eye(3), [[0.0], [1.0], [0.5]], c=[0.0, 0.4, 0.0])
    return HybridProblem.from_schedule([1.0, -0.5, 0.3], LinearDynamics(F, G),
                                       QuadraticRunningCost(np.diag([1.0, 0.1, 0.1]), np.diag([0.5, 0.2])),
                                       QuadraticTerminalCost(np.diag([50.0, 20.0, 10.0])), 120,
                                       [ResetEvent(70, reset, D)], control_bounds=bounds)


@pytest.mark.parametrize("robust", [False, True])
@pytest.mark.slow
def test_box_ddp_equals_the_oracle_that_enumerates_active_sets(robust):
    p = _two_input_problem(ControlBounds([-0.6, -0.4], [0.5, 0.8]), robust)
    r_np, r_nb = reference.reference_solve(p), solve(p, options=SolverOptions(robust_model="lse"))  # the oracle's
    assert r_nb.status == r_np.status and r_nb.iterations == r_np.iterations
    np.testing.assert_allclose(r_nb.xs, r_np.xs, rtol=1e-9, atol=1e-10)
    assert r_nb.worst_cost == pytest.approx(r_np.worst_cost, rel=1e-10)
    unbounded = solve(p.with_control_bounds(None))
    assert np.any(unbounded.us > [0.5, 0.8]) or np.any(unbounded.us < [-0.6, -0.4])  # the bounds are active
    assert np.all(r_nb.us <= [0.5, 0.8]) and np.all(r_nb.us >= [-0.6, -0.4])


# -- the double integrator's exact references ---------------------------------------------------------------------

@settings(max_examples=3, deadline=None)
@given(px=st.floats(-1.0, 1.0), vx=st.floats(-1.5, 1.5), U=st.floats(0.3, 1.0))
@pytest.mark.slow
def test_hs_ddp_reaches_the_box_constrained_lq_optimum(px, vx, U):
    x0 = (px, vx)
    hs = solve(double_integrator_problem(x0, u_max=U).nominal())
    assert hs.converged
    assert hs.worst_cost == pytest.approx(exact.nominal_optimum(x0, U), rel=1e-8)
    assert np.max(np.abs(hs.us)) <= U


def test_hs_ddp_at_the_default_x0_and_half_a_unit_is_the_issues_number():
    hs = solve(double_integrator_problem(u_max=0.5).nominal())
    assert hs.worst_cost == pytest.approx(230.233, abs=5e-4)


# RH-DDP's policy is one trajectory with clamped linear feedback; the exact minimax lets the controls after the
# reset differ per vertex (they saturate in opposite directions). With the vertices' values expanded along their
# own trajectories (DDPSolver.vertex_models) it comes within 0.02-0.22 % on the hardest cases measured; the issue
# asks for 1 %:
RH_MINIMAX_GAP = 0.01


@settings(max_examples=2, deadline=None)
@given(px=st.floats(-1.0, 1.0), vx=st.floats(-1.5, 1.5), U=st.floats(0.4, 1.0))
@pytest.mark.slow
def test_rh_ddp_reaches_the_exact_box_constrained_minimax_within_one_percent(px, vx, U):
    """Slow (marked slow, run in CI): HS-DDP and RH-DDP under control bounds per case and the exact box-constrained
    minimax to compare with."""
    x0 = (px, vx)
    p = double_integrator_problem(x0, u_max=U)
    hs = solve(p.nominal())
    rh = solve(p, warm_start=hs)
    grid = p.disturbance_set.grid(41)
    rh_grid, hs_grid = evaluate(p, rh.policy, grid), evaluate(p, hs.policy, grid)
    minimax = exact.minimax_optimum(x0, U)
    assert rh_grid.worst_cost >= minimax * (1 - 1e-9)  # no policy beats the exact minimax
    assert rh_grid.worst_cost <= minimax * (1 + RH_MINIMAX_GAP)
    assert rh_grid.worst_cost <= hs_grid.worst_cost
    assert np.max(np.abs(rh_grid.us)) <= U and np.max(np.abs(hs_grid.us)) <= U


@pytest.mark.parametrize("x0, U", [(DEFAULT_X0, 0.5), ((0.0, 0.0), 0.4375), ((0.0, 0.0), 0.40625)])
@pytest.mark.slow
def test_where_the_limit_binds_hard_rh_ddp_balances_the_vertices_at_the_exact_minimax(x0, U):
    """The cases where a shared quadratic about one vertex (the unbounded model) stopped 1.2-4.6 % above the
    exact minimax with the vertices unbalanced: now within 0.3 %, the two vertex costs equal to 1e-5."""
    p = double_integrator_problem(x0, u_max=U)
    rh = solve(p, warm_start=solve(p.nominal()))
    minimax = exact.minimax_optimum(x0, U)
    assert minimax * (1 - 1e-9) <= rh.worst_cost <= 1.003 * minimax
    assert abs(rh.vertex_costs[0] - rh.vertex_costs[1]) <= 1e-5 * rh.worst_cost


@pytest.mark.parametrize("seed", range(3))
def test_vertex_models_where_nothing_clamps_equal_the_shared_quadratic_of_eq_18(seed):
    """On a linear-quadratic problem each vertex's value along its own trajectory is the linearisation vertex's
    value shifted by the offset, exactly: the robust update from vertex_models equals the one of eq. (18)."""
    from rh_ddp.riccati import reset_step, reset_step_from_vertex_models
    from rh_ddp.solver import DDPSolver

    rng = np.random.default_rng(seed)
    p = double_integrator_problem(tuple(rng.uniform(-1, 1, 2)), u_max=100.0)
    solver = DDPSolver(p, SolverOptions(alpha0=float(rng.uniform(0.5, 20))))
    solver.set_candidate(solve(p.nominal()).policy)
    seg = p.reset_segments[0]
    assert solver.backward_pass() is not None  # fills the gains after the reset
    w = solver.iterate.w
    X, U = solver.iterate.X, solver.iterate.U
    der = solver.compute_derivatives(X[w], U[w], solver.vertices[w])
    assert solver.vertex_models(seg, der) is None  # nothing at a bound: the solver uses eq. (18)
    A, B, C = solver.vertex_models(seg, der, only_if_clamped=False)
    V_x, V_xx = np.array(der.V_x), np.array(der.V_xx)  # the value just after the reset, along w
    for s in reversed([s for s in p.segments if s.lo > seg.lo]):
        assert solver.riccati(s, der, V_x, V_xx, np.zeros(2))
    P_x, P_d = der.resets[seg.lo]
    shared = reset_step(P_x, P_d, V_x, V_xx, seg.node.vertex_offsets(solver.vertices[w][seg.columns]),
                        solver.alpha, "tight")
    own = reset_step_from_vertex_models(A, B, C, solver.alpha, "tight")
    np.testing.assert_allclose(own.V_x, shared.V_x, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(own.V_xx, shared.V_xx, rtol=1e-8, atol=1e-6)
    np.testing.assert_allclose(own.worst_case.s, shared.worst_case.s, atol=1e-8)


# -- the demo flag ------------------------------------------------------------------------------------------------

def test_demo_u_max_bounds_both_methods_and_reports_the_largest_control(tmp_path, capsys):
    from rh_ddp.cli import main

    assert main(["demo", "double-integrator", "--u-max", "0.5", "--json", "--out", str(tmp_path)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["problem"]["u_max"] == 0.5 and report["problem"]["rh_warm_start"] == "hs-ddp"
    p = double_integrator_problem(DEFAULT_X0, u_max=0.5)
    hs = solve(p.nominal())
    grid = np.array(report["grid"]["d"])
    for method, res in (("hs-ddp", hs), ("rh-ddp", solve(p, warm_start=hs))):
        ev = evaluate(p, res.policy, grid)
        r = report["results"][method]
        assert r["max_control"] == pytest.approx(float(np.max(np.abs(ev.us))), abs=0)
        assert r["max_control"] <= 0.5
        assert r["worst_cost"] == pytest.approx(ev.worst_cost, rel=1e-12)
    assert report["results"]["rh-ddp"]["worst_cost"] < report["results"]["hs-ddp"]["worst_cost"]
    assert report["results"]["hs-ddp"]["nominal_cost"] == pytest.approx(exact.nominal_optimum(DEFAULT_X0, 0.5),
                                                                         rel=1e-8)


@pytest.mark.slow
def test_demo_u_max_with_the_epigraph_is_the_exact_minimax(tmp_path, capsys):
    """--robust-model epigraph: the report names it, and RH-DDP's worst case over the grid is the exact
    box-constrained minimax (box_lq_reference) to 1e-8, converged, within the bound; it is the default, and
    --robust-model lse names the paper's."""
    from rh_ddp.cli import main

    assert main(["demo", "double-integrator", "--u-max", "0.5", "--robust-model", "epigraph", "--json", "--out",
                 str(tmp_path)]) == 0
    report = json.loads(capsys.readouterr().out)
    rh = report["results"]["rh-ddp"]
    assert report["problem"]["robust_model"] == "epigraph" and rh["status"] == "converged"
    assert rh["worst_cost"] == pytest.approx(exact.minimax_optimum(DEFAULT_X0, 0.5), rel=1e-8)
    assert rh["max_control"] <= 0.5
    assert main(["demo", "double-integrator", "--max-iter", "1", "--json", "--out", str(tmp_path)]) == 0
    assert json.loads(capsys.readouterr().out)["problem"]["robust_model"] == "epigraph"
    assert main(["demo", "double-integrator", "--max-iter", "1", "--robust-model", "lse", "--json", "--out",
                 str(tmp_path)]) == 0
    assert json.loads(capsys.readouterr().out)["problem"]["robust_model"] == "lse"
    assert main(["demo", "double-integrator", "--robust-model", "max", "--out", str(tmp_path)]) == 2
    assert "--robust-model" in capsys.readouterr().err


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "x"])
def test_demo_u_max_must_be_a_positive_number(value, capsys):
    from rh_ddp.cli import main

    assert main(["demo", "double-integrator", "--u-max", value]) == 2
    err = capsys.readouterr().err
    assert "--u-max" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


# -- torque limits in configs -------------------------------------------------------------------------------------

STANDING = """
[robot]
name = "solo12"

[contacts]
before = ["FL_FOOT", "FR_FOOT", "HL_FOOT"]
after = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]
impact = ["HR_FOOT"]
ground_height = "feet"

[disturbance]
coordinates = [[2]]
kinds = ["scale"]
nominal = [1.0]
lower = [-0.1]
upper = [0.1]

[timing]
dt = 0.01
horizon = 10
reset_step = 3

[initial_state]
configuration = "standing"

[limits]
torque = LIMIT
"""


def test_the_static_torque_ratio_is_the_best_distribution_of_the_weight():
    import example_robot_data
    from rh_ddp import legged
    from rh_ddp.legged.statics import static_system

    robot = example_robot_data.load("solo12")
    feet = ["FL_FOOT", "FR_FOOT", "HL_FOOT"]
    limit = np.linspace(0.5, 1.5, 12)
    ratio, u = legged.static_torque_ratio(robot.model, robot.q0, feet, limit)
    B, JT, g = static_system(robot.model, robot.q0, feet, None, "3d")
    lam = np.linalg.lstsq(JT, g - B @ u, rcond=None)[0]
    np.testing.assert_allclose(B @ u + JT @ lam, g, atol=1e-8)  # u holds the pose with some contact forces
    assert np.max(np.abs(u) / limit) == pytest.approx(ratio, rel=1e-7)
    least_norm = legged.static_torques(robot.model, robot.q0, feet)
    assert ratio < np.max(np.abs(least_norm) / limit)  # better than the least-norm distribution
    assert legged.static_torque_ratio(robot.model, robot.q0, feet, 2 * limit)[0] == pytest.approx(ratio / 2, rel=1e-7)


def test_a_config_whose_standing_start_needs_more_torque_than_allowed_is_refused_before_solving(tmp_path, capsys):
    from rh_ddp.cli import main
    from rh_ddp.config import parse_config

    cfg = tmp_path / "stand.toml"
    cfg.write_text(STANDING.replace("LIMIT", "0.2"))
    assert main(["plan", str(cfg), "--out", str(tmp_path / "r.npz")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "[limits] torque: holding the initial stance at rest on FL_FOOT, FR_FOOT, HL_FOOT needs at least 4.55 " \
           "times the limits" in err and "joint FR_HAA" in err
    assert not (tmp_path / "r.npz").exists()
    ok = parse_config(STANDING.replace("LIMIT", "2.5"), source="stand.toml")
    for problem in (ok.problem, ok.nominal_problem):
        assert np.all(problem.u_bounds[1][0] == 2.5) and np.all(problem.u_bounds[0][0] == -2.5)
    urdf = parse_config(STANDING.replace("LIMIT", '"urdf"'), source="stand.toml")
    assert np.all(urdf.problem.u_bounds[1][0] == 1000.0)  # example-robot-data's placeholder for Solo12


def test_the_largest_torque_ratio_reads_each_side_of_the_box():
    from rh_ddp.plan import _max_torque_ratio

    lower, upper = np.array([[-1.0, -np.inf], [-2.0, -4.0]]), np.array([[2.0, np.inf], [2.0, 1.0]])
    us = np.array([[[-0.5, 100.0], [1.0, -2.0]]])  # ratios 0.5, (unbounded), 0.5, 0.5
    assert _max_torque_ratio(us, (lower, upper)) == 0.5
    us[0, 1, 1] = 1.0  # 1 / upper 1
    assert _max_torque_ratio(us, (lower, upper)) == 1.0


def test_plan_holds_the_torque_limit_on_every_grid_rollout_and_reports_it(tmp_path, capsys):
    from rh_ddp.cli import main

    cfg = tmp_path / "stand.toml"
    cfg.write_text(STANDING.replace("LIMIT", "0.95"))  # holding the stance alone needs 0.91 N·m at best
    assert main(["plan", str(cfg), "--out", str(tmp_path / "r.npz"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    from rh_ddp.config import parse_config
    from rh_ddp.plan import load_plan_results

    config = parse_config(cfg.read_text(), source="stand.toml")
    results, _ = load_plan_results(tmp_path / "r.npz")
    grid = config.problem.disturbance_set.grid(config.grid_points)
    for method in ("hs-ddp", "rh-ddp"):
        us = evaluate(config.problem, results[method].policy, grid).us
        assert report["results"][method]["limits"]["max_torque_ratio"] == pytest.approx(np.max(np.abs(us)) / 0.95)
        assert np.max(np.abs(us)) <= 0.95
    free = tmp_path / "free.toml"
    free.write_text(STANDING.replace("[limits]\ntorque = LIMIT\n", "[limits]\ntorque = false\n"))  # off by name
    assert main(["plan", str(free), "--out", str(tmp_path / "f.npz"), "--json"]) == 0
    assert "max_torque_ratio" not in json.loads(capsys.readouterr().out)["results"]["hs-ddp"].get("limits", {})


def test_contact_force_use_reduces_over_rollouts_nodes_and_contacts():
    from types import SimpleNamespace

    from rh_ddp.plan import contact_force_use

    forces = {0: np.array([[3.0, 4.0, 10.0], [0.0, 1.0, -2.0]]),   # |f_t| 5 on 10 N; a contact pulling with 2 N
              1: np.array([[0.0, 0.0, 20.0], [6.0, 8.0, 25.0]])}   # |f_t| 10 on 25 N
    mode = SimpleNamespace(contact_frames=("a", "b"), contact_type="3d",
                           contact_forces=lambda x, u: forces[int(x[0])])
    flight = SimpleNamespace(contact_frames=(), contact_type="3d", contact_forces=lambda x, u: 1 / 0)
    segments = [SimpleNamespace(lo=0, hi=1, node=SimpleNamespace(has_control=True, dynamics=flight)),
                SimpleNamespace(lo=1, hi=3, node=SimpleNamespace(has_control=True, dynamics=mode))]
    problem = SimpleNamespace(segments=segments)
    xs = np.array([[[9.0], [0.0], [1.0], [0.0]]])   # nodes 1 and 2 are in contact: forces 0 and 1
    us = np.zeros((1, 3, 1))
    use = contact_force_use(problem, xs, us, friction=0.5)
    assert use == {"min_normal_force": -2.0, "max_friction_ratio": pytest.approx(max(5 / 5.0, 10 / 12.5))}
    planar = SimpleNamespace(contact_frames=("foot",), contact_type="planar_xz",
                             contact_forces=lambda x, u: np.array([[-3.0, 6.0]]))
    problem.segments[1].node.dynamics = planar
    assert contact_force_use(problem, xs, us, friction=1.0) == {"min_normal_force": 6.0, "max_friction_ratio": 0.5}
    problem.segments[1].node.dynamics = flight
    assert contact_force_use(problem, xs, us, friction=1.0) == {}
