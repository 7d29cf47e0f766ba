"""The exceptions rh-ddp raises for problems in what a user gave it.

Every user-facing mistake (a wrong shape, a disturbance set that does not contain 0, a missing file, an
unknown frame) raises a subclass of :class:`RhDdpError` whose message is one sentence naming the problem
and, where it helps, how to fix it. The command line turns these into one line on stderr and exit status 2.
Numerical trouble inside a solve is *not* an exception: the solver stops with a status and keeps its last
good iterate (see :class:`rh_ddp.SolverStatus`). A check meant for the input that trips on a value the package
computed itself, once the input was checked, is a bug of rh-ddp's and says so (:class:`InternalError`, raised by
:func:`computed`; the command line exits with status 70, not 2).
"""

from __future__ import annotations

import contextlib


class RhDdpError(Exception):
    """Base class of every error caused by the input rh-ddp was given."""


class ShapeError(RhDdpError, ValueError):
    """An array has the wrong shape, dtype, or holds NaN/Inf."""


class DisturbanceSetError(RhDdpError, ValueError):
    """The disturbance polytope is malformed (wrong dimension, or 0 is not inside it)."""


class ProblemDefinitionError(RhDdpError, ValueError):
    """A hybrid problem is inconsistent (reset step out of range, cost weights not definite, ...)."""


class OptionError(RhDdpError, ValueError):
    """An unknown solver option or an option value out of range."""


class ModelLoadError(RhDdpError):
    """A robot model could not be loaded: missing or unparsable URDF, unknown robot or frame name."""


class InternalError(Exception):
    """A check meant for the input tripped on a value rh-ddp computed itself after the input was checked: a bug in
    rh-ddp, not in the input (the command line: one line, exit status 70). Its ``__cause__`` is the error raised."""


#: The errors that name a bad input: raised inside :func:`computed`, they name a computed value instead.
INPUT_ERRORS = (ShapeError, DisturbanceSetError, ProblemDefinitionError, OptionError)


@contextlib.contextmanager
def computed(what: str):
    """The work ``what`` (e.g. "the plan's solves"), run on inputs already checked: an :data:`INPUT_ERRORS` raised
    in it becomes an :class:`InternalError` that says so."""
    try:
        yield
    except INPUT_ERRORS as exc:
        raise InternalError(f"{what} stopped on a check meant for the input, on a value rh-ddp computed itself: "
                            f"{exc} (a bug in rh-ddp, not in the input: please report it with the command and its "
                            f"files).") from exc
