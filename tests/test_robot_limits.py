"""The robot's actuator limits on by default (rh_ddp.robot_limits): the URDF's where every actuated joint has a real
one, a placeholder (not a positive finite number, or at least 1000) replaced by the shipped table for the robots
it names, else no limit with the reason; checked at the edges of the placeholder rule, on a stand-in model whose
URDF limits are known."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from rh_ddp.robot_limits import PLACEHOLDER, SHIPPED_LIMITS, is_placeholder, robot_limits, urdf_limits


def _model(effort, velocity):
    """What robot_limits reads of a Pinocchio model: its URDF limits per velocity coordinate."""
    return SimpleNamespace(effortLimit=np.asarray(effort, dtype=float), velocityLimit=np.asarray(velocity, dtype=float))


@pytest.mark.parametrize("value, placeholder", [
    (999.999, False), (PLACEHOLDER, True), (1000.0, True), (1e-9, False), (2.7, False),
    (0.0, True), (-1.0, True), (math.inf, True), (math.nan, True), (1e6, True)])
def test_a_placeholder_is_not_a_positive_finite_number_below_a_thousand(value, placeholder):
    assert PLACEHOLDER == 1000.0
    assert is_placeholder(value) is placeholder


def test_the_urdf_limits_of_the_actuated_coordinates_in_their_order():
    model = _model([0, 0, 10, 20, 30], [0, 0, 1, 2, 3])
    np.testing.assert_array_equal(urdf_limits(model, [4, 2], "torque"), [30, 10])
    np.testing.assert_array_equal(urdf_limits(model, [3], "joint_speed"), [2])


def test_real_urdf_limits_are_taken_as_they_are_and_copied():
    model = _model([0, 40.0, 999.5], [0, 7.5, 12.0])
    torque = robot_limits(model, [1, 2], "torque", "solo12")   # real values win over the shipped table
    assert torque.source == "the URDF"
    np.testing.assert_array_equal(torque.values, [40.0, 999.5])
    torque.values[0] = -1.0
    assert model.effortLimit[1] == 40.0
    np.testing.assert_array_equal(robot_limits(model, [1, 2], "joint_speed", None).values, [7.5, 12.0])


@pytest.mark.parametrize("name", ["solo12", "solo8", "bolt"])
def test_one_placeholder_takes_the_shipped_table_for_the_robots_it_names(name):
    model = _model([0, 2.0, 1000.0], [0, 1000.0, 1000.0])
    torque, speed = (robot_limits(model, [1, 2], kind, name) for kind in ("torque", "joint_speed"))
    np.testing.assert_array_equal(torque.values, [2.7, 2.7])
    np.testing.assert_array_equal(speed.values, [30.0, 30.0])
    assert torque.source == SHIPPED_LIMITS[name]["source"] and "placeholder" in torque.source
    assert SHIPPED_LIMITS[name]["torque"] == pytest.approx(0.025 * 9 * 12)   # the ODRI figure, N·m/A · ratio · A


@pytest.mark.parametrize("effort, reason", [
    ([0, 50.0, 1000.0], "none: the URDF gives placeholder torque limits"),
    ([0, 50.0, 0.0], "none: the URDF gives no positive torque limits"),
    ([0, 50.0, math.nan], "none: the URDF gives no positive torque limits")])
def test_elsewhere_no_limit_and_the_reason(effort, reason):
    limit = robot_limits(_model(effort, [0, 1, 1]), [1, 2], "torque", "anymal")
    assert limit.values is None and limit.source == reason
    empty = robot_limits(_model(effort, [0, 1, 1]), [], "joint_speed", "anymal")
    assert empty.values is None and empty.source == "none: the URDF gives no joint speed limits"


def test_a_limit_is_a_value_not_a_slot():
    import dataclasses

    limit = robot_limits(_model([0, 40.0], [0, 7.5]), [1], "torque", None)
    with pytest.raises(dataclasses.FrozenInstanceError):
        limit.source = "somewhere else"
