r"""Log-sum-exp, softmax, and the worst-case quadratic over-approximation at a reset (paper §3.3, §4.1).

For y in R^v, eq. (12)–(13):

.. math::  \mathrm{LSE}_\alpha(y) = \tfrac1\alpha \log \textstyle\sum_i e^{\alpha y_i}, \qquad
           \mathrm{LSE}_\alpha(y) - \tfrac{\log v}{\alpha} \le \max_i y_i < \mathrm{LSE}_\alpha(y)

For quadratics :math:`h_i(\delta x) = \tfrac12 \delta x^\top A \delta x + B_i \delta x + C_i` with a shared A,
eq. (14) gives, at δx = 0 (DH(0) = B, rows B_i; s = softmax(αC)):

.. math::  \nabla \mathrm{LSE} = B^\top s, \qquad
           \nabla^2 \mathrm{LSE} = \alpha B^\top(\mathrm{diag}\, s - s s^\top) B + A =: M + A

and the quadratic of eqs. (22)–(23),

.. math::  q(\delta x) = \mathrm{LSE}_\alpha(C) + V_x^{-\top}\delta x + \tfrac12 \delta x^\top (A + M + \beta I)\delta x,

is made an over-approximation of every h_i by β. Two rules for β:

* ``paper``: eq. (24), :math:`\beta = \max_i \|V_x^- - B_i^\top\|^2 / (2 g_i)` with gaps
  :math:`g_i = \mathrm{LSE}_\alpha(C) - C_i`.
* ``tight``: the exact condition (DESIGN.md). With :math:`r_i = V_x^- - B_i^\top`,
  :math:`q - h_i = g_i + r_i^\top \delta x + \tfrac12 \delta x^\top (M + \beta I) \delta x`, so q ≥ h_i everywhere iff
  :math:`r_i \in \mathrm{range}(M + \beta I)` and :math:`r_i^\top (M+\beta I)^+ r_i \le 2 g_i`. We take the smallest
  such β ≥ 0. Because M ⪰ 0, :math:`r_i^\top (M+\beta I)^{-1} r_i \le \|r_i\|^2/\beta`, so tight β ≤ paper β.

Everything is computed shifted by max C (αC can be in the thousands) and the gaps in the log domain: when the
softmax saturates, both the numerator of eq. (24) and g_i underflow, and that term's limit is 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BETA_RULES = ("tight", "paper")


def log_sum_exp(y: np.ndarray, alpha: float) -> float:
    """LSE_α(y), eq. (12), stable for any α·y."""
    y = np.asarray(y, dtype=float)
    y_max = y.max()
    return float(y_max + np.log(np.exp(alpha * (y - y_max)).sum()) / alpha)


def softmax(y: np.ndarray, alpha: float) -> np.ndarray:
    """SM_α(y)_i = exp(α y_i) / Σ_j exp(α y_j), stable for any α·y."""
    z = alpha * (np.asarray(y, dtype=float) - np.max(y))
    e = np.exp(z)
    return e / e.sum()


def lse_gaps(C: np.ndarray, alpha: float) -> np.ndarray:
    """g_i = LSE_α(C) - C_i = (1/α) log Σ_j exp(α (C_j - C_i)), in the log domain (≥ 0, exact near 0)."""
    C = np.asarray(C, dtype=float)
    # Σ_j exp(α(C_j - C_i)) = 1 + Σ_{j≠i} exp(α(C_j - C_i)); log1p keeps the gap of the dominant vertex accurate
    # when the others are exponentially small.
    diff = alpha * (C[None, :] - C[:, None])  # (i, j)
    np.fill_diagonal(diff, -np.inf)
    big = diff.max(axis=1)
    gaps = np.empty(len(C))
    for i in range(len(C)):
        if not np.isfinite(big[i]):  # a single vertex
            gaps[i] = 0.0
        elif big[i] > 0.0:
            gaps[i] = (big[i] + np.log(np.exp(-big[i]) + np.exp(diff[i] - big[i]).sum())) / alpha
        else:
            gaps[i] = np.log1p(np.exp(diff[i]).sum()) / alpha
    return gaps


def lse_quadratic(A, B, C, x, alpha: float):
    """LSE_α(H)(x), its gradient and Hessian for h_i(x) = ½x'Ax + B_i x + C_i (eq. 14), at any x.

    Returns (value, gradient (nx,), Hessian (nx, nx)); used by tests and by the surrogate at δx = 0.
    """
    A, B, C, x = (np.asarray(a, dtype=float) for a in (A, B, C, x))
    H = 0.5 * x @ A @ x + B @ x + C
    DH = x @ A + B  # rows: h_i_x(x)'
    s = softmax(H, alpha)
    grad = DH.T @ s
    hess = alpha * DH.T @ (np.diag(s) - np.outer(s, s)) @ DH + A
    return log_sum_exp(H, alpha), grad, hess


def beta_paper(r: np.ndarray, gaps: np.ndarray) -> float:
    """Eq. (24): max_i |r_i|² / (2 g_i), each term taken as its limit 0 where both underflow."""
    num = np.einsum("ij,ij->i", r, r)
    terms = np.zeros(len(gaps))
    live = num > 0.0
    # Where g_i underflowed to 0 the softmax is saturated on vertex i: then |r_i|² = O(s²) while g_i = O(s/α) for
    # the tiny weights s of the other vertices, so the term, O(α s), tends to 0.
    live &= gaps > 0.0
    terms[live] = num[live] / (2.0 * gaps[live])
    return float(terms.max(initial=0.0))


# The bisection's relative tolerance on β. Tight enough that the compiled twin (rh_ddp.kernels), which bisects in
# the same way but rounds differently, lands on the same β to well below the 1e-10 the backends must agree to.
BETA_RTOL = 1e-13


def beta_tight(M: np.ndarray, r: np.ndarray, gaps: np.ndarray, beta_upper: float, rtol: float = BETA_RTOL) -> float:
    """Smallest β ≥ 0 with r_i'(M + βI)^+ r_i ≤ 2 g_i and r_i ∈ range(M + βI) for every i (DESIGN.md).

    One eigendecomposition of M turns each condition into a decreasing scalar function of β; bisection on
    [0, beta_upper] (beta_upper = eq. (24)'s β, always feasible) returns a feasible β within ``rtol``.
    """
    lam, U = np.linalg.eigh(0.5 * (M + M.T))
    lam = np.clip(lam, 0.0, None)
    w2 = (r @ U) ** 2  # (v, nx): squared coordinates of each r_i in M's eigenbasis
    r_norm2 = w2.sum(axis=1)
    null = lam <= 1e-12 * max(lam.max(initial=0.0), 1e-300)
    need = 2.0 * gaps

    def feasible(beta: float) -> bool:
        if beta == 0.0:
            # r_i must lie in range(M): its weight on (numerically) null directions must be negligible.
            if np.any(w2[:, null].sum(axis=1) > 1e-20 * r_norm2):
                return False
            phi = (w2[:, ~null] / lam[~null]).sum(axis=1)
        else:
            phi = (w2 / (lam + beta)).sum(axis=1)
        # Where r_i vanishes the condition holds whatever g_i (including g_i = 0).
        return bool(np.all((phi <= need) | (r_norm2 == 0.0)))

    if feasible(0.0):
        return 0.0
    hi = beta_upper
    while not (hi > 0.0 and feasible(hi)):  # guards rounding at the paper bound; phi -> 0 so this ends
        hi = max(2.0 * hi, 1e-300)
    # Bisect on a log scale first (β may be many orders of magnitude below the paper's), then linearly.
    lo = hi * 1e-16
    if feasible(lo):
        return float(lo)
    for _ in range(60):
        mid = np.sqrt(lo * hi)
        if feasible(mid):
            hi = mid
        else:
            lo = mid
        if hi <= 4.0 * lo:
            break
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    return float(hi)


@dataclass
class WorstCaseQuadratic:
    """The quadratic of eq. (22): value offset ``lse0`` = LSE_α(C), gradient ``V_x``, Hessian ``V_xx``, and the
    quantities behind it (softmax weights ``s``, ``beta``, gaps)."""

    lse0: float
    V_x: np.ndarray
    V_xx: np.ndarray
    s: np.ndarray
    beta: float
    gaps: np.ndarray


def worst_case_value(A: np.ndarray, B: np.ndarray, C: np.ndarray, alpha: float, beta_rule: str = "tight"
                     ) -> WorstCaseQuadratic:
    """Eqs. (22)–(24): the quadratic over-approximation of max_i h_i about δx = 0.

    A (nx, nx) shared Hessian, B (v, nx) rows B_i, C (v,) constants, as in eq. (18).
    """
    if beta_rule not in BETA_RULES:
        raise ValueError(f"beta_rule must be one of {BETA_RULES}, got {beta_rule!r}.")
    A, B, C = (np.asarray(a, dtype=float) for a in (A, B, C))
    s = softmax(C, alpha)
    lse0 = log_sum_exp(C, alpha)
    V_x = B.T @ s                                    # eq. (23a) with (14a)
    # r_i = V_x^- - B_i' = Σ_j s_j (B_j - B_i): summed this way it is exact for a saturated softmax (no
    # cancellation between V_x and B_i), so tiny r_i and tiny gaps keep their true ratio.
    r = np.einsum("j,ijk->ik", s, B[None, :, :] - B[:, None, :])
    # α B'(diag s - s s')B = α Σ_j s_j r_j r_j' (eq. 14b minus A): a sum of PSD terms, no cancellation either.
    M = alpha * (r.T * s) @ r
    M = 0.5 * (M + M.T)
    gaps = lse_gaps(C, alpha)
    beta_upper = beta_paper(r, gaps)
    beta = beta_upper if beta_rule == "paper" else beta_tight(M, r, gaps, beta_upper)
    V_xx = A + M + beta * np.eye(len(V_x))           # eq. (23b)
    return WorstCaseQuadratic(lse0, V_x, 0.5 * (V_xx + V_xx.T), s, beta, gaps)
