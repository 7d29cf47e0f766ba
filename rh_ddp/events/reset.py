"""The reset map of a touchdown, x⁺ = R(x⁻), and its Jacobian R_x.

An interface (:class:`Reset`) so that a multibody impact (Pinocchio's ``impulseDynamics`` and its derivatives) can
take the place of the plastic impact of a point foot built here (:class:`PlasticImpact`: the velocity components
of the foot stop, restitution zero; the others keep theirs, as behind a leg whose force stays finite).
"""

from __future__ import annotations

import numpy as np


class Reset:
    """x⁺ = ``apply(x⁻)``, and ``jacobian(x⁻)`` (nx, nx)."""

    def apply(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def relabelling_matrix(self) -> np.ndarray | None:
        """The constant matrix L (nx, nx) by which the reset renames the state's coordinates after the impact (the
        walker's legs swapping roles), None where it renames nothing: a controller that measures the physical state
        maps it by L after the touchdown, and its torques back by L's velocity block transposed."""
        return None


class PlasticImpact(Reset):
    """The state components ``stopped`` (velocities of the impacting point) are set to zero, the rest kept."""

    def __init__(self, stopped, nx: int):
        self.stopped = np.asarray(stopped, dtype=int)
        if self.stopped.size and (self.stopped.min() < 0 or self.stopped.max() >= nx):
            raise ValueError(f"the plastic impact stops components {self.stopped.tolist()}, outside a state of "
                             f"size {nx}.")
        self.nx = int(nx)
        self._jac = np.eye(nx)
        self._jac[self.stopped, self.stopped] = 0.0

    def apply(self, x: np.ndarray) -> np.ndarray:
        out = np.array(x, dtype=float)
        out[self.stopped] = 0.0
        return out

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        return self._jac.copy()
