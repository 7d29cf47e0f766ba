"""The kernels' on-disk cache (rh_ddp/kernel_cache.py, issue 33's first run): keyed by the kernel files' contents
and numba's version, not by where the files are or when they were written, so that the cache the build fills
loads in the installed copy; any other cache is not loaded; loading gives the same results bit for bit; and what
setup.py compiles ahead (rh_ddp/precompile.py) covers the Quickstart's solves.

The copies are whole copies of the package in temporary folders (as pip lays the files down: new paths, new
modification times), each run in a fresh process; hits and misses are numba's own counters
(``dispatcher.stats``), never times.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import pytest

import rh_ddp
from rh_ddp import kernel_cache

PACKAGE = Path(rh_ddp.__file__).resolve().parent

#: In a fresh process on the package copy first on sys.path: compile (or load) two small kernels, evaluate them on
#: fixed inputs, print the cache counters, where the cache is and the results' bytes.
_PROBE = textwrap.dedent(r"""
    import json, sys
    for line in sys.argv[1:]:
        exec(line)  # the test's set-up: a patched numba version, an unwritable package folder
    import numpy as np
    from rh_ddp import worst_case_kernels as w
    rng = np.random.default_rng(7)
    C, P_x, P_d = rng.normal(size=4), rng.normal(size=(3, 3)), rng.normal(size=(3, 2))
    V_x, V_xx, offsets = rng.normal(size=3), rng.normal(size=(3, 3)), rng.normal(size=(4, 2))  # nd = 2, as P_d
    gaps = w.lse_gaps(C, 5.0)
    quadratics = w.reset_quadratics(P_x, P_d, V_x, V_xx, offsets)
    out = {"hits": 0, "misses": 0, "results": [np.asarray(a).tobytes().hex() for a in (gaps, *quadratics)]}
    for kernel in (w.lse_gaps, w.reset_quadratics):
        stats = kernel.stats
        out["hits"] += sum(stats.cache_hits.values())
        out["misses"] += sum(stats.cache_misses.values())
        out["cache_path"] = stats.cache_path
    print(json.dumps(out))
""")


def _copy_package(dest: Path, source: Path = PACKAGE, with_cache: bool = False) -> Path:
    """A copy of the package's files under ``dest``/rh_ddp with new modification times (as an install writes
    them), with or without the kernel cache."""
    ignore = ["__pycache__", "*.so", "*.sha256"] + ([] if with_cache else [kernel_cache.CACHE_FOLDER])
    shutil.copytree(source, dest / "rh_ddp", ignore=shutil.ignore_patterns(*ignore), copy_function=shutil.copy)
    return dest / "rh_ddp"


def _probe(root: Path, *setup: str, env_extra: dict | None = None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(PYTHONPATH=str(root), PYTHONDONTWRITEBYTECODE="1", **(env_extra or {}))
    proc = subprocess.run([sys.executable, "-c", _PROBE, *setup], capture_output=True, text=True, env=env,
                          cwd=root, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A copy of the package whose cache a first process filled (as the build does): (its root, that process's
    counters and results)."""
    root = tmp_path_factory.mktemp("build")
    _copy_package(root)
    return root, _probe(root)


def test_the_key_follows_the_contents_not_the_paths_or_times(tmp_path):
    def copy(name: str) -> Path:
        folder = tmp_path / name
        folder.mkdir()
        for module in kernel_cache.KERNEL_MODULES:
            shutil.copy(PACKAGE / module, folder / module)
        return folder

    same, touched, edited = copy("same"), copy("touched"), copy("edited")
    os.utime(touched / "kernels.py", (1.0e9, 1.0e9))
    with open(edited / "worst_case_kernels.py", "a") as f:
        f.write("# an edit\n")
    stamp = kernel_cache.kernel_stamp(str(PACKAGE))
    assert kernel_cache.kernel_stamp(str(same)) == stamp
    assert kernel_cache.kernel_stamp(str(touched)) == stamp
    assert kernel_cache.kernel_stamp(str(edited)) != stamp


def test_the_key_follows_numbas_version(monkeypatch):
    stamp = kernel_cache.kernel_stamp(str(PACKAGE))
    monkeypatch.setattr(numba, "__version__", "0.0.1")
    assert kernel_cache.kernel_stamp(str(PACKAGE)) != stamp


def test_every_module_with_kernels_is_in_the_key():
    users = sorted(p.name for p in PACKAGE.glob("*.py") if "@njit_cached" in p.read_text())
    assert set(users) <= set(kernel_cache.KERNEL_MODULES), users


def test_the_first_process_compiles_into_the_package_folder(built):
    root, first = built
    assert first["misses"] == 2 and first["hits"] == 0
    assert Path(first["cache_path"]) == root / "rh_ddp" / kernel_cache.CACHE_FOLDER
    assert any((root / "rh_ddp" / kernel_cache.CACHE_FOLDER).glob("*.nbi"))


def test_an_installed_copy_loads_the_cache_and_gives_the_same_bits(built, tmp_path):
    root, first = built
    installed = tmp_path / "site-packages"
    _copy_package(installed, root / "rh_ddp", with_cache=True)
    out = _probe(installed)
    assert out["hits"] == 2 and out["misses"] == 0
    assert Path(out["cache_path"]) == installed / "rh_ddp" / kernel_cache.CACHE_FOLDER
    assert out["results"] == first["results"]


def test_a_cache_for_other_contents_is_not_loaded(built, tmp_path):
    root, first = built
    edited = _copy_package(tmp_path, root / "rh_ddp", with_cache=True)
    with open(edited / "rollout_kernel.py", "a") as f:
        f.write("# an edit\n")
    out = _probe(tmp_path)
    assert out["hits"] == 0 and out["misses"] == 2
    assert out["results"] == first["results"]


def test_a_cache_for_another_numba_is_not_loaded(built, tmp_path):
    root, first = built
    _copy_package(tmp_path, root / "rh_ddp", with_cache=True)
    out = _probe(tmp_path, "import numba; numba.__version__ = '0.0.1'")
    assert out["hits"] == 0 and out["misses"] == 2
    assert out["results"] == first["results"]


def test_a_read_only_install_loads_its_cache_and_writes_elsewhere(built, tmp_path):
    """Root can write anywhere, so the package folder is made unwritable by the probe's set-up instead."""
    root, first = built
    installed = _copy_package(tmp_path / "site", root / "rh_ddp", with_cache=True)
    user = tmp_path / "user-cache"
    readonly = ("import rh_ddp.kernel_cache as c; writable = c._writable; "
                "c._writable = lambda folder: not folder.startswith(c.PACKAGE_DIR) and writable(folder)")
    out = _probe(tmp_path / "site", readonly, env_extra={"XDG_CACHE_HOME": str(user)})
    assert out["hits"] == 2 and out["misses"] == 0
    assert Path(out["cache_path"]).parent == user / "numba"
    assert out["results"] == first["results"]
    assert sorted(p.name for p in (installed / kernel_cache.CACHE_FOLDER).iterdir()) == \
        sorted(p.name for p in (root / "rh_ddp" / kernel_cache.CACHE_FOLDER).iterdir())


def test_numba_cache_dir_takes_the_cache_elsewhere(built, tmp_path):
    root, _ = built
    _copy_package(tmp_path / "site", root / "rh_ddp", with_cache=True)
    out = _probe(tmp_path / "site", env_extra={"NUMBA_CACHE_DIR": str(tmp_path / "elsewhere")})
    assert out["misses"] == 2 and Path(out["cache_path"]).parent == tmp_path / "elsewhere"


_QUICKSTART = textwrap.dedent(r"""
    import json
    from numba.core import event
    from rh_ddp import kernels, precompile, worst_case_kernels, rollout_kernel
    from rh_ddp.demos.walker_demo import solve_walker
    import rh_ddp
    solve_walker("paper")
    lse = rh_ddp.SolverOptions(robust_model="lse")
    for robust in (False, True):
        rh_ddp.solve(rh_ddp.double_integrator_problem(robust=robust), options=lse)
    rh_ddp.solve(rh_ddp.double_integrator_problem(robust=True))
    ahead = {(k.py_func.__name__, tuple(types)) for k, types in precompile.signatures()}
    used = {(k.py_func.__name__, tuple(sig)) for module in (kernels, worst_case_kernels, rollout_kernel)
            for k in vars(module).values() if hasattr(k, "signatures") and hasattr(k, "py_func")
            for sig in k.signatures}
    # (a private kernel is a public one's helper, compiled and cached with it)
    print(json.dumps(sorted(f"{name}{sig}" for name, sig in used - ahead if not name.startswith("_"))))
""")


@pytest.mark.slow
def test_what_the_build_compiles_covers_the_quickstart_and_the_double_integrator():
    """Every kernel and argument types that the walker demo's solves and the double integrator's use is one that
    setup.py compiles ahead (whether this process loads or compiles them)."""
    proc = subprocess.run([sys.executable, "-c", _QUICKSTART], capture_output=True, text=True, timeout=600,
                          cwd=PACKAGE.parent)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == []


def test_the_package_kernels_take_the_package_cache_and_another_function_numbas_own():
    """rh_ddp.jit.njit_cached in this process: a kernel of the package's kernel modules caches through
    KernelCache (the package folder's cache the build fills), a function of any other file through numba's own
    (never KernelCache), and both are compiled with the package's options: no GIL held, numpy's error model
    (a division by zero gives inf or nan, as in the numpy oracles, instead of raising)."""
    import numpy as np

    from rh_ddp import jit, kernels

    assert isinstance(kernels.riccati_sweep._cache, kernel_cache.KernelCache)
    own = jit.njit_cached(lambda x: x / 0.0)
    assert not isinstance(own._cache, kernel_cache.KernelCache)
    if os.access(Path(__file__).parent, os.W_OK) or os.environ.get("NUMBA_CACHE_DIR"):  # (numba has a place for it)
        from numba.core.caching import FunctionCache

        assert isinstance(own._cache, FunctionCache)
    for dispatcher in (kernels.riccati_sweep, own):
        assert dispatcher.targetoptions["nogil"] is True and dispatcher.targetoptions["error_model"] == "numpy"
    assert own(1.0) == np.inf
