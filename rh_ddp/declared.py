"""What a problem's models declare of their structure, as one value: the key under which the structures built from
the declarations (the stacked constant derivatives, :mod:`rh_ddp.derivatives`; the compiled rollout's arrays,
:class:`rh_ddp.rollout.LinearQuadraticRollout`) are kept from one solve of the same problem to the next.

The key holds the problem's node layout and the contents (not the identities) of every matrix the models declare
(``affine()`` of the dynamics and resets, ``quadratic()`` of the costs), with x0 and the control bounds: a model
changed in place, or a new x0, gives another key, and the structures are built again. Building the key costs a few
microseconds; building the structures, a fair part of a short solve.
"""

from __future__ import annotations

import weakref

import numpy as np

from .problem import HybridProblem

__all__ = ["declarations_key", "kept"]


def declarations_key(problem: HybridProblem) -> tuple:
    """The problem's layout (each segment's steps, scenario columns, node kind, and which earlier segment has the
    same node), x0, the control bounds and every declaration's contents (its arrays' shapes and float64 bytes)."""
    layout, arrays, first, seen = [problem.nx, problem.nu, problem.ndx], [problem.x0], {}, {}

    def declared(model, method: str):
        """Where ``model.method()``'s arrays enter ``arrays`` (None: it declares nothing), once per model (the
        modes of a schedule share their models)."""
        key = (id(model), method)
        if key not in seen:
            declaration = getattr(model, method, lambda: None)()
            seen[key] = None if declaration is None else (len(arrays), len(declaration))
            arrays.extend(declaration or ())
        return seen[key]

    bounds = problem.u_bounds
    layout.append(None if bounds is None else (len(arrays), len(bounds)))
    arrays.extend(bounds or ())
    for i, seg in enumerate(problem.segments):
        node = seg.node
        same = first.setdefault(id(node), i)
        if node.has_control:
            layout.append((seg.lo, seg.hi, same, declared(node.dynamics, "affine"), declared(node.cost, "quadratic")))
        else:
            layout.append((seg.lo, seg.hi, same, seg.columns.start, seg.columns.stop,
                           declared(node.reset, "affine")))
    layout.append(declared(problem.terminal_cost, "quadratic"))
    arrays = [np.asarray(a, dtype=float) for a in arrays]
    return tuple(layout), tuple([a.shape for a in arrays]), b"".join([a.tobytes() for a in arrays])


_KEPT: "weakref.WeakKeyDictionary[HybridProblem, tuple]" = weakref.WeakKeyDictionary()


def kept(problem: HybridProblem) -> dict:
    """The structures built for ``problem`` under its current :func:`declarations_key`, by name (each consumer
    keeps its own under its own name, and builds it where it is missing); a new, empty store when the declarations
    changed. What is kept must not be changed by its users. One key per call: a solver takes the store once and
    hands it to the parts it builds."""
    key = declarations_key(problem)
    entry = _KEPT.get(problem)
    if entry is None or entry[0] != key:
        entry = _KEPT[problem] = (key, {})
    return entry[1]
