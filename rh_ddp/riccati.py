r"""One backward step of Gauss–Newton DDP, eqs. (6)–(8), and the value update across a reset, eqs. (11), (17)–(24).

Continuous step (V' = value expansion at k+1; μ is the Levenberg–Marquardt regularisation of Q_uu):

.. math::

    Q_x = l_x + f_x^\top V_x', \quad Q_u = l_u + f_u^\top V_x', \quad
    Q_{xx} = l_{xx} + f_x^\top V_{xx}' f_x, \quad Q_{uu} = l_{uu} + f_u^\top V_{xx}' f_u, \quad
    Q_{ux} = l_{ux} + f_u^\top V_{xx}' f_x                                                            \quad (6)

    \kappa = -(Q_{uu} + \mu I)^{-1} Q_u, \quad K = -(Q_{uu} + \mu I)^{-1} Q_{ux}                       \quad (7)

    V_x = Q_x + K^\top Q_{uu}\kappa + K^\top Q_u + Q_{ux}^\top \kappa, \quad
    V_{xx} = Q_{xx} + K^\top Q_{uu} K + K^\top Q_{ux} + Q_{ux}^\top K                                  \quad (8)

(8) is written in the form that stays exact for the regularised gains; with μ = 0 it equals the paper's.
The expected change of cost for a step ε is ε·Σ κ'Q_u + ε²·Σ ½κ'Q_uu κ (eq. 8a's two parts).

Control bounds (Box-DDP, Tassa, Mansard & Todorov 2014): with lower ≤ ū_k + δu ≤ upper about the reference
control ū_k (the linearisation vertex's), the feed-forward of (7) becomes the box-constrained QP

.. math::  \kappa = \arg\min_{\text{lower} - \bar u_k \le \delta u \le \text{upper} - \bar u_k}
           \tfrac12 \delta u^\top (Q_{uu} + \mu I)\, \delta u + Q_u^\top \delta u

solved by projected Newton (:func:`rh_ddp.kernels.box_qp`), and every rollout clamps its controls to the box
(:func:`rh_ddp.rollout.simulate`); (8) holds as written (it is exact for any κ, K). Where the unconstrained κ is
inside the box nothing changes, so an inactive bound gives the unconstrained iterates bit for bit.

Unlike Box-DDP we keep the gains of (7) for the clamped components instead of zeroing them. Box-DDP zeroes them
because, on its one trajectory, a clamped actuator cannot respond to a small state change. Here the gains also
act on the other vertices' trajectories after the reset, which are far from the linearisation vertex and often
not clamped where it is (on the double integrator with |u| ≤ 0.5 the exact minimax saturates the two vertices in
opposite directions after the reset); zeroed gains leave them open loop, and from HS-DDP's plan RH-DDP then finds
no decrease at all (docs/double-integrator.md, "Control limits"). For the same reason the reset's vertex quadratics are not
offsets about the linearisation vertex when a bound binds after the reset: each vertex's value is expanded along
its own trajectory under the clamped step, its own clamped components without feedback
(:meth:`rh_ddp.solver.DDPSolver.vertex_models`, :func:`evaluation_sweep`, :func:`reset_step_from_vertex_models`).
With offsets RH-DDP stops above the exact box-constrained minimax with the vertices unbalanced; with the vertices'
own expansions it comes close to it (tests/test_control_limits.py holds the bound; docs/double-integrator.md gives
the numbers and the commands that print them).

Reset step (superscript + = just after, − = just before; expansion about the worst vertex w, δd_i = d_i − d_w):
eq. (11) for a single disturbance, V_x⁻ = P_xᵀV_x⁺, V_xx⁻ = P_xᵀV_xx⁺P_x; otherwise eq. (18) builds
A, B_i, C_i and :func:`rh_ddp.lse.worst_case_value` returns eqs. (22)–(24).

:func:`riccati_sweep` runs (6)–(8) over a whole stage segment in one compiled call
(:func:`rh_ddp.kernels.riccati_sweep`, the package's one implementation of the step; a numpy version is kept in
``tests/reference_kernels.py`` as the tests' oracle). :func:`reset_step` assembles eq. (18) in numpy (a few
products a reset node) and calls the worst-case update it is given; :func:`compiled_reset_step`, the solver's fast
path, is the same update with eq. (18)'s products compiled (:func:`rh_ddp.kernels.reset_quadratics`;
``tests/test_fast_path.py`` checks it against :func:`reset_step`). Numba is imported on the
first call, not by ``import rh_ddp``.
"""

from __future__ import annotations

from functools import cache
from typing import NamedTuple

import numpy as np

from .lse import WorstCaseQuadratic, softmax, worst_case_value


@cache
def _kernels():
    """:mod:`rh_ddp.kernels`, imported by the first sweep (numba with it) and then kept: a sweep is called a few times
    an iteration, and an import statement in it would cost as much as a short sweep."""
    from . import kernels

    return kernels


def riccati_sweep(l_x, l_u, l_xx, l_uu, l_ux, f_x, f_u, V_x, V_xx, lo: int, hi: int, mu: float, Ks, kappas,
                  dV, box: "ControlBox | None" = None) -> int | None:
    """Eqs. (6)–(8) at k = hi−1, …, lo on derivatives stacked over nodes (``l_x`` (n, nx), ``f_x`` (n, nx, nx), …).

    ``V_x``, ``V_xx`` enter as the value expansion at step hi and leave as the one at lo (updated in place);
    ``Ks[k]``, ``kappas[k]`` are written and ``dV`` (2,) accumulates Σ κ'Q_u and Σ ½κ'Q_uu κ. ``box``: the control
    bounds and the reference controls they are taken about (Box-DDP, above). Returns None, or the step at which
    Q_uu + μI is not positive definite (the sweep stops there). Every array C-contiguous float64.
    """
    k = _kernels()
    if box is None:
        box = ControlBox.of(None, Ks.shape[0], Ks.shape[1])
    failed = k.riccati_sweep(l_x, l_u, l_xx, l_uu, l_ux, f_x, f_u, V_x, V_xx, lo, hi, mu, Ks, kappas, dV, box.us,
                             box.lower, box.upper, box.bounded_nodes(), False, k.dims(V_x.shape[0]),
                             k.dims(Ks.shape[1]))
    return None if failed < 0 else int(failed)


def evaluation_sweep(l_x, l_u, l_xx, l_uu, l_ux, f_x, f_u, V_x, V_xx, lo: int, hi: int, Ks, kappas, dV,
                     box: "ControlBox | None" = None) -> None:
    """Eqs. (6) and (8) at k = hi−1, …, lo with the step δu_k = κ_k + K_k δx_k given (``Ks``, ``kappas``): the value
    expansion of that step along the trajectory the derivatives were taken on, V_x, V_xx updated in place, and dV
    accumulating its predicted change Σ κ'Q_u, Σ ½κ'Q_uu κ. The same compiled sweep as :func:`riccati_sweep`,
    with its gain computation (7) skipped (``box``, any box of the right size, is not read)."""
    k = _kernels()
    if box is None:
        box = ControlBox.of(None, Ks.shape[0], Ks.shape[1])
    k.riccati_sweep(l_x, l_u, l_xx, l_uu, l_ux, f_x, f_u, V_x, V_xx, lo, hi, 0.0, Ks, kappas, dV, box.us, box.lower,
                    box.upper, box.bounded_nodes(), True, k.dims(V_x.shape[0]), k.dims(Ks.shape[1]))


class ControlBox(NamedTuple):
    """The box of Box-DDP for one backward pass: ``lower``, ``upper`` (n, nu) (±inf where unbounded), the
    reference controls ``us`` (n, nu) the step is taken about, and ``bounded`` (n,): whether node k has any finite
    bound (only those solve the box QP)."""

    lower: np.ndarray
    upper: np.ndarray
    us: np.ndarray
    bounded: np.ndarray

    @classmethod
    def of(cls, bounds, n: int, nu: int) -> "ControlBox":
        """The box of a problem's stacked bounds (``HybridProblem.u_bounds``, None: unbounded) about zero
        reference controls; :meth:`about` sets the reference of each backward pass without copying the rest."""
        if bounds is None:
            inf = np.full((n, nu), np.inf)
            return cls(-inf, inf, np.zeros((n, nu)), np.zeros(n, dtype=np.bool_))
        lower, upper = (np.ascontiguousarray(b, dtype=float) for b in bounds)
        return cls(lower, upper, np.zeros((n, nu)), np.any(np.isfinite(lower) | np.isfinite(upper), axis=1))

    def bounded_nodes(self) -> np.ndarray | None:
        """``bounded`` for the compiled sweeps, or None where no node has a bound: a sweep is then compiled without
        the box QP's branch (the same numbers: that branch is never entered)."""
        return self.bounded if self.bounded.any() else None

    def about(self, us: np.ndarray) -> "ControlBox":
        """The same box about the reference controls us."""
        return self._replace(us=np.ascontiguousarray(us, dtype=float))


class ResetStep(NamedTuple):
    V_x: np.ndarray
    V_xx: np.ndarray
    worst_case: WorstCaseQuadratic | None  # None for a single disturbance (eq. 11)


def reset_step_from_vertex_models(A: np.ndarray, B: np.ndarray, C: np.ndarray, alpha: float, beta_rule: str,
                                  worst_case=worst_case_value, beta_scale: float = 1.0) -> ResetStep:
    """The robust update from one quadratic per vertex, h_i(δx) = ½δx'A_iδx + B_iδx + C_i, each with its own
    Hessian A_i (the vertices' values expanded along their own trajectories, as with control bounds).

    Eqs. (22)–(24) need a shared Hessian: with Ā = Σ s_i A_i (s = softmax(αC)), h_i = ½δx'Āδx + B_iδx + C_i −
    ½δx'(Ā − A_i)δx ≤ that quadratic + ½β_A|δx|², β_A = max_i λ_max(A_i − Ā)⁺. So the worst case of the shared-A
    quadratics with β_A added to β over-approximates every h_i (Theorem 1's property (b)); β_A = 0 when the A_i
    agree."""
    A_bar = np.einsum("i,ijk->jk", softmax(C, alpha), A)
    beta_A = max(0.0, max(float(np.linalg.eigvalsh(0.5 * (Ai + Ai.T) - A_bar).max()) for Ai in A))
    wc = worst_case(A_bar, B, C, alpha, beta_rule)
    eye = np.eye(len(wc.V_x))
    return ResetStep(wc.V_x, wc.V_xx - (1.0 - beta_scale) * wc.beta * eye + beta_A * eye, wc)


def reset_step(P_x, P_d, V_x, V_xx, vertex_offsets: np.ndarray, alpha: float, beta_rule: str,
               worst_case=worst_case_value, beta_scale: float = 1.0) -> ResetStep:
    """The value expansion just before a reset from the one just after it.

    ``vertex_offsets`` (v, nd) are δd_i = d_i − d_w about the linearisation vertex w (one row is 0).
    ``worst_case`` computes eqs. (22)–(24) from (A, B, C, α, rule): :func:`rh_ddp.lse.worst_case_value` (the
    tests pass their numpy oracle). ``beta_scale`` η ∈ [0, 1] uses ηβ in eq. (23b) instead of β: η = 1 is the
    over-approximation of Theorem 1, η < 1 a less conservative model that the line search then has to vindicate
    (see ``SolverOptions.adaptive_beta``).
    """
    if vertex_offsets.shape[0] == 1:
        return ResetStep(P_x.T @ V_x, P_x.T @ V_xx @ P_x, None)           # (11c), (11b)
    A = P_x.T @ V_xx @ P_x                                                # (18a)
    Pd_dd = vertex_offsets @ P_d.T                                        # rows: P_d δd_i
    B = Pd_dd @ V_xx @ P_x + (P_x.T @ V_x)[None, :]                       # (18b), rows B_i
    C = 0.5 * np.einsum("ij,jk,ik->i", Pd_dd, V_xx, Pd_dd) + Pd_dd @ V_x  # (18c) with V_x⁺ (the paper's V⁺ typo)
    wc = worst_case(A, B, C, alpha, beta_rule)                            # (22)–(24)
    if beta_scale != 1.0:
        return ResetStep(wc.V_x, wc.V_xx - (1.0 - beta_scale) * wc.beta * np.eye(len(wc.V_x)), wc)
    return ResetStep(wc.V_x, wc.V_xx, wc)


def compiled_reset_step(P_x, P_d, V_x, V_xx, vertex_offsets: np.ndarray, alpha: float, beta_rule: str,
                        beta_scale: float = 1.0) -> ResetStep:
    """:func:`reset_step` with :func:`rh_ddp.lse.worst_case_value`, its products (eq. 11, or eq. 18) compiled
    (:func:`rh_ddp.kernels.reset_quadratics`) instead of a dozen numpy calls on tiny arrays. Every array
    C-contiguous float64."""
    k = _kernels()
    PxT_Vx, A, B, C = k.reset_quadratics(P_x, P_d, V_x, V_xx, vertex_offsets)
    if vertex_offsets.shape[0] == 1:
        return ResetStep(PxT_Vx, A, None)                                 # (11c), (11b)
    wc = worst_case_value(A, B, C, alpha, beta_rule)                      # (22)–(24)
    if beta_scale != 1.0:
        return ResetStep(wc.V_x, wc.V_xx - (1.0 - beta_scale) * wc.beta * np.eye(len(wc.V_x)), wc)
    return ResetStep(wc.V_x, wc.V_xx, wc)
