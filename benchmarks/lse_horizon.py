"""Why the paper's log-sum-exp RH-DDP takes 14 iterations on the double integrator at n = 1000 and about a hundred at
other horizons: ``python -m benchmarks.lse_horizon [--horizons 250 1000 4000]``.

For each horizon n (reset at m = 0.8 n, as in ``python -m benchmarks``) the double integrator is solved by the
log-sum-exp (``robust_model="lse"``) and by the epigraph form (the default), and the table gives, from the
log-sum-exp's history: its iterations, those at α = α0 = 1 and those at α = α_max, the factor by which the accepted reduction of the
worst case shrinks from one iteration to the next at α_max (the geometric mean; the iterations needed to reach the
tolerance grow as 1 / log(1 / factor)), the tight β and the gap between the two vertices' costs at the end; and the
epigraph's iterations and gap; and the log-sum-exp's iterations with ``adaptive_beta`` (off by default: a step taken
with a scaled β is not covered by Theorem 1). The epigraph's gap shows where the exact minimax lies: a gap of ~0 is a tie, the two
vertices equally bad, at every horizon. docs/double-integrator.md reads the table.
"""

from __future__ import annotations

import argparse
import math
import warnings

import numpy as np

from rh_ddp import SolverOptions, solve

from . import problems
from .report import report


def _alpha_max_rate(history, alpha_max: float) -> tuple[int, float]:
    """(iterations at α_max, geometric mean of reduction[i+1] / reduction[i] over its accepted steps)."""
    reductions = [h.reduction for h in history if h.alpha >= alpha_max and h.accepted and h.reduction > 0]
    at_max = sum(1 for h in history if h.alpha >= alpha_max)
    if len(reductions) < 2:
        return at_max, math.nan
    ratios = np.array(reductions[1:]) / np.array(reductions[:-1])
    return at_max, float(np.exp(np.mean(np.log(ratios))))


def lse_horizon(horizons) -> list[dict]:
    lse_options = SolverOptions(robust_model="lse")
    adaptive_options = SolverOptions(robust_model="lse", adaptive_beta=True)
    rows = []
    for n in horizons:
        problem = problems.double_integrator(n, robust=True)
        lse = solve(problem, options=lse_options)
        adaptive = solve(problem, options=adaptive_options)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            epi = solve(problem)
        at_max, rate = _alpha_max_rate(lse.history, lse_options.alpha_max)
        rows.append({"n": n, "lse_iterations": lse.iterations, "lse_status": lse.status.value,
                     "lse_iterations_at_alpha0": sum(1 for h in lse.history if h.alpha <= lse_options.alpha0),
                     "lse_iterations_at_alpha_max": at_max, "lse_reduction_factor_at_alpha_max": rate,
                     "lse_final_beta": lse.history[-1].beta if lse.history else 0.0,
                     "lse_gap": float(np.ptp(lse.vertex_costs)), "lse_worst_cost": lse.worst_cost,
                     "adaptive_beta_iterations": adaptive.iterations, "adaptive_beta_status": adaptive.status.value,
                     "adaptive_beta_message": adaptive.message, "adaptive_beta_worst_cost": adaptive.worst_cost,
                     "epigraph_iterations": epi.iterations, "epigraph_gap": float(np.ptp(epi.vertex_costs)),
                     "epigraph_worst_cost": epi.worst_cost})
    return rows


def format_table(rows: list[dict]) -> str:
    lines = ["| n | LSE it. (status) | at α = 1 | at α_max | reduction factor at α_max | final β | LSE gap | LSE worst | "
             "adaptive β it. (status) | epigraph it. | epigraph gap | epigraph worst |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['n']} | {r['lse_iterations']} ({r['lse_status']}) | {r['lse_iterations_at_alpha0']} | "
                     f"{r['lse_iterations_at_alpha_max']} | "
                     f"{r['lse_reduction_factor_at_alpha_max']:.2f} | {r['lse_final_beta']:.2e} | "
                     f"{r['lse_gap']:.1e} | {r['lse_worst_cost']:.6f} | "
                     f"{r['adaptive_beta_iterations']} ({r['adaptive_beta_status']}) | {r['epigraph_iterations']} | "
                     f"{r['epigraph_gap']:.1e} | {r['epigraph_worst_cost']:.6f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.lse_horizon", description=__doc__.splitlines()[0])
    ap.add_argument("--horizons", type=int, nargs="+", default=[250, 500, 1000, 2000, 4000, 16000])
    ap.add_argument("--json", help="also write the rows here")
    args = ap.parse_args(argv)
    rows = lse_horizon(args.horizons)
    return report(format_table(rows), rows, args.json)


if __name__ == "__main__":
    raise SystemExit(main())
