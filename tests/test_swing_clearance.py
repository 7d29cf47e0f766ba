"""``[initial_state] swing_clearance``: a step's swing feet start lifted by inverse kinematics, the stance and the
base left where they are (:func:`rh_ddp.legged.raise_frames`), and a value that cannot be reached is refused in one
sentence naming the key. Nothing is solved."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from rh_ddp import legged
from rh_ddp.config import parse_config
from rh_ddp.errors import RhDdpError

from test_config_errors import set_key

ZOO = Path(__file__).resolve().parents[1] / "examples" / "zoo"
FRONT = (ZOO / "solo12_front.toml").read_text()   # hind feet down, front feet lifted by swing_clearance
TALOS = (ZOO / "talos_legs_step.toml").read_text()  # left sole down (6-D contacts), the right one lifted
KEY = "[initial_state] swing_clearance"


def _x0(text: str) -> np.ndarray:
    return parse_config(text, base_dir=ZOO, source="step.toml").problem.x0


def _refusal(text: str) -> str:
    with pytest.raises(RhDdpError) as excinfo:
        parse_config(text, base_dir=ZOO, source="bad.toml")
    message = str(excinfo.value)
    assert message.startswith("bad.toml: ") and "\n" not in message and message.endswith("."), message
    return message


@pytest.mark.parametrize("clearance", [0.01, 0.03, 0.08])
def test_the_swing_feet_are_at_the_clearance_and_the_stance_and_base_unmoved(clearance):
    rm = legged.load_robot("solo12")
    q_standing = rm.reference("standing")
    x0 = _x0(set_key(FRONT, "initial_state", "swing_clearance", repr(clearance)))
    q = x0[:rm.model.nq]
    ground = legged.frame_positions(rm.model, q_standing, ["FL_FOOT"])[0, 2]  # "feet": every foot at one height
    swing = legged.frame_positions(rm.model, q, ["FL_FOOT", "FR_FOOT"])
    assert np.allclose(swing[:, 2] - ground, clearance, atol=1e-6, rtol=0)
    before = legged.frame_positions(rm.model, q_standing, ["FL_FOOT", "FR_FOOT"])
    assert np.allclose(swing[:, :2], before[:, :2], atol=1e-6)  # lifted straight up
    stance = ["HL_FOOT", "HR_FOOT"]
    assert np.array_equal(legged.frame_positions(rm.model, q, stance),
                          legged.frame_positions(rm.model, q_standing, stance))
    assert np.array_equal(q[:7], q_standing[:7])  # the base
    assert np.array_equal(q[13:], q_standing[13:])  # the hind legs' joints
    assert not np.array_equal(q[7:13], q_standing[7:13])


def test_a_flat_foot_keeps_its_orientation():
    rm = legged.load_robot("talos_legs")
    q_ref = rm.references["half_sitting"]
    q = _x0(TALOS)[:rm.model.nq]
    data = rm.model.createData()
    placements = {}
    for config in (q_ref, q):
        pin.framesForwardKinematics(rm.model, data, config)
        placements[id(config)] = {f: data.oMf[rm.model.getFrameId(f)].copy()
                                  for f in ("left_sole_link", "right_sole_link")}
    before, after = placements[id(q_ref)], placements[id(q)]
    clearance = 0.13  # the config's value
    assert after["right_sole_link"].translation[2] - before["right_sole_link"].translation[2] == \
        pytest.approx(clearance, abs=1e-6)
    assert np.allclose(after["right_sole_link"].rotation, before["right_sole_link"].rotation, atol=1e-8)
    assert np.allclose(after["right_sole_link"].translation[:2], before["right_sole_link"].translation[:2], atol=1e-8)
    assert after["left_sole_link"].isApprox(before["left_sole_link"], 1e-12)


def test_a_leg_of_two_joints_is_asked_for_its_height_alone():
    rm = legged.load_robot("solo8")
    q0 = rm.reference("standing")
    ground = legged.frame_positions(rm.model, q0, ["FL_FOOT"])[0, 2]
    q, why = legged.raise_frames(rm.model, q0, ["FL_FOOT"], ["FR_FOOT", "HL_FOOT", "HR_FOOT"], ground + 0.03)
    assert why is None
    assert legged.frame_positions(rm.model, q, ["FL_FOOT"])[0, 2] == pytest.approx(ground + 0.03, abs=1e-7)


@pytest.mark.parametrize("value, names", [
    ("1.0", "cannot be reached"),          # above what the front legs reach with the base where it is
    ("-0.01", "must be positive"), ("0.0", "must be positive"), ('"3 cm"', KEY), ("nan", KEY), ("1e9", KEY),
])
def test_a_bad_clearance_is_refused_naming_the_key(value, names):
    message = _refusal(set_key(FRONT, "initial_state", "swing_clearance", value))
    assert KEY in message and names in message, message


def test_a_clearance_with_lift_to_touchdown_or_without_swing_frames_is_refused():
    message = _refusal(set_key(FRONT, "initial_state", "lift_to_touchdown", "true"))
    assert KEY in message and "lift_to_touchdown" in message, message
    text = set_key(FRONT, "contacts", "before", '["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]')
    message = _refusal(text)
    assert KEY in message and "there are none" in message, message


def test_a_misspelt_frame_gets_its_close_matches_naming_the_key():
    message = _refusal(set_key(FRONT, "contacts", "impact", '["FL_FOT", "FR_FOOT"]'))
    assert "[contacts] impact" in message and "did you mean 'FL_FOOT'" in message, message

