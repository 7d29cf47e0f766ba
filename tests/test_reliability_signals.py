"""A termination signal ends the CLI with its one line and 128 + signum wherever it lands: never inside numba's
compiler (a SIGTERM raised there ended in a segmentation fault), with the numba cache cold or warm."""

import os
import signal
import subprocess
import sys
import time
import traceback
from pathlib import Path

import numba
import pytest
from numba.core import event

from rh_ddp import cli

UNSAFE_PACKAGES = ("numba", "llvmlite")  # code an exception must not cut in the middle

ROOT = Path(__file__).resolve().parents[1]
WALKER = ROOT / "examples" / "two_link_walker.toml"


class _SignalOnCompile(event.Listener):
    """Sends this process SIGTERM as numba starts compiling: the handler then runs inside the compiler."""

    def on_start(self, ev):
        os.kill(os.getpid(), signal.SIGTERM)

    def on_end(self, ev):
        pass


def _fresh_function():
    def polynomial(x):
        total = 0.0
        for k in range(10):
            total += x ** k / (k + 1.0)
        return total

    return numba.njit(polynomial)


def _frames_of(exc):
    return [f.f_globals.get("__name__", "") for f, _ in traceback.walk_tb(exc.__traceback__)]


def test_a_signal_during_a_compilation_is_raised_after_it():
    function = _fresh_function()
    with pytest.raises(cli.Terminated) as caught:
        with cli._signals_raise():
            with event.install_listener("numba:compile", _SignalOnCompile()):
                function(2.0)
            time.sleep(5)  # (the deferred exception lands here at the latest)
    assert caught.value.signum == signal.SIGTERM
    inside = [name for name in _frames_of(caught.value) if name.partition(".")[0] in UNSAFE_PACKAGES]
    assert inside == [], f"raised inside {inside}"
    assert function.signatures, "the compilation was cut"
    assert function(2.0) == pytest.approx(sum(2.0 ** k / (k + 1.0) for k in range(10)))
    assert signal.getsignal(signal.SIGALRM) is signal.SIG_DFL  # the timer's handler given back, the timer stopped
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)


def _plan_terminated_at(seconds: float, tmp_path: Path, cache: Path | None) -> subprocess.CompletedProcess:
    env = dict(os.environ)  # the installed package, as the tests run it (-P: not the source tree)
    if cache is not None:
        env["NUMBA_CACHE_DIR"] = str(cache)
    out = tmp_path / f"at_{seconds}.npz"
    process = subprocess.Popen([sys.executable, "-P", "-m", "rh_ddp.cli", "plan", str(WALKER), "--out", str(out)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=tmp_path)
    time.sleep(seconds)
    process.send_signal(signal.SIGTERM)
    stdout, stderr = process.communicate(timeout=60)
    return subprocess.CompletedProcess(process.args, process.returncode, stdout.decode(), stderr.decode())


@pytest.mark.parametrize("cold, instants", [(True, (2.0,)), (False, (1.0, 3.0))],
                         ids=["cold-cache", "warm-cache"])
@pytest.mark.slow
def test_sigterm_at_several_instants_of_a_plan(tmp_path, cold, instants):
    """Slow (marked slow, run in CI): a plan in a subprocess, terminated at several instants, one of them with a cold
    numba cache (compiling is what a cold start does)."""
    for seconds in instants:
        cache = tmp_path / f"numba_cache_{seconds}" if cold else None
        result = _plan_terminated_at(seconds, tmp_path, cache)
        assert result.returncode == 128 + signal.SIGTERM, (seconds, result.returncode, result.stderr[-2000:])
        assert result.stderr.strip().splitlines()[-1] == "rh-ddp: interrupted (SIGTERM)", result.stderr[-2000:]
        assert "Traceback" not in result.stderr
    leftovers = [p.name for p in tmp_path.iterdir() if not p.name.startswith("numba_cache")]
    assert leftovers == [], leftovers


def test_a_signal_in_unsafe_code_looks_again_a_moment_later_and_then_raises():
    """In numba's or llvmlite's code the handler only arms a one-shot SIGALRM a moment later (at most 50 ms) and
    raises nothing; once the stack is the package's, the next look raises and gives SIGALRM back."""
    import signal
    from types import SimpleNamespace

    from rh_ddp.safe_signals import DeferredRaise

    inside = SimpleNamespace(f_globals={"__name__": "numba.core.compiler"}, f_back=None)
    outside = SimpleNamespace(f_globals={"__name__": "rh_ddp.solver"}, f_back=None)
    previous = signal.getsignal(signal.SIGALRM)
    handler = DeferredRaise(lambda signum: KeyboardInterrupt(signum))
    try:
        handler(signal.SIGTERM, inside)
        delay, interval = signal.getitimer(signal.ITIMER_REAL)
        assert 0.0 < delay <= 0.05 and interval == 0.0
        assert signal.getsignal(signal.SIGALRM) == handler._retry
        signal.setitimer(signal.ITIMER_REAL, 0)
        with pytest.raises(KeyboardInterrupt):
            handler._retry(signal.SIGALRM, outside)
        assert signal.getsignal(signal.SIGALRM) == previous and signal.getitimer(signal.ITIMER_REAL)[0] == 0.0
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
