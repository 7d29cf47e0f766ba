"""The robot zoo (``examples/zoo/``, ``python -m benchmarks.zoo``): every config loads (nothing is solved), and the
runner's table shortens the solver's messages, rewrites the grid and reports an error as a row."""

from __future__ import annotations

import tomllib

import pytest

from benchmark_loader import load_benchmark
from rh_ddp.config import parse_config


zoo = load_benchmark("zoo")

CONFIGS = sorted(zoo.ZOO.glob("*.toml"))


def test_the_zoo_has_six_robots_and_each_task():
    robots = {zoo.robot_and_task(p)[0] for p in CONFIGS}
    assert {"solo12", "anymal", "hyq", "bolt", "talos_legs"} <= robots and len(robots) >= 6
    tasks = {zoo.robot_and_task(p) for p in CONFIGS}
    assert all((robot, "landing") in tasks for robot in robots)
    assert all((robot, "step") in tasks for robot in ("bolt", "talos_legs"))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.stem)
def test_every_zoo_config_loads(path):
    config = parse_config(path.read_text(), base_dir=zoo.ZOO, source=path.name)
    assert config.problem.horizon >= 2 and config.grid_points == zoo.DEFAULT_GRID
    doc = tomllib.loads(path.read_text())
    if doc["contacts"]["before"]:  # a step: some feet down, the others touching down from swing_clearance
        assert doc["initial_state"]["swing_clearance"] > 0
        assert not set(doc["contacts"]["impact"]) & set(doc["contacts"]["before"])


def test_with_grid_replaces_or_adds_the_grid():
    text = CONFIGS[0].read_text()
    assert tomllib.loads(zoo.with_grid(text, 7))["evaluation"]["grid"] == 7
    assert tomllib.loads(zoo.with_grid("[robot]\nname = 'solo12'\n", 3))["evaluation"]["grid"] == 3


def test_the_robust_model_override_reaches_the_config():
    text = CONFIGS[0].read_text()
    for model in ("lse", "epigraph"):
        edited = zoo.with_key(text, "solver.rh", "robust_model", f'"{model}"')
        assert tomllib.loads(edited)["solver"]["rh"]["robust_model"] == model
        assert parse_config(edited, base_dir=zoo.ZOO).rh_options.robust_model == model


def test_the_policy_override_reaches_the_config_and_plans_default_to_auto():
    text = CONFIGS[0].read_text()
    assert parse_config(text, base_dir=zoo.ZOO).rh_options.policy == "auto"
    assert parse_config(text, base_dir=zoo.ZOO).hs_options.policy == "auto"  # one default (HS-DDP has no D)
    for policy in ("trajectory", "adaptive"):
        edited = zoo.with_key(text, "solver.rh", "policy", f'"{policy}"')
        assert parse_config(edited, base_dir=zoo.ZOO).rh_options.policy == policy


@pytest.mark.parametrize("status, message, short", [
    ("converged", "expected reduction below tolerance; constraints held to 2e-05 after 5 outer iteration(s)",
     "converged"),
    ("failed", "the line search found no decrease (expected 17.3) up to regularisation 1e+09", "failed: no decrease"),
    ("failed", "the line search found no decrease (expected 3.67) up to regularisation 1e+09; the step 0.0002 gave "
               "NaN or Inf (...); worst case 26.9x the lower bound: the feedback policy cannot absorb this "
               "disturbance (...)", "failed: NaN trial step, >1.5x bound"),
    ("converged", "worst case within 0.43 % of the lower bound, where no policy does better (the solver ended: ...)",
     "converged: at the bound"),
    ("max-iterations", "constraint violation 0.0002 above tolerance 0.0001 after 5 outer iteration(s)",
     "max-iterations: constraints not held"),
])
def test_short_message(status, message, short):
    assert zoo.short_message({"status": status, "message": message}) == short


def test_a_refused_config_is_a_row_not_a_crash(tmp_path):
    bad = tmp_path / "solo12_bad.toml"
    bad.write_text("[robot]\nname = 'solo13'\n")
    row = zoo.plan_one(bad, None, tmp_path)
    assert row["robot"] == "solo12_bad" and row["task"] == "—" and "solo13" in row["error"]  # (not a zoo file)
    assert "error: " in zoo.format_row(row)


def test_the_limits_table_shows_each_methods_worst_of_every_limit_in_force():
    """A row per config with each method's limits as the report gives them (its verified worst over every point
    tried), "—" for a limit not in force, and a refused config left out."""
    def result(friction, speed, in_force):
        return {"limits": {"max_torque_ratio": 0.5, "max_joint_speed_ratio": speed, "min_normal_force": -0.0418,
                           "max_friction_ratio": friction, "max_touchdown_speed": 1.9, "limits_in_force": in_force},
                "verified_worst": {"points_tried": 245}}

    every = list(zoo.LIMITS)
    report = {"results": {"hs-ddp": result(348.08, 0.54, every),
                          "rh-ddp": result(0.98, 0.55, [n for n in every if n != "max_joint_speed_ratio"])}}
    rows = [{"robot": "solo12", "task": "trot", "report": report}, {"robot": "bad", "task": "—", "error": "no"}]
    lines = zoo.format_limits_table(rows).splitlines()
    assert len(lines) == 3 and lines[2].split() == ["solo12", "trot", "0.5", "0.54", "-0.0418", "348", "1.90", "245",
                                                    "0.5", "—", "-0.0418", "0.98", "1.90", "245"]


TRIED = sorted((zoo.ZOO.parent / "tried").glob("*.toml"))


@pytest.mark.parametrize("path", TRIED, ids=lambda p: p.stem)
def test_every_config_tried_beyond_the_zoo_loads_and_says_how_to_run_it(path):
    """examples/tried/ (docs/zoo.md, "Beyond the zoo"): robots nobody here tuned, each config loading as shipped."""
    text = path.read_text()
    assert f"rh-ddp plan examples/tried/{path.name}" in text
    config = parse_config(text, base_dir=path.parent, source=path.name)
    assert config.problem.horizon >= 2


def test_robots_are_tried_beyond_the_zoo():
    assert len(TRIED) >= 6 and not {p.name for p in TRIED} & {p.name for p in CONFIGS}
