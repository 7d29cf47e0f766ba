"""The contact-force limits held in the running costs: an exterior penalty (:class:`ContactForcePenalty`, RH-DDP's)
or a relaxed log barrier (:class:`ContactForceBarrier`, HS-DDP's), and the problem with them on every stage with
contacts (:func:`with_contact_force_limits`)."""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np

from ..costs import PenalisedCost, RunningCost, stacked_rows
from ..errors import ShapeError
from ..problem import HybridProblem, StageNode
from .contacts import ContactForceLimits, contact_cone_rows
from .model import robot_weight

if TYPE_CHECKING:
    from .dynamics import ContactDynamics


#: The weight W of :class:`ContactForcePenalty`: a violation of 1 % of the robot's weight at one node costs W·1e-4.
#: (1e3 let the Solo12 landing's RH-DDP plan slip at a
#: vertex, 1.19 times its friction cone, for the same worst cost: an exterior penalty holds a limit only as well as
#: its weight outprices what breaking it buys.)
CONTACT_FORCE_WEIGHT = 1e4
#: ε of :class:`ContactForcePenalty`: the penalty holds the friction pyramid of (1 − ε) μ, so that the plan ends
#: inside the cone of μ itself (an exterior penalty's minimum lies a little outside the limit it prices).
CONTACT_FORCE_MARGIN = 0.02
#: The same for the normal force: the penalty holds f_n ≥ f_min + this fraction of the robot's weight, so that a
#: foot the plan unloads (one that would rather lift off) ends at or above f_min, not a residual below it.
CONTACT_NORMAL_MARGIN = 0.01
#: How far below zero a scaled margin is priced quadratically; beyond it the price grows linearly.
PENALTY_QUADRATIC_RANGE = 1.0


class ContactForcePenalty(PenalisedCost):
    r"""A running cost plus the contact-force limits of one mode, held by an exterior quadratic penalty:

    .. math::  l(x, u) = l_0(x, u) + \sum_i \phi(z_i), \quad \phi(z) = W \min(0, z)^2

    on the scaled margins z = g / s of each contact's rows g = C f + c (:func:`contact_cone_rows` of the friction
    coefficient (1 − ε) μ, ε :data:`CONTACT_FORCE_MARGIN`, the least normal force f_min + η s, η
    :data:`CONTACT_NORMAL_MARGIN`, and the pyramid's apex raised to η s), f the mode's contact forces at (x, u), s
    the robot's weight (N), and φ linear beyond z = −:data:`PENALTY_QUADRATIC_RANGE`. The margins put the penalty's
    minimum, which lies a little outside the limits it prices, inside the limits themselves: without η, a foot the
    plan unloads (one that would rather lift off) ends a residual below f_min, and its friction use, a ratio of two
    forces near zero, anywhere; with η but the apex at zero, such a foot, unloaded to η s, may still spend more than
    its cone a little beyond the penalty's pyramid (ε μ η s is a small fraction of a small force), and its friction
    use comes out above 1. With the apex at η s, the pyramid the penalty holds lies μ η s / √2 inside the cone
    everywhere, at the feet with the least force too.
    W (:data:`CONTACT_FORCE_WEIGHT`) means the same on any robot. The penalty is zero wherever the limits hold
    (with their margins), so a plan that meets them reports eq. (2)'s cost. In every solve it is part of each
    rollout's running cost, so the robust plans hold it under every disturbance vertex (the worst case of a leaf
    that pulls on the ground includes its penalty). Gauss–Newton derivatives, from the forces' derivatives
    (:meth:`ContactDynamics.contact_force_derivatives`): l_x += G_xᵀ φ'(z), l_xx += G_xᵀ diag(φ''(z)) G_x with
    G_x = C f_x / s (and the same for u)."""

    def __init__(self, base: RunningCost, mode: "ContactDynamics", limits: ContactForceLimits,
                 weight: float = CONTACT_FORCE_WEIGHT, margin: float = CONTACT_FORCE_MARGIN,
                 normal_margin: float = CONTACT_NORMAL_MARGIN):
        super().__init__(base)
        if not 0.0 <= margin < 1.0:
            raise ShapeError(f"the contact-force penalty's margin must be in [0, 1), got {margin}.")
        if not 0.0 <= normal_margin < 1.0:
            raise ShapeError(f"the contact-force penalty's normal margin must be in [0, 1), got {normal_margin}.")
        self.mode, self.limits, self.margin = mode, limits, float(margin)
        self.scale = robot_weight(mode.model)
        self.normal_margin = float(normal_margin)
        held = dataclasses.replace(limits, friction=(1.0 - self.margin) * limits.friction,
                                   min_normal_force=limits.min_normal_force + self.normal_margin * self.scale)
        C, c = contact_cone_rows(mode.contact_type, held, apex=self.normal_margin * self.scale)
        n = len(mode.contact_frames)
        self.C, self.c = np.kron(np.eye(n), C), np.tile(c, n)
        self.weight = float(weight)

    def row_cost(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(φ(z), φ'(z), φ''(z)) per row of the scaled margins z: W z² below zero, and linear in z beyond
        −:data:`PENALTY_QUADRATIC_RANGE` (a Huber penalty), so that a warm start that breaks a limit by many times
        the robot's weight meets a slope, not a wall."""
        w, h = self.weight, PENALTY_QUADRATIC_RANGE
        violation = np.minimum(z, 0.0)
        far = violation < -h
        phi = np.where(far, w * (2.0 * h * -violation - h * h), w * violation ** 2)
        return phi, np.where(far, -2.0 * w * h, 2.0 * w * violation), 2.0 * w * ((z < 0.0) & ~far)

    def margins(self, x, u) -> np.ndarray:
        """g(f(x, u)) (rows,) in newtons: positive where a limit holds with room, negative where it is violated."""
        return self.C @ self._forces(x, u) + self.c

    def scaled_margins(self, x, u) -> np.ndarray:
        """z = g / s (rows,) at (x, u), the margins the penalty prices."""
        return self.margins(x, u) / self.scale

    def _forces(self, x, u) -> np.ndarray:
        return self.mode.cone_axes_forces(x, u)

    def value(self, x, u):
        value = np.asarray(self.base.value(x, u), dtype=float)
        shape, X, U = stacked_rows(x, u)
        with np.errstate(all="ignore"):
            z = (self.mode.contact_forces_along(X, U) @ self.C.T + self.c) / self.scale  # every row at once
            penalty = np.sum(self.row_cost(z)[0], axis=1)
        return value + penalty.reshape(shape)

    def derivatives(self, xs, us):
        l_x, l_u, l_xx, l_uu, l_ux = (np.array(a, dtype=float) for a in self.base.derivatives(xs, us))
        with np.errstate(all="ignore"):  # every node's forces in one call: the derivatives only where a row acts
            acting = np.any(self.row_cost((self.mode.contact_forces_along(xs, us) @ self.C.T + self.c)
                                          / self.scale)[1] != 0.0, axis=1)
        for k in np.flatnonzero(acting):
            x, u = xs[k], us[k]
            f, f_x, f_u = self.mode.contact_force_derivatives(x, u)
            _, d1, d2 = self.row_cost((self.C @ f.ravel() + self.c) / self.scale)
            rows = d1 != 0.0  # the penalty's zero rows add nothing (most rows of a plan that holds its limits)
            if not rows.any():
                continue
            G_x, G_u = self.C[rows] @ f_x / self.scale, self.C[rows] @ f_u / self.scale
            d1, d2 = d1[rows], d2[rows]
            l_x[k] += G_x.T @ d1
            l_u[k] += G_u.T @ d1
            l_xx[k] += G_x.T @ (d2[:, None] * G_x)
            l_uu[k] += G_u.T @ (d2[:, None] * G_u)
            l_ux[k] += G_u.T @ (d2[:, None] * G_x)
        return l_x, l_u, l_xx, l_uu, l_ux


#: The weight W and the relaxation δ of :class:`ContactForceBarrier`, in the scaled margins z = g / s (s the
#: robot's weight), so that they mean the same on any robot.
CONTACT_FORCE_BARRIER_WEIGHT = 1e-3
CONTACT_FORCE_BARRIER_RELAXATION = 1e-2


class ContactForceBarrier(ContactForcePenalty):
    r"""The contact-force limits of one mode held by a relaxed logarithmic barrier (Hauser & Saccon 2006; the
    inequality constraints of HS-DDP [17]) instead of :class:`ContactForcePenalty`'s exterior penalty:

    .. math::  \phi(z) = W \begin{cases} -\ln z & z > \delta \\
               \tfrac12 \big[ ((z - 2\delta)/\delta)^2 - 1 \big] - \ln \delta & z \le \delta \end{cases}

    C² at z = δ (value, slope −1/δ and curvature 1/δ² agree), convex, defined for any z, so a rollout that violates
    a limit still has a finite cost and a descent direction back; zero at z = 1 (a margin of the robot's weight).
    Unlike the penalty it is active where the limits hold: it keeps the plan's forces off the cone's faces, and its
    curvature enters the feedback gains, so that the gains trade a little tracking for friction when the state is
    off the plan. That is what a plan of the nominal rollout alone (HS-DDP) needs for its limits to survive a
    disturbance; RH-DDP, which plans the rollout of every vertex, holds them with the penalty."""

    def __init__(self, base: RunningCost, mode: "ContactDynamics", limits: ContactForceLimits,
                 weight: float = CONTACT_FORCE_BARRIER_WEIGHT, relaxation: float = CONTACT_FORCE_BARRIER_RELAXATION):
        super().__init__(base, mode, limits, weight, margin=0.0, normal_margin=0.0)  # (it holds them from inside)
        if not 0.0 < relaxation < 1.0:
            raise ShapeError(f"the barrier's relaxation must be in (0, 1), got {relaxation}.")
        self.relaxation = float(relaxation)

    def scaled_weight(self, factor: float) -> float:
        """The barrier's own weight: it holds the limits from inside, and a heavier barrier would only push the
        plan further off them."""
        return self.weight

    def row_cost(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        delta, w = self.relaxation, self.weight
        inside = z > delta
        zi = np.where(inside, z, 1.0)  # (the logarithm's branch evaluated only where it is taken)
        s = (z - 2.0 * delta) / delta
        phi = np.where(inside, -np.log(zi), 0.5 * (s * s - 1.0) - math.log(delta))
        d1 = np.where(inside, -1.0 / zi, s / delta)
        d2 = np.where(inside, 1.0 / (zi * zi), 1.0 / delta ** 2)
        return w * phi, w * d1, w * d2


def with_contact_force_limits(problem: HybridProblem, limits: ContactForceLimits | None,
                              weight: float | None = None, barrier: bool = False) -> HybridProblem:
    """The same problem with each stage node whose dynamics have contacts holding their forces' ``limits``: its
    running cost wrapped in a :class:`ContactForcePenalty`, or with ``barrier`` a :class:`ContactForceBarrier`
    (``weight``: their W, by default :data:`CONTACT_FORCE_WEIGHT` or :data:`CONTACT_FORCE_BARRIER_WEIGHT`); None:
    the problem as it is."""
    if limits is None:
        return problem
    wrap = ContactForceBarrier if barrier else ContactForcePenalty
    if weight is None:
        weight = CONTACT_FORCE_BARRIER_WEIGHT if barrier else CONTACT_FORCE_WEIGHT
    return problem.with_stage_nodes(
        lambda node: StageNode(node.dynamics, wrap(node.cost, node.dynamics, limits, weight), node.control_bounds)
        if getattr(node.dynamics, "contact_frames", ()) else None)
