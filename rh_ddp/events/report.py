"""The numbers of docs/design-terrain.md, printed: ``python -m rh_ddp.events.report``.

The hopper landing onto ground h ∈ [−2 cm, +2 cm] (:func:`rh_ddp.events.hopper.hopper_landing`): the touchdown
period's Jacobians against central differences, the discrete saltation matrix's distance to the classical one as
dt shrinks, the event-triggered gradient against central differences, the reference optimum by SLSQP
(:mod:`rh_ddp.events.reference`), the comb-tree solver's (:mod:`rh_ddp.solvers.event_tree`) agreement with it,
and the returned policy over a dense grid of grounds; then the same for a task whose worst case is balanced
between the two ends of the interval, and for the landing with the leg force bounded (eq. (T16)). Deterministic: the
same output every run, up to the timings.
"""

from __future__ import annotations

import time

import numpy as np

from ..costs import QuadraticTerminalCost
from ..numdiff import central_difference
from ..solvers.base import SolverOptions
from ..solvers.event_tree import EventTreeSolver
from .hopper import GRAVITY, hopper_landing
from .mode import semi_implicit_step
from .policy import EventPolicy, FeedbackLaw
from .reference import epigraph_reference, interval_values
from .rollout import event_rollout, rollout_gradient
from .touchdown import classical_saltation, contact_saltation

GROUNDS = np.linspace(-0.02, 0.02, 5)
DENSE = np.linspace(-0.02, 0.02, 81)


def _start_crossing_at(problem, ground, u, tau):
    """A pre-touchdown state of the hopper falling at 1.3 m/s whose period's touchdown comes at τ."""
    x = np.array([0.42, 0.1, -1.1, -1.3])
    for _ in range(50):
        x[1] -= problem.guard(ground).value(semi_implicit_step(problem.flight, x, u, tau * problem.dt))
    return x


def touchdown_jacobian_errors(problem) -> None:
    u = np.array([3.0])
    print("touchdown period, exact Jacobians against central differences (hopper, ground 0.02):")
    for tau in (1e-4, 0.37, 1 - 1e-4):
        x = _start_crossing_at(problem, 0.02, u, tau)
        step = problem.touchdown(x, u, 0.02)
        errs = [np.abs(step.A - central_difference(lambda z: problem.touchdown(z, u, 0.02).x_next, x, h=1e-8)).max(),
                np.abs(step.B - central_difference(lambda z: problem.touchdown(x, z, 0.02).x_next, u, h=1e-8)).max(),
                np.abs(step.A_plus - central_difference(lambda z: problem.touchdown(z, u, 0.02).x_plus, x, h=1e-8)).max()]
        print(f"  tau = {step.tau:.6f}: max |A - FD| {errs[0]:.1e}, |B - FD| {errs[1]:.1e}, |A+ - FD| {errs[2]:.1e}")


def saltation_limit() -> None:
    print("discrete saltation A(dt) against the classical saltation matrix (T6), A+(dt) against its limit (T6a), "
          "crossing at tau = 0.5:")
    for dt in (1e-2, 1e-3, 1e-4, 1e-5):
        problem = hopper_landing(dt=dt)
        u = np.array([3.0])
        x_star = _start_crossing_at(problem, 0.0, u, 0.0)
        xi = classical_saltation(problem.flight, problem.stance, problem.guard(0.0), problem.reset, x_star, u)
        xi_contact = contact_saltation(problem.flight, problem.guard(0.0), problem.reset, x_star, u)
        x = x_star.copy()
        for _ in range(30):
            x = x + (x_star - semi_implicit_step(problem.flight, x, u, 0.5 * dt))
        step = problem.touchdown(x, u, 0.0)
        print(f"  dt = {dt:g}: max |A - Xi| = {np.abs(step.A - xi).max():.3e}, "
              f"max |A+ - (T6a)| = {np.abs(step.A_plus - xi_contact).max():.3e}")


def rollout_gradient_error(problem) -> None:
    rng = np.random.default_rng(0)
    N, M = problem.pre_steps, problem.post_steps
    pre = FeedbackLaw(problem.x0 + 0.01 * rng.standard_normal((N, 4)), 0.3 * rng.standard_normal((N, 1)),
                      np.tile([[-20.0, 20.0, -1.0, 1.0]], (N, 1, 1)))
    post = FeedbackLaw(np.tile([0.25, 0, 0, 0], (M, 1)), np.full((M, 1), GRAVITY),
                       np.tile([[-300.0, 300.0, -30.0, 0.0]], (M, 1, 1)))
    policy = EventPolicy(pre, post)
    worst = 0.0
    for ground in (-0.02, 0.0, 0.013):
        roll, grad = rollout_gradient(problem, policy, ground)
        d = rng.standard_normal((N, 1))
        fd = (event_rollout(problem, EventPolicy(FeedbackLaw(pre.xs, pre.us + 1e-7 * d, pre.Ks), post), ground).cost
              - event_rollout(problem, EventPolicy(FeedbackLaw(pre.xs, pre.us - 1e-7 * d, pre.Ks), post),
                              ground).cost) / 2e-7
        worst = max(worst, abs(float(np.sum(grad.pre_us * d)) - fd) / abs(fd))
    print(f"event-triggered cost, gradient in the flight feed-forwards against central differences: max relative "
          f"error {worst:.1e} over grounds -0.02, 0, 0.013")


def solve_and_compare(problem, grounds, label: str) -> None:
    t0 = time.perf_counter()
    ref = epigraph_reference(problem, grounds)
    t1 = time.perf_counter()
    res = EventTreeSolver(problem, grounds, SolverOptions(max_iter=100, tol=1e-12)).solve()
    t2 = time.perf_counter()
    print(f"{label}: grounds {np.round(grounds, 4).tolist()}")
    print(f"  reference (SLSQP, {ref.iterations} iterations, success {ref.success}, {t1 - t0:.1f} s): worst "
          f"{ref.worst_cost:.10f}; costs {np.round(ref.costs, 8).tolist()}; touchdown periods "
          f"{ref.touchdown_indices}")
    print(f"  comb-tree solver ({res.status.value}, {res.iterations} iterations, {t2 - t1:.1f} s): worst "
          f"{res.worst_cost:.10f} at ground {res.worst_ground:g}; weights {np.round(res.weights, 4).tolist()}; "
          f"touchdown fractions {np.round(res.touchdown_fractions, 4).tolist()}")
    print(f"  relative difference in the worst case {abs(res.worst_cost - ref.worst_cost) / ref.worst_cost:.1e}, "
          f"largest over the grounds {np.max(np.abs(res.costs - ref.costs) / ref.costs):.1e}")
    rolls = [event_rollout(problem, res.policy, h) for h in DENSE]
    costs = np.array([r.cost for r in rolls])
    best, periods = interval_values(problem, res.policy.pre.us, DENSE)
    if problem.bounded:
        us = np.concatenate([np.vstack([r.us_pre, r.us_post]) for r in rolls])
        active = max(res.touchdown_indices) + 1
        at = [int(np.sum((law.us <= problem.u_lower) | (law.us >= problem.u_upper)))
              for law in [FeedbackLaw(res.policy.pre.xs[:active], res.policy.pre.us[:active],
                                      res.policy.pre.Ks[:active])] + list(res.policy.posts)]
        print(f"  controls at a bound: {at[0]} on the trunk's used periods, {sum(at[1:])} on the branches; over the "
              f"{len(DENSE)} grounds the controls are in [{us.min():.4f}, {us.max():.4f}] (box "
              f"[{problem.u_lower[0]:g}, {problem.u_upper[0]:g}])")
    print(f"  returned policy over {len(DENSE)} grounds (touchdown periods {min(periods)}..{max(periods)}): worst "
          f"{costs.max():.10f} at ground {DENSE[int(costs.argmax())]:g}, "
          f"{(costs.max() - res.worst_cost) / res.worst_cost:+.1e} relative to the solver's; largest excess over "
          f"each ground's own best stance {np.max((costs - best) / best):.1e}")


def nominal_plan_over_the_interval(problem) -> None:
    """The landing planned for the nominal ground alone, executed event-triggered over the interval."""
    res = EventTreeSolver(problem, [0.0], SolverOptions(max_iter=100, tol=1e-12)).solve()
    costs = np.array([event_rollout(problem, res.policy, h).cost for h in DENSE])
    print(f"  planned for the nominal ground alone ({res.status.value}): cost {res.worst_cost:.10f} there; over the "
          f"{len(DENSE)} grounds worst {costs.max():.10f} at ground {DENSE[int(costs.argmax())]:g}")


def balanced_problem():
    """The landing with a world-fixed body height (0.2459 m) in the terminal cost beside the leg's: both ends of
    the interval are worst at the optimum."""
    problem = hopper_landing()
    leg, body, speed = np.array([1.0, -1.0, 0, 0]), np.array([1.0, 0, 0, 0]), np.array([0, 0, 1.0, 0])
    Qf = 100 * np.outer(leg, leg) + 10 * np.outer(speed, speed) + 300 * np.outer(body, body)
    x_ref = np.linalg.lstsq(Qf, 100 * leg * 0.25 + 300 * body * 0.2459, rcond=None)[0]
    problem.terminal_cost = QuadraticTerminalCost(Qf, x_ref=x_ref)
    return problem


def main() -> None:
    problem = hopper_landing()
    touchdown_jacobian_errors(problem)
    saltation_limit()
    rollout_gradient_error(problem)
    solve_and_compare(problem, GROUNDS, "hopper landing")
    nominal_plan_over_the_interval(problem)
    balanced = balanced_problem()
    solve_and_compare(balanced, np.array([-0.02, 0.0, 0.02]), "hopper landing, world-fixed height too")
    nominal_plan_over_the_interval(balanced)
    for label, bounds in (("hopper landing, the leg pushes only (u >= 0)", (0.0, np.inf)),
                          ("hopper landing, 0 <= u <= 28 N", (0.0, 28.0))):
        solve_and_compare(hopper_landing(control_bounds=bounds), GROUNDS, label)


if __name__ == "__main__":
    main()
