r"""The paper's linear example (§5.1): a double integrator whose velocity jumps at a time-triggered reset.

.. math::

    x_{k+1} = \begin{bmatrix}1 & \Delta t\\ 0 & 1\end{bmatrix} x_k + \begin{bmatrix}0\\ \Delta t\end{bmatrix} u_k,
    \qquad P(x^-; d) = x^- + \begin{bmatrix}0\\ 0.5 + d\end{bmatrix}, \qquad d \in [-0.5, 0.5]

    l(x, u) = x^\top \mathrm{diag}(0.01, 0.01)\, x + 2.5 u^2, \qquad l_f(x) = x^\top \mathrm{diag}(500, 1000)\, x

with Δt = 0.01, n = 1000, m = 800. ``reset_steps`` puts that reset at several steps instead, each with its own
d ∈ [−0.5, 0.5], independent (issue 14's check of :mod:`rh_ddp.scenario_tree`). The paper does not give x0; ``DEFAULT_X0`` = (−0.4162, −1.2591) reproduces
both of its worst-case figures under eq. (2) (HS-DDP 360.7 at d = 0.5, RH-DDP 321.0). ``u_max`` adds the control
limit |u_k| ≤ u_max (:class:`rh_ddp.problem.ControlBounds`), beyond the paper.
"""

from __future__ import annotations

import numpy as np

from .costs import QuadraticRunningCost, QuadraticTerminalCost
from .problem import AffineReset, ControlBounds, DisturbanceSet, HybridProblem, LinearDynamics, ResetEvent

DEFAULT_X0 = (-0.4162, -1.2591)
DT, HORIZON, RESET_STEP = 0.01, 1000, 800
D_LOWER, D_UPPER = -0.5, 0.5


def double_integrator_problem(x0=DEFAULT_X0, *, robust: bool = True, dt: float = DT, horizon: int = HORIZON,
                              reset_step: int = RESET_STEP, d_bounds=(D_LOWER, D_UPPER), u_max: float | None = None,
                              reset_steps=None) -> HybridProblem:
    """The §5.1 problem; ``robust=False`` gives D = {0} (HS-DDP's problem); ``u_max`` bounds |u_k|;
    ``reset_steps`` (increasing steps) replaces the one reset at ``reset_step`` by one at each."""
    dynamics = LinearDynamics([[1.0, dt], [0.0, 1.0]], [[0.0], [dt]])
    reset = AffineReset(np.eye(2), [[0.0], [1.0]], c=[0.0, 0.5])
    D = DisturbanceSet.box([d_bounds[0]], [d_bounds[1]]) if robust else DisturbanceSet.nominal(1)
    return HybridProblem.from_schedule(
        x0=np.asarray(x0, dtype=float),
        dynamics=dynamics,
        running_cost=QuadraticRunningCost(np.diag([0.01, 0.01]), [[2.5]]),
        terminal_cost=QuadraticTerminalCost(np.diag([500.0, 1000.0])),
        horizon=horizon,
        resets=[ResetEvent(m, reset, D) for m in (reset_steps if reset_steps is not None else [reset_step])],
        control_bounds=None if u_max is None else ControlBounds.symmetric(u_max),
    )
