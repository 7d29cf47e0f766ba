"""The QP over the simplex that both the scenario tree's minimax step and the impact-adaptive policy's blending
weights solve: argmax over λ ≥ 0, Σλ = 1 of c'λ − ½λ'Mλ, exactly, by a primal active-set method.

In the scenario tree (:mod:`rh_ddp.scenario_tree`) λ are the leaves' weights of the epigraph QP's dual; in
:mod:`rh_ddp.adaptive_policy` they are the convex combination of the vertices' post-impact states nearest to the
measured one.
"""

from __future__ import annotations

import numpy as np


def simplex_qp(M: np.ndarray, c: np.ndarray, tol: float = 1e-12, max_iter: int | None = None) -> np.ndarray:
    """argmax over the simplex of c'λ − ½λ'Mλ (M symmetric positive semidefinite), by a primal active-set method
    (Nocedal & Wright, Algorithm 16.3) from the vertex of the largest c. Where M or c is not finite, that vertex."""
    L = len(c)
    if L and not (np.all(np.isfinite(M)) and np.all(np.isfinite(c))):
        # overflowed curvature (a leaf whose cost is astronomically far off): no QP to solve; the worst leaf alone
        lam = np.zeros(L)
        lam[int(np.argmax(np.where(np.isnan(c), -np.inf, c)))] = 1.0
        return lam
    M = 0.5 * (M + M.T)
    scale = max(float(np.max(np.abs(np.diag(M)))) if L else 0.0, 1e-300)
    M = M + 1e-13 * scale * np.eye(L)  # a ridge: M may be singular (two leaves with one gradient)
    c = c - np.max(c)                  # a constant shift changes nothing on the simplex
    lam = np.zeros(L)
    i0 = int(np.argmax(c))
    lam[i0] = 1.0
    free = [i0]
    for _ in range(max_iter or 50 * L + 50):
        if not free or not np.all(np.isfinite(lam)):  # (rounding lost every weight: the worst leaf alone)
            lam = np.zeros(L)
            lam[i0] = 1.0
            return lam
        F = np.array(free, dtype=int)
        kkt = np.zeros((len(F) + 1, len(F) + 1))
        kkt[:-1, :-1] = M[np.ix_(F, F)]
        kkt[:-1, -1] = 1.0
        kkt[-1, :-1] = 1.0
        sol = np.linalg.lstsq(kkt, np.append(c[F], 1.0), rcond=None)[0]
        target, nu = sol[:-1], sol[-1]
        if np.all(target >= -tol):
            lam = np.zeros(L)
            lam[F] = np.maximum(target, 0.0)
            if not lam.sum() > 0.0:
                lam[i0] = 1.0
                return lam
            lam /= lam.sum()
            slack = M @ lam - c + nu  # ≥ 0 at the optimum for every leaf outside F
            out = [i for i in range(L) if i not in free]
            if not out:
                return lam
            j = min(out, key=lambda i: slack[i])
            if slack[j] >= -tol * (1.0 + abs(nu)):
                return lam
            free.append(j)
            continue
        # blocked: move towards the target until a weight reaches zero, and drop that leaf
        cur = lam[F]
        shrink = target < cur
        ratios = np.where(shrink & (target < 0), cur / np.maximum(cur - target, 1e-300), np.inf)
        t = float(np.min(ratios))
        lam[F] = cur + t * (target - cur)
        drop = int(F[int(np.argmin(ratios))])
        lam[drop] = 0.0
        lam = np.maximum(lam, 0.0)
        lam /= lam.sum()
        free.remove(drop)
    return lam
