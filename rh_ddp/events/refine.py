"""The refinement over the grounds: a plan of the comb-tree minimax checked on the grounds between its planned ones,
and a ground where it costs more than its planned worst case added to them (docs/design-terrain.md, "Refined over
the evaluated grounds")."""

from __future__ import annotations

from dataclasses import replace
from typing import Callable

import numpy as np

from .policy import BranchedEventPolicy
from .problem import TouchdownProblem
from .rollout import event_rollout

#: A ground is added to the planned ones where the plan's cost over the evaluated grounds exceeds its planned worst
#: case by more than this (relative), one a round.
GROUND_REFINE_TOL = 1e-3


def refine_grounds(problem: TouchdownProblem, ground: float, result, planned, evaluated,
                   solve: Callable, rounds: int | None = None, tol: float = GROUND_REFINE_TOL):
    """The RH-terrain plan ``result`` (a :class:`rh_ddp.solvers.event_tree.EventTreeResult` over the ``planned``
    offsets above ``ground``) checked on the ``evaluated`` offsets: its stance law between two planned grounds is
    their interpolation, which no solve priced. Where its cost on one exceeds its planned worst case by more than
    ``tol`` (relative), the worst such ground joins the planned ones (its branch starts from the interpolated law
    the plan runs there) and the minimax is solved again from the plan by ``solve(offsets, init)``: the scenario
    refinement of the fixed-step plans (``[evaluation] refine_rounds``) over the ground's interval. It goes on until
    no evaluated ground costs more than the planned worst case (or the worst one is planned already), at most
    ``rounds`` times (None: once per evaluated ground, so that every one of them can join).
    Returns (the plan, the planned offsets); the plan's iterations and time include every round's."""
    planned = np.asarray(planned, dtype=float)
    for _ in range(len(evaluated) if rounds is None else int(rounds)):
        if not np.all(np.isfinite(result.costs)):  # a planned ground not reached: nothing to refine from
            break
        costs = np.array([event_rollout(problem, result.policy, ground + h).cost for h in evaluated])
        worst = int(np.argmax(np.where(np.isfinite(costs), costs, np.inf)))
        h = float(evaluated[worst])
        if costs[worst] <= result.worst_cost * (1.0 + tol) or np.any(np.isclose(planned, h, rtol=0.0, atol=1e-12)):
            break
        grounds = np.sort(np.append(planned, h))
        posts = [result.policy.post_law(ground + g) for g in grounds]
        again = solve(grounds, BranchedEventPolicy(ground + grounds, result.policy.pre, posts))
        result = replace(again, iterations=result.iterations + again.iterations,
                         solve_time_s=result.solve_time_s + again.solve_time_s,
                         history=result.history + again.history,
                         message=f"{again.message} (refined: the ground {100 * h:+.2f} cm added, where the plan cost "
                                 f"{costs[worst]:.6g} against its planned worst {result.worst_cost:.6g})")
        planned = grounds
    return result, planned
