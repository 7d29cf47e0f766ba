"""rh-ddp batch (rh_ddp.batch, rh_ddp.sweep): every config x sweep value planned as rh-ddp plan plans it, the same
arrays bit for bit serially, on local processes and on a Dask LocalCluster; failures reported, existing files
skipped, an interruption leaves only complete files; bad input is one sentence and exit status 2 before any work.

The tasks are the planar walker of test_cli (n = 10, 3 iterations, a 2 x 2 grid): about a second each."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from rh_ddp import batch, cli
from rh_ddp.plan import load_plan_results, plan
from rh_ddp.sweep import SweepError, check_key, parse_sweep, swept_text

from test_cli import TINY_PLAN, planar_walker_config

SCALES = "disturbance.scale=0.5,1.5"


@pytest.fixture(scope="module")
def configs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("configs")
    (folder / "tiny.toml").write_text(TINY_PLAN)
    return folder


def _arrays(path) -> dict[str, bytes]:
    """Every array of a result file but its metadata and solve times (the run's clock), as dtype, shape and bytes."""
    with np.load(path, allow_pickle=False) as z:
        return {name: (z[name].dtype.str, z[name].shape, z[name].tobytes()) for name in z.files
                if not name.startswith("metadata") and not name.endswith("solve_time_s")}


def _results(folder: Path) -> dict[str, dict]:
    return {p.name: _arrays(p) for p in sorted(folder.glob("*.npz"))}


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


@pytest.fixture(scope="module")
def serial(configs, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial") / "out"
    summary = batch.run_batch([configs / "tiny.toml"], out, sweep=parse_sweep(SCALES), workers=1)
    return summary, out


def test_a_sweep_plans_every_value_and_writes_the_summary_and_the_tradeoff(serial, configs):
    summary, out = serial
    assert [t["task"] for t in summary["tasks"]] == ["tiny__disturbance.scale=0.5", "tiny__disturbance.scale=1.5"]
    assert summary["counts"] == {"planned": 2, "not converged": 0, "failed": 0, "skipped (exists)": 0}
    for task, scale in zip(summary["tasks"], (0.5, 1.5)):
        assert task["status"] == "planned" and task["sweep"] == {"key": "disturbance.scale", "value": scale}
        assert set(task["methods"]) == {"hs-ddp", "rh-ddp"} and task["time_s"] > 0
        results, metadata = load_plan_results(task["out"])
        stored = tomllib.loads(metadata["config"]["text"])  # the swept config, so rh-ddp show rebuilds the task
        assert stored["disturbance"]["lower"] == [-0.2 * scale] * 2 and stored["disturbance"]["upper"] == [0.2 * scale] * 2
        problem = metadata["report"]["problem"]  # the stored report says what the sweep changed
        assert problem["sweep"] == {"key": "disturbance.scale", "value": scale}
        assert problem["config"].endswith(f"tiny.toml with disturbance.scale = {scale!r}")
        rh = metadata["report"]["results"]["rh-ddp"]
        assert task["methods"]["rh-ddp"] == {k: rh.get(k) for k in ("status", "worst_cost", "nominal_cost",
                                                                     "bound_ratio", "falls")} | {
            "limits": {k: v for k, v in rh["limits"].items() if k != "limits_in_force"}}
        np.testing.assert_allclose(np.abs(results["rh-ddp"].vertices).max(axis=0), [0.2 * scale] * 2)
    worst = [t["methods"]["rh-ddp"]["worst_cost"] for t in summary["tasks"]]
    assert worst[0] < worst[1]  # a larger box, a larger worst case
    assert json.loads((out / "batch_summary.json").read_text())["tasks"] == json.loads(json.dumps(summary["tasks"]))
    assert (out / "tradeoff.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert _leftovers(out) == []


def test_a_task_is_what_rh_ddp_plan_writes_bit_for_bit(tmp_path, configs):
    """scale 1 is the config itself: the batch's file holds the arrays rh-ddp plan writes for the file."""
    summary = batch.run_batch([configs / "tiny.toml"], tmp_path / "b", sweep=parse_sweep("disturbance.scale=1"),
                              workers=1)
    plan(configs / "tiny.toml", tmp_path / "plain.npz")
    assert _arrays(summary["tasks"][0]["out"]) == _arrays(tmp_path / "plain.npz")


@pytest.mark.slow
def test_local_processes_and_a_dask_cluster_give_the_serial_arrays_bit_for_bit(serial, configs, tmp_path):
    """Slow (marked slow, run in CI; some 20 s beside another job): the same batch on two local processes and on a
    two-worker Dask cluster, each started afresh, against the serial run."""
    distributed = pytest.importorskip("distributed")
    _, serial_out = serial
    expected = _results(serial_out)
    assert len(expected) == 2
    pool = batch.run_batch([configs / "tiny.toml"], tmp_path / "pool", sweep=parse_sweep(SCALES), workers=2)
    assert pool["engine"] == "2 local processes" and _results(tmp_path / "pool") == expected
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        on_dask = batch.run_batch([configs / "tiny.toml"], tmp_path / "dask", sweep=parse_sweep(SCALES),
                                  scheduler=cluster.scheduler_address)
    assert on_dask["engine"].startswith("dask tcp://") and on_dask["counts"]["planned"] == 2
    assert _results(tmp_path / "dask") == expected


def test_a_rerun_skips_the_files_that_exist_and_force_plans_them_again(tmp_path, configs):
    out = tmp_path / "out"
    first = batch.run_batch([configs / "tiny.toml"], out, sweep=parse_sweep("disturbance.scale=0.5"), workers=1)
    stamp = os.stat(first["tasks"][0]["out"]).st_mtime_ns
    again = batch.run_batch([configs / "tiny.toml"], out, sweep=parse_sweep("disturbance.scale=0.5,1.5"), workers=1)
    assert [t["status"] for t in again["tasks"]] == ["skipped (exists)", "planned"]
    assert again["tasks"][0]["methods"] == first["tasks"][0]["methods"]  # read from the file
    assert again["tasks"][0]["time_s"] is None and os.stat(first["tasks"][0]["out"]).st_mtime_ns == stamp
    forced = batch.run_batch([configs / "tiny.toml"], out, sweep=parse_sweep("disturbance.scale=0.5"), workers=1,
                             force=True)
    assert forced["tasks"][0]["status"] == "planned" and os.stat(first["tasks"][0]["out"]).st_mtime_ns != stamp


def test_a_failing_task_is_reported_with_its_reason_and_the_others_go_on(tmp_path, configs):
    (tmp_path / "no_robot.toml").write_text(TINY_PLAN.replace('urdf = "', 'urdf = "/nowhere/'))
    summary = batch.run_batch([tmp_path / "no_robot.toml", configs / "tiny.toml"], tmp_path / "out",
                              sweep=parse_sweep("timing.horizon=10,-1"), workers=1)
    status = {t["task"]: (t["status"], t.get("reason", "")) for t in summary["tasks"]}
    assert status["tiny__timing.horizon=10"] == ("planned", "")
    assert status["tiny__timing.horizon=-1"][0] == "failed" and "horizon" in status["tiny__timing.horizon=-1"][1]
    assert status["no_robot__timing.horizon=10"][0] == "failed" and "/nowhere/" in status["no_robot__timing.horizon=10"][1]
    assert summary["counts"] == {"planned": 1, "not converged": 0, "failed": 3, "skipped (exists)": 0}
    assert sorted(p.name for p in (tmp_path / "out").glob("*.npz")) == ["tiny__timing.horizon=10.npz"]
    text = batch.format_summary(summary)
    assert "4 tasks on serial: 1 planned, 0 planned but not converged, 3 failed" in text and "tiny__timing.horizon=-1: " in text


def test_an_interrupted_batch_leaves_only_complete_result_files(tmp_path, configs, monkeypatch):
    import rh_ddp.plan

    real, calls = rh_ddp.plan.lower_bound, []

    def interrupted_second(*args, **kwargs):  # Ctrl-C in the second task, after its solves
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(rh_ddp.plan, "lower_bound", interrupted_second)
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        batch.run_batch([configs / "tiny.toml"], out, sweep=parse_sweep("disturbance.scale=0.5,1,1.5"), workers=1)
    assert sorted(p.name for p in out.iterdir()) == ["tiny__disturbance.scale=0.5.npz",
                                                     "tiny__disturbance.scale=0.5_gaits.png"]  # its figure beside it
    load_plan_results(out / "tiny__disturbance.scale=0.5.npz")


@pytest.mark.slow
def test_sigterm_stops_the_local_workers_and_leaves_only_complete_files(tmp_path):
    """A real batch on two worker processes, terminated once its first file is there: every worker unwinds."""
    (tmp_path / "slow.toml").write_text(planar_walker_config(30, "[evaluation]\ngrid = 3\n[solver]\nmax_iter = 20\n"))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-P", "-m", "rh_ddp.cli", "batch", str(tmp_path / "slow.toml"), "--out",
                             str(out), "--sweep", "disturbance.scale=0.2,0.4,0.6,0.8,1,1.2,1.4,1.6", "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while not list(out.glob("*.npz")) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM and "rh-ddp: interrupted (SIGTERM)" in err, err
    files = sorted(out.iterdir())
    files = [p for p in files if not p.name.endswith("_gaits.png")]  # each result's figure beside it
    assert files and all(p.suffix == ".npz" for p in files), files  # no temporary file, no summary
    assert len(files) < 8
    for p in files:
        load_plan_results(p)


WORKER_SIGNALS = """
import os, signal, time
from rh_ddp import batch
batch._worker_start()
try:
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(5)
    print("not interrupted")
except BaseException as exc:
    print("first:", type(exc).__name__)
    os.kill(os.getpid(), signal.SIGTERM)  # the pool terminates its workers again when one of them has exited
    os.kill(os.getpid(), signal.SIGHUP)
    time.sleep(0.2)
    print("cleanup finished")
"""


def test_a_worker_unwinds_on_the_first_signal_and_a_repeated_one_cannot_cut_its_cleanup():
    run = subprocess.run([sys.executable, "-P", "-c", WORKER_SIGNALS], capture_output=True, text=True, timeout=60)
    assert run.stdout.split("\n")[:2] == ["first: _Interrupted", "cleanup finished"], (run.stdout, run.stderr)


# -- the sweep ------------------------------------------------------------------------------------------------------
def test_sweep_values_read_as_toml():
    assert parse_sweep("solver.max_iter=1,2").values == (1, 2)
    assert parse_sweep('solver.rh.robust_model="lse","epigraph"').labels == ("lse", "epigraph")
    assert parse_sweep("disturbance.lower=[-0.1, -0.1],[-0.2, -0.2]").values == ([-0.1, -0.1], [-0.2, -0.2])


@pytest.mark.parametrize("text, words", [
    ("disturbance.scale", "is not KEY=V1,V2"),
    ("=1,2", "is not KEY=V1,V2"),
    ("solver.max_iter=", "is not KEY=V1,V2"),
    ("solver max=1", "not a dotted config key"),
    ("solver.rh.robust_model=lse,epigraph", "do not parse as TOML"),
    ("disturbance.scale=0.5,-1", "positive numbers"),
    ("solver.max_iter=3,3", "the value 3 of solver.max_iter twice"),
])
def test_a_bad_sweep_is_one_sentence(text, words):
    with pytest.raises(SweepError, match=words):
        parse_sweep(text)


@pytest.mark.parametrize("key", ["timing.horizon", "solver.max_iter", "solver.rh.nominal_weight", "solver.alpha0",
                                 "limits.torque", "disturbance.scale", "evaluation.lower_bound"])
def test_known_keys_pass(key):
    check_key(TINY_PLAN, key, "tiny.toml")


@pytest.mark.parametrize("key, words", [
    ("timing.horizn", r"not a key of \[timing\] \(its keys: dt, horizon"),
    ("solver.rh.max_iters", r"not a key of \[solver.rh\]"),
    ("nosection.x", "is not in tiny.toml, nor a key of one of its sections"),
    ("timing", "is a table in tiny.toml"),
])
def test_an_unknown_key_is_one_sentence_naming_it(key, words):
    with pytest.raises(SweepError, match=words):
        check_key(TINY_PLAN, key, "tiny.toml")


def test_the_swept_text_sets_nested_keys_and_entries_of_arrays_of_tables():
    text = TINY_PLAN + '[[impacts]]\nstep = 3\nframes = ["a"]\nafter = ["a"]\n'
    doc = tomllib.loads(swept_text(text, "impacts.0.step", 4))
    assert doc["impacts"][0]["step"] == 4 and doc["timing"]["horizon"] == 10
    assert tomllib.loads(swept_text(text, "solver.rh.nominal_weight", 0.25))["solver"]["rh"] == {"nominal_weight": 0.25}
    with pytest.raises(SweepError, match="does not give"):
        check_key("[robot]\nname = 'solo12'\n", "disturbance.scale", "x.toml")


# -- the command ----------------------------------------------------------------------------------------------------
def _no_task(*args, **kwargs):
    raise AssertionError("a task ran although the input is bad")


@pytest.mark.parametrize("args, words", [
    (["missing.toml"], "does not exist"),
    (["tiny.toml", "--sweep", "disturbance.scale=a,b"], "do not parse as TOML"),
    (["tiny.toml", "--sweep", "timing.horizn=1,2"], "not a key of [timing]"),
    (["tiny.toml", "--workers", "0"], "--workers: must be a whole number of workers >= 1"),
    (["tiny.toml", "--workers", "two"], "--workers: must be a whole number of workers >= 1"),
    (["tiny.toml", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "leave out one of --workers and --scheduler"),
    (["tiny.toml", "--scheduler", "tcp://127.0.0.1:1"], "cannot reach the Dask scheduler at tcp://127.0.0.1:1"),
    (["tiny.toml", "tiny.toml"], "would both write"),
])
def test_bad_input_is_one_line_exit_2_and_nothing_written(args, words, configs, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(batch, "run_task", _no_task)
    monkeypatch.setattr(batch, "CONNECT_TIMEOUT", 1)
    monkeypatch.chdir(configs)
    assert cli.main(["batch", *args, "--out", str(tmp_path / "out")]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert captured.out == "" and len(lines) == 1 and words in lines[0] and "Traceback" not in captured.err, lines
    assert not (tmp_path / "out").exists()


def test_json_stdout_is_one_object(configs, tmp_path, capsys):
    assert cli.main(["batch", str(configs / "tiny.toml"), "--out", str(tmp_path / "out"), "--workers", "1",
                     "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)  # exactly one object: loads refuses anything after it
    assert [t["status"] for t in summary["tasks"]] == ["planned"] and summary["sweep"] is None
    assert not (tmp_path / "out" / "tradeoff.png").exists()  # no sweep, no trade-off
