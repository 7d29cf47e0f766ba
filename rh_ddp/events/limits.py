r"""The robot's speed limits in the events layer: the joints' speeds in every period and the feet's speed at the
contact, held as the fixed-step plans hold them (:mod:`rh_ddp.speed_limits`, the same margins, weight and shrunk
limit), so that a plan for an uncertain ground cannot buy its robustness by whipping its legs into a late
touchdown, which its rigid impact would absorb for free and a real ground does not (docs/design-terrain.md,
"Limits").

- Joint speeds on every sample a running cost sees (flight and stance): :class:`rh_ddp.speed_limits.StateSpeedPenalty`
  around the mode's running cost (:func:`with_joint_speed_limits`; the Euclidean chart's joint coordinates are the
  free-flyer model's, so the config's per-joint limits carry over unchanged).
- At the pre-impact state x⁻, which no running cost sees (the touchdown period's cost is at its start x_k and the
  stance's at the post-impact y_0), :class:`PreImpactSpeedLimits`: the same penalty on x⁻'s joint speeds and the
  touchdown speed of every impact foot, |ṗ_f(x⁻)| ≤ s (:func:`rh_ddp.speed_limits.touchdown_speed_margins`), as a
  contact cost of :class:`~rh_ddp.events.problem.TouchdownProblem` (its value and Gauss–Newton derivatives at x⁻,
  chained through x⁻'s dependence on (x_k, u_k) and the touchdown fraction τ by the problem).

Every term is W Σ min(0, z_i)², an exterior penalty on margins z scaled by each limit, zero wherever the limits hold
with the margin ε; exact gradient, Gauss–Newton Hessian.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import pinocchio as pin

from ..speed_limits import (SPEED_LIMIT_MARGIN, SPEED_LIMIT_WEIGHT, StateSpeedPenalty, joint_speed_margins,
                            touchdown_speed_margins)


def joint_rows(limits) -> tuple[np.ndarray, np.ndarray]:
    """(the velocity coordinates with a finite limit, their limits) of ``limits`` (one per velocity coordinate)."""
    limits = np.asarray(limits, dtype=float)
    held = np.flatnonzero(np.isfinite(limits))
    return held, limits[held]


def with_joint_speed_limits(cost, nv: int, limits, weight: float = SPEED_LIMIT_WEIGHT):
    """``cost`` (a running cost on x = (q, v) ∈ R^{2 nv}) with every finite entry of ``limits`` (one per velocity
    coordinate, inf where none) held on its state; ``cost`` itself when none is finite."""
    held, values = joint_rows(limits)
    return cost if not held.size else StateSpeedPenalty(cost, nv, nv, held, values, weight)


class PreImpactSpeedLimits:
    """The joint speed limits ``joint_limits`` (one per velocity coordinate, inf where none; None: none) and the
    touchdown speed limit ``touchdown_limit`` (m/s, every frame of ``frames``; None: none) at the pre-impact
    state x⁻ (module docstring): ``value(x)`` and ``derivatives(x)`` -> (gradient, Gauss–Newton Hessian)."""

    def __init__(self, model: pin.Model, frames: Sequence[str], joint_limits=None, touchdown_limit: float | None = None,
                 weight: float = SPEED_LIMIT_WEIGHT, margin: float = SPEED_LIMIT_MARGIN):
        if not (np.isfinite(weight) and weight > 0):
            raise ValueError(f"the speed penalty's weight must be positive and finite, got {weight!r}.")
        if touchdown_limit is not None and not touchdown_limit > 0:
            raise ValueError(f"the touchdown speed limit must be positive, got {touchdown_limit!r}.")
        self.model, self.data = model, model.createData()
        self.nv = model.nv
        self.fids = [model.getFrameId(f) for f in frames]
        self.touchdown_limit = None if touchdown_limit is None else float(touchdown_limit)
        self.joints, self.joint_limits = (np.array([], dtype=int), np.array([])) if joint_limits is None else \
            joint_rows(joint_limits)
        if np.any(self.joint_limits <= 0):
            raise ValueError("joint speed limits must be positive.")
        self.weight, self.margin = float(weight), float(margin)

    @property
    def holds_anything(self) -> bool:
        return self.touchdown_limit is not None or self.joints.size > 0

    def margins(self, x, derivatives: bool = False):
        """(z, ∂z/∂x or None): the joint rows, then the feet's (module docstring)."""
        x = np.asarray(x, dtype=float)
        v = x[self.nv + self.joints]
        z = [joint_speed_margins(v, self.joint_limits, self.margin)]
        z_x = [np.zeros((len(self.joints), 2 * self.nv))]
        z_x[0][np.arange(len(self.joints)), self.nv + self.joints] = -np.sign(v) / self.joint_limits
        if self.touchdown_limit is not None:
            zf, zf_x = touchdown_speed_margins(self.model, self.data, self.fids, x, self.touchdown_limit,
                                               self.margin, derivatives)
            z.append(zf)
            z_x.append(zf_x)
        return np.concatenate(z), (np.vstack(z_x) if derivatives else None)

    def value(self, x) -> float:
        return self.weight * float(np.sum(np.minimum(self.margins(x)[0], 0.0) ** 2))

    def derivatives(self, x) -> tuple[np.ndarray, np.ndarray]:
        z = self.margins(x)[0]
        rows = z < 0.0
        if not rows.any():  # computed only where some row is violated
            return np.zeros(2 * self.nv), np.zeros((2 * self.nv, 2 * self.nv))
        z_x = self.margins(x, derivatives=True)[1][rows]
        return 2.0 * self.weight * (z_x.T @ z[rows]), 2.0 * self.weight * (z_x.T @ z_x)


class ContactCosts:
    """The sum of several contact costs at x⁻ (each ``value(x)`` and ``derivatives(x)``), as one."""

    def __init__(self, costs):
        self.costs = list(costs)

    def value(self, x) -> float:
        return float(sum(c.value(x) for c in self.costs))

    def derivatives(self, x) -> tuple[np.ndarray, np.ndarray]:
        parts = [c.derivatives(x) for c in self.costs]
        return sum(p[0] for p in parts), sum(p[1] for p in parts)


def contact_costs(*costs):
    """One contact cost from ``costs`` (None entries and limits that hold nothing dropped): None when nothing is
    left, the one cost itself when one is."""
    kept = [c for c in costs if c is not None and getattr(c, "holds_anything", True)]
    if not kept:
        return None
    return kept[0] if len(kept) == 1 else ContactCosts(kept)
