r"""The solver's compiled kernels (numba), each the package's one implementation of its formulas.

The maths, tagged with the paper's equations, is in the modules whose entry points call these kernels:

* :func:`riccati_sweep` — eqs. (6)–(8), the backward recursion over a stage segment k = hi−1, …, lo, called by
  :func:`rh_ddp.riccati.riccati_sweep` (the derivation is in :mod:`rh_ddp.riccati`), with :func:`box_qp` for the
  control step of a node whose control bounds are active. It takes stacked arrays
  (``l_x`` (n, nx), ``f_x`` (n, nx, nx), …), so it serves any model, linear or not, without a Python call or an
  allocation per step.
* :func:`quadratic_gradients` — the gradients of declared quadratic stage costs along a trajectory, for
  :class:`rh_ddp.derivatives.ProblemDerivatives` (one call where numpy took a few an array and segment).
* :func:`tree_sweep` — the same recursion over one branch of a scenario tree with one right-hand side per leaf
  below it, called by :meth:`rh_ddp.scenario_tree.ScenarioTreeSolver.backward_pass` (the maths is in
  :mod:`rh_ddp.scenario_tree`).

Two more kernel modules, re-exported here: :mod:`rh_ddp.worst_case_kernels` (the reset's worst-case update,
eqs. 22–24: :func:`worst_case_kernel`, :func:`lse_gaps`, :func:`beta_paper`, :func:`beta_tight`, and the whole
eq. (18) across a reset node, :func:`reset_quadratics`) and
:mod:`rh_ddp.rollout_kernel` (:func:`rollout_linear_quadratic`, the linear-quadratic problems' closed-loop
rollouts under a batch of disturbances).

``tests/reference_kernels.py`` holds plain numpy versions of the sweeps and the worst-case update as test oracles;
``tests/test_fast_path.py`` checks that the solver with either agrees to 1e-10. This module is imported on the
first solve, not by ``import rh_ddp``, because importing numba is slow.

How the kernels are compiled and cached on disk: :mod:`rh_ddp.jit`. All arrays passed in must be C-contiguous
float64 (the callers ensure it). The state and control dimensions also come in as tuples of those lengths
(``dims(nx)``, ``dims(nu)``): each (nx, nu) gets its own compiled (and cached) version in which the tiny inner
loops have constant trip counts and unroll, much faster than with run-time sizes for the small dimensions of the
paper's examples, at the price of one compilation per new (nx, nu), paid once per cache location. ``python -m
benchmarks.compile_time`` prints what a fresh process pays with an empty and a warm cache (docs/performance.md).
"""

from __future__ import annotations

import numpy as np

from .jit import dims, njit_cached
from .rollout_kernel import rollout_linear_quadratic
from .worst_case_kernels import BETA_RTOL, beta_paper, beta_tight, lse_gaps, reset_quadratics, worst_case_kernel

__all__ = ["BETA_RTOL", "beta_paper", "beta_tight", "box_qp", "dims", "lse_gaps", "quadratic_gradients",
           "reset_quadratics", "riccati_sweep", "rollout_linear_quadratic", "tree_sweep", "worst_case_kernel"]


@njit_cached(inline="always")
def _fill_regularised(Q_uu, mu, H) -> None:
    """H = Q_uu + μI in place: the matrix the box QP and the solves on a clamped step's free components work on."""
    nu = Q_uu.shape[0]
    for i in range(nu):
        for j in range(nu):
            H[i, j] = Q_uu[i, j]
        H[i, i] += mu


@njit_cached(inline="always")
def _cholesky(H, mu, L, L_inv, nu_t) -> bool:
    """L L' = H + μI from H's lower triangle (as LAPACK's potrf), with L_inv the pivots' inverses (one division
    per pivot; the substitutions multiply); False on a pivot <= 0 or NaN (H + μI not positive definite)."""
    nu = len(nu_t)
    for j in range(nu):
        s = H[j, j] + mu
        for a in range(j):
            s -= L[j, a] * L[j, a]
        if not (s > 0.0):
            return False
        L[j, j] = np.sqrt(s)
        L_inv[j] = 1.0 / L[j, j]
        for i in range(j + 1, nu):
            t = H[i, j]
            for a in range(j):
                t -= L[i, a] * L[j, a]
            L[i, j] = t * L_inv[j]
    return True


@njit_cached(inline="always")
def _cholesky_solve(L, L_inv, sol, nu_t) -> None:
    """sol ← (L L')⁻¹ sol, every column, by forward then back substitution (L and L_inv from :func:`_cholesky`)."""
    nu = len(nu_t)
    for c in range(sol.shape[1]):
        for i in range(nu):
            t = sol[i, c]
            for a in range(i):
                t -= L[i, a] * sol[a, c]
            sol[i, c] = t * L_inv[i]
        for i in range(nu - 1, -1, -1):
            t = sol[i, c]
            for a in range(i + 1, nu):
                t -= L[a, i] * sol[a, c]
            sol[i, c] = t * L_inv[i]


@njit_cached(inline="always")
def _q_hessians(V_xx, f_x, f_u, l_xx, l_uu, l_ux, k, w, Vxx_fx, Vxx_fu, Q_xx, Q_uu, Q_ux, nx_t, nu_t) -> None:
    """Eqs. (6c)–(6e) at step k of the stacked derivatives, Gauss–Newton (no tensor term), the stage Hessians weighted
    by ``w`` (1 in the Riccati sweep, the branch's weight in the tree's): Q_xx = w l_xx + f_x'V_xx f_x, Q_uu = w
    l_uu + f_u'V_xx f_u, Q_ux = w l_ux + f_u'V_xx f_x, with V_xx f_x and V_xx f_u left in ``Vxx_fx``, ``Vxx_fu``."""
    nx = len(nx_t)
    nu = len(nu_t)
    for i in range(nx):
        for j in range(nx):
            t = 0.0
            for a in range(nx):
                t += V_xx[i, a] * f_x[k, a, j]
            Vxx_fx[i, j] = t
        for j in range(nu):
            t = 0.0
            for a in range(nx):
                t += V_xx[i, a] * f_u[k, a, j]
            Vxx_fu[i, j] = t
    for i in range(nx):
        for j in range(nx):
            t = 0.0
            for a in range(nx):
                t += f_x[k, a, i] * Vxx_fx[a, j]
            Q_xx[i, j] = w * l_xx[k, i, j] + t
    for i in range(nu):
        for j in range(nu):
            t = 0.0
            for a in range(nx):
                t += f_u[k, a, i] * Vxx_fu[a, j]
            Q_uu[i, j] = w * l_uu[k, i, j] + t
        for j in range(nx):
            t = 0.0
            for a in range(nx):
                t += f_u[k, a, i] * Vxx_fx[a, j]
            Q_ux[i, j] = w * l_ux[k, i, j] + t


@njit_cached
def riccati_sweep(l_x, l_u, l_xx, l_uu, l_ux, f_x, f_u, V_x, V_xx, lo, hi, mu, Ks, kappas, dV, us, u_lo, u_hi,
                  bounded, fixed_gains, nx_t, nu_t):
    """Eqs. (6)–(8) at k = hi−1, …, lo (:mod:`rh_ddp.riccati`), one step after the other.

    ``V_x`` (nx,), ``V_xx`` (nx, nx) enter as the value expansion at step hi and leave as the one at lo (updated
    in place); ``Ks[k]``, ``kappas[k]`` are written; ``dV`` (2,) accumulates Σ κ'Q_u and Σ ½κ'Q_uu κ. Returns the
    step at which Q_uu + μI is not positive definite (Cholesky fails), or −1 when the sweep completes.
    ``bounded`` is None for a problem without control bounds (numba prunes the box's branch, so that the box QP is
    not compiled for it). Where ``bounded[k]`` and the unconstrained κ leaves the box u_lo[k] − us[k] ≤ κ ≤ u_hi[k]
    − us[k] (``us`` the reference controls), κ is the box-constrained minimiser (:func:`box_qp`); the gains stay
    those of (7) (see :mod:`rh_ddp.riccati` for why they are not zeroed). With ``fixed_gains`` the sweep computes no
    gains: it reads ``Ks[k]``, ``kappas[k]`` and applies (6) and (8), the value expansion of that given step along
    the trajectory the derivatives were taken on (μ, the box and the Cholesky test unused). ``nx_t``, ``nu_t``:
    :func:`dims` of nx and nu.
    """
    nx = len(nx_t)
    nu = len(nu_t)
    Vxx_fx = np.empty((nx, nx))
    Vxx_fu = np.empty((nx, nu))
    Q_x = np.empty(nx)
    Q_u = np.empty(nu)
    Q_xx = np.empty((nx, nx))
    Q_uu = np.empty((nu, nu))
    Q_ux = np.empty((nu, nx))
    L = np.zeros((nu, nu))
    L_inv = np.empty(nu)
    sol = np.empty((nu, nx + 1))
    KT_Quu = np.empty((nx, nu))
    V_x_new = np.empty(nx)
    V_xx_new = np.empty((nx, nx))
    box_lo = np.empty(nu)
    box_hi = np.empty(nu)
    box_x = np.empty(nu)
    free = np.ones(nu, dtype=np.bool_)
    H = np.empty((nu, nu))
    Hf = np.zeros((nu, nu))
    for k in range(hi - 1, lo - 1, -1):
        # (the stacked arrays indexed in place: a view a node would cost a reference count each)
        _q_hessians(V_xx, f_x, f_u, l_xx, l_uu, l_ux, k, 1.0, Vxx_fx, Vxx_fu, Q_xx, Q_uu, Q_ux, nx_t, nu_t)
        for i in range(nx):
            s = 0.0
            for a in range(nx):
                s += f_x[k, a, i] * V_x[a]
            Q_x[i] = l_x[k, i] + s                              # (6a)
        for i in range(nu):
            s = 0.0
            for a in range(nx):
                s += f_u[k, a, i] * V_x[a]
            Q_u[i] = l_u[k, i] + s                              # (6b)
        if not fixed_gains:  # (7), or the gains given (the value of a fixed policy along a trajectory)
            if not _cholesky(Q_uu, mu, L, L_inv, nu_t):
                return k
            # (7): [κ K] = −(Q_uu + μI)⁻¹ [Q_u Q_ux], by forward then back substitution.
            for i in range(nu):
                sol[i, 0] = Q_u[i]
                for c in range(nx):
                    sol[i, c + 1] = Q_ux[i, c]
            _cholesky_solve(L, L_inv, sol, nu_t)
            for i in range(nu):
                kappas[k, i] = -sol[i, 0]
                for j in range(nx):
                    Ks[k, i, j] = -sol[i, j + 1]
            if bounded is not None and bounded[k]:
                inside = True
                for i in range(nu):
                    box_lo[i] = u_lo[k, i] - us[k, i]
                    box_hi[i] = u_hi[k, i] - us[k, i]
                    if not (box_lo[i] <= kappas[k, i] <= box_hi[i]):
                        inside = False
                if not inside:
                    _fill_regularised(Q_uu, mu, H)
                    for i in range(nu):
                        box_x[i] = min(max(kappas[k, i], box_lo[i]), box_hi[i])
                    box_qp(H, Q_u, box_lo, box_hi, box_x, free, Hf, nu_t)
                    for i in range(nu):
                        kappas[k, i] = box_x[i]
        for i in range(nx):
            for j in range(nu):
                s = 0.0
                for a in range(nu):
                    s += Ks[k, a, i] * Q_uu[a, j]
                KT_Quu[i, j] = s
        # (8b): V_x = Q_x + K'Q_uu κ + K'Q_u + Q_ux'κ
        for i in range(nx):
            s1 = 0.0
            s2 = 0.0
            s3 = 0.0
            for a in range(nu):
                s1 += KT_Quu[i, a] * kappas[k, a]
                s2 += Ks[k, a, i] * Q_u[a]
                s3 += Q_ux[a, i] * kappas[k, a]
            V_x_new[i] = Q_x[i] + s1 + s2 + s3
        # (8c): V_xx = Q_xx + K'Q_uu K + K'Q_ux + Q_ux'K, then symmetrised
        for i in range(nx):
            for j in range(nx):
                s1 = 0.0
                s2 = 0.0
                s3 = 0.0
                for a in range(nu):
                    s1 += KT_Quu[i, a] * Ks[k, a, j]
                    s2 += Ks[k, a, i] * Q_ux[a, j]
                    s3 += Q_ux[a, i] * Ks[k, a, j]
                V_xx_new[i, j] = Q_xx[i, j] + s1 + s2 + s3
        for i in range(nx):
            V_x[i] = V_x_new[i]
            for j in range(nx):
                V_xx[i, j] = 0.5 * (V_xx_new[i, j] + V_xx_new[j, i])
        # the two parts of the expected change, κ'Q_u and ½κ'Q_uu κ (eq. 8a)
        d1 = 0.0
        d2 = 0.0
        for i in range(nu):
            d1 += kappas[k, i] * Q_u[i]
            s = 0.0
            for a in range(nu):
                s += Q_uu[i, a] * kappas[k, a]
            d2 += kappas[k, i] * s
        dV[0] += d1
        dV[1] += 0.5 * d2
    return -1


@njit_cached
def quadratic_gradients(xs, us, seg_lo, seg_hi, Q, R, x_ref, u_ref, lo, l_x, l_u, nx_t, nu_t):
    """The gradients of declared quadratic stage costs along a trajectory, l_x = 2(x_k − x_ref)'Q and l_u = 2(u_k −
    u_ref)'R (:class:`rh_ddp.costs.QuadraticRunningCost`'s expressions, in numpy's order: the scaled difference
    first, then its product with the weight; to rounding where OpenBLAS fuses a multiply-add, bit for bit where each
    sum has one non-zero term, as with a diagonal weight), at the nodes of stage segment j (seg_lo[j] ≤ k <
    seg_hi[j], its weights Q[j], R[j], x_ref[j], u_ref[j]) from node ``lo`` on, zero elsewhere (reset nodes, nodes
    before lo); ``l_x`` (n, nx), ``l_u`` (n, nu) are filled. Called by
    :class:`rh_ddp.derivatives.ProblemDerivatives`; ``tests/test_fast_path.py`` checks it against the numpy
    statement. Returns whether every entry is finite. ``nx_t``, ``nu_t``: :func:`dims` of nx and nu."""
    nx = len(nx_t)
    nu = len(nu_t)
    l_x[:] = 0.0
    l_u[:] = 0.0
    nan_if_not_finite = 0.0  # 0·t is 0 for a finite t and NaN otherwise: no branch in the loop
    for j in range(seg_lo.shape[0]):
        for k in range(max(seg_lo[j], lo), seg_hi[j]):
            for i in range(nx):
                t = 0.0
                for a in range(nx):
                    t += (2.0 * (xs[k, a] - x_ref[j, a])) * Q[j, a, i]
                l_x[k, i] = t
                nan_if_not_finite += 0.0 * t
            for i in range(nu):
                t = 0.0
                for a in range(nu):
                    t += (2.0 * (us[k, a] - u_ref[j, a])) * R[j, a, i]
                l_u[k, i] = t
                nan_if_not_finite += 0.0 * t
    return nan_if_not_finite == 0.0


@njit_cached
def tree_sweep(l_x, l_u, l_xx, l_uu, l_ux, f_x, f_u, w, V_x, V_xx, lo, hi, mu, Ks, kappas, M, first, us, u_lo, u_hi,
               bounded, weights, nx_t, nu_t, row_J=None, row_free=None):
    """The backward sweep of one branch of a scenario tree (:mod:`rh_ddp.scenario_tree`) at k = hi−1, …, lo.

    One right-hand side per leaf of the branch: ``V_x`` (s, nx) holds leaf ``first + r``'s closed-loop gradient in
    row r, ``V_xx`` (nx, nx) the branch's weighted Hessian (both updated in place); the stage Hessians are weighted
    by ``w``, the gradients are not. The first-order terms ``l_x``, ``l_u``, ``f_x``, ``f_u`` have a leading axis of
    c starts (an initial-state box's rows, :mod:`rh_ddp.initial_state_box`; c = 1 without one): row r's gradient
    takes start r % c's, along its own rollout; the Hessians are start 0's (Gauss-Newton). With starts, ``row_J``
    (s, n, nx, nx) is ∂(x ⊖ x̄)/∂x at row r's state (the law u = ū + K (x ⊖ x̄) acts through it on a row away from
    its reference; the identity on a Euclidean state and on a reference row) and ``row_free`` (s, n, nu) is False
    where row r's control was clamped to its bound in its rollout (there neither the step nor the feedback moves
    it): Q_u^(r) is zero there, and V_x^(r) ← Q_x^(r) + J_r'K'Q_u^(r). Writes the gains ``Ks[first + r, k]`` (the same for every leaf of the branch)
    and feed-forwards ``kappas[first + r, k]`` = −(Q_uu + μI)⁻¹ Q_u^(r), and accumulates M[first + r, first + q]
    += Q_u^(r)'(Q_uu + μI)⁻¹ Q_u^(q). V_x^(r) ← Q_x^(r) + K'Q_u^(r); V_xx as eq. (8c). Returns the step at which
    Q_uu + μI is not positive definite, or −1.

    Control bounds, as Box-DDP does it (Tassa, Mansard & Todorov 2014), where ``bounded[k]``: a component whose
    reference control ``us[k]`` (the branch's own, clamped in its rollout) is at a bound of [u_lo[k], u_hi[k]] and
    whose leaf-weighted gradient Σ_r weights[r] Q_u^(r) pushes it out is clamped: its gain row and every leaf's
    feed-forward are zero, and the others and M use (Q_uu + μI) restricted to the free components. The rollouts
    clamp what a step asks beyond the bounds. ``bounded`` None (no bound anywhere): numba prunes the clamped
    branches, so that their solves are not compiled for problems without bounds."""
    nx = len(nx_t)
    nu = len(nu_t)
    s_rows = V_x.shape[0]
    Vxx_fx = np.empty((nx, nx))
    Vxx_fu = np.empty((nx, nu))
    Q_x = np.empty((s_rows, nx))
    Q_u = np.empty((s_rows, nu))
    Q_xx = np.empty((nx, nx))
    Q_uu = np.empty((nu, nu))
    Q_ux = np.empty((nu, nx))
    L = np.zeros((nu, nu))
    L_inv = np.empty(nu)
    sol = np.empty((nu, nx + s_rows))
    K = np.empty((nu, nx))
    KT_Quu = np.empty((nx, nu))
    KT_Qu = np.empty(nx)
    V_xx_new = np.empty((nx, nx))
    free = np.ones(nu, dtype=np.bool_)
    H = np.empty((nu, nu))
    Hf = np.zeros((nu, nu))
    rhs = np.empty(nu)
    out = np.empty(nu)
    starts = l_x.shape[0]
    for k in range(hi - 1, lo - 1, -1):
        _q_hessians(V_xx, f_x[0], f_u[0], l_xx, l_uu, l_ux, k, w, Vxx_fx, Vxx_fu, Q_xx, Q_uu, Q_ux, nx_t, nu_t)
        for r in range(s_rows):
            c = r % starts
            for i in range(nx):
                t = 0.0
                for a in range(nx):
                    t += f_x[c, k, a, i] * V_x[r, a]
                Q_x[r, i] = l_x[c, k, i] + t
            for i in range(nu):
                t = 0.0
                for a in range(nx):
                    t += f_u[c, k, a, i] * V_x[r, a]
                Q_u[r, i] = l_u[c, k, i] + t
                if row_free is not None and not row_free[r, k, i]:
                    Q_u[r, i] = 0.0
        if not _cholesky(Q_uu, mu, L, L_inv, nu_t):
            return k
        for i in range(nu):  # [K κ^(1) … κ^(s)] = −(Q_uu + μI)⁻¹ [Q_ux Q_u^(1) … Q_u^(s)]
            for c in range(nx):
                sol[i, c] = Q_ux[i, c]
            for r in range(s_rows):
                sol[i, nx + r] = Q_u[r, i]
        n_clamped = 0
        if bounded is not None and bounded[k]:
            for i in range(nu):
                g = 0.0
                for r in range(s_rows):
                    g += weights[r] * Q_u[r, i]
                free[i] = not ((us[k, i] <= u_lo[k, i] and g > 0.0) or (us[k, i] >= u_hi[k, i] and g < 0.0))
                if not free[i]:
                    n_clamped += 1
        if bounded is None or n_clamped == 0:
            _cholesky_solve(L, L_inv, sol, nu_t)
        else:  # the same solves on the free components (the full matrix is definite, so is its free block)
            _fill_regularised(Q_uu, mu, H)
            m_free = _cholesky_free(H, free, Hf, nu_t)
            for c in range(nx + s_rows):
                for i in range(nu):
                    rhs[i] = sol[i, c]
                _solve_free(Hf, m_free, free, rhs, out, nu_t)
                for i in range(nu):
                    sol[i, c] = -out[i]
        for i in range(nu):
            for j in range(nx):
                K[i, j] = -sol[i, j]
        for r in range(s_rows):
            for i in range(nu):
                kappas[first + r, k, i] = -sol[i, nx + r]
                for j in range(nx):
                    Ks[first + r, k, i, j] = K[i, j]
            for q in range(s_rows):
                t = 0.0
                for i in range(nu):
                    t += Q_u[r, i] * sol[i, nx + q]
                M[first + r, first + q] += t
            if row_J is None:
                for i in range(nx):  # closed-loop gradient V_x^(r) = Q_x^(r) + K'Q_u^(r)
                    t = 0.0
                    for a in range(nu):
                        t += K[a, i] * Q_u[r, a]
                    V_x[r, i] = Q_x[r, i] + t
            else:
                for i in range(nx):  # K'Q_u^(r), then through the row's ∂(x ⊖ x̄)/∂x
                    t = 0.0
                    for a in range(nu):
                        t += K[a, i] * Q_u[r, a]
                    KT_Qu[i] = t
                for j in range(nx):
                    t = 0.0
                    for i in range(nx):
                        t += row_J[r, k, i, j] * KT_Qu[i]
                    V_x[r, j] = Q_x[r, j] + t
        for i in range(nx):
            for j in range(nu):
                t = 0.0
                for a in range(nu):
                    t += K[a, i] * Q_uu[a, j]
                KT_Quu[i, j] = t
        for i in range(nx):
            for j in range(nx):
                s1 = 0.0
                s2 = 0.0
                s3 = 0.0
                for a in range(nu):
                    s1 += KT_Quu[i, a] * K[a, j]
                    s2 += K[a, i] * Q_ux[a, j]
                    s3 += Q_ux[a, i] * K[a, j]
                V_xx_new[i, j] = Q_xx[i, j] + s1 + s2 + s3
        for i in range(nx):
            for j in range(nx):
                V_xx[i, j] = 0.5 * (V_xx_new[i, j] + V_xx_new[j, i])
    return -1


@njit_cached
def _cholesky_free(H, free, Lf, nu_t):
    """Lower Cholesky factor of H restricted to the free components, packed into the leading block of Lf;
    returns its size, or −1 if that block is not positive definite."""
    nu = len(nu_t)
    idx = np.empty(nu, dtype=np.int64)
    m = 0
    for i in range(nu):
        if free[i]:
            idx[m] = i
            m += 1
    for j in range(m):
        s = H[idx[j], idx[j]]
        for a in range(j):
            s -= Lf[j, a] * Lf[j, a]
        if not (s > 0.0):
            return -1
        Lf[j, j] = np.sqrt(s)
        for i in range(j + 1, m):
            t = H[idx[i], idx[j]]
            for a in range(j):
                t -= Lf[i, a] * Lf[j, a]
            Lf[i, j] = t / Lf[j, j]
    return m


@njit_cached
def _solve_free(Lf, m, free, rhs, out, nu_t):
    """out_f = −H_ff⁻¹ rhs_f on the free components (Lf from :func:`_cholesky_free`), out_c = 0 elsewhere."""
    nu = len(nu_t)
    y = np.empty(nu)
    idx = np.empty(nu, dtype=np.int64)
    j = 0
    for i in range(nu):
        out[i] = 0.0
        if free[i]:
            idx[j] = i
            y[j] = rhs[i]
            j += 1
    for i in range(m):
        t = y[i]
        for a in range(i):
            t -= Lf[i, a] * y[a]
        y[i] = t / Lf[i, i]
    for i in range(m - 1, -1, -1):
        t = y[i]
        for a in range(i + 1, m):
            t -= Lf[a, i] * y[a]
        y[i] = t / Lf[i, i]
    for i in range(m):
        out[idx[i]] = -y[i]


@njit_cached
def box_qp(H, g, lo, hi, x, free, Lf, nu_t):
    """min ½x'Hx + g'x subject to lo ≤ x ≤ hi, H positive definite, by projected Newton (Bertsekas 1982, as
    Tassa, Mansard & Todorov's Box-DDP solves its control QP): from x (inside the box) repeat: the clamped set
    is the components at a bound whose gradient points out of the box; Newton step on the others; projected
    backtracking (Armijo 0.1, factor 0.6). x is overwritten with the solution and ``free`` marks the components
    not clamped there. Ends when the free gradient vanishes (relative 1e-13), no component is free, or a step
    gains nothing; 100 iterations at most. A handful for nu ≤ 12.
    """
    nu = len(nu_t)
    grad = np.empty(nu)
    d = np.empty(nu)
    xn = np.empty(nu)
    value = 0.0
    for i in range(nu):
        t = 0.0
        for j in range(nu):
            t += H[i, j] * x[j]
        value += x[i] * (0.5 * t + g[i])
    gscale = 0.0
    for i in range(nu):
        gscale = max(gscale, abs(g[i]))
    for _ in range(100):
        nfree = 0
        gmax = 0.0
        for i in range(nu):
            t = g[i]
            for j in range(nu):
                t += H[i, j] * x[j]
            grad[i] = t
            clamped = (x[i] <= lo[i] and t > 0.0) or (x[i] >= hi[i] and t < 0.0)
            free[i] = not clamped
            if free[i]:
                nfree += 1
                gmax = max(gmax, abs(t))
        if nfree == 0 or gmax <= 1e-13 * (1.0 + gscale):
            break
        m = _cholesky_free(H, free, Lf, nu_t)
        if m < 0:
            break
        _solve_free(Lf, m, free, grad, d, nu_t)
        step = 1.0
        accepted = False
        while step > 1e-12:
            vn = 0.0
            slope = 0.0
            for i in range(nu):
                xn[i] = min(max(x[i] + step * d[i], lo[i]), hi[i])
            for i in range(nu):
                t = 0.0
                for j in range(nu):
                    t += H[i, j] * xn[j]
                vn += xn[i] * (0.5 * t + g[i])
                slope += grad[i] * (xn[i] - x[i])
            if vn - value <= 0.1 * slope:
                accepted = True
                break
            step *= 0.6
        if not accepted:
            break
        gain = value - vn
        for i in range(nu):
            x[i] = xn[i]
        value = vn
        if gain <= 1e-15 * (1.0 + abs(value)):
            break
    for i in range(nu):  # the free set at the solution
        t = g[i]
        for j in range(nu):
            t += H[i, j] * x[j]
        free[i] = not ((x[i] <= lo[i] and t > 0.0) or (x[i] >= hi[i] and t < 0.0))
