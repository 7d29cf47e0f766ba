r"""The hybrid optimal-control problem of the paper, eqs. (1)–(3).

.. math::

    x_{k+1} = f(x_k, u_k) \quad (k \ne m), \qquad x_{m+1} = P(x_m; d), \qquad d \in \mathcal D = \mathrm{conv}\{d_1..d_v\}

    J(x_0, u_{0:n-1}; d) = \sum_{k=0, k \ne m}^{n-1} l(x_k, u_k) + l_f(x_n)                    \quad (2)

and the solver seeks :math:`\min_{u_{0:m}} \max_{d \in \mathcal D} \min_{u_{m+1:n-1}} J` (3).

What a problem *is* lives here (models), in the Crocoddyl manner: a :class:`DynamicsModel` for each continuous
mode, a :class:`ResetModel` for each time-triggered reset, costs in :mod:`rh_ddp.costs`, and the
:class:`DisturbanceSet`. Scratch space and iteration state belong to the solver. Models are stateless: the
same input gives the same output, which keeps solves reproducible.

Conventions: trajectories are stacked over time, ``xs`` (n+1, nx), ``us`` (n, nu). The control at a reset step
``us[m]`` has no effect (the reset takes no input, and eq. (2) drops the stage cost at k = m); solvers keep
it at zero.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .errors import DisturbanceSetError, ProblemDefinitionError, ShapeError
from .state import EuclideanState


def as_finite_array(value, shape: tuple[int, ...] | None, name: str) -> np.ndarray:
    """``value`` as a float64 array of the given shape (``None`` entries match any size), or a ShapeError."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ShapeError(f"{name} must be an array of numbers, got {type(value).__name__}.") from None
    if shape is not None:
        ok = arr.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, arr.shape))
        if not ok:
            want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
            raise ShapeError(f"{name} must have shape {want}, got {arr.shape}.")
    if not np.all(np.isfinite(arr)):
        raise ShapeError(f"{name} contains NaN or Inf.")
    return arr


class DynamicsModel:
    """One continuous mode, discretised: ``x_next = f(x, u)`` and its Jacobians ``f_x``, ``f_u``.

    Subclasses implement :meth:`step` and :meth:`jacobians`; the ``*_batch`` and ``*_along`` methods loop by
    default and exist so that models with structure (linear systems) can evaluate many points at once.

    A model whose state is not Euclidean (a floating base) sets ``state`` to a state space with ``integrate`` and
    ``difference`` (:mod:`rh_ddp.state`); its Jacobians are then taken in tangent coordinates, (ndx, ndx) and
    (ndx, nu). ``state = None`` means R^nx.
    """

    nx: int
    nu: int
    state = None

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(f_x, f_u)`` at (x, u), shapes (nx, nx) and (nx, nu)."""
        raise NotImplementedError

    def step_batch(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """``f`` applied row by row: X (b, nx), U (b, nu) -> (b, nx)."""
        return np.stack([self.step(x, u) for x, u in zip(X, U)])

    def jacobians_along(self, xs: np.ndarray, us: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians at every step of a trajectory: xs (T, nx), us (T, nu) -> (T, nx, nx), (T, nx, nu)."""
        pairs = [self.jacobians(x, u) for x, u in zip(xs, us)]
        return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])


class ResetModel:
    """A reset map ``x_plus = P(x_minus; d)`` with Jacobians ``P_x`` and ``P_d``."""

    nx: int
    nd: int

    def apply(self, x: np.ndarray, d: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def jacobians(self, x: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(P_x, P_d)`` at (x, d), shapes (nx, nx) and (nx, nd)."""
        raise NotImplementedError

    def apply_batch(self, X: np.ndarray, Dd: np.ndarray) -> np.ndarray:
        """``P`` applied row by row: X (b, nx), Dd (b, nd) -> (b, nx)."""
        return np.stack([self.apply(x, d) for x, d in zip(X, Dd)])


class LinearDynamics(DynamicsModel):
    """``x_next = F x + G u + c``."""

    def __init__(self, F, G, c=None):
        self.F = as_finite_array(F, (None, None), "F")
        self.nx = self.F.shape[0]
        if self.F.shape != (self.nx, self.nx):
            raise ShapeError(f"F must be square, got {self.F.shape}.")
        self.G = as_finite_array(G, (self.nx, None), "G")
        self.nu = self.G.shape[1]
        self.c = np.zeros(self.nx) if c is None else as_finite_array(c, (self.nx,), "c")

    def step(self, x, u):
        return self.F @ x + self.G @ u + self.c

    def step_batch(self, X, U):
        return X @ self.F.T + U @ self.G.T + self.c

    def jacobians(self, x, u):
        return self.F, self.G

    def jacobians_along(self, xs, us):
        T = len(xs)
        return np.broadcast_to(self.F, (T, self.nx, self.nx)), np.broadcast_to(self.G, (T, self.nx, self.nu))


class AffineReset(ResetModel):
    """``x_plus = P x + E d + c``: the reset of eq. (26b) (with E = I, c = 0) and of the double integrator."""

    def __init__(self, P, E, c=None):
        self.P = as_finite_array(P, (None, None), "P")
        self.nx = self.P.shape[0]
        if self.P.shape != (self.nx, self.nx):
            raise ShapeError(f"P must be square, got {self.P.shape}.")
        self.E = as_finite_array(E, (self.nx, None), "E")
        self.nd = self.E.shape[1]
        self.c = np.zeros(self.nx) if c is None else as_finite_array(c, (self.nx,), "c")

    def apply(self, x, d):
        return self.P @ x + self.E @ d + self.c

    def apply_batch(self, X, Dd):
        return X @ self.P.T + Dd @ self.E.T + self.c

    def jacobians(self, x, d):
        return self.P, self.E


class ShiftedReset(ResetModel):
    """``P(x; offset + d)``: a reset whose disturbance is fixed at ``offset`` (with D = {0} around it).

    This is how a plan made *knowing* d is computed (HS-DDP on the shifted problem), since a disturbance set must
    contain 0.
    """

    def __init__(self, reset: ResetModel, offset):
        self.reset = reset
        self.nx, self.nd = reset.nx, reset.nd
        self.offset = as_finite_array(offset, (reset.nd,), "the fixed disturbance")

    def apply(self, x, d):
        return self.reset.apply(x, self.offset + d)

    def apply_batch(self, X, Dd):
        return self.reset.apply_batch(X, self.offset + Dd)

    def jacobians(self, x, d):
        return self.reset.jacobians(x, self.offset + d)


class DisturbanceSet:
    """The polytope D = conv{d_1, ..., d_v}, given by its vertices (v, nd); 0 must lie in D."""

    def __init__(self, vertices, *, box: tuple[np.ndarray, np.ndarray] | None = None):
        V = as_finite_array(vertices, None, "disturbance vertices")
        if V.ndim == 1:
            V = V[:, None]
        if V.ndim != 2 or V.shape[0] == 0 or V.shape[1] == 0:
            raise DisturbanceSetError(
                f"disturbance vertices must have shape (v, nd) with v >= 1 and nd >= 1, got {V.shape}.")
        self.vertices = V
        self._box = box
        if not self.contains(np.zeros(V.shape[1])):
            raise DisturbanceSetError(
                "the disturbance set does not contain 0 (the nominal disturbance); shift or enlarge its vertices.")

    @classmethod
    def box(cls, lower, upper) -> "DisturbanceSet":
        """The axis-aligned box [lower, upper] with its 2**nd corners as vertices (first coordinate slowest)."""
        lo = np.atleast_1d(as_finite_array(lower, None, "lower bound of the disturbance box"))
        hi = np.atleast_1d(as_finite_array(upper, None, "upper bound of the disturbance box"))
        if lo.ndim != 1 or lo.shape != hi.shape:
            raise DisturbanceSetError(
                f"box bounds must be 1-D arrays of equal length, got shapes {lo.shape} and {hi.shape}.")
        if np.any(lo > hi):
            raise DisturbanceSetError("each lower bound of the disturbance box must be <= its upper bound.")
        if np.any(lo > 0) or np.any(hi < 0):
            raise DisturbanceSetError(
                f"the disturbance box [{lo.tolist()}, {hi.tolist()}] does not contain 0 (the nominal disturbance).")
        corners = np.array(np.meshgrid(*zip(lo, hi), indexing="ij")).reshape(len(lo), -1).T
        corners = np.unique(corners, axis=0)  # a degenerate side (lo == hi) gives repeated corners
        return cls(corners, box=(lo, hi))

    @classmethod
    def nominal(cls, nd: int) -> "DisturbanceSet":
        """D = {0}: with it the solver is HS-DDP."""
        return cls(np.zeros((1, nd)))

    @property
    def nd(self) -> int:
        return self.vertices.shape[1]

    @property
    def num_vertices(self) -> int:
        return self.vertices.shape[0]

    @property
    def is_nominal(self) -> bool:
        return bool(np.all(self.vertices == 0.0))

    def contains(self, d, tol: float = 1e-9) -> bool:
        """Whether d lies in conv(vertices), by a feasibility LP on the barycentric weights."""
        d = np.asarray(d, dtype=float)
        V = self.vertices
        if self._box is not None:
            lo, hi = self._box
            return bool(np.all(d >= lo - tol) and np.all(d <= hi + tol))
        if V.shape[0] == 1:
            return bool(np.allclose(V[0], d, atol=tol))
        from scipy.optimize import linprog

        A_eq = np.vstack([V.T, np.ones((1, V.shape[0]))])
        b_eq = np.concatenate([d, [1.0]])
        res = linprog(np.zeros(V.shape[0]), A_eq=A_eq, b_eq=b_eq, bounds=(0, None), method="highs")
        return bool(res.status == 0)

    def grid(self, num: int | Sequence[int] = 21) -> np.ndarray:
        """Points on a regular grid over D, (g, nd), including every vertex of a box.

        For a box this is the tensor grid with ``num`` points per axis; for a general polytope, the points of
        the bounding box's grid that lie in D, plus the vertices.
        """
        nums = np.broadcast_to(np.asarray(num, dtype=int), (self.nd,))
        if np.any(nums < 1):
            raise ShapeError("grid sizes must be positive integers.")
        if self._box is not None:
            lo, hi = self._box
        else:
            lo, hi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        axes = [np.linspace(a, b, k) if k > 1 else np.array([0.5 * (a + b)]) for a, b, k in zip(lo, hi, nums)]
        pts = np.array(np.meshgrid(*axes, indexing="ij")).reshape(self.nd, -1).T
        if self._box is None:
            pts = np.array([p for p in pts if self.contains(p)] + list(self.vertices))
            pts = np.unique(pts, axis=0)
        return pts


class StateConstraint:
    """An equality g(x) = 0 on one state, with its Jacobian g_x (ng, nx); e.g. the swing foot's height at touchdown."""

    ng: int

    def value(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class LinearStateConstraint(StateConstraint):
    """g(x) = G x − h."""

    def __init__(self, G, h=None):
        self.G = as_finite_array(G, (None, None), "constraint matrix G")
        self.ng = self.G.shape[0]
        self.h = np.zeros(self.ng) if h is None else as_finite_array(h, (self.ng,), "constraint offset h")

    def value(self, x):
        return self.G @ x - self.h

    def jacobian(self, x):
        return self.G


@dataclass
class StepConstraint:
    """g(x_step) = 0: at a reset step m it is a switching-surface condition on the pre-reset state x_m; at step n,
    a terminal equality. Handled by an augmented Lagrangian (see :mod:`rh_ddp.constraints`)."""

    step: int
    constraint: StateConstraint


@dataclass
class ResetEvent:
    """A time-triggered reset at step ``step`` (the paper's m): x_{m+1} = reset.apply(x_m, d), d in ``disturbances``."""

    step: int
    reset: ResetModel
    disturbances: DisturbanceSet


@dataclass
class HybridProblem:
    """x0, the continuous modes, the resets (a list of events; the solver handles one), and the costs.

    ``dynamics`` is a single model used in every mode, or one model per mode (len(events) + 1), mode j running
    between event j-1 and event j.
    """

    x0: np.ndarray
    dynamics: DynamicsModel | Sequence[DynamicsModel]
    running_cost: object
    terminal_cost: object
    horizon: int
    events: list[ResetEvent] = field(default_factory=list)
    constraints: list[StepConstraint] = field(default_factory=list)

    def __post_init__(self):
        if isinstance(self.dynamics, DynamicsModel):
            self.modes = [self.dynamics] * (len(self.events) + 1)
        else:
            self.modes = list(self.dynamics)
            if len(self.modes) != len(self.events) + 1:
                raise ProblemDefinitionError(
                    f"{len(self.events)} reset event(s) need {len(self.events) + 1} dynamics models, "
                    f"got {len(self.modes)}.")
        nx, nu = self.modes[0].nx, self.modes[0].nu
        self.state = self.modes[0].state if self.modes[0].state is not None else EuclideanState(nx)
        for j, mode in enumerate(self.modes):
            if (mode.nx, mode.nu) != (nx, nu):
                raise ProblemDefinitionError(
                    f"dynamics of mode {j} has (nx, nu) = ({mode.nx}, {mode.nu}), mode 0 has ({nx}, {nu}).")
        self.x0 = as_finite_array(self.x0, (nx,), "x0")
        if int(self.horizon) != self.horizon or self.horizon < 1:
            raise ProblemDefinitionError(f"the horizon n must be a positive integer, got {self.horizon}.")
        self.horizon = int(self.horizon)
        last = -1
        for ev in self.events:
            if not (0 <= ev.step < self.horizon):
                raise ProblemDefinitionError(
                    f"the reset step m = {ev.step} must satisfy 0 <= m < n = {self.horizon}.")
            if ev.step <= last:
                raise ProblemDefinitionError("reset events must be in increasing order of step, one per step.")
            last = ev.step
            if ev.reset.nx != nx:
                raise ProblemDefinitionError(f"the reset at step {ev.step} maps nx = {ev.reset.nx}, dynamics have {nx}.")
            if ev.reset.nd != ev.disturbances.nd:
                raise DisturbanceSetError(
                    f"the reset at step {ev.step} takes a disturbance of dimension {ev.reset.nd}, "
                    f"its disturbance set has dimension {ev.disturbances.nd}.")
        for c in self.constraints:
            if not (0 <= c.step <= self.horizon):
                raise ProblemDefinitionError(
                    f"a constraint's step {c.step} must satisfy 0 <= step <= n = {self.horizon}.")
        for name in ("running_cost", "terminal_cost"):
            check = getattr(getattr(self, name), "check_dimensions", None)
            if check is not None:
                check(nx, nu)

    @property
    def nx(self) -> int:
        return self.modes[0].nx

    @property
    def nu(self) -> int:
        return self.modes[0].nu

    @property
    def ndx(self) -> int:
        """Dimension of the tangent space, in which gains, Jacobians and value derivatives live."""
        return self.state.ndx

    def mode_at(self, k: int) -> DynamicsModel:
        """The dynamics model that takes x_k to x_{k+1} (k not a reset step)."""
        return self.modes[sum(1 for ev in self.events if ev.step < k)]

    def with_disturbances(self, disturbances: DisturbanceSet, event: int = 0) -> "HybridProblem":
        """The same problem with another disturbance set at one event (``DisturbanceSet.nominal`` gives HS-DDP's)."""
        events = list(self.events)
        ev = events[event]
        events[event] = ResetEvent(ev.step, ev.reset, disturbances)
        return HybridProblem(self.x0, self.modes, self.running_cost, self.terminal_cost, self.horizon, events,
                             list(self.constraints))

    def with_fixed_disturbance(self, d, event: int = 0) -> "HybridProblem":
        """The problem in which the disturbance at one event is known to be ``d``: its reset shifted by d, D = {0}."""
        events = list(self.events)
        ev = events[event]
        events[event] = ResetEvent(ev.step, ShiftedReset(ev.reset, d), DisturbanceSet.nominal(ev.disturbances.nd))
        return HybridProblem(self.x0, self.modes, self.running_cost, self.terminal_cost, self.horizon, events,
                             list(self.constraints))

    def with_x0(self, x0) -> "HybridProblem":
        return HybridProblem(x0, self.modes, self.running_cost, self.terminal_cost, self.horizon, list(self.events),
                             list(self.constraints))
