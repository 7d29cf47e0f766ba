"""A config's sections, read (:mod:`rh_ddp.config.sections`), checked against the robot model and built by
:func:`rh_ddp.legged.legged_problem` into the robust and the nominal problem, the solver options, the warm start
and the fall rule.

Order: the sections are read (types and ranges), the robot is loaded, every name and length that depends on it is
checked, then the memory the solves and the grid evaluation need (:mod:`rh_ddp.resources`), and only then is
anything built or rolled out (the lift, the touchdown reference, the problem); what those computations give must
be finite, or the refusal names the keys it came from. The checks against the model live in
:mod:`~rh_ddp.config.model_checks`, ``[limits]`` resolved in :mod:`~rh_ddp.config.limits`, and the refusals before
anything is built (memory, costs at x0) in :mod:`~rh_ddp.config.preflight`.
"""

from __future__ import annotations

import contextlib
import importlib.resources
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pinocchio as pin

from .. import resources
from ..legged import (BAUMGARTE_OMEGA, CONTACT_ROWS, ContactDynamics, ContactForceLimits, Impact,
                      VelocityDisturbance, actuation_matrix, fall_rule, frame_positions, has_free_flyer,
                      legged_gait_problem, lift_to_touchdown, load_example_robot, load_robot, pd_warm_start,
                      raise_frames, static_torques, with_contact_force_limits, zero_torque_motion)
from ..errors import DisturbanceSetError, ModelLoadError
from ..problem import DisturbanceSet, HybridProblem
from ..solver import SolverOptions
from .limits import read_limits
from .model_checks import actuated_joints, check_length, checked_configuration, configuration, frame_of, relabelling
from .preflight import check_costs_at_x0, check_fits
from .solver_options import read_options
from .terrain import read_terrain
from .sections import (DEFAULT_REFINE_ROUNDS, ContactsSection, CostsSection, DisturbanceSection, EvaluationSection,
                       FallSection, InitialStateSection, RobotSection, SolverSection, TimingSection, read_impacts)
from .values import (DEFAULT_GRID, GROUND_TOL, MAX_DISTANCE, MAX_SPEED, WHY_SPEED, Table, as_number, as_numbers,
                     int_text, keys_text, weight_diagonal, weight_matrix)

_FLOATING_BLOCKS = ("base_position", "base_orientation", "joints", "base_linear_velocity", "base_angular_velocity",
                    "joint_velocities")
_FIXED_BLOCKS = ("joints", "joint_velocities")
#: [evaluation] grid's default with several impacts: 3 points per axis (each box's corners and centre), 3^nd
#: rollouts that hold every combination of the impacts' vertices (11 per axis would be 11^nd).
SEVERAL_IMPACTS_GRID = 3


@dataclass
class PlanConfig:
    """A validated config, built: what :func:`rh_ddp.plan.plan` solves and :func:`rh_ddp.plan.show` animates."""

    source: str                     # the config file (as given), for messages
    text: str                       # the TOML text, stored in result files so that they reproduce the run
    base_dir: Path                  # relative paths in the config are relative to this folder
    robot_label: str                # e.g. "example-robot-data:solo12", "two_link_walker (paper)"
    problem: HybridProblem          # the robust problem, D = the box
    nominal_problem: HybridProblem  # HS-DDP's, D = {0}
    dt: float
    hs_options: SolverOptions
    rh_options: SolverOptions
    rh_warm_start: str              # "result" or "controls"
    grid_points: int
    warm_start: Callable[[HybridProblem], np.ndarray | None]
    visual: Callable[[], object]    # the robot to draw (rh_ddp.viz.meshcat accepts it)
    falls: Callable[[np.ndarray], np.ndarray] | None = None
    fall_rule: dict = field(default_factory=dict)
    lower_bound: bool = True        # [evaluation] lower_bound: compute the per-vertex optima (rh_ddp.lower_bound)
    refine_rounds: int = DEFAULT_REFINE_ROUNDS  # [evaluation] refine_rounds: the most refinement rounds (plan)
    friction: float = 0.7           # [limits] friction: μ of the friction cones the report measures the plans against
    # With [limits] contact_forces: the nominal problem without the contact-force limits, which HS-DDP solves first
    # from the warm start (rh_ddp.plan.solve_config); None otherwise
    force_free_nominal: HybridProblem | None = None
    # [limits]: each limit by name -> {"value": the number(s) held, or None when off or unknown, "source": where it
    # came from, or why it is not in force}, in the report's order (torque, joint_speed, contact_forces,
    # max_touchdown_speed)
    limits_in_force: dict = field(default_factory=dict)
    joint_speed_limits: np.ndarray | None = None   # (nv,) per velocity coordinate, inf where none; None: off
    max_touchdown_speed: float | None = None       # m/s, the feet in contact after each impact; None: off
    feedback: str = "auto"          # [solver] feedback (rh_ddp.plan.executable)
    nominal_tie_break: bool = True  # [solver] nominal_tie_break (rh_ddp.plan.solve_config)
    ground_height: float = 0.0      # [contacts] ground_height resolved ("feet": the lowest contact frame's z)
    # [limits] contact_forces: the friction cone and least normal force every mode with contacts holds; None: off
    contact_force_limits: ContactForceLimits | None = None


def shipped_urdf(name: str) -> Path | None:
    """The URDF of a robot shipped with rh-ddp (``rh_ddp/urdf/<name>.urdf``), or None."""
    path = Path(str(importlib.resources.files("rh_ddp.urdf") / f"{name}.urdf"))
    return path if path.is_file() else None


@contextlib.contextmanager
def _quiet_native_stderr():
    """Silence what native code (urdfdom) writes to file descriptor 2 meanwhile: a bad URDF must give one line."""
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to silence
        yield
        return
    try:
        with open(os.devnull, "wb") as devnull:
            os.dup2(devnull.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def build(doc: dict, text: str, base_dir: Path, source: str, label: str | None = None,
          implied: frozenset = frozenset(), fixed: frozenset = frozenset()) -> PlanConfig:
    """Read the sections of ``doc``, check them against the robot and build the plan. ``label``: the robot's name
    in reports (default: from [robot]); ``implied``: (section, key) pairs that were not in the file but filled in
    for it (a builtin's defaults: their messages say so); ``fixed``: (section, key) pairs the file may not change
    (a refusal does not suggest them). The sections are read in the order their checks need: the robot first."""
    robot = _robot(doc, source, base_dir, label)
    contacts = _contacts(doc, source, robot)
    timing, timing_t = TimingSection.read(doc, source)
    _check_stabilisation(contacts, timing)
    schedule = _schedule(doc, source, robot, contacts, timing, timing_t)
    read_terrain(doc, source)  # [contacts] ground_offset: the combinations the events layer plans
    evaluation, _ = EvaluationSection.read(doc, source)
    grid = evaluation.grid if evaluation.grid is not None else \
        (DEFAULT_GRID if len(schedule) == 1 else SEVERAL_IMPACTS_GRID)
    nq, nv, nu = robot.model.nq, robot.model.nv, robot.nu
    nd = sum(imp.disturbance.nd for imp in schedule)
    check_fits(source, resources.PlanSize(timing.horizon, nq + nv, 2 * nv, nu, nd, 2 ** nd, grid), timing_t, doc,
                implied, dt_adjustable=("timing", "dt") not in fixed, several=len(schedule) > 1)
    for imp in schedule:  # DisturbanceSetError without 0, before anything is built
        try:
            DisturbanceSet.box(imp.disturbance.lower, imp.disturbance.upper)
        except DisturbanceSetError as exc:  # parse_config prefixes the file
            raise DisturbanceSetError(f"[{imp.disturbance_table.name}] lower and upper: {exc}") from None

    modes = dict(dt=timing.dt, actuation=robot.actuated, baumgarte_omega=contacts.omega, contact_type=contacts.type,
                 integrator=timing.integrator)
    x0, x0_keys, ground = _initial_state(doc, source, robot, contacts, schedule, timing, timing_t, modes)
    costs = _costs(doc, source, robot, contacts, schedule, timing, timing_t, x0, x0_keys, modes)
    fall, falls = _fall(doc, source, robot, x0, ground)
    solver, warm_start = _solver(doc, source, robot, timing, costs)
    problem = legged_gait_problem(
        robot.rm, contacts.section.before, [imp.model(contacts) for imp in schedule], x0=x0,
        horizon=timing.horizon, dt=timing.dt, robust=True, projection=contacts.section.projection,
        ground_height=ground, baumgarte_omega=contacts.omega, actuation=robot.actuated, contact_type=contacts.type,
        integrator=timing.integrator, level_soles=contacts.section.level_soles, **costs.problem_terms)
    check_costs_at_x0(problem, source, x0_keys, costs.table)
    resolved = read_limits(doc, source, robot, contacts, x0)
    limits = resolved.section
    problem = problem.with_control_bounds(resolved.bounds)
    touchdown = None if limits.max_touchdown_speed is False else float(limits.max_touchdown_speed)
    from ..pre_impact_cost import with_pre_impact_cost
    from ..speed_limits import with_speed_limits  # (the dynamics are loaded by now)

    problem = with_speed_limits(with_pre_impact_cost(problem, costs.pre_impact_weight), resolved.joint_speeds,
                                touchdown)
    force_free_nominal, nominal_problem, held = None, problem.nominal(), None
    if limits.contact_forces:  # the same problem, each mode with contacts holding its forces' limits
        held = ContactForceLimits(limits.friction, limits.min_normal_force)
        # HS-DDP plans d = 0 alone: its limits need room and gains that know them to survive the disturbance,
        # which the barrier gives (rh_ddp.legged.ContactForceBarrier); RH-DDP plans every vertex's rollout: the penalty
        force_free_nominal = nominal_problem
        nominal_problem = with_contact_force_limits(nominal_problem, held, barrier=True)
        problem = with_contact_force_limits(problem, held)
    problem = problem.with_x0_box(_initial_state_box(doc, source, robot, problem, solver.rh))
    rh_options = read_options(solver.rh, problem, source, doc)  # without the options its solver does not read
    return PlanConfig(
        source=source, text=text, base_dir=base_dir, robot_label=robot.label, problem=problem,
        nominal_problem=nominal_problem, dt=timing.dt, hs_options=solver.hs, rh_options=rh_options,
        rh_warm_start=solver.rh_warm_start, grid_points=grid, warm_start=warm_start,
        visual=_visual(robot, contacts.section.relabel), falls=falls, fall_rule=fall.rule(),
        lower_bound=evaluation.lower_bound, refine_rounds=evaluation.refine_rounds, friction=limits.friction,
        force_free_nominal=force_free_nominal, limits_in_force=resolved.in_force,
        joint_speed_limits=resolved.joint_speeds, max_touchdown_speed=touchdown, feedback=solver.feedback,
        nominal_tie_break=solver.nominal_tie_break, ground_height=ground, contact_force_limits=held)


def _initial_state_box(doc: dict, source: str, robot: "_Robot", problem: HybridProblem, rh_options):
    """[initial_state] uncertainty as an :class:`rh_ddp.initial_state_box.InitialStateBox` over x0's tangent
    components (None when absent): each named block (those of [costs] state_weights) a half-width w (±w; a number, or
    one per component) or {lower = [...], upper = [...]} (lower ≤ 0 ≤ upper), every other component certain."""
    init, table = InitialStateSection.read(doc, source)
    if init.uncertainty is None:
        return None
    where = table.where("uncertainty")
    nv = robot.model.nv
    floating = robot.floating_base
    blocks = (dict(zip(_FLOATING_BLOCKS, (3, 3, nv - 6, 3, 3, nv - 6))) if floating
              else dict(zip(_FIXED_BLOCKS, (nv, nv))))
    lower, upper = np.zeros(problem.ndx), np.zeros(problem.ndx)
    offsets = dict(zip(blocks, np.cumsum([0] + list(blocks.values()))[:-1]))
    for name, value in init.uncertainty.items():
        if name not in blocks:
            table.fail(f"unknown block {name!r} in {where}; known blocks: {', '.join(blocks)}")
        width, at = blocks[name], slice(offsets[name], offsets[name] + blocks[name])
        if isinstance(value, dict):
            unknown = [k for k in value if k not in ("lower", "upper")]
            if unknown or set(value) != {"lower", "upper"}:
                table.fail(f"{where}.{name} as a table needs exactly lower and upper, got "
                           f"{', '.join(value) or 'an empty table'}")
            lo = _box_side(value["lower"], width, f"{where}.{name}.lower", table)
            hi = _box_side(value["upper"], width, f"{where}.{name}.upper", table)
            if np.any(lo > 0) or np.any(hi < 0):
                table.fail(f"{where}.{name} must contain 0 (x0 itself): lower <= 0 <= upper, got lower "
                           f"{lo.tolist()}, upper {hi.tolist()}")
        else:
            hi = _box_side(value, width, f"{where}.{name}", table)
            if np.any(hi < 0):
                table.fail(f"{where}.{name} is a half-width and must be non-negative, got {hi.tolist()}")
            lo = -hi
        lower[at], upper[at] = lo, hi
    if rh_options.robust_model == "lse":
        table.fail(f"{where} needs the epigraph form: [solver.rh] robust_model = \"lse\" joins the vertices' value "
                   f"functions at a reset, and an x0 error is observed at none; drop one of them")
    if rh_options.scenarios == "active":
        table.fail(f"{where} is not taken by [solver.rh] scenarios = \"active\" (a reduced scenario tree) yet; drop "
                   f"one of them")
    from ..initial_state_box import MAX_UNCERTAIN, InitialStateBox

    uncertain = int(np.count_nonzero(upper > lower))
    if uncertain > MAX_UNCERTAIN:
        table.fail(f"{where} makes {uncertain} components uncertain, at most {MAX_UNCERTAIN} are supported (the robust "
                   f"solve rolls every leaf out from each of the box's 2^k vertices)")
    return InitialStateBox(lower, upper)


def _box_side(value, width: int, where: str, table: Table) -> np.ndarray:
    """One side of a block of the initial-state box: a number (every component) or ``width`` numbers, each at most
    MAX_DISTANCE / MAX_SPEED in size (the bounds the config puts on any state value)."""
    if isinstance(value, list):
        out = np.array(as_numbers(value, where, table, width, " (the block's size)"))
    else:
        out = np.full(width, as_number(value, where, table))
    bound = max(MAX_SPEED, MAX_DISTANCE)
    if np.any(np.abs(out) > bound):
        table.fail(f"{where} must be within ±{bound:g}, got {out.tolist()}")
    return out


# -- the steps -----------------------------------------------------------------------------------------------------
@dataclass
class _Robot:
    """[robot], loaded: the model and where it came from (for the animation), its actuation and label."""

    section: RobotSection
    table: Table
    rm: object                      # rh_ddp.legged.RobotModel
    urdf_path: Path | None          # None: an example-robot-data robot
    package_dirs: list | None
    floating_base: bool
    label: str
    actuated: list | None
    nu: int

    @property
    def model(self):
        return self.rm.model


def _robot(doc: dict, source: str, base_dir: Path, label: str | None) -> _Robot:
    robot, table = RobotSection.read(doc, source)
    urdf_path, package_dirs, floating_base = None, None, True
    if robot.urdf is not None:
        urdf_path = Path(robot.urdf) if Path(robot.urdf).is_absolute() else base_dir / robot.urdf
        package_dirs = [str(Path(p) if Path(p).is_absolute() else base_dir / p) for p in robot.package_dirs] or None
        floating_base = robot.floating_base
        label = label or str(robot.urdf)
    elif shipped_urdf(robot.name) is not None:  # a robot shipped with rh-ddp comes as its URDF is: no free-flyer
        urdf_path, floating_base = shipped_urdf(robot.name), False
        label = label or robot.name
    else:
        label = label or f"example-robot-data:{robot.name}"
    try:  # the model's error (a missing or unparsable URDF, an unknown robot), naming the key
        if urdf_path is not None:
            # a path with no separator and no .urdf suffix would be taken for a robot name: keep it a path
            with _quiet_native_stderr():  # urdfdom prints its parse errors itself; ours is the one-line message
                rm = load_robot(str(urdf_path.resolve()) if urdf_path.exists() else str(urdf_path),
                                floating_base=floating_base)
        else:
            rm = load_robot(robot.name)
        if urdf_path is not None:  # its meshes inside the robot's folders, though only an animation opens them
            from ..viz.mesh_files import mesh_files

            mesh_files(urdf_path, package_dirs, require_files=False)
    except ModelLoadError as exc:
        raise ModelLoadError(f"{table.where('urdf' if table.has('urdf') else 'name')}: {exc}") from None
    actuated = actuated_joints(robot, table, rm.model)
    nu = actuation_matrix(rm.model, actuated).shape[1]
    if nu == 0:
        table.fail("the robot has no actuated joint")
    return _Robot(robot, table, rm, urdf_path, package_dirs, floating_base, label, actuated, nu)


@dataclass
class _Contacts:
    """[contacts], checked against the model: its type, the relabelling (one impact only) and the stabilisation."""

    section: ContactsSection
    table: Table
    type: str
    relabel: object                 # rh_ddp.legged.Relabelling or None
    relabelled_after: list | None   # with a relabelling: the frames of [contacts] after, named as after it
    omega: float


#: [contacts] keys that describe the one impact of a config without [[impacts]] (each [[impacts]] entry has its own).
_ONE_IMPACT_KEYS = ("after", "impact", "touchdown_constraint", "relabel", "relabel_frames")


def _contacts(doc: dict, source: str, robot: _Robot) -> _Contacts:
    contacts, table = ContactsSection.read(doc, source)
    model = robot.model
    if "impacts" in doc:
        given = [k for k in _ONE_IMPACT_KEYS if table.has(k)]
        if given:
            table.fail(f"[contacts] {given[0]} describes the one impact of a config without [[impacts]]; with "
                       f"[[impacts]] each impact gives its own frames, after and touchdown_constraint (and a "
                       f"relabelling applies to one impact only)")
    else:
        for k in ("after", "impact"):
            if getattr(contacts, k) is None:
                table.fail(f"[contacts] {k} is required (or describe the contact schedule as [[impacts]])")
    for key in ("before", "after", "impact"):
        for frame in getattr(contacts, key) or ():
            frame_of(table, key, frame, model)
    if contacts.impact is not None:
        missing = [f for f in contacts.impact if f not in contacts.after]
        if missing:
            table.fail(f"[contacts] impact frame {missing[0]!r} must also be in [contacts] after")
        if not contacts.impact:
            table.fail("[contacts] impact must name at least one frame")
    contact_type = table.string("type", "3d", choices=tuple(CONTACT_ROWS))
    relabel, relabelled_after = relabelling(contacts, table, model)
    omega = BAUMGARTE_OMEGA if contacts.baumgarte_omega is None else contacts.baumgarte_omega
    return _Contacts(contacts, table, contact_type, relabel, relabelled_after, omega)


@dataclass
class _Impact:
    """One impact of the contact schedule, read and checked against the model: an ``[[impacts]]`` entry, or the
    one impact of [contacts] after and impact, [timing] reset_step and [disturbance]. The tables and keys name
    where each value came from, for messages."""

    step: int
    step_key: tuple                 # (Table, key) of the step
    frames: tuple                   # touching down
    frames_key: tuple               # (Table, key) of the frames
    after: tuple                    # in contact after the impact (named as before a relabelling)
    after_key: tuple
    after_labels: list              # named as after a relabelling
    disturbance: DisturbanceSection
    disturbance_table: Table
    touchdown_constraint: bool | None = None
    swing_height: float | None = None

    def where(self, part: str) -> str:
        """``[contacts] impact`` / ``[impacts[1]] frames`` ...: where ``part`` ("step", "frames", "after") is."""
        table, k = getattr(self, f"{part}_key")
        return table.where(k)

    def model(self, contacts: _Contacts):
        """The :class:`rh_ddp.legged.Impact` it describes."""
        d = self.disturbance
        return Impact(
            self.step, self.frames, self.after,
            VelocityDisturbance([list(c) for c in d.coordinates], d.kind_list(), d.nominal), d.lower, d.upper,
            touchdown_constraint=self.touchdown_constraint, swing_height=self.swing_height,
            relabel=contacts.relabel,
            after_relabel=None if contacts.relabelled_after is None else tuple(contacts.relabelled_after))


def _schedule(doc: dict, source: str, robot: _Robot, contacts: _Contacts, timing: TimingSection,
              timing_t: Table) -> list[_Impact]:
    """The impacts in time order: the ``[[impacts]]`` entries, or the one impact of [contacts], [timing] reset_step
    and [disturbance]; each disturbance checked against the model and its contacts (:func:`_check_disturbance`)."""
    entries = read_impacts(doc, source)
    model = robot.model
    if entries is None:
        if timing.reset_step is None:
            timing_t.fail("[timing] reset_step is required (or describe the contact schedule as [[impacts]])")
        section = contacts.section
        dist, dist_t = DisturbanceSection.read(doc, source)
        impact = _Impact(timing.reset_step, (timing_t, "reset_step"), section.impact, (contacts.table, "impact"),
                         section.after, (contacts.table, "after"), contacts.relabelled_after or list(section.after),
                         dist, dist_t, touchdown_constraint=section.touchdown_constraint)
        _check_disturbance(impact, robot, contacts)
        return [impact]
    if timing.reset_step is not None:
        timing_t.fail("[timing] reset_step is the step of a config's one impact; with [[impacts]] each impact gives "
                      "its own step")
    shared = None
    if "disturbance" in doc:
        shared = DisturbanceSection.read(doc, source)
    schedule = []
    for entry, table in entries:
        for k in ("frames", "after"):
            for frame in getattr(entry, k):
                frame_of(table, k, frame, model)
        if entry.step >= timing.horizon:
            table.fail(f"{table.where('step')} must be smaller than [timing] horizon = {int_text(timing.horizon)}, "
                       f"got {int_text(entry.step)}")
        if entry.disturbance is not None:
            dist, dist_t = entry.disturbance
        elif shared is not None:
            dist, dist_t = shared
        else:
            table.fail(f"[{table.name}] has no disturbance table and the config no [disturbance] section: give the "
                       f"impact's d as [{table.name}.disturbance] (or one [disturbance] for every impact)")
        impact = _Impact(entry.step, (table, "step"), entry.frames, (table, "frames"), entry.after, (table, "after"),
                         list(entry.after), dist, dist_t, touchdown_constraint=entry.touchdown_constraint,
                         swing_height=entry.swing_height)
        _check_disturbance(impact, robot, contacts)
        schedule.append(impact)
    return schedule


def _check_stabilisation(contacts: _Contacts, timing: TimingSection) -> None:
    """baumgarte_omega·dt below 1: the explicit Euler step multiplies a contact's velocity error by 1 − 2 ω_b Δt."""
    omega, dt = contacts.omega, timing.dt
    if omega * dt >= 1.0:
        contacts.table.fail(f"[contacts] baumgarte_omega = {omega:g} rad/s with [timing] dt = {dt:g} s gives "
                            f"baumgarte_omega·dt = {omega * dt:.3g}, but the explicit Euler step of the contacts' "
                            f"stabilisation needs it below 1 (it multiplies a contact's velocity error by "
                            f"1 − 2·ω_b·dt = {1 - 2 * omega * dt:.3g}); use dt below {1 / omega:.3g} s or "
                            f"baumgarte_omega below {1 / dt:.3g} rad/s")


def _check_disturbance(impact: _Impact, robot: _Robot, contacts: _Contacts) -> None:
    """An impact's disturbance: its velocity indices against nv and, with the "keep" projection, against the rows
    the contacts after the impact hold."""
    dist, table = impact.disturbance, impact.disturbance_table
    nv = robot.model.nv
    for j, entry in enumerate(dist.coordinates):
        bad = [i for i in entry if not 0 <= i < nv]
        if bad:
            table.fail(f"{table.where(f'coordinates[{j}]')} has index {int_text(bad[0])} outside the velocity's "
                       f"0..{nv - 1}")
    kept = sum(len(entry) for entry in dist.coordinates)
    after = impact.after
    contact_rows = CONTACT_ROWS[contacts.type] * len(after)
    if contacts.section.projection == "keep" and contact_rows <= nv < contact_rows + kept:
        table.fail(f"{table.where('coordinates')} keeps {kept} velocity coordinates through the impact and the "
                   f"{len(after)} contacts of {impact.where('after')} hold {contact_rows} velocity rows: together "
                   f"more than nv = {nv}, so [contacts] projection = 'keep' has no solution; disturb fewer "
                   f"coordinates or use projection = 'energy'")


def _initial_state(doc: dict, source: str, robot: _Robot, contacts: _Contacts, schedule: list[_Impact],
                   timing: TimingSection, timing_t: Table, modes: dict) -> tuple[np.ndarray, list, float]:
    """(x0, the keys it is built from, for messages, the ground's z): [initial_state] x0, or its parts (and the
    lift); the ground from [contacts] ground_height ("feet": from the configuration before the lift, which needs
    the ground), checked against the contact frames at x0 (:func:`_check_ground`)."""
    init, table = InitialStateSection.read(doc, source)
    model, nq, nv = robot.model, robot.model.nq, robot.model.nv
    x0_keys = [(table, "x0"), (table, "configuration"), (table, "velocity"), (table, "base_offset")]
    if init.x0 is not None:
        check_length(table, "x0", init.x0, nq + nv, f" (nq + nv = {nq} + {nv})")
        x0 = np.array(init.x0)
        checked_configuration(x0[:nq], "[initial_state] x0", table, model)
        fast = np.flatnonzero(np.abs(x0[nq:]) > MAX_SPEED)
        if fast.size:
            table.fail(f"[initial_state] x0[{nq + fast[0]}] (velocity coordinate {fast[0]}) must be within "
                       f"±{MAX_SPEED:g} {WHY_SPEED}, got {x0[nq + fast[0]]:g}")
        ground = _ground_height(contacts, schedule, x0[:nq], model)
        _check_ground(contacts, schedule, x0[:nq], ground, model)
        return x0, x0_keys, ground
    if init.velocity is not None:
        check_length(table, "velocity", init.velocity, nv, f" (nv = {nv})")
    q0 = configuration(table, "configuration", robot.rm).copy()
    v0 = np.zeros(nv) if init.velocity is None else init.velocity
    floating = has_free_flyer(model)
    if (init.base_offset is not None or init.lift_to_touchdown) and not floating:
        table.fail("[initial_state] base_offset and lift_to_touchdown need a floating base")
    if init.base_offset is not None:
        q0[:3] += init.base_offset
        checked_configuration(q0, "[initial_state] configuration + base_offset", table, model)
    ground = _ground_height(contacts, schedule, q0, model)
    if init.swing_clearance is not None:
        q0 = _swing_lifted(q0, ground, init.swing_clearance, table, robot, contacts, schedule[0])
    x0 = np.concatenate([q0, v0])
    if init.lift_to_touchdown:
        x0 = _lifted(x0, ground, table, robot, contacts, schedule[0], timing, timing_t, x0_keys, modes)
    _check_ground(contacts, schedule, x0[:nq], ground, model)
    return x0, x0_keys, ground


def _lifted(x0: np.ndarray, ground: float, table: Table, robot: _Robot, contacts: _Contacts, first: _Impact,
            timing: TimingSection, timing_t: Table, x0_keys: list, modes: dict) -> np.ndarray:
    """x0 raised by [initial_state] lift_to_touchdown so that the zero-torque flight lands the first impact's frames
    at the ground at its x_m."""
    model, nq = robot.model, robot.model.nq
    if contacts.section.before:
        table.fail("[initial_state] lift_to_touchdown needs a free flight before the impact ([contacts] before = [])")
    m = first.step
    x0, failed = lift_to_touchdown(model, x0, first.frames, m, ground, **modes)
    if failed is not None:
        keys = keys_text([(timing_t, "dt"), first.step_key] + x0_keys) or "the model"
        table.fail(f"the zero-torque flight of [initial_state] lift_to_touchdown becomes non-finite at step {failed} "
                   f"of {m}: check {keys}")
    checked_configuration(x0[:nq], f"the configuration [initial_state] lift_to_touchdown lifts to (a free flight of "
                                    f"{first.where('step')} = {m} steps of dt = {timing.dt:g} s down to [contacts] "
                                    f"ground_height = {ground:g})", table, model)
    return x0


def _swing_lifted(q0: np.ndarray, ground: float, clearance: float, table: Table, robot: _Robot,
                  contacts: _Contacts, first: _Impact) -> np.ndarray:
    """q0 with the swing frames (those of the first impact's frames not in [contacts] before) raised to
    ``clearance`` above the ground by [initial_state] swing_clearance: inverse kinematics on the joints that move
    them and not the stance (:func:`rh_ddp.legged.raise_frames`), the base and the stance frames where they were."""
    before = contacts.section.before
    swing = [f for f in first.frames if f not in before]
    if not swing:
        table.fail(f"[initial_state] swing_clearance lifts the frames of {first.where('frames')} that are not in "
                   f"[contacts] before, and there are none")
    q, why = raise_frames(robot.model, q0, swing, before, ground + clearance, contact_type=contacts.type)
    if why is not None:
        table.fail(f"[initial_state] swing_clearance = {clearance:g} m cannot be reached from the configuration: {why}")
    return checked_configuration(q, "the configuration [initial_state] swing_clearance lifts the swing frames to",
                                  table, robot.model)


def _ground_height(contacts: _Contacts, schedule: list[_Impact], q: np.ndarray, model) -> float:
    """[contacts] ground_height's z: the number, or for "feet" the lowest contact frame (before, and each impact's
    after and frames) at the configuration q."""
    section = contacts.section
    if section.ground_height != "feet":
        return section.ground_height
    return float(frame_positions(model, q, _contact_frames(contacts, schedule))[:, 2].min())


def _contact_frames(contacts: _Contacts, schedule: list[_Impact]) -> list[str]:
    """Every frame the plan holds in contact: [contacts] before, and each impact's after and frames."""
    before = contacts.section.before
    return list(dict.fromkeys(before + tuple(f for imp in schedule for f in imp.after + imp.frames)))


def _check_ground(contacts: _Contacts, schedule: list[_Impact], q0: np.ndarray, ground: float, model) -> None:
    """At x0's configuration q0 a frame of [contacts] before stands on the ground and no frame of an impact starts
    inside it, within :data:`GROUND_TOL`: a ground height of the wrong robot or posture is refused here, not solved
    as a robot anchored in the air or striking from inside the ground."""
    section, table = contacts.section, contacts.table
    feet = section.ground_height == "feet"
    given = f"[contacts] ground_height = {ground:.4g} m" + (" (the lowest contact frame, 'feet')" if feet else "")
    hint = "" if feet else ": give the ground's z, or ground_height = 'feet' to take it from the contact frames"

    def heights(frames) -> str:
        return ", ".join(f"{f!r} at z = {z:.4g} m" for f, z in frames)

    before = zip(section.before, frame_positions(model, q0, section.before)[:, 2]) if section.before else ()
    off = [(f, z) for f, z in before if abs(z - ground) > GROUND_TOL]
    if off:
        table.fail(f"{given} is not where the frames of [contacts] before stand at x0 ({heights(off)}; they must be "
                   f"within {GROUND_TOL:g} m of the ground){hint}")
    for imp in schedule:
        impact = zip(imp.frames, frame_positions(model, q0, imp.frames)[:, 2])
        inside = [(f, z) for f, z in impact if z < ground - GROUND_TOL]
        if inside:
            table.fail(f"{given} puts frames of {imp.where('frames')} inside the ground at x0 ({heights(inside)}, "
                       f"more than {GROUND_TOL:g} m below it){hint}")


#: ``[costs] control_weights = "mass"`` (the default): R = this × (2.5 kg / M)² on every actuated joint, M the
#: robot's total mass. The torques a robot needs grow with its weight, so a fixed R lets the torque term dominate a
#: heavy robot's cost (ANYmal, HyQ) or vanish on a light one; scaled by M⁻², R·u² stays the same share of the cost,
#: and at Solo12's 2.5 kg it is the 1e-2 its example was tuned with (docs/config.md, "Choosing weights").
MASS_SCALED_CONTROL_WEIGHT = 1e-2
REFERENCE_MASS = 2.5  # kg, Solo12


def control_weight_for_mass(model) -> float:
    """The default control weight of a robot (:data:`MASS_SCALED_CONTROL_WEIGHT`)."""
    return MASS_SCALED_CONTROL_WEIGHT * (REFERENCE_MASS / float(pin.computeTotalMass(model))) ** 2


@dataclass
class _Costs:
    """[costs], built: legged_problem's cost arguments and the references the warm start pulls towards."""

    table: Table
    problem_terms: dict             # Q, R, Qf, x_ref, u_ref, frame_targets, terminal_frame_targets
    q_ref: np.ndarray
    u_ref: np.ndarray
    pre_impact_weight: float        # [costs] pre_impact_weight (rh_ddp.pre_impact_cost)


def _costs(doc: dict, source: str, robot: _Robot, contacts: _Contacts, schedule: list[_Impact],
           timing: TimingSection, timing_t: Table, x0: np.ndarray, x0_keys: list, modes: dict) -> _Costs:
    costs, table = CostsSection.read(doc, source)
    model, nv, nu = robot.model, robot.model.nv, robot.nu
    floating = has_free_flyer(model)
    blocks = (dict(zip(_FLOATING_BLOCKS, (3, 3, nv - 6, 3, 3, nv - 6))) if floating
              else dict(zip(_FIXED_BLOCKS, (nv, nv))))
    Q = weight_matrix(costs.state_weights, 2 * nv, "[costs] state_weights", table, blocks)
    Qf = weight_matrix(costs.terminal_weights, 2 * nv, "[costs] terminal_weights", table, blocks)
    if isinstance(costs.control_weights, str):
        if costs.control_weights != "mass":
            table.fail(f"[costs] control_weights must be a number, nu = {nu} numbers or \"mass\", got "
                       f"{costs.control_weights!r}")
        r = np.full(nu, control_weight_for_mass(robot.model))
    else:
        r = weight_diagonal(costs.control_weights, nu, "[costs] control_weights", table)
    if np.any(r <= 0):
        table.fail("[costs] control_weights must be positive (the control weight R must be definite)")
    for targets in (costs.frame_targets, costs.terminal_frame_targets):
        for target in targets:
            frame_of(target.table, "frame", target.frame, model)
    start = _start_configuration(doc, source, robot)
    ground = _ground_height(contacts, schedule, start, model)
    if table.has("reference_configuration"):
        q_ref = configuration(table, "reference_configuration", robot.rm).copy()
        if floating and (Q[2, 2] > 0 or Qf[2, 2] > 0):
            _check_reference_above_ground(q_ref, ground, table, robot, contacts, schedule, x0)
    else:
        q_ref = _on_ground(start, ground, table, robot, contacts, schedule)
    if costs.reference_velocity is not None:
        check_length(table, "reference_velocity", costs.reference_velocity, nv, f" (nv = {nv})")
    v_ref = np.zeros(nv) if costs.reference_velocity is None else costs.reference_velocity
    if costs.reference_base_xy is not None:
        if not floating:
            table.fail("[costs] reference_base_xy needs a floating base")
        if isinstance(costs.reference_base_xy, str):  # "touchdown": above where the zero-torque motion is at x_m
            before, m = contacts.section.before, schedule[0].step
            mode = (ContactDynamics.anchored_at(model, before, x0, **modes) if before
                    else ContactDynamics(model, (), anchors=None, **modes))
            x, failed = zero_torque_motion(mode, x0, m)
            if failed is not None:
                keys = [(timing_t, "dt"), schedule[0].step_key, (contacts.table, "before"),
                        (contacts.table, "baumgarte_omega")] + x0_keys
                table.fail(f"the zero-torque motion from x0 that [costs] reference_base_xy = 'touchdown' follows "
                           f"becomes non-finite at step {failed} of {m}: check {keys_text(keys) or 'the model'}")
            q_ref[:2] = x[:2]
            checked_configuration(q_ref, "[costs] reference_configuration with reference_base_xy = 'touchdown'",
                                   table, model)
        else:
            q_ref[:2] = costs.reference_base_xy
    if costs.control_reference is None:
        u_ref = np.zeros(nu)
    elif isinstance(costs.control_reference, str):  # "static"
        with np.errstate(all="ignore"):
            try:
                u_ref = np.asarray(static_torques(model, q_ref, schedule[-1].after_labels, robot.actuated,
                                                  contact_type=contacts.type), dtype=float)
            except np.linalg.LinAlgError:  # the least-squares SVD did not converge: non-finite input
                u_ref = np.full(nu, np.nan)
        if not np.all(np.isfinite(u_ref)):
            named = keys_text([(table, "reference_configuration")]) or "the reference configuration"
            table.fail(f"[costs] control_reference = 'static' gives non-finite torques: the least-norm torques "
                       f"holding {named} at rest on the frames of {schedule[-1].where('after')} are not finite")
    else:
        check_length(table, "control_reference", costs.control_reference, nu, f" (nu = {nu})")
        u_ref = costs.control_reference
    terms = dict(Q=Q, R=np.diag(r), Qf=Qf, x_ref=np.concatenate([q_ref, v_ref]), u_ref=u_ref,
                 frame_targets=[(t.frame, t.target, t.weight) for t in costs.frame_targets],
                 terminal_frame_targets=[(t.frame, t.target, t.weight) for t in costs.terminal_frame_targets])
    return _Costs(table, terms, q_ref, u_ref, costs.pre_impact_weight)


def _start_configuration(doc: dict, source: str, robot: _Robot) -> np.ndarray:
    """The configuration the plan starts from, before [initial_state] swing_clearance and lift_to_touchdown lift
    feet off the ground: x0's, or ``configuration`` with ``base_offset`` (the one [contacts] ground_height =
    "feet" is measured at)."""
    init, table = InitialStateSection.read(doc, source)
    if init.x0 is not None:
        return np.array(init.x0[:robot.model.nq], dtype=float)
    q = configuration(table, "configuration", robot.rm).copy()
    if init.base_offset is not None:
        q[:3] += init.base_offset
    return q


def _on_ground(start: np.ndarray, ground: float, table: Table, robot: _Robot, contacts: _Contacts,
               schedule: list[_Impact]) -> np.ndarray:
    """[costs] reference_configuration's default: the configuration the plan starts from
    (:func:`_start_configuration`) standing on the ground, as a landing's or a step's final stance does.

    With a floating base, its base moved vertically so that the lowest contact frame is at [contacts]
    ground_height: with ground_height = "feet" that frame is the ground already and the configuration is taken
    unchanged (an SRDF's "standing" stays "standing"); a start raised by ``base_offset`` or given in the air is
    brought down. Not the neutral configuration: on a robot without an SRDF it has its legs straight and its base
    at z = 0, a reference that pulls the stance into the ground."""
    q, model = start.copy(), robot.model
    if has_free_flyer(model):
        q[2] += ground - float(frame_positions(model, q, _contact_frames(contacts, schedule))[:, 2].min())
    return checked_configuration(q, "[costs] reference_configuration (its default: x0's configuration on the "
                                     "ground)", table, model)


def _check_reference_above_ground(q_ref: np.ndarray, ground: float, table: Table, robot: _Robot,
                                  contacts: _Contacts, schedule: list[_Impact], x0: np.ndarray) -> None:
    """A given [costs] reference_configuration, with the base height weighed, must not put a contact frame inside
    the ground by more than :data:`GROUND_TOL` (the default stands on it, :func:`_on_ground`): the costs would pull
    the stance into the ground the contacts hold it on, the legs stretch straight, and the solve fails with a
    message about singular contacts. Refused here, naming the reference, where it came from and how deep it is."""
    frames = _contact_frames(contacts, schedule)
    heights = frame_positions(robot.model, q_ref, frames)[:, 2]
    inside = [(f, float(z)) for f, z in zip(frames, heights) if z < ground - GROUND_TOL]
    if not inside:
        return
    value = table.raw("reference_configuration")
    came = (f"{table.where('reference_configuration')} = {value!r} (a reference configuration of the model's SRDF)"
            if isinstance(value, str) else f"{table.where('reference_configuration')} (the nq numbers given)")
    where = ", ".join(f"{f!r} at z = {z:.4g} m" for f, z in inside)
    depth = ground - min(z for _, z in inside)
    table.fail(f"{came} puts contact frames inside the ground ({where}, more than {GROUND_TOL:g} m below "
               f"[contacts] ground_height = {ground:.4g} m), "
               f"its base at z = {q_ref[2]:.4g} m where x0's is at {x0[2]:.4g} m: the costs would pull the stance "
               f"{depth:.3g} m into the ground the contacts hold it on, stretching the legs straight; give a reference "
               f"standing on the ground (leave the key out for x0's configuration on the ground) or weigh no base "
               f"height")


def _fall(doc: dict, source: str, robot: _Robot, x0: np.ndarray, ground: float | None):
    """([fall], its rule falls(xs) or None). Refused where the rule says x0 has fallen already: every rollout would
    be a fall from its first state (a min_base_height copied from another robot, whose standing base is higher or
    whose model puts the base at z = 0 and the ground below it)."""
    fall, table = FallSection.read(doc, source)
    base_rules = [k for k in ("min_base_height", "max_tilt") if getattr(fall, k) is not None]
    if base_rules and not has_free_flyer(robot.model):
        table.fail(f"{table.where(base_rules[0])} is a rule about the floating base; this robot has none")
    for frame in fall.min_frame_height:
        frame_of(table, "min_frame_height", frame, robot.model)
    if not fall.rule():
        return fall, None
    falls = fall_rule(robot.model, min_base_height=fall.min_base_height, max_tilt=fall.max_tilt,
                      min_frame_heights=fall.min_frame_height)
    if falls(x0[None]):
        singles = [(f"{table.where('min_base_height')} = {fall.min_base_height!r}",
                    dict(min_base_height=fall.min_base_height)),
                   (f"{table.where('max_tilt')} = {fall.max_tilt!r}", dict(max_tilt=fall.max_tilt))]
        singles += [(f"{table.where('min_frame_height')} {f} = {h!r}", dict(min_frame_heights={f: h}))
                    for f, h in fall.min_frame_height.items()]
        broken = [k for k, rule in singles if None not in rule.values() and fall_rule(robot.model, **rule)(x0[None])]
        base = f"the base at z = {x0[2]:.4g} m" if has_free_flyer(robot.model) else "at x0"
        on = "" if ground is None else f", the ground at z = {ground:.4g} m"
        table.fail(f"{broken[0]} says x0 has fallen already ({base}{on}): every rollout would count as a fall (the "
                   f"rule's heights are world z, not heights above the ground)")
    return fall, falls


def _solver(doc: dict, source: str, robot: _Robot, timing: TimingSection, costs: _Costs):
    """([solver], HS-DDP's warm start: problem -> controls (n, nu), or None for zeros)."""
    solver, table = SolverSection.read(doc, source)
    if isinstance(solver.warm_start, str):
        if solver.warm_start == "pd":
            return solver, pd_warm_start(robot.model, robot.actuated, costs.q_ref, costs.u_ref,
                                         solver.warm_start_gains)
        return solver, lambda problem: None  # zeros, the solver's default
    controls = solver.warm_start
    if controls.shape[1] != robot.nu or len(controls) > timing.horizon:
        table.fail(f"[solver] warm_start must be at most n = {int_text(timing.horizon)} lists of nu = {robot.nu} "
                   f"numbers, got {len(controls)} lists of {controls.shape[1]}")

    def given_controls(problem: HybridProblem) -> np.ndarray:
        us = np.zeros((problem.horizon, problem.nu))
        us[:len(controls)] = controls
        return us

    return solver, given_controls


def _visual(robot: _Robot, relabel) -> Callable[[], object]:
    """visual() -> the robot to draw, undoing the relabelling (R⁻¹ on q) after each reset."""
    undo_matrix = None if relabel is None else np.linalg.inv(np.asarray(relabel, dtype=float))

    def visual():
        from ..viz import meshcat as viz

        undo = None if undo_matrix is None else (lambda q: undo_matrix @ q)
        if robot.urdf_path is not None:
            return viz.RobotVisual.from_urdf(robot.urdf_path, package_dirs=robot.package_dirs, relabel=undo,
                                             root_joint=pin.JointModelFreeFlyer() if robot.floating_base else None)
        loaded = load_example_robot(robot.section.name)
        return loaded if undo is None else viz.RobotVisual(loaded.model, loaded.visual_model, undo)

    return visual


