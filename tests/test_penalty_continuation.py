"""The refinement's penalty continuation: where a limit still breaks at a d the robust solve planned for, every
exterior penalty weighs more and the plan is solved again (rh_ddp.penalties.with_penalties_scaled); the penalties
themselves hold a margin inside their limits; and a refinement round that breaks the limits less is kept even
when it costs more (rh_ddp.plan.verify_and_refine)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from rh_ddp.closed_loop_limits import Limit
from rh_ddp.costs import QuadraticRunningCost
from rh_ddp.double_integrator import double_integrator_problem
from rh_ddp.legged import (CONTACT_FORCE_MARGIN, ContactForceBarrier, ContactForceLimits, ContactForcePenalty,
                           ManifoldRunningCost, MultibodyState)
from rh_ddp.plan import verify_and_refine
from rh_ddp.problem import HybridProblem, StageNode
from rh_ddp.solver import SolveResult, SolverOptions, SolverStatus, solve
from rh_ddp.speed_limits import StateSpeedPenalty
from rh_ddp.penalties import PENALTY_GROWTH, task_cost, with_penalties_scaled, without_penalties
from rh_ddp.verify import verify

from test_contact_forces import MODES

LIMIT, RESET = 0.6, 30  # |v| <= LIMIT after the reset of the double integrator (d in [-0.5, 0.5] adds 0.5 + d)


def _speed_limited(weight: float) -> HybridProblem:
    """The double integrator with a speed penalty on the stage nodes after its reset: one trajectory with gains
    cannot know d before the reset, so the vertex d = -0.5 (no velocity added) is where the plan's speed is worst."""
    problem = double_integrator_problem(horizon=60, reset_step=RESET)
    after = problem.nodes[RESET + 1]
    limited = StageNode(after.dynamics, StateSpeedPenalty(after.cost, 1, 1, [0], [LIMIT], weight=weight, margin=0.0),
                        after.control_bounds)
    nodes = [limited if k > RESET else node for k, node in enumerate(problem.nodes)]
    return HybridProblem(problem.x0, nodes, problem.terminal_cost, problem.constraints)


def _speed(rollouts):
    v = np.abs(rollouts.xs[:, RESET + 1:, 1])
    return v.max(axis=1) / LIMIT, RESET + 1 + v.argmax(axis=1)


SPEED = Limit("max_speed", "speed", 1.0, True, 1e-3, "a test", _speed)


def test_scaled_multiplies_every_exterior_penalty_and_leaves_the_base_and_the_original():
    base = QuadraticRunningCost(np.diag([0.01, 0.01]), [[2.5]])
    inner = StateSpeedPenalty(base, 1, 1, [0], [LIMIT], weight=3.0, margin=0.0)
    outer = StateSpeedPenalty(inner, 1, 1, [0], [2 * LIMIT], weight=5.0, margin=0.0)
    x, u = np.array([0.0, 2.0]), np.array([0.1])  # beyond both limits
    heavier = outer.scaled(10.0)
    assert (heavier.weight, heavier.base.weight, outer.weight, inner.weight) == (50.0, 30.0, 5.0, 3.0)
    assert heavier.base.base is base
    penalty = outer.value(x, u) - base.value(x, u)
    assert penalty > 0 and np.isclose(heavier.value(x, u) - base.value(x, u), 10.0 * penalty)
    l_x = outer.derivatives(x[None], u[None])[0] - base.derivatives(x[None], u[None])[0]
    np.testing.assert_allclose(heavier.derivatives(x[None], u[None])[0] - base.derivatives(x[None], u[None])[0],
                               10.0 * l_x)


def test_a_barrier_keeps_its_weight_and_holds_the_cone_itself():
    mode, x, u = MODES["solo12 point feet"](True)
    base = ManifoldRunningCost(MultibodyState(mode.model), np.eye(MultibodyState(mode.model).ndx), np.eye(mode.nu), x)
    limits = ContactForceLimits(friction=0.5)
    barrier = ContactForceBarrier(base, mode, limits)
    assert barrier.scaled(10.0).weight == barrier.weight and barrier.margin == 0.0
    penalty = ContactForcePenalty(base, mode, limits)
    assert penalty.scaled(10.0).weight == 10.0 * penalty.weight


def test_the_contact_force_penalty_holds_its_margin_inside_the_cone():
    """A force on the face of the cone of μ breaks the penalty's cone of (1 − ε) μ, and one inside that holds (at a
    normal force far above the apex the penalty raises to η s: tests/test_contact_forces.py checks the apex)."""
    mode, x, u = MODES["solo12 point feet"](True)
    state = MultibodyState(mode.model)
    base = ManifoldRunningCost(state, np.eye(state.ndx), np.eye(mode.nu), x)
    mu = 0.5
    cost = ContactForcePenalty(base, mode, ContactForceLimits(friction=mu))
    free = ContactForcePenalty(base, mode, ContactForceLimits(friction=mu), margin=0.0, normal_margin=0.0)
    n = len(mode.contact_frames)
    for ratio, held, held_free in ((1.0, False, True), (1.0 - 1.5 * CONTACT_FORCE_MARGIN, True, True)):
        f = np.tile([100.0 * ratio * mu / math.sqrt(2.0), 0.0, 100.0], n)  # on (or inside) a face of μ's pyramid
        assert bool(np.all(cost.C @ f + cost.c >= -1e-12)) is held
        assert bool(np.all(free.C @ f + free.c >= -1e-12)) is held_free
    with pytest.raises(Exception, match="margin"):
        ContactForcePenalty(base, mode, ContactForceLimits(friction=mu), margin=1.0)


def test_with_penalties_scaled_keeps_the_segments_and_is_none_without_penalties():
    assert with_penalties_scaled(double_integrator_problem(horizon=60, reset_step=RESET)) is None
    problem = _speed_limited(1.0)
    heavier = with_penalties_scaled(problem)
    assert len(heavier.segments) == len(problem.segments) and heavier.horizon == problem.horizon
    weights = {node.cost.weight for node in heavier.nodes if node.has_control and hasattr(node.cost, "weight")}
    assert weights == {PENALTY_GROWTH}
    np.testing.assert_array_equal(heavier.x0, problem.x0)


def test_a_limit_broken_at_a_planned_vertex_raises_the_penalties_and_the_kept_plan_breaks_it_less():
    problem = _speed_limited(1.0)
    options = SolverOptions(max_iter=50)
    first = solve(problem, options=options)
    grid = problem.disturbance_set.grid(3)
    before = verify(problem, first.policy, [SPEED], grid)
    (_, value, d, _), = before.violations()
    assert value > 1.1 and np.allclose(np.abs(d), 0.5)  # at a vertex: no scenario to add
    config = SimpleNamespace(problem=problem, refine_rounds=3, rh_options=options, falls=None,
                             feedback="auto", nominal_tie_break=False)
    results = {"rh-ddp": first}
    found, record = verify_and_refine(config, results, [SPEED], grid)
    assert record["added_scenarios"] == [] and record["penalty_rounds"] and record["penalty_growth"] == PENALTY_GROWTH
    assert record["rounds_kept"] >= 1 and results["rh-ddp"] is not first
    after = found["rh-ddp"].worst_of(SPEED)[0]
    assert after < value  # the price went up, the plan kept breaks the limit less (and may cost more)


def test_without_penalties_gives_the_task_cost_of_the_same_rollouts():
    from rh_ddp.rollout import evaluate

    problem = _speed_limited(1.0)
    result = solve(problem, options=SolverOptions(max_iter=50))
    ds = problem.disturbance_set.grid(3)
    task = without_penalties(problem)
    penalised, plain = evaluate(problem, result.policy, ds), evaluate(task, result.policy, ds)
    np.testing.assert_array_equal(penalised.xs, plain.xs)
    # the task without its penalty is the double integrator itself: the same closed loops cost the same there
    unchanged = double_integrator_problem(horizon=60, reset_step=RESET)
    np.testing.assert_allclose(plain.costs, evaluate(unchanged, result.policy, ds).costs, rtol=1e-12)
    assert np.all(penalised.costs >= plain.costs) and np.any(penalised.costs > plain.costs + 1e-6)
    assert task_cost(task.nodes[RESET + 1].cost) is task.nodes[RESET + 1].cost
    assert without_penalties(unchanged) is unchanged


def _found(cost: float, speed: float) -> "Verification":
    """A verification of two points whose worst cost is ``cost`` and whose worst speed over its limit is ``speed``."""
    from rh_ddp.verify import Verification
    ds = np.array([[0.0], [0.5]])
    return Verification([SPEED], ds, np.array([0.5 * cost, cost]), {"max_speed": np.array([0.1, speed])},
                        {"max_speed": np.array([RESET + 1, RESET + 2])}, np.zeros(2, dtype=bool))


class Solved:
    """A solve's status alone, with SolveResult's own comparison of two solves' endings."""

    ended_as_well_as = SolveResult.ended_as_well_as

    def __init__(self, status: str):
        self.status = SolverStatus(status)
        self.converged = self.status is SolverStatus.CONVERGED


def solved(status: str) -> Solved:
    """A solve that ended with ``status`` (also tests/test_nominal_tie_break.py's)."""
    return Solved(status)


@pytest.mark.parametrize("status, previous, new, old, kept", [
    ("converged", "converged", (6.0, 0.9), (41.0, 0.9), True),
    ("converged", "converged", (42.0, 0.9), (41.0, 0.9), False),        # costs more, breaks nothing less
    ("failed", "max-iterations", (6.0, 0.9), (41.0, 0.9), False),       # a failed solve never replaces a plan
    ("max-iterations", "max-iterations", (40.0, 0.9), (41.0, 0.9), True),
    # an unconverged round over a converged plan: only verified lower by more than 1 %, holding every limit
    ("max-iterations", "converged", (6.73, 0.9), (41.2, 0.9), True),
    ("max-iterations", "converged", (40.9, 0.9), (41.2, 0.9), False),   # 0.7 % lower: within the tolerance
    ("max-iterations", "converged", (6.0, 1.05), (41.0, 1.2), True),    # breaks less a limit the converged one broke
    ("max-iterations", "converged", (45.0, 1.05), (41.0, 1.2), True),   # the limits decide first, then the cost
    ("max-iterations", "converged", (6.0, 1.3), (5.0, 1.2), False),     # breaks it further
])
def test_a_refinement_round_replaces_the_plan_before_it_only_when_it_verifies_better(status, previous, new, old,
                                                                                   kept):
    """rh_ddp.plan.keeps_round: a converged plan that holds its limits, whose verification found a worst case far
    above its scenarios', gives way to a round that stopped at its iteration cap only where that round verifies
    lower by more than COST_TOLERANCE; otherwise the better verification decides (limits first, then cost)."""
    from rh_ddp.plan import keeps_round
    assert keeps_round(solved(status), solved(previous), _found(*new), _found(*old)) is kept
