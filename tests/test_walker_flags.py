"""Each flag of ``rh-ddp demo walker`` reaches the solves it names (issue 19: no test ran a valid --scenario swing,
--beta-scale or --meshcat). The solver is replaced by a recorder that stops the demo after the robust solve's
options are known, so these tests see the plumbing, in milliseconds, not the minute-long swing solve; the swing's
numbers themselves are tests/test_walker_swing.py's."""

import pytest

from rh_ddp import cli
from rh_ddp.demos import walker_demo
from rh_ddp.errors import RhDdpError


class _Stop(RhDdpError):
    """Raised by the recorder once both solves' options are recorded (the CLI reports it and exits 2)."""


@pytest.fixture
def recorded(monkeypatch):
    calls = []

    def fake_solve(problem, warm_start=None, options=None, callback=None, **kwargs):
        calls.append({"problem": problem, "warm_start": warm_start, "options": options, "callback": callback})
        if len(calls) == 2:  # HS-DDP, then RH-DDP: enough to see every flag
            raise _Stop("recorded")
        from rh_ddp import solve
        from rh_ddp import SolverOptions
        return solve(problem, warm_start=warm_start, options=SolverOptions(max_iter=0))

    monkeypatch.setattr(walker_demo, "solve", fake_solve)
    return calls


@pytest.mark.parametrize("args, scenario, adaptive, max_iter", [
    ([], "paper", False, 200),
    (["--scenario", "swing"], "swing", True, 200),
    (["--scenario", "swing", "--beta-scale", "fixed"], "swing", False, 200),
    (["--beta-scale", "adaptive", "--max-iter", "7"], "paper", True, 7),
])
def test_walker_flags_reach_the_solves(recorded, tmp_path, args, scenario, adaptive, max_iter, capsys):
    assert cli.main(["demo", "walker", "--out", str(tmp_path / "o"), *args]) == 2
    assert "recorded" in capsys.readouterr().err
    hs, rh = recorded
    assert hs["options"].max_iter == rh["options"].max_iter == max_iter
    assert rh["options"].adaptive_beta is adaptive and hs["options"].adaptive_beta is False
    # the scenario: paper starts one step before the impact (m = 1), swing in mid-swing (m = 150, constrained)
    m = rh["problem"].reset_steps[0]
    assert (m, bool(rh["problem"].constraints)) == ((1, False) if scenario == "paper" else (150, True))
    assert hs["problem"].disturbance_set.is_nominal and not rh["problem"].disturbance_set.is_nominal
    # swing warm-starts RH-DDP from HS-DDP's whole result (its policy), paper from its controls
    assert hasattr(rh["warm_start"], "policy") is (scenario == "swing")


def test_verbose_gives_both_solves_a_log(recorded, tmp_path, capsys):
    cli.main(["demo", "walker", "--out", str(tmp_path / "o"), "--verbose"])
    assert all(call["callback"] is not None for call in recorded)


def test_meshcat_serves_the_animation_after_the_report(monkeypatch, tmp_path, capsys):
    """--meshcat: the report is printed first, then the animation of both policies is served (until Ctrl-C)."""
    served = []
    monkeypatch.setattr(walker_demo, "run", lambda **kw: {"_animation": ("vis", kw), "problem": {}, "results": {}})
    monkeypatch.setattr(walker_demo, "format_report", lambda report: "the report")
    from rh_ddp.viz import meshcat as viz

    monkeypatch.setattr(viz, "serve", lambda vis: served.append((vis, capsys.readouterr().out)))
    assert cli.main(["demo", "walker", "--meshcat", "--out", str(tmp_path / "o")]) == 0
    (vis, printed_before), = served
    assert vis[0] == "vis" and vis[1]["keep_animation"] is True and "the report" in printed_before
