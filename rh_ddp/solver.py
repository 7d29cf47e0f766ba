"""The solver's earlier module, kept so that ``from rh_ddp.solver import ...`` keeps working: the names now live in
:mod:`rh_ddp.solvers` (:mod:`~rh_ddp.solvers.base`: options, statuses, results; :mod:`~rh_ddp.solvers.lse`: the
paper's RH-DDP, :class:`DDPSolver`; :mod:`~rh_ddp.solvers.entry`: :func:`solve`)."""

from .derivatives import Derivatives
from .solvers.base import (POLICIES, ROBUST_MODELS, IterationInfo, SolveResult, SolverOptions, SolverStatus,
                           VerboseLog)
from .solvers.entry import solve, uses_epigraph, warm_policy
from .solvers.lse import DDPSolver

__all__ = ["POLICIES", "ROBUST_MODELS", "DDPSolver", "Derivatives", "IterationInfo", "SolveResult",
           "SolverOptions", "SolverStatus", "VerboseLog", "solve", "uses_epigraph", "warm_policy"]
