r"""The reference robot of the terrain-height problem: a vertical two-mass hopper, a body and a foot joined by a
force-controlled prismatic leg, dropping onto ground of uncertain height (docs/design-terrain.md, "The reference
problem").

State x = (z_b, z_f, v_b, v_f) (body and foot heights and velocities), control u the leg force (pushing the body
up and the foot down). In flight both fall,

.. math::  \ddot z_b = u / m_b - g_0, \qquad \ddot z_f = -u / m_f - g_0;

the touchdown is where the foot reaches the ground, g(x) = z_f − h; the impact is plastic (the foot stops,
restitution zero; the body keeps its velocity, the leg's force being finite); in stance the foot stays and the leg
pushes the body, \ddot z_b = u / m_b − g_0, \ddot z_f = 0. The unilateral contact (the ground pulls nothing:
u ≥ −m_f g_0) is not modelled: the planned stance forces are checked against it instead.
"""

from __future__ import annotations

import numpy as np

from ..costs import QuadraticRunningCost, QuadraticTerminalCost
from .guard import StateComponentHeight
from .mode import Mode
from .problem import TouchdownProblem
from .reset import PlasticImpact

GRAVITY = 9.81


class HopperFlight(Mode):
    """Both masses in free fall, the leg force between them."""

    nv, nu = 2, 1

    def __init__(self, body_mass: float = 1.0, foot_mass: float = 0.1, gravity: float = GRAVITY):
        if body_mass <= 0 or foot_mass <= 0:
            raise ValueError(f"the hopper's masses must be positive, got body {body_mass!r} and foot {foot_mass!r}.")
        self.m_b, self.m_f, self.g0 = float(body_mass), float(foot_mass), float(gravity)

    def acceleration(self, x, u):
        return np.array([u[0] / self.m_b - self.g0, -u[0] / self.m_f - self.g0])

    def acceleration_jacobians(self, x, u):
        return np.zeros((2, 4)), np.array([[1.0 / self.m_b], [-1.0 / self.m_f]])


class HopperStance(HopperFlight):
    """The foot on the ground, the leg pushing the body."""

    def acceleration(self, x, u):
        return np.array([u[0] / self.m_b - self.g0, 0.0])

    def acceleration_jacobians(self, x, u):
        return np.zeros((2, 4)), np.array([[1.0 / self.m_b], [0.0]])


def hopper_foot() -> StateComponentHeight:
    """The hopper's foot height, z_f."""
    return StateComponentHeight(1, 4)


def hopper_impact() -> PlasticImpact:
    """The plastic touchdown of the hopper's foot: v_f⁺ = 0."""
    return PlasticImpact([3], 4)


def hopper_landing(dt: float = 0.02, drop: float = 0.10, flight_leg: float = 0.30, stand_leg: float = 0.25,
                   pre_steps: int = 12, post_steps: int = 15, body_mass: float = 1.0, foot_mass: float = 0.1,
                   control_bounds=None):
    """The reference landing (docs/design-terrain.md, "The reference problem"): the hopper dropped at rest with its
    foot ``drop`` above the nominal ground and its leg at ``flight_leg``, to stand at rest with the leg at
    ``stand_leg`` ``post_steps`` periods after the touchdown. Costs per period: in flight 10 (ℓ − ℓ_flight)² +
    10 ℓ̇² + 0.1 u² (ℓ = z_b − z_f, the leg's length: the leg is not flung at the ground to dump the body's momentum
    into the foot's plastic impact), in stance 100 (ℓ − ℓ_stand)² + v_b² + 1e-3 (u − m_b g)², all times
    dt, and at the end 100 (ℓ − ℓ_stand)² + 10 v_b². ``control_bounds``: (lower, upper) on the leg force, in every
    period (default none)."""
    flight, stance = HopperFlight(body_mass, foot_mass), HopperStance(body_mass, foot_mass)
    leg = np.array([1.0, -1.0, 0.0, 0.0])
    body_speed = np.array([0.0, 0.0, 1.0, 0.0])
    leg_speed = np.array([0.0, 0.0, 1.0, -1.0])
    flight_Q = dt * (10.0 * np.outer(leg, leg) + 10.0 * np.outer(leg_speed, leg_speed))
    flight_cost = QuadraticRunningCost(flight_Q, [[dt * 0.1]], x_ref=[flight_leg, 0, 0, 0])
    stance_Q = dt * (100.0 * np.outer(leg, leg) + np.outer(body_speed, body_speed))
    stance_cost = QuadraticRunningCost(stance_Q, [[dt * 1e-3]], x_ref=[stand_leg, 0, 0, 0],
                                       u_ref=[body_mass * GRAVITY])
    terminal_cost = QuadraticTerminalCost(100.0 * np.outer(leg, leg) + 10.0 * np.outer(body_speed, body_speed),
                                          x_ref=[stand_leg, 0, 0, 0])
    x0 = [drop + flight_leg, drop, 0.0, 0.0]
    return TouchdownProblem(flight, stance, hopper_foot(), hopper_impact(), dt, x0, flight_cost, stance_cost,
                            terminal_cost, pre_steps, post_steps, control_bounds=control_bounds)
