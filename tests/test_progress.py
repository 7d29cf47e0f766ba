"""rh_ddp.progress: on a terminal the long work shows its phases and ends each with one line; on anything else, with
--json, --quiet or --verbose it writes nothing of its own, and stdout stays the report."""

from __future__ import annotations

import io
import json

import pytest

from rh_ddp import cli, progress
from rh_ddp.solver import IterationInfo

from test_cli import TINY_PLAN


class FakeTerminal(io.StringIO):
    """A stream that says it is a terminal."""

    def isatty(self):
        return True


def _info(iteration, worst_cost, alpha=10.0):
    return IterationInfo(iteration, worst_cost, 0, alpha, 0.0, -1.0, 0.5, 1.0, 1e-6, True)


def _final_lines(text: str) -> list[str]:
    """What stays on the terminal: each line's last redraw (after its last carriage return), blank ones left out."""
    return [line.rsplit("\r", 1)[-1] for line in text.split("\n") if line.rsplit("\r", 1)[-1].strip()]


def test_a_solver_phase_shows_its_iterations_worst_cost_and_alpha_then_one_final_line():
    stream = FakeTerminal()
    display = progress.for_command(stream)
    assert isinstance(display, progress.ProgressDisplay)
    with progress.showing(display):
        with progress.phase("RH-DDP", cap=50, alpha=True) as shown:
            for it, cost in enumerate((9.0, 7.5, 7.25)):
                shown(_info(it, cost, alpha=10.0 ** it))
        with progress.phase("per-vertex bound", total=4, unit="vertices") as shown:
            for cost in (3.0, 5.0, 4.0, 1.0):
                shown.advance(worst_cost=cost)
    text = stream.getvalue()
    assert "RH-DDP: " in text and "/50 iterations" in text and "to the cap" in text  # the live line
    assert _final_lines(text) == [f"RH-DDP: 3/50 iterations, worst cost 7.25, α 100, {_seconds(text, 0)}",
                                  f"per-vertex bound: 4/4 vertices, worst cost 5, {_seconds(text, 1)}"]


def _seconds(text: str, i: int) -> str:
    return _final_lines(text)[i].rsplit(", ", 1)[-1]


def test_alpha_only_where_asked_and_an_interrupted_phase_leaves_no_final_line():
    stream = FakeTerminal()
    with progress.showing(progress.for_command(stream)):
        with progress.phase("HS-DDP", cap=10) as shown:
            shown(_info(0, 2.0))
        with pytest.raises(KeyboardInterrupt):
            with progress.phase("grid evaluation"):
                raise KeyboardInterrupt
    lines = _final_lines(stream.getvalue())
    assert len(lines) == 1 and lines[0].startswith("HS-DDP: 1/10 iterations, worst cost 2, ") and "α" not in lines[0]


@pytest.mark.parametrize("stream, flags", [
    (io.StringIO(), {}),                     # not a terminal
    (FakeTerminal(), {"json": True}),
    (FakeTerminal(), {"quiet": True}),
    (FakeTerminal(), {"verbose": True}),      # the iteration log instead
])
def test_no_display_off_a_terminal_or_when_asked(stream, flags):
    assert progress.for_command(stream, **flags) is None
    with progress.showing(progress.for_command(stream, **flags)):
        with progress.phase("HS-DDP", cap=3) as shown:
            shown(_info(0, 1.0))
            shown.advance()
    assert stream.getvalue() == ""


@pytest.fixture
def tiny(tmp_path):
    config = tmp_path / "tiny.toml"
    config.write_text(TINY_PLAN)
    return config


def test_rh_ddp_plan_on_a_terminal_shows_every_phase(tiny, tmp_path, monkeypatch, capsys):
    terminal = FakeTerminal()
    monkeypatch.setattr("sys.stderr", terminal)
    assert cli.main(["plan", str(tiny), "--out", str(tmp_path / "r.npz")]) == 0
    lines = _final_lines(terminal.getvalue())
    # the contact forces are held by default: HS-DDP first plans without them (rh_ddp.plan.solve_config)
    # and each plan is verified with its contact-consistent gains and its solver's own ([solver] feedback = "auto")
    assert [line.split(":")[0] for line in lines] == ["HS-DDP without the contact-force limits", "HS-DDP", "RH-DDP",
                                                      "hs-ddp verification over D",
                                                      "hs-ddp verification over D (the solver's own gains)",
                                                      "rh-ddp verification over D",
                                                      "rh-ddp verification over D (the solver's own gains)",
                                                      # RH-DDP's nominal tie-break (rh_ddp.plan.tie_break_round)
                                                      "RH-DDP, nominal tie-break",
                                                      "rh-ddp, nominal tie-break verification over D",
                                                      "rh-ddp, nominal tie-break verification over D (the solver's own "
                                                      "gains)",
                                                      "grid evaluation", "per-vertex bound", "figure"]
    assert "/3 iterations, worst cost " in lines[0] and lines[1].startswith("HS-DDP: ")
    assert lines[-2].startswith("per-vertex bound: 4/4 vertices, worst cost ") and lines[-1].startswith("figure: ")
    assert "result: " in capsys.readouterr().out


@pytest.mark.parametrize("flag", ["--json", "--quiet"])
def test_rh_ddp_plan_with_json_or_quiet_shows_nothing(flag, tiny, tmp_path, monkeypatch, capsys):
    terminal = FakeTerminal()
    monkeypatch.setattr("sys.stderr", terminal)
    assert cli.main(["plan", str(tiny), "--out", str(tmp_path / "r.npz"), flag]) == 0
    assert terminal.getvalue() == ""
    out = capsys.readouterr().out
    if flag == "--json":
        assert json.loads(out)["out"] == str(tmp_path / "r.npz")  # exactly one object (loads refuses more)


def test_rh_ddp_batch_on_a_terminal_shows_its_tasks_not_theirs(tiny, tmp_path, monkeypatch, capsys):
    terminal = FakeTerminal()
    monkeypatch.setattr("sys.stderr", terminal)
    assert cli.main(["batch", str(tiny), "--sweep", "disturbance.scale=0.5,1", "--out", str(tmp_path / "b"),
                     "--workers", "1"]) == 0
    lines = _final_lines(terminal.getvalue())
    assert len(lines) == 1 and lines[0].startswith("batch: 2/2 tasks, tiny__disturbance.scale=1: planned"), lines
    assert "2 tasks on serial: 2 planned" in capsys.readouterr().out
