"""``rh-ddp demo walker --scenario terrain``: the two-link walker's step onto ground of uncertain height
(issue 35), the touchdown triggered where the swing foot meets the ground
(:mod:`rh_ddp.robots.two_link_walker_terrain`; docs/design-terrain.md, "The walker's terrain step").

Four plans, each executed event-triggered (its flight law by the clock until the swing foot meets the ground, then
its stance law from the contact) on ``evaluated`` grounds evenly spaced in [−δ, +δ]:

- **HS-DDP** and **RH-DDP** of the swing scenario (``rh-ddp demo walker --scenario swing``: fixed-step, the
  touchdown held at m = 150 by a switching-surface constraint; RH-DDP over today's velocity disturbance
  D = [−0.2, 0.2]² after the impact, not over the ground): the plans a user has without the terrain disturbance,
  converted by :func:`rh_ddp.events.fixed_step.fixed_step_event_policy` (a late touchdown waits under the last
  pre-impact law, as ``rh-ddp simulate`` runs it);
- **HS-DDP, event-triggered**: the comb-tree solver (:class:`rh_ddp.solvers.event_tree.EventTreeSolver`) on the
  nominal ground alone, its touchdown where the foot meets it (free in time, where the swing scenario's is held at
  m), from the natural swing law;
- **RH-terrain**: the worst case over ``planned`` grounds evenly spaced in [−δ, +δ] (the ends included), warm
  started from the lower-cost of the two HS-DDP plans on those grounds; its stance law interpolated in the measured
  ground between the planned ones, and refined over the evaluated grounds (:func:`rh_ddp.events.refine.refine_grounds`).

The per-ground optimum (each planned ground known in advance and planned alone, from RH-terrain's trunk and that
ground's branch and from the event-triggered HS-DDP plan: the lower) bounds every non-anticipative policy's worst
case over the planned grounds from below where every such solve converged, and is called an estimate otherwise.
Deterministic: the same numbers every run, up to the timings.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np

from ..errors import OptionError
from ..outputs import StagedOutputs, check_distinct, check_folder, check_output
from ..progress import phase
from ..solvers.base import SolverOptions
from ..solvers.event_tree import EventTreeSolver
from .common import cell, clip, draw_each, format_skipped

PLANNED_GROUNDS = 5      # the grounds RH-terrain plans over, the ends of [−δ, +δ] included
EVALUATED_GROUNDS = 21   # the grounds every plan is executed on
FIGURE_FILES = {"cost_over_ground": "fig_cost_over_ground.png"}
HTML_TITLE = "rh-ddp: two-link walker stepping onto ground of uncertain height"
#: The animation's lane labels (short enough to be read beside a lane).
LANE_LABELS = {"hs-ddp": "HS-DDP, fixed step", "rh-ddp": "RH-DDP, velocity D", "hs-ddp-event": "HS-DDP, by contact",
               "rh-terrain": "RH-terrain"}
MUJOCO_FRICTION = 0.7    # μ of MuJoCo's contacts (a config's [limits] friction default)
#: The plans, in the order of the table: (key, label).
PLANS = (("hs-ddp", "HS-DDP (swing, fixed step)"), ("rh-ddp", "RH-DDP (swing, velocity D)"),
         ("hs-ddp-event", "HS-DDP (nominal ground, event-triggered)"), ("rh-terrain", "RH-terrain"))


def _terrain():
    from ..robots import two_link_walker_terrain  # Pinocchio is imported only when the demo runs

    return two_link_walker_terrain


def check_offset(offset) -> float:
    """δ as a float; :class:`OptionError` for one that is not a positive number below the swing foot's height at
    x0 (13.1 mm: every ground must lie below the foot the walker starts with)."""
    try:
        delta = float(offset)
    except (TypeError, ValueError):
        delta = float("nan")
    clearance = _terrain().terrain_step().clearance
    if not (math.isfinite(delta) and 0 < delta < clearance):
        raise OptionError(f"the terrain offset must be a positive number of metres below the swing foot's height at "
                          f"the start ({clearance:.4f} m), got {offset!r}.")
    return delta


def check_grounds(planned, evaluated) -> tuple[int, int]:
    """(planned, evaluated) as whole numbers >= 2; :class:`OptionError` otherwise."""
    for name, value in (("planned grounds", planned), ("evaluated grounds", evaluated)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 2:
            raise OptionError(f"the number of {name} must be a whole number >= 2, got {value!r}.")
    return int(planned), int(evaluated)


def evaluate(step, policy, offsets) -> dict:
    """The policy executed event-triggered on each ground offset: per ground the cost (T7), the fall, the touchdown
    time (periods from x0), the swing foot's speed at the contact, the largest torque and the lowest hip; with the
    worst and mean cost and the falls over the grounds."""
    from ..events.rollout import event_rollout
    from ..robots import two_link_walker as walker

    rows = []
    for h in offsets:
        roll = event_rollout(step.problem, policy, float(h))
        landed = roll.touchdown_index is not None and np.isfinite(roll.cost)
        xs = np.vstack([roll.xs_pre] + ([roll.touchdown.x_minus[None], roll.xs_post] if landed else []))
        rows.append(dict(offset=float(h), cost=float(roll.cost) if landed else math.inf, fell=step.falls(roll),
                         touchdown_time=float(roll.touchdown_time) if landed else math.nan,
                         touchdown_speed=float(np.linalg.norm(walker.foot_velocities(roll.touchdown.x_minus)[1]))
                         if landed else math.nan,
                         max_torque=float(np.abs(np.vstack([roll.us_pre] + ([roll.us_post] if landed else []))).max()),
                         min_hip_height=float(walker.hip_height(xs).min())))
    costs = np.array([r["cost"] for r in rows])
    worst = int(np.argmax(costs))
    return dict(rows=rows, worst_cost=float(costs[worst]), worst_offset=rows[worst]["offset"],
                mean_cost=float(costs.mean()), falls=int(sum(r["fell"] for r in rows)),
                touchdown_times=[min(r["touchdown_time"] for r in rows), max(r["touchdown_time"] for r in rows)],
                max_touchdown_speed=float(np.nanmax([r["touchdown_speed"] for r in rows])),
                max_torque=float(max(r["max_torque"] for r in rows)),
                min_hip_height=float(min(r["min_hip_height"] for r in rows)))


def sim_model(u_max: float | None = None):
    """The walker's MuJoCo model (:func:`rh_ddp.sim.model.build_sim_model` of the swing scenario's problem: the
    shipped URDF, a 1 cm sphere on each foot, the stance foot on the ground plane and the swing foot onto the terrain
    plane that a terrain offset moves, μ = 0.7, sub-steps of 0.5 ms; motors clamped at ``u_max``), checked against
    Pinocchio's (mass, centre of mass, mass matrix, frames, accelerations)."""
    from ..problem import ControlBounds
    from ..robots import two_link_walker as walker
    from ..sim.model import build_sim_model, check_against_pinocchio

    fixed = walker.make_walker_problem("swing")
    if u_max is not None:
        fixed = fixed.with_control_bounds(ControlBounds.symmetric(u_max))
    sim = build_sim_model(fixed, walker.robot().model, walker.default_urdf_path(), ground_height=0.0,
                          friction=MUJOCO_FRICTION, dt=walker.DT)
    sim.meta["check"] = check_against_pinocchio(sim)
    return sim


def simulate(step, policy, sim, offsets, check: bool = False) -> dict:
    """The policy executed in MuJoCo on each terrain offset (:class:`rh_ddp.sim.event_policy.EventPolicyRunner`:
    the flight law by the clock from MuJoCo's measured state, the switch at MuJoCo's first swing-foot contact to the
    stance law of the ground measured there, its torques through the legs' relabelling): per ground the cost as the
    plan computes it (T7), the fall and the touchdown time; with the worst and mean cost and the falls.
    ``check``: the chart and motor map checked against the events layer's model first."""
    from ..sim.event_policy import EventPolicyRunner, fell, run_cost

    runner = EventPolicyRunner(sim, step, policy, check=check)
    rows = []
    for h in offsets:
        run = runner.run(float(h))
        cost = run_cost(step.problem, run)
        rows.append(dict(offset=float(h), cost=cost, fell=bool(fell(step, run)),
                         touchdown_time=math.nan if run.touchdown_time is None else float(run.touchdown_time),
                         measured_ground=float(run.measured_ground)))
    costs = np.array([r["cost"] for r in rows])
    worst = int(np.argmax(costs))
    return dict(rows=rows, worst_cost=float(costs[worst]), worst_offset=rows[worst]["offset"],
                mean_cost=float(costs.mean()), falls=int(sum(r["fell"] for r in rows)))


def plan(step, offset: float, planned: int, max_iter: int, u_max: float | None = None,
         evaluated: int | None = None) -> dict:
    """The four plans of the module docstring and the per-ground solves: {"plans": {key: {policy (event-triggered),
    status, iterations, solve_time_s, message}}, "grounds": the planned offsets, "per_ground": [EventTreeResult]}.
    ``evaluated``: RH-terrain refined over that many grounds evenly spaced in [−δ, +δ]
    (:func:`rh_ddp.events.refine.refine_grounds`: the planned grounds then include the ones it added)."""
    from ..events.policy import BranchedEventPolicy
    from .walker_demo import solve_walker

    opts = SolverOptions(max_iter=max_iter)
    fixed, results = solve_walker("swing", max_iter, u_max=u_max)
    m = fixed.reset_steps[0]
    plans = {key: dict(policy=step.event_policy(res.policy, m), status=res.status.value, iterations=res.iterations,
                       solve_time_s=res.solve_time_s, message=res.message) for key, res in results.items()}
    with phase("HS-DDP, event-triggered", cap=max_iter):
        nominal = EventTreeSolver(step.problem, [0.0], opts).solve(step.warm_start())
    plans["hs-ddp-event"] = _record(nominal)
    grounds = np.linspace(-offset, offset, planned)
    from ..events.rollout import event_rollout

    # the HS-DDP plan of the lower worst case over the planned grounds warm-starts RH-terrain
    starts = [plans["hs-ddp"]["policy"], nominal.policy]
    init = min(starts, key=lambda pol: max(event_rollout(step.problem, pol, float(h)).cost for h in grounds))
    with phase("RH-terrain", cap=max_iter):
        robust_result = EventTreeSolver(step.problem, grounds, opts).solve(
            BranchedEventPolicy(grounds, init.pre, [init.posts[0]] * planned))
        if evaluated is not None:
            from ..events.refine import refine_grounds

            robust_result, grounds = refine_grounds(
                step.problem, step.ground, robust_result, grounds, np.linspace(-offset, offset, evaluated),
                lambda offsets, start: EventTreeSolver(step.problem, offsets, opts).solve(start))
    plans["rh-terrain"] = _record(robust_result)
    singles = []
    with phase("per-ground optimum", total=len(grounds), unit="grounds") as shown:
        for s, h in enumerate(grounds):
            tries = [EventTreeSolver(step.problem, [h], opts).solve(
                BranchedEventPolicy(np.array([h]), robust_result.policy.pre, [robust_result.policy.posts[s]]))]
            tries.append(nominal if h == 0.0 else EventTreeSolver(step.problem, [h], opts).solve(
                BranchedEventPolicy(np.array([h]), nominal.policy.pre, [nominal.policy.posts[0]])))
            singles.append(min(tries, key=lambda r: r.worst_cost))
            shown.advance(worst_cost=singles[-1].worst_cost)
    return dict(plans=plans, grounds=grounds, per_ground=singles)


def _record(result) -> dict:
    return dict(policy=result.policy, status=result.status.value, iterations=result.iterations,
                solve_time_s=result.solve_time_s, message=result.message)


def run(max_iter: int = 200, out_dir: str | Path = "rh-ddp-output/walker", offset: float | None = None,
        planned: int = PLANNED_GROUNDS, evaluated: int = EVALUATED_GROUNDS, u_max: float | None = None,
        keep_results: bool = False, html=None, force: bool = False) -> dict:
    """The whole terrain scenario; returns the JSON report (``_step`` and ``_plans`` with ``keep_results``). The
    figure goes into ``out_dir`` (replaced on every run), checked before solving; with ``html`` the animation of
    every plan on the lowest, the nominal and the highest ground (:func:`animate`) there too (an existing file only
    with ``force``), published with the figure."""
    terrain = _terrain()
    delta = terrain.TERRAIN_OFFSET if offset is None else check_offset(offset)
    planned, evaluated = check_grounds(planned, evaluated)
    out = check_folder(out_dir)
    paths = {name: check_output(out / file, force=True, what="figure", create_folder=True)
             for name, file in FIGURE_FILES.items()}
    html_in_out = False
    if html is not None:
        html_in_out = Path(html).resolve().parent == Path(out).resolve()
        html = check_output(html, force=force, what="HTML file", create_folder=html_in_out)
        check_distinct({"the HTML file": html, **{f"the figure {name}": path for name, path in paths.items()}})
    step = terrain.terrain_step(u_max)
    planned_result = plan(step, delta, planned, max_iter, u_max, evaluated)
    plans, grounds, singles = planned_result["plans"], planned_result["grounds"], planned_result["per_ground"]
    dense = np.linspace(-delta, delta, evaluated)
    with phase("evaluation over the grounds", total=len(plans), unit="plans") as shown:
        evals = {}
        for key, _ in PLANS:
            evals[key] = evaluate(step, plans[key]["policy"], dense)
            shown.advance(worst_cost=evals[key]["worst_cost"])
    mujoco_runs = {}
    mujoco_skipped = None if importlib.util.find_spec("mujoco") is not None else \
        "MuJoCo is not installed: pip install 'rh-ddp[sim]' (the sim extra)"
    if mujoco_skipped is None:
        with phase("MuJoCo over the grounds", total=len(plans), unit="plans") as shown:
            sim = sim_model(u_max)
            for i, (key, _) in enumerate(PLANS):
                mujoco_runs[key] = simulate(step, plans[key]["policy"], sim, dense, check=i == 0)
                shown.advance(worst_cost=mujoco_runs[key]["worst_cost"])
    converged = [s.worst_cost for s in singles if s.converged]
    bound = max(converged) if converged else max(s.worst_cost for s in singles)
    bound_kind = "lower bound" if converged else "estimate"
    with StagedOutputs() as outputs:
        from ..viz.walker_plots import plot_cost_over_ground

        landed = {label: [(r["offset"], r["cost"]) for r in evals[key]["rows"] if math.isfinite(r["cost"])]
                  for key, label in PLANS}
        fell = {label: [r["offset"] for r in evals[key]["rows"] if r["fell"]] for key, label in PLANS}
        in_mujoco = {label: [(r["offset"], r["cost"]) for r in mujoco_runs[key]["rows"] if math.isfinite(r["cost"])]
                     for key, label in PLANS if key in mujoco_runs}
        drawers = {"cost_over_ground": lambda: plot_cost_over_ground(
            landed, fell, grounds, [s.worst_cost for s in singles], paths["cost_over_ground"], outputs=outputs,
            mujoco=in_mujoco,
            title="Two-link walker stepping onto ground of uncertain height: cost over the ground's offset")}
        if html is not None:
            from ..viz.meshcat import write_html

            drawers["html"] = lambda: write_html(html, animate(step, plans, delta), title=HTML_TITLE, force=force,
                                                 outputs=outputs, create_folder=html_in_out)
        figures, skipped = draw_each(drawers)
        animation = figures.pop("html", None)
    report = {
        "problem": {
            "name": "two-link-walker",
            "scenario": "terrain",
            "x0": step.problem.x0.tolist(),
            "dt": step.problem.dt,
            "flight_periods": step.problem.pre_steps,
            "stance_periods": step.problem.post_steps,
            "swing_foot_clearance": step.clearance,
            "ground_offset": [-delta, delta],
            "planned_grounds": grounds.tolist(),
            "evaluated_grounds": evaluated,
            "u_max": u_max,
        },
        "results": {key: {**{k: v for k, v in plans[key].items() if k != "policy"},
                          **{k: v for k, v in evals[key].items() if k != "rows"}} for key, _ in PLANS},
        "per_ground": {"costs": [s.worst_cost for s in singles], "statuses": [s.status.value for s in singles],
                       "bound": bound, "kind": bound_kind,
                       "worst_to_bound": {key: evals[key]["worst_cost"] / bound for key, _ in PLANS}},
        "grounds": {key: evals[key]["rows"] for key, _ in PLANS},
        "mujoco": {key: {k: v for k, v in run.items() if k != "rows"} for key, run in mujoco_runs.items()},
        "mujoco_grounds": {key: run["rows"] for key, run in mujoco_runs.items()},
        "mujoco_skipped": mujoco_skipped,
        "figures": {name: str(path) for name, path in figures.items()},
        "figures_skipped": skipped,
    }
    if animation is not None:
        report["html"] = str(animation)
    if keep_results:
        report["_step"], report["_plans"] = step, plans
    return report


def animate(step, plans: dict, offset: float):
    """The Meshcat animation of every plan (one row each, in :data:`PLANS`' order, labelled by :data:`LANE_LABELS`)
    run event-triggered on the lowest, the nominal and the highest ground: its flight samples, then its stance
    samples from the contact (the sub-period of the touchdown is not drawn: the stance starts on the next frame),
    the configuration after the heel strike mapped back through the legs' relabelling so that each drawn leg stays
    the same physical leg. The ground strip is drawn at the nominal ground; each case's label gives its ground."""
    from ..events.rollout import event_rollout
    from ..robots import two_link_walker as walker
    from ..viz.meshcat import animate_cases

    robot = walker.visual()
    nq = walker.NQ
    trajectories = {}
    for key, _ in PLANS:
        cases = {}
        for h in (-offset, 0.0, offset):
            roll = event_rollout(step.problem, plans[key]["policy"], step.ground + h)
            if roll.touchdown_index is None:
                continue
            post = np.array(roll.xs_post, copy=True)
            post[:, :nq] = np.array([robot.relabel(q) for q in post[:, :nq]])
            cases[f"ground {100 * h:+.0f} cm"] = np.vstack([roll.xs_pre[:roll.touchdown_index + 1], post])
        trajectories[LANE_LABELS[key]] = cases
    return animate_cases(robot, trajectories, step.problem.dt, ground_height=step.ground, title=HTML_TITLE,
                         notes=[f"each plan run by contact on ground {100 * offset:.0f} cm lower, at, and "
                                f"{100 * offset:.0f} cm higher than the map (the ground strip: the map's)"])


def format_report(report: dict) -> str:
    p, b = report["problem"], report["per_ground"]
    lo, hi = p["ground_offset"]
    lines = [f"Two-link walker stepping onto ground of uncertain height (scenario 'terrain'): the swing foot meets the "
             f"ground at h in [{100 * lo:+.1f}, {100 * hi:+.1f}] cm (it starts {1000 * p['swing_foot_clearance']:.1f} "
             f"mm above the nominal ground), dt = {p['dt']} s, {p['stance_periods']} periods after the contact"
             + (f", |u_j| <= {p['u_max']:g} N·m" if p.get("u_max") is not None else ""),
             f"every plan executed event-triggered on {p['evaluated_grounds']} grounds (a fall: hip below 0.7 m, or "
             f"no touchdown); RH-terrain planned over {len(p['planned_grounds'])}:", "",
             "| plan | status | falls | worst cost | at (cm) | mean cost | touchdown (periods) "
             "| touchdown speed (m/s) | max abs torque (N·m) | worst / per-ground bound | MuJoCo: falls | MuJoCo: worst "
             "cost | at (cm) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, label in PLANS:
        r, mj = report["results"][key], report["mujoco"].get(key)
        sim = "| - | - | - |" if mj is None else \
            f"| {mj['falls']} | {cell(mj['worst_cost'], '.4f')} | {100 * mj['worst_offset']:+.1f} |"
        lines.append(f"| {label} | {clip(r['status'], 16)}, {r['iterations']} it | {r['falls']} | "
                     f"{cell(r['worst_cost'], '.4f')} | {100 * r['worst_offset']:+.1f} | {cell(r['mean_cost'], '.4f')} "
                     f"| {r['touchdown_times'][0]:.1f} – {r['touchdown_times'][1]:.1f} | "
                     f"{cell(r['max_touchdown_speed'])} | {cell(r['max_torque'], '.2f')} | "
                     f"{cell(b['worst_to_bound'][key], '.3f')} {sim}")
    if report.get("mujoco_skipped"):
        lines += ["", f"not run in MuJoCo: {report['mujoco_skipped']}"]
    lines += ["", "per-ground optimum (each planned ground known in advance and planned alone): "
              + ", ".join(f"{100 * h:+.1f} cm: {c:.4f} ({s})" for h, c, s in zip(p["planned_grounds"], b["costs"],
                                                                              b["statuses"])),
              f"per-ground {b['kind']}: {b['bound']:.4f}"
              + ("" if b["kind"] == "lower bound" else " (no per-ground solve converged: not a bound)"), ""]
    lines += [f"figure: {path}" for path in report["figures"].values()]
    if "html" in report:
        lines.append(f"animation: {report['html']}")
    lines += format_skipped(report.get("figures_skipped", {}))
    return "\n".join(lines)
