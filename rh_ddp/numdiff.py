"""Numerical-differentiation twins of the models, for tests (Crocoddyl's ``*NumDiff`` idea).

Each twin wraps a model and replaces its analytic Jacobians by central finite differences,
``(g(z + h e_j) - g(z - h e_j)) / 2h``. The core solver never uses them; tests compare them with the analytic
Jacobians that every model must provide.
"""

from __future__ import annotations

import numpy as np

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
