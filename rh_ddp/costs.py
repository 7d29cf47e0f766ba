r"""Stage and terminal costs, evaluated for all steps of a trajectory at once.

The paper writes its costs without a factor ½, e.g. :math:`l(x, u) = x^\top Q x + u^\top R u`; so do we:

.. math::

    l(x, u) = (x - x_r)^\top Q (x - x_r) + (u - u_r)^\top R (u - u_r), \qquad
    l_f(x) = (x - x_r)^\top Q_f (x - x_r)

with gradients :math:`l_x = 2 Q (x - x_r)` and Hessians :math:`l_{xx} = 2Q`. The paper's double integrator,
``l = x' diag(0.01, 0.01) x + 2.5 u^2``, is ``QuadraticRunningCost(np.diag([0.01, 0.01]), [[2.5]])``.

A user cost implements the same methods: ``value`` broadcasting over leading dimensions (so rollouts under
every vertex are costed in one call) and ``derivatives`` stacked over time.
"""

from __future__ import annotations

import numpy as np

from .errors import ProblemDefinitionError
from .problem import as_finite_array, keeps_methods


def _symmetric_psd(W, name: str, strict: bool) -> np.ndarray:
    W = as_finite_array(W, (None, None), name)
    if W.shape[0] != W.shape[1]:
        raise ProblemDefinitionError(f"{name} must be square, got shape {W.shape}.")
    if not np.allclose(W, W.T, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(W).max(initial=0.0))):
        raise ProblemDefinitionError(f"{name} must be symmetric.")
    W = 0.5 * (W + W.T)
    lam = np.linalg.eigvalsh(W).min() if W.size else 0.0
    scale = max(1.0, np.abs(W).max(initial=0.0))
    if strict and lam <= 1e-12 * scale:
        raise ProblemDefinitionError(
            f"{name} must be positive definite (the control cost must be strongly convex), smallest eigenvalue {lam:.3g}.")
    if not strict and lam < -1e-10 * scale:
        raise ProblemDefinitionError(f"{name} must be positive semidefinite, smallest eigenvalue {lam:.3g}.")
    return W


class QuadraticRunningCost:
    """l(x, u) = (x - x_ref)' Q (x - x_ref) + (u - u_ref)' R (u - u_ref); Q >= 0, R > 0."""

    def __init__(self, Q, R, x_ref=None, u_ref=None):
        self.Q = _symmetric_psd(Q, "the state weight Q", strict=False)
        self.R = _symmetric_psd(R, "the control weight R", strict=True)
        nx, nu = self.Q.shape[0], self.R.shape[0]
        self.x_ref = np.zeros(nx) if x_ref is None else as_finite_array(x_ref, (nx,), "x_ref")
        self.u_ref = np.zeros(nu) if u_ref is None else as_finite_array(u_ref, (nu,), "u_ref")

    def check_dimensions(self, nx: int, nu: int) -> None:
        if self.Q.shape[0] != nx or self.R.shape[0] != nu:
            raise ProblemDefinitionError(
                f"running cost weights are for (nx, nu) = ({self.Q.shape[0]}, {self.R.shape[0]}), "
                f"the dynamics have ({nx}, {nu}).")

    def value(self, x, u):
        dx, du = x - self.x_ref, u - self.u_ref
        return np.einsum("...i,ij,...j->...", dx, self.Q, dx) + np.einsum("...i,ij,...j->...", du, self.R, du)

    def quadratic(self):
        """(Q, R, x_ref, u_ref): the cost declares that it is this quadratic (constant Hessians, compiled
        rollouts); a subclass that overrides ``value`` or ``derivatives`` declares nothing (None)."""
        if keeps_methods(self, QuadraticRunningCost, "value", "derivatives"):
            return self.Q, self.R, self.x_ref, self.u_ref
        return None

    def derivatives(self, xs, us):
        """(l_x, l_u, l_xx, l_uu, l_ux) stacked over the T rows of xs (T, nx) and us (T, nu)."""
        T = len(xs)
        nx, nu = self.Q.shape[0], self.R.shape[0]
        l_x = 2.0 * (xs - self.x_ref) @ self.Q
        l_u = 2.0 * (us - self.u_ref) @ self.R
        l_xx = np.broadcast_to(2.0 * self.Q, (T, nx, nx))
        l_uu = np.broadcast_to(2.0 * self.R, (T, nu, nu))
        l_ux = np.zeros((T, nu, nx))
        return l_x, l_u, l_xx, l_uu, l_ux


class QuadraticTerminalCost:
    """l_f(x) = (x - x_ref)' Q_f (x - x_ref); Q_f >= 0."""

    def __init__(self, Qf, x_ref=None):
        self.Qf = _symmetric_psd(Qf, "the terminal weight Q_f", strict=False)
        nx = self.Qf.shape[0]
        self.x_ref = np.zeros(nx) if x_ref is None else as_finite_array(x_ref, (nx,), "x_ref")

    def check_dimensions(self, nx: int, nu: int) -> None:
        if self.Qf.shape[0] != nx:
            raise ProblemDefinitionError(
                f"terminal cost weight is for nx = {self.Qf.shape[0]}, the dynamics have nx = {nx}.")

    def value(self, x):
        dx = x - self.x_ref
        return np.einsum("...i,ij,...j->...", dx, self.Qf, dx)

    def quadratic(self):
        """(Q_f, x_ref) if the cost is this quadratic (a subclass overriding ``value`` declares nothing: None)."""
        if keeps_methods(self, QuadraticTerminalCost, "value", "derivatives"):
            return self.Qf, self.x_ref
        return None

    def derivatives(self, x):
        """(l_x, l_xx) at x (nx,)."""
        return 2.0 * self.Qf @ (x - self.x_ref), 2.0 * self.Qf
