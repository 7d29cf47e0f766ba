"""How every compiled kernel of the package is compiled: :func:`njit_cached`, numba's ``njit`` with an on-disk
cache, and :func:`dims`, how a dimension reaches a kernel as a compile-time constant.

The package's kernel modules (:data:`rh_ddp.kernel_cache.KERNEL_MODULES`) are cached by
:class:`rh_ddp.kernel_cache.KernelCache`: keyed by those files' contents and numba's, llvmlite's and numpy's
versions, in the installed package's ``_kernel_cache`` folder, which ``pip install`` fills at build time
(:mod:`rh_ddp.precompile`), or in ``NUMBA_CACHE_DIR`` when set (:mod:`rh_ddp.kernel_cache` says where else and
when an entry loads). Any other function (a test's own kernel) gets numba's ``cache=True``, beside its source file.
Where no location is writable a kernel not in the cache is compiled in memory in every new process (a slower first
call, the same results). ``python -m benchmarks.compile_time`` measures a fresh process's first solve with an empty
and with a warm cache, and a fresh install's first Quickstart run.
"""

from __future__ import annotations

import inspect
from functools import cache

import numba

try:
    from .kernel_cache import KernelCache, is_kernel_file
except ImportError:  # a numba whose cache machinery is laid out otherwise: numba's own cache for every kernel
    KernelCache = None

__all__ = ["dims", "njit_cached"]

_OPTIONS = {"nogil": True, "error_model": "numpy"}


def njit_cached(fn=None, **options):
    """``numba.njit`` with the on-disk cache (the package's for its kernel modules, numba's own for any other
    function), or without it where no cache location is available."""
    if fn is None:
        return lambda f: njit_cached(f, **options)
    if KernelCache is not None and is_kernel_file(inspect.getfile(fn)):
        dispatcher = numba.njit(**_OPTIONS, **options)(fn)
        try:
            dispatcher._cache = KernelCache(fn)  # what numba's enable_caching() does with its own FunctionCache
        except RuntimeError:  # numba: no locator (no folder to write or read): compiled in memory
            pass
        return dispatcher
    try:
        return numba.njit(cache=True, **_OPTIONS, **options)(fn)
    except RuntimeError:  # numba: "cannot cache function ...: no locator available for file ..."
        return numba.njit(**_OPTIONS, **options)(fn)


@cache
def dims(size: int) -> tuple:
    """A tuple of length ``size`` (the same tuple for the same size: a sweep asks for it at every call): how a
    dimension is passed to the kernels as a compile-time constant. A tuple's length is part of its numba type, so
    each (nx, nu) gets its own compiled (and cached) version of a kernel, in which the tiny inner loops have
    constant trip counts and unroll; the price is one compilation per new size."""
    return (0,) * int(size)
