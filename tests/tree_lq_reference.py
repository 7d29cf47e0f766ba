"""The exact minimax of a linear-quadratic hybrid problem with several uncertain resets, independently of the solver.

Over policies that may adapt to the disturbances seen so far, the worst case of a convex cost is at the leaves of
the scenario tree, so the minimax is the minimum over a tree of controls (one control per node and per branch:
the controls before the first uncertain reset shared, one set per d_1 between the first two, ...) of the largest
leaf cost. By convex duality it equals the maximum over leaf weights λ in the simplex of the dual function

    g(λ) = min_z Σ_ℓ λ_ℓ J_ℓ(S_ℓ z),

a λ-weighted least-squares problem in the stacked tree controls z, solved here densely from the models' declared
affine maps and quadratic costs (no Riccati recursion, no code of the solver). Linear step constraints
(``LinearStateConstraint``) hold on every branch's own state: one set of equality rows per branch, a KKT solve. g is concave with gradient
J_ℓ(z*(λ)); SLSQP maximises it over the simplex.

``python tests/tree_lq_reference.py PX VX M1 M2 ...`` prints the double integrator's minimax with resets at M1, M2, …
"""

from __future__ import annotations

import sys

import numpy as np
from scipy.optimize import minimize


def _root(W):
    """S with S'S = W (W symmetric positive semidefinite)."""
    w, V = np.linalg.eigh(W)
    return (V * np.sqrt(np.clip(w, 0.0, None))).T


def leaf_quadratic(problem, d, record=None):
    """J(u) = u'Hu + 2g'u + c of the scenario d, u the stacked controls (n·nu; those of reset nodes act on nothing).

    Every state is affine in u, x_k = Gx_k u + x̄_k; the state terms are stacked as rows S_k (Gx_k u + x̄_k − x_ref)
    with S_k'S_k = Q, so that H is one product of the stacked rows."""
    n, nx, nu = problem.horizon, problem.nx, problem.nu
    x, Gx = problem.x0.astype(float), np.zeros((nx, n * nu))
    rows, offsets = [], []
    H_u, g, c = np.zeros((n * nu, n * nu)), np.zeros(n * nu), 0.0
    col = 0
    states = {}  # step -> (Gx, x): x_step = Gx u + x, for the steps in ``record``
    for k, node in enumerate(problem.nodes):
        if record is not None and k in record:
            states[k] = (Gx.copy(), x.copy())
        cols = slice(k * nu, (k + 1) * nu)
        if node.has_control:
            Q, Rw, x_ref, u_ref = node.cost.quadratic()
            S = _root(Q)
            rows.append(S @ Gx)
            offsets.append(S @ (x - x_ref))
            H_u[cols, cols] += Rw
            g[cols] -= Rw @ u_ref
            c += u_ref @ Rw @ u_ref
            F, G, cc = node.dynamics.affine()
            x, Gx = F @ x + cc, F @ Gx
            Gx[:, cols] += G
        else:
            P, Ed, cc = node.reset.affine()
            nd = Ed.shape[1]
            x, Gx = P @ x + Ed @ d[col:col + nd] + cc, P @ Gx
            col += nd
    Qf, x_ref = problem.terminal_cost.quadratic()
    S = _root(Qf)
    rows.append(S @ Gx)
    offsets.append(S @ (x - x_ref))
    if record is not None and n in record:
        states[n] = (Gx.copy(), x.copy())
    A, b = np.vstack(rows), np.concatenate(offsets)
    if record is not None:
        return H_u + A.T @ A, g + A.T @ b, c + b @ b, states
    return H_u + A.T @ A, g + A.T @ b, c + b @ b


def tree_minimax(problem):
    """(minimax, λ, leaf costs) over the problem's scenario vertices (its leaves)."""
    n, nu = problem.horizon, problem.nu
    leaves = problem.scenario_vertices()
    uncertain = [k for k, node in enumerate(problem.nodes) if not node.has_control and
                 node.disturbances.num_vertices > 1]
    columns, col = {}, 0
    for k, node in enumerate(problem.nodes):
        if not node.has_control:
            columns[k] = slice(col, col + node.disturbances.nd)
            col += node.disturbances.nd
    nodes, index = {}, []
    for leaf in leaves:  # the tree control each (leaf, k) uses: k and the disturbances of the resets before k
        row = []
        for k in range(n):
            seen = tuple(float(v) for m in uncertain if m < k for v in leaf[columns[m]])
            base = nodes.setdefault((k, seen), len(nodes))
            row.extend(base * nu + i for i in range(nu))
        index.append(np.array(row))
    Z = len(nodes) * nu
    quads = []
    steps = sorted({sc.step for sc in problem.constraints})
    rows, rhs, seen_rows = [], [], set()
    for leaf, idx in zip(leaves, index):
        H, g, c, states = leaf_quadratic(problem, leaf, record=steps)
        Hz, gz = np.zeros((Z, Z)), np.zeros(Z)
        np.add.at(Hz, (idx[:, None], idx[None, :]), H)
        np.add.at(gz, idx, g)
        quads.append((Hz, gz, c))
        for sc in problem.constraints:  # G x_s = h on this leaf's branch at s (one row set per branch)
            branch = (sc.step, tuple(float(v) for m in uncertain if m < sc.step for v in leaf[columns[m]]))
            if (id(sc), branch) in seen_rows:
                continue
            seen_rows.add((id(sc), branch))
            Gx, x = states[sc.step]
            Gc = sc.constraint.G
            row = np.zeros((Gc.shape[0], Z))
            np.add.at(row, (slice(None), idx), Gc @ Gx)
            rows.append(row)
            rhs.append(sc.constraint.h - Gc @ x)
    C = np.vstack(rows) if rows else np.zeros((0, Z))
    e = np.concatenate(rhs) if rhs else np.zeros(0)
    ridge = 1e-9 * np.eye(Z)  # the controls of reset nodes (and of a branch no leaf weighs) act on nothing

    def inner(lam):
        H = sum(w * q[0] for w, q in zip(lam, quads)) + ridge
        g = sum(w * q[1] for w, q in zip(lam, quads))
        kkt = np.block([[H, C.T], [C, np.zeros((len(e), len(e)))]])
        z = np.linalg.solve(kkt, np.concatenate([-g, e]))[:Z]  # min ½z'Hz + g'z (×2) subject to C z = e
        costs = np.array([z @ q[0] @ z + 2 * q[1] @ z + q[2] for q in quads])
        return float(lam @ costs), costs

    def negative(lam):
        value, costs = inner(lam)
        return -value, -costs

    L = len(leaves)
    # λ ≥ 1e-8: a leaf of zero weight leaves its branch's controls to the ridge, and the dual's curvature there
    # (of order 1/ridge) stalls SLSQP; the floor moves the value by at most 1e-8 times a leaf's cost gap.
    res = minimize(negative, np.full(L, 1.0 / L), jac=True, method="SLSQP", bounds=[(1e-8, 1.0)] * L,
                   constraints=[{"type": "eq", "fun": lambda w: w.sum() - 1.0, "jac": lambda w: np.ones(L)}],
                   options={"ftol": 1e-14, "maxiter": 300})
    lam = np.clip(res.x, 0.0, None)
    lam /= lam.sum()
    value, costs = inner(lam)
    return value, lam, costs


if __name__ == "__main__":
    from rh_ddp import double_integrator_problem

    args = sys.argv[1:]
    x0 = (float(args[0]), float(args[1])) if len(args) >= 2 else (-0.4162, -1.2591)
    steps = [int(a) for a in args[2:]] or [400, 800]
    value, lam, costs = tree_minimax(double_integrator_problem(x0, reset_steps=steps))
    print(f"minimax {value:.10f}")
    print("lambda", np.array2string(lam, precision=6))
    print("leaf costs", np.array2string(costs, precision=6))
