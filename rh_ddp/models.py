"""The models a problem is made of, in the Crocoddyl manner: a :class:`DynamicsModel` for each continuous mode and
a :class:`ResetModel` for each impact (costs are in :mod:`rh_ddp.costs`), with the two affine ones the paper's
linear example needs, :class:`LinearDynamics` and :class:`AffineReset`, and :class:`ShiftedReset` (a reset whose
disturbance enters through an offset). Models are stateless: the same input gives the same output, which keeps
solves reproducible. :mod:`rh_ddp.problem` assembles them into a horizon of nodes (and re-exports them).
"""

from __future__ import annotations

import numpy as np

from .arrays import as_finite_array
from .errors import ShapeError

__all__ = ["AffineReset", "DynamicsModel", "LinearDynamics", "ResetModel", "ShiftedReset", "keeps_methods"]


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

    def affine(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(F, G, c) if the model is x' = F x + G u + c (constant Jacobians, compiled rollouts), else None.

        This is how a model declares its structure to the solver; the default declares none."""
        return None

    def closed_loop(self, X: np.ndarray, U: np.ndarray, lo: int, hi: int, policy, state, kappas, step: float,
                    bounds) -> bool:
        """Roll the rows of X (b, n+1, nx), which hold x_lo, through this mode's stage nodes lo..hi-1 in place under
        ``policy``'s law u_k = us[k] + K_k (x_k ⊖ xs[k]) (⊖ of ``state``) + step κ_k, clipped to ``bounds``
        (lower, upper stacked over nodes, or None), filling X[:, lo+1:hi+1] and U[:, lo:hi] as
        :func:`rh_ddp.rollout.simulate` does (a row that turns non-finite stays NaN). A model that can do this in
        one call (a compiled node) returns True; the default returns False and the caller loops over nodes."""
        return False


def keeps_methods(obj, cls, *names: str) -> bool:
    """Whether ``obj`` uses ``cls``'s own ``names`` (a subclass that overrides one of them changes the map, so
    it does not inherit the structure ``cls`` declares)."""
    return all(getattr(type(obj), name) is getattr(cls, name) for name in names)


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

    def affine(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(P, E, c) if the reset is x⁺ = P x + E d + c, else None (the default)."""
        return None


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

    def affine(self):
        if keeps_methods(self, LinearDynamics, "step", "step_batch", "jacobians", "jacobians_along"):
            return self.F, self.G, self.c
        return None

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

    def affine(self):
        if keeps_methods(self, AffineReset, "apply", "apply_batch", "jacobians"):
            return self.P, self.E, self.c
        return None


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
