"""How every compiled kernel of the package is compiled: :func:`njit_cached`, numba's ``njit`` with the on-disk
cache, and :func:`dims`, how a dimension reaches a kernel as a compile-time constant.

The cache (``cache=True``) lives next to each kernel's source file in ``__pycache__`` when that directory is
writable, otherwise in numba's user-wide cache directory, or in ``NUMBA_CACHE_DIR`` when set. Where no location is
writable the kernels are compiled in memory in every new process (a slower first call, the same results).
numba invalidates a cached kernel when its own source file changes; each kernel module
(:mod:`rh_ddp.kernels`, :mod:`rh_ddp.rollout_kernel`, :mod:`rh_ddp.worst_case_kernels`) therefore calls only
kernels of its own file, so that an edit anywhere recompiles every kernel it reaches. ``python -m
benchmarks.compile_time`` measures a fresh process's first solve with an empty and with a warm cache.
"""

from __future__ import annotations

from functools import cache

import numba

__all__ = ["dims", "njit_cached"]


def njit_cached(fn=None, **options):
    """``numba.njit`` with the on-disk cache, or without it where no cache directory is writable."""
    if fn is None:
        return lambda f: njit_cached(f, **options)
    try:
        return numba.njit(cache=True, nogil=True, error_model="numpy", **options)(fn)
    except RuntimeError:  # numba: "cannot cache function ...: no locator available for file ..."
        return numba.njit(nogil=True, error_model="numpy", **options)(fn)


@cache
def dims(size: int) -> tuple:
    """A tuple of length ``size`` (the same tuple for the same size: a sweep asks for it at every call): how a
    dimension is passed to the kernels as a compile-time constant. A tuple's length is part of its numba type, so
    each (nx, nu) gets its own compiled (and cached) version of a kernel, in which the tiny inner loops have
    constant trip counts and unroll; the price is one compilation per new size."""
    return (0,) * int(size)
