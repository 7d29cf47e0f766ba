"""``python -m benchmarks.mutation``: mutation testing of the core modules with Cosmic Ray; a score table on stdout.

Not part of CI (pytest collects ``tests/`` only, and nothing imports this module). Needs the ``mutation`` extra:
``pip install -e ".[test,mutation]"``.

For each module, Cosmic Ray (``cosmic_ray.commands.init``) lists every mutant of the operators in ``OPERATORS``;
a fixed-seed sample of them (``--sample``, all with ``--all``) is then applied one at a time *to the file in this
checkout* (Cosmic Ray's ``mutate_and_test`` rewrites the file, runs the test command, and writes the original
back) and checked against that module's test subset (``MODULES``: the CI tests that exercise it), one pytest
process at a time, ``-x`` so a killed mutant stops at its first failing test. A mutant whose tests exceed the
timeout (``--timeout-factor`` times the unmutated subset's time, plus a margin) counts as killed by timeout,
reported in its own column. The run refuses to start on a checkout whose ``rh_ddp/`` has uncommitted changes,
and checks after every mutant that the file was restored.

numba: the kernels are compiled with ``cache=True``. A stale on-disk cache would run the unmutated kernels and
hide every mutant of ``rh_ddp/kernels.py``, so each kernels mutant runs with ``NUMBA_CACHE_DIR`` set to a fresh
empty directory (it recompiles, which is why those mutants are slow); the other modules' mutants share one
cache directory, filled by the unmutated baseline runs, since their kernels are unchanged.

Outputs in ``--out`` (default ``rh-ddp-output/mutation``): ``score.txt`` (the table), ``survivors.diff`` (each
surviving mutant's operator and diff), ``results.json``, and Cosmic Ray's session databases ``<module>.sqlite``
(``cr-report <module>.sqlite`` reads them).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import time
from datetime import date
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# The operators applied: one replacement per arithmetic operator (+ <-> -, * <-> /, ** -> *), each comparison
# moved across its boundary or negated, `not` added to or dropped from a condition, True <-> False, and <-> or,
# numbers +1 and -1, a for loop that runs zero times, break <-> continue. Left out: Cosmic Ray's exhaustive
# operator cross-products (+ -> <<, & ...), which mostly give mutants that raise at once, and the variable
# replacer/inserter and decorator remover (removing @njit gives equivalent, only slower, code).
OPERATORS = re.compile(
    r"core/(ReplaceBinaryOperator_(Add_Sub|Sub_Add|Mul_Div|Div_Mul|Pow_Mul|FloorDiv_Div|Mod_FloorDiv)"
    r"|ReplaceComparisonOperator_(Lt_LtE|LtE_Lt|Gt_GtE|GtE_Gt|Eq_NotEq|NotEq_Eq|Is_IsNot|IsNot_Is|In_NotIn|NotIn_In)"
    r"|ReplaceUnaryOperator_(USub_UAdd|Delete_Not)|ReplaceTrueWithFalse|ReplaceFalseWithTrue|ReplaceAndWithOr"
    r"|ReplaceOrWithAnd|AddNot|NumberReplacer|ZeroIterationForLoop|ReplaceBreakWithContinue"
    r"|ReplaceContinueWithBreak)$")

# Tests left out of every subset for time (each still runs in CI): the 600-example Theorem 1 property test (80 s),
# a Solo8 landing solve (6 s), two CLI/plan runs under control limits (9 s), and the scenario tree's slowest exact
# references (the two-reset minimax at two of its three x0 and the random pair, 26 s; the epigraph's nominal weight
# at two of its three weights and its check between the vertices, 60 s; one of each kind stays in the subset), and
# the slowest exact box-constrained minimax checks (the one-percent check and two of the three hard-binding x0, 51 s).
SLOW = [
    "tests/test_adaptive_policy.py::test_a_plan_chooses_the_adaptive_policy_where_one_trajectory_does_worse",
    "tests/test_robust_update.py::test_property_theorem1_on_600_instances",
    "tests/test_model_failures.py::test_solo8_landing_solves",
    "tests/test_control_limits.py::test_plan_holds_the_torque_limit_on_every_grid_rollout_and_reports_it",
    "tests/test_control_limits.py::test_demo_u_max_bounds_both_methods_and_reports_the_largest_control",
    "tests/test_control_limits.py::test_rh_ddp_reaches_the_exact_box_constrained_minimax_within_one_percent",
    "tests/test_control_limits.py::test_where_the_limit_binds_hard_rh_ddp_balances_the_vertices_at_the_exact_minimax"
    "[x00-0.5]",
    "tests/test_control_limits.py::test_where_the_limit_binds_hard_rh_ddp_balances_the_vertices_at_the_exact_minimax"
    "[x02-0.40625]",
    "tests/test_scenario_tree.py::test_double_integrator_with_two_resets_reaches_the_exact_tree_minimax[x00-steps0]",
    "tests/test_scenario_tree.py::test_double_integrator_with_two_resets_reaches_the_exact_tree_minimax[x02-steps2]",
    "tests/test_scenario_tree.py::test_double_integrator_at_a_random_x0_and_reset_pair",
    "tests/test_robust_model.py::test_the_nominal_weight_reaches_the_exact_weighted_minimax[x00-0.9]",
    "tests/test_robust_model.py::test_the_nominal_weight_reaches_the_exact_weighted_minimax[x02-0.97]",
    "tests/test_robust_model.py::test_one_trajectory_from_the_epigraph_holds_between_the_vertices_too",
    # (headless Chromium: slow, and it can hang on a loaded machine)
    "tests/test_contact_force_arrows.py::test_the_arrows_stand_up_from_the_feet_on_screen",
]

# module -> (file, the tests that exercise it, fastest and broadest first (a file of tests/ or file::test), default
# sample size or None for all). The tests/test_mutants_*.py files were written after the first run (2026-12-17, 81
# mutants) to kill its survivors; the second run, in the README, includes them, adds scenario_tree and io, and samples
# riccati (15 -> 25) and solver (15 -> 30) more widely.
MODULES = {
    "lse": ("rh_ddp/lse.py", ["test_lse", "test_robust_update", "test_solver_linear"], None),
    "lower_bound": ("rh_ddp/lower_bound.py", ["test_mutants_lower_bound", "test_lower_bound"], None),
    "constraints": ("rh_ddp/constraints.py", ["test_mutants_constraints", "test_constraints", "test_solver_linear"],
                    20),
    "riccati": ("rh_ddp/riccati.py", ["test_mutants_riccati", "test_robust_update", "test_fast_path",
                                      "test_control_limits",
                                      "test_solver_linear::test_adaptive_beta_reaches_the_minimax_with_either_rule"],
                25),
    "rollout": ("rh_ddp/rollout.py", ["test_fast_path", "test_nodes", "test_model_failures", "test_mutants_solver"],
                10),
    "solver": ("rh_ddp/solver.py", ["test_line_search", "test_mutants_line_search", "test_mutants_solver",
                                    "test_robust_update", "test_constraints", "test_model_failures"], 30),
    "kernels": ("rh_ddp/kernels.py", ["test_fast_path", "test_lse"], 6),
    "scenario_tree": ("rh_ddp/scenario_tree.py", ["test_mutants_scenario_tree", "test_scenario_tree", "test_robust_model"],
                      30),
    "io": ("rh_ddp/io.py", ["test_result_files", "test_outputs", "test_reliability", "test_contact_force_arrows",
                            "test_robust_model::test_an_epigraph_result_round_trips_through_a_result_file",
                            "test_adaptive_policy::test_an_adaptive_result_survives_its_file_and_refuses_damage"], 30),
    "adaptive_policy": ("rh_ddp/adaptive_policy.py", ["test_adaptive_policy"], None),
}


def pytest_command(tests: list[str]) -> str:
    files = [f"tests/{t}.py" if "::" not in t else "tests/{}.py::{}".format(*t.split("::")) for t in tests]
    deselect = [f"--deselect={d}" for d in SLOW if d.split("::")[0] in files]
    return " ".join([sys.executable, "-P", "-m", "pytest", "-x", "-q", "--no-header", "-p", "no:cacheprovider",
                     *files, *deselect])


def _sample(items, k: int | None, seed: int):
    """The allowed mutants of a module in source order, then a fixed-seed sample of k of them (all if k is None)."""
    items = sorted(items, key=lambda it: (it.mutations[0].start_pos, it.mutations[0].operator_name,
                                          it.mutations[0].occurrence))
    if k is None or k >= len(items):
        return items
    chosen = set(random.Random(seed).sample(range(len(items)), k))
    return [it for i, it in enumerate(items) if i in chosen]


def _run_baseline(cmd: str, cache_dir: str) -> float:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, PYTHONDONTWRITEBYTECODE="1")
    t0 = time.perf_counter()
    proc = subprocess.run(cmd.split(), cwd=REPO, env=env, capture_output=True, text=True)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"the unmutated test subset fails ({cmd}):\n{proc.stdout[-3000:]}")
    return elapsed


def run_module(name: str, k: int | None, seed: int, timeout_factor: float, out: Path, warm: str, log) -> dict:
    from cosmic_ray.commands.init import init
    from cosmic_ray.mutating import mutate_and_test
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome, WorkResult

    path, tests, default_k = MODULES[name]
    k = default_k if k == -1 else k
    module = REPO / path
    original = module.read_text()
    cmd = pytest_command(tests)
    kernels = name == "kernels"
    # The unmutated subset must pass. Its time sets the timeout: for the other modules on the shared cache (which
    # this run fills with whatever kernels the subset needs first), for the kernels on an empty one, since every
    # kernels mutant recompiles.
    base_cache = tempfile.mkdtemp(prefix="rh-ddp-mut-numba-") if kernels else warm
    baseline = _run_baseline(cmd, base_cache)
    if kernels:
        shutil.rmtree(base_cache, ignore_errors=True)
    timeout = timeout_factor * baseline + 30.0
    db_path = out / f"{name}.sqlite"
    if db_path.exists():
        db_path.unlink()
    counts = {"killed": 0, "timeout": 0, "survived": 0, "incompetent": 0}
    survivors = []
    t_start = time.perf_counter()
    os.chdir(REPO)  # the test command's paths are relative to the repository
    with use_db(str(db_path), WorkDB.Mode.create) as db:
        init([Path(path)], db, {})
        items = list(db.pending_work_items)
        allowed = [it for it in items if OPERATORS.match(it.mutations[0].operator_name)]
        chosen = _sample(allowed, k, seed)
        chosen_ids = {it.job_id for it in chosen}
        skipped = [it.job_id for it in items if it.job_id not in chosen_ids]
        if skipped:
            db.set_multiple_results(skipped, WorkResult(output="not in the sample or operator set",
                                                        worker_outcome=WorkerOutcome.SKIPPED))
        log(f"{name}: {len(items)} mutants from all operators, {len(allowed)} from the run's operators, "
            f"{len(chosen)} tested; unmutated subset {baseline:.1f} s; timeout {timeout:.0f} s")
        for i, item in enumerate(chosen):
            cache = tempfile.mkdtemp(prefix="rh-ddp-mut-numba-") if kernels else warm
            os.environ["NUMBA_CACHE_DIR"] = cache
            t0 = time.perf_counter()
            result = mutate_and_test(item.mutations, cmd, timeout)
            dt = time.perf_counter() - t0
            if kernels:
                shutil.rmtree(cache, ignore_errors=True)
            if module.read_text() != original:
                module.write_text(original)
                sys.exit(f"{path} was not restored after a mutant; restored it, stopping.")
            db.set_result(item.job_id, result)
            m = item.mutations[0]
            if result.worker_outcome is not WorkerOutcome.NORMAL:
                kind = "incompetent"
            elif result.test_outcome is TestOutcome.SURVIVED:
                kind = "survived"
            elif result.test_outcome is TestOutcome.KILLED:
                kind = "timeout" if result.output == "timeout" else "killed"
            else:
                kind = "incompetent"
            counts[kind] += 1
            if kind == "survived":
                survivors.append({"module": path, "operator": m.operator_name, "occurrence": m.occurrence,
                                  "line": m.start_pos[0], "definition": m.definition_name, "diff": result.diff})
            log(f"  [{i + 1}/{len(chosen)}] {kind:11s} {dt:6.1f} s  {path}:{m.start_pos[0]} "
                f"{m.operator_name.removeprefix('core/')} #{m.occurrence}")
    tested = sum(counts.values()) - counts["incompetent"]
    return {"module": name, "file": path, "all_operators": len(items), "run_operators": len(allowed),
            "mutants": len(chosen), **counts,
            "score": (counts["killed"] + counts["timeout"]) / tested if tested else float("nan"),
            "tests": tests, "timeout_s": round(timeout, 1), "seconds": round(time.perf_counter() - t_start, 1),
            "survivors": survivors}


def table(rows: list[dict]) -> str:
    head = (f"{'module':13s} {'in file':>7s} {'sampled':>7s} {'killed':>6s} {'timeout':>7s} {'survived':>8s} "
            f"{'incompetent':>11s} {'score':>6s} {'time [s]':>8s}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['module']:13s} {r['run_operators']:7d} {r['mutants']:7d} {r['killed']:6d} "
                     f"{r['timeout']:7d} {r['survived']:8d} {r['incompetent']:11d} {r['score']:6.1%} "
                     + (f"{r['seconds']:8.0f}" if r["seconds"] == r["seconds"] else f"{'–':>8s}"))
    tot = {key: sum(r[key] for r in rows) for key in ("run_operators", "mutants", "killed", "timeout", "survived",
                                                       "incompetent", "seconds")}
    tested = tot["killed"] + tot["timeout"] + tot["survived"]
    score = (tot["killed"] + tot["timeout"]) / tested if tested else float("nan")
    lines.append("-" * len(head))
    seconds = f"{tot['seconds']:8.0f}" if tot["seconds"] == tot["seconds"] else f"{'–':>8s}"
    lines.append(f"{'total':13s} {tot['run_operators']:7d} {tot['mutants']:7d} {tot['killed']:6d} {tot['timeout']:7d} "
                 f"{tot['survived']:8d} {tot['incompetent']:11d} {score:6.1%} {seconds}")
    lines += [f"{r['module']}: {r['pending']} sampled mutants not tested (the run was stopped)"
              for r in rows if r.get("pending")]
    return "\n".join(lines)


def _write_survivors(out: Path, rows: list[dict]) -> None:
    with open(out / "survivors.diff", "w") as fh:
        for r in rows:
            for s in r["survivors"]:
                fh.write(f"# {s['module']}:{s['line']} in {s['definition']}: {s['operator']} #{s['occurrence']}\n"
                         f"{s['diff']}\n\n")


def report(out: Path, modules: list[str]) -> list[dict]:
    """The table's rows from the session databases of a run in ``out`` (also of one stopped part-way: a module
    whose database is missing is left out, mutants not yet tested are not counted)."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome

    rows = []
    for name in modules:
        db_path = out / f"{name}.sqlite"
        if not db_path.exists():
            continue
        with use_db(str(db_path), WorkDB.Mode.open) as db:
            all_items = db.work_items
            done = db.completed_work_items
        counts = {"killed": 0, "timeout": 0, "survived": 0, "incompetent": 0}
        survivors = []
        pending = len(all_items) - len(done)
        for item, result in sorted(done, key=lambda pair: pair[0].mutations[0].start_pos):
            if result.worker_outcome is WorkerOutcome.SKIPPED:
                continue
            if result.worker_outcome is not WorkerOutcome.NORMAL:
                counts["incompetent"] += 1
            elif result.test_outcome is TestOutcome.SURVIVED:
                counts["survived"] += 1
                m = item.mutations[0]
                survivors.append({"module": MODULES[name][0], "operator": m.operator_name, "occurrence": m.occurrence,
                                  "line": m.start_pos[0], "definition": m.definition_name, "diff": result.diff})
            elif result.test_outcome is TestOutcome.KILLED:
                counts["timeout" if result.output == "timeout" else "killed"] += 1
            else:
                counts["incompetent"] += 1
        tested = counts["killed"] + counts["timeout"] + counts["survived"]
        rows.append({"module": name, "file": MODULES[name][0], "all_operators": len(all_items),
                     "run_operators": sum(bool(OPERATORS.match(it.mutations[0].operator_name)) for it in all_items),
                     "mutants": sum(counts.values()), **counts,
                     "score": (counts["killed"] + counts["timeout"]) / tested if tested else float("nan"),
                     "seconds": float("nan"), "survivors": survivors, "pending": pending})
    return rows


def recheck(out: Path, modules: list[str], tests: list[str], log, only: list[str] | None = None,
            numba_cache: Path | None = None) -> str:
    """Apply each surviving mutant of a finished run again (from its session database in ``out``) and run
    ``tests`` against it: which survivors those tests kill (to check new tests, or tests outside the subset)."""
    from cosmic_ray.mutating import mutate_and_test
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome

    os.chdir(REPO)
    deselect = [f"--deselect={d}" for d in SLOW if d.split("::")[0] in tests]
    cmd = " ".join([sys.executable, "-P", "-m", "pytest", "-x", "-q", "--no-header", "-p", "no:cacheprovider",
                    *tests, *deselect])
    warm = str(numba_cache.resolve()) if numba_cache else tempfile.mkdtemp(prefix="rh-ddp-mut-numba-")
    _run_baseline(cmd, warm)
    lines, killed, total = [], 0, 0
    for name in modules:
        db_path = out / f"{name}.sqlite"
        if not db_path.exists():
            continue
        with use_db(str(db_path), WorkDB.Mode.open) as db:
            survivors = sorted((item for item, result in db.completed_work_items
                                if result.worker_outcome is WorkerOutcome.NORMAL
                                and result.test_outcome is TestOutcome.SURVIVED),
                               key=lambda it: it.mutations[0].start_pos)
        module = REPO / MODULES[name][0]
        original = module.read_text()
        for item in survivors:
            if only and f"{MODULES[name][0]}:{item.mutations[0].start_pos[0]}" not in only:
                continue
            cache = tempfile.mkdtemp(prefix="rh-ddp-mut-numba-") if name == "kernels" else warm
            os.environ["NUMBA_CACHE_DIR"] = cache
            result = mutate_and_test(item.mutations, cmd, 600.0)
            if cache != warm:
                shutil.rmtree(cache, ignore_errors=True)
            if module.read_text() != original:
                module.write_text(original)
                sys.exit(f"{module} was not restored after a mutant; restored it, stopping.")
            m = item.mutations[0]
            outcome = "killed" if result.test_outcome is TestOutcome.KILLED else "survived"
            killed += outcome == "killed"
            total += 1
            lines.append(f"{outcome:9s} {MODULES[name][0]}:{m.start_pos[0]} {m.operator_name.removeprefix('core/')} "
                         f"#{m.occurrence}")
            log(lines[-1])
    if not numba_cache:
        shutil.rmtree(warm, ignore_errors=True)
    return "\n".join(lines + [f"{killed} of {total} survivors killed by {' '.join(tests)}"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.mutation", description=__doc__.split("\n\n")[0])
    ap.add_argument("--modules", nargs="+", choices=list(MODULES), default=list(MODULES))
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--sample", type=int, default=-1,
                       help="mutants tested per module (default: each module's own, see MODULES)")
    group.add_argument("--all", action="store_true", help="test every mutant of the run's operators")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout-factor", type=float, default=3.0)
    ap.add_argument("--out", type=Path, default=REPO / "rh-ddp-output" / "mutation")
    ap.add_argument("--numba-cache", type=Path, default=None,
                    help="the unmutated kernels' numba cache for the non-kernel modules, kept across runs "
                         "(default: a temporary directory, compiled afresh)")
    ap.add_argument("--report", action="store_true",
                    help="instead of a run: the table of the run in --out, from its session databases")
    ap.add_argument("--recheck", nargs="+", metavar="TEST_FILE",
                    help="instead of a run: apply each survivor of the run in --out again and run these tests")
    ap.add_argument("--only", nargs="+", metavar="FILE:LINE", help="--recheck only the survivors at these lines")
    args = ap.parse_args(argv)
    args.out = args.out.resolve()
    args.out.mkdir(parents=True, exist_ok=True)

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    if args.report:
        rows = report(args.out, args.modules)
        print(table(rows))
        _write_survivors(args.out, rows)
        return 0
    dirty = subprocess.run(["git", "status", "--porcelain", "--", "rh_ddp"], cwd=REPO, capture_output=True,
                           text=True).stdout.strip()
    if dirty:
        sys.exit(f"rh_ddp/ has uncommitted changes; the mutants are written into these files, so commit or stash "
                 f"first:\n{dirty}")
    if args.recheck:
        print(recheck(args.out, args.modules, args.recheck, log, args.only, args.numba_cache))
        return 0

    k = None if args.all else args.sample
    t0 = time.perf_counter()
    # the compiled, unmutated kernels, shared by the non-kernel modules
    warm = str(args.numba_cache.resolve()) if args.numba_cache else tempfile.mkdtemp(prefix="rh-ddp-mut-numba-")
    try:
        rows = [run_module(name, k, args.seed, args.timeout_factor, args.out, warm, log) for name in args.modules]
    finally:
        if not args.numba_cache:
            shutil.rmtree(warm, ignore_errors=True)
    text = (f"mutation testing, Cosmic Ray, {date.today().isoformat()}, seed {args.seed} "
            f"({'every mutant' if args.all else 'a sample of each module'}), {time.perf_counter() - t0:.0f} s\n"
            + table(rows))
    print(text)
    (args.out / "score.txt").write_text(text + "\n")
    _write_survivors(args.out, rows)
    (args.out / "results.json").write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
