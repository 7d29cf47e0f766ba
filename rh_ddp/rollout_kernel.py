r"""The compiled closed-loop rollout of linear-quadratic problems, :func:`rollout_linear_quadratic`: a policy rolled
out under a batch of disturbance scenarios through any number of affine reset nodes for affine dynamics
``x' = F x + G u + c``, returning the costs of eq. (2) for quadratic costs. The nodes before the first reset are
the same for every scenario, so they are simulated once and copied.

The solver uses it only when every model declares that structure (``affine()``, ``quadratic()``, see
:class:`rh_ddp.rollout.LinearQuadraticRollout`); any other model goes through the generic rollout
(:func:`rh_ddp.rollout.simulate`), which ``tests/test_fast_path.py`` checks it against. Compiled and cached as every
kernel (:mod:`rh_ddp.jit`), and imported on the first solve, not by ``import rh_ddp``.
"""

from __future__ import annotations

import numpy as np

from .jit import njit_cached

__all__ = ["rollout_linear_quadratic"]

@njit_cached
def rollout_linear_quadratic(x0s, shared_start, kind, model, F, G, c, Q, R, x_ref, u_ref, P, E, c_reset, d_lo, d_hi, ds,
                             xs, us, Ks, kappas, eps, u_lo, u_hi, Qf, xf_ref, X, U, costs, nx_t, nu_t):
    """Closed-loop rollouts u_k = clamp(us_k + ε κ_k + K_k (x_k − xs_k), u_lo_k, u_hi_k) under every disturbance
    scenario row of ``ds`` (the box (n, nu) is ±inf where a control is unbounded), row r from x0s[r] (``shared_start``:
    every row from x0s[0], so the nodes before the first reset are simulated once).

    Node k is a stage (``kind[k]`` 0) with the affine dynamics and quadratic cost of stage model j = ``model[k]``,
    x' = F[j] x + G[j] u + c[j], l = (x−x_ref[j])'Q[j](x−x_ref[j]) + (u−u_ref[j])'R[j](u−u_ref[j]); or a reset
    (``kind[k]`` 1) with the affine map of reset model j, x_{k+1} = P[j] x_k + E[j] d + c_reset[j], d the columns
    d_lo[j]..d_hi[j] of the scenario, u_k = 0 and no stage cost. Fills X (b, n+1, nx), U (b, n, nu) and the costs
    of eq. (2), ``costs`` (b,), with the terminal (x_n−xf_ref)'Qf(x_n−xf_ref). Non-finite values propagate (the line
    search rejects them). ``nx_t``, ``nu_t``: :func:`dims` of nx and nu.
    """
    b = ds.shape[0]
    n = us.shape[0]
    nx = len(nx_t)
    nu = len(nu_t)
    dx = np.empty(nx)
    du = np.empty(nu)
    # Before the first reset every rollout is the same: simulate row 0 up to it (to x_n without one) and copy it.
    pre = n
    for k in range(n):
        if kind[k] == 1:
            pre = k
            break
    if not shared_start:  # rows that start apart are apart from step 0
        pre = 0
        for r in range(b):
            for i in range(nx):
                X[r, 0, i] = x0s[r, i]
    for i in range(nx):
        X[0, 0, i] = x0s[0, i]
    total = 0.0
    for k in range(pre):
        j = model[k]
        total += _stage(X, U, 0, k, xs, us, Ks, kappas, eps, u_lo, u_hi, F[j], G[j], c[j], Q[j], R[j], x_ref[j],
                        u_ref[j], dx, du, nx_t, nu_t)
    for r in range(b):
        costs[r] = total
        if r > 0 and shared_start:
            for k in range(pre + 1):
                for i in range(nx):
                    X[r, k, i] = X[0, k, i]
            for k in range(pre):
                for i in range(nu):
                    U[r, k, i] = U[0, k, i]
    for r in range(b):
        total = costs[r]
        for k in range(pre, n):
            j = model[k]
            if kind[k] == 1:
                for i in range(nu):
                    U[r, k, i] = 0.0
                for i in range(nx):
                    s = c_reset[j, i]
                    for a in range(nx):
                        s += P[j, i, a] * X[r, k, a]
                    for a in range(d_hi[j] - d_lo[j]):
                        s += E[j, i, a] * ds[r, d_lo[j] + a]
                    X[r, k + 1, i] = s
            else:
                total += _stage(X, U, r, k, xs, us, Ks, kappas, eps, u_lo, u_hi, F[j], G[j], c[j], Q[j], R[j],
                                x_ref[j], u_ref[j], dx, du, nx_t, nu_t)
        costs[r] = total
    for r in range(b):
        t = 0.0
        for i in range(nx):
            dx[i] = X[r, n, i] - xf_ref[i]
        for i in range(nx):
            s = 0.0
            for j in range(nx):
                s += Qf[i, j] * dx[j]
            t += dx[i] * s
        costs[r] += t
    return costs


@njit_cached(inline="always")
def _stage(X, U, r, k, xs, us, Ks, kappas, eps, u_lo, u_hi, F, G, c, Q, R, x_ref, u_ref, dx, du, nx_t, nu_t):
    """One continuous step of row r: the control (9b) clamped to its box, x_{k+1} (9c), and the stage cost."""
    nx = len(nx_t)
    nu = len(nu_t)
    for i in range(nx):
        dx[i] = X[r, k, i] - xs[k, i]
    for j in range(nu):
        s = 0.0
        for i in range(nx):
            s += Ks[k, j, i] * dx[i]
        u = us[k, j] + s + eps * kappas[k, j]
        if u < u_lo[k, j]:  # comparisons, not min/max: a NaN control stays NaN (the line search rejects it)
            u = u_lo[k, j]
        elif u > u_hi[k, j]:
            u = u_hi[k, j]
        U[r, k, j] = u
    for i in range(nx):
        s = c[i]
        for a in range(nx):
            s += F[i, a] * X[r, k, a]
        for a in range(nu):
            s += G[i, a] * U[r, k, a]
        X[r, k + 1, i] = s
    t = 0.0
    for i in range(nx):
        dx[i] = X[r, k, i] - x_ref[i]
    for i in range(nx):
        s = 0.0
        for j in range(nx):
            s += Q[i, j] * dx[j]
        t += dx[i] * s
    for i in range(nu):
        du[i] = U[r, k, i] - u_ref[i]
    for i in range(nu):
        s = 0.0
        for j in range(nu):
            s += R[i, j] * du[j]
        t += du[i] * s
    return t

