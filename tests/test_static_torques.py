"""The standing torques (rh_ddp.legged.static_torques) against their definition, computed here with other Pinocchio
routines: the least-norm (u, λ) of B u + Jᵀλ = g(q), λ a force per point foot (three rows: a point contact has no
moment) or a force and a moment per flat sole (six rows), on Solo12's four point feet and TALOS's two soles."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from rh_ddp.legged import load_robot, static_torques

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _definition(model, q, frames, rows):
    """(u, the residual of B u + Jᵀλ = g at the best λ for that u) from the least-norm solution, by other routines:
    the frame Jacobians from computeFrameJacobian, g from RNEA at rest, B = [0; I] under the free-flyer."""
    data = model.createData()
    J = np.vstack([pin.computeFrameJacobian(model, data, q, model.getFrameId(f), LWA)[:rows] for f in frames])
    g = pin.rnea(model, data, q, np.zeros(model.nv), np.zeros(model.nv))
    B = np.vstack([np.zeros((6, model.nv - 6)), np.eye(model.nv - 6)])
    u = (np.linalg.pinv(np.hstack([B, J.T])) @ g)[:model.nv - 6]
    return u, J, g, B


def _residual(u, J, g, B):
    """min over λ of |B u + Jᵀλ − g|: whether u holds the pose with these contacts' rows alone."""
    lam = np.linalg.lstsq(J.T, g - B @ u, rcond=None)[0]
    return float(np.abs(B @ u + J.T @ lam - g).max())


@pytest.mark.parametrize("robot_name, frames, contact_type, rows", [
    ("solo12", ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"], "3d", 3),
    ("talos_legs", ["left_sole_link", "right_sole_link"], "6d", 6),
])
def test_the_standing_torques_are_the_least_norm_solution_with_the_contacts_rows(robot_name, frames, contact_type,
                                                                                 rows):
    robot = load_robot(robot_name)
    model = robot.model
    rng = np.random.default_rng(3)
    q0 = robot.reference("half_sitting" if robot_name == "talos_legs" else "standing")
    for q in (q0, pin.integrate(model, q0, np.concatenate([np.zeros(6), 0.05 * rng.standard_normal(model.nv - 6)]))):
        u = static_torques(model, q, frames, contact_type=contact_type)
        u_def, J, g, B = _definition(model, q, frames, rows)
        np.testing.assert_allclose(u, u_def, rtol=1e-9, atol=1e-9 * np.abs(u_def).max())
        assert _residual(u, J, g, B) < 1e-9 * np.abs(g).max()  # held by the contacts' own rows
        assert np.abs(u).max() > 1e-3 * np.abs(g).max()  # not the trivial answer


def test_without_contacts_a_fixed_base_arm_holds_its_weight_with_its_gravity_torques_and_the_ratio_is_exact():
    """No contact: u = g(q) exactly (B = I), and the least ratio r = max |g_j| / limit_j, the one way to hold the
    arm; below and above 1 as the limits say."""
    from rh_ddp.legged import static_torque_ratio

    model = pin.buildSampleModelManipulator()
    rng = np.random.default_rng(0)
    for _ in range(3):
        q = rng.uniform(-1.0, 1.0, model.nq)
        g = pin.rnea(model, model.createData(), q, np.zeros(6), np.zeros(6))
        np.testing.assert_allclose(static_torques(model, q, []), g, rtol=1e-12, atol=1e-12)
        limits = np.abs(g) * rng.uniform(2.0, 5.0, 6) + 1e-3
        r, u = static_torque_ratio(model, q, [], limits)
        assert np.isclose(r, np.max(np.abs(g) / limits), rtol=1e-7) and r < 0.5
        np.testing.assert_allclose(u, g, rtol=1e-7, atol=1e-9)
        r_low, _ = static_torque_ratio(model, q, [], limits / 4.0)
        assert np.isclose(r_low, 4.0 * r, rtol=1e-7) and r_low > 1.0  # no way to hold it within these


def test_on_four_feet_the_ratio_is_the_least_over_every_distribution_of_the_weight():
    """Solo12 standing: the weight can be spread over the feet in a six-dimensional family of ways; the ratio is the
    least max_j |u_j| / limit_j over all of them, here from a linear programme of our own over that family (its
    null-space coordinates, HiGHS's interior point), and the u returned holds the pose at that ratio."""
    from scipy.linalg import null_space
    from scipy.optimize import linprog

    from rh_ddp.legged import static_torque_ratio

    robot = load_robot("solo12")
    model, q = robot.model, robot.reference("standing")
    frames = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]
    _, J, g, B = _definition(model, q, frames, 3)
    A = np.hstack([B, J.T])
    particular = np.linalg.lstsq(A, g, rcond=None)[0]
    N = null_space(A)
    assert N.shape[1] == 6
    limits = np.array([1.0, 2.0, 3.0] * 4)
    Nu, up = N[:12] / limits[:, None], particular[:12] / limits  # u_j / limit_j = up + Nu z
    k = N.shape[1]
    res = linprog(np.r_[np.zeros(k), 1.0], A_ub=np.block([[Nu, -np.ones((12, 1))], [-Nu, -np.ones((12, 1))]]),
                  b_ub=np.r_[-up, up], bounds=[(None, None)] * k + [(0, None)], method="highs-ipm")
    assert res.status == 0
    r, u = static_torque_ratio(model, q, frames, limits)
    assert np.isclose(r, res.x[-1], rtol=1e-6)
    assert np.isclose(np.max(np.abs(u) / limits), r, rtol=1e-6)
    assert _residual(u, J, g, B) < 1e-8 * np.abs(g).max()
    assert r < np.max(np.abs(static_torques(model, q, frames)) / limits)  # below the least-norm torques' ratio
