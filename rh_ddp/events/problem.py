"""A touchdown problem: one flight phase ending where the foot meets the ground, whatever the ground's height,
then a stance phase of fixed length counted from the touchdown (docs/design-terrain.md, "The formulation").

The problem computes every node's model (its next state, Jacobians and cost derivatives); the solvers and the
rollouts only loop over nodes and never look inside a mode, the guard or the reset. The ground height is not part
of the problem: every method that needs it takes it, so that one problem serves every scenario of an uncertainty
interval.

Time convention: the flight controls are indexed by the clock, k = 0 … ``pre_steps`` − 1 from x0; the touchdown
happens in the period k_td whose flight step ends on or below the ground, at the fraction τ of it, under the flight
control of k_td (chosen before the contact); the controller switches at the contact and its stance periods start
there: the stance controls are indexed from the touchdown, j = 0 … ``post_steps`` − 1 from the post-impact state
x⁺, and the terminal cost is at j = ``post_steps`` (a fixed time after the contact, whenever it happens).

Control bounds: a box u_lo ≤ u ≤ u_hi on every node, flight and stance (``control_bounds``, e.g. a robot's torque
limits). Every rollout applies :meth:`TouchdownProblem.clamp` to the controls before they act (the projection of
Box-DDP's line search, and the actuators' saturation), and the comb-tree solver holds the box in its backward pass
(docs/design-terrain.md, eq. (T16)).
"""

from __future__ import annotations

from typing import NamedTuple

import copy

import numpy as np

from ..costs import RunningCost, TerminalCost
from .guard import FootHeight, GroundGuard
from .mode import Mode, semi_implicit_jacobians, semi_implicit_step
from .reset import Reset
from .touchdown import TouchdownStep, continued_touchdown_step, touchdown_step


class CostDerivatives(NamedTuple):
    """(l_x, l_u, l_xx, l_uu, l_ux) of one node's running cost."""

    l_x: np.ndarray
    l_u: np.ndarray
    l_xx: np.ndarray
    l_uu: np.ndarray
    l_ux: np.ndarray


class TouchdownProblem:
    """Flight mode, stance mode, the foot height, the touchdown reset, the period ``dt``, the start ``x0``, the
    running costs of each mode (per period), the terminal cost, the numbers of flight and stance periods, and an
    optional cost on the pre-impact state x⁻ (``contact_cost``: ``value(x)`` and ``derivatives(x)`` -> (gradient,
    Gauss–Newton Hessian), e.g. the feet level at a multibody touchdown) and optional control bounds
    (``control_bounds``: (lower, upper), each nu numbers, ±inf where a component is unbounded; the same box on every
    node)."""

    def __init__(self, flight: Mode, stance: Mode, foot: FootHeight, reset: Reset, dt: float, x0,
                 flight_cost: RunningCost, stance_cost: RunningCost, terminal_cost: TerminalCost,
                 pre_steps: int, post_steps: int, contact_cost=None, control_bounds=None):
        if flight.nv != stance.nv or flight.nu != stance.nu:
            raise ValueError("the flight and stance modes have different dimensions.")
        if not (dt > 0 and np.isfinite(dt)):
            raise ValueError(f"the period dt must be positive and finite, got {dt!r}.")
        if int(pre_steps) < 1 or int(post_steps) < 1:
            raise ValueError(f"pre_steps and post_steps must be at least 1, got {pre_steps!r} and {post_steps!r}.")
        self.flight, self.stance, self.foot, self.reset = flight, stance, foot, reset
        self.dt = float(dt)
        self.x0 = np.array(x0, dtype=float)
        self.nx, self.nu = 2 * flight.nv, flight.nu
        if self.x0.shape != (self.nx,) or not np.all(np.isfinite(self.x0)):
            raise ValueError(f"x0 must be {self.nx} finite numbers, got {x0!r}.")
        self.flight_cost, self.stance_cost, self.terminal_cost = flight_cost, stance_cost, terminal_cost
        self.pre_steps, self.post_steps = int(pre_steps), int(post_steps)
        self.contact_cost = contact_cost
        self.u_lower, self.u_upper = _control_box(control_bounds, self.nu)

    @property
    def bounded(self) -> bool:
        """Whether some control component has a finite bound."""
        return bool(np.any(np.isfinite(self.u_lower) | np.isfinite(self.u_upper)))

    @property
    def control_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(lower, upper), or None without a finite bound."""
        return (self.u_lower.copy(), self.u_upper.copy()) if self.bounded else None

    def with_costs(self, **costs) -> "TouchdownProblem":
        """The same problem with other costs: any of ``flight_cost``, ``stance_cost``, ``terminal_cost`` and
        ``contact_cost`` (None: none)."""
        unknown = set(costs) - {"flight_cost", "stance_cost", "terminal_cost", "contact_cost"}
        if unknown:
            raise TypeError(f"with_costs() got unexpected costs {sorted(unknown)}.")
        other = copy.copy(self)
        for name, cost in costs.items():
            setattr(other, name, cost)
        return other

    def with_control_bounds(self, control_bounds) -> "TouchdownProblem":
        """The same problem with another box (None: unbounded)."""
        other = copy.copy(self)
        other.u_lower, other.u_upper = _control_box(control_bounds, self.nu)
        return other

    def clamp(self, u) -> np.ndarray:
        """u projected onto the box (u itself, unchanged, without a bound)."""
        if not self.bounded:
            return u
        return np.minimum(np.maximum(u, self.u_lower), self.u_upper)

    def clamped_rows(self, u) -> np.ndarray:
        """Which components of a raw control ``u`` the box moves (strictly outside it): there the applied control
        does not depend on u."""
        return (u < self.u_lower) | (u > self.u_upper)

    def guard(self, ground: float) -> GroundGuard:
        """The touchdown guard on a ground at height ``ground``."""
        return GroundGuard(self.foot, ground)

    def flight_step(self, x, u) -> np.ndarray:
        return semi_implicit_step(self.flight, x, u, self.dt)

    def flight_jacobians(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        jac = semi_implicit_jacobians(self.flight, x, u, self.dt)
        return jac.f_x, jac.f_u

    def lands(self, x_next, ground: float) -> bool:
        """Whether a flight period ending at ``x_next`` has touched the ground (g ≤ 0): how the touchdown is
        detected, at the end of the period."""
        return self.guard(ground).value(x_next) <= 0.0

    def touchdown(self, x, u, ground: float) -> TouchdownStep:
        """The touchdown period from x under u (rh_ddp.events.touchdown, eqs. (T3)–(T5))."""
        return touchdown_step(self.flight, self.stance, self.guard(ground), self.reset, x, u, self.dt)

    def continued_touchdown(self, x, u, ground: float, tau0: float) -> TouchdownStep:
        """The touchdown period from x under u at the guard's root continued from ``tau0`` (0 or 1), τ not confined
        to (0, 1] (:func:`rh_ddp.events.touchdown.continued_touchdown_step`)."""
        return continued_touchdown_step(self.flight, self.stance, self.guard(ground), self.reset, x, u, self.dt,
                                        tau0)

    def stance_step(self, x, u) -> np.ndarray:
        return semi_implicit_step(self.stance, x, u, self.dt)

    def stance_jacobians(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        jac = semi_implicit_jacobians(self.stance, x, u, self.dt)
        return jac.f_x, jac.f_u

    def running_cost(self, in_stance: bool, x, u) -> float:
        cost = self.stance_cost if in_stance else self.flight_cost
        return float(cost.value(x, u))

    def running_derivatives(self, in_stance: bool, x, u) -> CostDerivatives:
        cost = self.stance_cost if in_stance else self.flight_cost
        return CostDerivatives(*(np.array(d[0]) for d in cost.derivatives(x[None], u[None])))

    def touchdown_cost(self, x, u, step: TouchdownStep) -> float:
        """The touchdown period's cost in (T7): τ l^F(x_k, u_k), plus the contact cost at x⁻ if there is one."""
        value = step.tau * self.running_cost(False, x, u)
        if self.contact_cost is not None:
            value += float(self.contact_cost.value(step.x_minus))
        return value

    def touchdown_derivatives(self, x, u, step: TouchdownStep) -> CostDerivatives:
        """The derivatives of :meth:`touchdown_cost` in (x_k, u_k): gradients exact (through τ and x⁻), Hessians
        Gauss–Newton."""
        c = touchdown_cost_derivatives(self.running_derivatives(False, x, u), self.running_cost(False, x, u),
                                       step.tau, step.tau_x, step.tau_u)
        if self.contact_cost is None:
            return c
        g, H = self.contact_cost.derivatives(step.x_minus)
        Dx, Du = step.x_minus_x, step.x_minus_u
        return CostDerivatives(c.l_x + Dx.T @ g, c.l_u + Du.T @ g, c.l_xx + Dx.T @ H @ Dx, c.l_uu + Du.T @ H @ Du,
                               c.l_ux + Du.T @ H @ Dx)

    def terminal(self, x) -> float:
        return float(self.terminal_cost.value(x))

    def terminal_derivatives(self, x) -> tuple[np.ndarray, np.ndarray]:
        l_x, l_xx = self.terminal_cost.derivatives(x)
        return np.asarray(l_x), np.asarray(l_xx)


def _control_box(control_bounds, nu: int) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) of a box given as (lower, upper) or None (±inf)."""
    if control_bounds is None:
        return np.full(nu, -np.inf), np.full(nu, np.inf)
    try:
        lower, upper = (np.array(b, dtype=float).reshape(-1) for b in control_bounds)
    except (TypeError, ValueError):
        raise ValueError(f"control_bounds must be (lower, upper), each {nu} numbers, got {control_bounds!r}.")
    if lower.shape != (nu,) or upper.shape != (nu,) or np.any(np.isnan(lower)) or np.any(np.isnan(upper)):
        raise ValueError(f"control_bounds must be (lower, upper), each {nu} numbers, got {control_bounds!r}.")
    if np.any(lower >= upper):
        raise ValueError(f"control_bounds: every lower bound must be below its upper bound, got lower "
                         f"{lower.tolist()} and upper {upper.tolist()}.")
    return lower, upper


def touchdown_cost_derivatives(cost: CostDerivatives, value: float, tau: float, tau_x, tau_u) -> CostDerivatives:
    """The derivatives of τ l^F(x, u), the touchdown period's running cost in (T7): gradients exact, Hessians
    Gauss–Newton (τ l_xx, τ l_uu, τ l_ux: τ's own curvature left out, as the dynamics' is)."""
    return CostDerivatives(tau * cost.l_x + value * tau_x, tau * cost.l_u + value * tau_u, tau * cost.l_xx,
                           tau * cost.l_uu, tau * cost.l_ux)
