"""A problem is a sequence of nodes (issue 13): stage nodes and reset nodes, any number of resets, one d per reset
node in a disturbance scenario, every loop over nodes.

The exact reference here is independent of the solver: for affine nodes and quadratic costs, every state is an
affine function of the stacked controls, so the optimum is one dense least-squares solve.
"""

import math

import numpy as np
import pytest

from rh_ddp import (AffineReset, DDPSolver, DisturbanceSet, HybridProblem, LinearDynamics, ProblemDefinitionError,
                    QuadraticRunningCost, QuadraticTerminalCost, ResetEvent, ResetNode, SolverOptions, StageNode,
                    evaluate, simulate, solve, trajectory_costs)
from rh_ddp.rollout import LinearQuadraticRollout, Policy

DT = 0.05


def _walk(n=40, resets=((12, 0.5), (27, -0.3)), robust_at=None, two_modes=True):
    """A double integrator whose velocity jumps by c_j at each reset node; D = [-0.2, 0.2] at ``robust_at``."""
    F, G = [[1.0, DT], [0.0, 1.0]], [[0.0], [DT]]
    modes = [LinearDynamics(F, G, c=[0.0, -0.01 * j]) for j in range(len(resets) + 1)] if two_modes else \
        LinearDynamics(F, G)
    schedule = []
    for j, (m, c) in enumerate(resets):
        D = DisturbanceSet.box([-0.2], [0.2]) if j == robust_at else DisturbanceSet.nominal(1)
        schedule.append(ResetEvent(m, AffineReset(np.eye(2), [[0.0], [1.0]], c=[0.0, c]), D))
    return HybridProblem.from_schedule(np.array([-1.0, 0.3]), modes, QuadraticRunningCost(np.diag([1.0, 0.1]), [[0.2]]),
                                       QuadraticTerminalCost(np.diag([50.0, 20.0])), n, schedule)


def _exact_lq(problem, d):
    """min over the controls of eq. (2) under the scenario d, for affine nodes and quadratic costs: x_k = A_k u + b_k
    with u the stacked controls of the stage nodes; returns (value, controls (n, nu))."""
    n, nx, nu = problem.horizon, problem.nx, problem.nu
    stage = [k for k, node in enumerate(problem.nodes) if node.has_control]
    A = np.zeros((nx, nu * len(stage)))
    b = problem.x0.copy()
    rows, rhs = [], []  # residuals r = W^(1/2) (A u + b - ref) whose squares sum to the cost
    col = 0
    for k, node in enumerate(problem.nodes):
        if node.has_control:
            Q, R, x_ref, u_ref = node.cost.quadratic()
            LQ, LR = np.linalg.cholesky(Q + 1e-300 * np.eye(nx)).T, np.linalg.cholesky(R).T
            rows.append(LQ @ A), rhs.append(LQ @ (x_ref - b))
            Ru = np.zeros((nu, A.shape[1]))
            Ru[:, stage.index(k) * nu:(stage.index(k) + 1) * nu] = np.eye(nu)
            rows.append(LR @ Ru), rhs.append(LR @ u_ref)
            F, Gm, c = node.dynamics.affine()
            A, b = F @ A + Gm @ Ru, F @ b + c
        else:
            P, E, c = node.reset.affine()
            seg = next(s for s in problem.segments if s.lo == k)
            A, b = P @ A, P @ b + E @ d[seg.columns] + c
    Qf, xf = problem.terminal_cost.quadratic()
    L = np.linalg.cholesky(Qf).T
    rows.append(L @ A), rhs.append(L @ (xf - b))
    M, r = np.vstack(rows), np.concatenate(rhs)
    u, *_ = np.linalg.lstsq(M, r, rcond=None)
    value = float(np.sum((M @ u - r) ** 2))
    us = np.zeros((n, nu))
    us[stage] = u.reshape(len(stage), nu)
    return value, us


def test_schedule_builds_one_node_per_step_and_one_segment_per_mode():
    problem = _walk()
    assert problem.horizon == 40 and problem.reset_steps == [12, 27] and problem.nd == 2
    kinds = [node.has_control for node in problem.nodes]
    assert kinds.count(False) == 2 and not kinds[12] and not kinds[27]
    assert [(s.lo, s.hi) for s in problem.segments] == [(0, 12), (12, 13), (13, 27), (27, 28), (28, 40)]
    assert [s.columns for s in problem.reset_segments] == [slice(0, 1), slice(1, 2)]
    assert len(problem.modes) == 3


def test_hs_ddp_with_two_resets_is_the_exact_lq_optimum():
    problem = _walk()
    result = solve(problem)
    exact, us = _exact_lq(problem, np.zeros(2))
    assert result.converged
    assert math.isclose(result.worst_cost, exact, rel_tol=1e-9)
    assert np.allclose(result.us, us, atol=1e-7)
    assert np.all(result.us[problem.reset_steps] == 0.0) and np.all(result.Ks[problem.reset_steps] == 0.0)


def test_each_reset_node_reads_its_own_disturbance():
    """A scenario holds one d per reset node: the second column moves nothing before the second reset."""
    problem = _walk()
    policy = Policy.open_loop(problem, np.zeros((problem.horizon, 1)))
    X, _ = simulate(problem, policy, np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]]))
    assert np.array_equal(X[2, :28], X[0, :28]) and not np.allclose(X[2, 28:], X[0, 28:])
    assert np.array_equal(X[1, :13], X[0, :13]) and X[1, 13, 1] == pytest.approx(X[0, 13, 1] + 0.1)
    assert X[2, 28, 1] == pytest.approx(X[0, 28, 1] + 0.1)


@pytest.mark.parametrize("d", [[0.0, 0.0], [0.15, -0.1], [-0.2, 0.2]])
def test_compiled_rollout_through_several_resets_equals_the_generic_one(d):
    problem = _walk()
    rng = np.random.default_rng(3)
    n = problem.horizon
    policy = Policy(rng.normal(size=(n + 1, 2)), rng.normal(size=(n, 1)), rng.normal(size=(n, 1, 2)))
    policy.us[problem.reset_steps] = 0.0
    fast = LinearQuadraticRollout.for_problem(problem)
    assert fast is not None
    ds = np.array([d, [0.0, 0.0]])
    kappas = rng.normal(size=(n, 1))
    X, U = simulate(problem, policy, ds, kappas, 0.5)
    X2, U2, c2 = fast(policy, ds, kappas, 0.5)
    assert np.allclose(X2, X, atol=1e-12) and np.allclose(U2, U, atol=1e-12)
    assert np.allclose(c2, trajectory_costs(problem, X, U), rtol=1e-12)


def test_rh_ddp_with_one_uncertain_reset_among_two_balances_its_vertices():
    problem = _walk(robust_at=1)
    assert problem.scenario_vertices().tolist() == [[0.0, -0.2], [0.0, 0.2]]
    # adaptive β: with the paper's fixed β this problem crawls (β ~ 1e5 under a saturated softmax, see README)
    result = solve(problem, options=SolverOptions(tol=1e-12, alpha_max=1e8, adaptive_beta=True, robust_model="lse"))
    assert result.converged, result.message
    assert np.ptp(result.vertex_costs) <= 1e-7 * result.worst_cost  # both vertices active at the minimax
    hs = solve(problem.nominal())
    worst_hs = evaluate(problem, hs.policy, problem.scenario_vertices()).costs.max()
    assert result.worst_cost < worst_hs
    # the per-vertex optima bound the minimax from below: the plan knowing d at the second reset
    optima = [_exact_lq(problem, v)[0] for v in problem.scenario_vertices()]
    assert result.worst_cost >= max(optima) * (1 - 1e-9)
    for k in problem.reset_steps:
        assert np.all(result.Ks[k] == 0.0)


def test_two_uncertain_resets_are_refused_in_one_sentence():
    F, G = [[1.0, DT], [0.0, 1.0]], [[0.0], [DT]]
    reset = AffineReset(np.eye(2), [[0.0], [1.0]])
    box = DisturbanceSet.box([-0.2], [0.2])
    problem = HybridProblem.from_schedule(np.zeros(2), LinearDynamics(F, G), QuadraticRunningCost(np.eye(2), [[1.0]]),
                                          QuadraticTerminalCost(np.eye(2)), 20,
                                          [ResetEvent(5, reset, box), ResetEvent(12, reset, box)])
    assert problem.disturbance_set.vertices.shape == (4, 2)  # the product: one d per reset node
    with pytest.raises(ProblemDefinitionError, match="one reset node with an uncertain disturbance"):
        DDPSolver(problem)


def test_a_node_list_written_by_hand_is_the_same_problem():
    scheduled = _walk(two_modes=False)
    F, G = [[1.0, DT], [0.0, 1.0]], [[0.0], [DT]]
    stage = StageNode(LinearDynamics(F, G), QuadraticRunningCost(np.diag([1.0, 0.1]), [[0.2]]))
    nodes = [stage] * 40
    for m, c in ((12, 0.5), (27, -0.3)):
        nodes[m] = ResetNode(AffineReset(np.eye(2), [[0.0], [1.0]], c=[0.0, c]), DisturbanceSet.nominal(1))
    by_hand = HybridProblem(np.array([-1.0, 0.3]), nodes, QuadraticTerminalCost(np.diag([50.0, 20.0])))
    a, b = solve(scheduled), solve(by_hand)
    assert a.worst_cost == b.worst_cost and np.array_equal(a.us, b.us)


def test_bad_nodes_are_refused():
    with pytest.raises(ProblemDefinitionError, match="node 1 is a str, not a node kind the solvers know: a node must be a StageNode"):
        HybridProblem(np.zeros(2), [StageNode(LinearDynamics(np.eye(2), [[0.0], [1.0]]),
                                              QuadraticRunningCost(np.eye(2), [[1.0]])), "reset"],
                      QuadraticTerminalCost(np.eye(2)))
    with pytest.raises(ProblemDefinitionError, match="at least one node with a control"):
        HybridProblem(np.zeros(2), [ResetNode(AffineReset(np.eye(2), [[0.0], [1.0]]), DisturbanceSet.nominal(1))],
                      QuadraticTerminalCost(np.eye(2)))
