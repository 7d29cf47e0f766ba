r"""Closed-loop rollouts of a DDP policy through the full nonlinear reset, and their cost, eq. (2).

A solved policy is the reference trajectory and its gains, :math:`u_k = \bar u_k + K_k (x_k - \bar x_k)`
(eq. 9b with the feed-forward step already folded into :math:`\bar u`). The solver's forward pass uses the same
rollout with a step :math:`\epsilon\kappa_k` added. Rollouts are batched over disturbances: many values of d
(the vertices in the line search, or a grid over D in evaluation) are simulated in one sweep over time, so a
model with a vectorised ``step_batch`` (a linear system) costs one matrix product per step for all of them.

The only disturbance is the one at the (single) reset event; before it every rollout is the same.

:func:`simulate` and :func:`trajectory_costs` are the reference, for any model. :class:`LinearQuadraticRollout`
is the solver's compiled fast path (:func:`rh_ddp.kernels.rollout_linear_quadratic`) for the problems it
applies to: linear dynamics, an affine reset and the quadratic costs of :mod:`rh_ddp.costs`.

A rollout that diverges is not an error here: a row whose state turns NaN or Inf stays NaN to the end and costs
+inf. :func:`first_non_finite` then says where it happened (which step, which model: the stage dynamics of a mode,
the reset, the policy's control, or a cost), and :func:`hold_finite` turns such rollouts into finite arrays of the
same shapes (the states up to the last finite one, that one held after it) for results that must never hold NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ShapeError
from .problem import HybridProblem, as_finite_array


@dataclass
class Policy:
    """u_k = us[k] + Ks[k] (x_k ⊖ xs[k]): a reference trajectory xs (n+1, nx), us (n, nu), gains Ks (n, nu, ndx).

    ⊖ is the state space's difference (plain subtraction for a Euclidean state, ``pin.difference`` for a floating
    base), so the gains act on tangent vectors."""

    xs: np.ndarray
    us: np.ndarray
    Ks: np.ndarray

    def __post_init__(self):
        self.xs = np.asarray(self.xs, dtype=float)
        self.us = np.asarray(self.us, dtype=float)
        self.Ks = np.asarray(self.Ks, dtype=float)
        n = self.us.shape[0]
        if self.xs.shape[0] != n + 1 or self.Ks.ndim != 3 or self.Ks.shape[:2] != (n, self.us.shape[1]):
            raise ShapeError(
                f"a policy needs xs (n+1, nx), us (n, nu), Ks (n, nu, ndx); got {self.xs.shape}, {self.us.shape}, "
                f"{self.Ks.shape}.")

    @classmethod
    def open_loop(cls, problem: HybridProblem, us) -> "Policy":
        """The open-loop policy of a control sequence (zero gains); xs is the nominal (d = 0) rollout."""
        us = as_finite_array(us, (problem.horizon, problem.nu), "the control sequence us")
        Ks = np.zeros((problem.horizon, problem.nu, problem.ndx))
        xs = np.tile(problem.x0, (problem.horizon + 1, 1))  # any valid states: the gains are zero
        X, _ = simulate(problem, cls(xs, us, Ks), np.zeros((1, _nd(problem))))
        return cls(X[0], us, Ks)


def _nd(problem: HybridProblem) -> int:
    return problem.events[0].disturbances.nd if problem.events else 1


def simulate(problem: HybridProblem, policy: Policy, ds: np.ndarray, kappas: np.ndarray | None = None,
             step: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Roll the policy out from x0 under each disturbance row of ``ds`` (b, nd).

    Returns X (b, n+1, nx) and the applied controls U (b, n, nu); U[:, m] is zero (a reset takes no input). With
    ``kappas`` and ``step`` = ε, the controls are those of the forward pass, eq. (9b). Non-finite states are
    propagated, not raised: the caller decides (the line search rejects such a step).
    """
    n, nx, nu = problem.horizon, problem.nx, problem.nu
    ds = np.atleast_2d(np.asarray(ds, dtype=float))
    b = ds.shape[0]
    resets = {ev.step: ev for ev in problem.events}
    state = problem.state
    X = np.empty((b, n + 1, nx))
    U = np.zeros((b, n, nu))
    X[:, 0] = problem.x0
    x = X[:, 0]
    mode_index = 0
    with np.errstate(all="ignore"):
        for k in range(n):
            if k in resets:
                x = _step_finite_rows(resets[k].reset.apply_batch, x, ds)
                mode_index += 1
            else:
                u = policy.us[k] + state.difference(policy.xs[k], x) @ policy.Ks[k].T
                if kappas is not None and step != 0.0:
                    u = u + step * kappas[k]
                U[:, k] = u
                x = _step_finite_rows(problem.modes[mode_index].step_batch, x, u)
            X[:, k + 1] = x
    return X, U


def _step_finite_rows(fun, x, arg):
    """``fun(x, arg)`` on the rows whose state and input are finite; a diverged row stays NaN, so a model that
    validates its input (and would raise on NaN) never sees one, and the caller rejects that rollout."""
    ok = np.isfinite(x).all(axis=1) & np.isfinite(arg).all(axis=1)
    if ok.all():
        return fun(x, arg)
    out = np.full_like(x, np.nan)
    if ok.any():
        out[ok] = fun(x[ok], arg[ok])
    return out


def trajectory_costs(problem: HybridProblem, X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """Eq. (2) for each of the b trajectories X (b, n+1, nx), U (b, n, nu): stage costs except at resets."""
    n = problem.horizon
    with np.errstate(all="ignore"):
        stage = problem.running_cost.value(X[:, :n], U)  # (b, n)
        keep = np.ones(n, dtype=bool)
        keep[[ev.step for ev in problem.events]] = False
        total = np.asarray(stage[:, keep].sum(axis=1) + problem.terminal_cost.value(X[:, n]), dtype=float)
    return np.where(np.isnan(total), np.inf, total)  # a diverged rollout costs +inf, never NaN


@dataclass
class NonFiniteNode:
    """Where a rollout first became non-finite: step k, the vertex (row) it happened under, and what produced it."""

    step: int
    row: int
    what: str  # one clause, e.g. "the reset (ImpactReset) at step 12 returned NaN or Inf from a finite state"


def first_non_finite(problem: HybridProblem, X: np.ndarray, U: np.ndarray, ds: np.ndarray | None = None
                     ) -> NonFiniteNode | None:
    """The earliest node at which the rollouts X (b, n+1, nx), U (b, n, nu) (of :func:`simulate`, under the
    disturbance rows ``ds``) or their stage costs turned NaN or Inf from finite inputs, or None if all are finite.

    At step k, in the order things are computed: the policy's control u_k (from a finite x_k), the running cost
    l(x_k, u_k), then x_{k+1} from the reset (k = m) or the mode's stage dynamics; after step n - 1, the terminal
    cost. A model may explain itself with an optional ``explain_non_finite(x, arg)`` method returning a clause (for
    instance the contact models name contacts that are singular at x); the clause is appended."""
    n = problem.horizon
    resets = {ev.step: ev for ev in problem.events}
    X, U = np.asarray(X, dtype=float), np.asarray(U, dtype=float)
    bad_x = ~np.isfinite(X).all(axis=-1)
    bad_u = ~np.isfinite(U).all(axis=-1)
    with np.errstate(all="ignore"):
        bad_l = ~np.isfinite(np.asarray(problem.running_cost.value(X[:, :n], U), dtype=float))
        bad_f = ~np.isfinite(np.asarray(problem.terminal_cost.value(X[:, n]), dtype=float))
    bad_u[:, list(resets)] = False  # a reset takes no control and has no stage cost
    bad_l[:, list(resets)] = False
    best = None  # (step, order within the step, row)
    for b in range(X.shape[0]):
        hits = [(k, 0) for k in np.flatnonzero(bad_u[b] & ~bad_x[b, :n])[:1]]
        hits += [(k, 1) for k in np.flatnonzero(bad_l[b] & ~bad_x[b, :n] & ~bad_u[b])[:1]]
        hits += [(k - 1, 2) for k in np.flatnonzero(bad_x[b])[:1]]
        if bad_f[b] and not bad_x[b, n]:
            hits.append((n, 3))
        if hits:
            k, order = min(hits)
            if best is None or (k, order) < best[:2]:
                best = (k, order, b)
    if best is None:
        return None
    k, order, b = best
    after_reset = bool(resets) and k >= min(resets)  # before the reset every rollout is the same
    under = f" under the disturbance d = {np.array2string(np.asarray(ds)[b], precision=4)}" \
        if ds is not None and len(ds) > 1 and after_reset else ""
    if order == 3:
        return NonFiniteNode(n, b, f"the terminal cost is NaN or Inf at the final state{under}")
    x = X[b, k]
    size = f"largest |entry| {np.abs(x).max():.3g}"
    if order == 0:
        return NonFiniteNode(k, b, f"the policy's control at step {k} is NaN or Inf (state x_{k}: {size}){under}")
    if order == 1:
        return NonFiniteNode(k, b, f"the running cost at step {k} is NaN or Inf (state x_{k}: {size}){under}")
    if k in resets:
        model, arg, kind = resets[k].reset, (np.asarray(ds)[b] if ds is not None else None), "reset"
    else:
        j = sum(1 for ev in problem.events if ev.step < k)
        model, arg, kind = problem.modes[j], U[b, k], f"stage dynamics of mode {j}"
    what = f"the {kind} ({type(model).__name__}) at step {k} returned NaN or Inf from a finite state x_{k} ({size})"
    magnitude = np.abs(X[b, :k + 1]).max(axis=-1)
    scale = max(1.0, float(magnitude[0]))
    if magnitude[-1] > 1e6 * scale:  # an unstable rollout overflowed; say where it left the initial state's scale
        start = int(np.argmax(magnitude > 10.0 * scale))
        what += f", after growing without bound from step {start} (an unstable rollout: stiff feedback or a large dt?)"
    explain = getattr(model, "explain_non_finite", None)
    clause = None
    if explain is not None and arg is not None:
        try:
            clause = explain(x, arg)
        except Exception:  # noqa: BLE001 - an explanation must never hide the report itself
            clause = None
    return NonFiniteNode(k, b, what + under + (f": {clause}" if clause else ""))


def hold_finite(X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Finite copies of rollouts X (b, n+1, nx), U (b, n, nu): in each row, the states after the last finite one
    repeat it, the controls after the one applied at it (and any non-finite control) are zero. x0 is finite, so
    every row keeps at least x0; a finite row is unchanged. A held state is a valid state (a unit quaternion), so
    the arrays can seed a policy."""
    X, U = np.array(X, dtype=float), np.array(U, dtype=float)
    bad_x = ~np.isfinite(X).all(axis=-1)
    for b in np.flatnonzero(bad_x.any(axis=1)):
        s = int(np.argmax(bad_x[b]))  # first non-finite state (s >= 1)
        X[b, s:] = X[b, s - 1]
        U[b, s:] = 0.0
    U[~np.isfinite(U)] = 0.0
    return X, U


class LinearQuadraticRollout:
    """Rollouts and their costs, eq. (2), in one compiled sweep, for linear-quadratic hybrid problems.

    :meth:`for_problem` returns None unless every mode is a :class:`~rh_ddp.problem.LinearDynamics`, the (at most
    one) reset an :class:`~rh_ddp.problem.AffineReset`, and the costs exactly the quadratic costs of
    :mod:`rh_ddp.costs` (subclasses may override ``value``, so they take the generic path). Calling it gives the
    same X, U and costs as :func:`simulate` followed by :func:`trajectory_costs`, up to rounding.
    """

    def __init__(self, problem: HybridProblem):
        f64 = lambda a: np.ascontiguousarray(a, dtype=float)
        modes = problem.modes
        if problem.events:
            ev = problem.events[0]
            self.m = int(ev.step)
            self.P, self.E, self.c_reset = f64(ev.reset.P), f64(ev.reset.E), f64(ev.reset.c)
        else:
            self.m = -1
            self.P, self.E, self.c_reset = np.zeros((problem.nx, problem.nx)), np.zeros((problem.nx, 1)), \
                np.zeros(problem.nx)
        self.F = f64(np.stack([mode.F for mode in modes]))
        self.G = f64(np.stack([mode.G for mode in modes]))
        self.c = f64(np.stack([mode.c for mode in modes]))
        rc, tc = problem.running_cost, problem.terminal_cost
        self.Q, self.R, self.x_ref, self.u_ref = f64(rc.Q), f64(rc.R), f64(rc.x_ref), f64(rc.u_ref)
        self.Qf, self.xf_ref = f64(tc.Qf), f64(tc.x_ref)
        self.x0 = f64(problem.x0)
        self.n, self.nx, self.nu = problem.horizon, problem.nx, problem.nu

    @classmethod
    def for_problem(cls, problem: HybridProblem) -> "LinearQuadraticRollout | None":
        from .costs import QuadraticRunningCost, QuadraticTerminalCost
        from .problem import AffineReset, LinearDynamics

        if len(problem.events) > 1:
            return None
        if not all(type(mode) is LinearDynamics for mode in problem.modes):
            return None
        if problem.events and type(problem.events[0].reset) is not AffineReset:
            return None
        if type(problem.running_cost) is not QuadraticRunningCost or \
                type(problem.terminal_cost) is not QuadraticTerminalCost:
            return None
        return cls(problem)

    def __call__(self, policy: Policy, ds: np.ndarray, kappas: np.ndarray | None = None, step: float = 0.0
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """X (b, n+1, nx), U (b, n, nu) and costs (b,) of the policy (with step ε·κ) under each row of ds."""
        from .kernels import dims, rollout_linear_quadratic

        f64 = lambda a: np.ascontiguousarray(a, dtype=float)
        ds = f64(np.atleast_2d(ds))
        b = ds.shape[0]
        X = np.empty((b, self.n + 1, self.nx))
        U = np.empty((b, self.n, self.nu))
        costs = np.empty(b)
        if kappas is None or step == 0.0:
            kappas, step = np.zeros((self.n, self.nu)), 0.0
        rollout_linear_quadratic(self.x0, self.F, self.G, self.c, self.m, self.P, self.E, self.c_reset, ds,
                                 f64(policy.xs), f64(policy.us), f64(policy.Ks), f64(kappas), float(step),
                                 self.Q, self.R, self.x_ref, self.u_ref, self.Qf, self.xf_ref, X, U, costs,
                                 dims(self.nx), dims(self.nu))
        return X, U, costs


@dataclass
class Evaluation:
    """Closed-loop rollouts of one policy under disturbances ``ds`` (g, nd): costs (g,), and trajectories."""

    ds: np.ndarray
    costs: np.ndarray
    xs: np.ndarray
    us: np.ndarray

    @property
    def worst_index(self) -> int:
        return int(np.argmax(self.costs))

    @property
    def worst_cost(self) -> float:
        return float(self.costs[self.worst_index])

    @property
    def worst_d(self) -> np.ndarray:
        return self.ds[self.worst_index]


def evaluate(problem: HybridProblem, policy: Policy, ds) -> Evaluation:
    """Roll ``policy`` out in closed loop through the full reset under every d in ``ds`` (g, nd) and cost it.

    A rollout that diverges keeps its NaN states in ``xs`` (fall rules count it as a fall) and costs +inf."""
    nd = _nd(problem)
    ds = np.atleast_2d(as_finite_array(ds, None, "disturbances"))
    if ds.shape[1] != nd:
        raise ShapeError(f"disturbances must have shape (g, {nd}), got {ds.shape}.")
    X, U = simulate(problem, policy, ds)
    return Evaluation(ds, trajectory_costs(problem, X, U), X, U)
