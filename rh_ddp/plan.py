"""``rh-ddp plan`` and ``rh-ddp show``: a TOML config in, a robust plan out (a result file), and its animation.

:func:`plan` reads and validates a config (:mod:`rh_ddp.config`), checks the output paths, and only then solves:

1. HS-DDP on D = {0} from the config's warm start;
2. RH-DDP on the box D, warm-started from HS-DDP (its whole result, or its controls: ``[solver] rh_warm_start``);
3. both policies rolled out in closed loop through the full nonlinear impact on a grid over D (every vertex of the
   box is on the grid), costed by eq. (2), and counted as falls by the config's fall rule;
4. one ``.npz`` result file (written atomically, no pickles): the RH-DDP result under the names
   :func:`rh_ddp.io.save_result` uses, so :func:`rh_ddp.io.load_result` reads it directly, the HS-DDP result
   under the same names prefixed ``hs_ddp.`` (read it with :func:`load_plan_results`), and metadata holding the
   config's text, its folder (relative URDF paths) and the report, so the file reproduces the run; and, for a
   robot with contacts, each method's contact forces along the animated rollouts (:func:`animated_forces`,
   :mod:`rh_ddp.contact_forces`).

:mod:`rh_ddp.plan_report` formats the report as text. :func:`show` rebuilds the problem from the stored config, rolls both stored policies out under d = 0 and the
vertices, and animates them with :mod:`rh_ddp.viz.meshcat` (a self-contained HTML file and/or the live viewer),
with ``forces=True`` the stored contact forces as arrows.

Bad input — a config that is missing, does not parse or has an unknown key or a wrong value, a URDF that is
missing or does not parse, an unknown robot or frame, a box without 0, an x0 of the wrong length, an output that
exists without ``force`` or whose folder is missing — raises an :class:`~rh_ddp.errors.RhDdpError` with one
sentence before anything is solved or written.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from . import __version__
from .config import PlanConfig, load_config, stored_config
from .constraints import ConstraintOptions
from .contact_forces import contact_frames, forces_along
from .closed_loop_limits import Rollouts, friction_ratio, min_normal_force, plan_limits, torque_ratio
from .demos.common import draw_each, grid_record, method_record
from .errors import computed
from .io import (ContactForceRecord, ResultFileError, check_matches_problem, load_contact_forces, load_results,
                 save_results)
from .lower_bound import vertex_bounds
from .nominal_tie_break import (TIE_BREAK_ESCALATIONS, TIE_BREAK_TOLERANCE, TIE_BREAK_WEIGHT, keeps_tie_break,
                                tie_break_options)
from .nominal_tie_break import applies as tie_break_applies
from .outputs import StagedOutputs, check_distinct, check_output
from .progress import phase
from .rollout import animated_disturbances, evaluate, perturbation_growth
from .solver import SolveResult, SolverStatus, VerboseLog, solve, uses_epigraph
from .legged.contact_feedback import contact_consistent
from .legged.support_line import line_momentum_records
from .penalties import PENALTY_GROWTH, with_penalties_scaled, without_penalties
from .initial_state_box import tangent_names
from .verify import (COST_TOLERANCE, Verification, limit_excess, none_broken_further, refinement_point, verify,
                     with_scenario)
from .plan_report import format_plan_report, point_text, scenario_text, value_text, verification_lines  # noqa: F401 (re-exported)
from .viz.plan_figure import plan_figure_path, write_plan_figure

#: ``metadata["kind"]`` of the files :func:`plan` writes.
RESULT_KIND = "rh-ddp plan"
#: Prefix of the HS-DDP result's arrays in a plan result file.
HS_PREFIX = "hs_ddp."
METHODS = ("hs-ddp", "rh-ddp")


# -- paths ---------------------------------------------------------------------------------------------------------
def _check_output(path, force: bool, what: str = "result file") -> Path:
    """The output path, if it can be written (:func:`rh_ddp.outputs.check_output`: the one rule for every file)."""
    return check_output(path, force=force, what=what)


def _check_html(html, other: Path | None = None, force: bool = False) -> Path | None:
    if html is None:
        return None
    html = _check_output(html, force=force, what="HTML file")
    check_distinct({"the result file": other, "the HTML file": html})
    return html


# -- the result file -----------------------------------------------------------------------------------------------
def save_plan_results(path, results: dict[str, SolveResult], metadata: dict, force: bool = False,
                      outputs: StagedOutputs | None = None,
                      contact_forces: ContactForceRecord | None = None) -> Path:
    """One .npz holding RH-DDP's result under the names :func:`rh_ddp.io.load_result` reads (with ``metadata``) and
    HS-DDP's under the prefix ``hs_ddp.``, and each one's ``contact_forces`` if given (:func:`animated_forces`);
    atomic, and an existing file is kept unless ``force`` (staged in ``outputs`` if given, to be published with the
    run's other files)."""
    return save_results(path, results, metadata, force=force, primary="rh-ddp", outputs=outputs,
                        contact_forces=contact_forces)


def animated_forces(problem, results: dict[str, SolveResult]) -> ContactForceRecord | None:
    """The contact forces of each result's closed-loop rollouts under the cases the animation draws (d = 0 and
    the non-zero vertices of D: :func:`rh_ddp.rollout.animated_disturbances`), (cases, n, frames, 3) per method
    (:func:`rh_ddp.contact_forces.forces_along`); None for a robot without contacts."""
    frames = contact_frames(problem)
    if not frames:
        return None
    ds = animated_disturbances(problem)
    forces = {}
    for method, result in results.items():
        ev = evaluate(problem, result.policy, ds)
        forces[method] = forces_along(problem, ev.xs, ev.us, frames)[0]
    return ContactForceRecord(frames, ds, forces)


def load_plan_results(path) -> tuple[dict[str, SolveResult], dict]:
    """({"hs-ddp": result, "rh-ddp": result}, metadata) from a file written by :func:`plan`; ResultFileError if it
    is missing, damaged (one sentence naming the member: :mod:`rh_ddp.io` checks every member it reads) or not a plan
    result."""
    results, metadata = load_results(path)
    if metadata.get("kind") != RESULT_KIND:
        raise ResultFileError(f"{path} is an rh-ddp result file but not one written by rh-ddp plan.")
    if set(results) != {"hs-ddp", "rh-ddp"}:
        raise ResultFileError(f"{path} does not hold both an HS-DDP and an RH-DDP result.")
    stored = metadata.get("report", {}).get("results", {}) if isinstance(metadata.get("report"), dict) else {}
    for method, result in results.items():
        said = stored.get(method, {}).get("policy") if isinstance(stored.get(method), dict) else None
        if said is not None and said != result.policy_kind:
            raise ResultFileError(f"{path}: member metadata_json reports the {method} policy as {said!r}, but the "
                                  f"file's arrays hold a {result.policy_kind!r} policy: a damaged file.")
    return results, metadata


# -- plan ----------------------------------------------------------------------------------------------------------
def solve_config(config: PlanConfig, verbose: bool = False) -> dict[str, SolveResult]:
    """HS-DDP on D = {0}, then RH-DDP on D warm-started from it: {"hs-ddp": result, "rh-ddp": result}.

    With the contact forces held (``[limits] contact_forces``), HS-DDP first solves the nominal problem without
    them from the config's warm start, then with them from that plan: the penalty on the forces, taken from a warm
    start whose feet pull and slip everywhere (a PD landing whose torques are clamped), is a landscape of steep
    walls the line search stalls in (examples/solo12_landing_limits.toml from its PD warm start: both solves
    ended at 100 iterations, worst cases 855 and 764 against 10.4 and 6.6 staged), while the plan that ignores the forces already lands and needs only its feet kept in their
    cones."""
    hs = solve_nominal(config, verbose)
    with phase("RH-DDP", cap=config.rh_options.max_iter, alpha=True) as shown:
        rh = solve(config.problem, warm_start=hs if config.rh_warm_start == "result" else hs.us,
                   options=config.rh_options, callback=VerboseLog(label="RH-DDP") if verbose else shown)
    return {"hs-ddp": hs, "rh-ddp": rh}


def solve_nominal(config: PlanConfig, verbose: bool = False) -> SolveResult:
    """HS-DDP's plan of D = {0} from the config's warm start, as :func:`solve_config` stages it."""
    warm_start = config.warm_start(config.problem)
    first = None
    if config.force_free_nominal is not None:
        with phase("HS-DDP without the contact-force limits", cap=config.hs_options.max_iter) as shown:
            first = solve(config.force_free_nominal, warm_start=warm_start, options=config.hs_options,
                          callback=VerboseLog(label="HS-DDP without the contact-force limits") if verbose else shown)
        if math.isfinite(first.worst_cost):
            warm_start = first
    with phase("HS-DDP", cap=config.hs_options.max_iter) as shown:
        hs = solve(config.nominal_problem, warm_start=warm_start, options=config.hs_options,
                   callback=VerboseLog(label="HS-DDP") if verbose else shown)
    if first is not None:
        hs.message += (f" (from its plan without the contact-force limits: {first.status.value} after "
                       f"{first.iterations} iterations)")
    return hs


def executable(config: PlanConfig, result: SolveResult, limits: list, grid: np.ndarray,
               label: str, solved_on=None) -> tuple[SolveResult, Verification, str]:
    """(the policy the plan stores and executes, its verification over D, which feedback it has) for one solve,
    ``result``, solved on ``solved_on`` (default ``config.problem``), on which a changed policy's closed-loop fields
    are computed again (:func:`rh_ddp.legged.contact_feedback.closed_loop_fields`).

    ``[solver] feedback`` (:mod:`rh_ddp.legged.contact_feedback`): ``"as-solved"`` keeps the solver's gains;
    ``"contact-consistent"`` takes the stance gains' velocity part off the stance contacts' velocity, which the plan's
    rigid contacts never let move and a robot's do; ``"auto"`` (the default) verifies both over D and keeps the
    contact-consistent one unless it breaks a limit the solver's gains hold, falls more often or costs more than
    :data:`FEEDBACK_COST_TOLERANCE` more in the worst case (:func:`projection_kept`)."""
    def verified(candidate, what):
        with phase(f"{label} verification over D{what}"):
            return verify(config.problem, candidate.policy, limits, grid, config.falls)

    if config.feedback == "as-solved":
        return result, verified(result, ""), "as-solved"
    projected = contact_consistent(config.problem if solved_on is None else solved_on, result)
    if projected is result:  # no stance node: nothing to project
        return result, verified(result, ""), "as-solved"
    found = verified(projected, "")
    if config.feedback == "contact-consistent":
        return projected, found, "contact-consistent"
    raw = verified(result, " (the solver's own gains)")
    if projection_kept(found, raw):
        return projected, found, "contact-consistent"
    broken = broken_anew(found, raw)
    return result, raw, ("as-solved (the contact-consistent gains verified worse: worst cost "
                         f"{found.worst_cost()['cost']:.4g} against {raw.worst_cost()['cost']:.4g}, "
                         f"{found.falls()} falls against {raw.falls()}"
                         + (f"; broken where the solver's gains hold it: {', '.join(broken)}" if broken else "")
                         + ")")


def broken_anew(new: Verification, old: Verification) -> list[str]:
    """The limits ``new`` breaks that ``old`` holds, each as "<label> <new worst> against <old worst>"."""
    a, b = limit_excess(new), limit_excess(old)
    return [f"{limit.label} {value_text(new.worst_of(limit)[0])} against {value_text(old.worst_of(limit)[0])}"
            for limit in new.limits if a[limit.name] > 1e-12 and b[limit.name] <= 0.0]


#: How much higher (a fraction) the contact-consistent gains' verified worst cost may be than the solver's own for
#: ``[solver] feedback = "auto"`` to keep them (:func:`projection_kept`).
FEEDBACK_COST_TOLERANCE = 0.1


def projection_kept(projected: Verification, solved: Verification) -> bool:
    """Whether ``"auto"`` keeps the contact-consistent gains (verified as ``projected``) over the solver's own
    (``solved``): no limit broken that the solver's gains hold (:func:`broken_anew`), no more falls, and a verified
    worst cost at most :data:`FEEDBACK_COST_TOLERANCE` higher. A limit both break leaves the plan
    ``limits-violated`` under either, and the cost decides.

    The tolerance is wide because the plan's model can hardly judge the part projected off: its stance feet move only
    where a disturbance moves them or by the integration's drift, so a few per cent between the two is the gains'
    answer to that drift (Solo12's landing: 3.5 %, its trot: 1.1 %), while on a robot's soft ground the same gains
    act on every millimetre its feet sink and slip, and in MuJoCo they made those plans ring and fall (docs/mujoco.md).
    Where the plan's own model does move a stance foot (a disturbance that scales the velocities with the foot down)
    the solver's gains hold it and the projection costs many times more: that is what the rule keeps them for."""
    worst_new, worst_old = projected.worst_cost()["cost"], solved.worst_cost()["cost"]
    return (not broken_anew(projected, solved) and projected.falls() <= solved.falls()
            and worst_new <= worst_old + FEEDBACK_COST_TOLERANCE * abs(worst_old))


def limits_of(config: PlanConfig) -> list:
    """The limits both plans are judged against (:func:`rh_ddp.closed_loop_limits.plan_limits`), each with where it
    came from (``config.limits_in_force``, resolved by :mod:`rh_ddp.config`). The contact forces are judged even
    where the solves do not hold them: a foot cannot pull on the ground."""
    in_force = config.limits_in_force
    source = {name: (entry.get("source") or "") for name, entry in in_force.items()}
    contact = in_force.get("contact_forces", {})
    held = contact.get("value") is not None
    min_force = float(contact["value"].get("min_normal_force", 0.0)) if held else 0.0
    how = "held by both solves" if held else f"not held by the solves ({source.get('contact_forces', 'off')}): " \
                                              f"judged all the same"
    sources = {
        "max_torque_ratio": source.get("torque", "[limits] torque"),
        "min_normal_force": f"unilateral contact, f_n >= {min_force:g} N ({source.get('contact_forces', '[limits]')}), "
                            f"{how}",
        "max_friction_ratio": f"friction cone, mu = {config.friction:g} ([limits] friction), {how}",
        "max_joint_speed_ratio": source.get("joint_speed", "[limits] joint_speed"),
        "max_touchdown_speed": source.get("max_touchdown_speed", "[limits] max_touchdown_speed"),
    }
    return plan_limits(config.problem, config.friction, min_force, sources, config.joint_speed_limits,
                       config.max_touchdown_speed)


def limits_off(config: PlanConfig) -> dict:
    """{limit: why it is not in force} for the limits of ``[limits]`` that are off or unknown (the report says so);
    the contact forces are judged even when not held (:func:`limits_of`)."""
    return {name: entry.get("source", "off") for name, entry in config.limits_in_force.items()
            if entry.get("value") is None and name != "contact_forces"}


def verify_and_refine(config: PlanConfig, results: dict[str, SolveResult], limits: list, grid: np.ndarray,
                      verbose: bool = False) -> tuple[dict[str, Verification], dict]:
    """Verify each plan over all of D (:func:`rh_ddp.verify.verify`), and refine RH-DDP's: while the verification
    finds a d where a limit breaks or the cost exceeds the plan's own worst case
    (:func:`rh_ddp.verify.refinement_point`), add it to the robust problem as a scenario, or, where a limit breaks at
    a d that is a scenario already, weigh the penalties :data:`rh_ddp.penalties.PENALTY_GROWTH` times as much
    (:func:`rh_ddp.penalties.with_penalties_scaled`), and solve again from the plan, at most
    ``[evaluation] refine_rounds`` times. ``results["rh-ddp"]`` is replaced by each solve that
    :func:`keeps_round` keeps (a better verification); one that is not ends the refinement and the plan before it stays. Returns ({method:
    verification}, the refinement's record: rounds run, the cap, the points added, the rounds whose plan was kept,
    and the nominal tie-break's record, :func:`tie_break_round`, after them)."""
    problem, cap = config.problem, config.refine_rounds
    found, feedback = {}, {}
    for method, result in results.items():
        solved_on = config.nominal_problem if method == "hs-ddp" else problem
        results[method], found[method], feedback[method] = executable(config, result, limits, grid, method,
                                                                      solved_on)
    robust, added, escalated, kept = problem, [], [], 0
    while len(added) + len(escalated) < cap and "rh-ddp" in results:
        d = refinement_point(found["rh-ddp"], results["rh-ddp"].worst_cost)
        if d is None:
            break
        refined = with_scenario(robust, d)
        if refined is None and found["rh-ddp"].violations():  # broken where it was planned: raise the price
            refined = with_penalties_scaled(robust)
            if refined is not None:
                escalated.append(len(added) + len(escalated) + 1)
        elif refined is not None:
            nd = problem.nd
            added.append(d.tolist() if len(d) == nd else {"d": d[:nd].tolist(), "x0_delta": d[nd:].tolist()})
        if refined is None:
            break
        robust = refined
        rounds = len(added) + len(escalated)
        result, again, how = solved_executable(config, robust, results["rh-ddp"], config.rh_options,
                                               f"RH-DDP, refinement round {rounds}", limits, grid, verbose)
        if not keeps_round(result, results["rh-ddp"], again, found["rh-ddp"]):  # the plan before stays: no help
            break
        kept += 1
        results["rh-ddp"], found["rh-ddp"], feedback["rh-ddp"] = result, again, how
    tie = None
    if config.nominal_tie_break and "rh-ddp" in results:
        tie = tie_break_round(config, robust, results, found, feedback, limits, grid, verbose)
    for method, how in feedback.items():
        found[method].feedback = how
    return found, {"rounds": len(added) + len(escalated), "max_rounds": cap, "added_scenarios": added,
                   "penalty_rounds": escalated, "penalty_growth": PENALTY_GROWTH, "rounds_kept": kept,
                   "nominal_tie_break": tie}


def tie_break_round(config: PlanConfig, robust, results: dict, found: dict, feedback: dict, limits: list,
                    grid: np.ndarray, verbose: bool = False) -> dict | None:
    """RH-DDP's nominal tie-break (:mod:`rh_ddp.nominal_tie_break`) on the refined robust problem ``robust``: solved
    from RH-DDP's own warm start (HS-DDP's plan, ``[solver] rh_warm_start``: from the minimax's plan the solve keeps
    the minimax's pre-impact path and moves what the worst case does not price), made executable and verified over
    D like a refinement round, and kept (``results``, ``found``,
    ``feedback`` updated) where :func:`rh_ddp.nominal_tie_break.keeps_tie_break` says so. A tie-break plan that
    breaks a limit the plan held (a leaf below the worst case, which the minimax does not price, gave way to the
    nominal) is solved again with every exterior penalty :data:`rh_ddp.penalties.PENALTY_GROWTH` times heavier, at
    most :data:`rh_ddp.nominal_tie_break.TIE_BREAK_ESCALATIONS` times. Its record (None where it does not apply):
    weight, tolerance, kept, the penalty escalations, the last solve's status, the verified worst and the nominal
    cost before and after."""
    previous = results["rh-ddp"]
    if not tie_break_applies(robust, previous, config.rh_options):
        return None
    before = nominal_cost(config, previous, found["rh-ddp"])
    hs = results.get("hs-ddp")
    warm = previous if hs is None else (hs if config.rh_warm_start == "result" else hs.us)
    problem, escalations = robust, 0
    while True:
        label = "RH-DDP, nominal tie-break" + (f" (penalties ×{PENALTY_GROWTH ** escalations:g})" if escalations else "")
        result, again, how = solved_executable(config, problem, warm, tie_break_options(config.rh_options), label,
                                               limits, grid, verbose)
        after = nominal_cost(config, result, again)
        kept = keeps_tie_break(result, previous, again, found["rh-ddp"], after, before, how, feedback["rh-ddp"])
        scaled = None if kept or escalations >= TIE_BREAK_ESCALATIONS else with_penalties_scaled(problem)
        if scaled is None or none_broken_further(again, found["rh-ddp"]):  # kept, or not for want of a limit
            break
        problem, escalations = scaled, escalations + 1
    record = {"weight": TIE_BREAK_WEIGHT, "tolerance": TIE_BREAK_TOLERANCE, "kept": kept,
              "penalty_escalations": escalations, "status": result.status.value,
              "worst_before": found["rh-ddp"].worst_cost()["cost"], "worst_after": again.worst_cost()["cost"],
              "nominal_before": before, "nominal_after": after}
    if kept:
        results["rh-ddp"], found["rh-ddp"], feedback["rh-ddp"] = result, again, how
    return record


def solved_executable(config: PlanConfig, problem, warm, options, label: str, limits: list, grid: np.ndarray,
                      verbose: bool = False) -> tuple[SolveResult, Verification, str]:
    """RH-DDP solved again on ``problem`` from ``warm`` with ``options`` (a refinement round, the nominal
    tie-break), its progress shown as ``label``, then made executable and verified over D (:func:`executable`)."""
    with phase(label, cap=options.max_iter, alpha=True) as shown:
        result = solve(problem, warm_start=warm, options=options,
                       callback=VerboseLog(label=label) if verbose else shown)
    return executable(config, result, limits, grid, label.replace("RH-DDP", "rh-ddp"), problem)


def nominal_cost(config: PlanConfig, result: SolveResult, found: Verification) -> float:
    """The cost of ``result``'s policy at d = 0 (the verification's where it tried d = 0, else rolled out)."""
    zero = np.zeros((1, config.problem.nd))
    cost = found.cost_at(zero[0])
    return cost if cost is not None else float(evaluate(config.problem, result.policy, zero).costs[0])


def keeps_round(result: SolveResult, previous: SolveResult, new: Verification, old: Verification) -> bool:
    """Whether a refinement round's plan replaces the plan before it: never a failed solve, and only a better
    verification (:func:`_better`: limits first, then the verified worst cost). A converged plan that holds every
    limit gives way to one whose solve stopped unconverged (max-iterations) only where that plan's verified worst
    cost is lower by more than :data:`rh_ddp.verify.COST_TOLERANCE` of it: the converged solve converged on
    scenarios that missed its verified worst case, so its status spoke for its scenarios, not for D (the kept
    plan's status then says max-iterations, its verified worst beside it). One that breaks a limit is
    limits-violated whatever its solve did, and the better verification decides."""
    if result.status.value == "failed" or not _better(new, old):
        return False
    if result.ended_as_well_as(previous) or old.violations():
        return True
    before = old.worst_cost()["cost"]
    return new.worst_cost()["cost"] < before - COST_TOLERANCE * abs(before)


def _better(new: Verification, old: Verification) -> bool:
    """Whether a refined plan's verification is better than the one before. Limits first: no limit broken further
    and no more falls; then it is better if it breaks a limit less or falls less (whatever its cost: a plan that
    holds the robot's limits is worth more than a cheaper one that does not), or, breaking nothing less, if its
    verified worst cost is lower and no more than :data:`rh_ddp.verify.COST_TOLERANCE` of it higher is needed."""
    if not none_broken_further(new, old):
        return False
    a, b = limit_excess(new), limit_excess(old)
    if any(a[k] < b[k] for k in a if b[k] > 0) or new.falls() < old.falls():
        return True
    return new.worst_cost()["cost"] < old.worst_cost()["cost"]


def evaluate_results(config: PlanConfig, results: dict[str, SolveResult], verifications: dict | None = None,
                     limits: list | None = None) -> tuple[np.ndarray, dict, dict]:
    """(grid ds, {method: Evaluation}, {method: JSON record}): closed-loop rollouts on the config's grid over D,
    and, with ``verifications`` (:func:`verify_and_refine`), what the verification over D found: the verified
    worst, each limit's worst value, the status judged by it (:func:`judge_verification`)."""
    problem = config.problem
    ds = problem.disturbance_set.grid(config.grid_points)
    i0 = int(np.argmin(np.linalg.norm(ds, axis=1)))
    zero_on_grid = not np.any(ds[i0])  # d = 0 is a grid point when every axis has an odd number of points
    limits = limits_of(config) if limits is None else limits
    evals, records = {}, {}
    for method, result in results.items():
        ev = evaluate(problem, result.policy, ds)
        nominal_cost = ev.costs[i0] if zero_on_grid else \
            evaluate(problem, result.policy, np.zeros((1, ds.shape[1]))).costs[0]
        record = method_record(result, ev, nominal_cost, constrained=bool(problem.constraints))
        if config.falls is not None:
            record["falls"] = int(np.count_nonzero(config.falls(ev.xs)))
        # the largest |u_j| over every grid rollout and step (N·m; a diverged rollout's steps left out)
        record["max_control"] = float(np.max(np.abs(ev.us[np.isfinite(ev.us)]), initial=0.0))
        record["task_cost"] = task_costs(problem, result, ds, i0 if zero_on_grid else None)
        found = None if verifications is None else verifications.get(method)
        if found is None:
            found = verify_points(config, result, limits, ds)
        record["verified_worst"] = found.worst_cost() | {"falls": found.falls()}
        if found.feedback is not None:  # [solver] feedback: which gains the stored policy has
            record["feedback"] = found.feedback
        record["limits"] = {limit.name: found.worst_of(limit)[0] for limit in limits}
        record["limits"]["limits_in_force"] = [limit.name for limit in limits]
        record["limits_source"] = {limit.name: {"limit": limit.bound, "from": limit.source} for limit in limits}
        off = limits_off(config)
        if off:
            record["limits_off"] = off
        record["perturbation_growth"] = perturbation_growth(problem, result.policy)
        line = line_momentum_records(problem, result.xs, ds)
        if line:  # point feet on one line after an uncertain impact: what D asks that no joint torque can give
            record["support_line"] = line
        if problem.x0_box is not None:  # the initial-state box the verification covered (and RH-DDP planned)
            record["x0_box"] = problem.x0_box.describe(tangent_names(problem.state))
            if result.vertex_x0_deltas is not None:
                record["vertex_x0_deltas"] = result.vertex_x0_deltas.tolist()
        judge_verification(record, found)
        if result.vertices.shape[0] > 1:  # which worst-case model planned it (SolverOptions.robust_model)
            options = config.rh_options if method == "rh-ddp" else config.hs_options
            record["robust_model"] = "epigraph" if uses_epigraph(problem, options) else "lse"
            record["nominal_weight"] = float(options.nominal_weight)
            record["policy"] = result.policy_kind  # one trajectory with gains, or adapting to the impact
        evals[method], records[method] = ev, record
    note_the_trade(records)
    return ds, evals, records


def task_costs(problem, result: SolveResult, ds: np.ndarray, i0: int | None) -> dict:
    """The grid rollouts' costs without the limits' penalties (:func:`rh_ddp.penalties.without_penalties`):
    ``{"worst", "nominal"}``, eq. (2)'s task cost of the same closed loops, so that two plans compare by what the
    task costs, apart from what breaking a limit adds (the worst and nominal costs include it)."""
    task = without_penalties(problem)
    costs = evaluate(task, result.policy, ds).costs
    nominal = costs[i0] if i0 is not None else evaluate(task, result.policy, np.zeros((1, ds.shape[1]))).costs[0]
    return {"worst": float(np.max(costs)), "nominal": float(nominal)}


def verify_points(config: PlanConfig, result: SolveResult, limits: list, ds: np.ndarray) -> Verification:
    """The verification of one plan over D (:func:`rh_ddp.verify.verify`) from the grid ``ds``."""
    return verify(config.problem, result.policy, limits, ds, config.falls)


def judge_verification(record: dict, found: Verification) -> None:
    """The status of a plan by what its verification over D found: ``converged`` only when the solve converged,
    every limit in force holds at every point tried and no rollout fell; otherwise a status naming what broke
    (the solver's status if it did not converge, then ``limits-violated: <limit> <value> at d=(...), step k`` and
    ``falls: k of p``, joined by "; "). ``solver_status`` keeps what the solver said when the status differs."""
    broke = [] if record["status"] == "converged" else [record["status"]]
    violated = found.violations()
    if violated:
        broke.append("limits-violated: " + ", ".join(
            f"{limit.label} {value_text(value)}{' N' if limit.name.endswith('force') else ''} (limit {limit.bound:g}) "
            f"at {scenario_text(d, found.ds.shape[1])}, step {step}" for limit, value, d, step in violated))
    if found.falls():
        broke.append(f"falls: {found.falls()} of {found.points_tried}")
    record["verified"] = not violated and not found.falls()
    if broke and broke != [record["status"]]:
        record["solver_status"] = record["status"]
    if broke:
        record["status"] = "; ".join(broke)


#: A robust plan whose nominal cost is more than this many times the nominal plan's says so, and how to ask for less.
COSTLY_NOMINAL = 2.0


def note_the_trade(records: dict) -> None:
    """Add to RH-DDP's message when its nominal cost is more than :data:`COSTLY_NOMINAL` times HS-DDP's: a robust
    plan may buy its worst case dearly at d = 0, and ``[solver.rh] nominal_weight`` trades some of it back."""
    rh, hs = records.get("rh-ddp"), records.get("hs-ddp")
    if rh is None or hs is None or not (hs["nominal_cost"] > 0 and math.isfinite(rh["nominal_cost"])):
        return
    ratio = rh["nominal_cost"] / hs["nominal_cost"]
    if ratio > COSTLY_NOMINAL:
        rh["message"] += (f"; its nominal cost is {ratio:.3g}x HS-DDP's (worst case {rh['worst_cost']:.4g} against "
                          f"{hs['worst_cost']:.4g}): [solver.rh] nominal_weight (in [0, 1), now "
                          f"{rh.get('nominal_weight', 0.0):g}) trades worst case for nominal cost")


#: A plan whose worst case is within this of the lower bound is as good as any policy can be (to the bound's
#: accuracy): "converged" whatever its line search did last.
AT_BOUND = 0.01
#: A plan whose worst case is more than this many times the bound is far from what a policy that knew the
#: disturbance could do: the report says so.
FAR_FROM_BOUND = 1.5


def lower_bound(config: PlanConfig, results: dict[str, SolveResult], records: dict) -> dict | None:
    """The per-vertex optima (:func:`rh_ddp.lower_bound.vertex_bounds`), warm-started from each method's result,
    and each method's verified worst case as a ratio to their maximum (``records[method]["bound_ratio"]``, added);
    None when the config turns it off (``[evaluation] lower_bound = false``).

    ``lower_bound_kind`` says whether the maximum is a bound ("bound": every vertex's optimum from a converged,
    feasible solve) or an "estimate" (some vertex has none; or a plan's verified worst case is below it, which a
    bound cannot be). Only a bound judges statuses (:func:`judge_against_bound`)."""
    if not config.lower_bound:
        return None
    vertices = len(config.problem.scenario_vertices())
    with phase("per-vertex bound", total=vertices, unit="vertices") as shown:
        found = vertex_bounds(config.problem, [results["rh-ddp"], results["hs-ddp"]], config.hs_options,
                              on_vertex=lambda cost: shown.advance(worst_cost=cost))
    bound = float(found.costs.max())
    kind, why = found.kind, ""
    if not found.is_bound:
        missing = [i for i, ok in enumerate(found.exact) if not ok]
        why = f"vertices {missing} have no converged, feasible solve"
    below = [m for m, r in records.items() if _verified_cost(r) < bound * (1.0 - BELOW_BOUND)]
    if below:
        kind, why = "estimate", (why + "; " if why else "") + f"{' and '.join(below)} verified below it"
    for record in records.values():
        judge_against_bound(record, bound, judge=kind == "bound")
    out = {"vertex_optimal_costs": found.costs.tolist(), "vertex_exact": found.exact.tolist(),
           "worst_case_lower_bound": bound, "lower_bound_kind": kind}
    if why:
        out["estimate_because"] = why
    return out


#: A plan's verified worst case below the bound by more than this fraction of it shows the "bound" is not one.
BELOW_BOUND = 1e-9


def _verified_cost(record: dict) -> float:
    return float(record.get("verified_worst", {}).get("cost", record["worst_cost"]))


def judge_against_bound(record: dict, bound: float, judge: bool = True) -> None:
    """Add ``bound_ratio`` (the verified worst case over the bound) to a method's record and, if ``judge`` (the
    bound is one), let it decide what the status means (:func:`lower_bound`): a solve whose only fault is that the
    solver did not report convergence, within :data:`AT_BOUND` of the bound, is "converged". Not one whose stored
    policy leaves a step constraint (a touchdown on the ground) above its tolerance (its record's violation, or the
    solver's constraints-violated): that is a fault of the plan, not of the solver's stopping rule."""
    cost = _verified_cost(record)
    ratio = float(cost / bound) if bound > 0 else float("nan")
    record["bound_ratio"] = ratio
    if not (judge and math.isfinite(ratio)):
        return
    feasible = not record.get("constraint_violation", 0.0) > ConstraintOptions.tol and \
        record["status"] != SolverStatus.CONSTRAINTS_VIOLATED.value
    only_the_solver = record.get("verified", True) and "solver_status" not in record and feasible
    if ratio <= 1.0 + AT_BOUND and record["status"] != "converged" and only_the_solver:
        record["solver_status"] = record["status"]
        record["status"] = "converged"
        record["message"] = (f"worst case within {100 * (ratio - 1):.2f} % of the lower bound, where no policy does "
                             f"better (the solver ended: {record['message']})")
    elif ratio > FAR_FROM_BOUND:
        record["message"] += (f"; worst case {ratio:.3g}x the lower bound: the feedback policy cannot absorb this "
                              f"disturbance (try a smaller disturbance set, more time after the impact, or a lighter "
                              f"control weight for stiffer feedback)")


def contact_force_use(problem, xs: np.ndarray, us: np.ndarray, friction: float) -> dict:
    """What the rollouts ask of the ground, over every rollout (g, n+1, nx) and every node with contacts:
    ``min_normal_force`` (N; negative: a contact pulls on the ground) and ``max_friction_ratio``, the largest
    |f_t| / (μ f_n) over the contacts that push (above 1: the contact would slide), the measures of
    :mod:`rh_ddp.closed_loop_limits` reduced over the rollouts. {} without contacts."""
    rollouts = Rollouts(problem, None, xs, us)
    if not rollouts.forces[1].any():
        return {}
    return {"min_normal_force": float(min_normal_force(rollouts)[0].min()),
            "max_friction_ratio": float(friction_ratio(friction)(rollouts)[0].max())}


def _max_torque_ratio(us: np.ndarray, bounds) -> float:
    """max |u_j| / limit_j over rollouts us (g, n, nu) (:func:`rh_ddp.closed_loop_limits.torque_ratio`)."""
    values, _ = torque_ratio(bounds)(Rollouts(None, None, None, np.asarray(us, dtype=float)))
    return float(values.max()) if values.size else 0.0


def plan(config_path, out_path, force: bool = False, html=None, verbose: bool = False, forces: bool = False,
         config: PlanConfig | None = None, sweep: dict | None = None) -> dict:
    """Solve the config at ``config_path`` with HS-DDP and RH-DDP, evaluate both over D, write the result file
    ``out_path``, beside it the figure of the gaits and of the cost over D (:mod:`rh_ddp.viz.plan_figure`,
    ``<stem>_gaits.png``; under the same overwrite rule), and the animation ``html`` if given (with the contact
    forces as arrows if ``forces``), and return the JSON-ready report. The result file holds the contact forces of the animated rollouts
    (:func:`animated_forces`) whenever the robot has contacts.

    Everything is validated before solving (the config, the robot, the output paths); a bad input raises an
    :class:`~rh_ddp.errors.RhDdpError` with one sentence and writes nothing. ``config``: the config already built
    (:func:`rh_ddp.config.parse_config`; a batch's sweep builds each value's), planned instead of the file at
    ``config_path``, which then only names it in the report; ``sweep`` ({"key", "value"}: what a batch's sweep
    changed in it) is said beside that name and stored in the report as ``problem.sweep``.
    """
    out = _check_output(out_path, force)  # the outputs first: they are cheap to check, the robot is not
    html_path = _check_html(html, out, force)
    figure_path = _check_output(plan_figure_path(out), force, what="figure")  # the gaits and the cost over D
    check_distinct({"the config": Path(config_path), "the result file": out, "the HTML file": html_path,
                    "the figure": figure_path})
    config = load_config(config_path) if config is None else config
    from .config import ConfigError
    from .config.terrain import terrain_of

    if terrain_of(config) is not None:  # the events layer plans it (rh_ddp.events.plan), never this fixed-step plan
        raise ConfigError(f"{config_path} declares [contacts] ground_offset: it is planned by the events layer "
                              f"(rh-ddp plan of that config alone, or rh_ddp.events.plan.plan_terrain_config), not "
                              f"as a fixed-step plan.")
    if forces and html_path is not None and not contact_frames(config.problem):
        raise ResultFileError(f"{config_path} plans a robot without contacts: there are no contact forces to draw "
                              f"(leave out --forces).")
    t0 = time.perf_counter()
    with computed("the plan's solves and their verification"):  # every input is checked by now
        results = solve_config(config, verbose)
        limits = limits_of(config)
        grid = config.problem.disturbance_set.grid(config.grid_points)
        verifications, refinement = verify_and_refine(config, results, limits, grid, verbose)
        with phase("grid evaluation"):
            ds, evals, records = evaluate_results(config, results, verifications, limits)
        records["rh-ddp"]["refinement"] = refinement
        bound = lower_bound(config, results, records)
    problem = config.problem
    D = problem.disturbance_set
    report = {
        "problem": {
            "config": str(config_path) + ("" if sweep is None else f" with {sweep['key']} = {sweep['value']!r}"),
            **({} if sweep is None else {"sweep": dict(sweep)}),
            "robot": config.robot_label,
            "nx": problem.nx, "ndx": problem.ndx, "nu": problem.nu,
            "horizon": problem.horizon,
            "reset_step": problem.reset_steps[0],
            "reset_steps": list(problem.reset_steps),
            "leaves": int(problem.scenario_vertices().shape[0]),  # every combination of the impacts' vertices
            "dt": config.dt,
            "x0": problem.x0.tolist(),
            "disturbance_lower": D.vertices.min(axis=0).tolist(),
            "disturbance_upper": D.vertices.max(axis=0).tolist(),
            "disturbance_vertices": D.vertices.tolist(),
            "grid_points": len(ds),
            "fall_rule": dict(config.fall_rule),
            "constraints": len(problem.constraints),
            **({"x0_box": problem.x0_box.describe(tangent_names(problem.state))} if problem.x0_box is not None
               else {}),
        },
        "results": records,
        **({"bound": bound} if bound is not None else {}),
        "grid": grid_record(ds, evals),
        "verification": {m: {"d": v.ds.tolist(), "costs": v.costs.tolist(),
                             **({"x0_delta": v.deltas.tolist()} if v.deltas is not None else {})}
                         for m, v in verifications.items()},
        "total_time_s": time.perf_counter() - t0,
        "out": str(out),
        "converged": all(r["status"] == "converged" for r in records.values()),
    }
    metadata = {
        "kind": RESULT_KIND,
        "rh_ddp_version": __version__,
        "methods": {"rh-ddp": "", "hs-ddp": HS_PREFIX},  # method -> prefix of its arrays in the file
        "config": {"text": config.text, "path": str(Path(config_path).resolve()), "dir": str(config.base_dir)},
        "report": report,
    }
    report["figures_skipped"] = {}
    record = animated_forces(problem, results)
    with StagedOutputs() as outputs:  # the result file and the animation are published together, or neither
        save_plan_results(out, results, metadata, force=force, outputs=outputs, contact_forces=record)

        def gait_figure():
            with phase("figure"):
                return write_plan_figure(figure_path, problem, results, ds, {m: e.costs for m, e in evals.items()},
                                         ground_height=config.ground_height, title=str(config_path), force=force,
                                         outputs=outputs)

        drawn, report["figures_skipped"] = draw_each({"figure": gait_figure})
        if drawn:
            report["figure"] = str(drawn["figure"])
        if html_path is not None:
            from .viz import meshcat as viz

            def animation():
                with phase("animation"):
                    name, vis = _animation(config, problem, results, record if forces else None)
                    return viz.write_html(html_path, vis, title=f"rh-ddp plan: {name}", force=force, outputs=outputs)

            drawn, skipped = draw_each({"animation": animation})
            report["figures_skipped"].update(skipped)
            if drawn:
                report["html"] = str(drawn["animation"])
    return report


# -- show ----------------------------------------------------------------------------------------------------------
def show(result_path, html=None, live: bool = False, force: bool = False, forces: bool = False,
         simulation=None) -> dict:
    """Animate a result written by :func:`plan`: rebuild the problem from the stored config, roll both stored
    policies out in closed loop under d = 0 and every vertex of D, and draw them with :mod:`rh_ddp.viz.meshcat`.

    ``html``: write the self-contained animation there (an existing file is kept unless ``force``, as for every
    file rh-ddp writes). ``live``: serve it on 127.0.0.1 until Ctrl-C (blocks; prints the URL on stderr).
    ``forces``: draw the contact forces the file holds as arrows (ResultFileError if it holds none).
    ``simulation``: a file of ``rh-ddp simulate --out``, whose MuJoCo rollouts are drawn beside the plan's
    (:mod:`rh_ddp.sim.animation`; not with ``forces``). Returns a JSON-ready report (with ``"html"`` when written).
    """
    result_path = Path(result_path)
    html_path = _check_html(html, result_path, force)
    results, metadata = load_plan_results(result_path)
    config = stored_config(metadata, result_path)
    problem = config.problem
    # the file's arrays are consistent with each other (rh_ddp.io checked); here: with the problem built now
    for method, result in results.items():
        check_matches_problem(result_path, method, HS_PREFIX if method == "hs-ddp" else "", result, problem)
    record = _stored_forces(result_path, problem) if forces else None
    from .viz import meshcat as viz

    if simulation is not None:
        from .sim.animation import animate_simulation, load_simulation

        if forces:
            raise ResultFileError("the contact forces are drawn on the plan's own animation: give --forces or "
                                  "--simulation, not both.")
        name, vis = animate_simulation(config, problem, results, load_simulation(simulation, problem, results))
    else:
        name, vis = _animation(config, problem, results, record)
    D = problem.disturbance_set
    report = {
        "result": str(result_path),
        "robot": config.robot_label,
        "config": metadata.get("config", {}).get("path"),
        "cases": [viz.case_label(np.zeros(D.nd))] + [viz.case_label(d) for d in D.vertices if np.any(d)],
        "vertex_costs": {m: r.vertex_costs.tolist() for m, r in results.items()},
    }
    if html_path is not None:
        report["html"] = str(viz.write_html(html_path, vis, title=f"rh-ddp show: {name}", force=force))
    if live:
        viz.serve(vis)
    return report


def _animation(config: PlanConfig, problem, results, contact_forces):
    """(the robot's name, the visualizer) of the animation plan and show draw: on the config's resolved ground
    height, titled with the robot's name (:func:`rh_ddp.viz.meshcat.robot_name`)."""
    from .viz import meshcat as viz

    robot = config.visual()
    name = viz.robot_name(config.robot_label, robot)
    return name, viz.animate_results(problem, results, robot=robot, dt=config.dt, ground_height=config.ground_height,
                                     title=f"{name}: closed loop under each impact disturbance d",
                                     contact_forces=contact_forces)


def _stored_forces(result_path: Path, problem) -> ContactForceRecord:
    """The contact forces of a plan result file (:func:`rh_ddp.io.load_contact_forces` checked the file), checked
    against the problem its stored config builds now: the same contact frames and the same animated cases."""
    record = load_contact_forces(result_path)
    if record is None:
        raise ResultFileError(f"{result_path} holds no contact forces (its robot has no contacts, or it was "
                              f"written before result files held them): show it without --forces.")
    frames = contact_frames(problem)
    if record.frames != frames:
        raise ResultFileError(f"{result_path}: member metadata_json stores contact forces of the frames "
                              f"{record.frames}, but the problem its stored config builds now has contacts at {frames}.")
    cases = animated_disturbances(problem)
    if record.cases.shape != cases.shape or not np.allclose(record.cases, cases, rtol=0, atol=1e-12):
        raise ResultFileError(f"{result_path}: member metadata_json stores contact forces of {len(record.cases)} "
                              f"cases that are not the {len(cases)} cases (d = 0 and the vertices of D) the problem its "
                              f"stored config builds now animates.")
    return record
