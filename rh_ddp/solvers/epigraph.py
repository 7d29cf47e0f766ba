r"""Several uncertain impacts: the worst case over a scenario tree, by sequential quadratic programming in
epigraph form, and the tree's policy written as one trajectory with feedback gains.

**The problem.** Reset nodes m_1 < … < m_R carry disturbance sets D_j = conv{d_j,1 … d_j,v_j}, independent from
one impact to the next. A scenario (leaf) ℓ = (i_1 … i_R) takes vertex i_j at reset j: L = Π v_j leaves, in the
order of :meth:`rh_ddp.problem.DisturbanceSet.product` (the first reset slowest). A *branch* at level j is a
prefix (i_1 … i_j): the nodes between m_j and m_{j+1} that every leaf below it shares. A convex cost's worst case
over D_1 × … × D_R is at the leaves, so the objective is

.. math::  \min_\pi \max_\ell J_\ell(\pi),

the minimum over policies that may adapt to the disturbances seen so far. The solver's iterate is a *tree
policy*: on each branch b its own reference (x̄_b, ū_b) and gains K_b, u = ū_b + K_b (x ⊖ x̄_b). The result is
one trajectory with gains (the compression below).

**Why not the log-sum-exp at each reset.** Nesting the paper's robust update (eqs. 17–24) reset by reset about
the worst leaf stops far from the tree optimum (the double integrator with resets at 400 and 800,
docs/double-integrator.md): between the resets the branches want different feed-forwards, and the worst leaf's
quadratic cannot say so. A tree policy with the log-sum-exp at each reset gets closer and then crawls: at the first
reset the softmax is unbalanced and its curvature term grows with α, so the step shrinks as α grows.
The epigraph form needs no α: it is the α → ∞ limit, held exactly by a small QP over the leaves' weights.

**One iteration** (the minimax SQP of Han and Polak; Gauss–Newton Hessians, as everywhere in this package):

.. math::  \min_{\delta\pi,\,t}\; t + \tfrac12 \delta\pi^\top H \delta\pi \quad\text{s.t.}\quad
           J_\ell + g_\ell^\top \delta\pi \le t \;\;\forall \ell
           \qquad\Longleftrightarrow\qquad
           \max_{\lambda \in \Delta_L} \lambda^\top J - \tfrac12 \lambda^\top M \lambda, \quad M = G^\top H^{-1} G.

In DDP coordinates the variables are the feed-forwards κ_k of every control node of every branch, δu = κ + K δx.
K are the Riccati gains of the tree weighted by λ_H (the last iteration's λ, uniform at the start): along branch
b the stage Hessians are weighted by w_b = Σ_{ℓ below b} λ_H,ℓ, the terminal one of leaf ℓ by λ_H,ℓ, and at a
reset a parent's V_xx is the sum of its children's P_xᵀ V_xx P_x, each child's reset Jacobian at its own d. With
these gains H is block diagonal in κ, blocks Q_uu + μI. The gradient of leaf ℓ's cost, g_ℓ, is the closed-loop
recursion of eq. (6) with V_x^(ℓ) = Q_x^(ℓ) + Kᵀ Q_u^(ℓ) along the branches on ℓ's path (zero elsewhere), so

.. math::  \kappa^{(\ell)}_k = -(Q_{uu,k} + \mu I)^{-1} Q_{u,k}^{(\ell)}, \qquad
           M_{\ell m} = \textstyle\sum_k Q_{u,k}^{(\ell)\top} (Q_{uu,k} + \mu I)^{-1} Q_{u,k}^{(m)},

one backward pass with one right-hand side per leaf below each branch. The QP over the simplex is solved exactly
(:func:`rh_ddp.solvers.simplex_qp.simplex_qp`, an active-set method), the step is κ = Σ_ℓ λ*_ℓ κ^(ℓ) on each
branch, and the model's decrease of the worst case is Δ = max_ℓ J_ℓ − (λ*ᵀJ − ½ λ*ᵀMλ*) ≥ 0.

**Line search**: the tree policy rolled out with ε κ under every leaf; the first ε = 1, c, c², … with
max_ℓ J_ℓ(ε) ≤ max_ℓ J_ℓ − b ε Δ is accepted (the model's worst case is convex in ε, so its decrease at ε is at
least εΔ). No step: μ is raised (Levenberg–Marquardt) and the backward pass redone. Converged when Δ ≤ tol·(1+|J|).

**What of Theorem 1 holds.** Theorem 1 bounds how much one step can raise the true worst case under the
log-sum-exp surrogate (log v / α). Here the line search compares the true worst case itself, so every accepted
step lowers it, by at least b ε Δ, with no α and no β. A point where Δ = 0 is a stationary point of the minimax
(0 is in the convex hull of the active leaves' gradients); on a convex problem (linear dynamics and resets,
convex costs) it is the tree optimum.

**Compression into one trajectory with gains.** The returned policy is the worst leaf's trajectory (x̄, ū) with
gains K_k = K_w,k + (ΔU − K_w,k ΔX) ΔX⁺, where ΔX, ΔU stack the other branches' states x_b,k ⊖ x̄_k and controls
u_b,k − ū_k at node k (one row a branch alive at k) and ⁺ is the pseudo-inverse: the minimum-norm change of the
worst branch's own gains that gives every other branch its own control at its own state. When the offsets are
linearly independent (at most ndx + 1 branches between two resets, always so for a scalar disturbance with two
vertices) the one policy reproduces every leaf of the tree exactly, through nonlinear dynamics too; after the last
reset of a linear-quadratic problem every leaf follows the same affine law, so any number of leaves is reproduced.
Otherwise the gains are a least-squares fit, and the result reports the compressed policy's own worst case
(closed loop, under every leaf), with the tree's in the message. The fit is truncated where the offsets are nearly
dependent (pinv's rcond, the best of a few on the leaves and on points inside the disturbance sets): an exact fit
through nearly dependent offsets reproduces every leaf with gains that throw a disturbance between them far off.
Of fits that tie there (the worst case at the worst leaf, whose cost no gain changes), the one that changes the
worst leaf's own gains least: what the fit adds beyond them the objective does not ask for.

**Or the tree's own policy, adapting to the impact** (``SolverOptions.policy``, :mod:`rh_ddp.adaptive_policy`):
"adaptive" returns every branch's reference and gains, blended after each uncertain reset by the post-impact state
the robot measures (at the leaves it is the tree iterate itself); "auto" returns it only where the compression does
more than ``adaptive_policy.AUTO_MARGIN`` worse on the check scenarios, or breaks the step constraints on the
leaves beyond their tolerance where the adaptive policy holds them, and the message gives both numbers.

**Step constraints** (a switching surface before each touchdown, a swing height between them, terminal
equalities) enter by the augmented
Lagrangian of :mod:`rh_ddp.constraints`, with one multiplier per constraint and per branch
(:class:`TreeLagrangian`): a constraint at step s is a term φ_b(x_s) of every leaf below the branch b that holds
x_s, added to those leaves' gradients and, weighted by w_b, to the branch's Hessian; an outer loop updates
λ_b ← λ_b + ρ g(x_b) and ρ, keeping the tree iterate from one outer iteration to the next.

**One uncertain reset** is a tree of one level, planned here by default (``SolverOptions.robust_model``
"epigraph"; "lse" asks for the paper's log-sum-exp, :mod:`rh_ddp.solvers.lse`, whose reset model expands every
vertex about the worst one and stalls where two vertices tie). Here each vertex is expanded along its own rollout
and the max is held exactly.

**A nominal weight** w (``SolverOptions.nominal_weight``) makes the objective (1 − w) max_ℓ J_ℓ + w J_0: d = 0 joins
each uncertain reset's vertices (:func:`with_nominal_leaves`), its leaf is weighed w outside the max
(:class:`TreeObjective`), and the QP's weights become (1 − w)λ on the vertex leaves and w on the nominal one.

**Never worse than the start**: if no compression does better than the warm start on the check scenarios (with
the constraints held as well), the warm start is returned, failed, with the reason.

**Control bounds** (Box-DDP, as in :mod:`rh_ddp.solvers.lse`): at a node where a branch's control is at a bound and the
leaves' λ_H-weighted gradient pushes it out, that component is clamped: zero gain row and feed-forwards, and
Q_uu + μI, the κ^(ℓ) and M restricted to the free components (:func:`rh_ddp.kernels.tree_sweep`). Every rollout
clamps what a step asks beyond the bounds, so the line search compares the worst case of what is executed.

Each leaf's derivatives are taken only where it stands for
its branch (from the reset before the first level at which it is its branch's first leaf), so the shared parts of
the tree are differentiated once.
"""

from __future__ import annotations

import math
import time
from functools import cache
from math import prod

import numpy as np

from ..adaptive_policy import AUTO_MARGIN, ImpactAdaptivePolicy
from ..constraints import AugmentedLagrangian
from ..derivatives import NonFinite, ProblemDerivatives
from ..errors import OptionError, ShapeError
from ..problem import DisturbanceSet, HybridProblem, ResetNode, StageNode, unsupported_node
from ..riccati import ControlBox
from ..rollout import LinearQuadraticRollout, Policy, first_non_finite, hold_finite, simulate, trajectory_costs
from .base import (IterationInfo, Iterate, LevenbergMarquardt, SolveResult, SolverOptions, SolverStatus,
                   armijo_line_search, augmented_lagrangian_loop, executed_outcome, line_search_stopped,
                   with_constraint_merit)
from .options import REDUCED_NO_ADAPTIVE, REDUCED_NO_NOMINAL_WEIGHT
from .simplex_qp import simplex_qp

__all__ = ["COMPRESSION_RCONDS", "COMPRESSION_TIE", "ScenarioTree", "ScenarioTreeSolver", "TreeLagrangian",
           "TreeObjective", "least_changed", "with_nominal_leaves"]

#: Objectives of two compressions within this fraction of each other are a tie (:func:`least_changed`).
COMPRESSION_TIE = 1e-9


def least_changed(candidates) -> int:
    """The index of the compression :meth:`ScenarioTreeSolver.compress` keeps, of ``candidates`` [(objective, how
    far its gains are from the worst leaf's own, Frobenius)] in the order tried: the least objective, and of those
    within :data:`COMPRESSION_TIE` of it the least change of the gains, the first tried among equal changes."""
    best = min(value for value, _ in candidates)
    tied = [i for i, (value, _) in enumerate(candidates) if value <= best + COMPRESSION_TIE * abs(best)]
    return min(tied, key=lambda i: candidates[i][1])


#: The truncations of the compression's gain fit tried (relative singular values of the branches' offsets at a
#: node, numpy.linalg.pinv's rcond), most exact first; ScenarioTreeSolver.compress keeps the best on its checks.
COMPRESSION_RCONDS = (1e-12, 1e-8, 1e-6, 1e-4, 1e-3, 1e-2, 1e-1)
_HESSIAN_WEIGHT_FLOOR = 1e-6  # λ_H's floor, relative to 1/L: a branch no leaf weighs still has a positive Q_uu


@cache
def _kernels():
    """:mod:`rh_ddp.kernels`, imported by the first solve (numba with it, not by ``import rh_ddp``) and then kept:
    an import statement in a branch's sweep would cost a part of a short sweep."""
    from .. import kernels

    return kernels


class ScenarioTree:
    """The leaves and branches of a problem's uncertain resets: ``junctions`` (steps m_1 < … < m_R), ``sizes``
    (v_j), ``paths`` (L, R), the vertex each leaf takes at each reset, and for each level j = 0 … R its node range
    [start, end) and its branches: the leaves that share a prefix (i_1 … i_j), consecutive.

    By default every combination of vertices is a leaf (L = Π v_j, the first reset slowest, as
    :meth:`rh_ddp.problem.DisturbanceSet.product`). With ``paths`` only those combinations are (a *reduced* tree,
    :mod:`rh_ddp.solvers.active_leaves`): distinct rows, sorted lexicographically, so that each branch is still a
    run of consecutive leaves; a branch then holds as many leaves as the paths that share its prefix.

    With ``copies`` c > 1 (the starts of an initial-state box, :mod:`rh_ddp.initial_state_box`) each impact leaf is
    c consecutive rows, one a start x0 ⊕ δ, the first δ = 0: the rows of a leaf are no branch of their own (they
    share every law of the leaf's branches), so the branches and ``num_leaves`` count rows and the levels are
    unchanged."""

    def __init__(self, problem: HybridProblem, copies: int = 1, paths=None):
        uncertain = problem.uncertain_resets
        self.junctions = [seg.lo for seg in uncertain]
        self.sizes = [seg.node.disturbances.num_vertices for seg in uncertain]
        self.copies = int(copies)
        R = len(uncertain)
        self.reduced = paths is not None
        self.paths = every_path(self.sizes) if paths is None else checked_paths(paths, self.sizes)
        #: each leaf's row in the full product (its index among DisturbanceSet.product's vertices)
        self.index = np.ravel_multi_index(self.paths.T, self.sizes) if R else np.zeros(1, dtype=int)
        self.num_leaves = len(self.paths) * self.copies
        rows = np.repeat(self.paths, self.copies, axis=0)
        #: branch_of[j][row]: the branch at level j that holds the row
        self.branch_of = []
        self._branches = []
        for j in range(R + 1):
            prefix = rows[:, :j]
            starts = np.flatnonzero(np.r_[True, np.any(prefix[1:] != prefix[:-1], axis=1)])
            self._branches.append([slice(int(a), int(b)) for a, b in zip(starts, np.r_[starts[1:], len(rows)])])
            self.branch_of.append(np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, len(rows)])))
        starts = [0] + [m + 1 for m in self.junctions]
        ends = self.junctions + [problem.horizon]
        self.levels = list(zip(starts, ends))
        self.segments = [[seg for seg in problem.segments if seg.lo >= lo and seg.hi <= hi]
                         for lo, hi in self.levels]

    def level_of_state(self, step: int) -> int:
        """The level whose branches own state x_step: start ≤ step ≤ end (the state before an uncertain reset
        belongs to the branch that ends there)."""
        for level, (lo, hi) in enumerate(self.levels):
            if lo <= step <= hi:
                return level
        raise ValueError(f"no level holds state {step}")

    def branches(self, level: int) -> list[slice]:
        """The leaves of each branch at ``level``, as slices of consecutive leaves."""
        return self._branches[level]

    def first_level(self, row: int) -> int:
        """The first level at which ``row`` is its branch's first row (0 for the first row of all)."""
        return next(j for j, of in enumerate(self.branch_of)
                    if self._branches[j][of[row]].start == row)

    def children(self, level: int) -> list[list[int]]:
        """For each branch at ``level`` − 1, the branches at ``level`` below it, in order."""
        out = [[] for _ in self._branches[level - 1]]
        for b, leaves in enumerate(self._branches[level]):
            out[self.branch_of[level - 1][leaves.start]].append(b)
        return out

    def combine(self, level: int, per_leaf: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """Σ_{r in the branch of ℓ} λ_r per_leaf[r], for every leaf ℓ, over the nodes of ``level``."""
        lo, hi = self.levels[level]
        part = per_leaf[:, lo:hi]
        branches = self._branches[level]
        s = branches[0].stop
        if all(leaves.stop - leaves.start == s for leaves in branches):  # every branch alike: one reshape
            G = len(branches)
            weighted = (lam.reshape(G, s, *([1] * (part.ndim - 1))) * part.reshape(G, s, *part.shape[1:])).sum(axis=1)
            return np.repeat(weighted, s, axis=0)
        out = np.empty_like(part)
        for leaves in branches:
            shape = (leaves.stop - leaves.start,) + (1,) * (part.ndim - 1)
            out[leaves] = (lam[leaves].reshape(shape) * part[leaves]).sum(axis=0)
        return out


def every_path(sizes) -> np.ndarray:
    """Every combination of vertices (Π v_j, R): the full tree's leaves, the first reset slowest."""
    if not sizes:
        return np.zeros((1, 0), dtype=int)
    return np.array(np.meshgrid(*[np.arange(v) for v in sizes], indexing="ij")).reshape(len(sizes), -1).T


def checked_paths(paths, sizes) -> np.ndarray:
    """``paths`` as an int array (L, R) of a reduced tree, refused unless each row picks a vertex of each reset and
    the rows are distinct and sorted (the branches must be runs of consecutive leaves)."""
    paths = np.asarray(paths)
    R = len(sizes)
    if paths.ndim != 2 or paths.shape[1] != R or len(paths) == 0 or not np.issubdtype(paths.dtype, np.integer):
        raise ShapeError(f"a reduced tree's paths must be a non-empty integer array (leaves, {R}), one vertex index "
                         f"per uncertain reset; got shape {paths.shape}.")
    if np.any(paths < 0) or np.any(paths >= np.asarray(sizes)[None, :]):
        raise ShapeError(f"a reduced tree's paths pick vertex indices outside the resets' sets of {list(sizes)} "
                         f"vertices.")
    index = np.ravel_multi_index(paths.T, sizes)
    if np.any(np.diff(index) <= 0):
        raise ShapeError("a reduced tree's paths must be distinct and sorted (the first reset slowest).")
    return paths.astype(int)


class TreeLagrangian(AugmentedLagrangian):
    """The augmented Lagrangian of step constraints on a scenario tree (:mod:`rh_ddp.constraints`), with one
    multiplier per constraint *and per branch*: a constraint at step s acts on the state x_s of every branch at the
    level that holds s, and each branch meets it at its own state (the second touchdown of a gait happens after a
    different first impact on each branch). ``lams[i]`` is (branches, ng)."""

    def __init__(self, problem: HybridProblem, tree: ScenarioTree, options=None):
        super().__init__(problem, options)
        self.tree = tree
        self.levels = [tree.level_of_state(step) for step, _ in self.terms]
        self.lams = [np.zeros((len(tree.branches(j)), c.ng)) for j, (_, c) in zip(self.levels, self.terms)]

    def values(self, X: np.ndarray, leaves=None) -> np.ndarray:
        """Σ φ over the terms for the rollouts X (b, n+1, nx) of the given leaves (default: every leaf, in order),
        each with its branch's multipliers."""
        total = np.zeros(X.shape[0])
        leaves = np.arange(X.shape[0]) if leaves is None else np.asarray(leaves)
        for (step, c), level, lam in zip(self.terms, self.levels, self.lams):
            branch = self.tree.branch_of[level][leaves]
            with np.errstate(all="ignore"):
                g = np.array([c.value(x) for x in X[:, step]])
                total += np.einsum("bi,bi->b", g, lam[branch]) + 0.5 * self.rho * np.einsum("bi,bi->b", g, g)
        return total

    def add_to_branch(self, step: int, branch: int, x, V_x_rows, V_xx, weight: float):
        """φ at ``step`` of one branch added to each of its leaves' gradients (rows of V_x_rows) and, weighted by
        the branch's weight, to its Hessian; new arrays."""
        for (s, c), level, lam in zip(self.terms, self.levels, self.lams):
            if s == step:
                g, G = c.value(x), c.jacobian(x)
                V_x_rows = V_x_rows + (G.T @ (lam[branch] + self.rho * g))[None, :]
                V_xx = V_xx + weight * self.rho * G.T @ G
        return np.ascontiguousarray(V_x_rows), np.ascontiguousarray(V_xx)

    def resume(self, lams, rho: float) -> None:
        """Start from a warm start's multipliers: each λ (branches, ng) as it is, or (ng,) — one multiplier for
        every branch, a plan without the tree's — copied to each branch; ρ raised to the warm start's. Multipliers
        of another problem's constraints (other sizes) are left out."""
        if len(lams) != len(self.lams):
            return
        given = [np.asarray(lam, dtype=float) for lam in lams]
        if any(lam.shape not in (own.shape, own.shape[1:]) for lam, own in zip(given, self.lams)):
            return
        self.lams = [np.broadcast_to(lam, own.shape).copy() for lam, own in zip(given, self.lams)]
        self.rho = max(self.rho, float(rho))

    def update(self, X: np.ndarray, previous_violation: float) -> None:
        """λ_b ← λ_b + ρ g(x_b) for every branch b (its first leaf's state), then raise ρ if the violation did not
        fall by the factor ``violation_decrease``."""
        for i, ((step, c), level) in enumerate(zip(self.terms, self.levels)):
            for b, leaves in enumerate(self.tree.branches(level)):
                self.lams[i][b] = self.lams[i][b] + self.rho * c.value(X[leaves.start, step])
        if self.violation(X) > self.options.violation_decrease * previous_violation:
            self.rho = min(self.rho * self.options.rho_growth, self.options.rho_max)


def with_nominal_leaves(problem: HybridProblem) -> HybridProblem:
    """The problem with d = 0 (the nominal disturbance) added as a last vertex of each uncertain reset's set, so
    that the scenario tree has a nominal leaf (and, with several resets, leaves that mix the nominal and the
    vertices; all of them inside D)."""
    nodes = [ResetNode(node.reset, DisturbanceSet(np.vstack([node.disturbances.vertices,
                                                             np.zeros((1, node.disturbances.nd))])))
             if not node.has_control and node.disturbances.num_vertices > 1 else node for node in problem.nodes]
    return problem.with_nodes(nodes)


class TreeObjective:
    """What the tree minimises: (1 − w) max_{ℓ ∈ S} J_ℓ + w J_0, S the leaves that combine vertices of every
    uncertain reset, 0 the nominal leaf (``nominal`` None and w = 0: the worst case alone)."""

    def __init__(self, in_max: np.ndarray, nominal: int | None = None, weight: float = 0.0):
        self.in_max = np.flatnonzero(in_max)
        self.nominal = nominal
        self.weight = float(weight) if nominal is not None else 0.0

    @classmethod
    def of(cls, sizes, weight: float) -> "TreeObjective":
        """For a tree whose resets have ``sizes`` leaves each; with ``weight`` > 0 the last of each reset's is the
        nominal d = 0 (:func:`with_nominal_leaves`), else every leaf is a vertex combination."""
        if weight <= 0.0:
            return cls(np.ones(prod(sizes), dtype=bool))
        index = np.array(np.meshgrid(*[np.arange(v) for v in sizes], indexing="ij")).reshape(len(sizes), -1)
        last = np.array(sizes)[:, None] - 1
        return cls(np.all(index < last, axis=0), int(np.flatnonzero(np.all(index == last, axis=0))[0]), weight)

    def repeated(self, leaves: int, copies: int) -> "TreeObjective":
        """The same objective over ``leaves`` leaves of ``copies`` consecutive rows each (:class:`ScenarioTree`):
        every row of a leaf in S is in the max; the nominal leaf's first row (δ = 0) is the nominal one."""
        mask = np.zeros(leaves, dtype=bool)
        mask[self.in_max] = True
        nominal = None if self.nominal is None else self.nominal * copies
        return TreeObjective(np.repeat(mask, copies), nominal, self.weight)

    def worst(self, costs: np.ndarray) -> int:
        return int(self.in_max[np.argmax(costs[self.in_max])])

    def value(self, costs: np.ndarray) -> float:
        worst = float(np.max(costs[self.in_max]))
        if self.nominal is None:
            return worst
        return (1.0 - self.weight) * worst + self.weight * float(costs[self.nominal])

    def weights(self, M: np.ndarray, costs: np.ndarray) -> np.ndarray:
        """The QP's leaf weights μ (L,) at which the model's objective is least: μ = (1 − w)λ on S, w on the
        nominal leaf, λ = argmax over the simplex of λ'c − ½λ'M_SSλ with c = (J_S − w M_S0)/(1 − w) (the dual of
        min (1 − w) max_S (J + gᵀδ) + w (J_0 + g_0ᵀδ) + ½δᵀHδ, M = GᵀH⁻¹G)."""
        S, w = self.in_max, self.weight
        mu = np.zeros(len(costs))
        if self.nominal is None:
            mu[S] = simplex_qp(M[np.ix_(S, S)], costs[S])
            return mu
        c = (costs[S] - w * M[S, self.nominal]) / (1.0 - w)
        mu[S] = (1.0 - w) * simplex_qp(M[np.ix_(S, S)], c)
        mu[self.nominal] += w
        return mu


class _TreeIterate(Iterate):
    """A tree iterate whose J is the tree's objective (:class:`TreeObjective`) and w its worst leaf in S."""

    def __init__(self, X, U, costs, objective: TreeObjective):
        self.objective = objective
        super().__init__(X, U, costs)

    @property
    def costs(self) -> np.ndarray:
        return self._costs

    @costs.setter
    def costs(self, value) -> None:
        value = np.asarray(value, dtype=float)
        self._costs = np.where(np.isnan(value), np.inf, value)
        self._w = self.objective.worst(self._costs)
        self._J = self.objective.value(self._costs)


class ScenarioTreeSolver(LevenbergMarquardt):
    """Minimax over a scenario tree (the module docstring): ``solve(warm)`` from a warm-start policy returns a
    :class:`rh_ddp.solvers.base.SolveResult` whose policy is one trajectory with gains and whose costs are that policy's
    closed-loop costs under every leaf (``vertices`` are the leaves, ``vertex_costs`` their costs).

    ``paths`` (L, R): a reduced tree, only those combinations of the resets' vertices as leaves (:class:`ScenarioTree`;
    :mod:`rh_ddp.solvers.active_leaves` chooses them); its result is one trajectory with gains, and it takes no
    nominal weight (the nominal leaf is not a combination of vertices). ``warm_fallback`` False: the compressed policy is returned even where the warm start does better on the check
    scenarios (the caller keeps the best of several solves over every leaf)."""

    def __init__(self, problem: HybridProblem, options=None, callbacks=(), constraint_options=None, paths=None,
                 warm_fallback: bool = True):
        self.options = options or SolverOptions()
        if paths is not None and self.options.nominal_weight > 0:
            raise OptionError(REDUCED_NO_NOMINAL_WEIGHT)
        if paths is not None and self.options.policy == "adaptive":
            raise OptionError(REDUCED_NO_ADAPTIVE)
        self.given_problem = problem
        self.warm_fallback = warm_fallback  # return the warm start where it does better (False: the caller judges)
        if self.options.nominal_weight > 0:  # a nominal leaf beside the vertices (TreeObjective)
            problem = with_nominal_leaves(problem)
        self.problem = problem
        self.callbacks = list(callbacks)
        # an initial-state box: every impact leaf rolled out from each start x0 ⊕ δ (δ = 0 first), one row each,
        # under the leaf's laws (rh_ddp.initial_state_box): rows, not branches
        box = problem.x0_box
        self.deltas = box.starts() if box is not None else np.zeros((1, problem.ndx))
        C = self.copies = len(self.deltas)
        self.leaf_tree = ScenarioTree(problem, paths=paths)
        self.tree = ScenarioTree(problem, C, paths)
        objective = (TreeObjective(np.ones(self.leaf_tree.num_leaves, dtype=bool)) if paths is not None else
                     TreeObjective.of(self.tree.sizes, self.options.nominal_weight))
        self.objective = objective.repeated(self.leaf_tree.num_leaves, C)
        # step constraints (a touchdown on every branch): the augmented Lagrangian, one multiplier per branch, held
        # on each leaf's own row (δ = 0): a start off x0 cannot also meet a time-triggered switching surface
        self.terms = TreeLagrangian(problem, self.leaf_tree, constraint_options) if problem.constraints else None
        self.leaves = np.repeat(problem.scenario_vertices()[self.leaf_tree.index], C, axis=0)  # (rows, nd): each d
        self.row_deltas = np.tile(self.deltas, (self.leaf_tree.num_leaves, 1))
        self.row_starts = None if C == 1 else problem.start_states(self.row_deltas)
        self.ref_rows = np.arange(0, self.tree.num_leaves, C)         # each leaf's own row (δ = 0)
        self.mu = self.options.reg_init
        L = self.tree.num_leaves
        self.lam = np.full(L, 1.0 / L)                 # λ*, the QP's leaf weights (Hessian weights of the next pass)
        self.derivatives = ProblemDerivatives(problem)  # the shared derivatives layer (rh_ddp.derivatives), any d
        self._fast = LinearQuadraticRollout.for_problem(problem)
        self._box = ControlBox.of(problem.u_bounds, problem.horizon, problem.nu)  # Box-DDP in tree_sweep
        self.kappas = np.zeros((L, problem.horizon, problem.nu))  # each leaf's copy of its branches' last step
        self.history = []
        self.tree_worst_cost = math.inf      # the tree policy's worst case at the end of solve (before compression)
        self._warm: Policy | None = None     # the warm start: what one trajectory with gains must do better than
        self._derivatives_of, self._derivatives = None, None  # every leaf's derivatives along one tree iterate
        self._rows = (None, None)  # with an initial-state box: each row's law Jacobian and free controls (start_rows)
        # the first node whose derivatives each leaf supplies: a leaf stands for its branch from the first level at
        # which it is the branch's first leaf (from the reset node before that level), the shared part before it is
        # another leaf's
        # (a row of a start δ ≠ 0 follows its leaf: it shares its states with the same start's row of the branch's
        # first leaf up to the same reset)
        first_level = [self.leaf_tree.first_level(leaf) for leaf in range(self.leaf_tree.num_leaves)]
        self.first_node = [0 if first_level[row // C] == 0 else self.tree.junctions[first_level[row // C] - 1]
                           for row in range(L)]

    # -- rollouts ----------------------------------------------------------------------------------------------
    def rollout(self, refs_X, refs_U, Ks, kappas=None, eps: float = 0.0):
        """Every leaf's rollout under its own branches' policy, from each start (its rows: the references are its
        δ = 0 row's); (X, U, costs)."""
        p = self.problem
        L, C = self.tree.num_leaves, self.copies
        X = np.empty((L, p.horizon + 1, p.nx))
        U = np.empty((L, p.horizon, p.nu))
        costs = np.empty(L)
        for row in self.ref_rows:
            rows = slice(row, row + C)
            policy = Policy(refs_X[row], refs_U[row], Ks[row])
            kap = None if kappas is None else kappas[row]
            ds = self.leaves[rows]
            starts = None if self.row_starts is None else self.row_starts[rows]
            if self._fast is not None:
                Xl, Ul, cl = self._fast(policy, ds, kap, eps, starts)
            else:
                Xl, Ul = simulate(p, policy, ds, kap, eps, starts)
                cl = trajectory_costs(p, Xl, Ul)
            X[rows], U[rows], costs[rows] = Xl, Ul, cl
        if self.terms:  # the merit: eq. (2) plus the constraints' φ, each leaf with its branches' multipliers
            costs = with_constraint_merit(costs, X, self._constraint_terms)
        return _TreeIterate(X, U, costs, self.objective)

    def _constraint_terms(self, X: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """The constraints' φ of the rollouts X of the given rows: on each leaf's own row (δ = 0), with its
        branches' multipliers; zero on the rows of other starts."""
        out = np.zeros(len(rows))
        own = rows % self.copies == 0
        if own.any():
            out[own] = self.terms.values(X[own], rows[own] // self.copies)
        return out

    def own_rows(self, X: np.ndarray) -> np.ndarray:
        """The rows of X (one a row of the tree) that the step constraints are held on: each leaf's δ = 0 row."""
        return X[self.ref_rows]

    # -- backward pass -----------------------------------------------------------------------------------------
    def backward_pass(self, it) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Gains K (L, n, nu, ndx, one copy a leaf), per-leaf feed-forwards κ^(ℓ) (L, n, nu) and M (L, L) at the
        current μ; None if some Q_uu + μI is not positive definite."""
        p, tree = self.problem, self.tree
        L, n, nu, ndx = tree.num_leaves, p.horizon, p.nu, p.ndx
        if self._derivatives_of is not it:  # once per iterate, not again at each μ or after a rejected step
            self._derivatives = [self.derivatives.along(it.X[l], it.U[l], self.leaves[l], lo=self.first_node[l])
                                 for l in range(L)]
            self._rows = self.start_rows(it)
            self._derivatives_of = it
        der = self._derivatives
        C = self.copies
        lam = np.maximum(self.lam, _HESSIAN_WEIGHT_FLOOR / L)
        lam = lam / lam.sum()
        V_x = np.array([d.V_x for d in der], dtype=float)                          # (L, ndx): one gradient a row
        # one Hessian a branch at level R (a leaf: its rows' weights on its own row's Hessian, Gauss-Newton)
        V_xx = np.array([float(lam[r:r + C].sum()) * der[r].V_xx for r in self.ref_rows], dtype=float)
        terms = self.terms
        if terms:  # terminal constraints, each leaf its own branch at the last level (on its own row)
            for leaf, r in enumerate(self.ref_rows):
                V_x[r:r + 1], V_xx[leaf] = terms.add_to_branch(n, leaf, it.X[r, n], V_x[r:r + 1], V_xx[leaf],
                                                               float(lam[r:r + C].sum()))
        Ks = np.zeros((L, n, nu, ndx))
        kap = np.zeros((L, n, nu))
        M = np.zeros((L, L))
        for level in range(len(tree.levels) - 1, -1, -1):
            for b, leaves in enumerate(tree.branches(level)):
                # the derivatives of the branch's first leaf from each start: row r of the branch takes start r % C
                d, w = der[leaves.start:leaves.start + C], float(lam[leaves].sum())
                Vx, Vxx = np.ascontiguousarray(V_x[leaves]), np.ascontiguousarray(V_xx[b])
                for seg in reversed(tree.segments[level]):
                    backward, _ = self.node_steps(seg.node)
                    value = backward(seg, d, leaves, w, Vx, Vxx, it.U[leaves.start], lam, (Ks, kap, M))
                    if value is None:
                        return None
                    Vx, Vxx = value
                    if terms:  # a constraint on the branch's x at the segment's start (a switching surface before
                        # a certain reset, a swing height between resets), on its leaves' own rows
                        own, Vxx = terms.add_to_branch(seg.lo, b, it.X[leaves.start, seg.lo], Vx[::C], Vxx, w)
                        Vx = np.ascontiguousarray(Vx)
                        Vx[::C] = own
                V_x[leaves], V_xx[b] = Vx, Vxx
            if level > 0:  # the uncertain reset before this level: each child through its own reset Jacobian
                m = tree.junctions[level - 1]
                children = tree.branches(level)
                P = [der[leaves.start].resets[m][0] for leaves in children]
                of = tree.branch_of[level]
                for row in range(L):  # each row through its own start's reset Jacobian
                    V_x[row] = der[children[of[row]].start + row % C].resets[m][0].T @ V_x[row]
                V_xx = np.array([sum(P[c].T @ V_xx[c] @ P[c] for c in below) for below in tree.children(level)])
                if terms:  # a switching surface on each parent branch's state before this reset
                    for q, leaves in enumerate(tree.branches(level - 1)):
                        own = V_x[leaves][::C]
                        own, V_xx[q] = terms.add_to_branch(m, q, it.X[leaves.start, m], own, V_xx[q],
                                                           float(lam[leaves].sum()))
                        V_x[leaves.start:leaves.stop:C] = own
        return Ks, kap, M

    def start_rows(self, it):
        """With an initial-state box, each row's (∂(x ⊖ x̄)/∂x (L, n, ndx, ndx) at its states, x̄ its leaf's own
        row's, and where its control is free, not at a bound, (L, n, nu)): what the law u = ū + K (x ⊖ x̄) does on
        a row away from its reference (:func:`rh_ddp.kernels.tree_sweep`); (None, None) without a box."""
        if self.copies == 1:
            return None, None
        p, C = self.problem, self.copies
        L, n = self.tree.num_leaves, p.horizon
        J = np.zeros((L, n, p.ndx, p.ndx))
        J[:] = np.eye(p.ndx)
        jacobian = getattr(p.state, "Jdifference", None)
        if jacobian is not None:
            for row in range(L):
                if row % C:
                    ref = row - row % C
                    for k in range(n):
                        J[row, k] = jacobian(it.X[ref, k], it.X[row, k])[1]
        free = np.ones((L, n, p.nu), dtype=bool)
        if p.u_bounds is not None:
            lo, hi = p.u_bounds
            free = (it.U != lo[None]) & (it.U != hi[None])
            free[self.ref_rows] = True  # (a reference row's bounds: Box-DDP's clamping)
        return np.ascontiguousarray(J), np.ascontiguousarray(free)

    def node_steps(self, node):
        """The one place this solver matches on node kinds: (the backward step, the compression step) it takes at
        ``node`` inside a branch. A node of a type derived from a kind gets that kind's steps; one of no known kind
        is refused with :func:`rh_ddp.problem.unsupported_node`'s sentence, as :class:`rh_ddp.solvers.lse.DDPSolver`
        refuses it."""
        match node:
            case StageNode():
                return self.stage_backward, self.stage_compression
            case ResetNode():
                return self.reset_backward, self.reset_compression
        raise unsupported_node(node)

    def stage_backward(self, seg, der, leaves: slice, weight: float, Vx, Vxx, us, lam, out):
        """The tree's Riccati recursion over a stage segment of one branch (:func:`rh_ddp.kernels.tree_sweep`,
        Box-DDP about the branch's controls ``us``): fills the branch's rows of (Ks, κ^(ℓ), M) = ``out`` and
        updates Vx (its leaves' gradients) and Vxx (the branch's Hessian, weighted by ``weight``) in place; None if
        some Q_uu + μI is not positive definite."""
        k = _kernels()
        p, box = self.problem, self._box
        Ks, kap, M = out
        first = der[0]
        # each start's first-order terms, (starts, n, ...); the Hessians are the δ = 0 row's (Gauss-Newton)
        l_x, l_u, f_x, f_u = (getattr(first, name)[None] if len(der) == 1 else
                              np.ascontiguousarray(np.stack([getattr(d, name) for d in der]))
                              for name in ("l_x", "l_u", "f_x", "f_u"))
        J, free = self._rows
        if k.tree_sweep(l_x, l_u, first.l_xx, first.l_uu, first.l_ux, f_x, f_u, weight, Vx, Vxx, seg.lo, seg.hi,
                        self.mu, Ks, kap, M, leaves.start, us, box.lower, box.upper, box.bounded_nodes(),
                        lam[leaves], k.dims(p.ndx), k.dims(p.nu), None if J is None else J[leaves],
                        None if free is None else free[leaves]) >= 0:
            return None
        return Vx, Vxx

    def reset_backward(self, seg, der, leaves: slice, weight: float, Vx, Vxx, us, lam, out):
        """A reset with D = {0} inside a branch (the uncertain ones are the tree's junctions): eq. (11), each row's
        gradient through its own start's Jacobian."""
        P_x = der[0].resets[seg.lo][0]
        C = len(der)
        Vx_new = np.empty_like(Vx)
        for c in range(C):
            Vx_new[c::C] = Vx[c::C] @ der[c].resets[seg.lo][0]
        return np.ascontiguousarray(Vx_new), np.ascontiguousarray(P_x.T @ Vxx @ P_x)

    def stage_compression(self, seg, it, others: list, xs, us, K, rcond: float) -> None:
        """The gains of the compressed policy over a stage segment (:meth:`compress`), corrected in place by the
        minimum-norm change that gives the branches ``others`` (a first leaf each) their own controls."""
        ks = slice(seg.lo, seg.hi)
        dX = self.problem.state.difference(xs[None, ks], it.X[others, ks]).transpose(1, 0, 2)  # (T, B-1, ndx)
        dU = (it.U[others, ks] - us[None, ks]).transpose(1, 0, 2)                             # (T, B-1, nu)
        resid = dU - dX @ K[ks].transpose(0, 2, 1)
        K[ks] = K[ks] + resid.transpose(0, 2, 1) @ np.linalg.pinv(dX.transpose(0, 2, 1), rcond=rcond)

    def reset_compression(self, seg, it, others: list, xs, us, K, rcond: float) -> None:
        """A reset node has no control, so no gains to fit."""

    def step_of(self, kap: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """Each leaf's copy of its branches' step κ = Σ_ℓ λ_ℓ κ^(ℓ) (L, n, nu)."""
        out = np.zeros_like(kap)
        for level, (lo, hi) in enumerate(self.tree.levels):
            out[:, lo:hi] = self.tree.combine(level, kap, lam)
        return out

    # -- the loop ----------------------------------------------------------------------------------------------
    def solve(self, warm: Policy, multipliers=None):
        """From the warm-start policy (every branch starts with it), the SQP iterations; with step constraints an
        augmented-Lagrangian outer loop around them (:func:`rh_ddp.solvers.base.augmented_lagrangian_loop`, as
        around DDPSolver), the tree policy kept from one outer iteration to the next. ``multipliers``: (λ list, ρ) of a warm-start result,
        each λ one per branch or one for every branch (a nominal plan's), to resume from."""
        p, opts = self.problem, self.options
        if self.terms and multipliers is not None:
            self.terms.resume(*multipliers)
        t0 = time.perf_counter()
        self._warm = warm
        L = self.tree.num_leaves
        Ks_it = np.repeat(warm.Ks[None], L, axis=0)
        it = self.rollout([warm.xs] * L, [warm.us] * L, Ks_it)
        if not it.finite:
            node = first_non_finite(p, it.X, it.U, self.leaves)
            why = f": {node.what}" if node is not None else ""
            return self._result(it, Ks_it, SolverStatus.FAILED, f"the rollout of the initial controls gives NaN or "
                                f"Inf{why}", 0, t0)
        if not self.terms:
            it, Ks_it, status, message, done = self.iterate(it, Ks_it, 0, opts.max_iter, opts.tol)
            return self._result(it, Ks_it, status, message, done, t0)
        state = {"it": it, "Ks": Ks_it}

        def inner(done: int, cap: int, tol: float):
            """SQP iterations at fixed multipliers, from the tree iterate of the last inner solve."""
            state["it"], state["Ks"], status, message, iterations = self.iterate(state["it"], state["Ks"], done, cap,
                                                                                 tol)
            return status, message, iterations, self.own_rows(state["it"].X)

        def recost():  # the same rollouts, costed with the new multipliers
            state["it"] = self.rollout(state["it"].X, state["it"].U, state["Ks"])

        status, message, done, _ = augmented_lagrangian_loop(self.terms, opts, inner, recost)
        return self._result(state["it"], state["Ks"], status, message, done, t0)

    def iterate(self, it, Ks_it, it0: int, max_iter: int, tol: float):
        """SQP iterations from the tree iterate (it, Ks_it), numbered from ``it0``, up to ``max_iter`` in all;
        returns (it, Ks_it, status, message, iterations done)."""
        p, opts = self.problem, self.options
        status, message = SolverStatus.MAX_ITERATIONS, f"reached the iteration cap ({max_iter})"
        iteration = it0
        while iteration < max_iter:
            try:
                out = self.regularized(lambda: self.backward_pass(it))
            except NonFinite as exc:
                status, message = SolverStatus.FAILED, str(exc)
                break
            if out is None:
                status, message = SolverStatus.FAILED, f"Q_uu stayed indefinite up to regularisation {opts.reg_max:g}"
                break
            Ks, kap, M = out
            lam = self.objective.weights(M, it.costs)
            model = float(lam @ it.costs - 0.5 * lam @ M @ lam)
            expected = max(it.J - model, 0.0)
            scale = 1.0 + abs(it.J)
            if expected <= tol * scale:
                status, message = SolverStatus.CONVERGED, "expected reduction below tolerance"
                break
            step = self.step_of(kap, lam)
            trial, eps, diverged = armijo_line_search(lambda e: self.rollout(it.X, it.U, self.gains_at(Ks_it, Ks, e),
                                                                             step, e), it.J,
                                                      lambda e: e * expected, opts)
            accepted = trial is not None
            reduction = it.J - trial.J if accepted else 0.0
            if accepted:
                it, Ks_it, self.kappas = trial, self.gains_at(Ks_it, Ks, eps), step
                if self.copies > 1:  # every start under the law about the new references (what the next step sees)
                    it = self.rollout(it.X, it.U, Ks_it)
                self.lam = lam
                self.decrease_regularization()
            info = IterationInfo(iteration, it.J, it.w, math.inf, 0.0, expected, reduction, eps, self.mu, accepted,
                                 self.terms.violation(self.own_rows(it.X)) if self.terms else 0.0)
            self.history.append(info)
            for cb in self.callbacks:
                cb(info)
            iteration += 1
            if accepted:
                if reduction <= tol * scale:
                    status, message = SolverStatus.CONVERGED, "accepted reduction below tolerance"
                    break
            elif not self.increase_regularization():
                status, message = line_search_stopped(p, expected, scale, opts, diverged, self.leaves)
                break
        return it, Ks_it, status, message, iteration - it0

    def gains_at(self, Ks_it: np.ndarray, Ks: np.ndarray, eps: float) -> np.ndarray:
        """The gains a trial step ε rolls out with: the backward pass's Ks; with an initial-state box, Ks_it + ε (Ks −
        Ks_it). The gains act on every start's error, so they are part of what a step changes there (the δ = 0 rows
        do not see them at ε = 0): scaled with ε, a step tends to the iterate itself as ε → 0, and the line search
        compares the worst case over every start of a policy between the two."""
        if self.copies == 1:
            return Ks
        return Ks_it + eps * (Ks - Ks_it)

    # -- one trajectory with gains -----------------------------------------------------------------------------
    def compress(self, it, Ks: np.ndarray) -> tuple[float, Policy]:
        """The tree policy as one trajectory with gains (the module docstring): the worst leaf's trajectory, its
        gains corrected by the minimum-norm change that gives every other branch its own control, each node's fit
        truncated at the relative singular value ``rcond`` of the branches' offsets; of the truncations in
        :data:`COMPRESSION_RCONDS`, through every branch or only those the last QP weighs, the one whose objective
        over the check scenarios (:meth:`check_scenarios`: the leaves and points inside the disturbance sets) is
        least; returns (that objective, the policy).

        Why not always the exact fit: offsets that are nearly dependent (the four vertices of a box of two
        disturbances move the state by P_d δd_i, affinely dependent but for the dynamics' curvature) ask for gains
        that amplify that curvature (10⁵ on the walker, against 220 for the worst leaf's own): every leaf is
        reproduced, but a disturbance between them is thrown far off (the walker at d = (0, −0.2): 165 against
        28.1 at the vertices). Truncating those directions keeps the gains of the size the problem needs. And a
        branch whose leaves no QP weighs (below the worst case, with no nominal weight) was never optimised: its
        controls are whatever the warm start left, and fitting them too can cost the branches that matter theirs
        (the double integrator with a nominal weight: its nominal 33.7 against the tree's 26.4).

        Of fits whose objectives tie, the one that changes the worst leaf's own gains least
        (:func:`least_changed`). They tie whenever the worst case stays at the worst leaf, whose cost no gain
        changes (it is the policy's reference): the objective then cannot tell them apart, and the gains the fit
        adds act only on what the model does not hold (ANYmal's landing in MuJoCo, docs/mujoco.md)."""
        tried, candidates = [], []
        every = np.ones(self.tree.num_leaves, dtype=bool)
        weighed = self.lam > 0  # the leaves the last QP weighs: the others' branches may not be worth fitting
        w = it.w - it.w % self.copies  # the worst leaf's own row: the gains every fit corrects
        for fit, rcond in [(f, r) for f in (every, weighed) for r in COMPRESSION_RCONDS]:
            if fit is weighed and weighed.all():
                break
            policy = self._compressed(it, Ks, rcond, fit)
            if any(np.array_equal(policy.Ks, K) for K in tried):  # no singular value between two truncations
                continue
            tried.append(policy.Ks)
            correction = float(np.linalg.norm((np.asarray(policy.Ks) - Ks[w]).ravel()))
            candidates.append((self.check_objective(policy), correction, policy))
        value, _, policy = candidates[least_changed([(v, c) for v, c, _ in candidates])]
        return value, policy

    def _holds_as_well(self, warm: Policy, policy: Policy) -> bool:
        """Whether the warm start holds the step constraints on every leaf as well as ``policy`` does (or to
        tolerance): a warm start that ignores them is cheaper, not better."""
        if not self.terms:
            return True
        own = self.leaves[self.ref_rows]
        violation = [self.terms.violation(self.closed_loop(q, own)[0]) for q in (warm, policy)]
        return violation[0] <= max(violation[1], self.terms.options.tol)

    def check_objective(self, policy: Policy) -> float:
        """The objective (:class:`TreeObjective`) of one trajectory with gains over the check scenarios: the worst
        case over the leaves and the points inside D of :meth:`check_scenarios`, and the nominal leaf's cost; +inf
        if a rollout diverges."""
        costs = self.closed_loop(policy, *self.check_scenarios())[2]
        value = float(np.max(costs))
        if self.objective.nominal is not None:  # the checks start with the leaves
            value = (1.0 - self.objective.weight) * value + self.objective.weight * float(costs[self.objective.nominal])
        return value if math.isfinite(value) else math.inf

    def _compressed(self, it, Ks: np.ndarray, rcond: float, fit: np.ndarray) -> Policy:
        """One compression of the tree policy, its gain fit truncated at ``rcond``, through the branches that hold
        a leaf of ``fit`` (L,) bool."""
        tree = self.tree
        w = it.w - it.w % self.copies  # the worst leaf's own row (δ = 0): the reference of its laws
        xs, us, K = it.X[w].copy(), it.U[w].copy(), Ks[w].copy()
        for level, segs in enumerate(tree.segments):
            own = tree.branch_of[level][w]
            others = [leaves.start for b, leaves in enumerate(tree.branches(level)) if b != own and fit[leaves].any()]
            if not others:
                continue
            for seg in segs:
                _, compression = self.node_steps(seg.node)
                compression(seg, it, others, xs, us, K, rcond)
        return Policy(xs, us, K)

    def check_scenarios(self) -> tuple[np.ndarray, np.ndarray | None]:
        """The scenarios a compressed policy is judged on, (d's, their start states or None for x0): every leaf
        from each start, the centre scenario (each reset's vertex mean) and the midpoint of each leaf and the
        centre (inside every disturbance set, by convexity), these from x0 and from every start too."""
        leaves = self.leaves[self.ref_rows]
        centre = leaves.mean(axis=0, keepdims=True)
        inside = np.vstack([centre, 0.5 * (leaves + centre)])
        if self.row_starts is None:
            return np.vstack([leaves, inside]), None
        C = self.copies
        starts = self.problem.start_states(np.tile(self.deltas, (len(inside), 1)))
        return (np.vstack([self.leaves, np.repeat(inside, C, axis=0)]),
                np.vstack([self.row_starts, starts]))

    def closed_loop(self, policy: Policy, scenarios: np.ndarray, starts: np.ndarray | None = None):
        """(X, U, costs) of one policy rolled out under each scenario (a row of d's, one part a reset), from x0 or
        each row's start."""
        if self._fast is not None and isinstance(policy, Policy):  # (the compiled rollout runs one trajectory)
            return self._fast(policy, scenarios, None, 0.0, starts)
        X, U = simulate(self.problem, policy, scenarios, starts=starts)
        return X, U, trajectory_costs(self.problem, X, U)

    def _result(self, it, Ks, status, message, iterations, t0):
        p, objective = self.problem, self.objective
        tree_worst = self.tree_worst_cost = float(np.max(it.costs[objective.in_max]))
        own = it.w - it.w % self.copies  # (the worst leaf's own row: a start's row follows its laws)
        policy = Policy(it.X[own], it.U[own], Ks[own])
        adaptive, returned_warm = None, False
        if it.finite:
            compressed, policy = self.compress(it, Ks)
            adaptive, blended, message = self.choose_policy(it, Ks, compressed, message, policy)
        if it.finite and self._warm is not None and self.warm_fallback:  # the returned policy must not be worse than the start
            warm = self.check_objective(self._warm)
            chosen = compressed if adaptive is None else blended
            if warm < chosen and self._holds_as_well(self._warm, policy if adaptive is None else adaptive):
                what = ("one trajectory with gains cannot follow the tree policy here: the best" if adaptive is None
                        else "the policy that adapts to the impact")
                if adaptive is None:
                    why = (" (the vertices' states after the impact are too alike for one linear feedback to give "
                           "each its own control" + ("; a nominal_weight nearer 0 asks less of it"
                                                     if objective.nominal is not None else "") + "; ")
                else:
                    why = " ("
                policy, adaptive, status, returned_warm = self._warm, None, SolverStatus.FAILED, True
                message = (f"{what} does {chosen:.6g} on the leaves and points inside D, the warm start {warm:.6g}, "
                           f"so the warm start is returned{why}the tree solve ended: {message})")
        executed = policy if adaptive is None else adaptive
        X, U, costs = self.leaf_rollouts(executed)  # the vertex combinations: what the worst case is over
        if objective.nominal is not None:
            nominal = float(self.closed_loop(executed, self.leaves[objective.nominal:objective.nominal + 1])[2][0])
            message += f"; nominal cost {nominal:.6g}, weighted {objective.weight:g} against the worst case"
        X, U = hold_finite(X, U)
        w = int(np.argmax(costs))
        J = float(costs[w])
        if adaptive is not None:  # the worst vertex's own law: what a warm start from this result follows
            policy = adaptive.leaf_policy(int(objective.in_max[w]) // self.copies)
        elif it.finite and J > tree_worst * (1.0 + 1e-6) + 1e-12:
            message += (f"; one trajectory with gains has worst case {J:.6g} against the tree policy's "
                        f"{tree_worst:.6g} (the branches' states are not independent enough for exact gains)")
        kappas = self.kappas[it.w] if it.finite else np.zeros((p.horizon, p.nu))
        terms = self.terms
        violation = self.held_violation(X)
        if terms:
            status, message = executed_outcome(status, message, violation, terms.options.tol)
        # xs, us: the worst leaf's rollout, which with the gains is the same law as the iterate's; the warm start's
        # is not (its worst leaf's controls may be clipped, or held after a divergence), so it keeps its own. With an
        # initial-state box, the worst leaf's own row's (δ = 0: the law's reference), whichever start is worst
        deltas = None if self.row_starts is None else self.row_deltas[objective.in_max]
        w_own = int(np.searchsorted(objective.in_max, objective.in_max[w] - objective.in_max[w] % self.copies))
        xs, us = (policy.xs, policy.us) if returned_warm else (X[w_own], U[w_own])
        return SolveResult(xs=xs.copy(), us=us.copy(), Ks=policy.Ks, kappas=kappas.copy(), worst_cost=J,
                           worst_vertex=w, vertices=self.leaves[objective.in_max], vertex_costs=costs, vertex_xs=X,
                           status=status,
                           message=message, iterations=iterations, history=self.history,
                           solve_time_s=time.perf_counter() - t0, alpha=math.inf,
                           constraint_violation=violation,
                           multipliers=[lam.copy() for lam in terms.lams] if terms else None,
                           penalty=terms.rho if terms else 0.0, adaptive_policy=adaptive, vertex_x0_deltas=deltas)

    def choose_policy(self, it, Ks: np.ndarray, compressed: float, message: str, trajectory: Policy):
        """(the adaptive policy or None, its objective on the check scenarios or None, the message with the
        choice): ``SolverOptions.policy`` "trajectory" keeps one trajectory with gains (``trajectory``, of objective
        ``compressed``); "adaptive" returns the tree's own policy, its vertices' post-impact references and gains
        blended by the measured post-impact state (:mod:`rh_ddp.adaptive_policy`); "auto" that one only when one
        trajectory does more than AUTO_MARGIN worse on the check scenarios (:meth:`check_objective`), or when it
        breaks the step constraints on the leaves beyond their tolerance and the adaptive policy holds them (a
        policy that holds them is worth more than a cheaper one that does not)."""
        choice = self.options.policy
        if choice == "trajectory":
            return None, None, message
        if self.tree.reduced:  # (the adaptive policy blends every combination of vertices; "adaptive" is refused)
            return None, None, message + "; one trajectory with gains (a reduced tree has no adaptive policy)"
        own = self.ref_rows  # the laws: each leaf's own row's (the other starts follow them)
        adaptive = ImpactAdaptivePolicy.from_tree(self.problem, it.X[own], it.U[own], Ks[own])
        blended = self.check_objective(adaptive)
        scores = (f"one trajectory with gains does {compressed:.6g} on the leaves and points inside D, the policy "
                  f"that adapts to the impact {blended:.6g}")
        if choice == "adaptive" or compressed > (1.0 + AUTO_MARGIN) * blended:
            return adaptive, blended, message + f"; the policy adapts to the impact (policy {choice!r}: {scores})"
        if self.terms:
            tol = self.terms.options.tol
            broken = self.leaf_violation(trajectory)
            if broken > tol:
                held = self.leaf_violation(adaptive)
                if held <= tol:
                    return adaptive, blended, message + (
                        f"; the policy adapts to the impact (policy 'auto': {scores}; one trajectory with gains holds "
                        f"the constraints only to {broken:.3g} on the leaves, the policy that adapts to the impact "
                        f"to {held:.3g}, within the tolerance {tol:g})")
        return None, None, message + f"; one trajectory with gains is enough (policy 'auto': {scores})"

    def leaf_rollouts(self, policy):
        """(X, U, costs) of ``policy``'s closed loop under every vertex combination the worst case is over (from
        each row's start with an initial-state box)."""
        objective = self.objective
        starts = None if self.row_starts is None else self.row_starts[objective.in_max]
        return self.closed_loop(policy, self.leaves[objective.in_max], starts)

    def held_violation(self, X: np.ndarray) -> float:
        """The largest step-constraint violation of the leaf rollouts X (:meth:`leaf_rollouts`, made finite) on
        the rows the constraints are held on (each leaf from x0, δ = 0); 0 without step constraints."""
        if not self.terms:
            return 0.0
        return float(self.terms.violation(X[self.objective.in_max % self.copies == 0]))

    def leaf_violation(self, policy) -> float:
        """:meth:`held_violation` of ``policy``'s leaf rollouts: the measure the returned policy is judged by
        (:func:`rh_ddp.solvers.base.executed_outcome`)."""
        X, U, _ = self.leaf_rollouts(policy)
        return self.held_violation(hold_finite(X, U)[0])
