"""Exact references for the double integrator with |u_k| <= U, computed without the solver (issue 15's check).

The cost of eq. (2) is a convex quadratic of the controls: x_k is affine in them, x_k = Φ_k + Γ_k z, so
J(z; d) = ||M_d z − y_d||² with rows √Q Γ_k, √R at the control of step k, √Q_f Γ_n. With box limits on z:

* the nominal optimum is min_{|z| ≤ U} J(z; 0), a convex box QP;
* the minimax over policies that may react to the disturbance after the reset is
  min over (u_{0..m-1}, u^{(i)}_{m+1..n-1} per vertex i) of max_i J_i, a convex minimax whose value by duality is
  max_{λ ∈ [0, 1]} min_z λ J_1 + (1 − λ) J_2 (two vertices): the inner problem is a box QP in which the controls
  after the reset differ per vertex, the outer a concave scalar maximisation.

Box QPs are solved by L-BFGS-B on the condensed (Gram) form, with the gradient exact, to 1e-12 in the projected
gradient; the outer maximisation by bounded Brent. Nothing here calls rh_ddp.

``python tests/box_lq_reference.py U [PX VX]`` prints both (about 10 s).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize, minimize_scalar

DT, N, M = 0.01, 1000, 800
A = np.array([[1.0, DT], [0.0, 1.0]])
B = np.array([0.0, DT])
Q_DIAG, R, QF_DIAG = np.array([0.01, 0.01]), 2.5, np.array([500.0, 1000.0])


def _least_squares_rows(x0, d: float, n_vars: int, post_offset: int):
    """(M, y) with J = ||M z − y||²: controls before the reset are z[0..M-1], those after it z[post_offset + j]."""
    rows, rhs = [], []
    x = np.array(x0, dtype=float)
    G = np.zeros((2, n_vars))
    sq, sf = np.sqrt(Q_DIAG), np.sqrt(QF_DIAG)
    for k in range(N):
        if k == M:
            x = x + np.array([0.0, 0.5 + d])  # the reset: no control, no stage cost
            continue
        j = k if k < M else post_offset + (k - M - 1)
        for i in range(2):
            rows.append(sq[i] * G[i]), rhs.append(-sq[i] * x[i])
        r = np.zeros(n_vars)
        r[j] = np.sqrt(R)
        rows.append(r), rhs.append(0.0)
        x = A @ x
        G = A @ G
        G[:, j] += B
    for i in range(2):
        rows.append(sf[i] * G[i]), rhs.append(-sf[i] * x[i])
    return np.array(rows), np.array(rhs)


def _gram(M_, y):
    return M_.T @ M_, M_.T @ y, float(y @ y)


def _box_qp(H, g, c, U, start):
    """min z'Hz − 2g'z + c over |z| <= U."""
    fun = lambda z: (z @ H @ z - 2.0 * g @ z + c, 2.0 * (H @ z - g))
    res = minimize(fun, start, jac=True, method="L-BFGS-B", bounds=[(-U, U)] * len(g),
                   options=dict(maxiter=100000, maxfun=100000, ftol=1e-16, gtol=1e-12, maxcor=50))
    return float(res.fun), res.x


def nominal_optimum(x0, U: float) -> float:
    """The box-constrained LQ optimum at d = 0."""
    H, g, c = _gram(*_least_squares_rows(x0, 0.0, N - 1, M))
    return _box_qp(H, g, c, U, np.zeros(N - 1))[0]


def minimax_optimum(x0, U: float, d_bounds=(-0.5, 0.5)) -> float:
    """The exact box-constrained minimax over the two vertices, controls after the reset per vertex."""
    n_post = N - M - 1
    n_vars = M + 2 * n_post
    H1, g1, c1 = _gram(*_least_squares_rows(x0, d_bounds[0], n_vars, M))
    H2, g2, c2 = _gram(*_least_squares_rows(x0, d_bounds[1], n_vars, M + n_post))
    start = {"z": np.zeros(n_vars)}

    def negative_dual(lam):
        value, z = _box_qp(lam * H1 + (1 - lam) * H2, lam * g1 + (1 - lam) * g2, lam * c1 + (1 - lam) * c2, U,
                           start["z"])
        start["z"] = z
        return -value

    res = minimize_scalar(negative_dual, bounds=(0.0, 1.0), method="bounded", options=dict(xatol=1e-7))
    return -float(res.fun)


if __name__ == "__main__":
    import sys

    limit = float(sys.argv[1])
    start = (float(sys.argv[2]), float(sys.argv[3])) if len(sys.argv) > 3 else (-0.4162, -1.2591)
    print(f"x0 = {start}, |u| <= {limit:g}: nominal optimum {nominal_optimum(start, limit):.6f}, "
          f"exact minimax {minimax_optimum(start, limit):.6f}")
