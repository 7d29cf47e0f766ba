"""Benchmark problems: the paper's double integrator at any horizon, and a linear system with disturbance boxes
of growing dimension (v = 2^nd vertices)."""

from __future__ import annotations

import numpy as np

from rh_ddp import (AffineReset, DisturbanceSet, HybridProblem, LinearDynamics, QuadraticRunningCost,
                    QuadraticTerminalCost, ResetEvent, double_integrator_problem)

#: The box problem: AXES decoupled double integrators (nx = 2·AXES, nu = AXES), the paper's weights per axis.
AXES = 5


def double_integrator(horizon: int = 1000, robust: bool = True) -> HybridProblem:
    """§5.1's problem with the reset at 80 % of the horizon (m = 800 for n = 1000, as in the paper)."""
    return double_integrator_problem(robust=robust, horizon=horizon, reset_step=int(round(0.8 * horizon)))


def box_problem(nd: int, horizon: int = 1000, dt: float = 0.01) -> HybridProblem:
    """AXES double integrators whose velocities jump by 0.5 + d_j at m = 0.8 n, d in [−0.5, 0.5]^nd on the first
    nd axes (nd <= AXES): the same system for every nd, only the disturbance box (v = 2^nd vertices) grows."""
    if not 1 <= nd <= AXES:
        raise ValueError(f"nd must be in 1..{AXES}, got {nd}.")
    a = AXES
    F = np.kron(np.eye(a), np.array([[1.0, dt], [0.0, 1.0]]))
    G = np.kron(np.eye(a), np.array([[0.0], [dt]]))
    E = np.zeros((2 * a, nd))
    for j in range(nd):
        E[2 * j + 1, j] = 1.0
    c_reset = np.kron(np.ones(a), np.array([0.0, 0.5]))
    x0 = np.concatenate([[-0.4162 + 0.1 * j, -1.2591 + 0.2 * j] for j in range(a)])
    return HybridProblem.from_schedule(
        x0=x0, dynamics=LinearDynamics(F, G),
        running_cost=QuadraticRunningCost(0.01 * np.eye(2 * a), 2.5 * np.eye(a)),
        terminal_cost=QuadraticTerminalCost(np.kron(np.eye(a), np.diag([500.0, 1000.0]))),
        horizon=horizon,
        resets=[ResetEvent(int(round(0.8 * horizon)), AffineReset(np.eye(2 * a), E, c_reset),
                           DisturbanceSet.box([-0.5] * nd, [0.5] * nd))])
