"""``[contacts] ground_height``: "feet" takes the ground's z from the contact frames at the initial configuration
(before the lift), and a ground height that does not fit x0 is refused in one line naming the key: a frame of
``before`` off the ground, or a frame of ``impact`` starting inside it, by more than
:data:`rh_ddp.config.values.GROUND_TOL`. Nothing is solved: the tests parse configs and roll out zero controls."""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from rh_ddp import legged
from rh_ddp.config import parse_config
from rh_ddp.config.build import shipped_urdf
from rh_ddp.config.values import GROUND_TOL
from rh_ddp.errors import RhDdpError
from rh_ddp.rollout import Policy, simulate

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SOLO = (EXAMPLES / "solo12_landing.toml").read_text()
WALKER = (EXAMPLES / "two_link_walker.toml").read_text()
SOLO_GROUND = 'ground_height = 0.019102752     # z of the foot frames (sphere centres) in the "standing" posture'
WALKER_CONTACTS = 'type = "planar_xz"'
FEET = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]
SOURCE = "g.toml"


def _with_ground(text: str, value: str) -> str:
    """``text`` (Solo12's or the walker's example) with ``[contacts] ground_height = value`` (TOML text)."""
    if SOLO_GROUND in text:
        return text.replace(SOLO_GROUND, f"ground_height = {value}")
    assert WALKER_CONTACTS in text
    return text.replace(WALKER_CONTACTS, f"{WALKER_CONTACTS}\nground_height = {value}")


def _parse(text: str):
    return parse_config(text, base_dir=EXAMPLES, source=SOURCE)


def _refusal(text: str) -> str:
    with pytest.raises(RhDdpError) as info:
        _parse(text)
    message = str(info.value)
    assert message.startswith(f"{SOURCE}: ") and "\n" not in message and message.endswith("."), message
    assert "[contacts] ground_height" in message, message
    return message


def _touchdown_grounds(config) -> list[float]:
    """The ground heights of the problem's touchdown constraints (Solo12's: the feet at the ground at x_m)."""
    return [c.constraint.ground_height for c in config.problem.constraints]


def _walker_feet(q) -> np.ndarray:
    model = legged.load_robot(str(shipped_urdf("two_link_walker")), floating_base=False).model
    return legged.frame_positions(model, q, ["stance_foot", "swing_foot"])[:, 2]


def test_feet_is_the_lowest_contact_frame_before_the_lift():
    """Solo12 lifted to touchdown: "feet" is its feet's z standing (before the lift raises them), the number the
    example writes out by hand; the lift then lands the feet there."""
    rm = legged.load_robot("solo12")
    standing = legged.frame_positions(rm.model, rm.reference("standing"), FEET)[:, 2].min()
    config = _parse(_with_ground(SOLO, '"feet"'))
    assert _touchdown_grounds(config) == [standing]
    assert standing == pytest.approx(0.019102752, abs=1e-8)
    assert legged.frame_positions(rm.model, config.problem.x0[:rm.model.nq], FEET)[:, 2].min() > standing + 0.01


def test_feet_with_x0_given_is_the_lower_foot():
    """The walker's x0 has the stance foot on the ground and the swing foot just above it: the stance foot's z."""
    x0 = _parse(WALKER).problem.x0
    feet = _walker_feet(x0[:4])
    assert feet[1] > feet[0]
    config = _parse(_with_ground(WALKER, '"feet"'))
    written = _parse(_with_ground(WALKER, repr(float(feet.min()))))
    _assert_same_plan(config, written)


def _assert_same_plan(a, b):
    """The same x0, touchdown constraints and motions: zero controls rolled out at every vertex of D."""
    np.testing.assert_array_equal(a.problem.x0, b.problem.x0)
    assert _touchdown_grounds(a) == _touchdown_grounds(b)
    vertices = a.problem.scenario_vertices()
    np.testing.assert_array_equal(vertices, b.problem.scenario_vertices())
    rollouts = []
    for config in (a, b):
        zeros = Policy.open_loop(config.problem, np.zeros((config.problem.horizon, config.problem.nu)))
        rollouts.append(simulate(config.problem, zeros, vertices)[0])
    np.testing.assert_array_equal(*rollouts)


def test_a_plan_with_feet_is_the_plan_with_that_number_written_out():
    rm = legged.load_robot("solo12")
    standing = legged.frame_positions(rm.model, rm.reference("standing"), FEET)[:, 2].min()
    _assert_same_plan(_parse(_with_ground(SOLO, '"feet"')), _parse(_with_ground(SOLO, repr(float(standing)))))


@pytest.mark.parametrize("offset", [2 * GROUND_TOL, -2 * GROUND_TOL, 0.3])
def test_a_before_frame_off_the_ground_is_refused(offset):
    """The walker's stance foot (of [contacts] before, anchored where it stands) is at z ≈ 0: a ground 2 cm
    above or below it is refused with the measured height; within the tolerance it is accepted."""
    stance = _walker_feet(_parse(WALKER).problem.x0[:4])[0]
    message = _refusal(_with_ground(WALKER, repr(float(stance + offset))))
    assert "[contacts] before" in message and f"'stance_foot' at z = {stance:.4g} m" in message, message
    _parse(_with_ground(WALKER, repr(float(stance + 0.5 * GROUND_TOL))))


def test_an_impact_frame_below_the_ground_is_refused():
    """Solo12 standing without the lift: its feet (the impact frames) at 0.0191 m start inside a ground at 0.1."""
    text = _with_ground(SOLO, "0.1").replace("lift_to_touchdown = true", "lift_to_touchdown = false")
    message = _refusal(text)
    assert "[contacts] impact inside the ground" in message and "'FL_FOOT' at z = 0.0191 m" in message, message
    _parse(_with_ground(SOLO, "0.019102752").replace("lift_to_touchdown = true", "lift_to_touchdown = false"))


@pytest.mark.parametrize("value", ['"floor"', '"FEET"', '""'])
def test_a_string_other_than_feet_is_refused(value):
    message = _refusal(_with_ground(SOLO, value))
    assert "must be a number (m) or 'feet'" in message, message


def test_the_command_line_refuses_a_wrong_ground_in_one_line(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(_with_ground(WALKER, "0.2"))
    out = tmp_path / "r.npz"
    proc = subprocess.run([sys.executable, "-P", "-m", "rh_ddp.cli", "plan", str(cfg), "--out", str(out)],
                          capture_output=True, text=True, cwd=tempfile.gettempdir(), timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith(f"rh-ddp: error: {cfg}: [contacts] ground_height = 0.2 m"), lines[0]
    assert not out.exists()
