r"""The compiled kernels of the reset's worst-case update, eqs. (22)–(24): :func:`worst_case_kernel` with
:func:`lse_gaps`, :func:`beta_paper` (eq. 24) and :func:`beta_tight` (the exact over-approximation condition, by
bisection), called by :func:`rh_ddp.lse.worst_case_value` (the derivation is in :mod:`rh_ddp.lse`); and
:func:`reset_quadratics`, eq. (11) or eq. (18) across a reset node, for the solver's fast path beside
:func:`rh_ddp.riccati.reset_step` (its numpy statement, which ``tests/test_fast_path.py`` checks it against): a
backward pass crosses a reset once, and eq. (18)'s few products of tiny matrices in numpy cost more than the
worst-case update itself.

The package's one implementation of these formulas; ``tests/reference_kernels.py`` holds the numpy oracle that
``tests/test_fast_path.py`` compares them with. Compiled and cached as every kernel (:mod:`rh_ddp.jit`), and
imported on the first solve, not by ``import rh_ddp``.
"""

from __future__ import annotations

import numpy as np

from .jit import njit_cached

__all__ = ["BETA_RTOL", "beta_paper", "beta_tight", "lse_gaps", "reset_quadratics", "worst_case_kernel"]

# The bisection's relative tolerance on the tight β. Far below what the solver needs, so that a reference
# implementation that bisects in the same way but rounds differently (tests/reference_kernels.py) lands on the
# same β to 1e-8 relative or better.
BETA_RTOL = 1e-13


@njit_cached
def worst_case_kernel(A, B, C, alpha, paper_rule):
    """(LSE_α(C), V_x⁻, V_xx⁻, s, β, gaps) of eqs. (22)–(24), as :func:`rh_ddp.lse.worst_case_value` returns them.

    Compiled because the same steps as dozens of small numpy calls (and the tight β's bisection, which evaluates
    its condition many times) would cost more than a whole Riccati sweep of the paper's double integrator.
    """
    v, nx = B.shape
    # softmax and LSE, shifted by max C (eqs. 12, 14)
    c_max = C[0]
    for i in range(1, v):
        c_max = max(c_max, C[i])
    e = np.empty(v)
    total = 0.0
    for i in range(v):
        e[i] = np.exp(alpha * (C[i] - c_max))
        total += e[i]
    s = e / total
    lse0 = c_max + np.log(total) / alpha
    V_x = np.zeros(nx)                                   # eq. (23a) with (14a): B's
    for k in range(nx):
        t = 0.0
        for j in range(v):
            t += B[j, k] * s[j]
        V_x[k] = t
    # r_i = V_x⁻ − B_iᵀ = Σ_j s_j (B_j − B_i): summed this way it is exact for a saturated softmax (no
    # cancellation between V_x and B_i), so tiny r_i and tiny gaps keep their true ratio.
    r = np.empty((v, nx))
    for i in range(v):
        for k in range(nx):
            t = 0.0
            for j in range(v):
                t += s[j] * (B[j, k] - B[i, k])
            r[i, k] = t
    # M = α B'(diag s − s s')B = α Σ_j s_j r_j r_j' (eq. 14b minus A): a sum of PSD terms, no cancellation either
    M = np.empty((nx, nx))
    for a in range(nx):
        for b in range(nx):
            t = 0.0
            for j in range(v):
                t += r[j, a] * s[j] * r[j, b]
            M[a, b] = alpha * t
    M = 0.5 * (M + M.T)
    gaps = lse_gaps(C, alpha)
    beta_upper = beta_paper(r, gaps)
    beta = beta_upper if paper_rule else beta_tight(M, r, gaps, beta_upper)
    V_xx = A + M                                          # eq. (23b)
    for k in range(nx):
        V_xx[k, k] += beta
    return lse0, V_x, 0.5 * (V_xx + V_xx.T), s, beta, gaps


@njit_cached
def reset_quadratics(P_x, P_d, V_x, V_xx, offsets):
    """(P_x'V_x, A, B, C) across a reset node from the value expansion (V_x, V_xx) just after it, as
    :func:`rh_ddp.riccati.reset_step` computes them: P_x'V_x and A = P_x'V_xx P_x, eq. (11) for one vertex (B, C
    then empty), and the rows B_i and constants C_i of eq. (18) about the vertex offsets δd_i (rows of
    ``offsets``) otherwise, for :func:`worst_case_kernel`. The products are summed in numpy's order for the same
    expressions (left to right, eq. 18c's three factors as ``einsum`` multiplies them): the same numbers to
    rounding (OpenBLAS may fuse a multiply-add). Apart from the worst case so that neither kernel compiles the
    other's code."""
    nx = V_x.shape[0]
    v, nd = offsets.shape
    PxT_Vx = np.empty(nx)                                  # P_x'V_x (11c), and the shared part of (18b)
    for i in range(nx):
        t = 0.0
        for a in range(nx):
            t += P_x[a, i] * V_x[a]
        PxT_Vx[i] = t
    PxT_Vxx = np.empty((nx, nx))
    for i in range(nx):
        for j in range(nx):
            t = 0.0
            for a in range(nx):
                t += P_x[a, i] * V_xx[a, j]
            PxT_Vxx[i, j] = t
    A = np.empty((nx, nx))                                 # P_x'V_xx P_x: (11b), (18a)
    for i in range(nx):
        for j in range(nx):
            t = 0.0
            for a in range(nx):
                t += PxT_Vxx[i, a] * P_x[a, j]
            A[i, j] = t
    if v == 1:
        return PxT_Vx, A, np.empty((0, nx)), np.empty(0)
    Pd_dd = np.empty((v, nx))                              # rows P_d δd_i
    for i in range(v):
        for a in range(nx):
            t = 0.0
            for j in range(nd):
                t += offsets[i, j] * P_d[a, j]
            Pd_dd[i, a] = t
    Pd_Vxx = np.empty((v, nx))
    for i in range(v):
        for j in range(nx):
            t = 0.0
            for a in range(nx):
                t += Pd_dd[i, a] * V_xx[a, j]
            Pd_Vxx[i, j] = t
    B = np.empty((v, nx))                                  # (18b): rows B_i = (P_d δd_i)'V_xx P_x + (P_x'V_x)'
    C = np.empty(v)                                        # (18c): ½(P_d δd_i)'V_xx(P_d δd_i) + (P_d δd_i)'V_x
    for i in range(v):
        for j in range(nx):
            t = 0.0
            for a in range(nx):
                t += Pd_Vxx[i, a] * P_x[a, j]
            B[i, j] = t + PxT_Vx[j]
        q = 0.0
        for j in range(nx):
            for k in range(nx):
                q += Pd_dd[i, j] * V_xx[j, k] * Pd_dd[i, k]
        g = 0.0
        for a in range(nx):
            g += Pd_dd[i, a] * V_x[a]
        C[i] = 0.5 * q + g
    return PxT_Vx, A, B, C


@njit_cached
def lse_gaps(C, alpha):
    """g_i = LSE_α(C) − C_i = (1/α) log Σ_j exp(α (C_j − C_i)), in the log domain (≥ 0, exact near 0).

    Σ_j exp(α(C_j − C_i)) = 1 + Σ_{j≠i} exp(α(C_j − C_i)); log1p keeps the gap of the dominant vertex accurate when
    the others are exponentially small (as :func:`rh_ddp.lse.lse_gaps`).
    """
    v = C.shape[0]
    gaps = np.zeros(v)
    for i in range(v):
        big = -np.inf
        for j in range(v):
            if j != i:
                big = max(big, alpha * (C[j] - C[i]))
        if not np.isfinite(big):  # a single vertex
            gaps[i] = 0.0
        elif big > 0.0:
            t = np.exp(-big)
            for j in range(v):
                if j != i:
                    t += np.exp(alpha * (C[j] - C[i]) - big)
            gaps[i] = (big + np.log(t)) / alpha
        else:
            t = 0.0
            for j in range(v):
                if j != i:
                    t += np.exp(alpha * (C[j] - C[i]))
            gaps[i] = np.log1p(t) / alpha
    return gaps


@njit_cached
def beta_paper(r, gaps):
    """Eq. (24): max_i |r_i|² / (2 g_i), each term taken as its limit 0 where both underflow.

    Where g_i underflowed to 0 the softmax is saturated on vertex i: then |r_i|² = O(s²) while g_i = O(s/α) for the
    tiny weights s of the other vertices, so the term, O(α s), tends to 0.
    """
    v, nx = r.shape
    beta = 0.0
    for i in range(v):
        num = 0.0
        for k in range(nx):
            num += r[i, k] * r[i, k]
        if num > 0.0 and gaps[i] > 0.0:
            beta = max(beta, num / (2.0 * gaps[i]))
    return beta


@njit_cached
def beta_tight(M, r, gaps, beta_upper):
    """The smallest β ≥ 0 with r_i'(M + βI)⁺ r_i ≤ 2 g_i and r_i ∈ range(M + βI) for every i (rh_ddp.lse, rule
    ``tight``), within :data:`BETA_RTOL`.

    One eigendecomposition of M turns each condition into a decreasing scalar function of β; the bisection runs on
    [0, beta_upper] (eq. (24)'s β, always feasible), on a log scale first (β may be many orders of magnitude below
    the paper's), then linearly.
    """
    v, nx = r.shape
    lam, U = np.linalg.eigh(0.5 * (M + M.T))
    lam_max = 0.0
    for k in range(nx):
        lam[k] = max(lam[k], 0.0)
        lam_max = max(lam_max, lam[k])
    w2 = np.empty((v, nx))      # squared coordinates of each r_i in M's eigenbasis
    r_norm2 = np.zeros(v)
    for i in range(v):
        for k in range(nx):
            t = 0.0
            for a in range(nx):
                t += r[i, a] * U[a, k]
            w2[i, k] = t * t
            r_norm2[i] += t * t
    null = lam <= 1e-12 * max(lam_max, 1e-300)   # numerically null directions of M
    need = 2.0 * gaps
    if _beta_feasible(0.0, lam, w2, r_norm2, null, need):
        return 0.0
    hi = beta_upper
    while not (hi > 0.0 and _beta_feasible(hi, lam, w2, r_norm2, null, need)):
        hi = max(2.0 * hi, 1e-300)  # guards rounding at the paper bound; φ → 0 as β grows, so this ends
    lo = hi * 1e-16
    if _beta_feasible(lo, lam, w2, r_norm2, null, need):
        return lo
    for _ in range(60):
        mid = np.sqrt(lo * hi)
        if _beta_feasible(mid, lam, w2, r_norm2, null, need):
            hi = mid
        else:
            lo = mid
        if hi <= 4.0 * lo:
            break
    while hi - lo > BETA_RTOL * hi:
        mid = 0.5 * (lo + hi)
        if _beta_feasible(mid, lam, w2, r_norm2, null, need):
            hi = mid
        else:
            lo = mid
    return hi


@njit_cached
def _beta_feasible(beta, lam, w2, r_norm2, null, need):
    """φ_i(β) = r_i'(M + βI)⁺ r_i ≤ 2 g_i and r_i ∈ range(M + βI) for every i, in M's eigenbasis."""
    v, nx = w2.shape
    for i in range(v):
        if r_norm2[i] == 0.0:
            continue  # where r_i vanishes the condition holds whatever g_i (including g_i = 0)
        phi = 0.0
        if beta == 0.0:
            # r_i must lie in range(M): its weight on the null directions must be negligible
            off = 0.0
            for j in range(nx):
                if null[j]:
                    off += w2[i, j]
            if off > 1e-20 * r_norm2[i]:
                return False
            for j in range(nx):
                if not null[j]:
                    phi += w2[i, j] / lam[j]
        else:
            for j in range(nx):
                phi += w2[i, j] / (lam[j] + beta)
        if not (phi <= need[i]):
            return False
    return True
