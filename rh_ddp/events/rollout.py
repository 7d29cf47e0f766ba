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

and ∂J/∂x0 = λ_0. Flight controls after k_td do not act (zero gradient). Where the problem has control bounds, every
control is projected onto its box before it acts (:meth:`~rh_ddp.events.problem.TouchdownProblem.clamp`); a
component the projection moves (the law's value strictly outside the box) does not depend on the law's parameters
or on the state, so its part of g_u is dropped from (T8): g_u ← g_u ⊙ free. The gradient is that of a fixed touchdown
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
    # the components the box (or ``u_limit``) moved: the law's value was strictly outside it (same shapes as us_*)
    clamped_pre: np.ndarray | None = None
    clamped_post: np.ndarray | None = None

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
    from x0 (default the problem's) onto a ground at height ``ground``, every control projected onto the problem's
    box (:meth:`~rh_ddp.events.problem.TouchdownProblem.clamp`). ``u_limit`` (nu,): each control also clipped to
    [−u_limit, u_limit] before it acts, as actuators saturate (an execution check of a plan made without that
    bound: :func:`rollout_gradient` and the solver use the problem's box alone)."""
    x = problem.x0.copy() if x0 is None else np.array(x0, dtype=float)
    clip = _clipper(problem, u_limit)
    if problem.lands(x, ground):
        raise ValueError(f"the start is on or below the ground at height {ground:g}: nothing to land.")
    pre: FeedbackLaw = policy.pre
    xs, us, moved = [x], [], []
    for k in range(min(pre.steps, problem.pre_steps)):
        u, m = clip(pre.control(k, x))
        us.append(u)
        moved.append(m)
        x_flight = problem.flight_step(x, u)
        if problem.lands(x_flight, ground):
            return _landed(problem, policy, ground, xs, us, moved, problem.touchdown(x, u, ground), clip)
        x = x_flight
        xs.append(x)
    nx, nu = problem.nx, problem.nu
    return EventRollout(float(ground), np.array(xs[:-1]), np.array(us).reshape(-1, nu), None, None,
                        np.empty((0, nx)), np.empty((0, nu)), math.inf, np.array(moved, dtype=bool).reshape(-1, nu),
                        np.empty((0, nu), dtype=bool))


def continued_rollout(problem: TouchdownProblem, policy, ground: float, period: int, tau0: float) -> EventRollout:
    """The rollout of :func:`event_rollout` with its touchdown held in the flight period ``period``, at the root of
    the guard continued from ``tau0`` (:meth:`~rh_ddp.events.problem.TouchdownProblem.continued_touchdown`): one
    smooth piece of the cost (T7) continued past a period boundary (eq. (T17) of :mod:`rh_ddp.solvers.event_tree`).
    The flight periods before ``period`` are flown whether or not they reach the ground (from τ0 = 0 the foot is
    below it at the period's start by what the continued fraction τ < 0 undoes). The control projections are the
    problem's box, as in the solver's rollouts."""
    period = int(period)
    if not 0 <= period < min(policy.pre.steps, problem.pre_steps):
        raise ValueError(f"the touchdown period {period} is not a flight period of the policy (0 … "
                         f"{min(policy.pre.steps, problem.pre_steps) - 1}).")
    clip = _clipper(problem, None)
    x, xs, us, moved = problem.x0.copy(), [problem.x0.copy()], [], []
    for k in range(period + 1):
        u, m = clip(policy.pre.control(k, x))
        us.append(u)
        moved.append(m)
        if k < period:
            x = problem.flight_step(x, u)
            xs.append(x)
    return _landed(problem, policy, ground, xs, us, moved, problem.continued_touchdown(x, u, ground, tau0), clip)


def _landed(problem: TouchdownProblem, policy, ground: float, xs: list, us: list, moved: list, step, clip):
    """The rollout from its touchdown period on: the flight states and controls up to it (the last of each the
    touchdown period's), the stance law of the ground measured at the contact from x⁺, and the cost (T7)."""
    post = policy.post_law(problem.foot.value(step.x_minus))
    ys, ws, moved_post, cost = _stance_rollout(problem, post, step.x_plus, clip)
    cost += sum(problem.running_cost(False, xk, uk) for xk, uk in zip(xs[:-1], us[:-1]))
    cost += problem.touchdown_cost(xs[-1], us[-1], step)
    return EventRollout(float(ground), np.array(xs), np.array(us), len(xs) - 1, step, ys, ws, cost, np.array(moved),
                        moved_post)


def _clipper(problem: TouchdownProblem, u_limit):
    """u ↦ (u projected onto the problem's box and, with a limit, clipped to [−u_limit, u_limit]; which components
    moved)."""
    if u_limit is None:
        return lambda u: (problem.clamp(u), problem.clamped_rows(u))
    limit = np.asarray(u_limit, dtype=float)
    if np.any(~(limit > 0)):
        raise ValueError(f"the control limit must be positive, got {limit.tolist()}.")
    return lambda u: (np.clip(problem.clamp(u), -limit, limit), problem.clamped_rows(u) | (np.abs(u) > limit))


def _stance_rollout(problem: TouchdownProblem, post: FeedbackLaw, y0, clip):
    y, ys, ws, moved, cost = y0, [y0], [], [], 0.0
    for j in range(problem.post_steps):
        w, m = clip(post.control(j, y))
        cost += problem.running_cost(True, y, w)
        y = problem.stance_step(y, w)
        ys.append(y)
        ws.append(w)
        moved.append(m)
    return np.array(ys), np.array(ws), np.array(moved, dtype=bool).reshape(-1, problem.nu), cost + problem.terminal(y)


def rollout_gradient(problem: TouchdownProblem, policy: EventPolicy, ground: float,
                     x0=None) -> tuple[EventRollout, PolicyGradient]:
    """The rollout and the exact gradient (T8) of its cost (T7) in the policy's parameters and x0."""
    roll = event_rollout(problem, policy, ground, x0)
    if roll.touchdown_index is None:
        raise ValueError(f"the foot does not reach the ground at height {ground:g} within {problem.pre_steps} "
                         f"flight periods: the cost is infinite and has no gradient.")
    return roll, policy_gradient(problem, policy, roll)


def policy_gradient(problem: TouchdownProblem, policy: EventPolicy, roll: EventRollout) -> PolicyGradient:
    """The gradient (T8) of ``roll``'s cost in the policy's parameters and x0: ``roll`` is ``policy``'s rollout,
    by :func:`event_rollout` or, for a piece of the cost held in one touchdown period, :func:`continued_rollout`."""
    pre, post = policy.pre, policy.post
    grad = PolicyGradient(np.zeros_like(pre.us), np.zeros_like(pre.Ks), np.zeros_like(pre.xs),
                          np.zeros_like(post.us), np.zeros_like(post.Ks), np.zeros_like(post.xs), None)
    lam, _ = problem.terminal_derivatives(roll.xs_post[-1])
    for j in reversed(range(problem.post_steps)):
        y, w = roll.xs_post[j], roll.us_post[j]
        A, B = problem.stance_jacobians(y, w)
        lam = _adjoint_node(problem.running_derivatives(True, y, w), A, B, lam, post, j, y,
                            (grad.post_us, grad.post_Ks, grad.post_xs), roll.clamped_post[j])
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
        lam = _adjoint_node(cost, A, B, lam, pre, k, x, (grad.pre_us, grad.pre_Ks, grad.pre_xs),
                            roll.clamped_pre[k])
    grad.x0 = lam
    return grad


def _adjoint_node(cost, A, B, lam_next, law: FeedbackLaw, k: int, x, out, clamped) -> np.ndarray:
    """Eq. (T8) at one node: writes ∂J/∂(ū_k, K_k, x̄_k) into ``out`` and returns λ_k (``clamped``: the components
    the box moved, which the law does not reach)."""
    d_us, d_Ks, d_xs = out
    g_u = np.where(clamped, 0.0, cost.l_u + B.T @ lam_next)
    d_us[k] = g_u
    d_Ks[k] = np.outer(g_u, x - law.xs[k])
    d_xs[k] = -law.Ks[k].T @ g_u
    return cost.l_x + A.T @ lam_next + law.Ks[k].T @ g_u


def perturbation_growth(problem: TouchdownProblem, policy, ground: float, size: float | None = None,
                        directions: int | None = None, seed: int | None = None) -> dict:
    """:func:`rh_ddp.rollout.perturbation_growth` for an event-triggered policy on the ground at ``ground``: x0 + δ
    for seeded random directions δ of norm ``size`` (the problem's own coordinates: for a legged landing its
    Euclidean chart of the base, :class:`~rh_ddp.events.multibody.EulerBaseChart`), each rolled out event-triggered
    like x0, and the largest ratio ‖x'⁻ − x⁻‖ / ‖δ‖ of the pre-impact states (``at_first_touchdown``: each rollout
    at its own contact) and of the final states (``at_end``), with ``size`` and ``directions``; the defaults and the
    seed are that function's. +inf where a perturbed rollout never touches down, diverges, or touches down in
    another period than x0's (its states then differ by a period's motion, not by the error's growth); both None
    where x0's own rollout never touches down."""
    from ..rollout import PERTURBATION_DIRECTIONS, PERTURBATION_SEED, PERTURBATION_SIZE

    size = PERTURBATION_SIZE if size is None else float(size)
    directions = PERTURBATION_DIRECTIONS if directions is None else int(directions)
    rng = np.random.default_rng(PERTURBATION_SEED if seed is None else seed)
    out = {"size": size, "directions": directions, "at_first_touchdown": None, "at_end": None}
    nominal = event_rollout(problem, policy, ground)
    if nominal.touchdown_index is None:
        return out
    worst = np.zeros(2)
    for _ in range(directions):
        delta = rng.standard_normal(problem.nx)
        delta *= size / np.linalg.norm(delta)
        roll = event_rollout(problem, policy, ground, x0=problem.x0 + delta)
        if roll.touchdown_index != nominal.touchdown_index:
            worst[:] = np.inf
            continue
        with np.errstate(all="ignore"):
            grown = np.array([np.linalg.norm(roll.touchdown.x_minus - nominal.touchdown.x_minus),
                              np.linalg.norm(roll.xs_post[-1] - nominal.xs_post[-1])]) / size
        worst = np.maximum(worst, np.where(np.isfinite(grown), grown, np.inf))
    out.update(at_first_touchdown=float(worst[0]), at_end=float(worst[1]))
    return out
