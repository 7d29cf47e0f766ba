"""``rh-ddp demo walker --scenario steps [--steps K]`` (issue 14): the flag's validation, that K reaches the
problem and the solves, and that the report holds what the solves, the closed loop and the bound computed, on the
3^(2K) grid that holds every combination of vertices. The real plans (the README's numbers, 25 s with the
compiled contact node) are checked once, at the end; elsewhere the solves stop at once (``max_iter=0``: each
returns its warm start's rollout) and the per-leaf bound, a separate 2 × 4^K HS-DDP solves, is a recorder
(``vertex_optimal_costs`` itself is tests/test_mutants_lower_bound.py's)."""

import itertools
import json

import numpy as np
import pytest

from rh_ddp import cli, compiled, outputs
from rh_ddp.demos import walker_demo
from rh_ddp.errors import OptionError, RhDdpError


@pytest.fixture
def no_run(monkeypatch):
    """A demo that must not start: the argument is refused before any work."""
    def refuse(**kwargs):
        raise AssertionError(f"the demo ran with {kwargs}")

    monkeypatch.setattr(walker_demo, "run", refuse)


@pytest.mark.parametrize("args, message", [
    (["--scenario", "steps", "--steps", "1"], "argument --steps: must be a whole number of steps >= 2, got 1"),
    (["--scenario", "steps", "--steps", "0"], "argument --steps: must be a whole number of steps >= 2, got 0"),
    (["--scenario", "steps", "--steps", "2.5"], "argument --steps: must be a whole number of steps >= 2, got '2.5'"),
    (["--scenario", "steps", "--steps", "two"], "argument --steps: must be a whole number of steps >= 2, got 'two'"),
    (["--steps", "3"], "--steps 3 is for --scenario steps (consecutive uncertain heel strikes), not --scenario paper"),
    (["--scenario", "swing", "--steps", "2"], "--steps 2 is for --scenario steps"),
    (["--scenario", "steps", "--beta-scale", "fixed"], "--beta-scale does not apply to --scenario steps"),
    (["--scenarios", "active"], "--scenarios active is for --scenario steps (several uncertain heel strikes: a "
                                "scenario tree), not --scenario paper"),
    (["--scenario", "swing", "--scenarios", "all"], "--scenarios all is for --scenario steps"),
    (["--scenario", "steps", "--scenarios", "some"], "argument --scenarios: invalid choice: 'some'"),
    # the torque limit (tests/test_walker_limits.py): a positive number
    (["--u-max", "0"], "argument --u-max"),
    (["--u-max", "-3"], "argument --u-max"),
    (["--u-max", "nan"], "argument --u-max"),
])
def test_a_bad_walker_flag_is_one_line_and_exit_2_before_any_work(no_run, tmp_path, capsys, args, message):
    assert cli.main(["demo", "walker", "--out", str(tmp_path / "o"), *args]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "Traceback" not in captured.err
    assert captured.err.count("\n") == 1 and message in captured.err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("kwargs", [dict(scenario="steps", steps=1), dict(scenario="steps", steps=True),
                                    dict(scenario="steps", steps=2.0), dict(scenario="paper", steps=2),
                                    dict(scenario="steps", adaptive_beta=True), dict(u_max=0.0), dict(u_max=-1.0),
                                    dict(u_max=float("inf")), dict(u_max="fifteen"),
                                    dict(scenario="steps", u_max=0.0)])
def test_the_demo_refuses_the_same_before_any_work(tmp_path, kwargs):
    with pytest.raises(OptionError):
        walker_demo.run(out_dir=tmp_path / "o", **kwargs)
    assert not (tmp_path / "o").exists()


class _Stop(RhDdpError):
    """Raised by the recorder once both solves are recorded."""


@pytest.mark.parametrize("args, K", [([], 2), (["--steps", "3"], 3), (["--u-max", "15"], 2),
                                     (["--scenarios", "active"], 2)])
def test_steps_reach_the_problem_and_both_solves(monkeypatch, tmp_path, capsys, args, K):
    calls = []

    def record(problem, warm_start=None, options=None, callback=None, **kwargs):
        calls.append(dict(problem=problem, warm_start=warm_start, options=options))
        if len(calls) == 2:
            raise _Stop("recorded")
        from rh_ddp import SolverOptions, solve
        return solve(problem, warm_start=warm_start, options=SolverOptions(max_iter=0))

    monkeypatch.setattr(walker_demo, "solve", record)
    assert cli.main(["demo", "walker", "--scenario", "steps", "--out", str(tmp_path / "o"), *args]) == 2
    assert "recorded" in capsys.readouterr().err
    hs, rh = calls
    from rh_ddp.robots import two_link_walker as W

    steps = len(W.swing_x0(W.SWING_RESET_STEP).step.xs) + 1
    assert rh["problem"].reset_steps == [W.SWING_RESET_STEP + j * steps for j in range(K)]
    assert len(rh["problem"].uncertain_resets) == K and rh["problem"].scenario_vertices().shape == (4 ** K, 2 * K)
    assert hs["problem"].disturbance_set.is_nominal and hs["problem"].reset_steps == rh["problem"].reset_steps
    warm = W.walker_steps_warm_start(hs["problem"])  # built step by step at d = 0 (tests/test_walker_steps.py)
    for name in ("xs", "us", "Ks"):
        np.testing.assert_array_equal(getattr(hs["warm_start"], name), getattr(warm, name))
    assert hasattr(rh["warm_start"], "policy")  # RH-DDP from HS-DDP's whole result, its gains and multipliers
    assert hs["options"].max_iter == rh["options"].max_iter == 200
    assert rh["options"].scenarios == ("active" if "--scenarios" in args else "all")  # RH-DDP's tree, as asked
    bounds = [p.u_bounds for p in (hs["problem"], rh["problem"])]
    if "--u-max" in args:  # the torque limit on every control node of both problems (the tree holds it)
        control = np.array([s.node.has_control for s in rh["problem"].segments for _ in range(s.lo, s.hi)])
        assert all(np.all(lo[control] == -15.0) and np.all(hi[control] == 15.0) for lo, hi in bounds)
    else:
        assert bounds == [None, None]


@pytest.fixture(scope="module")
def steps_report(tmp_path_factory):
    """The demo at K = 2 with the solves stopped at their warm starts, every closed-loop evaluation and the
    bound's call recorded."""
    out = tmp_path_factory.mktemp("steps")
    monkeypatch = pytest.MonkeyPatch()
    evaluations, bound_calls = [], []
    real_evaluate = walker_demo.evaluate

    def recorded_evaluate(problem, policy, ds):
        evaluation = real_evaluate(problem, policy, ds)
        evaluations.append((policy, np.array(ds), evaluation))
        return evaluation

    def recorded_bound(problem, warm_starts, options=None, on_vertex=None):
        leaves = problem.scenario_vertices()
        costs = 10.0 + np.arange(len(leaves)) * 0.25  # distinct values: the report must keep their order
        bound_calls.append(dict(problem=problem, warm_starts=warm_starts, options=options, costs=costs))
        return costs

    monkeypatch.setattr(walker_demo, "evaluate", recorded_evaluate)
    monkeypatch.setattr(walker_demo, "vertex_optimal_costs", recorded_bound)
    try:
        report = walker_demo.run(scenario="steps", steps=2, max_iter=0, out_dir=out, keep_results=True,
                                 html=out / "steps.html")
    finally:
        monkeypatch.undo()
    return report, evaluations, bound_calls, out


@pytest.mark.slow
def test_the_grid_holds_every_vertex_combination_and_interior_points(steps_report):
    report, *_ = steps_report
    ds = np.array(report["grid"]["d"])
    assert ds.shape == (81, 4) and len(np.unique(ds, axis=0)) == 81
    assert report["problem"]["grid_points"] == 81 and report["problem"]["grid_points_per_axis"] == 3
    rows = {tuple(d) for d in ds}
    assert all(corner in rows for corner in itertools.product((-0.2, 0.2), repeat=4))  # the 2^(2K) combinations
    assert (0.0, 0.0, 0.0, 0.0) in rows and sum(0.0 in d for d in rows) == 81 - 16  # the centre and interior points
    problem = report["_problem"]
    assert report["problem"]["reset_steps"] == problem.reset_steps and len(problem.reset_steps) == 2
    assert report["problem"]["reset_step"] == problem.reset_steps[0] and report["problem"]["steps"] == 2
    assert report["problem"]["horizon"] == problem.horizon
    np.testing.assert_array_equal(report["bound"]["leaves"], problem.scenario_vertices())


@pytest.mark.slow
def test_the_results_are_the_closed_loop_evaluations(steps_report):
    report, evaluations, _, _ = steps_report
    from rh_ddp.robots import two_link_walker as W

    ds = np.array(report["grid"]["d"])
    i0 = int(np.flatnonzero(np.all(ds == 0.0, axis=1))[0])
    assert len(evaluations) == 2  # one closed-loop evaluation a method, in the results' order
    for (policy, evaluated_on, ev), (method, result) in zip(evaluations, report["_results"].items()):
        for held, solved in ((policy.xs, result.xs), (policy.us, result.us), (policy.Ks, result.Ks)):
            np.testing.assert_array_equal(held, solved)
        np.testing.assert_array_equal(evaluated_on, ds)
        r = report["results"][method]
        assert report["grid"][method] == ev.costs.tolist()
        assert r["worst_cost"] == ev.costs.max() and r["worst_d"] == ds[int(np.argmax(ev.costs))].tolist()
        assert r["nominal_cost"] == ev.costs[i0]
        assert r["falls"] == int(np.count_nonzero(W.falls(ev.xs))) and r["min_hip_height"] == W.hip_height(ev.xs).min()
        assert r["iterations"] == result.iterations == 0
        assert r["constraint_violation"] == result.constraint_violation
        leaf_costs = [ev.costs[int(np.flatnonzero(np.all(ds == leaf, axis=1))[0])] for leaf in report["bound"]["leaves"]]
        assert report["bound"]["closed_loop_at_leaves"][method] == leaf_costs


@pytest.mark.slow
def test_the_bound_is_the_per_leaf_optimum_from_both_results(steps_report):
    report, _, bound_calls, _ = steps_report
    (call,) = bound_calls
    results = report["_results"]
    assert call["problem"] is report["_problem"] and not call["problem"].disturbance_set.is_nominal
    assert call["warm_starts"][0] is results["rh-ddp"] and call["warm_starts"][1] is results["hs-ddp"]
    assert call["options"].max_iter == 0
    b = report["bound"]
    assert b["vertex_optimal_costs"] == call["costs"].tolist()
    assert b["worst_case_lower_bound"] == call["costs"].max() and b["worst_leaf"] == b["leaves"][-1]
    for method, r in report["results"].items():
        assert b["worst_to_bound"][method] == r["worst_cost"] / call["costs"].max()
    text = walker_demo.format_report(report)
    assert f"lower bound on any policy's worst case: {call['costs'].max():.3f}" in text
    assert f"rh-ddp worst / bound = {b['worst_to_bound']['rh-ddp']:.4f}" in text


@pytest.mark.slow
def test_the_figures_and_the_animation_are_written(steps_report):
    report, _, _, out = steps_report
    assert report["figures_skipped"] == {}
    assert set(report["figures"]) == set(walker_demo.STEPS_FIGURE_FILES)
    for name, file in walker_demo.STEPS_FIGURE_FILES.items():
        assert report["figures"][name] == str(out / file) and (out / file).read_bytes()[:4] == b"\x89PNG"
    assert report["html"] == str(out / "steps.html")
    assert (out / "steps.html").read_text().lstrip().lower().startswith("<!doctype html")
    public = {k: v for k, v in report.items() if not k.startswith("_")}
    json.dumps(outputs.json_safe(public), allow_nan=False)  # the CLI's --json prints it as it is


@pytest.mark.skipif(not compiled.available(),
                    reason="the real plans take some 20 minutes on the Python path (the compiled node is not in use)")
@pytest.mark.slow
def test_the_real_plans_give_the_readmes_numbers(tmp_path, capsys):
    """``rh-ddp demo walker --scenario steps``, its solves run to convergence: the README's table (worst and
    nominal costs, iterations, no fall) and the per-leaf bound.

    Slow (marked slow, run in CI): the README's numbers come from the demo's real solves run to convergence;
    stopping them early would test other numbers."""
    assert cli.main(["demo", "walker", "--scenario", "steps", "--out", str(tmp_path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    hs, rh = report["results"]["hs-ddp"], report["results"]["rh-ddp"]
    assert (round(hs["worst_cost"], 3), round(hs["nominal_cost"], 3), hs["iterations"]) == (77.541, 22.547, 14)
    assert (round(rh["worst_cost"], 3), round(rh["nominal_cost"], 3), rh["iterations"]) == (74.800, 24.790, 5)
    assert hs["status"] == rh["status"] == "converged" and hs["falls"] == rh["falls"] == 0
    assert round(report["bound"]["worst_case_lower_bound"], 3) == 74.338


def test_hs_ddp_alone_for_a_tree_out_of_reach():
    """``robust=False`` (``benchmarks.walker_steps --hs-only``): HS-DDP alone, on the nominal problem of the same K."""
    problem, results = walker_demo.solve_walker("steps", max_iter=0, steps=3, robust=False)
    assert list(results) == ["hs-ddp"] and len(problem.uncertain_resets) == 3
    assert results["hs-ddp"].vertices.shape == (1, 6)  # D = {0} at every heel strike


def test_the_benchmarks_random_points_join_the_grid_and_are_the_same_on_every_run():
    """``python -m benchmarks.walker_steps --random N``: N points drawn inside D^K beside the grid, from a fixed
    seed (the solves stopped at once: max_iter=0)."""
    from benchmark_loader import load_benchmark

    walker_steps = load_benchmark("walker_steps")

    first = walker_steps.run(steps=2, max_iter=0, grid=2, hs_only=True, random=5)
    again = walker_steps.run(steps=2, max_iter=0, grid=2, hs_only=True, random=5)
    assert first["grid_points"] == 2 ** 4 + 1 + 5 and first["random_points"] == 5
    assert first["results"]["hs-ddp"]["worst_cost"] == again["results"]["hs-ddp"]["worst_cost"]
    assert "(5 of them random inside D^K)" in walker_steps.format_report(first)
