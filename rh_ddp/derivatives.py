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
problem's state (:mod:`rh_ddp.state`). The constant parts are kept for the same problem's next solve while its
models declare the same matrices (:func:`rh_ddp.declared.kept`). A NaN or Inf raises :class:`NonFinite`, whose message names the first node
and model that produced it: a solver ends the solve with that message.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import NamedTuple

import numpy as np

from .declared import kept
from .problem import HybridProblem


@cache
def _kernels():
    """:mod:`rh_ddp.kernels`, imported by the first solve (numba with it, not by ``import rh_ddp``) and then kept."""
    from . import kernels

    return kernels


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


class _Constants(NamedTuple):
    """What :class:`ProblemDerivatives` builds once for a problem, from its models' declarations (None where a model
    declares nothing): the stage Jacobians (f_x, f_u) of affine dynamics; the stage Hessians (l_xx, l_uu, l_ux) and
    the declared quadratic costs' (lo, hi, Q, R, x_ref, u_ref), each stacked over stage segments (the arguments of
    :func:`rh_ddp.kernels.quadratic_gradients`); the terminal quadratic's (2Q_f, x_ref, V_xx = 2Q_f); and, by
    step, the (P_x, P_d) = (P, E) of each affine reset."""

    f: tuple | None
    hess: tuple | None
    gradients: list | None
    terminal: tuple | None
    resets: dict


class ProblemDerivatives:
    """The derivatives of one problem's nodes along any trajectory (:meth:`along`); the trajectory-independent
    parts are built on first use and kept."""

    def __init__(self, problem: HybridProblem, store: dict | None = None):
        """``store``: the problem's kept structures (:func:`rh_ddp.declared.kept`, taken here if not given)."""
        self.problem = problem
        self._store = kept(problem) if store is None else store
        self._constants: _Constants | None = None
        self._dims = ((0,) * problem.ndx, (0,) * problem.nu)  # (rh_ddp.jit.dims of ndx and nu, for the kernels)

    def _constant_derivatives(self) -> _Constants:
        """The trajectory-independent derivatives (:class:`_Constants`), stacked over nodes with one gather per
        array (a reset node's rows zero), checked finite once; :class:`NonFinite` if a declaration is not."""
        p = self.problem
        n = p.horizon
        stages = [seg for seg in p.segments if seg.node.has_control]
        row = np.full(n, len(stages), dtype=np.int64)  # each node's stage segment (len(stages): a reset node)
        for i, seg in enumerate(stages):
            row[seg.lo:seg.hi] = i

        def stacked(parts, shape):
            return np.take(np.stack([*parts, np.zeros(shape)]), row, axis=0)

        affine = [seg.node.dynamics.affine() for seg in stages]
        f = None
        if all(a is not None for a in affine):
            f = (stacked([F for F, _, _ in affine], (p.ndx, p.ndx)), stacked([G for _, G, _ in affine], (p.ndx, p.nu)))
            if not all_finite(*f):
                raise NonFinite("the Jacobians of the affine stage dynamics are NaN or Inf")
        quadratic = [getattr(seg.node.cost, "quadratic", lambda: None)() for seg in stages]
        hess = gradients = None
        if all(q is not None for q in quadratic):
            hess = (stacked([2.0 * Q for Q, _, _, _ in quadratic], (p.ndx, p.ndx)),
                    stacked([2.0 * R for _, R, _, _ in quadratic], (p.nu, p.nu)), np.zeros((n, p.nu, p.ndx)))
            gradients = (np.array([seg.lo for seg in stages], dtype=np.int64),
                         np.array([seg.hi for seg in stages], dtype=np.int64),
                         *(np.ascontiguousarray(np.stack([q[i] for q in quadratic]), dtype=float) for i in range(4)))
            if not all_finite(*hess):
                raise NonFinite("the running cost's Hessians are NaN or Inf")
        declared = getattr(p.terminal_cost, "quadratic", lambda: None)()
        terminal = None
        if declared is not None:
            Qf2 = 2.0 * np.asarray(declared[0], dtype=float)
            terminal = (Qf2, declared[1], Qf2)
            if not all_finite(Qf2):
                raise NonFinite("the terminal cost's derivatives are NaN or Inf")
        resets = {}
        for seg in p.reset_segments:
            a = seg.node.reset.affine()
            if a is not None and all_finite(a[0], a[1]):  # (a reset that is not: its own jacobians say where)
                resets[seg.lo] = (a[0], a[1])
        return _Constants(f, hess, gradients, terminal, resets)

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
        if self._constants is None:  # (the same problem's next solve finds them built: rh_ddp.declared)
            self._constants = self._store.get("constant derivatives")
            if self._constants is None:
                self._constants = self._store["constant derivatives"] = self._constant_derivatives()
        const = self._constants
        c = np.ascontiguousarray
        l_x, l_u, gradients_finite = self._cost_gradients(xs, us, lo)
        if const.hess is None:
            l_xx, l_uu, l_ux = np.zeros((n, p.ndx, p.ndx)), np.zeros((n, p.nu, p.nu)), np.zeros((n, p.nu, p.ndx))
            for seg in p.segments:
                if seg.node.has_control and seg.hi > lo:
                    a = max(seg.lo, lo)
                    l_x[a:seg.hi], l_u[a:seg.hi], l_xx[a:seg.hi], l_uu[a:seg.hi], l_ux[a:seg.hi] = \
                        seg.node.cost.derivatives(xs[a:seg.hi], us[a:seg.hi])
        else:
            l_xx, l_uu, l_ux = const.hess
        f_x, f_u = const.f if const.f is not None else self.jacobians(xs, us, lo)
        if const.terminal is not None:  # 2Q_f(x − x_ref) and the constant 2Q_f, as QuadraticTerminalCost's
            Qf2, x_ref, V_xx = const.terminal
            V_x, V_xx = Qf2 @ (xs[n] - x_ref), V_xx.copy()
        else:
            V_x, V_xx = p.terminal_cost.derivatives(xs[n])
            V_x, V_xx = np.array(V_x, dtype=float), np.array(V_xx, dtype=float)
        if const.f is None:
            k = first_bad_step(f_x, f_u)
            if k is not None:
                node = p.nodes[k]
                j = sum(1 for r in p.reset_steps if r < k)
                raise NonFinite(f"the Jacobians of the stage dynamics of mode {j} ({type(node.dynamics).__name__}) "
                                f"at step {k} are NaN or Inf")
        if not (gradients_finite if const.hess is not None else all_finite(l_x, l_u, l_xx, l_uu, l_ux)):
            k = first_bad_step(l_x, l_u, l_xx, l_uu, l_ux)
            raise NonFinite(f"the running cost's derivatives at step {k} are NaN or Inf")
        if not (all_finite(V_x) if const.terminal is not None else all_finite(V_x, V_xx)):
            raise NonFinite("the terminal cost's derivatives are NaN or Inf")
        resets = {}
        for seg in p.reset_segments:
            if seg.lo < lo:
                continue
            if seg.lo in const.resets:  # an affine reset's constant (P, E), checked once
                resets[seg.lo] = const.resets[seg.lo]
                continue
            P_x, P_d = seg.node.reset.jacobians(xs[seg.lo], d[seg.columns])
            if not all_finite(P_x, P_d):
                raise NonFinite(f"the Jacobians of the reset ({type(seg.node.reset).__name__}) at step {seg.lo} "
                                f"are NaN or Inf")
            resets[seg.lo] = (P_x, P_d)
        if const.hess is not None:  # (the kernel's fresh arrays and the constant stacks: contiguous already)
            return Derivatives(f_x, f_u, l_x, l_u, l_xx, l_uu, l_ux, V_x, V_xx, resets)
        return Derivatives(f_x, f_u, c(l_x), c(l_u), c(l_xx), c(l_uu), c(l_ux), V_x, V_xx, resets)

    def _cost_gradients(self, xs, us, lo: int) -> tuple[np.ndarray, np.ndarray, bool]:
        """(l_x, l_u) stacked over nodes, zero before ``lo`` and at reset nodes, and whether they are finite: where
        every stage cost declares its quadratic, 2(x − x_ref)'Q and 2(u − u_ref)'R segment by segment
        (QuadraticRunningCost's own expressions) in one compiled call (:func:`rh_ddp.kernels.quadratic_gradients`);
        otherwise zeros, which :meth:`along` fills from each cost's derivatives."""
        p = self.problem
        l_x, l_u = np.empty((p.horizon, p.ndx)), np.empty((p.horizon, p.nu))
        gradients = self._constants.gradients
        if gradients is None:
            l_x[:], l_u[:] = 0.0, 0.0
            return l_x, l_u, True
        c, k = np.ascontiguousarray, _kernels()
        finite = k.quadratic_gradients(c(xs, dtype=float), c(us, dtype=float), *gradients, int(lo), l_x, l_u,
                                       *self._dims)
        return l_x, l_u, finite


def all_finite(*arrays) -> bool:
    """Whether every entry of every array is finite."""
    for a in arrays:
        if not np.isfinite(a).all():
            return False
    return True
