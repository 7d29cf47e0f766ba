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

Reset step (superscript + = just after, − = just before; expansion about the worst vertex w, δd_i = d_i − d_w):
eq. (11) for a single disturbance, V_x⁻ = P_xᵀV_x⁺, V_xx⁻ = P_xᵀV_xx⁺P_x; otherwise eq. (18) builds
A, B_i, C_i and :func:`rh_ddp.lse.worst_case_value` returns eqs. (22)–(24).

These functions are the reference. The solver's default fast path runs the same recursion compiled, a whole
segment of continuous steps per call (:func:`rh_ddp.kernels.riccati_sweep`), and calls :func:`reset_step` at the
reset with :func:`rh_ddp.kernels.worst_case_value`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .lse import WorstCaseQuadratic, worst_case_value


class RiccatiStep(NamedTuple):
    kappa: np.ndarray
    K: np.ndarray
    V_x: np.ndarray
    V_xx: np.ndarray
    dV1: float  # κ'Q_u      (linear part of the expected change)
    dV2: float  # ½κ'Q_uu κ  (quadratic part)


def riccati_step(l_x, l_u, l_xx, l_uu, l_ux, f_x, f_u, V_x, V_xx, mu: float) -> RiccatiStep | None:
    """Eqs. (6)–(8) at one time step; None if Q_uu + μI is not positive definite."""
    Vxx_fx = V_xx @ f_x
    Vxx_fu = V_xx @ f_u
    Q_x = l_x + f_x.T @ V_x                      # (6a)
    Q_u = l_u + f_u.T @ V_x                      # (6b)
    Q_xx = l_xx + f_x.T @ Vxx_fx                 # (6c), Gauss–Newton: no tensor term
    Q_uu = l_uu + f_u.T @ Vxx_fu                 # (6d)
    Q_ux = l_ux + f_u.T @ Vxx_fx                 # (6e)
    Q_uu_reg = Q_uu + mu * np.eye(len(Q_u))
    try:
        L = np.linalg.cholesky(Q_uu_reg)
    except np.linalg.LinAlgError:
        return None
    # Solve (L L') [κ K] = -[Q_u Q_ux] with the Cholesky factor.
    rhs = np.column_stack([Q_u, Q_ux])
    sol = -np.linalg.solve(L.T, np.linalg.solve(L, rhs))   # (7)
    kappa, K = sol[:, 0], sol[:, 1:]
    KT_Quu = K.T @ Q_uu
    V_x_new = Q_x + KT_Quu @ kappa + K.T @ Q_u + Q_ux.T @ kappa          # (8b)
    V_xx_new = Q_xx + KT_Quu @ K + K.T @ Q_ux + Q_ux.T @ K               # (8c)
    V_xx_new = 0.5 * (V_xx_new + V_xx_new.T)
    return RiccatiStep(kappa, K, V_x_new, V_xx_new, float(kappa @ Q_u), float(0.5 * kappa @ Q_uu @ kappa))


class ResetStep(NamedTuple):
    V_x: np.ndarray
    V_xx: np.ndarray
    worst_case: WorstCaseQuadratic | None  # None for a single disturbance (eq. 11)


def reset_step(P_x, P_d, V_x, V_xx, vertex_offsets: np.ndarray, alpha: float, beta_rule: str,
               worst_case=worst_case_value, beta_scale: float = 1.0) -> ResetStep:
    """The value expansion just before a reset from the one just after it.

    ``vertex_offsets`` (v, nd) are δd_i = d_i − d_w about the linearisation vertex w (one row is 0).
    ``worst_case`` computes eqs. (22)–(24) from (A, B, C, α, rule): :func:`rh_ddp.lse.worst_case_value`, or the
    solver's fast path's :func:`rh_ddp.kernels.worst_case_value` (the same steps, compiled). ``beta_scale`` η ∈ [0, 1]
    uses ηβ in eq. (23b) instead of β: η = 1 is the over-approximation of Theorem 1, η < 1 a less conservative
    model that the line search then has to vindicate (see ``SolverOptions.adaptive_beta``).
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
