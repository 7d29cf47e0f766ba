"""The status rule's thresholds at their documented values, written as numbers (issue 36.3: the bound's margin moved
from 1 % to 10 % got past tests that compared against the module's own constant, and past parameter cases that
jumped from 1.009 to 1.2): each threshold's value is checked on both sides of its edge, so moving any of them fails.

- a plan within 1 % of the lower bound is "converged" whatever its solver said (``judge_against_bound``);
- beyond 1.5 times the bound the message says the feedback cannot absorb the disturbance;
- a verified worst case below the bound by more than a relative 1e-9 makes the bound an estimate;
- a limit holds up to 0.1 % beyond it (``closed_loop_limits.RATIO_TOLERANCE``), judged by ``judge_verification``.
"""

from __future__ import annotations

import numpy as np
import pytest

from rh_ddp.closed_loop_limits import Limit
from rh_ddp.plan import judge_against_bound, judge_verification
from rh_ddp.verify import Verification

BOUND = 3.0


def _record(status: str, ratio: float) -> dict:
    return {"status": status, "message": "the solver's words", "worst_cost": BOUND * ratio}


@pytest.mark.parametrize("ratio, converged", [(1.0, True), (1.005, True), (1.0099, True), (1.01, True),
                                              (1.0101, False), (1.02, False), (1.05, False), (1.099, False)])
def test_within_one_percent_of_the_bound_is_converged_and_not_a_hair_beyond(ratio, converged):
    record = _record("max-iterations", ratio)
    judge_against_bound(record, BOUND)
    assert (record["status"] == "converged") == converged
    if converged:
        assert record["solver_status"] == "max-iterations"
        assert f"within {100 * (ratio - 1):.2f} % of the lower bound" in record["message"]
    else:
        assert record["status"] == "max-iterations" and "solver_status" not in record


@pytest.mark.parametrize("ratio, far", [(1.2, False), (1.5, False), (1.5001, True), (3.0, True)])
def test_beyond_one_and_a_half_times_the_bound_the_message_says_so(ratio, far):
    record = _record("converged", ratio)
    judge_against_bound(record, BOUND)
    assert ("the feedback policy cannot absorb this disturbance" in record["message"]) == far
    assert record["status"] == "converged" and record["bound_ratio"] == pytest.approx(ratio, rel=1e-15)


def _bound_with_verified(monkeypatch, verified_ratio: float) -> dict:
    from types import SimpleNamespace

    from rh_ddp import plan as plan_module
    from rh_ddp.lower_bound import VertexBounds

    monkeypatch.setattr(plan_module, "vertex_bounds",
                        lambda *a, **k: VertexBounds(np.array([BOUND, 1.0]), np.array([True, True])))
    config = SimpleNamespace(lower_bound=True, hs_options=None,
                             problem=SimpleNamespace(scenario_vertices=lambda: np.zeros((2, 1))))
    records = {"hs-ddp": _record("max-iterations", 1.0), "rh-ddp": _record("max-iterations", verified_ratio)}
    records["rh-ddp"]["verified_worst"] = {"cost": BOUND * verified_ratio}
    return plan_module.lower_bound(config, {"rh-ddp": None, "hs-ddp": None}, records)


@pytest.mark.parametrize("verified_ratio, kind", [(1.0, "bound"), (1.0 - 0.5e-9, "bound"), (1.0 - 2e-9, "estimate"),
                                                  (0.999, "estimate")])
def test_a_verified_worst_below_the_bound_by_more_than_1e_9_makes_it_an_estimate(monkeypatch, verified_ratio,
                                                                                   kind):
    assert _bound_with_verified(monkeypatch, verified_ratio)["lower_bound_kind"] == kind


def _found(value: float, bound: float = 1.0) -> Verification:
    from rh_ddp.closed_loop_limits import RATIO_TOLERANCE

    limit = Limit("max_torque_ratio", "torque", bound, True, RATIO_TOLERANCE, "a test", lambda r: None)
    return Verification([limit], np.zeros((1, 1)), np.ones(1), {limit.name: np.array([value])},
                        {limit.name: np.array([0])}, np.zeros(1, dtype=bool))


@pytest.mark.parametrize("value, holds", [(0.999, True), (1.0009, True), (1.001, True), (1.00101, False),
                                          (1.01, False)])
def test_a_ratio_limit_holds_to_a_tenth_of_a_percent(value, holds):
    record = {"status": "converged", "message": "", "worst_cost": 1.0}
    judge_verification(record, _found(value))
    assert (record["status"] == "converged") == holds and record["verified"] == holds


@pytest.mark.parametrize("violation, converged", [(0.0, True), (1e-4, True), (1.0001e-4, False), (2.36e-4, False)])
def test_a_converged_tree_whose_returned_policy_breaks_its_constraints_is_constraints_violated(violation,
                                                                                               converged):
    """The scenario tree's status judges the policy it returns (executed_outcome): converged only while that
    policy's closed-loop leaves hold the constraints to the tolerance; the message names the violation."""
    from rh_ddp.solvers.base import SolverStatus, executed_outcome

    status, message = executed_outcome(SolverStatus.CONVERGED, "accepted reduction below tolerance", violation, 1e-4)
    assert (status is SolverStatus.CONVERGED) == converged
    assert ("holds the constraints only to" in message) == (not converged)
    if not converged:
        assert status is SolverStatus.CONSTRAINTS_VIOLATED and f"{violation:.3g}" in message
        assert status.value == "constraints-violated"  # (the value a result file stores and io reads back)
    # a solve that did not converge keeps its own status and message
    assert executed_outcome(SolverStatus.FAILED, "x", 1.0, 1e-4) == (SolverStatus.FAILED, "x")


def test_every_status_a_solve_can_end_with_round_trips_through_a_result_file(tmp_path):
    """A result file stores a status by its value and reads it back as the same status, constraints-violated
    included; a solve that stopped at its cap keeps max-iterations whatever its returned policy holds."""
    from rh_ddp import SolverOptions, double_integrator_problem, solve
    from rh_ddp.io import load_result, save_result
    from rh_ddp.solvers.base import SolverStatus, executed_outcome

    assert executed_outcome(SolverStatus.MAX_ITERATIONS, "m", 1.0, 1e-4) == (SolverStatus.MAX_ITERATIONS, "m")
    result = solve(double_integrator_problem(robust=False, horizon=20, reset_step=16),
                   options=SolverOptions(max_iter=3))
    for status in SolverStatus:
        result.status = status
        path = save_result(tmp_path / f"{status.value}.npz", result)
        assert load_result(path)[0].status is status
