r"""The hybrid optimal-control problem of the paper, eqs. (1)–(3).

.. math::

    x_{k+1} = f(x_k, u_k) \quad (k \ne m), \qquad x_{m+1} = P(x_m; d), \qquad d \in \mathcal D = \mathrm{conv}\{d_1..d_v\}

    J(x_0, u_{0:n-1}; d) = \sum_{k=0, k \ne m}^{n-1} l(x_k, u_k) + l_f(x_n)                    \quad (2)

and the solver seeks :math:`\min_{u_{0:m}} \max_{d \in \mathcal D} \min_{u_{m+1:n-1}} J` (3).

What a problem *is* lives here, in the Crocoddyl manner: the models (a :class:`DynamicsModel` for each
continuous mode, a :class:`ResetModel` for each impact, in :mod:`rh_ddp.models`; costs in :mod:`rh_ddp.costs`; the
:class:`DisturbanceSet`, in :mod:`rh_ddp.disturbance_set`; all re-exported here) and the horizon as a sequence of nodes, a :class:`StageNode` (dynamics and stage cost, with a control) or a
:class:`ResetNode` (a reset map and its disturbance set, without a control), plus the terminal cost. Nodes are data:
the step taken at each node kind, scratch space and iteration state belong to the solvers, and this module imports
none of them. Models are stateless: the same input gives the same output, which
keeps solves reproducible.

Conventions: trajectories are stacked over nodes, ``xs`` (n+1, nx), ``us`` (n, nu). The control stored at a reset
node has no effect (a reset takes no input, and eq. (2) drops the stage cost at k = m); solvers keep it at zero.
A disturbance scenario is one d per reset node, concatenated in node order.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# the models, the disturbance set and the array check, re-exported: ``from rh_ddp.problem import ...`` keeps working
from .arrays import as_finite_array
from .disturbance_set import DisturbanceSet
from .errors import DisturbanceSetError, ProblemDefinitionError, ShapeError
from .initial_state_box import InitialStateBox
from .models import AffineReset, DynamicsModel, LinearDynamics, ResetModel, ShiftedReset, keeps_methods
from .state import EuclideanState


class StateConstraint:
    """An equality g(x) = 0 on one state, with its Jacobian g_x (ng, nx); e.g. the swing foot's height at touchdown."""

    ng: int

    def value(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class LinearStateConstraint(StateConstraint):
    """g(x) = G x − h."""

    def __init__(self, G, h=None):
        self.G = as_finite_array(G, (None, None), "constraint matrix G")
        self.ng = self.G.shape[0]
        self.h = np.zeros(self.ng) if h is None else as_finite_array(h, (self.ng,), "constraint offset h")

    def value(self, x):
        return self.G @ x - self.h

    def jacobian(self, x):
        return self.G


@dataclass
class StepConstraint:
    """g(x_step) = 0: at a reset step m it is a switching-surface condition on the pre-reset state x_m; at step n,
    a terminal equality. Handled by an augmented Lagrangian (see :mod:`rh_ddp.constraints`)."""

    step: int
    constraint: StateConstraint


@dataclass
class ResetEvent:
    """A time-triggered reset in a schedule (the paper's m): x_{m+1} = reset.apply(x_m, d), d in ``disturbances``.

    Only :meth:`HybridProblem.from_schedule` reads it; the problem itself is a sequence of nodes."""

    step: int
    reset: ResetModel
    disturbances: DisturbanceSet


# -- nodes -----------------------------------------------------------------------------------------------------------
class ControlBounds:
    """Box limits on a node's control, ``lower <= u <= upper`` elementwise (an actuator's torque limits).

    ``lower`` and ``upper`` are numbers or arrays of nu numbers; -inf / +inf leave a component unbounded. Both
    solvers hold them the way Box-DDP does (:mod:`rh_ddp.riccati`): every rollout clamps its controls to the box,
    and the control step of each backward step is the box-constrained QP."""

    def __init__(self, lower, upper):
        self.lower = _bound_array(lower, "the lower control bound")
        self.upper = _bound_array(upper, "the upper control bound")

    @classmethod
    def symmetric(cls, limit) -> "ControlBounds":
        """|u_i| <= limit_i (a number for every component, or one per component)."""
        lim = _bound_array(limit, "the control limit")
        if np.any(lim <= 0):
            raise ProblemDefinitionError(f"a control limit must be positive, got {_show(lim)}.")
        return cls(-lim, lim)

    def for_nu(self, nu: int, where: str) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) as arrays of nu, checked: the sizes fit and lower <= upper."""
        out = []
        for name, b in (("lower", self.lower), ("upper", self.upper)):
            if b.ndim == 0:
                b = np.full(nu, float(b))
            if b.shape != (nu,):
                raise ProblemDefinitionError(f"the {name} control bound {where} has {b.size} entries; the controls "
                                             f"have nu = {nu}.")
            out.append(b)
        lower, upper = out
        if np.any(lower > upper):
            i = int(np.flatnonzero(lower > upper)[0])
            raise ProblemDefinitionError(f"control bound {where}: component {i} has lower {lower[i]:g} above upper "
                                         f"{upper[i]:g}.")
        return lower, upper

    def __repr__(self) -> str:
        return f"ControlBounds({_show(self.lower)}, {_show(self.upper)})"


def _bound_array(value, name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ProblemDefinitionError(f"{name} must be a number or an array of numbers, got "
                                     f"{type(value).__name__}.") from None
    if arr.ndim > 1:
        raise ProblemDefinitionError(f"{name} must be a number or a 1-D array, got shape {arr.shape}.")
    if np.any(np.isnan(arr)):
        raise ProblemDefinitionError(f"{name} contains NaN.")
    return arr


def _show(a: np.ndarray) -> str:
    return f"{float(a):g}" if a.ndim == 0 else "[" + ", ".join(f"{v:g}" for v in a) + "]"


class StageNode:
    """Node k of the horizon with a control: x_{k+1} = dynamics.step(x_k, u_k), stage cost l(x_k, u_k), and
    optionally box limits on u_k (:class:`ControlBounds`).

    Consecutive stage nodes that share one node object form a *segment*, on which derivatives, costs and the
    Riccati recursion are evaluated stacked over time (one call, not one per step)."""

    has_control = True

    def __init__(self, dynamics: DynamicsModel, cost, control_bounds: ControlBounds | None = None):
        self.dynamics = dynamics
        self.cost = cost
        if control_bounds is not None and not isinstance(control_bounds, ControlBounds):
            raise ProblemDefinitionError(f"control_bounds must be a ControlBounds (or None), got "
                                         f"{type(control_bounds).__name__}.")
        self.control_bounds = control_bounds

    def propagate(self, X: np.ndarray, U: np.ndarray, D: np.ndarray) -> np.ndarray:
        """x_{k+1} for the rows of X (b, nx) under the controls U (b, nu); D (this node takes none) is ignored."""
        return self.dynamics.step_batch(X, U)

    def __repr__(self) -> str:
        return f"StageNode({type(self.dynamics).__name__}, {type(self.cost).__name__})"


class ResetNode:
    """Node k of the horizon without a control: the impact x_{k+1} = reset.apply(x_k; d), d in ``disturbances``.

    Its stage cost is zero (eq. 2 drops k = m) and the control stored at k is zero by convention (stacked
    trajectories keep a row for every node). A disturbance scenario holds one d for each reset node."""

    has_control = False

    def __init__(self, reset: ResetModel, disturbances: DisturbanceSet):
        self.reset = reset
        self.disturbances = disturbances

    def propagate(self, X: np.ndarray, U: np.ndarray, D: np.ndarray) -> np.ndarray:
        """x_{k+1} for the rows of X (b, nx) under this reset's disturbances D (b, nd); U is ignored."""
        return self.reset.apply_batch(X, D)

    def vertex_offsets(self, d_w: np.ndarray) -> np.ndarray:
        """δd_i = d_i − d_w over this node's vertices, d_w its part of the linearisation scenario (one zero row
        for D = {0}: the nominal update, eq. 11)."""
        V = self.disturbances.vertices
        return V - d_w if V.shape[0] > 1 else np.zeros((1, V.shape[1]))

    def __repr__(self) -> str:
        return f"ResetNode({type(self.reset).__name__}, {self.disturbances.num_vertices} vertices)"


@dataclass(frozen=True)
class Segment:
    """Nodes lo..hi-1 of a problem, all the same node object (one reset node is a segment of length 1);
    ``columns`` is the slice of a disturbance scenario this segment reads (empty for stage nodes)."""

    lo: int
    hi: int
    node: StageNode | ResetNode
    columns: slice = field(default_factory=lambda: slice(0, 0))


#: The node kinds every solver knows: a node of a new type derives from one of them (docs/extending.md).
NODE_KINDS = (StageNode, ResetNode)


def unsupported_node(node, k: int | None = None) -> ProblemDefinitionError:
    """The one sentence with which a problem and every solver refuse a node of no known kind."""
    where = "a node" if k is None else f"node {k}"
    return ProblemDefinitionError(
        f"{where} is a {type(node).__name__}, not a node kind the solvers know: a node must be a StageNode (with a "
        f"control) or a ResetNode (an impact, without), or derive from one (docs/extending.md).")


def _as_node_list(nodes) -> list:
    nodes = list(nodes)
    for k, node in enumerate(nodes):
        if not isinstance(node, NODE_KINDS):
            raise unsupported_node(node, k)
    return nodes


def _split_at(segments: list[Segment], steps: set) -> list[Segment]:
    """The segments with each run of stage nodes cut at the given steps (a constraint's step inside a run starts a
    segment there, so that a backward pass adds the constraint's term to V at that step, between two sweeps)."""
    out = []
    for seg in segments:
        lo = seg.lo
        for k in sorted(s for s in steps if seg.lo < s < seg.hi and seg.node.has_control):
            out.append(Segment(lo, k, seg.node))
            lo = k
        out.append(Segment(lo, seg.hi, seg.node, seg.columns) if lo != seg.lo else seg)
    return out


class HybridProblem:
    r"""x0, a horizon of nodes (each a :class:`StageNode` or a :class:`ResetNode`), the terminal cost and the step
    constraints: Crocoddyl's shooting problem, in which an impact is just a node without a control.

    ``nodes[k]`` takes x_k to x_{k+1}, so the horizon n is ``len(nodes)``; trajectories are stacked over nodes,
    xs (n+1, nx), us (n, nu) (zero at reset nodes). A *disturbance scenario* is one d for each reset node,
    concatenated in node order into a vector of length ``nd``; :attr:`disturbance_set` is the set of scenarios
    (the product of the reset nodes' sets). :meth:`from_schedule` builds the node list from the paper's way of
    writing a problem: modes, a running cost and reset steps. ``x0_box`` (an
    :class:`rh_ddp.initial_state_box.InitialStateBox`, or None) makes x0 uncertain: the robot starts at x0 ⊕ δ, δ in
    the box, under the same laws (:meth:`with_x0_box`; a box of zero width is none).
    """

    def __init__(self, x0, nodes, terminal_cost, constraints=(), x0_box=None):
        self.nodes = _as_node_list(nodes)
        if not self.nodes:
            raise ProblemDefinitionError("the horizon n must be a positive integer, got 0 nodes.")
        self.terminal_cost = terminal_cost
        self.constraints = list(constraints)
        stages = [node for node in self.nodes if node.has_control]
        if not stages:
            raise ProblemDefinitionError("a problem needs at least one node with a control (a StageNode).")
        first = stages[0].dynamics
        nx, nu = first.nx, first.nu
        self.state = first.state if first.state is not None else EuclideanState(nx)
        self._nx, self._nu = nx, nu
        self.segments: list[Segment] = []
        col = 0
        for k, node in enumerate(self.nodes):
            if node.has_control:
                if (node.dynamics.nx, node.dynamics.nu) != (nx, nu):
                    raise ProblemDefinitionError(
                        f"the dynamics at step {k} have (nx, nu) = ({node.dynamics.nx}, {node.dynamics.nu}), "
                        f"those at step 0 have ({nx}, {nu}).")
                check = getattr(node.cost, "check_dimensions", None)
                if check is not None and (not self.segments or self.segments[-1].node is not node):
                    check(nx, nu)
                if self.segments and self.segments[-1].node is node:
                    last = self.segments[-1]
                    self.segments[-1] = Segment(last.lo, k + 1, node)
                else:
                    self.segments.append(Segment(k, k + 1, node))
            else:
                if node.reset.nx != nx:
                    raise ProblemDefinitionError(f"the reset at step {k} maps nx = {node.reset.nx}, dynamics have {nx}.")
                if node.reset.nd != node.disturbances.nd:
                    raise DisturbanceSetError(
                        f"the reset at step {k} takes a disturbance of dimension {node.reset.nd}, "
                        f"its disturbance set has dimension {node.disturbances.nd}.")
                self.segments.append(Segment(k, k + 1, node, slice(col, col + node.disturbances.nd)))
                col += node.disturbances.nd
        self.nd = col
        self.segments = _split_at(self.segments, {c.step for c in self.constraints})
        self.reset_steps = [k for k, node in enumerate(self.nodes) if not node.has_control]
        self.u_bounds = self._stack_control_bounds()  # (lower, upper) stacked over nodes, or None
        self.x0 = as_finite_array(x0, (nx,), "x0")
        for c in self.constraints:
            if not (0 <= c.step <= self.horizon):
                raise ProblemDefinitionError(
                    f"a constraint's step {c.step} must satisfy 0 <= step <= n = {self.horizon}.")
        check = getattr(terminal_cost, "check_dimensions", None)
        if check is not None:
            check(nx, nu)
        if x0_box is not None and not isinstance(x0_box, InitialStateBox):
            raise ProblemDefinitionError(f"x0_box must be an InitialStateBox (or None), got {type(x0_box).__name__}.")
        if x0_box is not None and x0_box.ndx != self.ndx:
            raise ProblemDefinitionError(f"the initial-state box has {x0_box.ndx} components; the state's tangent "
                                         f"space has ndx = {self.ndx}.")
        #: the initial-state uncertainty (:mod:`rh_ddp.initial_state_box`), None when x0 is known
        self.x0_box = x0_box if x0_box is not None and len(x0_box.free) else None

    @classmethod
    def from_schedule(cls, x0, dynamics, running_cost, terminal_cost, horizon: int, resets=(), constraints=(),
                      control_bounds: ControlBounds | None = None) -> "HybridProblem":
        """The problem of eqs. (1)–(3) as the paper writes it: ``horizon`` steps, a reset at each
        ``ResetEvent.step`` (increasing), ``dynamics`` one model for every mode or one per mode (len(resets) + 1,
        mode j running between reset j-1 and reset j), one running cost at every step that has a control, and
        ``control_bounds`` (if given) on every control."""
        resets = list(resets)
        if isinstance(dynamics, DynamicsModel):
            modes = [dynamics] * (len(resets) + 1)
        else:
            modes = list(dynamics)
            if len(modes) != len(resets) + 1:
                raise ProblemDefinitionError(
                    f"{len(resets)} reset(s) need {len(resets) + 1} dynamics models, got {len(modes)}.")
        if isinstance(horizon, bool) or int(horizon) != horizon or horizon < 1:
            raise ProblemDefinitionError(f"the horizon n must be a positive integer, got {horizon}.")
        horizon = int(horizon)
        last = -1
        for ev in resets:
            if not (0 <= ev.step < horizon):
                raise ProblemDefinitionError(f"the reset step m = {ev.step} must satisfy 0 <= m < n = {horizon}.")
            if ev.step <= last:
                raise ProblemDefinitionError("resets must be in increasing order of step, one per step.")
            last = ev.step
        stage_nodes = {}  # one node object per mode, so that a mode's steps form one segment
        nodes, j = [], 0
        at = {ev.step: ev for ev in resets}
        for k in range(horizon):
            if k in at:
                nodes.append(ResetNode(at[k].reset, at[k].disturbances))
                j += 1
            else:
                node = stage_nodes.get(j)
                if node is None:
                    node = stage_nodes[j] = StageNode(modes[j], running_cost, control_bounds)
                nodes.append(node)
        return cls(x0, nodes, terminal_cost, constraints)

    # -- sizes -------------------------------------------------------------------------------------------------
    @property
    def horizon(self) -> int:
        return len(self.nodes)

    @property
    def nx(self) -> int:
        return self._nx

    @property
    def nu(self) -> int:
        return self._nu

    @property
    def ndx(self) -> int:
        """Dimension of the tangent space, in which gains, Jacobians and value derivatives live."""
        return self.state.ndx

    @property
    def modes(self) -> list[DynamicsModel]:
        """The continuous modes: the dynamics of each run of stage nodes, in time order (mode j runs between the
        j-th and the (j+1)-th reset node)."""
        # a constraint step splits no mode, nor does a node that differs only in its cost (a limit at one step)
        runs = [seg.node for i, seg in enumerate(self.segments) if seg.node.has_control
                and not (i > 0 and self.segments[i - 1].node.has_control
                         and self.segments[i - 1].node.dynamics is seg.node.dynamics)]
        return [node.dynamics for node in runs]

    # -- resets and disturbances -------------------------------------------------------------------------------
    @property
    def reset_segments(self) -> list[Segment]:
        return [seg for seg in self.segments if not seg.node.has_control]

    def reset_schedule(self) -> list[ResetEvent]:
        """The reset nodes as :meth:`from_schedule` takes them: ResetEvent(step, reset, disturbances), in time order."""
        return [ResetEvent(seg.lo, seg.node.reset, seg.node.disturbances) for seg in self.reset_segments]

    def reset_node(self, index: int = 0) -> ResetNode:
        """The ``index``-th reset node in time (ProblemDefinitionError if the problem has fewer)."""
        resets = self.reset_segments
        if not -len(resets) <= index < len(resets):
            raise ProblemDefinitionError(f"the problem has {len(resets)} reset node(s), no reset number {index}.")
        return resets[index].node

    @property
    def uncertain_resets(self) -> list[Segment]:
        """The reset segments whose disturbance set has more than one vertex."""
        return [seg for seg in self.reset_segments if seg.node.disturbances.num_vertices > 1]

    @property
    def disturbed_resets(self) -> list[Segment]:
        """The reset segments that read components of a disturbance scenario: the uncertain ones and those whose
        set is one point (an impact planned as it comes in a schedule of several, its box of zero width)."""
        return [seg for seg in self.reset_segments if seg.columns.stop > seg.columns.start]

    @property
    def disturbance_set(self) -> "DisturbanceSet | None":
        """The set of disturbance scenarios: the product of the reset nodes' sets (None without a reset node)."""
        sets = [seg.node.disturbances for seg in self.reset_segments]
        if not sets:
            return None
        if len(sets) == 1:
            return sets[0]
        return DisturbanceSet.product(sets)

    def scenario_vertices(self) -> np.ndarray:
        """The vertices of :attr:`disturbance_set` (v, nd), or one empty scenario (1, 0) without a reset node."""
        D = self.disturbance_set
        return np.zeros((1, 0)) if D is None else D.vertices

    # -- derived problems --------------------------------------------------------------------------------------
    def _replace_reset(self, index: int, make) -> "HybridProblem":
        self.reset_node(index)  # ProblemDefinitionError naming how many reset nodes there are
        seg = self.reset_segments[index]
        nodes = list(self.nodes)
        nodes[seg.lo] = make(seg.node)
        return self.with_nodes(nodes)

    def with_disturbances(self, disturbances: DisturbanceSet, reset: int = 0) -> "HybridProblem":
        """The same problem with another disturbance set at one reset node (``DisturbanceSet.nominal`` gives
        HS-DDP's problem)."""
        return self._replace_reset(reset, lambda node: ResetNode(node.reset, disturbances))

    def nominal(self) -> "HybridProblem":
        """The same problem with D = {0} at every reset node and x0 known (no initial-state box): HS-DDP's
        problem."""
        nodes = [node if node.has_control else ResetNode(node.reset, DisturbanceSet.nominal(node.disturbances.nd))
                 for node in self.nodes]
        return HybridProblem(self.x0, nodes, self.terminal_cost, self.constraints)

    def with_fixed_disturbance(self, d, reset: int = 0) -> "HybridProblem":
        """The problem in which the disturbance at one reset node is known to be ``d``: its reset shifted by d,
        D = {0}."""
        return self._replace_reset(reset, lambda node: ResetNode(ShiftedReset(node.reset, d),
                                                                 DisturbanceSet.nominal(node.disturbances.nd)))

    def _stack_control_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(lower, upper), each (n, nu), of every node (±inf where a node has none, reset nodes included); None
        when no node has bounds."""
        if all(seg.node.control_bounds is None for seg in self.segments if seg.node.has_control):
            return None
        lower = np.full((self.horizon, self.nu), -np.inf)
        upper = np.full((self.horizon, self.nu), np.inf)
        for seg in self.segments:
            if seg.node.has_control and seg.node.control_bounds is not None:
                where = f"at step {seg.lo}" if seg.hi == seg.lo + 1 else f"at steps {seg.lo}..{seg.hi - 1}"
                lower[seg.lo:seg.hi], upper[seg.lo:seg.hi] = seg.node.control_bounds.for_nu(self.nu, where)
        return lower, upper

    def with_stage_nodes(self, make) -> "HybridProblem":
        """The same problem with each stage node replaced by ``make(node)`` (a node, or None to keep it), called once
        per distinct node, so that a mode's steps, which share one node, stay one segment."""
        nodes, made = [], {}
        for node in self.nodes:
            if node.has_control:
                if id(node) not in made:
                    made[id(node)] = make(node) or node
                node = made[id(node)]
            nodes.append(node)
        return self.with_nodes(nodes)

    def with_control_bounds(self, bounds: ControlBounds | None) -> "HybridProblem":
        """The same problem with ``bounds`` on every control (None removes them)."""
        return self.with_stage_nodes(lambda node: StageNode(node.dynamics, node.cost, bounds))

    def with_x0(self, x0) -> "HybridProblem":
        return HybridProblem(x0, self.nodes, self.terminal_cost, self.constraints, self.x0_box)

    def with_nodes(self, nodes, constraints=None) -> "HybridProblem":
        """The same x0, terminal cost, initial-state box and (unless given) step constraints over other nodes."""
        return HybridProblem(self.x0, nodes, self.terminal_cost,
                             self.constraints if constraints is None else constraints, self.x0_box)

    def with_x0_box(self, box: "InitialStateBox | None") -> "HybridProblem":
        """The same problem with the initial-state uncertainty ``box`` (:mod:`rh_ddp.initial_state_box`; None: x0
        known)."""
        return HybridProblem(self.x0, self.nodes, self.terminal_cost, self.constraints, box)

    def start_states(self, deltas) -> np.ndarray:
        """x0 ⊕ δ for each row of ``deltas`` (b, ndx), (b, nx)."""
        deltas = np.atleast_2d(np.asarray(deltas, dtype=float))
        return np.array([self.state.integrate(self.x0, d) for d in deltas]).reshape(len(deltas), self.nx)
