"""The stacked derivatives of a problem along a trajectory: the analogue of Crocoddyl's ``ShootingProblem::calcDiff``,
shared by every solver.

:class:`ProblemDerivatives` takes, for any node sequence, every stage node's dynamics Jacobians and cost
derivatives (one call per segment, stacked over its nodes), each reset node's Jacobians (P_x, P_d) at its part of a
disturbance scenario, and the terminal cost's; the parts that do not depend on the trajectory (the Jacobians of
affine dynamics, the Hessians of quadratic costs) are built once, from what the models declare
(``DynamicsModel.affine()``, ``RunningCost.quadratic()``), and a declared quadratic's gradients along a trajectory
are the declaration's, 2(x − x_ref)'Q and 2(u − u_ref)'R, the same expressions as
:class:`rh_ddp.costs.QuadraticRunningCost`'s own derivatives: a solve's numbers do not change, and no Hessian is
built and dropped an iteration. Derivatives are in tangent coordinates of the
problem's state (:mod:`rh_ddp.state`). A NaN or Inf raises :class:`NonFinite`, whose message names the first node
and model that produced it: a solver ends the solve with that message.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .problem import HybridProblem


class NonFinite(Exception):
    """A model's derivatives (or a backward pass built on them) are NaN or Inf; the message names where."""


@dataclass
class Derivatives:
    """The derivatives of every node along one trajectory, stacked over nodes (rows of reset nodes are zero):
    f_x (n, ndx, ndx), f_u (n, ndx, nu), l_x (n, ndx), l_u (n, nu), l_xx, l_uu, l_ux; the terminal V_x, V_xx; and
    each reset node's (P_x, P_d) by step; and ``box``, the control bounds about the trajectory's controls
    (:class:`rh_ddp.riccati.ControlBox`), which a solver that holds them sets (None otherwise)."""

    f_x: np.ndarray
    f_u: np.ndarray
    l_x: np.ndarray
    l_u: np.ndarray
    l_xx: np.ndarray
    l_uu: np.ndarray
    l_ux: np.ndarray
    V_x: np.ndarray
    V_xx: np.ndarray
    resets: dict
    box: object | None = None


def first_bad_step(*stacks) -> int | None:
    """The first row at which any of the stacks (each (T, ...)) holds NaN or Inf, or None."""
    bad = None
    for a in stacks:
        a = np.asarray(a, dtype=float)
        if not a.ndim or not a.shape[0] or np.isfinite(a).all():
            continue  # (the common case: one pass over the array, no row scan)
        rows = np.flatnonzero(~np.isfinite(a.reshape(a.shape[0], -1)).all(axis=1))
        if len(rows) and (bad is None or rows[0] < bad):
            bad = int(rows[0])
    return bad


class ProblemDerivatives:
    """The derivatives of one problem's nodes along any trajectory (:meth:`along`); the trajectory-independent
    parts are built on first use and kept."""

    def __init__(self, problem: HybridProblem):
        self.problem = problem
        self._constants = None

    def _constant_derivatives(self):
        """(f_x, f_u) stacked over nodes when every stage node's dynamics declare that they are affine (their
        Jacobians F, G), and (l_xx, l_uu, l_ux) = (2Q, 2R, 0) when every stage cost declares that it is a
        quadratic (Q, R, x_ref, u_ref), with those declarations by segment (None for a reset); built once,
        C-contiguous, checked finite once; None where they depend on the trajectory."""
        p = self.problem
        n = p.horizon
        stages = [seg for seg in p.segments if seg.node.has_control]
        affine = [seg.node.dynamics.affine() for seg in stages]
        f = None
        if all(a is not None for a in affine):
            f = (np.zeros((n, p.ndx, p.ndx)), np.zeros((n, p.ndx, p.nu)))
            for seg, (F, G, _) in zip(stages, affine):
                f[0][seg.lo:seg.hi], f[1][seg.lo:seg.hi] = F, G
        quadratic = [getattr(seg.node.cost, "quadratic", lambda: None)() for seg in stages]
        hess = declared = None
        if all(q is not None for q in quadratic):
            hess = (np.zeros((n, p.ndx, p.ndx)), np.zeros((n, p.nu, p.nu)), np.zeros((n, p.nu, p.ndx)))
            for seg, (Q, R, _, _) in zip(stages, quadratic):
                hess[0][seg.lo:seg.hi], hess[1][seg.lo:seg.hi] = 2.0 * Q, 2.0 * R
            declared = dict(zip((seg.lo for seg in stages), quadratic))
        if f is not None and first_bad_step(*f) is not None:
            raise NonFinite("the Jacobians of the affine stage dynamics are NaN or Inf")
        if hess is not None and first_bad_step(*hess) is not None:
            raise NonFinite("the running cost's Hessians are NaN or Inf")
        return f, hess, declared

    def jacobians(self, xs, us, lo: int = 0):
        """Dynamics Jacobians of every stage node from ``lo`` on, one call per segment (zero at reset nodes and
        before lo)."""
        p = self.problem
        n = p.horizon
        f_x = np.zeros((n, p.ndx, p.ndx))
        f_u = np.zeros((n, p.ndx, p.nu))
        for seg in p.segments:
            if seg.node.has_control and seg.hi > lo:
                a = max(seg.lo, lo)
                f_x[a:seg.hi], f_u[a:seg.hi] = seg.node.dynamics.jacobians_along(xs[a:seg.hi], us[a:seg.hi])
        return f_x, f_u

    def along(self, xs, us, d, lo: int = 0) -> Derivatives:
        """Every node's derivatives along (xs, us) under the scenario d (the reset Jacobians at its columns);
        :class:`NonFinite` naming the first node whose derivatives are NaN or Inf. ``lo``: only the nodes from lo on
        (the rows before it stay zero, the reset Jacobians before it are left out), for a trajectory whose beginning
        another one's derivatives already cover (a vertex after its reset, a leaf of a scenario tree)."""
        p = self.problem
        n = p.horizon
        if self._constants is None:
            self._constants = self._constant_derivatives()
        f_const, hess_const, declared = self._constants
        c = np.ascontiguousarray
        l_x, l_u = np.zeros((n, p.ndx)), np.zeros((n, p.nu))
        if hess_const is None:
            l_xx, l_uu, l_ux = np.zeros((n, p.ndx, p.ndx)), np.zeros((n, p.nu, p.nu)), np.zeros((n, p.nu, p.ndx))
        else:
            l_xx, l_uu, l_ux = hess_const
        for seg in p.segments:
            if seg.node.has_control and seg.hi > lo:
                a = max(seg.lo, lo)
                if declared is not None:  # the declared quadratic's gradients (its Hessians are hess_const)
                    Q, R, x_ref, u_ref = declared[seg.lo]
                    l_x[a:seg.hi], l_u[a:seg.hi] = 2.0 * (xs[a:seg.hi] - x_ref) @ Q, 2.0 * (us[a:seg.hi] - u_ref) @ R
                    continue
                parts = seg.node.cost.derivatives(xs[a:seg.hi], us[a:seg.hi])
                l_x[a:seg.hi], l_u[a:seg.hi] = parts[0], parts[1]
                if hess_const is None:
                    l_xx[a:seg.hi], l_uu[a:seg.hi], l_ux[a:seg.hi] = parts[2:]
        f_x, f_u = f_const if f_const is not None else self.jacobians(xs, us, lo)
        V_x, V_xx = p.terminal_cost.derivatives(xs[n])
        V_x, V_xx = np.array(V_x, dtype=float), np.array(V_xx, dtype=float)
        if f_const is None:
            k = first_bad_step(f_x, f_u)
            if k is not None:
                node = p.nodes[k]
                j = sum(1 for r in p.reset_steps if r < k)
                raise NonFinite(f"the Jacobians of the stage dynamics of mode {j} ({type(node.dynamics).__name__}) "
                                f"at step {k} are NaN or Inf")
        k = first_bad_step(l_x, l_u) if hess_const is not None else first_bad_step(l_x, l_u, l_xx, l_uu, l_ux)
        if k is not None:
            raise NonFinite(f"the running cost's derivatives at step {k} are NaN or Inf")
        if not (np.isfinite(V_x).all() and np.isfinite(V_xx).all()):
            raise NonFinite("the terminal cost's derivatives are NaN or Inf")
        resets = {}
        for seg in p.reset_segments:
            if seg.lo < lo:
                continue
            P_x, P_d = seg.node.reset.jacobians(xs[seg.lo], d[seg.columns])
            if not (np.isfinite(P_x).all() and np.isfinite(P_d).all()):
                raise NonFinite(f"the Jacobians of the reset ({type(seg.node.reset).__name__}) at step {seg.lo} "
                                f"are NaN or Inf")
            resets[seg.lo] = (P_x, P_d)
        return Derivatives(f_x, f_u, c(l_x), c(l_u), c(l_xx), c(l_uu), c(l_ux), V_x, V_xx, resets)
