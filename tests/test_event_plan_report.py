"""The text `rh-ddp plan` prints for an event-triggered plan (rh_ddp.events.plan_report.format_terrain_report), checked
line by line on a report whose every field is known: the problem line, the table's columns (only the limits the
report holds; "vs bound" or "vs estimate"), the statuses (cut at 30 characters), the messages, the growth of an x0
error where it was measured, the per-ground bound and the cost on every evaluated ground, falls marked."""

from __future__ import annotations

import copy

import pytest

from rh_ddp.events.plan_report import format_terrain_report


def _row(cost, fell=False):
    return {"cost": cost, "fell": fell}


REPORT = {
    "problem": {"config": "examples/x.toml", "robot": "solo12", "ground_offset": [-0.02, 0.015], "ground_height": 0.0,
                "dt": 0.01, "flight_periods": 14, "stance_periods": 40, "level_feet_weight": 1e5,
                "planned_offsets": [-0.02, 0.0, 0.015], "evaluated_offsets": [-0.02, 0.0, 0.015],
                "fall_rule": {"min_base_height": 0.12, "max_tilt": 0.6}},
    "results": {
        "nominal": {"status": "limits-violated: friction 1.5 (limit 1) at -2.0 cm", "falls": 1, "evaluated": 3,
                    "worst_cost": 34.83, "worst_offset": -0.02, "mean_cost": 20.123456, "planned_worst_cost": 12.6,
                    "limits": {"max_torque_ratio": 0.5, "max_friction_ratio": 1.5}, "bound_ratio": 3.3,
                    "iterations": 12, "message": "the nominal's message",
                    "perturbation_growth": {"size": 1e-6, "at_first_touchdown": 12.5, "at_end": 0.25,
                                            "directions": 8},
                    "rows": [_row(34.83, fell=True), _row(12.6), _row(11.0)]},
        "rh-terrain": {"status": "converged", "falls": 0, "evaluated": 3, "worst_cost": 10.5487, "worst_offset": 0.015,
                       "mean_cost": 10.1, "planned_worst_cost": 10.5487, "limits": {"max_torque_ratio": 0.9,
                                                                                    "max_friction_ratio": 0.7},
                       "bound_ratio": 1.0, "iterations": 30, "message": "the robust plan's message",
                       "perturbation_growth": {"size": 1e-6, "at_first_touchdown": None, "at_end": None,
                                               "directions": 8},
                       "rows": [_row(10.5), _row(10.2), _row(10.5487)]},
    },
    "bound": {"kind": "lower bound", "value": 10.5486,
              "per_ground": [{"offset": -0.02, "status": "converged", "cost": 10.5486},
                             {"offset": 0.0, "status": "converged", "cost": 9.0},
                             {"offset": 0.015, "status": "max-iterations", "cost": 9.5}]},
    "out": "plan.npz",
}


def _lines(report=REPORT):
    return format_terrain_report(report).splitlines()


def test_the_problem_line_says_the_interval_the_step_and_the_fall_rule():
    first, second = _lines()[:2]
    assert first.startswith("rh-ddp plan examples/x.toml: solo12, a landing onto ground of uncertain height 0 m + "
                            "[-2.0, +1.5] cm")
    assert "dt = 0.01 s, up to 14 flight periods, 40 stance periods after the contact, level-feet weight 100000 per m^2" in first
    assert "the worst case over 3 grounds in the interval" in second and "on 3 grounds in it" in second
    assert second.endswith(", a fall: min_base_height 0.12, max_tilt 0.6")
    no_rule = copy.deepcopy(REPORT)
    no_rule["problem"]["fall_rule"] = {}
    assert "a fall" not in _lines(no_rule)[1]


def test_the_table_has_the_limits_the_report_holds_and_the_bounds_kind():
    lines = _lines()
    head = next(line for line in lines if line.startswith("| method"))
    assert head == ("| method | status | falls | worst cost (at cm) | mean cost | planned worst | |u|/limit | "
                    "|f_t|/μf_n | vs bound |")
    assert lines[lines.index(head) + 1] == "|" + "---|" * 9
    nominal = lines[lines.index(head) + 2]
    robust = lines[lines.index(head) + 3]
    assert nominal == ("| nominal | limits-violated: friction 1... | 1/3 | 34.8300 (-2.0) | 20.1235 | 12.6000 | "
                       "0.500 | 1.500 | 3.3000 |")
    assert robust == "| rh-terrain | converged | 0/3 | 10.5487 (+1.5) | 10.1000 | 10.5487 | 0.900 | 0.700 | 1.0000 |"
    estimate = copy.deepcopy(REPORT)
    estimate["bound"]["kind"] = "estimate"
    assert next(line for line in _lines(estimate) if line.startswith("| method")).endswith("| vs estimate |")
    unbounded = copy.deepcopy(REPORT)
    unbounded["bound"] = None
    lines = _lines(unbounded)
    assert next(line for line in lines if line.startswith("| method")).endswith("| |f_t|/μf_n |")
    assert not any(line.startswith("per-ground") for line in lines)


@pytest.mark.parametrize("length", [29, 30, 31])
def test_a_status_is_cut_past_thirty_characters(length):
    report = copy.deepcopy(REPORT)
    report["results"]["rh-terrain"]["status"] = "x" * length
    row = next(line for line in _lines(report) if line.startswith("| rh-terrain"))
    shown = row.split(" | ")[1]
    assert shown == ("x" * length if length <= 30 else "x" * 27 + "...")


def test_the_messages_the_growth_the_bound_and_every_ground():
    lines = _lines()
    assert "nominal: limits-violated: friction 1.5 (limit 1) at -2.0 cm: 12 iterations, the nominal's message" in lines
    assert "rh-terrain: converged: 30 iterations, the robust plan's message" in lines
    growth = [line for line in lines if "grows" in line]
    assert growth == ["nominal: an x0 error of 1e-06 grows 12.5x by the touchdown and 0.25x by the end (worst of 8 "
                      "directions, the nominal ground)"]
    bound = next(line for line in lines if line.startswith("per-ground"))
    assert bound.startswith("per-ground lower bound (each planned ground known in advance")
    assert bound.endswith(": 10.5486 (-2.0 cm converged 10.5486, +0.0 cm converged 9.0000, "
                          "+1.5 cm max-iterations 9.5000)")
    at = lines.index("per ground (offset cm: nominal, rh-terrain cost, FALL where it fell):")
    assert lines[at + 1:at + 4] == ["   -2.0: 34.8300 FALL  10.5000", "   +0.0: 12.6000  10.2000",
                                    "   +1.5: 11.0000  10.5487"]
    assert lines[-1] == "result: plan.npz"


def test_offsets_are_written_in_centimetres_with_their_sign():
    report = copy.deepcopy(REPORT)
    report["problem"]["ground_offset"] = [-0.2, 0.3]
    report["results"]["rh-terrain"]["worst_offset"] = None
    lines = _lines(report)
    assert "[-20.0, +30.0] cm" in lines[0]
    assert next(line for line in lines if line.startswith("| rh-terrain")).split(" | ")[3] == "10.5487 (-)"
