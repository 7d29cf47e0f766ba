r"""A lower bound on any policy's worst case: the per-vertex optima.

For a fixed disturbance d no policy, however it reacts to the state, can do better than the plan made knowing d in
advance: :math:`J(\pi; d) \ge V^*(d) = \min_u J(x_0, u; d)`. Hence, for every policy π,

.. math::  \max_{d \in \mathcal D} J(\pi; d) \;\ge\; \max_i V^*(d_i),

and the ratio of a robust plan's worst case to :math:`\max_i V^*(d_i)` says how much any other policy class could
still gain (1.0: nothing). :func:`vertex_optimal_costs` computes each :math:`V^*(d_i)` by HS-DDP on the problem
whose reset is shifted by :math:`d_i` (``HybridProblem.with_fixed_disturbance``), from several warm starts, keeping
the least cost. With several uncertain resets the vertices are the scenario tree's leaves, every reset's d known. DDP finds local optima, so on a nonconvex robot the bound is a local one (a better optimum would
lower it); on linear-quadratic problems it is exact.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from .problem import HybridProblem
from .solver import SolverOptions, solve


def vertex_optimal_costs(problem: HybridProblem, warm_starts, options: SolverOptions | None = None,
                         on_vertex: Callable[[float], None] | None = None) -> np.ndarray:
    """V*(d) for each scenario vertex d of the problem, in the order of ``problem.scenario_vertices()``: with one
    uncertain reset its vertices, with several every combination of theirs (the leaves of the scenario tree; the
    plan that knows every d in advance bounds from below any policy, which learns each d only at its impact).
    HS-DDP with d known, from each warm start in ``warm_starts`` (controls, policies or results: a result also
    brings its constraint multipliers; one whose policy adapts to the impact gives each scenario its own leaf's law),
    the least cost kept. A solve that diverges (+inf) does not count unless all do. ``on_vertex(cost)`` is called
    after each vertex (a progress display counts them: :mod:`rh_ddp.progress`)."""
    if not isinstance(warm_starts, (list, tuple)):
        warm_starts = [warm_starts]
    resets = problem.reset_segments
    uncertain = [i for i, seg in enumerate(resets) if seg.node.disturbances.num_vertices > 1]
    costs = []
    for scenario in problem.scenario_vertices():
        known = problem
        for i in uncertain:
            known = known.with_fixed_disturbance(scenario[resets[i].columns], i)
        costs.append(min(solve(known, warm_start=_for_scenario(w, scenario), options=options).worst_cost
                         for w in warm_starts))
        if on_vertex is not None:
            on_vertex(costs[-1])
    return np.array(costs)


def _for_scenario(warm_start, scenario: np.ndarray):
    """A result whose policy adapts to the impact warm-starts each scenario from that scenario's own law (its
    leaf of the tree); any other warm start is used as it is."""
    adaptive = getattr(warm_start, "adaptive_policy", None)
    leaf = None if adaptive is None else adaptive.leaf_of(scenario)
    return warm_start if leaf is None else adaptive.leaf_policy(leaf)
