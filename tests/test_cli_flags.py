"""Each flag of ``rh-ddp demo double-integrator`` has its effect, and each JSON field holds the solver's own number
(issue 19: a CLI that ignored ``--beta`` passed every test, and fields were checked for presence only).

The CLI runs in a subprocess; the same solves are repeated here through the API (solves are bit-reproducible), so
every field is compared with what the solver and the closed-loop evaluation return."""

import json
import subprocess
import sys
import tempfile

import numpy as np
import pytest

from rh_ddp import DisturbanceSet, SolverOptions, double_integrator_problem, evaluate, solve

CASES = {
    # the flags tune the paper's log-sum-exp RH-DDP, named (the demo's default is the epigraph)
    "defaults": (["--robust-model", "lse"],
                 dict(x0=(-0.4162, -1.2591), beta_rule="tight", alpha0=1.0, alpha_growth=10.0, max_iter=200)),
    "paper-beta-annealed": (["--robust-model", "lse", "--beta", "paper", "--alpha0", "1e-3", "--alpha-growth", "2", "--max-iter", "40",
                             "--x0", "0.3", "0.8"],
                            dict(x0=(0.3, 0.8), beta_rule="paper", alpha0=1e-3, alpha_growth=2.0, max_iter=40)),
}


def _cli_report(args, out):
    proc = subprocess.run([sys.executable, "-P", "-m", "rh_ddp.cli", "demo", "double-integrator", "--json",
                           "--out", str(out), *args], capture_output=True, text=True, cwd=tempfile.gettempdir(),
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.fixture(scope="module", params=list(CASES))
def case(request, tmp_path_factory):
    args, expect = CASES[request.param]
    report = _cli_report(args, tmp_path_factory.mktemp(request.param))
    robust = double_integrator_problem(expect["x0"])
    nominal = robust.with_disturbances(DisturbanceSet.nominal(1))
    hs = solve(nominal, options=SolverOptions(max_iter=expect["max_iter"]))
    rh = solve(robust, options=SolverOptions(robust_model="lse", beta_rule=expect["beta_rule"], alpha0=expect["alpha0"],
                                             alpha_growth=expect["alpha_growth"], max_iter=expect["max_iter"]))
    return report, expect, robust, {"hs-ddp": hs, "rh-ddp": rh}


@pytest.mark.slow
def test_problem_fields_echo_the_flags(case):
    report, expect, robust, _ = case
    p = report["problem"]
    assert p["x0"] == list(expect["x0"])
    assert p["beta_rule"] == expect["beta_rule"]
    assert p["alpha0"] == expect["alpha0"] and p["alpha_growth"] == expect["alpha_growth"]
    assert p["horizon"] == robust.horizon and p["reset_step"] == robust.reset_steps[0]


def test_result_fields_are_the_solvers_numbers(case):
    report, _, robust, results = case
    ds = robust.disturbance_set.grid(101)
    assert np.array_equal(np.array(report["grid"]["d"]), ds)
    i0 = int(np.flatnonzero(ds[:, 0] == 0.0)[0])
    for method, result in results.items():
        r = report["results"][method]
        ev = evaluate(robust, result.policy, ds)
        assert r["status"] == result.status.value and r["message"] == result.message
        assert r["iterations"] == result.iterations
        assert r["final_alpha"] == result.alpha
        assert r["vertex_costs"] == result.vertex_costs.tolist() and r["vertices"] == result.vertices.tolist()
        assert report["grid"][method] == ev.costs.tolist()
        assert r["worst_cost"] == ev.worst_cost and r["worst_d"] == ev.worst_d.tolist()
        assert r["nominal_cost"] == ev.costs[i0]  # the grid point d = 0, not a neighbour


def test_the_flags_change_the_robust_solve():
    """The paper's β with α0 = 1e-3 and slow annealing is a different solve from the default one (README table)."""
    default, paper = (CASES[k][1] for k in ("defaults", "paper-beta-annealed"))
    x0 = paper["x0"]
    a = solve(double_integrator_problem(x0), options=SolverOptions(robust_model="lse", max_iter=paper["max_iter"]))
    b = solve(double_integrator_problem(x0), options=SolverOptions(
        robust_model="lse", beta_rule="paper", alpha0=paper["alpha0"], alpha_growth=paper["alpha_growth"], max_iter=paper["max_iter"]))
    assert default["beta_rule"] != paper["beta_rule"]
    assert a.iterations != b.iterations or a.worst_cost != b.worst_cost
    assert a.history[0].alpha == 1.0 and b.history[0].alpha == 1e-3
