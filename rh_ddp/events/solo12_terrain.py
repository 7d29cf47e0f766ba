"""The Solo12 landing onto ground of uncertain height, planned by the comb-tree minimax and evaluated event-triggered
over a dense set of grounds: ``python -m rh_ddp.events.solo12_terrain [--config examples/solo12_landing.toml]``.

The config's landing (:func:`rh_ddp.events.legged_landing.landing_from_config`) with the ground at h ∈ [−δ, +δ]
(``--offset`` δ, default 2 cm). Three plans, all by :class:`rh_ddp.solvers.event_tree.EventTreeSolver` on the same
multibody touchdown problem:

- **nominal**: planned for h = 0 alone (the hybrid DDP of the nominal ground with its touchdown at the guard),
  from the config's PD warm start, then executed event-triggered on every ground, its stance law indexed from the
  detected touchdown;
- **RH-terrain**: the worst case over ``--planned`` grounds evenly spaced in [−δ, +δ] (the ends included), warm
  started from the nominal plan, its stance law interpolated in the measured ground between the planned ones;
- **per-ground**: each planned ground known in advance and planned alone (the nominal plan's warm start); the worst
  of these optima is a lower bound on the worst case of any non-anticipative policy over the planned grounds
  (hence over the interval) when every such solve converged, and is called an estimate otherwise.

Every plan holds the config's torque bound (its ``[limits]``, the touchdown problem's control box) in the solve:
the comb-tree solver's box QP per node (docs/design-terrain.md, eq. (T16)), every rollout projected onto the box.
Beside them the config's own fixed-step HS-DDP and RH-DDP plans (``rh-ddp plan``'s, its impact at the reset step
and RH-DDP over its post-impact velocity disturbance D, not over the ground), executed event-triggered
(:func:`rh_ddp.events.fixed_step.landing_plans`). Each plan is rolled out on ``--evaluate`` grounds evenly spaced in
[−δ, +δ]; the table gives falls (the config's
fall rule), the worst and mean cost, the touchdown times, and the limits measured along the rollouts: the largest
torque against the config's bound (held), and on the stance nodes the smallest normal contact force and the largest
tangential-to-normal ratio against the config's friction coefficient (held with ``[limits] contact_forces``), the
feet's touchdown speed and the joint speeds (held: :mod:`rh_ddp.events.limits`). Deterministic: the same
numbers every run, up to the timings. ``rh-ddp plan`` of a config with ``[contacts] ground_offset``
(:mod:`rh_ddp.events.plan`, ``examples/solo12_landing_terrain.toml``) plans the same through :func:`plan_terrain`.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, replace

import numpy as np

from ..config import load_config
from ..config.sections import TerrainSection
from ..errors import RhDdpError
from ..solvers.base import SolverOptions
from ..solvers.event_tree import EventTreeResult, EventTreeSolver
from .contact_feedback import contact_consistent
from .fixed_step import landing_plans
from .legged_landing import LeggedLanding, landing_from_config
from .policy import BranchedEventPolicy
from .refine import refine_grounds
from .rollout import event_rollout

DEFAULT_CONFIG = "examples/solo12_landing.toml"
#: The config's fixed-step plans (:func:`rh_ddp.events.fixed_step.landing_plans`) as the table names them.
FIXED_STEP_LABELS = {"hs-ddp": "HS-DDP, fixed step", "rh-ddp": "RH-DDP, fixed step (the config's velocity D)"}


def solve_grounds(landing: LeggedLanding, offsets, init: BranchedEventPolicy, options: SolverOptions | int):
    """The comb-tree minimax over the grounds ``offsets`` above the landing's (:class:`EventTreeSolver`), from the
    policy ``init`` (one stance law per ground; its grounds are set here); the flight periods no planned ground
    reaches continue the last planned period's law (:meth:`LeggedLanding.waiting_for_the_ground`). With the
    config's contact-force limits, the problem without them is solved first and its plan warm-starts the solve with
    them. ``options``: the solver's options, or its iteration budget alone (each solve's). The policy returned
    has its stance gains' contact-velocity part projected off (:func:`rh_ddp.events.contact_feedback.contact_consistent`)."""
    grounds = landing.ground + np.asarray(offsets, dtype=float)
    init = BranchedEventPolicy(grounds, init.pre, list(init.posts))
    options = SolverOptions(max_iter=options) if isinstance(options, int) else options
    if landing.force_free_problem is not None:
        # the contact-force limits' penalty after a solve without it: where its optimum holds them (with the
        # penalty's margins) it is the penalised problem's too, and the second solve stops at once; elsewhere the
        # second solve moves it inside them (as the fixed-step HS-DDP plan solves its force-free problem first)
        free = EventTreeSolver(landing.force_free_problem, grounds, options).solve(init)
        if all(k is not None for k in free.touchdown_indices) and np.all(np.isfinite(free.costs)):
            init = free.policy
    result = EventTreeSolver(landing.problem, grounds, options).solve(init)
    if landing.force_free_problem is not None:  # both solves' iterations, time and record
        result = replace(result, iterations=free.iterations + result.iterations,
                         history=free.history + result.history, solve_time_s=free.solve_time_s + result.solve_time_s,
                         message=f"{result.message} (after {free.iterations} iterations without the contact-force "
                                 f"limits: {free.status.value})")
    policy = result.policy
    if all(k is not None for k in result.touchdown_indices):
        policy = landing.waiting_for_the_ground(policy, max(result.touchdown_indices))
    return replace(result, policy=contact_consistent(landing.problem, policy))


@dataclass
class TerrainPlans:
    """The plans of one landing: ``nominal`` (h = 0 alone), ``robust`` (RH-terrain, the worst case over the
    ``planned`` offsets) and ``singles`` (each planned offset alone, or None when not computed)."""

    planned: np.ndarray
    nominal: EventTreeResult
    robust: EventTreeResult
    singles: list | None

    def bound(self) -> tuple[float, str] | None:
        """(the per-ground value, "lower bound" or "estimate"): the worst optimum of the grounds whose own solve
        converged bounds every non-anticipative policy's worst case from below; with none converged, the worst of
        them all is an estimate. None without the per-ground solves."""
        if not self.singles:
            return None
        converged = [s.worst_cost for s in self.singles if s.converged]
        if converged:
            return max(converged), "lower bound"
        return max(s.worst_cost for s in self.singles), "estimate"


def plan_terrain(landing: LeggedLanding, planned_offsets, nominal_options: SolverOptions | int,
                 robust_options: SolverOptions | int | None = None, per_ground: bool = True,
                 evaluated_offsets=None) -> TerrainPlans:
    """The nominal plan (h = 0) and the RH-terrain plan over ``planned_offsets``, both from the config's PD warm
    start, the latter refined over ``evaluated_offsets`` when given (:func:`rh_ddp.events.refine.refine_grounds`: the planned grounds
    then include the ones it added), and with ``per_ground`` each planned ground alone (:func:`per_ground_solves`,
    ``robust_options``)."""
    planned = np.asarray(planned_offsets, dtype=float)
    robust_options = nominal_options if robust_options is None else robust_options
    pd = pd_warm_start(landing)
    nominal = solve_grounds(landing, [0.0], pd, nominal_options)
    robust = solve_grounds(landing, planned, replicated(pd, len(planned)), robust_options)
    if evaluated_offsets is not None:
        robust, planned = refine_grounds(landing.problem, landing.ground, robust, planned,
                                         np.asarray(evaluated_offsets, dtype=float),
                                         lambda offsets, init: solve_grounds(landing, offsets, init, robust_options))
    singles = per_ground_solves(landing, planned, robust, nominal, robust_options) if per_ground else None
    return TerrainPlans(planned, nominal, robust, singles)


def per_ground_solves(landing: LeggedLanding, planned, robust, nominal, options: SolverOptions | int) -> list:
    """Each planned ground alone, from the RH-terrain plan's trunk and that ground's branch (feasible, and no worse
    than the robust plan on that ground) and from the PD warm start (the nominal plan at h = 0): the lower of the
    two."""
    pd = pd_warm_start(landing)
    return [min((solve_grounds(landing, [h], BranchedEventPolicy(np.zeros(1), robust.policy.pre,
                                                                 [robust.policy.posts[s]]), options),
                 nominal if h == 0.0 else solve_grounds(landing, [h], pd, options)), key=lambda r: r.worst_cost)
            for s, h in enumerate(planned)]


def pd_warm_start(landing: LeggedLanding, n: int = 1) -> BranchedEventPolicy:
    """The config's PD laws as a warm start: the flight law as the trunk, the stance law on each of n grounds."""
    pre, post = landing.pd_laws()
    return replicated(BranchedEventPolicy(np.zeros(1), pre, [post]), n)


def replicated(policy: BranchedEventPolicy, n: int) -> BranchedEventPolicy:
    """A one-ground policy's trunk and its stance law for each of n grounds (the grounds are set by the solve)."""
    return BranchedEventPolicy(np.arange(n, dtype=float), policy.pre, [policy.posts[0]] * n)


def add_terrain_arguments(parser: argparse.ArgumentParser, evaluated: str = "grounds evaluated") -> None:
    """The options this module's command and ``python -m rh_ddp.events.mujoco_replay`` share."""
    parser.add_argument("--config", default=DEFAULT_CONFIG, help=f"a landing config (default {DEFAULT_CONFIG})")
    parser.add_argument("--offset", type=float, default=0.02, help="the ground's half-range in m (default 0.02)")
    planned, dense = TerrainSection.planned_grounds, TerrainSection.evaluated_grounds  # [terrain]'s defaults
    parser.add_argument("--planned", type=int, default=planned, help=f"grounds planned, ends included (default "
                                                                     f"{planned})")
    parser.add_argument("--evaluate", type=int, default=dense, help=f"{evaluated}, ends included (default {dense})")
    parser.add_argument("--max-iter", type=int, default=100, help="each solve's iteration budget (default 100)")
    parser.add_argument("--level-feet-weight", type=float, default=None,
                        help="the weight of the feet's spread at the contact, per m^2 (default: "
                             "rh_ddp.events.legged_landing.LEVEL_FEET_WEIGHT with the config's touchdown_constraint, "
                             "else 0)")


def bad_terrain_arguments(args) -> str | None:
    """One sentence naming the bad option of :func:`add_terrain_arguments`'s, or None."""
    if not (math.isfinite(args.offset) and 0 < args.offset < 0.1):
        return f"--offset must be in (0, 0.1) m, got {args.offset!r}."
    if args.level_feet_weight is not None and not (math.isfinite(args.level_feet_weight) and
                                                   args.level_feet_weight >= 0):
        return f"--level-feet-weight must be a non-negative number, got {args.level_feet_weight!r}."
    if args.planned < 2:
        return f"--planned must be at least 2, got {args.planned}."
    if args.evaluate < 2:
        return f"--evaluate must be at least 2, got {args.evaluate}."
    if args.max_iter < 1:
        return f"--max-iter must be at least 1, got {args.max_iter}."
    return None


def evaluate(landing: LeggedLanding, policy: BranchedEventPolicy, offsets, friction: float, u_limit=None,
             measure=None) -> dict:
    """The policy rolled out event-triggered on each ground offset (its torques within the problem's box, and
    clipped to ``u_limit`` if given): costs (the objective, the limits' penalties included, and the task's alone:
    ``task_cost``, :attr:`LeggedLanding.task_problem`), falls (a foot that never reaches its ground within the
    flight periods, or a rollout whose state diverges, counts as one), touchdown times and limits.
    ``measure(rollout) -> dict``: more entries of the row of each ground that touches down and stays finite."""
    rows = []
    for h in offsets:
        roll = event_rollout(landing.problem, policy, landing.ground + h, u_limit=u_limit)
        diverged = not (np.isfinite(roll.cost) and np.all(np.isfinite(roll.xs_pre)) and
                        np.all(np.isfinite(roll.xs_post)))
        if roll.touchdown_index is None or diverged:
            rows.append(dict(offset=h, cost=np.inf, task_cost=np.inf, fell=True, t_td=np.nan, u_max=np.nan,
                             fz_min=np.nan,
                             ratio=np.nan, others=np.nan, td_speed=np.nan, joint_speed=np.nan,
                             diverged=roll.touchdown_index is not None))
            continue
        forces = np.array([landing.stance.contact_forces(y, w) for y, w in zip(roll.xs_post[:-1], roll.us_post)])
        fz = forces[..., 2]
        tangential = np.linalg.norm(forces[..., :2], axis=-1)
        ratio = np.where(fz > 0, tangential / np.maximum(fz, 1e-12), np.inf)
        us = np.vstack([roll.us_pre, roll.us_post])
        task = event_rollout(landing.task_problem, policy, landing.ground + h, u_limit=u_limit).cost
        rows.append(dict(offset=h, cost=roll.cost, task_cost=task, fell=landing.falls(roll), t_td=roll.touchdown_time,
                         u_max=float(np.abs(us).max()), fz_min=float(fz.min()), ratio=float(ratio.max()),
                         others=float(_feet_at_contact(landing, roll, h).max()),
                         td_speed=landing.touchdown_speed(roll.touchdown.x_minus),
                         joint_speed=landing.joint_speed_ratio(np.vstack([roll.xs_pre, roll.touchdown.x_minus[None],
                                                                          roll.xs_post])),
                         diverged=False, **({} if measure is None else measure(roll))))
    costs = np.array([r["cost"] for r in rows])
    landed = [r for r in rows if np.isfinite(r["cost"])]

    def over_landed(key, pick):
        return pick(r[key] for r in landed) if landed else np.nan

    return dict(rows=rows, worst=float(costs.max()), mean=float(costs.mean()),
                task_worst=float(max(r["task_cost"] for r in rows)),
                worst_offset=float(rows[int(costs.argmax())]["offset"]), falls=sum(r["fell"] for r in rows),
                missed=sum(not np.isfinite(r["cost"]) and not r["diverged"] for r in rows),
                diverged=sum(r["diverged"] for r in rows), u_max=over_landed("u_max", max),
                fz_min=over_landed("fz_min", min),
                ratio=over_landed("ratio", max), others=over_landed("others", max),
                td_speed=over_landed("td_speed", max), joint_speed=over_landed("joint_speed", max),
                t_first=over_landed("t_td", min), t_last=over_landed("t_td", max),
                friction=friction)


def _feet_at_contact(landing: LeggedLanding, roll, offset: float) -> np.ndarray:
    """Each impact foot's height above its ground at the contact (the lowest is at zero), m."""
    return landing.problem.foot.heights(roll.touchdown.x_minus) - (landing.ground + offset)


def _speed_limits_text(speeds) -> str:
    if speeds is None:
        return "none"
    held = [f"joints {np.unique(speeds.joint_limits).tolist()} rad/s"] if speeds.joints.size else []
    if speeds.touchdown_limit is not None:
        held.append(f"touchdown {speeds.touchdown_limit:g} m/s (each held at {1 - speeds.margin:g} of its limit)")
    return ", ".join(held)


def _force_limits_text(limits) -> str:
    if limits is None:
        return "none"
    return (f"friction cone mu = {limits.friction:g}, normal force >= {limits.min_normal_force:g} N (after a solve "
            f"without)")


def _status(result) -> str:
    return f"{result.status.value}, {result.iterations} iterations, {result.solve_time_s:.1f} s"


def _print_plan_line(name: str, ev: dict, n: int, torque) -> None:
    notes = ([f"{ev['missed']} never touch down"] if ev["missed"] else []) + \
        ([f"{ev['diverged']} diverge after the touchdown"] if ev["diverged"] else [])
    missed = f" ({', '.join(notes)})" if notes else ""
    print(f"| {name} | {ev['falls']}/{n}{missed} | {ev['worst']:.6f} (at {100 * ev['worst_offset']:+.1f} cm) | "
          f"{ev['task_worst']:.4f} | {ev['mean']:.6f} | {ev['t_first']:.3f} – {ev['t_last']:.3f} | {ev['u_max']:.2f}"
          f"{'' if torque is None else f' (bound {torque:g})'} | {ev['fz_min']:.2f} | {ev['ratio']:.3f} | "
          f"{1000 * ev['others']:.2f} | {ev['td_speed']:.3f} | {ev['joint_speed']:.3f} |")


def run(config_path: str, offset: float, planned: int, evaluated: int, max_iter: int,
        level_feet_weight: float | None = None) -> None:
    config = load_config(config_path)
    landing = landing_from_config(config, level_feet_weight=level_feet_weight)
    planned_offsets = np.linspace(-offset, offset, planned)
    dense = np.linspace(-offset, offset, evaluated)
    plans = plan_terrain(landing, planned_offsets, max_iter, evaluated_offsets=dense)
    planned_offsets, planned = plans.planned, len(plans.planned)
    fixed_step = landing_plans(config, landing)  # the config's own HS-DDP and RH-DDP, run event-triggered
    nominal, robust, singles = plans.nominal, plans.robust, plans.singles
    converged = [s for s in singles if s.converged]
    bound, _ = plans.bound()
    torque = None if landing.torque_limit is None else float(np.max(landing.torque_limit))
    speeds = landing.speed_limits
    print(f"{config_path}: ground offsets in [{-100 * offset:+.1f}, {100 * offset:+.1f}] cm, "
          f"dt = {landing.problem.dt:g} s, {landing.problem.post_steps} stance periods after the contact, "
          f"level-feet weight {landing.level_feet_weight:g} per m^2, torque bound "
          f"{'none' if torque is None else f'{torque:g} N m, held in every solve'}; speed limits held: "
          f"{_speed_limits_text(speeds)}; contact forces held: {_force_limits_text(config.contact_force_limits)}")
    print(f"nominal plan (h = 0): {_status(nominal)}, cost {nominal.worst_cost:.6f}, touchdown in period "
          f"{nominal.touchdown_indices[0]} at tau {nominal.touchdown_fractions[0]:.4f}")
    print(f"RH-terrain plan over {planned} grounds: {_status(robust)}, worst {robust.worst_cost:.6f}, "
          f"weights {np.round(robust.weights, 4).tolist()}, touchdown periods {robust.touchdown_indices}")
    for h, s in zip(planned_offsets, singles):
        feet = _feet_at_contact(landing, event_rollout(landing.problem, s.policy, landing.ground + h), h)
        print(f"  ground {100 * h:+.1f} cm planned alone: {_status(s)}, cost {s.worst_cost:.6f}, feet above the "
              f"ground at the contact (mm): {', '.join(f'{1000 * z:.3f}' for z in feet)}")
    if converged:
        kind = "lower bound"
        which = ", ".join(f"{100 * h:+.1f}" for h, s in zip(planned_offsets, singles) if s.converged)
        print(f"per-ground lower bound (the worst optimum of the grounds whose solve converged: {which} cm): "
              f"{bound:.6f}; the grounds not converged are estimates; RH-terrain's planned worst case / the bound "
              f"= {robust.worst_cost / bound:.4f}")
    else:
        kind = "estimate"
        print(f"per-ground estimate (no per-ground solve converged): {bound:.6f}")
    print()
    print(f"evaluated event-triggered on {evaluated} grounds (the config's fall rule; friction {config.friction:g}):")
    print("| plan | falls | worst cost | worst task cost | mean cost | touchdown times (periods) | max abs torque (N m) "
          "| min normal force (N) | max tangential/normal | highest foot at the contact (mm) "
          "| max touchdown speed (m/s) | max joint speed / limit |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    ev_nominal = evaluate(landing, nominal.policy, dense, config.friction)
    ev_robust = evaluate(landing, robust.policy, dense, config.friction)
    for name, fixed in fixed_step.items():
        _print_plan_line(f"{FIXED_STEP_LABELS[name]} ({fixed['status']})",
                         evaluate(landing, fixed["policy"], dense, config.friction), evaluated, torque)
    _print_plan_line("nominal, event-triggered", ev_nominal, evaluated, torque)
    _print_plan_line(f"RH-terrain ({planned} grounds)", ev_robust, evaluated, torque)
    print(f"RH-terrain's worst over the {evaluated} grounds / the per-ground {kind} = {ev_robust['worst'] / bound:.4f}"
          f"; / the nominal plan's worst = {ev_robust['worst'] / ev_nominal['worst']:.4f} (0: the nominal plan's "
          f"worst is infinite)")
    print()
    print("per ground (offset cm: nominal cost, RH-terrain cost):")
    for a, b in zip(ev_nominal["rows"], ev_robust["rows"]):
        print(f"  {100 * a['offset']:+5.1f}: {a['cost']:.6f} {'FALL' if a['fell'] else '    '}  "
              f"{b['cost']:.6f} {'FALL' if b['fell'] else ''}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rh_ddp.events.solo12_terrain", description=__doc__.split("\n")[0])
    add_terrain_arguments(parser)
    args = parser.parse_args(argv)
    problem = bad_terrain_arguments(args)
    if problem is not None:
        print(problem, file=sys.stderr)
        return 2
    try:
        run(args.config, args.offset, args.planned, args.evaluate, args.max_iter, args.level_feet_weight)
    except (RhDdpError, ValueError, OSError) as exc:
        print(str(exc), file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    start = time.perf_counter()
    code = main()
    print(f"(total {time.perf_counter() - start:.0f} s)", file=sys.stderr)
    sys.exit(code)
