"""The paper's walker over K consecutive uncertain heel strikes, without the demo's bound, figures and animation:
``rh-ddp demo walker --scenario steps``'s solves and closed loop (:mod:`rh_ddp.demos.walker_demo`, the one
implementation), on a G^(2K) grid of the combined disturbance space that may be finer than the demo's 3^(2K).

HS-DDP from the warm start built step by step, then RH-DDP from HS-DDP's result (several uncertain resets: the
scenario tree's minimax SQP, one trajectory with gains), both evaluated in closed loop over the grid (G >= 2 points
per axis; it holds every combination of vertices, with the centre and the midpoints for odd G; for even G, d = 0 is
added), with falls (the hip below 0.7 m) and each method's worst and nominal cost.

``python -m benchmarks.walker_steps [--steps K] [--max-iter N] [--grid G] [--hs-only] [--scenarios all|active]
[--random N] [--json FILE]``; K = 2
takes some 10 s on two cores with the compiled contact node (the robust solve differentiates 16 leaves a step of
687 nodes), K = 3 (64 leaves of 925 nodes) several minutes, K = 4 (256 leaves of 1163 nodes) most of an hour.
The ms/iter column is each solve's time over its iterations: how an iteration grows with the leaves and the
horizon. ``--hs-only``: HS-DDP alone, for a K whose tree is out of reach (with ``--grid 2``: its closed loop at
every leaf).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from rh_ddp.demos import walker_demo
from rh_ddp.solvers.options import SCENARIOS

#: The seed of ``--random``'s points inside D^K: the same points on every run.
RANDOM_SEED = 20261224


def run(steps: int = 2, max_iter: int = 200, grid: int = 3, hs_only: bool = False, scenarios: str = "all",
        random: int = 0) -> dict:
    problem, results = walker_demo.solve_walker("steps", max_iter, steps=steps, robust=not hs_only,
                                                scenarios=scenarios)
    ds = problem.disturbance_set.grid(grid)
    if not np.any(np.all(ds == 0.0, axis=1)):  # an even grid has no centre: d = 0 joins it, for the nominal cost
        ds = np.vstack([ds, np.zeros(ds.shape[1])])
    if random:  # points drawn uniformly inside D^K (a fixed seed), where the grid is too coarse to hold any
        lo, hi = ds.min(axis=0), ds.max(axis=0)
        ds = np.vstack([ds, np.random.default_rng(RANDOM_SEED).uniform(lo, hi, size=(random, ds.shape[1]))])
    _, records = walker_demo.closed_loop(problem, results, ds)
    return {"steps": steps, "reset_steps": list(problem.reset_steps), "horizon": problem.horizon,
            "leaves": int(problem.scenario_vertices().shape[0]), "grid_points": int(len(ds)), "random_points": random,
            "scenarios": scenarios,
            "results": records}


def format_report(report: dict) -> str:
    lines = [f"two-link walker, {report['steps']} uncertain heel strikes at {report['reset_steps']}, n = "
             f"{report['horizon']}, {report['leaves']} leaves (RH-DDP's tree: scenarios {report['scenarios']!r}); closed "
             f"loop over {report['grid_points']} points" + (f" ({report['random_points']} of them random inside D^K)"
                                                             if report.get("random_points") else ""),
             f"{'method':<8} {'worst':>9} {'nominal':>9} {'falls':>9} {'iters':>5} {'time [s]':>9} {'ms/iter':>8}  "
             f"status"]
    for name, r in report["results"].items():
        per = 1e3 * r["solve_time_s"] / max(r["iterations"], 1)
        lines.append(f"{name:<8} {r['worst_cost']:>9.3f} {r['nominal_cost']:>9.3f} "
                     f"{r['falls']:>4}/{report['grid_points']:<4} {r['iterations']:>5} {r['solve_time_s']:>9.2f} "
                     f"{per:>8.1f}  {r['status']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.walker_steps", description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=walker_demo.STEPS_DEFAULT)
    parser.add_argument("--max-iter", type=int, default=200, help="iteration cap of each solve (default 200)")
    parser.add_argument("--grid", type=int, default=walker_demo.STEPS_GRID_POINTS,
                        help="points per axis of the 2K-dimensional grid (>= 2)")
    parser.add_argument("--hs-only", action="store_true",
                        help="HS-DDP alone, for a K whose tree (4^K leaves) is too large to solve")
    parser.add_argument("--scenarios", choices=SCENARIOS, default="all",
                        help="RH-DDP's tree: every leaf (the exact tree) or reduced trees over the active leaves "
                             "(rh_ddp.solvers.active_leaves)")
    parser.add_argument("--random", type=int, default=0, metavar="N",
                        help="also N points drawn uniformly inside D^K (a fixed seed): between the vertices where the "
                             "grid cannot reach (default 0)")
    parser.add_argument("--json", metavar="FILE")
    args = parser.parse_args(argv)
    if args.steps < 2 or args.grid < 2 or args.random < 0:
        parser.error("--steps and --grid must be at least 2 (two impacts; the vertices), --random at least 0")
    report = run(args.steps, args.max_iter, args.grid, args.hs_only, args.scenarios, args.random)
    print(format_report(report))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(report, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
