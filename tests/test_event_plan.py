"""``rh-ddp plan`` and ``rh-ddp simulate`` of a config with ``[contacts] ground_offset`` (rh_ddp.events.plan,
rh_ddp.events.result_file, rh_ddp.events.simulate), on examples/solo12_landing_terrain.toml made small: a 30-step
horizon, 3 planned and 5 evaluated grounds, 5 iterations a solve, no per-ground bound. What is checked: the report's
numbers are an independent rollout of the stored policies, the statuses say what the solve did, the result file
round-trips bit for bit and refuses each damaged member in one sentence, and the commands' exit codes."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest

from rh_ddp.events.policy import BranchedEventPolicy, FeedbackLaw
from rh_ddp.events.result_file import (METHODS_MEMBER, is_event_plan_file, load_event_plans, prefix,
                                       save_event_plans)
from rh_ddp.events.rollout import event_rollout, perturbation_growth
from rh_ddp.outputs import ResultFileError

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "solo12_landing_terrain.toml"


def small_config(folder: Path) -> Path:
    text = EXAMPLE.read_text()
    for key, value in (("horizon", "30"), ("max_iter", "5"), ("planned_grounds", "3"), ("evaluated_grounds", "5")):
        text, n = re.subn(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
        assert n == 1, key
    path = folder / "small.toml"
    path.write_text(text + "\n[evaluation]\nlower_bound = false\n")
    return path


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    from rh_ddp.events.plan import plan_terrain_config

    folder = tmp_path_factory.mktemp("terrain")
    config = small_config(folder)
    out = folder / "plan.npz"
    report = plan_terrain_config(config, out)
    return config, out, report


def test_the_reported_costs_and_falls_are_a_rollout_of_the_stored_policies(planned):
    from rh_ddp.events.simulate import load_event_plan

    _, out, report = planned
    config, settings, landing, policies, metadata = load_event_plan(out)
    assert list(policies) == ["nominal", "rh-terrain"]
    assert json.loads(json.dumps(metadata["report"]["results"]["nominal"]["planned_costs"])) == \
        report["results"]["nominal"]["planned_costs"]
    for method, policy in policies.items():
        record = report["results"][method]
        assert len(record["rows"]) == settings.evaluated_grounds == 5
        for row, h in zip(record["rows"], settings.evaluated_offsets()):
            roll = event_rollout(landing.problem, policy, landing.ground + h)
            assert row["offset"] == h and row["cost"] == roll.cost
            assert row["task_cost"] == event_rollout(landing.task_problem, policy, landing.ground + h).cost
            assert row["fell"] == landing.falls(roll)
            us = np.vstack([roll.us_pre, roll.us_post])
            assert row["max_torque_ratio"] == pytest.approx(np.max(np.abs(us) / landing.torque_limit), rel=1e-12)
        assert record["worst_cost"] == max(r["cost"] for r in record["rows"])
        assert record["falls"] == sum(r["fell"] for r in record["rows"])
        # the growth of a small x0 error, on the nominal ground, is the stored policy's
        assert record["perturbation_growth"] == perturbation_growth(landing.problem, policy, landing.ground)
        assert 0 < record["perturbation_growth"]["at_first_touchdown"] < np.inf
    assert len(policies["rh-terrain"].grounds) == 3 and len(policies["nominal"].grounds) == 1


def test_a_status_is_converged_only_when_the_solve_converged_and_nothing_broke(planned):
    from rh_ddp.events.simulate import load_event_plan
    from rh_ddp.plan import limits_of

    _, out, report = planned
    limits = limits_of(load_event_plan(out)[0])
    assert {limit.name for limit in limits} >= {"max_torque_ratio", "min_normal_force", "max_friction_ratio",
                                                "max_touchdown_speed"}
    for record in report["results"].values():
        assert record["solver_status"] != "converged"  # 5 iterations do not converge
        assert record["status"].startswith(record["solver_status"])
        for limit in limits:
            value = record["limits"][limit.name]
            landed = [r[limit.name] for r in record["rows"] if np.isfinite(r["cost"])]
            assert value == (max(landed) if limit.upper else min(landed))
            assert (f"{limit.label} {value:.4g} (limit" in record["status"]) == (not limit.holds(value)), limit.name
        assert ("falls:" in record["status"]) == (record["falls"] > 0)
    assert report["converged"] is False


def test_a_converged_solve_whose_limits_hold_is_converged(tmp_path):
    """The nominal plan's solve given 100 iterations on a ground only higher than planned (an asymmetric interval):
    it converges and every limit holds on the grounds it is evaluated on, so its status is converged."""
    from rh_ddp.events.plan import plan_terrain_config
    from rh_ddp.events.simulate import load_event_plan
    from rh_ddp.plan import limits_of

    config = small_config(tmp_path)
    text = config.read_text().replace("ground_offset = [-0.02, 0.02]", "ground_offset = [0.0, 0.02]")
    config.write_text(text + "\n[solver.hs]\nmax_iter = 100\n")
    report = plan_terrain_config(config, tmp_path / "r.npz")
    assert report["problem"]["evaluated_offsets"] == [0.0, 0.005, 0.01, 0.015, 0.02]
    nominal = report["results"]["nominal"]
    limits = limits_of(load_event_plan(tmp_path / "r.npz")[0])
    assert nominal["solver_status"] == "converged" and nominal["falls"] == 0
    assert all(limit.holds(nominal["limits"][limit.name]) for limit in limits)
    assert nominal["status"] == "converged"
    assert report["results"]["rh-terrain"]["status"] != "converged" and report["converged"] is False


def _random_policy(rng, S=3, T=4, P=5, nx=6, nu=2) -> BranchedEventPolicy:
    def law(n):
        return FeedbackLaw(rng.normal(size=(n, nx)), rng.normal(size=(n, nu)), rng.normal(size=(n, nu, nx)))

    return BranchedEventPolicy(np.sort(rng.normal(size=S)) + np.arange(S), law(T), [law(P) for _ in range(S)])


def _arrays(policy: BranchedEventPolicy):
    return [policy.grounds, policy.pre.xs, policy.pre.us, policy.pre.Ks] + \
        [a for law in policy.posts for a in (law.xs, law.us, law.Ks)]


def test_the_result_file_round_trips_bit_for_bit(tmp_path):
    rng = np.random.default_rng(3)
    policies = {"nominal": _random_policy(rng, S=1), "rh-terrain": _random_policy(rng)}
    path = save_event_plans(tmp_path / "p.npz", policies, {"report": {"x": 1.5}})
    assert is_event_plan_file(path)
    loaded, metadata = load_event_plans(path)
    assert metadata["report"] == {"x": 1.5} and list(loaded) == list(policies)
    for method in policies:
        for a, b in zip(_arrays(policies[method]), _arrays(loaded[method]), strict=True):
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    with pytest.raises(ResultFileError, match="exists"):
        save_event_plans(path, policies, {})
    save_event_plans(path, policies, {}, force=True)


def _damaged(tmp_path, name: str, value) -> Path:
    """The file of a random plan with member ``name`` replaced by ``value`` (None: removed)."""
    rng = np.random.default_rng(5)
    good = save_event_plans(tmp_path / "good.npz", {"rh-terrain": _random_policy(rng)}, {}, force=True)
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    if value is None:
        del arrays[name]
    else:
        arrays[name] = value
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    return path


POLICY_MEMBERS = ("grounds", "pre_xs", "pre_us", "pre_Ks", "post_xs", "post_us", "post_Ks")


@pytest.mark.parametrize("member", POLICY_MEMBERS)
@pytest.mark.parametrize("damage", ["missing", "shape", "rank", "nan", "dtype"])
def test_a_damaged_policy_member_is_refused_in_one_sentence_naming_it(tmp_path, member, damage):
    name = prefix("rh-terrain") + member
    rng = np.random.default_rng(5)
    with np.load(save_event_plans(tmp_path / "ref.npz", {"rh-terrain": _random_policy(rng)}, {})) as z:
        original = z[name]
    value = {"missing": None, "shape": np.concatenate([original, original[:1]]),
             "rank": original[..., None], "nan": np.where(np.ones_like(original, bool), np.nan, original),
             "dtype": original.astype(np.float32)}[damage]
    with pytest.raises(ResultFileError) as excinfo:
        load_event_plans(_damaged(tmp_path, name, value))
    message = str(excinfo.value)
    assert "\n" not in message and message.endswith(".") and name in message, message


@pytest.mark.parametrize("member, value", [
    ("metadata_json", np.asarray("{not json")), ("metadata_json", np.asarray('{"kind": "rh-ddp plan"}')),
    ("metadata_json", None), (METHODS_MEMBER, np.asarray('{"methods": []}')), (METHODS_MEMBER, np.asarray("[1]")),
    (METHODS_MEMBER, np.asarray('{"methods": ["nominal"]}')),  # a method whose members are missing
    ("format_version", np.asarray(2)), ("format_version", None)])
def test_a_damaged_header_member_is_refused_in_one_sentence(tmp_path, member, value):
    with pytest.raises(ResultFileError) as excinfo:
        load_event_plans(_damaged(tmp_path, member, value))
    message = str(excinfo.value)
    assert "\n" not in message and message.endswith("."), message


def test_a_truncated_or_foreign_file_is_refused(tmp_path):
    rng = np.random.default_rng(5)
    good = save_event_plans(tmp_path / "good.npz", {"rh-terrain": _random_policy(rng)}, {})
    data = good.read_bytes()
    for cut in (len(data) // 2, len(data) - 30, 100):
        path = tmp_path / f"cut{cut}.npz"
        path.write_bytes(data[:cut])
        with pytest.raises(ResultFileError) as excinfo:
            load_event_plans(path)
        assert "\n" not in str(excinfo.value)
        assert not is_event_plan_file(path) or cut == len(data) - 30
    with zipfile.ZipFile(good) as z:
        assert all(info.compress_type == zipfile.ZIP_STORED for info in z.infolist())
    other = tmp_path / "fixed.npz"
    np.savez(other, format_version=np.asarray(1), metadata_json=np.asarray("{}"))
    with pytest.raises(ResultFileError, match="not one of an event-triggered plan"):
        load_event_plans(other)


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "rh_ddp.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd or tempfile.gettempdir(), timeout=300)


def test_cli_plan_writes_the_report_and_exits_3_when_not_converged(tmp_path):
    config = small_config(tmp_path)
    out = tmp_path / "r.npz"
    proc = _cli("plan", config, "--out", out, "--json")
    assert proc.returncode == 3, proc.stderr
    report = json.loads(proc.stdout)
    assert set(report["results"]) == {"nominal", "rh-terrain"} and out.exists() and is_event_plan_file(out)
    again = _cli("plan", config, "--out", out, "--json")
    assert again.returncode == 2 and "exists" in again.stderr and len(again.stderr.strip().splitlines()) == 1
    same = _cli("plan", config, "--out", tmp_path / "r2.npz", "--json")  # same input, same output

    def without_times(r):
        for rec in r["results"].values():
            rec.pop("solve_time_s")
        return {k: v for k, v in r.items() if k not in ("total_time_s", "out")}

    assert without_times(json.loads(same.stdout)) == without_times(report)


@pytest.mark.parametrize("edit, names", [
    (("[solver]\n", '[solver]\nrobust_model = "lse"\n'), "robust_model"),
    (("lower = [0.0]", "lower = [-0.1]"), "[disturbance] lower and upper must be zeros"),
    (("ground_offset = [-0.02, 0.02]", "ground_offset = [0.01, 0.02]"), "[contacts] ground_offset"),
    (("planned_grounds = 9", "planned_grounds = 1"), "[terrain] planned_grounds"),
], ids=["lse", "velocity-disturbance", "offset-without-0", "one-ground"])
def test_cli_plan_refuses_a_bad_terrain_config_in_one_line_and_writes_nothing(tmp_path, edit, names):
    config = tmp_path / "bad.toml"
    config.write_text(EXAMPLE.read_text().replace(*edit))
    proc = _cli("plan", config, "--out", tmp_path / "r.npz")
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert names in lines[0] and lines[0].startswith(f"rh-ddp: error: {config}: "), lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_cli_plan_refuses_html_for_a_terrain_config(tmp_path):
    proc = _cli("plan", EXAMPLE, "--out", tmp_path / "r.npz", "--html", tmp_path / "a.html")
    assert proc.returncode == 2 and "--html" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_simulate_replays_each_stored_plan_in_mujoco_over_the_offsets(planned):
    pytest.importorskip("mujoco")
    from rh_ddp.events.simulate import format_event_simulation, simulate_event_plan

    _, out, report = planned
    sim = simulate_event_plan(out, terrain_offsets=[0.0, 0.005])
    offsets = report["problem"]["evaluated_offsets"]
    assert sim["offsets"] == sorted(set(offsets) | {0.005})
    assert set(sim["plans"]) == {"nominal", "rh-terrain"}
    for method, block in sim["plans"].items():
        rows = {r["offset"]: r for r in block["rows"]}
        assert len(rows) == len(sim["offsets"])
        for planned_row in report["results"][method]["rows"]:  # the replay's own-model rollout is the plan's
            assert rows[planned_row["offset"]]["model_cost"] == planned_row["task_cost"]  # both the task's cost
        assert block["summary"]["runs"] == len(sim["offsets"])
    assert "(the plan's evaluated grounds and any --terrain-offset)" in format_event_simulation(sim).split("\n")[0]


def test_cli_simulate_refuses_a_ground_above_the_start(planned):
    """A --terrain-offset that puts the ground at or above the lowest foot at x0: one sentence naming the offset and
    the highest one that leaves something to land on, exit 2, before any MuJoCo run."""
    pytest.importorskip("mujoco")
    _, out, _ = planned
    proc = _cli("simulate", out, "--terrain-offset=0.01,0.5")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "--terrain-offset 0.5" in proc.stderr and "give offsets below" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_cli_simulate_refuses_fixed_step_options_for_an_event_plan(planned):
    pytest.importorskip("mujoco")
    _, out, _ = planned
    proc = _cli("simulate", out, "--grid", "3")
    assert proc.returncode == 2 and "--grid" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_the_fixed_step_plan_refuses_a_terrain_config(tmp_path):
    """rh_ddp.plan.plan (what rh-ddp batch runs) never plans a ground offset as a fixed-step plan, dropping it."""
    from rh_ddp.errors import RhDdpError
    from rh_ddp.plan import plan

    with pytest.raises(RhDdpError, match=r"ground_offset: it is planned by the events layer"):
        plan(EXAMPLE, tmp_path / "r.npz")
    assert list(tmp_path.iterdir()) == []


def test_cli_simulate_of_an_event_plan_prints_one_json_object(planned):
    pytest.importorskip("mujoco")
    _, out, report = planned
    proc = _cli("simulate", out, "--terrain-offset=0.005", "--json")
    assert proc.returncode == 0, proc.stderr
    sim = json.loads(proc.stdout)
    assert set(sim["plans"]) == {"nominal", "rh-terrain"} and 0.005 in sim["offsets"]
    assert len(sim["offsets"]) == len(report["problem"]["evaluated_offsets"]) + 1


def test_the_fixed_step_loaders_refuse_an_event_plan_file_by_its_kind(tmp_path):
    """rh-ddp show and every fixed-step loader read a solve's members: on an event-triggered plan's file they say
    what the file is, not which member is missing."""
    from rh_ddp.events.result_file import EVENT_PLAN_KIND
    from rh_ddp.io import load_result, load_results

    rng = np.random.default_rng(4)
    path = save_event_plans(tmp_path / "p.npz", {"nominal": _random_policy(rng, S=1)}, {"report": {}})
    for load in (load_results, load_result):
        with pytest.raises(ResultFileError, match=re.escape(f"another kind ({EVENT_PLAN_KIND!r})")):
            load(path)
    done = subprocess.run([sys.executable, "-P", "-m", "rh_ddp.cli", "show", str(path), "--html",
                           str(tmp_path / "v.html")], capture_output=True, text=True)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "another kind" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "v.html").exists()


def test_the_text_report_says_each_plans_growth_of_an_x0_error(planned):
    from rh_ddp.events.plan_report import format_terrain_report

    _, _, report = planned
    text = format_terrain_report(report)
    for method, record in report["results"].items():
        g = record["perturbation_growth"]
        assert (f"{method}: an x0 error of 1e-06 grows {g['at_first_touchdown']:.3g}x by the touchdown and "
                f"{g['at_end']:.3g}x by the end (worst of 8 directions, the nominal ground)") in text


def test_a_step_with_held_feet_plans_and_replays_through_the_product_path(tmp_path):
    """examples/solo12_trot_terrain.toml made small ([contacts] before: the trot's stance pair held until the swing
    pair's touchdown): rh-ddp plan's events path plans it, the stored policies load as a step (the held feet in the
    trunk's mode), their reported costs are rollouts of them, every stored gain ignores the held feet's velocity,
    and rh-ddp simulate replays them in MuJoCo."""
    from rh_ddp.events.contact_feedback import contact_consistent
    from rh_ddp.events.plan import plan_terrain_config
    from rh_ddp.events.simulate import load_event_plan, simulate_event_plan

    text = (EXAMPLE.parent / "solo12_trot_terrain.toml").read_text()
    for key, value in (("horizon", "30"), ("max_iter", "3"), ("planned_grounds", "3"), ("evaluated_grounds", "3")):
        text, n = re.subn(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
        assert n == 1, key
    config = tmp_path / "step.toml"
    config.write_text(text + "\n[evaluation]\nlower_bound = false\n")
    out = tmp_path / "step.npz"
    report = plan_terrain_config(config, out)
    _, settings, landing, policies, _ = load_event_plan(out)
    assert landing.held_feet == ("FR_FOOT", "HL_FOOT")
    for method, policy in policies.items():
        assert report["results"][method]["feedback"] == "contact-consistent"
        for row, h in zip(report["results"][method]["rows"], settings.evaluated_offsets()):
            assert row["cost"] == event_rollout(landing.problem, policy, landing.ground + h).cost
        again = contact_consistent(landing.problem, policy)
        for a, b in zip([policy.pre] + policy.posts, [again.pre] + again.posts):
            np.testing.assert_allclose(b.Ks, a.Ks, rtol=0, atol=1e-9 * max(1.0, np.abs(a.Ks).max()))
    sim = simulate_event_plan(out)
    assert set(sim["plans"]) == {"nominal", "rh-terrain"}
