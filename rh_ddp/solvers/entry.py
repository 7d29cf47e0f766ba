"""The entry point, :func:`solve`: the warm start made a policy (:func:`warm_policy`), and the solver chosen
(:func:`uses_epigraph`): the minimax in epigraph form over the scenario tree (:mod:`rh_ddp.solvers.epigraph`, the
default) or the paper's log-sum-exp RH-DDP (:mod:`rh_ddp.solvers.lse`; HS-DDP when D = {0}, classical DDP without
a reset)."""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..constraints import ConstraintOptions
from ..errors import OptionError, ShapeError
from ..problem import HybridProblem, as_finite_array
from ..rollout import Policy
from .base import IterationInfo, SolveResult, SolverOptions, VerboseLog
from .active_leaves import solve_active
from .epigraph import ScenarioTreeSolver
from .lse import solve_lse
from .options import X0_BOX_NEEDS_EPIGRAPH, solver_for

__all__ = ["solve", "uses_epigraph", "warm_policy"]


#: The options of a solve that is given none (SolverOptions is frozen: one instance serves every such solve, and
#: its checks run once, not at every call).
_DEFAULT_OPTIONS = SolverOptions()


def warm_policy(problem: HybridProblem, warm_start) -> tuple[Policy, tuple | None]:
    """The warm start as a policy (controls are rolled out open loop) and the multipliers it carries."""
    n, nu = problem.horizon, problem.nu
    multipliers = None
    if isinstance(warm_start, SolveResult):
        if warm_start.multipliers is not None:
            multipliers = (warm_start.multipliers, warm_start.penalty)
        warm_start = warm_start.trajectory_policy  # (an adaptive result: its worst vertex's own law)
    if isinstance(warm_start, Policy):
        if warm_start.us.shape != (n, nu) or warm_start.xs.shape != (n + 1, problem.nx) or \
                warm_start.Ks.shape != (n, nu, problem.ndx):
            raise ShapeError(
                f"the warm-start policy has xs {warm_start.xs.shape}, us {warm_start.us.shape}, Ks "
                f"{warm_start.Ks.shape}; this problem needs ({n + 1}, {problem.nx}), ({n}, {nu}), "
                f"({n}, {nu}, {problem.ndx}).")
        for name in ("xs", "us", "Ks"):
            if not np.all(np.isfinite(getattr(warm_start, name))):
                raise ShapeError(f"the warm-start policy's {name} holds NaN or Inf; give a finite policy, a result of "
                                 f"this version's solve (never NaN) or controls.")
        warm = Policy(warm_start.xs.copy(), warm_start.us.copy(), warm_start.Ks.copy())
    else:
        us0 = np.zeros((n, nu)) if warm_start is None else \
            as_finite_array(warm_start, (n, nu), "the warm-start controls").copy()
        # open loop: zero gains, and any valid reference states (x0; zeros are no quaternion)
        xs = np.empty((n + 1, problem.nx))
        xs[:] = problem.x0
        warm = Policy(xs, us0, np.zeros((n, nu, problem.ndx)))
    for k in problem.reset_steps:  # a reset node has no control
        warm.us[k] = 0.0
        warm.Ks[k] = 0.0
    return warm, multipliers


def uses_epigraph(problem: HybridProblem, options: SolverOptions) -> bool:
    """Whether :func:`solve` plans ``problem`` with the scenario tree's minimax SQP (several uncertain resets, or
    one with ``robust_model`` "epigraph", the default) rather than the paper's log-sum-exp RH-DDP
    (:func:`rh_ddp.solvers.options.solver_for`, which refuses options the chosen solver ignores)."""
    uncertain = len(problem.uncertain_resets)
    if problem.x0_box is not None:
        if uncertain == 1 and options.robust_model == "lse":
            raise OptionError(X0_BOX_NEEDS_EPIGRAPH)
        solver_for(options, max(uncertain, 1))  # (the option checks of a robust solve)
        return True
    return solver_for(options, uncertain) == "epigraph"


def solve(problem: HybridProblem, warm_start=None, options: SolverOptions | None = None,
          callback: Callable[[IterationInfo], None] | list | None = None, verbose: bool = False,
          constraint_options: ConstraintOptions | None = None) -> SolveResult:
    """Solve problem (3) robustly: by the minimax SQP in epigraph form (the default), or by the paper's
    log-sum-exp RH-DDP with ``options.robust_model`` "lse" (HS-DDP if the disturbance set is {0}; classical DDP
    with no reset).

    ``warm_start``: controls (n, nu), Algorithm 3's U_WS, rolled out open loop (zeros by default); or a
    :class:`Policy` (or a :class:`SolveResult`), rolled out with its gains — what an unstable robot needs,
    since a plan replayed open loop under another disturbance falls. ``callback`` is called with an
    :class:`IterationInfo` after every iteration (a list of callables is accepted); ``verbose`` adds
    :class:`VerboseLog` on stderr. A problem with step constraints is solved by an augmented-Lagrangian outer
    loop (:mod:`rh_ddp.constraints`) around the DDP; the iteration cap counts DDP iterations over all of it.
    Several uncertain resets, or one with ``options.robust_model`` "epigraph" (the default), are planned by
    :class:`rh_ddp.solvers.epigraph.ScenarioTreeSolver` (:func:`uses_epigraph`; with ``options.scenarios`` "active",
    over reduced trees by :func:`rh_ddp.solvers.active_leaves.solve_active`), the others by
    :func:`rh_ddp.solvers.lse.solve_lse`.
    """
    opts = options or _DEFAULT_OPTIONS
    epigraph = uses_epigraph(problem, opts)  # checks the options against the solver first
    warm, warm_multipliers = warm_policy(problem, warm_start)
    callbacks = [] if callback is None else (list(callback) if isinstance(callback, (list, tuple)) else [callback])
    if verbose:
        callbacks.append(VerboseLog())
    if epigraph and opts.scenarios == "active":  # reduced trees by constraint generation (rh_ddp.solvers.active_leaves)
        return solve_active(problem, warm, warm_multipliers, opts, callbacks, constraint_options)
    if epigraph:  # the minimax SQP over the scenario tree (rh_ddp.solvers.epigraph)
        return ScenarioTreeSolver(problem, opts, callbacks, constraint_options).solve(warm, warm_multipliers)
    return solve_lse(problem, warm, warm_multipliers, opts, callbacks, constraint_options)
