"""The text ``rh-ddp plan`` prints for an event-triggered plan (:func:`rh_ddp.events.plan.plan_terrain_config`'s
report): the problem, one row per plan over the evaluated grounds, each plan's status in full, the per-ground
bound, and the cost of each plan on every evaluated ground."""

from __future__ import annotations

from ..demos.common import cell

#: The limit columns: (report name, title, format).
_LIMITS = (("max_torque_ratio", "|u|/limit", ".3f"), ("min_normal_force", "min f_n [N]", ".2f"),
           ("max_friction_ratio", "|f_t|/μf_n", ".3f"), ("max_joint_speed_ratio", "|v|/limit", ".3f"),
           ("max_touchdown_speed", "td speed [m/s]", ".3f"))


def _cm(h) -> str:
    return "-" if h is None else f"{100 * h:+.1f}"


def format_terrain_report(report: dict) -> str:
    p = report["problem"]
    lo, hi = p["ground_offset"]
    bound = report.get("bound")
    lines = [f"rh-ddp plan {p['config']}: {p['robot']}, a landing onto ground of uncertain height "
             f"{p['ground_height']:g} m + [{_cm(lo)}, {_cm(hi)}] cm, the touchdown triggered by the contact "
             f"(the events layer); dt = {p['dt']:g} s, up to {p['flight_periods']} flight periods, "
             f"{p['stance_periods']} stance periods after the contact, level-feet weight {p['level_feet_weight']:g} "
             f"per m^2",
             f"nominal: planned for the nominal ground alone; rh-terrain: the worst case over "
             f"{len(p['planned_offsets'])} grounds in the interval; both evaluated event-triggered on "
             f"{len(p['evaluated_offsets'])} grounds in it (interior ones included)"
             + (f", a fall: {', '.join(f'{k} {v:g}' for k, v in p['fall_rule'].items())}" if p["fall_rule"] else ""),
             ""]
    head = ["method", "status", "falls", "worst cost (at cm)", "mean cost", "planned worst"]
    shown = [(name, title, spec) for name, title, spec in _LIMITS
             if any(name in r["limits"] for r in report["results"].values())]
    head += [title for _, title, _ in shown] + (["vs " + ("bound" if bound["kind"] == "lower bound" else "estimate")]
                                                if bound else [])
    rows = []
    for method, r in report["results"].items():
        status = r["status"] if len(r["status"]) <= 30 else r["status"][:27] + "..."
        row = [method, status, f"{r['falls']}/{r['evaluated']}", f"{cell(r['worst_cost'], '.4f')} "
               f"({_cm(r['worst_offset'])})", cell(r["mean_cost"], ".4f"), cell(r["planned_worst_cost"], ".4f")]
        row += [cell(r["limits"].get(name), spec) for name, _, spec in shown]
        if bound:
            row.append(cell(r.get("bound_ratio"), ".4f"))
        rows.append(row)
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in rows]
    lines.append("")
    for method, r in report["results"].items():
        lines.append(f"{method}: {r['status']}: {r['iterations']} iterations, {r['message']}")
    for method, r in report["results"].items():
        g = r.get("perturbation_growth")
        if g is not None and g["at_first_touchdown"] is not None:
            lines.append(f"{method}: an x0 error of {g['size']:g} grows {cell(g['at_first_touchdown'], '.3g')}x by the "
                         f"touchdown and {cell(g['at_end'], '.3g')}x by the end (worst of {g['directions']} "
                         f"directions, the nominal ground)")
    if bound:
        kind = bound["kind"]
        lines.append(f"per-ground {kind} (each planned ground known in advance and planned alone; the worst optimum "
                     f"of those whose solve converged): {cell(bound['value'], '.4f')} ("
                     + ", ".join(f"{_cm(g['offset'])} cm {g['status']} {cell(g['cost'], '.4f')}"
                                 for g in bound["per_ground"]) + ")")
    lines += ["", "per ground (offset cm: " + ", ".join(report["results"]) + " cost, FALL where it fell):"]
    methods = list(report["results"].values())
    for i, h in enumerate(p["evaluated_offsets"]):
        lines.append(f"  {_cm(h):>5}: " + "  ".join(
            f"{cell(m['rows'][i]['cost'], '.4f')}{' FALL' if m['rows'][i]['fell'] else ''}" for m in methods))
    lines.append(f"result: {report['out']}")
    return "\n".join(lines)
