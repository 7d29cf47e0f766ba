r"""Robust Hybrid DDP, Algorithms 1–3 of the paper; HS-DDP is the same solver with D = {0}.

One iteration:

1. **Backward pass** (Algorithm 1) along the trajectory of the worst vertex w of the last forward pass:
   :func:`rh_ddp.riccati.riccati_step` at every continuous step, :func:`rh_ddp.riccati.reset_step` at the reset
   (eq. 11 when D = {0}, eqs. 17–24 otherwise). If some Q_uu + μI is not positive definite, μ is raised and the
   pass restarts (Levenberg–Marquardt).
2. **Forward pass** (Algorithm 2): for ε = 1, ½, ¼, ... roll the policy ū + εκ + K(x ⊖ x̄) out under every vertex
   d_i through the full reset and accept the first ε satisfying the Armijo condition on the worst-case cost,

   .. math::  \max_i J(x_0, \bar u; d_i) \le J_{\max}^{\text{prev}} - b\,\Delta V(\epsilon), \qquad
              \Delta V(\epsilon) = -(\epsilon \textstyle\sum\kappa^\top Q_u + \epsilon^2 \sum \tfrac12 \kappa^\top Q_{uu}\kappa)

   with the paper's b = 0.5 and backtracking factor c = 0.5 (eq. 25; we scale the expected reduction with ε, the
   usual Armijo form, so short steps can be accepted). The worst vertex's trajectory goes to the next backward pass.
3. **α annealing** (§4.3): Theorem 1 only bounds an iteration's increase of the worst case by log(v)/α, so when an
   accepted reduction falls below log(v)/α — or no step is accepted — the surrogate at this α has nothing more to
   give, and α is multiplied by ``alpha_growth`` (up to ``alpha_max``).

Stopping: *converged* when, at α = α_max (always, for D = {0}), the expected reduction or the accepted one is
below ``tol``·(1 + |J|); *max-iterations* at the cap; *failed* (with a reason) when the regularisation exceeds its
maximum or the model returns NaN/Inf where no smaller step avoids it. In every case the result holds the last
iterate that was accepted, never a NaN; when the model returns NaN or Inf the message names the step and the model
(:func:`rh_ddp.rollout.first_non_finite`: "the reset (ImpactReset) at step 12 returned NaN or Inf from a finite
state x_12 ..."), for rollouts and for Jacobians alike.

The initial trajectory is the rollout of the warm start under every vertex (Algorithm 3, line 3, rolled out
under all vertices rather than d_nom alone, so that J_max^prev is the true worst case from the first iteration).
The warm start is U_WS (controls, open loop) or a policy / result (with its gains and constraint multipliers).

Beyond the paper: step constraints (a switching surface at the reset, terminal equalities) by an augmented-
Lagrangian outer loop (:mod:`rh_ddp.constraints`), and ``SolverOptions.adaptive_beta``, a trust-region-like scale
η on β (off by default; with it, an accepted step is still a decrease of the true worst case, but one taken with
η < 1 is not covered by Theorem 1). Gains, Jacobians and value derivatives live in the tangent space of the
problem's state (:mod:`rh_ddp.state`), so floating bases work on their manifold.

Backends (``SolverOptions.backend``): ``"numba"`` (the default) runs the backward pass as one compiled sweep on
each side of the reset (:func:`rh_ddp.kernels.riccati_sweep`, for any model: it takes the stacked derivatives)
with the reset's update between them (its worst case, eqs. 22–24, compiled too:
:func:`rh_ddp.kernels.worst_case_value`), and, for linear dynamics with an affine reset and the quadratic costs of
:mod:`rh_ddp.costs`, rolls out and costs all vertices in one compiled call
(:class:`rh_ddp.rollout.LinearQuadraticRollout`); other models use the generic rollout. ``"numpy"`` is the plain
reference (:func:`rh_ddp.riccati.riccati_step` step by step, :func:`rh_ddp.rollout.simulate`). Both give the same
iterates up to rounding (tests/test_fast_path.py: 1e-10). Without numba installed, ``"numba"`` falls back to
``"numpy"`` with a warning.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import warnings
from dataclasses import dataclass, field, fields
from enum import Enum
from typing import Callable

import numpy as np

from .errors import OptionError, ProblemDefinitionError, ShapeError
from .constraints import AugmentedLagrangian, ConstraintOptions
from .lse import BETA_RULES
from .problem import HybridProblem, as_finite_array
from .riccati import reset_step, riccati_step
from .rollout import LinearQuadraticRollout, Policy, first_non_finite, hold_finite, simulate, trajectory_costs

BACKENDS = ("numba", "numpy")


_LINE_SEARCH_FAILED = "the line search found no decrease"


class SolverStatus(str, Enum):
    CONVERGED = "converged"
    MAX_ITERATIONS = "max-iterations"
    FAILED = "failed"


@dataclass(frozen=True)
class SolverOptions:
    """Every knob of the solver, with the paper's constants as defaults where it gives them."""

    beta_rule: str = "tight"        # "tight" (exact over-approximation condition) or "paper" (eq. 24)
    alpha0: float = 1.0             # initial LSE tightness α
    alpha_growth: float = 10.0      # annealing factor (§4.3)
    alpha_max: float = 1e4          # last α; log(v)/α_max is the surrogate's remaining gap
    max_iter: int = 200
    tol: float = 1e-9               # relative tolerance on expected and accepted reductions
    armijo_b: float = 0.5           # b of eq. (10)/(25)
    backtrack_c: float = 0.5        # c: ε <- c ε
    min_step: float = 2.0 ** -12    # smallest ε tried
    reg_init: float = 1e-9          # μ, Levenberg–Marquardt on Q_uu
    reg_min: float = 1e-9
    reg_max: float = 1e9
    reg_factor: float = 10.0
    backend: str = "numba"          # "numba" (compiled fast path) or "numpy" (the plain reference)
    # Scale β by η ∈ (0, 1], adapted like a trust region: η shrinks tenfold after a full step that did better than
    # the model predicted (the over-approximation was needlessly conservative) and grows back tenfold after a
    # shortened or rejected step. η = 1 always (False) is the paper's Theorem-1-safe model, which can crawl when the
    # softmax saturates far from the balance of the vertices (β ~ |ΔB|²/gap); the line search on the true worst case
    # keeps every accepted iterate a decrease either way.
    adaptive_beta: bool = False

    def __post_init__(self):
        if self.backend not in BACKENDS:
            raise OptionError(f"backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}.")
        if self.beta_rule not in BETA_RULES:
            raise OptionError(f"beta_rule must be one of {', '.join(BETA_RULES)}, got {self.beta_rule!r}.")
        positive = ("alpha0", "alpha_max", "tol", "min_step", "reg_max", "reg_factor")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise OptionError(f"solver option {name} must be a positive finite number, got {v!r}.")
        if self.alpha_growth <= 1.0:
            raise OptionError(f"alpha_growth must be > 1, got {self.alpha_growth!r}.")
        if self.alpha0 > self.alpha_max:
            raise OptionError(f"alpha0 ({self.alpha0}) must not exceed alpha_max ({self.alpha_max}).")
        if not (0.0 < self.armijo_b < 1.0 and 0.0 < self.backtrack_c < 1.0):
            raise OptionError("armijo_b and backtrack_c must lie in (0, 1).")
        if int(self.max_iter) != self.max_iter or self.max_iter < 0:
            raise OptionError(f"max_iter must be a non-negative integer, got {self.max_iter!r}.")
        if not (0.0 <= self.reg_min <= self.reg_init <= self.reg_max):
            raise OptionError("regularisation must satisfy 0 <= reg_min <= reg_init <= reg_max.")

    @classmethod
    def from_mapping(cls, values: dict) -> "SolverOptions":
        """Options from a dict (a config file), rejecting unknown names."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise OptionError(f"unknown solver option(s): {', '.join(unknown)}; known: {', '.join(sorted(known))}.")
        return cls(**values)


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

    @property
    def policy(self) -> Policy:
        return Policy(self.xs, self.us, self.Ks)

    @property
    def worst_d(self) -> np.ndarray:
        return self.vertices[self.worst_vertex]

    @property
    def converged(self) -> bool:
        return self.status is SolverStatus.CONVERGED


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


class _Iterate:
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
        value = np.asarray(value, dtype=float)
        self._costs = np.where(np.isnan(value), np.inf, value)
        self._w = int(np.argmax(self._costs))
        self._J = float(self._costs[self._w])

    @property
    def finite(self) -> bool:
        return bool(np.all(np.isfinite(self._costs)) and np.all(np.isfinite(self.X)))

    @property
    def w(self) -> int:
        return self._w

    @property
    def J(self) -> float:
        return self._J


_numba_available: bool | None = None


def _resolve_backend(backend: str) -> str:
    """The backend that will run: "numba" falls back to "numpy" (with one warning) where numba cannot be imported."""
    global _numba_available
    if backend != "numba":
        return backend
    if _numba_available is None:
        try:
            from . import kernels  # noqa: F401  (imports numba; compiled code loads from the on-disk cache)
            _numba_available = True
        except ImportError as exc:
            warnings.warn(f"numba is not available ({exc}); rh_ddp's solver uses its numpy backend.",
                          RuntimeWarning, stacklevel=3)
            _numba_available = False
    return "numba" if _numba_available else "numpy"


class _BackwardPass:
    """Algorithm 1 along one trajectory; the scratch space (stacked gains) lives here, not in the problem."""

    def __init__(self, problem: HybridProblem, backend: str = "numba", al: AugmentedLagrangian | None = None):
        self.problem = problem
        self.al = al
        self.backend = _resolve_backend(backend)
        n, ndx, nu = problem.horizon, problem.ndx, problem.nu
        self.Ks = np.zeros((n, nu, ndx))  # gains act on tangent vectors x ⊖ x̄ (ndx = nx for a Euclidean state)
        self.kappas = np.zeros((n, nu))
        self.beta = 0.0
        self._constants = None  # the compiled path's trajectory-independent derivatives, built on first use

    def _constant_derivatives(self):
        """For the compiled path: (f_x, f_u) of every step when every mode is exactly a LinearDynamics, and
        (l_xx, l_uu, l_ux) when the running cost is exactly a QuadraticRunningCost, as C-contiguous stacks built
        once (they do not depend on the trajectory); None where they do."""
        from .costs import QuadraticRunningCost
        from .problem import LinearDynamics

        p = self.problem
        n = p.horizon
        f = None
        if all(type(mode) is LinearDynamics for mode in p.modes):
            f = self._stack_jacobians(np.zeros((n + 1, p.nx)), np.zeros((n, p.nu)))
        hess = None
        if type(p.running_cost) is QuadraticRunningCost:
            _, _, l_xx, l_uu, l_ux = p.running_cost.derivatives(np.zeros((n, p.nx)), np.zeros((n, p.nu)))
            hess = tuple(np.ascontiguousarray(a, dtype=float) for a in (l_xx, l_uu, l_ux))
        return f, hess

    def _stack_jacobians(self, xs, us):
        """Dynamics Jacobians of every continuous step in one call per mode (zero at reset steps)."""
        p = self.problem
        n = p.horizon
        f_x = np.zeros((n, p.ndx, p.ndx))
        f_u = np.zeros((n, p.ndx, p.nu))
        bounds = [0] + [ev.step for ev in p.events] + [n]
        for j, mode in enumerate(p.modes):
            lo = bounds[j] + (1 if j > 0 else 0)
            hi = bounds[j + 1]
            if hi > lo:
                f_x[lo:hi], f_u[lo:hi] = mode.jacobians_along(xs[lo:hi], us[lo:hi])
        return f_x, f_u

    def run(self, xs, us, d_w, dd, alpha, beta_rule, mu, beta_scale=1.0):
        """Fill Ks, kappas; return (dV1, dV2), or None if Q_uu + μI failed to be positive definite."""
        if self.backend == "numba":
            return self._run_compiled(xs, us, d_w, dd, alpha, beta_rule, mu, beta_scale)
        p = self.problem
        n = p.horizon
        resets = {ev.step: ev for ev in p.events}
        l_x, l_u, l_xx, l_uu, l_ux = p.running_cost.derivatives(xs[:n], us)
        V_x, V_xx = p.terminal_cost.derivatives(xs[n])
        if self.al:
            V_x, V_xx = self.al.add_to_value(n, xs[n], V_x, V_xx)  # terminal equality constraints
        f_x, f_u = self._stack_jacobians(xs, us)
        _check_derivatives(p, (l_x, l_u, l_xx, l_uu, l_ux), (f_x, f_u), V_x, V_xx)
        self.beta = 0.0
        dV1 = dV2 = 0.0
        for k in range(n - 1, -1, -1):
            if k in resets:
                P_x, P_d = resets[k].reset.jacobians(xs[k], d_w)
                _check_reset_jacobians(resets[k].reset, k, P_x, P_d)
                rs = reset_step(P_x, P_d, V_x, V_xx, dd, alpha, beta_rule, beta_scale=beta_scale)
                V_x, V_xx = rs.V_x, rs.V_xx
                if self.al:  # the switching surface g(x_m) = 0 acts on the pre-reset state
                    V_x, V_xx = self.al.add_to_value(k, xs[k], V_x, V_xx)
                if rs.worst_case is not None:
                    self.beta = rs.worst_case.beta
                self.Ks[k] = 0.0
                self.kappas[k] = 0.0
                continue
            st = riccati_step(l_x[k], l_u[k], l_xx[k], l_uu[k], l_ux[k], f_x[k], f_u[k], V_x, V_xx, mu)
            if st is None:
                return None
            self.kappas[k], self.Ks[k] = st.kappa, st.K
            V_x, V_xx = st.V_x, st.V_xx
            dV1 += st.dV1
            dV2 += st.dV2
        if not (math.isfinite(dV1) and math.isfinite(dV2)):
            raise _NonFinite("the backward pass produced NaN or Inf")
        return dV1, dV2

    def _run_compiled(self, xs, us, d_w, dd, alpha, beta_rule, mu, beta_scale=1.0):
        """The same recursion as :meth:`run`'s loop: one compiled sweep (eqs. 6–8) per continuous segment, the reset
        update (eq. 11 or 17–24, its worst case compiled too) between them. Derivatives that do not depend on
        the trajectory (linear dynamics, quadratic-cost Hessians) are built once per solve."""
        from .kernels import dims, riccati_sweep, worst_case_value

        p = self.problem
        n = p.horizon
        if self._constants is None:
            self._constants = self._constant_derivatives()
        f_const, hess_const = self._constants
        c = np.ascontiguousarray
        if hess_const is not None:
            rc = p.running_cost  # QuadraticRunningCost.derivatives' gradients, without rebuilding the Hessians
            l_x, l_u = 2.0 * (xs[:n] - rc.x_ref) @ rc.Q, 2.0 * (us - rc.u_ref) @ rc.R
            l_xx, l_uu, l_ux = hess_const
        else:
            l_x, l_u, l_xx, l_uu, l_ux = p.running_cost.derivatives(xs[:n], us)
            l_xx, l_uu, l_ux = (c(a, dtype=float) for a in (l_xx, l_uu, l_ux))
        l_x, l_u = c(l_x, dtype=float), c(l_u, dtype=float)
        f_x, f_u = f_const if f_const is not None else self._stack_jacobians(xs, us)
        V_x, V_xx = p.terminal_cost.derivatives(xs[n])
        if self.al:
            V_x, V_xx = self.al.add_to_value(n, xs[n], V_x, V_xx)  # terminal equality constraints
        _check_derivatives(p, (l_x, l_u, l_xx, l_uu, l_ux), None if f_const is not None else (f_x, f_u), V_x, V_xx)
        self.beta = 0.0
        V_x, V_xx = np.array(V_x, dtype=float), np.array(V_xx, dtype=float)  # updated in place by the sweep
        dV = np.zeros(2)
        nx_t, nu_t = dims(p.ndx), dims(p.nu)
        hi = p.horizon
        for ev in reversed(p.events):
            k = ev.step
            if riccati_sweep(l_x, l_u, l_xx, l_uu, l_ux, f_x, f_u, V_x, V_xx, k + 1, hi, mu, self.Ks, self.kappas,
                             dV, nx_t, nu_t) >= 0:
                return None
            P_x, P_d = ev.reset.jacobians(xs[k], d_w)
            _check_reset_jacobians(ev.reset, k, P_x, P_d)
            rs = reset_step(P_x, P_d, V_x, V_xx, dd, alpha, beta_rule, worst_case_value, beta_scale)
            V_x, V_xx = rs.V_x, rs.V_xx
            if self.al:  # the switching surface g(x_m) = 0 acts on the pre-reset state
                V_x, V_xx = self.al.add_to_value(k, xs[k], V_x, V_xx)
            V_x, V_xx = np.array(V_x, dtype=float), np.array(V_xx, dtype=float)
            if rs.worst_case is not None:
                self.beta = rs.worst_case.beta
            self.Ks[k] = 0.0
            self.kappas[k] = 0.0
            hi = k
        if riccati_sweep(l_x, l_u, l_xx, l_uu, l_ux, f_x, f_u, V_x, V_xx, 0, hi, mu, self.Ks, self.kappas, dV, nx_t,
                         nu_t) >= 0:
            return None
        dV1, dV2 = float(dV[0]), float(dV[1])
        if not (math.isfinite(dV1) and math.isfinite(dV2)):
            raise _NonFinite("the backward pass produced NaN or Inf")
        return dV1, dV2


class _NonFinite(Exception):
    pass


def _first_bad_step(*stacks) -> int | None:
    """The first k at which any of the stacks (each (T, ...)) holds NaN or Inf, or None."""
    bad = None
    for a in stacks:
        a = np.asarray(a, dtype=float)
        rows = np.flatnonzero(~np.isfinite(a.reshape(a.shape[0], -1)).all(axis=1)) if a.ndim and a.shape[0] else []
        if len(rows) and (bad is None or rows[0] < bad):
            bad = int(rows[0])
    return bad


def _check_derivatives(problem: HybridProblem, cost_derivatives, jacobians, V_x, V_xx) -> None:
    """_NonFinite naming the first node whose derivatives are NaN or Inf: the stage dynamics' Jacobians (f_x, f_u)
    or the running cost's derivatives at a step, or the terminal cost's."""
    if jacobians is not None:
        k = _first_bad_step(*jacobians)
        if k is not None:
            j = sum(1 for ev in problem.events if ev.step < k)
            raise _NonFinite(f"the Jacobians of the stage dynamics of mode {j} ({type(problem.modes[j]).__name__}) "
                             f"at step {k} are NaN or Inf")
    k = _first_bad_step(*cost_derivatives)
    if k is not None:
        raise _NonFinite(f"the running cost's derivatives at step {k} are NaN or Inf")
    if not (np.all(np.isfinite(V_x)) and np.all(np.isfinite(V_xx))):
        raise _NonFinite("the terminal cost's derivatives are NaN or Inf")


def _check_reset_jacobians(reset, k: int, P_x, P_d) -> None:
    if not (np.all(np.isfinite(P_x)) and np.all(np.isfinite(P_d))):
        raise _NonFinite(f"the Jacobians of the reset ({type(reset).__name__}) at step {k} are NaN or Inf")


def _rollout_all(problem, policy, vertices, kappas=None, step=0.0, fast: LinearQuadraticRollout | None = None,
                 al: AugmentedLagrangian | None = None) -> _Iterate:
    """Roll out under every vertex and cost; ``fast`` (the compiled linear-quadratic rollout) when it applies.

    With constraints, the costs include the augmented-Lagrangian terms (the merit the line search compares)."""
    if fast is not None:
        it = _Iterate(*fast(policy, vertices, kappas, step))
    else:
        X, U = simulate(problem, policy, vertices, kappas, step)
        it = _Iterate(X, U, trajectory_costs(problem, X, U))
    if al:  # the constraint terms of the rollouts that stayed finite (a user's g may refuse NaN states)
        ok = np.all(np.isfinite(it.X), axis=(1, 2))
        extra = np.full(len(ok), np.inf)
        if ok.any():
            extra[ok] = al.values(it.X[ok])
        it.costs = it.costs + extra
    return it


def _divergence_note(problem: HybridProblem, D: np.ndarray, diverged) -> str:
    """The clause the line search's failure message gets when a trial step diverged ('; the step 0.25 gave NaN or
    Inf (<where>)'), or an empty string."""
    if diverged is None:
        return ""
    eps, trial = diverged
    node = first_non_finite(problem, trial.X, trial.U, D)
    return f"; the step {eps:g} gave NaN or Inf" + (f" ({node.what})" if node is not None else "")


def _vertices(problem: HybridProblem) -> np.ndarray:
    if not problem.events:
        return np.zeros((1, 1))
    return problem.events[0].disturbances.vertices


def solve(problem: HybridProblem, us_init=None, options: SolverOptions | None = None,
          callback: Callable[[IterationInfo], None] | list | None = None, verbose: bool = False,
          constraint_options: ConstraintOptions | None = None) -> SolveResult:
    """Solve problem (3) by RH-DDP (HS-DDP if the disturbance set is {0}; classical DDP with no reset).

    ``us_init`` is the warm start: controls (n, nu), Algorithm 3's U_WS, rolled out open loop (zeros by default);
    or a :class:`Policy` (or a :class:`SolveResult`), rolled out with its gains — what an unstable robot needs,
    since a plan replayed open loop under another disturbance falls. ``callback`` is called with an
    :class:`IterationInfo` after every iteration (a list of callables is accepted); ``verbose`` adds
    :class:`VerboseLog` on stderr. A problem with step constraints is solved by an augmented-Lagrangian outer
    loop (:mod:`rh_ddp.constraints`) around the DDP; the iteration cap counts DDP iterations over all of it.
    """
    opts = options or SolverOptions()
    if len(problem.events) > 1:
        raise ProblemDefinitionError(
            f"this solver handles at most one reset event, the problem has {len(problem.events)}.")
    n, nu = problem.horizon, problem.nu
    warm_multipliers = None
    if isinstance(us_init, SolveResult):
        if us_init.multipliers is not None:
            warm_multipliers = (us_init.multipliers, us_init.penalty)
        us_init = us_init.policy
    if isinstance(us_init, Policy):
        if us_init.us.shape != (n, nu) or us_init.xs.shape != (n + 1, problem.nx) or \
                us_init.Ks.shape != (n, nu, problem.ndx):
            raise ShapeError(
                f"the warm-start policy has xs {us_init.xs.shape}, us {us_init.us.shape}, Ks {us_init.Ks.shape}; "
                f"this problem needs ({n + 1}, {problem.nx}), ({n}, {nu}), ({n}, {nu}, {problem.ndx}).")
        for name in ("xs", "us", "Ks"):
            if not np.all(np.isfinite(getattr(us_init, name))):
                raise ShapeError(f"the warm-start policy's {name} holds NaN or Inf; give a finite policy, a result of "
                                 f"this version's solve (never NaN) or controls.")
        warm = Policy(us_init.xs.copy(), us_init.us.copy(), us_init.Ks.copy())
    else:
        us0 = np.zeros((n, nu)) if us_init is None else as_finite_array(us_init, (n, nu), "the initial controls us_init")
        # open loop: zero gains, and any valid reference states (x0; zeros are no quaternion)
        warm = Policy(np.tile(problem.x0, (n + 1, 1)), us0.copy(), np.zeros((n, nu, problem.ndx)))
    for ev in problem.events:
        warm.us[ev.step] = 0.0
        warm.Ks[ev.step] = 0.0
    callbacks = [] if callback is None else (list(callback) if isinstance(callback, (list, tuple)) else [callback])
    if verbose:
        callbacks.append(VerboseLog())
    if not problem.constraints:
        return _solve_ddp(problem, warm, opts, callbacks, None, opts.alpha0, 0)

    # Augmented-Lagrangian outer loop: DDP with λ, ρ fixed, then the multiplier and penalty update.
    t_start = time.perf_counter()
    al = AugmentedLagrangian(problem, constraint_options)
    if warm_multipliers is not None and [lam.shape for lam in warm_multipliers[0]] == [lam.shape for lam in al.lams]:
        al.lams = [np.array(lam, dtype=float) for lam in warm_multipliers[0]]
        al.rho = max(al.rho, float(warm_multipliers[1]))
    # Each DDP at fixed multipliers gets a loose tolerance and a share of the iteration budget, so that the
    # multipliers are updated before a flat valley eats the whole budget.
    inner_tol = max(opts.tol, al.options.inner_tol)
    share = max(10, opts.max_iter // 4)
    history: list[IterationInfo] = []
    alpha, violation = opts.alpha0, math.inf
    for outer in range(al.options.max_outer):
        inner = dataclasses.replace(opts, tol=inner_tol, max_iter=min(opts.max_iter, len(history) + share))
        res = _solve_ddp(problem, warm, inner, callbacks, al, alpha, len(history))
        history += res.history
        violation_before, violation = violation, al.violation(res.vertex_xs)
        stalled = res.status is SolverStatus.FAILED and res.message.startswith(_LINE_SEARCH_FAILED)
        if res.status is SolverStatus.FAILED and not stalled:
            break  # NaN or an indefinite Q_uu: nothing an outer iteration can mend
        if violation <= al.options.tol and res.status is not SolverStatus.MAX_ITERATIONS:
            break
        if len(history) >= opts.max_iter:
            break
        if violation > al.options.tol:
            al.update(res.vertex_xs, violation_before)
        warm, alpha = res.policy, res.alpha
    # Report eq. (2) itself, without the augmented-Lagrangian terms, for the returned policy (a policy that never
    # had a finite rollout reproduces its divergence: kept finite as _solve_ddp keeps it).
    X, U = simulate(problem, res.policy, res.vertices)
    costs = trajectory_costs(problem, X, U)
    X, U = hold_finite(X, U)
    w = int(np.argmax(costs))
    status, message = res.status, res.message
    if res.status is not SolverStatus.FAILED and violation > al.options.tol:
        status, message = SolverStatus.MAX_ITERATIONS, (
            f"constraint violation {violation:.3g} above tolerance {al.options.tol:g} after {outer + 1} outer "
            f"iteration(s)")
    elif res.status is not SolverStatus.FAILED:
        message += f"; constraints held to {violation:.2e} after {outer + 1} outer iteration(s)"
    return SolveResult(X[w].copy(), U[w].copy(), res.Ks, res.kappas, float(costs[w]), w, res.vertices, costs, X,
                       status, message, len(history), history, time.perf_counter() - t_start, res.alpha,
                       violation, [lam.copy() for lam in al.lams], al.rho)


def _solve_ddp(problem: HybridProblem, warm: Policy, opts: SolverOptions, callbacks: list,
               al: AugmentedLagrangian | None, alpha0: float, it0: int) -> SolveResult:
    """The DDP iterations (Algorithm 3) at fixed multipliers; iterations are numbered from ``it0``."""
    n, nu = problem.horizon, problem.nu
    t_start = time.perf_counter()
    D = _vertices(problem)
    v = D.shape[0]
    robust = v > 1
    log_v = math.log(v)
    alpha = float(alpha0) if robust else float(opts.alpha_max)
    mu = opts.reg_init
    history: list[IterationInfo] = []
    bp = _BackwardPass(problem, opts.backend, al)
    fast = LinearQuadraticRollout.for_problem(problem) if bp.backend == "numba" else None

    cur = _rollout_all(problem, warm, D, fast=fast, al=al)
    if not cur.finite:  # no iterate to keep: the diverged rollout made finite (SolveResult's docstring)
        node = first_non_finite(problem, cur.X, cur.U, D)
        X, U = hold_finite(cur.X, cur.U)
        w = node.row if node is not None else cur.w
        why = f": {node.what}" if node is not None else ""
        return SolveResult(X[w].copy(), U[w].copy(), warm.Ks.copy(), np.zeros((n, nu)), math.inf, w, D,
                           cur.costs.copy(), X, SolverStatus.FAILED,
                           f"the rollout of the initial controls gives NaN or Inf{why}", 0, history,
                           time.perf_counter() - t_start, alpha)
    # The gains with which the accepted iterate was rolled out: returned with it, so that the result's policy
    # reproduces its vertex costs exactly.
    cur_Ks = warm.Ks.copy()
    eta = 1.0  # the β scale of adaptive_beta

    status, message = SolverStatus.MAX_ITERATIONS, f"reached the iteration cap ({opts.max_iter})"
    it = it0
    while it < opts.max_iter:
        w = cur.w
        xs, us = cur.X[w], cur.U[w]
        dd = D - D[w]
        # Backward pass, raising μ until every Q_uu + μI is positive definite.
        try:
            while True:
                dV = bp.run(xs, us, D[w], dd, alpha, opts.beta_rule, mu, eta)
                if dV is not None:
                    break
                mu = max(mu * opts.reg_factor, opts.reg_min if opts.reg_min > 0 else 1e-12)
                if mu > opts.reg_max:
                    break
        except _NonFinite as exc:
            status, message = SolverStatus.FAILED, str(exc)
            break
        if dV is None:
            status, message = SolverStatus.FAILED, f"Q_uu stayed indefinite up to regularisation {opts.reg_max:g}"
            break
        dV1, dV2 = dV
        expected = -(dV1 + dV2)
        scale = 1.0 + abs(cur.J)
        if expected <= opts.tol * scale:
            if robust and alpha < opts.alpha_max:
                alpha = min(alpha * opts.alpha_growth, opts.alpha_max)
                continue  # nothing to gain at this α: anneal and redo the backward pass (not an iteration)
            status, message = SolverStatus.CONVERGED, "expected reduction below tolerance"
            break

        # Forward pass with backtracking, eq. (25).
        policy = Policy(xs, us, bp.Ks)
        eps, accepted, new, diverged = 1.0, False, None, None
        while eps >= opts.min_step:
            trial = _rollout_all(problem, policy, D, bp.kappas, eps, fast, al)
            if trial.finite:
                if trial.J <= cur.J - opts.armijo_b * (-(eps * dV1 + eps * eps * dV2)):
                    accepted, new = True, trial
                    break
            else:
                diverged = (eps, trial)  # the shortest step that diverged so far, for the failure message
            eps *= opts.backtrack_c
        alpha_used = alpha
        if accepted:
            reduction = cur.J - new.J
            cur = new
            cur_Ks = bp.Ks.copy()
            mu = max(mu / opts.reg_factor, opts.reg_min)
        else:
            reduction, eps = 0.0, 0.0
        info = IterationInfo(it, cur.J, cur.w, alpha_used, eta * bp.beta, expected, reduction, eps, mu, accepted,
                             al.violation(cur.X) if al else 0.0)
        history.append(info)
        for cb in callbacks:
            cb(info)
        it += 1
        if robust and opts.adaptive_beta:
            if accepted and eps == 1.0 and reduction >= expected:
                eta = max(0.1 * eta, 1e-8)
            elif eta < 1.0 and (not accepted or eps < 1.0):
                eta = min(1.0, 10.0 * eta)
                if not accepted:
                    continue  # retry with a more conservative model before annealing α or regularising
        if accepted:
            if robust and alpha < opts.alpha_max and reduction < log_v / alpha:
                alpha = min(alpha * opts.alpha_growth, opts.alpha_max)
            elif (not robust or alpha >= opts.alpha_max) and reduction <= opts.tol * scale:
                status, message = SolverStatus.CONVERGED, "accepted reduction below tolerance"
                break
        else:
            if robust and alpha < opts.alpha_max:
                alpha = min(alpha * opts.alpha_growth, opts.alpha_max)
            else:
                mu = max(mu * opts.reg_factor, 1e-12)
                if mu > opts.reg_max:
                    if expected <= 1e-6 * scale:
                        status, message = SolverStatus.CONVERGED, (
                            "no step decreases the worst case and the expected reduction is negligible")
                    else:
                        status, message = SolverStatus.FAILED, (
                            f"{_LINE_SEARCH_FAILED} (expected {expected:.3g}) up to regularisation "
                            f"{opts.reg_max:g}" + _divergence_note(problem, D, diverged))
                    break

    w = cur.w
    return SolveResult(cur.X[w].copy(), cur.U[w].copy(), cur_Ks, bp.kappas.copy(), cur.J, w, D, cur.costs.copy(),
                       cur.X.copy(), status, message, it - it0, history, time.perf_counter() - t_start, alpha)
