"""The paper's walker over K consecutive uncertain heel strikes (issue 14's "the walker walks", before it is a demo):
``robots.two_link_walker.make_walker_steps_problem`` planned by HS-DDP from the natural step's swing law, then by
RH-DDP from HS-DDP's plan (several uncertain resets: the scenario tree's minimax SQP, one trajectory with gains),
both evaluated in closed loop over a 3^(2K) grid of the combined disturbance space (every combination of vertices,
the centre and the midpoints), with falls (the hip below 0.7 m) and each method's worst and nominal cost.

``python -m benchmarks.walker_steps [--steps K] [--max-iter N] [--grid G] [--json FILE]``; K = 2 takes a few
minutes on two cores (the robust solve differentiates 16 leaves a step of 687 nodes).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from rh_ddp import SolverOptions, evaluate, solve


def run(steps: int = 2, max_iter: int = 100, grid: int = 3) -> dict:
    from rh_ddp.robots import two_link_walker as walker

    problem = walker.make_walker_steps_problem(steps)
    t0 = time.perf_counter()
    hs = solve(problem.nominal(), warm_start=walker.walker_steps_warm_start(problem),
               options=SolverOptions(max_iter=2 * max_iter))
    t_hs = time.perf_counter() - t0
    t0 = time.perf_counter()
    rh = solve(problem, warm_start=hs, options=SolverOptions(max_iter=max_iter))
    t_rh = time.perf_counter() - t0
    ds = problem.disturbance_set.grid(grid)
    centre = int(np.argmin(np.linalg.norm(ds, axis=1)))
    rows = {}
    for name, result, seconds in (("hs-ddp", hs, t_hs), ("rh-ddp", rh, t_rh)):
        ev = evaluate(problem, result.policy, ds)
        rows[name] = {"status": result.status.value, "message": result.message, "iterations": result.iterations,
                      "solve_time_s": seconds, "worst_cost": float(ev.worst_cost), "worst_d": ev.worst_d.tolist(),
                      "nominal_cost": float(ev.costs[centre]), "falls": int(np.count_nonzero(walker.falls(ev.xs))),
                      "constraint_violation": float(result.constraint_violation)}
    return {"steps": steps, "reset_steps": list(problem.reset_steps), "horizon": problem.horizon,
            "leaves": int(problem.scenario_vertices().shape[0]), "grid_points": int(len(ds)), "results": rows}


def format_report(report: dict) -> str:
    lines = [f"two-link walker, {report['steps']} uncertain heel strikes at {report['reset_steps']}, n = "
             f"{report['horizon']}, {report['leaves']} leaves; closed loop over {report['grid_points']} grid points",
             f"{'method':<8} {'worst':>9} {'nominal':>9} {'falls':>7} {'iters':>5} {'time [s]':>9}  status"]
    for name, r in report["results"].items():
        lines.append(f"{name:<8} {r['worst_cost']:>9.3f} {r['nominal_cost']:>9.3f} "
                     f"{r['falls']:>3}/{report['grid_points']:<3} {r['iterations']:>5} {r['solve_time_s']:>9.1f}  "
                     f"{r['status']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.walker_steps", description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=2)
    parser.add_argument("--max-iter", type=int, default=100)
    parser.add_argument("--grid", type=int, default=3, help="points per axis of the 2K-dimensional grid (>= 2)")
    parser.add_argument("--json", metavar="FILE")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.grid < 2:
        parser.error("--steps must be at least 1 and --grid at least 2 (the vertices)")
    report = run(args.steps, args.max_iter, args.grid)
    print(format_report(report))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(report, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
