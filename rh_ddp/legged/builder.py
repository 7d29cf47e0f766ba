"""The problem builder: a legged robot through a contact schedule of uncertain impacts (:class:`Impact`,
:func:`legged_gait_problem`, :func:`legged_problem` for one impact), with its modes, resets, costs and touchdown
conditions."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pinocchio as pin

from ..errors import DisturbanceSetError, ProblemDefinitionError, ShapeError
from ..integrators import DEFAULT_INTEGRATOR
from ..problem import DisturbanceSet, HybridProblem, ResetEvent, StepConstraint, as_finite_array
from .contacts import BAUMGARTE_OMEGA
from .costs import FrameTranslationTerm, ManifoldRunningCost, ManifoldTerminalCost
from .disturbances import Relabelling
from .dynamics import ContactDynamics
from .impact import ContactHeightConstraint, ImpactReset
from .model import frame_id, has_free_flyer
from .robot import load_robot
from .state import MultibodyState


def _weight(value, size: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return float(arr) * np.eye(size)
    if arr.ndim == 1:
        return np.diag(as_finite_array(arr, (size,), name))
    return as_finite_array(arr, (size, size), name)


@dataclass(frozen=True, eq=False)  # holds arrays: compared by identity
class Impact:
    """One touchdown of a contact schedule (:func:`legged_gait_problem`): at step ``step`` (m) the frames
    ``frames`` strike the ground, x_{m+1} = P(x_m; d) onto the contacts ``after`` (a frame in contact before it and
    not in ``after`` lifts off at that instant), with d in the box [d_lower, d_upper] acting through
    ``disturbance`` (:class:`VelocityDisturbance` or :class:`DisturbanceFunction`), independently of the other
    impacts' d.

    - ``touchdown_constraint``: the frames' height at x_m equals the ground (a StepConstraint; with
      :func:`legged_gait_problem`'s ``level_soles``, flat soles also lie level); default: when m ≥ 2 (m ≥ 1 under
      the semi-implicit step, whose x_1 depends on u_0).
    - ``swing_height``: the frames' height at mid-swing, the step halfway between their lift-off (step 0 for a frame
      that starts off the ground) and m, equals the ground plus this; None: no such condition. Without it a foot
      that lifted off may glide along the ground to its touchdown.
    - ``relabel`` with ``after_relabel`` (the labels of ``after`` after it): a relabelling at the impact (the
      walker's swap of stance and swing leg).
    """

    step: int
    frames: tuple
    after: tuple
    disturbance: object
    d_lower: object
    d_upper: object
    touchdown_constraint: bool | None = None
    swing_height: float | None = None
    relabel: Relabelling | None = None
    after_relabel: tuple | None = None

    @property
    def after_labels(self) -> list:
        """The contacts after the impact as the mode after it names them (after the relabelling)."""
        return list(self.after if self.after_relabel is None else self.after_relabel)


def legged_problem(robot, contacts_before: Sequence[str], contacts_after: Sequence[str],
                   impact_frames: Sequence[str], *, disturbance, d_lower, d_upper, reset_step: int,
                   relabel: Relabelling | None = None, contacts_after_relabel: Sequence[str] | None = None,
                   touchdown_constraint: bool | None = None, **kwargs) -> HybridProblem:
    """A hybrid problem for a legged robot with one uncertain impact at step ``reset_step`` (m): the
    :func:`legged_gait_problem` of one :class:`Impact` (``impact_frames`` touching down onto ``contacts_after``,
    D = box [d_lower, d_upper] through ``disturbance``; ``contacts_after_relabel``: the labels of
    ``contacts_after`` after ``relabel``). The other keywords are :func:`legged_gait_problem`'s."""
    impact = Impact(reset_step, tuple(impact_frames), tuple(contacts_after), disturbance, d_lower, d_upper,
                    touchdown_constraint=touchdown_constraint, relabel=relabel,
                    after_relabel=None if contacts_after_relabel is None else tuple(contacts_after_relabel))
    return legged_gait_problem(robot, contacts_before, [impact], **kwargs)


def legged_gait_problem(robot, contacts_before: Sequence[str], impacts: Sequence[Impact], *, x0, horizon: int,
                        dt: float, robust: bool = True, projection: str = "keep",
                        Q=0.0, R=1e-3, Qf=1.0, x_ref=None, u_ref=None, frame_targets=(), terminal_frame_targets=(),
                        running_cost=None, terminal_cost=None, anchors_before="x0", anchors_after=None,
                        ground_height: float = 0.0, baumgarte_omega: float = BAUMGARTE_OMEGA, actuation=None,
                        floating_base: bool = True, contact_type: str = "3d",
                        integrator: str = DEFAULT_INTEGRATOR, level_soles: bool = False) -> HybridProblem:
    """A hybrid problem for a legged robot through a contact schedule: ``impacts`` (:class:`Impact`, in increasing
    order of step), each uncertain with its own D; the scenario tree has Π 2^nd_j leaves (one per combination of
    the boxes' corners) and :func:`rh_ddp.solver.solve` plans over it.

    - ``robot``: a URDF path, an example-robot-data name, or a :class:`RobotModel`/``pin.Model``.
    - modes: :class:`ContactDynamics`, with ``contacts_before`` before the first impact (anchored where those
      frames are in x0, or ``anchors_before`` given / ``None`` for the velocity-level mode), then each impact's
      ``after``. After the first impact the anchors are, by default, where the contacts are at
      q_1 = integrate(q0, Δt v0) when m = 1 under the explicit ``integrator`` "euler" (the touchdown is then fixed
      by x0), else velocity-level (K_p = 0, the contacts stay where they touched down); after the later impacts,
      velocity-level. ``integrator``: the Euler step of every mode (:class:`ContactDynamics`).
    - resets: :class:`ImpactReset` onto each impact's ``after``, with its disturbance and D = box (``robust=False``:
      D = {0} at every impact, HS-DDP's problem).
    - each impact's touchdown and swing-height conditions (:class:`Impact`) against ``ground_height``.
    - costs: ``running_cost``/``terminal_cost`` objects, or :class:`ManifoldRunningCost`/:class:`ManifoldTerminalCost`
      from Q, R, Qf (scalars, diagonals or matrices; Q and Qf in the tangent space, ndx), x_ref (default: the
      robot's "standing" reference at rest), u_ref, and ``frame_targets``/``terminal_frame_targets``: sequences of
      (frame, target xyz, weight).
    - ``contact_type``: "3d", "6d" or "planar_xz" (rows x and z of point contacts, world axes, for planar robots;
      ``robots/two_link_walker.py`` builds the two-link walker this way).
    - contact forces are unconstrained; :func:`with_contact_force_limits` holds them.
    - ``level_soles`` (``contact_type`` "6d"): each touchdown condition also holds the touching-down soles level
      (:class:`ContactHeightConstraint`); off, a flat contact holds its sole at whatever tilt it touches down with.
    """
    if level_soles and contact_type != "6d":
        raise ProblemDefinitionError(f"level_soles holds flat soles level: it needs contact_type '6d', got "
                                     f"{contact_type!r}.")
    rm = load_robot(robot, floating_base=floating_base)
    model = rm.model
    state = MultibodyState(model)
    impacts = list(impacts)
    if not impacts:
        raise ProblemDefinitionError("a legged problem needs at least one impact.")
    for group in [contacts_before] + [f for imp in impacts for f in (imp.frames, imp.after, imp.after_relabel or ())]:
        for f in group:
            frame_id(model, f)
    x0 = as_finite_array(x0, (state.nx,), f"x0 (nq + nv = {model.nq} + {model.nv})")
    if has_free_flyer(model):
        quat = x0[3:7]
        if abs(np.linalg.norm(quat) - 1.0) > 1e-6:
            raise ShapeError(f"x0's base quaternion (x0[3:7]) must have unit norm, got norm {np.linalg.norm(quat):.6g}.")
    last = 0
    for j, imp in enumerate(impacts):
        which = "" if len(impacts) == 1 else f" of impact {j}"
        missing = [f for f in imp.frames if f not in imp.after]
        if missing:
            raise ProblemDefinitionError(f"impact frame(s) {missing}{which} must be among the contacts after the impact.")
        m = int(imp.step)
        if m != imp.step or not max(1, last + 1) <= m < int(horizon):
            order = "" if j == 0 else f" after the previous impact's {last}"
            raise ProblemDefinitionError(f"the reset step m{which} must be an integer with 1 <= m < n = {horizon}"
                                         f"{order}, got {imp.step}.")
        last = m
        if imp.swing_height is not None and not imp.swing_height > 0:
            raise ProblemDefinitionError(f"the swing height{which} must be positive, got {imp.swing_height}.")

    common = dict(dt=dt, actuation=actuation, baumgarte_omega=baumgarte_omega, contact_type=contact_type,
                  integrator=integrator)
    if isinstance(anchors_before, str) and anchors_before == "x0":
        modes = [ContactDynamics.anchored_at(model, contacts_before, x0, **common)]
    else:
        modes = [ContactDynamics(model, contacts_before, anchors=anchors_before, **common)]
    resets = []
    for j, imp in enumerate(impacts):
        D = DisturbanceSet.box(imp.d_lower, imp.d_upper)
        if D.nd != imp.disturbance.nd:
            raise DisturbanceSetError(f"the disturbance box{'' if len(impacts) == 1 else f' of impact {j}'} has "
                                      f"dimension {D.nd}, the disturbance map takes {imp.disturbance.nd}.")
        if not robust:
            D = DisturbanceSet.nominal(D.nd)
        if j == 0 and anchors_after is None and imp.step == 1 and integrator == "euler":
            x1 = np.concatenate([pin.integrate(model, x0[:model.nq], dt * x0[model.nq:]), x0[model.nq:]])
            x1 = x1 if imp.relabel is None else imp.relabel.apply(x1)
            modes.append(ContactDynamics.anchored_at(model, imp.after_labels, x1, **common))
        else:
            modes.append(ContactDynamics(model, imp.after_labels, anchors=anchors_after if j == 0 else None, **common))
        reset = ImpactReset(model, imp.after, imp.disturbance, relabel=imp.relabel, projection_frames=imp.after_labels,
                            projection=projection, contact_type=contact_type)
        resets.append(ResetEvent(int(imp.step), reset, D))

    nu = modes[0].nu
    if x_ref is None:
        x_ref = np.concatenate([rm.reference("standing"), np.zeros(model.nv)])
    if running_cost is None:
        terms = [FrameTranslationTerm(model, f, t, w) for f, t, w in frame_targets]
        running_cost = ManifoldRunningCost(state, _weight(Q, state.ndx, "Q"), _weight(R, nu, "R"), x_ref, u_ref, terms)
    if terminal_cost is None:
        terms = [FrameTranslationTerm(model, f, t, w) for f, t, w in terminal_frame_targets]
        terminal_cost = ManifoldTerminalCost(state, _weight(Qf, state.ndx, "Qf"), x_ref, terms)
    return HybridProblem.from_schedule(x0=x0, dynamics=modes, running_cost=running_cost, terminal_cost=terminal_cost,
                                       horizon=horizon, resets=resets,
                                       constraints=_schedule_constraints(model, contacts_before, impacts,
                                                                         ground_height, integrator,
                                                                         level_soles=level_soles))


def _schedule_constraints(model: pin.Model, contacts_before: Sequence[str], impacts: Sequence[Impact],
                          ground_height: float, integrator: str = DEFAULT_INTEGRATOR,
                          level_soles: bool = False) -> list[StepConstraint]:
    """Each impact's touchdown condition at x_m and swing-height condition at mid-swing (:class:`Impact`). A frame's
    swing starts where it last left the contacts (the impact whose ``after`` dropped it) or at step 0. By default
    the touchdown is a condition wherever the controls move x_m's configuration: m ≥ 2, and m = 1 under the
    semi-implicit step (under the explicit one x_1's configuration is x0's to follow). ``level_soles`` (flat, 6-D
    contacts): the touchdown condition also holds each touching-down sole level (:class:`ContactHeightConstraint`)."""
    constraints, in_contact, lifted_at = [], set(contacts_before), {}
    first = 1 if integrator == "semi_implicit" else 2
    for imp in impacts:
        touchdown = imp.step >= first if imp.touchdown_constraint is None else imp.touchdown_constraint
        if touchdown and imp.frames:
            constraints.append(StepConstraint(imp.step, ContactHeightConstraint(
                model, imp.frames, ground_height, level=imp.frames if level_soles else ())))
        if imp.swing_height is not None:
            by_step = {}
            for f in imp.frames:
                by_step.setdefault((lifted_at.get(f, 0) + imp.step) // 2, []).append(f)
            for k, frames in sorted(by_step.items()):
                if 0 < k < imp.step:
                    constraints.append(StepConstraint(k, ContactHeightConstraint(model, frames,
                                                                                 ground_height + imp.swing_height)))
        after = set(imp.after)
        for f in in_contact - after:
            lifted_at[f] = imp.step
        in_contact = set(imp.after_labels)
    constraints.sort(key=lambda c: c.step)
    return constraints
