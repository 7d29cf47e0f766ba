"""A fixed-step hybrid plan executed event-triggered: the plans rh-ddp makes today (the impact at a planned step,
HS-DDP on d = 0 and RH-DDP over a post-impact velocity disturbance D) run as a robot would run them on ground of
uncertain height, so that they are measured on the events layer's grounds beside its own plans (docs/design-terrain.md,
"Fixed-step plans on uncertain ground").

The flight law is the plan's nodes 0 … m − 1 by the clock and the stance law its nodes m + 1 … m + N⁺ indexed from
the touchdown (the reset node m has no control; its post-impact node is the stance law's j = 0). A touchdown later
than m runs the last pre-impact law with its reference moved to the plan's touchdown state carried on at its
velocity, x̄_m ⊕ (w dt v̄_m, 0) in the w-th period after m: ``rh-ddp simulate``'s waiting law for a late touchdown
(:mod:`rh_ddp.sim.run`). A plan on a manifold (a free-flyer) keeps its gains on its own tangent vectors: the law reads
the events layer's chart state mapped to the plan's (:class:`ChartedLaw`), so nothing is linearised again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..state import EuclideanState, carried_on
from .policy import BranchedEventPolicy, FeedbackLaw


@dataclass
class ChartedLaw:
    """u_k = us[k] + Ks[k] (chart.to_free_flyer(x) ⊖ xs[k]) for k = 0 … T − 1: a law on a plan's own states (xs
    (T, nq + nv), ⊖ its ``state``'s difference, gains Ks (T, nu, ndx) on its tangent vectors) executed on the events
    layer's chart states x (``chart``: :class:`rh_ddp.events.multibody.EulerBaseChart`)."""

    xs: np.ndarray
    us: np.ndarray
    Ks: np.ndarray
    state: object
    chart: object

    @property
    def steps(self) -> int:
        return len(self.us)

    def control(self, k: int, x: np.ndarray) -> np.ndarray:
        return self.us[k] + self.Ks[k] @ self.state.difference(self.xs[k], self.chart.to_free_flyer(x))


def fixed_step_event_policy(xs, us, Ks, reset_step: int, pre_steps: int, post_steps: int, dt: float,
                            state=None, chart=None) -> BranchedEventPolicy:
    """A fixed-step plan of one reset (xs (n+1, ·), us (n, nu), Ks (n, nu, ndx) as in :class:`rh_ddp.rollout.Policy`,
    its reset node ``reset_step`` = m) as an event-triggered policy of ``pre_steps`` flight and ``post_steps``
    stance periods (module docstring). Without ``state``: a plan on a vector space, whose laws are
    :class:`~rh_ddp.events.policy.FeedbackLaw` rows; with ``state`` (the plan's, e.g.
    :class:`rh_ddp.legged.state.MultibodyState`) and ``chart``: :class:`ChartedLaw` rows."""
    xs, us, Ks = (np.asarray(a, dtype=float) for a in (xs, us, Ks))
    m, n = int(reset_step), len(us)
    if not (1 <= m < pre_steps and 1 <= post_steps <= n - m - 1):
        raise ValueError(f"the reset node {m}, {pre_steps} flight periods and {post_steps} stance periods do not fit "
                         f"a fixed-step plan of {n} nodes.")
    if state is None and (Ks.shape[2] != xs.shape[1] or xs.shape[1] % 2):
        raise ValueError(f"the fixed-step plan's gains {Ks.shape} act on tangent vectors of another size than its "
                         f"states {xs.shape}: without its state only a vector-space plan converts.")
    wait = pre_steps - m
    waiting = np.array([carried_on(EuclideanState(xs.shape[1]) if state is None else state, xs[m], w, dt)
                        for w in range(wait)])
    pre = (np.vstack([xs[:m], waiting]), np.vstack([us[:m], np.tile(us[m - 1], (wait, 1))]),
           np.concatenate([Ks[:m], np.tile(Ks[m - 1], (wait, 1, 1))]))
    post = (xs[m + 1:m + 1 + post_steps], us[m + 1:m + 1 + post_steps], Ks[m + 1:m + 1 + post_steps])
    if state is None:
        return BranchedEventPolicy(np.zeros(1), FeedbackLaw(*pre), [FeedbackLaw(*post)])
    return BranchedEventPolicy(np.zeros(1), ChartedLaw(*pre, state, chart), [ChartedLaw(*post, state, chart)])


def nominal_trajectory(policy, state) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(xs, us, Ks) of one trajectory with gains: a :class:`rh_ddp.rollout.Policy`'s own, or, for an
    :class:`rh_ddp.adaptive_policy.ImpactAdaptivePolicy` of one uncertain impact, its blend of the vertices'
    references and gains at the weights of d = 0 (:class:`rh_ddp.vertex_blend.VertexBlend`): the law it follows
    after an impact its measurement explains by d = 0, which is what it measures after the events layer's impact (the
    rigid impact with no disturbance, which the config's reset at d = 0 is). Before the impact every leaf holds the
    same shared law."""
    from ..adaptive_policy import ImpactAdaptivePolicy
    from ..vertex_blend import VertexBlend

    if not isinstance(policy, ImpactAdaptivePolicy):
        return policy.xs, policy.us, policy.Ks
    if len(policy.reset_steps) != 1:
        raise ValueError(f"an adaptive policy of {len(policy.reset_steps)} uncertain impacts has no one event-triggered "
                         f"law: the events layer plans one touchdown.")
    vertices = np.asarray(policy.vertex_sets[0], dtype=float)
    v = vertices.shape[0]
    lam = VertexBlend(vertices).weights(np.zeros((1, vertices.shape[1])), np.full((1, v), 1.0 / v))[0]
    leaves = np.arange(v) * policy.block[1]  # each vertex's first leaf holds its branch
    base = policy.xs[leaves[0]]
    xs = np.array([state.integrate(base[k], lam @ state.difference(base[k], policy.xs[leaves, k]))
                   for k in range(base.shape[0])])
    return xs, np.tensordot(lam, policy.us[leaves], axes=1), np.tensordot(lam, policy.Ks[leaves], axes=1)


def landing_plans(config, landing, verbose: bool = False) -> dict:
    """The config's fixed-step HS-DDP and RH-DDP plans as ``rh-ddp plan`` makes them (:func:`rh_ddp.plan.solve_config`
    and its verification and refinement over D, :func:`rh_ddp.plan.verify_and_refine`), each executed event-triggered
    on the landing's chart (:func:`fixed_step_event_policy`): {method: {"policy", "status", "iterations",
    "solve_time_s", "message"}}. The status is the solve's (the verification of the limits over D is not redone
    here)."""
    from ..plan import limits_of, solve_config, verify_and_refine

    results = solve_config(config, verbose)
    grid = config.problem.disturbance_set.grid(config.grid_points)
    verify_and_refine(config, results, limits_of(config), grid, verbose)
    m = int(config.problem.reset_steps[0])
    p = landing.problem
    out = {}
    state = config.problem.state
    for method, result in results.items():
        xs, us, Ks = nominal_trajectory(result.policy, state)
        out[method] = dict(policy=fixed_step_event_policy(xs, us, Ks, m, p.pre_steps, p.post_steps, p.dt, state=state,
                                                          chart=landing.chart),
                           adaptive=xs is not result.policy.xs,
                           status=result.status.value, iterations=int(result.iterations),
                           solve_time_s=float(result.solve_time_s), message=result.message)
    return out
