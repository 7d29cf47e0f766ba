"""A robot as the animation draws it: its Pinocchio model and visual geometry (:class:`RobotVisual`), its meshes as
shared triangle buffers in a lane's colour (:class:`LaneVisualizer`), its placements as keyframes
(:class:`KeyframeWriter`), and the box its geometry sweeps (:func:`geometry_bounds`)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import meshcat
import meshcat.animation
import meshcat.geometry as mg
import meshcat.transformations as mtf
import numpy as np
import pinocchio as pin
from pinocchio.visualize import MeshcatVisualizer

from ..errors import ModelLoadError
from .cases import hex_color


@dataclass
class RobotVisual:
    """What is needed to draw a robot: its Pinocchio model and visual geometry.

    ``relabel`` maps a configuration q after a reset to the configuration of the same physical robot in the
    labelling before it (for the walker, the reset swaps the legs' roles, and R is its own inverse). Only
    :func:`animate_results` uses it, to keep the drawn legs continuous through the impact.
    """

    model: pin.Model
    visual_model: pin.GeometryModel
    relabel: Callable[[np.ndarray], np.ndarray] | None = None

    @classmethod
    def from_urdf(cls, urdf_path: str | os.PathLike, package_dirs: Sequence[str] | None = None,
                  root_joint: pin.JointModel | None = None,
                  relabel: Callable[[np.ndarray], np.ndarray] | None = None) -> "RobotVisual":
        """Load the model and its visual geometry from a URDF (meshes resolved through ``package_dirs``)."""
        path = os.fspath(urdf_path)
        if not os.path.isfile(path):
            raise ModelLoadError(f"the URDF {path!r} does not exist.")
        from .mesh_files import failing_mesh, loader_words, mesh_files

        dirs = list(package_dirs) if package_dirs is not None else [os.path.dirname(os.path.abspath(path))]
        meshes = mesh_files(path, dirs)  # (every mesh inside the robot's folders, before any is opened)
        try:
            model = (pin.buildModelFromUrdf(path) if root_joint is None
                     else pin.buildModelFromUrdf(path, root_joint))
            visual_model = pin.buildGeomFromUrdf(model, path, pin.GeometryType.VISUAL, package_dirs=dirs)
        except (RuntimeError, ValueError) as exc:
            raise ModelLoadError(f"the URDF {path!r} could not be loaded "
                                 f"({failing_mesh(meshes, loader_words(exc))}).") from None
        return cls(model, visual_model, relabel)


#: How rh_ddp.config labels a robot of example-robot-data ("example-robot-data:solo12").
_EXAMPLE_ROBOT_PREFIX = "example-robot-data:"


def robot_name(label: str, robot=None) -> str:
    """The name a title shows for a robot labelled ``label`` (:attr:`rh_ddp.config.PlanConfig.robot_label`): an
    example-robot-data robot by its name ("solo12"), a robot loaded from a URDF file (its label is the path as the
    config gives it, e.g. "../urdf/boxquad.urdf") by the URDF's ``<robot name>`` (the model's name; the file's stem
    if it has none), any other label as it is."""
    if label.startswith(_EXAMPLE_ROBOT_PREFIX):
        return label[len(_EXAMPLE_ROBOT_PREFIX):]
    if label.lower().endswith((".urdf", ".xml")) or "/" in label or os.sep in label:
        model = getattr(robot, "model", None)
        name = getattr(model, "name", "") if model is not None else ""
        return name or Path(label).stem
    return label


def as_robot(robot) -> RobotVisual:
    if isinstance(robot, RobotVisual):
        return robot
    if isinstance(robot, (str, os.PathLike)):
        return RobotVisual.from_urdf(robot)
    # example-robot-data's RobotWrapper, or anything else holding a model and a visual model
    model, visual_model = getattr(robot, "model", None), getattr(robot, "visual_model", None)
    if isinstance(model, pin.Model) and isinstance(visual_model, pin.GeometryModel):
        return RobotVisual(model, visual_model)
    raise ModelLoadError(
        f"cannot draw a robot from a {type(robot).__name__}: give a URDF path, a RobotVisual, or an object with "
        "Pinocchio `model` and `visual_model` attributes (e.g. example_robot_data.load(...)).")


class _BufferGeometry(mg.Geometry):
    """A :class:`rh_ddp.viz.mesh_buffers.MeshBuffer` as a three.js BufferGeometry: positions, triangle indices and,
    where the mesh has parts of different colours, their shade as normalised 8-bit vertex colours (the viewer
    computes the normals). Its arrays are the same bytes for every robot that draws the file, so the page stores
    them once (:func:`shared_payload_commands`)."""

    def __init__(self, buffer):
        super().__init__()
        self.buffer = buffer

    def lower(self, object_data):
        attributes = {"position": mg.pack_numpy_array(self.buffer.vertices.T)}
        if self.buffer.shade is not None:
            shade = mg.pack_numpy_array(np.repeat(self.buffer.shade[None, :], 3, axis=0))
            attributes["color"] = {**shade, "normalized": True}
        return {"uuid": self.uuid, "type": "BufferGeometry",
                "data": {"attributes": attributes, "index": mg.pack_numpy_array(self.buffer.faces.T)}}


def _lane_material(rgba, shaded: bool) -> mg.MeshPhongMaterial:
    """The lane's colour, multiplied by the mesh's shade where it has one."""
    material = mg.MeshPhongMaterial(color=hex_color(rgba), vertexColors=shaded, shininess=20)
    if len(rgba) > 3 and float(rgba[3]) < 1.0:
        material.transparent, material.opacity = True, float(rgba[3])
    return material


#: The child node of a mesh that holds its lighter triangle buffer, drawn while the animation plays.
PLAYING_NODE = "while_playing"


class LaneVisualizer(MeshcatVisualizer):
    """Pinocchio's Meshcat visualizer drawing each mesh in the lane's colour, whatever the file's materials:
    from the triangle buffers given (``buffers``: geometry object name -> MeshBuffer), and a mesh file without
    one with its material overridden by the lane's (so a Collada file's own colours do not hide it).
    ``playing_buffers``: lighter buffers of the same meshes, sent as each mesh's :data:`PLAYING_NODE` child, which
    the page draws instead while the animation plays (software rendering's frame time grows with the triangles)."""

    def __init__(self, model, visual_model, buffers, playing_buffers=None):
        super().__init__(model, None, visual_model)
        self._buffers = buffers
        self._playing = playing_buffers or {}

    def loadViewerGeometryObject(self, geometry_object, geometry_type, color=None):
        buffer = self._buffers.get(geometry_object.name)
        if buffer is None or color is None:
            if color is not None and geometry_object.meshPath:
                geometry_object = geometry_object.copy()
                geometry_object.overrideMaterial = True
            return super().loadViewerGeometryObject(geometry_object, geometry_type, color)
        node = self.viewer[self.getViewerNodeName(geometry_object, geometry_type)]
        node.set_object(_BufferGeometry(buffer), _lane_material(color, buffer.shade is not None))
        lighter = self._playing.get(geometry_object.name)
        if lighter is not None and len(lighter.faces) < len(buffer.faces):
            # the page swaps it in while the animation plays (rh_ddp.viz.html_page), and hides it
            node[PLAYING_NODE].set_object(_BufferGeometry(lighter), _lane_material(color, lighter.shade is not None))


# -- keyframes --------------------------------------------------------------------------------------------------
class KeyframeWriter(meshcat.animation.AnimationFrameVisualizer):
    """Stands in for the visualizer while Pinocchio places the geometry, so that its ``set_transform`` calls
    become keyframes. Unlike meshcat's version it separates a mesh's scale from its rotation (meshcat takes the
    quaternion of the scaled matrix, which is wrong for scaled meshes), mirrored meshes included."""

    __slots__ = ()

    def __getitem__(self, path):
        return KeyframeWriter(self.animation, self.path.append(path), self.current_frame)

    def set_transform(self, matrix):
        position, quaternion, scale = decompose_transform(matrix)
        clip = self.get_clip()
        clip.set_property(self.current_frame, "position", "vector3", position)
        clip.set_property(self.current_frame, "quaternion", "quaternion", quaternion)
        if not np.allclose(scale, 1.0):
            clip.set_property(self.current_frame, "scale", "vector3", scale)


def decompose_transform(matrix) -> tuple[list[float], list[float], list[float]]:
    """(position, quaternion [x, y, z, w], scale) of a 4x4 matrix T = [R diag(s) | p] with R a rotation, as three.js
    composes an object's matrix from its keyframes.

    Pinocchio hands over oMg times diag(meshScale), and a mirrored mesh (TALOS's right leg: meshScale [1, -1, 1])
    makes det T < 0: dividing by the columns' positive norms then leaves a reflection, whose "quaternion" is some
    unrelated rotation (the right hip drawn upside down above the pelvis). The sign has to go into the scale; which
    axis carries it does not change the product R diag(s), and x is the one three.js's Matrix4.decompose picks (so
    the animation agrees with what the viewer makes of the same matrix sent by set_transform)."""
    matrix = np.asarray(matrix, dtype=float)
    scale = np.linalg.norm(matrix[:3, :3], axis=0)
    if np.linalg.det(matrix[:3, :3]) < 0:
        scale[0] = -scale[0]
    rotation = np.eye(4)
    rotation[:3, :3] = matrix[:3, :3] / scale
    w, x, y, z = mtf.quaternion_from_matrix(rotation)
    return ([float(c) for c in matrix[:3, 3]], [float(x), float(y), float(z), float(w)], [float(c) for c in scale])


def geometry_bounds(robot: RobotVisual, configurations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World bounding box (lo, hi) of the visual geometry over the configurations (geometry centres padded by
    each object's size: exact for spheres, an upper bound for cylinders and boxes)."""
    data = robot.model.createData()
    geom_data = pin.GeometryData(robot.visual_model)
    radius = np.array([_geometry_radius(g) for g in robot.visual_model.geometryObjects])
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for q in configurations:
        pin.forwardKinematics(robot.model, data, q)
        pin.updateGeometryPlacements(robot.model, data, robot.visual_model, geom_data)
        centres = np.array([m.translation for m in geom_data.oMg])
        lo = np.minimum(lo, (centres - radius[:, None]).min(axis=0))
        hi = np.maximum(hi, (centres + radius[:, None]).max(axis=0))
    return lo, hi


def _geometry_radius(geometry_object: pin.GeometryObject) -> float:
    """Half the largest extent of a geometry object (a bounding-sphere radius), 0.1 m if it is unknown."""
    geometry = geometry_object.geometry
    scale = float(np.max(np.abs(geometry_object.meshScale)))  # a mirrored mesh (scale -1) is as large
    for attr in ("radius",):
        if hasattr(geometry, attr) and hasattr(geometry, "halfLength"):
            return scale * math.hypot(geometry.radius, geometry.halfLength)
    if hasattr(geometry, "radius"):
        return scale * float(geometry.radius)
    if hasattr(geometry, "halfSide"):
        return scale * float(np.linalg.norm(geometry.halfSide))
    try:
        geometry.computeLocalAABB()
        box = geometry.aabb_local
        return scale * 0.5 * float(np.linalg.norm(np.asarray(box.max_) - np.asarray(box.min_)))
    except (AttributeError, RuntimeError):
        return 0.1
