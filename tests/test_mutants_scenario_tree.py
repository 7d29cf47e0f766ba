"""The scenario tree's backward pass reports a Q_uu + μI that is not positive definite at the very first step too
(issue 19's second mutation run: a check that took a failure at step 0 for success survived, as the riccati one
had: no tree problem made step 0 alone indefinite)."""

import numpy as np

from rh_ddp import (AffineReset, DisturbanceSet, HybridProblem, LinearDynamics, QuadraticRunningCost,
                    QuadraticTerminalCost, ResetEvent, ScenarioTreeSolver)
from rh_ddp.problem import StageNode


class _ConcaveInU(QuadraticRunningCost):
    """The quadratic cost minus 5 u²: l_uu = 2R − 10 < 0 (a non-convex stage cost, at one step only below)."""

    def value(self, x, u):
        return super().value(x, u) - 5.0 * np.sum(u * u, axis=-1)

    def derivatives(self, xs, us):
        l_x, l_u, l_xx, l_uu, l_ux = super().derivatives(xs, us)
        return l_x, l_u - 10.0 * us, l_xx, l_uu - 10.0, l_ux


def _tree_with_a_concave_first_step():
    """Two uncertain resets (at 5 and 10) of a 15-step double integrator; node 0 alone has the concave cost, so
    Q_uu = 0.4 − 10 + f_uᵀV_xx f_u < 0 there (f_u = (0, 0.05)) and Q_uu > 0 at every other step."""
    dynamics = LinearDynamics([[1.0, 0.05], [0.0, 1.0]], [[0.0], [0.05]])
    cost = QuadraticRunningCost(np.diag([1.0, 0.1]), [[0.2]])
    box = DisturbanceSet.box([-0.2], [0.4])
    base = HybridProblem.from_schedule(np.array([-1.0, 0.3]), dynamics, cost,
                                       QuadraticTerminalCost(np.diag([50.0, 20.0])), 15,
                                       [ResetEvent(m, AffineReset(np.eye(2), [[0.0], [1.0]]), box) for m in (5, 10)])
    nodes = list(base.nodes)
    nodes[0] = StageNode(dynamics, _ConcaveInU(np.diag([1.0, 0.1]), [[0.2]]))
    return HybridProblem(base.x0, nodes, base.terminal_cost, base.constraints)


def test_a_q_uu_indefinite_only_at_step_0_fails_the_tree_backward_pass_until_mu_covers_it():
    problem = _tree_with_a_concave_first_step()
    solver = ScenarioTreeSolver(problem)
    L, n = solver.tree.num_leaves, problem.horizon
    assert L == 4 and [seg.lo for seg in solver.tree.segments[0]] == [0, 1]  # step 0 its own segment
    zeros_x, zeros_u = np.zeros((n + 1, 2)), np.zeros((n, 1))
    it = solver.rollout([zeros_x] * L, [zeros_u] * L, np.zeros((L, n, 1, 2)))
    assert it.finite
    solver.mu = 0.0
    assert solver.backward_pass(it) is None
    solver.mu = 9.0  # 0.4 − 10 + 9 < 0 still: step 0 is not yet definite
    assert solver.backward_pass(it) is None
    solver.mu = 11.0
    out = solver.backward_pass(it)
    assert out is not None
    Ks, kap, M = out
    assert np.all(np.isfinite(Ks)) and np.all(np.isfinite(kap)) and np.all(np.isfinite(M))


def test_a_backward_pass_that_stays_indefinite_up_to_reg_max_ends_the_solve_at_once():
    """Step 0 needs μ > 9.6; with reg_max = 5 no regularisation makes it definite: the solve fails at once, saying
    so, with the warm start's rollout kept (a loop that went on after the failure would never end: the failed
    backward pass does not count as an iteration)."""
    from rh_ddp import SolverOptions, SolverStatus, solve

    problem = _tree_with_a_concave_first_step()
    result = solve(problem, options=SolverOptions(reg_max=5.0, max_iter=20))
    assert result.status is SolverStatus.FAILED
    # (then the policy "auto" compares one trajectory with the tree's own policy on the warm start, and says so)
    assert result.message.startswith("Q_uu stayed indefinite up to regularisation 5")
    assert result.iterations == 0 and np.all(np.isfinite(result.xs))
    # with room for μ, the same problem solves
    assert solve(problem, options=SolverOptions(max_iter=20)).status is not SolverStatus.FAILED
