r"""The event-triggered closed-loop rollout of one scenario (one ground height) and the exact gradient of its cost
with respect to the policy's parameters and x0, through the touchdown (docs/design-terrain.md, eqs. (T7)–(T8)).

The flight law runs from x0 until a flight period reaches the ground, early or late relative to any plan; that
period k_td is the touchdown period, cut at the contact (:meth:`rh_ddp.events.problem.TouchdownProblem.touchdown`:
the fraction τ, the reset); the stance law then runs from the post-impact state y_0 = x⁺ for ``post_steps`` periods
that start at the contact. The cost

.. math::  J = \sum_{k=0}^{k_{td}-1} l^F(x_k, u_k) + \tau\, l^F(x_{k_{td}}, u_{k_{td}})
           + \sum_{j=0}^{N^+-1} l^S(y_j, w_j) + l_T(y_{N^+})                                          \quad (T7)

(x flight states, y stance states; the touchdown period costed for the fraction τ of it spent in flight, plus the
problem's contact cost c(x⁻) if it has one: :meth:`~rh_ddp.events.problem.TouchdownProblem.touchdown_cost`). Its
gradient is the adjoint recursion along the executed nodes, with the touchdown period's Jacobians (A⁺, B⁺) of eq.
(T5a) and its cost's τ l_x + l τ_x, τ l_u + l τ_u: with λ the gradient of the cost-to-go in the state and
g_u = l_u + Bᵀλ' at a node of the law u = ū + K(x − x̄),

.. math::  \partial_{\bar u} J = g_u, \quad \partial_K J = g_u (x - \bar x)^\top, \quad
           \partial_{\bar x} J = -K^\top g_u, \quad \lambda = l_x + A^\top \lambda' + K^\top g_u          \quad (T8)

and ∂J/∂x0 = λ_0. Flight controls after k_td do not act (zero gradient). The gradient is that of a fixed touchdown
period: it is exact wherever τ moves inside the period. Where the touchdown moves to another period the cost is
continuous (τ → 1 in one period and τ → 0 in the next reach the same x⁻ at the same cost) but has a kink: the flight
control acting on the last part of the fall changes, and the one-sided derivatives differ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .policy import EventPolicy, FeedbackLaw
from .problem import TouchdownProblem
from .touchdown import TouchdownStep


@dataclass
class EventRollout:
    """One scenario's event-triggered rollout. ``touchdown_index`` is None (and ``cost`` +inf) when the foot does
    not reach the ground within the flight law's periods."""

    ground: float
    xs_pre: np.ndarray        # (k_td + 1, nx): x_0 … x_{k_td}
    us_pre: np.ndarray        # (k_td + 1, nu)
    touchdown_index: int | None
    touchdown: TouchdownStep | None
    xs_post: np.ndarray       # (N⁺ + 1, nx): y_0 = x⁺ … y_{N⁺}
    us_post: np.ndarray       # (N⁺, nu)
    cost: float

    @property
    def touchdown_time(self) -> float | None:
        """(k_td + τ) in periods, None without a touchdown."""
        return None if self.touchdown_index is None else self.touchdown_index + self.touchdown.tau


@dataclass
class PolicyGradient:
    """∂J of eq. (T8) for every parameter of an :class:`EventPolicy` and x0."""

    pre_us: np.ndarray
    pre_Ks: np.ndarray
    pre_xs: np.ndarray
    post_us: np.ndarray
    post_Ks: np.ndarray
    post_xs: np.ndarray
    x0: np.ndarray


def event_rollout(problem: TouchdownProblem, policy, ground: float, x0=None, u_limit=None) -> EventRollout:
    """Roll ``policy`` (an :class:`EventPolicy`, or any object with ``pre`` and ``post_law(measured ground)``) out
    from x0 (default the problem's) onto a ground at height ``ground``. ``u_limit`` (nu,): each control clipped to
    [−u_limit, u_limit] before it acts, as actuators saturate (an execution check: :func:`rollout_gradient` and the
    solver use the unclipped rollout)."""
    x = problem.x0.copy() if x0 is None else np.array(x0, dtype=float)
    clip = _clipper(u_limit)
    if problem.lands(x, ground):
        raise ValueError(f"the start is on or below the ground at height {ground:g}: nothing to land.")
    pre: FeedbackLaw = policy.pre
    xs, us = [x], []
    for k in range(min(pre.steps, problem.pre_steps)):
        u = clip(pre.control(k, x))
        us.append(u)
        x_flight = problem.flight_step(x, u)
        if problem.lands(x_flight, ground):
            step = problem.touchdown(x, u, ground)
            post = policy.post_law(problem.foot.value(step.x_minus))
            ys, ws, cost = _stance_rollout(problem, post, step.x_plus, clip)
            cost += sum(problem.running_cost(False, xk, uk) for xk, uk in zip(xs[:-1], us[:-1]))
            cost += problem.touchdown_cost(x, u, step)
            return EventRollout(float(ground), np.array(xs), np.array(us), k, step, ys, ws, cost)
        x = x_flight
        xs.append(x)
    nx, nu = problem.nx, problem.nu
    return EventRollout(float(ground), np.array(xs[:-1]), np.array(us).reshape(-1, nu), None, None,
                        np.empty((0, nx)), np.empty((0, nu)), math.inf)


def _clipper(u_limit):
    """u ↦ u clipped to [−u_limit, u_limit], or the identity without a limit."""
    if u_limit is None:
        return lambda u: u
    limit = np.asarray(u_limit, dtype=float)
    if np.any(~(limit > 0)):
        raise ValueError(f"the control limit must be positive, got {limit.tolist()}.")
    return lambda u: np.clip(u, -limit, limit)


def _stance_rollout(problem: TouchdownProblem, post: FeedbackLaw, y0, clip):
    y, ys, ws, cost = y0, [y0], [], 0.0
    for j in range(problem.post_steps):
        w = clip(post.control(j, y))
        cost += problem.running_cost(True, y, w)
        y = problem.stance_step(y, w)
        ys.append(y)
        ws.append(w)
    return np.array(ys), np.array(ws), cost + problem.terminal(y)


def rollout_gradient(problem: TouchdownProblem, policy: EventPolicy, ground: float,
                     x0=None) -> tuple[EventRollout, PolicyGradient]:
    """The rollout and the exact gradient (T8) of its cost (T7) in the policy's parameters and x0."""
    roll = event_rollout(problem, policy, ground, x0)
    if roll.touchdown_index is None:
        raise ValueError(f"the foot does not reach the ground at height {ground:g} within {problem.pre_steps} "
                         f"flight periods: the cost is infinite and has no gradient.")
    pre, post = policy.pre, policy.post
    grad = PolicyGradient(np.zeros_like(pre.us), np.zeros_like(pre.Ks), np.zeros_like(pre.xs),
                          np.zeros_like(post.us), np.zeros_like(post.Ks), np.zeros_like(post.xs), None)
    lam, _ = problem.terminal_derivatives(roll.xs_post[-1])
    for j in reversed(range(problem.post_steps)):
        y, w = roll.xs_post[j], roll.us_post[j]
        A, B = problem.stance_jacobians(y, w)
        lam = _adjoint_node(problem.running_derivatives(True, y, w), A, B, lam, post, j, y,
                            (grad.post_us, grad.post_Ks, grad.post_xs))
    k_td = roll.touchdown_index
    for k in reversed(range(k_td + 1)):
        x, u = roll.xs_pre[k], roll.us_pre[k]
        if k == k_td:
            step = roll.touchdown
            A, B = step.A_plus, step.B_plus
            cost = problem.touchdown_derivatives(x, u, step)
        else:
            cost = problem.running_derivatives(False, x, u)
            A, B = problem.flight_jacobians(x, u)
        lam = _adjoint_node(cost, A, B, lam, pre, k, x, (grad.pre_us, grad.pre_Ks, grad.pre_xs))
    grad.x0 = lam
    return roll, grad


def _adjoint_node(cost, A, B, lam_next, law: FeedbackLaw, k: int, x, out) -> np.ndarray:
    """Eq. (T8) at one node: writes ∂J/∂(ū_k, K_k, x̄_k) into ``out`` and returns λ_k."""
    d_us, d_Ks, d_xs = out
    g_u = cost.l_u + B.T @ lam_next
    d_us[k] = g_u
    d_Ks[k] = np.outer(g_u, x - law.xs[k])
    d_xs[k] = -law.Ks[k].T @ g_u
    return cost.l_x + A.T @ lam_next + law.Ks[k].T @ g_u
