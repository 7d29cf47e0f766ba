r"""State spaces: where states live and how they are compared (Crocoddyl's ``StateAbstract`` idea).

DDP works on perturbations δx in the tangent space of the state: the feedback law is
:math:`u = \bar u + K\,(x \ominus \bar x)` and every Jacobian (f_x, f_u, P_x, P_d) and cost derivative is taken
with respect to tangent coordinates, :math:`f_x = \partial\, (f(x \oplus \delta) \ominus f(x)) / \partial \delta`.
For a Euclidean state, ⊕ and ⊖ are + and −, and ``ndx == nx``. A floating-base robot's configuration holds a
quaternion: its state space is a Lie group, with ⊕/⊖ given by ``pin.integrate``/``pin.difference``, and
``ndx = 2 nv < nx = nq + nv`` (see :class:`rh_ddp.legged.MultibodyState`).

The core uses only this interface; it never adds to a quaternion.
"""

from __future__ import annotations

import numpy as np


class EuclideanState:
    """R^nx: x ⊕ δ = x + δ, x1 ⊖ x0 = x1 − x0."""

    def __init__(self, nx: int):
        self.nx = int(nx)
        self.ndx = int(nx)

    def integrate(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """x ⊕ dx, broadcasting over leading dimensions."""
        return x + dx

    def difference(self, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
        """x1 ⊖ x0 (the tangent vector that takes x0 to x1), broadcasting over leading dimensions."""
        return x1 - x0

    def zero(self) -> np.ndarray:
        return np.zeros(self.nx)


def carried_on(state, x: np.ndarray, periods: int, dt: float) -> np.ndarray:
    """x ⊕ (periods·dt·v, 0): the state x = (q, v) of a second-order system (``state.ndx`` = 2 nv) with its
    configuration moved on for ``periods`` periods of ``dt`` at its own velocity v, the velocity kept (x itself at
    ``periods`` = 0); x (..., nx), broadcasting over leading dimensions. The reference a plan's last pre-impact law
    feeds back toward while its touchdown is late (``rh-ddp simulate``, :mod:`rh_ddp.events.fixed_step`)."""
    x = np.asarray(x, dtype=float)
    if periods == 0:
        return x.copy()
    nv = state.ndx // 2
    step = np.zeros(x.shape[:-1] + (2 * nv,))
    step[..., :nv] = periods * dt * x[..., x.shape[-1] - nv:]
    return state.integrate(x, step)
