"""What every demo reports: one JSON-ready record per method (DESIGN.md's contract), a text table, and the
figures drawn (or, with the reason, the ones that could not be drawn)."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..outputs import OutputError

from ..rollout import Evaluation
from ..solver import SolveResult


def method_record(result: SolveResult, grid: Evaluation, nominal_cost: float, constrained: bool = False) -> dict:
    """The per-method record R of the JSON contract: worst case over the grid, nominal, vertices, solver data
    (and the constraint violation where the problem has switching-surface or terminal constraints)."""
    record = {
        "worst_cost": grid.worst_cost,
        "worst_d": grid.worst_d.tolist(),
        "nominal_cost": float(nominal_cost),
        "vertex_costs": result.vertex_costs.tolist(),
        "vertices": result.vertices.tolist(),
        "iterations": int(result.iterations),
        "solve_time_s": float(result.solve_time_s),
        "status": result.status.value,
        "message": result.message,
        "final_alpha": float(result.alpha) if math.isfinite(result.alpha) else None,  # the epigraph has no α
    }
    if constrained:
        record["constraint_violation"] = float(result.constraint_violation)
    return record


def relative_change(new: float, old: float) -> float:
    return float((new - old) / abs(old)) if old != 0 else float("nan")


def format_table(results: dict[str, dict], extra_columns: dict[str, dict[str, str]] | None = None) -> str:
    """A plain table: method, worst cost and where, nominal cost, change against HS-DDP, iterations, status."""
    base = results.get("hs-ddp")
    where = {method: "(" + ", ".join(f"{x:+.3f}" for x in r["worst_d"]) + ")" for method, r in results.items()}
    at_d = max([18] + [len(d) for d in where.values()])  # (a d of several impacts is wider)
    head = f"{'method':<8} {'worst cost':>11} {'at d':>{at_d}} {'nominal':>10} {'worst vs HS':>12} " \
           f"{'nominal vs HS':>14} {'iters':>5} {'time [s]':>8}  status"
    extra_columns = extra_columns or {}
    extra_names = sorted({k for cols in extra_columns.values() for k in cols})
    head += "".join(f" {name:>10}" for name in extra_names)
    lines = [head, "-" * len(head)]
    for method, r in results.items():
        d = where[method]
        if base is not None and method != "hs-ddp":
            dw = f"{100 * relative_change(r['worst_cost'], base['worst_cost']):+.1f}%"
            dn = f"{100 * relative_change(r['nominal_cost'], base['nominal_cost']):+.1f}%"
        else:
            dw = dn = "—"
        line = (f"{method:<8} {r['worst_cost']:>11.3f} {d:>{at_d}} {r['nominal_cost']:>10.3f} {dw:>12} {dn:>14} "
                f"{r['iterations']:>5d} {r['solve_time_s']:>8.2f}  {r['status']}")
        line += "".join(f" {extra_columns.get(method, {}).get(name, ''):>10}" for name in extra_names)
        lines.append(line)
    return "\n".join(lines)


def grid_record(ds: np.ndarray, evaluations: dict[str, Evaluation]) -> dict:
    out = {"d": np.asarray(ds).tolist()}
    for method, ev in evaluations.items():
        out[method] = ev.costs.tolist()
    return out


def draw_each(drawers: dict[str, Callable[[], object]]) -> tuple[dict[str, object], dict[str, str]]:
    """Call every drawer (a figure or an animation, staged by the caller): ({name: what it returned},
    {name: why it could not be drawn}).

    A figure that cannot be drawn — its data holds NaN or Inf after a failed solve, or matplotlib or Meshcat
    raises — is skipped with its reason, so that the report of a failed solve is still printed; a file that
    cannot be written (:class:`rh_ddp.outputs.OutputError`: a full disk, say) still stops the run."""
    drawn, skipped = {}, {}
    for name, draw in drawers.items():
        try:
            drawn[name] = draw()
        except OutputError:
            raise
        except Exception as exc:  # noqa: BLE001 - any drawing failure: skip the figure, keep the report
            skipped[name] = _why_not_drawn(exc)
    return drawn, skipped


def _why_not_drawn(exc: Exception) -> str:
    from ..viz.plots import FigureNotDrawn  # (matplotlib is loaded by then if a figure was being drawn)

    return str(exc) if isinstance(exc, FigureNotDrawn) else f"it could not be drawn ({type(exc).__name__}: {exc})"


def format_skipped(skipped: dict[str, str]) -> list[str]:
    """The text report's lines for the figures that were not drawn."""
    return [f"not drawn: {name}: {reason}" for name, reason in skipped.items()]
