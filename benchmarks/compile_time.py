"""First-call cost for a user: a fresh process solving the double integrator, with an empty and a warm numba cache.

Each measurement runs ``python -c ...`` with ``NUMBA_CACHE_DIR`` pointing at a fresh temporary directory (empty
cache: everything compiles) and then again at the same directory (warm cache: compiled code loads from disk).
Reported per process: ``import rh_ddp``, the first HS-DDP solve, the second (already compiled) one, and the same
for the paper's RH-DDP (``robust_model="lse"``) right after (which adds the β-search kernels); first − second is
the one-time cost.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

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


def _run(cache_dir: str, cwd: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    proc = subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True, env=env, cwd=cwd,
                          check=True)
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
