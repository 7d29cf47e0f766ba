"""``rh-ddp simulate`` end to end on a small plan, and its refusals of bad input (one line, exit status 2, nothing
written)."""

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from rh_ddp.cli import main  # noqa: E402

EXAMPLES = Path(__file__).parents[1] / "examples"


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory):
    """A quick plan of the Solo12 landing (few iterations, a 3 x 3 grid, no bound): what simulate replays."""
    from rh_ddp.plan import plan

    folder = tmp_path_factory.mktemp("sim")
    text = (EXAMPLES / "solo12_landing.toml").read_text()
    text = text.replace("max_iter = 100", "max_iter = 3").replace("grid = 11 ", "grid = 3\nlower_bound = false ")
    config = folder / "solo.toml"
    config.write_text(text)
    out = folder / "solo.npz"
    plan(config, out)
    return out


@pytest.mark.slow
def test_simulate_writes_the_report_and_every_trajectory(plan_file, tmp_path, capsys):
    out = tmp_path / "s.npz"
    status = main(["simulate", str(plan_file), "--grid", "2", "--terrain-offset", "0.01", "--out", str(out),
                   "--json", "--quiet"])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    report = json.loads(captured.out)
    assert [b["offset"] for b in report["offsets"]] == [0.0, 0.01]
    assert report["grid_points"] == 5  # the four vertices and d = 0
    for block in report["offsets"]:
        for method in ("hs-ddp", "rh-ddp"):
            s = block["methods"][method]
            assert s["runs"] == 5 and 0 <= s["falls"] <= 5
            assert len(block["runs"][method]) == 5
    assert report["model"]["check"]["mass_matrix"] < 1e-10
    with np.load(out) as f:
        assert json.loads(str(f["report_json"]))["grid_points"] == 5
        assert f["hs-ddp.offset_1.xs"].shape == (5, 73, 37)
        assert f["ds"].shape == (5, 2)


def test_same_input_same_output(plan_file):
    from rh_ddp.sim.replay import simulate

    _, a = simulate(plan_file, grid=1)
    _, b = simulate(plan_file, grid=1)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])


@pytest.mark.parametrize("args, words", [
    (["--engine", "bullet"], "--engine 'bullet'"),
    (["--grid", "0"], "--grid 0"),
    (["--terrain-offset", "1cm"], "'1cm' is not a number"),
    (["--terrain-offset", "0.01,0.5"], "--terrain-offset 0.5 puts the terrain at or above the foot"),
    (["--model-tolerance", "0"], "--model-tolerance 0.0: give a relative tolerance above 0 and at most 0.05"),
    (["--model-tolerance", "0.2"], "--model-tolerance 0.2"),
    (["--model-tolerance", "nan"], "--model-tolerance nan"),
])
def test_bad_options_are_one_line_and_exit_2(plan_file, tmp_path, capsys, args, words):
    out = tmp_path / "s.npz"
    assert main(["simulate", str(plan_file), *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


def test_the_terrain_clearance_is_the_lowest_foot_that_touches_down_on_it():
    """The paper walker starts 0.5 mm before its heel strike: its swing foot, not its stance foot (on the ground
    plane), bounds the terrain offsets; a landing from flight is bounded by its lowest foot."""
    from rh_ddp.robots import two_link_walker as walker
    from rh_ddp.sim.replay import SimulateError, check_terrain_offsets, terrain_clearance

    problem = walker.make_walker_problem("paper")
    height, frame = terrain_clearance(problem, 0.0)
    assert frame == "swing_foot" and abs(height - walker.swing_foot_height(problem.x0)) < 1e-12
    assert 0.0 < height < 1e-3
    check_terrain_offsets(problem, 0.0, [0.0, -0.02, 0.9 * height])
    with pytest.raises(SimulateError, match="swing_foot"):
        check_terrain_offsets(problem, 0.0, [0.01])


def test_a_missing_result_file_is_one_line(tmp_path, capsys):
    assert main(["simulate", str(tmp_path / "none.npz")]) == 2
    err = capsys.readouterr().err
    assert "none.npz" in err and len(err.strip().splitlines()) == 1


def test_a_missing_mujoco_names_the_extra(monkeypatch, plan_file, capsys):
    import importlib

    real = importlib.import_module

    def no_mujoco(name, *a, **k):
        if name == "mujoco":
            raise ImportError("No module named 'mujoco'")
        return real(name, *a, **k)

    monkeypatch.setattr(importlib, "import_module", no_mujoco)
    assert main(["simulate", str(plan_file)]) == 2
    assert "rh-ddp[sim]" in capsys.readouterr().err


@pytest.mark.slow
def test_batch_simulate_replays_each_plan(tmp_path):
    from rh_ddp.batch import run_batch

    text = (EXAMPLES / "solo12_landing.toml").read_text()
    text = text.replace("max_iter = 100", "max_iter = 2").replace("grid = 11 ", "grid = 2\nlower_bound = false ")
    config = tmp_path / "solo.toml"
    config.write_text(text)
    summary = run_batch([config], tmp_path / "out", workers=1, simulate=True)
    record = summary["tasks"][0]
    # (two iterations: planned, or not converged by the verification; either way simulated)
    assert record["status"] in ("planned", "not converged"), record
    sim = record["simulation"]
    assert Path(sim["out"]).name == "solo.sim.npz" and Path(sim["out"]).is_file()
    assert set(sim["methods"]) == {"hs-ddp", "rh-ddp"} and sim["methods"]["hs-ddp"]["runs"] == 5


def test_batch_simulate_takes_the_model_tolerance_and_refuses_it_alone(tmp_path, monkeypatch):
    """``rh-ddp batch --simulate --model-tolerance TOL`` replays a plan whose models differ by less than TOL where
    the default tolerance refuses it (made 0 here), and the tolerance without --simulate, or out of range, is one
    sentence before any work."""
    import rh_ddp.sim.model as sim_model
    from rh_ddp.batch import run_batch
    from rh_ddp.errors import RhDdpError

    text = (EXAMPLES / "solo12_landing.toml").read_text()
    text = text.replace("max_iter = 100", "max_iter = 1").replace("grid = 11 ", "grid = 2\nlower_bound = false ")
    config = tmp_path / "solo.toml"
    config.write_text(text)
    with pytest.raises(RhDdpError, match="--model-tolerance is the simulation's: give --simulate too"):
        run_batch([config], tmp_path / "none", workers=1, model_tolerance=1e-6)
    with pytest.raises(RhDdpError, match="--model-tolerance 0.5"):
        run_batch([config], tmp_path / "none", workers=1, simulate=True, model_tolerance=0.5)
    assert not (tmp_path / "none").exists()
    monkeypatch.setattr(sim_model, "CHECK_TOL", 0.0)
    refused = run_batch([config], tmp_path / "a", workers=1, simulate=True)["tasks"][0]["simulation"]
    assert "--model-tolerance" in refused["reason"]
    replayed = run_batch([config], tmp_path / "b", workers=1, simulate=True, model_tolerance=1e-6)
    assert replayed["tasks"][0]["simulation"]["methods"]["rh-ddp"]["runs"] == 5


@pytest.mark.slow
def test_html_draws_the_mujoco_lanes(plan_file, tmp_path, capsys):
    html = tmp_path / "v.html"
    assert main(["simulate", str(plan_file), "--grid", "2", "--html", str(html), "--quiet"]) == 0, \
        capsys.readouterr().err
    assert "<title>rh-ddp simulate: example-robot-data:solo12</title>" in html.read_text()
    # the MuJoCo lanes: one robot per animated case (d = 0 and the non-zero vertices), from the grid's runs
    from rh_ddp.rollout import animated_disturbances
    from rh_ddp.sim.animation import mujoco_lane_trajectories
    from rh_ddp.sim.replay import load_plan, simulate

    _, problem, _ = load_plan(plan_file)
    _, arrays = simulate(plan_file, grid=2)
    lanes = mujoco_lane_trajectories(arrays["ds"], arrays["rh-ddp.offset_0.physical_xs"],
                                     animated_disturbances(problem))
    assert len(lanes) == 5 and "d = 0 (nominal)" in lanes


def test_a_model_that_differs_is_refused_naming_the_tolerance_that_replays_it(plan_file, tmp_path, capsys,
                                                                               monkeypatch):
    """With the check's default tolerance made tighter than the two models' rounding, the replay is refused in one
    line that names --model-tolerance; given a tolerance they meet, it runs and reports the differences."""
    import rh_ddp.sim.model as sim_model

    monkeypatch.setattr(sim_model, "CHECK_TOL", 0.0)
    out = tmp_path / "s.npz"
    assert main(["simulate", str(plan_file), "--grid", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "does not match the Pinocchio model" in err and "--model-tolerance" in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()
    assert main(["simulate", str(plan_file), "--grid", "1", "--model-tolerance", "1e-6", "--json", "--quiet"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert 0.0 < max(report["model"]["check"].values()) <= 1e-6
