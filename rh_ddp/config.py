r"""TOML configs for ``rh-ddp plan``: validated key by key, turned into the hybrid problems and solver options.

A config describes one robust planning task: the robot, its contacts before and after one uncertain impact, the
disturbance box D on the post-impact velocity, the timing, the initial state, the costs, the solver options, how
the plans are evaluated and when a rollout counts as a fall. :func:`load_config` reads a file and returns a
:class:`PlanConfig` holding the robust problem (D the box), HS-DDP's problem (D = {0}), the options of both solves,
the warm start and the fall rule. Every mistake raises an :class:`~rh_ddp.errors.RhDdpError` whose message is one
sentence starting with the config file's name: an unknown key names the key and the known ones; a wrong type or
length says what was expected. Nothing is solved here.

Two kinds of robot:

- a **model robot**, any URDF or example-robot-data robot, built by :func:`rh_ddp.legged.legged_problem` (3-D
  point or flat contacts, a rigid impact, a velocity disturbance). ``examples/solo12_landing.toml`` spells out
  every key of this kind and reproduces :func:`rh_ddp.robots.solo12_landing.make_problem`.
- the **builtin** planar two-link walker of the paper (``[robot] builtin = "two_link_walker"``): its planar
  contact (2 force components on a 2-D model) is not what the general 3-D builder expresses, so the config
  selects :func:`rh_ddp.robots.two_link_walker.make_walker_problem`'s scenario and overrides its horizon, reset
  step, x0, box, weights and fall threshold; its dynamics, impact map and cost structure are fixed.

Schema (every key; "required" keys have no default)
---------------------------------------------------
``[robot]`` — exactly one of ``name``, ``urdf``, ``builtin``:

- ``name`` (string): an example-robot-data robot, e.g. ``"solo12"`` (loaded as that package builds it).
- ``urdf`` (string): a URDF file, relative to the config file's folder (or absolute).
- ``floating_base`` (bool, default true; ``urdf`` only): add a free-flyer root joint.
- ``package_dirs`` (list of strings, ``urdf`` only, default the URDF's folder): where the animation looks for
  meshes, relative to the config file's folder.
- ``actuated_joints`` (list of joint names, model robots; default every joint but a free-flyer root).
- ``builtin`` (string): ``"two_link_walker"``.
- ``scenario`` (``"paper"`` or ``"swing"``, default ``"paper"``; ``builtin`` only).

``[contacts]`` (model robots; frame names of the model):

- ``before`` (list, default ``[]``): contacts of the mode before the impact, anchored where they are in x0
  (``[]``: free flight).
- ``after`` (list, required): contacts after the impact.
- ``impact`` (list, required, a subset of ``after``): the frames that touch down at the reset.
- ``type`` (``"3d"`` point contacts, ``"6d"`` flat ones, or ``"planar_xz"`` point contacts of a robot moving in
  the x–z plane, default ``"3d"``).
- ``projection`` (``"keep"`` or ``"energy"``, default ``"keep"``): how the disturbed velocity is projected back onto
  the contacts (see :mod:`rh_ddp.legged`).
- ``ground_height`` (number, default 0): the ground's z (m), where the touchdown constraint puts the impact frames.
- ``touchdown_constraint`` (bool, default: true when ``reset_step`` >= 2): hold the impact frames' height at
  x_m to ``ground_height`` (a switching-surface constraint, solved by augmented Lagrangian).
- ``baumgarte_omega`` (number >= 0, default 20): the contacts' Baumgarte frequency (rad/s).

``[disturbance]`` — D = the box [lower, upper] (it must contain 0), nd = its length:

- ``lower``, ``upper`` (lists of nd numbers; required for model robots, default ±0.2 for the walker).
- ``coordinates`` (list of nd entries, each a velocity index or a list of them, 0-based into v; model robots,
  required): the post-impact velocity coordinate(s) that component j of d acts on.
- ``kinds`` (``"scale"``/``"offset"`` or a list of nd of them, default ``"scale"``): w = (nominal + d_j) v or
  w = v + nominal + d_j.
- ``nominal`` (number or list of nd numbers, default 1 for a scale and 0 for an offset).

The walker's disturbance map is fixed (d1 and d2 add to the 0.8 factor on v_x and θ̇2 after the impact); only
``lower``/``upper`` apply.

``[timing]``:

- ``dt`` (positive number, s; required for model robots; the walker's is fixed at 0.003 and may only be
  repeated).
- ``horizon`` (integer n; required for model robots; walker default 300, or m + 299 for ``swing``).
- ``reset_step`` (integer m, 1 <= m < n, the impact is x_{m+1} = P(x_m; d); required for model robots; the walker's
  ``paper`` scenario has m = 1, ``swing`` defaults to 150).

``[initial_state]`` — either ``x0`` alone, or the parts it is built from (model robots):

- ``x0`` (list of nq + nv numbers; the walker: 8): the initial state, [q; v] (a free-flyer's quaternion is
  (x, y, z, w) and must have unit norm).
- ``configuration`` (a reference-configuration name of the model's SRDF, e.g. ``"standing"``, or a list of nq
  numbers; default ``"standing"`` if the model has it, else the neutral configuration).
- ``velocity`` (list of nv numbers, default zeros).
- ``base_offset`` (list of 3 numbers, floating base only, default zeros): added to the base position.
- ``lift_to_touchdown`` (bool, default false; floating base with no contacts before the impact): raise the base
  so that the zero-torque flight from x0 brings the impact frames' mean height to ``ground_height`` exactly at
  x_m (the flight is translation invariant, so one rollout gives the lift).

``[costs]`` — l = (x ⊖ x_ref)ᵀQ(x ⊖ x_ref) + (u − u_ref)ᵀR(u − u_ref) + frame terms, l_f likewise with Q_f
(no factor ½; Q and Q_f act on the tangent space, ndx = 2 nv):

- ``state_weights``, ``terminal_weights`` (a number, a list of ndx numbers — the diagonal —, or a table of
  blocks; default 0 and 1): the blocks of a floating-base robot are ``base_position`` (3), ``base_orientation``
  (3), ``joints`` (nv − 6), ``base_linear_velocity`` (3), ``base_angular_velocity`` (3), ``joint_velocities``
  (nv − 6), of a fixed-base one ``joints`` and ``joint_velocities`` (nv each); each block a number or a list
  of its size; a block left out weighs 0.
- ``control_weights`` (a number or a list of nu numbers, default 1e-3): R's diagonal.
- ``reference_configuration`` (name or list of nq numbers, default as ``configuration``): q of x_ref.
- ``reference_velocity`` (list of nv numbers, default zeros): v of x_ref.
- ``reference_base_xy`` (``"touchdown"`` or [x, y]; floating base; default the configuration's own): put the
  reference's base above where the zero-torque motion from x0 is at the impact.
- ``control_reference`` (``"static"`` or a list of nu numbers, default zeros): u_ref; ``"static"`` is the
  least-norm torques that hold the reference configuration at rest on the contacts after the impact.
- ``frame_targets``, ``terminal_frame_targets`` (arrays of tables ``{frame = "...", target = [x, y, z],
  weight = w}``, w a number or a 3×3 list; default none): (p_f(q) − target)ᵀW(p_f(q) − target) terms.
- ``weights`` (walker only; a table of any of ``torque``, ``double_support``, ``forward_velocity``,
  ``hip_height``, ``other_velocities``, non-negative numbers): overrides of the walker's weights.

``[solver]`` — every :class:`~rh_ddp.solver.SolverOptions` field (``max_iter``, ``tol``, ``alpha0``,
``alpha_growth``, ``alpha_max``, ``beta_rule``, ``adaptive_beta``, ``backend``, ...; unknown names are rejected
by :meth:`~rh_ddp.solver.SolverOptions.from_mapping`) for both solves, and:

- ``[solver.hs]``, ``[solver.rh]`` (tables of SolverOptions fields): overrides for the HS-DDP or the RH-DDP solve
  only (e.g. ``[solver.rh] adaptive_beta = true``).
- ``warm_start`` (``"zeros"``, ``"pd"`` (model robots), ``"natural_step"`` (walker ``swing``); default
  ``"natural_step"`` for the walker's swing scenario, else ``"zeros"``): HS-DDP's initial controls. ``"pd"``:
  zero torque before the impact, then u_ref plus a joint PD towards the reference configuration on the nominal
  (d = 0) rollout.
- ``warm_start_gains`` ([kp, kd], default [10, 0.3]; ``"pd"`` only).
- ``rh_warm_start`` (``"result"`` or ``"controls"``, default ``"result"``): RH-DDP starts from HS-DDP's whole
  result (policy with gains, and constraint multipliers) or from its controls alone, open loop (Algorithm 3's
  U_WS).

``[evaluation]``:

- ``grid`` (integer >= 2, default 11): points per axis of the grid over D on which both plans are evaluated in
  closed loop (the vertices included).

``[fall]`` — when a closed-loop rollout counts as a fall (optional; reported as ``falls``, the number of grid
points whose rollout falls):

- ``min_base_height`` (number, floating base): the base's z drops below it at some time.
- ``max_tilt`` (number, rad, floating base): the base's z axis tilts further than this from the vertical.
- ``min_hip_height`` (number, walker only, default 0.7): the hip drops below it.
"""

from __future__ import annotations

import contextlib
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import RhDdpError
from .problem import DisturbanceSet, HybridProblem
from .solver import SolverOptions

#: The builtin robots ``[robot] builtin`` accepts.
BUILTIN_ROBOTS = ("two_link_walker",)
DEFAULT_GRID = 11
DEFAULT_PD_GAINS = (10.0, 0.3)

_REQUIRED = object()
_MODEL_SECTIONS = ("robot", "contacts", "disturbance", "timing", "initial_state", "costs", "solver", "evaluation",
                   "fall")
_WALKER_SECTIONS = ("robot", "disturbance", "timing", "initial_state", "costs", "solver", "evaluation", "fall")
_FLOATING_BLOCKS = ("base_position", "base_orientation", "joints", "base_linear_velocity", "base_angular_velocity",
                    "joint_velocities")
_FIXED_BLOCKS = ("joints", "joint_velocities")


class ConfigError(RhDdpError, ValueError):
    """A config file is missing, does not parse, has an unknown key, or a value of the wrong type or shape."""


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


# -- reading values --------------------------------------------------------------------------------------------------
class _Section:
    """One TOML table: keys are taken with a type check, and :meth:`finish` rejects the keys nobody took."""

    def __init__(self, data, name: str, source: str, known: tuple[str, ...]):
        self.name, self.source, self.known = name, source, known
        if not isinstance(data, dict):
            self.fail(f"[{name}] must be a table, got {_describe(data)}")
        self.data = data
        unknown = [k for k in data if k not in known]
        if unknown:
            self.fail(f"unknown key {unknown[0]!r} in [{name}]; known keys: {', '.join(known)}")

    def fail(self, message: str):
        raise ConfigError(f"{self.source}: {message}.")

    def where(self, key: str) -> str:
        return f"[{self.name}] {key}"

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default=_REQUIRED):
        if key not in self.data:
            if default is _REQUIRED:
                self.fail(f"{self.where(key)} is required")
            return default
        return self.data[key]

    def string(self, key, default=_REQUIRED, choices=None):
        value = self.raw(key, default)
        if value is default and key not in self.data:
            return value
        if not isinstance(value, str):
            self.fail(f"{self.where(key)} must be a string, got {_describe(value)}")
        if choices is not None and value not in choices:
            self.fail(f"{self.where(key)} must be one of {', '.join(map(repr, choices))}, got {value!r}")
        return value

    def boolean(self, key, default=_REQUIRED):
        value = self.raw(key, default)
        if key in self.data and not isinstance(value, bool):
            self.fail(f"{self.where(key)} must be true or false, got {_describe(value)}")
        return value

    def integer(self, key, default=_REQUIRED, minimum=None):
        value = self.raw(key, default)
        if key not in self.data:
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(f"{self.where(key)} must be an integer, got {_describe(value)}")
        if minimum is not None and value < minimum:
            self.fail(f"{self.where(key)} must be >= {minimum}, got {value}")
        return value

    def number(self, key, default=_REQUIRED, minimum=None, positive=False):
        value = self.raw(key, default)
        if key not in self.data:
            return value
        value = _as_number(value, self.where(key), self)
        if positive and not value > 0:
            self.fail(f"{self.where(key)} must be positive, got {value:g}")
        if minimum is not None and value < minimum:
            self.fail(f"{self.where(key)} must be >= {minimum:g}, got {value:g}")
        return value

    def numbers(self, key, length=None, default=_REQUIRED, what=""):
        value = self.raw(key, default)
        if key not in self.data:
            return value
        return _as_numbers(value, self.where(key), self, length, what)

    def strings(self, key, default=_REQUIRED):
        value = self.raw(key, default)
        if key not in self.data:
            return value
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            self.fail(f"{self.where(key)} must be a list of strings, got {_describe(value)}")
        if len(set(value)) != len(value):
            self.fail(f"{self.where(key)} repeats a name: {value}")
        return list(value)

    def table(self, key) -> dict:
        value = self.raw(key, {})
        if not isinstance(value, dict):
            self.fail(f"{self.where(key)} must be a table, got {_describe(value)}")
        return value


def _describe(value) -> str:
    """A short description of a TOML value for an error message: its kind and (abridged) value."""
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return f"a list of {len(value)} item(s)"
    kind = {bool: "the boolean", int: "the integer", float: "the number", str: "the string"}.get(type(value), "")
    text = repr(value) if not isinstance(value, bool) else str(value).lower()
    return f"{kind} {text if len(text) <= 60 else text[:57] + '...'}".strip()


def _as_number(value, where: str, section: _Section) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        section.fail(f"{where} must be a number, got {_describe(value)}")
    if not math.isfinite(value):
        section.fail(f"{where} must be finite, got {value}")
    return float(value)


def _as_numbers(value, where: str, section: _Section, length=None, what="") -> np.ndarray:
    if not isinstance(value, list):
        section.fail(f"{where} must be a list of numbers, got {_describe(value)}")
    if length is not None and len(value) != length:
        section.fail(f"{where} must have {length} numbers{what}, got {len(value)}")
    return np.array([_as_number(v, f"{where}[{i}]", section) for i, v in enumerate(value)], dtype=float)


def _weight_vector(value, size: int, where: str, section: _Section, blocks: dict | None = None) -> np.ndarray:
    """A diagonal weight: a number (all entries), a list of ``size`` numbers, or a table of named blocks."""
    if isinstance(value, dict):
        if blocks is None:
            section.fail(f"{where} cannot be a table here; give a number or a list of {size} numbers")
        unknown = [k for k in value if k not in blocks]
        if unknown:
            section.fail(f"unknown block {unknown[0]!r} in {where}; known blocks: {', '.join(blocks)}")
        diag = []
        for name, width in blocks.items():
            entry = value.get(name, 0.0)
            if isinstance(entry, list):
                diag.extend(_as_numbers(entry, f"{where}.{name}", section, width, f" (the block's size)"))
            else:
                diag.extend([_as_number(entry, f"{where}.{name}", section)] * width)
        out = np.array(diag)
    elif isinstance(value, list):
        out = _as_numbers(value, where, section, size)
    else:
        out = np.full(size, _as_number(value, where, section))
    if np.any(out < 0):
        section.fail(f"{where} must be non-negative")
    return out


def _check_known_sections(doc: dict, known: tuple[str, ...], source: str, kind: str) -> None:
    unknown = [k for k in doc if k not in known]
    if unknown:
        raise ConfigError(f"{source}: unknown section or key {unknown[0]!r} for {kind}; "
                          f"known sections: {', '.join(known)}.")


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


def _prefixed(exc: RhDdpError, source: str) -> RhDdpError:
    """The same error, its one sentence prefixed with the config file's name (so the user knows which input)."""
    try:
        return type(exc)(f"{source}: {exc}")
    except TypeError:  # an error class with another constructor
        return ConfigError(f"{source}: {exc}")


# -- reading the file ----------------------------------------------------------------------------------------------
def read_config_text(path) -> str:
    """The text of a config file, or ConfigError (missing, a folder, not UTF-8)."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"the config file {path} does not exist.")
    if not path.is_file():
        raise ConfigError(f"the config path {path} is not a file.")
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"the config file {path} is not UTF-8 text.") from None
    except OSError as exc:
        raise ConfigError(f"the config file {path} cannot be read ({exc.strerror}).") from None


def load_config(path) -> PlanConfig:
    """Read, validate and build the config at ``path`` (relative paths in it are relative to its folder)."""
    path = Path(path)
    return parse_config(read_config_text(path), base_dir=path.resolve().parent, source=str(path))


def parse_config(text: str, base_dir=".", source: str = "<config>") -> PlanConfig:
    """Validate and build a config from its TOML ``text``; ``base_dir`` resolves relative paths."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source} is not valid TOML ({exc}).") from None
    base_dir = Path(base_dir)
    try:
        if "robot" not in doc:
            raise ConfigError(f"{source}: the [robot] section is required (name, urdf or builtin).")
        robot = _Section(doc["robot"], "robot", source,
                         ("name", "urdf", "builtin", "floating_base", "package_dirs", "actuated_joints", "scenario"))
        given = [k for k in ("name", "urdf", "builtin") if robot.has(k)]
        if len(given) != 1:
            robot.fail("[robot] needs exactly one of name (an example-robot-data robot), urdf (a file) or builtin"
                       + (f", got {' and '.join(given)}" if given else ""))
        if robot.has("builtin"):
            return _walker_config(doc, robot, text, base_dir, source)
        return _model_config(doc, robot, text, base_dir, source)
    except ConfigError:
        raise
    except RhDdpError as exc:
        raise _prefixed(exc, source) from None


def _solver_options(doc: dict, source: str, extra_keys: tuple[str, ...]):
    """(the plan's own [solver] keys as a section, HS-DDP's options, RH-DDP's options): SolverOptions fields at the
    top of [solver], overridden per method by [solver.hs] / [solver.rh]; ``extra_keys`` are the plan's own keys
    (the warm starts)."""
    data = doc.get("solver", {})
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: [solver] must be a table.")
    section = _Section({k: data[k] for k in data if k in extra_keys}, "solver", source, extra_keys)
    common = {k: v for k, v in data.items() if k not in extra_keys and k not in ("hs", "rh")}
    defaults = SolverOptions()
    options = []
    for method in ("hs", "rh"):
        override = data.get(method, {})
        if not isinstance(override, dict):
            section.fail(f"[solver.{method}] must be a table of solver options")
        values = dict(common, **override)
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
            else:
                ok, what = isinstance(value, (int, float)) and not isinstance(value, bool), "a number"
            if not ok:
                section.fail(f"{where} must be {what}, got {_describe(value)}")
        try:
            options.append(SolverOptions.from_mapping(values))
        except RhDdpError as exc:
            where = f"[solver.{method}]" if set(override) else "[solver]"
            raise ConfigError(f"{source}: {where} {str(exc).rstrip('.')}.") from None
    return section, options[0], options[1]


def _evaluation_grid(doc: dict, source: str) -> int:
    section = _Section(doc.get("evaluation", {}), "evaluation", source, ("grid",))
    return section.integer("grid", DEFAULT_GRID, minimum=2)


# -- the builtin two-link walker -----------------------------------------------------------------------------------
def _walker_config(doc, robot: _Section, text, base_dir, source) -> PlanConfig:
    from .robots import two_link_walker as walker

    _check_known_sections(doc, _WALKER_SECTIONS, source, "the builtin two_link_walker")
    name = robot.string("builtin", choices=BUILTIN_ROBOTS)
    for key in ("floating_base", "package_dirs", "actuated_joints"):
        if robot.has(key):
            robot.fail(f"[robot] {key} does not apply to the builtin {name}")
    scenario = robot.string("scenario", "paper", choices=walker.WALKER_SCENARIOS)

    timing = _Section(doc.get("timing", {}), "timing", source, ("dt", "horizon", "reset_step"))
    dt = timing.number("dt", walker.DT, positive=True)
    if dt != walker.DT:
        timing.fail(f"[timing] dt of the two-link walker is fixed at {walker.DT} s, got {dt:g}")
    horizon = timing.integer("horizon", None, minimum=2)
    reset_step = timing.integer("reset_step", None, minimum=1)
    if scenario == "paper" and reset_step not in (None, 1):
        timing.fail(f"[timing] reset_step of the walker's paper scenario is 1, got {reset_step}")
    if scenario == "swing":
        n_natural = len(walker.natural_step_x0().xs) - 1
        if reset_step is not None and not 2 <= reset_step <= n_natural:
            timing.fail(f"[timing] reset_step of the walker's swing scenario must be in [2, {n_natural}] "
                        f"(steps before the natural step's touchdown), got {reset_step}")
    m = 1 if scenario == "paper" else (walker.SWING_RESET_STEP if reset_step is None else reset_step)
    if horizon is not None and horizon <= m:
        timing.fail(f"[timing] horizon must exceed the reset step m = {m}, got {horizon}")

    dist = _Section(doc.get("disturbance", {}), "disturbance", source, ("lower", "upper"))
    lower = dist.numbers("lower", walker.ND, [-walker.PAPER_D_BOUND] * walker.ND, " (the walker's nd)")
    upper = dist.numbers("upper", walker.ND, [walker.PAPER_D_BOUND] * walker.ND, " (the walker's nd)")
    box = DisturbanceSet.box(lower, upper)

    init = _Section(doc.get("initial_state", {}), "initial_state", source, ("x0",))
    x0 = init.numbers("x0", walker.NX, None, f" (nq + nv = {walker.NQ} + {walker.NV})")

    costs = _Section(doc.get("costs", {}), "costs", source, ("weights",))
    weights = costs.table("weights")
    unknown = [k for k in weights if k not in walker.PAPER_WEIGHTS]
    if unknown:
        costs.fail(f"unknown weight {unknown[0]!r} in [costs] weights; known: {', '.join(walker.PAPER_WEIGHTS)}")
    weights = {k: _as_number(v, f"[costs] weights.{k}", costs) for k, v in weights.items()}
    if any(v < 0 for v in weights.values()):
        costs.fail("[costs] weights must be non-negative")
    if weights.get("torque", 1.0) <= 0:
        costs.fail("[costs] weights.torque must be positive (the control weight R must be definite)")

    fall = _Section(doc.get("fall", {}), "fall", source, ("min_hip_height",))
    hip = fall.number("min_hip_height", walker.FALL_HIP_HEIGHT)

    solver, hs_opts, rh_opts = _solver_options(doc, source, ("warm_start", "rh_warm_start"))
    warm_name = solver.string("warm_start", "natural_step" if scenario == "swing" else "zeros",
                              choices=("zeros", "natural_step"))
    if warm_name == "natural_step" and scenario != "swing":
        solver.fail("[solver] warm_start = 'natural_step' is the swing scenario's (the paper's starts at m = 1)")
    rh_warm = solver.string("rh_warm_start", "result", choices=("result", "controls"))

    try:
        problem = walker.make_walker_problem(scenario, robust=True, horizon=horizon, weights=weights or None,
                                             x0=x0, reset_step=reset_step if scenario == "swing" else None)
    except RhDdpError:
        raise
    except ValueError as exc:  # the walker module's own checks, e.g. an x0 the natural step cannot start from
        raise ConfigError(f"{source}: {exc}") from None
    problem = problem.with_disturbances(box)
    warm = (lambda p: walker.swing_warm_start(p)) if warm_name == "natural_step" else (lambda p: None)

    def visual():
        from .viz.meshcat import walker_visual

        return walker_visual()

    return PlanConfig(
        source=source, text=text, base_dir=base_dir, robot_label=f"two_link_walker ({scenario})", problem=problem,
        nominal_problem=problem.with_disturbances(DisturbanceSet.nominal(box.nd)), dt=walker.DT,
        hs_options=hs_opts, rh_options=rh_opts, rh_warm_start=rh_warm, grid_points=_evaluation_grid(doc, source),
        warm_start=warm, visual=visual, falls=lambda xs: walker.falls(xs, hip),
        fall_rule={"min_hip_height": hip})


# -- any URDF / example-robot-data robot ---------------------------------------------------------------------------
def _model_config(doc, robot: _Section, text, base_dir: Path, source: str) -> PlanConfig:
    import pinocchio as pin

    from . import legged

    _check_known_sections(doc, _MODEL_SECTIONS, source, "a URDF or example-robot-data robot")
    if robot.has("scenario"):
        robot.fail("[robot] scenario applies only to a builtin robot")
    if robot.has("urdf"):
        urdf = robot.string("urdf")
        urdf_path = Path(urdf) if Path(urdf).is_absolute() else base_dir / urdf
        floating_base = robot.boolean("floating_base", True)
        package_dirs = [str(Path(p) if Path(p).is_absolute() else base_dir / p)
                        for p in robot.strings("package_dirs", [])] or None
        # a path with no separator and no .urdf suffix would be taken for a robot name: keep it a path
        with _quiet_native_stderr():  # urdfdom prints its parse errors itself; ours is the one-line message
            rm = legged.load_robot(str(urdf_path.resolve()) if urdf_path.exists() else str(urdf_path),
                                   floating_base=floating_base)
        label = str(urdf)
    else:
        name = robot.string("name")
        for key in ("floating_base", "package_dirs"):
            if robot.has(key):
                robot.fail(f"[robot] {key} applies only to a urdf (an example-robot-data robot comes as it is)")
        if os.sep in name or name.lower().endswith(".urdf"):
            robot.fail(f"[robot] name must be an example-robot-data robot name, got the path {name!r}; "
                       "give a file as urdf = ...")
        rm = legged.load_robot(name)
        label = f"example-robot-data:{name}"
    model = rm.model
    floating = legged.has_free_flyer(model)
    nq, nv = model.nq, model.nv
    actuated = robot.strings("actuated_joints", None)
    B = legged.actuation_matrix(model, actuated)
    nu, ndx = B.shape[1], 2 * nv
    if nu == 0:
        robot.fail("the robot has no actuated joint")

    contacts = _Section(doc.get("contacts", {}), "contacts", source,
                        ("before", "after", "impact", "type", "projection", "ground_height", "touchdown_constraint",
                         "baumgarte_omega"))
    before = contacts.strings("before", [])
    after = contacts.strings("after")
    impact = contacts.strings("impact")
    for frame in before + after + impact:
        legged.frame_id(model, frame)
    missing = [f for f in impact if f not in after]
    if missing:
        contacts.fail(f"[contacts] impact frame {missing[0]!r} must also be in [contacts] after")
    if not impact:
        contacts.fail("[contacts] impact must name at least one frame")
    contact_type = contacts.string("type", "3d", choices=("3d", "6d", legged.PLANAR_XZ))
    projection = contacts.string("projection", "keep", choices=("keep", "energy"))
    ground = contacts.number("ground_height", 0.0)
    touchdown = contacts.boolean("touchdown_constraint", None)
    omega = contacts.number("baumgarte_omega", legged.BAUMGARTE_OMEGA, minimum=0.0)

    timing = _Section(doc.get("timing", {}), "timing", source, ("dt", "horizon", "reset_step"))
    dt = timing.number("dt", positive=True)
    horizon = timing.integer("horizon", minimum=2)
    m = timing.integer("reset_step", minimum=1)
    if m >= horizon:
        timing.fail(f"[timing] reset_step must be smaller than horizon = {horizon}, got {m}")

    dist = _Section(doc.get("disturbance", {}), "disturbance", source,
                    ("coordinates", "kinds", "nominal", "lower", "upper"))
    coords_raw = dist.raw("coordinates")
    if not isinstance(coords_raw, list) or not coords_raw:
        dist.fail("[disturbance] coordinates must be a non-empty list (one entry per component of d)")
    coordinates = []
    for j, entry in enumerate(coords_raw):
        entry = entry if isinstance(entry, list) else [entry]
        if not entry or any(isinstance(i, bool) or not isinstance(i, int) for i in entry):
            dist.fail(f"[disturbance] coordinates[{j}] must be a velocity index or a non-empty list of them, "
                      f"got {_describe(coords_raw[j])}")
        bad = [i for i in entry if not 0 <= i < nv]
        if bad:
            dist.fail(f"[disturbance] coordinates[{j}] has index {bad[0]} outside the velocity's 0..{nv - 1}")
        coordinates.append(entry)
    nd = len(coordinates)
    kinds = dist.raw("kinds", "scale")
    if isinstance(kinds, str):
        kinds = [kinds] * nd
    if not isinstance(kinds, list) or len(kinds) != nd or any(k not in ("scale", "offset") for k in kinds):
        dist.fail(f"[disturbance] kinds must be 'scale' or 'offset', or a list of {nd} of them, got {_describe(kinds)}")
    nominal = dist.raw("nominal", None)
    if nominal is not None:
        nominal = (_as_numbers(nominal, "[disturbance] nominal", dist, nd) if isinstance(nominal, list)
                   else _as_number(nominal, "[disturbance] nominal", dist))
    what = f" (one per entry of coordinates, nd = {nd})"
    lower = dist.numbers("lower", nd, what=what)
    upper = dist.numbers("upper", nd, what=what)
    box = DisturbanceSet.box(lower, upper)  # DisturbanceSetError if 0 is not in it
    disturbance = legged.VelocityDisturbance(coordinates, kinds, nominal)

    def configuration(section: _Section, key: str) -> np.ndarray:
        value = section.raw(key, None)
        if value is None:
            return rm.reference("standing")
        if isinstance(value, str):
            if value not in rm.references:
                known = ", ".join(map(repr, rm.references)) or "none"
                section.fail(f"{section.where(key)} {value!r} is not a reference configuration of the model "
                             f"(known: {known}); give a name or a list of nq = {nq} numbers")
            return rm.references[value].copy()
        return section.numbers(key, nq, what=f" (nq = {nq})")

    init = _Section(doc.get("initial_state", {}), "initial_state", source,
                    ("x0", "configuration", "velocity", "base_offset", "lift_to_touchdown"))
    common = dict(dt=dt, actuation=actuated, baumgarte_omega=omega, contact_type=contact_type)
    if init.has("x0"):
        others = [k for k in init.data if k != "x0"]
        if others:
            init.fail(f"[initial_state] x0 gives the whole state; drop {others[0]}")
        x0 = init.numbers("x0", nq + nv, what=f" (nq + nv = {nq} + {nv})")
    else:
        q0 = configuration(init, "configuration")
        v0 = init.numbers("velocity", nv, np.zeros(nv), f" (nv = {nv})")
        offset = init.numbers("base_offset", 3, np.zeros(3))
        lift = init.boolean("lift_to_touchdown", False)
        if (init.has("base_offset") or lift) and not floating:
            init.fail("[initial_state] base_offset and lift_to_touchdown need a floating base")
        q0 = q0.copy()
        if floating:
            q0[:3] += offset
        x0 = np.concatenate([q0, v0])
        if lift:
            if before:
                init.fail("[initial_state] lift_to_touchdown needs a free flight before the impact "
                          "([contacts] before = [])")
            flight = legged.ContactDynamics(model, (), anchors=None, **common)
            x = x0
            for _ in range(m):
                x = flight.step(x, np.zeros(nu))
            # the flight is invariant to a vertical translation, so the lift is exact
            x0[2] += ground - legged.frame_positions(model, x[:nq], impact)[:, 2].mean()

    costs = _Section(doc.get("costs", {}), "costs", source,
                     ("state_weights", "control_weights", "terminal_weights", "reference_configuration",
                      "reference_velocity", "reference_base_xy", "control_reference", "frame_targets",
                      "terminal_frame_targets"))
    blocks = (dict(zip(_FLOATING_BLOCKS, (3, 3, nv - 6, 3, 3, nv - 6))) if floating
              else dict(zip(_FIXED_BLOCKS, (nv, nv))))
    Q = np.diag(_weight_vector(costs.raw("state_weights", 0.0), ndx, "[costs] state_weights", costs, blocks))
    Qf = np.diag(_weight_vector(costs.raw("terminal_weights", 1.0), ndx, "[costs] terminal_weights", costs, blocks))
    r = _weight_vector(costs.raw("control_weights", 1e-3), nu, "[costs] control_weights", costs)
    if np.any(r <= 0):
        costs.fail("[costs] control_weights must be positive (the control weight R must be definite)")
    q_ref = configuration(costs, "reference_configuration")
    v_ref = costs.numbers("reference_velocity", nv, np.zeros(nv), f" (nv = {nv})")
    base_xy = costs.raw("reference_base_xy", None)
    x0_checked = np.asarray(x0, dtype=float)
    if base_xy is not None:
        if not floating:
            costs.fail("[costs] reference_base_xy needs a floating base")
        if base_xy == "touchdown":
            mode = (legged.ContactDynamics.anchored_at(model, before, x0_checked, **common) if before
                    else legged.ContactDynamics(model, (), anchors=None, **common))
            x = x0_checked
            for _ in range(m):
                x = mode.step(x, np.zeros(nu))
            q_ref[:2] = x[:2]
        elif isinstance(base_xy, list):
            q_ref[:2] = _as_numbers(base_xy, "[costs] reference_base_xy", costs, 2)
        else:
            costs.fail(f"[costs] reference_base_xy must be 'touchdown' or [x, y], got {_describe(base_xy)}")
    u_ref_raw = costs.raw("control_reference", None)
    if u_ref_raw is None:
        u_ref = np.zeros(nu)
    elif u_ref_raw == "static":
        u_ref = legged.static_torques(model, q_ref, after, actuated)
    elif isinstance(u_ref_raw, list):
        u_ref = _as_numbers(u_ref_raw, "[costs] control_reference", costs, nu, f" (nu = {nu})")
    else:
        costs.fail(f"[costs] control_reference must be 'static' or a list of nu = {nu} numbers, "
                   f"got {_describe(u_ref_raw)}")
    frame_targets = _frame_targets(costs, "frame_targets", model, legged)
    terminal_frame_targets = _frame_targets(costs, "terminal_frame_targets", model, legged)

    fall = _Section(doc.get("fall", {}), "fall", source, ("min_base_height", "max_tilt"))
    fall_rule = {}
    if fall.has("min_base_height"):
        fall_rule["min_base_height"] = fall.number("min_base_height")
    if fall.has("max_tilt"):
        fall_rule["max_tilt"] = fall.number("max_tilt", positive=True)
    if fall_rule and not floating:
        fall.fail("[fall] rules are about the floating base; this robot has none")

    solver, hs_opts, rh_opts = _solver_options(doc, source, ("warm_start", "warm_start_gains", "rh_warm_start"))
    warm_name = solver.string("warm_start", "zeros", choices=("zeros", "pd"))
    gains = solver.numbers("warm_start_gains", 2, np.array(DEFAULT_PD_GAINS), " ([kp, kd])")
    if solver.has("warm_start_gains") and warm_name != "pd":
        solver.fail("[solver] warm_start_gains applies only to warm_start = 'pd'")
    rh_warm = solver.string("rh_warm_start", "result", choices=("result", "controls"))

    problem = legged.legged_problem(
        rm, before, after, impact, disturbance=disturbance, d_lower=lower, d_upper=upper, x0=x0,
        horizon=horizon, dt=dt, reset_step=m, robust=True, projection=projection, Q=Q, R=np.diag(r), Qf=Qf,
        x_ref=np.concatenate([q_ref, v_ref]), u_ref=u_ref, frame_targets=frame_targets,
        terminal_frame_targets=terminal_frame_targets, touchdown_constraint=touchdown, ground_height=ground,
        baumgarte_omega=omega, actuation=actuated, contact_type=contact_type)
    if warm_name == "pd":
        warm = _pd_warm_start(model, B, q_ref, u_ref, gains)
    else:
        warm = lambda p: None  # noqa: E731 - zeros, the solver's default

    def visual():
        from .viz import meshcat as viz

        if robot.has("urdf"):
            return viz.RobotVisual.from_urdf(urdf_path, package_dirs=package_dirs,
                                             root_joint=pin.JointModelFreeFlyer() if floating_base else None)
        from .legged import load_example_robot

        return load_example_robot(robot.data["name"])

    return PlanConfig(
        source=source, text=text, base_dir=base_dir, robot_label=label, problem=problem,
        nominal_problem=problem.with_disturbances(DisturbanceSet.nominal(nd)), dt=dt, hs_options=hs_opts,
        rh_options=rh_opts, rh_warm_start=rh_warm, grid_points=_evaluation_grid(doc, source), warm_start=warm,
        visual=visual, falls=_fall_rule(**fall_rule) if fall_rule else None, fall_rule=fall_rule)


def _frame_targets(costs: _Section, key: str, model, legged) -> list:
    entries = costs.raw(key, [])
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        costs.fail(f"[costs] {key} must be an array of tables {{frame = ..., target = [x, y, z], weight = ...}}")
    out = []
    for i, entry in enumerate(entries):
        sub = _Section(entry, f"costs.{key}[{i}]", costs.source, ("frame", "target", "weight"))
        frame = sub.string("frame")
        legged.frame_id(model, frame)
        target = sub.numbers("target", 3)
        weight = sub.raw("weight", 1.0)
        if isinstance(weight, list):
            if len(weight) != 3 or not all(isinstance(row, list) for row in weight):
                sub.fail(f"[{sub.name}] weight must be a number or a 3x3 list of lists")
            weight = np.array([_as_numbers(row, f"[{sub.name}] weight", sub, 3) for row in weight])
        else:
            weight = _as_number(weight, f"[{sub.name}] weight", sub)
        out.append((frame, target, weight))
    return out


def _pd_warm_start(model, B: np.ndarray, q_ref: np.ndarray, u_ref: np.ndarray, gains) -> Callable:
    """Controls (n, nu) of a nominal (d = 0) rollout: zero before the impact, then u_ref plus a PD on the actuated
    coordinates towards q_ref (``robots/solo12_landing.warm_start``, for any robot: the joint error is taken on
    the manifold, q_ref ⊖ q, and projected on the actuated coordinates by Bᵀ)."""
    import pinocchio as pin

    kp, kd = float(gains[0]), float(gains[1])

    def warm_start(problem: HybridProblem) -> np.ndarray:
        nq = model.nq
        event = problem.events[0]
        us = np.zeros((problem.horizon, problem.nu))
        x = problem.x0
        for k in range(problem.horizon):
            if k == event.step:
                x = event.reset.apply(x, np.zeros(event.reset.nd))
                continue
            if k > event.step:
                q, v = x[:nq], x[nq:]
                us[k] = u_ref + kp * B.T @ pin.difference(model, q, q_ref) - kd * B.T @ v
            x = problem.mode_at(k).step(x, us[k])
            if not np.all(np.isfinite(x)):
                break  # keep the controls so far; the solver's rollout reports the divergence
        return us

    return warm_start


def _fall_rule(min_base_height: float | None = None, max_tilt: float | None = None) -> Callable:
    """falls(xs (..., T, nx)) -> bool (...): the base below ``min_base_height`` or tilted beyond ``max_tilt`` at some
    time (a non-finite state, a diverged rollout, counts as a fall)."""

    def falls(xs) -> np.ndarray:
        xs = np.asarray(xs, dtype=float)
        bad = ~np.all(np.isfinite(xs), axis=-1)
        if min_base_height is not None:
            bad |= np.nan_to_num(xs[..., 2], nan=-np.inf) < min_base_height
        if max_tilt is not None:
            quat = xs[..., 3:7]  # (x, y, z, w)
            cos_tilt = 1.0 - 2.0 * (quat[..., 0] ** 2 + quat[..., 1] ** 2)  # the rotation's (2, 2) entry
            bad |= np.arccos(np.clip(np.nan_to_num(cos_tilt, nan=-1.0), -1.0, 1.0)) > max_tilt
        return bad.any(axis=-1)

    return falls
