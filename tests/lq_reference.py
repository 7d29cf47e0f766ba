"""Exact solutions of linear-quadratic hybrid problems, computed independently of the solver.

A sparse KKT system over all states and controls (no Riccati recursion): the pre-reset trajectory is shared, and
each disturbance branch i has its own post-reset trajectory, weighted by w_i. With one branch of weight 1 this is
the LQR with an affine reset (HS-DDP's problem); with the vertices of D and weights λ, 1 − λ its value is the
Lagrangian dual function of the minimax problem (3), whose maximum over λ is the exact minimax (convex duality:
the cost is convex in the controls and the max over D is attained at the vertices).

Costs follow eq. (2) and the paper's convention l = x'Qx + u'Ru (no ½), the stage cost at k = m excluded.
"""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.optimize import minimize_scalar


def branch_lq(F, G, Q, R, Qf, x0, n, m=None, P=None, offsets=(None,), weights=(1.0,), at_reset=None,
              at_end=None):
    """min over controls of Σ_{k<m} l + Σ_i w_i (Σ_{m<k<n} l + l_f) with x^i_{m+1} = P x_m + offsets[i].

    Without a reset (m None) it is the plain LQR over n steps. ``at_reset`` = (C, h) adds the equality
    C x_m = h on the pre-reset state, ``at_end`` = (C, h) adds C x_n = h on every branch's final state.
    Returns (value, u_pre (m or n, nu)).
    """
    F, G, Q, R, Qf = (np.atleast_2d(np.asarray(a, float)) for a in (F, G, Q, R, Qf))
    nx, nu = G.shape
    x0 = np.asarray(x0, float)
    # Variable layout: segments of (states, controls). The pre-reset segment has states x_1..x_T0 and controls
    # u_0..u_{T0-1}; each branch has states x_{m+1}..x_n and controls u_{m+1}..u_{n-1}.
    T0 = n if m is None else m
    seg_pre = dict(nxs=T0, nus=T0)
    branches = [] if m is None else list(zip(offsets, weights))
    nb_states = 0 if m is None else n - m  # x_{m+1}..x_n
    nb_controls = 0 if m is None else n - m - 1
    size = nx * T0 + nu * T0 + len(branches) * (nx * nb_states + nu * nb_controls)
    H = sp.lil_matrix((size, size))
    rows, b = [], []
    A = sp.lil_matrix((size, size))  # over-allocated; trimmed below
    r = 0

    def xs_idx(base, k):  # k-th state of a segment (0-based)
        return slice(base + nx * k, base + nx * (k + 1))

    def us_idx(base, nstates, k):
        s = base + nx * nstates + nu * k
        return slice(s, s + nu)

    base = 0
    const = float(x0 @ Q @ x0)  # l(x_0, ·) state part (x_0 is fixed); k = 0 is never the reset here (m >= 1)
    for k in range(T0):
        H[us_idx(base, T0, k), us_idx(base, T0, k)] = 2 * R
        # state x_{k+1}: stage cost if k+1 < T0 (x_m's stage cost is dropped; x_n gets the terminal cost)
        if m is None:
            H[xs_idx(base, k), xs_idx(base, k)] = 2 * (Qf if k == T0 - 1 else Q)
        elif k + 1 < T0:
            H[xs_idx(base, k), xs_idx(base, k)] = 2 * Q
        # dynamics x_{k+1} - F x_k - G u_k = 0
        A[r:r + nx, xs_idx(base, k)] = np.eye(nx)
        A[r:r + nx, us_idx(base, T0, k)] = -G
        if k == 0:
            b.append(F @ x0)
        else:
            A[r:r + nx, xs_idx(base, k - 1)] = -F
            b.append(np.zeros(nx))
        r += nx
    base_b = nx * T0 + nu * T0
    for i, (c, w) in enumerate(branches):
        bb = base_b + i * (nx * nb_states + nu * nb_controls)
        # x^i_{m+1} = P x_m + c
        A[r:r + nx, xs_idx(bb, 0)] = np.eye(nx)
        A[r:r + nx, xs_idx(base, T0 - 1)] = -np.asarray(P, float)
        b.append(np.asarray(c, float))
        r += nx
        for j in range(nb_controls):  # u_{m+1+j}: x^i_{m+2+j} = F x^i_{m+1+j} + G u
            H[xs_idx(bb, j), xs_idx(bb, j)] = 2 * w * Q
            H[us_idx(bb, nb_states, j), us_idx(bb, nb_states, j)] = 2 * w * R
            A[r:r + nx, xs_idx(bb, j + 1)] = np.eye(nx)
            A[r:r + nx, xs_idx(bb, j)] = -F
            A[r:r + nx, us_idx(bb, nb_states, j)] = -G
            b.append(np.zeros(nx))
            r += nx
        H[xs_idx(bb, nb_states - 1), xs_idx(bb, nb_states - 1)] = 2 * w * Qf
    if at_reset is not None or at_end is not None:
        extra = []
        if at_reset is not None:
            extra.append((xs_idx(base, T0 - 1), at_reset))
        if at_end is not None:
            if m is None:
                extra.append((xs_idx(base, T0 - 1), at_end))
            for i in range(len(branches)):
                bb = base_b + i * (nx * nb_states + nu * nb_controls)
                extra.append((xs_idx(bb, nb_states - 1), at_end))
        A = sp.vstack([sp.csr_matrix(A)[:r], sp.lil_matrix((sum(np.atleast_2d(c).shape[0] for _, (c, _) in extra),
                                                              size))]).tolil()
        for idx, (Cm, h) in extra:
            Cm = np.atleast_2d(np.asarray(Cm, float))
            A[r:r + Cm.shape[0], idx] = Cm
            b.append(np.atleast_1d(np.asarray(h, float)))
            r += Cm.shape[0]
    A = sp.csr_matrix(A)[:r]
    bvec = np.concatenate(b)
    K = sp.bmat([[sp.csr_matrix(H), A.T], [A, None]], format="csc")
    sol = spla.spsolve(K, np.concatenate([np.zeros(size), bvec]))
    z = sol[:size]
    value = 0.5 * z @ (sp.csr_matrix(H) @ z) + const
    u_pre = np.array([z[us_idx(0, T0, k)] for k in range(T0)])
    return float(value), u_pre


def exact_minimax(F, G, Q, R, Qf, x0, n, m, P, offsets):
    """max over λ in the simplex of the branch LQ (two vertices: a scalar concave maximisation)."""
    assert len(offsets) == 2
    res = minimize_scalar(lambda lam: -branch_lq(F, G, Q, R, Qf, x0, n, m, P, offsets, (lam, 1 - lam))[0],
                          bounds=(0.0, 1.0), method="bounded", options=dict(xatol=1e-10))
    return -float(res.fun), float(res.x)
