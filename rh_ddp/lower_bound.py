r"""A lower bound on any policy's worst case: the per-vertex optima.

For a fixed disturbance d no policy, however it reacts to the state, can do better than the plan made knowing d in
advance: :math:`J(\pi; d) \ge V^*(d) = \min_u J(x_0, u; d)`. Hence, for every policy π,

.. math::  \max_{d \in \mathcal D} J(\pi; d) \;\ge\; \max_i V^*(d_i),

and the ratio of a robust plan's worst case to :math:`\max_i V^*(d_i)` says how much any other policy class could
still gain (1.0: nothing). :func:`vertex_bounds` computes each :math:`V^*(d_i)` by HS-DDP on the problem
whose reset is shifted by :math:`d_i` (``HybridProblem.with_fixed_disturbance``), from several warm starts, keeping
the least cost of the solves that converged and are feasible (every step constraint within
:attr:`rh_ddp.constraints.ConstraintOptions.tol`), and the warm start's own cost at :math:`d_i` where it is feasible
and lower (a solve that ends above the policy it started from has not found the optimum that policy shows exists).
A vertex with no converged, feasible solve has only an estimate of :math:`V^*(d_i)` (the least cost found, a
feasible warm start's included: a policy's cost bounds V*(d_i) from above, not from below): then
the maximum is an estimate too, not a bound (:attr:`VertexBounds.is_bound`), and nothing may be judged against it. With several uncertain resets the vertices are the scenario tree's leaves, every reset's d known. DDP finds local optima, so on a nonconvex robot the bound is a local one (a better optimum would
lower it); on linear-quadratic problems it is exact.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .constraints import ConstraintOptions
from .problem import HybridProblem
from .rollout import simulate, trajectory_costs
from .solver import SolverOptions, solve


@dataclass
class VertexBounds:
    """Each scenario vertex's V*(d) (``costs``, (v,)) and whether some solve converged there and met every step
    constraint (``exact``, (v,) bool; False: the least cost found, an estimate)."""

    costs: np.ndarray
    exact: np.ndarray

    @property
    def is_bound(self) -> bool:
        """Whether max(costs) bounds every policy's worst case from below (every vertex exact)."""
        return bool(np.all(self.exact))

    @property
    def kind(self) -> str:
        """"bound" or "estimate" (the report's ``lower_bound_kind``)."""
        return "bound" if self.is_bound else "estimate"


def vertex_optimal_costs(problem: HybridProblem, warm_starts, options: SolverOptions | None = None,
                         on_vertex: Callable[[float], None] | None = None) -> np.ndarray:
    """The costs of :func:`vertex_bounds` (each vertex's V*(d), exact or an estimate)."""
    return vertex_bounds(problem, warm_starts, options, on_vertex).costs


def vertex_bounds(problem: HybridProblem, warm_starts, options: SolverOptions | None = None,
                  on_vertex: Callable[[float], None] | None = None) -> VertexBounds:
    """V*(d) for each scenario vertex d of the problem, in the order of ``problem.scenario_vertices()``: with one
    uncertain reset its vertices, with several every combination of theirs (the leaves of the scenario tree; the
    plan that knows every d in advance bounds from below any policy, which learns each d only at its impact).
    HS-DDP with d known, from each warm start in ``warm_starts`` (controls, policies or results: a result also
    brings its constraint multipliers; one whose policy adapts to the impact gives each scenario its own leaf's law).
    Kept: the least cost of the converged, feasible solves and of the feasible warm starts' own costs (exact) where
    some solve converged feasibly; where none did, the least cost of any solve or feasible warm start (an estimate;
    a solve that diverges, +inf, counts only if all do).
    ``on_vertex(cost)`` is called after each vertex (a progress display counts them: :mod:`rh_ddp.progress`)."""
    if not isinstance(warm_starts, (list, tuple)):
        warm_starts = [warm_starts]
    resets = problem.reset_segments
    uncertain = [i for i, seg in enumerate(resets) if seg.node.disturbances.num_vertices > 1]
    costs, exact = [], []
    for scenario in problem.scenario_vertices():
        known = problem
        for i in uncertain:
            known = known.with_fixed_disturbance(scenario[resets[i].columns], i)
        sound, found, policies = [], [], []
        for w in warm_starts:
            start = _for_scenario(w, scenario)
            result = solve(known, warm_start=start, options=options)
            found.append(result.worst_cost)
            if result.converged and result.constraint_violation <= ConstraintOptions.tol:
                sound.append(result.worst_cost)
            own = _feasible_cost(known, start)
            if own is not None:
                policies.append(own)
        # a feasible warm start lowers a converged solve's optimum (the solve stopped above a policy that exists),
        # but alone it is only an upper bound on V*(d): the vertex is then an estimate
        costs.append(min(sound + policies) if sound else min(found + policies))
        exact.append(bool(sound))
        if on_vertex is not None:
            on_vertex(costs[-1])
    return VertexBounds(np.array(costs), np.array(exact, dtype=bool))


def _feasible_cost(known: HybridProblem, warm_start) -> float | None:
    """The cost of a warm-start policy (not plain controls) on the problem with d known (its worst over an
    initial-state box's starts), if its rollout is finite and meets every step constraint within
    :attr:`ConstraintOptions.tol`; else None."""
    if warm_start is None or isinstance(warm_start, np.ndarray):
        return None
    policy = getattr(warm_start, "policy", warm_start)  # a result: the policy it executes
    # with an initial-state box: its worst over the box's starts (δ = 0 first), the constraints at δ = 0
    starts = None if known.x0_box is None else known.start_states(known.x0_box.starts())
    X, U = simulate(known, policy, np.zeros((1 if starts is None else len(starts), known.nd)), starts=starts)
    cost = float(np.max(trajectory_costs(known, X, U)))
    if not np.isfinite(cost):
        return None
    for c in known.constraints:
        if np.max(np.abs(c.constraint.value(X[0, c.step])), initial=0.0) > ConstraintOptions.tol:
            return None
    return cost


def _for_scenario(warm_start, scenario: np.ndarray):
    """A result whose policy adapts to the impact warm-starts each scenario from that scenario's own law (its
    leaf of the tree); any other warm start is used as it is."""
    adaptive = getattr(warm_start, "adaptive_policy", None)
    leaf = None if adaptive is None else adaptive.leaf_of(scenario)
    return warm_start if leaf is None else adaptive.leaf_policy(leaf)
