"""First-call cost for a user: fresh processes with an empty and then a warm numba cache.

``python -m benchmarks.compile_time`` prints two tables:

1. *The double integrator* (:func:`measure`, also a part of ``python -m benchmarks``): ``python -c ...`` with
   ``NUMBA_CACHE_DIR`` pointing at a fresh temporary directory (empty cache: everything compiles) and then again at
   the same directory (warm cache: compiled code loads from disk). Reported per process: ``import rh_ddp``, the
   first HS-DDP solve, the second (already compiled) one, and the same for the paper's RH-DDP
   (``robust_model="lse"``) right after (which adds the β-search kernels); first − second is the one-time cost.
2. *The first runs of whole commands* (:func:`first_runs`): the README's Quickstart command ``rh-ddp demo walker``
   and the first plan on a robot (``rh-ddp plan examples/solo12_landing.toml``), each run as a fresh process
   (``python -m rh_ddp.cli ...``) first with an empty numba cache, then ``warm_runs`` times with the cache the
   first run filled; the wall time of each process, and first / second.
3. *A fresh install* (:func:`install_runs`): ``pip install`` of the checkout into a new virtual environment, as
   the README's Quickstart and ``.ci/run`` do (the build compiles the Quickstart's kernels into the installed
   package's cache, :mod:`rh_ddp.precompile`), timed; then ``rh-ddp demo walker`` twice from that environment,
   each a fresh process with no ``NUMBA_CACHE_DIR`` and a new, at first empty, matplotlib configuration folder
   (a new user has no font cache either), and first / second (issue 33 asks for at most 2). pip's own cache of
   downloaded wheels is the machine's, so the install time is a rebuilt one, not a first download's.

Every process runs in a temporary working directory (the commands' outputs go there) with the checkout first on
``PYTHONPATH``, so that it times this tree's code. The second Quickstart command (the test suite) is not timed:
its first run compiles the same kernels, and its length is the suite's.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

_SCRIPT = r"""
import json, time
t0 = time.perf_counter()
import rh_ddp
t_import = time.perf_counter() - t0
out = {"import_s": t_import}
lse = rh_ddp.SolverOptions(robust_model="lse")  # the paper's RH-DDP: its β-search kernels
for name, robust in (("hs", False), ("rh", True)):
    problem = rh_ddp.double_integrator_problem(robust=robust)
    for run in ("first", "second"):
        t = time.perf_counter()
        rh_ddp.solve(problem, options=lse)
        out[f"{name}_{run}_s"] = time.perf_counter() - t
print(json.dumps(out))
"""

#: The commands whose first run :func:`first_runs` times: (name, arguments of ``python -m rh_ddp.cli``), paths
#: relative to the checkout.
COMMANDS = (
    ("rh-ddp demo walker (Quickstart)", ["demo", "walker", "--quiet"]),
    ("rh-ddp plan examples/solo12_landing.toml", ["plan", "{repo}/examples/solo12_landing.toml", "--out",
                                                  "landing.npz", "--quiet", "--force"]),
)


def _env(cache_dir: str, repo: str) -> dict:
    path = os.environ.get("PYTHONPATH")
    return dict(os.environ, NUMBA_CACHE_DIR=cache_dir, PYTHONPATH=repo if not path else f"{repo}{os.pathsep}{path}")


def _run(cache_dir: str, cwd: str) -> dict:
    proc = subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True,
                          env=_env(cache_dir, cwd), cwd=cwd, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def measure(cwd: str, warm_runs: int = 3) -> dict:
    """{"cold": {...}, "warm": {...}} with the per-process timings (warm: the median over ``warm_runs``)."""
    with tempfile.TemporaryDirectory(prefix="rh-ddp-numba-cache-") as cache:
        cold = _run(cache, cwd)
        warm_samples = [_run(cache, cwd) for _ in range(warm_runs)]
    warm = {k: sorted(s[k] for s in warm_samples)[len(warm_samples) // 2] for k in warm_samples[0]}
    for d in (cold, warm):
        d["hs_one_time_s"] = d["hs_first_s"] - d["hs_second_s"]
        d["rh_one_time_s"] = d["rh_first_s"] - d["rh_second_s"]
    return {"cold": cold, "warm": warm, "warm_runs": warm_runs}


#: The exit statuses of a command that ran to its end: 0, and 3 (rh_ddp.cli.EXIT_NOT_CONVERGED: a plan whose status
#: is not converged, reported and written as any other).
_COMPLETED = (0, 3)


def _timed_command(args: list[str], cache_dir: str, repo: str, workdir: str) -> float:
    """Wall time of one fresh ``python -m rh_ddp.cli *args`` process; raises with its stderr if it fails."""
    argv = [sys.executable, "-m", "rh_ddp.cli", *[a.format(repo=repo) for a in args]]
    t = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True, env=_env(cache_dir, repo), cwd=workdir)
    dt = time.perf_counter() - t
    if proc.returncode not in _COMPLETED:
        raise RuntimeError(f"{' '.join(argv)} exited with {proc.returncode}: {proc.stderr.strip()[-2000:]}")
    return dt


def first_runs(repo: str = REPO, warm_runs: int = 2, commands=COMMANDS) -> list[dict]:
    """Each command's first run with an empty numba cache and its next ``warm_runs`` with the cache it filled
    (fresh processes, a fresh cache directory per command): {"command", "first_s", "warm_s" (list),
    "second_s" (the median warm run), "ratio"}."""
    rows = []
    for name, args in commands:
        with tempfile.TemporaryDirectory(prefix="rh-ddp-numba-cache-") as cache, \
                tempfile.TemporaryDirectory(prefix="rh-ddp-first-run-") as workdir:
            first = _timed_command(args, cache, repo, workdir)
            warm = [_timed_command(args, cache, repo, workdir) for _ in range(warm_runs)]
        second = statistics.median(warm)
        rows.append({"command": name, "first_s": first, "warm_s": warm, "second_s": second, "ratio": first / second})
        print(f"{name}: first {first:.1f} s, then {', '.join(f'{w:.1f}' for w in warm)} s", file=sys.stderr)
    return rows


def _install_env(workdir: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "PYTHONPATH", "VIRTUAL_ENV")}
    env["MPLCONFIGDIR"] = os.path.join(workdir, "matplotlib")
    return env


#: setup.py's line on the kernels it compiled ahead (rh_ddp.precompile's summary)
_PRECOMPILE_SUMMARY = re.compile(r"rh-ddp: (\d+ of \d+ kernels compiled or loaded in [\d.]+ s)")


def install_runs(repo: str = REPO, runs: int = 2) -> dict:
    """``pip install repo`` into a fresh virtual environment, then ``runs`` fresh ``rh-ddp demo walker`` processes
    from it: {"install_s", "runs_s" (list), "ratio" (first / second), "cached_files" (the installed package's
    kernel cache)}."""
    with tempfile.TemporaryDirectory(prefix="rh-ddp-install-") as root:
        venv, workdir = os.path.join(root, "venv"), os.path.join(root, "work")
        os.makedirs(workdir)
        env = _install_env(workdir)
        subprocess.run([sys.executable, "-m", "venv", venv], check=True, env=env)
        python = os.path.join(venv, "bin", "python")
        t = time.perf_counter()
        # -v: pip then shows the build's own lines, setup.py's summary of the kernels it compiled among them
        proc = subprocess.run([python, "-m", "pip", "install", "-v", "--disable-pip-version-check", repo],
                              capture_output=True, text=True, env=env, cwd=workdir)
        install = time.perf_counter() - t
        if proc.returncode != 0:
            raise RuntimeError(f"pip install {repo} exited with {proc.returncode}: {proc.stderr.strip()[-2000:]}")
        precompiled = _PRECOMPILE_SUMMARY.search(proc.stdout + proc.stderr)
        located = subprocess.run([python, "-c", "import os, rh_ddp.kernel_cache as c; d = os.path.join("
                                  "c.PACKAGE_DIR, c.CACHE_FOLDER); print(len(os.listdir(d)) if os.path.isdir(d) "
                                  "else 0)"], capture_output=True, text=True, env=env, cwd=workdir, check=True)
        cached = int(located.stdout.strip())
        times = []
        for i in range(runs):
            argv = [os.path.join(venv, "bin", "rh-ddp"), "demo", "walker", "--out", os.path.join(workdir, "walker")]
            t = time.perf_counter()
            run = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=workdir)
            times.append(time.perf_counter() - t)
            if run.returncode not in _COMPLETED:
                raise RuntimeError(f"{' '.join(argv)} exited with {run.returncode}: {run.stderr.strip()[-2000:]}")
    print(f"pip install: {install:.1f} s; rh-ddp demo walker: {', '.join(f'{x:.1f}' for x in times)} s",
          file=sys.stderr)
    return {"install_s": install, "runs_s": times, "ratio": times[0] / statistics.median(times[1:]), "cached_files": cached,
            "precompile": precompiled.group(1) if precompiled else "no summary from setup.py"}


def table(double_integrator: dict | None, commands: list[dict] | None, install: dict | None = None) -> str:
    out = []
    if double_integrator:
        out += ["| first call in a fresh process | import rh_ddp (s) | first HS solve (s) | one-time HS (s) | "
                "one-time RH extra (s) |", "|---|---:|---:|---:|---:|"]
        for key, label in (("cold", "empty numba cache (compiles)"), ("warm", "warm numba cache (loads)")):
            d = double_integrator[key]
            out.append(f"| {label} | {d['import_s']:.3f} | {d['hs_first_s']:.3f} | {d['hs_one_time_s']:.3f} | "
                       f"{d['rh_one_time_s']:.3f} |")
        out.append("")
    if commands:
        out += ["| command, fresh process | first run, empty numba cache (s) | next runs, warm cache (s) | "
                "first / second | target |", "|---|---:|---:|---:|---:|"]
        for r in commands:
            out.append(f"| `{r['command']}` | {r['first_s']:.1f} | {', '.join(f'{w:.1f}' for w in r['warm_s'])} | "
                       f"{r['ratio']:.2f} | ≤ 2 |")
        out.append("")
    if install:
        out += ["| fresh virtual environment | pip install . (s) | its build's kernels | kernel cache files installed | "
                "rh-ddp demo walker, first run (s) | next runs (s) | first / second | target |",
                "|---|---:|---|---:|---:|---:|---:|---:|",
                f"| `pip install .` then `rh-ddp demo walker` | {install['install_s']:.1f} | {install['precompile']} | "
                f"{install['cached_files']} | {install['runs_s'][0]:.1f} | "
                f"{', '.join(f'{x:.1f}' for x in install['runs_s'][1:])} | {install['ratio']:.2f} | ≤ 2 |", ""]
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.compile_time", description=__doc__.splitlines()[0])
    ap.add_argument("--warm-runs", type=int, default=2, help="warm-cache runs after each first run")
    ap.add_argument("--skip-double-integrator", action="store_true")
    ap.add_argument("--skip-commands", action="store_true")
    ap.add_argument("--skip-install", action="store_true", help="leave out the fresh install (minutes: it builds "
                    "the compiled contact node and compiles the kernels)")
    args = ap.parse_args(argv)
    load = [round(x, 2) for x in os.getloadavg()]
    di = None if args.skip_double_integrator else measure(REPO, warm_runs=max(1, args.warm_runs))
    commands = None if args.skip_commands else first_runs(REPO, warm_runs=max(1, args.warm_runs))
    install = None if args.skip_install else install_runs(REPO, runs=1 + max(1, args.warm_runs))
    print(f"load average (1, 5, 15 min) before / after: {load} / {[round(x, 2) for x in os.getloadavg()]}; "
          f"{os.cpu_count()} CPUs")
    print(table(di, commands, install))
    return 0


if __name__ == "__main__":
    sys.exit(main())
