"""The fall rule of the disturbance grids (rh_ddp.legged.fall_rule): a rollout falls when at some time its base is
*below* the least height, *beyond* the largest tilt, or a frame *below* its height, or a state is not finite; at the
thresholds themselves it stands. Checked on rollouts built here whose heights and tilts are known."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from rh_ddp.errors import ProblemDefinitionError
from rh_ddp.legged import base_tilt, fall_rule, frame_heights, load_robot

NX = 7 + 12 + 18  # Solo12's state


@pytest.fixture(scope="module")
def solo():
    robot = load_robot("solo12")
    return robot.model, robot.reference("standing")


def _rollout(q, heights, tilts=None) -> np.ndarray:
    """(T, nx): q at each base height, tilted about x by each angle, at rest."""
    tilts = np.zeros(len(heights)) if tilts is None else tilts
    xs = np.zeros((len(heights), NX))
    for k, (h, a) in enumerate(zip(heights, tilts)):
        xs[k, :19] = q
        xs[k, 2] = h
        xs[k, 3:7] = pin.Quaternion(pin.utils.rpyToMatrix(a, 0.0, 0.0)).coeffs()  # (x, y, z, w)
    return xs


def test_a_base_below_the_least_height_at_any_time_falls_and_at_it_stands(solo):
    _, q = solo
    falls = fall_rule(min_base_height=0.1)
    assert not falls(_rollout(q, [0.3, 0.1, 0.2]))  # touching the threshold is not below it
    assert falls(_rollout(q, [0.3, np.nextafter(0.1, 0.0), 0.2]))
    assert falls(_rollout(q, [0.3, 0.2, 0.05]))  # the last step alone
    assert not fall_rule()(_rollout(q, [0.3, -1.0]))  # no rule: only non-finite states fall


def test_a_base_beyond_the_largest_tilt_falls_and_at_it_stands(solo):
    _, q = solo
    xs = _rollout(q, [0.3, 0.3, 0.3], [0.0, 0.5, 0.2])
    tilt = float(base_tilt(xs[1]))
    assert np.isclose(tilt, 0.5)
    assert not fall_rule(max_tilt=tilt)(xs)  # exactly at it
    assert fall_rule(max_tilt=np.nextafter(tilt, 0.0))(xs)
    assert not fall_rule(max_tilt=0.6)(xs) and fall_rule(max_tilt=0.4)(xs)


def test_a_frame_below_its_height_falls_and_at_it_stands(solo):
    model, q = solo
    xs = _rollout(q, [0.30, 0.25, 0.28])
    z = frame_heights(model, "FL_KFE", xs)
    assert z.shape == (3,) and np.all(np.diff(z) != 0)
    least = float(z.min())
    assert not fall_rule(model, min_frame_heights={"FL_KFE": least})(xs)
    assert fall_rule(model, min_frame_heights={"FL_KFE": np.nextafter(least, np.inf)})(xs)
    # each frame against its own height
    other = float(frame_heights(model, "HR_KFE", xs).min())
    assert not fall_rule(model, min_frame_heights={"FL_KFE": least, "HR_KFE": other})(xs)
    assert fall_rule(model, min_frame_heights={"FL_KFE": least, "HR_KFE": other + 1e-6})(xs)


def test_a_non_finite_state_falls_whatever_the_rule(solo):
    model, q = solo
    for k, value in ((0, np.nan), (2, np.inf), (1, -np.inf)):
        xs = _rollout(q, [0.3, 0.3, 0.3])
        xs[k, 25] = value  # a joint velocity
        for falls in (fall_rule(), fall_rule(min_base_height=0.1), fall_rule(max_tilt=0.6),
                      fall_rule(model, min_frame_heights={"FL_KFE": -1.0})):
            assert falls(xs)


def test_the_rule_works_over_leading_dimensions(solo):
    _, q = solo
    good, low = _rollout(q, [0.3, 0.3]), _rollout(q, [0.3, 0.05])
    batch = np.stack([np.stack([good, low]), np.stack([low, low]), np.stack([good, good])])  # (3, 2, T, nx)
    np.testing.assert_array_equal(fall_rule(min_base_height=0.1)(batch),
                                  [[False, True], [True, True], [False, False]])


def test_the_thresholds_are_keywords_and_frame_heights_need_the_model(solo):
    with pytest.raises(TypeError):
        fall_rule(None, 0.1)  # noqa: the least height passed by position
    with pytest.raises(ProblemDefinitionError, match="needs the robot model"):
        fall_rule(min_frame_heights={"FL_KFE": 0.0})


@pytest.mark.parametrize("rule, named", [
    ("min_base_height = 0.9\nmax_tilt = 0.6", "[fall] min_base_height = 0.9"),
    ("min_base_height = 0.12\nmax_tilt = 1e-9", None),   # the landing's x0 is level: no tilt has fallen yet
])
def test_a_rule_that_says_x0_has_fallen_already_is_refused_naming_its_key(rule, named):
    """A min_base_height copied from another robot (laikago's model puts the base at z = 0, the ground 0.41 m
    below): every rollout of the plan counted as a fall after minutes of solving. Now refused at once."""
    from pathlib import Path

    from rh_ddp.config import parse_config
    from rh_ddp.config.values import ConfigError

    text = Path("examples/solo12_landing.toml").read_text()
    text = text.replace("min_base_height = 0.12          # m\nmax_tilt = 0.6                  # rad", rule)
    assert rule in text
    if named is None:
        parse_config(text)
        return
    with pytest.raises(ConfigError) as err:
        parse_config(text)
    message = str(err.value)
    assert named in message and "says x0 has fallen already" in message and "the base at z = " in message


def test_a_frame_height_rule_broken_at_x0_is_refused_naming_the_frame():
    from pathlib import Path

    from rh_ddp.config import parse_config
    from rh_ddp.config.values import ConfigError

    text = Path("examples/two_link_walker.toml").read_text().replace("{ hip = 0.7 }", "{ hip = 1.5 }")
    with pytest.raises(ConfigError, match=r"\[fall\] min_frame_height hip = 1\.5 says x0 has fallen already"):
        parse_config(text, base_dir=Path("examples"))
