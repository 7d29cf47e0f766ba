r"""The MuJoCo model of a plan's robot: its URDF compiled by MuJoCo, the contacts as small spheres, the ground
and the motors, and the checks that it is the robot Pinocchio planned for.

What is built (:func:`build_sim_model`), from the plan's stored config (:func:`robot_urdf` finds its URDF: the
file a ``[robot] urdf`` names, a robot shipped with rh-ddp, or example-robot-data's file for a robot by name):

- **The bodies** come from MuJoCo's own URDF compiler (``mujoco.MjSpec.from_string`` on the URDF text), with
  ``fusestatic="false"`` (every link stays a body) and ``inertiafromgeom="false"`` (the inertias are the URDF's
  ``<inertial>`` elements, as Pinocchio reads them). The inertia of each link without a joint is then moved into
  its parent's, as Pinocchio lumps fixed links (:func:`lump_fixed_links`). The
  URDF's visual and collision geometry is removed before compiling: meshes are not used, for drawing or for
  contact. Joints the Pinocchio model does not have are removed, which welds their child at the joint's zero
  position (a loader that locked them there); when that does not give Pinocchio's total mass, the links they carry
  are removed too (a loader that dropped them: example-robot-data's ``talos_legs`` is TALOS without its upper
  body); the checks say if neither is the Pinocchio model.
- **The joints** are what Pinocchio integrates and nothing more: no position limits, damping, friction loss or
  spring from the URDF (the plan's model has none), the armature (rotor inertia) Pinocchio's model holds. A
  free-flyer root of the Pinocchio model becomes a MuJoCo free joint on the URDF's root link (named after
  Pinocchio's root joint); a robot without one (the planar two-link walker: slide and hinge joints for its base in
  its URDF) is compiled as its URDF says. A massless link that moves (the walker's slider) gets a mass and
  inertias of 1e-12 (MuJoCo refuses none), and a moving link's inertia that is only positive semi-definite has its
  zero principal inertias raised to 1e-12: both far below what the checks resolve. A principal inertia below zero
  by rounding only (iCub's point-mass links, -5.4e-20 kg m²) is taken as zero; a link's inertia that is not positive
  semi-definite beyond that is refused, naming the link.
- **The contacts**: each contact frame of the plan carries a sphere of radius :data:`FOOT_RADIUS` centred at the
  frame (point contacts, ``3d`` and ``planar_xz``); a flat (``6d``) contact carries four such spheres at the corners
  of a :data:`SOLE_HALF_SIZE` rectangle in the frame's x–y plane (the plan knows no sole size; MuJoCo needs one for
  a flat foot to bear a moment). The plan's ground height is the height of the
  contact *frames* at touchdown, so the plane sits one radius lower: a sphere touches it when its frame is at the
  plan's ground. The spheres collide with the ground only, not with each other or the robot. There are two planes,
  both at the plan's ground: the spheres of the frames the plan holds on the ground at x0 rest on "ground", the
  others touch down on "terrain", which a terrain offset raises or lowers (:meth:`SimModel.set_ground`): for a
  landing from flight the whole ground moves, for a gait that starts in stance the feet in the air step onto
  terrain higher or lower than the one they stand on (and feet that stood at x0 come back down on the plan's
  ground). Each sphere carries a contact sensor and a position sensor (:func:`add_sphere_sensors`), from which the
  replay reads its contacts at every step. Friction: the plan's ``[limits] friction`` on both the spheres and the plane (MuJoCo takes the larger), an elliptic cone; MuJoCo's default soft contact
  (``solref`` 0.02 s, critically damped).
- **The motors**: one per control, on the joint it drives (the plan's actuation must select one joint per
  control), gear 1, with the plan's torque limits as ``ctrlrange`` where it has them.
- **The time step**: the plan's dt divided into ``substeps`` steps of at most :data:`MAX_TIMESTEP`.

:func:`check_against_pinocchio` compares the two models at random configurations (total mass, centre of mass,
joint-space mass matrix through the joint map's T(q), M_pin = Tᵀ M_mj T, the contact frames' positions and
velocities (the velocities see a wrong base-velocity frame, which Galilean invariance hides from the dynamics), and
free-flight accelerations under random torques) and raises :class:`SimModelError` naming what differs.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from ..errors import RhDdpError
from .joint_map import JointMap

#: The radius (m) of the sphere at each contact frame.
FOOT_RADIUS = 0.01
#: The largest MuJoCo time step (s); the plan's dt is divided into equal steps no longer than this.
MAX_TIMESTEP = 5e-4
#: Half the side lengths (m) of the rectangle of four spheres at a flat (6d) contact frame (a sole).
SOLE_HALF_SIZE = (0.1, 0.05)
#: The mass (kg) and principal inertias (kg m²) given to a massless link that moves (MuJoCo refuses one with none).
_TINY_MASS = 1e-12
#: A URDF link's principal inertia below zero by at most this (relative to its largest, or to 1 kg m^2) is a
#: rounding of zero: a point mass written out with float noise (iCub's links: -5.4e-20 kg m^2).
_INERTIA_ROUNDING = 1e-12
#: Collision bits (contype, conaffinity): the spheres of the frames on the ground at x0 collide with the "ground"
#: plane, the others with the "terrain" plane, which a terrain offset moves; spheres never collide with each other.
_STANCE_SPHERE, _GROUND_PLANE = (2, 1), (1, 2)
_SWING_SPHERE, _TERRAIN_PLANE = (8, 4), (4, 8)


class SimModelError(RhDdpError):
    """The MuJoCo model cannot be built from the plan, or it does not match the Pinocchio model (the message says
    what differs and by how much)."""


@dataclass
class SimModel:
    """A compiled MuJoCo model of a plan's robot and what maps it to the plan."""

    mj_model: mujoco.MjModel
    pin_model: pin.Model
    joint_map: JointMap
    frames: list[str]                     # the contact frames, in the plan's order
    frame_sites: dict[str, int]           # frame -> the site at the frame
    frame_geoms: dict[str, list[int]]     # frame -> its sphere geoms
    ground_geom: int                      # the terrain plane (the one a terrain offset moves)
    ground_height: float                  # the plan's: the contact frames' z at touchdown
    friction: float
    substeps: int
    dt: float                             # the plan's control period
    actuator_dofs: np.ndarray             # Pinocchio velocity index each control drives
    urdf: str
    meta: dict = field(default_factory=dict)
    terrain_offset: float = 0.0           # the terrain's height above the plan's ground (m)

    @property
    def ground_geoms(self) -> set[int]:
        """Both planes: the ground under the frames on the ground at x0, and the terrain."""
        return {self.ground_geom, mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_GEOM, "ground")}

    def set_ground(self, height: float) -> None:
        """Put the terrain plane where the contact frames it carries touch it at ``height`` (a terrain offset; the
        frames on the ground at x0 stay on the plan's ground), for the MjData made after (:meth:`new_data`)."""
        self.terrain_offset = float(height) - self.ground_height

    def new_data(self) -> mujoco.MjData:
        """An MjData with the terrain (a mocap body) at the height :meth:`set_ground` last set."""
        data = mujoco.MjData(self.mj_model)
        body = int(self.mj_model.geom_bodyid[self.ground_geom])
        data.mocap_pos[int(self.mj_model.body_mocapid[body])] = \
            [0.0, 0.0, self.ground_height + self.terrain_offset - FOOT_RADIUS]
        return data


# -- the URDF --------------------------------------------------------------------------------------------------------
def robot_urdf(config_text: str, base_dir: str | Path) -> Path:
    """The URDF file of the robot a stored config names ([robot] urdf, a robot shipped with rh-ddp, or an
    example-robot-data robot's file)."""
    from ..config.build import shipped_urdf
    from ..legged import load_example_robot

    robot = tomllib.loads(config_text).get("robot", {})
    if "urdf" in robot:
        path = Path(robot["urdf"])
        return path if path.is_absolute() else Path(base_dir) / path
    name = robot.get("name")
    if not isinstance(name, str):
        raise SimModelError("the stored config has no [robot] urdf or name.")
    shipped = shipped_urdf(name)
    if shipped is not None:
        return shipped
    path = getattr(load_example_robot(name), "urdf", None)
    if not path or not Path(path).is_file():
        raise SimModelError(f"example-robot-data does not say where the URDF of {name!r} is.")
    return Path(path)


_STRIPPED = ("visual", "collision", "transmission", "gazebo")


def bare_urdf(text: str) -> str:
    """The URDF text without visual and collision geometry, transmissions and Gazebo tags, with the MuJoCo compiler
    options this module needs."""
    for tag in _STRIPPED:
        text = re.sub(rf"<{tag}\b[^>]*/>", "", text, flags=re.S)
        text = re.sub(rf"<{tag}\b.*?</{tag}\s*>", "", text, flags=re.S)
    compiler = ('<mujoco><compiler fusestatic="false" inertiafromgeom="false" discardvisual="true" '
                'balanceinertia="false" angle="radian" autolimits="true"/></mujoco>')
    return re.sub(r"(<robot\b[^>]*>)", r"\1" + compiler, text, count=1, flags=re.S)


# -- building ----------------------------------------------------------------------------------------------------------
def _inertia_of(body) -> pin.Inertia:
    """A spec body's inertia (mass, centre of mass and rotational inertia in the body frame)."""
    if not np.all(np.isfinite(np.asarray(body.ipos, dtype=float))):  # no <inertial>: none
        return pin.Inertia.Zero()
    full = np.asarray(body.fullinertia, dtype=float)
    if np.all(np.isfinite(full)):
        xx, yy, zz, xy, xz, yz = full
        I = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    else:
        w, x, y, z = np.asarray(body.iquat, dtype=float)
        R = pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()
        I = R @ np.diag(np.asarray(body.inertia, dtype=float)) @ R.T
    I = 0.5 * (I + I.T)
    values, vectors = np.linalg.eigh(I)
    if values.min() < -_INERTIA_ROUNDING * max(1.0, float(np.abs(values).max())):
        raise SimModelError(f"the URDF's link {body.name!r} has a rotational inertia that is not positive "
                            f"semi-definite (principal values {', '.join(f'{v:.3g}' for v in values)} kg m^2).")
    if values.min() < 0.0:  # rounding below zero (iCub's point-mass links: -5.4e-20) is zero; Pinocchio refuses it
        I = vectors @ np.diag(np.maximum(values, 0.0)) @ vectors.T
    return pin.Inertia(float(body.mass), np.asarray(body.ipos, dtype=float), I)


def _set_inertia(body, inertia: pin.Inertia) -> None:
    """Give a spec body ``inertia`` as principal inertias and axes, the principal inertias at least
    :data:`_TINY_MASS` where the body has mass (MuJoCo refuses an inertia that is only positive semi-definite)."""
    values, vectors = np.linalg.eigh(0.5 * (inertia.inertia + inertia.inertia.T))
    if np.linalg.det(vectors) < 0:
        vectors[:, 0] = -vectors[:, 0]
    quat = pin.Quaternion(vectors)
    body.mass = float(inertia.mass)
    body.ipos = np.asarray(inertia.lever, dtype=float)
    body.iquat = [quat.w, quat.x, quat.y, quat.z]
    body.inertia = np.maximum(values, _TINY_MASS) if inertia.mass > 0 else np.maximum(values, 0.0)
    body.fullinertia = [np.nan] * 6
    body.explicitinertial = True


def _sum(a: pin.Inertia, b: pin.Inertia) -> pin.Inertia:
    """a + b (parallel-axis theorem), defined when a mass is zero."""
    m = a.mass + b.mass
    c = (a.mass * a.lever + b.mass * b.lever) / m if m > 0 else np.zeros(3)
    I = np.zeros((3, 3))
    for part in (a, b):
        r = part.lever - c
        I += part.inertia + part.mass * (r @ r * np.eye(3) - np.outer(r, r))
    return pin.Inertia(m, c, 0.5 * (I + I.T))


def lump_fixed_links(spec: mujoco.MjSpec) -> None:
    """Move the inertia of every link without a joint into its parent's, as Pinocchio does (the link stays, massless,
    so its frames do): a fixed link's inertia alone may be one MuJoCo refuses (ANYmal's base: a 1e-6 placeholder
    beside a fixed "base_inertia" link that carries the real one)."""
    def depth(body) -> int:
        return 0 if body.parent is None or body == spec.worldbody else 1 + depth(body.parent)

    for body in sorted(spec.bodies, key=depth, reverse=True):  # the deepest first: children before their parents
        parent = body.parent
        if body.joints or parent is None or parent.name == "world" or parent == spec.worldbody:
            continue
        w, x, y, z = np.asarray(body.quat, dtype=float)
        placement = pin.SE3(pin.Quaternion(w, x, y, z).normalized().toRotationMatrix(),
                            np.asarray(body.pos, dtype=float))
        _set_inertia(parent, _sum(_inertia_of(parent), placement.act(_inertia_of(body))))
        body.mass, body.inertia, body.ipos = 0.0, np.zeros(3), np.zeros(3)
        body.fullinertia, body.explicitinertial = [np.nan] * 6, True
    for body in spec.bodies:
        if body.joints or (body.parent is not None and body.parent == spec.worldbody):
            _set_inertia(body, _inertia_of(body))


def _root_body(spec: mujoco.MjSpec):
    bodies = [b for b in spec.worldbody.bodies]
    if len(bodies) != 1:
        raise SimModelError(f"the URDF has {len(bodies)} root links; rh-ddp simulate needs one.")
    return bodies[0]


def _pin_joint_names(pin_model: pin.Model) -> set[str]:
    return set(pin_model.names[1:])


def _site_placement(pin_model: pin.Model, frame: str) -> tuple[str, pin.SE3]:
    """(the Pinocchio joint the frame moves with, the frame's placement in that joint's frame)."""
    fid = pin_model.getFrameId(frame)
    f = pin_model.frames[fid]
    return pin_model.names[f.parentJoint], f.placement


def _joint_body(spec: mujoco.MjSpec, name: str):
    for body in spec.bodies:
        for joint in body.joints:
            if joint.name == name:
                return body
    raise SimModelError(f"the MuJoCo model has no joint {name!r}.")


def build_spec(urdf_text: str, pin_model: pin.Model, frames: dict[str, str], *, ground_height: float,
               friction: float, actuated: list[tuple[str, float, float]], timestep: float,
               root_joint: str | None, missing: str = "weld", stance: frozenset = frozenset()) -> mujoco.MjSpec:
    """The MjSpec: the bare URDF compiled by MuJoCo, a free joint named ``root_joint`` on its root link (None: none),
    the joints cleaned (module docstring; ``missing``: "weld" or "remove" the joints the Pinocchio model lacks, with
    what they carry), spheres at ``frames`` ({frame: contact type}), the ground, the motors
    ``actuated`` [(joint, lower, upper)] and the time step. ``stance``: the frames on the ground at x0, whose spheres
    collide with the "ground" plane; the others' with the "terrain" plane (both at the plan's ground here)."""
    try:
        spec = mujoco.MjSpec.from_string(bare_urdf(urdf_text))
    except Exception as exc:  # noqa: BLE001 - MuJoCo raises ValueError or its own error type
        raise SimModelError(f"MuJoCo could not compile the URDF ({str(exc).strip().splitlines()[0]}).") from None
    spec.option.timestep = timestep
    spec.option.gravity = np.asarray(pin_model.gravity.linear, dtype=float)
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    wanted = _pin_joint_names(pin_model)
    dropped = [body.name for body in spec.bodies if any(j.name not in wanted for j in body.joints)]
    if missing == "remove":
        for name in dropped:  # depth-first: an ancestor goes first, and its subtree with it
            body = spec.body(name)
            if body is not None:
                spec.delete(body)
    else:
        for name in dropped:
            for joint in list(spec.body(name).joints):
                if joint.name not in wanted:
                    spec.delete(joint)
    for joint in spec.joints:
        joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
        joint.damping, joint.stiffness, joint.frictionloss = np.zeros(3), np.zeros(3), 0.0
        joint.springref = 0.0
    lump_fixed_links(spec)
    for body in spec.bodies:  # MuJoCo refuses a massless moving body (the walker's slider link): a negligible one
        if body.joints and body.mass < _TINY_MASS:
            body.mass, body.inertia, body.explicitinertial = _TINY_MASS, [_TINY_MASS] * 3, True
    if root_joint is not None:
        root = _root_body(spec)
        if root.joints:
            raise SimModelError("the URDF's root link has a joint; a free flyer cannot be added to it.")
        root.add_freejoint(name=root_joint)
    for jid in range(1, pin_model.njoints):  # the rotor inertias Pinocchio's model holds
        joint = pin_model.joints[jid]
        for j in spec.joints:
            if j.name == pin_model.names[jid] and j.type != mujoco.mjtJoint.mjJNT_FREE:
                j.armature = float(pin_model.armature[joint.idx_v])
    mu = float(friction)
    # the terrain on a mocap body: MuJoCo computes the world body's geoms once, so a plane moved in the model after
    # compiling is not where its contacts are computed; a mocap body's pose is data, read at every step
    terrain = spec.worldbody.add_body(name="terrain", mocap=True, pos=[0, 0, ground_height - FOOT_RADIUS])
    for body, name, (contype, conaffinity) in ((spec.worldbody, "ground", _GROUND_PLANE),
                                               (terrain, "terrain", _TERRAIN_PLANE)):
        body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1],
                      pos=[0, 0, ground_height - FOOT_RADIUS] if body is spec.worldbody else [0, 0, 0],
                      friction=[mu, 0.005, 1e-4], contype=contype, conaffinity=conaffinity, condim=3)
    for frame, contact_type in frames.items():
        joint, placement = _site_placement(pin_model, frame)
        body = spec.worldbody if joint == "universe" else _joint_body(spec, joint)
        quat = pin.Quaternion(placement.rotation)
        body.add_site(name=f"frame:{frame}", pos=placement.translation,
                      quat=[quat.w, quat.x, quat.y, quat.z])
        corners = [(0.0, 0.0)] if contact_type != "6d" else \
            [(sx * SOLE_HALF_SIZE[0], sy * SOLE_HALF_SIZE[1]) for sx in (1, -1) for sy in (1, -1)]
        contype, conaffinity = _STANCE_SPHERE if frame in stance else _SWING_SPHERE
        for i, (cx, cy) in enumerate(corners):
            pos = placement.act(np.array([cx, cy, 0.0]))
            name = f"foot:{frame}:{i}"
            body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[FOOT_RADIUS, 0, 0],
                          pos=pos, friction=[mu, 0.005, 1e-4], contype=contype, conaffinity=conaffinity,
                          condim=3, mass=0.0, density=0.0)
            add_sphere_sensors(spec, name)
    for joint, lower, upper in actuated:
        act = spec.add_actuator(name=f"motor:{joint}", target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.gear[0] = 1.0
        if math.isfinite(lower) and math.isfinite(upper):
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.ctrlrange = [lower, upper]
        else:
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
    return spec


#: The contact sensor's data of each sphere: found (1), force (2) and dist (8), MuJoCo's ``data="found force dist"``.
_CONTACT_DATA = 1 | 2 | 8


def add_sphere_sensors(spec: mujoco.MjSpec, geom: str) -> None:
    """Two sensors on the sphere ``geom``, which MuJoCo fills at every step from the contacts it resolves in it:
    ``contact:<geom>`` (how many contacts the sphere has, the force of one in its contact frame (normal, two
    tangents) and its distance, negative when it penetrates: a sphere collides with one ground plane only, so it has
    one contact at most), and ``position:<geom>`` (its centre in the world). The replay reads them as one array per
    step (:class:`SphereSensors`)."""
    spec.add_sensor(name=f"contact:{geom}", type=mujoco.mjtSensor.mjSENS_CONTACT, objtype=mujoco.mjtObj.mjOBJ_GEOM,
                    objname=geom, intprm=[_CONTACT_DATA, 0, 1])
    spec.add_sensor(name=f"position:{geom}", type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
                    objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=geom)


@dataclass(frozen=True)
class SphereSensors:
    """Where the sensors of :func:`add_sphere_sensors` sit in ``MjData.sensordata``, for the spheres ``geoms``
    (s,): ``found`` (s,), ``force`` (s, 3), ``dist`` (s,) and ``position`` (s, 3) are column indices."""

    geoms: np.ndarray
    found: np.ndarray
    force: np.ndarray
    dist: np.ndarray
    position: np.ndarray

    @classmethod
    def of(cls, mj_model: mujoco.MjModel, geoms) -> "SphereSensors":
        geoms = np.asarray(sorted(geoms), dtype=int)
        contact, position = [], []
        for g in geoms:
            name = mj_model.geom(int(g)).name
            for prefix, into in (("contact", contact), ("position", position)):
                sid = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SENSOR, f"{prefix}:{name}")
                if sid < 0:
                    raise SimModelError(f"the MuJoCo model has no sensor {prefix}:{name}.")
                into.append(int(mj_model.sensor_adr[sid]))
        contact, position = np.asarray(contact, dtype=int), np.asarray(position, dtype=int)
        return cls(geoms, contact, contact[:, None] + np.arange(1, 4), contact + 4, position[:, None] + np.arange(3))


def ground_height_of(problem, config_text: str) -> float:
    """The plan's ground height: that of its touchdown conditions, else [contacts] ground_height when it is a number,
    else the height of the anchors its stance modes hold their contacts at."""
    from ..legged import ContactHeightConstraint

    for c in problem.constraints:
        if isinstance(c.constraint, ContactHeightConstraint):
            return float(c.constraint.ground_height)
    value = tomllib.loads(config_text).get("contacts", {}).get("ground_height", 0.0)
    if isinstance(value, (int, float)):
        return float(value)
    for seg in problem.segments:
        anchors = getattr(seg.node.dynamics, "anchors", None) if seg.node.has_control else None
        if anchors:
            a = anchors[0]
            return float(a.translation[2] if isinstance(a, pin.SE3) else np.asarray(a, dtype=float)[-1])
    raise SimModelError("the plan's ground height cannot be found: no touchdown condition, no [contacts] "
                        "ground_height number and no stance mode anchored on the ground.")


def stance_frames_of(problem) -> list[str]:
    """The frames the plan's first mode holds on the ground (none for a landing from flight)."""
    first = problem.segments[0].node
    return list(getattr(first.dynamics, "contact_frames", ())) if first.has_control else []


def contact_frames_of(problem) -> dict[str, str]:
    """{frame: contact type} of every frame a mode of the plan holds in contact or an impact strikes, in the order
    they first appear."""
    out = {}
    for seg in problem.segments:
        model = seg.node.dynamics if seg.node.has_control else seg.node.reset
        for f in getattr(model, "contact_frames", ()):
            out.setdefault(f, getattr(model, "contact_type", "3d"))
    return out


def actuation_of(problem, pin_model: pin.Model) -> np.ndarray:
    """The velocity coordinate each control drives (the plan's actuation matrix must select one joint a
    control)."""
    B = next(seg.node.dynamics.B for seg in problem.segments if seg.node.has_control)
    dofs = []
    for j in range(B.shape[1]):
        rows = np.flatnonzero(B[:, j])
        if len(rows) != 1 or B[rows[0], j] != 1.0:
            raise SimModelError(f"control {j} of the plan drives {len(rows)} velocity coordinates with weights "
                                f"{B[rows, j].tolist()}: rh-ddp simulate puts one motor on one joint per control.")
        dofs.append(int(rows[0]))
    return np.asarray(dofs)


def _joint_of_dof(pin_model: pin.Model, v: int) -> str:
    for jid in range(1, pin_model.njoints):
        joint = pin_model.joints[jid]
        if joint.idx_v <= v < joint.idx_v + joint.nv and joint.nv == 1:
            return pin_model.names[jid]
    raise SimModelError(f"velocity coordinate {v} is not a one-degree-of-freedom joint: it cannot carry a motor.")


def build_sim_model(problem, pin_model: pin.Model, urdf_path: Path, *, ground_height: float, friction: float,
                    dt: float) -> SimModel:
    """The :class:`SimModel` of a plan's problem (module docstring)."""
    from ..legged import has_free_flyer

    try:
        urdf = Path(urdf_path).read_text()
    except OSError as exc:
        raise SimModelError(f"the URDF {urdf_path} cannot be read ({exc.strerror}).") from None
    frames = contact_frames_of(problem)
    dofs = actuation_of(problem, pin_model)
    bounds = problem.u_bounds
    lower = np.full(len(dofs), -np.inf) if bounds is None else np.min(bounds[0], axis=0)
    upper = np.full(len(dofs), np.inf) if bounds is None else np.max(bounds[1], axis=0)
    actuated = [(_joint_of_dof(pin_model, int(v)), float(lower[j]), float(upper[j])) for j, v in enumerate(dofs)]
    substeps = max(1, math.ceil(dt / MAX_TIMESTEP - 1e-9))
    root = pin_model.names[1] if has_free_flyer(pin_model) else None
    total = pin.computeTotalMass(pin_model)
    for missing in ("weld", "remove"):  # a loader that locked joints keeps their links; one that dropped them not
        spec = build_spec(urdf, pin_model, frames, ground_height=ground_height, friction=friction, actuated=actuated,
                          timestep=dt / substeps, root_joint=root, missing=missing,
                          stance=frozenset(stance_frames_of(problem)))
        try:
            mj_model = spec.compile()
        except Exception as exc:  # noqa: BLE001
            raise SimModelError(f"MuJoCo could not compile the model of {urdf_path} ({str(exc).strip()}).") from None
        if abs(float(mj_model.body_subtreemass[0]) - total) <= CHECK_TOL * total:
            break
    joint_map = JointMap(pin_model, mj_model)
    sites = {f: mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SITE, f"frame:{f}") for f in frames}
    geoms = {f: [g for g in range(mj_model.ngeom) if mj_model.geom(g).name.startswith(f"foot:{f}:")]
             for f in frames}
    ground = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_GEOM, "terrain")
    return SimModel(mj_model, pin_model, joint_map, list(frames), sites, geoms, ground, float(ground_height),
                    float(friction), substeps, float(dt), dofs, str(urdf_path))


# -- checks ------------------------------------------------------------------------------------------------------------
#: The relative tolerance of :func:`check_against_pinocchio`.
CHECK_TOL = 1e-8


def random_states(pin_model: pin.Model, count: int, seed: int = 0) -> np.ndarray:
    """``count`` random states [q; v]: q uniform in [-1, 1] per coordinate and then normalised (a unit quaternion
    for a free flyer, a unit (cos, sin) for a continuous joint), v standard normal."""
    rng = np.random.default_rng(seed)
    return np.asarray([np.concatenate([pin.normalize(pin_model, rng.uniform(-1.0, 1.0, pin_model.nq)),
                                       rng.standard_normal(pin_model.nv)]) for _ in range(count)])


def model_differences(sim: SimModel, states: np.ndarray, joint_map: JointMap | None = None, seed: int = 0) -> dict:
    """The largest relative difference between MuJoCo's and Pinocchio's total mass, centre of mass, mass matrix
    (M_pin against Tᵀ M_mj T), contact-frame positions and free-flight accelerations (random torques on the
    motors) at ``states`` (k, nx), through ``joint_map`` (default the model's)."""
    jm = joint_map or sim.joint_map
    m, pm = sim.mj_model, sim.pin_model
    d, pd = mujoco.MjData(m), pm.createData()
    rng = np.random.default_rng(seed)
    total = pin.computeTotalMass(pm)
    out = {"mass": abs(float(m.body_subtreemass[0]) - total) / total, "com": 0.0, "mass_matrix": 0.0,
           "frames": 0.0, "frame_velocities": 0.0, "acceleration": 0.0}
    velocity = np.zeros(6)
    saved = m.opt.disableflags
    m.opt.disableflags = saved | int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    try:
        for x in states:
            q, v = x[:pm.nq], x[pm.nq:]
            d.qpos[:], d.qvel[:] = jm.to_mujoco(x)
            u = rng.standard_normal(len(sim.actuator_dofs))
            d.ctrl[:] = u
            d.qfrc_applied[:] = 0.0
            saved_range = m.actuator_ctrllimited.copy()
            m.actuator_ctrllimited[:] = 0
            mujoco.mj_forward(m, d)
            m.actuator_ctrllimited[:] = saved_range
            scale = 1.0 + np.abs(x).max()
            com = pin.centerOfMass(pm, pd, q)
            out["com"] = max(out["com"], np.abs(d.subtree_com[0] - com).max() / scale)
            M_mj = np.zeros((m.nv, m.nv))
            mujoco.mj_fullM(m, d, M_mj)
            T = jm.velocity_matrix(q)
            M_pin = pin.crba(pm, pd, q)
            M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
            out["mass_matrix"] = max(out["mass_matrix"], np.abs(T.T @ M_mj @ T - M_pin).max() / np.abs(M_pin).max())
            pin.forwardKinematics(pm, pd, q, v)
            pin.updateFramePlacements(pm, pd)
            for f, site in sim.frame_sites.items():
                fid = pm.getFrameId(f)
                p = pd.oMf[fid].translation
                out["frames"] = max(out["frames"], np.abs(d.site_xpos[site] - p).max() / scale)
                # the frame's linear velocity in world axes: mj_objectVelocity gives (angular, linear)
                mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, site, velocity, 0)
                lin = pin.getFrameVelocity(pm, pd, fid, pin.LOCAL_WORLD_ALIGNED).linear
                out["frame_velocities"] = max(out["frame_velocities"],
                                              np.abs(velocity[3:] - lin).max() / (1.0 + np.abs(lin).max()))
            tau = np.zeros(pm.nv)
            tau[sim.actuator_dofs] = u
            a_pin = pin.aba(pm, pd, q, v, tau)
            a_mj = jm.velocity_matrix(q) @ a_pin + _velocity_matrix_rate(jm, q, v)
            out["acceleration"] = max(out["acceleration"],
                                      np.abs(d.qacc - a_mj).max() / (1.0 + np.abs(a_mj).max()))
    finally:
        m.opt.disableflags = saved
    return out


def _velocity_matrix_rate(jm: JointMap, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Ṫ(q) v: the free flyer's d/dt (R v_lin) − R v̇_lin = R (ω × v_lin) (zero elsewhere), in MuJoCo's dofs."""
    out = np.zeros(jm.nv)
    for e in jm.entries:
        if e.kind == "free":
            quat = q[e.idx_q + 3:e.idx_q + 7] / np.linalg.norm(q[e.idx_q + 3:e.idx_q + 7])
            R = pin.Quaternion(quat[3], quat[0], quat[1], quat[2]).toRotationMatrix()
            lin, ang = v[e.idx_v:e.idx_v + 3], v[e.idx_v + 3:e.idx_v + 6]
            out[e.dofadr:e.dofadr + 3] = R @ np.cross(ang, lin)
    return out


def check_against_pinocchio(sim: SimModel, samples: int = 5, seed: int = 0, tol: float = CHECK_TOL,
                            joint_map: JointMap | None = None) -> dict:
    """:func:`model_differences` at ``samples`` random states; SimModelError naming the first quantity that differs
    by more than ``tol`` (relative). Returns the differences."""
    diffs = model_differences(sim, random_states(sim.pin_model, samples, seed), joint_map, seed)
    words = {"mass": "total mass", "com": "centre of mass", "mass_matrix": "joint-space mass matrix",
             "frames": "contact-frame positions", "frame_velocities": "contact-frame velocities",
             "acceleration": "free-flight accelerations"}
    for key, value in diffs.items():
        if not value <= tol:
            raise SimModelError(f"the MuJoCo model of {sim.urdf} does not match the Pinocchio model: its "
                                f"{words[key]} differ{'s' if key == 'mass' else ''} by {value:.3g} (relative; "
                                f"tolerance {tol:g}).")
    return diffs
