"""The rh-ddp command: the JSON contract of DESIGN.md and exit status 2 on bad input, through a real subprocess."""

import json
import subprocess
import sys
import tempfile

import pytest


def run_cli(*args, cwd=None):
    # -P and a neutral working directory: the installed package runs, not the source tree beside the tests.
    return subprocess.run([sys.executable, "-P", "-m", "rh_ddp.cli", *args], capture_output=True, text=True,
                          cwd=cwd or tempfile.gettempdir(), timeout=600)


@pytest.fixture(scope="module")
def di_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("di")
    proc = run_cli("demo", "double-integrator", "--json", "--out", str(out / "figs"))
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout), out / "figs"  # stdout holds exactly one JSON object


def test_json_contract(di_report):
    report, figs = di_report
    assert set(report) >= {"problem", "results", "grid"}
    assert set(report["results"]) == {"hs-ddp", "rh-ddp"}
    for r in report["results"].values():
        for key in ("worst_cost", "worst_d", "nominal_cost", "vertex_costs", "iterations", "solve_time_s", "status"):
            assert key in r
        assert r["status"] == "converged"
        assert isinstance(r["worst_d"], list) and len(r["worst_d"]) == 1
    grid = report["grid"]
    assert len(grid["d"]) == len(grid["hs-ddp"]) == len(grid["rh-ddp"]) == 101
    assert all(len(d) == 1 for d in grid["d"])
    hs, rh = report["results"]["hs-ddp"], report["results"]["rh-ddp"]
    assert hs["worst_cost"] == pytest.approx(360.72, abs=0.01) and hs["worst_d"] == [0.5]
    assert rh["worst_cost"] == pytest.approx(321.02, abs=0.01)
    assert hs["nominal_cost"] == pytest.approx(229.04, abs=0.01)
    assert max(grid["rh-ddp"]) == pytest.approx(rh["worst_cost"])
    for name in ("fig1_cost_over_d.png", "fig2_phase.png"):
        assert (figs / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_text_output_names_the_figures(tmp_path):
    proc = run_cli("demo", "double-integrator", "--max-iter", "3", "--out", str(tmp_path / "o"))
    assert proc.returncode == 0, proc.stderr
    assert "rh-ddp" in proc.stdout and "hs-ddp" in proc.stdout
    assert str(tmp_path / "o" / "fig1_cost_over_d.png") in proc.stdout


@pytest.mark.parametrize("args", [
    ["demo", "double-integrator", "--alpha0", "-1"],
    ["demo", "double-integrator", "--alpha0", "nan"],
    ["demo", "double-integrator", "--x0", "1"],
    ["demo", "double-integrator", "--x0", "a", "b"],
    ["demo", "double-integrator", "--beta", "loose"],
    ["demo", "double-integrator", "--max-iter", "-3"],
    ["demo", "double-integrator", "--no-such-flag"],
    ["demo", "no-such-demo"],
    [],
])
def test_bad_arguments_exit_2_with_one_line(args, tmp_path):
    proc = run_cli(*args, "--out", str(tmp_path / "never")) if args[:2] == ["demo", "double-integrator"] else \
        run_cli(*args)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert not (tmp_path / "never").exists()


def test_out_that_is_a_file_is_rejected(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    proc = run_cli("demo", "double-integrator", "--out", str(f))
    assert proc.returncode == 2 and "not a directory" in proc.stderr


EXAMPLES = __import__("pathlib").Path(__file__).resolve().parent.parent / "examples"


def test_plan_and_show_from_the_command_line(tmp_path):
    out, html = tmp_path / "solo.npz", tmp_path / "show.html"
    proc = run_cli("plan", str(EXAMPLES / "solo12_landing.toml"), "--out", str(out), "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert set(report["results"]) == {"hs-ddp", "rh-ddp"}
    for r in report["results"].values():
        assert r["status"] == "converged" and r["falls"] == 0 and r["constraint_violation"] <= 1e-4
    assert report["results"]["rh-ddp"]["worst_cost"] < report["results"]["hs-ddp"]["worst_cost"]
    assert out.is_file()
    before = out.read_bytes()
    again = run_cli("plan", str(EXAMPLES / "solo12_landing.toml"), "--out", str(out))
    assert again.returncode == 2 and "already exists" in again.stderr and len(again.stderr.strip().splitlines()) == 1
    assert out.read_bytes() == before
    shown = run_cli("show", str(out), "--html", str(html))
    assert shown.returncode == 0, shown.stderr
    assert html.read_text().lstrip().lower().startswith("<!doctype html")


@pytest.mark.parametrize("content, words", [
    (None, "does not exist"),
    ("[robot\nname = ", "TOML"),
    ('[robot]\nname = "no_such_robot"\n', "robot"),
])
def test_plan_bad_config_exit_2_nothing_written(tmp_path, content, words):
    cfg = tmp_path / "task.toml"
    if content is not None:
        cfg.write_text(content)
    proc = run_cli("plan", str(cfg), "--out", str(tmp_path / "r.npz"))
    assert proc.returncode == 2 and proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert words.lower() in proc.stderr.lower()
    assert not (tmp_path / "r.npz").exists()
