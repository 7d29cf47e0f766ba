"""The gains the comb-tree minimax returns for execution (rh_ddp.solvers.event_tree, "The gains returned for
execution"; docs/design-terrain.md): the solve's own gains scale with the minimax weights and vanish on a branch whose
leaf is inactive and on trunk nodes only inactive leaves pass, which left a Solo12 trot over uncertain ground open
loop after every touchdown (in the model no gain acts on a planned ground; in MuJoCo it cost 1e6). Checked here
against an independent Riccati recursion, at every status, and on the trunk's nodes past the active leaf's
touchdown."""

import numpy as np
import pytest

from rh_ddp.events.hopper import hopper_landing
from rh_ddp.events.policy import BranchedEventPolicy, FeedbackLaw
from rh_ddp.events.rollout import event_rollout
from rh_ddp.solvers.base import SolverOptions, SolverStatus
from rh_ddp.solvers.event_tree import EXECUTION_WEIGHT_FLOOR, EventTreeSolver, TreeIterate

GROUNDS = np.linspace(-0.02, 0.02, 5)


def riccati_gains(problem, roll, mu: float) -> np.ndarray:
    """The oracle: the Gauss–Newton Riccati recursion of one leaf's stance cost alone along its stance rollout, without
    bounds, Q_uu regularised by mu I."""
    _, V = problem.terminal_derivatives(roll.xs_post[-1])
    Ks = []
    for y, w in zip(roll.xs_post[-2::-1], roll.us_post[::-1]):
        A, B = problem.stance_jacobians(y, w)
        cd = problem.running_derivatives(True, y, w)
        Q_xx, Q_uu, Q_ux = cd.l_xx + A.T @ V @ A, cd.l_uu + B.T @ V @ B, cd.l_ux + B.T @ V @ A
        K = -np.linalg.solve(Q_uu + mu * np.eye(len(Q_uu)), Q_ux)
        V = Q_xx + K.T @ Q_uu @ K + K.T @ Q_ux + Q_ux.T @ K
        V = 0.5 * (V + V.T)
        Ks.append(K)
    return np.array(Ks[::-1])


@pytest.mark.parametrize("max_iter, bounds", [(8, None), (100, None), (5, (0.0, 28.0)), (100, (0.0, 28.0))])
def test_every_branch_carries_its_own_leafs_riccati_gains_at_any_status(max_iter, bounds):
    problem = hopper_landing(control_bounds=bounds)
    options = SolverOptions(max_iter=max_iter, tol=1e-12)
    result = EventTreeSolver(problem, GROUNDS, options).solve()
    assert (result.status is SolverStatus.CONVERGED) == (max_iter == 100), result.message
    assert np.any(result.weights < 1e-3)  # some leaf (nearly) inactive: its solve gains would be (nearly) zero
    unbounded = problem.with_control_bounds(None)
    for s, ground in enumerate(GROUNDS):
        roll = event_rollout(problem, result.policy.scenario(s), ground)
        oracle = riccati_gains(unbounded, roll, options.reg_init)
        assert np.allclose(result.policy.posts[s].Ks, oracle, rtol=1e-6, atol=1e-9 * np.abs(oracle).max())
        assert np.all(np.abs(oracle[:, 0, 0]) > 1.0)  # a stiff leg: these are not zero gains agreeing


def _iterate(problem, grounds, policy):
    return TreeIterate(problem, grounds, policy.pre, list(policy.posts))


def test_a_trunk_node_only_inactive_leaves_pass_carries_their_gains():
    """Weights all on the highest ground (the earliest touchdown): on the trunk's nodes after that touchdown only the
    lower grounds' leaves pass, and their gains there are those of the leaves equally weighted (as with uniform
    weights), not zero; before it, the active leaf's own (the one-ground tree's)."""
    problem = hopper_landing()
    solver = EventTreeSolver(problem, GROUNDS, SolverOptions(max_iter=100, tol=1e-12))
    result = solver.solve()
    it = _iterate(problem, GROUNDS, result.policy)
    first = GROUNDS.size - 1
    td = [r.touchdown_index for r in it.rolls]
    assert td[first] < max(td)  # nodes past the highest ground's touchdown exist
    one_hot = np.eye(len(GROUNDS))[first]
    skewed = solver.executed_policy(it, one_hot).pre.Ks
    uniform = solver.executed_policy(it, np.full(len(GROUNDS), 1.0 / len(GROUNDS))).pre.Ks
    late = slice(td[first] + 1, max(td) + 1)
    assert np.all(np.linalg.norm(skewed[late], axis=(1, 2)) > 1e-3 * np.linalg.norm(uniform[late], axis=(1, 2)).max())
    assert np.allclose(skewed[late], uniform[late], rtol=1e-6, atol=1e-9 * np.abs(uniform[late]).max())
    # up to it, the active leaf's: the tree of that ground alone, the others' weights at the floor
    alone = EventTreeSolver(problem, GROUNDS[first:], solver.options)
    single = alone.executed_policy(TreeIterate(problem, GROUNDS[first:], result.policy.pre,
                                               [result.policy.posts[first]]), np.ones(1)).pre.Ks
    early = slice(0, td[first] + 1)
    scale = np.abs(single[early]).max()
    assert np.allclose(skewed[early], single[early], atol=10 * EXECUTION_WEIGHT_FLOOR * scale)
    assert not np.allclose(skewed[early], uniform[early], atol=10 * EXECUTION_WEIGHT_FLOOR * scale)


def test_the_executed_gains_change_no_planned_rollout_and_hold_the_interpolated_stance():
    """On each planned ground the executed policy's rollout is the solve's (x = x̄ along it: no gain acts), and
    between planned grounds a post-impact state error decays under the returned stance law where the same law with
    zero gains leaves it."""
    problem = hopper_landing()
    result = EventTreeSolver(problem, GROUNDS, SolverOptions(max_iter=8, tol=1e-12)).solve()
    assert result.status is SolverStatus.MAX_ITERATIONS and result.weights[1] + result.weights[2] < 1e-6
    for s, ground in enumerate(GROUNDS):
        assert event_rollout(problem, result.policy, ground).cost == pytest.approx(result.costs[s], rel=1e-12)
    h = 0.5 * (GROUNDS[1] + GROUNDS[2])
    roll = event_rollout(problem, result.policy, h)
    law = result.policy.post_law(problem.foot.value(roll.touchdown.x_minus))
    open_loop = FeedbackLaw(law.xs, law.us, np.zeros_like(law.Ks))

    def error_at_end(post):
        y = roll.xs_post[0] + np.array([0.0, 0.0, 0.05, 0.0])  # the body 5 cm/s faster after the impact
        ref = roll.xs_post[0]
        for j in range(problem.post_steps):
            y, ref = problem.stance_step(y, post.control(j, y)), problem.stance_step(ref, law.control(j, ref))
        return np.linalg.norm(y - ref)

    assert error_at_end(law) < 0.5 * error_at_end(open_loop)
    assert isinstance(result.policy, BranchedEventPolicy)
