"""The sections of a config, one frozen dataclass each: its keys (the fields), their types, ranges and defaults.

``Section.read(doc, source)`` takes one section of the parsed TOML document in the manner of
:meth:`rh_ddp.solver.SolverOptions.from_mapping`: a key that is not a field is refused with the known ones, each
value is read by its field's reader (a type, a range, a length where it does not depend on the robot) and
:meth:`Section.check` relates the keys of the section. What depends on the robot model (frame and joint names,
lengths nq, nv, nu, the weights' blocks) is checked when the config is built (:mod:`rh_ddp.config.build`). The
key tables of docs/config.md are tested against these classes (``tests/test_config_schema.py``): every field is a row of
its section's table and every row a field.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, fields
from typing import Any, Callable, ClassVar

import numpy as np

from ..errors import RhDdpError
from ..integrators import DEFAULT_INTEGRATOR, INTEGRATORS
from ..solver import SolverOptions
from ..solvers.options import retired
from .values import (DEFAULT_PD_GAINS, MAX_DISTANCE, MAX_DT, MAX_SCALE, MAX_SPEED, WHY_DISTANCE,
                     WHY_DT, WHY_SPEED, ConfigError, Table, as_number, as_numbers, check_psd, check_weight_size,
                     describe, int_text)

def key(read: Callable[[Table, str], Any] | None, default: Any = None, required: bool = False,
        factory: Callable[[], Any] | None = None):
    """A section's key: ``read(table, name)`` returns its value (refusing a wrong one); ``default`` (or
    ``factory()``) when the file does not give it; ``required``: the file must."""
    metadata = {"read": read, "required": required}
    if factory is not None:
        return field(default_factory=factory, metadata=metadata)
    return field(default=default, metadata=metadata)


class Section:
    """A TOML section as a frozen dataclass; subclasses set ``TITLE`` (the section's name) and their keys."""

    TITLE: ClassVar[str]

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @classmethod
    def read(cls, doc: dict, source: str):
        """(the section, its Table): the values of ``doc[TITLE]`` (an empty table if absent), each checked."""
        return cls.read_table(doc.get(cls.TITLE, {}), cls.TITLE, source)

    @classmethod
    def read_table(cls, data, name: str, source: str):
        """(the section, its Table) from one TOML table ``data``, named ``name`` in messages (an entry of an array
        of tables, e.g. ``impacts[1]``, or a sub-table, ``impacts[1].disturbance``)."""
        table = Table(data, name, source, cls.keys())
        values = {}
        for f in fields(cls):
            if table.has(f.name):
                values[f.name] = f.metadata["read"](table, f.name)
            elif f.metadata["required"]:
                table.fail(f"{table.where(f.name)} is required")
        section = cls(**values)
        section.check(table)
        return section, table

    def check(self, table: Table) -> None:
        """Checks between the section's keys (none by default)."""


# -- readers -------------------------------------------------------------------------------------------------------
def _string(choices=None):
    return lambda t, k: t.string(k, choices=choices)


def _boolean(t: Table, k: str):
    return t.boolean(k)


def _strings(t: Table, k: str):
    return tuple(t.strings(k))


def _integer(minimum, maximum=None):
    def read(t: Table, k: str):
        value = t.integer(k, minimum=minimum)
        if maximum is not None and value > maximum:
            t.fail(f"{t.where(k)} must be <= {maximum}, got {int_text(value)}")
        return value
    return read


def _number(**limits):
    return lambda t, k: t.number(k, **limits)


def _numbers(length=None, **limits):
    return lambda t, k: t.numbers(k, length, **limits)


def _raw(t: Table, k: str):
    return t.raw(k)


# -- [robot] -------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RobotSection(Section):
    """``[robot]``: exactly one of ``name``, ``urdf`` (a model robot) or ``builtin`` (the form of earlier
    versions, read by the robot module it names)."""

    TITLE: ClassVar[str] = "robot"
    name: str | None = key(_string())
    urdf: str | None = key(_string())
    floating_base: bool = key(_boolean, True)
    package_dirs: tuple[str, ...] = key(_strings, ())
    actuated_joints: tuple[str, ...] | None = key(_strings)
    builtin: str | None = key(_string())
    scenario: str | None = key(_string())

    def check(self, table: Table) -> None:
        given = [k for k in ("name", "urdf", "builtin") if table.has(k)]
        if len(given) != 1:
            table.fail("[robot] needs exactly one of name (an example-robot-data robot), urdf (a file) or builtin"
                       + (f", got {' and '.join(given)}" if given else ""))
        if self.builtin is not None:
            return  # the builtin's own keys are its module's to check
        if table.has("scenario"):
            table.fail("[robot] scenario applies only to a builtin robot")
        if self.name is not None:
            for k in ("floating_base", "package_dirs"):
                if table.has(k):
                    table.fail(f"[robot] {k} applies only to a urdf (a robot by name comes as it is)")
            if "/" in self.name or "\\" in self.name or self.name.lower().endswith(".urdf"):
                table.fail(f"[robot] name must be a robot name, got the path {self.name!r}; give a file as urdf = ...")
        if self.actuated_joints is not None and not self.actuated_joints:
            table.fail("[robot] actuated_joints is empty: name the joints the motors drive, or leave the key out to "
                       "actuate every joint but a free-flyer root")


# -- [contacts] ----------------------------------------------------------------------------------------------------
def _relabel(t: Table, k: str):
    value = t.raw(k)
    if not isinstance(value, list) or not value or not all(isinstance(row, list) for row in value):
        t.fail(f"{t.where(k)} must be a square list of lists of numbers (row i: coordinate i after the relabelling "
               f"as a combination of those before), got {describe(value)}")
    return tuple(tuple(as_numbers(row, f"{t.where(k)}[{i}]", t)) for i, row in enumerate(value))


def _frame_map(t: Table, k: str):
    value = t.table(k)
    for old, new in value.items():
        if not isinstance(new, str):
            t.fail(f"{t.where(k)}.{old} must be a frame name, got {describe(new)}")
    return dict(value)


#: The largest ground offset a config may declare (m): a terrain map wrong by more than 10 cm is no map.
MAX_GROUND_OFFSET = 0.1


def _ground_offset(t: Table, k: str):
    """[lower, upper] (m): the interval of ground heights about ``ground_height``, lower <= 0 <= upper,
    lower < upper."""
    lo, hi = t.numbers(k, 2, what=" ([lower, upper] in m)")
    if not (lo <= 0.0 <= hi and lo < hi):
        t.fail(f"{t.where(k)} must be [lower, upper] with lower <= 0 <= upper and lower < upper (the nominal ground "
               f"inside the interval), got [{lo:g}, {hi:g}]")
    if max(-lo, hi) > MAX_GROUND_OFFSET:
        t.fail(f"{t.where(k)} must be within ±{MAX_GROUND_OFFSET:g} m (a terrain map wrong by more is no map), got "
               f"[{lo:g}, {hi:g}]")
    return (float(lo), float(hi))


def _ground_height(t: Table, k: str):
    if t.raw(k) == "feet":
        return "feet"
    if isinstance(t.raw(k), str):
        t.fail(f"{t.where(k)} must be a number (m) or 'feet' (the lowest contact frame at the initial "
               f"configuration), got {describe(t.raw(k))}")
    return t.number(k, bound=MAX_DISTANCE, why=WHY_DISTANCE)


@dataclass(frozen=True)
class ContactsSection(Section):
    """``[contacts]``: the contact frames before and after the impact, their type, the projection and the
    relabelling (frame names are checked against the model when the config is built). ``ground_height``: the
    ground's z (m), or "feet": the lowest frame of ``before``, ``after`` and ``impact`` at the initial
    configuration, before any ``[initial_state] lift_to_touchdown`` or ``swing_clearance``. Either way, at x0
    (after the lift) every frame of ``before`` must be at the ground and no frame of ``impact`` below it, within
    :data:`~rh_ddp.config.values.GROUND_TOL` (checked when the config is built)."""

    TITLE: ClassVar[str] = "contacts"
    before: tuple[str, ...] = key(_strings, ())
    # after and impact: required for one impact, replaced by [[impacts]] for several (checked when built)
    after: tuple[str, ...] | None = key(_strings)
    impact: tuple[str, ...] | None = key(_strings)
    type: str = key(_string(), "3d")             # one of rh_ddp.legged.CONTACT_ROWS, checked when built
    projection: str = key(_string(("keep", "energy")), "keep")
    ground_height: float | str = key(_ground_height, 0.0)  # "feet": resolved when the config is built
    # the ground of the one impact at ground_height + h, h in [lower, upper]: the touchdown triggered by contact and
    # planned by the events layer (rh_ddp.events.plan; the combinations it supports: rh_ddp.config.terrain)
    ground_offset: tuple[float, float] | None = key(_ground_offset)
    touchdown_constraint: bool | None = key(_boolean)
    level_soles: bool = key(_boolean, False)     # flat (6d) soles also level at each touchdown condition
    baumgarte_omega: float | None = key(_number(minimum=0.0))  # None: rh_ddp.legged.BAUMGARTE_OMEGA
    relabel: tuple[tuple[float, ...], ...] | None = key(_relabel)
    relabel_frames: dict = key(_frame_map, factory=dict)

    def check(self, table: Table) -> None:
        if self.level_soles and self.type != "6d":
            table.fail(f"{table.where('level_soles')} holds flat soles level at their touchdown: it needs "
                       f"[contacts] type = \"6d\", got {self.type!r}")
        if self.relabel is not None and any(len(row) != len(self.relabel) for row in self.relabel):
            table.fail(f"[contacts] relabel must be square (nv lists of nv numbers), got {len(self.relabel)} rows of "
                       f"{', '.join(sorted({str(len(r)) for r in self.relabel}))} numbers")
        if self.relabel_frames and self.relabel is None:
            table.fail("[contacts] relabel_frames renames frames at a relabelling: it needs [contacts] relabel")
        names = list(self.relabel_frames.values())
        if len(set(names)) != len(names) or set(names) != set(self.relabel_frames):
            table.fail(f"[contacts] relabel_frames must be a permutation of the frames it names (each renamed frame "
                       f"takes the name of another one it renames), got {self.relabel_frames}")



# -- [disturbance] -------------------------------------------------------------------------------------------------
def _coordinates(t: Table, k: str):
    value = t.raw(k)
    if not isinstance(value, list) or not value:
        t.fail(f"{t.where(k)} must be a non-empty list (one entry per component of d)")
    out, component_of = [], {}
    for j, entry in enumerate(value):
        entry = entry if isinstance(entry, list) else [entry]
        if not entry or any(isinstance(i, bool) or not isinstance(i, int) for i in entry):
            t.fail(f"{t.where(k)}[{j}] must be a velocity index or a non-empty list of them, got {describe(value[j])}")
        for i in entry:
            if i in component_of:
                t.fail(f"{t.where(k)}[{j}] repeats velocity index {i} of coordinates[{component_of[i]}]: each velocity "
                       f"coordinate takes one component of d")
            component_of[i] = j
        out.append(tuple(entry))
    return tuple(out)


def _nominal(t: Table, k: str):
    value = t.raw(k)
    return tuple(as_numbers(value, t.where(k), t)) if isinstance(value, list) else as_number(value, t.where(k), t)


@dataclass(frozen=True, eq=False)  # holds arrays: compared by identity
class DisturbanceSection(Section):
    """``[disturbance]``: D = the box [lower, upper] (it must contain 0, checked when it is built), nd = its length;
    component j of d scales or offsets the post-impact velocity coordinates ``coordinates[j]``."""

    TITLE: ClassVar[str] = "disturbance"
    coordinates: tuple[tuple[int, ...], ...] = key(_coordinates, required=True)
    kinds: Any = key(_raw, "scale")
    nominal: Any = key(_nominal)
    lower: np.ndarray = key(_numbers(), required=True)
    upper: np.ndarray = key(_numbers(), required=True)

    @property
    def nd(self) -> int:
        return len(self.coordinates)

    def kind_list(self) -> list[str]:
        return [self.kinds] * self.nd if isinstance(self.kinds, str) else list(self.kinds)

    def check(self, table: Table) -> None:
        nd = self.nd
        kinds = self.kind_list() if isinstance(self.kinds, (str, list)) else []
        if len(kinds) != nd or any(kd not in ("scale", "offset") for kd in kinds):
            table.fail(f"[{table.name}] kinds must be 'scale' or 'offset', or a list of {nd} of them, got "
                       f"{describe(self.kinds)}")
        what = f" (one per entry of coordinates, nd = {nd})"
        if isinstance(self.nominal, tuple) and len(self.nominal) != nd:
            table.fail(f"[{table.name}] nominal must have {nd} numbers, got {len(self.nominal)}")
        for name in ("lower", "upper"):
            if len(getattr(self, name)) != nd:
                table.fail(f"[{table.name}] {name} must have {nd} numbers{what}, got {len(getattr(self, name))}")
        nominal = np.broadcast_to(np.asarray([1.0 if kd == "scale" else 0.0 for kd in kinds] if self.nominal is None
                                             else self.nominal, dtype=float), (nd,))
        for j, kind in enumerate(kinds):  # nominal + d on every side of the box
            limit, why = ((MAX_SCALE, "(a larger factor on a post-impact velocity is no uncertainty of an impact)")
                          if kind == "scale" else (MAX_SPEED, WHY_SPEED))
            for name in ("lower", "upper"):
                d = getattr(self, name)[j]
                with np.errstate(over="ignore"):
                    value = nominal[j] + d
                if not abs(value) <= limit:
                    table.fail(f"[{table.name}] {name}[{j}] = {d:g} makes the {kind} nominal + d = {value:g} on the "
                               f"post-impact velocity; it must be within ±{limit:g} {why}")


# -- [[impacts]] ---------------------------------------------------------------------------------------------------
def _disturbance_table(t: Table, k: str):
    return DisturbanceSection.read_table(t.raw(k), f"{t.name}.{k}", t.source)


@dataclass(frozen=True, eq=False)  # holds a DisturbanceSection
class ImpactSection(Section):
    """One ``[[impacts]]`` entry of a contact schedule with several impacts: at ``step`` (m) the ``frames`` touch
    down onto the contacts ``after`` (a contact of the mode before that is not in ``after`` lifts off then), with
    its own ``disturbance`` table (the keys of ``[disturbance]``; default: ``[disturbance]``), independent of the
    other impacts'. Read by :func:`read_impacts`; frames are checked against the model when the config is built."""

    TITLE: ClassVar[str] = "impacts"
    step: int = key(_integer(1), required=True)
    frames: tuple[str, ...] = key(_strings, required=True)
    after: tuple[str, ...] = key(_strings, required=True)
    touchdown_constraint: bool | None = key(_boolean)
    swing_height: float | None = key(_number(positive=True, bound=MAX_DISTANCE, why=WHY_DISTANCE))
    disturbance: tuple | None = key(_disturbance_table)  # (DisturbanceSection, its Table)

    def check(self, table: Table) -> None:
        if not self.frames:
            table.fail(f"{table.where('frames')} must name at least one frame (those touching down)")
        missing = [f for f in self.frames if f not in self.after]
        if missing:
            table.fail(f"{table.where('frames')} frame {missing[0]!r} must also be in {table.where('after')}")


def read_impacts(doc: dict, source: str) -> list[tuple[ImpactSection, Table]] | None:
    """The ``[[impacts]]`` array of tables, each entry read and checked (None when the config has none); their
    steps must increase."""
    if "impacts" not in doc:
        return None
    entries = doc["impacts"]
    if not isinstance(entries, list) or not entries or not all(isinstance(e, dict) for e in entries):
        raise ConfigError(f"{source}: impacts must be an array of tables, one [[impacts]] per touchdown in time "
                          f"order, got {describe(entries)}.")
    impacts = [ImpactSection.read_table(entry, f"impacts[{i}]", source) for i, entry in enumerate(entries)]
    for (previous, _), (impact, table) in zip(impacts, impacts[1:]):
        if impact.step <= previous.step:
            table.fail(f"{table.where('step')} = {int_text(impact.step)} must come after the previous impact's step "
                       f"{int_text(previous.step)} (one [[impacts]] per touchdown, in time order)")
    return impacts


# -- [timing] ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TimingSection(Section):
    """``[timing]``: the time step, the horizon n and the reset step m (the impact is x_{m+1} = P(x_m; d))."""

    TITLE: ClassVar[str] = "timing"
    dt: float = key(_number(positive=True, maximum=MAX_DT, why=WHY_DT), required=True)
    horizon: int = key(_integer(2), required=True)
    reset_step: int | None = key(_integer(1))  # required for one impact; [[impacts]] give their own steps
    # the Euler step of every mode (rh_ddp.legged.ContactDynamics): "semi_implicit" (q' = q ⊕ dt v', as
    # Crocoddyl's) or "euler" (explicit, q' = q ⊕ dt v: the paper's)
    integrator: str = key(_string(INTEGRATORS), DEFAULT_INTEGRATOR)

    def check(self, table: Table) -> None:
        if self.reset_step is not None and self.reset_step >= self.horizon:
            table.fail(f"[timing] reset_step must be smaller than horizon = {int_text(self.horizon)}, got "
                       f"{int_text(self.reset_step)}")


# -- [initial_state] -----------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)  # holds arrays: compared by identity
class InitialStateSection(Section):
    """``[initial_state]``: either ``x0`` alone, or the parts it is built from."""

    TITLE: ClassVar[str] = "initial_state"
    x0: np.ndarray | None = key(_numbers())
    configuration: Any = key(_raw)
    velocity: np.ndarray | None = key(_numbers(bound=MAX_SPEED, why=WHY_SPEED))
    base_offset: np.ndarray | None = key(_numbers(3, bound=MAX_DISTANCE, why=WHY_DISTANCE))
    lift_to_touchdown: bool = key(_boolean, False)
    # m above the ground: the impact frames not in [contacts] before start lifted by inverse kinematics (a step's
    # swing foot), so a stepping task needs no hand-computed configuration
    swing_clearance: float | None = key(_number(positive=True, bound=MAX_DISTANCE, why=WHY_DISTANCE))
    # a box on x0's tangent components (rh_ddp.initial_state_box): a table of the state's named blocks (those of
    # [costs] state_weights), each a half-width (a number or one per component: ±w) or {lower = [...], upper = [...]};
    # the blocks' sizes are checked against the robot when the config is built
    uncertainty: dict | None = key(lambda t, k: _uncertainty_table(t, k))

    def check(self, table: Table) -> None:
        if table.has("x0"):
            others = [k for k in table.data if k not in ("x0", "uncertainty")]
            if others:
                table.fail(f"[initial_state] x0 gives the whole state; drop {others[0]}")
        if self.swing_clearance is not None and self.lift_to_touchdown:
            table.fail("[initial_state] swing_clearance lifts the swing feet of a stance, lift_to_touchdown the whole "
                       "robot in free flight: give one of them")


def _uncertainty_table(t: Table, k: str) -> dict:
    value = t.raw(k)
    if not isinstance(value, dict) or not value:
        t.fail(f"{t.where(k)} must be a table of the state's blocks, e.g. {{ base_position = 0.005, "
               f"base_linear_velocity = 0.05 }}, got {describe(value)}")
    return value


# -- [costs] -------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)  # holds arrays: compared by identity
class FrameTarget:
    """One ``{frame, target, weight}`` entry of ``frame_targets``: (p_f(q) − target)ᵀW(p_f(q) − target)."""

    frame: str
    target: np.ndarray
    weight: Any          # a non-negative number or a symmetric PSD 3x3 matrix
    table: Table         # for messages naming the entry


def _frame_targets(t: Table, k: str):
    entries = t.raw(k)
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        t.fail(f"[costs] {k} must be an array of tables {{frame = ..., target = [x, y, z], weight = ...}}")
    out = []
    for i, entry in enumerate(entries):
        sub = Table(entry, f"costs.{k}[{i}]", t.source, ("frame", "target", "weight"))
        frame = sub.string("frame")
        target = sub.numbers("target", 3, bound=MAX_DISTANCE, why=WHY_DISTANCE)
        weight = sub.raw("weight", 1.0)
        where = f"[{sub.name}] weight"
        if isinstance(weight, list):
            if len(weight) != 3 or not all(isinstance(row, list) for row in weight):
                sub.fail(f"{where} must be a number or a 3x3 list of lists")
            weight = np.array([as_numbers(row, where, sub, 3) for row in weight])
            check_psd(weight, where, sub)
        else:
            weight = as_number(weight, where, sub)
            if weight < 0:
                sub.fail(f"{where} must be non-negative, got {weight:g}")
            check_weight_size(weight, where, sub)
        out.append(FrameTarget(frame, target, weight, sub))
    return tuple(out)


def _base_xy(t: Table, k: str):
    value = t.raw(k)
    if value == "touchdown":
        return value
    if isinstance(value, list):
        return as_numbers(value, t.where(k), t, 2, bound=MAX_DISTANCE, why=WHY_DISTANCE)
    t.fail(f"[costs] reference_base_xy must be 'touchdown' or [x, y], got {describe(value)}")


def _control_reference(t: Table, k: str):
    value = t.raw(k)
    if value == "static":
        return value
    if isinstance(value, list):
        return as_numbers(value, t.where(k), t)
    t.fail(f"[costs] control_reference must be 'static' or a list of nu numbers, got {describe(value)}")


@dataclass(frozen=True, eq=False)  # holds arrays: compared by identity
class CostsSection(Section):
    """``[costs]``: l = (x ⊖ x_ref)ᵀQ(x ⊖ x_ref) + (u − u_ref)ᵀR(u − u_ref) + frame terms, l_f likewise with Q_f
    (no factor ½; Q and Q_f on the tangent space). The weights' sizes and blocks depend on the model: they are
    read when the config is built."""

    TITLE: ClassVar[str] = "costs"
    state_weights: Any = key(_raw, 0.0)
    control_weights: Any = key(_raw, "mass")  # "mass": rh_ddp.config.build.MASS_SCALED_CONTROL_WEIGHT
    terminal_weights: Any = key(_raw, 1.0)
    reference_configuration: Any = key(_raw)
    reference_velocity: np.ndarray | None = key(_numbers(bound=MAX_SPEED, why=WHY_SPEED))
    reference_base_xy: Any = key(_base_xy)
    control_reference: Any = key(_control_reference)
    frame_targets: tuple[FrameTarget, ...] = key(_frame_targets, ())
    terminal_frame_targets: tuple[FrameTarget, ...] = key(_frame_targets, ())
    # c: each pre-impact state x_m costs c times the running cost's state part (rh_ddp.pre_impact_cost; 0: eq. 2)
    pre_impact_weight: float = key(_number(minimum=0.0, maximum=1e3, why="(a factor on the running cost)"), 0.0)


# -- [solver] ------------------------------------------------------------------------------------------------------
def _warm_start(t: Table, k: str):
    value = t.raw(k)
    if isinstance(value, str):
        return t.string(k, choices=("zeros", "pd"))
    if isinstance(value, list) and value and all(isinstance(row, list) for row in value):
        rows = [as_numbers(row, f"{t.where(k)}[{i}]", t) for i, row in enumerate(value)]
        if len({len(r) for r in rows}) != 1:
            t.fail(f"{t.where(k)} must be lists of nu numbers each, got lists of {sorted({len(r) for r in rows})}")
        return np.array(rows)
    t.fail(f"{t.where(k)} must be 'zeros', 'pd' or a list of controls (lists of nu numbers, u_0 first), got "
           f"{describe(value)}")


def _gains(t: Table, k: str):
    if isinstance(t.raw(k), str):
        return t.string(k, choices=("auto",))
    gains = t.numbers(k, 2, what=" ([kp, kd] or 'auto')")
    if np.any(gains < 0):
        t.fail(f"[solver] warm_start_gains must be non-negative (a PD that pulls towards the reference), got "
               f"[{gains[0]:g}, {gains[1]:g}]")
    return tuple(gains)


#: The plan's own keys of [solver]; the others are SolverOptions fields.
PLAN_SOLVER_KEYS = ("warm_start", "warm_start_gains", "rh_warm_start", "feedback", "nominal_tie_break")
#: ``[solver] feedback``: "auto" (the default: the contact-consistent gains unless they verify worse over D),
#: "contact-consistent" (the stance gains' velocity part projected off the stance contacts' velocity,
#: :mod:`rh_ddp.legged.contact_feedback`), or "as-solved" (the gains as the Riccati recursion gave them);
#: :func:`rh_ddp.plan.executable`.
FEEDBACK = ("auto", "contact-consistent", "as-solved")


@dataclass(frozen=True, eq=False)  # holds arrays: compared by identity
class SolverSection(Section):
    """``[solver]``: the warm starts, and every :class:`~rh_ddp.solver.SolverOptions` field for both solves,
    overridden per method by ``[solver.hs]`` / ``[solver.rh]`` (held as ``hs``, ``rh``)."""

    TITLE: ClassVar[str] = "solver"
    warm_start: Any = key(_warm_start, "zeros")
    warm_start_gains: tuple[float, float] | str = key(_gains, DEFAULT_PD_GAINS)  # rh_ddp.legged.pd_warm_start
    rh_warm_start: str = key(_string(("result", "controls")), "result")
    feedback: str = key(_string(FEEDBACK), FEEDBACK[0])
    nominal_tie_break: bool = key(_boolean, True)  # rh_ddp.nominal_tie_break after RH-DDP's minimax
    hs: SolverOptions = key(None, factory=SolverOptions)
    rh: SolverOptions = key(None, factory=SolverOptions)

    @classmethod
    def read(cls, doc: dict, source: str):
        data = doc.get("solver", {})
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: [solver] must be a table.")
        table = Table({k: data[k] for k in data if k in PLAN_SOLVER_KEYS}, "solver", source, PLAN_SOLVER_KEYS)
        values = {f.name: f.metadata["read"](table, f.name) for f in fields(cls)
                  if f.name in PLAN_SOLVER_KEYS and table.has(f.name)}
        common = {k: v for k, v in data.items() if k not in PLAN_SOLVER_KEYS and k not in ("hs", "rh")}
        common = _without_retired(common, "[solver]", table)
        for method in ("hs", "rh"):
            override = data.get(method, {})
            if not isinstance(override, dict):
                table.fail(f"[solver.{method}] must be a table of solver options")
            override = _without_retired(override, f"[solver.{method}]", table)
            values[method] = _solver_options(method, dict(common, **override), override, table)
        section = cls(**values)
        section.check(table)
        return section, table

    def check(self, table: Table) -> None:
        if table.has("warm_start_gains") and not (isinstance(self.warm_start, str) and self.warm_start == "pd"):
            table.fail("[solver] warm_start_gains applies only to warm_start = 'pd'")


def _without_retired(values: dict, where: str, table: Table) -> dict:
    """``values`` with the retired solver options translated (:func:`rh_ddp.solvers.options.retired`), each
    warning given once with the file and the table that holds the key; a retired key whose value never worked is
    refused the same way."""
    try:
        with warnings.catch_warnings(record=True) as said:
            warnings.simplefilter("always", FutureWarning)
            kept = retired(values)
    except RhDdpError as exc:
        raise ConfigError(f"{table.source}: {where} {str(exc).rstrip('.')}.") from None
    for w in said:
        warnings.warn(f"{table.source}: {where} {w.message}", FutureWarning, stacklevel=4)
    return kept


def _solver_options(method: str, values: dict, override: dict, table: Table) -> SolverOptions:
    """SolverOptions from the merged [solver] and [solver.hs|rh] values, each type-checked first (naming its key:
    ``from_mapping`` names an unknown one with the known ones)."""
    defaults = SolverOptions()
    if method == "hs" and override.get("policy") == "adaptive":
        table.fail("[solver.hs] policy = 'adaptive' has no effect: HS-DDP plans d = 0 alone, with no impact "
                   "disturbance to adapt to (set it under [solver.rh])")
    for name, value in values.items():
        where = f"[solver.{method}] {name}" if name in override else f"[solver] {name}"
        default = getattr(defaults, name, None)
        if default is None:
            continue  # an unknown name: from_mapping names it with the known ones
        if isinstance(default, bool):
            ok, what = isinstance(value, bool), "true or false"
        elif isinstance(default, str):
            ok, what = isinstance(value, str), "a string"
        elif isinstance(default, int):
            ok, what = isinstance(value, int) and not isinstance(value, bool), "an integer"
        else:  # a float option: finite, and an integer too large for a float is refused here, not overflowed
            values[name] = as_number(value, where, table)
            continue
        if not ok:
            table.fail(f"{where} must be {what}, got {describe(value)}")
    try:
        return SolverOptions.from_mapping(values)
    except RhDdpError as exc:
        where = f"[solver.{method}]" if set(override) else "[solver]"
        raise ConfigError(f"{table.source}: {where} {str(exc).rstrip('.')}.") from None


# -- [evaluation] and [fall] ---------------------------------------------------------------------------------------
#: ``[evaluation] refine_rounds`` when a config does not set it.
DEFAULT_REFINE_ROUNDS = 2


@dataclass(frozen=True)
class EvaluationSection(Section):
    """``[evaluation]``: the closed-loop grid over D both plans are evaluated on (the vertices included)."""

    TITLE: ClassVar[str] = "evaluation"
    grid: int | None = key(_integer(2))  # None: DEFAULT_GRID with one impact, 3 with several (config.build)
    lower_bound: bool = key(_boolean, True)
    # the most rounds of scenario refinement (rh_ddp.plan.verify_and_refine): each adds the worst d the verification
    # over D found to RH-DDP's scenarios and solves again; 0 verifies without refining
    refine_rounds: int = key(_integer(0), DEFAULT_REFINE_ROUNDS)


def _frame_heights(t: Table, k: str):
    value = t.table(k)
    return {frame: as_number(h, f"{t.where(k)}.{frame}", t, MAX_DISTANCE, WHY_DISTANCE) for frame, h in value.items()}


@dataclass(frozen=True)
class FallSection(Section):
    """``[fall]``: when a closed-loop rollout counts as a fall (at some time; a non-finite state always does)."""

    TITLE: ClassVar[str] = "fall"
    min_base_height: float | None = key(_number(bound=MAX_DISTANCE, why=WHY_DISTANCE))
    max_tilt: float | None = key(_number(positive=True, maximum=math.pi, why="rad (π is upside down)"))
    min_frame_height: dict = key(_frame_heights, factory=dict)

    def rule(self) -> dict:
        """The rule as the report shows it: {"min_base_height": h, "max_tilt": a, "min_<frame>_height": h}."""
        out = {k: getattr(self, k) for k in ("min_base_height", "max_tilt") if getattr(self, k) is not None}
        return out | {f"min_{frame}_height": h for frame, h in self.min_frame_height.items()}


#: The largest torque limit taken from a config: far above any legged robot's joints.
MAX_TORQUE = 1e5
WHY_TORQUE = "N·m (far above any legged robot's joints)"


#: The fastest joint speed taken from a config: far above any legged robot's joints.
MAX_JOINT_SPEED = 1e4
WHY_JOINT_SPEED = "rad/s or m/s (far above any legged robot's joints)"


def _actuator_limit(bound: float, why: str, unit: str):
    """A per-joint limit key: a positive number (every actuated joint), a list of one per actuated joint, "robot"
    (the URDF's, or the table of rh_ddp.robot_limits for the shipped robots whose URDFs hold placeholders), "urdf"
    (the URDF's, refused where it has none) or false (not held)."""
    def read(t: Table, k: str):
        value = t.raw(k)
        if value is False:
            return False
        if value in ("urdf", "robot"):
            return value
        if isinstance(value, (str, bool)):
            t.fail(f"{t.where(k)} must be a number ({unit}, every actuated joint), a list of one per actuated joint, "
                   f"'robot', 'urdf' or false, got {describe(value)}")
        limits = np.atleast_1d(t.numbers(k, bound=bound, why=why) if isinstance(value, list)
                               else t.number(k, positive=True, bound=bound, why=why))
        if np.any(limits <= 0):
            t.fail(f"{t.where(k)} must be positive, got {limits[np.flatnonzero(limits <= 0)[0]]:g}")
        return float(limits[0]) if not isinstance(value, list) else tuple(float(v) for v in limits)
    return read


def _positive_or_false(maximum: float, why: str):
    def read(t: Table, k: str):
        if t.raw(k) is False:
            return False
        return t.number(k, positive=True, maximum=maximum, why=why)
    return read


#: The default largest foot speed at a touchdown (m/s): a foot that falls from rest lands at √(2 g h), 2 m/s
#: from 20 cm; a plan that needs faster feet to land is slamming them.
DEFAULT_TOUCHDOWN_SPEED = 2.0


@dataclass(frozen=True)
class LimitsSection(Section):
    """``[limits]``: what the robot and the ground can do, each held in every rollout by both plans and on by
    default; ``false`` switches one off by name."""

    TITLE: ClassVar[str] = "limits"
    torque: float | tuple | str | bool = key(_actuator_limit(MAX_TORQUE, WHY_TORQUE, "N·m"), "robot")
    joint_speed: float | tuple | str | bool = key(_actuator_limit(MAX_JOINT_SPEED, WHY_JOINT_SPEED, "rad/s"),
                                                  "robot")
    max_touchdown_speed: float | bool = key(_positive_or_false(100.0, "m/s"), DEFAULT_TOUCHDOWN_SPEED)
    friction: float = key(_number(positive=True, maximum=10.0, why="(a friction coefficient)"), 0.7)
    # true: both plans hold each contact's normal force >= min_normal_force and the friction cone in every rollout
    # (HS-DDP by rh_ddp.legged.ContactForceBarrier, RH-DDP by rh_ddp.legged.ContactForcePenalty on every vertex);
    # false: the report measures them only
    contact_forces: bool = key(_boolean, True)
    min_normal_force: float = key(_number(minimum=0.0, maximum=1e5, why="N"), 0.0)

    def check(self, table: Table) -> None:
        if table.has("min_normal_force") and not self.contact_forces:
            table.fail("[limits] min_normal_force applies only with contact_forces = true (the limits held)")


# -- [terrain] -----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TerrainSection(Section):
    """``[terrain]``: how the events layer plans a landing onto ground of uncertain height (``[contacts]
    ground_offset``): the grounds planned and evaluated, the flight periods allowed beyond the config's reset step,
    and the weight of the feet's spread at the contact. These are the defaults of ``python -m
    rh_ddp.events.solo12_terrain`` too."""

    TITLE: ClassVar[str] = "terrain"
    # grounds evenly spaced in the interval (its ends included) the RH-terrain plan takes the worst case over
    planned_grounds: int = key(_integer(2, 101), 9)
    # grounds evenly spaced in the interval (its ends included) every plan is evaluated on
    evaluated_grounds: int = key(_integer(2, 1001), 21)
    # flight periods beyond [timing] reset_step (a lower ground lands later)
    extra_flight_steps: int = key(_integer(0, 1000), 6)
    # per m²; None: rh_ddp.events.legged_landing.LEVEL_FEET_WEIGHT with [contacts] touchdown_constraint, else 0
    level_feet_weight: float | None = key(_number(minimum=0.0, maximum=1e12, why="per m² (a weight)"))


#: Every section of a model robot's config, in the order of docs/config.md.
SECTIONS = (RobotSection, ContactsSection, DisturbanceSection, ImpactSection, TimingSection, InitialStateSection,
            CostsSection, LimitsSection, SolverSection, EvaluationSection, FallSection, TerrainSection)
