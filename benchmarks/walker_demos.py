"""The walker demos end to end (issue 16: at least 5× faster): ``python -m benchmarks.walker_demos --before DIR``.

Each run is ``rh-ddp demo walker --scenario S --out TMP --quiet`` in a fresh process (import, numba's start-up
from its cache, both solves, the closed-loop grid, the figures), timed by wall clock. ``--before`` names a checkout
of an earlier version (``git worktree add /tmp/before fd33fc9``); its runs take ``PYTHONPATH`` to that checkout
and the environment given by ``--before-env`` (e.g. ``RH_DDP_NO_COMPILED=1``: the Python path, the version issue 16
measured), so both versions run in this one process's run, alternating pair by pair, on the same load. Without
``--before`` only this checkout is timed. The ratio is of the medians (before / now) and, pair by pair, the
median of the per-pair ratios. One untimed run of each version comes first (numba compiles into its cache).

The figures must come out the same: each pair's JSON summaries (``--json``) are compared, worst costs to 1e-6
relative, and a pair that disagrees stops the benchmark (a faster demo that computes something else is no result).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

from .report import report

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TARGET = 5.0


def _run(checkout: str, scenario: str, env_extra: dict) -> tuple[float, dict]:
    env = dict(os.environ, PYTHONPATH=checkout, **env_extra)
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "rh_ddp.cli", "demo", "walker", "--scenario", scenario, "--out", out, "--json"]
        t = time.perf_counter()
        proc = subprocess.run(cmd, env=env, cwd=out, capture_output=True, text=True)
        wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} (PYTHONPATH={checkout}) failed: {proc.stderr.strip()[-400:]}")
    return wall, json.loads(proc.stdout)


def _worst_costs(summary: dict) -> dict:
    """{method: worst cost} from a demo's JSON summary (its ``results``)."""
    return {method: float(r["worst_cost"]) for method, r in summary["results"].items()}


def _same(a: dict, b: dict, rtol: float = 1e-6) -> bool:
    ca, cb = _worst_costs(a), _worst_costs(b)
    return bool(ca) and ca.keys() == cb.keys() and all(abs(ca[k] - cb[k]) <= rtol * max(1.0, abs(cb[k])) for k in ca)


def walker_demos_benchmark(before: str | None, before_env: dict, scenarios, pairs: int) -> dict:
    results = {}
    for scenario in scenarios:
        now_s, before_s, ratios = [], [], []
        _run(HERE, scenario, {})  # untimed: numba's cache (and the earlier checkout's) filled, files in the OS cache
        if before is not None:
            _run(before, scenario, before_env)
        for _ in range(pairs):
            t_now, s_now = _run(HERE, scenario, {})
            now_s.append(t_now)
            if before is None:
                continue
            t_before, s_before = _run(before, scenario, before_env)
            before_s.append(t_before)
            ratios.append(t_before / t_now)
            if not _same(s_now, s_before):
                raise AssertionError(f"walker demo {scenario!r}: this version's worst costs {_worst_costs(s_now)} "
                                     f"differ from the earlier version's {_worst_costs(s_before)}")
        row = {"now_s": now_s, "now_median_s": statistics.median(now_s)}
        if before is not None:
            speedup = statistics.median(before_s) / row["now_median_s"]
            row.update(before_s=before_s, before_median_s=statistics.median(before_s), speedup=speedup,
                       paired_speedup=statistics.median(ratios), target=TARGET, met=bool(speedup >= TARGET))
        results[scenario] = row
    return {"before": before, "before_env": before_env, "pairs": pairs, "scenarios": results,
            "load_average": [round(x, 2) for x in os.getloadavg()]}


def format_table(r: dict) -> str:
    lines = [f"walker demos end to end, {r['pairs']} alternating pair(s); earlier version: {r['before'] or '-'} "
             f"{' '.join(f'{k}={v}' for k, v in r['before_env'].items())}; load after {r['load_average']}",
             f"{'scenario':10s} {'before (s)':>16s} {'now (s)':>16s} {'speed-up':>9s} {'paired':>7s}  target 5x"]
    for scenario, row in r["scenarios"].items():
        now = f"{min(row['now_s']):.1f}-{max(row['now_s']):.1f}"
        if "before_s" in row:
            before = f"{min(row['before_s']):.1f}-{max(row['before_s']):.1f}"
            lines.append(f"{scenario:10s} {before:>16s} {now:>16s} {row['speedup']:8.2f}x {row['paired_speedup']:6.2f}x"
                         f"  met {'yes' if row['met'] else 'no'}")
        else:
            lines.append(f"{scenario:10s} {'-':>16s} {now:>16s}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.walker_demos", description=__doc__.splitlines()[0])
    ap.add_argument("--before", help="a checkout of the earlier version (its PYTHONPATH)")
    ap.add_argument("--before-env", action="append", default=[], metavar="NAME=VALUE",
                    help="environment of the earlier version's runs (repeatable), e.g. RH_DDP_NO_COMPILED=1")
    ap.add_argument("--scenarios", nargs="+", default=["paper", "swing"], choices=["paper", "swing"])
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args(argv)
    env = {}
    for item in args.before_env:
        name, sep, value = item.partition("=")
        if not sep or not name:
            ap.error(f"--before-env takes NAME=VALUE, got {item!r}")
        env[name] = value
    if args.before is not None and not os.path.isdir(os.path.join(args.before, "rh_ddp")):
        ap.error(f"--before {args.before!r} is not a checkout of rh-ddp (no rh_ddp folder in it)")
    results = walker_demos_benchmark(args.before, env, args.scenarios, args.pairs)
    return report(format_table(results), results, args.json)


if __name__ == "__main__":
    raise SystemExit(main())
