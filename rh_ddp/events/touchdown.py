r"""One control period through a touchdown: the guard-triggered step with a sub-step touchdown time and its exact
derivatives, the discrete saltation matrix (docs/design-terrain.md, eqs. (T3)–(T6)).

From x_k under the held control u_k, the flight step of the whole period dt ends below the ground
(g(f^F_dt(x_k, u_k)) ≤ 0, with g(x_k) > 0). The touchdown fraction τ ∈ (0, 1] is the first root of

.. math::  \varphi(\tau) = g\big(f^F_{\tau\,dt}(x_k, u_k)\big) = 0                                  \quad (T3)

(bracketed on a grid of τ, then Brent's method and a Newton polish to machine precision). The step is the flight
part of length τ dt, the reset, and the stance part of the remaining (1 − τ) dt under the same u_k:

.. math::  x^- = f^F_{\tau dt}(x_k, u_k), \quad x^+ = R(x^-), \quad x_{k+1} = f^S_{(1-\tau) dt}(x^+, u_k).

τ depends on (x_k, u_k) through (T3); by the implicit function theorem, with f^F_h = ∂f^F/∂h at h = τ dt,

.. math::  \tau_x = -\frac{g_x f^F_x}{dt\; g_x f^F_h}, \qquad \tau_u = -\frac{g_x f^F_u}{dt\; g_x f^F_h}  \quad (T4)

and the chain rule through the three parts (the stance part's length falls as τ grows) gives

.. math::  A = f^S_x R_x (f^F_x + dt\, f^F_h \tau_x) - dt\, f^S_h \tau_x, \qquad
           B = f^S_x R_x (f^F_u + dt\, f^F_h \tau_u) + f^S_u - dt\, f^S_h \tau_u              \quad (T5)

A is the discrete saltation matrix. As dt → 0 (f_x → I, f^F_h → F⁻, f^S_h → F⁺) it tends to the classical one,

.. math::  \Xi = R_x + \frac{(F^+ - R_x F^-)\, g_x}{g_x F^-}                                         \quad (T6)

(:func:`classical_saltation`). A crossing with g_x f^F_h = 0 (grazing) has no derivative: :class:`GrazingTouchdown`.

**Switching at the contact.** A controller that switches to its stance law at the contact instant, its periods
restarting there, needs the period only up to the reset, x⁺ = R(f^F_{τdt}(x_k, u_k)):

.. math::  A^+ = R_x (f^F_x + dt\, f^F_h \tau_x), \qquad B^+ = R_x (f^F_u + dt\, f^F_h \tau_u)          \quad (T5a)

(the first factor of (T5)). This is what the event-triggered rollouts and the solver use: with it the cost is
continuous where the touchdown moves from one period to the next (docs/design-terrain.md, "Why switch at the
contact"). As dt → 0, A⁺ tends to R_x (I − F⁻ g_x / (g_x F⁻)) = Ξ − F⁺ g_x / (g_x F⁻): Ξ compares the
perturbed and nominal trajectories at the same clock time, A⁺ at the same time after their own contacts, and the
two differ by the stance flow over the shift of the contact time (:func:`contact_saltation`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.optimize import brentq

from .mode import Mode, semi_implicit_jacobians, semi_implicit_step, vector_field

#: Points of the grid on which the first sign change of φ(τ) is bracketed before Brent's method (a foot that dips
#: below its ground and rises again within a fraction 1/16 of a period is not resolved).
CROSSING_GRID = 17


class GrazingTouchdown(ArithmeticError):
    """The guard is crossed tangentially (g_x f_h = 0): the touchdown time has no derivative."""


class TouchdownStep(NamedTuple):
    """One period through a touchdown: the state at its end, the fraction τ, the states just before and after the
    reset, and the exact Jacobians A = ∂x_{k+1}/∂x_k (the discrete saltation matrix), B = ∂x_{k+1}/∂u_k, those of
    the post-reset state, A⁺ = ∂x⁺/∂x_k, B⁺ = ∂x⁺/∂u_k, the gradients of τ, eqs. (T4)–(T5a), and those of the
    pre-impact state."""

    x_next: np.ndarray
    tau: float
    x_minus: np.ndarray
    x_plus: np.ndarray
    A: np.ndarray
    B: np.ndarray
    tau_x: np.ndarray
    tau_u: np.ndarray
    A_plus: np.ndarray
    B_plus: np.ndarray
    x_minus_x: np.ndarray     # ∂x⁻/∂x_k, the flight part with its length moving with τ
    x_minus_u: np.ndarray     # ∂x⁻/∂u_k


def crossing_fraction(flight: Mode, guard, x: np.ndarray, u: np.ndarray, dt: float) -> float:
    """Eq. (T3): the first τ ∈ (0, 1] at which the flight step of length τ dt reaches the guard, to machine
    precision. Requires g(x) > 0 ≥ g(f^F_dt(x, u))."""
    def phi(tau):
        return guard.value(semi_implicit_step(flight, x, u, tau * dt))

    if not phi(0.0) > 0.0:
        raise ValueError(f"the touchdown step starts on or below the ground (g = {phi(0.0):.3g}).")
    grid = np.linspace(0.0, 1.0, CROSSING_GRID)
    values = [phi(t) for t in grid]
    first = next((i for i, v in enumerate(values) if v <= 0.0), None)
    if first is None:
        raise ValueError("the flight step does not reach the guard within the period.")
    lo, hi = grid[first - 1], grid[first]
    tau = hi if values[first] == 0.0 else brentq(phi, lo, hi, xtol=1e-17, rtol=4 * np.finfo(float).eps,
                                                 maxiter=200)
    for _ in range(2):  # Newton polish: brentq stops within its tolerance, Newton reaches the rounding floor
        slope = _guard_rate(flight, guard, x, u, tau, dt)
        if slope == 0.0:
            break
        step = phi(tau) / slope
        if not lo <= tau - step <= hi:
            break
        tau -= step
    return float(tau)


def _guard_rate(flight: Mode, guard, x, u, tau: float, dt: float) -> float:
    """dφ/dτ = dt g_x f^F_h at τ."""
    jac = semi_implicit_jacobians(flight, x, u, tau * dt)
    return float(dt * guard.gradient(semi_implicit_step(flight, x, u, tau * dt)) @ jac.f_h)


def touchdown_fraction_gradients(g_x: np.ndarray, flight_jac, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (T4): (τ_x, τ_u) from the guard's gradient at x⁻ and the flight part's Jacobians at h = τ dt."""
    rate = dt * float(g_x @ flight_jac.f_h)
    if rate == 0.0 or not np.isfinite(rate):
        raise GrazingTouchdown("the foot reaches the ground with zero normal speed (g_x f_h = 0): the touchdown "
                               "time has no derivative.")
    return -(g_x @ flight_jac.f_x) / rate, -(g_x @ flight_jac.f_u) / rate


def pre_impact_jacobians(flight_jac, tau_x, tau_u, dt: float):
    """(∂x⁻/∂x_k, ∂x⁻/∂u_k): the flight part's Jacobians with its length moving with τ."""
    return (flight_jac.f_x + dt * np.outer(flight_jac.f_h, tau_x),
            flight_jac.f_u + dt * np.outer(flight_jac.f_h, tau_u))


def contact_jacobians(flight_jac, R_x: np.ndarray, tau_x, tau_u, dt: float):
    """Eq. (T5a): (A⁺, B⁺) of the post-reset state."""
    dxm_dx, dxm_du = pre_impact_jacobians(flight_jac, tau_x, tau_u, dt)
    return R_x @ dxm_dx, R_x @ dxm_du


def touchdown_jacobians(flight_jac, R_x: np.ndarray, stance_jac, tau_x, tau_u, dt: float):
    """Eq. (T5): (A, B) of the whole period from its three parts' Jacobians and τ's gradients."""
    A_plus, B_plus = contact_jacobians(flight_jac, R_x, tau_x, tau_u, dt)
    A = stance_jac.f_x @ A_plus - dt * np.outer(stance_jac.f_h, tau_x)
    B = stance_jac.f_x @ B_plus + stance_jac.f_u - dt * np.outer(stance_jac.f_h, tau_u)
    return A, B


def touchdown_step(flight: Mode, stance: Mode, guard, reset, x: np.ndarray, u: np.ndarray, dt: float) -> TouchdownStep:
    """One period of length dt from x under u through the touchdown on ``guard``, with its exact derivatives."""
    return _touchdown_at(flight, stance, guard, reset, x, u, dt, crossing_fraction(flight, guard, x, u, dt))


def continued_fraction(flight: Mode, guard, x: np.ndarray, u: np.ndarray, dt: float, tau0: float) -> float:
    r"""The root of eq. (T3) nearest ``tau0`` by Newton's method, not confined to (0, 1]: the touchdown fraction of
    a period continued smoothly past its ends (eq. (T17) of :mod:`rh_ddp.solvers.event_tree`: from τ0 = 0 the
    fraction of a contact that happened just before the period's start, τ < 0; from τ0 = 1 that of one just after
    its end, τ > 1). Raises :class:`GrazingTouchdown` where φ'(τ) vanishes and ValueError where Newton's method does
    not settle within :data:`CONTINUATION_REACH` of ``tau0``."""
    def phi(tau):
        return guard.value(semi_implicit_step(flight, x, u, tau * dt))

    tau = float(tau0)
    for _ in range(CONTINUATION_NEWTON_STEPS):
        slope = _guard_rate(flight, guard, x, u, tau, dt)
        if slope == 0.0 or not np.isfinite(slope):
            raise GrazingTouchdown("the foot's height does not change along the step (g_x f_h = 0): no continued "
                                   "touchdown time.")
        step = phi(tau) / slope
        tau -= step
        if not abs(tau - tau0) <= CONTINUATION_REACH:
            raise ValueError(f"the guard's root continued from τ = {tau0:g} leaves its reach ({tau:.3g}).")
        if abs(step) <= 4 * np.finfo(float).eps * max(1.0, abs(tau)):
            return tau
    return tau


def continued_touchdown_step(flight: Mode, stance: Mode, guard, reset, x: np.ndarray, u: np.ndarray, dt: float,
                             tau0: float) -> TouchdownStep:
    """:func:`touchdown_step` at the continued fraction of :func:`continued_fraction` (τ may leave (0, 1]: the
    flight part then lasts less than nothing or longer than the period, the formulas (T3)–(T5a) unchanged), with
    its exact derivatives."""
    return _touchdown_at(flight, stance, guard, reset, x, u, dt, continued_fraction(flight, guard, x, u, dt, tau0))


#: Newton steps :func:`continued_fraction` takes at most, and how far from its start it may go (in periods).
CONTINUATION_NEWTON_STEPS = 30
CONTINUATION_REACH = 0.5


def _touchdown_at(flight: Mode, stance: Mode, guard, reset, x: np.ndarray, u: np.ndarray, dt: float,
                  tau: float) -> TouchdownStep:
    x_minus = semi_implicit_step(flight, x, u, tau * dt)
    x_plus = reset.apply(x_minus)
    h_stance = (1.0 - tau) * dt
    x_next = semi_implicit_step(stance, x_plus, u, h_stance)
    flight_jac = semi_implicit_jacobians(flight, x, u, tau * dt)
    tau_x, tau_u = touchdown_fraction_gradients(guard.gradient(x_minus), flight_jac, dt)
    stance_jac = semi_implicit_jacobians(stance, x_plus, u, h_stance)
    R_x = reset.jacobian(x_minus)
    A, B = touchdown_jacobians(flight_jac, R_x, stance_jac, tau_x, tau_u, dt)
    A_plus, B_plus = contact_jacobians(flight_jac, R_x, tau_x, tau_u, dt)
    dxm_dx, dxm_du = pre_impact_jacobians(flight_jac, tau_x, tau_u, dt)
    return TouchdownStep(x_next, tau, x_minus, x_plus, A, B, tau_x, tau_u, A_plus, B_plus, dxm_dx, dxm_du)


def contact_saltation(flight: Mode, guard, reset, x_minus: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The dt → 0 limit of A⁺ (T5a) at x⁻ on the guard: R_x (I − F⁻ g_x / (g_x F⁻)), the jump of a perturbation
    compared at the same time after the contact."""
    F_minus = vector_field(flight, x_minus, u)
    g_x = guard.gradient(x_minus)
    R_x = reset.jacobian(x_minus)
    return R_x @ (np.eye(len(x_minus)) - np.outer(F_minus, g_x) / float(g_x @ F_minus))


def classical_saltation(flight: Mode, stance: Mode, guard, reset, x_minus: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Eq. (T6): the continuous-time saltation matrix Ξ at the pre-impact state x⁻ on the guard."""
    F_minus = vector_field(flight, x_minus, u)
    x_plus = reset.apply(x_minus)
    F_plus = vector_field(stance, x_plus, u)
    R_x = reset.jacobian(x_minus)
    g_x = guard.gradient(x_minus)
    return R_x + np.outer(F_plus - R_x @ F_minus, g_x) / float(g_x @ F_minus)
