"""Load a file of ``benchmarks/`` by its path, for the tests of the benchmark runners.

The tests run with ``python -P`` against an installed rh_ddp, so the checkout (and its ``benchmarks/``) is not on
``sys.path``, and it must not be put there: every process that a later test spawns (the batch's local processes,
Dask's workers) inherits ``sys.path`` and would import the checkout's rh_ddp, without its compiled node, instead of
the installed one; the compiled and Python paths agree to rounding, not bit for bit (a CI failure of the batch's
bit-for-bit test, 2026-12-25)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def load_benchmark(name: str) -> ModuleType:
    """``benchmarks/<name>.py`` as a module of its own (``rh_ddp_benchmark_<name>``), executed once per call."""
    path = BENCHMARKS / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"rh_ddp_benchmark_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
