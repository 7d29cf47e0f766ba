r"""A policy that adapts to the impact: one post-impact law per vertex, blended by what the robot measures.

The paper's policy is one trajectory with linear feedback, :math:`u_k = \bar u_k + K_k (x_k \ominus \bar x_k)`,
for every d in D. After an impact much faster or slower than planned a biped's state can be too far from that one
trajectory for its linear feedback to recover (Bolt's landing in the zoo, docs/zoo.md). But after touchdown the
robot *sees* what happened, so the policy may depend on it. This module is that policy class.

**The policy.** The scenario tree's iterate (:mod:`rh_ddp.scenario_tree`, the minimax over the vertices with each
vertex's value expanded along its own rollout) holds one reference and gain set per branch b:
:math:`u = \bar u_{b,k} + K_{b,k} (x \ominus \bar x_{b,k})`. Before the first uncertain reset every vertex shares
one branch, so the pre-impact controls are shared. At an uncertain reset with vertices :math:`d_1 \dots d_v` the
robot measures its state just before (:math:`x^-`) and just after (:math:`x^+`) the impact and takes the weights

.. math::  \lambda(x^-, x^+) = \arg\min_{\lambda \in \Delta_v}
           \Big\| \sum_i \lambda_i\, (x^+_i \ominus x^+_1) - (x^+ \ominus x^+_1) \Big\|^2 + \rho \|\lambda\|^2,
           \qquad x^+_i = R(x^-, d_i):

the convex combination of the post-impact states the vertices would have given *from the measured* :math:`x^-`
that is nearest to the measured :math:`x^+` (ρ, 1e-12 of the Gram matrix's trace, keeps the QP strictly convex).
When R is affine in d at a fixed :math:`x^-` (the resets of this package that scale or shift the post-impact
velocities), :math:`\sum_i \lambda_i x^+_i = R(x^-, \sum_i \lambda_i d_i)`, so :math:`\hat d = \sum_i
\lambda_i d_i` is the d that explains the measurement, and at a vertex λ = e_i: there the policy *is* the tree's,
leaf for leaf. A measurement outside the hull (a d outside D, sensor noise) is projected onto it. When D is a box
its 2^nd corners have many convex combinations giving one :math:`\hat d` (the four corners of a square give a line
of them), so the weights are then the multilinear (tensor-product) ones of :math:`\hat d`, unique, continuous in
the measurement and symmetric (a quarter each at the centre of a square); on a simplex they are unique anyway.
Any other set with more points than a simplex (a box's corners with the points inside it that the scenario
refinement adds, or with the nominal leaf d = 0 of a nominal weight; a polygon) takes the barycentric weights of
:math:`\hat d` in its simplex of the set's Delaunay triangulation (:class:`rh_ddp.vertex_blend.VertexBlend`):
exact at every point, local (a :math:`\hat d` on an edge of D blends that edge's ends alone) and continuous, where
the least-norm λ spread a point on an edge over the far corners and the points inside.
After the reset the control follows the blend of the children's references and gains,

.. math::  \bar x_\lambda = \bar x_{b_1,k} \oplus \sum_i \lambda_i (\bar x_{b_i,k} \ominus \bar x_{b_1,k}), \quad
           \bar u_\lambda = \sum_i \lambda_i \bar u_{b_i,k}, \quad K_\lambda = \sum_i \lambda_i K_{b_i,k}, \qquad
           u_k = \bar u_\lambda + K_\lambda (x_k \ominus \bar x_\lambda),

which at a vertex is that vertex's law (:math:`\bar x_\lambda = \bar x_{b_i}`), and is the plain mean on a
Euclidean state. Why not the blend of the laws, :math:`\sum_i \lambda_i (\bar u_{b_i} + K_{b_i}(x \ominus
\bar x_{b_i}))`? The two differ by :math:`\sum_i \lambda_i (K_{b_i} - K_\lambda)(\bar x_\lambda \ominus
\bar x_{b_i})`: stiff gains, each pulling towards its own reference far from the others, fight between the
vertices, worst between the vertices (an edge midpoint of a touchdown's box), while the blend of references and
gains stays near the tree's own worst leaf (as it did on Solo12's trot with its contact forces held,
``examples/solo12_trot_forces.toml``; docs/adaptive-policy.md measures this policy against one trajectory on the
zoo's tasks). With several uncertain resets the weights multiply down the tree: a child branch weighs its parent's weight
times its own λ_i.

**What it assumes.** The robot estimates its full state (joint positions and velocities, the base's pose and
velocity) just before and just after each uncertain impact, and knows the impact model R the planner used. The
policy is executable for every d in D, not only the vertices, and like every policy of this package it is judged
in closed loop over a grid of D that includes interior points, through the full nonlinear reset
(:func:`rh_ddp.rollout.simulate` runs it).

**When one trajectory is enough**: when a linear feedback about one trajectory gives every vertex its own
post-impact control (the branches' offsets are independent enough), the tree compresses into the paper's policy
with no loss; ``SolverOptions.policy = "auto"`` keeps the paper's policy then, and chooses this one only when it is
more than :data:`AUTO_MARGIN` better on the vertices and points inside D.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import prod

import numpy as np

from .errors import ShapeError
from .rollout import Policy
from .solvers.simplex_qp import simplex_qp
from .vertex_blend import VertexBlend

#: ``SolverOptions.policy = "auto"`` chooses the adaptive policy when one trajectory with gains does more than this
#: much worse (relatively) on the tree's check scenarios (the vertices, the centre, the midpoints).
AUTO_MARGIN = 0.01
_LEAST_NORM_RIDGE = 1e-12  # ρ relative to the trace of the vertices' Gram matrix: picks least-norm exact weights


@dataclass
class ImpactAdaptivePolicy:
    """One reference and gain set per leaf of the scenario tree, xs (L, n+1, nx), us (L, n, nu), Ks (L, n, nu, ndx)
    (the leaves of a branch hold equal copies of its part), the uncertain resets' steps, and each reset's vertex
    set (v_j, nd_j) in the tree's order (the first reset slowest). The module docstring says how it is run."""

    xs: np.ndarray
    us: np.ndarray
    Ks: np.ndarray
    reset_steps: tuple
    vertex_sets: list

    def __post_init__(self):
        self.xs = np.asarray(self.xs, dtype=float)
        self.us = np.asarray(self.us, dtype=float)
        self.Ks = np.asarray(self.Ks, dtype=float)
        self.reset_steps = tuple(int(m) for m in self.reset_steps)
        self.vertex_sets = [np.atleast_2d(np.asarray(v, dtype=float)) for v in self.vertex_sets]
        self.sizes = [v.shape[0] for v in self.vertex_sets]
        L = prod(self.sizes)
        if self.us.ndim != 3 or self.xs.ndim != 3 or self.Ks.ndim != 4:
            raise ShapeError(f"an adaptive policy needs xs (L, n+1, nx), us (L, n, nu), Ks (L, n, nu, ndx); got "
                             f"{self.xs.shape}, {self.us.shape}, {self.Ks.shape}.")
        n = self.us.shape[1]
        if (self.xs.shape[:2] != (L, n + 1) or self.us.shape[0] != L or self.Ks.shape[:3] != (L, n, self.us.shape[2])
                or len(self.reset_steps) != len(self.vertex_sets) or not self.reset_steps
                or list(self.reset_steps) != sorted(set(self.reset_steps)) or not 0 <= self.reset_steps[0]
                or self.reset_steps[-1] >= n):
            raise ShapeError(f"an adaptive policy's arrays xs {self.xs.shape}, us {self.us.shape}, Ks "
                             f"{self.Ks.shape} do not fit its {len(self.reset_steps)} uncertain reset(s) at steps "
                             f"{list(self.reset_steps)} with {self.sizes} vertices ({L} leaves).")
        # the number of consecutive leaves a branch holds at each level (level j: after j uncertain resets)
        self.block = [prod(self.sizes[j:]) for j in range(len(self.sizes) + 1)]
        self.blends = [VertexBlend(v) for v in self.vertex_sets]  # built once: the weights' box or triangulation

    @classmethod
    def from_tree(cls, problem, X: np.ndarray, U: np.ndarray, Ks: np.ndarray) -> "ImpactAdaptivePolicy":
        """The tree iterate's policy: every leaf's rollout (X, U) as its reference and its copy of its branches'
        gains, on ``problem``'s resets that read a disturbance (:class:`rh_ddp.scenario_tree.ScenarioTree`'s leaf
        order: a reset whose set is one point is a level of one branch, which changes no weight)."""
        resets = problem.disturbed_resets
        return cls(X, U, Ks, [seg.lo for seg in resets], [seg.node.disturbances.vertices for seg in resets])

    @property
    def num_leaves(self) -> int:
        return self.us.shape[0]

    def leaf_policy(self, leaf: int) -> Policy:
        """Leaf ``leaf``'s own trajectory with gains: what this policy does when every impact is that leaf's."""
        return Policy(self.xs[leaf], self.us[leaf], self.Ks[leaf])

    def leaf_of(self, scenario: np.ndarray) -> int | None:
        """The leaf whose impacts are the vertices of ``scenario`` (one d per uncertain reset, concatenated), or
        None if no leaf is (a scenario of another problem, or the nominal leaf of a nominal-weight plan)."""
        scenario = np.asarray(scenario, dtype=float)
        leaf, at = 0, 0
        for vertices, s in zip(self.vertex_sets, self.block[1:]):
            part = scenario[at:at + vertices.shape[1]]
            match = np.flatnonzero(np.all(vertices == part, axis=1))
            if part.shape[0] != vertices.shape[1] or len(match) != 1:
                return None
            leaf, at = leaf + int(match[0]) * s, at + vertices.shape[1]
        return leaf if at == scenario.shape[0] else None

    # -- run by rollout.simulate -------------------------------------------------------------------------------
    def start(self, rows: int) -> np.ndarray:
        """The branch weights (rows, 1) of the rollouts before any uncertain reset: the one shared branch."""
        return np.ones((rows, 1))

    def control(self, state, k: int, x: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """u_k (rows, nu) at states x (rows, nx) with the branch weights (rows, branches at this level): the blend of
        the branches' references and gains (the module docstring)."""
        s = self.block[sum(1 for m in self.reset_steps if m < k)]
        leaves = np.arange(weights.shape[1]) * s  # each branch's first leaf holds its reference and gains
        if len(leaves) == 1:
            return self.us[0, k] + state.difference(self.xs[0, k], x) @ self.Ks[0, k].T
        base = self.xs[leaves[0], k]
        x_ref = state.integrate(base, weights @ state.difference(base, self.xs[leaves, k]))  # (rows, nx)
        u_ref = weights @ self.us[leaves, k]
        gains = np.tensordot(weights, self.Ks[leaves, k], axes=(1, 0))                    # (rows, nu, ndx)
        return u_ref + np.einsum("rij,rj->ri", gains, state.difference(x_ref, x))

    def closed_loop(self, dynamics, X: np.ndarray, U: np.ndarray, lo: int, hi: int, state, weights: np.ndarray,
                    kappas, step: float, bounds) -> bool:
        """Roll the rows of X (b, n+1, nx) through the stage nodes lo..hi-1 of ``dynamics`` in place, as
        :func:`rh_ddp.rollout.simulate` does node by node with :meth:`control`, in compiled segment calls
        (:meth:`rh_ddp.problem.DynamicsModel.closed_loop`): one for every row while the rows share one branch, else
        one per row under its blend of the branches' references and gains (fixed between two resets: its weights
        change only at a reset). False, with X and U as they were before node lo's outputs, where the dynamics
        cannot (no compiled node): the caller then loops over nodes."""
        s = self.block[sum(1 for m in self.reset_steps if m < lo)]
        leaves = np.arange(weights.shape[1]) * s  # each branch's first leaf holds its reference and gains
        kap = None if kappas is None else kappas[lo:hi]
        bnd = None if bounds is None else (bounds[0][lo:hi], bounds[1][lo:hi])
        if len(leaves) == 1:
            return dynamics.closed_loop(X, U, lo, hi, Policy(self.xs[0], self.us[0], self.Ks[0]), state, kappas,
                                        step, bounds)
        L = hi - lo
        base = self.xs[leaves[0], lo:hi]
        offsets = state.difference(base, self.xs[leaves, lo:hi])  # (branches, L, ndx)
        us, Ks = self.us[leaves, lo:hi], self.Ks[leaves, lo:hi]
        for r, w in enumerate(weights):
            x_ref = np.empty((L + 1, X.shape[2]))
            x_ref[:L] = state.integrate(base, np.tensordot(w, offsets, axes=1))
            x_ref[L] = x_ref[L - 1]  # (read by no node)
            law = Policy(x_ref, np.tensordot(w, us, axes=1), np.tensordot(w, Ks, axes=1))
            if not dynamics.closed_loop(X[r:r + 1, lo:hi + 1], U[r:r + 1, lo:hi], 0, L, law, state, kap, step, bnd):
                return False
        return True

    def after_reset(self, state, seg, x_before: np.ndarray, x_after: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """The branch weights after the reset node ``seg``: each branch's weight times the λ of its children (the
        module docstring) when the reset is one of this policy's uncertain resets, else unchanged."""
        if seg.lo not in self.reset_steps:
            return weights
        j = self.reset_steps.index(seg.lo)
        lam = vertex_weights(state, seg.node.propagate, self.vertex_sets[j], x_before, x_after, self.blends[j])
        return (weights[:, :, None] * lam[:, None, :]).reshape(weights.shape[0], -1)


def vertex_weights(state, propagate, vertices: np.ndarray, x_before: np.ndarray, x_after: np.ndarray,
                   blend: VertexBlend | None = None) -> np.ndarray:
    """λ (rows, v) on the simplex: the convex combination of the post-impact states R(x⁻, d_i) of the vertices
    ``vertices`` (v, nd) nearest to the measured x⁺ (the module docstring), for each row of x_before, x_after
    (rows, nx); where one d has many such combinations, those ``blend`` (the vertices' :class:`VertexBlend`, built
    here if not given) picks for the d it explains.
    NaN for a row whose states are not finite (a rollout that diverged stays diverged)."""
    rows, v = x_before.shape[0], vertices.shape[0]
    lam = np.full((rows, v), np.nan)
    ok = np.isfinite(x_before).all(axis=1) & np.isfinite(x_after).all(axis=1)
    if not ok.any():
        return lam
    xb, xa = x_before[ok], x_after[ok]
    r = xb.shape[0]
    with np.errstate(all="ignore"):
        candidates = propagate(np.repeat(xb, v, axis=0), None, np.tile(vertices, (r, 1))).reshape(r, v, -1)
    every = np.ones(r, dtype=bool)  # every vertex's impact finite from the row's state
    for row in range(r):
        cand = candidates[row]
        if not np.isfinite(cand).all():  # a vertex's impact is singular from here: the nearest finite ones
            keep = np.isfinite(cand).all(axis=1)
            every[row] = False
        else:
            keep = np.ones(v, dtype=bool)
        out = np.zeros(v)
        if not keep.any():  # no vertex's impact is defined from this state: nothing to blend, the rollout diverges
            out[:] = np.nan
        elif keep.sum() == 1:
            out[keep] = 1.0
        else:
            ref = cand[keep][0]
            D = state.difference(ref, cand[keep])       # (v', ndx): each vertex's x⁺_i ⊖ x⁺_1
            y = state.difference(ref, xa[row])                  # the measurement's
            G = D @ D.T
            ridge = _LEAST_NORM_RIDGE * max(float(np.trace(G)), 1e-300)
            out[keep] = simplex_qp(2.0 * (G + ridge * np.eye(G.shape[0])), 2.0 * (D @ y))
        lam[np.flatnonzero(ok)[row]] = out
    # where every vertex's impact is defined from the measured state, one d may have many convex combinations:
    # the blend's (a box's multilinear ones, or those of d's simplex of a triangulation of any other set)
    rows = np.flatnonzero(ok)[every]
    blend = VertexBlend(vertices) if blend is None else blend
    lam[rows] = blend.weights(lam[rows] @ vertices, lam[rows])
    return lam
