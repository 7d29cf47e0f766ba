"""RH-DDP's nominal tie-break in ``rh-ddp plan`` (rh_ddp.nominal_tie_break, rh_ddp.plan.tie_break_round): among
plans of the same verified worst case, the one of lower nominal cost; kept only where its solve ended as well, it
breaks no limit further, falls no more, its verified worst case is within the tolerance and its nominal cost is
lower; skipped where it does not apply, and off by the config's key."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from rh_ddp.config import parse_config
from rh_ddp.nominal_tie_break import TIE_BREAK_TOLERANCE, applies, keeps_tie_break
from rh_ddp.plan import plan
from rh_ddp.rollout import evaluate
from rh_ddp.solver import SolverOptions
from rh_ddp.verify import Verification

from test_cli import planar_walker_config
from test_penalty_continuation import RESET, SPEED, solved


def _found(cost: float, speed: float = 0.9, falls: int = 0) -> Verification:
    fell = np.zeros(2, dtype=bool)
    fell[:falls] = True
    return Verification([SPEED], np.array([[0.0], [0.5]]), np.array([0.5 * cost, cost]),
                        {"max_speed": np.array([0.1, speed])}, {"max_speed": np.array([RESET + 1, RESET + 2])}, fell)


W = 14.583
WITHIN, BEYOND = W * (1 + 0.9 * TIE_BREAK_TOLERANCE), W * (1 + 1.1 * TIE_BREAK_TOLERANCE)


@pytest.mark.parametrize("status, previous, new, old, nominals, kept", [
    ("converged", "converged", _found(W), _found(W), (8.6, 10.8), True),
    ("converged", "converged", _found(WITHIN), _found(W), (8.6, 10.8), True),
    ("converged", "converged", _found(BEYOND), _found(W), (8.6, 10.8), False),     # the worst case decides
    ("converged", "converged", _found(W), _found(W), (10.9, 10.8), False),         # no lower nominal: no tie-break
    ("converged", "converged", _found(W), _found(W), (10.7, 10.8), False),         # 0.9 % lower: not worth a change
    ("max-iterations", "converged", _found(W), _found(W), (8.6, 10.8), False),     # a solve that ended worse
    ("max-iterations", "max-iterations", _found(W), _found(W), (8.6, 10.8), True),
    ("failed", "max-iterations", _found(W), _found(W), (8.6, 10.8), False),
    ("converged", "converged", _found(W, speed=1.01), _found(W), (8.6, 10.8), False),  # breaks a held limit
    ("converged", "converged", _found(W, speed=1.1), _found(W, speed=1.2), (8.6, 10.8), True),  # breaks it less
    ("converged", "converged", _found(W, falls=1), _found(W), (8.6, 10.8), False),  # falls more
])
def test_the_tie_break_is_kept_only_where_it_loses_nothing(status, previous, new, old, nominals, kept):
    assert keeps_tie_break(solved(status), solved(previous), new, old, *nominals) is kept


@pytest.mark.parametrize("feedback_new, feedback_old, kept", [
    ("contact-consistent", "contact-consistent", True),
    ("as-solved (the contact-consistent gains verified worse: worst cost 19.56 against 3.793)", "contact-consistent",
     False),  # the TALOS legs landing's tie-break: the same model cost, the solver's gains, falls in MuJoCo
    ("as-solved", "as-solved", True),
    ("contact-consistent", "as-solved (the contact-consistent gains verified worse)", True),
])
def test_the_tie_break_never_trades_contact_consistent_gains_for_the_solvers(feedback_new, feedback_old, kept):
    assert keeps_tie_break(solved("converged"), solved("converged"), _found(W), _found(W), 8.6, 10.8,
                           feedback_new, feedback_old) is kept


def _config(extra: str = ""):
    return parse_config(planar_walker_config(20, "[evaluation]\ngrid = 3\nlower_bound = false\n[solver]\nmax_iter = 40\n" + extra),
                        source="<walker>")


def test_the_tie_break_applies_to_the_epigraph_on_an_uncertain_d_without_a_nominal_weight():
    config = _config()
    ok = SimpleNamespace(status=SimpleNamespace(value="converged"), worst_cost=1.0)
    assert applies(config.problem, ok, config.rh_options)
    assert not applies(config.nominal_problem, ok, config.rh_options)                     # D = {0}
    assert not applies(config.problem, ok, SolverOptions(nominal_weight=0.1))            # the config's own weight
    assert not applies(config.problem, ok, SolverOptions(robust_model="lse"))            # the paper's model
    assert not applies(config.problem, SimpleNamespace(status=ok.status, worst_cost=np.inf), config.rh_options)
    assert not applies(config.problem, SimpleNamespace(status=SimpleNamespace(value="failed"), worst_cost=1.0),
                       config.rh_options)


def test_a_plan_reports_its_tie_break_and_keeps_it_only_within_the_tolerance(tmp_path, monkeypatch):
    """The walker plans with the tie-break on (the default) and off: the report records what the tie-break did,
    and the plan it keeps has the verified worst case of the minimax within the tolerance and a lower nominal cost
    at d = 0 (its stored policy rolled out again from the file); off, there is no record. About 20 s: two plans.
    The minimax's tree policy is compressed by the most exact fit here (the rule before least_changed), whose gains
    leave this walker's nominal 4 % above what the same worst case allows: the case a tie-break is for (with the
    default compression the minimax's own nominal is already within 1 % of the tie-break's, which is not kept)."""
    from rh_ddp.solvers import epigraph

    from test_robust_model import most_exact_fit

    monkeypatch.setattr(epigraph, "least_changed", most_exact_fit)
    off = _config("nominal_tie_break = false\n")
    report_off = plan("<walker>", tmp_path / "off.npz", config=off)
    assert report_off["results"]["rh-ddp"]["refinement"]["nominal_tie_break"] is None
    on = _config()
    report = plan("<walker>", tmp_path / "on.npz", config=on)
    tie = report["results"]["rh-ddp"]["refinement"]["nominal_tie_break"]
    assert tie is not None and tie["weight"] > 0
    rh, rh_off = report["results"]["rh-ddp"], report_off["results"]["rh-ddp"]
    assert tie["worst_before"] == pytest.approx(rh_off["verified_worst"]["cost"], rel=1e-12)
    assert tie["nominal_before"] == pytest.approx(rh_off["nominal_cost"], rel=1e-9)
    assert tie["kept"], tie  # this walker's minimax leaves its nominal 10 % above what the same worst case allows
    assert rh["verified_worst"]["cost"] <= tie["worst_before"] * (1 + TIE_BREAK_TOLERANCE)
    assert tie["nominal_after"] < tie["nominal_before"]
    assert rh["nominal_cost"] == pytest.approx(tie["nominal_after"], rel=1e-9)
    from rh_ddp.plan import load_plan_results
    results, _ = load_plan_results(tmp_path / "on.npz")
    again = evaluate(on.problem, results["rh-ddp"].policy, np.zeros((1, on.problem.nd))).costs[0]
    assert again == pytest.approx(rh["nominal_cost"], rel=1e-9)
