r"""The initial-state uncertainty of a problem, :class:`InitialStateBox`: a box on the tangent components of x0,

.. math::  x_0' = x_0 \oplus \delta, \qquad \delta \in [\delta_{lo}, \delta_{hi}] \subset T_{x_0}X, \; 0 \in [\delta_{lo}, \delta_{hi}],

an error of the state the robot starts from (or measures it starts from) that no law of the plan observes as a
branch: every scenario that differs only in δ shares the same reference and gains, and the feedback acting on the
measured state is what answers it. The robust objective is the worst over (the box's vertices, the nominal δ = 0
and any points the refinement added) × (the scenario tree's leaves), each rolled out in closed loop from x0 ⊕ δ
(:mod:`rh_ddp.solvers.epigraph`). A component with lower = upper = 0 is certain: it has no vertex along it.

``⊕`` is the problem's state space (``pin.integrate`` for a floating base), so δ has ``ndx`` components in the
tangent order of :class:`rh_ddp.state.EuclideanState` or :class:`rh_ddp.legged.MultibodyState`: for a floating
base, base position (3, in the base frame, as ``pin.integrate`` reads it), base orientation (3), joints, then base
linear and angular velocity (3 + 3) and joint velocities.
"""

from __future__ import annotations

import itertools

import numpy as np

from .arrays import as_finite_array
from .errors import ProblemDefinitionError

__all__ = ["MAX_UNCERTAIN", "InitialStateBox", "tangent_names"]

#: The most uncertain components a box may have: the robust solve rolls every impact leaf out from each of the box's
#: 2^k vertices (and δ = 0), so k is what its cost grows with.
MAX_UNCERTAIN = 6


def tangent_names(state) -> list[str]:
    """A name for each tangent component of ``state``'s x ⊖ x0, for reports: for a Pinocchio model with a free-flyer
    base, base_position[x], …, base_orientation[z], each joint's name, then base_linear_velocity[x], …,
    base_angular_velocity[z] and each joint's name with ".velocity"; δ[i] otherwise."""
    model = getattr(state, "model", None)
    if model is None:
        return [f"δ[{i}]" for i in range(state.ndx)]
    floating = model.njoints > 1 and model.joints[1].nv == 6 and model.joints[1].nq == 7
    axes = ("x", "y", "z")
    joints = []
    for j in range(2 if floating else 1, model.njoints):
        nv = model.joints[j].nv
        joints += [model.names[j]] if nv == 1 else [f"{model.names[j]}[{a}]" for a in range(nv)]
    base_q = [f"base_position[{a}]" for a in axes] + [f"base_orientation[{a}]" for a in axes] if floating else []
    base_v = [f"base_linear_velocity[{a}]" for a in axes] + [f"base_angular_velocity[{a}]" for a in axes] \
        if floating else []
    names = base_q + joints + base_v + [f"{j}.velocity" for j in joints]
    return names if len(names) == state.ndx else [f"δ[{i}]" for i in range(state.ndx)]


class InitialStateBox:
    """δ ∈ [lower, upper] (each ndx tangent components, lower ≤ 0 ≤ upper), with ``extra`` points inside it that a
    scenario refinement added (:func:`rh_ddp.verify.with_scenario`)."""

    def __init__(self, lower, upper, extra=()):
        self.lower = np.atleast_1d(as_finite_array(lower, None, "the lower bound of the initial-state box"))
        self.upper = np.atleast_1d(as_finite_array(upper, None, "the upper bound of the initial-state box"))
        if self.lower.ndim != 1 or self.lower.shape != self.upper.shape:
            raise ProblemDefinitionError(f"the initial-state box's bounds must be 1-D arrays of equal length, got "
                                         f"shapes {self.lower.shape} and {self.upper.shape}.")
        bad = np.flatnonzero((self.lower > 0) | (self.upper < 0))
        if len(bad):
            i = int(bad[0])
            raise ProblemDefinitionError(f"the initial-state box must contain δ = 0: component {i} has "
                                         f"[{self.lower[i]:g}, {self.upper[i]:g}].")
        if len(self.free) > MAX_UNCERTAIN:
            raise ProblemDefinitionError(
                f"the initial-state box has {len(self.free)} uncertain components, at most {MAX_UNCERTAIN} are "
                f"supported: every impact leaf is rolled out from each of its 2^k vertices; keep the components whose "
                f"error matters (a landing: the base height and vertical velocity).")
        extra = np.asarray(extra, dtype=float).reshape(-1, self.ndx)
        for p in extra:
            if not self.contains(p):
                raise ProblemDefinitionError("a point added to the initial-state box lies outside it.")
        self.extra = extra

    @property
    def ndx(self) -> int:
        return len(self.lower)

    @property
    def free(self) -> np.ndarray:
        """The indices of the components that are uncertain (lower < upper)."""
        return np.flatnonzero(self.upper > self.lower)

    def vertices(self) -> np.ndarray:
        """The box's corners (2^k, ndx) over its k uncertain components (first component slowest); the other
        components at their one value (0)."""
        free = self.free
        corners = np.zeros((2 ** len(free), self.ndx))
        for row, choice in enumerate(itertools.product(*[(self.lower[i], self.upper[i]) for i in free])):
            corners[row, free] = choice
        return corners

    def starts(self) -> np.ndarray:
        """The δ every robust solve rolls out (c, ndx): δ = 0 first (the plan's own reference), then the vertices,
        then the refinement's points."""
        return np.vstack([np.zeros((1, self.ndx)), self.vertices(), self.extra])

    def contains(self, delta, tol: float = 1e-12) -> bool:
        delta = np.asarray(delta, dtype=float)
        return bool(np.all(delta >= self.lower - tol) and np.all(delta <= self.upper + tol))

    def with_point(self, delta) -> "InitialStateBox | None":
        """The box with δ added as a scenario, or None if δ is one already (0, a vertex or an added point)."""
        delta = np.asarray(delta, dtype=float)
        if np.any(np.all(np.isclose(self.starts(), delta, rtol=0, atol=1e-12), axis=1)):
            return None
        return InitialStateBox(self.lower, self.upper, np.vstack([self.extra, delta[None]]))

    def start_states(self, state, x0: np.ndarray, deltas: np.ndarray) -> np.ndarray:
        """x0 ⊕ δ for each row of ``deltas`` (b, ndx) on the state space ``state``, (b, nx)."""
        deltas = np.atleast_2d(np.asarray(deltas, dtype=float))
        return np.array([state.integrate(x0, d) for d in deltas]).reshape(len(deltas), -1)

    def describe(self, names=None) -> list[dict]:
        """The uncertain components as [{component, lower, upper}], ``names`` (ndx) naming them (JSON)."""
        return [{"component": (names[i] if names is not None else int(i)), "lower": float(self.lower[i]),
                 "upper": float(self.upper[i])} for i in self.free]

    def __repr__(self) -> str:
        return f"InitialStateBox({len(self.free)} uncertain components, {len(self.extra)} added points)"
