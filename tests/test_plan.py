"""rh_ddp.config and rh_ddp.plan: the shipped configs build the problems they claim, plan/show run end to end
through the result file, and every bad input raises one clear RhDdpError sentence and writes nothing."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rh_ddp import Policy, RhDdpError, evaluate
from rh_ddp.config import ConfigError, load_config, parse_config
from rh_ddp.errors import DisturbanceSetError, ModelLoadError
from rh_ddp.io import ResultFileError, load_result
from rh_ddp.plan import format_plan_report, load_plan_results, plan, show

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SOLO_TOML = (EXAMPLES / "solo12_landing.toml").read_text()
WALKER_TOML = (Path(__file__).parent / "two_link_walker_builtin.toml").read_text()  # the form of earlier versions


def _edit(text: str, old: str, new: str) -> str:
    assert text.count(old) == 1, old
    return text.replace(old, new)


def _short_solo(text: str = SOLO_TOML) -> str:
    """The shipped Solo12 config with 20 steps after the impact instead of 60 and a 3 x 3 grid (fast)."""
    text = _edit(text, "horizon = 72", "horizon = 32")
    return _edit(text, "grid = 11", "grid = 3")


def _with_x0(text: str, x0: list) -> str:
    """The config with [initial_state] given as an explicit x0 instead of its parts."""
    start = text.index("[initial_state]")
    end = text.index("[costs]")
    return text[:start] + f"[initial_state]\nx0 = {x0}\n\n" + text[end:]


def _files(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


# -- the shipped configs build what they say --------------------------------------------------------------------
def test_solo12_config_reproduces_make_problem():
    from rh_ddp.robots import solo12_landing as s

    # the API's landing holds no limits: the config's, on by default, off by name
    text = (EXAMPLES / "solo12_landing.toml").read_text().replace(
        "[solver]\n", "[limits]\ntorque = false\njoint_speed = false\nmax_touchdown_speed = false\n"
                       "contact_forces = false\n\n[solver]\n", 1)
    config = parse_config(text, base_dir=EXAMPLES)
    p, ref = config.problem, s.make_problem()
    assert (p.nx, p.nu, p.horizon, p.reset_steps[0]) == (ref.nx, ref.nu, ref.horizon, ref.reset_steps[0])
    # x0 differs only by the rounding of GROUND_HEIGHT (0.019102752, 9 digits) the scenario lifts to
    np.testing.assert_allclose(p.x0, ref.x0, rtol=0, atol=1e-8)
    for attr in ("Q", "R", "x_ref", "u_ref"):
        np.testing.assert_allclose(getattr(p.nodes[0].cost, attr), getattr(ref.nodes[0].cost, attr), atol=1e-12)
    np.testing.assert_allclose(p.terminal_cost.Q, ref.terminal_cost.Q, atol=0)
    np.testing.assert_allclose(p.terminal_cost.x_ref, ref.terminal_cost.x_ref, atol=1e-12)
    np.testing.assert_array_equal(p.disturbance_set.vertices, ref.disturbance_set.vertices)
    assert len(p.constraints) == len(ref.constraints) == 1
    assert config.nominal_problem.disturbance_set.is_nominal
    # the same warm start, and the same costs of its rollouts under d = 0 and small disturbances (open loop, the
    # vertices make it diverge): dynamics, impact, disturbance map and costs agree
    us = s.warm_start(ref)
    np.testing.assert_allclose(config.warm_start(p), us, atol=1e-9)
    policy = Policy.open_loop(ref, us)
    ds = np.vstack([np.zeros(2), 0.02 * ref.disturbance_set.vertices])
    costs = evaluate(ref, policy, ds).costs
    assert np.all(np.isfinite(costs)) and np.ptp(costs) > 1e-3  # the disturbance matters
    np.testing.assert_allclose(evaluate(p, policy, ds).costs, costs, rtol=1e-7)
    assert config.falls(np.array([ref.x0, ref.x0])) == np.False_
    low = ref.x0.copy()
    low[2] = s.FALL_BASE_HEIGHT - 0.01
    assert config.falls(np.array([ref.x0, low])) == np.True_ == s.falls(np.array([ref.x0, low]))


def test_walker_config_matches_make_walker_problem():
    from rh_ddp.robots import two_link_walker as w

    config = load_config(EXAMPLES / "two_link_walker.toml")
    ref = w.make_walker_problem("paper")
    p = config.problem
    # the example lists the digits of the simulated step's x0; the last bits move with numpy's version
    np.testing.assert_allclose(p.x0, ref.x0, rtol=0, atol=1e-12)
    assert p.horizon == ref.horizon and p.reset_steps[0] == 1
    np.testing.assert_array_equal(p.disturbance_set.vertices, ref.disturbance_set.vertices)
    np.testing.assert_array_equal(p.terminal_cost.Q, ref.terminal_cost.Q)
    assert config.rh_warm_start == "controls" and config.grid_points == 21
    # overrides reach the walker's builder
    swing = parse_config(WALKER_TOML.replace('scenario = "paper"', 'scenario = "swing"')
                         .replace("horizon = 300", "horizon = 200\nreset_step = 60")
                         .replace("torque = 1e-3", "torque = 2e-3")
                         .replace('warm_start = "zeros"', "# default warm start"), source="swing.toml")
    assert swing.problem.reset_steps[0] == 60 and swing.problem.horizon == 200
    assert swing.problem.nodes[0].cost.R[0, 0] == pytest.approx(2e-3) and len(swing.problem.constraints) == 1
    assert swing.warm_start(swing.problem)[:60].any()  # the natural step's controls by default


# -- plan and show, end to end ------------------------------------------------------------------------------------
@pytest.mark.slow
def test_the_lower_bound_can_be_turned_off(tmp_path):
    cfg = tmp_path / "landing.toml"
    cfg.write_text(_edit(_short_solo(), "grid = 3", "grid = 3\nlower_bound = false"))
    report = plan(cfg, tmp_path / "r.npz")
    assert "bound" not in report and all("bound_ratio" not in r for r in report["results"].values())
    assert "lower bound" not in format_plan_report(report)


@pytest.mark.slow
def test_plan_solo12_end_to_end_result_file_and_show(tmp_path):
    """Slow (marked slow, run in CI): an end-to-end Solo12 plan (both solves, the verification over D, the result
    file and the animation), already shortened."""
    cfg = tmp_path / "landing.toml"
    cfg.write_text(_short_solo())
    out, html = tmp_path / "landing.npz", tmp_path / "landing.html"
    report = plan(cfg, out, html=html)
    json.dumps(report, allow_nan=False)  # JSON-ready
    hs, rh = report["results"]["hs-ddp"], report["results"]["rh-ddp"]
    assert report["problem"]["grid_points"] == 9 and report["problem"]["horizon"] == 32
    for r in (hs, rh):  # the status is "converged" only where the verification over D found every limit held
        assert r["falls"] == 0 and r["constraint_violation"] < 1e-3
        assert ("limits-violated" in r["status"]) == (not r["verified"]) and r["verified_worst"]["falls"] == 0
        # the vertices are grid points: the grid's worst case is at least every vertex's closed-loop cost
        assert r["worst_cost"] >= max(r["vertex_costs"]) - 1e-9
    assert len(rh["vertex_costs"]) == 4 and len(hs["vertex_costs"]) == 1
    assert rh["worst_cost"] < hs["worst_cost"]  # the robust plan's worst case is better (≈ -2.8 %)
    text = format_plan_report(report)
    assert "hs-ddp" in text and "rh-ddp" in text and "0/9" in text and str(out) in text

    # the file: RH-DDP as io lays it out, HS-DDP beside it, and the config that reproduces the run
    stored_rh, metadata = load_result(out)
    assert metadata["config"]["text"] == cfg.read_text() and metadata["report"]["results"] == report["results"]
    results, _ = load_plan_results(out)
    np.testing.assert_array_equal(results["rh-ddp"].us, stored_rh.us)
    np.testing.assert_allclose(results["rh-ddp"].vertex_costs, rh["vertex_costs"], rtol=0, atol=0)
    np.testing.assert_allclose(results["hs-ddp"].vertex_costs, hs["vertex_costs"], rtol=0, atol=0)
    assert len(results["hs-ddp"].history) == hs["iterations"]
    rebuilt = parse_config(metadata["config"]["text"], base_dir=metadata["config"]["dir"]).problem
    np.testing.assert_array_equal(rebuilt.x0, stored_rh.xs[0])
    vertices = rebuilt.disturbance_set.vertices
    np.testing.assert_allclose(evaluate(rebuilt, stored_rh.policy, vertices).costs, rh["vertex_costs"], rtol=1e-9)

    # the lower bound: the per-vertex optima from both stored results, each method's worst case as a ratio to it
    from rh_ddp.lower_bound import vertex_optimal_costs

    config = parse_config(metadata["config"]["text"], base_dir=metadata["config"]["dir"])
    optima = vertex_optimal_costs(config.problem, [results["rh-ddp"], results["hs-ddp"]], config.hs_options)
    bound = report["bound"]
    assert bound["vertex_optimal_costs"] == optima.tolist() and bound["worst_case_lower_bound"] == optima.max()
    for r in (hs, rh):
        assert r["worst_cost"] >= bound["worst_case_lower_bound"] * (1 - 1e-9)  # a bound: no plan is below it
        assert r["bound_ratio"] == r["verified_worst"]["cost"] / bound["worst_case_lower_bound"]
    assert metadata["report"]["bound"] == bound and "lower bound on any policy's worst case" in text

    # the contact forces the plans ask for, over every point the verification over D tried (the grid first)
    from rh_ddp.plan import contact_force_use

    for method, r in (("hs-ddp", hs), ("rh-ddp", rh)):
        tried = np.array(report["verification"][method]["d"])
        np.testing.assert_array_equal(tried[:len(report["grid"]["d"])], report["grid"]["d"])
        ev = evaluate(config.problem, results[method].policy, tried)
        contact = {k: r["limits"][k] for k in ("min_normal_force", "max_friction_ratio")}
        assert contact == contact_force_use(config.problem, ev.xs, ev.us, 0.7)
        assert {"min_normal_force", "max_friction_ratio"} <= set(r["limits"]["limits_in_force"])
        assert r["limits"]["min_normal_force"] > 0  # the feet push on the ground

    assert html.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    shown = show(out, html=tmp_path / "shown.html")
    assert len(shown["cases"]) == 5 and shown["cases"][0] == "d = 0 (nominal)"
    page = (tmp_path / "shown.html").read_text(encoding="utf-8")
    assert page.startswith("<!DOCTYPE html>") and "rh-ddp show" in page

    with pytest.raises(ResultFileError, match="already exists") as e:  # no overwrite without force ...
        plan(cfg, out)
    _one_sentence(e)
    before = out.stat().st_mtime_ns
    plan(cfg, out, force=True)  # ... and with it
    assert out.stat().st_mtime_ns != before


@pytest.mark.slow
def test_plan_walker_builtin_and_show(tmp_path):
    cfg = tmp_path / "walker.toml"
    cfg.write_text(_edit(_edit(WALKER_TOML, "grid = 21", "grid = 3"), "max_iter = 200", "max_iter = 8"))
    report = plan(cfg, tmp_path / "walker.npz")
    assert set(report["results"]) == {"hs-ddp", "rh-ddp"} and report["problem"]["robot"] == "two_link_walker (paper)"
    assert all(r["falls"] == 0 for r in report["results"].values())
    assert "constraint_violation" not in report["results"]["rh-ddp"]  # m = 1: no switching constraint
    shown = show(tmp_path / "walker.npz", html=tmp_path / "walker.html")
    assert shown["robot"] == "two_link_walker (paper)" and (tmp_path / "walker.html").stat().st_size > 10_000


# -- bad input: one sentence, nothing written ------------------------------------------------------------------------
def _one_sentence(excinfo):
    text = str(excinfo.value)
    assert "\n" not in text and text.endswith(".") and len(text) < 400, text


BAD_CONFIGS = [
    ("unparsable", lambda t: t.replace("[timing]", "[timing"), ConfigError, "is not valid TOML"),
    ("unknown key", lambda t: t.replace("horizon = 72", "horizn = 72"), ConfigError,
     r"unknown key 'horizn' in \[timing\]; known keys: dt, horizon, reset_step"),
    ("unknown section", lambda t: t + "\n[extras]\nx = 1\n", ConfigError, "unknown section or key 'extras'"),
    ("unknown block", lambda t: t.replace("joints = 1.0,", "joint = 1.0,"), ConfigError, "unknown block 'joint'"),
    ("wrong type", lambda t: t.replace("horizon = 72", 'horizon = "72"'), ConfigError,
     r"\[timing\] horizon must be an integer, got the string '72'"),
    ("missing key", lambda t: t.replace("dt = 0.01 ", "# dt"), ConfigError, r"\[timing\] dt is required"),
    ("missing URDF", lambda t: t.replace('name = "solo12"', 'urdf = "robots/missing.urdf"'), ModelLoadError,
     "does not exist"),
    ("bad URDF", lambda t: t.replace('name = "solo12"', 'urdf = "bad.urdf"'), ModelLoadError, "could not be parsed"),
    ("unknown robot", lambda t: t.replace('name = "solo12"', 'name = "solo13"'), ModelLoadError,
     "unknown robot 'solo13'"),
    ("unknown frame", lambda t: t.replace('impact = ["FL_FOOT",', 'impact = ["FL_TOE",'), ModelLoadError,
     "no frame named 'FL_TOE'"),
    ("box without 0", lambda t: t.replace("lower = [-0.3, -0.3]", "lower = [0.1, -0.3]"), DisturbanceSetError,
     "does not contain 0"),
    ("box of the wrong length", lambda t: t.replace("upper = [0.3, 0.3]", "upper = [0.3]"), ConfigError,
     r"\[disturbance\] upper must have 2 numbers"),
    ("x0 wrong length", lambda t: _with_x0(t, [0.0, 0.0, 0.3]), ConfigError,
     r"x0 must have 37 numbers \(nq \+ nv = 19 \+ 18\), got 3"),
    ("x0 with others", lambda t: _with_x0(t, [0.0] * 37).replace("[initial_state]", "[initial_state]\nvelocity = []"),
     ConfigError, r"x0 gives the whole state; drop velocity"),
    ("unit quaternion", lambda t: _with_x0(t, [0.0] * 37), ConfigError, r"\[initial_state\] x0\[3:7\].*unit norm"),
    ("unknown solver option", lambda t: t.replace("max_iter = 100", "max_iters = 100"), ConfigError,
     r"unknown solver option\(s\): max_iters; known: adaptive_beta"),
    ("bad solver value", lambda t: t.replace("[evaluation]", "[solver.rh]\nalpha_growth = 0.5\n\n[evaluation]"), ConfigError,
     r"\[solver.rh\] alpha_growth must be > 1"),
    ("unknown reference", lambda t: t.replace('reference_configuration = "standing"',
                                              'reference_configuration = "sitting"'), ConfigError,
     "'sitting' is not a reference configuration of the model"),
]


@pytest.mark.parametrize("mutate, error, match", [case[1:] for case in BAD_CONFIGS],
                         ids=[case[0] for case in BAD_CONFIGS])
def test_bad_config_raises_one_sentence_and_writes_nothing(tmp_path, capfd, mutate, error, match):
    (tmp_path / "bad.urdf").write_text("<robot name='x'><link name='a'></robot")
    cfg = tmp_path / "config.toml"
    cfg.write_text(mutate(SOLO_TOML))
    assert cfg.read_text() != SOLO_TOML
    before = _files(tmp_path)
    with pytest.raises(error, match=match) as e:
        plan(cfg, tmp_path / "out.npz", html=tmp_path / "out.html")
    _one_sentence(e)
    assert isinstance(e.value, RhDdpError)
    assert str(e.value).startswith(str(cfg)) or error is not ConfigError or "TOML" in str(e.value)
    assert _files(tmp_path) == before
    assert capfd.readouterr().err == ""  # not even native code (urdfdom) printed anything


def test_urdf_robot_by_path_with_package_dirs(tmp_path):
    import example_robot_data

    urdf = Path(example_robot_data.load("solo12").urdf)
    standing = [0.0, 0.0, 0.235, 0.0, 0.0, 0.0, 1.0, 0.1, 0.8, -1.6, -0.1, 0.8, -1.6, 0.1, -0.8, 1.6, -0.1, -0.8, 1.6]
    text = _edit(SOLO_TOML, 'name = "solo12"', f'urdf = "{urdf}"\nfloating_base = true\n'
                                              f'package_dirs = ["{urdf.parents[4]}"]')
    text = _edit(text, 'reference_configuration = "standing"', f"reference_configuration = {standing}")
    text = _edit(text, '\nconfiguration = "standing"', f"\nconfiguration = {standing}")
    config = parse_config(text, base_dir=tmp_path, source="urdf.toml")
    assert (config.problem.nx, config.problem.nu) == (37, 12) and config.robot_label == str(urdf)
    assert config.problem.x0[2] > 0.235  # lifted to touch down at m
    assert config.visual().visual_model.ngeoms > 0  # meshes found through package_dirs
    with pytest.raises(ConfigError, match="'standing' is not a reference configuration"):  # a URDF has no SRDF
        parse_config(_edit(text, f"\nconfiguration = {standing}", '\nconfiguration = "standing"'), source="urdf.toml")


def test_bad_paths_and_files_write_nothing(tmp_path):
    cfg = tmp_path / "ok.toml"
    cfg.write_text(_short_solo())
    cases = [
        (dict(config_path=tmp_path / "missing.toml", out_path=tmp_path / "a.npz"), ConfigError, "does not exist"),
        (dict(config_path=tmp_path, out_path=tmp_path / "a.npz"), ConfigError, "is not a file"),
        (dict(config_path=cfg, out_path=tmp_path / "no" / "a.npz"), ResultFileError, "does not exist"),
        (dict(config_path=cfg, out_path=tmp_path), ResultFileError, "is a folder"),
        (dict(config_path=cfg, out_path=tmp_path / "a.npz", html=tmp_path / "no" / "a.html"), ResultFileError,
         "does not exist"),
        (dict(config_path=cfg, out_path=tmp_path / "a.npz", html=tmp_path / "a.npz"), ResultFileError,
         "two different names"),
    ]
    before = _files(tmp_path)
    for kwargs, error, match in cases:
        with pytest.raises(error, match=match) as e:
            plan(**kwargs)
        _one_sentence(e)
    assert _files(tmp_path) == before
    existing = tmp_path / "exists.npz"
    existing.write_bytes(b"keep me")
    with pytest.raises(ResultFileError, match="already exists") as e:
        plan(cfg, existing)
    _one_sentence(e)
    assert existing.read_bytes() == b"keep me"
    existing_html = tmp_path / "exists.html"
    existing_html.write_text("keep me")
    with pytest.raises(ResultFileError, match="already exists"):
        plan(cfg, tmp_path / "new.npz", html=existing_html)
    assert existing_html.read_text() == "keep me" and not (tmp_path / "new.npz").exists()

    # show: a missing file, and an .npz that is not a plan result
    with pytest.raises(ResultFileError, match="does not exist") as e:
        show(tmp_path / "missing.npz")
    _one_sentence(e)
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(ResultFileError, match="not an rh-ddp result file"):
        show(tmp_path / "other.npz", html=tmp_path / "other.html")
    assert not (tmp_path / "other.html").exists()


def test_walker_bad_keys():
    cases = [
        (WALKER_TOML.replace("torque = 1e-3", "torq = 1e-3"), "unknown weight 'torq'"),
        (WALKER_TOML.replace("[timing]", "[timing]\ndt = 0.01"), "fixed at 0.003 s"),
        (WALKER_TOML.replace('scenario = "paper"', 'scenario = "run"'), "scenario must be one of 'paper', 'swing'"),
        (WALKER_TOML + "\n[contacts]\nafter = []\n", "unknown section or key 'contacts' for the builtin"),
        (WALKER_TOML.replace("[timing]", "[timing]\nreset_step = 3"), "paper scenario is 1"),
        (WALKER_TOML.replace('builtin = "two_link_walker"', 'builtin = "biped"'), "must be one of 'two_link_walker'"),
        (WALKER_TOML.replace("[robot]", "[robot]\nname = 'solo12'"), "exactly one of name"),
    ]
    for text, match in cases:
        with pytest.raises(ConfigError, match=match) as e:
            parse_config(text, source="walker.toml")
        _one_sentence(e)
    with pytest.raises(DisturbanceSetError, match="does not contain 0"):
        parse_config(WALKER_TOML.replace("upper = [0.2, 0.2]", "upper = [-0.1, 0.2]"), source="walker.toml")


@pytest.mark.slow
def test_planar_contacts_from_a_config(tmp_path):
    """A planar robot's URDF with ``type = "planar_xz"`` contacts: the walker's URDF, without its builtin module."""
    from test_cli import planar_walker_config

    cfg = tmp_path / "planar.toml"
    cfg.write_text(planar_walker_config(60))
    report = plan(cfg, tmp_path / "planar.npz")
    for r in report["results"].values():
        assert r["status"] == "converged"
    assert report["results"]["rh-ddp"]["worst_cost"] <= report["results"]["hs-ddp"]["worst_cost"]
    assert (tmp_path / "planar.npz").is_file()


@pytest.mark.parametrize("status, ratio, want_status, says", [
    ("failed", 1.004, "converged", "within 0.40 % of the lower bound, where no policy does better (the solver "
                                   "ended: the line search found no decrease"),
    ("max-iterations", 1.009, "converged", "within 0.90 % of the lower bound"),
    ("converged", 1.0, "converged", None),
    ("failed", 26.4, "failed", "; worst case 26.4x the lower bound: the feedback policy cannot absorb this"),
    ("converged", 2.0, "converged", "; worst case 2x the lower bound"),
    ("max-iterations", 1.2, "max-iterations", None),
])
def test_a_status_is_judged_against_the_lower_bound(status, ratio, want_status, says):
    from rh_ddp.plan import judge_against_bound

    message = "the line search found no decrease (expected 2.08) up to regularisation 1e+09"
    record = {"worst_cost": 3.0 * ratio, "status": status, "message": message}
    judge_against_bound(record, 3.0)
    assert record["bound_ratio"] == pytest.approx(ratio) and record["status"] == want_status
    if says is None:
        assert record["message"] == message and "solver_status" not in record
    else:
        assert says in record["message"]
    assert ("solver_status" in record) == (want_status != status)
