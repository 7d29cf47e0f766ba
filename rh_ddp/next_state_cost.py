r"""A term of a node's running cost on its *next* state, :class:`NextStateTerm`:

.. math::  l(x, u) = l_0(x, u) + t(f(x, u))

for what no running cost sees, because no stage node holds that state: the pre-impact state x_m (the node after
it is the reset, eq. (2) drops its cost) and the final x_n. The touchdown and joint speed limits
(:class:`rh_ddp.speed_limits.NextStatePenalty`) and the pre-impact state cost
(:class:`rh_ddp.pre_impact_cost.PreImpactStateCost`) are such terms. The gradient is exact through the dynamics'
Jacobians, l_x += f_xᵀ t_x(x⁺), l_u += f_uᵀ t_x(x⁺); the Hessian Gauss–Newton, l_xx += f_xᵀ t_xx(x⁺) f_x (and
the u blocks), with t_x, t_xx in the next state's tangent coordinates.
"""

from __future__ import annotations

import numpy as np

from .costs import PenalisedCost, RunningCost, stacked_rows


class NextStateTerm(PenalisedCost):
    """A running cost ``base`` plus a term t(x⁺) on the next state x⁺ = ``dynamics.step(x, u)`` (module docstring).
    Subclasses give :meth:`next_value` and :meth:`next_derivatives`."""

    def __init__(self, base: RunningCost, dynamics):
        super().__init__(base)
        self.dynamics = dynamics

    def next_value(self, x_next: np.ndarray) -> float:
        """t(x⁺)."""
        raise NotImplementedError

    def next_derivatives(self, x_next: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(t_x (ndx,), t_xx (ndx, ndx)) at x⁺, or None where t is zero around x⁺ (nothing to add)."""
        raise NotImplementedError

    def value(self, x, u):
        value = np.asarray(self.base.value(x, u), dtype=float)
        shape, X, U = stacked_rows(x, u)
        term = np.full(len(X), np.nan)
        with np.errstate(all="ignore"):
            for i in np.flatnonzero(np.all(np.isfinite(X), axis=1) & np.all(np.isfinite(U), axis=1)):
                x_next = self.dynamics.step(X[i], U[i])
                # a next state that is not finite adds nothing here: the rollout reports the dynamics that gave it,
                # at the step where they did (rh_ddp.rollout.first_non_finite)
                term[i] = self.next_value(x_next) if np.all(np.isfinite(x_next)) else 0.0
        return value + term.reshape(shape)

    def derivatives(self, xs, us):
        l_x, l_u, l_xx, l_uu, l_ux = (np.array(a, dtype=float) for a in self.base.derivatives(xs, us))
        for k, (x, u) in enumerate(zip(xs, us)):
            got = self.next_derivatives(self.dynamics.step(x, u))
            if got is None:
                continue
            g, H = got
            f_x, f_u = self.dynamics.jacobians(x, u)
            l_x[k] += f_x.T @ g
            l_u[k] += f_u.T @ g
            l_xx[k] += f_x.T @ H @ f_x
            l_uu[k] += f_u.T @ H @ f_u
            l_ux[k] += f_u.T @ H @ f_x
        return l_x, l_u, l_xx, l_uu, l_ux
