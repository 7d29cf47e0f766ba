"""The exceptions rh-ddp raises for problems in what a user gave it.

Every user-facing mistake (a wrong shape, a disturbance set that does not contain 0, a missing file, an
unknown frame) raises a subclass of :class:`RhDdpError` whose message is one sentence naming the problem
and, where it helps, how to fix it. The command line turns these into one line on stderr and exit status 2.
Numerical trouble inside a solve is *not* an exception: the solver stops with a status and keeps its last
good iterate (see :class:`rh_ddp.SolverStatus`).
"""

from __future__ import annotations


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
