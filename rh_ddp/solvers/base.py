"""What every solver of the package shares: the options (:mod:`rh_ddp.solvers.options`, re-exported here), the
statuses, one iteration's record, the result (built by keyword), the accepted iterate, the line search of eq. (25),
the Levenberg–Marquardt regularisation, the merit of the constraint terms and the augmented-Lagrangian outer loop,
written once for both solvers.

The solvers themselves (:class:`rh_ddp.solvers.lse.DDPSolver`, the paper's log-sum-exp RH-DDP, and
:class:`rh_ddp.solvers.epigraph.ScenarioTreeSolver`, the minimax in epigraph form) import this module and never
each other; :func:`rh_ddp.solvers.entry.solve` chooses between them.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from ..constraints import AugmentedLagrangian
from ..derivatives import NonFinite, all_finite
from ..problem import HybridProblem
from ..rollout import Policy, first_non_finite
from .options import POLICIES, ROBUST_MODELS, SolverOptions

__all__ = ["POLICIES", "ROBUST_MODELS", "IterationInfo", "Iterate", "LevenbergMarquardt", "NonFinite",
           "SolveResult", "SolverOptions", "SolverStatus", "VerboseLog", "armijo_line_search",
           "augmented_lagrangian_loop", "constrained_outcome", "executed_outcome", "line_search_stopped",
           "outer_iterations_done", "with_constraint_merit"]

_LINE_SEARCH_FAILED = "the line search found no decrease"


class SolverStatus(str, Enum):
    """What a solve did: converged; stopped at its iteration cap (with step constraints: also where the cap left
    them above tolerance); failed, the message says why; or converged on the iterate the constraints were judged
    on while the policy it returns (the scenario tree's, compressed into one trajectory with gains) holds its step
    constraints only beyond tolerance (:func:`executed_outcome`)."""

    CONVERGED = "converged"
    MAX_ITERATIONS = "max-iterations"
    FAILED = "failed"
    CONSTRAINTS_VIOLATED = "constraints-violated"


@dataclass
class IterationInfo:
    """What one iteration did; the solver hands it to callbacks and keeps it in the history."""

    iteration: int
    worst_cost: float          # J_max after the iteration
    worst_vertex: int
    alpha: float               # α used in this iteration's backward pass
    beta: float                # β at the reset (0 for D = {0})
    expected_reduction: float  # ΔV(1)
    reduction: float           # accepted J_max^prev − J_max (0 if no step was accepted)
    step: float                # accepted ε (0 if none)
    regularization: float
    accepted: bool
    constraint_violation: float = 0.0  # max |g| of the step constraints on the accepted iterate (0 without any)


@dataclass
class SolveResult:
    """The solution: the worst-case trajectory and its policy, every vertex's cost, the history and a status.

    Never NaN. A solve that fails keeps its last accepted iterate. One that fails before it has any (the rollout of
    the warm start diverges: the message says at which step and in which model) holds that rollout made finite
    with the shapes of a real result (:func:`rh_ddp.rollout.hold_finite`): ``xs`` (and each ``vertex_xs`` row)
    starts at x0 and follows the rollout up to its last finite state, which is then repeated to step n; ``us`` are
    the controls applied up to that state, zero after; ``Ks`` the warm start's gains. ``vertex_costs`` is +inf for
    every vertex whose rollout diverged, and so is ``worst_cost`` (JSON writes it as null). Such a result is a
    valid warm start: it reproduces the same divergence, and a solve from it fails with the same message.
    """

    xs: np.ndarray             # (n+1, nx) trajectory of the worst vertex
    us: np.ndarray             # (n, nu)   its controls (us[m] = 0)
    Ks: np.ndarray             # (n, nu, nx) gains the accepted iterate was rolled out with
    kappas: np.ndarray         # (n, nu)  feed-forward steps of the last backward pass (≈ 0 at convergence)
    worst_cost: float
    worst_vertex: int
    vertices: np.ndarray       # (v, nd)
    vertex_costs: np.ndarray   # (v,)
    vertex_xs: np.ndarray      # (v, n+1, nx)
    status: SolverStatus
    message: str
    iterations: int
    history: list[IterationInfo] = field(default_factory=list)
    solve_time_s: float = 0.0
    alpha: float = 1.0
    constraint_violation: float = 0.0  # max |g| over the step constraints and vertices (0 without constraints)
    multipliers: list | None = None    # the augmented Lagrangian's λ (one array a constraint) and penalty ρ at the
    penalty: float = 0.0               # end: passing this result as a warm start resumes from them
    # SolverOptions.policy "adaptive" (or "auto" choosing it): the policy that adapts to the impact, which is then
    # the one executed (``policy``); xs, us, Ks are its worst vertex's rollout and that vertex's own gains
    adaptive_policy: "ImpactAdaptivePolicy | None" = None
    # a problem with an initial-state box (rh_ddp.initial_state_box): each vertex row's start error δ (v, ndx),
    # x0 ⊕ δ the state it was rolled out from (the rows of one d share its laws); None when x0 is known
    vertex_x0_deltas: np.ndarray | None = None

    @property
    def policy(self) -> "Policy | ImpactAdaptivePolicy":
        """The policy to execute: the adaptive one if the solve chose it, else one trajectory with gains."""
        return self.adaptive_policy if self.adaptive_policy is not None else self.trajectory_policy

    @property
    def trajectory_policy(self) -> Policy:
        """xs, us and Ks as one trajectory with gains (for an adaptive result: its worst vertex's own law)."""
        return Policy(self.xs, self.us, self.Ks)

    @property
    def policy_kind(self) -> str:
        """"adaptive" or "trajectory": which policy class ``policy`` is (SolverOptions.policy)."""
        return "adaptive" if self.adaptive_policy is not None else "trajectory"

    @property
    def worst_d(self) -> np.ndarray:
        return self.vertices[self.worst_vertex]

    @property
    def converged(self) -> bool:
        return self.status is SolverStatus.CONVERGED

    def ended_as_well_as(self, previous: "SolveResult") -> bool:
        """Whether this solve ended at least as well as ``previous``: not failed, and converged where ``previous``
        converged (a re-solve that would replace a plan, :func:`rh_ddp.plan.keeps_round` and
        :func:`rh_ddp.nominal_tie_break.keeps_tie_break`)."""
        return self.status is not SolverStatus.FAILED and (self.converged or not previous.converged)


class VerboseLog:
    """One line an iteration on a stream (stderr by default), in the manner of Crocoddyl's verbose callback."""

    header = (" iter   worst cost     vertex   alpha      beta       expected     reduction    step     reg"
              "      |g|")

    def __init__(self, stream=None, label: str = ""):
        self.stream = stream if stream is not None else sys.stderr
        self.label = label

    def __call__(self, info: IterationInfo) -> None:
        if info.iteration % 20 == 0:
            print((self.label + "\n" if self.label and info.iteration == 0 else "") + self.header, file=self.stream)
        print(f"{info.iteration:5d}  {info.worst_cost:13.6e}  {info.worst_vertex:5d}  {info.alpha:8.2e}  "
              f"{info.beta:9.3e}  {info.expected_reduction:11.4e}  {info.reduction:11.4e}  {info.step:7.4f}  "
              f"{info.regularization:7.1e}  {info.constraint_violation:8.2e}", file=self.stream)


class Iterate:
    """The accepted iterate: rollouts under every vertex, and which one is worst (computed once per costs; a NaN
    cost, a diverged rollout, counts as +inf)."""

    def __init__(self, X: np.ndarray, U: np.ndarray, costs: np.ndarray):
        self.X = X        # (v, n+1, nx)
        self.U = U        # (v, n, nu)
        self.costs = costs

    @property
    def costs(self) -> np.ndarray:
        return self._costs

    @costs.setter
    def costs(self, value: np.ndarray) -> None:
        costs = np.array(value, dtype=float)
        costs[np.isnan(costs)] = np.inf
        self._costs = costs
        self._w = int(costs.argmax())
        self._J = float(self._costs[self._w])

    @property
    def finite(self) -> bool:
        return all_finite(self._costs, self.X)

    @property
    def w(self) -> int:
        return self._w

    @property
    def J(self) -> float:
        return self._J


def armijo_line_search(try_step, J_prev: float, model_decrease, options: "SolverOptions"):
    """Eq. (25), the line search of both solvers: the first ε = 1, c, c², ... whose trial ``try_step(ε)`` (an
    iterate) is finite with J ≤ J_prev − b·``model_decrease(ε)``; returns (trial or None, ε, the shortest diverged
    (ε, trial) or None)."""
    eps, diverged = 1.0, None
    while eps >= options.min_step:
        trial = try_step(eps)
        if trial.finite:
            if trial.J <= J_prev - options.armijo_b * model_decrease(eps):
                return trial, eps, diverged
        else:
            diverged = (eps, trial)  # the shortest step that diverged so far, for the failure message
        eps *= options.backtrack_c
    return None, 0.0, diverged


def line_search_stopped(problem: HybridProblem, expected: float, scale: float, options: "SolverOptions", diverged,
                        ds) -> tuple["SolverStatus", str]:
    """The end of a solve whose line search found no step up to the largest regularisation: converged if the
    expected reduction is negligible, else failed, naming where the shortest diverged trial (rolled out under the
    scenarios ``ds``) first gave NaN or Inf."""
    if expected <= 1e-6 * scale:
        return SolverStatus.CONVERGED, "no step decreases the worst case and the expected reduction is negligible"
    note = ""
    if diverged is not None:
        eps, trial = diverged
        node = first_non_finite(problem, trial.X, trial.U, ds)
        note = f"; the step {eps:g} gave NaN or Inf" + (f" ({node.what})" if node is not None else "")
    return SolverStatus.FAILED, (f"{_LINE_SEARCH_FAILED} (expected {expected:.3g}) up to regularisation "
                                 f"{options.reg_max:g}{note}")


def outer_iterations_done(status: "SolverStatus", message: str, violation: float, al: AugmentedLagrangian,
                          iterations: int, max_iter: int) -> bool:
    """Whether the augmented-Lagrangian outer loop stops after an inner solve: a failure no multiplier update can
    mend (NaN, an indefinite Q_uu; a stalled line search may be), constraints held by a solve that did not run out
    of iterations, or the iteration budget spent."""
    stalled = status is SolverStatus.FAILED and message.startswith(_LINE_SEARCH_FAILED)
    if status is SolverStatus.FAILED and not stalled:
        return True
    if violation <= al.options.tol and status is not SolverStatus.MAX_ITERATIONS:
        return True
    return iterations >= max_iter


def constrained_outcome(status: "SolverStatus", message: str, violation: float, al: AugmentedLagrangian,
                        outer_iterations: int) -> tuple["SolverStatus", str]:
    """The status and message of a constrained solve: max-iterations when the constraints are not held to
    tolerance, else the inner solve's with how well they are held."""
    if status is not SolverStatus.FAILED and violation > al.options.tol:
        return SolverStatus.MAX_ITERATIONS, (
            f"constraint violation {violation:.3g} above tolerance {al.options.tol:g} after {outer_iterations} outer "
            f"iteration(s)")
    if status is not SolverStatus.FAILED:
        message += f"; constraints held to {violation:.2e} after {outer_iterations} outer iteration(s)"
    return status, message


def executed_outcome(status: "SolverStatus", message: str, executed_violation: float,
                     tol: float) -> tuple["SolverStatus", str]:
    """The status and message of a solve whose returned policy is not the iterate the constraints were judged on
    (the scenario tree's policy compressed into one trajectory with gains): a converged solve whose returned
    policy breaks the constraints beyond ``tol`` on the leaves, ``executed_violation``, is constraints-violated
    (it did not run out of iterations), its message naming that violation; otherwise unchanged."""
    if status is SolverStatus.CONVERGED and executed_violation > tol:
        return SolverStatus.CONSTRAINTS_VIOLATED, (
            f"{message}; but the policy returned holds the constraints only to {executed_violation:.3g} on the "
            f"leaves, above the tolerance {tol:g}")
    return status, message


def with_constraint_merit(costs: np.ndarray, X: np.ndarray, values) -> np.ndarray:
    """The merit both line searches compare: the rollouts' costs plus the constraint terms ``values(X_ok, rows)``
    of the rollouts X (b, n+1, nx) that stayed finite (their row indices ``rows``), +inf for the others (a user's g
    may refuse NaN states)."""
    ok = np.all(np.isfinite(X), axis=(1, 2))
    extra = np.full(len(ok), np.inf)
    if ok.any():
        extra[ok] = values(X[ok], np.flatnonzero(ok))
    return costs + extra


def augmented_lagrangian_loop(al: AugmentedLagrangian, options: "SolverOptions", inner, after_update=None):
    """The augmented-Lagrangian outer loop of both solvers, around their iterations at fixed multipliers.

    ``inner(done, cap, tol)`` runs the iterations numbered from ``done`` up to ``cap`` in all at tolerance ``tol``
    and returns (status, message, iterations done, the rollouts X the constraints are measured on); then, unless
    :func:`outer_iterations_done`, the multiplier and penalty update (``al.update``) and ``after_update()``. Each
    inner solve gets a loose tolerance (``inner_tol``) and a share of the iteration budget, so that the multipliers
    are updated before a flat valley eats the whole budget. Returns (status, message, iterations, violation) of the
    whole (:func:`constrained_outcome`)."""
    inner_tol = max(options.tol, al.options.inner_tol)
    share = max(10, options.max_iter // 4)
    done, violation = 0, math.inf
    for outer in range(al.options.max_outer):
        status, message, iterations, X = inner(done, min(options.max_iter, done + share), inner_tol)
        done += iterations
        violation_before, violation = violation, al.violation(X)
        if outer_iterations_done(status, message, violation, al, done, options.max_iter):
            break
        if violation > al.options.tol:
            al.update(X, violation_before)
            if after_update is not None:
                after_update()
    status, message = constrained_outcome(status, message, violation, al, outer + 1)
    return status, message, done, violation


class LevenbergMarquardt:
    """The regularisation μ on Q_uu of both solvers (``self.mu``, ``self.options``)."""

    def increase_regularization(self) -> bool:
        """μ ← μ·factor (from at least 1e-12); False once it exceeds reg_max."""
        self.mu = max(self.mu * self.options.reg_factor, self.options.reg_min if self.options.reg_min > 0 else 1e-12)
        return self.mu <= self.options.reg_max

    def decrease_regularization(self) -> None:
        self.mu = max(self.mu / self.options.reg_factor, self.options.reg_min)

    def regularized(self, backward_pass):
        """``backward_pass()`` (None when some Q_uu + μI is not positive definite) again at a larger μ until it
        succeeds; None past reg_max."""
        while True:
            out = backward_pass()
            if out is not None or not self.increase_regularization():
                return out
