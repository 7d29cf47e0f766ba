"""Reading one TOML table of a config: typed getters whose refusals are one sentence naming the file and the key,
and the limits every value is held to.

:class:`Table` wraps one section of the parsed TOML document: it rejects the keys it does not know (naming the
known ones), and each getter checks a type, a length or a range (:data:`MAX_DT`, :data:`MAX_DISTANCE`, ...)
and raises :class:`ConfigError` ("solo.toml: [timing] dt must be at most 0.1 s (...), got 1e+06.").
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import RhDdpError

DEFAULT_GRID = 11
#: [solver] warm_start_gains: "auto", the PD of :func:`rh_ddp.legged.pd_warm_start` scaled to each joint's inertia
DEFAULT_PD_GAINS = "auto"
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
#: How far (m) a contact frame may be from ``[contacts] ground_height`` at x0 and still count as on the ground (a
#: frame of ``before``), or start below it (a frame of ``impact``): 1 cm, beyond a foot's rounding and far below
#: the error of a ground height copied from the wrong robot or posture.
GROUND_TOL = 0.01
#: Tolerance on a unit quaternion's (or a unit complex number's) norm, as Pinocchio's ``isNormalized`` takes it.
UNIT_NORM_TOL = 1e-6
# the unit and the reason of a range, for its message: "must be at most 0.1 s (explicit Euler ...)"
WHY_DT = "s (explicit Euler on a robot's dynamics: a longer step outlasts its joints' and contacts' time scales)"
WHY_DISTANCE = "m of the origin (plan a task far away in a local frame)"
WHY_SPEED = "m/s or rad/s (far beyond any legged robot)"
WHY_WEIGHT = "(a weight w makes an error of 1/√w cost 1)"

#: The default of a key that has none.
REQUIRED = object()


class ConfigError(RhDdpError, ValueError):
    """A config file is missing, does not parse, has an unknown key, or a value of the wrong type or shape."""


class Table:
    """One TOML table: keys are taken with a type check; a key not in ``known`` is refused on creation."""

    def __init__(self, data, name: str, source: str, known: tuple[str, ...]):
        self.name, self.source, self.known = name, source, known
        if not isinstance(data, dict):
            self.fail(f"[{name}] must be a table, got {describe(data)}")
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

    def raw(self, key: str, default=REQUIRED):
        if key not in self.data:
            if default is REQUIRED:
                self.fail(f"{self.where(key)} is required")
            return default
        return self.data[key]

    def string(self, key, default=REQUIRED, choices=None):
        value = self.raw(key, default)
        if key not in self.data:
            return value
        if not isinstance(value, str):
            self.fail(f"{self.where(key)} must be a string, got {describe(value)}")
        if choices is not None and value not in choices:
            self.fail(f"{self.where(key)} must be one of {', '.join(map(repr, choices))}, got {value!r}")
        return value

    def boolean(self, key, default=REQUIRED):
        value = self.raw(key, default)
        if key in self.data and not isinstance(value, bool):
            self.fail(f"{self.where(key)} must be true or false, got {describe(value)}")
        return value

    def integer(self, key, default=REQUIRED, minimum=None):
        value = self.raw(key, default)
        if key not in self.data:
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(f"{self.where(key)} must be an integer, got {describe(value)}")
        if minimum is not None and value < minimum:
            self.fail(f"{self.where(key)} must be >= {minimum}, got {int_text(value)}")
        return value

    def number(self, key, default=REQUIRED, minimum=None, positive=False, maximum=None, bound=None, why=""):
        """A finite number; ``positive``: > 0; ``minimum``/``maximum``: inclusive; ``bound``: |value| <= bound;
        ``why``: the unit and the reason of the range, for the message (``WHY_DT``)."""
        value = self.raw(key, default)
        if key not in self.data:
            return value
        value = as_number(value, self.where(key), self, bound, why)
        if positive and not value > 0:
            self.fail(f"{self.where(key)} must be positive, got {value:g}")
        if minimum is not None and value < minimum:
            self.fail(f"{self.where(key)} must be >= {minimum:g}, got {value:g}")
        if maximum is not None and value > maximum:
            self.fail(f"{self.where(key)} must be at most {maximum:g} {why}".rstrip() + f", got {value:g}")
        return value

    def numbers(self, key, length=None, default=REQUIRED, what="", bound=None, why=""):
        value = self.raw(key, default)
        if key not in self.data:
            return value
        return as_numbers(value, self.where(key), self, length, what, bound, why)

    def strings(self, key, default=REQUIRED):
        value = self.raw(key, default)
        if key not in self.data:
            return value
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            self.fail(f"{self.where(key)} must be a list of strings, got {describe(value)}")
        if len(set(value)) != len(value):
            self.fail(f"{self.where(key)} repeats a name: {value}")
        return list(value)

    def table(self, key) -> dict:
        value = self.raw(key, {})
        if not isinstance(value, dict):
            self.fail(f"{self.where(key)} must be a table, got {describe(value)}")
        return value


def describe(value) -> str:
    """A short description of a TOML value for an error message: its kind and (abridged) value."""
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return f"a list of {len(value)} item(s)"
    kind = {bool: "the boolean", int: "the integer", float: "the number", str: "the string"}.get(type(value), "")
    text = repr(value) if not isinstance(value, bool) else str(value).lower()
    return f"{kind} {text if len(text) <= 60 else text[:57] + '...'}".strip()


def int_text(value: int) -> str:
    """An integer for a message, abridged when it is long (a 400-digit horizon does not fill the terminal)."""
    if value.bit_length() <= 80:
        return str(value)
    return f"an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits"


def as_number(value, where: str, table: Table, bound=None, why="") -> float:
    """A finite float (an int too large for a float is refused, not overflowed); ``bound``: |value| <= bound."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        table.fail(f"{where} must be a number, got {describe(value)}")
    try:
        number = float(value)
    except OverflowError:  # an integer beyond float range
        table.fail(f"{where} is too large, got {int_text(value)}")
    if not math.isfinite(number):
        table.fail(f"{where} must be finite, got {value}")
    if bound is not None and abs(number) > bound:
        table.fail(f"{where} must be within ±{bound:g} {why}".rstrip() + f", got {number:g}")
    return number


def as_numbers(value, where: str, table: Table, length=None, what="", bound=None, why="") -> np.ndarray:
    if not isinstance(value, list):
        table.fail(f"{where} must be a list of numbers, got {describe(value)}")
    if length is not None and len(value) != length:
        table.fail(f"{where} must have {length} numbers{what}, got {len(value)}")
    return np.array([as_number(v, f"{where}[{i}]", table, bound, why) for i, v in enumerate(value)], dtype=float)


def as_matrix(value, where: str, table: Table, rows: int, columns: int, what: str = "") -> np.ndarray:
    """A list of ``rows`` lists of ``columns`` finite numbers."""
    if not isinstance(value, list) or len(value) != rows or not all(isinstance(row, list) for row in value):
        table.fail(f"{where} must be a list of {rows} lists of {columns} numbers{what}")
    return np.array([as_numbers(row, f"{where}[{i}]", table, columns, what) for i, row in enumerate(value)])


def check_weight_size(weights, where: str, table: Table) -> None:
    """No weight above :data:`MAX_WEIGHT` (the symmetrised matrices and the costs would overflow long before
    anything else noticed)."""
    big = np.flatnonzero(np.abs(np.asarray(weights, dtype=float)) > MAX_WEIGHT)
    if big.size:
        table.fail(f"{where} must be at most {MAX_WEIGHT:g} {WHY_WEIGHT}, got {np.ravel(weights)[big[0]]:g}")


def check_psd(matrix: np.ndarray, where: str, table: Table) -> None:
    """A symmetric positive semi-definite weight matrix (to a relative 1e-9), each entry within MAX_WEIGHT."""
    check_weight_size(matrix, where, table)
    scale = max(float(np.abs(matrix).max()), 1e-300)
    with np.errstate(all="ignore"):
        symmetric = np.allclose(matrix, matrix.T, rtol=0, atol=1e-9 * scale)
        lowest = np.linalg.eigvalsh(0.5 * (matrix + matrix.T)).min() if symmetric else 0.0
    if not symmetric or lowest < -1e-9 * scale:
        n = len(matrix)
        table.fail(f"{where} must be a symmetric positive semi-definite {n}x{n} matrix")


def weight_diagonal(value, size: int, where: str, table: Table, blocks: dict | None = None) -> np.ndarray:
    """A diagonal weight (size,): a number (all entries), a list of ``size`` numbers, or a table of named blocks
    (``blocks``: name -> width; a missing block weighs 0); non-negative, each at most :data:`MAX_WEIGHT`."""
    if isinstance(value, dict):
        if blocks is None:
            table.fail(f"{where} cannot be a table here; give a number or a list of {size} numbers")
        unknown = [k for k in value if k not in blocks]
        if unknown:
            table.fail(f"unknown block {unknown[0]!r} in {where}; known blocks: {', '.join(blocks)}")
        diag = []
        for name, width in blocks.items():
            entry = value.get(name, 0.0)
            if isinstance(entry, list):
                block = as_numbers(entry, f"{where}.{name}", table, width, " (the block's size)")
            else:
                block = [as_number(entry, f"{where}.{name}", table)] * width
            check_weight_size(block, f"{where}.{name}", table)
            diag.extend(block)
        out = np.array(diag)
    elif isinstance(value, list):
        out = as_numbers(value, where, table, size)
    else:
        out = np.full(size, as_number(value, where, table))
    if np.any(out < 0):
        table.fail(f"{where} must be non-negative")
    check_weight_size(out, where, table)
    return out


def weight_matrix(value, size: int, where: str, table: Table, blocks: dict | None = None) -> np.ndarray:
    """A weight matrix (size, size): a list of ``size`` lists of ``size`` numbers (the whole matrix, symmetric
    positive semi-definite: a weight on a combination of coordinates such as the walker's (2θ1 − θ2)²), or a
    diagonal as :func:`weight_diagonal` reads it."""
    if isinstance(value, list) and value and all(isinstance(row, list) for row in value):
        matrix = as_matrix(value, where, table, size, size, f" (the whole {size}x{size} matrix)")
        check_psd(matrix, where, table)
        return matrix
    return np.diag(weight_diagonal(value, size, where, table, blocks))


def check_known_sections(doc: dict, known: tuple[str, ...], source: str, kind: str) -> None:
    unknown = [k for k in doc if k not in known]
    if unknown:
        raise ConfigError(f"{source}: unknown section or key {unknown[0]!r} for {kind}; "
                          f"known sections: {', '.join(known)}.")


def keys_text(keys: list) -> str:
    """The keys of ``keys`` ((table, key) pairs) the file gives, for a message: "[timing] dt = 0.05, [costs]
    state_weights" (scalar values shown)."""
    parts = []
    for table, key in keys:
        if table.has(key):
            value = table.data[key]
            shown = isinstance(value, (int, float, str)) and not isinstance(value, bool)
            parts.append(f"{table.where(key)} = {describe(value).split(' ', 2)[-1]}" if shown else table.where(key))
    return ", ".join(parts)
