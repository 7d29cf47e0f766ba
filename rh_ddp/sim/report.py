"""What a MuJoCo replay measured, per run and per method: the records, the table, the result file.

Per run (:func:`run_record`): whether it fell (the plan's fall rule, or MuJoCo's state diverged, or no touchdown
came), the task cost eq. (2) of the sampled trajectory computed as the plan computes it, its limits' penalties left
out (:func:`task_costs`: the config's state, control and terminal costs on the MuJoCo trajectory at the plan's
steps; ``penalised_cost`` keeps them, :func:`rh_ddp.rollout.trajectory_costs`), the final error to the
target (‖x_n ⊖ x_target‖, the terminal cost's reference), the contact measures of :class:`rh_ddp.sim.run.SimRun`,
and the sim-to-model gap: max_k ‖x_k^MuJoCo ⊖ x_k^plan‖ between MuJoCo's trajectory and the plan's own closed loop
(:func:`rh_ddp.rollout.evaluate`) under the same d, over the steps both reach (+inf when MuJoCo's diverged), and the
same from one control period after the last impact on (``gap_after_impact``, x_{m+2} on: at x_{m+1} MuJoCo has only
just begun to resolve the impact the plan made instantaneous; and a plan whose legs whip just before the impact,
which its impact map then stops, is far from any physical trajectory at x_m alone).

The cost is MuJoCo's: its samples at the plan's steps. Its first post-impact sample X[m+1] is MuJoCo's state at
the detected touchdown, whose legs and feet still move at their pre-impact velocities (MuJoCo's soft contact stops
them over the next milliseconds), where the plan's x_{m+1} is the state its instantaneous impact leaves: a plan's
cost never sees its pre-impact velocities (it costs no pre-impact state x_m; its impact map removes them), MuJoCo's
does. ``cost_plan_impact`` (the report's ``worst_cost_plan_impact``) is the same cost with that one sample replaced
by the plan's impact of MuJoCo's measured pre-impact state, R(x⁻, d) (:attr:`rh_ddp.sim.run.SimRun.impact_states`):
what the plan's own model makes of the touchdown MuJoCo reached; the difference between the two is the share of the
cost the plan's impact map hides. Neither is MuJoCo's post-impact state: on MuJoCo's soft ground the feet, not the
knees, take the landing, so the plan's impact from an unplanned touchdown (a raised or lowered ground) can cost far
more than MuJoCo's next samples do.

Why the penalties are left out of the cost: they are the plan's own model of its limits, evaluated through its own
dynamics (the contact forces of its rigid, Baumgarte-stabilised contacts; the next state of its integrator), which
at a MuJoCo state are not MuJoCo's: at the detected touchdown MuJoCo's feet are still moving into the ground, and the
rigid model's forces that would stop them at once put a friction-cone penalty of hundreds on one step of a landing
that MuJoCo lands smoothly. What MuJoCo's run does to the limits is measured in MuJoCo (the contact measures, joint
and touchdown speeds beside the cost).
"""

from __future__ import annotations

import json
import math

import numpy as np

from ..outputs import json_safe, write_atomically
from ..penalties import task_cost
from ..rollout import trajectory_costs

#: The per-run quantities of a record, in the table's order (key, column title, format).
RUN_FIELDS = (("cost", "cost", ".4g"), ("final_error", "|x_n-x*|", ".3g"), ("gap", "gap", ".3g"),
              ("gap_after_impact", "gap after", ".3g"),
              ("slip", "slip [m]", ".3g"), ("penetration", "pen. [m]", ".3g"),
              ("peak_normal_force", "max f_n [N]", ".4g"), ("friction_use", "|f_t|/μf_n", ".2f"),
              ("peak_joint_speed", "max |q̇| ", ".3g"), ("touchdown_speed", "td speed", ".3g"))


def task_costs(problem, X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """Eq. (2) of each trajectory X (b, n+1, nx), U (b, n, nu) without the limits' penalties (module docstring): the
    stage nodes' task costs (:func:`rh_ddp.penalties.task_cost`) and the terminal cost; +inf where a trajectory is not
    finite."""
    total = np.zeros(X.shape[0])
    with np.errstate(all="ignore"):
        for seg in problem.segments:
            if seg.node.has_control:
                total = total + np.asarray(task_cost(seg.node.cost).value(X[:, seg.lo:seg.hi], U[:, seg.lo:seg.hi]),
                                           dtype=float).sum(axis=1)
        total = total + np.asarray(problem.terminal_cost.value(X[:, problem.horizon]), dtype=float)
    return np.where(np.isfinite(total), total, np.inf)


def target_state(problem, plan_xs: np.ndarray) -> np.ndarray:
    """The terminal cost's reference, else the plan's final state."""
    ref = getattr(problem.terminal_cost, "x_ref", None)
    ref = None if ref is None else np.asarray(ref, dtype=float)
    return ref if ref is not None and ref.shape == (problem.nx,) else np.asarray(plan_xs[-1], dtype=float)


def state_gap(state, plan_xs: np.ndarray, sim_xs: np.ndarray, start: int = 0) -> float:
    """max_k ‖sim_k ⊖ plan_k‖ over the steps k ≥ ``start`` where both are finite; +inf if MuJoCo's trajectory has a non-finite
    step where the plan's is finite."""
    plan_xs, sim_xs = plan_xs[start:], sim_xs[start:]
    ok_plan = np.isfinite(plan_xs).all(axis=1)
    ok_sim = np.isfinite(sim_xs).all(axis=1)
    if np.any(ok_plan & ~ok_sim):
        return math.inf
    both = ok_plan & ok_sim
    if not both.any():
        return math.inf
    return float(np.linalg.norm(state.difference(plan_xs[both], sim_xs[both]), axis=1).max())


def run_record(problem, falls, run, plan_xs: np.ndarray) -> dict:
    """The JSON-ready record of one MuJoCo run ``run`` (:class:`rh_ddp.sim.run.SimRun`) beside the plan's own
    closed loop ``plan_xs`` (n+1, nx) under the same d."""
    xs, us = run.xs, run.us
    finite = bool(np.isfinite(xs).all())
    fell = (not finite) or run.diverged or run.missed_touchdown or \
        (falls is not None and bool(np.asarray(falls(xs[None]))[0]))
    cost = float(task_costs(problem, xs[None], us[None])[0]) if finite else math.inf
    plan_impact = float(task_costs(problem, with_plan_impact(run)[None], us[None])[0]) if finite else math.inf
    penalised = float(trajectory_costs(problem, xs[None], us[None])[0]) if finite else math.inf
    final = float(np.linalg.norm(problem.state.difference(target_state(problem, plan_xs), xs[-1]))) \
        if finite else math.inf
    return {"fell": fell, "diverged": run.diverged, "missed_touchdown": run.missed_touchdown, "cost": cost,
            "cost_plan_impact": plan_impact, "penalised_cost": penalised,
            "final_error": final, "gap": state_gap(problem.state, plan_xs, xs),
            "gap_after_impact": state_gap(problem.state, plan_xs, xs, max(problem.reset_steps, default=-2) + 2),
            "slip": run.slip,
            "penetration": run.penetration, "peak_normal_force": run.peak_normal_force,
            "friction_use": run.friction_use, "peak_joint_speed": run.peak_joint_speed,
            "touchdown_speed": run.touchdown_speed, "touchdown_times": list(run.touchdown_times),
            "touchdown_steps": list(run.touchdown_steps)}


def with_plan_impact(run) -> np.ndarray:
    """MuJoCo's samples with the first post-impact one of each reset replaced by the plan's impact of MuJoCo's
    measured pre-impact state (module docstring: ``cost_plan_impact``)."""
    xs = np.array(run.xs, dtype=float, copy=True)
    for row, state in run.impact_states.items():
        if row < len(xs) and np.isfinite(xs[row]).all():
            xs[row] = state
    return xs


def summary(records: list[dict], nominal: int, plan_costs: np.ndarray) -> dict:
    """One method at one terrain offset over the grid: falls, worst and nominal MuJoCo task cost (and the worst with
    the penalties), the plan's own worst and nominal task cost ``plan_costs`` (:func:`task_costs` of its closed
    loop), and the largest of each measure."""
    costs = np.array([r["cost"] for r in records])
    worst = int(np.argmax(costs))
    out = {"falls": int(sum(r["fell"] for r in records)), "runs": len(records), "worst_cost": float(costs[worst]),
           "worst_index": worst, "nominal_cost": float(costs[nominal]), "plan_worst_cost": float(np.max(plan_costs)),
           "plan_nominal_cost": float(plan_costs[nominal]),
           "worst_penalised_cost": float(max(r["penalised_cost"] for r in records)),
           "worst_cost_plan_impact": float(max(r["cost_plan_impact"] for r in records)),
           "nominal_cost_plan_impact": float(records[nominal]["cost_plan_impact"])}
    for key, _, _ in RUN_FIELDS:
        if key != "cost":
            out["max_" + key] = float(max(r[key] for r in records))
    return out


def format_report(report: dict) -> str:
    """The text ``rh-ddp simulate`` prints: one row per method and terrain offset."""
    p = report["plan"]
    lines = [f"rh-ddp simulate {report['result']}: {p['robot']} in MuJoCo {report['mujoco']} "
             f"({report['model']['timestep'] * 1e3:g} ms steps, {report['model']['substeps']} per control period of "
             f"{p['dt'] * 1e3:g} ms, contact spheres of radius {report['model']['foot_radius'] * 1e3:g} mm, "
             f"μ = {report['model']['friction']:g})",
             f"{report['grid_points']} disturbances over D per method and terrain offset; the policy executed from "
             f"MuJoCo's measured state at the plan's control rate, the disturbance applied at the detected touchdown",
             *_feedback_lines(report), ""]
    head = ["offset [m]", "method", "falls", "worst cost", "nominal", "plan's impact", "plan worst", "plan nominal",
            "max gap",
            "gap after",
            "max slip", "max pen.", "max f_n [N]", "|f_t|/μf_n", "max |q̇|", "td speed"]
    rows = []
    for block in report["offsets"]:
        for method, s in block["methods"].items():
            rows.append([f"{block['offset']:+g}", method, f"{s['falls']}/{s['runs']}", f"{s['worst_cost']:.4g}",
                         f"{s['nominal_cost']:.4g}", f"{s['worst_cost_plan_impact']:.4g}",
                         f"{s['plan_worst_cost']:.4g}", f"{s['plan_nominal_cost']:.4g}",
                         f"{s['max_gap']:.3g}", f"{s['max_gap_after_impact']:.3g}", f"{s['max_slip']:.3g}", f"{s['max_penetration']:.3g}",
                         f"{s['max_peak_normal_force']:.4g}", f"{s['max_friction_use']:.2f}",
                         f"{s['max_peak_joint_speed']:.3g}", f"{s['max_touchdown_speed']:.3g}"])
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    lines.append("  ".join(h.rjust(w) for h, w in zip(head, widths)))
    lines.append("-" * (sum(widths) + 2 * (len(widths) - 1)))
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    lines.append("")
    lines.append("cost: eq. (2) of the config's state, control and terminal costs, the limits' penalties left out (the "
                 "limits as MuJoCo measured them are the columns after the gaps), on MuJoCo's samples; plan's impact: "
                 "the worst with the first post-impact sample (MuJoCo's at the detected touchdown, its feet still "
                 "moving) replaced by the plan's impact of MuJoCo's pre-impact state")
    lines.append("gap: max_k |x_k(MuJoCo) ⊖ x_k(plan's closed loop)| under the same d (inf: MuJoCo's run diverged), "
                 "gap after: the same after the last impact; a fall: the plan's fall rule, a diverged run or no "
                 "touchdown")
    if "out" in report:
        lines.append(f"result: {report['out']}")
    if "html" in report:
        lines.append(f"animation: {report['html']}")
    return "\n".join(lines)


def _feedback_lines(report: dict) -> list[str]:
    """The feedback executed, and each policy's feedback on its stance contacts' velocity and displacement."""
    lines = []
    if report.get("feedback", "as-planned") != "as-planned":
        lines.append(f"feedback: {report['feedback']} (a diagnostic: the gains' part on the stance contacts' "
                     f"velocity removed; not the package's policy)")
    for method, g in report.get("contact_velocity_gains", {}).items():
        lines.append(f"{method}: feedback on the stance contacts' velocity |K_v J+| median "
                     f"{g['median_on_contacts']:.3g}, max {g['max_on_contacts']:.3g} (step {g['max_on_contacts_step']}) "
                     f"N·m per m/s; on their displacement |K_q J_p+| median {g['median_on_positions']:.3g}, max "
                     f"{g['max_on_positions']:.3g} N·m per m; on the motion they allow |K_v N| median "
                     f"{g['median_on_motion']:.3g}, max {g['max_on_motion']:.3g}")
    return lines


def write_result(path, report: dict, arrays: dict[str, np.ndarray], force: bool = False, outputs=None):
    """The replay's ``.npz``: every array (per method and offset, the sampled trajectories ``xs`` (g, n+1, nx) and
    ``us`` (g, n, nu), and the grid ``ds``) and the report as ``report_json``; atomic (:mod:`rh_ddp.outputs`)."""
    payload = dict(arrays)
    payload["report_json"] = np.asarray(json.dumps(json_safe(report), sort_keys=True))

    def write(f):
        np.savez(f, **payload)

    if outputs is not None:
        return outputs.add(path, write, force=force, what="simulation result file")
    return write_atomically(path, write, force=force, what="simulation result file")
