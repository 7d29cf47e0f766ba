"""The check the event-triggered gradient tests share: eq. (T8)'s ∂J/∂x0 and ∂J/∂ū of the touchdown period and
the one before it against central differences of the whole event-triggered rollout."""

import numpy as np

from rh_ddp.events import EventPolicy, FeedbackLaw, event_rollout, rollout_gradient

EPS = 1e-6


def check_event_gradient(problem, policy: EventPolicy, ground: float, rtol: float = 1e-5, controls: bool = True):
    """Assert that :func:`rh_ddp.events.rollout_gradient` matches central differences in x0 and, with
    ``controls``, in the flight feed-forwards of the touchdown period and the one before it; the rollout."""
    roll, grad = rollout_gradient(problem, policy, ground)
    assert roll.touchdown_index is not None and 0.02 < roll.touchdown.tau < 0.98  # a touchdown inside a period

    def cost_x0(x0):
        return event_rollout(problem, policy, ground, x0).cost

    fd = np.array([(cost_x0(problem.x0 + EPS * e) - cost_x0(problem.x0 - EPS * e)) / (2 * EPS)
                   for e in np.eye(problem.nx)])
    assert np.abs(grad.x0 - fd).max() < rtol * max(1.0, np.abs(fd).max())
    if not controls:
        return roll
    pre, post = policy.pre, policy.post
    k = roll.touchdown_index
    for node in (k - 1, k):
        for j in range(problem.nu):
            def cost_u(delta):
                us = pre.us.copy()
                us[node, j] += delta
                return event_rollout(problem, EventPolicy(FeedbackLaw(pre.xs, us, pre.Ks), post), ground).cost
            fd_u = (cost_u(EPS) - cost_u(-EPS)) / (2 * EPS)
            assert abs(grad.pre_us[node, j] - fd_u) < rtol * max(1.0, abs(fd_u))
    return roll
