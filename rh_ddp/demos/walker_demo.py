"""``rh-ddp demo walker``: the paper's §5.2 two-link walker, HS-DDP against RH-DDP, through the full impact.

Scenarios: ``paper`` starts one step before the impact (m = 1), as the paper does; ``swing`` starts in mid-swing
(m = 150 steps, 0.45 s, before touchdown), with the touchdown held by a switching-surface constraint, so that the
robust plan has time to shape the state it meets the impact with.

1. HS-DDP (D = {0}) from zero torques (``paper``) or the simulated step's torques (``swing``); RH-DDP on
   D = [−0.2, 0.2]² warm-started from HS-DDP: from its controls (Algorithm 3's U_WS) in ``paper``, from its whole
   result (policy and constraint multipliers) in ``swing``, where RH-DDP also uses the adaptive β scale
   (``SolverOptions.adaptive_beta``) without which it crawls (see the README).
2. Both policies rolled out in closed loop through the nonlinear impact on a 21 × 21 grid over D (the four
   vertices included); a rollout *falls* when the hip drops below 0.7 m at any time.
3. The per-vertex optimum: HS-DDP with the disturbance known in advance and fixed at d_i, warm-started from the
   nominal solution. With m = 1 a single control acts before the impact, so no policy can beat the plan that
   knows d: the maximum over the vertices is a lower bound on any policy's worst case (a local one: DDP finds
   local optima of the walker's nonconvex problem).
4. The figures (into the demo's own folder, replaced on every run) and, with ``html``, the animation (kept if it
   exists, unless ``force``: the one overwrite rule of :mod:`rh_ddp.outputs`), all checked before solving and
   published together at the end, so a failure leaves none of them; a figure that cannot be drawn (a failed
   solve's NaN or Inf) is skipped and the report says why (``figures_skipped``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..lower_bound import vertex_optimal_costs
from ..outputs import StagedOutputs, check_distinct, check_folder, check_output
from ..rollout import evaluate
from ..solver import SolverOptions, VerboseLog, solve
from ..viz.plots import plot_cost_over_disturbance_2d, plot_walker_trajectories
from .common import draw_each, format_skipped, format_table, grid_record, method_record

GRID_POINTS = 21
FIGURE_FILES = {"cost_over_d": "fig4_cost_over_d.png", "worst_case_trajectories": "fig5_worst_case.png",
                "pre_impact": "fig_pre_impact.png"}  # (pre_impact: scenarios with a switching constraint)
HTML_TITLE = "rh-ddp: two-link walker, HS-DDP and RH-DDP"
SCENARIOS = ("paper", "swing")  # = two_link_walker.WALKER_SCENARIOS, kept here so the CLI needs no Pinocchio


def _walker():
    from ..robots import two_link_walker  # Pinocchio is imported only when a walker demo runs

    return two_link_walker


def solve_walker(scenario: str = "paper", max_iter: int = 200, verbose: bool = False,
                 adaptive_beta: bool | None = None):
    """Build the walker problem and solve it with HS-DDP then RH-DDP; returns (problem, {method: result}).

    ``adaptive_beta`` None: the scenario's choice (off for ``paper``, on for ``swing``)."""
    walker = _walker()
    problem = walker.make_walker_problem(scenario)
    nominal = problem.nominal()
    opts = SolverOptions(max_iter=max_iter)
    swing = scenario == "swing"
    hs = solve(nominal, warm_start=walker.swing_warm_start(problem) if swing else None, options=opts,
               callback=VerboseLog(label="HS-DDP") if verbose else None)
    rh_opts = SolverOptions(max_iter=max_iter, adaptive_beta=_adaptive(scenario, adaptive_beta))
    rh = solve(problem, warm_start=hs if swing else hs.us, options=rh_opts,
               callback=VerboseLog(label="RH-DDP") if verbose else None)
    return problem, {"hs-ddp": hs, "rh-ddp": rh}


def run(scenario: str = "paper", max_iter: int = 200, out_dir: str | Path = "rh-ddp-output/walker",
        verbose: bool = False, keep_results: bool = False, adaptive_beta: bool | None = None, html=None,
        force: bool = False, keep_animation: bool = False) -> dict:
    """The whole demo; returns the JSON report (with ``_problem`` and ``_results`` if ``keep_results``).

    ``html``: also write the Meshcat animation there (an existing file only with ``force``). ``keep_animation``:
    return the animation's visualizer as ``_animation`` (for a live viewer)."""
    out = check_folder(out_dir)
    paths = {name: check_output(out / file, force=True, what="figure", create_folder=True)
             for name, file in FIGURE_FILES.items()}
    if html is not None:  # (in the figure folder, it may be created with it)
        html_in_out = os.path.abspath(Path(html).parent) == os.path.abspath(out)
        html = check_output(html, force=force, what="HTML file", create_folder=html_in_out)
    check_distinct({"the HTML file": html, **{f"the figure {name}": path for name, path in paths.items()}})
    walker = _walker()
    problem, results = solve_walker(scenario, max_iter, verbose, adaptive_beta)
    D = problem.disturbance_set
    ds = D.grid(GRID_POINTS)
    evals = {name: evaluate(problem, res.policy, ds) for name, res in results.items()}
    i0 = int(np.argmin(np.linalg.norm(ds, axis=1)))
    report_results = {}
    for name, res in results.items():
        record = method_record(res, evals[name], evals[name].costs[i0], constrained=bool(problem.constraints))
        record["falls"] = int(np.count_nonzero(walker.falls(evals[name].xs)))
        record["min_hip_height"] = float(walker.hip_height(evals[name].xs).min())
        report_results[name] = record
    hs = results["hs-ddp"]
    bound_costs = vertex_optimal_costs(problem, hs if problem.constraints else hs.us, SolverOptions(max_iter=max_iter))
    comparison = _relative_change_over_grid(ds, evals["hs-ddp"].costs, evals["rh-ddp"].costs)
    i_hs = evals["hs-ddp"].worst_index
    with StagedOutputs() as outputs:  # every figure and the animation are published together, or none
        drawers = {
            "cost_over_d": lambda: plot_cost_over_disturbance_2d(
                ds, {k: e.costs for k, e in evals.items()}, paths["cost_over_d"],
                labels=("d1 (scales v_x)", "d2 (scales θ̇2)"),
                title="Two-link walker: closed-loop cost over D (cf. paper Fig. 4)", outputs=outputs),
            "worst_case_trajectories": lambda: plot_walker_trajectories(
                {k: e.xs[i_hs] for k, e in evals.items()}, walker.DT, problem.reset_steps[0],
                paths["worst_case_trajectories"],
                title=f"Under HS-DDP's worst case d = ({ds[i_hs][0]:+.2f}, {ds[i_hs][1]:+.2f}) (cf. paper Fig. 5)",
                outputs=outputs),
        }
        if problem.constraints:
            from ..viz.walker_plots import plot_pre_impact_states

            drawers["pre_impact"] = lambda: plot_pre_impact_states(
                {k: r.xs for k, r in results.items()}, problem.reset_steps[0], paths["pre_impact"],
                title="How each plan meets the impact", outputs=outputs)
        figures, skipped = draw_each(drawers)
        animation = {}
        if html is not None or keep_animation:
            from ..viz import meshcat as viz

            animation, not_animated = draw_each({"animation": lambda: viz.animate_results(problem, results, walker.visual())})
            skipped.update(not_animated)
            if animation and html is not None:
                _, not_written = draw_each({"html": lambda: viz.write_html(
                    html, animation["animation"], title=HTML_TITLE, force=force, outputs=outputs,
                    create_folder=html_in_out)})
                skipped.update(not_written)
    report = {
        "problem": {
            "name": "two-link-walker",
            "scenario": scenario,
            "x0": problem.x0.tolist(),
            "horizon": problem.horizon,
            "reset_step": problem.reset_steps[0],
            "dt": walker.DT,
            "disturbance_vertices": D.vertices.tolist(),
            "grid_points": len(ds),
            "fall_hip_height": walker.FALL_HIP_HEIGHT,
            "rh_adaptive_beta": _adaptive(scenario, adaptive_beta),
        },
        "results": report_results,
        "bound": {
            "vertex_optimal_costs": bound_costs.tolist(),
            "worst_case_lower_bound": float(bound_costs.max()),
        },
        "grid": grid_record(ds, evals),
        "comparison": comparison,
        "figures": {name: str(path) for name, path in figures.items()},
        "figures_skipped": skipped,
    }
    if html is not None and animation and "html" not in skipped:
        report["html"] = str(html)
    if keep_results:
        report["_problem"], report["_results"] = problem, results
    if keep_animation and animation:
        report["_animation"] = animation["animation"]
    return report


def _adaptive(scenario: str, adaptive_beta: bool | None) -> bool:
    return scenario == "swing" if adaptive_beta is None else bool(adaptive_beta)


def _relative_change_over_grid(ds, hs_costs, rh_costs) -> dict:
    """RH-DDP's cost relative to HS-DDP's at every grid point: its range and where the extremes are."""
    rel = (rh_costs - hs_costs) / np.abs(hs_costs)
    lo, hi = int(np.argmin(rel)), int(np.argmax(rel))
    return {"min_relative_change": float(rel[lo]), "min_at_d": ds[lo].tolist(),
            "max_relative_change": float(rel[hi]), "max_at_d": ds[hi].tolist()}


def format_report(report: dict) -> str:
    p, b = report["problem"], report["bound"]
    extra = {m: {"falls": str(r["falls"])} | ({"|g| [m]": f"{r['constraint_violation']:.1e}"}
                                              if "constraint_violation" in r else {})
             for m, r in report["results"].items()}
    lb = b["worst_case_lower_bound"]
    lines = [f"Two-link walker (paper §5.2, scenario '{p['scenario']}'): n = {p['horizon']} steps of "
             f"{p['dt']} s, impact at m = {p['reset_step']}, D = [-0.2, 0.2]^2, RH-DDP's beta "
             + ("adaptive" if p.get("rh_adaptive_beta") else "fixed"),
             f"closed-loop costs through the full impact over a {p['grid_points']}-point grid on D "
             f"(a fall: hip below {p['fall_hip_height']} m):", "",
             format_table(report["results"], extra), "",
             "per-vertex optimum (plan knowing d): " + ", ".join(
                 f"d = ({v[0]:+.1f}, {v[1]:+.1f}): {c:.3f}" for v, c in zip(p["disturbance_vertices"],
                                                                         b["vertex_optimal_costs"])),
             f"lower bound on any policy's worst case: {lb:.3f}; "
             + "; ".join(f"{m} is {100 * (r['worst_cost'] - lb) / lb:+.2f}% above it"
                         for m, r in report["results"].items()),
             "RH-DDP against HS-DDP over the grid: from {:+.2f}% at d = ({:+.2f}, {:+.2f}) to {:+.2f}% at "
             "d = ({:+.2f}, {:+.2f})".format(100 * report["comparison"]["min_relative_change"],
                                            *report["comparison"]["min_at_d"],
                                            100 * report["comparison"]["max_relative_change"],
                                            *report["comparison"]["max_at_d"]), ""]
    lines += [f"figure: {path}" for path in report["figures"].values()]
    if "html" in report:
        lines.append(f"animation: {report['html']}")
    lines += format_skipped(report.get("figures_skipped", {}))
    return "\n".join(lines)
