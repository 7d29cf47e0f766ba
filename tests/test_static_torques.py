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
