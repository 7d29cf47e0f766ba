r"""Plain numpy reference implementations of the solver's compiled kernels, the oracles of tests/test_fast_path.py.

The package runs each kernel once, compiled (:mod:`rh_ddp.kernels`, the maths in :mod:`rh_ddp.riccati` and
:mod:`rh_ddp.lse`). These are the same formulas written as vectorised numpy, independently of the loops there:

* :func:`riccati_step` — one backward step of eqs. (6)–(8), with :func:`box_qp_exact` for a control box (every
  active set tried: exact for the small nu of the tests, and independent of the compiled projected Newton);
* :func:`worst_case_value`, with :func:`lse_gaps`, :func:`beta_paper` (eq. 24) and :func:`beta_tight` (the exact
  condition, its bisection) — the worst-case update at a reset, eqs. (22)–(24);
* :func:`quadratic_gradients` — the declared quadratic stage costs' gradients along a trajectory, 2(x − x_ref)'Q and
  2(u − u_ref)'R, segment by segment (the oracle of :func:`rh_ddp.kernels.quadratic_gradients`);
* :class:`ReferenceSolver` — :class:`rh_ddp.solver.DDPSolver` with both swapped in (``riccati_step`` node by node,
  this worst case at the reset) and the generic rollout (:func:`rh_ddp.rollout.simulate`) for every model, and
  :func:`reference_solve`, ``rh_ddp.solve`` with it.

They differ from the compiled kernels only by rounding (summation order, one reciprocal per Cholesky pivot); the
tests require agreement to 1e-10 (β to 1e-8: the bisection decides feasibility on a nearly active condition).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rh_ddp.kernels import BETA_RTOL
from rh_ddp.lse import BETA_RULES, WorstCaseQuadratic, log_sum_exp, softmax
from rh_ddp.solver import DDPSolver, warm_policy


class RiccatiStep(NamedTuple):
    kappa: np.ndarray
    K: np.ndarray
    V_x: np.ndarray
    V_xx: np.ndarray
    dV1: float  # κ'Q_u      (linear part of the expected change)
    dV2: float  # ½κ'Q_uu κ  (quadratic part)


def box_qp_exact(H, g, lo, hi) -> np.ndarray:
    """argmin ½x'Hx + g'x on lo ≤ x ≤ hi (H positive definite) by trying every assignment of the components to
    lower bound, upper bound or free and keeping the feasible one with the least value: 3^nu systems, for nu ≤ 6."""
    import itertools
    nu = len(g)
    assert nu <= 6, "the exact box QP enumerates 3^nu active sets"
    best, best_val = None, np.inf
    for pattern in itertools.product((-1, 0, 1), repeat=nu):
        p = np.array(pattern)
        if np.any((p == -1) & ~np.isfinite(lo)) or np.any((p == 1) & ~np.isfinite(hi)):
            continue
        x = np.where(p == -1, lo, np.where(p == 1, hi, 0.0))
        f = p == 0
        if f.any():
            x[f] = np.linalg.solve(H[np.ix_(f, f)], -g[f] - H[np.ix_(f, ~f)] @ x[~f])
        if np.any(x < lo - 1e-12 * (1 + np.abs(lo))) or np.any(x > hi + 1e-12 * (1 + np.abs(hi))):
            continue
        val = 0.5 * x @ H @ x + g @ x
        if val < best_val:
            best, best_val = x, val
    return best


def riccati_step(l_x, l_u, l_xx, l_uu, l_ux, f_x, f_u, V_x, V_xx, mu: float, box=None) -> RiccatiStep | None:
    """Eqs. (6)–(8) at one time step; None if Q_uu + μI is not positive definite. ``box`` = (lo, hi): bounds on
    κ (the control bounds minus the reference control); where the unconstrained κ leaves them, κ is the box QP's
    solution and the gains stay those of (7) (rh_ddp.riccati, "Control bounds")."""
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
    if box is not None and not np.all((box[0] <= kappa) & (kappa <= box[1])):
        kappa = box_qp_exact(Q_uu_reg, Q_u, box[0], box[1])
    KT_Quu = K.T @ Q_uu
    V_x_new = Q_x + KT_Quu @ kappa + K.T @ Q_u + Q_ux.T @ kappa          # (8b)
    V_xx_new = Q_xx + KT_Quu @ K + K.T @ Q_ux + Q_ux.T @ K               # (8c)
    V_xx_new = 0.5 * (V_xx_new + V_xx_new.T)
    return RiccatiStep(kappa, K, V_x_new, V_xx_new, float(kappa @ Q_u), float(0.5 * kappa @ Q_uu @ kappa))


def lse_gaps(C: np.ndarray, alpha: float) -> np.ndarray:
    """g_i = LSE_α(C) - C_i = (1/α) log Σ_j exp(α (C_j - C_i)), in the log domain (log1p for the dominant vertex)."""
    C = np.asarray(C, dtype=float)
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


def beta_paper(r: np.ndarray, gaps: np.ndarray) -> float:
    """Eq. (24): max_i |r_i|² / (2 g_i), each term taken as its limit 0 where both underflow."""
    num = np.einsum("ij,ij->i", r, r)
    terms = np.zeros(len(gaps))
    live = (num > 0.0) & (gaps > 0.0)
    terms[live] = num[live] / (2.0 * gaps[live])
    return float(terms.max(initial=0.0))


def beta_tight(M: np.ndarray, r: np.ndarray, gaps: np.ndarray, beta_upper: float, rtol: float = BETA_RTOL) -> float:
    """Smallest β ≥ 0 with r_i'(M + βI)^+ r_i ≤ 2 g_i and r_i ∈ range(M + βI) for every i, by bisection on
    [0, beta_upper] in M's eigenbasis (log scale first, then linear)."""
    lam, U = np.linalg.eigh(0.5 * (M + M.T))
    lam = np.clip(lam, 0.0, None)
    w2 = (r @ U) ** 2  # (v, nx): squared coordinates of each r_i in M's eigenbasis
    r_norm2 = w2.sum(axis=1)
    null = lam <= 1e-12 * max(lam.max(initial=0.0), 1e-300)
    need = 2.0 * gaps

    def feasible(beta: float) -> bool:
        if beta == 0.0:
            if np.any(w2[:, null].sum(axis=1) > 1e-20 * r_norm2):
                return False
            with np.errstate(over="ignore"):  # a tiny eigenvalue: φ = inf, infeasible, as intended
                phi = (w2[:, ~null] / lam[~null]).sum(axis=1)
        else:
            phi = (w2 / (lam + beta)).sum(axis=1)
        return bool(np.all((phi <= need) | (r_norm2 == 0.0)))

    if feasible(0.0):
        return 0.0
    hi = beta_upper
    while not (hi > 0.0 and feasible(hi)):
        hi = max(2.0 * hi, 1e-300)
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


def worst_case_value(A, B, C, alpha: float, beta_rule: str = "tight") -> WorstCaseQuadratic:
    """Eqs. (22)–(24) in numpy: the quadratic over-approximation of max_i h_i about δx = 0."""
    if beta_rule not in BETA_RULES:
        raise ValueError(f"beta_rule must be one of {BETA_RULES}, got {beta_rule!r}.")
    A, B, C = (np.asarray(a, dtype=float) for a in (A, B, C))
    s = softmax(C, alpha)
    lse0 = log_sum_exp(C, alpha)
    V_x = B.T @ s                                    # eq. (23a) with (14a)
    r = np.einsum("j,ijk->ik", s, B[None, :, :] - B[:, None, :])   # r_i = Σ_j s_j (B_j − B_i)
    M = alpha * (r.T * s) @ r                        # α B'(diag s − s s')B = α Σ_j s_j r_j r_j'
    M = 0.5 * (M + M.T)
    gaps = lse_gaps(C, alpha)
    beta_upper = beta_paper(r, gaps)
    beta = beta_upper if beta_rule == "paper" else beta_tight(M, r, gaps, beta_upper)
    V_xx = A + M + beta * np.eye(len(V_x))           # eq. (23b)
    return WorstCaseQuadratic(lse0, V_x, 0.5 * (V_xx + V_xx.T), s, beta, gaps)


class ReferenceSolver(DDPSolver):
    """The solver with the numpy reference kernels: :func:`riccati_step` node by node, :func:`worst_case_value` at
    the reset, and the generic Python rollout for every model (no compiled linear-quadratic rollout)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.fast_rollout = None

    @property
    def worst_case(self):
        return worst_case_value

    def riccati(self, seg, der, V_x, V_xx, dV) -> bool:
        box = der.box
        for k in range(seg.hi - 1, seg.lo - 1, -1):
            bounds = (box.lower[k] - box.us[k], box.upper[k] - box.us[k]) if box is not None and box.bounded[k] else None
            st = riccati_step(der.l_x[k], der.l_u[k], der.l_xx[k], der.l_uu[k], der.l_ux[k], der.f_x[k], der.f_u[k],
                              V_x, V_xx, self.mu, bounds)
            if st is None:
                return False
            self.kappas[k], self.Ks[k] = st.kappa, st.K
            V_x[...], V_xx[...] = st.V_x, st.V_xx
            dV[0] += st.dV1
            dV[1] += st.dV2
        return True


def reference_solve(problem, warm_start=None, options=None):
    """``rh_ddp.solve`` with ``robust_model="lse"`` (no step constraints) with :class:`ReferenceSolver`."""
    assert not problem.constraints, "the reference solve has no augmented-Lagrangian loop"
    warm, _ = warm_policy(problem, warm_start)
    return ReferenceSolver(problem, options).solve(warm)


def quadratic_gradients(problem, xs, us, lo: int = 0):
    """(l_x, l_u) of a problem whose stage costs all declare ``quadratic()``, stacked over nodes: 2(x − x_ref)'Q and
    2(u − u_ref)'R at the stage nodes from ``lo`` on, zero at reset nodes and before lo."""
    l_x, l_u = np.zeros((problem.horizon, problem.ndx)), np.zeros((problem.horizon, problem.nu))
    for seg in problem.segments:
        if seg.node.has_control and seg.hi > lo:
            Q, R, x_ref, u_ref = seg.node.cost.quadratic()
            a = max(seg.lo, lo)
            l_x[a:seg.hi] = 2.0 * (xs[a:seg.hi] - x_ref) @ Q
            l_u[a:seg.hi] = 2.0 * (us[a:seg.hi] - u_ref) @ R
    return l_x, l_u
