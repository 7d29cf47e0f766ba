"""The rh-ddp command: the JSON contract of docs/cli.md and exit status 2 on bad input, through a real subprocess; and
every file it writes (rh_ddp.outputs): checked before the solve, published whole or not at all, one overwrite rule,
termination signals, closed pipes and full devices."""

import errno
import importlib.resources
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from rh_ddp import cli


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


@pytest.mark.slow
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


@pytest.mark.slow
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


EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.mark.slow
def test_plan_and_show_from_the_command_line(tmp_path):
    """Slow (marked slow, run in CI): a whole Solo12 landing planned by the installed command in a subprocess (a
    fresh interpreter, cold imports), then shown: what a user runs."""
    out, html = tmp_path / "solo.npz", tmp_path / "show.html"
    proc = run_cli("plan", str(EXAMPLES / "solo12_landing.toml"), "--out", str(out), "--json")
    report = json.loads(proc.stdout)  # written whether converged or not; exit 3 when not
    assert proc.returncode == (0 if report["converged"] else 3), proc.stderr
    assert set(report["results"]) == {"hs-ddp", "rh-ddp"}
    for r in report["results"].values():
        assert r["falls"] == 0 and r["constraint_violation"] <= 1e-4  # converged only where every limit held
        assert r["verified"] or "limits-violated" in r["status"] or "falls" in r["status"]
        assert r["status"] != "converged" or r["verified"]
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


# -- every file the tool writes (rh_ddp.outputs): checked first, published whole, one overwrite rule ----------------
WALKER_URDF = importlib.resources.files("rh_ddp.urdf") / "two_link_walker.urdf"


def planar_walker_config(horizon: int, extra: str = "") -> str:
    """The paper walker's URDF as an ordinary planar config (no builtin module): ``horizon`` steps, the impact at
    step 1, then ``extra`` TOML sections."""
    return f"""
[robot]
urdf = "{WALKER_URDF}"
floating_base = false
[contacts]
before = ["stance_foot"]
after = ["swing_foot"]
impact = ["swing_foot"]
type = "planar_xz"
[disturbance]
coordinates = [[0], [3]]
kinds = "scale"
nominal = 0.8
lower = [-0.2, -0.2]
upper = [0.2, 0.2]
[timing]
dt = 0.003
horizon = {horizon}
reset_step = 1
[initial_state]
x0 = [0.5795, 0.9833, 0.1832, 0.3687, 0.8365, -0.1556, 0.8508, 0.7784]
[costs]
control_weights = 1e-3
terminal_weights = [0.0, 100.0, 10.0, 10.0, 100.0, 10.0, 10.0, 10.0]
reference_configuration = [0.6, 1.0, 0.0, 0.0]
""" + extra


TINY_PLAN = planar_walker_config(10, """[evaluation]
grid = 2
[solver]
max_iter = 3
""")


@pytest.fixture
def tiny_plan(tmp_path):
    """A planar config that plans in about a second (n = 10, a 2 x 2 grid, 3 iterations)."""
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY_PLAN)
    return cfg


def _no_solve(*args, **kwargs):
    raise AssertionError("the solver ran although an output cannot be written")


def _one_error_line(capsys, *words):
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rh-ddp: error: ") and "Traceback" not in err, err
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*") if p.name.endswith(".tmp"))


def test_plan_checks_out_and_html_before_solving(tmp_path, tiny_plan, monkeypatch, capsys):
    monkeypatch.setattr("rh_ddp.plan.solve_config", _no_solve)
    (tmp_path / "plain").write_text("x")
    (tmp_path / "taken.html").write_text("keep me")
    cases = [
        (["--out", str(tmp_path / "plain" / "r.npz")], "plain is not a directory"),
        (["--out", "/proc/r.npz"], "not writable"),
        (["--out", str(tmp_path / "r.npz"), "--html", str(tmp_path / "plain" / "v.html")], "HTML file"),
        (["--out", str(tmp_path / "r.npz"), "--html", "/proc/v.html"], "not writable"),
        (["--out", str(tmp_path / "r.npz"), "--html", str(tmp_path / "taken.html")], "already exists"),
    ]
    before = sorted(os.listdir(tmp_path))
    for args, words in cases:
        assert cli.main(["plan", str(tiny_plan), *args]) == 2
        _one_error_line(capsys, words)
    assert sorted(os.listdir(tmp_path)) == before and (tmp_path / "taken.html").read_text() == "keep me"


def test_demo_outputs_are_checked_before_solving(tmp_path, monkeypatch, capsys):
    from rh_ddp.demos import walker_demo as walker

    monkeypatch.setattr(walker, "solve_walker", _no_solve)
    monkeypatch.setattr("rh_ddp.demos.double_integrator_demo.solve", _no_solve)
    (tmp_path / "plain").write_text("x")
    (tmp_path / "taken.html").write_text("keep me")
    cases = [
        (["demo", "walker", "--out", str(tmp_path / "figs"), "--html", str(tmp_path / "taken.html")], "already exists"),
        (["demo", "walker", "--out", str(tmp_path / "figs"), "--html", "/proc/w.html"], "not writable"),
        (["demo", "walker", "--out", str(tmp_path / "plain" / "figs")], "plain is not a directory"),
        (["demo", "double-integrator", "--out", "/proc/figs"], "not writable"),
        (["demo", "double-integrator", "--out", str(tmp_path / "plain")], "not a directory"),
    ]
    for args, words in cases:
        assert cli.main(args) == 2
        _one_error_line(capsys, words)
    assert sorted(os.listdir(tmp_path)) == ["plain", "taken.html"]


def test_when_the_html_cannot_be_written_the_result_file_is_not_left(tmp_path, tiny_plan, monkeypatch, capsys):
    from rh_ddp.outputs import StagedOutputs

    add = StagedOutputs.add

    def html_on_a_full_disk(self, path, write, **kwargs):
        if kwargs.get("what") == "HTML file":
            def write(handle):
                handle.write(b"<!DOCTYPE html> half a page")
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return add(self, path, write, **kwargs)

    monkeypatch.setattr(StagedOutputs, "add", html_on_a_full_disk)
    out, html = tmp_path / "r.npz", tmp_path / "v.html"
    assert cli.main(["plan", str(tiny_plan), "--out", str(out), "--html", str(html)]) == 2
    _one_error_line(capsys, "could not write the HTML file", "No space left on device")
    assert sorted(os.listdir(tmp_path)) == ["tiny.toml"]  # neither file, no temporary file


def test_a_full_disk_while_drawing_a_figure_leaves_no_partial_png(tmp_path, monkeypatch, capsys):
    import matplotlib.figure

    figs = tmp_path / "figs"
    figs.mkdir()
    (figs / "fig1_cost_over_d.png").write_bytes(b"last run's figure")
    save = matplotlib.figure.Figure.savefig
    calls = []

    def second_figure_on_a_full_disk(self, handle, **kwargs):
        calls.append(handle)
        if len(calls) == 2:  # fig1 is staged; the disk fills up while fig2 is written
            handle.write(b"\x89PNG half")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return save(self, handle, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", second_figure_on_a_full_disk)
    assert cli.main(["demo", "double-integrator", "--max-iter", "3", "--out", str(figs)]) == 2
    _one_error_line(capsys, "fig2_phase.png", "No space left on device")
    assert sorted(os.listdir(figs)) == ["fig1_cost_over_d.png"]  # no partial PNG, no temporary file ...
    assert (figs / "fig1_cost_over_d.png").read_bytes() == b"last run's figure"  # ... and nothing half-updated


def test_show_keeps_an_existing_html_and_link_without_force(tmp_path, capsys):
    html = tmp_path / "view.html"
    html.write_text("keep me")
    assert cli.main(["show", str(tmp_path / "missing.npz"), "--html", str(html)]) == 2
    _one_error_line(capsys, "view.html already exists; pass --force")
    assert html.read_text() == "keep me"
    # with --force the HTML file is acceptable, and the next problem (the missing result) is reported
    assert cli.main(["show", str(tmp_path / "missing.npz"), "--html", str(html), "--force"]) == 2
    assert "missing.npz" in _one_error_line(capsys) and html.read_text() == "keep me"
    link = tmp_path / "link.html"
    link.symlink_to(tmp_path / "nowhere.html")
    assert cli.main(["show", str(tmp_path / "missing.npz"), "--html", str(link)]) == 2
    _one_error_line(capsys, "already exists")
    assert link.is_symlink() and not (tmp_path / "nowhere.html").exists()


def test_plan_refuses_a_dangling_symlink_and_replaces_the_link_with_force(tmp_path, tiny_plan, capsys):
    out = tmp_path / "r.npz"
    out.symlink_to(tmp_path / "elsewhere.npz")
    assert cli.main(["plan", str(tiny_plan), "--out", str(out)]) == 2
    _one_error_line(capsys, "already exists")
    assert cli.main(["plan", str(tiny_plan), "--out", str(out), "--force", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["out"] == str(out)
    assert out.is_file() and not out.is_symlink() and not (tmp_path / "elsewhere.npz").exists()


def test_a_failed_solve_still_prints_its_json_and_skips_the_figures(tmp_path):
    figs = tmp_path / "figs"
    proc = run_cli("demo", "double-integrator", "--json", "--x0", "1e308", "0", "--out", str(figs))
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)  # valid JSON: no NaN, no Infinity
    assert {r["status"] for r in report["results"].values()} == {"failed"}
    assert all(r["message"] for r in report["results"].values())
    assert set(report["figures"]) | set(report["figures_skipped"]) == {"cost_over_d", "phase"}
    assert report["figures_skipped"] and "Traceback" not in proc.stderr
    for name in report["figures_skipped"]:
        assert f"{name} not drawn" in proc.stderr
    assert not figs.exists() or all(p.read_bytes()[:4] == b"\x89PNG" for p in figs.iterdir())


@pytest.mark.slow
def test_a_closed_stdout_pipe_ends_quietly(tmp_path):
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before anything is written: every write gets EPIPE
    try:
        proc = subprocess.run([sys.executable, "-P", "-m", "rh_ddp.cli", "demo", "double-integrator", "--json",
                               "--max-iter", "3", "--out", str(tmp_path / "figs")], stdout=write_end,
                              stderr=subprocess.PIPE, text=True, cwd=tempfile.gettempdir(), timeout=600)
    finally:
        os.close(write_end)
    assert proc.returncode == cli.EXIT_BROKEN_PIPE and proc.stderr == ""


@pytest.mark.slow
def test_stdout_on_a_full_device_is_one_line_and_exit_2(tmp_path):
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full here")
    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-P", "-m", "rh_ddp.cli", "demo", "double-integrator", "--json",
                               "--max-iter", "3", "--out", str(tmp_path / "figs")], stdout=full,
                              stderr=subprocess.PIPE, text=True, cwd=tempfile.gettempdir(), timeout=600)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "No space left on device" in lines[0] and "Traceback" not in proc.stderr


SLOW_WRITER = """
import signal, sys, time
from pathlib import Path
import matplotlib.figure

for s in (signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT):  # whatever the test runner ignores
    signal.signal(s, signal.SIG_DFL)
signal.signal(signal.SIGINT, signal.default_int_handler)
marker = Path(sys.argv[1])

def slow_savefig(self, handle, **kwargs):  # half a PNG in the temporary file, then wait for the signal
    handle.write(b"\\x89PNG half")
    handle.flush()
    marker.write_text("writing")
    while True:
        time.sleep(0.01)

matplotlib.figure.Figure.savefig = slow_savefig
from rh_ddp.cli import main
sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT],
                         ids=lambda s: signal.Signals(s).name)
def test_a_termination_signal_while_writing_removes_the_temporary_files(tmp_path, signum):
    driver, marker, figs = tmp_path / "driver.py", tmp_path / "writing", tmp_path / "figs"
    driver.write_text(SLOW_WRITER)
    proc = subprocess.Popen([sys.executable, "-P", str(driver), str(marker), "demo", "double-integrator",
                             "--max-iter", "3", "--out", str(figs)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tempfile.gettempdir())
    try:
        for _ in range(6000):  # synchronised on the marker the writer leaves, not on a guessed delay
            if marker.exists() or proc.poll() is not None:
                break
            time.sleep(0.01)
        assert marker.exists(), proc.communicate()[1]
        assert _leftovers(figs)  # the temporary PNG is there now ...
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    name = signal.Signals(signum).name
    assert proc.returncode == 128 + signum, err
    assert err.strip().splitlines() == [f"rh-ddp: interrupted ({name})"] and out == ""
    assert not figs.exists()  # ... and gone, with the folder the run created


def test_a_config_error_is_reported_without_numbas_start_up(tmp_path):
    """Checking a config is done before any solve, and without importing numba (its start-up, some 0.5 s a process,
    is paid only by a process that solves): a typo in a key is one line, exit status 2, numba never loaded."""
    config = tmp_path / "typo.toml"
    config.write_text((EXAMPLES / "solo12_landing.toml").read_text().replace("\nhorizon", "\nhorizn", 1))
    probe = ("import sys\nfrom rh_ddp import cli\ncode = cli.main(['plan', sys.argv[1], '--out', sys.argv[2]])\n"
             "print('numba' in sys.modules, code)")
    proc = subprocess.run([sys.executable, "-P", "-c", probe, str(config), str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=120)
    assert proc.stdout.split() == ["False", "2"], proc.stdout + proc.stderr
    assert "unknown key 'horizn' in [timing]" in proc.stderr and not (tmp_path / "out").exists()


def test_the_command_line_says_its_own_warnings_in_one_line_and_no_librarys_deprecation(monkeypatch, capsys):
    """A warning of the package (a retired or ignored option) is one line on stderr; a library's
    DeprecationWarning (meshcat's import of zmq's ioloop, say) is not the user's business and is not shown, whether
    or not the interpreter's filters would show it (pytest's do)."""
    import warnings

    from rh_ddp import IgnoredOptionWarning

    def run(argv):
        warnings.warn("zmq.eventloop.ioloop is deprecated", DeprecationWarning)
        warnings.warn("pending", PendingDeprecationWarning)
        warnings.warn("tuned.toml: [solver.rh] alpha0: not read", IgnoredOptionWarning)
        return 0

    monkeypatch.setattr(cli, "_run", run)
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        assert cli.main(["plan"]) == 0
    assert capsys.readouterr().err.splitlines() == ["rh-ddp: warning: tuned.toml: [solver.rh] alpha0: not read"]


def test_a_check_meant_for_the_input_tripping_inside_the_solve_is_an_internal_error(tmp_path, tiny_plan, monkeypatch,
                                                                                   capsys):
    """A ShapeError raised by the solve of a config already checked is rh-ddp's bug: exit 70 (not 2, which says the
    input is bad), one line that says so and names the check's own sentence, no traceback, nothing written."""
    from rh_ddp.errors import ShapeError

    def tripped(*args, **kwargs):
        raise ShapeError("x contains NaN or Inf.")

    monkeypatch.setattr("rh_ddp.plan.solve_config", tripped)
    out = tmp_path / "out" / "r.npz"
    out.parent.mkdir()
    assert cli.main(["plan", str(tiny_plan), "--out", str(out)]) == cli.EXIT_INTERNAL == 70
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("rh-ddp: internal error: ") and "x contains NaN or Inf." in lines[0], lines[0]
    assert "a bug in rh-ddp, not in the input" in lines[0], lines[0]
    assert list(out.parent.iterdir()) == []


def test_computed_names_an_input_check_tripped_inside_it_and_passes_other_errors():
    from rh_ddp.errors import InternalError, ShapeError, computed

    with pytest.raises(InternalError) as caught:
        with computed("the work"):
            raise ShapeError("bad")
    assert isinstance(caught.value.__cause__, ShapeError) and str(caught.value).startswith("the work stopped")
    with pytest.raises(KeyError):  # an error outside the input checks passes unchanged
        with computed("the work"):
            raise KeyError("k")
