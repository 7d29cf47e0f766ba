"""The reference problem of issue 35 (rh_ddp.events.hopper, rh_ddp.events.reference): the two-mass hopper dropping
onto a ground at h ∈ [−2 cm, +2 cm], its event-triggered robust optimum by SLSQP on the epigraph NLP (T9) of
docs/design-terrain.md, and the check over a dense grid of interior grounds (T10) that the worst case is where
the reference says (the lowest ground) and no interior ground does worse."""

import numpy as np
import pytest

from rh_ddp.events.hopper import GRAVITY, hopper_landing
from rh_ddp.events.reference import StanceOptimum, epigraph_reference, interval_values, open_loop_policy
from rh_ddp.events.rollout import event_rollout

GROUNDS = np.linspace(-0.02, 0.02, 5)


@pytest.fixture(scope="module")
def reference():
    problem = hopper_landing()
    return problem, epigraph_reference(problem, GROUNDS)


def test_reference_converges_with_every_touchdown_inside_its_period(reference):
    problem, ref = reference
    assert ref.success, ref.message
    assert ref.touchdown_indices == sorted(ref.touchdown_indices, reverse=True)  # higher ground, earlier contact
    assert len(set(ref.touchdown_indices)) > 1   # the scenarios leave the shared flight law at different periods
    for s, h in enumerate(GROUNDS):
        roll = event_rollout(problem, open_loop_policy(problem, ref.flight_us, ref.stance_us[s]), h)
        assert roll.cost == pytest.approx(ref.costs[s], rel=1e-12)
        assert 1e-3 < roll.touchdown.tau < 1 - 1e-3  # not on a period boundary, where J has a kink
        # the ground only pushes: the leg force keeps the foot loaded, u ≥ −m_f g
        assert np.all(roll.us_post[:, 0] >= -problem.stance.m_f * GRAVITY)


def test_worst_case_over_a_dense_grid_of_grounds_is_the_lowest_ground(reference):
    problem, ref = reference
    grid = np.linspace(GROUNDS[0], GROUNDS[-1], 41)  # the planned grounds and three interior ones between each
    values, periods = interval_values(problem, ref.flight_us, grid)
    assert values.max() == pytest.approx(ref.worst_cost, rel=1e-9)
    assert int(values.argmax()) == 0 and ref.worst_cost == pytest.approx(ref.costs[0], rel=1e-12)
    interior = np.ones(len(grid), bool)
    interior[::10] = False
    assert np.all(values[interior] < ref.worst_cost)
    assert len(set(periods)) >= 3  # interior grounds land in periods between the planned ones


def test_reference_is_a_local_minimax_of_the_flight_controls(reference):
    """An a-posteriori check independent of SLSQP's report: small random changes of the shared flight controls
    (each ground's stance controls re-optimised) never lower the worst case."""
    problem, ref = reference
    inner = StanceOptimum(problem)
    rng = np.random.default_rng(0)
    active = max(ref.touchdown_indices) + 1
    for _ in range(6):
        du = np.zeros_like(ref.flight_us)
        du[:active] = 1e-3 * rng.standard_normal((active, problem.nu))
        worst = max(inner.solve(ref.flight_us + du, h, ref.stance_us[s])[0] for s, h in enumerate(GROUNDS))
        assert worst >= ref.worst_cost - 1e-12
