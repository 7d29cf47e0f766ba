"""Honest statuses (issue 29.4, 34.7 and 34.11): a trot that pulls on the ground is not "converged", a plan that is
not converged exits 3 with its report and result file written, batch marks it "not converged" with the limit
columns, the status rule at the edges of its thresholds, bounded table cells, and [solver.hs] policy refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rh_ddp import cli
from rh_ddp.closed_loop_limits import Limit
from rh_ddp.config import ConfigError, parse_config
from rh_ddp.demos.common import CELL_WIDTH, cell, format_table
from rh_ddp.plan import AT_BOUND, judge_against_bound, judge_verification
from rh_ddp.verify import Verification

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _edit(text: str, old: str, new: str) -> str:
    assert text.count(old) == 1, old
    return text.replace(old, new)


def short_trot() -> str:
    """examples/solo12_trot.toml with its contact forces measured but not held (``[limits] contact_forces = false``),
    10 steps after the second touchdown, a 2 x 2 x 2 x 2 grid, no bound and no refinement: a few seconds."""
    text = (EXAMPLES / "solo12_trot.toml").read_text()
    text = _edit(text, "horizon = 70", "horizon = 40")
    text = _edit(text, "max_iter = 100", "max_iter = 15")
    text = _edit(text, "[solver]\n", "[limits]\ncontact_forces = false  # measured (and judged), not held\n\n"
                                     "[solver]\n")
    return _edit(text, "grid = 3 ", "grid = 2\nlower_bound = false\nrefine_rounds = 0 ")


@pytest.fixture(scope="module")
def trot(tmp_path_factory):
    folder = tmp_path_factory.mktemp("trot")
    cfg = folder / "trot.toml"
    cfg.write_text(short_trot())
    return cfg, folder


@pytest.mark.slow
def test_a_trot_that_pulls_on_the_ground_is_refused_as_converged_and_exits_3(trot, capsys):
    cfg, folder = trot
    out = folder / "r.npz"
    assert cli.main(["plan", str(cfg), "--out", str(out), "--json"]) == cli.EXIT_NOT_CONVERGED == 3
    report = json.loads(capsys.readouterr().out)
    assert out.is_file() and report["converged"] is False  # the report and the result file are written
    for method, r in report["results"].items():
        limits = r["limits"]
        assert "min_normal_force" in limits["limits_in_force"] and limits["min_normal_force"] < 0  # it pulls
        assert r["status"] != "converged" and "limits-violated: " in r["status"] and "normal force" in r["status"]
        assert r["verified"] is False and "limit 0" in r["status"]
        assert "not held by the solves" in r["limits_source"]["min_normal_force"]["from"]


@pytest.mark.slow
def test_a_plan_whose_rollouts_fall_says_how_many_of_the_points_tried(tmp_path):
    """Slow (marked slow, run in CI; some 20 s beside another job): a whole plan of the short trot, whose every
    verification point falls under an impossible fall rule."""
    from rh_ddp.plan import plan

    cfg = tmp_path / "falls.toml"  # a fall rule no rollout can meet: every step of a trot tilts the base a little
    cfg.write_text(_edit(short_trot(), "max_tilt = 0.6", "max_tilt = 1e-9"))   # (x0 is level: 0 is no fall)
    report = plan(cfg, tmp_path / "r.npz")
    assert report["converged"] is False
    for r in report["results"].values():
        tried = r["verified_worst"]["points_tried"]
        assert r["verified_worst"]["falls"] == tried and r["falls"] == report["problem"]["grid_points"]
        assert f"falls: {tried} of {tried}" in r["status"] and r["verified"] is False


@pytest.mark.slow
def test_batch_marks_a_plan_that_is_not_converged_so_and_shows_the_limit_columns(trot):
    from rh_ddp import batch

    cfg, folder = trot
    summary = batch.run_batch([cfg], folder / "batch", workers=1)
    task, = summary["tasks"]
    assert task["status"] == batch.NOT_CONVERGED != batch.PLANNED and "limits-violated" in task["reason"]
    assert summary["counts"][batch.NOT_CONVERGED] == 1 and summary["converged"] is False
    text = batch.format_summary(summary)
    assert "min f_n" in text and "|f_t|/μf_n" in text and " planned  " not in text
    assert max(len(line) for line in text.splitlines()[:4]) < 200
    for m in task["methods"].values():
        assert m["limits"]["min_normal_force"] < 0


@pytest.mark.slow
def test_rh_ddp_batch_exits_3_when_a_task_is_not_converged(trot, capsys):
    cfg, folder = trot
    assert cli.main(["batch", str(cfg), "--out", str(folder / "cli_batch"), "--workers", "1", "--json"]) == 3
    summary = json.loads(capsys.readouterr().out)
    assert [t["status"] for t in summary["tasks"]] == ["not converged"] and summary["converged"] is False
    assert (folder / "cli_batch" / "batch_summary.json").is_file()


# -- the status rule at the edges of its thresholds ------------------------------------------------------------------
def _found(values: list[float], bound: float = 1.0, tolerance: float = 1e-3, fell=None) -> Verification:
    limit = Limit("max_friction_ratio", "friction", bound, True, tolerance, "a test", lambda r: None)
    ds = np.linspace(-1, 1, len(values))[:, None]
    return Verification([limit], ds, np.ones(len(values)), {limit.name: np.array(values)},
                        {limit.name: np.arange(len(values))},
                        np.zeros(len(values), dtype=bool) if fell is None else np.array(fell))


def _record(status: str = "converged", worst: float = 1.0) -> dict:
    return {"status": status, "message": "the solver's words", "worst_cost": worst}


@pytest.mark.parametrize("value, holds", [(1.0, True), (1.001, True), (1.0011, False), (1.57, False)])
def test_a_limit_holds_up_to_its_tolerance_and_not_beyond(value, holds):
    record = _record()
    judge_verification(record, _found([0.2, value, 0.5]))
    assert (record["status"] == "converged") == holds and record["verified"] == holds
    if not holds:
        assert record["status"].startswith("limits-violated: friction ") and "at d=(+0)" in record["status"]
        assert record["status"].endswith("step 1") and record["solver_status"] == "converged"


def test_a_lower_limit_and_falls_are_named():
    limit = Limit("min_normal_force", "normal force", 0.0, False, 0.01, "a test", lambda r: None)
    found = Verification([limit], np.zeros((3, 1)), np.ones(3), {limit.name: np.array([5.0, -0.011, -0.009])},
                         {limit.name: np.array([3, 4, 5])}, np.array([True, False, True]))
    record = _record("max-iterations")
    judge_verification(record, found)
    assert record["status"] == ("max-iterations; limits-violated: normal force -0.011 N (limit 0) at d=(+0), step 4; "
                                "falls: 2 of 3")
    assert record["solver_status"] == "max-iterations"


@pytest.mark.parametrize("ratio, converged", [(1.0, True), (1.0 + AT_BOUND, True), (1.0 + AT_BOUND + 1e-9, False),
                                              (1.2, False)])
def test_the_bound_judges_a_status_within_1_percent_and_not_beyond(ratio, converged):
    record = _record("max-iterations", worst=3.0 * ratio)
    judge_against_bound(record, 3.0)
    assert (record["status"] == "converged") == converged
    assert record["bound_ratio"] == pytest.approx(ratio, rel=1e-15)


def test_neither_an_estimate_nor_a_broken_limit_is_judged_converged_by_the_bound():
    record = _record("max-iterations", worst=3.0)
    judge_against_bound(record, 3.0, judge=False)  # an estimate judges nothing
    assert record["status"] == "max-iterations"
    record = _record("max-iterations", worst=3.0)
    judge_verification(record, _found([2.0]))
    judge_against_bound(record, 3.0)
    assert record["status"].startswith("max-iterations; limits-violated")


def test_a_plan_that_misses_its_touchdown_constraint_is_not_judged_converged_by_the_bound():
    """Within 1 % of the bound but with the stored policy's touchdown 4.2 mm off the ground (the four-step trot's
    refinement round at its iteration cap): the status stays the solver's; at the tolerance it is judged."""
    from rh_ddp.constraints import ConstraintOptions
    record = dict(_record("max-iterations", worst=3.0), constraint_violation=0.0042)
    judge_against_bound(record, 3.0)
    assert record["status"] == "max-iterations" and "solver_status" not in record
    record = dict(_record("max-iterations", worst=3.0), constraint_violation=ConstraintOptions.tol)
    judge_against_bound(record, 3.0)
    assert record["status"] == "converged"
    # the solver's own word that the policy it returned breaks its constraints is never overruled by the bound
    record = dict(_record("constraints-violated", worst=3.0), constraint_violation=0.0)
    judge_against_bound(record, 3.0)
    assert record["status"] == "constraints-violated" and "solver_status" not in record


# -- tables and config -------------------------------------------------------------------------------------------
def test_every_table_cell_has_a_bounded_width():
    huge = -1.2345e250
    assert len(cell(huge, ".2f")) <= CELL_WIDTH and float(cell(huge, ".2f")) == pytest.approx(huge, rel=1e-2)
    assert cell(None) == "-" and cell(float("inf")) == "inf" and cell(float("nan")) == "nan"
    assert cell(3.14159, ".2f") == "3.14"
    record = {"worst_cost": huge, "worst_d": [huge, 0.1], "nominal_cost": 1e300, "iterations": 3,
              "solve_time_s": 1e200, "status": "limits-violated: " + "x" * 500}
    table = format_table({"hs-ddp": record, "rh-ddp": dict(record)}, {"rh-ddp": {"min f_n [N]": f"{huge:.2f}"}})
    assert max(len(line) for line in table.splitlines()) < 200


def test_solver_hs_policy_adaptive_is_refused_naming_the_key():
    text = _edit(short_trot(), "[evaluation]", "[solver.hs]\npolicy = \"adaptive\"\n\n[evaluation]")
    with pytest.raises(ConfigError, match=r"\[solver.hs\] policy = 'adaptive'") as e:
        parse_config(text, base_dir=EXAMPLES)
    assert str(e.value).count(". ") == 0


def _bound_of(monkeypatch, costs, exact, records):
    from types import SimpleNamespace

    from rh_ddp import plan as plan_module
    from rh_ddp.lower_bound import VertexBounds

    monkeypatch.setattr(plan_module, "vertex_bounds",
                        lambda *a, **k: VertexBounds(np.array(costs), np.array(exact, dtype=bool)))
    config = SimpleNamespace(lower_bound=True, hs_options=None,
                             problem=SimpleNamespace(scenario_vertices=lambda: np.zeros((len(costs), 1))))
    return plan_module.lower_bound(config, {"rh-ddp": None, "hs-ddp": None}, records)


def test_a_plan_verified_below_the_bound_makes_it_an_estimate_that_judges_nothing(monkeypatch):
    records = {"hs-ddp": _record("max-iterations", worst=5.0), "rh-ddp": _record("max-iterations", worst=4.9)}
    records["rh-ddp"]["verified_worst"] = {"cost": 4.9}
    bound = _bound_of(monkeypatch, [5.0, 3.0], [True, True], records)
    assert bound["lower_bound_kind"] == "estimate" and "rh-ddp verified below it" in bound["estimate_because"]
    assert [r["status"] for r in records.values()] == ["max-iterations", "max-iterations"]  # not judged


def test_a_vertex_without_a_converged_feasible_solve_makes_the_bound_an_estimate(monkeypatch):
    records = {"hs-ddp": _record("max-iterations", worst=5.0), "rh-ddp": _record("max-iterations", worst=5.0)}
    bound = _bound_of(monkeypatch, [5.0, 3.0], [True, False], records)
    assert bound["lower_bound_kind"] == "estimate" and bound["vertex_exact"] == [True, False]
    assert "vertices [1]" in bound["estimate_because"] and records["rh-ddp"]["status"] == "max-iterations"
    records = {"hs-ddp": _record("max-iterations", worst=5.0), "rh-ddp": _record("max-iterations", worst=5.0)}
    bound = _bound_of(monkeypatch, [5.0, 3.0], [True, True], records)
    assert bound["lower_bound_kind"] == "bound" and records["rh-ddp"]["status"] == "converged"  # a bound judges


@pytest.mark.slow
def test_the_text_report_never_calls_an_estimate_a_bound(trot):
    from rh_ddp.plan import format_plan_report

    cfg, folder = trot
    from rh_ddp.plan import load_plan_results

    if not (folder / "r.npz").exists():  # (the first test of this file writes it)
        from rh_ddp.plan import plan

        plan(cfg, folder / "r.npz")
    _, metadata = load_plan_results(folder / "r.npz")
    report = metadata["report"]
    report["bound"] = {"vertex_optimal_costs": [9.0], "worst_case_lower_bound": 9.0, "lower_bound_kind": "estimate",
                       "estimate_because": "rh-ddp verified below it"}
    for r in report["results"].values():
        r["bound_ratio"] = 0.5
    text = format_plan_report(report)
    assert "lower bound" not in text and "estimate (not a bound: rh-ddp verified below it)" in text
    assert "vs estimate" in text and "vs bound" not in text
