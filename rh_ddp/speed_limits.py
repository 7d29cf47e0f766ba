r"""Speed limits a real robot has, held in every rollout: each actuated joint's speed, and each foot's speed at
touchdown.

Joint speeds are held on the state x_k of every stage node (:class:`StateSpeedPenalty`) and, where no running cost
sees the state, on the *next* state x⁺ = f(x, u) of the node before it (:class:`JointSpeedPenalty`): the
pre-impact state x_m (the node after it is the reset) and the final x_n. Touchdown speeds are limits on the next
state of the node m − 1 before each impact at m. Each is

.. math::  l(x, u) = l_0(x, u) + \sum_i W \min(0, z_i)^2, \qquad z = g(f(x, u))

an exterior quadratic penalty (as :class:`rh_ddp.legged.ContactForcePenalty`), zero wherever the limits hold, on
margins scaled by the limit so that W means the same on any robot:

- joint speeds: z_j = ((1 − ε) w_j − |v_j|) / w_j for each actuated velocity coordinate j with limit w_j;
- touchdown speeds (:class:`TouchdownSpeedPenalty`, the stage node m − 1 before each impact at m):
  z_f = ((1 − ε) s − |ṗ_f(x⁺)|) / s for each frame f in contact after the impact, ṗ_f its world-aligned linear
  velocity, s the limit (m/s).

The penalty holds the limit shrunk by ε (:data:`SPEED_LIMIT_MARGIN`): an exterior penalty stops a little outside the
limit it holds, and that little must fall inside the real one. Gauss–Newton derivatives through the dynamics'
Jacobians, g_x = ∂g/∂x⁺ f_x and g_u = ∂g/∂x⁺ f_u, computed only at the nodes where some row is violated (a plan that
holds its limits pays nothing for them).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .costs import PenalisedCost, RunningCost
from .errors import ShapeError
from .next_state_cost import NextStateTerm
from .problem import HybridProblem, StageNode

#: W of the speed penalties: a 10 % violation at one node costs W · 1e-2.
SPEED_LIMIT_WEIGHT = 1e3
#: ε: the penalties hold (1 − ε) times each limit, so that the plan ends inside the limit itself.
SPEED_LIMIT_MARGIN = 0.05
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_LOCAL = pin.ReferenceFrame.LOCAL


class NextStatePenalty(NextStateTerm):
    """A running cost plus W Σ min(0, z_i)² on margins z(x⁺) of the node's next state x⁺ = dynamics.step(x, u).
    Subclasses give :meth:`next_margins` (z and ∂z/∂x⁺ in tangent coordinates)."""

    def __init__(self, base: RunningCost, dynamics, weight: float = SPEED_LIMIT_WEIGHT):
        if not weight > 0:
            raise ShapeError(f"the speed penalty's weight must be positive, got {weight}.")
        super().__init__(base, dynamics)
        self.weight = float(weight)

    def next_margins(self, x_next: np.ndarray, derivatives: bool = False):
        """(z (rows,), ∂z/∂x⁺ (rows, ndx) or None) at the next state."""
        raise NotImplementedError

    def margins(self, x, u) -> np.ndarray:
        """z at (x, u): positive where each limit holds with room, negative where it is violated."""
        return self.next_margins(self.dynamics.step(np.asarray(x, dtype=float), np.asarray(u, dtype=float)))[0]

    def next_value(self, x_next):
        return self.weight * float(np.sum(np.minimum(self.next_margins(x_next)[0], 0.0) ** 2))

    def next_derivatives(self, x_next):
        z = self.next_margins(x_next)[0]
        rows = z < 0.0
        if not rows.any():  # computed only where some row is violated
            return None
        z_x = self.next_margins(x_next, derivatives=True)[1][rows]
        return 2.0 * self.weight * (z_x.T @ z[rows]), 2.0 * self.weight * (z_x.T @ z_x)


def _speed_rows(coordinates, limits) -> tuple[np.ndarray, np.ndarray]:
    """The velocity coordinates (int) and their limits (float), one each, the limits positive."""
    coordinates, limits = np.asarray(coordinates, dtype=int), np.asarray(limits, dtype=float)
    if coordinates.shape != limits.shape or not np.all(limits > 0):
        raise ShapeError("joint speed limits must be positive, one per velocity coordinate.")
    return coordinates, limits


def joint_speed_margins(v: np.ndarray, limits: np.ndarray, margin: float) -> np.ndarray:
    """z_j = ((1 − ε) w_j − |v_j|) / w_j over the last axis of v."""
    return ((1.0 - margin) * limits - np.abs(v)) / limits


class StateSpeedPenalty(PenalisedCost):
    """A running cost plus W Σ min(0, z_j)², z_j = ((1 − ε) w_j − |v_j|) / w_j, on the node's own state x (module
    docstring): vectorised over every row, exact gradient, Gauss–Newton Hessian."""

    def __init__(self, base: RunningCost, nq: int, nv: int, coordinates, limits, weight: float = SPEED_LIMIT_WEIGHT,
                 margin: float = SPEED_LIMIT_MARGIN):
        super().__init__(base)
        self.weight, self.margin = float(weight), float(margin)
        self.coordinates, self.limits = _speed_rows(coordinates, limits)
        self._nq, self._nv = int(nq), int(nv)

    def _margins(self, x):
        v = np.asarray(x, dtype=float)[..., self._nq + self.coordinates]
        return joint_speed_margins(v, self.limits, self.margin), v

    def value(self, x, u):
        z, _ = self._margins(x)
        penalty = self.weight * np.sum(np.minimum(z, 0.0) ** 2, axis=-1)
        return np.asarray(self.base.value(x, u), dtype=float) + penalty

    def derivatives(self, xs, us):
        l_x, l_u, l_xx, l_uu, l_ux = (np.array(a, dtype=float) for a in self.base.derivatives(xs, us))
        z, v = self._margins(xs)
        violated = z < 0.0
        if violated.any():
            cols = self._nv + self.coordinates
            slope = np.where(violated, -np.sign(v) / self.limits, 0.0)  # ∂z/∂v_j where it counts
            l_x[:, cols] += 2.0 * self.weight * z * slope
            l_xx[:, cols, cols] += 2.0 * self.weight * slope ** 2
        return l_x, l_u, l_xx, l_uu, l_ux


class JointSpeedPenalty(NextStatePenalty):
    """|v⁺_j| ≤ w_j for the velocity coordinates ``coordinates`` (indices into v) with limits ``limits`` (rad/s or
    m/s), on the next state of the node (module docstring)."""

    def __init__(self, base: RunningCost, dynamics, coordinates, limits, weight: float = SPEED_LIMIT_WEIGHT,
                 margin: float = SPEED_LIMIT_MARGIN):
        super().__init__(base, dynamics, weight)
        self.coordinates, self.limits = _speed_rows(coordinates, limits)
        self.margin = float(margin)
        self._nq, self._nv = dynamics.state.nq, dynamics.state.nv

    def next_margins(self, x_next, derivatives: bool = False):
        v = x_next[self._nq + self.coordinates]
        z = joint_speed_margins(v, self.limits, self.margin)
        if not derivatives:
            return z, None
        z_x = np.zeros((len(z), 2 * self._nv))
        z_x[np.arange(len(z)), self._nv + self.coordinates] = -np.sign(v) / self.limits
        return z, z_x


class TouchdownSpeedPenalty(NextStatePenalty):
    """|ṗ_f(x⁺)| ≤ s for every frame f of ``frames`` (world-aligned linear velocity, m/s), on the next state."""

    def __init__(self, base: RunningCost, dynamics, model: pin.Model, frames, limit: float,
                 weight: float = SPEED_LIMIT_WEIGHT, margin: float = SPEED_LIMIT_MARGIN):
        super().__init__(base, dynamics, weight)
        if not limit > 0:
            raise ShapeError(f"the touchdown speed limit must be positive, got {limit}.")
        self.model, self.data = model, model.createData()
        self.frames = list(frames)
        self.fids = [model.getFrameId(f) for f in self.frames]
        self.limit, self.margin = float(limit), float(margin)

    def next_margins(self, x_next, derivatives: bool = False):
        return touchdown_speed_margins(self.model, self.data, self.fids, x_next, self.limit, self.margin,
                                       derivatives)


def frame_velocities(model: pin.Model, data, fids, x) -> np.ndarray:
    """(frames, 3): the world-aligned linear velocity of each frame id of ``fids`` at the state x = (q, v) of
    ``model`` (``data`` left with that state's kinematics)."""
    pin.forwardKinematics(model, data, x[:model.nq], x[model.nq:])
    return np.array([pin.getFrameVelocity(model, data, f, _LWA).linear for f in fids])


def touchdown_speed_margins(model: pin.Model, data, fids, x, limit: float, margin: float = SPEED_LIMIT_MARGIN,
                            derivatives: bool = False):
    """(z, ∂z/∂x or None) of the touchdown speed limit at the state x = (q, v) of ``model``: z_f = ((1 − ε) s −
    |ṗ_f|) / s for each frame id of ``fids`` (world-aligned linear velocity ṗ_f, s = ``limit`` m/s, ε = ``margin``),
    its derivative in tangent coordinates (ndx = 2 nv). The one definition the fixed-step penalty
    (:class:`TouchdownSpeedPenalty`) and the events layer's pre-impact limits share."""
    nq, nv = model.nq, model.nv
    q, v = x[:nq], x[nq:]
    p_dot = frame_velocities(model, data, fids, x)
    speed = np.linalg.norm(p_dot, axis=1)
    z = ((1.0 - margin) * limit - speed) / limit
    if not derivatives:
        return z, None
    pin.computeForwardKinematicsDerivatives(model, data, q, v, np.zeros(nv))
    z_x = np.zeros((len(z), 2 * nv))
    pin.updateFramePlacements(model, data)
    for i, f in enumerate(fids):
        # ṗ = R ν (ν the LOCAL linear velocity): d(R ν)/dq = R (∂ν/∂q − [ν]× J_ω), J_ω = ∂ω/∂v (LOCAL); the
        # LOCAL derivatives, since Pinocchio 4.1's LOCAL_WORLD_ALIGNED velocity derivatives ∂/∂q are not these
        # (tests/test_speed_limits.py)
        dv_dq, dv_dv = pin.getFrameVelocityDerivatives(model, data, f, _LOCAL)
        nu = pin.getFrameVelocity(model, data, f, _LOCAL).linear
        R = data.oMf[f].rotation
        direction = p_dot[i] / max(speed[i], 1e-12)
        z_x[i, :nv] = -direction @ R @ (dv_dq[:3] - pin.skew(nu) @ dv_dv[3:]) / limit
        z_x[i, nv:] = -direction @ R @ dv_dv[:3] / limit
    return z, z_x


def actuated_coordinates(B: np.ndarray) -> np.ndarray:
    """The velocity coordinates an actuation matrix B (nv, nu) drives, one per control (its nonzero rows)."""
    return np.array([int(np.flatnonzero(B[:, j])[0]) for j in range(B.shape[1]) if np.any(B[:, j])], dtype=int)


def with_speed_limits(problem: HybridProblem, joint_limits: np.ndarray | None = None,
                      touchdown_limit: float | None = None, weight: float = SPEED_LIMIT_WEIGHT) -> HybridProblem:
    """The same problem with every stage node holding ``joint_limits`` (one per velocity coordinate of the robot,
    nv, inf where there is none) on its state (:class:`StateSpeedPenalty`) and, before each reset and at the last
    node, on its next state (:class:`JointSpeedPenalty`); and the node before each reset holding
    ``touchdown_limit`` (m/s) on the speed of the frames in contact after it (:class:`TouchdownSpeedPenalty`; the
    resets must be :class:`rh_ddp.legged.ImpactReset`). None: that limit is not held."""
    if joint_limits is None and touchdown_limit is None:
        return problem
    touchdown_nodes = {m - 1: problem.nodes[m] for m in problem.reset_steps}
    last = len(problem.nodes) - 1
    limits = None if joint_limits is None else np.asarray(joint_limits, dtype=float)
    held = np.array([], dtype=int) if limits is None else np.flatnonzero(np.isfinite(limits))
    nodes, made = [], {}
    for k, node in enumerate(problem.nodes):
        if node.has_control:
            unseen_next = k in touchdown_nodes or k == last  # a next state no running cost sees
            key = (id(node), k if unseen_next else None)
            if key not in made:  # one new node per old one (and per unseen next state): segments stay segments
                cost = node.cost
                if held.size:
                    state = node.dynamics.state
                    cost = StateSpeedPenalty(cost, state.nq, state.nv, held, limits[held], weight)
                    if unseen_next:
                        cost = JointSpeedPenalty(cost, node.dynamics, held, limits[held], weight)
                if touchdown_limit is not None and k in touchdown_nodes:
                    reset = touchdown_nodes[k].reset
                    cost = TouchdownSpeedPenalty(cost, node.dynamics, reset.model, reset.contact_frames,
                                                 touchdown_limit, weight)
                made[key] = StageNode(node.dynamics, cost, node.control_bounds)
            node = made[key]
        nodes.append(node)
    return problem.with_nodes(nodes)


def joint_speed_ratio(xs: np.ndarray, nq: int, joint_limits: np.ndarray) -> float:
    """max_k,j |v_k,j| / w_j over the states xs (..., nx) and the coordinates with a finite limit (nan if none)."""
    limits = np.asarray(joint_limits, dtype=float)
    held = np.flatnonzero(np.isfinite(limits))
    if not held.size:
        return float("nan")
    v = np.asarray(xs)[..., nq:][..., held]
    with np.errstate(invalid="ignore"):
        return float(np.nanmax(np.abs(v) / limits[held])) if np.isfinite(v).any() else float("nan")


def touchdown_speeds(model: pin.Model, xs: np.ndarray, reset_steps, frames_of) -> np.ndarray:
    """The largest foot speed (m/s) at each touchdown of each rollout: xs (b, n+1, nx), ``frames_of(j)`` the frames
    in contact after reset j. (b, resets); nan where a rollout is not finite."""
    data = model.createData()
    fids = [[model.getFrameId(f) for f in frames_of(j)] for j in range(len(reset_steps))]
    out = np.full((len(xs), len(reset_steps)), np.nan)
    for i, rollout in enumerate(xs):
        for j, m in enumerate(reset_steps):
            x = rollout[m]
            if not np.all(np.isfinite(x)):
                continue
            out[i, j] = float(np.linalg.norm(frame_velocities(model, data, fids[j], x), axis=1).max())
    return out
