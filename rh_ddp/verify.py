r"""Verification over all of D, and scenario refinement: where a plan is worst, not only where it was planned.

A robust solve sees its scenarios only (the vertices of D, the leaves of the tree). For one trajectory with gains
under a nonlinear reset, or for the policy that adapts to the impact, the worst cost or the worst use of a limit
can lie between them. :func:`verify` searches D for it, with the closed-loop rollouts of
:func:`rh_ddp.rollout.evaluate` (through the full reset):

1. the evaluation grid (every vertex of a box on it);
2. a point on each edge of D's bounding box (at most :data:`EDGES`, a seeded choice when there are more), at a
   seeded random position along the edge;
3. :data:`INTERIOR` seeded random points inside D;
4. a local ascent from the worst few points found so far, for the cost and for each limit's excess: a projected
   pattern search (each coordinate stepped up and down, clipped to the box; a step that finds nothing better is
   halved), :data:`ASCENT_STEPS` rounds of all the starts at once.

With an initial-state box (:mod:`rh_ddp.initial_state_box`) the search is over the product of D and the box: a point
is (d, δ), rolled out from x0 ⊕ δ under d; the grid is the given grid of d at δ = 0 and at every vertex of the box,
and the edges, the interior points and the ascent move in both parts (the box's uncertain components only).

The seed is fixed (:data:`SEED`): the same input gives the same points, the same output. Every rollout tried is
kept (:class:`Verification`): its cost, each limit's worst value and step, and whether it fell.

:func:`refinement_point` says which d to add to the robust problem as a scenario (the worst violation of a limit in
force, else a cost above the plan's own worst case by more than :data:`COST_TOLERANCE`), and :func:`with_scenario`
adds it: at each uncertain reset, the reset's part of d joins its disturbance set's vertices (the scenario tree and
the log-sum-exp model take every vertex as a scenario; an extra point inside the box is one more, and D itself,
the box, is unchanged). When that d is a scenario already (the solve saw it and found breaking the limit there
cheaper than holding it), :func:`rh_ddp.penalties.with_penalties_scaled` raises the price instead: every exterior
penalty weighs :data:`rh_ddp.penalties.PENALTY_GROWTH` times as much (a penalty continuation). :mod:`rh_ddp.plan` solves again from the previous
plan, verifies again, and stops when nothing is found or after ``[evaluation] refine_rounds`` rounds.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .closed_loop_limits import Limit, Rollouts
from .problem import DisturbanceSet, HybridProblem
from .rollout import evaluate

#: The seed of every random point the verification tries.
SEED = 0
#: Points tried on the edges of the box (one per edge, at most this many edges).
EDGES = 32
#: Random points tried inside D.
INTERIOR = 16
#: Rounds of the local ascent; the starts (:data:`COST_STARTS` for the cost, one for each limit) move together.
ASCENT_STEPS = 4
COST_STARTS = 2
#: A verified worst cost above the plan's own worst case (over its scenarios) by more than this fraction of it adds
#: that d as a scenario.
COST_TOLERANCE = 0.01


@dataclass
class Verification:
    """Every closed-loop rollout a verification tried: the points ``ds`` (p, nd), in the order tried (the grid
    first), their ``costs`` (p,), for each limit its value and step at each point (``values[name]``,
    ``steps[name]``, (p,)), ``fell`` (p,) (all False without a fall rule), and ``feedback``: which gains the verified
    policy has, when :func:`rh_ddp.plan.executable` chose them ("contact-consistent", "as-solved", and why)."""

    limits: list[Limit]
    ds: np.ndarray
    costs: np.ndarray
    values: dict = field(default_factory=dict)
    steps: dict = field(default_factory=dict)
    fell: np.ndarray | None = None
    feedback: str | None = None
    deltas: np.ndarray | None = None   # (p, ndx): each point's initial-state error δ, with an initial-state box

    @property
    def points_tried(self) -> int:
        return len(self.ds)

    def point(self, i: int) -> np.ndarray:
        """Point i as a scenario (:func:`with_scenario` takes it): d, followed by δ with an initial-state box."""
        return self.ds[i] if self.deltas is None else np.concatenate([self.ds[i], self.deltas[i]])

    @property
    def worst_index(self) -> int:
        return int(np.argmax(self.costs))

    def worst_cost(self) -> dict:
        """``{cost, d, points_tried}``: the largest cost over every point tried and where (JSON: +inf is null)."""
        i = self.worst_index
        out = {"cost": float(self.costs[i]), "d": self.ds[i].tolist(), "points_tried": self.points_tried}
        if self.deltas is not None:
            out["x0_delta"] = self.deltas[i].tolist()
        return out

    def worst_of(self, limit: Limit) -> tuple[float, np.ndarray, int]:
        """(worst value, the point it occurs at (:meth:`point`), the step) of one limit over every point tried."""
        i = limit.worst(self.values[limit.name])
        return float(self.values[limit.name][i]), self.point(i), int(self.steps[limit.name][i])

    def violations(self) -> list[tuple[Limit, float, np.ndarray, int]]:
        """(limit, worst value, d, step) of every limit that does not hold at some point tried, worst first (by
        excess relative to the tolerance)."""
        out = []
        for limit in self.limits:
            value, d, step = self.worst_of(limit)
            if not limit.holds(value):
                out.append((limit, value, d, step))
        return sorted(out, key=lambda v: -float(v[0].excess(v[1]) / v[0].tolerance))

    def falls(self) -> int:
        return int(np.count_nonzero(self.fell))

    def cost_at(self, d) -> float | None:
        """The cost of the first point tried at ``d`` (at δ = 0 with an initial-state box), or None if ``d`` was
        not tried."""
        hit = np.all(self.ds == np.asarray(d, dtype=float).reshape(1, -1), axis=1)
        if self.deltas is not None:
            hit &= ~np.any(self.deltas != 0.0, axis=1)
        rows = np.flatnonzero(hit)
        return float(self.costs[rows[0]]) if len(rows) else None


def verify(problem: HybridProblem, policy, limits: list[Limit], grid: np.ndarray,
           falls: Callable[[np.ndarray], np.ndarray] | None = None, box=None) -> Verification:
    """Search D for the worst cost and the worst use of every limit of ``policy`` (the module docstring): the
    ``grid``, the edges of the box ``box`` = (lo, hi) (default: the bounding box of D's vertices), random points
    inside D, then a local ascent. ``falls(xs) -> (g,) bool``: the config's fall rule, counted at every point."""
    D = problem.disturbance_set
    grid = np.atleast_2d(np.asarray(grid, dtype=float))
    space = _Space(problem, D, box)
    if space.dims == 0:
        return _tried(problem, policy, limits, space.with_starts(grid), falls)
    lo, hi = space.lo, space.hi
    rng = np.random.default_rng(SEED)
    found = _tried(problem, policy, limits, space.with_starts(grid), falls)
    found = _extend(found, _tried(problem, policy, limits, _edge_points(lo, hi, rng), falls))
    inside = lo + (hi - lo) * rng.random((INTERIOR, len(lo)))
    inside = np.array([z for z in inside if space.contains(z)]).reshape(-1, len(lo))
    found = _extend(found, _tried(problem, policy, limits, inside, falls))
    return _ascend(problem, policy, limits, falls, found, space)


class _Space:
    """Where the verification searches, as points z = (d, the initial-state box's uncertain components of δ):
    D's bounding box (``box`` = (lo, hi), default its vertices') times the initial-state box (none without one)."""

    def __init__(self, problem: HybridProblem, D, box=None):
        self.problem, self.D = problem, D
        self.nd = problem.nd if D is not None else 0
        if D is not None and self.nd:
            d_lo, d_hi = box if box is not None else (D.vertices.min(axis=0), D.vertices.max(axis=0))
        else:
            d_lo, d_hi = np.zeros(0), np.zeros(0)
        x0_box = problem.x0_box
        self.free = x0_box.free if x0_box is not None else np.zeros(0, dtype=int)
        self.x0_box = x0_box
        self.lo = np.concatenate([np.asarray(d_lo, dtype=float), x0_box.lower[self.free] if x0_box else []])
        self.hi = np.concatenate([np.asarray(d_hi, dtype=float), x0_box.upper[self.free] if x0_box else []])

    @property
    def dims(self) -> int:
        return len(self.lo)

    def contains(self, z) -> bool:
        return self.D is None or not self.nd or self.D.contains(z[:self.nd])

    def with_starts(self, grid: np.ndarray) -> np.ndarray:
        """The grid of d's at δ = 0 and, with an initial-state box, at each of its vertices too, as points."""
        grid = grid.reshape(len(grid), self.nd)
        if self.x0_box is None:
            return grid
        corners = np.vstack([np.zeros((1, len(self.free))), self.x0_box.vertices()[:, self.free]])
        return np.vstack([np.hstack([grid, np.repeat(c[None], len(grid), axis=0)]) for c in corners])

    def split(self, zs: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(d's (p, nd), δ's (p, ndx) or None) of the points zs."""
        ds = zs[:, :self.nd]
        if self.x0_box is None:
            return ds, None
        deltas = np.zeros((len(zs), self.problem.ndx))
        deltas[:, self.free] = zs[:, self.nd:]
        return ds, deltas


def _tried(problem, policy, limits, zs, falls) -> Verification:
    """The closed-loop rollouts of ``policy`` at the points ``zs`` (d, and δ with an initial-state box), costed
    and measured."""
    space = _Space(problem, problem.disturbance_set)
    zs = np.asarray(zs, dtype=float).reshape(-1, space.nd + len(space.free))
    ds, deltas = space.split(zs)
    if not len(zs):
        return Verification(limits, ds, np.zeros(0), {m.name: np.zeros(0) for m in limits},
                            {m.name: np.zeros(0, dtype=int) for m in limits}, np.zeros(0, dtype=bool), deltas=deltas)
    ev = evaluate(problem, policy, ds, deltas)
    rollouts = Rollouts(problem, ev.ds, ev.xs, ev.us)
    values, steps = {}, {}
    for limit in limits:
        values[limit.name], steps[limit.name] = limit.measure(rollouts)
    fell = np.asarray(falls(ev.xs), dtype=bool) if falls is not None else ~np.isfinite(ev.costs)
    return Verification(limits, ev.ds, ev.costs, values, steps, fell, deltas=deltas)


def _extend(a: Verification, b: Verification) -> Verification:
    deltas = None if a.deltas is None else np.vstack([a.deltas, b.deltas])
    return Verification(a.limits, np.vstack([a.ds, b.ds]), np.concatenate([a.costs, b.costs]),
                        {k: np.concatenate([a.values[k], b.values[k]]) for k in a.values},
                        {k: np.concatenate([a.steps[k], b.steps[k]]) for k in a.steps},
                        np.concatenate([a.fell, b.fell]), deltas=deltas)


def _edge_points(lo: np.ndarray, hi: np.ndarray, rng) -> np.ndarray:
    """One point at a random position on each edge of the box [lo, hi] (at most :data:`EDGES` edges, chosen at
    random when there are more); a degenerate axis (lo = hi) has no edges along it."""
    nd = len(lo)
    free = [i for i in range(nd) if hi[i] > lo[i]]
    edges = [(axis, corner) for axis in free
             for corner in itertools.product(*[(lo[j], hi[j]) if j != axis else (0.0,) for j in range(nd)])]
    if len(edges) > EDGES:
        edges = [edges[i] for i in sorted(rng.choice(len(edges), EDGES, replace=False))]
    points = []
    for axis, corner in edges:
        d = np.array(corner, dtype=float)
        d[axis] = lo[axis] + (hi[axis] - lo[axis]) * rng.random()
        points.append(d)
    return np.array(points).reshape(-1, nd)


def _objectives(found: Verification) -> list[np.ndarray]:
    """What the ascent raises, each (p,) over the points found: the cost, then each limit's excess."""
    return [found.costs] + [limit.excess(found.values[limit.name]) for limit in found.limits]


def _ascend(problem, policy, limits, falls, found: Verification, space: _Space) -> Verification:
    """The local ascent (module docstring, step 4) from the worst :data:`COST_STARTS` points by cost and the worst
    point of each limit's excess, over the search space's points (d, and δ's uncertain components)."""
    lo, hi = space.lo, space.hi
    starts = []  # (objective index, point, its value)
    for j, objective in enumerate(_objectives(found)):
        finite = np.flatnonzero(np.isfinite(objective))
        order = finite[np.argsort(-objective[finite], kind="stable")][:COST_STARTS if j == 0 else 1]
        starts += [(j, _coordinates(found, i, space), float(objective[i])) for i in order]
    steps = [0.25 * (hi - lo) for _ in starts]
    nd = len(lo)
    for _ in range(ASCENT_STEPS):
        candidates, owner = [], []
        for s, (j, d, _value) in enumerate(starts):
            for axis, sign in itertools.product(range(nd), (1.0, -1.0)):
                if steps[s][axis] <= 0:
                    continue
                c = d.copy()
                c[axis] = np.clip(c[axis] + sign * steps[s][axis], lo[axis], hi[axis])
                if not np.array_equal(c, d) and space.contains(c):
                    candidates.append(c)
                    owner.append(s)
        if not candidates:
            break
        tried = _tried(problem, policy, limits, np.array(candidates), falls)
        found = _extend(found, tried)
        objectives = _objectives(tried)
        for s, (j, d, value) in enumerate(starts):
            mine = [i for i, o in enumerate(owner) if o == s]
            best = max(mine, key=lambda i: objectives[j][i], default=None)
            if best is not None and objectives[j][best] > value:
                starts[s] = (j, _coordinates(tried, best, space), float(objectives[j][best]))
            else:
                steps[s] = 0.5 * steps[s]
    return found


def limit_excess(found: Verification) -> dict[str, float]:
    """How far beyond its limit each limit's worst value is, over every point the verification tried (≤ 0 where it
    holds)."""
    return {limit.name: float(limit.excess(found.worst_of(limit)[0])) for limit in found.limits}


def none_broken_further(new: Verification, old: Verification) -> bool:
    """No limit broken further in ``new`` than in ``old`` (one that held may come closer to its limit, and still
    holds) and no more falls."""
    a, b = limit_excess(new), limit_excess(old)
    return all(a[k] <= max(b[k], 0.0) + 1e-12 for k in a) and new.falls() <= old.falls()


def _coordinates(found: Verification, i: int, space: _Space) -> np.ndarray:
    """Point i of a verification in the search space's coordinates (d, then δ's uncertain components)."""
    if found.deltas is None:
        return found.ds[i].copy()
    return np.concatenate([found.ds[i], found.deltas[i, space.free]])


def refinement_point(found: Verification, planned_worst: float) -> np.ndarray | None:
    """The d to add as a scenario: where the worst violation of a limit occurs, else where the cost is worst if it
    is above ``planned_worst`` (the plan's own worst case over its scenarios) by more than :data:`COST_TOLERANCE`
    of it; None when neither (nothing to refine)."""
    violated = found.violations()
    if violated:
        return np.asarray(violated[0][2], dtype=float)
    worst = found.worst_cost()
    if np.isfinite(worst["cost"]) and worst["cost"] > planned_worst + COST_TOLERANCE * abs(planned_worst):
        return found.point(found.worst_index)
    return None


def with_scenario(problem: HybridProblem, d: np.ndarray) -> HybridProblem | None:
    """``problem`` with the scenario d added (module docstring): each uncertain reset's part of d joins its
    disturbance set's vertices; with an initial-state box, d's last ndx entries are δ (:meth:`Verification.point`),
    which joins the box's starts. None when every part is already a vertex (the scenario is planned already)."""
    d = np.asarray(d, dtype=float)
    added = False
    if problem.x0_box is not None and len(d) == problem.nd + problem.ndx:
        box = problem.x0_box.with_point(d[problem.nd:])
        d = d[:problem.nd]
        if box is not None:
            problem, added = problem.with_x0_box(box), True
    for i, seg in enumerate(problem.reset_segments):
        V = seg.node.disturbances.vertices
        part = d[seg.columns]
        if V.shape[0] <= 1 or np.any(np.all(np.isclose(V, part, rtol=0, atol=1e-12), axis=1)):
            continue
        problem = problem.with_disturbances(DisturbanceSet(np.vstack([V, part])), reset=i)
        added = True
    return problem if added else None

