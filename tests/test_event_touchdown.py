"""The guard-triggered period with a sub-step touchdown (rh_ddp.events.touchdown): the touchdown fraction to
machine precision, the exact Jacobians (the discrete saltation matrix, eq. (T5) of docs/design-terrain.md) against
central finite differences at off-nominal points and at crossings near τ → 0 and τ → 1, and their dt → 0 limit,
the classical saltation matrix (T6); and the touchdown continued past a period's ends (eq. (T17) of
rh_ddp.solvers.event_tree), its derivatives the same way."""

import numpy as np
import pytest

from rh_ddp.events import (FootHeight, GrazingTouchdown, GroundGuard, Mode, Reset, StateComponentHeight,
                           classical_saltation,
                           contact_saltation, continued_fraction, continued_touchdown_step, crossing_fraction,
                           semi_implicit_jacobians, semi_implicit_step, touchdown_step)
from rh_ddp.events.hopper import HopperFlight, HopperStance, hopper_foot, hopper_impact
from rh_ddp.numdiff import central_difference


class Swinging(Mode):
    """A nonlinear test mode (a pendulum-like q0 coupled to a falling q1): nothing in the step is linear."""

    nv, nu = 2, 2

    def __init__(self, c=1.0):
        self.c = c

    def acceleration(self, x, u):
        q0, q1, v0, v1 = x
        return np.array([-self.c * np.sin(q0) + u[0] - 0.1 * v0 * q1, -9.81 + u[1] * np.cos(q0) + 0.2 * v0 * v1])

    def acceleration_jacobians(self, x, u):
        q0, q1, v0, v1 = x
        a_x = np.array([[-self.c * np.cos(q0), -0.1 * v0, -0.1 * q1, 0.0],
                        [-u[1] * np.sin(q0), 0.0, 0.2 * v1, 0.2 * v0]])
        a_u = np.array([[1.0, 0.0], [0.0, np.cos(q0)]])
        return a_x, a_u


class TipHeight(FootHeight):
    """A leg tip: q1 − 0.2 cos q0 + 0.05 q0²."""

    def value(self, x):
        return float(x[1] - 0.2 * np.cos(x[0]) + 0.05 * x[0] ** 2)

    def gradient(self, x):
        return np.array([0.2 * np.sin(x[0]) + 0.1 * x[0], 1.0, 0.0, 0.0])


class Bounce(Reset):
    """A nonlinear reset: the velocities mixed by the configuration."""

    def apply(self, x):
        q0, q1, v0, v1 = x
        return np.array([q0, q1, v0 + 0.3 * np.sin(q0) * v1, -0.2 * v1 + 0.1 * v0 * v0])

    def jacobian(self, x):
        q0, q1, v0, v1 = x
        return np.array([[1, 0, 0, 0], [0, 1, 0, 0],
                         [0.3 * np.cos(q0) * v1, 0, 1, 0.3 * np.sin(q0)], [0, 0, 0.2 * v0, -0.2]], dtype=float)


def nonlinear_system(ground=0.0):
    return Swinging(1.0), Swinging(2.5), GroundGuard(TipHeight(), ground), Bounce()


def hopper_system(ground=0.0):
    return HopperFlight(), HopperStance(), GroundGuard(hopper_foot(), ground), hopper_impact()


def state_crossing_at(system, x_ref, u, dt, tau_target):
    """x_ref shifted in its foot coordinate q1 so that the period's touchdown comes at τ = tau_target."""
    flight, _, guard, _ = system

    def miss(shift):
        x = x_ref.copy()
        x[1] += shift
        return guard.value(semi_implicit_step(flight, x, u, tau_target * dt))

    from scipy.optimize import brentq
    shift = brentq(miss, -1.0, 1.0, xtol=1e-15)
    x = x_ref.copy()
    x[1] += shift
    return x


SYSTEMS = {"nonlinear": (nonlinear_system, np.array([0.3, 0.25, 0.4, -1.2]), np.array([0.7, 2.0])),
           "hopper": (hopper_system, np.array([0.42, 0.1, -1.1, -1.3]), np.array([3.0]))}


def test_semi_implicit_step_jacobians_match_finite_differences():
    mode = Swinging()
    x, u, h = np.array([0.3, -0.2, 0.5, 1.1]), np.array([0.4, -0.7]), 0.013
    jac = semi_implicit_jacobians(mode, x, u, h)
    assert np.allclose(jac.f_x, central_difference(lambda z: semi_implicit_step(mode, z, u, h), x, h=1e-6), atol=1e-9)
    assert np.allclose(jac.f_u, central_difference(lambda z: semi_implicit_step(mode, x, z, h), u, h=1e-6), atol=1e-9)
    f_h = (semi_implicit_step(mode, x, u, h + 1e-6) - semi_implicit_step(mode, x, u, h - 1e-6)) / 2e-6
    assert np.allclose(jac.f_h, f_h, atol=1e-8)


@pytest.mark.parametrize("name", SYSTEMS)
@pytest.mark.parametrize("tau_target", [1e-4, 0.37, 1 - 1e-4])
def test_touchdown_fraction_reaches_the_guard_to_machine_precision(name, tau_target):
    make, x_ref, u = SYSTEMS[name]
    system = make(0.02)
    dt = 0.01
    x = state_crossing_at(system, x_ref, u, dt, tau_target)
    flight, _, guard, _ = system
    tau = crossing_fraction(flight, guard, x, u, dt)
    assert tau == pytest.approx(tau_target, rel=1e-9)
    assert abs(guard.value(semi_implicit_step(flight, x, u, tau * dt))) <= 1e-15


@pytest.mark.parametrize("name", SYSTEMS)
@pytest.mark.parametrize("tau_target", [1e-4, 0.37, 1 - 1e-4])
def test_touchdown_jacobians_match_central_finite_differences(name, tau_target):
    make, x_ref, u = SYSTEMS[name]
    system = make(0.02)
    dt = 0.01
    x = state_crossing_at(system, x_ref, u, dt, tau_target)
    step = touchdown_step(*system, x, u, dt)
    eps = 1e-8  # moves τ by ~1e-6 at these speeds: the crossing stays inside the period
    fd_x = central_difference(lambda z: touchdown_step(*system, z, u, dt).x_next, x, h=eps)
    fd_u = central_difference(lambda z: touchdown_step(*system, x, z, dt).x_next, u, h=eps)
    scale = 1.0 + np.abs(step.A).max()
    assert np.abs(step.A - fd_x).max() <= 1e-6 * scale
    assert np.abs(step.B - fd_u).max() <= 1e-6 * (1.0 + np.abs(step.B).max())
    fd_plus_x = central_difference(lambda z: touchdown_step(*system, z, u, dt).x_plus, x, h=eps)
    fd_plus_u = central_difference(lambda z: touchdown_step(*system, x, z, dt).x_plus, u, h=eps)
    assert np.abs(step.A_plus - fd_plus_x).max() <= 1e-6 * (1.0 + np.abs(step.A_plus).max())
    assert np.abs(step.B_plus - fd_plus_u).max() <= 1e-6 * (1.0 + np.abs(step.B_plus).max())
    fd_tau = central_difference(lambda z: np.array([touchdown_step(*system, z, u, dt).tau]), x, h=eps)[0]
    assert np.allclose(step.tau_x, fd_tau, rtol=1e-5, atol=1e-5 * np.abs(fd_tau).max())
    # the saltation is not the smooth step's Jacobian: the touchdown's dependence on x matters
    smooth = semi_implicit_jacobians(system[1], system[3].apply(x), u, dt).f_x @ system[3].jacobian(x)
    assert np.abs(step.A - smooth).max() > 1e-2


@pytest.mark.parametrize("name", SYSTEMS)
def test_discrete_saltation_tends_to_the_classical_one_as_dt_shrinks(name):
    make, x_ref, u = SYSTEMS[name]
    system = make(0.0)
    flight, stance, guard, reset = system
    # a fixed pre-impact state on the guard, and a period that reaches it half-way
    x_star = state_crossing_at(system, x_ref, u, 0.0, 0.5)
    xi = classical_saltation(flight, stance, guard, reset, x_star, u)
    xi_contact = contact_saltation(flight, guard, reset, x_star, u)
    errors, contact_errors = [], []
    for dt in (1e-3, 1e-4, 1e-5):
        x_k = x_star.copy()
        for _ in range(30):  # x_k whose flight step of 0.5 dt ends at x_star (fixed point of one backward step)
            x_k = x_k + (x_star - semi_implicit_step(flight, x_k, u, 0.5 * dt))
        step = touchdown_step(*system, x_k, u, dt)
        assert step.tau == pytest.approx(0.5, abs=1e-9)
        errors.append(np.abs(step.A - xi).max())
        contact_errors.append(np.abs(step.A_plus - xi_contact).max())
    for errs, limit in ((errors, xi), (contact_errors, xi_contact)):
        assert errs[2] < 1e-3 * (1 + np.abs(limit).max())
        assert errs[1] / errs[2] > 5 and errs[0] / errs[1] > 5  # first order in dt
    assert np.abs(xi - xi_contact).max() > 1e-1  # the two limits differ by the stance flow over the time shift


def test_grazing_touchdown_has_no_derivative():
    from rh_ddp.events.touchdown import touchdown_fraction_gradients
    flight = HopperFlight()
    x, u, dt = np.array([0.4, 0.0, 0.0, 0.0]), np.array([0.0]), 0.01
    jac = semi_implicit_jacobians(flight, x, u, 0.0)  # f_h = (v, a): the foot's vertical speed is zero at h = 0
    with pytest.raises(GrazingTouchdown, match="zero normal speed"):
        touchdown_fraction_gradients(hopper_foot().gradient(x), jac, dt)


def test_touchdown_step_refuses_a_start_below_the_ground():
    flight, stance, guard, reset = hopper_system(0.1)
    with pytest.raises(ValueError, match="on or below the ground"):
        touchdown_step(flight, stance, guard, reset, np.array([0.4, 0.05, 0.0, -1.0]), np.array([0.0]), 0.01)
    # on it, exactly (g = 0: the contact is at the period's start, the previous period's touchdown)
    on = GroundGuard(StateComponentHeight(1, 4), 0.05)
    with pytest.raises(ValueError, match="on or below the ground"):
        touchdown_step(flight, stance, on, reset, np.array([0.4, 0.05, 0.0, -1.0]), np.array([0.0]), 0.01)


@pytest.mark.parametrize("name", SYSTEMS)
@pytest.mark.parametrize("tau_target, tau0", [(-0.03, 0.0), (-1e-4, 0.0), (1 + 1e-4, 1.0), (1.03, 1.0)])
def test_a_touchdown_continued_past_the_period_reaches_the_guard_and_its_jacobians_match_central_differences(
        name, tau_target, tau0):
    """Eq. (T17)'s continued step: the guard's root nearest τ0 outside (0, 1] (a contact just before the period's
    start, or just after its end), found to machine precision, and A⁺, B⁺, τ_x, τ_u, ∂x⁻ exact there."""
    make, x_ref, u = SYSTEMS[name]
    system = make(0.02)
    flight, _, guard, _ = system
    dt = 0.01
    x = state_crossing_at(system, x_ref, u, dt, tau_target)
    assert continued_fraction(flight, guard, x, u, dt, tau0) == pytest.approx(tau_target, rel=1e-9, abs=1e-13)
    step = continued_touchdown_step(*system, x, u, dt, tau0)
    assert abs(guard.value(step.x_minus)) <= 1e-15
    # the three parts of the period: flight for τ dt, the reset, stance for the rest (1 − τ) dt of the period
    flight_, stance, _, reset = system
    assert np.array_equal(step.x_minus, semi_implicit_step(flight_, x, u, step.tau * dt))
    assert np.array_equal(step.x_plus, reset.apply(step.x_minus))
    assert np.array_equal(step.x_next, semi_implicit_step(stance, step.x_plus, u, (1.0 - step.tau) * dt))

    def at(z, w):
        return continued_touchdown_step(*system, z, w, dt, tau0)

    eps = 1e-8
    for got, fd in ((step.A_plus, central_difference(lambda z: at(z, u).x_plus, x, h=eps)),
                    (step.B_plus, central_difference(lambda z: at(x, z).x_plus, u, h=eps)),
                    (step.x_minus_x, central_difference(lambda z: at(z, u).x_minus, x, h=eps)),
                    (step.x_minus_u, central_difference(lambda z: at(x, z).x_minus, u, h=eps))):
        assert np.abs(got - fd).max() <= 1e-6 * (1.0 + np.abs(got).max())
    fd_tau = central_difference(lambda z: np.array([at(z, u).tau]), x, h=eps)[0]
    assert np.allclose(step.tau_x, fd_tau, rtol=1e-5, atol=1e-5 * np.abs(fd_tau).max())
    # a control moves τ by (τ dt)²-small amounts: a large step keeps the difference above τ's rounding
    fd_tau_u = central_difference(lambda z: np.array([at(x, z).tau]), u, h=0.1)[0]
    assert np.allclose(step.tau_u, fd_tau_u, rtol=1e-3, atol=1e-3 * np.abs(step.tau_u).max())
    # inside the period the continued root is the period's own touchdown
    inside = state_crossing_at(system, x_ref, u, dt, 0.8 if tau0 else 0.2)
    assert continued_fraction(flight, guard, inside, u, dt, tau0) == pytest.approx(
        crossing_fraction(flight, guard, inside, u, dt), abs=1e-14)


def test_a_continued_touchdown_refuses_a_root_out_of_its_reach_and_a_grazing_crossing():
    make, x_ref, u = SYSTEMS["hopper"]
    system = make(0.02)
    flight, _, guard, _ = system
    dt = 0.01
    far = state_crossing_at(system, x_ref, u, dt, 0.9)
    with pytest.raises(ValueError, match="reach"):
        continued_fraction(flight, guard, far, u, dt, 0.0)
    at_rest = np.array([0.42, 0.1, 0.0, 0.0])  # foot and body still: the height does not change at τ = 0 under u = 0
    with pytest.raises(GrazingTouchdown):
        continued_fraction(flight, guard, at_rest, np.zeros(1), dt, 0.0)
