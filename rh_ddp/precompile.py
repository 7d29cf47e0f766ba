"""The kernels compiled ahead of the first run: setup.py's build calls :func:`fill` on the package it is about to
install, so that the installed package's cache (:mod:`rh_ddp.kernel_cache`) already holds them (issue 33, "The
first run"). ``python -m rh_ddp.precompile`` does the same for the package it imports (into ``NUMBA_CACHE_DIR``
when that is set) and prints what it compiled.

Each entry is a kernel and the numba types of its arguments, exactly as the solver's calls give them: the sweeps
for the state and control sizes of :data:`SIZES` (the README's Quickstart, the paper's two-link walker at nx = 8,
nu = 2; the double integrator of the tutorial, 2 and 1), without control bounds (``None``, which numba prunes) as
those problems have none, and the reset's worst-case kernels, whose types do not depend on the sizes. A kernel's
own helper kernels (``box_qp``'s, the tight β's feasibility test) compile, and are cached, with it.
``tests/test_kernel_cache.py`` checks that after :func:`fill` the Quickstart's solves compile no kernel of the
package. Other sizes (a robot's, nx = 2 nv) compile on their first solve and are cached then.
"""

from __future__ import annotations

import sys
import time

from numba.core import types

from . import kernels, worst_case_kernels

__all__ = ["SIZES", "fill", "signatures"]

#: (nx, nu, what has that size): the sizes whose sweeps are compiled ahead.
SIZES = ((8, 2, "the two-link walker: rh-ddp demo walker, the README's Quickstart"),
         (2, 1, "the double integrator: rh-ddp demo double-integrator, the tutorial"))

_F = types.float64
_I = types.int64
_B = types.boolean


def _a(ndim: int, dtype=_F):
    return types.Array(dtype, ndim, "C")


def _dims(size: int):
    return types.UniTuple(_I, size)


def _riccati_sweep(nx: int, nu: int) -> tuple:
    """kernels.riccati_sweep(l_x, l_u, l_xx, l_uu, l_ux, f_x, f_u, V_x, V_xx, lo, hi, mu, Ks, kappas, dV, us, u_lo,
    u_hi, bounded=None, ..., dims(nx), dims(nu)) as rh_ddp.riccati calls it."""
    return (_a(2), _a(2), _a(3), _a(3), _a(3), _a(3), _a(3), _a(1), _a(2), _I, _I, _F, _a(3), _a(2), _a(1), _a(2),
            _a(2), _a(2), types.none, _B, _dims(nx), _dims(nu))


def _tree_sweep(nx: int, nu: int) -> tuple:
    """kernels.tree_sweep, a scenario tree's branch (the default robust model's), without control bounds and without
    an initial-state box (its first-order terms with a leading axis of one start; ``row_J``, ``row_free`` None)."""
    return (_a(3), _a(3), _a(3), _a(3), _a(3), _a(4), _a(4), _F, _a(2), _a(2), _I, _I, _F, _a(4), _a(3), _a(2), _I,
            _a(2), _a(2), _a(2), types.none, _a(1), _dims(nx), _dims(nu), types.none, types.none)


def _quadratic_gradients(nx: int, nu: int) -> tuple:
    return (_a(2), _a(2), _a(1, _I), _a(1, _I), _a(3), _a(3), _a(2), _a(2), _I, _a(2), _a(2), _dims(nx), _dims(nu))


def _rollout_linear_quadratic(nx: int, nu: int) -> tuple:
    """rollout_kernel.rollout_linear_quadratic(x0s, shared_start, ...) as rh_ddp.rollout calls it."""
    i1 = _a(1, _I)
    return (_a(2), _B, i1, i1, _a(3), _a(3), _a(2), _a(3), _a(3), _a(2), _a(2), _a(3), _a(3), _a(2), i1, i1, _a(2),
            _a(2), _a(2), _a(3), _a(2), _F, _a(2), _a(2), _a(2), _a(1), _a(3), _a(3), _a(1), _dims(nx), _dims(nu))


#: The reset's worst-case update (eqs. 18, 22–24), the same types at every size.
_WORST_CASE = ((worst_case_kernels.reset_quadratics, (_a(2), _a(2), _a(1), _a(2), _a(2))),
               (worst_case_kernels.worst_case_kernel, (_a(2), _a(2), _a(1), _F, _B)),
               (worst_case_kernels.lse_gaps, (_a(1), _F)),
               (worst_case_kernels.beta_paper, (_a(2), _a(1))),
               (worst_case_kernels.beta_tight, (_a(2), _a(2), _a(1), _F)))


def signatures() -> list[tuple]:
    """[(kernel, argument types)]: everything :func:`fill` compiles, in that order."""
    out = list(_WORST_CASE)
    for nx, nu, _ in SIZES:
        out += [(kernels.riccati_sweep, _riccati_sweep(nx, nu)), (kernels.tree_sweep, _tree_sweep(nx, nu)),
                (kernels.quadratic_gradients, _quadratic_gradients(nx, nu)),
                (kernels.rollout_linear_quadratic, _rollout_linear_quadratic(nx, nu))]
    return out


def fill(log=None) -> list[str]:
    """Compile (or load, where the cache has them) every kernel of :func:`signatures` into the cache; the
    failures, one sentence each (none: every kernel is cached), a failing kernel not stopping the others. ``log``,
    a text stream, gets a line per kernel with its time."""
    failures = []
    for kernel, argtypes in signatures():
        name = kernel.py_func.__name__
        t = time.perf_counter()
        try:
            kernel.compile(argtypes)
        except Exception as err:  # noqa: BLE001 - reported; that kernel then compiles on its first call
            failures.append(f"{name}{argtypes}: {type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}")
            continue
        if log is not None:
            print(f"  {name}: {time.perf_counter() - t:.1f} s", file=log)
    return failures


def main() -> int:
    from .kernel_cache import cache_locations

    t = time.perf_counter()
    failures = fill(log=sys.stdout)
    for failure in failures:
        print(f"rh-ddp: not compiled: {failure}", file=sys.stderr)
    print(f"rh-ddp: {len(signatures()) - len(failures)} of {len(signatures())} kernels compiled or loaded in "
          f"{time.perf_counter() - t:.1f} s, cached in {cache_locations()[0]}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
