"""Every documented key of a config has its refusals tested: one case table, ``CASES[section][key]``, must hold bad
values for every field of every section's dataclass (rh_ddp/config/sections.py) and every SolverOptions field, so a
key added later without an error case fails :func:`test_every_key_has_error_cases`.

Each case is the shipped Solo12 config (or, for the keys only a fixed-base or relabelled robot has, the walker
written out for the general builder) with one value changed: a wrong type, a non-finite number, a value out of
range, a wrong length, an unknown name or an inconsistency between keys. :func:`rh_ddp.config.parse_config` must
refuse it with an :class:`~rh_ddp.errors.RhDdpError` whose message is one line starting with the file's name and
naming the key. Nothing is solved: a parse takes milliseconds.
"""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from rh_ddp.config import parse_config
from rh_ddp.config.sections import SECTIONS
from rh_ddp.errors import RhDdpError
from rh_ddp.solver import SolverOptions

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SOLO = (EXAMPLES / "solo12_landing.toml").read_text()
WALKER = (EXAMPLES / "two_link_walker.toml").read_text()
TROT = (EXAMPLES / "solo12_trot.toml").read_text()  # a schedule of two [[impacts]]
TERRAIN = (EXAMPLES / "solo12_landing_terrain.toml").read_text()  # [contacts] ground_offset: the events layer's
BUILTIN = (Path(__file__).parent / "two_link_walker_builtin.toml").read_text()
SOURCE = "bad.toml"
NAN18 = "[" + ", ".join(["nan"] * 18) + "]"
ZEROS = lambda n: "[" + ", ".join(["0.0"] * n) + "]"  # noqa: E731
STANDING = "[0.0, 0.0, 0.235, 0.0, 0.0, 0.0, 1.0, 0.1, 0.8, -1.6, -0.1, 0.8, -1.6, 0.1, -0.8, 1.6, -0.1, -0.8, 1.6]"


def set_key(text: str, section: str, key: str, value: str | None) -> str:
    """``text`` with ``key = value`` in ``[section]`` (the key's line replaced, else added under the header, the
    section appended if absent); ``value`` None removes the key. Values are TOML text."""
    lines = text.splitlines()
    try:
        start = lines.index(f"[{section}]")
    except ValueError:
        assert value is not None, (section, key)
        return text + f"\n[{section}]\n{key} = {value}\n"
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("[")), len(lines))
    at = next((i for i in range(start + 1, end) if re.match(rf"{re.escape(key)}\s*=", lines[i])), None)
    if at is not None:
        assert lines[at].count("[") == lines[at].count("]"), f"{key}: a multi-line value cannot be edited here"
        lines[at:at + 1] = [] if value is None else [f"{key} = {value}"]
    else:
        assert value is not None, (section, key)
        lines.insert(start + 1, f"{key} = {value}")
    return "\n".join(lines) + "\n"


@dataclasses.dataclass
class Case:
    """One bad value of a key (TOML text), with the other edits it needs (``also``: (section, key, value)), the
    config it starts from, and what the message must name (default ``[section] key``)."""

    value: str | None
    also: tuple = ()
    base: str = SOLO
    names: str | None = None


C = Case
X0_ALONE = (("initial_state", "configuration", None), ("initial_state", "velocity", None),
            ("initial_state", "lift_to_touchdown", None))
FT = "[costs.frame_targets[0]]"
TFT = "[costs.terminal_frame_targets[0]]"
BOX = "[disturbance] lower and upper: "
NEEDS_FLOATING = "[initial_state] base_offset and lift_to_touchdown need a floating base"

CASES: dict[str, dict[str, list[Case]]] = {
    "robot": {
        "name": [C("5"), C('"solo13"'), C('"robots/solo12.urdf"'),
                 C('"solo12"', (("robot", "urdf", '"x.urdf"'),), names="[robot] needs exactly one of name")],
        "urdf": [C("3"), C('"missing.urdf"', (("robot", "name", None),)), C("[]", (("robot", "name", None),))],
        "floating_base": [C("1"), C('"yes"'), C("true")],  # true: only for a urdf
        "package_dirs": [C('"meshes"'), C('["a", "a"]'), C("[1]"), C('["meshes"]')],  # the last: only for a urdf
        "actuated_joints": [C('"FL_HAA"'), C("[1, 2]"), C('["FL_HAA", "FL_HAA"]'), C("{ a = 1 }")],
        "builtin": [C('"biped"', (("robot", "name", None),)), C("true", (("robot", "name", None),)),
                    C('"two_link_walker"', names="[robot] needs exactly one of name")],
        "scenario": [C('"paper"'), C("3", base=BUILTIN), C('"run"', base=BUILTIN)],
    },
    "contacts": {
        "before": [C('"FL_FOOT"'), C('["FL_TOE"]'), C("[1]"), C('["FL_FOOT", "FL_FOOT"]')],
        "after": [C(None), C("{ a = 1 }"), C('["FR_FOOT", "HL_FOOT", "HR_FOOT"]', names="[contacts] after"),
                  C('["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOT"]'), C("4")],
        "impact": [C(None), C("[]"), C('["FL_FOOT", 2]'), C('["FL_FOOT", "FL_FOOT"]'), C('"FL_FOOT"')],
        "type": [C('"4d"'), C("3"), C('["3d"]')],
        "projection": [C('"project"'), C("true"), C("0")],
        "ground_height": [C('"0"'), C("nan"), C("[0.0]"), C("inf"), C("true"), C('"floor"'), C('"Feet"'),
                          C("0.5", (("initial_state", "lift_to_touchdown", None),)),  # the feet start inside it
                          C("0.05", base=WALKER), C("-0.05", base=WALKER)],  # the stance foot off the ground
        "touchdown_constraint": [C("1"), C('"yes"'), C("[true]")],
        "level_soles": [C("true"), C('"yes"'), C("1"), C("true", base=TERRAIN), C("true", base=WALKER)],
        "ground_offset": [C("0.02", base=TERRAIN), C("[0.01, 0.02]", base=TERRAIN), C("[-0.02, nan]", base=TERRAIN),
                          C("[-0.5, 0.5]", base=TERRAIN), C('"2 cm"', base=TERRAIN), C("[0.0, 0.0]", base=TERRAIN),
                          C("[-0.02, 0.0, 0.02]", base=TERRAIN),
                          C("[-0.02, 0.02]"),  # beside a post-impact velocity disturbance
                          C("[-0.02, 0.02]", base=TROT),  # a schedule of [[impacts]]
                          C("[-0.02, 0.02]", (("solver.rh", "robust_model", '"lse"'),), base=TERRAIN),
                          C("[-0.02, 0.02]", (("solver.rh", "policy", '"adaptive"'),), base=TERRAIN),
                          C("[-0.02, 0.02]", (("evaluation", "grid", "11"),), base=TERRAIN),
                          C("[-0.02, 0.02]", (("solver", "feedback", '"auto"'),), base=TERRAIN),
                          C("[-0.02, 0.02]", (("costs", "pre_impact_weight", "1.0"),), base=TERRAIN),
                          C("[-0.02, 0.02]", (("initial_state", "uncertainty", "{ base_position = 0.005 }"),),
                            base=TERRAIN)],
        "baumgarte_omega": [C("inf"), C('"20"'), C("true"), C("200.0"), C("-nan")],
        "relabel": [C("1", base=WALKER), C("[]", base=WALKER), C("[1, 0, 0, 0]", base=WALKER),
                    C("[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -1], [0, 0, 0, nan]]", base=WALKER),
                    C('[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -1], [0, 0, 0, "x"]]', base=WALKER),
                    C("[[1, 0], [0, 1]]", base=WALKER),
                    C("[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -1], [0, 0, 1, -1]]", base=WALKER)],
        "relabel_frames": [C('["swing_foot"]', base=WALKER), C("{ swing_foot = 1, stance_foot = 2 }", base=WALKER),
                           C('{ swing_foot = "stance_foot" }', base=WALKER),
                           C('{ FL_FOOT = "FR_FOOT", FR_FOOT = "FL_FOOT" }')],
    },
    "disturbance": {
        "coordinates": [C(None), C("2"), C("[]"), C("[[2], [0.5]]"), C("[[2], [18]]"), C("[[2], [-1]]"),
                        C("[[2], [true]]"), C("[[2], []]"), C("[[2, 2], [0]]"), C('"[2]"'), C("[[2], [0, 2]]")],
        "kinds": [C('"multiply"'), C('["scale"]'), C("3"), C('["scale", 1]'), C('{ a = "scale" }'),
                  C('["scale", "offset", "scale"]')],
        "nominal": [C('"1"'), C("[1.0]"), C("nan"), C("[1.0, inf]"), C("true"), C("{ a = 1 }")],
        "lower": [C(None), C("-0.3"), C("[0.1, -0.3]", names=BOX), C("[nan, -0.3]"), C('["a", -0.3]'), C("[-0.3]"),
                  C("[0.5, 0.5]", names=BOX)],  # the last: lower > upper
        "upper": [C(None), C("0.3"), C("[0.3, 0.3, 0.3]"), C("[inf, 0.3]"), C("[-0.1, 0.3]", names=BOX),
                  C("[-0.5, -0.5]", names=BOX),
                  C("{ a = 0.3 }")],
    },
    "timing": {
        "dt": [C(None), C("0.0"), C("-0.01"), C("true"), C("[0.01]"), C("inf"), C("-inf")],
        "horizon": [C(None), C("1"), C("72.0"), C("true"), C("nan"), C('"72"'), C("-72")],
        "reset_step": [C(None), C("72"), C("100"), C("0"), C('"12"'), C("12.5"), C("-1")],
        "integrator": [C('"rk4"'), C("true"), C("1"), C('"Euler"')],
    },
    "initial_state": {
        "x0": [C('"zero"', X0_ALONE), C("[" + ", ".join(["nan"] * 37) + "]", X0_ALONE), C("1.0", X0_ALONE),
               C(ZEROS(37)), C(ZEROS(36), X0_ALONE), C("[[0.0]]", X0_ALONE)],
        "configuration": [C("5"), C(ZEROS(5)), C("[nan" + STANDING[4:]), C("true"), C('"sitting"'),
                          C("{ a = 1 }")],
        "velocity": [C("0.3"), C(NAN18), C('["a"]'), C("[inf" + ZEROS(18)[4:]), C("[0.0]")],
        "base_offset": [C("[0, 0]"), C("[0, 0, inf]"), C("0.1"),
                        C("[0, 0, 0]", (("initial_state", "x0", None),), base=WALKER, names=NEEDS_FLOATING),
                        C('["0", 0, 0]')],
        "lift_to_touchdown": [C("1"), C('"true"'), C("true", (("contacts", "before", '["FL_FOOT"]'),)),
                              C("true", (("initial_state", "x0", None),), base=WALKER, names=NEEDS_FLOATING)],
        # the Solo12 landing with its hind feet down and its front feet to be lifted (lift_to_touchdown off)
        "swing_clearance": [C(v, (("initial_state", "lift_to_touchdown", None), ("initial_state", "velocity", None),
                                  ("contacts", "before", '["HL_FOOT", "HR_FOOT"]'),
                                  ("contacts", "impact", '["FL_FOOT", "FR_FOOT"]')))
                            for v in ("-0.03", "0", "nan", '"3 cm"', "1.0", "[0.03]")]
                           + [C("0.03"),  # with lift_to_touchdown, which lifts the whole robot instead
                              C("0.03", (("initial_state", "lift_to_touchdown", None),
                                         ("initial_state", "velocity", None),
                                         ("contacts", "before", '["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]'),
                                         ("contacts", "impact", '["FL_FOOT"]')))],  # no swing frame
        # a box on x0's tangent components, by the state's named blocks (rh_ddp.initial_state_box)
        "uncertainty": [C("0.005"), C("{}"), C('{ base_height = 0.005 }'), C("{ base_position = [0.0, 0.005] }"),
                        C("{ base_position = -0.005 }"), C("{ base_position = nan }"), C('{ joints = "small" }'),
                        C("{ base_position = { lower = [0, 0, 0.005], upper = [0, 0, 0.01] } }"),
                        C("{ base_position = { lower = -0.005 } }"),
                        C("{ base_position = { lower = -0.005, upper = 0.005, mid = 0 } }"),
                        C("{ base_position = 1e9 }"), C("{ base_position = 0.005, joints = 0.01 }"),
                        C("{ base_position = 0.005 }", (("solver.rh", "robust_model", '"lse"'),)),
                        C("{ base_position = 0.005 }", (("solver.rh", "scenarios", '"active"'),)),
                        C("{ base_linear_velocity = 0.05 }", base=WALKER)],
    },
    "costs": {
        "state_weights": [C('"1"'), C("-1.0"), C("nan"), C("[1.0, 2.0]"), C("{ joint = 1.0 }"),
                          C("{ joints = [1.0] }"), C("true"), C("{ joints = -1 }"), C("{ joints = nan }"),
                          C("{ joints = 1e13 }"), C("[[1.0]]"), C("{ base_position = [1, 1, 1] }", base=WALKER)],
        "control_weights": [C("0.0"), C("[" + ", ".join(["1e-2"] * 11) + "]"), C('"x"'), C("{ a = 1 }"),
                            C("inf"), C("[" + ", ".join(["0.1"] * 11) + ", 0.0]"), C("-1e-2"), C("[[1.0]]")],
        "terminal_weights": [C("-inf"), C("[[1.0]]"), C("[" + ", ".join(["1.0"] * 35) + "]"), C('"big"'),
                             C("{ joints = [1.0, 2.0] }"), C("{ joints = -1.0 }")],
        "reference_configuration": [C("3"), C("[" + ", ".join(["nan"] * 19) + "]"), C(ZEROS(3)), C("true"),
                                    C('"sitting"')],
        "reference_velocity": [C("0.0"), C(ZEROS(17)), C(NAN18), C('"zeros"')],
        "pre_impact_weight": [C("-1.0"), C("1e4"), C("nan"), C('"1"'), C("true")],
        "reference_base_xy": [C('"origin"'), C("[0.0]"), C("[nan, 0.0]"), C("1.0"), C("[0, 0]", base=WALKER)],
        "control_reference": [C('"dynamic"'), C(ZEROS(11)), C("[" + ", ".join(["nan"] * 12) + "]"), C("1.0"),
                              C("true")],
        "frame_targets": [C('{ frame = "FL_FOOT" }'), C('[{ frame = "FL_FOOT", target = [0, 0] }]', names=FT),
                          C('[{ frame = "FL_FOOT", target = [0, 0, nan] }]', names=FT),
                          C('[{ frame = "FL_FOOT", target = [0, 0, 0], weight = "1" }]', names=FT),
                          C('[{ frame = "FL_FOOT", target = [0, 0, 0], extra = 1 }]', names="[costs.frame_targets[0]"),
                          C("[{ target = [0, 0, 0] }]", names=FT),
                          C("[{ frame = 3, target = [0, 0, 0] }]", names=FT),
                          C('[{ frame = "FL_FOOT", target = [0, 0, 0], weight = [1, 2, 3] }]', names=FT),
                          C('[{ frame = "FL_FOOT", target = [0, 0, 0], weight = nan }]', names=FT),
                          C('"FL_FOOT"')],
        "terminal_frame_targets": [C('[{ frame = "FL_FOT", target = [0, 0, 0] }]', names=TFT), C('"FL_FOOT"'),
                                   C('[{ frame = "FL_FOOT", target = [0, 0, 0], weight = [[1, 0, 0], [0, 1, 0], '
                                     '[0, 0, -1]] }]', names=TFT),
                                   C('[{ frame = "FL_FOOT", target = "origin" }]', names=TFT)],
    },
    "solver": {
        "warm_start": [C('"random"'), C("3"), C("[[1.0], [1.0, 2.0]]"), C("[[" + ", ".join(["nan"] * 12) + "]]"),
                       C("[]"), C("[[1.0, 2.0]]", (("solver", "warm_start_gains", None),))],  # nu = 12
        "warm_start_gains": [C("[10.0]"), C("[10.0, nan]"), C('"pd"'), C("[10.0, 0.3]", (("solver", "warm_start",
                                                                                        '"zeros"'),)),
                             C('"auto"', (("solver", "warm_start", '"zeros"'),))],
        "rh_warm_start": [C('"policy"'), C("true"), C('["result"]')],
        "feedback": [C('"stiff"'), C("true"), C('["auto"]')],
        "nominal_tie_break": [C('"yes"'), C("1"), C("[true]")],
        "hs": [C("3", names="[solver.hs]"), C("-1", (), names="[solver.hs] max_iter")],
        "rh": [C("3", base=WALKER, names="[solver.rh]"), C("1", names="[solver.rh] adaptive_beta")],
        # every SolverOptions field, given in [solver]
        "beta_rule": [C('"loose"'), C("1")],
        "alpha0": [C("0"), C("-1"), C("nan"), C('"1"'), C("1e5")],  # 1e5 > alpha_max
        "alpha_growth": [C("1.0"), C("inf"), C("true")],
        "alpha_max": [C("inf"), C("0"), C("0.5")],  # 0.5 < alpha0
        "max_iter": [C("-1"), C("1.5"), C('"100"')],
        "tol": [C("0"), C("-1e-9"), C("nan")],
        "armijo_b": [C("1.0"), C("0"), C("[0.5]")],
        "backtrack_c": [C("1.5"), C("0.0"), C("-inf")],
        "min_step": [C("0"), C("inf"), C('"small"')],
        "reg_init": [C("-1"), C("1e10"), C("nan")],  # 1e10 > reg_max
        "reg_min": [C("-1"), C("1.0"), C("true")],  # 1.0 > reg_init
        "reg_max": [C("0"), C("1e-12"), C("inf")],
        "reg_factor": [C("1.0"), C("0.5"), C("nan")],
        "adaptive_beta": [C("1"), C('"true"')],
        "robust_model": [C('"max"'), C("1"), C('["lse"]')],
        "nominal_weight": [C("1.0"), C("-0.1"), C("nan"), C('"0.5"')],
        "policy": [C('"blend"'), C("1"), C('["adaptive"]')],
        "scenarios": [C('"some"'), C("1"), C('["active"]'),
                      C('"active"', (("solver", "policy", '"adaptive"'),), names="returns one trajectory with gains"),
                      # refused by the solve's own check of its options for the problem (one uncertain reset: the
                      # log-sum-exp), before any solve
                      C('"active"', (("solver.rh", "robust_model", '"lse"'),), names="reduces the epigraph form")],
    },
    "impacts": {  # the first [[impacts]] of the trot edited; messages name the entry
        "step": [C("0", base=TROT, names="[impacts[0]] step"), C('"10"', base=TROT, names="[impacts[0]] step"),
                 C("30", base=TROT, names="[impacts[1]] step = 30 must come after the previous impact's step 30"),
                 C(None, base=TROT, names="[impacts[0]] step is required")],
        "frames": [C("[]", base=TROT, names="[impacts[0]] frames"), C('["FL_FOT"]', base=TROT, names="[impacts[0]] frames"),
                   C('["FR_FOOT"]', base=TROT, names="[impacts[0]] frames frame 'FR_FOOT' must also be in [impacts[0]] after"),
                   C("5", base=TROT, names="[impacts[0]] frames")],
        "after": [C('["FL_FOOT"]', base=TROT, names="must also be in [impacts[0]] after"),
                  C('"FL_FOOT"', base=TROT, names="[impacts[0]] after"), C(None, base=TROT, names="[impacts[0]] after")],
        "touchdown_constraint": [C("1", base=TROT, names="[impacts[0]] touchdown_constraint")],
        "swing_height": [C(v, base=TROT, names="[impacts[0]] swing_height") for v in ("0.0", "-0.1", "nan", '"0.03"')],
        "disturbance": [C("5", base=TROT, names="[impacts[0].disturbance] must be a table"),
                        C('{ coordinates = [[2]], lower = [-0.1], upper = [0.1], kinds = "bad" }', base=TROT,
                          names="[impacts[0].disturbance] kinds"),
                        C('{ coordinates = [[99]], lower = [-0.1], upper = [0.1] }', base=TROT,
                          names="[impacts[0].disturbance] coordinates[0] has index 99"),
                        C('{ coordinates = [[2]], lower = [0.1], upper = [0.2] }', base=TROT,
                          names="[impacts[0].disturbance] lower and upper"),
                        C('{ coordinates = [[2]], lower = [-0.1] }', base=TROT,
                          names="[impacts[0].disturbance] upper is required")],
    },
    "evaluation": {
        "grid": [C("1"), C("0"), C("11.0"), C('"11"'), C("true"), C("nan"), C("-11")],
        "lower_bound": [C("1"), C('"true"'), C("nan")],
        "refine_rounds": [C("-1"), C("1.5"), C('"2"'), C("true"), C("nan")],
    },
    "limits": {
        "torque": [C("0"), C("-1.0"), C("nan"), C("1e9"), C("true"), C('"urd"'), C("[2.5, 2.5]"),
                   C("[2.5, 2.5, 2.5, 2.5, 2.5, 2.5, 2.5, 2.5, 2.5, 2.5, 2.5, 0.0]")],
        "joint_speed": [C("0"), C("-1.0"), C("nan"), C("1e9"), C("true"), C('"robots"'), C("[30.0, 30.0]"),
                        C("[30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, -1.0]")],
        "max_touchdown_speed": [C("0"), C("-2.0"), C("nan"), C("true"), C('"2"'), C("1000.0")],
        "friction": [C("0"), C("-0.7"), C("nan"), C("11.0"), C('"0.7"')],
        "contact_forces": [C("1"), C('"true"')],
        "min_normal_force": [C("-1.0", (("limits", "contact_forces", "true"),)), C("nan", (("limits", "contact_forces", "true"),)),
                             C("1.0", (("limits", "contact_forces", "false"),),
                               names="[limits] min_normal_force applies only with contact_forces = true")],
    },
    "terrain": {  # the events layer's options: with [contacts] ground_offset only
        "planned_grounds": [C(v, base=TERRAIN) for v in ("1", "9.0", "1000", '"9"', "true")] + [C("9")],
        "evaluated_grounds": [C(v, base=TERRAIN) for v in ("1", "21.5", "5000", '"21"')] + [C("21")],
        "extra_flight_steps": [C(v, base=TERRAIN) for v in ("-1", "1.5", "true", "100000")] + [C("6")],
        "level_feet_weight": [C(v, base=TERRAIN) for v in ("-1.0", "nan", '"1e5"', "1e13", "inf")] + [C("1e5")],
    },
    "fall": {
        "min_base_height": [C('"0.1"'), C("nan"), C("true"), C("0.1", base=WALKER), C("0.5")],  # 0.5: x0 fallen
        "max_tilt": [C("0.0"), C("-0.1"), C("inf"), C('"0.6"'), C("0.6", base=WALKER)],
        "min_frame_height": [C("0.7", base=WALKER), C('{ hip = "0.7" }', base=WALKER), C("{ FL_FOT = 0.1 }"),
                             C("{ FL_FOOT = nan }"), C("{ hip = inf }", base=WALKER)],
    },
}
#: [solver] keys written under [solver.hs] / [solver.rh]: (the case's key, the sub-table it edits, the key there)
SUBTABLE_EDITS = {("hs", 1): ("solver.hs", "max_iter"), ("rh", 1): ("solver.rh", "adaptive_beta")}


def _section_keys() -> dict[str, set[str]]:
    keys = {section.TITLE: {f.name for f in dataclasses.fields(section)} for section in SECTIONS}
    keys["solver"] |= {f.name for f in dataclasses.fields(SolverOptions)}
    return keys


def test_every_key_has_error_cases():
    """The table covers exactly the keys the config reads: a key added to a section (or to SolverOptions) needs
    its bad values here."""
    documented = _section_keys()
    assert set(CASES) == set(documented)
    for title, keys in documented.items():
        assert set(CASES[title]) == keys, f"[{title}]"
        assert all(CASES[title][k] for k in keys), f"[{title}] a key without cases"


def _all_cases():
    for title, keys in CASES.items():
        for key, cases in keys.items():
            for i, case in enumerate(cases):
                yield pytest.param(title, key, i, case, id=f"{title}.{key}-{i}={case.value}")


def _bad_text(title: str, key: str, i: int, case: Case) -> str:
    section, name = SUBTABLE_EDITS.get((key, i), (title, key))
    section = "[impacts]" if section == "impacts" else section  # set_key finds the first [[impacts]] header
    text = set_key(case.base, section, name, case.value)
    for other in case.also:
        text = set_key(text, *other)
    return text


def _refusal(text: str) -> str:
    with pytest.raises(RhDdpError) as excinfo:
        parse_config(text, base_dir=EXAMPLES, source=SOURCE)
    return str(excinfo.value)


@pytest.mark.parametrize("title, key, i, case", list(_all_cases()))
def test_a_bad_value_is_refused_in_one_line_naming_the_file_and_the_key(title, key, i, case):
    text = _bad_text(title, key, i, case)
    assert text != case.base
    message = _refusal(text)
    assert message.startswith(f"{SOURCE}: ") and "\n" not in message and message.endswith("."), message
    if case.names is not None:
        assert case.names in message, message
    elif key in {f.name for f in dataclasses.fields(SolverOptions)}:  # named by the option's own message
        assert "[solver]" in message and re.search(rf"\b{key}\b", message), message
    else:
        assert f"[{title}] {key}" in message, message


#: The builtin form of earlier versions (``[robot] builtin = "two_link_walker"``): its own keys, read by its robot
#: module rather than by the sections' dataclasses. (section, key, bad value, what the message names)
BUILTIN_CASES = [
    ("timing", "dt", '"0.003"', "[timing] dt"), ("timing", "dt", "nan", "[timing] dt"),
    ("timing", "dt", "0.01", "[timing] dt"), ("timing", "horizon", "1", "[timing] horizon"),
    ("timing", "horizon", "300.5", "[timing] horizon"), ("timing", "reset_step", "0", "[timing] reset_step"),
    ("disturbance", "lower", "-0.2", "[disturbance] lower"),
    ("disturbance", "upper", "[0.2, nan]", "[disturbance] upper"),
    ("disturbance", "upper", "[0.2]", "[disturbance] upper"),
    ("initial_state", "x0", "[0.5, 0.98]", "[initial_state] x0"),
    ("initial_state", "x0", "[nan, 0.98, 0.18, 0.37, 0.84, -0.16, 0.85, 0.78]", "[initial_state] x0"),
    ("costs", "weights", "1.0", "[costs] weights"), ("costs", "weights", "{ torque = nan }", "[costs] weights.torque"),
    ("costs", "weights", "{ torque = 0.0 }", "[costs] weights.torque"),
    ("costs", "weights", "{ hip_height = -1.0 }", "[costs] weights"),
    ("costs", "weights", '{ torque = "1e-3" }', "[costs] weights.torque"),
    ("fall", "min_hip_height", "nan", "[fall] min_hip_height"),
    ("fall", "min_hip_height", '"0.7"', "[fall] min_hip_height"),
    ("solver", "warm_start", '"natural_step"', "[solver] warm_start"),
    ("solver", "warm_start", '"pd"', "[solver] warm_start"),
    ("solver", "max_iter", "-1", "[solver] max_iter"),
    ("evaluation", "grid", "1", "[evaluation] grid"),
]


@pytest.mark.parametrize("title, key, value, names", BUILTIN_CASES,
                         ids=[f"{c[0]}.{c[1]}={c[2]}" for c in BUILTIN_CASES])
def test_the_builtin_forms_keys_are_refused_naming_the_key(title, key, value, names):
    message = _refusal(set_key(BUILTIN, title, key, value))
    assert message.startswith(f"{SOURCE}: ") and "\n" not in message and message.endswith("."), message
    assert names in message, message


def test_the_bases_are_valid():
    """Each case changes one thing of a config that parses: the refusal is the changed value's."""
    for base in (SOLO, WALKER, BUILTIN, TROT, TERRAIN):
        parse_config(base, base_dir=EXAMPLES, source=SOURCE)


def test_set_key_edits_one_key_of_one_section():
    text = "[a]\nx = 1 # c\ny = 2\n[b]\nx = 3\n"
    assert set_key(text, "a", "x", "5") == "[a]\nx = 5\ny = 2\n[b]\nx = 3\n"
    assert set_key(text, "b", "z", "5") == "[a]\nx = 1 # c\ny = 2\n[b]\nz = 5\nx = 3\n"
    assert set_key(text, "a", "y", None) == "[a]\nx = 1 # c\n[b]\nx = 3\n"
    assert set_key(text, "c", "x", "1").endswith("\n[c]\nx = 1\n")


# -- the command line: exit 2, one line on stderr, no traceback, no result file --------------------------------------
@pytest.mark.parametrize("title, key, value, also", [
    ("contacts", "after", '["FR_FOOT", "HL_FOOT", "HR_FOOT"]', ()),
    ("disturbance", "coordinates", "[[2], [18]]", ()),
    ("costs", "control_weights", "0.0", ()),
    ("timing", "reset_step", "72", ()),
    ("evaluation", "grid", "nan", ()),
], ids=["impact-not-after", "velocity-index", "control-weight", "reset-step", "grid-nan"])
def test_cli_plan_refuses_in_one_line_and_writes_nothing(tmp_path, title, key, value, also):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(set_key(SOLO, title, key, value))
    out = tmp_path / "r.npz"
    command = [sys.executable, "-P", "-m", "rh_ddp.cli", "plan", str(cfg), "--out", str(out)]
    proc = subprocess.run(command, capture_output=True, text=True, cwd=tempfile.gettempdir(), timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith(f"rh-ddp: error: {cfg}: ") and f"[{title}] {key}" in lines[0], lines[0]
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


# -- a contact schedule: [[impacts]] against the keys of one impact ------------------------------------------------
@pytest.mark.parametrize("edit, names", [
    (("contacts", "after", '["FL_FOOT"]'), "[contacts] after describes the one impact of a config without [[impacts]]"),
    (("contacts", "touchdown_constraint", "true"), "[contacts] touchdown_constraint describes the one impact"),
    (("timing", "reset_step", "10"), "[timing] reset_step is the step of a config's one impact"),
    (("timing", "horizon", "30"), "[impacts[1]] step must be smaller than [timing] horizon = 30"),
], ids=["contacts-after", "contacts-touchdown", "reset-step", "horizon"])
def test_a_schedule_refuses_the_keys_of_one_impact(edit, names):
    message = _refusal(set_key(TROT, *edit))
    assert message.startswith(f"{SOURCE}: ") and "\n" not in message and names in message, message


def test_a_schedule_needs_a_disturbance_for_every_impact():
    text = re.sub(r"(?ms)^\[disturbance\]\n.*?\n\n", "", TROT)  # the section, up to its blank line
    assert "\n[disturbance]" not in text and "\n[[impacts]]" in text
    message = _refusal(text)
    assert "[impacts[0]] has no disturbance table and the config no [disturbance] section" in message, message


def test_one_impact_still_needs_after_impact_and_reset_step():
    for section, key in (("contacts", "after"), ("contacts", "impact"), ("timing", "reset_step")):
        message = _refusal(set_key(SOLO, section, key, None))
        assert f"[{section}] {key} is required (or describe the contact schedule as [[impacts]])" in message, message
