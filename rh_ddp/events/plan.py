"""``rh-ddp plan`` of a config whose impact has a ground of uncertain height (``[contacts] ground_offset``): the
landing planned by the events layer, evaluated over the offsets in the package's model, and written as a result
file of event-triggered plans (:mod:`rh_ddp.events.result_file`).

:func:`plan_terrain_config` checks the output path and builds the landing
(:func:`rh_ddp.events.legged_landing.landing_from_config`, refusing what it cannot carry with one sentence) before
any solve, then, as ``python -m rh_ddp.events.solo12_terrain`` does (its
:func:`~rh_ddp.events.solo12_terrain.plan_terrain`):

- **nominal**: the comb-tree solver on the nominal ground alone (the hybrid DDP of that ground, its touchdown at
  the guard: the HS-DDP-like baseline), from the config's PD warm start, with ``[solver.hs]``'s options;
- **rh-terrain**: the worst case over ``[terrain] planned_grounds`` grounds evenly spaced in the interval, with
  ``[solver.rh]``'s options;
- with ``[evaluation] lower_bound``, each planned ground alone: the worst optimum of those that converged is a
  lower bound on any non-anticipative policy's worst case over the planned grounds (an estimate when none did).

Both plans are rolled out event-triggered on ``[terrain] evaluated_grounds`` grounds evenly spaced in the interval
(:func:`rh_ddp.events.solo12_terrain.evaluate`): falls by the config's fall rule (a foot that never touches down, or
a rollout that diverges, counts as one), worst and mean cost, and the limits of the config
(:func:`rh_ddp.plan.limits_of`) measured on every ground that lands: the torque ratio, the joint speeds and the feet's
touchdown speed (held by the solves: :mod:`rh_ddp.events.limits`), the smallest normal force and the friction use over
the stance nodes (held with ``[limits] contact_forces``: :class:`rh_ddp.legged.ContactForcePenalty` on the stance
periods). A plan's status is ``converged`` only when its solve converged,
no evaluated ground fell and every limit in force held (the tolerances of :mod:`rh_ddp.closed_loop_limits`); otherwise
it says what broke, and the command exits with status 3 as any plan that is not converged.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from .. import __version__
from ..config import ConfigError, PlanConfig, load_config
from ..config.terrain import TerrainSettings, terrain_of
from ..outputs import check_distinct, check_output, json_safe
from ..progress import phase
from .legged_landing import LeggedLanding, landing_from_config
from .result_file import save_event_plans
from .rollout import perturbation_growth
from .solo12_terrain import evaluate, plan_terrain

#: The methods of an event-triggered plan, in the report's order.
METHODS = ("nominal", "rh-terrain")


def landing_of(config: PlanConfig, settings: TerrainSettings) -> LeggedLanding:
    """The config's landing as the events layer's touchdown problem, or ConfigError with its one sentence."""
    try:
        return landing_from_config(config, extra_flight_steps=settings.extra_flight_steps,
                                   level_feet_weight=settings.level_feet_weight)
    except ValueError as exc:
        text = str(exc)
        raise ConfigError(text if text.startswith(config.source) else f"{config.source}: {text}") from None


def terrain_config(config_path, config: PlanConfig | None = None) -> tuple[PlanConfig, TerrainSettings]:
    """The built config and its terrain settings; ConfigError if it declares no ground offset."""
    config = load_config(config_path) if config is None else config
    settings = terrain_of(config)
    if settings is None:
        raise ConfigError(f"{config.source}: the config declares no [contacts] ground_offset (a ground of uncertain "
                          f"height), so it is not planned by the events layer.")
    return config, settings


def plan_terrain_config(config_path, out_path, force: bool = False, config: PlanConfig | None = None) -> dict:
    """Plan, evaluate and write the event-triggered landing of the config at ``config_path`` (module docstring);
    the JSON-ready report. Every input is checked before any solve (the output path, the config, the landing)."""
    out = check_output(out_path, force=force, what="result file")
    check_distinct({"the config": Path(config_path), "the result file": out})
    config, settings = terrain_config(config_path, config)
    landing = landing_of(config, settings)
    from ..plan import limits_of

    limits = limits_of(config)
    t0 = time.perf_counter()
    with phase("event-triggered plans"):
        plans = plan_terrain(landing, settings.planned_offsets(), config.hs_options, config.rh_options,
                             per_ground=config.lower_bound, evaluated_offsets=settings.evaluated_offsets())
    offsets = settings.evaluated_offsets()
    results = {"nominal": plans.nominal, "rh-terrain": plans.robust}
    with phase("evaluation over the offsets"):
        records = {m: method_record(landing, config, r, offsets, limits) for m, r in results.items()}
    bound = plans.bound()
    report = {"problem": problem_record(config, landing, settings), "results": records,
              "limits_in_force": limit_sources(limits, landing)}
    if bound is not None:
        report["bound"] = {"value": bound[0], "kind": bound[1],
                           "per_ground": [{"offset": float(h), "status": s.status.value, "cost": s.worst_cost}
                                          for h, s in zip(plans.planned, plans.singles)]}
        for r in records.values():
            r["bound_ratio"] = r["worst_cost"] / bound[0]
    report.update(total_time_s=time.perf_counter() - t0, out=str(out),
                  converged=all(r["status"] == "converged" for r in records.values()))
    metadata = {"rh_ddp_version": __version__, "report": report,
                "config": {"text": config.text, "path": str(Path(config_path).resolve()), "dir": str(config.base_dir)}}
    save_event_plans(out, {m: r.policy for m, r in results.items()}, json_safe(metadata), force=force)
    return report


def problem_record(config: PlanConfig, landing: LeggedLanding, settings: TerrainSettings) -> dict:
    p = landing.problem
    return {"config": config.source, "robot": config.robot_label, "kind": "event-triggered landing",
            "nx": p.nx, "nu": p.nu, "dt": p.dt, "flight_periods": p.pre_steps, "stance_periods": p.post_steps,
            "ground_height": landing.ground, "ground_offset": list(settings.ground_offset),
            "planned_offsets": settings.planned_offsets().tolist(),
            "evaluated_offsets": settings.evaluated_offsets().tolist(),
            "level_feet_weight": float(landing.level_feet_weight),
            "torque_bound": None if landing.torque_limit is None else landing.torque_limit.tolist(),
            "friction": config.friction, "fall_rule": dict(config.fall_rule)}


def limit_sources(limits: list, landing: LeggedLanding) -> dict:
    """{limit: where it came from and how the events layer takes it}: the torque bound is the touchdown problem's
    control box, the joint and touchdown speeds its exterior penalties (:mod:`rh_ddp.events.limits`) and the
    contact forces (with ``[limits] contact_forces``) the stance periods' penalty, held by every solve; a limit not
    held is measured on the evaluated grounds and judged."""
    speeds = landing.speed_limits
    forces = landing.force_free_problem is not None
    held = {"max_torque_ratio": landing.torque_limit is not None,
            "max_joint_speed_ratio": speeds is not None and speeds.joints.size > 0,
            "max_touchdown_speed": speeds is not None and speeds.touchdown_limit is not None,
            "min_normal_force": forces, "max_friction_ratio": forces}
    return {limit.name: limit.source.replace(", held by both solves", "")
            + ("; held by the events layer's solves" if held.get(limit.name) else
               f"; {limit.label} {'<=' if limit.upper else '>='} {limit.bound:g}: measured on the evaluated grounds "
               f"and judged, not held by the events layer's solves")
            for limit in limits}


def torque_ratio(landing: LeggedLanding):
    """The per-rollout measure :func:`rh_ddp.events.solo12_terrain.evaluate` does not take: the largest
    |u_j| / limit_j over the rollout's controls (none without a torque bound)."""
    torque = landing.torque_limit

    def measure(roll) -> dict:
        if torque is None:
            return {}
        return {"torque_ratio": float(np.max(np.abs(np.vstack([roll.us_pre, roll.us_post])) / torque))}

    return measure


#: The limits' report names (rh_ddp.closed_loop_limits.plan_limits) and how each is read off an evaluated ground.
_LIMIT_VALUES = {"max_torque_ratio": lambda r, mu: r.get("torque_ratio", math.nan),
                 "min_normal_force": lambda r, mu: r["fz_min"],
                 "max_friction_ratio": lambda r, mu: r["ratio"] / mu,
                 "max_joint_speed_ratio": lambda r, mu: r["joint_speed"],
                 "max_touchdown_speed": lambda r, mu: r["td_speed"]}


def method_record(landing: LeggedLanding, config: PlanConfig, result, offsets, limits: list) -> dict:
    """One plan: its solve, its event-triggered evaluation over ``offsets`` and its status (module docstring)."""
    ev = evaluate(landing, result.policy, offsets, config.friction, measure=torque_ratio(landing))
    landed = [r for r in ev["rows"] if math.isfinite(r["cost"])]
    values, broke = {}, []
    for limit in limits:
        pairs = [(_LIMIT_VALUES[limit.name](r, config.friction), r["offset"]) for r in landed]
        pairs = [(v, h) for v, h in pairs if not math.isnan(v)]
        if not pairs:
            continue
        worst = limit.worst([v for v, _ in pairs])
        value, at = pairs[worst]
        values[limit.name] = float(value)
        if not limit.holds(value):
            broke.append(f"{limit.label} {value:.4g} (limit {limit.bound:g}) at {100 * at:+.1f} cm")
    status = [] if result.converged else [result.status.value]
    if broke:
        status.append("limits-violated: " + ", ".join(broke))
    if ev["falls"]:
        status.append(f"falls: {ev['falls']} of {len(offsets)}")
    rows = [{"offset": float(r["offset"]), "cost": float(r["cost"]), "task_cost": float(r["task_cost"]),
             "fell": bool(r["fell"]),
             "touchdown_time": float(r["t_td"]), "diverged": bool(r["diverged"]),
             **{name: float(get(r, config.friction)) if math.isfinite(r["cost"]) else math.nan
                for name, get in _LIMIT_VALUES.items() if name in values}} for r in ev["rows"]]
    return {"status": "; ".join(status) or "converged", "solver_status": result.status.value,
            "message": result.message, "iterations": int(result.iterations), "solve_time_s": result.solve_time_s,
            "planned_offsets": (result.grounds - landing.ground).tolist(), "planned_costs": result.costs.tolist(),
            "planned_worst_cost": result.worst_cost, "weights": np.asarray(result.weights).tolist(),
            "touchdown_periods": [None if k is None else int(k) for k in result.touchdown_indices],
            "evaluated": len(offsets), "falls": int(ev["falls"]), "never_touch_down": int(ev["missed"]),
            "diverged": int(ev["diverged"]), "worst_cost": ev["worst"], "worst_offset": ev["worst_offset"],
            "mean_cost": ev["mean"], "worst_task_cost": ev["task_worst"], "limits": values,
            "highest_foot_at_contact": ev["others"],
            "perturbation_growth": perturbation_growth(landing.problem, result.policy, landing.ground),
            # the stored gains (rh_ddp.events.contact_feedback, applied by solve_grounds)
            "feedback": "contact-consistent", "rows": rows}
