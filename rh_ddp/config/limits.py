"""``[limits]`` resolved against the robot (:func:`read_limits`): the torque box on every control, each limit's value
and where it came from (the config, the URDF, the robot's known actuators), and the joint-speed limit of every
velocity coordinate; refused before anything is solved where the task cannot hold its initial stance."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..legged import actuation_matrix, robot_weight, static_torque_ratio
from ..problem import ControlBounds
from .sections import LimitsSection

__all__ = ["ResolvedLimits", "read_limits"]


def read_limits(doc: dict, source: str, robot, contacts, x0) -> "ResolvedLimits":
    """[limits], read and resolved (the torque box on every control, None when off), checked before
    anything is solved against what the task cannot do without: holding the initial stance, when the robot starts
    at rest on it."""
    limits, table = LimitsSection.read(doc, source)
    model, before = robot.model, contacts.section.before
    at_rest = not np.any(x0[model.nq:])
    if limits.contact_forces and limits.min_normal_force > 0 and before and at_rest:
        # at rest on level ground the normal forces carry the weight and nothing more: k contacts each pushing at
        # least f_min need k f_min <= m g
        weight = robot_weight(model)
        if len(before) * limits.min_normal_force > weight * (1.0 + 1e-9):
            table.fail(f"[limits] min_normal_force = {limits.min_normal_force:g} N: the {len(before)} contacts of the "
                       f"initial stance ({', '.join(before)}) each pushing that hard carry "
                       f"{len(before) * limits.min_normal_force:.4g} N, more than the robot's weight "
                       f"({weight:.4g} N), which is all they carry at rest: no plan can meet it from x0")
    nu = robot.nu
    B = actuation_matrix(model, robot.actuated)
    rows_of = [np.flatnonzero(B[:, j]) for j in range(nu)]  # control j drives the velocity coordinates it selects
    names = [_joint_of_velocity(model, int(rows[0])) if len(rows) == 1 else f"control {j}"
             for j, rows in enumerate(rows_of)]
    one_joint_each = all(len(rows) == 1 and B[rows[0], j] == 1.0 for j, rows in enumerate(rows_of))
    coordinates = [int(rows[0]) for rows in rows_of] if one_joint_each else []
    in_force = {}
    torque = _actuator_values(limits.torque, "torque", "N·m", table, model, coordinates, names, nu, robot,
                              one_joint_each, in_force, "effort")
    speed = _actuator_values(limits.joint_speed, "joint_speed", "rad/s", table, model, coordinates, names, nu,
                             robot, one_joint_each, in_force, "velocity")
    in_force["contact_forces"] = ({"value": {"friction": limits.friction, "min_normal_force": limits.min_normal_force},
                                   "source": "[limits] (default on)"} if limits.contact_forces else
                                  {"value": None, "source": "off ([limits] contact_forces = false)"})
    in_force["max_touchdown_speed"] = (
        {"value": limits.max_touchdown_speed, "source": "[limits] max_touchdown_speed" if
         table.has("max_touchdown_speed") else "the default (rh_ddp.config.sections.DEFAULT_TOUCHDOWN_SPEED)"}
        if limits.max_touchdown_speed is not False else {"value": None, "source": "off ([limits] "
                                                                                   "max_touchdown_speed = false)"})
    joint_speeds = None
    if speed is not None:
        joint_speeds = np.full(model.nv, np.inf)
        for j, rows in enumerate(rows_of):
            joint_speeds[rows] = speed[j]
    if torque is None:
        return ResolvedLimits(limits, None, in_force, joint_speeds)
    limit = torque
    # A robot that starts at rest on its contacts must be able to hold that stance within the limits, with the
    # weight spread over the contacts in the best way (a linear programme); otherwise no plan can meet them from
    # x0. (A robot that starts moving may pass through a pose it could not hold: no check then.)
    if before and at_rest:
        with np.errstate(all="ignore"):
            ratio, u = static_torque_ratio(model, x0[:model.nq], before, limit, robot.actuated,
                                           contact_type=contacts.type)
        # (a stance no torques could hold at rest, e.g. two feet of a quadruped: inf; the robot starts falling
        # whatever the limits, and the check says nothing)
        if np.isfinite(ratio) and ratio > 1.0 + 1e-9:
            j = int(np.nanargmax(np.abs(u) / limit)) if np.all(np.isfinite(u)) else 0
            source = in_force["torque"]["source"]
            origin = "" if source == "[limits] torque" else f" (from {source})"
            table.fail(f"[limits] torque{origin}: holding the initial stance at rest on "
                       f"{', '.join(before)} needs at least "
                       f"{ratio:.3g} times the limits, whatever the weight's distribution (joint {names[j]}: "
                       f"{abs(u[j]):.3g} N·m against {limit[j]:.3g}): no plan can meet them from x0 (give the "
                       f"robot's real limits, or torque = false)")
    return ResolvedLimits(limits, ControlBounds(-limit, limit), in_force, joint_speeds)


@dataclass
class ResolvedLimits:
    """[limits], resolved: the section, the torque box (None: off), each limit's value and source, and the joint
    speed limit of every velocity coordinate (inf where none; None: off)."""

    section: LimitsSection
    bounds: ControlBounds | None
    in_force: dict
    joint_speeds: np.ndarray | None


def _joint_of_velocity(model, i: int) -> str:
    """The name of the joint that velocity coordinate i belongs to."""
    for j in range(1, model.njoints):
        if model.joints[j].idx_v <= i < model.joints[j].idx_v + model.joints[j].nv:
            return model.names[j]
    return f"velocity coordinate {i}"


def _actuator_values(given, name: str, unit: str, table, model, coordinates, names, nu, robot, one_joint_each,
                     in_force: dict, urdf_word: str) -> np.ndarray | None:
    """One per-joint limit of [limits] (``torque`` or ``joint_speed``) as numbers, one per control, or None (off,
    or none known); records its value and source in ``in_force``."""
    from .. import robot_limits

    if given is False:
        in_force[name] = {"value": None, "source": f"off ([limits] {name} = false)"}
        return None
    if given in ("urdf", "robot"):
        if not one_joint_each:
            if given == "urdf":
                table.fail(f"[limits] {name} = 'urdf' needs each control to drive one joint; the actuation drives "
                           f"several velocity coordinates with one control: give the limits as numbers")
            in_force[name] = {"value": None, "source": "none: a control drives several joints (give numbers)"}
            return None
        if given == "urdf":
            values = robot_limits.urdf_limits(model, coordinates, name)
            for j, v in enumerate(values):
                if not (np.isfinite(v) and v > 0):
                    table.fail(f"[limits] {name} = 'urdf': the URDF gives joint {names[j]} no {urdf_word} limit "
                               f"({v:g}): give the limits as numbers")
            in_force[name] = {"value": values.tolist(), "source": "the URDF"}
            return values
        found = robot_limits.robot_limits(model, coordinates, name, robot.section.name)
        in_force[name] = {"value": None if found.values is None else found.values.tolist(), "source": found.source}
        return found.values
    if isinstance(given, tuple):
        if len(given) != nu:
            table.fail(f"[limits] {name} must have {nu} numbers (one per actuated joint: {', '.join(names)}), got "
                       f"{len(given)}")
        values = np.array(given)
    else:
        values = np.full(nu, float(given))
    in_force[name] = {"value": values.tolist(), "source": f"[limits] {name}"}
    return values
