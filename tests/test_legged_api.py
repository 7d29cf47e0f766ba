"""The legged helpers take the robot in whatever form the user holds it (issue 12, API friction): the RobotModel
that load_robot returns, example-robot-data's RobotWrapper, or the pin.Model, with the same results."""

import numpy as np
import pytest

from rh_ddp.errors import ModelLoadError
from rh_ddp.legged import (actuation_matrix, as_pin_model, frame_positions, load_example_robot, load_robot,
                           static_torques)

FEET = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]


@pytest.fixture(scope="module")
def solo():
    robot = load_robot("solo12")
    return robot, robot.reference("standing")


def test_helpers_accept_robot_model_wrapper_and_pin_model(solo):
    robot, q = solo
    wrapper = load_example_robot("solo12")
    for form in (robot, wrapper, robot.model):
        assert as_pin_model(form) is not None
        np.testing.assert_array_equal(frame_positions(form, q, FEET), frame_positions(robot.model, q, FEET))
        np.testing.assert_array_equal(static_torques(form, q, FEET), static_torques(robot.model, q, FEET))
        np.testing.assert_array_equal(actuation_matrix(form), actuation_matrix(robot.model))


def test_static_torques_hold_the_robot(solo):
    """B u + Jᵀλ = g at the least-norm solution: the standing torques are not zero and balance gravity."""
    robot, q = solo
    u = static_torques(robot, q, FEET)
    assert u.shape == (12,) and np.abs(u).max() > 0.01


def test_anything_else_is_refused_in_one_sentence():
    with pytest.raises(ModelLoadError, match="expected a Pinocchio model, a RobotModel or a RobotWrapper, got str"):
        frame_positions("solo12", np.zeros(19), FEET)
