"""``rh-ddp demo walker``: the paper's §5.2 two-link walker, HS-DDP against RH-DDP, through the full impact.

Scenarios: ``paper`` starts one step before the impact (m = 1), as the paper does; ``swing`` starts in mid-swing
(m = 150 steps, 0.45 s, before touchdown), with the touchdown held by a switching-surface constraint, so that the
robust plan has time to shape the state it meets the impact with; ``steps`` walks K ≥ 2 consecutive steps from
the swing scenario's start (``robots.two_link_walker.make_walker_steps_problem``): each swing planned with its
touchdown constraint (the swing foot on the ground a natural step's length ahead), each heel strike j followed by its own paper disturbance d_j ∈ D, independently, so the
combined disturbance d = (d_1, …, d_K) ranges over D^K ⊂ R^{2K} and the scenario tree has 4^K leaves.

1. HS-DDP (D = {0}) from zero torques (``paper``), the simulated step's torques (``swing``) or, in ``steps``, a
   warm start built one step at a time (``walker_steps_warm_start``: the natural step's controls to the first
   heel strike, then each step solved on its own from the previous one's end and warm-started from its solution,
   the same step repeated, then the stop); RH-DDP on D = [−0.2, 0.2]², the paper's
   log-sum-exp (``robust_model="lse"``, named: this demo reproduces the paper), warm-started from HS-DDP: from its
   controls (Algorithm 3's U_WS) in ``paper``, from its whole result (policy and constraint multipliers) in
   ``swing`` and ``steps``. In ``swing`` RH-DDP also uses the adaptive β scale
   (``SolverOptions.adaptive_beta``) without which it crawls (docs/walker.md); ``steps`` has several uncertain
   resets, so RH-DDP is the scenario tree's minimax SQP (:mod:`rh_ddp.scenario_tree`), which has no β.
2. Both policies rolled out in closed loop through the nonlinear impacts on a grid over the disturbance space: 21 × 21
   over D (the four vertices included) with one impact; with K impacts the 3^(2K) tensor grid of D^K (every axis at
   −0.2, 0, 0.2), which holds all 2^(2K) combinations of vertices, the centre d = 0 and the midpoints. A rollout
   *falls* when the hip drops below 0.7 m at any time.
3. The per-vertex (per-leaf) optimum: HS-DDP with the disturbance known in advance and fixed at d_i (with K impacts
   every d_j of the leaf), warm-started from the nominal solution (``steps``: from the RH-DDP and the HS-DDP
   results, the lesser cost kept). No policy, which learns each d_j only at its impact, can beat the plan that
   knows d: J(π; d_i) ≥ V*(d_i), so max_i V*(d_i) is a lower bound on any policy's worst case (a local one: DDP
   finds local optima of the walker's nonconvex problem), and worst / bound says how much any policy could still
   gain (1: nothing).
4. The figures, into the demo's own folder (replaced on every run), and with ``html`` the animation (kept if it
   exists, unless ``force``: the one overwrite rule of :mod:`rh_ddp.outputs`), all checked before solving and
   published together at the end, so a failure leaves none of them; a figure that cannot be drawn (a failed
   solve's NaN or Inf) is skipped and the report says why (``figures_skipped``). With K impacts, for the worst
   grid point of each method: Fig. 4's cost maps over each impact's own d_j (the other impacts' d held at that
   point) and Fig. 5's trajectories under it; the closed-loop costs leaf by leaf against the per-leaf bound; how
   the plans meet the first impact; the animation under d = 0 and the two worst cases.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import OptionError
from ..lower_bound import vertex_optimal_costs
from ..outputs import StagedOutputs, check_distinct, check_folder, check_output
from ..problem import ControlBounds
from ..progress import phase
from ..rollout import evaluate
from ..solver import SolverOptions, VerboseLog, solve
from ..viz.plots import plot_cost_over_disturbance_2d, plot_walker_trajectories
from .common import draw_each, format_skipped, format_table, grid_record, method_record

GRID_POINTS = 21                 # per axis of D with one impact: 21 × 21 points
STEPS_GRID_POINTS = 3            # per axis of D^K with K impacts: −0.2, 0, 0.2, so 3^(2K) points (81 for K = 2)
STEPS_DEFAULT = 2                # = two_link_walker.STEPS_DEFAULT, kept here so the CLI needs no Pinocchio
FIGURE_FILES = {"cost_over_d": "fig4_cost_over_d.png", "worst_case_trajectories": "fig5_worst_case.png",
                "pre_impact": "fig_pre_impact.png"}  # (pre_impact: scenarios with a switching constraint)
#: The steps scenario's figures: Fig. 4 and Fig. 5 through HS-DDP's worst grid point (the names of the paper
#: scenario's) and through RH-DDP's, the costs leaf by leaf against the bound, the first impact's pre-impact states.
STEPS_FIGURE_FILES = {"cost_over_d": "fig4_cost_over_d.png", "cost_over_d_rh_worst": "fig4_cost_over_d_rh_worst.png",
                      "worst_case_trajectories": "fig5_worst_case.png",
                      "rh_worst_case_trajectories": "fig5_rh_worst_case.png", "leaf_costs": "fig_leaf_costs.png",
                      "pre_impact": "fig_pre_impact.png"}
HTML_TITLE = "rh-ddp: two-link walker, HS-DDP and RH-DDP"
#: two_link_walker.WALKER_SCENARIOS, its steps problem and its terrain step (:mod:`.walker_terrain`); no Pinocchio here
SCENARIOS = ("paper", "swing", "steps", "terrain")
D_LABELS = ("d1 (scales v_x)", "d2 (scales θ̇2)")


def _walker():
    from ..robots import two_link_walker  # Pinocchio is imported only when a walker demo runs

    return two_link_walker


def check_steps(scenario: str, steps=None, adaptive_beta: bool | None = None) -> int | None:
    """The number of impacts K of the ``steps`` scenario (``STEPS_DEFAULT`` if ``steps`` is None), None for the
    other scenarios; :class:`OptionError` for a K that is not a whole number >= 2, for ``steps`` given with another
    scenario, and for ``adaptive_beta`` with ``steps`` (its RH-DDP, the scenario tree's minimax SQP, has no β)."""
    if scenario != "steps":
        if steps is not None:
            raise OptionError(f"steps = {steps!r} is for the steps scenario (K consecutive uncertain heel strikes), "
                              f"not for the {scenario} scenario.")
        return None
    if adaptive_beta is not None:
        raise OptionError("the steps scenario's RH-DDP is the scenario tree's minimax SQP, which has no beta: "
                          "leave adaptive_beta at None.")
    K = STEPS_DEFAULT if steps is None else steps
    if isinstance(K, bool) or not isinstance(K, (int, np.integer)) or K < 2:
        raise OptionError(f"the steps scenario needs a whole number of steps K >= 2, got {steps!r}.")
    return int(K)


def check_u_max(u_max) -> float | None:
    """The torque limit |u_j| <= u_max (N·m, both joints) as a float, None for none; :class:`OptionError` for one
    that is not a positive finite number (every scenario holds it: the steps scenario's scenario tree by Box-DDP in
    its sweep too)."""
    if u_max is None:
        return None
    try:
        limit = float(u_max)
    except (TypeError, ValueError):
        limit = float("nan")
    if not (np.isfinite(limit) and limit > 0):
        raise OptionError(f"u_max must be a positive number of N·m, got {u_max!r}.")
    return limit


def make_walker(scenario: str = "paper", steps=None, u_max=None):
    """The scenario's problem (RH-DDP's: D at every impact); ``steps`` = K for the ``steps`` scenario; ``u_max``
    bounds both joints' torques, |u_j| <= u_max, in every rollout of both methods (Box-DDP)."""
    walker = _walker()
    K = check_steps(scenario, steps)
    limit = check_u_max(u_max)
    problem = walker.make_walker_steps_problem(K) if K else walker.make_walker_problem(scenario)
    return problem if limit is None else problem.with_control_bounds(ControlBounds.symmetric(limit))


def solve_walker(scenario: str = "paper", max_iter: int = 200, verbose: bool = False,
                 adaptive_beta: bool | None = None, steps: int | None = None, u_max: float | None = None,
                 robust: bool = True, scenarios: str = SolverOptions().scenarios):
    """Build the walker problem and solve it with HS-DDP then RH-DDP; returns (problem, {method: result}).
    ``robust`` False: HS-DDP alone (where RH-DDP's tree is too large to solve: ``benchmarks.walker_steps``).
    ``scenarios``: the ``steps`` scenario's tree, every leaf ("all") or reduced trees ("active",
    :mod:`rh_ddp.solvers.active_leaves`).

    ``adaptive_beta`` None: the scenario's choice (off for ``paper``, on for ``swing``; ``steps`` has no β).
    ``steps``: the number of impacts K of the ``steps`` scenario (default ``STEPS_DEFAULT``). ``u_max``: the torque
    limit of :func:`make_walker`."""
    K = check_steps(scenario, steps, adaptive_beta)
    walker = _walker()
    problem = make_walker(scenario, K, u_max)
    nominal = problem.nominal()
    opts = SolverOptions(max_iter=max_iter)
    warm_start = {"paper": None, "swing": walker.swing_warm_start, "steps": walker.walker_steps_warm_start}[scenario]
    if warm_start is not None:
        with phase("warm start" + (", step by step" if scenario == "steps" else "")):
            warm_start = warm_start(problem)
    with phase("HS-DDP", cap=max_iter) as shown:
        hs = solve(nominal, warm_start=warm_start, options=opts,
                   callback=VerboseLog(label="HS-DDP") if verbose else shown)
    if not robust:
        return problem, {"hs-ddp": hs}
    # the paper's reproduction: its log-sum-exp RH-DDP named; the steps' several resets take the scenario tree
    rh_opts = (SolverOptions(max_iter=max_iter, scenarios=scenarios) if scenario == "steps" else
               SolverOptions(max_iter=max_iter, adaptive_beta=_adaptive(scenario, adaptive_beta), robust_model="lse"))
    # with a touchdown constraint, RH-DDP starts from HS-DDP's policy and multipliers: its controls replayed open
    # loop would miss the touchdown under another d
    with phase("RH-DDP", cap=max_iter, alpha=True) as shown:
        rh = solve(problem, warm_start=hs if problem.constraints else hs.us, options=rh_opts,
                   callback=VerboseLog(label="RH-DDP") if verbose else shown)
    return problem, {"hs-ddp": hs, "rh-ddp": rh}


def disturbance_grid(problem) -> np.ndarray:
    """The closed-loop evaluation grid: 21 × 21 over D with one uncertain impact; with K of them the 3^(2K) tensor
    grid of D^K (every combination of vertices, the midpoints and the centre)."""
    return problem.disturbance_set.grid(grid_points(problem))


def grid_points(problem) -> int:
    """The evaluation grid's points per axis of D: 21 with one uncertain impact, 3 with several."""
    return GRID_POINTS if len(problem.uncertain_resets) == 1 else STEPS_GRID_POINTS


def closed_loop(problem, results: dict, ds: np.ndarray):
    """Each policy rolled out in closed loop under every row of ``ds``: ({method: Evaluation}, {method: its JSON
    record}), the record's nominal cost the one at the grid point nearest d = 0, with falls and the lowest hip."""
    walker = _walker()
    with phase("grid evaluation", total=len(results), unit="policies") as shown:
        evals = {}
        for name, res in results.items():
            evals[name] = evaluate(problem, res.policy, ds)
            shown.advance(worst_cost=float(evals[name].costs.max()))
    i0 = int(np.argmin(np.linalg.norm(ds, axis=1)))
    records = {}
    for name, res in results.items():
        record = method_record(res, evals[name], evals[name].costs[i0], constrained=bool(problem.constraints))
        record["falls"] = int(np.count_nonzero(walker.falls(evals[name].xs)))
        record["min_hip_height"] = float(walker.hip_height(evals[name].xs).min())
        record["max_control"] = float(np.max(np.abs(evals[name].us)))  # the largest |u_j| over the whole grid
        records[name] = record
    return evals, records


def leaf_rows(ds: np.ndarray, leaves: np.ndarray) -> np.ndarray:
    """The row of ``ds`` holding each leaf (a combination of vertices), in the leaves' order (a ValueError if the
    grid misses one)."""
    rows = []
    for leaf in leaves:
        hit = np.flatnonzero(np.all(np.abs(ds - leaf) <= 1e-12, axis=1))
        if not len(hit):
            raise ValueError(f"the grid does not contain the leaf d = {leaf.tolist()}")
        rows.append(int(hit[0]))
    return np.array(rows)


def run(scenario: str = "paper", max_iter: int = 200, out_dir: str | Path = "rh-ddp-output/walker",
        verbose: bool = False, keep_results: bool = False, adaptive_beta: bool | None = None, html=None,
        force: bool = False, keep_animation: bool = False, steps: int | None = None,
        u_max: float | None = None, scenarios: str = SolverOptions().scenarios) -> dict:
    """The whole demo; returns the JSON report (with ``_problem`` and ``_results`` if ``keep_results``).

    ``html``: also write the Meshcat animation there (an existing file only with ``force``). ``keep_animation``:
    return the animation's visualizer as ``_animation`` (for a live viewer). ``steps``: the number of impacts K of
    the ``steps`` scenario (default ``STEPS_DEFAULT``; an error with another scenario). ``u_max``: both joints'
    torque limit |u_j| <= u_max in N·m. ``scenarios``: the ``steps`` scenario's RH-DDP tree, every leaf ("all") or
    reduced trees over the leaves that decide the worst case ("active", :mod:`rh_ddp.solvers.active_leaves`)."""
    if scenario == "terrain":
        return _run_terrain(max_iter, out_dir, keep_results, adaptive_beta, html, force, keep_animation, steps,
                            u_max)
    K = check_steps(scenario, steps, adaptive_beta)
    u_max = check_u_max(u_max)
    out = check_folder(out_dir)
    paths = {name: check_output(out / file, force=True, what="figure", create_folder=True)
             for name, file in (STEPS_FIGURE_FILES if K else FIGURE_FILES).items()}
    html_in_out = False
    if html is not None:  # (in the figure folder, it may be created with it)
        html_in_out = os.path.abspath(Path(html).parent) == os.path.abspath(out)
        html = check_output(html, force=force, what="HTML file", create_folder=html_in_out)
    check_distinct({"the HTML file": html, **{f"the figure {name}": path for name, path in paths.items()}})
    if K:
        return _run_steps(K, max_iter, paths, verbose, keep_results, html, html_in_out, force, keep_animation, u_max,
                          scenarios)
    walker = _walker()
    problem, results = solve_walker(scenario, max_iter, verbose, adaptive_beta, u_max=u_max)
    D = problem.disturbance_set
    ds = disturbance_grid(problem)
    evals, report_results = closed_loop(problem, results, ds)
    hs = results["hs-ddp"]
    with phase("per-vertex bound", total=len(problem.scenario_vertices()), unit="vertices") as shown:
        bound_costs = vertex_optimal_costs(problem, hs if problem.constraints else hs.us,
                                           SolverOptions(max_iter=max_iter),
                                           on_vertex=lambda cost: shown.advance(worst_cost=cost))
    comparison = _relative_change_over_grid(ds, evals["hs-ddp"].costs, evals["rh-ddp"].costs)
    i_hs = evals["hs-ddp"].worst_index
    with StagedOutputs() as outputs:  # every figure and the animation are published together, or none
        drawers = {
            "cost_over_d": lambda: plot_cost_over_disturbance_2d(
                ds, {k: e.costs for k, e in evals.items()}, paths["cost_over_d"], labels=D_LABELS,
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
        animation = _animate(problem, results, None, html, force, keep_animation, outputs, skipped, html_in_out)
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
            "u_max": u_max,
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
    return _finish(report, problem, results, html, animation, skipped, keep_results, keep_animation)


def _run_terrain(max_iter: int, out_dir, keep_results: bool, adaptive_beta, html, force: bool,
                 keep_animation: bool, steps, u_max) -> dict:
    """The ``terrain`` scenario (:mod:`.walker_terrain`): the options it has no use for refused, in one sentence."""
    from . import walker_terrain

    unused = [name for name, value in (("adaptive_beta", adaptive_beta), ("steps", steps)) if value is not None] + \
        (["keep_animation"] if keep_animation else [])
    if unused:
        raise OptionError(f"the terrain scenario has no {unused[0]} (its plans are event-triggered, planned by the "
                          f"comb-tree solver; their animation is an HTML file, not a live viewer).")
    return walker_terrain.run(max_iter=max_iter, out_dir=out_dir, u_max=check_u_max(u_max),
                              keep_results=keep_results, html=html, force=force)


def _run_steps(K: int, max_iter: int, paths: dict, verbose: bool, keep_results: bool, html, html_in_out: bool,
               force: bool, keep_animation: bool, u_max: float | None = None,
               scenarios: str = SolverOptions().scenarios) -> dict:
    """The ``steps`` scenario after the outputs are checked: the solves, the closed loop over the 3^(2K) grid, the
    per-leaf bound (HS-DDP knowing every d_j, from the RH-DDP and the HS-DDP results), figures, animation."""
    from ..viz.walker_plots import plot_cost_slices, plot_leaf_costs, plot_pre_impact_states

    walker = _walker()
    problem, results = solve_walker("steps", max_iter, verbose, None, K, u_max, scenarios=scenarios)
    ds = disturbance_grid(problem)
    evals, report_results = closed_loop(problem, results, ds)
    leaves = problem.scenario_vertices()
    with phase("per-vertex bound", total=len(problem.scenario_vertices()), unit="leaves") as shown:
        bound_costs = vertex_optimal_costs(problem, [results["rh-ddp"], results["hs-ddp"]],
                                           SolverOptions(max_iter=max_iter),
                                           on_vertex=lambda cost: shown.advance(worst_cost=cost))
    lower_bound = float(bound_costs.max())
    comparison = _relative_change_over_grid(ds, evals["hs-ddp"].costs, evals["rh-ddp"].costs)
    worst = {name: e.worst_index for name, e in evals.items()}
    at_leaves = {name: e.costs[leaf_rows(ds, leaves)] for name, e in evals.items()}
    costs = {name: e.costs for name, e in evals.items()}
    with StagedOutputs() as outputs:  # every figure and the animation are published together, or none
        drawers = {}
        for method, (map_name, trajectory_name) in {"hs-ddp": ("cost_over_d", "worst_case_trajectories"),
                                                    "rh-ddp": ("cost_over_d_rh_worst",
                                                               "rh_worst_case_trajectories")}.items():
            i, who = worst[method], "HS-DDP" if method == "hs-ddp" else "RH-DDP"
            drawers[map_name] = (lambda i=i, who=who, name=map_name: plot_cost_slices(
                ds, costs, ds[i], paths[name], labels=D_LABELS, outputs=outputs,
                title=f"Two-link walker, {K} impacts: closed-loop cost over each impact's d_j through {who}'s "
                      f"worst case d = {_format_d(ds[i])} (cf. paper Fig. 4)"))
            drawers[trajectory_name] = (lambda i=i, who=who, name=trajectory_name: plot_walker_trajectories(
                {k: e.xs[i] for k, e in evals.items()}, walker.DT, list(problem.reset_steps), paths[name],
                title=f"Under {who}'s worst case d = {_format_d(ds[i])} (cf. paper Fig. 5)", outputs=outputs))
        drawers["leaf_costs"] = lambda: plot_leaf_costs(
            leaves, at_leaves, bound_costs, paths["leaf_costs"], outputs=outputs,
            title=f"Two-link walker, {K} impacts: closed-loop cost at each leaf and the plan knowing its d")
        drawers["pre_impact"] = lambda: plot_pre_impact_states(
            {k: r.xs for k, r in results.items()}, problem.reset_steps[0], paths["pre_impact"],
            title="How each plan meets the first impact", outputs=outputs)
        figures, skipped = draw_each({name: drawers[name] for name in STEPS_FIGURE_FILES})
        # the animation under d = 0 and each method's worst grid point (the 4^K leaves would be too many lanes)
        animated = _unique_rows(np.vstack([np.zeros(ds.shape[1]), ds[worst["hs-ddp"]], ds[worst["rh-ddp"]]]))
        animation = _animate(problem, results, animated, html, force, keep_animation, outputs, skipped,
                             html_in_out)
    report = {
        "problem": {
            "name": "two-link-walker",
            "scenario": "steps",
            "steps": K,
            "x0": problem.x0.tolist(),
            "horizon": problem.horizon,
            "reset_step": problem.reset_steps[0],  # the first impact (the paper scenario's field)
            "reset_steps": list(problem.reset_steps),
            "dt": walker.DT,
            "disturbance_vertices": problem.reset_node(0).disturbances.vertices.tolist(),  # D, at every impact
            "grid_points": len(ds),
            "grid_points_per_axis": STEPS_GRID_POINTS,
            "fall_hip_height": walker.FALL_HIP_HEIGHT,
            "rh_planner": ("scenario tree, minimax SQP (rh_ddp.scenario_tree)" if scenarios == "all" else
                           "reduced scenario trees over the active leaves (rh_ddp.solvers.active_leaves)"),
            "scenarios": scenarios,
            "u_max": u_max,
        },
        "results": report_results,
        "bound": {
            "leaves": leaves.tolist(),
            "vertex_optimal_costs": bound_costs.tolist(),
            "worst_case_lower_bound": lower_bound,
            "worst_leaf": leaves[int(np.argmax(bound_costs))].tolist(),
            "worst_to_bound": {name: r["worst_cost"] / lower_bound for name, r in report_results.items()},
            "closed_loop_at_leaves": {name: c.tolist() for name, c in at_leaves.items()},
        },
        "grid": grid_record(ds, evals),
        "comparison": comparison,
        "figures": {name: str(path) for name, path in figures.items()},
        "figures_skipped": skipped,
    }
    return _finish(report, problem, results, html, animation, skipped, keep_results, keep_animation)


def _animate(problem, results, ds, html, force, keep_animation, outputs, skipped: dict, create_folder: bool) -> dict:
    """The Meshcat animation of both policies (under ``ds``; None: d = 0 and D's vertices), staged as ``html`` if
    given; {"animation": visualizer} or {} (with the reason in ``skipped``)."""
    if html is None and not keep_animation:
        return {}
    from ..viz import meshcat as viz

    walker = _walker()
    with phase("animation"):
        animation, not_animated = draw_each({"animation": lambda: viz.animate_results(problem, results,
                                                                                      walker.visual(), ds=ds)})
        skipped.update(not_animated)
        if animation and html is not None:
            _, not_written = draw_each({"html": lambda: viz.write_html(
                html, animation["animation"], title=HTML_TITLE, force=force, outputs=outputs,
                create_folder=create_folder)})
            skipped.update(not_written)
    return animation


def _finish(report: dict, problem, results, html, animation: dict, skipped: dict, keep_results: bool,
            keep_animation: bool) -> dict:
    if html is not None and animation and "html" not in skipped:
        report["html"] = str(html)
    if keep_results:
        report["_problem"], report["_results"] = problem, results
    if keep_animation and animation:
        report["_animation"] = animation["animation"]
    return report


def _unique_rows(rows: np.ndarray) -> np.ndarray:
    """The rows in their order, each once."""
    kept = []
    for row in rows:
        if not any(np.array_equal(row, k) for k in kept):
            kept.append(row)
    return np.array(kept)


def _adaptive(scenario: str, adaptive_beta: bool | None) -> bool:
    return scenario == "swing" if adaptive_beta is None else bool(adaptive_beta)


def _relative_change_over_grid(ds, hs_costs, rh_costs) -> dict:
    """RH-DDP's cost relative to HS-DDP's at every grid point: its range and where the extremes are."""
    rel = (rh_costs - hs_costs) / np.abs(hs_costs)
    lo, hi = int(np.argmin(rel)), int(np.argmax(rel))
    return {"min_relative_change": float(rel[lo]), "min_at_d": ds[lo].tolist(),
            "max_relative_change": float(rel[hi]), "max_at_d": ds[hi].tolist()}


def _format_d(d, digits: int = 2) -> str:
    return "(" + ", ".join(f"{x:+.{digits}f}" for x in d) + ")"


def format_report(report: dict) -> str:
    if report["problem"]["scenario"] == "terrain":
        from .walker_terrain import format_report as format_terrain

        return format_terrain(report)
    p, b = report["problem"], report["bound"]
    extra = {m: {"falls": str(r["falls"])} | ({"|g| [m]": f"{r['constraint_violation']:.1e}"}
                                              if "constraint_violation" in r else {})
             | ({"max |u| [N·m]": f"{r['max_control']:.3f}"} if "max_control" in r else {})
             for m, r in report["results"].items()}
    lb = b["worst_case_lower_bound"]
    if p["scenario"] == "steps":
        K = p["steps"]
        costs = b["vertex_optimal_costs"]
        lo, hi = min(range(len(costs)), key=costs.__getitem__), max(range(len(costs)), key=costs.__getitem__)
        lines = [f"Two-link walker over {K} uncertain heel strikes (scenario 'steps'): n = {p['horizon']} steps of "
                 f"{p['dt']} s, impacts at m = {', '.join(map(str, p['reset_steps']))}, each followed by its own "
                 f"d_j in D = [-0.2, 0.2]^2 ({len(b['leaves'])} leaves); RH-DDP over the scenario tree",
                 f"closed-loop costs through every impact over a {p['grid_points']}-point grid on D^{K} "
                 f"({p['grid_points_per_axis']} per axis: every combination of vertices, the midpoints, the centre; "
                 f"a fall: hip below {p['fall_hip_height']} m):", "",
                 format_table(report["results"], extra), "",
                 f"per-leaf optimum (the plan knowing every d_j): from {costs[lo]:.3f} at d = "
                 f"{_format_d(b['leaves'][lo], 1)} to {costs[hi]:.3f} at d = {_format_d(b['leaves'][hi], 1)}",
                 f"lower bound on any policy's worst case: {lb:.3f}; "
                 + "; ".join(f"{m} worst / bound = {b['worst_to_bound'][m]:.4f}" for m in report["results"])]
    else:
        lines = [f"Two-link walker (paper §5.2, scenario '{p['scenario']}'): n = {p['horizon']} steps of "
                 f"{p['dt']} s, impact at m = {p['reset_step']}, D = [-0.2, 0.2]^2, RH-DDP's beta "
                 + ("adaptive" if p.get("rh_adaptive_beta") else "fixed")
                 + (f", |u_j| <= {p['u_max']:g} N·m" if p.get("u_max") is not None else ""),
                 f"closed-loop costs through the full impact over a {p['grid_points']}-point grid on D "
                 f"(a fall: hip below {p['fall_hip_height']} m):", "",
                 format_table(report["results"], extra), "",
                 "per-vertex optimum (plan knowing d): " + ", ".join(
                     f"d = ({v[0]:+.1f}, {v[1]:+.1f}): {c:.3f}" for v, c in zip(p["disturbance_vertices"],
                                                                             b["vertex_optimal_costs"])),
                 f"lower bound on any policy's worst case: {lb:.3f}; "
                 + "; ".join(f"{m} is {100 * (r['worst_cost'] - lb) / lb:+.2f}% above it"
                             for m, r in report["results"].items())]
    c = report["comparison"]
    lines += [f"RH-DDP against HS-DDP over the grid: from {100 * c['min_relative_change']:+.2f}% at d = "
              f"{_format_d(c['min_at_d'])} to {100 * c['max_relative_change']:+.2f}% at d = {_format_d(c['max_at_d'])}",
              ""]
    lines += [f"figure: {path}" for path in report["figures"].values()]
    if "html" in report:
        lines.append(f"animation: {report['html']}")
    lines += format_skipped(report.get("figures_skipped", {}))
    return "\n".join(lines)
