"""``rh-ddp demo double-integrator``: the paper's §5.1, HS-DDP against RH-DDP, with Figures 1 and 2.

``reset_steps`` (``--reset-steps M1 M2 …``) puts the reset at several steps, each with its own d ∈ [−0.5, 0.5]
(issue 14): RH-DDP is then the scenario-tree solver (:mod:`rh_ddp.scenario_tree`), the worst case is over every
combination of vertices (closed loop, on a product grid that holds them all), and the cost figure is a map over
(d1, d2) for two resets (none for more).

The figure folder is the demo's own: it is checked before solving (created when the figures are written) and its
figures are replaced on every run; a figure that cannot be drawn (a failed solve's NaN or Inf) is skipped and the
report says why (``figures_skipped``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..double_integrator import DEFAULT_X0, double_integrator_problem
from ..outputs import StagedOutputs, check_folder, check_output
from ..progress import phase
from ..rollout import evaluate
from ..solver import SolverOptions, VerboseLog, solve, uses_epigraph
from ..viz.plots import plot_cost_over_disturbance_1d, plot_cost_over_disturbance_2d, plot_phase_1d
from .common import draw_each, format_skipped, format_table, grid_record, method_record

GRID_POINTS = 101  # over D = [-0.5, 0.5], step 0.01, both vertices and 0 included
# per reset when there are several: a product grid that still holds every vertex and 0 (step 0.05, then 0.125, 0.25)
GRID_POINTS_PER_RESET = {2: 21, 3: 9}
FIGURE_FILES = {"cost_over_d": "fig1_cost_over_d.png", "phase": "fig2_phase.png"}


def grid_points(resets: int) -> int:
    """The evaluation grid's points per axis of D with ``resets`` uncertain resets (one axis a reset)."""
    return GRID_POINTS if resets == 1 else GRID_POINTS_PER_RESET.get(resets, 5)


def run(x0=DEFAULT_X0, beta_rule: str = "tight", alpha0: float = 1.0, alpha_growth: float = 10.0, max_iter: int = 200,
        out_dir: str | Path = "rh-ddp-output/double-integrator", verbose: bool = False, u_max: float | None = None,
        reset_steps=None, robust_model: str = SolverOptions.robust_model) -> dict:
    """Solve both methods, evaluate them over a grid on D, write the figures; return the JSON report.

    ``u_max`` bounds |u_k| for both methods. RH-DDP then starts from HS-DDP's plan (Algorithm 3's warm start U_WS
    as a policy): from zero controls the worst vertex saturates the limit for hundreds of steps and the first
    iterates are far from anything the local models describe. Without a limit it starts from zero controls, as
    the paper does. ``robust_model``: :class:`rh_ddp.SolverOptions`' (its default, the epigraph; "lse" for the
    paper's log-sum-exp, which ``beta_rule``, ``alpha0`` and ``alpha_growth`` tune; several resets always take the
    epigraph)."""
    out = check_folder(out_dir)
    paths = {name: check_output(out / file, force=True, what="figure", create_folder=True)
             for name, file in FIGURE_FILES.items()}
    robust_problem = double_integrator_problem(x0, u_max=u_max, reset_steps=reset_steps)
    steps = robust_problem.reset_steps
    nominal_problem = robust_problem.nominal()
    rh_opts = SolverOptions(beta_rule=beta_rule, alpha0=alpha0, alpha_growth=alpha_growth, max_iter=max_iter,
                            robust_model=robust_model)
    hs_opts = SolverOptions(max_iter=max_iter)
    with phase("HS-DDP", cap=max_iter) as shown:
        hs = solve(nominal_problem, options=hs_opts, callback=VerboseLog(label="HS-DDP") if verbose else shown)
    with phase("RH-DDP", cap=max_iter, alpha=True) as shown:
        rh = solve(robust_problem, warm_start=hs if u_max is not None else None, options=rh_opts,
                   callback=VerboseLog(label="RH-DDP") if verbose else shown)

    ds = robust_problem.disturbance_set.grid(grid_points(len(steps)))
    with phase("grid evaluation"):
        evals = {"hs-ddp": evaluate(robust_problem, hs.policy, ds),
                 "rh-ddp": evaluate(robust_problem, rh.policy, ds)}
    i0 = int(np.argmin(np.abs(ds).sum(axis=1)))  # d = 0 at every reset
    results = {name: method_record(res, evals[name], evals[name].costs[i0])
               for name, res in (("hs-ddp", hs), ("rh-ddp", rh))}
    for name in results:  # over every closed-loop rollout of the grid (which holds both vertices)
        results[name]["max_control"] = float(np.max(np.abs(evals[name].us)))

    d_hs = evals["hs-ddp"].worst_d
    i_hs = evals["hs-ddp"].worst_index
    with StagedOutputs() as outputs:
        costs = {k: e.costs for k, e in evals.items()}
        if len(steps) == 1:
            cost_figure = lambda: plot_cost_over_disturbance_1d(
                ds[:, 0], costs, paths["cost_over_d"],
                title="Double integrator: cost over the disturbance set (cf. paper Fig. 1)", outputs=outputs)
        else:
            cost_figure = lambda: plot_cost_over_disturbance_2d(
                ds, costs, paths["cost_over_d"], labels=tuple(f"d at the reset at step {m}" for m in steps),
                title="Double integrator: cost over the two resets' disturbances", outputs=outputs)
        drawers = {"cost_over_d": cost_figure} if len(steps) <= 2 else {}
        d_text = ", ".join(f"{v:+.2f}" for v in d_hs)
        drawers["phase"] = lambda: plot_phase_1d(
            {f"d = ({d_text}) (HS-DDP's worst case)" if len(steps) > 1 else f"d = {d_hs[0]:+.2f} (HS-DDP's worst "
             f"case)": {k: e.xs[i_hs] for k, e in evals.items()},
             "d = 0 (nominal)": {k: e.xs[i0] for k, e in evals.items()}},
            steps, paths["phase"], title="Double integrator: phase plots (cf. paper Fig. 2)", outputs=outputs)
        figures, skipped = draw_each(drawers)
        if len(steps) > 2:
            skipped["cost_over_d"] = f"a cost map is drawn for one or two resets, not {len(steps)}"
    return {
        "problem": {
            "name": "double-integrator",
            "x0": robust_problem.x0.tolist(),
            "horizon": robust_problem.horizon,
            "reset_step": steps[0],
            "reset_steps": list(steps),
            "leaves": int(robust_problem.scenario_vertices().shape[0]),
            "dt": 0.01,
            "disturbance_vertices": robust_problem.disturbance_set.vertices.tolist(),
            "beta_rule": beta_rule,
            "alpha0": alpha0,
            "alpha_growth": alpha_growth,
            "u_max": u_max,
            "rh_warm_start": "hs-ddp" if u_max is not None else "zeros",
            "robust_model": "epigraph" if uses_epigraph(robust_problem, rh_opts) else "lse",
        },
        "results": results,
        "grid": grid_record(ds, evals),
        "figures": {name: str(path) for name, path in figures.items()},
        "figures_skipped": skipped,
    }


def format_report(report: dict) -> str:
    p = report["problem"]
    lines = [f"Double integrator (paper §5.1): x0 = ({p['x0'][0]:+.4f}, {p['x0'][1]:+.4f}), n = {p['horizon']}, "
             f"m = {', '.join(str(m) for m in p['reset_steps'])}, D = [-0.5, 0.5]"
             + (f" at each reset ({p['leaves']} combinations of vertices; RH-DDP over the scenario tree)"
                if len(p['reset_steps']) > 1 else
                ", RH-DDP by the epigraph (minimax SQP)" if p.get("robust_model") == "epigraph" else
                f", beta rule '{p['beta_rule']}', alpha0 = {p['alpha0']:g}, alpha growth {p['alpha_growth']:g}")
             + (f", |u| <= {p['u_max']:g} (RH-DDP from HS-DDP's plan)" if p.get("u_max") is not None else ""),
             f"closed-loop costs over a {len(report['grid']['d'])}-point grid on D:", "",
             format_table(report["results"], {m: {"max |u|": f"{r['max_control']:.4f}"}
                                              for m, r in report["results"].items()}
                          if p.get("u_max") is not None else None), ""]
    lines += [f"figure: {path}" for path in report["figures"].values()]
    lines += format_skipped(report.get("figures_skipped", {}))
    return "\n".join(lines)
