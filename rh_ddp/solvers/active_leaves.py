r"""The scenario tree over the leaves that decide the worst case (``SolverOptions.scenarios`` "active"): constraint
generation, for a tree too large to differentiate every leaf of.

**Why.** A tree of R uncertain resets with v vertices each has L = v^R leaves, and every iteration of the minimax
SQP (:mod:`rh_ddp.solvers.epigraph`) rolls out and differentiates each of them: the walker's four heel strikes are
256 leaves of 1163 nodes, 24 s an iteration. Yet the worst case is decided by the few leaves that are *active* at
the optimum, those the QP weighs (λ*_ℓ > 0; on the walker 10 to 18 of 64 to 4096). The others are below the worst
case and could be dropped from the objective without changing the optimum, if only one knew which they are.

**How** (the cutting-plane method of semi-infinite minimax, Blankenship and Falk 1976, on a finite set):

1. Roll the warm start out in closed loop under every leaf (one rollout each, no derivatives) and take its
   :data:`ACTIVE_ADD` worst leaves as the reduced tree's leaves S.
2. Solve the minimax over S (:class:`rh_ddp.solvers.epigraph.ScenarioTreeSolver` with ``paths``: the branches are
   the prefixes S holds, each with its own reference and gains), from the last round's policy and multipliers
   (each branch's from the branch of the last tree that shares the longest prefix with it).
3. Roll its policy (one trajectory with gains) out under every leaf. A leaf outside S that costs more than the
   planned worst case J_S by more than :data:`ACTIVE_TOLERANCE` of it, or breaks a step constraint by more than
   its tolerance, is left over. None left over: stop; the worst case over every leaf is J_S's, and S's optimum is
   the full tree's stationary point to that tolerance (a leaf below J_S does not enter the full tree's objective).
   Else add the :data:`ACTIVE_ADD` worst left-over leaves to S (constraint breakers first, the furthest first) and
   go to 2, at most :data:`ACTIVE_ROUNDS` rounds and ``max_iter`` SQP iterations over all of them.

The result is the round whose policy does best over every leaf (ranked by how far it breaks a constraint beyond
the tolerance, then by its worst case), with the warm start itself as round 0: no round's policy is returned if it
does worse over every leaf than the warm start, which is then returned, failed, with both numbers. Its
``vertices`` and ``vertex_costs`` are every leaf's (its worst case is over all of them, as the full tree's is); its
status is "converged" only when that round's solve converged and no leaf was left over; the message says how many
leaves that round's tree held. The tree's own policy cannot adapt to the impact here (the adaptive policy blends
every combination of vertices), so it is one trajectory with gains, the compression of the reduced tree.

What it gives up against the full tree: a leaf outside S follows the compressed policy's gains, fitted to S's
branches only. Where one linear feedback can follow the branches (the walker: an 8-D state, four vertices a heel
strike) that costs nothing; where it cannot (the double integrator with a 2-D box on its 2-D state,
``benchmarks.scenario_tree``), the gains throw the leaves left out far off, every round does worse than the warm
start, and the warm start comes back. And the full tree's multipliers hold every leaf's constraints on its own
branch, where here a leaf outside S meets them only through the gains (step 3 adds it when it does not); the
result's ``constraint_violation`` is measured over every leaf.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from ..errors import OptionError
from ..problem import HybridProblem
from ..rollout import Policy, hold_finite
from .base import SolveResult, SolverOptions, SolverStatus, executed_outcome
from .epigraph import ScenarioTree, ScenarioTreeSolver

__all__ = ["ACTIVE_ADD", "ACTIVE_ROUNDS", "ACTIVE_TOLERANCE", "carried_multipliers", "solve_active"]

#: Leaves a round adds (and the first round starts with): the worst of those above the planned worst case.
ACTIVE_ADD = 4
#: Rounds at most (each one a tree solve).
ACTIVE_ROUNDS = 8
#: A leaf outside the tree joins it when it costs more than the planned worst case by this fraction of it.
ACTIVE_TOLERANCE = 1e-3

#: Why a reduced tree refuses an initial-state box: its rows are starts of every leaf (rh_ddp.initial_state_box),
#: which a reduced tree would have to hold for the leaves it leaves out as well.
ACTIVE_NO_X0_BOX = ('scenarios "active" (a reduced scenario tree) does not take an initial-state box (x0_box) yet; '
                    'drop the box or use scenarios "all".')


def carried_multipliers(lams: list, levels: list[int], old: ScenarioTree, new: ScenarioTree) -> list:
    """The last tree's multipliers (one (branches, ng) array a constraint, its level in ``levels``) for the branches
    of the new one: each new branch takes those of the old branch whose prefix shares the most resets with its own,
    the first such."""
    out = []
    for lam, level in zip(lams, levels):
        before = [old.paths[leaves.start, :level] for leaves in old.branches(level)]
        rows = []
        for leaves in new.branches(level):
            prefix = new.paths[leaves.start, :level]
            shared = [int(np.argmin(np.r_[p == prefix, False])) for p in before]
            rows.append(lam[int(np.argmax(shared))])
        out.append(np.array(rows, dtype=float).reshape(len(rows), *np.shape(lam)[1:]))
    return out


def solve_active(problem: HybridProblem, warm: Policy, multipliers, options: SolverOptions, callbacks=(),
                 constraint_options=None) -> SolveResult:
    """The minimax over every combination of the resets' vertices by reduced trees (the module docstring), from the
    warm-start policy ``warm`` and its multipliers (λ list, ρ) or None."""
    if problem.x0_box is not None:
        raise OptionError(ACTIVE_NO_X0_BOX)
    t0 = time.perf_counter()
    paths = ScenarioTree(problem).paths
    ds = problem.scenario_vertices()
    checker = ScenarioTreeSolver(problem, replace(options, policy="trajectory"), (), constraint_options,
                                 paths=paths[:1])
    violation_tol = checker.terms.options.tol if checker.terms else math.inf
    X, U, costs = checker.closed_loop(warm, ds)
    costs = np.where(np.isnan(costs), np.inf, costs)
    chosen = next_leaves(np.ones(len(costs), dtype=bool), costs, np.zeros(len(costs)), ACTIVE_ADD)
    policy, history, done, rounds = warm, [], 0, 0
    tree, lams = None, multipliers
    # round 0, the warm start itself: what no round's policy may do worse than over every leaf
    best = _Round(None, X, U, costs, leaf_violations(checker, X), chosen, np.zeros(len(costs), dtype=bool), 0,
                  violation_tol)
    while True:
        rounds += 1
        solver = ScenarioTreeSolver(problem, replace(options, max_iter=options.max_iter - done), callbacks,
                                    constraint_options, paths=paths[chosen], warm_fallback=False)
        if solver.terms and lams is not None and tree is not None:
            lams = (carried_multipliers(lams[0], solver.terms.levels, tree, solver.leaf_tree), lams[1])
        result = solver.solve(policy, lams)
        history += result.history
        done += result.iterations
        X, U, costs = solver.closed_loop(result.policy, ds)
        costs = np.where(np.isnan(costs), np.inf, costs)
        planned = result.worst_cost
        broken = leaf_violations(solver, X)
        above = ~chosen & ((costs > planned + ACTIVE_TOLERANCE * abs(planned)) | (broken > violation_tol))
        if not np.isfinite(planned):  # a solve that ends on a diverged rollout: no leaf is added to it
            above[:] = False
        here = _Round(result, X, U, costs, broken, chosen.copy(), above, rounds, violation_tol)
        if here.key <= best.key:
            best = here
        tree, lams = solver.leaf_tree, (result.multipliers, result.penalty) if result.multipliers is not None else None
        if np.isfinite(planned):  # the next round starts from this one's policy, optimal over its leaves
            policy = result.policy
        stop = ("" if not above.any() else "the round cap" if rounds >= ACTIVE_ROUNDS else
                "the iteration cap" if done >= options.max_iter else
                "a failed solve" if result.status is SolverStatus.FAILED else None)
        if stop is not None:
            break
        chosen = chosen | next_leaves(above, costs, np.where(broken > violation_tol, broken, 0.0), ACTIVE_ADD)
    count = f"{len(paths)} leaves, {rounds} round(s)"
    if best.result is None:  # no round did better than the warm start over every leaf: it is returned, failed
        given = (None, 0.0) if multipliers is None else (list(multipliers[0]), float(multipliers[1]))
        result = replace(result, xs=warm.xs.copy(), us=warm.us.copy(), Ks=warm.Ks.copy(),
                         kappas=np.zeros_like(result.kappas), adaptive_policy=None, multipliers=given[0],
                         penalty=given[1])
        status = SolverStatus.FAILED
        message = (f"no reduced tree's policy did better over every leaf than the warm start "
                   f"({best.costs.max():.6g}; the last, of {int(chosen.sum())} of {count}: {costs.max():.6g}), so the "
                   f"warm start is returned; the last tree solve: {result.message}")
    else:
        result, status, message = best.result, best.result.status, best.result.message
        count = (f"{int(best.chosen.sum())} of {len(paths)} leaves in the tree of round {best.round}, {rounds} "
                 f"round(s)" + ("" if best.round == rounds else "; the later rounds did worse over every leaf"))
        if best.above.any():
            worst_out = int(np.argmax(np.where(best.above, best.costs, -np.inf)))
            if status is SolverStatus.CONVERGED:
                status = SolverStatus.MAX_ITERATIONS
            message = (f"stopped at {stop or 'a later round that did worse'} with {int(best.above.sum())} leaves "
                       f"outside the tree above its planned worst case {result.worst_cost:.6g} or breaking a "
                       f"constraint (the costliest: leaf {worst_out} at {best.costs[worst_out]:.6g}; {count}); that "
                       f"tree's solve: {message}")
        else:
            message = f"{message}; no leaf outside the tree above its worst case ({count})"
    violation = float(best.broken.max()) if checker.terms else 0.0
    if checker.terms:  # (the policy returned, judged over every leaf, as the full tree's is over its leaves)
        status, message = executed_outcome(status, message, violation, violation_tol)
    X, U = hold_finite(best.X, best.U)
    w = int(np.argmax(best.costs))
    return replace(result, worst_cost=float(best.costs[w]), worst_vertex=w, vertices=ds, vertex_costs=best.costs,
                   vertex_xs=X, status=status, message=message, iterations=done, history=history,
                   solve_time_s=time.perf_counter() - t0, constraint_violation=violation)


class _Round:
    """One round's result rolled out under every leaf, and how it ranks: first by how far it breaks a constraint
    beyond the tolerance on some leaf, then by its worst case over every leaf."""

    def __init__(self, result, X, U, costs, broken, chosen, above, round_, tol):
        self.result, self.X, self.U, self.costs, self.broken = result, X, U, costs, broken
        self.chosen, self.above, self.round = chosen, above, round_
        excess = max(float(broken.max(initial=0.0)) - tol, 0.0) if math.isfinite(tol) else 0.0
        self.key = (excess, float(costs.max()))


def leaf_violations(solver: ScenarioTreeSolver, X: np.ndarray) -> np.ndarray:
    """Each rollout's largest step-constraint violation max |g| (zeros without constraints), a diverged rollout's
    at its states held from its last finite one (:func:`rh_ddp.rollout.hold_finite`, as the tree solver's result
    measures it): a constraint's model may refuse a non-finite state, and such a leaf's cost is +inf anyway."""
    if not solver.terms:
        return np.zeros(len(X))
    held, _ = hold_finite(X, np.zeros((len(X), X.shape[1] - 1, 0)))
    return np.array([solver.terms.violation(held[i:i + 1]) for i in range(len(held))])


def next_leaves(eligible: np.ndarray, costs: np.ndarray, broken: np.ndarray, count: int) -> np.ndarray:
    """The ``count`` leaves of ``eligible`` to add (a mask): those that break a constraint first, the furthest first
    (``broken``: each leaf's violation, 0 where within tolerance), then the costliest; +inf costs (a diverged
    rollout) before any finite one, NaN after."""
    idx = np.flatnonzero(eligible)
    key = np.where(np.isnan(costs[idx]), -np.inf, costs[idx])
    order = idx[np.lexsort((-key, -broken[idx]))]
    out = np.zeros(len(costs), dtype=bool)
    out[order[:count]] = True
    return out
