"""``rh-ddp simulate`` of an event-triggered plan's result file (``rh-ddp plan`` of a config with ``[contacts]
ground_offset``): each stored plan replayed in MuJoCo over the terrain offsets, as ``python -m
rh_ddp.events.mujoco_replay`` replays the plans it solves, reported the same way.

:func:`simulate_event_plan` checks its inputs before any run (the engine, options that apply only to fixed-step
plans, MuJoCo installed, the result file and its policies against the landing its stored config builds now), then
builds the MuJoCo model (:func:`rh_ddp.sim.replay.sim_model_of`), checks the chart and the joint map
(:meth:`rh_ddp.sim.event_policy.EventPolicyRunner.check_chart`) and runs every plan on the plan's evaluated
offsets and the ``--terrain-offset`` values (:func:`rh_ddp.events.mujoco_replay.replay_row`: MuJoCo beside the plan's
own rollout, the switch at MuJoCo's first foot contact to the stance law of the ground measured there).
"""

from __future__ import annotations


import numpy as np

from ..config import stored_config
from .plan import landing_of, terrain_config
from .result_file import check_matches_landing, load_event_plans


def _refuse_fixed_step_options(grid, out, html) -> None:
    from ..sim.replay import SimulateError

    given = [name for name, value in (("--grid", grid), ("--out", out), ("--html", html)) if value is not None]
    if given:
        raise SimulateError(f"{given[0]} is not built for an event-triggered plan's result file (its grid is the "
                            f"terrain offsets: add some with --terrain-offset); leave it out.")


def load_event_plan(result_path):
    """(config, settings, landing, {method: policy}, metadata) of an event-triggered plan's result file, its policies
    checked against the landing its stored config builds now."""
    policies, metadata = load_event_plans(result_path)
    config = stored_config(metadata, result_path)
    config, settings = terrain_config(config.source, config)
    landing = landing_of(config, settings)
    check_matches_landing(result_path, policies, landing)
    return config, settings, landing, policies, metadata


def simulate_event_plan(result_path, *, engine: str = "mujoco", terrain_offsets=(), grid=None, out=None,
                        html=None, model_tolerance: float | None = None) -> dict:
    """Replay every stored plan in MuJoCo over the plan's evaluated offsets and ``terrain_offsets`` (m): the report
    of :func:`rh_ddp.events.mujoco_replay.run`'s layout (``format_report`` prints it). ``model_tolerance``: as
    :func:`rh_ddp.sim.replay.simulate`'s."""
    from ..sim.replay import (ENGINES, SimulateError, check_model_tolerance, check_terrain_offsets, require_mujoco,
                              sim_model_of)

    if engine not in ENGINES:
        raise SimulateError(f"--engine {engine!r}: the engines are {', '.join(ENGINES)}.")
    check_model_tolerance(model_tolerance)
    _refuse_fixed_step_options(grid, out, html)
    mujoco = require_mujoco()
    config, settings, landing, policies, metadata = load_event_plan(result_path)
    from ..sim.event_policy import EventPolicyRunner
    from ..sim.model import FOOT_RADIUS
    from .mujoco_replay import largest_trunk_gain, replay_row, summary, touchdown_period_check

    offsets = np.unique(np.concatenate([settings.evaluated_offsets(), np.asarray(terrain_offsets, dtype=float)]))
    check_terrain_offsets(config.problem, landing.ground, np.asarray(terrain_offsets, dtype=float))
    sim = sim_model_of(config, config.problem, model_tolerance)
    first = next(iter(policies.values()))
    check = EventPolicyRunner(sim, landing, first).check_chart()
    stored = metadata.get("report", {}).get("results", {})
    lo, hi = settings.ground_offset
    report = dict(config=str(result_path), mujoco=mujoco.__version__, ground_offset=[lo, hi],
                  offset=max(-lo, hi), planned=settings.planned_grounds, offsets=offsets.tolist(),
                  dt=landing.problem.dt, post_steps=landing.problem.post_steps,
                  level_feet_weight=landing.level_feet_weight,
                  friction=config.friction,
                  torque_bound=None if landing.torque_limit is None else float(np.max(landing.torque_limit)),
                  model=dict(timestep=float(sim.mj_model.opt.timestep), substeps=sim.substeps,
                             foot_radius=FOOT_RADIUS, chart_check=check), plans={})
    try:
        for method, policy in policies.items():
            runner = EventPolicyRunner(sim, landing, policy, check=False)
            rows = [replay_row(runner, landing, policy, h) for h in offsets]
            gain, at = largest_trunk_gain(policy)
            report["plans"][method] = dict(solve=_solve_record(stored.get(method, {})), summary=summary(rows),
                                           rows=rows, touchdown_period=touchdown_period_check(runner, landing, policy),
                                           trunk_gain=dict(norm=gain, period=at))
    finally:
        sim.set_ground(sim.ground_height)
    return report


def _solve_record(stored: dict) -> dict:
    """The stored plan's solve as :func:`rh_ddp.events.mujoco_replay.format_report` prints it."""
    def number(key):
        value = stored.get(key)
        return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else float("nan")

    return dict(status=str(stored.get("solver_status", "unknown")), iterations=int(number("iterations"))
                if np.isfinite(number("iterations")) else 0, seconds=number("solve_time_s"),
                worst_cost=number("planned_worst_cost"))


def format_event_simulation(report: dict) -> str:
    """The text of :func:`rh_ddp.events.mujoco_replay.format_report`, its first line naming the plan's interval."""
    from .mujoco_replay import format_report

    lines = format_report(report).split("\n")
    lo, hi = report["ground_offset"]
    lines[0] = lines[0].replace(f"[{100 * -report['offset']:+.1f}, {100 * report['offset']:+.1f}] cm",
                                f"[{100 * lo:+.1f}, {100 * hi:+.1f}] cm (the plan's evaluated grounds and any "
                                f"--terrain-offset)")
    return "\n".join(lines)
