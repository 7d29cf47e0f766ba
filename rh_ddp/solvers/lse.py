r"""Robust Hybrid DDP, Algorithms 1–3 of the paper; HS-DDP is the same solver with D = {0}.

One iteration:

1. **Backward pass** (Algorithm 1) along the trajectory of the worst vertex w of the last forward pass:
   :func:`rh_ddp.riccati.riccati_sweep` over every stage segment, :func:`rh_ddp.riccati.reset_step` at a reset
   (eq. 11 when D = {0}, eqs. 17–24 otherwise). If some Q_uu + μI is not positive definite, μ is raised and the
   pass restarts (Levenberg–Marquardt).
2. **Forward pass** (Algorithm 2): for ε = 1, ½, ¼, ... roll the policy ū + εκ + K(x ⊖ x̄) out under every vertex
   d_i through the full reset and accept the first ε satisfying the Armijo condition on the worst-case cost,

   .. math::  \max_i J(x_0, \bar u; d_i) \le J_{\max}^{\text{prev}} - b\,\Delta V(\epsilon), \qquad
              \Delta V(\epsilon) = -(\epsilon \textstyle\sum\kappa^\top Q_u + \epsilon^2 \sum \tfrac12 \kappa^\top Q_{uu}\kappa)

   with the paper's b = 0.5 and backtracking factor c = 0.5 (eq. 25; we scale the expected reduction with ε, the
   usual Armijo form, so short steps can be accepted). The worst vertex's trajectory goes to the next backward pass.
3. **α annealing** (§4.3): Theorem 1 only bounds an iteration's increase of the worst case by log(v)/α, so when an
   accepted reduction falls below log(v)/α — or no step is accepted — the surrogate at this α has nothing more to
   give, and α is multiplied by ``alpha_growth`` (up to ``alpha_max``).

Stopping: *converged* when, at α = α_max (always, for D = {0}), the expected reduction or the accepted one is
below ``tol``·(1 + |J|); *max-iterations* at the cap; *failed* (with a reason) when the regularisation exceeds its
maximum or the model returns NaN/Inf where no smaller step avoids it. In every case the result holds the last
iterate that was accepted, never a NaN; when the model returns NaN or Inf the message names the step and the model
(:func:`rh_ddp.rollout.first_non_finite`: "the reset (ImpactReset) at step 12 returned NaN or Inf from a finite
state x_12 ..."), for rollouts and for Jacobians alike.

The initial trajectory is the rollout of the warm start under every vertex (Algorithm 3, line 3, rolled out
under all vertices rather than d_nom alone, so that J_max^prev is the true worst case from the first iteration).
The warm start is U_WS (controls, open loop) or a policy / result (with its gains and constraint multipliers).

Beyond the paper: control bounds (:class:`rh_ddp.problem.ControlBounds`) the way Box-DDP holds them, the control
step of each backward step a box-constrained QP and every rollout clamped (:mod:`rh_ddp.riccati`); step
constraints (a switching surface at the reset, terminal equalities) by an augmented-
Lagrangian outer loop (:mod:`rh_ddp.constraints`), and ``SolverOptions.adaptive_beta``, a trust-region-like scale
η on β (off by default; with it, an accepted step is still a decrease of the true worst case, but one taken with
η < 1 is not covered by Theorem 1). Gains, Jacobians and value derivatives live in the tangent space of the
problem's state (:mod:`rh_ddp.state`), so floating bases work on their manifold.

Kernels: the Riccati recursion of each stage segment is one compiled sweep (:func:`rh_ddp.riccati.riccati_sweep`,
for any model: it takes the stacked derivatives) and each reset node's worst case (eqs. 22–24) one compiled call
(:func:`rh_ddp.lse.worst_case_value`), both numba kernels of :mod:`rh_ddp.kernels` and the package's only
implementations; when every model declares affine dynamics and quadratic costs the solver rolls out and costs all
vertices in one compiled call (:class:`rh_ddp.rollout.LinearQuadraticRollout`), other models use the generic
rollout (:func:`rh_ddp.rollout.simulate`). ``tests/reference_kernels.py`` keeps numpy versions of the two kernels
as oracles: a solver with them gives the same iterates up to rounding (tests/test_fast_path.py: 1e-10).

The horizon is a sequence of nodes (:mod:`rh_ddp.problem`): the backward pass is one loop over the problem's
segments in reverse, the forward pass one loop over them forward, and a reset node has no control (its gains and
feed-forward are zero). Any number of reset nodes may have D = {0}; the robust update handles one reset node whose
D has several vertices. :func:`rh_ddp.solve` plans through several uncertain impacts with
:class:`rh_ddp.solvers.epigraph.ScenarioTreeSolver` (the worst case over the scenario tree, in epigraph form), and
through one with it too when ``SolverOptions.robust_model`` asks for the epigraph: near a minimax optimum two
vertices tie, and the log-sum-exp model of this solver, expanded about one of them, either mistakes which is worst
(the other vertices' values are Taylor expansions at their offsets) or, with the β that keeps it an
over-approximation, allows no step (docs/solver.md, "Why RH-DDP's line search stops").
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ..constraints import AugmentedLagrangian, ConstraintOptions
from ..declared import kept
from ..derivatives import Derivatives, NonFinite, ProblemDerivatives
from ..errors import OptionError, ProblemDefinitionError
from ..lse import worst_case_value
from ..problem import HybridProblem, ResetNode, StageNode, unsupported_node
from ..riccati import (ControlBox, compiled_reset_step, evaluation_sweep, reset_step, reset_step_from_vertex_models,
                       riccati_sweep)
from ..rollout import LinearQuadraticRollout, Policy, first_non_finite, hold_finite, simulate, trajectory_costs
from .options import X0_BOX_NEEDS_EPIGRAPH
from .base import (IterationInfo, Iterate, LevenbergMarquardt, SolveResult, SolverOptions, SolverStatus,
                   armijo_line_search, augmented_lagrangian_loop, line_search_stopped, with_constraint_merit)

__all__ = ["DDPSolver", "solve_lse"]


class DDPSolver(LevenbergMarquardt):
    """RH-DDP (Algorithms 1–3) at fixed constraint multipliers, in the shape of Crocoddyl's ``SolverDDP``.

    :meth:`solve` only calls the named steps: :meth:`compute_derivatives`, :meth:`backward_pass` (raising the
    regularisation with :meth:`increase_regularization` until every Q_uu + μI is positive definite),
    :meth:`forward_pass` (:meth:`try_step` for ε = 1, c, c², ...), :meth:`anneal` (α), :meth:`decrease_regularization`
    and :meth:`stopping_test`. The backward pass is one loop over the problem's segments in reverse, in which a
    stage segment runs the Riccati recursion (:meth:`stage_backward`, :func:`rh_ddp.riccati.riccati_sweep`,
    compiled) and a reset node the worst-case update (:meth:`reset_backward`, :func:`rh_ddp.riccati.reset_step`);
    :meth:`node_steps` is the one place that matches on node kinds.

    ``terms`` is the one extension point for what the cost does not hold (the augmented Lagrangian of step
    constraints, :class:`rh_ddp.constraints.AugmentedLagrangian`): ``terms.add_to_value(step, x, V_x, V_xx)`` at
    the end and before each reset node in the backward pass, and ``terms.values(X)`` added to the rollouts' costs
    (the merit the line search compares). Scratch space and the iterate live here, not in the problem.
    """

    def __init__(self, problem: HybridProblem, options: SolverOptions | None = None, callbacks=(), terms=None):
        self.problem = problem
        self.options = opts = options or SolverOptions()
        self.callbacks = list(callbacks)
        self.terms = terms if terms else None
        if problem.x0_box is not None:
            raise OptionError(X0_BOX_NEEDS_EPIGRAPH)
        uncertain = problem.uncertain_resets
        if len(uncertain) > 1:
            raise ProblemDefinitionError(
                f"DDPSolver handles one reset node with an uncertain disturbance (more than one vertex); this problem "
                f"has {len(uncertain)} (at steps {', '.join(str(seg.lo) for seg in uncertain)}): solve it with "
                f"rh_ddp.solve, which plans through several over their scenario tree (ScenarioTreeSolver).")
        self.vertices = problem.scenario_vertices()          # (v, nd): the scenarios every rollout runs
        self.robust = self.vertices.shape[0] > 1
        n, ndx, nu = problem.horizon, problem.ndx, problem.nu
        self.Ks = np.zeros((n, nu, ndx))  # gains act on tangent vectors x ⊖ x̄ (ndx = nx for a Euclidean state)
        self.kappas = np.zeros((n, nu))
        self.beta = 0.0                   # β of the last reset update (0 for D = {0})
        self.alpha = float(opts.alpha0) if self.robust else float(opts.alpha_max)
        self.mu = opts.reg_init
        self.eta = 1.0                    # the β scale of adaptive_beta
        store = kept(problem)  # what the same problem's last solve built from the same declarations (rh_ddp.declared)
        self.fast_rollout = LinearQuadraticRollout.for_problem(problem, store)  # None unless every model declares it
        self.derivatives = ProblemDerivatives(problem, store)  # the shared derivatives layer (rh_ddp.derivatives)
        if "control box" not in store:  # the control bounds, set about each pass's controls
            store["control box"] = ControlBox.of(problem.u_bounds, n, nu)
        self._box = store["control box"]
        self.iterate: Iterate | None = None
        self.iterate_Ks = self.Ks.copy()  # the gains the accepted iterate was rolled out with
        self._derivatives_of, self._derivatives = None, None  # the iterate's derivatives, taken once per iterate
        self._offsets = {}  # (reset step, linearisation vertex) -> that reset's vertex offsets δd_i
        self._backward_steps = [(seg, self.node_steps(seg.node)[0]) for seg in reversed(problem.segments)]
        self.history: list[IterationInfo] = []

    # -- rollouts ----------------------------------------------------------------------------------------------
    def rollout(self, policy: Policy, kappas=None, step: float = 0.0) -> Iterate:
        """The policy (with step ε·κ) rolled out under every vertex and costed (plus the extra terms' merit)."""
        problem = self.problem
        if self.fast_rollout is not None:
            it = Iterate(*self.fast_rollout(policy, self.vertices, kappas, step))
        else:
            X, U = simulate(problem, policy, self.vertices, kappas, step)
            it = Iterate(X, U, trajectory_costs(problem, X, U))
        if self.terms:  # the merit: eq. (2) plus the constraint terms
            it.costs = with_constraint_merit(it.costs, it.X, lambda X, rows: self.terms.values(X))
        return it

    def set_candidate(self, policy: Policy) -> Iterate:
        """Roll the warm start out under every vertex and make it the current iterate (Algorithm 3, line 3)."""
        self.iterate = self.rollout(policy)
        self.iterate_Ks = policy.Ks.copy()
        return self.iterate

    # -- derivatives -------------------------------------------------------------------------------------------
    def compute_derivatives(self, xs, us, d, lo: int = 0) -> Derivatives:
        """Every node's derivatives along (xs, us) under the scenario d (:meth:`rh_ddp.derivatives.ProblemDerivatives.
        along`, from node ``lo`` on), with the control bounds about us (unbounded when the problem has none);
        :class:`rh_ddp.derivatives.NonFinite` naming the first node whose derivatives are NaN or Inf."""
        der = self.derivatives.along(xs, us, d, lo)
        der.box = self._box.about(us) if self.problem.u_bounds is not None else self._box
        return der

    # -- backward pass -----------------------------------------------------------------------------------------
    def backward_pass(self, xs=None, us=None, w: int | None = None, derivatives: Derivatives | None = None):
        """Algorithm 1 along (xs, us) of vertex w (default: the current iterate's worst vertex): fills Ks, kappas
        and β; returns (Σκ'Q_u, Σ½κ'Q_uuκ), or None if some Q_uu + μI is not positive definite."""
        of_iterate = xs is None and derivatives is None
        if xs is None:
            w = self.iterate.w
            xs, us = self.iterate.X[w], self.iterate.U[w]
        w = 0 if w is None else w
        d_w = self.vertices[w]
        if of_iterate and self._derivatives_of is self.iterate:
            der = self._derivatives  # the same iterate at a larger μ, or after a rejected step: not again
        else:
            der = derivatives if derivatives is not None else self.compute_derivatives(xs, us, d_w)
            if of_iterate:
                self._derivatives_of, self._derivatives = self.iterate, der
        p, opts = self.problem, self.options
        V_x, V_xx = der.V_x, der.V_xx
        if self.terms:
            V_x, V_xx = self.terms.add_to_value(p.horizon, xs[p.horizon], V_x, V_xx)  # terminal constraints
        self.beta = 0.0
        dV = np.zeros(2)
        for seg, backward in self._backward_steps:  # each node kind's step: Riccati (stage), robust update (reset)
            value = backward(seg, der, V_x, V_xx, dV, d_w)
            if value is None:
                return None
            V_x, V_xx = value
            if self.terms:  # a constraint on x_lo: a switching surface (a reset node's), or between resets
                V_x, V_xx = self.terms.add_to_value(seg.lo, xs[seg.lo], V_x, V_xx)
        dV1, dV2 = float(dV[0]), float(dV[1])
        if not (math.isfinite(dV1) and math.isfinite(dV2)):
            raise NonFinite("the backward pass produced NaN or Inf")
        return dV1, dV2

    def node_steps(self, node):
        """The one place this solver matches on node kinds: (the backward step, the evaluation step) it takes at
        ``node``. A node of a type derived from a kind gets that kind's steps; one of no known kind is refused with
        :func:`rh_ddp.problem.unsupported_node`'s sentence, as :class:`rh_ddp.solvers.epigraph.ScenarioTreeSolver`
        refuses it."""
        match node:
            case StageNode():
                return self.stage_backward, self.stage_evaluation
            case ResetNode():
                return self.reset_backward, self.reset_evaluation
        raise unsupported_node(node)

    def stage_backward(self, seg, derivatives: Derivatives, V_x, V_xx, dV, d_w):
        """The value expansion at a stage segment's first node from the one after its last: the Riccati recursion,
        eqs. (6)–(8) (:meth:`riccati` fills its gains and adds to the expected change dV); None if some
        Q_uu + μI is not positive definite."""
        V_x, V_xx = np.array(V_x, dtype=float), np.array(V_xx, dtype=float)  # updated in place by the sweep
        if not self.riccati(seg, derivatives, V_x, V_xx, dV):
            return None
        return V_x, V_xx

    def reset_backward(self, seg, derivatives: Derivatives, V_x, V_xx, dV, d_w):
        """The value expansion just before a reset node from the one just after it: eq. (11) for D = {0}, the robust
        update of eqs. (17)–(24) otherwise (:func:`rh_ddp.riccati.reset_step`, at this solver's α, β rule and β
        scale); no control, so the gains and feed-forward at this node are zero. With control bounds the vertex
        quadratics come from each vertex's own trajectory (:meth:`vertex_models`), not from offsets about the
        linearisation vertex's."""
        node = seg.node
        models = None
        if self.problem.u_bounds is not None and node.disturbances.num_vertices > 1:
            models = self.vertex_models(seg, derivatives)  # None where no control after the reset is clamped
        if models is not None:
            # clamped controls make the vertices' values piecewise: each is expanded along its own trajectory
            rs = reset_step_from_vertex_models(*models, self.alpha, self.options.beta_rule, self.worst_case, self.eta)
        else:
            P_x, P_d = derivatives.resets[seg.lo]
            if self.worst_case is worst_case_value:  # the same update in one compiled call
                c = np.ascontiguousarray
                rs = compiled_reset_step(c(P_x, dtype=float), c(P_d, dtype=float), c(V_x, dtype=float),
                                         c(V_xx, dtype=float), self.vertex_offsets(seg, d_w), self.alpha,
                                         self.options.beta_rule, self.eta)
            else:
                rs = reset_step(P_x, P_d, V_x, V_xx, self.vertex_offsets(seg, d_w), self.alpha,
                                self.options.beta_rule, self.worst_case, self.eta)
        if rs.worst_case is not None:
            self.beta = rs.worst_case.beta
        self.Ks[seg.lo] = 0.0
        self.kappas[seg.lo] = 0.0
        return rs.V_x, rs.V_xx

    def vertex_offsets(self, seg, d_w) -> np.ndarray:
        """The reset node ``seg``'s vertex offsets δd_i about the scenario d_w (``ResetNode.vertex_offsets``), kept
        by linearisation scenario: the vertices do not change during a solve, and d_w is one of them."""
        key = (seg.lo, d_w.tobytes())
        offsets = self._offsets.get(key)
        if offsets is None:
            offsets = self._offsets[key] = np.ascontiguousarray(seg.node.vertex_offsets(d_w[seg.columns]),
                                                                dtype=float)
        return offsets

    def stage_evaluation(self, s, i: int, der: Derivatives, V_x, V_xx, Ks_i, kappas_i, dV) -> tuple:
        """Vertex i's value expansion through the stage segment ``s`` under its own step (Ks_i, κ_i), eqs. (6) and
        (8) (:func:`rh_ddp.riccati.evaluation_sweep`, V_x, V_xx updated in place), and its stage costs there."""
        X, U = self.iterate.X, self.iterate.U
        togo = float(np.sum(s.node.cost.value(X[i, s.lo:s.hi], U[i, s.lo:s.hi])))
        evaluation_sweep(der.l_x, der.l_u, der.l_xx, der.l_uu, der.l_ux, der.f_x, der.f_u, V_x, V_xx, s.lo, s.hi,
                         Ks_i, kappas_i, dV, self._box)
        return V_x, V_xx, togo

    def reset_evaluation(self, s, i: int, der: Derivatives, V_x, V_xx, Ks_i, kappas_i, dV) -> tuple:
        """Vertex i's value expansion through the reset node ``s`` at its own state and disturbance (eq. 11): no
        control, no stage cost."""
        P_x, _ = s.node.reset.jacobians(self.iterate.X[i, s.lo], self.vertices[i][s.columns])
        return np.ascontiguousarray(P_x.T @ V_x), np.ascontiguousarray(P_x.T @ V_xx @ P_x), 0.0

    def vertex_models(self, seg, derivatives: Derivatives, only_if_clamped: bool = True
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(A (v, ndx, ndx), B (v, ndx), C (v,)): each vertex's cost-to-go after the reset node ``seg`` under the
        step this backward pass has computed for the nodes after it, expanded along that vertex's own trajectory,
        as a quadratic of the state just before the reset, h_i(δx) = ½δx'A_iδx + B_iδx + C_i. ``derivatives``:
        the backward pass's, along the linearisation vertex (reused for it).

        Where control bounds bind, the vertices do not share one quadratic about the linearisation vertex: a
        control clamped on one vertex's trajectory responds on another's. So each vertex i gets its own step,
        what the shared policy ū + κ + K(x ⊖ x̄), clamped, changes on its trajectory: κ_i,k = clamp(ū_k + κ_k +
        K_k(x_i,k ⊖ x̄_k)) − u_i,k, with gains K_k on the components that policy leaves inside the box and 0 on
        the clamped ones; then eqs. (6) and (8) along its trajectory (:func:`rh_ddp.riccati.evaluation_sweep`),
        and C_i its cost-to-go plus the predicted change. On linear-quadratic problems without bounds this is
        exactly the shared quadratic with offsets (eq. 18). None (unless ``only_if_clamped`` is False) when no
        control after the reset is at a bound, on any vertex, now or after the step: then that shared quadratic is
        used, as without bounds."""
        p = self.problem
        it = self.iterate
        X, U, w = it.X, it.U, it.w
        n, m = p.horizon, seg.lo
        lower, upper = self._box.lower, self._box.upper  # ±inf without bounds
        after = [s for s in p.segments if s.lo > m]
        ks = np.array([k for k in range(m + 1, n) if k not in p.reset_steps], dtype=int)  # the controls after it
        u_new = np.array([[U[w, k] + self.kappas[k] + self.Ks[k] @ p.state.difference(X[w, k], X[i, k])
                           for k in ks] for i in range(X.shape[0])])        # (v, steps, nu), unclamped
        lo_k, hi_k = lower[ks], upper[ks]
        clamped = np.any(u_new <= lo_k) or np.any(u_new >= hi_k) or np.any(U[:, ks] <= lo_k) or np.any(U[:, ks] >= hi_k)
        if only_if_clamped and not clamped:
            return None
        A, B, C = [], [], []
        for i in range(X.shape[0]):
            der = derivatives if i == w else self.compute_derivatives(X[i], U[i], self.vertices[i], lo=m)
            V_x, V_xx = np.array(der.V_x), np.array(der.V_xx)
            if self.terms:
                V_x, V_xx = self.terms.add_to_value(n, X[i, n], V_x, V_xx)
                V_x, V_xx = np.ascontiguousarray(V_x, dtype=float), np.ascontiguousarray(V_xx, dtype=float)
            Ks_i, kappas_i = np.zeros_like(self.Ks), np.zeros_like(self.kappas)
            kappas_i[ks] = np.clip(u_new[i], lo_k, hi_k) - U[i, ks]
            Ks_i[ks] = ((u_new[i] > lo_k) & (u_new[i] < hi_k))[:, :, None] * self.Ks[ks]
            dV = np.zeros(2)
            togo = float(p.terminal_cost.value(X[i, n]))
            for s in reversed(after):
                _, evaluation = self.node_steps(s.node)
                V_x, V_xx, cost = evaluation(s, i, der, V_x, V_xx, Ks_i, kappas_i, dV)
                togo += cost
                if self.terms:  # constraints on x_lo after the reset, along this vertex's own trajectory
                    V_x, V_xx = self.terms.add_to_value(s.lo, X[i, s.lo], V_x, V_xx)
                    V_x, V_xx = np.ascontiguousarray(V_x, dtype=float), np.ascontiguousarray(V_xx, dtype=float)
            P_x, _ = seg.node.reset.jacobians(X[w, m], self.vertices[i][seg.columns])
            A.append(P_x.T @ V_xx @ P_x)
            B.append(P_x.T @ V_x)
            C.append(togo + dV[0] + dV[1])
        return np.array(A), np.array(B), np.array(C)

    @property
    def worst_case(self):
        """Eqs. (22)–(24) from (A, B, C, α, rule), for :func:`rh_ddp.riccati.reset_step` (a test swaps in its
        numpy oracle)."""
        return worst_case_value

    def riccati(self, seg, der: Derivatives, V_x, V_xx, dV) -> bool:
        """Eqs. (6)–(8) over a stage segment, from its end to its start; V_x, V_xx updated in place; False if some
        Q_uu + μI is not positive definite."""
        return riccati_sweep(der.l_x, der.l_u, der.l_xx, der.l_uu, der.l_ux, der.f_x, der.f_u, V_x, V_xx, seg.lo,
                             seg.hi, self.mu, self.Ks, self.kappas, dV, der.box) is None

    # -- regularisation and annealing --------------------------------------------------------------------------
    def anneal(self) -> bool:
        """α ← α·growth up to α_max (§4.3); False if α is already there (or D = {0})."""
        if self.robust and self.alpha < self.options.alpha_max:
            self.alpha = min(self.alpha * self.options.alpha_growth, self.options.alpha_max)
            return True
        return False

    # -- forward pass ------------------------------------------------------------------------------------------
    def try_step(self, eps: float) -> Iterate:
        """The rollout of ū + εκ + K(x ⊖ x̄) about the current iterate's worst vertex."""
        w = self.iterate.w
        return self.rollout(Policy(self.iterate.X[w], self.iterate.U[w], self.Ks), self.kappas, eps)

    def forward_pass(self, dV1: float, dV2: float):
        """Eq. (25): the first ε = 1, c, c², ... whose worst case satisfies the Armijo condition
        J ≤ J_prev − b ΔV(ε); returns (trial or None, ε, the shortest diverged (ε, trial) or None)."""
        return armijo_line_search(self.try_step, self.iterate.J, lambda eps: -(eps * dV1 + eps * eps * dV2),
                                  self.options)

    # -- stopping tests ----------------------------------------------------------------------------------------
    def stopping_test(self, reduction: float, scale: float) -> bool:
        """Converged: at α = α_max (always, for D = {0}), a reduction (the expected one of a backward pass, or the
        accepted one of a step) below tol·scale, scale = 1 + |J| of the iterate the iteration started from."""
        if self.robust and self.alpha < self.options.alpha_max:
            return False
        return reduction <= self.options.tol * scale

    # -- the loop ----------------------------------------------------------------------------------------------
    def solve(self, warm: Policy, it0: int = 0, alpha0: float | None = None) -> SolveResult:
        """The DDP iterations (Algorithm 3) from the warm-start policy; iterations are numbered from ``it0``."""
        p, opts = self.problem, self.options
        n, nu = p.horizon, p.nu
        t_start = time.perf_counter()
        if alpha0 is not None and self.robust:
            self.alpha = float(alpha0)
        log_v = math.log(self.vertices.shape[0])
        D = self.vertices
        cur = self.set_candidate(warm)
        if not cur.finite:  # no iterate to keep: the diverged rollout made finite (SolveResult's docstring)
            node = first_non_finite(p, cur.X, cur.U, D)
            X, U = hold_finite(cur.X, cur.U)
            w = node.row if node is not None else cur.w
            why = f": {node.what}" if node is not None else ""
            return SolveResult(xs=X[w].copy(), us=U[w].copy(), Ks=warm.Ks.copy(), kappas=np.zeros((n, nu)),
                               worst_cost=math.inf, worst_vertex=w, vertices=D, vertex_costs=cur.costs.copy(),
                               vertex_xs=X, status=SolverStatus.FAILED,
                               message=f"the rollout of the initial controls gives NaN or Inf{why}", iterations=0,
                               history=self.history, solve_time_s=time.perf_counter() - t_start, alpha=self.alpha)
        status, message = SolverStatus.MAX_ITERATIONS, f"reached the iteration cap ({opts.max_iter})"
        it = it0
        while it < opts.max_iter:
            try:
                dV = self.regularized(self.backward_pass)
            except NonFinite as exc:
                status, message = SolverStatus.FAILED, str(exc)
                break
            if dV is None:
                status, message = SolverStatus.FAILED, f"Q_uu stayed indefinite up to regularisation {opts.reg_max:g}"
                break
            dV1, dV2 = dV
            expected = -(dV1 + dV2)
            scale = 1.0 + abs(self.iterate.J)
            if expected <= opts.tol * scale:
                if self.anneal():
                    continue  # nothing to gain at this α: anneal and redo the backward pass (not an iteration)
                status, message = SolverStatus.CONVERGED, "expected reduction below tolerance"
                break
            trial, eps, diverged = self.forward_pass(dV1, dV2)
            accepted = trial is not None
            alpha_used = self.alpha
            if accepted:
                reduction = self.iterate.J - trial.J
                self.iterate, self.iterate_Ks = trial, self.Ks.copy()
                self.decrease_regularization()
            else:
                reduction = 0.0
            info = IterationInfo(it, self.iterate.J, self.iterate.w, alpha_used, self.eta * self.beta, expected,
                                 reduction, eps, self.mu, accepted,
                                 self.terms.violation(self.iterate.X) if self.terms else 0.0)
            self.history.append(info)
            for cb in self.callbacks:
                cb(info)
            it += 1
            if self.robust and opts.adaptive_beta:
                if accepted and eps == 1.0 and reduction >= expected:
                    self.eta = max(0.1 * self.eta, 1e-8)
                elif self.eta < 1.0 and (not accepted or eps < 1.0):
                    self.eta = min(1.0, 10.0 * self.eta)
                    if not accepted:
                        continue  # retry with a more conservative model before annealing α or regularising
            if accepted:
                if self.robust and self.alpha < opts.alpha_max and reduction < log_v / self.alpha:
                    self.anneal()
                elif self.stopping_test(reduction, scale):
                    status, message = SolverStatus.CONVERGED, "accepted reduction below tolerance"
                    break
            elif not self.anneal():
                if not self.increase_regularization():
                    status, message = line_search_stopped(p, expected, scale, opts, diverged, D)
                    break
        cur = self.iterate
        w = cur.w
        return SolveResult(xs=cur.X[w].copy(), us=cur.U[w].copy(), Ks=self.iterate_Ks, kappas=self.kappas.copy(),
                           worst_cost=cur.J, worst_vertex=w, vertices=D, vertex_costs=cur.costs.copy(),
                           vertex_xs=cur.X.copy(), status=status, message=message, iterations=it - it0,
                           history=self.history, solve_time_s=time.perf_counter() - t_start, alpha=self.alpha)


def solve_lse(problem: HybridProblem, warm: Policy, warm_multipliers=None, options: SolverOptions | None = None,
              callbacks=(), constraint_options: ConstraintOptions | None = None) -> SolveResult:
    """RH-DDP from the warm-start policy; with step constraints the augmented-Lagrangian outer loop
    (:func:`rh_ddp.solvers.base.augmented_lagrangian_loop`) around DDPSolver, the multipliers entering it as its
    ``terms``; ``warm_multipliers`` (λ list, ρ) of a warm-start result resume them."""
    opts = options or SolverOptions()
    if not problem.constraints:
        return DDPSolver(problem, opts, callbacks).solve(warm)
    t_start = time.perf_counter()
    al = AugmentedLagrangian(problem, constraint_options)
    if warm_multipliers is not None and [lam.shape for lam in warm_multipliers[0]] == [lam.shape for lam in al.lams]:
        al.lams = [np.array(lam, dtype=float) for lam in warm_multipliers[0]]
        al.rho = max(al.rho, float(warm_multipliers[1]))
    history: list[IterationInfo] = []
    last = {"warm": warm, "alpha": opts.alpha0, "result": None}

    def inner(done: int, cap: int, tol: float):
        """DDP at fixed multipliers, from the last inner solve's policy and α."""
        res = DDPSolver(problem, dataclasses.replace(opts, tol=tol, max_iter=cap), callbacks, al).solve(
            last["warm"], done, last["alpha"])
        history.extend(res.history)
        last.update(warm=res.policy, alpha=res.alpha, result=res)
        return res.status, res.message, len(res.history), res.vertex_xs

    status, message, iterations, violation = augmented_lagrangian_loop(al, opts, inner)
    res = last["result"]
    # Report eq. (2) itself, without the augmented-Lagrangian terms, for the returned policy (a policy that never
    # had a finite rollout reproduces its divergence: kept finite as DDPSolver.solve keeps it).
    X, U = simulate(problem, res.policy, res.vertices)
    costs = trajectory_costs(problem, X, U)
    X, U = hold_finite(X, U)
    w = int(np.argmax(costs))
    return SolveResult(xs=X[w].copy(), us=U[w].copy(), Ks=res.Ks, kappas=res.kappas, worst_cost=float(costs[w]),
                       worst_vertex=w, vertices=res.vertices, vertex_costs=costs, vertex_xs=X, status=status,
                       message=message, iterations=iterations, history=history,
                       solve_time_s=time.perf_counter() - t_start, alpha=res.alpha, constraint_violation=violation,
                       multipliers=[lam.copy() for lam in al.lams], penalty=al.rho)
