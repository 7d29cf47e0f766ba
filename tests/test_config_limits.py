"""Config values that cannot fit in memory, or that are finite but absurd, are refused in one sentence naming the
file and the key, before anything is built or solved (issue 11, classes 7 and 9): the shipped Solo12 config with one
value changed, through :func:`rh_ddp.config.parse_config`, :func:`rh_ddp.plan.plan` and the ``rh-ddp`` command."""

from __future__ import annotations

import dataclasses
import importlib
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from rh_ddp import legged, resources
from rh_ddp.config import ConfigError, parse_config
from rh_ddp.errors import ModelLoadError, RhDdpError
from rh_ddp.problem import DisturbanceSet

config_build = importlib.import_module("rh_ddp.config.build")  # (rh_ddp.config.build is also a function)

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SOLO_TOML = (EXAMPLES / "solo12_landing.toml").read_text()
WALKER_TOML = (Path(__file__).parent / "two_link_walker_builtin.toml").read_text()  # the form of earlier versions
SOURCE = "solo.toml"
GiB = 2 ** 30
STANDING = [0.0, 0.0, 0.235, 0.0, 0.0, 0.0, 1.0, 0.1, 0.8, -1.6, -0.1, 0.8, -1.6, 0.1, -0.8, 1.6, -0.1, -0.8, 1.6]


def _edit(old: str, new: str, text: str = SOLO_TOML) -> str:
    assert text.count(old) == 1, old
    return text.replace(old, new)


def _refused(text: str, match: str, error=ConfigError, source: str = SOURCE) -> str:
    """The one-sentence message parse_config refuses ``text`` with; it starts with the file and matches ``match``."""
    with pytest.raises(error) as excinfo:
        parse_config(text, base_dir=EXAMPLES, source=source)
    message = str(excinfo.value)
    assert isinstance(excinfo.value, RhDdpError)
    assert message.startswith(f"{source}: ") and "\n" not in message and message.endswith("."), message
    assert re.search(match, message), message
    return message


@pytest.fixture
def memory_16_gib(monkeypatch):
    """The machine has 16 GiB available, whatever the test runs on."""
    monkeypatch.setattr(resources, "available_bytes", lambda: 16 * GiB)


@pytest.fixture
def nothing_built(monkeypatch):
    """Fail the test if the config gets as far as building the disturbance box, any rollout or the problem."""
    def built(*args, **kwargs):
        raise AssertionError("the config was built before it was refused")

    monkeypatch.setattr(config_build, "legged_gait_problem", built)
    monkeypatch.setattr(legged.ContactDynamics, "step", built)
    monkeypatch.setattr(DisturbanceSet, "box", classmethod(built))


# -- class 7: sizes that cannot fit -----------------------------------------------------------------------------
@pytest.mark.parametrize("horizon", ["10000000", "9223372036854775807", "1" + "0" * 30])
def test_a_horizon_that_cannot_fit_is_refused_before_anything_is_built(memory_16_gib, nothing_built, horizon):
    message = _refused(_edit("horizon = 72", f"horizon = {horizon}"),
                       r"\[timing\] horizon = .* needs about .* for the solves, more than the 16 GiB this machine has "
                       r"available; use a shorter horizon or a larger dt")
    if len(horizon) < 20:
        assert f"horizon = {horizon} " in message


def test_a_grid_that_cannot_fit_is_refused_before_anything_is_built(memory_16_gib, nothing_built):
    _refused(_edit("grid = 11", "grid = 1000000"),
             r"^solo.toml: \[evaluation\] grid = 1000000 means 1000000\^2 = 10\^12 closed-loop rollouts of n = 72 "
             r"steps, which need about .*, more than the 16 GiB this machine has available")


def test_so_many_vertices_that_the_robust_solve_cannot_fit_name_the_disturbance(memory_16_gib, nothing_built):
    nd = 18
    text = _edit('projection = "keep"', 'projection = "energy"')
    text = _edit("coordinates = [[2], [0]]", f"coordinates = {[[i] for i in range(nd)]}", text)
    text = _edit('kinds = ["scale", "scale"]', 'kinds = "scale"', text)
    text = _edit("nominal = [1.0, 1.0]", "nominal = 1.0", text)
    text = _edit("lower = [-0.3, -0.3]", f"lower = {[-0.1] * nd}", text)
    text = _edit("upper = [0.3, 0.3]", f"upper = {[0.1] * nd}", text)
    _refused(text, r"\[disturbance\] has nd = 18 components, so D has 2\^18 = 262144 vertices")


@pytest.mark.slow
def test_the_refusal_follows_the_machines_available_memory(monkeypatch):
    """The same config is refused or accepted by what resources.available_bytes says, not by the test machine."""
    monkeypatch.setattr(resources, "available_bytes", lambda: 2 ** 20)  # 1 MiB
    _refused(SOLO_TOML, r"\[timing\] horizon = 72 needs about .* MiB for the solves, more than the 1 MiB")
    monkeypatch.setattr(resources, "available_bytes", lambda: 2 ** 80)
    # (10^6 nodes: every limit held by default wraps the node list once more, a pass in Python over every node)
    config = parse_config(_edit("horizon = 72", "horizon = 1000000"), base_dir=EXAMPLES, source=SOURCE)
    assert config.problem.horizon == 10 ** 6  # the modes are shared, so building it allocates nothing per node
    monkeypatch.setattr(resources, "available_bytes", lambda: None)  # nothing readable: nothing refused
    assert parse_config(SOLO_TOML, base_dir=EXAMPLES, source=SOURCE).problem.horizon == 72


def test_plan_refuses_before_solving_and_writes_nothing(tmp_path, monkeypatch, memory_16_gib):
    from rh_ddp import plan as plan_module

    def solve(*args, **kwargs):
        raise AssertionError("a solve started")

    monkeypatch.setattr(plan_module, "solve", solve)
    for old, new, key in (("horizon = 72", "horizon = 9223372036854775807", r"\[timing\] horizon"),
                          ("grid = 11", "grid = 1000000", r"\[evaluation\] grid")):
        cfg = tmp_path / "bad.toml"
        cfg.write_text(_edit(old, new))
        with pytest.raises(ConfigError, match=key):
            plan_module.plan(cfg, tmp_path / "r.npz")
        assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_the_estimate_counts_what_the_solver_holds_per_node():
    """Per node the solve holds at least the stacked Jacobians f_x, f_u (filled from a list: three copies), the
    cost Hessians, three sets of gains and two rollouts under every vertex; the estimate is linear in n and the
    evaluation's is linear in grid^nd rollouts (Python integers: no overflow at absurd sizes)."""
    nx, ndx, nu, v = 37, 36, 12, 4
    size = resources.PlanSize(horizon=1000, nx=nx, ndx=ndx, nu=nu, nd=2, vertices=v, grid=11)
    per_node = (resources.plan_bytes(dataclasses.replace(size, horizon=2000)) - resources.plan_bytes(size)) / 1000
    held = 8 * (3 * (ndx * ndx + ndx * nu) + ndx * ndx + 3 * nu * ndx + 2 * v * (nx + nu))
    assert held <= per_node <= 3 * held
    g = resources.evaluation_bytes(dataclasses.replace(size, grid=1000)) / resources.evaluation_bytes(
        dataclasses.replace(size, grid=100))
    assert 90 < g < 100.5  # grid^2 rollouts dominate
    huge = dataclasses.replace(size, horizon=2 ** 63 - 1)
    assert resources.plan_bytes(huge) > 2 ** 63 and resources.format_bytes(resources.plan_bytes(huge)).endswith("EiB")
    assert resources.format_count(10 ** 12) == "10^12" and resources.format_count(121) == "121"
    assert resources.format_bytes(96 * GiB) == "96 GiB"


def test_available_bytes_takes_the_tightest_limit(monkeypatch):
    monkeypatch.setattr(resources, "_meminfo_available", lambda: 20 * GiB)
    monkeypatch.setattr(resources, "_cgroup_headroom", lambda: 3 * GiB)
    monkeypatch.setattr(resources, "_address_space_headroom", lambda: None)
    assert resources.available_bytes() == 3 * GiB
    monkeypatch.setattr(resources, "_cgroup_headroom", lambda: None)
    assert resources.available_bytes() == 20 * GiB
    monkeypatch.setattr(resources, "_meminfo_available", lambda: None)
    assert resources.available_bytes() is None


def test_integers_and_numbers_too_large_for_a_float_name_the_key():
    _refused(_edit("dt = 0.01 ", "dt = 1" + "0" * 400 + " "),
             r"\[timing\] dt is too large, got an integer of about 401")
    _refused(_edit("dt = 0.01 ", "dt = 1e400 "), r"\[timing\] dt must be finite, got inf")
    with pytest.raises(ConfigError, match=r"^solo.toml cannot be read: ") as excinfo:
        parse_config(_edit("grid = 11", "grid = 1" + "0" * 5000), source=SOURCE)
    assert "\n" not in str(excinfo.value)


def test_walker_sizes_are_checked_too(memory_16_gib):
    _refused(_edit("horizon = 300", "horizon = 100000000", WALKER_TOML),
             r"\[timing\] horizon = 100000000 needs about .*; use a shorter horizon\.$", source="walker.toml")
    _refused(_edit("grid = 21", "grid = 100000", WALKER_TOML),
             r"\[evaluation\] grid = 100000 means 100000\^2 = 10\^10 closed-loop rollouts of n = 300",
             source="walker.toml")


# -- class 9: name the key ----------------------------------------------------------------------------------------
def _with_x0(x0: list) -> str:
    start, end = SOLO_TOML.index("[initial_state]"), SOLO_TOML.index("[costs]")
    return SOLO_TOML[:start] + f"[initial_state]\nx0 = {x0}\n\n" + SOLO_TOML[end:]


RANGES = [
    ("dt far too long", "dt = 0.01 ", "dt = 1e6 ", r"\[timing\] dt must be at most 0.1 s \(explicit Euler.*got 1e\+06"),
    ("dt nan", "dt = 0.01 ", "dt = nan ", r"\[timing\] dt must be finite, got nan"),
    ("dt a string", "dt = 0.01 ", 'dt = "0.01" ', r"\[timing\] dt must be a number, got the string '0.01'"),
    ("dt against baumgarte", "dt = 0.01 ", "dt = 0.06 ",
     r"\[contacts\] baumgarte_omega = 20 rad/s with \[timing\] dt = 0.06 s gives baumgarte_omega·dt = 1.2, but .* "
     r"needs it below 1"),
    ("ground far away", "ground_height = 0.019102752", "ground_height = 1e300",
     r"\[contacts\] ground_height must be within ±1000 m of the origin .*got 1e\+300"),
    ("ground infinite", "ground_height = 0.019102752", "ground_height = -inf",
     r"\[contacts\] ground_height must be finite"),
    ("baumgarte negative", "baumgarte_omega = 20.0", "baumgarte_omega = -1.0",
     r"\[contacts\] baumgarte_omega must be >= 0"),
    ("velocity absurd", "velocity = [0.3,", "velocity = [1e300,",
     r"\[initial_state\] velocity\[0\] must be within ±1000 m/s"),
    ("velocity wrong length", "velocity = [0.3, 0.0, 0.0,", "velocity = [",
     r"\[initial_state\] velocity must have 18 numbers"),
    ("base offset far", "lift_to_touchdown = true", "lift_to_touchdown = true\nbase_offset = [0, 0, 1e4]",
     r"\[initial_state\] base_offset\[2\] must be within ±1000 m"),
    ("configuration base far", '\nconfiguration = "standing"',
     f"\nconfiguration = {[0.0, 0.0, 5000.0] + STANDING[3:]}",
     r"\[initial_state\] configuration\[2\] \(the base position\) must be within ±1000 m"),
    ("reference velocity absurd", 'reference_configuration = "standing"',
     f'reference_configuration = "standing"\nreference_velocity = {[0.0] * 17 + [2e3]}',
     r"\[costs\] reference_velocity\[17\] must be within ±1000"),
    ("scale disturbance absurd", "upper = [0.3, 0.3]", "upper = [0.3, 1e300]",
     r"\[disturbance\] upper\[1\] = 1e\+300 makes the scale nominal \+ d = 1e\+300 .* within ±10"),
    ("repeated coordinate", "coordinates = [[2], [0]]", "coordinates = [[2], [2]]",
     r"\[disturbance\] coordinates\[1\] repeats velocity index 2 of coordinates\[0\]"),
    ("keep projection overdetermined", "coordinates = [[2], [0]]",
     f"coordinates = [[2], {[0, 1] + list(range(3, 18))}]",
     r"\[disturbance\] coordinates keeps 18 velocity coordinates .* 12 velocity rows: together more than nv = 18"),
    ("weight too large", "control_weights = 1e-2", "control_weights = 1e308",
     r"\[costs\] control_weights must be at most 1e\+12"),
    ("block weight too large", "joints = 100.0, base_linear", "joints = 1e13, base_linear",
     r"\[costs\] terminal_weights.joints must be at most 1e\+12"),
    ("weight negative", "control_weights = 1e-2", "control_weights = -1.0",
     r"\[costs\] control_weights must be non-negative"),
    ("weight a boolean", "control_weights = 1e-2", "control_weights = true",
     r"\[costs\] control_weights must be a number, got the boolean true"),
    ("boolean as a number", "touchdown_constraint = true", "touchdown_constraint = 1",
     r"\[contacts\] touchdown_constraint must be true or false, got the integer 1"),
    ("solver option nan", "max_iter = 100", "max_iter = 100\nalpha_growth = nan",
     r"\[solver\] alpha_growth must be finite"),
    ("solver option too large", "[evaluation]", "[solver.rh]\nalpha_max = 1" + "0" * 400 + "\n\n[evaluation]",
     r"\[solver.rh\] alpha_max is too large"),
    ("solver option a boolean", "max_iter = 100", "max_iter = true", r"\[solver\] max_iter must be an integer"),
    ("tilt beyond upside down", "max_tilt = 0.6", "max_tilt = 4.0", r"\[fall\] max_tilt must be at most 3.14159 rad"),
    ("fall height absurd", "min_base_height = 0.12", "min_base_height = -1e10",
     r"\[fall\] min_base_height must be within ±1000 m"),
    ("pd gains negative", "warm_start_gains = [10.0, 0.3]", "warm_start_gains = [-10.0, 0.3]",
     r"\[solver\] warm_start_gains must be non-negative"),
    ("frame target far", 'control_reference = "static"',
     'control_reference = "static"\nframe_targets = [{frame = "FL_FOOT", target = [0, 0, 1e9]}]',
     r"\[costs.frame_targets\[0\]\] target\[2\] must be within ±1000 m"),
    ("frame weight not psd", 'control_reference = "static"',
     'control_reference = "static"\nframe_targets = [{frame = "FL_FOOT", target = [0, 0, 0], '
     'weight = [[1, 2, 0], [0, 1, 0], [0, 0, 1]]}]',
     r"\[costs.frame_targets\[0\]\] weight must be a symmetric positive semi-definite 3x3 matrix"),
    ("frame weight negative", 'control_reference = "static"',
     'control_reference = "static"\nframe_targets = [{frame = "FL_FOOT", target = [0, 0, 0], weight = -1}]',
     r"\[costs.frame_targets\[0\]\] weight must be non-negative"),
]


@pytest.mark.parametrize("old, new, match", [case[1:] for case in RANGES], ids=[case[0] for case in RANGES])
def test_values_out_of_range_name_the_key(old, new, match):
    _refused(_edit(old, new), match)


def test_the_campaigns_non_finite_cases_name_the_key():
    """dt = 1e6 and ground_height = 1e300 used to end in "x contains NaN or Inf." from the lift's rollout."""
    for old, new, key in (("dt = 0.01 ", "dt = 1e6 ", "[timing] dt"),
                          ("ground_height = 0.019102752", "ground_height = 1e300", "[contacts] ground_height")):
        message = _refused(_edit(old, new), re.escape(key))
        assert "NaN" not in message


def test_frame_names_in_the_costs_and_contacts_name_the_key():
    _refused(_edit('impact = ["FL_FOOT",', 'impact = ["FL_FOT",'),
             r"^solo.toml: \[contacts\] impact: the robot model has no frame named 'FL_FOT'", ModelLoadError)
    _refused(_edit('control_reference = "static"',
                   'control_reference = "static"\nframe_targets = [{frame = "FL_FOT", target = [0, 0, 0]}]'),
             r"\[costs.frame_targets\[0\]\] frame: the robot model has no frame named 'FL_FOT'", ModelLoadError)


# actuated joints
def test_actuated_joints_empty_unknown_or_the_root_name_the_key():
    robot = 'name = "solo12"'
    _refused(_edit(robot, robot + "\nactuated_joints = []"), r"^solo.toml: \[robot\] actuated_joints is empty: ")
    _refused(_edit(robot, robot + '\nactuated_joints = ["FL_HAA", "FL_HFEE"]'),
             r"\[robot\] actuated_joints names 'FL_HFEE', which is not a joint of the model \(did you mean 'FL_HFE'")
    _refused(_edit(robot, robot + '\nactuated_joints = ["root_joint"]'),
             r"\[robot\] actuated_joints names the free-flyer root joint 'root_joint'")


# one check for every configuration
HALF_TURN = STANDING[:3] + [0.5, 0.0, 0.0, 0.5] + STANDING[7:]  # quaternion norm 0.707


@pytest.mark.parametrize("text, key", [
    (_with_x0(HALF_TURN + [0.0] * 18), r"\[initial_state\] x0"),
    (_edit('\nconfiguration = "standing"', f"\nconfiguration = {HALF_TURN}"), r"\[initial_state\] configuration"),
    (_edit('reference_configuration = "standing"', f"reference_configuration = {HALF_TURN}"),
     r"\[costs\] reference_configuration"),
], ids=["x0", "configuration", "reference_configuration"])
def test_a_non_unit_quaternion_is_refused_in_every_configuration(text, key):
    _refused(text, key + r"\[3:7\], the quaternion \(x, y, z, w\) of joint 'root_joint', must have unit norm, "
             r"got norm 0.707107")


def test_x0_velocity_is_in_range():
    _refused(_with_x0(STANDING + [0.0] * 17 + [5e3]),
             r"\[initial_state\] x0\[36\] \(velocity coordinate 17\) must be within ±1000")


# what the config computes must come out finite, or the refusal names the keys it came from
def _nan_after(calls: int):
    """A ContactDynamics.step that returns NaN from its ``calls``-th call on."""
    original = legged.ContactDynamics.step
    count = {"n": 0}

    def step(self, x, u):
        count["n"] += 1
        return np.full_like(np.asarray(x, dtype=float), np.nan) if count["n"] >= calls else original(self, x, u)

    return step


def test_a_lift_flight_that_goes_non_finite_names_its_keys(monkeypatch):
    monkeypatch.setattr(legged.ContactDynamics, "step", _nan_after(3))
    _refused(SOLO_TOML, r"^solo.toml: the zero-torque flight of \[initial_state\] lift_to_touchdown becomes non-finite "
                        r"at step 3 of 12: check \[timing\] dt = 0.01, \[timing\] reset_step = 12, "
                        r"\[initial_state\] configuration = 'standing', \[initial_state\] velocity\.$")


def test_a_touchdown_reference_that_goes_non_finite_names_its_keys(monkeypatch):
    text = _edit("lift_to_touchdown = true", "lift_to_touchdown = false")
    monkeypatch.setattr(legged.ContactDynamics, "step", _nan_after(5))
    _refused(text, r"the zero-torque motion from x0 that \[costs\] reference_base_xy = 'touchdown' follows becomes "
                   r"non-finite at step 5 of 12: check \[timing\] dt = 0.01")


def test_static_torques_that_are_not_finite_name_the_key(monkeypatch):
    monkeypatch.setattr(config_build, "static_torques", lambda *a, **k: np.full(12, np.nan))
    _refused(SOLO_TOML, r"\[costs\] control_reference = 'static' gives non-finite torques: .*"
                        r"\[costs\] reference_configuration = 'standing'")


def test_a_cost_at_x0_that_overflows_names_the_weights():
    absurd_joint = STANDING[:7] + [1e200] + STANDING[8:]  # finite, but its squared error overflows
    _refused(_edit('\nconfiguration = "standing"', f"\nconfiguration = {absurd_joint}"),
             r"the running cost at x0 and u = u_ref is inf, not a finite number: check \[costs\] state_weights, .*"
             r"\[initial_state\] configuration")


def test_a_control_reference_whose_cost_overflows_names_it():
    _refused(_edit('control_reference = "static"', f"control_reference = {[1e300] + [0.0] * 11}"),
             r"the running cost at x0 and u = 0 is inf, not a finite number: check \[costs\] control_weights = 0.01, "
             r"\[costs\] control_reference")


def test_walker_weights_disturbance_and_x0_are_checked():
    _refused(_edit("torque = 1e-3", "torque = 1e300", WALKER_TOML), r"\[costs\] weights.torque must be at most 1e\+12",
             source="walker.toml")
    _refused(_edit("upper = [0.2, 0.2]", "upper = [0.2, 1e300]", WALKER_TOML),
             r"\[disturbance\] upper\[1\] = 1e\+300 makes the scale", source="walker.toml")
    walker_x0 = "[initial_state]\nx0 = [1e300, 0.9833, 0.1832, 0.3687, 0.8365, -0.1556, 0.8508, 0.7784]\n[timing]"
    _refused(_edit("[timing]", walker_x0, WALKER_TOML),
             r"\[initial_state\] x0\[0\] \(the hip position\) must be within", source="walker.toml")


# -- the command line: exit 2, one line, no traceback, nothing written ----------------------------------------------
@pytest.mark.parametrize("old, new, key", [
    ("horizon = 72", "horizon = 9223372036854775807", "[timing] horizon = 9223372036854775807 needs about"),
    ("grid = 11", "grid = 1000000", "[evaluation] grid = 1000000 means 1000000^2 = 10^12 closed-loop rollouts"),
    ("dt = 0.01 ", "dt = 1e6 ", "[timing] dt must be at most 0.1 s"),
    ('name = "solo12"', 'name = "solo12"\nactuated_joints = []', "[robot] actuated_joints is empty"),
], ids=["horizon", "grid", "dt", "actuated_joints"])
def test_cli_plan_refuses_in_one_line(tmp_path, old, new, key):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(_edit(old, new))
    command = [sys.executable, "-P", "-m", "rh_ddp.cli", "plan", str(cfg), "--out", str(tmp_path / "r.npz")]
    proc = subprocess.run(command, capture_output=True, text=True, cwd=tempfile.gettempdir(), timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith(f"rh-ddp: error: {cfg}: ") and key in lines[0], lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]
