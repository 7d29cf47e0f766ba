"""The refinement over the grounds (rh_ddp.events.refine.refine_grounds): a ground between the planned ones
where the plan costs more than its planned worst case joins them, its branch starting from the law the plan runs
there, until none does (or a cap of rounds, if one is given, runs out); the solves and rollouts replaced by fakes
that price each ground."""

from dataclasses import dataclass, field

import numpy as np

from rh_ddp.events import refine as st
from rh_ddp.events.policy import BranchedEventPolicy, FeedbackLaw


@dataclass
class FakeResult:
    grounds: np.ndarray
    costs: np.ndarray
    policy: BranchedEventPolicy
    iterations: int = 1
    solve_time_s: float = 0.0
    history: list = field(default_factory=list)
    message: str = "fake"

    @property
    def worst_cost(self):
        return float(self.costs.max())


@dataclass
class FakeLanding:
    ground: float = 0.5


def _law(value):
    return FeedbackLaw(np.full((2, 2), value), np.full((2, 1), value), np.zeros((2, 1, 2)))


def _fakes(monkeypatch, price, solves):
    """event_rollout prices a ground by ``price`` for the present plan (its planned grounds); the solve it returns
    records its call and returns a plan whose planned costs are ``price`` at its grounds (the ground at 0.5)."""
    def rollout(problem, policy, ground):
        return type("Roll", (), {"cost": price(policy.grounds, ground)})()

    def solve(offsets, init):
        solves.append((np.array(offsets), init))
        grounds = 0.5 + np.asarray(offsets)
        policy = BranchedEventPolicy(grounds, init.pre, list(init.posts))
        return FakeResult(grounds, np.array([price(grounds, g) for g in grounds]), policy)

    monkeypatch.setattr(st, "event_rollout", rollout)
    return solve


def test_the_worst_interior_ground_joins_the_planned_ones(monkeypatch):
    landing = FakeLanding()

    def price(planned, ground):  # cheap on a planned ground, dear in between, dearest at +0.5 cm until planned
        return 1.0 if np.any(np.isclose(planned, ground)) else (5.0 if np.isclose(ground, 0.505) else 2.0)

    solves = []
    solve = _fakes(monkeypatch, price, solves)
    planned = np.array([-0.01, 0.01])
    policy = BranchedEventPolicy(landing.ground + planned, _law(0.0), [_law(0.0), _law(1.0)])
    result = FakeResult(policy.grounds, np.array([1.0, 1.0]), policy)
    evaluated = np.linspace(-0.01, 0.01, 5)  # -1, -0.5, 0, +0.5, +1 cm
    refined, grounds = st.refine_grounds(None, landing.ground, result, planned, evaluated, solve, rounds=2)
    # round 1 adds +0.5 cm (cost 5), round 2 the first of the remaining dearest (-0.5 cm, cost 2 > 1)
    assert len(solves) == 2
    assert np.allclose(solves[0][0], [-0.01, 0.005, 0.01]) and np.allclose(solves[1][0], [-0.01, -0.005, 0.005, 0.01])
    first_init = solves[0][1]
    assert np.allclose(first_init.posts[1].us, 0.75)  # the law the plan ran at +0.5 cm: 3/4 of the way to +1 cm
    assert np.allclose(grounds, [-0.01, -0.005, 0.005, 0.01])
    assert refined.iterations == 3 and "refined" in refined.message


def test_nothing_is_added_where_no_ground_costs_more_than_the_planned_worst(monkeypatch):
    landing = FakeLanding()
    solves = []
    solve = _fakes(monkeypatch, lambda planned, ground: 1.0, solves)
    planned = np.array([-0.01, 0.01])
    policy = BranchedEventPolicy(landing.ground + planned, _law(0.0), [_law(0.0), _law(1.0)])
    result = FakeResult(policy.grounds, np.array([1.0, 1.0]), policy)
    refined, grounds = st.refine_grounds(None, landing.ground, result, planned, np.linspace(-0.01, 0.01, 5), solve)
    assert solves == [] and refined is result and np.array_equal(grounds, planned)


def test_by_default_the_refinement_goes_on_until_every_evaluated_ground_holds_the_planned_worst(monkeypatch):
    """Without a cap of rounds every evaluated ground dearer than the planned worst case joins, one a round (here
    all three interior ones, then it stops: the evaluated grounds all hold it); ``rounds`` still caps it."""
    landing = FakeLanding()

    def price(planned, ground):  # every interior ground dear until planned
        return 1.0 if np.any(np.isclose(planned, ground)) else 2.0

    evaluated = np.linspace(-0.01, 0.01, 5)
    planned = np.array([-0.01, 0.01])
    policy = BranchedEventPolicy(landing.ground + planned, _law(0.0), [_law(0.0), _law(1.0)])
    result = FakeResult(policy.grounds, np.array([1.0, 1.0]), policy)
    solves = []
    refined, grounds = st.refine_grounds(None, landing.ground, result, planned, evaluated,
                                         _fakes(monkeypatch, price, solves))
    assert len(solves) == 3 and np.allclose(grounds, evaluated)
    assert refined.iterations == 4
    solves = []
    _, capped = st.refine_grounds(None, landing.ground, result, planned, evaluated,
                                  _fakes(monkeypatch, price, solves), rounds=1)
    assert len(solves) == 1 and len(capped) == 3
