"""A scenario-tree solve that returns its warm start (one trajectory with gains does no better than it) returns
the warm start's own law: the same closed loop at every d, not the law rebased on its worst leaf's rollout, whose
controls the bounds clip (Bolt's landing: the rebased law fell at every d, the warm start at a few)."""

from __future__ import annotations

import numpy as np

from rh_ddp import SolverOptions, SolverStatus, solve
from rh_ddp.double_integrator import double_integrator_problem
from rh_ddp.rollout import evaluate, simulate
from rh_ddp.solvers.epigraph import ScenarioTreeSolver


def test_a_returned_warm_start_keeps_its_own_law(monkeypatch):
    u_max, short = 0.5, {"horizon": 200, "reset_step": 100}
    problem = double_integrator_problem(u_max=u_max, **short)
    nominal = solve(double_integrator_problem(robust=False, u_max=u_max, **short))
    warm = nominal.policy
    vertices = problem.disturbance_set.vertices
    _, U = simulate(problem, warm, vertices)
    assert np.any(np.isclose(np.abs(U), u_max)), "the warm start's vertex rollouts must reach the bound"

    judged = ScenarioTreeSolver.check_objective

    def warm_wins(self, policy):  # the tree's policies judged worse than the warm start: it is returned
        return -np.inf if policy is self._warm else judged(self, policy)

    monkeypatch.setattr(ScenarioTreeSolver, "check_objective", warm_wins)
    result = solve(problem, warm_start=warm, options=SolverOptions(robust_model="epigraph", max_iter=3))
    assert result.status is SolverStatus.FAILED and "so the warm start is returned" in result.message
    ds = problem.disturbance_set.grid(21)
    np.testing.assert_allclose(evaluate(problem, result.policy, ds).costs, evaluate(problem, warm, ds).costs,
                               rtol=1e-12)
    np.testing.assert_allclose(result.vertex_costs, evaluate(problem, warm, vertices).costs, rtol=1e-12)
