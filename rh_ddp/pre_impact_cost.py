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

from .costs import RunningCost
from .errors import ShapeError
from .next_state_cost import NextStateTerm
from .problem import HybridProblem, StageNode


class PreImpactStateCost(NextStateTerm):
    """A running cost plus ``weight`` times its own state part at the node's next state (module docstring). Not an
    exterior penalty: a penalty continuation leaves its weight alone."""

    def __init__(self, base: RunningCost, dynamics, weight: float):
        if not (np.isfinite(weight) and weight > 0):
            raise ShapeError(f"the pre-impact state cost's weight must be positive and finite, got {weight}.")
        super().__init__(base, dynamics)
        self.weight = float(weight)

    def scaled_weight(self, factor: float) -> float:
        return self.weight

    def _reference_control(self) -> np.ndarray:
        nu = self.dynamics.nu
        u_ref = self.u_ref
        return np.zeros(nu) if u_ref is None else np.asarray(u_ref, dtype=float).reshape(nu)

    def next_value(self, x_next):
        return self.weight * float(self.base.value(x_next, self._reference_control()))

    def next_derivatives(self, x_next):
        g, _, H, _, _ = self.base.derivatives(x_next[None], self._reference_control()[None])
        return self.weight * g[0], self.weight * H[0]


def with_pre_impact_cost(problem: HybridProblem, weight: float) -> HybridProblem:
    """The same problem with the node before each reset costing its next state, the pre-impact state, ``weight``
    times its running cost's state part (:class:`PreImpactStateCost`), on a node of its own (the segment it belonged
    to keeps its other nodes); 0: the problem itself (eq. 2)."""
    if weight == 0:
        return problem
    before = {m - 1 for m in problem.reset_steps}
    nodes = [StageNode(node.dynamics, PreImpactStateCost(node.cost, node.dynamics, weight), node.control_bounds)
             if node.has_control and k in before else node for k, node in enumerate(problem.nodes)]
    return problem.with_nodes(nodes)
