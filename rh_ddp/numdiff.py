"""Numerical-differentiation twins of the models, for tests (Crocoddyl's ``*NumDiff`` idea).

Each twin wraps a model and replaces its analytic Jacobians by central finite differences,
``(g(z + h e_j) - g(z - h e_j)) / 2h``. The core solver never uses them; tests compare them with the analytic
Jacobians that every model must provide. The cost twins take their differences on the manifold, perturbing x by
``state.integrate(x, δ)``, and give the exact Hessians of the value (four-point second differences), which equal a
Gauss–Newton l_xx only where the residuals vanish (at the reference).
"""

from __future__ import annotations

import numpy as np

from .costs import RunningCost, TerminalCost
from .problem import DynamicsModel, ResetModel


def central_difference(fun, z: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Jacobian of ``fun`` at z by central differences, shape (len(fun(z)), len(z))."""
    z = np.asarray(z, dtype=float)
    cols = []
    for j in range(z.size):
        e = np.zeros_like(z)
        e[j] = h
        cols.append((np.asarray(fun(z + e)) - np.asarray(fun(z - e))) / (2.0 * h))
    return np.stack(cols, axis=-1)


def tangent_central_difference(fun, z, codomain, domain=None, h: float = 1e-6) -> np.ndarray:
    """Jacobian of ``fun`` at z in tangent coordinates, ∂(fun(z ⊕ δ) ⊖ fun(z))/∂δ, by central differences taken
    on the manifold: ⊖ is ``codomain.difference``, ⊕ is ``domain.integrate`` (plain + when ``domain`` is None)."""
    z = np.asarray(z, dtype=float)
    y0 = fun(z)
    step = (lambda e: z + e) if domain is None else (lambda e: domain.integrate(z, e))
    n = z.size if domain is None else domain.ndx
    cols = []
    for j in range(n):
        e = np.zeros(n)
        e[j] = h
        cols.append((codomain.difference(y0, fun(step(e))) - codomain.difference(y0, fun(step(-e)))) / (2.0 * h))
    return np.stack(cols, axis=-1)


class NumDiffDynamics(DynamicsModel):
    """``model`` with f_x, f_u by central differences."""

    def __init__(self, model: DynamicsModel, h: float = 1e-6):
        self.model, self.h = model, h
        self.nx, self.nu = model.nx, model.nu

    def step(self, x, u):
        return self.model.step(x, u)

    def jacobians(self, x, u):
        f_x = central_difference(lambda z: self.model.step(z, u), x, self.h)
        f_u = central_difference(lambda z: self.model.step(x, z), u, self.h)
        return f_x, f_u


class NumDiffReset(ResetModel):
    """``model`` with P_x, P_d by central differences."""

    def __init__(self, model: ResetModel, h: float = 1e-6):
        self.model, self.h = model, h
        self.nx, self.nd = model.nx, model.nd

    def apply(self, x, d):
        return self.model.apply(x, d)

    def jacobians(self, x, d):
        P_x = central_difference(lambda z: self.model.apply(z, d), x, self.h)
        P_d = central_difference(lambda z: self.model.apply(x, z), d, self.h)
        return P_x, P_d


def _scalar_derivatives(fun, n: int, h: float, h2: float) -> tuple[np.ndarray, np.ndarray]:
    """Gradient (central differences, step h) and Hessian (four-point second differences, step h2) at 0 of a
    scalar ``fun`` that broadcasts over leading dimensions, (..., n) -> (...)."""
    E = np.eye(n)
    grad = (fun(h * E) - fun(-h * E)) / (2.0 * h)
    plus, minus = E[:, None, :] + E[None, :, :], E[:, None, :] - E[None, :, :]
    f = fun(h2 * np.stack([plus, minus, -minus, -plus], axis=2))  # (n, n, 4)
    hess = (f[..., 0] - f[..., 1] - f[..., 2] + f[..., 3]) / (4.0 * h2 * h2)
    return grad, 0.5 * (hess + hess.T)


def _perturbation(cost, x):
    """(x ⊕ δ as a function of δ (..., ndx), ndx) on the cost's state (R^nx when it has none)."""
    state = getattr(cost, "state", None)
    if state is None:
        return (lambda dx: x + dx), x.size
    return (lambda dx: state.integrate(x, dx)), state.ndx


class NumDiffRunningCost(RunningCost):
    """``cost`` with (l_x, l_u, l_xx, l_uu, l_ux) by finite differences of its value, taken on its state."""

    def __init__(self, cost, h: float = 1e-6, h2: float = 1e-4):
        self.cost, self.h, self.h2 = cost, h, h2
        self.state = getattr(cost, "state", None)

    def value(self, x, u):
        return self.cost.value(x, u)

    def check_dimensions(self, nx: int, nu: int) -> None:
        check = getattr(self.cost, "check_dimensions", None)
        if check is not None:
            check(nx, nu)

    def derivatives(self, xs, us):
        parts = []
        for x, u in zip(np.asarray(xs, dtype=float), np.asarray(us, dtype=float)):
            plus, ndx = _perturbation(self.cost, x)
            fun = lambda dz: self.cost.value(plus(dz[..., :ndx]), u + dz[..., ndx:])
            g, H = _scalar_derivatives(fun, ndx + u.size, self.h, self.h2)
            parts.append((g[:ndx], g[ndx:], H[:ndx, :ndx], H[ndx:, ndx:], H[ndx:, :ndx]))
        return tuple(np.stack(p) for p in zip(*parts))


class NumDiffTerminalCost(TerminalCost):
    """``cost`` with (l_x, l_xx) by finite differences of its value, taken on its state."""

    def __init__(self, cost, h: float = 1e-6, h2: float = 1e-4):
        self.cost, self.h, self.h2 = cost, h, h2
        self.state = getattr(cost, "state", None)

    def value(self, x):
        return self.cost.value(x)

    def check_dimensions(self, nx: int, nu: int) -> None:
        check = getattr(self.cost, "check_dimensions", None)
        if check is not None:
            check(nx, nu)

    def derivatives(self, x):
        plus, ndx = _perturbation(self.cost, np.asarray(x, dtype=float))
        return _scalar_derivatives(lambda dx: self.cost.value(plus(dx)), ndx, self.h, self.h2)
