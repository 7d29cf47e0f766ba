"""A step as a touchdown problem of the events layer (rh_ddp.events.legged_landing with ``[contacts] before``): the
zoo's Solo12 trot step, one diagonal pair on the ground from the start, the other touching down. Its mode before the
touchdown holds the stance pair, its guard is the lifted pair's, its impact stops every foot on the ground after it;
the touchdown period's Jacobians and the event-triggered gradient against central differences, off-nominal."""

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("example_robot_data")

from rh_ddp.config import load_config  # noqa: E402
from rh_ddp.events import EventPolicy, FeedbackLaw, GroundGuard  # noqa: E402
from rh_ddp.events import touchdown_step  # noqa: E402
from rh_ddp.events.legged_landing import landing_from_config  # noqa: E402
from rh_ddp.events.mode import semi_implicit_step  # noqa: E402
from rh_ddp.events.multibody import StanceDynamics  # noqa: E402
from rh_ddp.legged.model import LWA  # noqa: E402
from rh_ddp.numdiff import central_difference  # noqa: E402

from event_gradient_check import check_event_gradient  # noqa: E402

CONFIG = Path(__file__).resolve().parents[1] / "examples" / "zoo" / "solo12_trot.toml"


@pytest.fixture(scope="module")
def step():
    return landing_from_config(load_config(CONFIG), post_steps=4)


def _feet_velocities(model, frames, x):
    import pinocchio as pin
    data = model.createData()
    nv = model.nv
    pin.forwardKinematics(model, data, x[:nv], x[nv:])
    pin.updateFramePlacements(model, data)
    return np.array([pin.getFrameVelocity(model, data, model.getFrameId(f), LWA).linear for f in frames])


def test_the_step_holds_its_stance_pair_and_lands_the_other(step):
    p = step.problem
    assert step.held_feet == ("FR_FOOT", "HL_FOOT")
    assert isinstance(p.flight, StanceDynamics) and list(p.flight.contacts.contact_frames) == ["FR_FOOT", "HL_FOOT"]
    assert p.foot.frames == ["FL_FOOT", "HR_FOOT"]
    assert abs(p.foot.value(p.x0) - step.ground - 0.03) < 1e-6  # the config's swing clearance
    # the held feet are held at the velocity level before the touchdown (their speed damped by 1 − 2 ω dt = 0.6 a
    # period, to first order), and every foot is stopped by the impact
    rng = np.random.default_rng(0)
    x = p.x0.copy()
    x[p.nx // 2:] = rng.normal(scale=0.3, size=p.nx // 2)
    x_next = semi_implicit_step(p.flight, x, np.zeros(p.nu), p.dt)
    model = p.foot.model
    held = _feet_velocities(model, ["FR_FOOT", "HL_FOOT"], x_next)
    before = _feet_velocities(model, ["FR_FOOT", "HL_FOOT"], x)
    assert np.allclose(held, 0.6 * before, atol=0.05 * np.abs(before).max())
    x_plus = p.reset.apply(x)
    assert np.abs(_feet_velocities(model, ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"], x_plus)).max() < 1e-9


@pytest.mark.parametrize("seed", [0, 1])
def test_the_steps_touchdown_jacobians_match_central_differences(step, seed):
    p = step.problem
    rng = np.random.default_rng(seed)
    x = p.x0.copy()
    x[6:p.nx // 2] += rng.uniform(-0.1, 0.1, p.nx // 2 - 6)
    x[p.nx // 2:] = rng.normal(scale=0.3, size=p.nx // 2)
    x[p.nx // 2 + 2] = -1.0  # the base coming down at 1 m/s: the lifted feet descend
    u = rng.normal(scale=0.5, size=p.nu)
    ground = p.foot.value(semi_implicit_step(p.flight, x, u, 0.4 * p.dt))
    assert ground < p.foot.value(x)
    guard = GroundGuard(p.foot, ground)
    td = touchdown_step(p.flight, p.stance, guard, p.reset, x, u, p.dt)
    assert 0.02 < td.tau < 0.98  # inside the period (the held feet's constraint bends the swing feet's path)

    def plus(z, w):
        return touchdown_step(p.flight, p.stance, guard, p.reset, z, w, p.dt).x_plus

    def rel(a, b):
        return np.abs(a - b).max() / max(1.0, np.abs(b).max())

    assert rel(td.A_plus, central_difference(lambda z: plus(z, u), x)) < 1e-5
    assert rel(td.B_plus, central_difference(lambda w: plus(x, w), u)) < 1e-5


def test_the_event_triggered_gradient_through_the_step(step):
    p = step.problem
    pre, post = step.pd_laws()
    rng = np.random.default_rng(3)
    pre = FeedbackLaw(pre.xs, rng.normal(scale=0.2, size=pre.us.shape), pre.Ks)
    check_event_gradient(p, EventPolicy(pre, post), step.ground - 0.004, controls=False)
