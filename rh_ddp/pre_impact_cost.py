r"""The pre-impact state costed: eq. (2) drops the stage cost at each reset node m, so nothing in a plan's cost sees
the state x_m the robot has just before an impact, its legs' speeds included (the impact map removes them for
free). A robot's sampled trajectory and a simulator's do see it. With ``[costs] pre_impact_weight = c`` each
pre-impact state costs c times the running cost's state part,

.. math::  l_{m-1}(x, u) = l_0(x, u) + c\, l_0(f(x, u), u_r),

held on the node m − 1 before the impact, whose next state is x_m (as :mod:`rh_ddp.speed_limits` holds the
touchdown speed there): l_0 that node's own running cost, u_r its control reference (the control part of
l_0 at u_r is zero on a quadratic cost). The gradient is exact through the dynamics' Jacobians,
∇ = f_xᵀ l_x(x⁺), f_uᵀ l_x(x⁺); the Hessian Gauss–Newton, f_xᵀ l_xx(x⁺) f_x (and the u blocks), as the speed
penalties'.
"""

from __future__ import annotations

import numpy as np

from .costs import PenalisedCost, RunningCost, stacked_rows
from .errors import ShapeError
from .problem import HybridProblem, StageNode


class PreImpactStateCost(PenalisedCost):
    """A running cost plus ``weight`` times its own state part at the node's next state (module docstring). Not an
    exterior penalty: a penalty continuation leaves its weight alone."""

    def __init__(self, base: RunningCost, dynamics, weight: float):
        if not (np.isfinite(weight) and weight > 0):
            raise ShapeError(f"the pre-impact state cost's weight must be positive and finite, got {weight}.")
        super().__init__(base)
        self.dynamics, self.weight = dynamics, float(weight)

    def scaled_weight(self, factor: float) -> float:
        return self.weight

    def _reference_control(self, nu: int) -> np.ndarray:
        u_ref = self.u_ref
        return np.zeros(nu) if u_ref is None else np.asarray(u_ref, dtype=float).reshape(nu)

    def value(self, x, u):
        value = np.asarray(self.base.value(x, u), dtype=float)
        shape, X, U = stacked_rows(x, u)
        extra = np.full(len(X), np.nan)
        u_r = self._reference_control(U.shape[1])
        with np.errstate(all="ignore"):
            for i in np.flatnonzero(np.all(np.isfinite(X), axis=1) & np.all(np.isfinite(U), axis=1)):
                x_next = self.dynamics.step(X[i], U[i])
                # a next state that is not finite costs nothing here: the rollout reports the dynamics that gave it
                extra[i] = self.weight * float(self.base.value(x_next, u_r)) if np.all(np.isfinite(x_next)) else 0.0
        return value + extra.reshape(shape)

    def derivatives(self, xs, us):
        l_x, l_u, l_xx, l_uu, l_ux = (np.array(a, dtype=float) for a in self.base.derivatives(xs, us))
        u_r = self._reference_control(np.asarray(us).shape[1])
        for k, (x, u) in enumerate(zip(xs, us)):
            x_next = self.dynamics.step(x, u)
            g, _, H, _, _ = self.base.derivatives(x_next[None], u_r[None])
            f_x, f_u = self.dynamics.jacobians(x, u)
            g, H = self.weight * g[0], self.weight * H[0]
            l_x[k] += f_x.T @ g
            l_u[k] += f_u.T @ g
            l_xx[k] += f_x.T @ H @ f_x
            l_uu[k] += f_u.T @ H @ f_u
            l_ux[k] += f_u.T @ H @ f_x
        return l_x, l_u, l_xx, l_uu, l_ux


def with_pre_impact_cost(problem: HybridProblem, weight: float) -> HybridProblem:
    """The same problem with the node before each reset costing its next state, the pre-impact state, ``weight``
    times its running cost's state part (:class:`PreImpactStateCost`); 0: the problem itself (eq. 2)."""
    if weight == 0:
        return problem
    before = {m - 1 for m in problem.reset_steps}
    nodes, made = [], {}
    for k, node in enumerate(problem.nodes):
        if node.has_control and k in before:
            if k not in made:  # its own node: the segment it belonged to keeps its other nodes
                made[k] = StageNode(node.dynamics, PreImpactStateCost(node.cost, node.dynamics, weight),
                                    node.control_bounds)
            node = made[k]
        nodes.append(node)
    return HybridProblem(problem.x0, nodes, problem.terminal_cost, problem.constraints)
