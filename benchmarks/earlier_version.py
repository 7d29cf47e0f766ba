"""An earlier checkout of rh-ddp timed in the same run as this one (``python -m benchmarks --before DIR``).

The earlier version runs in a child process of the same interpreter with ``PYTHONPATH`` set to its checkout
(``git worktree add /tmp/before a2204ee``), so both versions are timed in one run, on the same load, their solves
interleaved round by round with this version's and Crocoddyl's (:func:`benchmarks.timing.interleaved_medians`).
The child solves the double integrator with the earlier version's own API (the paper's log-sum-exp RH-DDP:
``robust_model="lse"`` where the version has that option, its default before it had it) and times each solve
itself, with its garbage collector off during the solve as the parent's is, so the pipe between the processes
is not timed. Each solve also returns its worst cost and iteration count, so that the runner can check that the
two versions compute the same numbers.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

from .timing import Timed

#: The child: builds the problems with the earlier version, then times one solve per line read ("hs" or "rh").
_WORKER = r"""
import gc, json, sys, time
import rh_ddp
from rh_ddp import double_integrator_problem, solve
horizon, reset_step = int(sys.argv[1]), int(sys.argv[2])
clock = {"wall": time.perf_counter, "cpu": time.process_time}[sys.argv[3]]
try:
    lse = rh_ddp.SolverOptions(robust_model="lse")
except (AttributeError, TypeError):  # a version from before the option: the log-sum-exp was its robust solver
    lse = None
problems = {"hs": double_integrator_problem(robust=False, horizon=horizon, reset_step=reset_step),
            "rh": double_integrator_problem(robust=True, horizon=horizon, reset_step=reset_step)}
print(json.dumps({"rh_ddp": rh_ddp.__file__}), flush=True)
gc.disable()
for line in sys.stdin:
    name = line.strip()
    t = clock()
    r = solve(problems[name]) if lse is None else solve(problems[name], options=lse)
    dt = clock() - t
    gc.collect()
    gc.freeze()  # (benchmarks.timing's "frozen" collection: the next collection goes through the new objects)
    print(json.dumps({"s": dt, "worst_cost": r.worst_cost, "iterations": r.iterations}), flush=True)
"""


def commit_of(checkout: str) -> str | None:
    """The short commit hash of a git checkout (None where git cannot say)."""
    try:
        out = subprocess.run(["git", "-C", checkout, "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


class EarlierVersion:
    """A child process solving the double integrator (horizon, reset step) with the rh-ddp of ``checkout``, timing
    each solve by ``clock`` (a name of :data:`benchmarks.timing.CLOCKS`).

    :meth:`solver` gives a function for :func:`benchmarks.timing.interleaved_medians` that returns a
    :class:`benchmarks.timing.Timed`: the child's own time of one solve and its (worst cost, iterations)."""

    def __init__(self, checkout: str, horizon: int, reset_step: int, clock: str = "wall"):
        if not os.path.isdir(os.path.join(checkout, "rh_ddp")):
            raise ValueError(f"--before {checkout!r} is not a checkout of rh-ddp (no rh_ddp folder in it).")
        self.checkout = os.path.abspath(checkout)
        self.commit = commit_of(self.checkout)
        env = dict(os.environ, PYTHONPATH=self.checkout)
        self.proc = subprocess.Popen([sys.executable, "-c", _WORKER, str(horizon), str(reset_step), clock], env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=self.checkout)
        hello = self._read()
        if not os.path.abspath(hello["rh_ddp"]).startswith(self.checkout + os.sep):
            self.close()
            raise RuntimeError(f"the earlier version's process imported {hello['rh_ddp']}, not the rh_ddp of "
                               f"{self.checkout} (an installed rh-ddp ahead of PYTHONPATH?).")

    def _read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the earlier version's process ({self.checkout}) stopped (exit status "
                               f"{self.proc.poll()}); its error is above.")
        return json.loads(line)

    def solve(self, name: str) -> Timed:
        self.proc.stdin.write(name + "\n")
        self.proc.stdin.flush()
        out = self._read()
        return Timed(out["s"], (out["worst_cost"], out["iterations"]))

    def solver(self, name: str):
        return lambda: self.solve(name)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.close()
            self.proc.wait(timeout=60)

    def __enter__(self) -> "EarlierVersion":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
