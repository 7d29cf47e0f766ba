r"""Closed-loop rollouts of a DDP policy through the full nonlinear reset, and their cost, eq. (2).

A solved policy is the reference trajectory and its gains, :math:`u_k = \bar u_k + K_k (x_k - \bar x_k)`
(eq. 9b with the feed-forward step already folded into :math:`\bar u`). The solver's forward pass uses the same
rollout with a step :math:`\epsilon\kappa_k` added. Rollouts are batched over disturbances: many values of d
(the vertices in the line search, or a grid over D in evaluation) are simulated in one sweep over time, so a
model with a vectorised ``step_batch`` (a linear system) costs one matrix product per step for all of them.

A disturbance scenario holds one d for each reset node (rows of ``ds``, the reset nodes' columns in node order);
before the first reset node every rollout is the same.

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

from .declared import kept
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
        X, _ = simulate(problem, cls(xs, us, Ks), np.zeros((1, problem.nd)))
        return cls(X[0], us, Ks)


def scenario_rows(ds, nd: int) -> np.ndarray:
    """Disturbance scenarios as rows (b, nd); without a reset node (nd = 0) each row is the empty scenario."""
    ds = np.atleast_2d(np.asarray(ds, dtype=float))
    return np.zeros((ds.shape[0], 0)) if nd == 0 else ds


def simulate(problem: HybridProblem, policy: Policy, ds: np.ndarray, kappas: np.ndarray | None = None,
             step: float = 0.0, starts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Roll the policy out from x0 under each disturbance scenario, the rows of ``ds`` (b, nd); with ``starts``
    (b, nx), row i from starts[i] instead (x0 ⊕ δ_i of an initial-state box, :meth:`HybridProblem.start_states`),
    under the same law.

    ``policy``: a :class:`Policy` or an :class:`rh_ddp.adaptive_policy.ImpactAdaptivePolicy` (whose post-impact
    law depends on the states it measures at each uncertain reset). Returns X (b, n+1, nx) and the applied controls
    U (b, n, nu); U is zero at reset nodes (a reset takes no input). With ``kappas`` and ``step`` = ε, the controls are those of the forward pass, eq. (9b). Non-finite
    states are propagated, not raised: the caller decides (the line search rejects such a step).
    """
    n, nx, nu = problem.horizon, problem.nx, problem.nu
    ds = scenario_rows(ds, problem.nd)
    b = ds.shape[0]
    state = problem.state
    bounds = problem.u_bounds
    X = np.empty((b, n + 1, nx))
    U = np.zeros((b, n, nu))
    X[:, 0] = problem.x0 if starts is None else np.asarray(starts, dtype=float).reshape(b, nx)
    x = X[:, 0]
    # a policy that adapts to the impacts (rh_ddp.adaptive_policy) keeps per-rollout weights over its branches,
    # updated from the states it measures before and after each uncertain reset
    adapts = not isinstance(policy, Policy)
    weights = policy.start(b) if adapts else None
    with np.errstate(all="ignore"):
        for seg in problem.segments:
            node = seg.node
            if not node.has_control:
                x_before = x
                x = _step_finite_rows(node.propagate, x, None, ds[:, seg.columns])
                X[:, seg.lo + 1] = x
                if adapts:
                    weights = policy.after_reset(state, seg, x_before, x, weights)
                continue
            if (policy.closed_loop(node.dynamics, X, U, seg.lo, seg.hi, state, weights, kappas, step, bounds)
                    if adapts else node.dynamics.closed_loop(X, U, seg.lo, seg.hi, policy, state, kappas, step,
                                                             bounds)):
                x = X[:, seg.hi]  # the whole segment in compiled calls (a compiled node)
                continue
            for k in range(seg.lo, seg.hi):
                if adapts:
                    u = policy.control(state, k, x, weights)
                else:
                    u = policy.us[k] + state.difference(policy.xs[k], x) @ policy.Ks[k].T
                if kappas is not None and step != 0.0:
                    u = u + step * kappas[k]
                if bounds is not None:
                    u = np.clip(u, bounds[0][k], bounds[1][k])  # NaN stays NaN
                U[:, k] = u
                x = _step_finite_rows(node.propagate, x, u, None)
                X[:, k + 1] = x
    return X, U


def _step_finite_rows(propagate, x, u, d):
    """``propagate(x, u, d)`` on the rows whose state and input are finite; a diverged row stays NaN, so a model
    that validates its input (and would raise on NaN) never sees one, and the caller rejects that rollout."""
    arg = u if u is not None else d
    ok = np.isfinite(x).all(axis=1) & np.isfinite(arg).all(axis=1)
    if ok.all():
        return propagate(x, u, d)
    out = np.full_like(x, np.nan)
    if ok.any():
        out[ok] = propagate(x[ok], None if u is None else u[ok], None if d is None else d[ok])
    return out


def stage_costs(problem: HybridProblem, X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """l(x_k, u_k) at every node of each trajectory, (b, n): zero at reset nodes (eq. 2 drops them)."""
    out = np.zeros(X.shape[:1] + (problem.horizon,))
    for seg in problem.segments:
        if seg.node.has_control:
            out[:, seg.lo:seg.hi] = seg.node.cost.value(X[:, seg.lo:seg.hi], U[:, seg.lo:seg.hi])
    return out


def trajectory_costs(problem: HybridProblem, X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """Eq. (2) for each of the b trajectories X (b, n+1, nx), U (b, n, nu): the stage costs of the stage nodes
    and the terminal cost; a diverged rollout costs +inf, never NaN."""
    n = problem.horizon
    with np.errstate(all="ignore"):
        total = np.asarray(stage_costs(problem, X, U).sum(axis=1) + problem.terminal_cost.value(X[:, n]),
                           dtype=float)
    return np.where(np.isnan(total), np.inf, total)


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
    l(x_k, u_k), then x_{k+1} from the reset (k = m) or the mode's stage dynamics (named instead of the running
    cost where both fail at the step: a cost's limit terms evaluate those dynamics); after step n - 1, the terminal
    cost. A model may explain itself with an optional ``explain_non_finite(x, arg)`` method returning a clause (for
    instance the contact models name contacts that are singular at x); the clause is appended."""
    n = problem.horizon
    resets = set(problem.reset_steps)
    X, U = np.asarray(X, dtype=float), np.asarray(U, dtype=float)
    bad_x = ~np.isfinite(X).all(axis=-1)
    bad_u = ~np.isfinite(U).all(axis=-1)
    with np.errstate(all="ignore"):
        bad_l = ~np.isfinite(stage_costs(problem, X, U))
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
        # a running cost and the dynamics both non-finite at one step: name the dynamics, which the cost's terms
        # evaluate too (a contact-force or next-state limit), and whose model can explain itself
        hits = [h for h in hits if not (h[1] == 1 and (h[0], 2) in hits)]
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
    node = problem.nodes[k]
    if not node.has_control:
        seg = next(seg for seg in problem.segments if seg.lo == k)
        model, arg, kind = node.reset, (np.asarray(ds)[b, seg.columns] if ds is not None else None), "reset"
    else:
        j = sum(1 for r in problem.reset_steps if r < k)
        model, arg, kind = node.dynamics, U[b, k], f"stage dynamics of mode {j}"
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

    :meth:`for_problem` returns None unless every model declares the structure the kernel needs: each stage node's
    dynamics an affine map (``DynamicsModel.affine()`` returns (F, G, c)) and its cost a quadratic
    (``cost.quadratic()`` returns (Q, R, x_ref, u_ref)), each reset node's map affine (``ResetModel.affine()``
    returns (P, E, c)), and the terminal cost a quadratic (``quadratic()`` returns (Q_f, x_ref)). The library's
    linear models and quadratic costs declare it; a subclass that overrides their maps does not inherit the
    declaration. Calling it gives the same X, U and costs as :func:`simulate` followed by
    :func:`trajectory_costs`, up to rounding.
    """

    def __init__(self, problem: HybridProblem, stage_models: list, reset_models: list):
        f64 = lambda a: np.ascontiguousarray(a, dtype=float)
        n, nx, nu = problem.horizon, problem.nx, problem.nu
        # Node k is a stage (kind 0, model index into the stacked stage arrays) or a reset (kind 1, index into the
        # stacked reset arrays, its disturbance columns d_lo..d_hi of a scenario).
        self.kind = np.zeros(n, dtype=np.int64)
        self.model = np.zeros(n, dtype=np.int64)
        stage_index, reset_cols = {}, []
        for seg in problem.segments:
            if seg.node.has_control:
                self.model[seg.lo:seg.hi] = stage_index.setdefault(id(seg.node), len(stage_index))
            else:
                self.kind[seg.lo] = 1
                self.model[seg.lo] = len(reset_cols)
                reset_cols.append((seg.columns.start, seg.columns.stop))
        F, G, c = zip(*[dyn for dyn, _ in stage_models])
        Q, R, x_ref, u_ref = zip(*[cost for _, cost in stage_models])
        self.F, self.G, self.c = f64(np.stack(F)), f64(np.stack(G)), f64(np.stack(c))
        self.Q, self.R, self.x_ref, self.u_ref = f64(np.stack(Q)), f64(np.stack(R)), f64(np.stack(x_ref)), \
            f64(np.stack(u_ref))
        nd_max = max([hi - lo for lo, hi in reset_cols], default=0)
        r = max(1, len(reset_models))
        self.P, self.E, self.c_reset = np.zeros((r, nx, nx)), np.zeros((r, nx, max(1, nd_max))), np.zeros((r, nx))
        for j, (P, E, c_reset) in enumerate(reset_models):
            self.P[j], self.E[j, :, :E.shape[1]], self.c_reset[j] = P, E, c_reset
        self.d_lo = np.array([lo for lo, _ in reset_cols] or [0], dtype=np.int64)
        self.d_hi = np.array([hi for _, hi in reset_cols] or [0], dtype=np.int64)
        Qf, xf_ref = problem.terminal_cost.quadratic()
        self.Qf, self.xf_ref = f64(Qf), f64(xf_ref)
        self.x0 = f64(problem.x0)
        self._x0_row = np.array(self.x0, dtype=float)[None, :]  # writable, C-contiguous (1, nx)
        self.n, self.nx, self.nu, self.nd = n, nx, nu, problem.nd
        bounds = problem.u_bounds
        self.u_lo = f64(bounds[0]) if bounds is not None else np.full((n, nu), -np.inf)
        self.u_hi = f64(bounds[1]) if bounds is not None else np.full((n, nu), np.inf)
        from .kernels import dims, rollout_linear_quadratic  # (numba: imported by the first solve, not by rh_ddp)
        self._kernel, self._dims = rollout_linear_quadratic, (dims(nx), dims(nu))
        self._no_step = np.zeros((n, nu))  # κ of a rollout without a step (the kernel only reads it)

    @classmethod
    def for_problem(cls, problem: HybridProblem, store: dict | None = None) -> "LinearQuadraticRollout | None":
        """The rollout of a problem whose models all declare the structure (None otherwise), kept for the same
        problem's next solve while they declare the same matrices (``store``: the problem's kept structures,
        :func:`rh_ddp.declared.kept`, taken here if not given)."""
        store = kept(problem) if store is None else store
        if "linear-quadratic rollout" not in store:
            store["linear-quadratic rollout"] = cls._of(problem)
        return store["linear-quadratic rollout"]

    @classmethod
    def _of(cls, problem: HybridProblem) -> "LinearQuadraticRollout | None":
        terminal = getattr(problem.terminal_cost, "quadratic", None)
        if terminal is None or terminal() is None:
            return None
        stage_models, reset_models, seen = [], [], set()
        for seg in problem.segments:
            node = seg.node
            if node.has_control:
                if id(node) in seen:
                    continue
                seen.add(id(node))
                dyn = node.dynamics.affine()
                cost = getattr(node.cost, "quadratic", lambda: None)()
                if dyn is None or cost is None:
                    return None
                stage_models.append((dyn, cost))
            else:
                reset = node.reset.affine()
                if reset is None:
                    return None
                reset_models.append(reset)
        return cls(problem, stage_models, reset_models)

    def __call__(self, policy: Policy, ds: np.ndarray, kappas: np.ndarray | None = None, step: float = 0.0,
                 starts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """X (b, n+1, nx), U (b, n, nu) and costs (b,) of the policy (with step ε·κ) under each scenario row of ds,
        each from x0 or, with ``starts`` (b, nx), from its own start state."""
        f64 = np.ascontiguousarray
        if not (isinstance(ds, np.ndarray) and ds.ndim == 2 and ds.dtype == np.float64 and ds.flags.c_contiguous
                and (self.nd or not ds.shape[1])):  # (the solver's vertices are already scenario rows)
            ds = f64(scenario_rows(ds, self.nd), dtype=float)
        b = ds.shape[0]
        X = np.empty((b, self.n + 1, self.nx))
        U = np.empty((b, self.n, self.nu))
        costs = np.empty(b)
        if kappas is None or step == 0.0:
            kappas, step = self._no_step, 0.0
        # without starts every row starts at x0 and the kernel reads row 0 alone: one writable row, so that the
        # kernel's argument types are the ones rh_ddp.precompile compiles ahead (a broadcast view is read-only)
        x0s = self._x0_row if starts is None else f64(starts, dtype=float)
        self._kernel(x0s, starts is None, self.kind, self.model, self.F, self.G, self.c, self.Q, self.R, self.x_ref, self.u_ref,
                     self.P, self.E, self.c_reset, self.d_lo, self.d_hi, ds, f64(policy.xs, dtype=float),
                     f64(policy.us, dtype=float), f64(policy.Ks, dtype=float), f64(kappas, dtype=float), float(step),
                     self.u_lo, self.u_hi, self.Qf, self.xf_ref, X, U, costs, *self._dims)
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


def evaluate(problem: HybridProblem, policy: Policy, ds, deltas=None) -> Evaluation:
    """Roll ``policy`` out in closed loop through the full reset under every d in ``ds`` (g, nd) and cost it; with
    ``deltas`` (g, ndx), row i from x0 ⊕ deltas[i] (an initial-state error, the same law).

    A rollout that diverges keeps its NaN states in ``xs`` (fall rules count it as a fall) and costs +inf."""
    nd = problem.nd
    ds = scenario_rows(as_finite_array(ds, None, "disturbances"), nd)
    if ds.shape[1] != nd:
        raise ShapeError(f"disturbances must have shape (g, {nd}), got {ds.shape}.")
    starts = None
    if deltas is not None:
        deltas = as_finite_array(deltas, (ds.shape[0], problem.ndx), "initial-state errors")
        starts = problem.start_states(deltas)
    X, U = simulate(problem, policy, ds, starts=starts)
    return Evaluation(ds, trajectory_costs(problem, X, U), X, U)


def animated_disturbances(problem: HybridProblem) -> np.ndarray:
    """The cases that ``rh-ddp plan`` and ``rh-ddp show`` animate, and whose contact forces the result file holds:
    d = 0, then every non-zero vertex of the problem's disturbance set (for several impacts, every combination of
    their vertices: the scenario tree's leaves), (cases, nd)."""
    vertices = problem.disturbance_set.vertices
    return np.vstack([np.zeros((1, vertices.shape[1])), vertices[~np.all(vertices == 0, axis=1)]])


#: The size (tangent norm) of the initial-state perturbations :func:`perturbation_growth` applies, how many, and
#: their seed (the same problem and policy give the same factors).
PERTURBATION_SIZE = 1e-6
PERTURBATION_DIRECTIONS = 8
PERTURBATION_SEED = 0


def perturbation_growth(problem: HybridProblem, policy, size: float = PERTURBATION_SIZE,
                        directions: int = PERTURBATION_DIRECTIONS, seed: int = PERTURBATION_SEED) -> dict:
    """How much a small error in x0 grows under the closed-loop policy at d = 0: x0 ⊕ δ for ``directions`` seeded
    random tangent directions δ of norm ``size``, each rolled out like x0, and the largest ratio
    ‖x'_k ⊖ x_k‖ / ‖δ‖ at the first reset (``at_first_touchdown``, the state just before it; None without a
    reset) and at the final step (``at_end``), with ``size`` and ``directions``. +inf where a perturbed rollout
    diverges."""
    rng = np.random.default_rng(seed)
    state, nd = problem.state, problem.nd
    zero = np.zeros((1, nd))
    X, _ = simulate(problem, policy, zero)
    steps = ([problem.reset_steps[0]] if problem.reset_steps else []) + [problem.horizon]
    worst = np.zeros(len(steps))
    for _ in range(directions):
        delta = rng.standard_normal(problem.ndx)
        delta *= size / np.linalg.norm(delta)
        Xp, _ = simulate(problem.with_x0(state.integrate(problem.x0, delta)), policy, zero)
        with np.errstate(all="ignore"):
            grown = np.array([np.linalg.norm(state.difference(X[0, k], Xp[0, k])) / size for k in steps])
        worst = np.maximum(worst, np.where(np.isfinite(grown), grown, np.inf))
    out = {"size": size, "directions": directions, "at_end": float(worst[-1])}
    out["at_first_touchdown"] = float(worst[0]) if problem.reset_steps else None
    return out
