"""A config's names and lengths checked against the robot model, each refusal naming its key: the actuated joints,
frame names, the relabelling, the lengths of vectors, and configurations (a key, an SRDF reference or nq numbers,
its quaternions of unit norm, within the joint limits)."""

from __future__ import annotations

import numpy as np

from ..errors import ModelLoadError
from ..legged import frame_id, has_free_flyer, linear_relabelling, unnormalised_joint
from ..legged.model import did_you_mean
from .sections import ContactsSection, RobotSection
from .values import MAX_DISTANCE, UNIT_NORM_TOL, WHY_DISTANCE, Table

__all__ = ["actuated_joints", "check_length", "checked_configuration", "configuration", "frame_of", "relabelling"]


def actuated_joints(robot: RobotSection, table: Table, model) -> list | None:
    """``[robot] actuated_joints``: None (every joint but a free-flyer root) or the model's own joints; an unknown
    name gets its close matches."""
    if robot.actuated_joints is None:
        return None
    joints = list(model.names)[1:]  # names[0] is the universe
    root = joints[0] if has_free_flyer(model) else None
    for name in robot.actuated_joints:
        if name == root:
            table.fail(f"[robot] actuated_joints names the free-flyer root joint {name!r}, which no motor drives")
        if name not in joints:
            hint = did_you_mean(name, [j for j in joints if j != root])
            table.fail(f"[robot] actuated_joints names {name!r}, which is not a joint of the model{hint}")
    return list(robot.actuated_joints)


def frame_of(table: Table, key: str, frame: str, model) -> None:
    """A frame name of ``table``'s ``key`` must be in the model: the model's error (with its close matches),
    naming the key."""
    try:
        frame_id(model, frame)
    except ModelLoadError as exc:
        raise ModelLoadError(f"{table.where(key)}: {exc}") from None  # parse_config prefixes the file


def relabelling(contacts: ContactsSection, table: Table, model):
    """(the Relabelling of ``[contacts] relabel`` or None, the frames of ``after`` under their names after it)."""
    if contacts.relabel is None:
        return None, None
    R = np.asarray(contacts.relabel, dtype=float)
    if model.nq != model.nv:
        table.fail(f"[contacts] relabel needs a robot whose configuration is a vector space (nq = nv, the same matrix "
                   f"acting on q and v); this one has nq = {model.nq}, nv = {model.nv} (a free-flyer base or "
                   f"continuous joints)")
    if R.shape != (model.nv, model.nv):
        table.fail(f"[contacts] relabel must be nv = {model.nv} lists of {model.nv} numbers, got {len(R)} lists")
    singular = np.linalg.svd(R, compute_uv=False)
    if not singular[-1] > 1e-12 * singular[0]:
        table.fail("[contacts] relabel must be invertible (a relabelling renames the coordinates)")
    for old, new in contacts.relabel_frames.items():
        frame_of(table, "relabel_frames", old, model)
    return linear_relabelling(model, R), [contacts.relabel_frames.get(f, f) for f in contacts.after]


def check_length(table: Table, key: str, values, length: int, what: str) -> None:
    if len(values) != length:
        table.fail(f"{table.where(key)} must have {length} numbers{what}, got {len(values)}")


def configuration(table: Table, key: str, rm) -> np.ndarray:
    """A configuration key: absent (the "standing" reference, else the neutral configuration), a reference name of
    the model's SRDF, or nq numbers; checked by :func:`checked_configuration`."""
    value = table.raw(key, None)
    nq = rm.model.nq
    where = table.where(key) if table.has(key) else f"{table.where(key)} (its default)"
    if value is None:
        q = rm.reference("standing")
    elif isinstance(value, str):
        if value not in rm.references:
            known = ", ".join(map(repr, rm.references)) or "none"
            table.fail(f"{table.where(key)} {value!r} is not a reference configuration of the model (known: {known}); "
                       f"give a name or a list of nq = {nq} numbers")
        q = rm.references[value].copy()
    else:
        q = table.numbers(key, nq, what=f" (nq = {nq})")
    return checked_configuration(q, where, table, rm.model)


def checked_configuration(q, where: str, table: Table, model) -> np.ndarray:
    """The one check of every configuration a config reads (x0's q, ``configuration``, ``reference_configuration``,
    what a lift or a touchdown reference makes of them): nq finite numbers, a free-flyer base within
    :data:`MAX_DISTANCE` of the origin, and the normalised coordinates of every joint that has them of unit norm
    (:func:`rh_ddp.legged.unnormalised_joint`)."""
    q = np.asarray(q, dtype=float)
    bad = np.flatnonzero(~np.isfinite(q))
    if bad.size:
        table.fail(f"{where}[{bad[0]}] must be finite, got {q[bad[0]]}")
    if has_free_flyer(model):
        far = np.flatnonzero(np.abs(q[:3]) > MAX_DISTANCE)
        if far.size:
            table.fail(f"{where}[{far[0]}] (the base position) must be within ±{MAX_DISTANCE:g} {WHY_DISTANCE}, "
                       f"got {q[far[0]]:g}")
    joint = unnormalised_joint(model, q, UNIT_NORM_TOL)
    if joint is not None:
        name, start, stop, what = joint
        table.fail(f"{where}[{start}:{stop}], the {what} of joint {name!r}, must have unit norm, got norm "
                   f"{np.linalg.norm(q[start:stop]):.6g}")
    return q
