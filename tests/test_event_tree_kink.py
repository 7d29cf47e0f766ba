"""A touchdown on a period boundary in the comb-tree minimax (rh_ddp.solvers.event_tree, eq. (T17) of
docs/design-terrain.md): which scenarios bring their cost's piece on the boundary's other side into the model, the
pieces it leaves out (a concave kink, a continued touchdown that grazes or leaves its reach), and the leaf weights
carried from one iterate to the next. The solves that need (T17) are in tests/test_event_tree_bounds.py (the hopper
against its independent reference) and tests/test_walker_terrain.py (the walker, with a stationarity check of its
own)."""

import numpy as np
import pytest

from rh_ddp.events import GrazingTouchdown
from rh_ddp.events.hopper import hopper_landing
from rh_ddp.solvers import event_tree
from rh_ddp.solvers.base import SolverOptions, SolverStatus
from rh_ddp.solvers.event_tree import EventTreeSolver, TreeIterate

GROUNDS = np.linspace(-0.02, 0.02, 5)


@pytest.fixture(scope="module")
def on_the_kink():
    """The hopper with u ≤ 25 N solved from zero controls: its lowest ground's touchdown at the optimum is on a
    period boundary (τ = 1 − 4e-11)."""
    problem = hopper_landing(control_bounds=(-np.inf, 25.0))
    result = EventTreeSolver(problem, GROUNDS, SolverOptions(max_iter=100, tol=1e-12)).solve()
    assert result.status is SolverStatus.CONVERGED, result.message
    return problem, result


def _iterate(problem, result):
    return TreeIterate(problem, GROUNDS, result.policy.pre, list(result.policy.posts))


def test_the_scenario_on_a_boundary_and_only_it_brings_its_other_piece(on_the_kink):
    problem, result = on_the_kink
    it = _iterate(problem, result)
    assert len(it.pieces) == 1
    piece = it.pieces[0]
    roll = it.rolls[piece.ground_index]
    assert piece.ground_index == 0 and roll.touchdown.tau > 1 - event_tree.KINK_WINDOW
    assert piece.side == +1 and piece.roll.touchdown_index == roll.touchdown_index + 1
    assert -event_tree.KINK_WINDOW < piece.roll.touchdown.tau <= 0.0
    assert piece.roll.cost <= roll.cost and piece.roll.cost == pytest.approx(roll.cost, rel=1e-9)
    assert it.leaf_keys == [(s, 0) for s in range(len(GROUNDS))] + [(0, +1)]
    assert it.leaf_ground.tolist() == [0, 1, 2, 3, 4, 0]
    assert np.array_equal(it.leaf_costs, np.append(it.costs, piece.roll.cost))
    assert it.leaf_rolls[-1] is piece.roll
    # every other scenario's touchdown is well inside its period
    others = [r.touchdown.tau for r in it.rolls[1:]]
    assert all(event_tree.KINK_WINDOW < t < 1 - event_tree.KINK_WINDOW for t in others)


def test_a_piece_above_its_scenarios_cost_or_one_that_cannot_be_continued_is_left_out(on_the_kink, monkeypatch):
    problem, result = on_the_kink
    real = event_tree.continued_rollout

    def above(*args):
        roll = real(*args)
        roll.cost = roll.cost + 1e-6  # a concave kink: the other piece is the larger off the boundary
        return roll

    monkeypatch.setattr(event_tree, "continued_rollout", above)
    assert _iterate(problem, result).pieces == []
    for error in (GrazingTouchdown("grazes"), ValueError("out of reach")):
        def raising(*args, error=error):
            raise error

        monkeypatch.setattr(event_tree, "continued_rollout", raising)
        it = _iterate(problem, result)
        assert it.pieces == [] and len(it.leaf_rolls) == len(GROUNDS)
    monkeypatch.setattr(event_tree, "KINK_WINDOW", 0.0)
    monkeypatch.setattr(event_tree, "continued_rollout", real)
    assert _iterate(problem, result).pieces == []


def test_leaf_weights_follow_the_leaves_from_one_iterate_to_the_next(on_the_kink):
    problem, result = on_the_kink
    it = _iterate(problem, result)            # leaves: the five scenarios and (0, +1)
    S = len(GROUNDS)
    scenarios = [(s, 0) for s in range(S)]
    w = np.array([0.1, 0.2, 0.3, 0.15, 0.25])
    assert np.array_equal(it.leaf_weights(w, scenarios), np.append(w, 0.0))  # a new piece starts at zero
    w6 = np.array([0.05, 0.2, 0.3, 0.15, 0.1, 0.2])
    assert np.array_equal(it.leaf_weights(w6, it.leaf_keys), w6)             # the same leaves keep theirs
    # leaves of an iterate whose scenario 3 had a piece on its other side: that weight goes to scenario 3
    gone = it.leaf_weights(np.array([0.1, 0.1, 0.1, 0.3, 0.1, 0.3]), scenarios + [(3, -1)])
    assert np.array_equal(gone, [0.1, 0.1, 0.1, 0.6, 0.1, 0.0])
    assert it.ground_weights(w6) == pytest.approx([0.25, 0.2, 0.3, 0.15, 0.1])
    assert result.weights.shape == (S,) and result.weights.sum() == pytest.approx(1.0)
