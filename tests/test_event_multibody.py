"""The multibody modes, guard and reset of rh_ddp.events.multibody against central finite differences on Solo12 in
its Euclidean base parametrisation, at off-nominal states (a tilted, yawed base, bent legs, moving), and the chart
to and from the free-flyer model."""

import numpy as np
import pinocchio as pin
import pytest

from rh_ddp.events import semi_implicit_jacobians, semi_implicit_step, touchdown_step, GroundGuard
from rh_ddp.events.multibody import (EulerBaseChart, FlightDynamics, LowestFootHeight, RigidImpact, StanceDynamics,
                                     euclidean_floating_base)
from rh_ddp.numdiff import central_difference

erd = pytest.importorskip("example_robot_data")
FEET = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]


@pytest.fixture(scope="module")
def solo():
    robot = erd.load("solo12")
    return robot.model, euclidean_floating_base(robot.urdf)


def _state(model, seed, height=0.30):
    rng = np.random.default_rng(seed)
    q = np.zeros(model.nv)
    q[:3] = [0.05, -0.02, height]
    q[3:6] = rng.uniform(-0.3, 0.3, 3)
    q[6:] = np.tile([0.1, 0.8, -1.6], 4) + rng.uniform(-0.2, 0.2, 12)
    v = rng.normal(scale=0.5, size=model.nv)
    return np.concatenate([q, v]), rng.normal(scale=0.5, size=12)


def _relative(a, b):
    return np.abs(a - b).max() / max(1.0, np.abs(b).max())


def test_the_euclidean_twin_has_the_free_flyers_bodies(solo):
    free, model = solo
    assert model.nq == model.nv == free.nv
    assert pin.computeTotalMass(model) == pytest.approx(pin.computeTotalMass(free), rel=1e-12)


@pytest.mark.parametrize("seed", [0, 1])
def test_chart_round_trip_and_same_feet(solo, seed):
    free, model = solo
    chart = EulerBaseChart(free, model)
    x, _ = _state(model, seed)
    x_ff = chart.to_free_flyer(x)
    assert np.allclose(chart.from_free_flyer(x_ff), x, atol=1e-12)
    d_e, d_f = model.createData(), free.createData()
    pin.forwardKinematics(model, d_e, x[:18], x[18:])
    pin.forwardKinematics(free, d_f, x_ff[:19], x_ff[19:])
    for name in FEET:
        f_e, f_f = model.getFrameId(name), free.getFrameId(name)
        pin.updateFramePlacements(model, d_e)
        pin.updateFramePlacements(free, d_f)
        assert np.allclose(d_e.oMf[f_e].translation, d_f.oMf[f_f].translation, atol=1e-12)
        v_e = pin.getFrameVelocity(model, d_e, f_e, pin.LOCAL_WORLD_ALIGNED).linear
        v_f = pin.getFrameVelocity(free, d_f, f_f, pin.LOCAL_WORLD_ALIGNED).linear
        assert np.allclose(v_e, v_f, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("mode_name", ["flight", "stance"])
def test_mode_jacobians_match_central_differences(solo, seed, mode_name):
    _, model = solo
    mode = FlightDynamics(model) if mode_name == "flight" else StanceDynamics(model, FEET, dt=0.01)
    x, u = _state(model, seed)
    a_x, a_u = mode.acceleration_jacobians(x, u)
    assert _relative(a_x, central_difference(lambda z: mode.acceleration(z, u), x)) < 1e-6
    assert _relative(a_u, central_difference(lambda w: mode.acceleration(x, w), u)) < 1e-6
    jac = semi_implicit_jacobians(mode, x, u, 0.004)
    assert _relative(jac.f_x, central_difference(lambda z: semi_implicit_step(mode, z, u, 0.004), x)) < 1e-6


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lowest_foot_and_impact_jacobians(solo, seed):
    _, model = solo
    foot = LowestFootHeight(model, FEET)
    x, _ = _state(model, seed)
    heights = foot.heights(x)
    assert np.sort(heights)[1] - heights.min() > 1e-4  # away from a tie, where the minimum has a kink
    assert _relative(foot.gradient(x), central_difference(foot.value, x)) < 1e-7
    reset = RigidImpact(model, FEET)
    assert _relative(reset.jacobian(x), central_difference(reset.apply, x)) < 1e-6
    x_plus = reset.apply(x)
    pin.computeJointJacobians(model, model.createData(), x_plus[:18])
    data = model.createData()
    pin.computeJointJacobians(model, data, x_plus[:18])
    pin.updateFramePlacements(model, data)
    for name in FEET:  # the impacting feet stop
        J = pin.getFrameJacobian(model, data, model.getFrameId(name), pin.LOCAL_WORLD_ALIGNED)[:3]
        assert np.abs(J @ x_plus[18:]).max() < 1e-10


@pytest.mark.parametrize("seed", [0, 3])
def test_touchdown_period_jacobians_match_central_differences(solo, seed):
    """The discrete saltation (T5a) through the multibody guard and reset: A⁺, B⁺ and τ's gradients."""
    _, model = solo
    flight, stance = FlightDynamics(model), StanceDynamics(model, FEET, dt=0.01)
    foot, reset = LowestFootHeight(model, FEET), RigidImpact(model, FEET)
    x, u = _state(model, seed)
    x[18 + 2] = -1.0  # falling at 1 m/s
    dt = 0.01
    lowest = foot.value(semi_implicit_step(flight, x, u, 0.4 * dt))
    guard = GroundGuard(foot, lowest)  # a ground the lowest foot meets 40 % into the period
    step = touchdown_step(flight, stance, guard, reset, x, u, dt)
    assert 0.2 < step.tau < 0.6

    def plus(z, w):
        return touchdown_step(flight, stance, guard, reset, z, w, dt).x_plus

    def tau(z, w):
        return np.array([touchdown_step(flight, stance, guard, reset, z, w, dt).tau])

    assert _relative(step.A_plus, central_difference(lambda z: plus(z, u), x)) < 1e-5
    assert _relative(step.B_plus, central_difference(lambda w: plus(x, w), u)) < 1e-5
    assert _relative(step.tau_x, central_difference(lambda z: tau(z, u), x)[0]) < 1e-6
    assert _relative(step.tau_u, central_difference(lambda w: tau(x, w), u)[0]) < 1e-6


@pytest.mark.parametrize("seed", [0, 1])
def test_level_feet_cost_gradient_and_gauss_newton_hessian(solo, seed):
    from rh_ddp.events.multibody import LevelFeetCost
    _, model = solo
    cost = LevelFeetCost(model, FEET, 1e3)
    x, _ = _state(model, seed)
    g, H = cost.derivatives(x)
    assert _relative(g, central_difference(cost.value, x)) < 1e-7
    assert np.allclose(H, H.T) and np.linalg.eigvalsh(H).min() > -1e-9
    level = x.copy()
    level[3:] = 0.0  # level base, the legs in the same pose: every foot at one height
    level[6:18] = np.tile([0.0, 0.8, -1.6], 4)
    assert cost.value(level) < 1e-20
