r"""A contact mode on a vector space: the continuous vector field ẋ = F(x, u) of a second-order system and the
package's semi-implicit Euler step of it, of any length h, with its exact derivatives (docs/design-terrain.md,
eqs. (T1)–(T2)).

The state is x = (q, v) with q, v in R^nv; a mode gives only the acceleration a(x, u) and its Jacobians, so that
F(x, u) = (v, a(x, u)). The step is the package's default integrator ("semi_implicit",
:mod:`rh_ddp.integrators`; Crocoddyl's ``IntegratedActionModelEuler``): the velocity first, the configuration with
the new velocity,

.. math::  v' = v + h\,a(x, u), \qquad q' = q + h\,v'                                             \quad (T1)

so that, with a evaluated at the step's start,

.. math::  \partial_h v' = a, \qquad \partial_h q' = v' + h\,a                                     \quad (T2)

the step's derivative in its length, which the sub-step touchdown (:mod:`rh_ddp.events.touchdown`) needs.
A multibody mode would compute a by Pinocchio's ``aba`` (flight) or its contact dynamics (stance) and its
Jacobians by ``computeABADerivatives``; nothing here depends on what computes them.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Mode:
    """The dynamics of one contact mode: ``nv`` (configuration and velocity dimension, nx = 2 nv), ``nu``, the
    acceleration a(x, u) and its Jacobians (a_x (nv, nx), a_u (nv, nu))."""

    nv: int
    nu: int

    def acceleration(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """a(x, u), (nv,)."""
        raise NotImplementedError

    def acceleration_jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(a_x (nv, nx), a_u (nv, nu)) at (x, u)."""
        raise NotImplementedError


class StepJacobians(NamedTuple):
    """The derivatives of one semi-implicit step x' = f_h(x, u): f_x (nx, nx), f_u (nx, nu), f_h (nx,)."""

    f_x: np.ndarray
    f_u: np.ndarray
    f_h: np.ndarray


def vector_field(mode: Mode, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """F(x, u) = (v, a(x, u)), the continuous-time vector field of ``mode``."""
    nv = mode.nv
    return np.concatenate([x[nv:], mode.acceleration(x, u)])


def semi_implicit_step(mode: Mode, x: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
    """Eq. (T1): x' = (q + h v', v') with v' = v + h a(x, u)."""
    nv = mode.nv
    v_next = x[nv:] + h * mode.acceleration(x, u)
    return np.concatenate([x[:nv] + h * v_next, v_next])


def semi_implicit_jacobians(mode: Mode, x: np.ndarray, u: np.ndarray, h: float) -> StepJacobians:
    """The exact derivatives of eq. (T1) in x, u and h (eq. (T2))."""
    nv = mode.nv
    a = mode.acceleration(x, u)
    a_x, a_u = mode.acceleration_jacobians(x, u)
    dv_dx = h * a_x
    dv_dx[:, nv:] += np.eye(nv)
    dq_dx = h * dv_dx
    dq_dx[:, :nv] += np.eye(nv)
    v_next = x[nv:] + h * a
    f_x = np.vstack([dq_dx, dv_dx])
    f_u = np.vstack([h * h * a_u, h * a_u])
    f_h = np.concatenate([v_next + h * a, a])
    return StepJacobians(f_x, f_u, f_h)
