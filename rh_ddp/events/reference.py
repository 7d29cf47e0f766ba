r"""The event-triggered robust optimum of a touchdown problem by an independent method: the epigraph NLP over the
shared flight controls, each scenario's stance controls eliminated by its own exact minimisation, solved by
SciPy's SLSQP (docs/design-terrain.md, "The reference problem", eqs. (T9)–(T10)). No Riccati recursion, no DDP.

For grounds h_1 … h_S the non-anticipative policy is one flight sequence u_0 … u_{N⁻−1}, shared by every scenario
until its own touchdown period (that period included: the touchdown is detected at its end), then one stance
sequence w^s per scenario, from its touchdown on (the robot knows its ground once it touches it):

.. math::  V_h(u) = \min_w J_h(u, w), \qquad \min_{t,\,u}\; t \quad\text{s.t.}\quad V_{h_s}(u) \le t,
           \quad s = 1 \dots S                                                                       \quad (T9)

J_h is the event-triggered cost (T7). The inner minimum is taken by Newton's method on w with the exact gradient
of eq. (T8) and a Hessian formed once by central differences of that gradient (exact when the stance cost is
quadratic in w, as for the hopper, whose stance dynamics are linear; otherwise a chord method, checked to converge).
By the envelope theorem ∂V_h/∂u = ∂J_h/∂u at the inner minimiser, the constraint gradient SLSQP gets. Feedback
gains do not change the optimum on the finite set (each scenario is deterministic), so open loop is no loss here.

**Control bounds.** Where the problem has a box u_lo ≤ u ≤ u_hi (:class:`~rh_ddp.events.problem.TouchdownProblem`'s
``control_bounds``), the flight controls are SLSQP's bounded variables and each inner minimum is over the box:
each Newton step is the box-constrained QP of the formed Hessian, solved by SciPy's bounded-variable least squares
(``lsq_linear``, BVLS, on its Cholesky factor), until the projected gradient vanishes. The envelope theorem still
gives ∂V_h/∂u = ∂J_h/∂u (the box on w does not depend on u).

**The interval, not the finite set.** With the flight sequence fixed, a ground h anywhere in [h_lo, h_hi] lands
where its guard fires and then follows its own best stance sequence, with value V_h(u) (:func:`interval_values`):

.. math::  \max_{h \in [h_{lo}, h_{hi}]} V_h(u^\star) = t^\star                                      \quad (T10)

checked on a dense grid makes the finite set's optimum the interval's too, on that grid: no policy does better on
the interval than on its subset, and this one does no worse.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear, minimize

from .policy import EventPolicy, FeedbackLaw
from .problem import TouchdownProblem
from .rollout import rollout_gradient


@dataclass
class ReferenceSolution:
    """The solution of (T9): the shared flight controls, each ground's stance controls, costs and touchdown
    periods, and SLSQP's own report (``success``, ``message``, ``iterations``)."""

    grounds: np.ndarray
    flight_us: np.ndarray          # (N⁻, nu)
    stance_us: np.ndarray          # (S, N⁺, nu)
    costs: np.ndarray              # (S,)
    touchdown_indices: list
    success: bool
    message: str
    iterations: int

    @property
    def worst_cost(self) -> float:
        return float(self.costs.max())


def open_loop_policy(problem: TouchdownProblem, flight_us, stance_us) -> EventPolicy:
    """Flight and stance control sequences as an event-triggered policy without feedback."""
    nx = problem.nx
    return EventPolicy(FeedbackLaw.open_loop(flight_us, nx), FeedbackLaw.open_loop(stance_us, nx))


class StanceOptimum:
    """V_h(u) = min_w J_h(u, w) and its minimiser, by Newton's method on w (the Hessian formed once, by central
    differences of the exact gradient, at the first call)."""

    def __init__(self, problem: TouchdownProblem, tol: float = 1e-11, max_iter: int = 30):
        self.problem, self.tol, self.max_iter = problem, tol, max_iter
        self.hessian = None

    def _gradient(self, flight_us, w, ground):
        roll, grad = rollout_gradient(self.problem, open_loop_policy(self.problem, flight_us, w), ground)
        return roll, grad

    def _form_hessian(self, flight_us, w, ground):
        """The Hessian in w by central differences of the gradient, on the problem without its box (a difference
        across a bound would see the projection, not the cost's curvature)."""
        n, step = w.size, 1e-3
        H = np.empty((n, n))
        free = self.problem.with_control_bounds(None)
        for i in range(n):
            e = np.zeros(n)
            e[i] = step
            g_plus = rollout_gradient(free, open_loop_policy(free, flight_us, w + e.reshape(w.shape)),
                                      ground)[1].post_us.ravel()
            g_minus = rollout_gradient(free, open_loop_policy(free, flight_us, w - e.reshape(w.shape)),
                                       ground)[1].post_us.ravel()
            H[i] = (g_plus - g_minus) / (2 * step)
        return 0.5 * (H + H.T)

    def solve(self, flight_us, ground: float, w0=None):
        """(V_h(u), the minimising stance controls, ∂V_h/∂u, the touchdown period)."""
        p = self.problem
        w = np.zeros((p.post_steps, p.nu)) if w0 is None else np.array(w0, dtype=float)
        lower, upper = np.broadcast_to(p.u_lower, w.shape).ravel(), np.broadcast_to(p.u_upper, w.shape).ravel()
        w = np.clip(w, lower.reshape(w.shape), upper.reshape(w.shape))
        if self.hessian is None:
            self.hessian = self._form_hessian(flight_us, w, ground)
        for _ in range(self.max_iter):
            roll, grad = self._gradient(flight_us, w, ground)
            g = grad.post_us.ravel()
            if np.abs(_projected(g, w.ravel(), lower, upper)).max() <= self.tol * (1.0 + abs(roll.cost)):
                return roll.cost, w, grad.pre_us, roll.touchdown_index
            if p.bounded:
                w = w + _box_newton_step(self.hessian, g, lower - w.ravel(), upper - w.ravel()).reshape(w.shape)
                w = np.clip(w, lower.reshape(w.shape), upper.reshape(w.shape))
            else:
                w = w - np.linalg.solve(self.hessian, g).reshape(w.shape)
        raise RuntimeError(f"the stance controls at ground {ground:g} did not converge in {self.max_iter} Newton "
                           f"steps (gradient {np.abs(g).max():.3g}).")


def _projected(g, w, lower, upper) -> np.ndarray:
    """The gradient with the components at a bound that point out of the box set to zero (zero at a minimiser)."""
    return np.where(((w <= lower) & (g > 0)) | ((w >= upper) & (g < 0)), 0.0, g)


def _box_newton_step(H, g, lower, upper) -> np.ndarray:
    """argmin ½dᵀHd + gᵀd over lower ≤ d ≤ upper, as the least squares ½‖Lᵀd + L⁻¹g‖² (H = LLᵀ) by BVLS."""
    L = np.linalg.cholesky(H)
    return lsq_linear(L.T, -np.linalg.solve(L, g), bounds=(lower, upper), method="bvls", tol=1e-15).x


def epigraph_reference(problem: TouchdownProblem, grounds, flight_us=None, tol: float = 1e-14,
                       max_iter: int = 300) -> ReferenceSolution:
    """Eq. (T9) by SLSQP from the flight controls ``flight_us`` (default zero)."""
    grounds = np.asarray(grounds, dtype=float)
    S, N, nu = len(grounds), problem.pre_steps, problem.nu
    u0 = np.zeros((N, nu)) if flight_us is None else np.asarray(flight_us, dtype=float)
    u0 = np.clip(u0, problem.u_lower, problem.u_upper)
    inner = StanceOptimum(problem)
    cache: dict = {}
    stance = [None] * S

    def scenario(z, s):
        key = (z.tobytes(), s)
        if key not in cache:
            try:
                cache[key] = inner.solve(z[:-1].reshape(N, nu), grounds[s], stance[s])
                stance[s] = cache[key][1]
            except ValueError:  # no touchdown within the flight periods: far worse than the start, SLSQP backtracks
                cache[key] = (unreachable, None, np.zeros((N, nu)), None)
        return cache[key]

    def constraint_jac(z, s):
        jac = np.zeros_like(z)
        jac[:-1] = -scenario(z, s)[2].ravel()
        jac[-1] = 1.0
        return jac

    z0 = np.concatenate([u0.ravel(), [0.0]])
    costs0 = [scenario(z0, s)[0] for s in range(S)]
    unreachable = 1e3 * (1.0 + max(costs0))
    z0[-1] = max(costs0)
    cons = [{"type": "ineq", "fun": lambda z, s=s: z[-1] - scenario(z, s)[0], "jac": constraint_jac, "args": (s,)}
            for s in range(S)]
    cons = [{"type": "ineq", "fun": (lambda z, s=s: z[-1] - scenario(z, s)[0]),
             "jac": (lambda z, s=s: constraint_jac(z, s))} for s in range(S)]
    objective_grad = np.zeros_like(z0)
    objective_grad[-1] = 1.0
    bounds = None
    if problem.bounded:
        box = [(None if not np.isfinite(lo) else lo, None if not np.isfinite(hi) else hi)
               for lo, hi in zip(problem.u_lower, problem.u_upper)]
        bounds = box * N + [(None, None)]
    out = minimize(lambda z: z[-1], z0, jac=lambda z: objective_grad, constraints=cons, method="SLSQP",
                   bounds=bounds, options={"ftol": tol, "maxiter": max_iter})
    u = out.x[:-1].reshape(N, nu)
    solved = [inner.solve(u, h, stance[s]) for s, h in enumerate(grounds)]
    return ReferenceSolution(grounds, u, np.array([r[1] for r in solved]), np.array([r[0] for r in solved]),
                             [r[3] for r in solved], bool(out.success), str(out.message), int(out.nit))


def interval_values(problem: TouchdownProblem, flight_us, grounds) -> tuple[np.ndarray, list]:
    """V_h(u) of eq. (T10) over the grounds given (each from its neighbour's stance controls), and their touchdown
    periods."""
    inner = StanceOptimum(problem)
    values, periods, w = [], [], None
    for h in grounds:
        v, w, _, k = inner.solve(flight_us, h, w)
        values.append(v)
        periods.append(k)
    return np.array(values), periods
