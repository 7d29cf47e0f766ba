"""The momentum about a point-foot support line (rh_ddp.legged.support_line): which axes are free, that no joint
torque changes the momentum about them (only gravity), that a rigid impact keeps it, and what D does to it on the
zoo's Bolt landing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from rh_ddp.config import load_config
from rh_ddp.legged import ContactDynamics, load_robot
from rh_ddp.legged.support_line import free_axes, injected_line_momentum, momentum_about
from rh_ddp.rollout import Policy

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
BOLT_LANDING = EXAMPLES / "zoo" / "bolt_landing.toml"
SOLO12_LANDING = EXAMPLES / "solo12_landing.toml"


def test_free_axes_of_one_point_a_line_a_polygon_and_flat_contacts():
    _, axes = free_axes([[0.1, 0.2, 0.0]])
    assert np.allclose(axes, np.eye(3))
    p, axes = free_axes([[0.0, -0.1, 0.0], [0.0, 0.1, 0.0]])
    assert np.allclose(p, 0.0) and np.allclose(axes, [[0.0, 1.0, 0.0]])
    _, axes = free_axes([[0.0, 0.1, 0.0], [0.0, -0.1, 0.0]])  # the same line, the same sign
    assert np.allclose(axes, [[0.0, 1.0, 0.0]])
    _, axes = free_axes([[0.0, 0.0, 0.0], [0.2, 0.1, 0.0], [0.4, 0.2, 0.0]])  # three on one line
    assert axes.shape == (1, 3) and np.allclose(np.abs(axes @ [2.0, 1.0, 0.0]), np.sqrt(5.0))
    assert free_axes([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0], [0.0, 0.2, 0.0]])[1].shape == (0, 3)
    assert free_axes([[0.0, -0.1, 0.0], [0.0, 0.1, 0.0]], "6d")[1].shape == (0, 3)


def _bolt_stance():
    robot = load_robot("bolt")
    model = robot.model
    q = pin.neutral(model)
    q[7:] = [0.0, 0.6, -1.2, 0.0, 0.6, -1.2]
    mode = ContactDynamics.anchored_at(model, ["FL_FOOT", "FR_FOOT"], np.concatenate([q, np.zeros(model.nv)]))
    return model, mode, q


def test_no_joint_torque_changes_the_momentum_about_the_foot_line_only_gravity():
    model, mode, q = _bolt_stance()
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    feet = np.array([data.oMf[model.getFrameId(f)].translation for f in ("FL_FOOT", "FR_FOOT")])
    p, axes = free_axes(feet)
    assert axes.shape == (1, 3)
    rng = np.random.default_rng(0)
    m = pin.computeTotalMass(model)
    other = np.cross(axes[0], [0.0, 0.0, 1.0])  # a horizontal axis across the line
    rates_across = []
    for _ in range(4):
        v = np.zeros(model.nv)  # the feet at rest: a null-space velocity of the contacts
        u = rng.uniform(-2.0, 2.0, model.nv - 6)
        a = np.asarray(mode.acceleration(q, v, u)[0])
        dh = pin.computeCentroidalMomentumTimeVariation(model, data, q, v, a)
        c = pin.centerOfMass(model, data, q)
        rate = np.asarray(dh.angular) + np.cross(c - p, np.asarray(dh.linear))  # d/dt of the momentum about p
        gravity = np.cross(c - p, m * np.asarray(model.gravity.linear))
        assert axes[0] @ rate == pytest.approx(axes[0] @ gravity, abs=1e-9 * max(1.0, abs(axes[0] @ gravity)))
        rates_across.append(other @ rate)
    # across the line the torques do change it (the contact forces' moment), by their random amounts
    assert np.ptp(rates_across) > 1e-2


def test_the_bolt_landing_keeps_its_momentum_through_the_impact_and_D_changes_it():
    config = load_config(BOLT_LANDING)
    problem = config.problem
    xs = Policy.open_loop(problem, np.zeros((problem.horizon, problem.nu))).xs  # the zero-torque fall
    found = injected_line_momentum(problem, xs)
    assert len(found) == 1
    lm = found[0]
    assert lm.step == 12 and lm.frames == ("FL_FOOT", "FR_FOOT") and lm.axes.shape == (1, 3)
    # the impact's impulses act on the line: the momentum about it is the same just after the nominal impact
    assert lm.nominal == pytest.approx(lm.before, rel=1e-8, abs=1e-10)
    # d scales the base's velocity after the impact: the change is linear in d, so opposite vertices cancel
    vertices = problem.disturbance_set.vertices
    for i, d in enumerate(vertices):
        j = int(np.argmin(np.linalg.norm(vertices + d, axis=1)))
        assert lm.change[i] == pytest.approx(-lm.change[j], rel=1e-6, abs=1e-9)
    largest, _ = lm.largest()
    assert largest > 1e-3 and np.all(np.isfinite(lm.capture_shift))


def test_a_landing_on_four_feet_has_no_free_axis():
    config = load_config(SOLO12_LANDING)
    problem = config.problem
    assert injected_line_momentum(problem, np.tile(problem.x0, (problem.horizon + 1, 1))) == []


def test_momentum_about_a_point_of_a_body_at_rest_is_zero():
    model, _, q = _bolt_stance()
    L = momentum_about(model, model.createData(), q, np.zeros(model.nv), np.zeros(3))
    assert np.allclose(L, 0.0)


def test_the_plan_report_says_what_D_asks_of_the_line():
    import json

    from rh_ddp.legged.support_line import line_momentum_records
    from rh_ddp.plan_report import verification_lines

    config = load_config(BOLT_LANDING)
    problem = config.problem
    xs = Policy.open_loop(problem, np.zeros((problem.horizon, problem.nu))).xs
    ds = problem.disturbance_set.grid(3)
    records = line_momentum_records(problem, xs, ds)
    assert len(records) == 1 and json.loads(json.dumps(records)) == records
    (line,) = records
    largest, at = injected_line_momentum(problem, xs, ds)[0].largest()
    assert line["largest_change"] == largest and line["at"] == at.tolist() and line["frames"] == ["FL_FOOT", "FR_FOOT"]
    assert line["crossing_speed"] > 0 and line["capture_shift"] > 0
    report = {"results": {"rh-ddp": {"verified_worst": {"cost": 1.0, "d": [0.0, 0.0], "points_tried": 9},
                                     "support_line": records}}}
    text = "\n".join(verification_lines(report))
    assert "the contacts FL_FOOT, FR_FOOT lie on one line" in text and f"{largest:.3g} kg m^2/s" in text
