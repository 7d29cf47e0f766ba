r"""TOML configs for ``rh-ddp plan``: validated key by key, turned into the hybrid problems and solver options.

A config describes one robust planning task: the robot, its contacts before and after one uncertain impact, the
disturbance box D on the post-impact velocity, the timing, the initial state, the costs, the solver options, how
the plans are evaluated and when a rollout counts as a fall. :func:`load_config` reads a file and returns a
:class:`PlanConfig` holding the robust problem (D the box), HS-DDP's problem (D = {0}), the options of both solves,
the warm start and the fall rule. Every mistake raises an :class:`~rh_ddp.errors.RhDdpError` whose message is one
sentence starting with the config file's name: an unknown key names the key and the known ones; a wrong type or
length says what was expected. Nothing is solved here.

Limits (checked before anything is built, each refusal naming its key):

- every number is finite (no ``nan``/``inf``, no integer too large for a float), every boolean a boolean;
- physical ranges a roboticist would not argue with: ``dt`` at most :data:`MAX_DT` (0.1 s: an explicit Euler step
  of a multibody model longer than that outlasts its joints' and contacts' time scales); ``baumgarte_omega`` · ``dt``
  below 1 (the explicit Euler step multiplies a contact's velocity error by 1 − 2 ω_b Δt: at ω_b Δt >= 1 the
  contact stabilisation diverges or oscillates); world positions (``ground_height``, a floating base's position in
  any configuration or ``base_offset``, ``reference_base_xy``, frame targets, ``min_base_height``) within
  :data:`MAX_DISTANCE` (1 km) of the origin (plan a task far away in a local frame); velocities (``velocity``, x0's
  v, ``reference_velocity``, offset disturbances) at most :data:`MAX_SPEED` (1000 m/s or rad/s, far beyond any legged
  robot); a disturbance scale ``nominal + d`` at most :data:`MAX_SCALE` (10) in magnitude; ``max_tilt`` in (0, π];
  cost weights at most :data:`MAX_WEIGHT` (1e12: a weight w makes an error of 1/√w cost 1, a micrometre at 1e12);
  ``warm_start_gains`` non-negative; a velocity coordinate disturbed by one component of d only;
- one check for every configuration the config reads (x0's q, ``configuration``, ``reference_configuration``):
  nq finite numbers, a base position within :data:`MAX_DISTANCE`, and every joint's normalised coordinates (a
  free-flyer's or spherical joint's quaternion, an unbounded revolute joint's (cos, sin)) of unit norm;
- sizes that fit: the memory the two solves and the grid evaluation need (:mod:`rh_ddp.resources`, from the
  horizon, the dimensions, the vertices of D and the grid) must be below what the machine has available, checked
  before the problem, the lift or any rollout is computed;
- what the config computes from these values (the zero-torque motions of ``lift_to_touchdown`` and
  ``reference_base_xy = "touchdown"``, the ``"static"`` torques, the costs at x0) must come out finite, or the
  refusal names the keys it was computed from.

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
- ``actuated_joints`` (non-empty list of joint names of the model, not the free-flyer root; model robots; default
  every joint but a free-flyer root).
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
- ``ground_height`` (number, default 0, |·| <= 1000 m): the ground's z (m), where the touchdown constraint puts the
  impact frames.
- ``touchdown_constraint`` (bool, default: true when ``reset_step`` >= 2): hold the impact frames' height at
  x_m to ``ground_height`` (a switching-surface constraint, solved by augmented Lagrangian).
- ``baumgarte_omega`` (number >= 0 with ``baumgarte_omega`` · ``dt`` < 1, default 20): the contacts' Baumgarte
  frequency (rad/s).

``[disturbance]`` — D = the box [lower, upper] (it must contain 0), nd = its length:

- ``lower``, ``upper`` (lists of nd numbers; required for model robots, default ±0.2 for the walker): D has 2^nd
  vertices, each rolled out at every line-search trial, which must fit in memory.
- ``coordinates`` (list of nd entries, each a velocity index or a list of them, 0-based into v; model robots,
  required): the post-impact velocity coordinate(s) that component j of d acts on; no coordinate twice, and with
  ``projection = "keep"`` the disturbed coordinates and the contact rows after the impact at most nv together.
- ``kinds`` (``"scale"``/``"offset"`` or a list of nd of them, default ``"scale"``): w = (nominal + d_j) v or
  w = v + nominal + d_j.
- ``nominal`` (number or list of nd numbers, default 1 for a scale and 0 for an offset).

The walker's disturbance map is fixed (d1 and d2 add to the 0.8 factor on v_x and θ̇2 after the impact); only
``lower``/``upper`` apply.

``[timing]``:

- ``dt`` (number in (0, 0.1] s; required for model robots; the walker's is fixed at 0.003 and may only be
  repeated).
- ``horizon`` (integer n >= 2 whose solves fit in memory; required for model robots; walker default 300, or
  m + 299 for ``swing``).
- ``reset_step`` (integer m, 1 <= m < n, the impact is x_{m+1} = P(x_m; d); required for model robots; the walker's
  ``paper`` scenario has m = 1, ``swing`` defaults to 150).

``[initial_state]`` — either ``x0`` alone, or the parts it is built from (model robots):

- ``x0`` (list of nq + nv numbers; the walker: 8): the initial state, [q; v] (a free-flyer's quaternion is
  (x, y, z, w) and must have unit norm).
- ``configuration`` (a reference-configuration name of the model's SRDF, e.g. ``"standing"``, or a list of nq
  numbers; default ``"standing"`` if the model has it, else the neutral configuration).
- ``velocity`` (list of nv numbers, each |·| <= 1000, default zeros).
- ``base_offset`` (list of 3 numbers, each |·| <= 1000 m, floating base only, default zeros): added to the base
  position.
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
- ``warm_start_gains`` ([kp, kd], non-negative, default [10, 0.3]; ``"pd"`` only).
- ``rh_warm_start`` (``"result"`` or ``"controls"``, default ``"result"``): RH-DDP starts from HS-DDP's whole
  result (policy with gains, and constraint multipliers) or from its controls alone, open loop (Algorithm 3's
  U_WS).

``[evaluation]``:

- ``grid`` (integer >= 2, default 11): points per axis of the grid over D on which both plans are evaluated in
  closed loop (the vertices included); its grid^nd rollouts must fit in memory.

``[fall]`` — when a closed-loop rollout counts as a fall (optional; reported as ``falls``, the number of grid
points whose rollout falls):

- ``min_base_height`` (number, floating base): the base's z drops below it at some time.
- ``max_tilt`` (number in (0, π], rad, floating base): the base's z axis tilts further than this from the vertical.
- ``min_hip_height`` (number, walker only, default 0.7): the hip drops below it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from . import resources
from .errors import RhDdpError
from .problem import DisturbanceSet, HybridProblem
from .solver import SolverOptions

#: The builtin robots ``[robot] builtin`` accepts.
BUILTIN_ROBOTS = ("two_link_walker",)
DEFAULT_GRID = 11
DEFAULT_PD_GAINS = (10.0, 0.3)
#: The longest time step (s): explicit Euler on a multibody model, a step beyond its joints' and contacts' time scales.
MAX_DT = 0.1
#: How far from the origin a world position may be (m): a task in one plan spans metres, not kilometres.
MAX_DISTANCE = 1e3
#: The largest velocity coordinate (m/s or rad/s): far beyond any legged robot's base or joint.
MAX_SPEED = 1e3
#: The largest factor ``nominal + d`` a "scale" disturbance may put on a post-impact velocity.
MAX_SCALE = 10.0
#: The largest cost weight: a weight w makes an error of 1/√w cost 1, and beyond 1e12 that is a micrometre (or a
#: microradian) weighed against everything else, more than double precision resolves next to the other terms.
MAX_WEIGHT = 1e12
#: Tolerance on a unit quaternion's (or a unit complex number's) norm, as Pinocchio's ``isNormalized`` takes it.
UNIT_NORM_TOL = 1e-6
# the unit and the reason of a range, for its message: "must be at most 0.1 s (explicit Euler ...)"
_WHY_DT = "s (explicit Euler on a robot's dynamics: a longer step outlasts its joints' and contacts' time scales)"
_WHY_DISTANCE = "m of the origin (plan a task far away in a local frame)"
_WHY_SPEED = "m/s or rad/s (far beyond any legged robot)"
_WHY_WEIGHT = "(a weight w makes an error of 1/√w cost 1)"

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
            self.fail(f"{self.where(key)} must be >= {minimum}, got {_int_text(value)}")
        return value

    def number(self, key, default=_REQUIRED, minimum=None, positive=False, maximum=None, bound=None, why=""):
        """A finite number; ``positive``: > 0; ``minimum``/``maximum``: inclusive; ``bound``: |value| <= bound;
        ``why``: the unit and the reason of the range, for the message (``_WHY_DT``)."""
        value = self.raw(key, default)
        if key not in self.data:
            return value
        value = _as_number(value, self.where(key), self, bound, why)
        if positive and not value > 0:
            self.fail(f"{self.where(key)} must be positive, got {value:g}")
        if minimum is not None and value < minimum:
            self.fail(f"{self.where(key)} must be >= {minimum:g}, got {value:g}")
        if maximum is not None and value > maximum:
            self.fail(f"{self.where(key)} must be at most {maximum:g} {why}".rstrip() + f", got {value:g}")
        return value

    def numbers(self, key, length=None, default=_REQUIRED, what="", bound=None, why=""):
        value = self.raw(key, default)
        if key not in self.data:
            return value
        return _as_numbers(value, self.where(key), self, length, what, bound, why)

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


def _int_text(value: int) -> str:
    """An integer for a message, abridged when it is long (a 400-digit horizon does not fill the terminal)."""
    if value.bit_length() <= 80:
        return str(value)
    return f"an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits"


def _as_number(value, where: str, section: _Section, bound=None, why="") -> float:
    """A finite float (an int too large for a float is refused, not overflowed); ``bound``: |value| <= bound."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        section.fail(f"{where} must be a number, got {_describe(value)}")
    try:
        number = float(value)
    except OverflowError:  # an integer beyond float range
        section.fail(f"{where} is too large, got {_int_text(value)}")
    if not math.isfinite(number):
        section.fail(f"{where} must be finite, got {value}")
    if bound is not None and abs(number) > bound:
        section.fail(f"{where} must be within ±{bound:g} {why}".rstrip() + f", got {number:g}")
    return number


def _as_numbers(value, where: str, section: _Section, length=None, what="", bound=None, why="") -> np.ndarray:
    if not isinstance(value, list):
        section.fail(f"{where} must be a list of numbers, got {_describe(value)}")
    if length is not None and len(value) != length:
        section.fail(f"{where} must have {length} numbers{what}, got {len(value)}")
    return np.array([_as_number(v, f"{where}[{i}]", section, bound, why) for i, v in enumerate(value)], dtype=float)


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
                block = _as_numbers(entry, f"{where}.{name}", section, width, f" (the block's size)")
            else:
                block = [_as_number(entry, f"{where}.{name}", section)] * width
            _check_weight_size(block, f"{where}.{name}", section)
            diag.extend(block)
        out = np.array(diag)
    elif isinstance(value, list):
        out = _as_numbers(value, where, section, size)
    else:
        out = np.full(size, _as_number(value, where, section))
    if np.any(out < 0):
        section.fail(f"{where} must be non-negative")
    _check_weight_size(out, where, section)
    return out


def _check_weight_size(weights, where: str, section: _Section) -> None:
    """No weight above :data:`MAX_WEIGHT` (the symmetrised matrices and the costs would overflow long before
    anything else noticed)."""
    big = np.flatnonzero(np.abs(np.asarray(weights, dtype=float)) > MAX_WEIGHT)
    if big.size:
        section.fail(f"{where} must be at most {MAX_WEIGHT:g} {_WHY_WEIGHT}, got {np.ravel(weights)[big[0]]:g}")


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
    except ValueError as exc:  # an integer of more digits than Python converts (sys.get_int_max_str_digits)
        raise ConfigError(f"{source} cannot be read: {str(exc).split(';')[0]}.") from None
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
            else:  # a float option: finite, and an integer too large for a float is refused here, not overflowed
                values[name] = _as_number(value, where, section)
                continue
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


def _check_fits(source: str, size: resources.PlanSize, timing: _Section, doc: dict, dt_adjustable: bool) -> None:
    """Refuse, naming the key, a config whose solves or grid evaluation need more memory than the machine has
    available (:mod:`rh_ddp.resources`); called before the problem is built or anything rolled out."""
    available = resources.available_bytes()
    if available is None:
        return
    have = f"more than the {resources.format_bytes(available)} this machine has available"
    need = resources.plan_bytes(size)
    if need > available:
        if size.vertices > 1 and resources.plan_bytes(dataclasses.replace(size, vertices=1)) <= available:
            raise ConfigError(
                f"{source}: [disturbance] has nd = {size.nd} components, so D has 2^{size.nd} = "
                f"{resources.format_count(size.vertices)} vertices, each rolled out at every line-search trial, and "
                f"the RH-DDP solve needs about {resources.format_bytes(need)}, {have}; disturb fewer velocity "
                f"coordinates.")
        default = "" if timing.has("horizon") else " (the default)"
        raise ConfigError(
            f"{source}: [timing] horizon = {_int_text(size.horizon)}{default} needs about "
            f"{resources.format_bytes(need)} for the solves, {have}; use a shorter horizon"
            f"{' or a larger dt' if dt_adjustable else ''}.")
    need = resources.evaluation_bytes(size)
    if need > available:
        given = isinstance(doc.get("evaluation"), dict) and "grid" in doc["evaluation"]
        raise ConfigError(
            f"{source}: [evaluation] grid = {_int_text(size.grid)}{'' if given else ' (the default)'} means "
            f"{_int_text(size.grid)}^{size.nd} = {resources.format_count(size.grid_rollouts)} closed-loop rollouts "
            f"of n = {_int_text(size.horizon)} steps, which need about {resources.format_bytes(need)}, {have}; use a "
            f"smaller grid or a shorter horizon.")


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
        timing.fail(f"[timing] horizon must exceed the reset step m = {m}, got {_int_text(horizon)}")
    n = horizon if horizon is not None else (walker.PAPER_HORIZON if scenario == "paper"
                                             else m + walker.SWING_POST_IMPACT_STEPS)

    dist = _Section(doc.get("disturbance", {}), "disturbance", source, ("lower", "upper"))
    lower = dist.numbers("lower", walker.ND, [-walker.PAPER_D_BOUND] * walker.ND, " (the walker's nd)")
    upper = dist.numbers("upper", walker.ND, [walker.PAPER_D_BOUND] * walker.ND, " (the walker's nd)")
    _check_disturbance_range(dist, ["scale"] * walker.ND, [walker.NOMINAL_VELOCITY_FACTOR] * walker.ND, lower,
                             upper)
    grid = _evaluation_grid(doc, source)
    _check_fits(source, resources.PlanSize(n, walker.NX, walker.NX, walker.NU, walker.ND, 2 ** walker.ND, grid),
                timing, doc, dt_adjustable=False)
    box = DisturbanceSet.box(lower, upper)

    init = _Section(doc.get("initial_state", {}), "initial_state", source, ("x0",))
    x0 = init.numbers("x0", walker.NX, None, f" (nq + nv = {walker.NQ} + {walker.NV})")
    if x0 is not None:  # q = (hip x, hip z, θ1, θ2), then their rates
        far = [i for i in (0, 1) if abs(x0[i]) > MAX_DISTANCE]
        fast = [i for i in range(walker.NQ, walker.NX) if abs(x0[i]) > MAX_SPEED]
        if far:
            init.fail(f"[initial_state] x0[{far[0]}] (the hip position) must be within ±{MAX_DISTANCE:g} "
                      f"{_WHY_DISTANCE}, got {x0[far[0]]:g}")
        if fast:
            init.fail(f"[initial_state] x0[{fast[0]}] must be within ±{MAX_SPEED:g} {_WHY_SPEED}, got {x0[fast[0]]:g}")

    costs = _Section(doc.get("costs", {}), "costs", source, ("weights",))
    weights = costs.table("weights")
    unknown = [k for k in weights if k not in walker.PAPER_WEIGHTS]
    if unknown:
        costs.fail(f"unknown weight {unknown[0]!r} in [costs] weights; known: {', '.join(walker.PAPER_WEIGHTS)}")
    weights = {k: _as_number(v, f"[costs] weights.{k}", costs) for k, v in weights.items()}
    for k, v in weights.items():
        _check_weight_size(v, f"[costs] weights.{k}", costs)
    if any(v < 0 for v in weights.values()):
        costs.fail("[costs] weights must be non-negative")
    if weights.get("torque", 1.0) <= 0:
        costs.fail("[costs] weights.torque must be positive (the control weight R must be definite)")

    fall = _Section(doc.get("fall", {}), "fall", source, ("min_hip_height",))
    hip = fall.number("min_hip_height", walker.FALL_HIP_HEIGHT, bound=MAX_DISTANCE, why=_WHY_DISTANCE)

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
    _check_costs_at_x0(problem, source, [(init, "x0")], state=[], control=[(costs, "weights")],
                       terminal=[(costs, "weights")])
    warm = (lambda p: walker.swing_warm_start(p)) if warm_name == "natural_step" else (lambda p: None)

    def visual():
        from .viz.meshcat import walker_visual

        return walker_visual()

    return PlanConfig(
        source=source, text=text, base_dir=base_dir, robot_label=f"two_link_walker ({scenario})", problem=problem,
        nominal_problem=problem.with_disturbances(DisturbanceSet.nominal(box.nd)), dt=walker.DT,
        hs_options=hs_opts, rh_options=rh_opts, rh_warm_start=rh_warm, grid_points=grid,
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
    actuated = _actuated_joints(robot, model, legged)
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
    for key, frames in (("before", before), ("after", after), ("impact", impact)):
        for frame in frames:
            _frame_of(contacts, key, frame, model, legged)
    missing = [f for f in impact if f not in after]
    if missing:
        contacts.fail(f"[contacts] impact frame {missing[0]!r} must also be in [contacts] after")
    if not impact:
        contacts.fail("[contacts] impact must name at least one frame")
    contact_type = contacts.string("type", "3d", choices=("3d", "6d", legged.PLANAR_XZ))
    projection = contacts.string("projection", "keep", choices=("keep", "energy"))
    ground = contacts.number("ground_height", 0.0, bound=MAX_DISTANCE, why=_WHY_DISTANCE)
    touchdown = contacts.boolean("touchdown_constraint", None)
    omega = contacts.number("baumgarte_omega", legged.BAUMGARTE_OMEGA, minimum=0.0)

    timing = _Section(doc.get("timing", {}), "timing", source, ("dt", "horizon", "reset_step"))
    dt = timing.number("dt", positive=True, maximum=MAX_DT, why=_WHY_DT)
    horizon = timing.integer("horizon", minimum=2)
    m = timing.integer("reset_step", minimum=1)
    if m >= horizon:
        timing.fail(f"[timing] reset_step must be smaller than horizon = {_int_text(horizon)}, got {_int_text(m)}")
    if omega * dt >= 1.0:
        contacts.fail(f"[contacts] baumgarte_omega = {omega:g} rad/s with [timing] dt = {dt:g} s gives "
                      f"baumgarte_omega·dt = {omega * dt:.3g}, but the explicit Euler step of the contacts' "
                      f"stabilisation needs it below 1 (it multiplies a contact's velocity error by "
                      f"1 − 2·ω_b·dt = {1 - 2 * omega * dt:.3g}); use dt below {1 / omega:.3g} s or "
                      f"baumgarte_omega below {1 / dt:.3g} rad/s")

    dist = _Section(doc.get("disturbance", {}), "disturbance", source,
                    ("coordinates", "kinds", "nominal", "lower", "upper"))
    coords_raw = dist.raw("coordinates")
    if not isinstance(coords_raw, list) or not coords_raw:
        dist.fail("[disturbance] coordinates must be a non-empty list (one entry per component of d)")
    coordinates, component_of = [], {}
    for j, entry in enumerate(coords_raw):
        entry = entry if isinstance(entry, list) else [entry]
        if not entry or any(isinstance(i, bool) or not isinstance(i, int) for i in entry):
            dist.fail(f"[disturbance] coordinates[{j}] must be a velocity index or a non-empty list of them, "
                      f"got {_describe(coords_raw[j])}")
        bad = [i for i in entry if not 0 <= i < nv]
        if bad:
            dist.fail(f"[disturbance] coordinates[{j}] has index {_int_text(bad[0])} outside the velocity's "
                      f"0..{nv - 1}")
        for i in entry:
            if i in component_of:
                dist.fail(f"[disturbance] coordinates[{j}] repeats velocity index {i} of coordinates[{component_of[i]}]"
                          f": each velocity coordinate takes one component of d")
            component_of[i] = j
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
    _check_disturbance_range(dist, kinds, nominal, lower, upper)
    contact_rows = legged.CONTACT_ROWS[contact_type] * len(after)
    if projection == "keep" and contact_rows <= nv < contact_rows + len(component_of):
        dist.fail(f"[disturbance] coordinates keeps {len(component_of)} velocity coordinates through the impact and "
                  f"the {len(after)} contacts of [contacts] after hold {contact_rows} velocity rows: together more "
                  f"than nv = {nv}, so [contacts] projection = 'keep' has no solution; disturb fewer coordinates or "
                  f"use projection = 'energy'")
    grid = _evaluation_grid(doc, source)
    _check_fits(source, resources.PlanSize(horizon, nq + nv, ndx, nu, nd, 2 ** nd, grid), timing, doc,
                dt_adjustable=True)
    box = DisturbanceSet.box(lower, upper)  # DisturbanceSetError if 0 is not in it
    disturbance = legged.VelocityDisturbance(coordinates, kinds, nominal)

    def configuration(section: _Section, key: str) -> np.ndarray:
        value = section.raw(key, None)
        where = section.where(key) if section.has(key) else f"{section.where(key)} (its default)"
        if value is None:
            q = rm.reference("standing")
        elif isinstance(value, str):
            if value not in rm.references:
                known = ", ".join(map(repr, rm.references)) or "none"
                section.fail(f"{section.where(key)} {value!r} is not a reference configuration of the model "
                             f"(known: {known}); give a name or a list of nq = {nq} numbers")
            q = rm.references[value].copy()
        else:
            q = section.numbers(key, nq, what=f" (nq = {nq})")
        return _checked_configuration(q, where, section, model)

    init = _Section(doc.get("initial_state", {}), "initial_state", source,
                    ("x0", "configuration", "velocity", "base_offset", "lift_to_touchdown"))
    common = dict(dt=dt, actuation=actuated, baumgarte_omega=omega, contact_type=contact_type)
    x0_keys = [(init, "x0"), (init, "configuration"), (init, "velocity"), (init, "base_offset")]
    if init.has("x0"):
        others = [k for k in init.data if k != "x0"]
        if others:
            init.fail(f"[initial_state] x0 gives the whole state; drop {others[0]}")
        x0 = init.numbers("x0", nq + nv, what=f" (nq + nv = {nq} + {nv})")
        _checked_configuration(x0[:nq], "[initial_state] x0", init, model)
        fast = np.flatnonzero(np.abs(x0[nq:]) > MAX_SPEED)
        if fast.size:
            init.fail(f"[initial_state] x0[{nq + fast[0]}] (velocity coordinate {fast[0]}) must be within "
                      f"±{MAX_SPEED:g} {_WHY_SPEED}, got {x0[nq + fast[0]]:g}")
    else:
        q0 = configuration(init, "configuration")
        v0 = init.numbers("velocity", nv, np.zeros(nv), f" (nv = {nv})", bound=MAX_SPEED, why=_WHY_SPEED)
        offset = init.numbers("base_offset", 3, np.zeros(3), bound=MAX_DISTANCE, why=_WHY_DISTANCE)
        lift = init.boolean("lift_to_touchdown", False)
        if (init.has("base_offset") or lift) and not floating:
            init.fail("[initial_state] base_offset and lift_to_touchdown need a floating base")
        q0 = q0.copy()
        if floating and init.has("base_offset"):
            q0[:3] += offset
            _checked_configuration(q0, "[initial_state] configuration + base_offset", init, model)
        x0 = np.concatenate([q0, v0])
        if lift:
            if before:
                init.fail("[initial_state] lift_to_touchdown needs a free flight before the impact "
                          "([contacts] before = [])")
            flight = legged.ContactDynamics(model, (), anchors=None, **common)
            x = _zero_torque_motion(flight, x0, m, init, "the zero-torque flight of [initial_state] lift_to_touchdown",
                                    [(timing, "dt"), (timing, "reset_step")] + x0_keys)
            # the flight is invariant to a vertical translation, so the lift is exact
            x0[2] += ground - legged.frame_positions(model, x[:nq], impact)[:, 2].mean()
            _checked_configuration(x0[:nq], f"the configuration [initial_state] lift_to_touchdown lifts to (a "
                                            f"free flight of [timing] reset_step = {m} steps of dt = {dt:g} s down to "
                                            f"[contacts] ground_height = {ground:g})", init, model)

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
    v_ref = costs.numbers("reference_velocity", nv, np.zeros(nv), f" (nv = {nv})", bound=MAX_SPEED, why=_WHY_SPEED)
    base_xy = costs.raw("reference_base_xy", None)
    x0_checked = np.asarray(x0, dtype=float)
    if base_xy is not None:
        if not floating:
            costs.fail("[costs] reference_base_xy needs a floating base")
        if base_xy == "touchdown":
            mode = (legged.ContactDynamics.anchored_at(model, before, x0_checked, **common) if before
                    else legged.ContactDynamics(model, (), anchors=None, **common))
            x = _zero_torque_motion(mode, x0_checked, m, costs, "the zero-torque motion from x0 that [costs] "
                                    "reference_base_xy = 'touchdown' follows",
                                    [(timing, "dt"), (timing, "reset_step"), (contacts, "before"),
                                     (contacts, "baumgarte_omega")] + x0_keys)
            q_ref[:2] = x[:2]
            _checked_configuration(q_ref, "[costs] reference_configuration with reference_base_xy = 'touchdown'",
                                   costs, model)
        elif isinstance(base_xy, list):
            q_ref[:2] = _as_numbers(base_xy, "[costs] reference_base_xy", costs, 2, bound=MAX_DISTANCE,
                                    why=_WHY_DISTANCE)
        else:
            costs.fail(f"[costs] reference_base_xy must be 'touchdown' or [x, y], got {_describe(base_xy)}")
    u_ref_raw = costs.raw("control_reference", None)
    if u_ref_raw is None:
        u_ref = np.zeros(nu)
    elif u_ref_raw == "static":
        with np.errstate(all="ignore"):
            try:
                u_ref = np.asarray(legged.static_torques(model, q_ref, after, actuated, contact_type=contact_type),
                                   dtype=float)
            except np.linalg.LinAlgError:  # the least-squares SVD did not converge: non-finite input
                u_ref = np.full(nu, np.nan)
        if not np.all(np.isfinite(u_ref)):
            costs.fail(f"[costs] control_reference = 'static' gives non-finite torques: the least-norm torques holding "
                       f"{_keys_text([(costs, 'reference_configuration')]) or 'the reference configuration'} at rest "
                       f"on the frames of [contacts] after are not finite")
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
        fall_rule["min_base_height"] = fall.number("min_base_height", bound=MAX_DISTANCE, why=_WHY_DISTANCE)
    if fall.has("max_tilt"):
        fall_rule["max_tilt"] = fall.number("max_tilt", positive=True, maximum=math.pi,
                                            why="rad (π is upside down)")
    if fall_rule and not floating:
        fall.fail("[fall] rules are about the floating base; this robot has none")

    solver, hs_opts, rh_opts = _solver_options(doc, source, ("warm_start", "warm_start_gains", "rh_warm_start"))
    warm_name = solver.string("warm_start", "zeros", choices=("zeros", "pd"))
    gains = solver.numbers("warm_start_gains", 2, np.array(DEFAULT_PD_GAINS), " ([kp, kd])")
    if np.any(gains < 0):
        solver.fail(f"[solver] warm_start_gains must be non-negative (a PD that pulls towards the reference), got "
                    f"[{gains[0]:g}, {gains[1]:g}]")
    if solver.has("warm_start_gains") and warm_name != "pd":
        solver.fail("[solver] warm_start_gains applies only to warm_start = 'pd'")
    rh_warm = solver.string("rh_warm_start", "result", choices=("result", "controls"))

    problem = legged.legged_problem(
        rm, before, after, impact, disturbance=disturbance, d_lower=lower, d_upper=upper, x0=x0,
        horizon=horizon, dt=dt, reset_step=m, robust=True, projection=projection, Q=Q, R=np.diag(r), Qf=Qf,
        x_ref=np.concatenate([q_ref, v_ref]), u_ref=u_ref, frame_targets=frame_targets,
        terminal_frame_targets=terminal_frame_targets, touchdown_constraint=touchdown, ground_height=ground,
        baumgarte_omega=omega, actuation=actuated, contact_type=contact_type)
    reference_keys = [(costs, k) for k in ("reference_configuration", "reference_velocity", "reference_base_xy")]
    _check_costs_at_x0(problem, source, x0_keys,
                       state=[(costs, "state_weights"), (costs, "frame_targets")] + reference_keys,
                       control=[(costs, "control_weights"), (costs, "control_reference")],
                       terminal=[(costs, "terminal_weights"), (costs, "terminal_frame_targets")] + reference_keys)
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
        rh_options=rh_opts, rh_warm_start=rh_warm, grid_points=grid, warm_start=warm,
        visual=visual, falls=_fall_rule(**fall_rule) if fall_rule else None, fall_rule=fall_rule)


# -- checks shared by the model robots' keys -----------------------------------------------------------------------
def _actuated_joints(robot: _Section, model, legged) -> list | None:
    """``[robot] actuated_joints``: None (every joint but a free-flyer root) or a non-empty list of the model's own
    joints; an unknown name gets its close matches."""
    names = robot.strings("actuated_joints", None)
    if names is None:
        return None
    if not names:
        robot.fail("[robot] actuated_joints is empty: name the joints the motors drive, or leave the key out to "
                   "actuate every joint but a free-flyer root")
    joints = list(model.names)[1:]  # names[0] is the universe
    root = joints[0] if legged.has_free_flyer(model) else None
    for name in names:
        if name == root:
            robot.fail(f"[robot] actuated_joints names the free-flyer root joint {name!r}, which no motor drives")
        if name not in joints:
            hint = legged._did_you_mean(name, [j for j in joints if j != root])
            robot.fail(f"[robot] actuated_joints names {name!r}, which is not a joint of the model{hint}")
    return names


def _frame_of(section: _Section, key: str, frame: str, model, legged) -> None:
    """A frame name of ``section``'s ``key`` must be in the model: the model's error (with its close matches),
    naming the key."""
    from .errors import ModelLoadError

    try:
        legged.frame_id(model, frame)
    except ModelLoadError as exc:
        raise ModelLoadError(f"{section.where(key)}: {exc}") from None  # parse_config prefixes the file


def _checked_configuration(q, where: str, section: _Section, model) -> np.ndarray:
    """The one check of every configuration a config reads (x0's q, ``configuration``, ``reference_configuration``,
    what a lift or a touchdown reference makes of them): nq finite numbers, a free-flyer base within
    :data:`MAX_DISTANCE` of the origin, and the normalised coordinates of every joint that has them (a free-flyer's
    or spherical joint's quaternion, an unbounded revolute or planar joint's (cos θ, sin θ)) of unit norm, joint by
    joint with Pinocchio's ``isNormalized``."""
    import pinocchio as pin

    q = np.asarray(q, dtype=float)
    bad = np.flatnonzero(~np.isfinite(q))
    if bad.size:
        section.fail(f"{where}[{bad[0]}] must be finite, got {q[bad[0]]}")
    if model.njoints > 1 and model.joints[1].shortname() == "JointModelFreeFlyer":
        far = np.flatnonzero(np.abs(q[:3]) > MAX_DISTANCE)
        if far.size:
            section.fail(f"{where}[{far[0]}] (the base position) must be within ±{MAX_DISTANCE:g} {_WHY_DISTANCE}, "
                         f"got {q[far[0]]:g}")
    neutral = pin.neutral(model)
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        if joint.nq == joint.nv:
            continue  # no normalised coordinates (revolute with limits, prismatic, ...)
        lo, hi = joint.idx_q, joint.idx_q + joint.nq
        probe = neutral.copy()
        probe[lo:hi] = q[lo:hi]
        if pin.isNormalized(model, probe, UNIT_NORM_TOL):
            continue
        quaternion = "FreeFlyer" in joint.shortname() or "Spherical" in joint.shortname()
        start = hi - (4 if quaternion else 2)
        what = "quaternion (x, y, z, w)" if quaternion else "(cos θ, sin θ)"
        section.fail(f"{where}[{start}:{hi}], the {what} of joint {model.names[jid]!r}, must have unit norm, got norm "
                     f"{np.linalg.norm(q[start:hi]):.6g}")
    return q


def _check_disturbance_range(dist: _Section, kinds: list, nominal, lower: np.ndarray, upper: np.ndarray) -> None:
    """nominal + d on every side of the box: a scale within ±:data:`MAX_SCALE`, an offset within
    ±:data:`MAX_SPEED`."""
    nominal = np.broadcast_to(np.asarray([1.0 if k == "scale" else 0.0 for k in kinds] if nominal is None
                                         else nominal, dtype=float), (len(kinds),))
    for j, kind in enumerate(kinds):
        limit, why = ((MAX_SCALE, "(a larger factor on a post-impact velocity is no uncertainty of an impact)")
                      if kind == "scale" else (MAX_SPEED, _WHY_SPEED))
        for name, d in (("lower", lower[j]), ("upper", upper[j])):
            with np.errstate(over="ignore"):
                value = nominal[j] + d
            if not abs(value) <= limit:
                dist.fail(f"[disturbance] {name}[{j}] = {d:g} makes the {kind} nominal + d = {value:g} on the "
                          f"post-impact velocity; it must be within ±{limit:g} {why}")


def _keys_text(keys: list) -> str:
    """The keys of ``keys`` ((section, key) pairs) the file gives, for a message: "[timing] dt = 0.05, [costs]
    state_weights" (scalar values shown)."""
    parts = []
    for section, key in keys:
        if section.has(key):
            value = section.data[key]
            shown = isinstance(value, (int, float, str)) and not isinstance(value, bool)
            parts.append(f"{section.where(key)} = {_describe(value).split(' ', 2)[-1]}" if shown
                         else section.where(key))
    return ", ".join(parts)


def _zero_torque_motion(mode, x0: np.ndarray, steps: int, section: _Section, what: str, keys: list) -> np.ndarray:
    """x_steps of the zero-torque motion from x0 in ``mode``; refused, naming ``keys``, at the first non-finite state
    (the model itself would only say "x contains NaN or Inf" at the next step)."""
    x, u = x0, np.zeros(mode.nu)
    with np.errstate(all="ignore"):
        for k in range(steps):
            x = mode.step(x, u)
            if not np.all(np.isfinite(x)):
                section.fail(f"{what} becomes non-finite at step {k + 1} of {steps}: check "
                             f"{_keys_text(keys) or 'the model'}")
    return x


def _check_costs_at_x0(problem: HybridProblem, source: str, x0_keys: list, state: list, control: list,
                       terminal: list) -> None:
    """The costs the first rollout starts with must be finite: the running cost's state terms at x0 (with u = u_ref),
    the running cost at x0 with zero controls (the warm starts' first control), the terminal cost at x0; a
    non-finite one is refused naming the keys it is computed from."""
    rc, tc, x0 = problem.running_cost, problem.terminal_cost, problem.x0
    u_ref = getattr(rc, "u_ref", np.zeros(problem.nu))
    with np.errstate(all="ignore"):
        values = (("the running cost at x0 and u = u_ref", float(rc.value(x0, u_ref)), state),
                  ("the running cost at x0 and u = 0", float(rc.value(x0, np.zeros(problem.nu))), control),
                  ("the terminal cost at x0", float(tc.value(x0)), terminal))
    for what, value, keys in values:
        if not math.isfinite(value):
            named = _keys_text(keys + x0_keys)
            raise ConfigError(f"{source}: {what} is {value}, not a finite number: check "
                              f"{named or 'the weights and x0'}.")


def _frame_targets(costs: _Section, key: str, model, legged) -> list:
    entries = costs.raw(key, [])
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        costs.fail(f"[costs] {key} must be an array of tables {{frame = ..., target = [x, y, z], weight = ...}}")
    out = []
    for i, entry in enumerate(entries):
        sub = _Section(entry, f"costs.{key}[{i}]", costs.source, ("frame", "target", "weight"))
        frame = sub.string("frame")
        _frame_of(sub, "frame", frame, model, legged)
        target = sub.numbers("target", 3, bound=MAX_DISTANCE, why=_WHY_DISTANCE)
        weight = sub.raw("weight", 1.0)
        where = f"[{sub.name}] weight"
        if isinstance(weight, list):
            if len(weight) != 3 or not all(isinstance(row, list) for row in weight):
                sub.fail(f"{where} must be a number or a 3x3 list of lists")
            weight = np.array([_as_numbers(row, where, sub, 3) for row in weight])
            _check_weight_size(weight, where, sub)
            scale = max(float(np.abs(weight).max()), 1e-300)
            with np.errstate(all="ignore"):
                symmetric = np.allclose(weight, weight.T, rtol=0, atol=1e-9 * scale)
                lowest = np.linalg.eigvalsh(0.5 * (weight + weight.T)).min() if symmetric else 0.0
            if not symmetric or lowest < -1e-9 * scale:
                sub.fail(f"{where} must be a symmetric positive semi-definite 3x3 matrix")
        else:
            weight = _as_number(weight, where, sub)
            if weight < 0:
                sub.fail(f"{where} must be non-negative, got {weight:g}")
            _check_weight_size(weight, where, sub)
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
            if not np.all(np.isfinite(x)):
                break  # a reset or step returned NaN: keep the controls so far, the solver's rollout reports where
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
