"""How the robust solve scales with the number of uncertain impacts (issue 14): the double integrator (n = 1000)
with R = 1 … 4 resets spread evenly over the horizon, each with v vertices of its own (v = 2: d on the velocity
jump, as in the paper; v = 4: a box on both the position and the velocity jump), so Π v_j = v^R leaves.

Every row is solved by :class:`rh_ddp.ScenarioTreeSolver` from HS-DDP's plan, and the one-reset rows also by the
paper's RH-DDP (:class:`rh_ddp.DDPSolver`, the solver ``rh_ddp.solve`` uses for one uncertain reset); the v = 4 rows
of R >= 3 also over reduced trees of the leaves that decide the worst case (``SolverOptions(scenarios="active")``,
:mod:`rh_ddp.solvers.active_leaves`), up to R = 5 (1024 leaves), where the full tree is not solved. Times are
medians of ``--repeat`` runs in this process; the ratio column is the time per iteration against the one-reset
tree solve with the same v, measured in the same run.

``python -m benchmarks.scenario_tree [--repeat N] [--out FILE.json]``
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time

import numpy as np

from rh_ddp import (AffineReset, DDPSolver, DisturbanceSet, HybridProblem, LinearDynamics, QuadraticRunningCost,
                    QuadraticTerminalCost, ResetEvent, ScenarioTreeSolver, SolverOptions, double_integrator_problem, evaluate,
                    solve)

X0, DT, N = (-0.4162, -1.2591), 0.01, 1000


def problem(resets: int, vertices: int) -> HybridProblem:
    """The double integrator with ``resets`` uncertain resets of 2 or 4 vertices each."""
    steps = [round(N * (j + 1) / (resets + 1)) for j in range(resets)]
    if vertices == 2:  # the paper's reset at each step
        return double_integrator_problem(X0, reset_steps=steps)
    if vertices != 4:
        raise ValueError("vertices must be 2 or 4")
    reset = AffineReset(np.eye(2), [[0.2, 0.0], [0.0, 1.0]], c=[0.0, 0.5])
    D = DisturbanceSet.box([-0.5, -0.5], [0.5, 0.5])
    return HybridProblem.from_schedule(np.array(X0), LinearDynamics([[1.0, DT], [0.0, 1.0]], [[0.0], [DT]]),
                                       QuadraticRunningCost(np.diag([0.01, 0.01]), [[2.5]]),
                                       QuadraticTerminalCost(np.diag([500.0, 1000.0])), N,
                                       [ResetEvent(m, reset, D) for m in steps])


class ActiveLeaves:
    """Reduced trees (``scenarios = "active"``) with the solver classes' interface: ``ActiveLeaves(p, options).solve(warm)``."""

    def __init__(self, p: HybridProblem, options: SolverOptions):
        self.p, self.options = p, dataclasses.replace(options, scenarios="active")

    def solve(self, warm):
        return solve(self.p, warm_start=warm, options=self.options)


def measure(p: HybridProblem, solver_class, repeat: int) -> dict:
    hs = solve(p.nominal())
    times, result = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = solver_class(p, SolverOptions()).solve(hs.policy)
        times.append(time.perf_counter() - t0)
    worst = evaluate(p, result.policy, p.scenario_vertices()).costs.max()
    hs_worst = evaluate(p, hs.policy, p.scenario_vertices()).costs.max()
    median = statistics.median(times)
    return {"leaves": int(p.scenario_vertices().shape[0]), "time_s": median, "iterations": result.iterations,
            "per_iteration_s": median / max(result.iterations, 1), "status": result.status.value,
            "worst_cost": float(worst), "hs_worst_cost": float(hs_worst)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.scenario_tree", description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", default=None, help="also write the rows as JSON")
    args = parser.parse_args(argv)
    for v in (2, 4):  # compile every kernel (each (nx, nu) and solver) outside the timings
        for R in (1, 2):
            hs = solve(problem(R, v).nominal())
            ScenarioTreeSolver(problem(R, v)).solve(hs.policy)
        DDPSolver(problem(1, v)).solve(hs.policy)
    rows = []
    for v, max_resets in ((2, 4), (4, 5)):
        base = None
        for R in range(1, max_resets + 1):
            p = problem(R, v)
            if R <= 3 or v == 2:
                row = {"resets": R, "vertices_per_reset": v, "solver": "ScenarioTreeSolver",
                       **measure(p, ScenarioTreeSolver, args.repeat)}
                base = base or row["per_iteration_s"]
                row["per_iteration_ratio"] = row["per_iteration_s"] / base
                rows.append(row)
            if v == 4 and R >= 3:
                rows.append({"resets": R, "vertices_per_reset": v, "solver": 'scenarios "active"',
                             **measure(p, ActiveLeaves, args.repeat), "per_iteration_ratio": None})
            if R == 1:
                rows.append({"resets": 1, "vertices_per_reset": v, "solver": "DDPSolver (paper RH-DDP)",
                             **measure(p, DDPSolver, args.repeat), "per_iteration_ratio": None})
    head = (f"{'R':>2} {'v':>2} {'leaves':>6} {'solver':<25} {'time [s]':>9} {'it.':>4} {'per it. [ms]':>12} "
            f"{'ratio':>6} {'RH worst':>10} {'HS worst':>10}  status")
    print(head)
    print("-" * len(head))
    for r in rows:
        ratio = "" if r["per_iteration_ratio"] is None else f"{r['per_iteration_ratio']:.2f}"
        print(f"{r['resets']:>2} {r['vertices_per_reset']:>2} {r['leaves']:>6} {r['solver']:<25} {r['time_s']:>9.3f} "
              f"{r['iterations']:>4} {1e3 * r['per_iteration_s']:>12.1f} {ratio:>6} {r['worst_cost']:>10.3f} "
              f"{r['hs_worst_cost']:>10.3f}  {r['status']}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
