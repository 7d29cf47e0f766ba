"""``rh-ddp show RESULT.npz --simulation S.npz``: the simulation's rollouts drawn beside the plan's, in the lanes and
colours of ``rh-ddp simulate --html`` (rh_ddp.sim.animation), and a file that does not fit refused in one sentence.

The simulation file here is made by hand, so that what must be drawn is known: for each method, the plan's own drawn
rollouts shifted 5 cm forward as "MuJoCo's". Every geometry of a MuJoCo robot must then be keyframed exactly 5 cm
ahead of the same geometry of the plan's robot of its case, at every keyframe.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import umsgpack

from rh_ddp import cli, plan
from rh_ddp.config import parse_config
from rh_ddp.rollout import animated_disturbances, evaluate
from rh_ddp.sim import animation as sa
from rh_ddp.viz import meshcat as mc
from test_cli import TINY_PLAN

SHIFT = 0.05
_NODE = re.compile(r"/meshcat/rh_ddp/rows/\d+_([^/]+)/\d+_([^/]+)/visuals/([^/]+)$")


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """(folder, result file, simulation file, config, results) of the tiny planar plan and a made-up simulation."""
    folder = tmp_path_factory.mktemp("show_sim")
    (folder / "tiny.toml").write_text(TINY_PLAN)
    result = folder / "tiny.npz"
    plan.plan(folder / "tiny.toml", result)
    results, metadata = plan.load_plan_results(result)
    config = parse_config(metadata["config"]["text"], base_dir=metadata["config"]["dir"])
    problem = config.problem
    robot = config.visual()
    ds = animated_disturbances(problem)
    arrays = {"ds": ds}
    drawn = mc.display_trajectories(problem, results, robot, ds)
    for method, result_ in results.items():
        arrays[f"{method}.plan_xs"] = evaluate(problem, result_.policy, ds).xs
        physical = np.stack([drawn[method][mc.case_label(d)] for d in ds])
        physical[:, :, 0] += SHIFT  # the walker's first coordinate is its forward position
        arrays[f"{method}.offset_0.physical_xs"] = physical
    simulation = folder / "tiny.sim.npz"
    np.savez(simulation, **arrays)
    return folder, result, simulation, config, results


def positions(vis) -> dict:
    """{(lane slug, case slug, geometry): positions (k, 3)} of the scene's keyframes."""
    (animation,) = [umsgpack.unpackb(data) for kind, _, data in vis.window.commands if kind == "set_animation"]
    out = {}
    for entry in animation["animations"]:
        match = _NODE.match(entry["path"])
        (track,) = [t for t in entry["clip"]["tracks"] if t["name"] == ".position"]
        out[match.groups()] = np.array([key["value"] for key in track["keys"]], dtype=float)
    return out


def test_the_simulation_is_drawn_beside_the_plan_in_the_same_colours(planned):
    _, _, simulation, config, results = planned
    problem = config.problem
    arrays = sa.load_simulation(simulation, problem, results)
    _, vis = sa.animate_simulation(config, problem, results, arrays)
    found = positions(vis)
    lanes = {lane for lane, _, _ in found}
    assert lanes == {mc._slug(f"{m} {e}") for m in ("HS-DDP", "RH-DDP") for e in ("plan", "MuJoCo")}
    cases = {case for _, case, _ in found}
    assert len(cases) == len(animated_disturbances(problem))
    for method in ("HS-DDP", "RH-DDP"):
        offsets = [found[mc._slug(f"{method} MuJoCo"), case, g] - found[mc._slug(f"{method} plan"), case, g]
                   for (lane, case, g) in found if lane == mc._slug(f"{method} plan")]
        offsets = np.concatenate(offsets)
        # (keyframes are in the robot's own node, which the grid places in its lane and column)
        assert offsets[:, 0] == pytest.approx(SHIFT, abs=1e-9)
        assert offsets[:, 1:] == pytest.approx(0.0, abs=1e-9)
    # a case has one colour in every lane: each robot's material is its case's
    colours = {}
    for kind, path, data in vis.window.commands:
        match = _NODE.match(path)
        if kind == "set_object" and match:
            material = umsgpack.unpackb(data)["object"]["materials"][0]
            colours.setdefault(match.group(2), set()).add(material["color"])
    assert all(len(c) == 1 for c in colours.values()) and len({c.pop() for c in colours.values()}) == len(cases)


def test_show_writes_the_page_with_the_simulation(planned, capsys):
    folder, result, simulation, _, _ = planned
    html = folder / "with_sim.html"
    assert cli.main(["show", str(result), "--simulation", str(simulation), "--html", str(html)]) == 0
    page = html.read_text()
    assert page.startswith("<!DOCTYPE html>") and "rh-ddp show" in page


@pytest.mark.parametrize("make, words", [
    (lambda f, s: f / "missing.npz", "does not exist"),
    (lambda f, s: f / "tiny.npz", "no member ds"),
    (lambda f, s: _damaged(f, s, "rh-ddp.plan_xs", lambda a: a[:, :-1]), "rh-ddp.plan_xs has shape"),
    (lambda f, s: _damaged(f, s, "hs-ddp.plan_xs", lambda a: a + 1.0), "another x0"),
    (lambda f, s: _damaged(f, s, "ds", lambda a: a[:, :1]), "member ds"),
])
def test_a_simulation_that_does_not_fit_is_one_sentence(planned, capsys, make, words):
    folder, result, simulation, _, _ = planned
    html = folder / "refused.html"
    assert cli.main(["show", str(result), "--simulation", str(make(folder, simulation)), "--html", str(html)]) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1 and "Traceback" not in err and not html.exists()


def test_forces_and_a_simulation_are_not_drawn_together(planned, capsys):
    folder, result, simulation, _, _ = planned
    assert cli.main(["show", str(result), "--simulation", str(simulation), "--forces", "--html",
                     str(folder / "both.html")]) == 2
    assert "not both" in capsys.readouterr().err


def _damaged(folder, simulation, member, change):
    with np.load(simulation) as data:
        arrays = {k: data[k] for k in data.files}
    arrays[member] = change(arrays[member])
    path = folder / f"damaged_{member}.npz"
    np.savez(path, **arrays)
    return path
