"""The event-triggered landing plans replayed in MuJoCo over ground of uncertain height:
``python -m rh_ddp.events.mujoco_replay [--config examples/solo12_landing.toml] [--offset 0.02] [--planned 9]
[--evaluate 21] [--max-iter 100] [--level-feet-weight W] [--json]``.

The config's landing (:func:`rh_ddp.events.legged_landing.landing_from_config`) is planned as
``python -m rh_ddp.events.solo12_terrain`` plans it, by :class:`rh_ddp.solvers.event_tree.EventTreeSolver` from the
config's PD warm start: *nominal*, for h = 0 alone; *RH-terrain*, the worst case over ``--planned`` grounds evenly
spaced in [−δ, +δ], refined over the evaluated ones (:func:`rh_ddp.events.refine.refine_grounds`: a ground the plan
does worse on than its planned worst joins the planned ones, one a round, its count in the plan's name); beside them the config's own fixed-step HS-DDP and RH-DDP plans, run event-triggered
(:func:`rh_ddp.events.fixed_step.landing_plans`). Each plan is then run on ``--evaluate`` terrain offsets evenly spaced in [−δ, +δ] (the ends and
the interior) twice: in MuJoCo (:class:`rh_ddp.sim.event_policy.EventPolicyRunner`: the trunk law by the clock, the
switch at the first foot contact MuJoCo detects, to the post-impact law of the ground measured there, the torques
clamped to the config's bound by MuJoCo's motors), and in the plan's own model
(:func:`rh_ddp.events.rollout.event_rollout`, with the same torque clamp), beside each other. Printed per plan and
per offset: falls, MuJoCo's cost as the plan computes it (and the plan's own), touchdown times, the commanded torque
against the bound, MuJoCo's smallest normal force over the stance and its friction use, the touchdown speeds, and the
sim-to-model gap (:func:`rh_ddp.sim.event_policy.sim_to_model_gap`). ``--json``: one JSON object with every number
on stdout instead. Deterministic up to the timings.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from ..config import load_config
from ..errors import RhDdpError
from ..outputs import json_safe
from .legged_landing import LeggedLanding, landing_from_config
from .policy import BranchedEventPolicy
from .rollout import event_rollout
from .fixed_step import landing_plans
from .solo12_terrain import FIXED_STEP_LABELS, add_terrain_arguments, bad_terrain_arguments, plan_terrain


def touchdown_period_check(runner, landing: LeggedLanding, policy) -> dict:
    """The plan's touchdown period on the nominal ground run alone in MuJoCo: from the plan's own state at its start
    under its held (clamped) torque, the terrain moved out of the way, the lowest foot's height above the ground
    (m) when the plan's foot touches it (at the plan's fraction τ, to MuJoCo's sub-step) and the feet's largest
    speed there, MuJoCo's and the plan's. The plan's step of length τ dt is semi-implicit, q' = q + h (v + h a):
    it moves a foot accelerating at a by h² a / 2 further than the continuous motion does."""
    import mujoco

    p, sim = landing.problem, runner.sim
    roll = event_rollout(p, policy, landing.ground, u_limit=landing.torque_limit)
    if roll.touchdown is None:
        return dict(height=math.nan, speed=math.nan, model_speed=math.nan, tau=math.nan)
    k, tau = roll.touchdown_index, roll.touchdown.tau
    sim.set_ground(sim.ground_height - 1.0)
    try:
        data = sim.new_data()
        runner.place(data, roll.xs_pre[k])
        data.ctrl[:] = runner.motor_torques(roll.us_pre[k])
        for _ in range(max(1, round(tau * sim.substeps))):
            mujoco.mj_step(sim.mj_model, data)
        x = runner.measure(data)
    finally:
        sim.set_ground(sim.ground_height)
    return dict(height=p.foot.value(x) - landing.ground, speed=landing.touchdown_speed(x),
                model_speed=landing.touchdown_speed(roll.touchdown.x_minus), tau=tau, period=k)


def largest_trunk_gain(policy) -> tuple[float, int]:
    """(the largest spectral norm of the trunk law's gains K_k, its period k)."""
    norms = [float(np.linalg.norm(K, 2)) for K in policy.pre.Ks]
    k = int(np.argmax(norms))
    return norms[k], k


def replay_row(runner, landing: LeggedLanding, policy, offset: float) -> dict:
    """One terrain offset: the MuJoCo run and the plan's own rollout (torques clamped to the bound, as MuJoCo's
    motors clamp them), and what they measured."""
    from ..sim.event_policy import cost_terms, fell, run_cost, sim_to_model_gap

    p = landing.task_problem  # the limits' penalties left out, as rh-ddp simulate's costs leave them out
    run = runner.run(offset)
    roll = event_rollout(p, policy, landing.ground + offset, u_limit=landing.torque_limit)
    gap = sim_to_model_gap(run, roll)
    forces = run.stance_normal_forces
    m = run.measures
    return dict(offset=float(offset), fell=fell(landing, run), diverged=run.diverged,
                missed_touchdown=run.touchdown_index is None and not run.diverged,
                cost=run_cost(p, run), cost_plan_impact=run_cost(p, run, plan_impact=True),
                cost_terms=cost_terms(p, run),
                model_cost=roll.cost, model_fell=landing.falls(roll),
                touchdown_time=run.touchdown_time, model_touchdown_time=roll.touchdown_time,
                measured_ground_error=run.measured_ground - (landing.ground + offset)
                if run.touchdown_index is not None else math.nan,
                u_max=float(np.abs(run.us_commanded).max()) if len(run.us_commanded) else 0.0,
                model_u_max=float(np.abs(np.vstack([roll.us_pre, roll.us_post])).max()),
                fz_min=float(forces.min()) if forces.size else math.nan,
                feet_off=float(np.mean(forces <= 0.0)) if forces.size else math.nan,
                friction_use=m.friction_use, slip=m.slip, penetration=m.penetration,
                peak_normal_force=m.peak_normal_force, peak_joint_speed=m.peak_joint_speed,
                touchdown_speed=m.touchdown_speed,
                model_touchdown_speed=landing.touchdown_speed(roll.touchdown.x_minus) if roll.touchdown else math.nan,
                gap_flight=gap.flight, gap_flight_q=gap.flight_q, gap_stance=gap.stance, gap_stance_q=gap.stance_q,
                gap_stance_after=gap.stance_after)


def summary(rows: list[dict]) -> dict:
    """Over the offsets: falls, worst and mean cost (MuJoCo's and the plan's own), and the extremes of the rest."""
    def pick(key, how):
        values = [r[key] for r in rows if r[key] is not None and not (isinstance(r[key], float) and
                                                                        math.isnan(r[key]))]
        return float(how(values)) if values else math.nan

    costs = np.array([r["cost"] for r in rows])
    return dict(runs=len(rows), falls=sum(r["fell"] for r in rows), diverged=sum(r["diverged"] for r in rows),
                model_falls=sum(r["model_fell"] for r in rows),
                worst_cost=float(costs.max()), worst_offset=rows[int(costs.argmax())]["offset"],
                mean_cost=float(costs.mean()), worst_cost_plan_impact=pick("cost_plan_impact", max),
                model_worst_cost=pick("model_cost", max), model_mean_cost=pick("model_cost", np.mean),
                t_first=pick("touchdown_time", min), t_last=pick("touchdown_time", max),
                model_t_first=pick("model_touchdown_time", min), model_t_last=pick("model_touchdown_time", max),
                u_max=pick("u_max", max), model_u_max=pick("model_u_max", max), fz_min=pick("fz_min", min),
                feet_off=pick("feet_off", max), friction_use=pick("friction_use", max),
                peak_normal_force=pick("peak_normal_force", max), touchdown_speed=pick("touchdown_speed", max),
                model_touchdown_speed=pick("model_touchdown_speed", max), gap_flight=pick("gap_flight", max),
                gap_stance=pick("gap_stance", max), gap_stance_after=pick("gap_stance_after", max),
                measured_ground_error=pick("measured_ground_error", lambda v: max(v, key=abs)))


def _solve_record(result, seconds: float) -> dict:
    return dict(status=result.status.value, iterations=result.iterations, worst_cost=result.worst_cost,
                grounds=result.grounds.tolist(), costs=result.costs.tolist(), weights=result.weights.tolist(),
                touchdown_indices=list(result.touchdown_indices), seconds=seconds)


def run(config_path: str, offset: float, planned: int, evaluated: int, max_iter: int,
        level_feet_weight: float | None = None) -> dict:
    """Plan both, replay both (module docstring); the report."""
    import mujoco

    from ..sim.event_policy import EventPolicyRunner
    from ..sim.model import FOOT_RADIUS
    from ..sim.replay import sim_model_of

    config = load_config(config_path)
    landing = landing_from_config(config, level_feet_weight=level_feet_weight)
    sim = sim_model_of(config, config.problem)
    pre, post = landing.pd_laws()
    # the chart and the joint map checked before planning (EventPolicyRunner.check_chart)
    check = EventPolicyRunner(sim, landing, BranchedEventPolicy(np.array([landing.ground]), pre, [post])).check_chart()
    offsets = np.linspace(-offset, offset, evaluated)
    report = dict(config=config_path, mujoco=mujoco.__version__, offset=offset, planned=planned,
                  offsets=offsets.tolist(), dt=landing.problem.dt, post_steps=landing.problem.post_steps,
                  level_feet_weight=landing.level_feet_weight, friction=config.friction,
                  torque_bound=None if landing.torque_limit is None else float(np.max(landing.torque_limit)),
                  model=dict(timestep=float(sim.mj_model.opt.timestep), substeps=sim.substeps,
                             foot_radius=FOOT_RADIUS, chart_check=check), plans={})
    # planned as rh_ddp.events.solo12_terrain plans them, RH-terrain refined over the evaluated grounds
    plans = plan_terrain(landing, np.linspace(-offset, offset, planned), max_iter, per_ground=False,
                         evaluated_offsets=offsets)
    for name, result in (("nominal", plans.nominal), (f"RH-terrain ({len(plans.planned)} grounds)", plans.robust)):
        seconds = result.solve_time_s  # every solve's, the force-free ones and the refinement's rounds included
        runner = EventPolicyRunner(sim, landing, result.policy, check=False)
        rows = [replay_row(runner, landing, result.policy, h) for h in offsets]
        gain, at = largest_trunk_gain(result.policy)
        report["plans"][name] = dict(solve=_solve_record(result, seconds), summary=summary(rows), rows=rows,
                                     touchdown_period=touchdown_period_check(runner, landing, result.policy),
                                     trunk_gain=dict(norm=gain, period=at))
    for method, fixed in landing_plans(config, landing).items():  # the config's own fixed-step plans
        runner = EventPolicyRunner(sim, landing, fixed["policy"], check=False)
        rows = [replay_row(runner, landing, fixed["policy"], h) for h in offsets]
        gain, at = largest_trunk_gain(fixed["policy"])
        report["plans"][FIXED_STEP_LABELS[method]] = dict(
            solve=dict(status=fixed["status"], iterations=fixed["iterations"], seconds=fixed["solve_time_s"],
                       fixed_step=True, adaptive=fixed["adaptive"]),
            summary=summary(rows), rows=rows,
            touchdown_period=touchdown_period_check(runner, landing, fixed["policy"]),
            trunk_gain=dict(norm=gain, period=at))
    sim.set_ground(sim.ground_height)
    return report


def _cm(h: float) -> str:
    return f"{100 * h:+.1f}"


def format_report(report: dict) -> str:
    """The text the command prints: the solves, one summary row per plan, and the per-offset rows."""
    m = report["model"]
    bound = report["torque_bound"]
    lines = [f"{report['config']}: the event-triggered landing in MuJoCo {report['mujoco']} ({m['timestep'] * 1e3:g} ms "
             f"steps, {m['substeps']} per control period of {report['dt'] * 1e3:g} ms, contact spheres of radius "
             f"{m['foot_radius'] * 1e3:g} mm, friction {report['friction']:g}, torques clamped to "
             f"{'no bound' if bound is None else f'{bound:g} N m'} by the motors), {len(report['offsets'])} terrain "
             f"offsets in [{_cm(-report['offset'])}, {_cm(report['offset'])}] cm, {report['post_steps']} stance "
             f"periods after the contact, level-feet weight {report['level_feet_weight']:g} per m^2; the chart and "
             f"joint map checked against the events layer's model to {m['chart_check']:.1e}"]
    for name, block in report["plans"].items():
        s, c, g = block["solve"], block["touchdown_period"], block["trunk_gain"]
        planned = ("the config's fixed-step plan, run event-triggered" + (
            " (its adaptive policy's law at d = 0)" if s.get("adaptive") else "")) if s.get("fixed_step") else \
            f"planned worst {s['worst_cost']:.6f}"
        lines.append(f"{name}: {s['status']}, {s['iterations']} iterations, {s['seconds']:.1f} s, {planned}; largest trunk gain |K_k| {g['norm']:.4g} at period {g['period']}; its "
                     f"touchdown period on the nominal ground run alone in MuJoCo from the plan's state: the lowest "
                     f"foot {1e3 * c['height']:.2f} mm above the ground where the plan's touches it (tau "
                     f"{c['tau']:.3f}), the feet at {c['speed']:.3g} m/s against the plan's {c['model_speed']:.3g}")
    lines += ["", "| plan | falls (MuJoCo) | falls (plan's model) | worst cost MuJoCo (at cm) | mean MuJoCo | worst / mean "
              "plan's model | touchdown MuJoCo (periods) | touchdown plan's model | max commanded torque (N m; bound) "
              "| min normal force MuJoCo (N) | max friction use MuJoCo | touchdown foot speed MuJoCo / plan (m/s) "
              "| gap flight / stance / stance from j = 1 |", "|" + "---|" * 13]
    for name, block in report["plans"].items():
        v = block["summary"]
        lines.append(
            f"| {name} | {v['falls']}/{v['runs']} ({v['diverged']} diverged) | {v['model_falls']}/{v['runs']} | "
            f"{v['worst_cost']:.6g} ({_cm(v['worst_offset'])}) | {v['mean_cost']:.6g} | {v['model_worst_cost']:.6g} "
            f"/ {v['model_mean_cost']:.6g} | {v['t_first']:.2f} – {v['t_last']:.2f} | {v['model_t_first']:.3f} – "
            f"{v['model_t_last']:.3f} | {v['u_max']:.3g} (plan's model {v['model_u_max']:.3g}; {bound}) | "
            f"{v['fz_min']:.3g} | {v['friction_use']:.2f} | {v['touchdown_speed']:.3g} / "
            f"{v['model_touchdown_speed']:.3g} | {v['gap_flight']:.3g} / {v['gap_stance']:.3g} / "
            f"{v['gap_stance_after']:.3g} |")
    head = ("offset cm", "fell", "cost", "of it at y0", "plan's impact", "plan's model", "td", "td model", "ground err mm", "max |u|", "min f_n",
            "feet off", "|f_t|/μf_n", "max f_n", "pen. mm", "td speed", "gap flight", "gap stance")
    for name, block in report["plans"].items():
        lines += ["", f"{name}, per terrain offset:"]
        rows = [[_cm(r["offset"]), "FALL" if r["fell"] else "-", f"{r['cost']:.5g}",
                 f"{r['cost_terms']['first_stance']:.5g}", f"{r['cost_plan_impact']:.5g}", f"{r['model_cost']:.5g}",
                 _f(r["touchdown_time"], ".2f"), _f(r["model_touchdown_time"], ".3f"),
                 _f(1e3 * r["measured_ground_error"], ".2f"), f"{r['u_max']:.3g}", _f(r["fz_min"], ".3g"),
                 _f(r["feet_off"], ".2f"), f"{r['friction_use']:.2f}", f"{r['peak_normal_force']:.4g}",
                 f"{1e3 * r['penetration']:.3g}", f"{r['touchdown_speed']:.3g}", f"{r['gap_flight']:.3g}",
                 f"{r['gap_stance']:.3g}"] for r in block["rows"]]
        widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
        lines.append("  ".join(h.rjust(w) for h, w in zip(head, widths)))
        lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    lines += ["", "cost: eq. (T7) of the plan's task on MuJoCo's samples (its state, control, terminal and level-feet "
              "costs; the limits' penalties left out, the plan's model of its limits through its rigid contacts, "
              "which at MuJoCo's states are not MuJoCo's; the touchdown period weighted by the "
              "fraction before MuJoCo's contact), inf for a fall that diverged; of it at y0: the stance cost of MuJoCo's state "
              "at the contact (its feet still moving); plan's impact: the cost with that state replaced by the plan's "
              "impact of MuJoCo's pre-impact state; plan's model: the same cost of the plan's event-triggered "
              "rollout with the same torque clamp; ground err: the ground measured at the contact less the true one; "
              "feet off: the share of stance sub-steps and impact feet without contact; gap: max |x_MuJoCo - x_plan| "
              "in the chart (flight by the clock, stance from each one's contact; inf where MuJoCo diverged)"]
    return "\n".join(lines)


def _f(value, spec: str) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else format(value, spec)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rh_ddp.events.mujoco_replay", description=__doc__.split("\n")[0])
    add_terrain_arguments(parser, "terrain offsets replayed")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout, nothing else")
    args = parser.parse_args(argv)
    problem = bad_terrain_arguments(args)
    if problem is not None:
        print(problem, file=sys.stderr)
        return 2
    try:
        from ..sim.replay import require_mujoco

        require_mujoco()
        report = run(args.config, args.offset, args.planned, args.evaluate, args.max_iter, args.level_feet_weight)
    except (RhDdpError, ValueError, OSError) as exc:
        print(str(exc), file=sys.stderr)
        return 2
    print(json.dumps(json_safe(report), allow_nan=False) if args.json else format_report(report))
    return 0


if __name__ == "__main__":
    start = time.perf_counter()
    code = main()
    print(f"(total {time.perf_counter() - start:.0f} s)", file=sys.stderr)
    sys.exit(code)
