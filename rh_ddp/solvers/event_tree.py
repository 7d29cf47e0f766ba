r"""The worst case over grounds of uncertain height with touchdowns triggered by contact: the comb-tree minimax
solved by sequential quadratic programming in epigraph form, with the problem's control bounds held
(docs/design-terrain.md, "The comb-tree solver", eqs. (T11)–(T16)).

**The tree.** Grounds h_1 < … < h_S (sorted so that the touchdown periods k_S ≤ … ≤ k_1 are ordered: a higher
ground is reached no later). Until its touchdown every scenario flies the same flight law from the same x0, so the
still-flying scenarios share one *trunk*: one state x_k, one control u_k. Scenario s leaves the trunk in its
touchdown period k_s (cut at the contact, eq. (T5a) of :mod:`rh_ddp.events.touchdown`), and follows its own *branch*
from the post-impact state: stance states y^s_j and controls w^s_j, j = 0 … N⁺ − 1, indexed from the contact. A leaf
is a scenario; its cost J_s is eq. (T7) of :mod:`rh_ddp.events.rollout`. The objective is min_π max_s J_s(π) over
the tree policy π: the trunk's (x̄_k, ū_k, K_k) and each branch's (ȳ^s_j, w̄^s_j, K^s_j).

**One iteration** (as :mod:`rh_ddp.solvers.epigraph`; Gauss–Newton Hessians). With λ_H the last iteration's leaf
weights (uniform at the start), the Hessians are weighted: branch s by λ_H,s, trunk node k by the sum over the
leaves on it, W_k = Σ_{s: k_s ≥ k} λ_H,s. Each leaf keeps its own gradient V_x^(s). Backward along a branch,

.. math::  Q^{(s)}_u = l_u + B^\top V^{(s)\prime}_x, \quad
           Q_{uu} = \lambda_{H,s} l_{uu} + B^\top V'_{xx} B, \ \dots, \quad
           K = -(Q_{uu} + \mu I)^{-1} Q_{ux}, \quad \kappa^{(s)} = -(Q_{uu} + \mu I)^{-1} Q^{(s)}_u      \quad (T11)

and at a trunk node k the Hessian gathers the trunk below (the leaves still flying, flight Jacobians) and the
branches that start there (the leaves landing in period k, through the saltation-aware A⁺_s, B⁺_s of (T5a) and the
τ_s-weighted cost of the touchdown period):

.. math::  Q_{uu,k} = \sum_{s: k_s > k} \lambda_{H,s} l_{uu} + B^\top V_{xx,k+1} B
           + \sum_{s: k_s = k} \big(\lambda_{H,s} \tau_s l_{uu} + B_s^{+\top} V^s_{xx,0} B^+_s\big)          \quad (T12)

one right-hand side a leaf for the gradients, V_x^(s) = Q_x^(s) + Kᵀ Q_u^(s) (closed loop, eq. (8)'s first-order
part). The QP over the leaves' weights is that of the epigraph step,

.. math::  M_{sr} = \sum_{\text{nodes on both}} Q^{(s)\top}_u (Q_{uu} + \mu I)^{-1} Q^{(r)}_u, \qquad
           \lambda^\star = \arg\max_{\lambda \in \Delta_S} \lambda^\top J - \tfrac12 \lambda^\top M \lambda  \quad (T13)

(:func:`rh_ddp.solvers.simplex_qp.simplex_qp`), the step on each node κ = Σ_{s on it} λ*_s κ^(s), the model's
decrease Δ = max_s J_s − (λ*ᵀJ − ½ λ*ᵀMλ*) ≥ 0.

**Line search** on the true worst case: every scenario rolled out event-triggered under the trunk and its branch,
feed-forwards ε κ (its touchdown may move, to another period too: the rollout finds it), accepted at the first
ε = 1, c, c², … with max_s J_s(ε) ≤ max_s J_s − b ε Δ (:func:`rh_ddp.solvers.base.armijo_line_search`). No step:
μ is raised and the backward pass redone. Converged when Δ ≤ tol (1 + |J|):

.. math::  \Delta \le \text{tol}\,(1 + \max_s J_s)                                                  \quad (T14)

a stationary point of the minimax (0 in the convex hull of the active leaves' gradients), Δ taken from the pass at
μ = reg_init (Δ shrinks as μ grows: one small only under a μ the line search raised is failed, not converged).

**A touchdown on a period boundary** (the cost kink of :mod:`rh_ddp.events.rollout`: J_s is continuous there, but
the flight control acting on the end of the fall changes with the period, and so do the one-sided derivatives). A
minimum of the worst case can sit on it, and a model of one side alone then promises a decrease the other side
takes back. Near a boundary, J_s is locally the larger of its two smooth pieces, the touchdown held in period k
(τ_s near 1) or in k + 1 (τ near 0), each continued past the boundary (τ outside (0, 1]:
:func:`rh_ddp.events.touchdown.continued_touchdown_step`, :func:`rh_ddp.events.rollout.continued_rollout`) —
where the kink is convex; where it is concave J_s is the smaller and no minimum sits there. So a scenario whose
touchdown fraction is within :data:`KINK_WINDOW` of a boundary brings a second leaf into the model, its piece p on
the boundary's other side, kept where J_p ≤ J_s (convex):

.. math::  \max_s J_s \;\to\; \max\big(\max_s J_s,\; \max_{p} J_p\big), \qquad
           J_p = J_s \text{ on the boundary}                                                       \quad (T17)

The piece shares its scenario's branch (its branch gradient and Hessian head: the two post-impact states agree on
the boundary) and has its own trunk path, touchdown period and (A⁺, B⁺); M, the simplex QP and λ* run over every
leaf, the branch's step takes the weight of all its leaves, and (T14) then holds at a minimum on the kink (the
origin in the hull of the two one-sided gradients), where a one-sided model would stall and fail. The line search
still compares the true worst case of the event-triggered rollouts.

**Control bounds** (the problem's box u_lo ≤ u ≤ u_hi, :class:`~rh_ddp.events.problem.TouchdownProblem`'s
``control_bounds``): at each node the box QP of the step the weights λ_H would take, by projected Newton
(:func:`rh_ddp.kernels.box_qp`, as Crocoddyl's box-ddp.cpp), chooses the clamped components C; they are held at the
QP's value by a feed-forward κ⁰ every leaf on the node shares (its free part −H_FF⁻¹H_FC b_C), the gains' rows and
every leaf's κ^(s) are zero on C and those of the free block elsewhere, M is on the free block, and the simplex QP
takes J + c (c_s: κ⁰'s first-order effect on leaf s):

.. math::  \kappa^0_C = b_C, \quad \kappa^{(s)}_F = -H_{FF}^{-1} Q^{(s)}_{u,F}, \quad K_C = 0, \quad
           \lambda^\star = \arg\max_{\lambda \in \Delta_S} \lambda^\top (J + c) - \tfrac12 \lambda^\top M \lambda
           \quad (T16)

the step κ⁰ + Σ λ*_s κ^(s); every trial's controls projected onto the box by its rollout. (T14) holds only if,
besides, the trunk's clamped components are still pushed out of the box by the λ*-weighted gradient (the bound's
multiplier's sign); otherwise the pass is repeated with λ_H = λ*. Without a clamped component the pass is (T11)–(T13)
to the bit.

**The gains returned for execution** (:meth:`EventTreeSolver.executed_policy`). The solve's gains are those of its
weighted model, K = −(W Q_uu + μI)⁻¹ W Q_ux with W the weight of the leaves on the node: they vanish with the
weights, on the branch of a leaf the minimax leaves inactive (λ_s → 0) and on the trunk's nodes that only inactive
leaves pass, and they shrink under a μ the line search raised. On the planned grounds no gain acts in the model
(each rollout is on its references), but between them, and on a robot whose dynamics are not the model's, those
laws run open loop. So the policy returned carries the solve's references and feed-forwards with the gains of the
recursion at μ = reg_init (raised only as far as Q_uu + μI needs to be positive definite), each node's μ scaled by
its weight W, so that its gains are those of the leaves on it with their weights renormalised: each branch its own
leaf's (after the touchdown the robot knows its ground, and the branch acts on that leaf's cost alone), without the
box (every component's feedback kept; the rollout's projection saturates what the feedback asks beyond it); each
trunk node its leaves', with the box, every leaf weighted at least :data:`EXECUTION_WEIGHT_FLOOR` / S (at a node
some active leaf passes, the active leaves' gains; at a node only inactive ones pass, theirs equally weighted). The
trunk keeps the box because its touchdown period's controls sit at their bound, and the box-free gains there answer
a touchdown that a robot reaching the ground later never makes (docs/design-terrain.md).

The solver knows nothing of the robot: it loops over the nodes and asks the problem
(:class:`rh_ddp.events.problem.TouchdownProblem`) for their Jacobians and cost derivatives, as Crocoddyl's
ddp.cpp loops over its action models. The returned policy (:class:`rh_ddp.events.policy.BranchedEventPolicy`) is
the tree's: the trunk, and each ground's branch, interpolated in the measured ground between planned ones.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import numpy as np

from ..events.policy import BranchedEventPolicy, EventPolicy, FeedbackLaw
from ..events.problem import TouchdownProblem
from ..events.rollout import EventRollout, continued_rollout, event_rollout
from ..events.touchdown import GrazingTouchdown
from .base import IterationInfo, LevenbergMarquardt, SolverOptions, SolverStatus, armijo_line_search
from .simplex_qp import simplex_qp

__all__ = ["EventTreeResult", "EventTreeSolver"]

_HESSIAN_WEIGHT_FLOOR = 1e-6  # λ_H's floor, relative to 1/S: a leaf no weight falls on still has a curvature

#: The executed trunk gains' floor on a leaf's weight, relative to 1/S (:meth:`EventTreeSolver.executed_policy`).
EXECUTION_WEIGHT_FLOOR = 1e-3

#: A touchdown within this fraction of a period of a period boundary also enters the model with its cost's piece on
#: the boundary's other side (eq. (T17)).
KINK_WINDOW = 1e-3


@dataclass
class EventTreeResult:
    """The solution: the tree policy, each ground's cost, touchdown period and fraction, the worst case, the
    status (:class:`rh_ddp.solvers.base.SolverStatus`) and its reason, and the iterations' record."""

    policy: BranchedEventPolicy
    grounds: np.ndarray
    costs: np.ndarray
    touchdown_indices: list
    touchdown_fractions: list
    status: SolverStatus
    message: str
    iterations: int
    weights: np.ndarray                 # λ* of the last QP: which grounds are active
    history: list = field(default_factory=list)
    solve_time_s: float = 0.0

    @property
    def worst_cost(self) -> float:
        return float(self.costs.max())

    @property
    def worst_ground(self) -> float:
        return float(self.grounds[int(self.costs.argmax())])

    @property
    def converged(self) -> bool:
        return self.status is SolverStatus.CONVERGED


class TreeIterate:
    """The tree policy and its rollouts under every ground: the trunk's flight trajectory over all its periods
    (the still-flying continuation, which every scenario follows up to its touchdown) and each scenario's
    event-triggered rollout. ``J`` and ``finite`` are what the line search compares."""

    def __init__(self, problem: TouchdownProblem, grounds, trunk: FeedbackLaw, branches: list):
        self.trunk_law, self.branch_laws = trunk, branches
        self.rolls: list[EventRollout] = [_rollout_or_none(problem, EventPolicy(trunk, b), h)
                                          for h, b in zip(grounds, branches)]
        self.costs = np.array([math.inf if r is None else r.cost for r in self.rolls])
        self.costs[~np.isfinite(self.costs)] = np.inf
        self.J = float(self.costs.max())
        self.finite = bool(np.all(np.isfinite(self.costs)))
        self._problem, self._grounds = problem, grounds
        if self.finite:
            x, xs, us = problem.x0, [problem.x0], []
            for k in range(trunk.steps):
                u = problem.clamp(trunk.control(k, x))
                x = problem.flight_step(x, u)
                us.append(u)
                xs.append(x)
            self.X, self.U = np.array(xs), np.array(us)

    # the model's leaves (eq. (T17)): every scenario, then the pieces across a period boundary; found when a backward
    # pass first asks for them (a line search's rejected trials never do)
    @cached_property
    def pieces(self) -> list:
        if not self.finite:
            return []
        return kink_pieces(self._problem, self._grounds, self.trunk_law, self.branch_laws, self.rolls)

    @cached_property
    def leaf_rolls(self) -> list:
        return self.rolls + [piece.roll for piece in self.pieces]

    @cached_property
    def leaf_ground(self) -> np.ndarray:
        return np.array(list(range(len(self.rolls))) + [piece.ground_index for piece in self.pieces], dtype=int)

    @cached_property
    def leaf_keys(self) -> list:
        return [(s, 0) for s in range(len(self.rolls))] + [(piece.ground_index, piece.side) for piece in self.pieces]

    @cached_property
    def leaf_costs(self) -> np.ndarray:
        return np.array([r.cost for r in self.leaf_rolls]) if self.finite else self.costs.copy()

    def leaf_weights(self, weights: np.ndarray, keys: list) -> np.ndarray:
        """Weights given on the leaves ``keys`` (another iterate's :attr:`leaf_keys`) carried onto this iterate's
        leaves: a leaf both have keeps its weight, a piece this iterate no longer has gives its weight to its
        scenario, a new piece starts at zero."""
        out = np.zeros(len(self.leaf_keys))
        index = {key: i for i, key in enumerate(self.leaf_keys)}
        for key, weight in zip(keys, weights):
            out[index.get(key, key[0])] += weight  # key[0]: the scenario, which is leaf key[0] of every iterate
        return out

    def ground_weights(self, weights: np.ndarray) -> np.ndarray:
        """Leaf weights summed onto the scenarios (each scenario's pieces onto it)."""
        return scenario_weights(self.leaf_ground, weights, len(self.rolls))

    def reference_policy(self) -> tuple[FeedbackLaw, list]:
        """The laws re-centred on this iterate's own rollouts (x̄ = x, ū = u, same gains): their rollout with zero
        feed-forward step is this iterate."""
        trunk = FeedbackLaw(self.X[:-1], self.U, self.trunk_law.Ks)
        branches = [FeedbackLaw(r.xs_post[:-1], r.us_post, b.Ks) for r, b in zip(self.rolls, self.branch_laws)]
        return trunk, branches


def scenario_weights(leaf_ground: np.ndarray, weights: np.ndarray, scenarios: int) -> np.ndarray:
    """Weights given one a leaf summed onto the scenarios, ``leaf_ground`` each leaf's scenario: a scenario's own
    leaf and its pieces across a period boundary (eq. (T17)) together."""
    return np.bincount(leaf_ground, weights=weights, minlength=scenarios)


class KinkPiece(NamedTuple):
    """Scenario ``ground_index``'s cost piece across the period boundary its touchdown is near (eq. (T17)): its
    rollout with the touchdown held in the next period (``side`` +1, τ continued from 0) or the previous one
    (``side`` −1, τ continued from 1)."""

    ground_index: int
    side: int
    roll: EventRollout


def kink_pieces(problem: TouchdownProblem, grounds, trunk: FeedbackLaw, branches: list, rolls: list) -> list:
    """Eq. (T17): for every scenario whose touchdown fraction is within :data:`KINK_WINDOW` of a period boundary, its
    cost's piece on the boundary's other side (the touchdown held in the neighbouring period, its fraction continued
    past the period's end), kept where that piece is not above the scenario's cost: a convex kink, where the cost is
    locally the larger of the two pieces. No piece where the neighbouring period is not one of the trunk's, or where
    the continued touchdown grazes or leaves its reach (:func:`rh_ddp.events.touchdown.continued_fraction`)."""
    pieces = []
    last = min(trunk.steps, problem.pre_steps) - 1
    for s, (h, branch, roll) in enumerate(zip(grounds, branches, rolls)):
        k, tau = roll.touchdown_index, roll.touchdown.tau
        for side, period, tau0 in ((+1, k + 1, 0.0), (-1, k - 1, 1.0)):
            if abs(tau - (1.0 - tau0)) > KINK_WINDOW or not 0 <= period <= last:
                continue
            try:
                piece = continued_rollout(problem, EventPolicy(trunk, branch), float(h), period, tau0)
            except (GrazingTouchdown, ValueError):
                continue
            if np.isfinite(piece.cost) and piece.cost <= roll.cost:
                pieces.append(KinkPiece(s, side, piece))
    return pieces


def _rollout_or_none(problem: TouchdownProblem, policy: EventPolicy, ground: float) -> EventRollout | None:
    """The event-triggered rollout, None where the foot grazes its ground (no derivative: a trial the line search
    rejects like a diverged one)."""
    try:
        return event_rollout(problem, policy, ground)
    except GrazingTouchdown:
        return None


class EventTreeSolver(LevenbergMarquardt):
    """The comb-tree minimax over ``grounds`` of a :class:`~rh_ddp.events.problem.TouchdownProblem`.

    ``options``: :class:`rh_ddp.solvers.base.SolverOptions` (max_iter, tol, armijo_b, backtrack_c, min_step and
    the regularisation are used; the robust-model and policy options do not apply)."""

    def __init__(self, problem: TouchdownProblem, grounds, options: SolverOptions | None = None):
        grounds = np.asarray(grounds, dtype=float)
        if grounds.ndim != 1 or len(grounds) < 1 or not np.all(np.isfinite(grounds)):
            raise ValueError(f"the grounds must be a non-empty list of finite heights, got {grounds!r}.")
        if len(np.unique(grounds)) != len(grounds):
            raise ValueError(f"the grounds {grounds.tolist()} repeat a height.")
        guard = problem.foot.value(problem.x0)
        if np.any(guard <= grounds):
            raise ValueError(f"x0's foot height {guard:g} is not above every ground {grounds.tolist()}: the robot "
                             f"must start in flight.")
        self.problem = problem
        self.grounds = np.sort(grounds)
        self.options = options if options is not None else SolverOptions()
        self.mu = self.options.reg_init
        self.history: list[IterationInfo] = []

    def initial_policy(self) -> BranchedEventPolicy:
        """Zero feed-forwards and gains on the trunk and on every branch."""
        p, S = self.problem, len(self.grounds)
        trunk = FeedbackLaw.open_loop(np.zeros((p.pre_steps, p.nu)), p.nx)
        return BranchedEventPolicy(self.grounds, trunk, [FeedbackLaw.open_loop(np.zeros((p.post_steps, p.nu)), p.nx)
                                                         for _ in range(S)])

    def solve(self, init: BranchedEventPolicy | None = None) -> EventTreeResult:
        """Minimise the worst case over the grounds from ``init`` (default :meth:`initial_policy`)."""
        start = time.perf_counter()
        init = self.initial_policy() if init is None else init
        if not np.array_equal(np.asarray(init.grounds), self.grounds):
            raise ValueError("the initial policy is planned for other grounds than the solver's.")
        p, opts, S = self.problem, self.options, len(self.grounds)
        it = TreeIterate(p, self.grounds, init.pre, list(init.posts))
        if not it.finite:
            missing = [float(h) for h, r in zip(self.grounds, it.rolls) if r is None or r.touchdown_index is None]
            return self._result(it, np.full(S, 1.0 / S), SolverStatus.FAILED,
                                f"the initial policy does not reach the grounds {missing} within "
                                f"{p.pre_steps} flight periods (or grazes them)", 0, start)
        lam_H = it.leaf_weights(np.full(S, 1.0 / S), [(s, 0) for s in range(S)])
        status, message, lam = SolverStatus.MAX_ITERATIONS, f"{opts.max_iter} iterations without convergence", lam_H
        iteration = 0
        for iteration in range(1, opts.max_iter + 1):
            trunk, branches = it.reference_policy()
            step = self.regularized(lambda: tree_backward_pass(p, it, trunk, branches, lam_H, self.mu))
            if step is None:
                status, message = SolverStatus.FAILED, f"Q_uu not positive definite up to regularisation " \
                                                       f"{opts.reg_max:g}"
                break
            lam, expected = step.weights(it.leaf_costs)
            if expected <= opts.tol * (1.0 + abs(it.J)):
                if not step.clamped_set_holds(lam, opts.tol * (1.0 + abs(it.J))):
                    # the clamped set was chosen with λ_H; under λ* some bound's multiplier has the wrong sign:
                    # not stationary yet, the backward pass again with λ* (eq. (T16))
                    lam_H = lam
                    self._record(iteration, it, lam, expected, 0.0, 0.0, False)
                    continue
                unregularized = self._decrease_at_initial_regularization(it, trunk, branches, lam_H)
                if unregularized > opts.tol * (1.0 + abs(it.J)):
                    # Δ shrinks as μ grows: small only under a regularisation the line search forced up, it says
                    # nothing of stationarity (a kink: a touchdown on a period boundary, the lowest-foot guard)
                    status, message = SolverStatus.FAILED, (
                        f"the model's decrease {expected:.3g} is below tol·(1 + |J|) only at regularisation "
                        f"{self.mu:g}; at {opts.reg_init:g} it is {unregularized:.3g}: a cost kink (a touchdown on a "
                        f"period boundary) or curvature the Gauss–Newton model misses")
                    self._record(iteration, it, lam, expected, 0.0, 0.0, False)
                    break
                status, message = SolverStatus.CONVERGED, (f"the model's decrease of the worst case {expected:.3g} "
                                                           f"is below tol·(1 + |J|)")
                self._record(iteration, it, lam, expected, 0.0, 0.0, True)
                break
            trial, eps = self._line_search(it, trunk, branches, step, lam, expected)
            if trial is None:
                if not self.increase_regularization():
                    status, message = SolverStatus.FAILED, (
                        f"the line search found no decrease (expected {expected:.3g}) up to regularisation "
                        f"{opts.reg_max:g}: a cost kink (a touchdown on a period boundary) or curvature the "
                        f"Gauss–Newton model misses")
                    break
                self._record(iteration, it, lam, expected, 0.0, 0.0, False)
                continue
            reduction = it.J - trial.J
            it, lam_H = trial, trial.leaf_weights(lam, it.leaf_keys)
            lam = lam_H
            self.decrease_regularization()
            self._record(iteration, it, lam, expected, reduction, eps, True)
        lam = it.ground_weights(lam)
        if status is SolverStatus.CONVERGED:
            it = self._refine_branches(it)
        return self._result(it, lam, status, message, iteration, start)

    def _refine_branches(self, it: TreeIterate) -> TreeIterate:
        """Each leaf's branch brought to its own optimum with the trunk fixed (eq. (T15)): a branch acts on its
        leaf's cost alone, so this lowers the leaves the minimax left inactive (λ*_s = 0: their branches got no
        step) and changes neither the trunk, nor the active leaves (their branch gradients vanish at the
        optimum), nor the worst case."""
        opts = self.options
        for _ in range(opts.max_iter):
            trunk, branches = it.reference_policy()
            steps = [branch_backward_pass(self.problem, r, 1.0, self.mu) for r in it.rolls]
            if any(step is None for step in steps):
                return it
            expected = np.array([step.expected for step in steps])
            if np.all(expected <= opts.tol * (1.0 + np.abs(it.costs))):
                return it  # the gains executed are set by executed_policy
            improved = False
            for eps in opts.backtrack_c ** np.arange(int(math.log(opts.min_step) / math.log(opts.backtrack_c)) + 1):
                new = [FeedbackLaw(b.xs, b.us + eps * (step.kappa0 + step.kappas), step.Ks)
                       for b, step in zip(branches, steps)]
                trial = TreeIterate(self.problem, self.grounds, trunk, new)
                # leaf by leaf: the new branch where it lowers its leaf's cost enough, the old one elsewhere
                better = trial.costs <= it.costs - opts.armijo_b * eps * expected
                if better.any():
                    keep = [n if b else o for n, o, b in zip(new, branches, better)]
                    it = TreeIterate(self.problem, self.grounds, trunk, keep)
                    improved = True
                    break
            if not improved:
                return it
        return it

    def _decrease_at_initial_regularization(self, it, trunk, branches, lam_H) -> float:
        """Δ of the backward pass at μ = reg_init (0 when μ is already there; +inf when Q_uu + μI is not positive
        definite there): (T14) is judged without the regularisation a stalled line search has raised."""
        mu0 = self.options.reg_init
        if self.mu <= mu0:
            return 0.0
        step = tree_backward_pass(self.problem, it, trunk, branches, lam_H, mu0)
        return math.inf if step is None else step.weights(it.leaf_costs)[1]

    def executed_policy(self, it: TreeIterate, weights: np.ndarray) -> BranchedEventPolicy:
        """The policy returned for execution (module docstring, "The gains returned for execution"): the laws
        re-centred on ``it``'s rollouts, each branch with its own leaf's Riccati gains, the trunk with the tree's
        gains, every leaf weighted at least :data:`EXECUTION_WEIGHT_FLOOR` / S (``weights``: one a scenario, as
        :class:`EventTreeResult` holds them) and each node's μ scaled by its weight, the branches' without the box and
        the trunk's with it, at μ = reg_init or the smallest μ above it at which every Q_uu + μI is positive
        definite (the solve's gains where there is none up to reg_max)."""
        trunk, branches = it.reference_policy()
        unbounded = self.problem.with_control_bounds(None)
        own = [self._at_least_positive_definite(lambda mu, r=roll: branch_backward_pass(unbounded, r, 1.0, mu))
               for roll in it.rolls]
        branches = [law if step is None else FeedbackLaw(law.xs, law.us, step.Ks) for law, step in zip(branches, own)]
        S = len(self.grounds)
        lam = it.leaf_weights(np.maximum(np.asarray(weights, dtype=float), EXECUTION_WEIGHT_FLOOR / S),
                              [(s, 0) for s in range(S)])
        tree = self._at_least_positive_definite(
            lambda mu: tree_backward_pass(self.problem, it, trunk, branches, lam / lam.sum(), mu, conditional=True))
        if tree is not None:
            trunk = FeedbackLaw(trunk.xs, trunk.us, tree.trunk_K)
        return BranchedEventPolicy(self.grounds, trunk, branches)

    def _at_least_positive_definite(self, backward_pass):
        """``backward_pass(μ)`` at μ = reg_init, raised by reg_factor until it is not None (every Q_uu + μI
        positive definite); None past reg_max. The solve's own μ (which a stalled line search may have raised) is
        left alone."""
        opts = self.options
        mu = opts.reg_init
        out = backward_pass(mu)
        while out is None and mu <= opts.reg_max:
            mu = max(mu * opts.reg_factor, 1e-12)
            out = backward_pass(mu)
        return out

    def _line_search(self, it, trunk, branches, step, lam, expected):
        def try_step(eps):
            new_trunk = FeedbackLaw(trunk.xs, trunk.us + eps * step.trunk_kappa(lam), step.trunk_K)
            new_branches = [FeedbackLaw(b.xs, b.us + eps * step.branch_step(s, lam), step.branch_K[s])
                            for s, b in enumerate(branches)]
            return TreeIterate(self.problem, self.grounds, new_trunk, new_branches)

        trial, eps, _ = armijo_line_search(try_step, it.J, lambda e: e * expected, self.options)
        return trial, eps

    def _record(self, iteration, it, lam, expected, reduction, eps, accepted):
        self.history.append(IterationInfo(iteration, it.J, int(it.costs.argmax()), math.inf, 0.0, expected,
                                          reduction, eps, self.mu, accepted))

    def _result(self, it, lam, status, message, iterations, start) -> EventTreeResult:
        policy = self.executed_policy(it, lam) if it.finite else BranchedEventPolicy(self.grounds, it.trunk_law,
                                                                                       list(it.branch_laws))
        return EventTreeResult(policy, self.grounds.copy(), it.costs.copy(),
                               [None if r is None else r.touchdown_index for r in it.rolls],
                               [None if r is None or r.touchdown is None else r.touchdown.tau for r in it.rolls],
                               status, message, iterations, np.asarray(lam), list(self.history),
                               time.perf_counter() - start)


@dataclass
class TreeStep:
    """One backward pass: the gains of the trunk (N⁻, nu, nx) and of each branch, each leaf's feed-forward on the
    nodes it passes (trunk: (S, N⁻, nu), zero where the leaf has landed), and M of eq. (T13). With control bounds
    (eq. (T16)): the feed-forward every leaf shares, κ⁰ (the clamped components' step to their bound and the free
    components' answer to it; zero without a clamped component), on the trunk (N⁻, nu) and on each branch; its
    first-order effect on each leaf's cost, c (S,), and its curvature term q⁰; the clamped components of the trunk
    (N⁻, nu), whether each is at its lower bound, each leaf's Q_u^(s) on the trunk (S, N⁻, nu), and each branch's
    clamped components."""

    trunk_K: np.ndarray
    trunk_kappas: np.ndarray
    branch_K: list
    branch_kappa: list
    M: np.ndarray
    trunk_kappa0: np.ndarray
    branch_kappa0: list
    c: np.ndarray
    q0: float
    trunk_clamped: np.ndarray
    trunk_at_lower: np.ndarray
    trunk_Q_u: np.ndarray
    branch_clamped: list
    leaf_ground: np.ndarray  # each leaf's scenario (a scenario's pieces across a period boundary: eq. (T17))

    def trunk_kappa(self, lam: np.ndarray) -> np.ndarray:
        """κ_k = κ⁰_k + Σ_{s on k} λ_s κ^(s)_k (the per-leaf feed-forwards are zero off the leaf's path)."""
        return self.trunk_kappa0 + np.einsum("s,skj->kj", lam, self.trunk_kappas)

    def branch_step(self, s: int, lam: np.ndarray) -> np.ndarray:
        """Branch s's feed-forward step, κ⁰ + λ_s κ^(s), λ_s the weight of every leaf on the branch (the scenario's
        and its pieces', which share its branch gradient: eq. (T17))."""
        return self.branch_kappa0[s] + scenario_weights(self.leaf_ground, lam, len(self.branch_kappa))[s] * \
            self.branch_kappa[s]

    def weights(self, costs: np.ndarray) -> tuple[np.ndarray, float]:
        """λ* of eq. (T13) (with bounds, of (T16): J + c in place of J) and the model's decrease Δ."""
        shifted = costs + self.c
        lam = simplex_qp(self.M, shifted)
        model = float(lam @ shifted - 0.5 * lam @ self.M @ lam + 0.5 * self.q0)
        return lam, max(float(costs.max()) - model, 0.0)

    def clamped_set_holds(self, lam: np.ndarray, tol: float) -> bool:
        """Whether the trunk's clamped components, chosen with the weights λ_H of the backward pass, are still
        pushed out of the box by the gradient weighted with ``lam`` (λ*): the sign of the bound's multiplier at a
        stationary point of the bounded minimax (eq. (T16)). A branch's clamped set is its leaf's alone and does
        not depend on the weights."""
        if not self.trunk_clamped.any():
            return True
        g = np.einsum("s,skj->kj", lam, self.trunk_Q_u)[self.trunk_clamped]
        outward = np.where(self.trunk_at_lower[self.trunk_clamped], g, -g)
        return bool(np.all(outward >= -tol))


def regularized_solve(Q_uu: np.ndarray, mu: float):
    """(Q_uu + μI)'s Cholesky factor, None when it is not positive definite."""
    try:
        return np.linalg.cholesky(Q_uu + mu * np.eye(len(Q_uu)))
    except np.linalg.LinAlgError:
        return None


def _cho_solve(L, b):
    return np.linalg.solve(L.T, np.linalg.solve(L, b))


class NodeStep(NamedTuple):
    """One node's update: the gain K, each leaf's feed-forward κ^(s) (rows), each leaf's V_x (rows), V_xx, the
    node's part of M, and with bounds (eq. (T16)) the shared feed-forward κ⁰, the clamped components and which of
    them are at their lower bound."""

    K: np.ndarray
    kappas: np.ndarray
    V_x_rows: np.ndarray
    V_xx: np.ndarray
    M_part: np.ndarray
    kappa0: np.ndarray
    clamped: np.ndarray
    at_lower: np.ndarray
    K_full: np.ndarray   # eq. (7)'s gain −(Q_uu + μI)⁻¹Q_ux on every component (K itself without a clamped one)


def node_update(Q_x_rows, Q_u_rows, Q_xx, Q_uu, Q_ux, mu: float, box=None, weights=None) -> NodeStep | None:
    """Eqs. (7)–(8) at one node with one gradient a leaf (rows), None if Q_uu + μI is not positive definite.

    ``box``: (lower, upper) of the step about the node's reference control (u_lo − ū, u_hi − ū), or None. With a
    box, eq. (T16): the box QP min ½δᵀ(Q_uu + μI)δ + gᵀδ over the box, g = Σ_s weights_s Q_u^(s) (the step the
    weights λ_H would take), by projected Newton (:func:`rh_ddp.kernels.box_qp`, Box-DDP's); its clamped set C
    (the components at a bound whose gradient points out) is held at the QP's value b_C in κ⁰, whose free part
    −H_FF⁻¹H_FC b_C answers it; the gain rows and every leaf's κ^(s) are zero on C and those of the free block H_FF
    elsewhere. Without a clamped component everything is eq. (7) as without a box, to the bit."""
    L = regularized_solve(Q_uu, mu)
    if L is None:
        return None
    nu = len(Q_uu)
    clamped, at_lower, kappa0 = np.zeros(nu, dtype=bool), np.zeros(nu, dtype=bool), np.zeros(nu)
    if box is not None:
        clamped, at_lower, kappa0 = _box_step(L, Q_uu, mu, weights @ Q_u_rows, box)
    if not clamped.any():
        K = K_full = -_cho_solve(L, Q_ux)
        kappas = -_cho_solve(L, Q_u_rows.T).T
    else:
        K_full = -_cho_solve(L, Q_ux)
        free = np.flatnonzero(~clamped)
        K, kappas = np.zeros_like(Q_ux), np.zeros_like(Q_u_rows)
        if len(free):
            L_f = np.linalg.cholesky(Q_uu[np.ix_(free, free)] + mu * np.eye(len(free)))
            K[free] = -_cho_solve(L_f, Q_ux[free])
            kappas[:, free] = -_cho_solve(L_f, Q_u_rows[:, free].T).T
    M_part = -Q_u_rows @ kappas.T
    V_x_rows = Q_x_rows + Q_u_rows @ K
    V_xx = Q_xx + K.T @ Q_uu @ K + K.T @ Q_ux + Q_ux.T @ K
    return NodeStep(K, kappas, V_x_rows, 0.5 * (V_xx + V_xx.T), M_part, kappa0, clamped, at_lower, K_full)


def _box_step(L, Q_uu, mu: float, g: np.ndarray, box) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (T16)'s box QP at one node: (the clamped set C, which of C is at its lower bound, κ⁰), κ⁰ = 0 and C
    empty when the unconstrained step of g is inside the box."""
    from ..jit import dims
    from ..kernels import box_qp

    lo, hi = box
    nu = len(g)
    step = -_cho_solve(L, g)
    none = np.zeros(nu, dtype=bool)
    if np.all((lo <= step) & (step <= hi)):  # the QP's solution: nothing clamped
        return none, none, np.zeros(nu)
    H = np.ascontiguousarray(Q_uu + mu * np.eye(nu))
    x = np.clip(step, lo, hi)
    free = np.ones(nu, dtype=np.bool_)
    box_qp(H, np.ascontiguousarray(g, dtype=float), np.ascontiguousarray(lo, dtype=float),
           np.ascontiguousarray(hi, dtype=float), x, free, np.zeros((nu, nu)), dims(nu))
    clamped = ~free
    kappa0 = np.zeros(nu)
    if clamped.any():
        kappa0[clamped] = x[clamped]
        f = np.flatnonzero(free)
        if len(f):
            kappa0[f] = -np.linalg.solve(H[np.ix_(f, f)], H[np.ix_(f, np.flatnonzero(clamped))] @ x[clamped])
    return clamped, clamped & (x <= lo), kappa0


def _box_about(problem: TouchdownProblem, u_ref: np.ndarray):
    """(u_lo − ū, u_hi − ū): the box of a node's step about its reference control, None without bounds."""
    if not problem.bounded:
        return None
    return problem.u_lower - u_ref, problem.u_upper - u_ref


def tree_backward_pass(problem: TouchdownProblem, it: TreeIterate, trunk: FeedbackLaw, branches: list,
                       lam_H: np.ndarray, mu: float, conditional: bool = False) -> TreeStep | None:
    """Eqs. (T11)–(T13), and (T16) with bounds, over the comb tree of the iterate ``it``, its leaves those of eq.
    (T17) (``lam_H`` one weight a leaf, :attr:`TreeIterate.leaf_keys`); None if some Q_uu + μI is not positive
    definite. ``conditional``: μ at each node scaled by the weight of the leaves on it (a branch's by its own), so
    that every node's gains are those of its leaves' weights renormalised to 1 (:meth:`EventTreeSolver.executed_policy`)."""
    S, L, nx, nu = len(branches), len(it.leaf_rolls), problem.nx, problem.nu
    w = np.maximum(lam_H, _HESSIAN_WEIGHT_FLOOR / S)
    branch_w = scenario_weights(it.leaf_ground, w, S)  # a branch weighs every leaf on it (eq. (T17))
    M, c, q0 = np.zeros((L, L)), np.zeros(L), 0.0
    branch_K, branch_kappa, branch_kappa0, branch_clamped, heads = [], [], [], [], []
    for s, roll in enumerate(it.rolls):
        # a scenario's pieces share its branch (eq. (T17)): its Hessian weighs them all, and each has its gradient
        on_branch = np.flatnonzero(it.leaf_ground == s)
        weight = float(branch_w[s])
        out = branch_backward_pass(problem, roll, weight, mu * weight if conditional else mu)
        if out is None:
            return None
        branch_K.append(out.Ks)
        branch_kappa.append(out.kappas)
        branch_kappa0.append(out.kappa0)
        branch_clamped.append(out.clamped)
        heads.append((out.V_x0, out.V_xx0))
        M[np.ix_(on_branch, on_branch)] += out.M_ss
        c[on_branch] += out.c
        q0 += out.q0
    N = problem.pre_steps
    trunk_K, trunk_kappas, trunk_kappa0 = np.zeros((N, nu, nx)), np.zeros((L, N, nu)), np.zeros((N, nu))
    trunk_clamped, trunk_at_lower = np.zeros((N, nu), dtype=bool), np.zeros((N, nu), dtype=bool)
    trunk_Q_u = np.zeros((L, N, nu))
    landing = np.array([r.touchdown_index for r in it.leaf_rolls])
    V_x = np.zeros((L, nx))     # each leaf's trunk gradient at k + 1 (rows of leaves still flying after k)
    V_xx = np.zeros((nx, nx))   # the trunk's weighted Hessian at k + 1
    for k in reversed(range(int(landing.max()) + 1)):
        x, u = it.X[k], it.U[k]
        flying, here = np.flatnonzero(landing > k), np.flatnonzero(landing == k)
        on = np.concatenate([flying, here])
        cd = problem.running_derivatives(False, x, u)
        A, B = problem.flight_jacobians(x, u)
        Q_x, Q_u = np.zeros((L, nx)), np.zeros((L, nu))
        W_fly = float(w[flying].sum())
        Q_xx = W_fly * cd.l_xx + A.T @ V_xx @ A
        Q_uu = W_fly * cd.l_uu + B.T @ V_xx @ B
        Q_ux = W_fly * cd.l_ux + B.T @ V_xx @ A
        Q_x[flying] = cd.l_x + V_x[flying] @ A
        Q_u[flying] = cd.l_u + V_x[flying] @ B
        for s in here:  # the leaves landing in period k: their branches start here, through the saltation
            step = it.leaf_rolls[s].touchdown
            ct = problem.touchdown_derivatives(x, u, step)
            V_x0, V_xx0 = heads[it.leaf_ground[s]]  # a piece's: its scenario's branch head (eq. (T17))
            A_p, B_p = step.A_plus, step.B_plus
            Q_x[s] = ct.l_x + A_p.T @ V_x0
            Q_u[s] = ct.l_u + B_p.T @ V_x0
            Q_xx = Q_xx + w[s] * ct.l_xx + A_p.T @ V_xx0 @ A_p
            Q_uu = Q_uu + w[s] * ct.l_uu + B_p.T @ V_xx0 @ B_p
            Q_ux = Q_ux + w[s] * ct.l_ux + B_p.T @ V_xx0 @ A_p
        out = node_update(Q_x[on], Q_u[on], Q_xx, Q_uu, Q_ux, mu * float(w[on].sum()) if conditional else mu,
                          _box_about(problem, u), w[on])
        if out is None:
            return None
        trunk_K[k] = out.K
        trunk_kappas[on, k] = out.kappas
        trunk_kappa0[k] = out.kappa0
        trunk_clamped[k], trunk_at_lower[k] = out.clamped, out.at_lower
        trunk_Q_u[:, k] = Q_u
        M[np.ix_(on, on)] += out.M_part
        if out.clamped.any():
            c[on] += Q_u[on] @ out.kappa0
            q0 += float(out.kappa0 @ (Q_uu + mu * np.eye(nu)) @ out.kappa0)
        V_x = np.zeros((L, nx))
        V_x[on] = out.V_x_rows
        V_xx = out.V_xx
    return TreeStep(trunk_K, trunk_kappas, branch_K, branch_kappa, 0.5 * (M + M.T), trunk_kappa0, branch_kappa0, c,
                    q0, trunk_clamped, trunk_at_lower, trunk_Q_u, branch_clamped, it.leaf_ground.copy())


class BranchStep(NamedTuple):
    """One branch's backward pass: gains, the leaf's feed-forwards κ^(s), V_x and V_xx at the branch's head, its
    part of M_ss, and with bounds (eq. (T16)) the shared feed-forward κ⁰, its first-order effect c on the leaf's
    cost and its curvature term q⁰, and the clamped components (N⁺, nu)."""

    Ks: np.ndarray
    kappas: np.ndarray
    V_x0: np.ndarray
    V_xx0: np.ndarray
    M_ss: float
    kappa0: np.ndarray
    c: float
    q0: float
    clamped: np.ndarray
    Ks_full: np.ndarray  # eq. (7)'s gains on every component, clamped ones included

    @property
    def expected(self) -> float:
        """The first-order decrease of the leaf's cost along its own full step κ⁰ + κ^(s): M_ss − c."""
        return self.M_ss - self.c


def branch_backward_pass(problem: TouchdownProblem, roll: EventRollout, weight: float, mu: float) -> BranchStep | None:
    """Eq. (T11) along one leaf's branch, (T16) with bounds; None if some Q_uu + μI is not positive definite."""
    N, nx, nu = problem.post_steps, problem.nx, problem.nu
    l_x, l_xx = problem.terminal_derivatives(roll.xs_post[-1])
    V_x, V_xx = l_x[None, :], weight * l_xx
    Ks, kappas, kappa0s, M_ss, c, q0 = np.zeros((N, nu, nx)), np.zeros((N, nu)), np.zeros((N, nu)), 0.0, 0.0, 0.0
    clamped = np.zeros((N, nu), dtype=bool)
    Ks_full = np.zeros((N, nu, nx))
    one = np.array([weight])
    for j in reversed(range(N)):
        y, v = roll.xs_post[j], roll.us_post[j]
        cd = problem.running_derivatives(True, y, v)
        A, B = problem.stance_jacobians(y, v)
        Q_u, Q_uu = cd.l_u + V_x @ B, weight * cd.l_uu + B.T @ V_xx @ B
        out = node_update(cd.l_x + V_x @ A, Q_u, weight * cd.l_xx + A.T @ V_xx @ A, Q_uu,
                          weight * cd.l_ux + B.T @ V_xx @ A, mu, _box_about(problem, v), one)
        if out is None:
            return None
        Ks[j], Ks_full[j], V_x, V_xx = out.K, out.K_full, out.V_x_rows, out.V_xx
        kappas[j], kappa0s[j], clamped[j] = out.kappas[0], out.kappa0, out.clamped
        M_ss += float(out.M_part[0, 0])
        if out.clamped.any():
            c += float(Q_u[0] @ out.kappa0)
            q0 += float(out.kappa0 @ (Q_uu + mu * np.eye(nu)) @ out.kappa0)
    return BranchStep(Ks, kappas, V_x[0], V_xx, M_ss, kappa0s, c, q0, clamped, Ks_full)
