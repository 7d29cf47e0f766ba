"""The text report of ``rh-ddp plan`` and ``rh-ddp show`` (:func:`format_plan_report`), from the report dict that
:func:`rh_ddp.plan.plan` returns and stores: the problem, a table per method with its limit columns, why each solve
ended, the verification over D and the refinement, the lower bound, and the files written."""

from __future__ import annotations

import math

from .demos.common import cell, format_skipped, format_table

#: How the plan's report names a robust result's policy class (``results.<method>.policy``).
POLICY_WORDS = {"trajectory": "one trajectory with gains", "adaptive": "a policy that adapts to the impact"}


#: The limit columns of the plan's table: {limit field: (title, format)}.
LIMIT_COLUMNS = {"max_torque_ratio": ("|u|/limit", ".3f"), "min_normal_force": ("min f_n [N]", ".2f"),
                 "max_friction_ratio": ("|f_t|/μf_n", ".2f"), "max_joint_speed_ratio": ("|v|/limit", ".3f"),
                 "max_touchdown_speed": ("touchdown [m/s]", ".2f")}


def verification_lines(report: dict) -> list[str]:
    """The text report's lines on the verification over D, the refinement and the growth of an initial error."""
    lines = []
    for method, r in report["results"].items():
        v = r.get("verified_worst")
        if v is None:
            continue
        at = f"d = {point_text(v['d'])}" + (f", {delta_text(v['x0_delta'])}" if "x0_delta" in v else "")
        line = (f"{method}: verified worst {cell(v['cost'], '.4g')} at {at} over {v['points_tried']} "
                f"closed-loop rollouts (grid, edges, interior, local ascent"
                + (", over D x the initial-state box" if "x0_delta" in v else "") + ")")
        if "task_cost" in r:
            line += (f"; on the grid without the limits' penalties: worst {cell(r['task_cost']['worst'], '.4g')}, "
                     f"nominal {cell(r['task_cost']['nominal'], '.4g')}")
        if "refinement" in r:
            ref = r["refinement"]
            line += (f"; {ref['rounds']} refinement round(s) of at most {ref['max_rounds']}, "
                     f"{ref.get('rounds_kept', ref['rounds'])} kept"
                     + (f", scenarios added at " + ", ".join(scenario_text(d) for d in ref["added_scenarios"])
                        if ref["added_scenarios"] else "")
                     + (f", penalties ×{ref['penalty_growth']:g} in round(s) "
                        + ", ".join(str(k) for k in ref["penalty_rounds"]) if ref.get("penalty_rounds") else ""))
        lines.append(line)
        tie = r.get("refinement", {}).get("nominal_tie_break")
        if tie:
            lines.append(f"{method}: nominal tie-break (weight {tie['weight']:g}, {tie['status']}): "
                         + ("kept" if tie["kept"] else "not kept")
                         + f", verified worst {cell(tie['worst_before'], '.5g')} -> {cell(tie['worst_after'], '.5g')}, "
                         f"nominal {cell(tie['nominal_before'], '.5g')} -> {cell(tie['nominal_after'], '.5g')}")
        g = r.get("perturbation_growth")
        if g is not None:
            lines.append(f"{method}: an x0 error of {g['size']:g} grows {cell(g['at_first_touchdown'], '.3g')}x by the "
                         f"first touchdown and {cell(g['at_end'], '.3g')}x by the end (worst of {g['directions']} "
                         f"directions, d = 0)")
        for line in r.get("support_line", ()):
            lines.append(f"{method}: after the impact at step {line['step']} the contacts {', '.join(line['frames'])} "
                         f"lie on one line, about which no contact force has a moment: D changes the angular momentum "
                         f"about it by up to {line['largest_change']:.3g} kg m^2/s (at d = {point_text(line['at'])}; "
                         f"{line['momentum'][0]:+.3g} at d = 0 on the line's first axis), the centre of mass crossing "
                         f"it {line['crossing_speed']:.3g} m/s faster or slower, which only gravity takes back (the "
                         f"capture point moves {100 * line['capture_shift']:.3g} cm; rh_ddp.legged.support_line)")
    return lines + ([""] if lines else [])


def format_plan_report(report: dict) -> str:
    """The plan report as the text ``rh-ddp plan`` prints: the problem, a table per method, the files written."""
    p = report["problem"]
    box = " x ".join(f"[{lo:+g}, {hi:+g}]" for lo, hi in zip(p["disturbance_lower"], p["disturbance_upper"]))
    rule = p.get("fall_rule") or {}
    rule_text = ", ".join(f"{k.replace('_', ' ')} {v:g}" for k, v in rule.items())
    extra = {}
    for method, r in report["results"].items():
        cols = {}
        if "falls" in r:
            cols["falls"] = f"{r['falls']}/{p['grid_points']}"
        if "constraint_violation" in r:
            cols["|g(x_m)|"] = f"{r['constraint_violation']:.1e}"
        if "verified_worst" in r:
            cols["verified worst"] = cell(r["verified_worst"]["cost"], ".3f")
        for name, (title, spec) in LIMIT_COLUMNS.items():
            if name in r.get("limits", {}):
                cols[title] = cell(r["limits"][name], spec)
        if "bound_ratio" in r:
            cols["vs estimate" if report.get("bound", {}).get("lower_bound_kind") == "estimate" else "vs bound"] = \
                cell(r["bound_ratio"], ".4f")
        extra[method] = cols
    steps = p.get("reset_steps", [p["reset_step"]])
    at = (f"impact at m = {steps[0]}, D = {box} ({len(p['disturbance_vertices'])} vertices)" if len(steps) == 1 else
          f"impacts at m = {', '.join(map(str, steps))}, D = {box} (each impact's d in its own box, independently: "
          f"{p['leaves']} combinations of vertices)")
    if p.get("x0_box"):  # the initial-state box RH-DDP planned and the verification covered
        at += "; x0 uncertain, x0 ⊕ δ with " + ", ".join(
            f"{c['component']} in [{c['lower']:+g}, {c['upper']:+g}]" for c in p["x0_box"])
    lines = [f"rh-ddp plan {p['config']}: {p['robot']}, n = {p['horizon']} steps of {p['dt']:g} s, {at}",
             f"closed-loop costs through the full impact over a {p['grid_points']}-point grid on D"
             + (f" (a fall: {rule_text})" if rule_text else "") + ":", "",
             format_table(report["results"], extra), ""]
    for method, r in report["results"].items():  # why each solve ended, in the solver's words
        model = (f" ({r['robust_model']} worst case, {POLICY_WORDS[r.get('policy', 'trajectory')]})" if "robust_model" in r else "")
        lines.append(f"{method}{model}: {r['status']}: {r['message']}")
    lines.append("")
    lines += verification_lines(report)
    if "bound" in report:
        b = report["bound"]
        what = ("lower bound on any policy's worst case" if b.get("lower_bound_kind", "bound") == "bound" else
                f"estimate (not a bound: {b.get('estimate_because', 'see lower_bound_kind')}) of the least worst case")
        lines.append(f"{what} (the plans that know d, per vertex): {cell(b['worst_case_lower_bound'], '.3f')} ("
                     + ", ".join(cell(c, ".3f") for c in b["vertex_optimal_costs"]) + ")")
    lines.append(f"result: {report['out']}")
    if "figure" in report:
        lines.append(f"figure: {report['figure']}")
    if "html" in report:
        lines.append(f"animation: {report['html']}")
    lines += format_skipped(report.get("figures_skipped", {}))
    return "\n".join(lines)


def value_text(v: float) -> str:
    """A limit's value in a status: three significant digits, or inf/nan as they are."""
    return f"{v:.3g}" if math.isfinite(v) else str(v)


def point_text(d) -> str:
    """A disturbance d as the statuses and the report print it: (+0.1,-0.3)."""
    return "(" + ",".join(f"{x:+.3g}" for x in d) + ")"


def delta_text(delta) -> str:
    """An initial-state error δ (ndx tangent components) as the statuses print it: its non-zero components,
    "x0 error δ[2]=+0.005, δ[20]=-0.05" ("x0 error 0" at x0 itself)."""
    parts = [f"δ[{i}]={x:+.3g}" for i, x in enumerate(delta) if x != 0.0]
    return "x0 error " + (", ".join(parts) if parts else "0")


def scenario_text(point, nd: int | None = None) -> str:
    """A scenario as the statuses print it: a d list, or {d, x0_delta} (a refinement's record with an initial-state
    box), or a point d followed by δ (``nd``: the length of its d part)."""
    if isinstance(point, dict):
        return f"{point_text(point['d'])} with {delta_text(point['x0_delta'])}"
    if nd is not None and len(point) > nd:
        return f"d={point_text(point[:nd])}, {delta_text(point[nd:])}"
    return point_text(point) if nd is None else f"d={point_text(point)}"
