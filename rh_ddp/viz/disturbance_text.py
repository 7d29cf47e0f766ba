"""What each component of d does, in words, for the animation's legend: "d1 scales base v_z by (1 + d1)".

A column header of the animation says only "d = (+0.30, -0.30)"; which velocity each number acts on is in the
problem's resets (a :class:`rh_ddp.legged.VelocityDisturbance` knows its coordinates, kinds and nominal values) and
the coordinates' names are in the Pinocchio model (joint names, and the components of a free-flyer's or other
multi-dof joint's velocity).
"""

from __future__ import annotations

#: Names of the velocity components of Pinocchio's multi-dof joints, by the joint's short name.
_JOINT_VELOCITY_COMPONENTS = {
    "JointModelFreeFlyer": ("v_x", "v_y", "v_z", "ω_x", "ω_y", "ω_z"),
    "JointModelSpherical": ("ω_x", "ω_y", "ω_z"),
    "JointModelSphericalZYX": ("ω_z", "ω_y", "ω_x"),
    "JointModelPlanar": ("v_x", "v_y", "ω_z"),
    "JointModelTranslation": ("v_x", "v_y", "v_z"),
}


def velocity_coordinate_names(model) -> list[str]:
    """A name for each of the model's nv velocity coordinates: 'base v_z' for a free-flyer root joint's, 'hip_x
    velocity' for a one-dof joint's, '<joint> ω_x' for another multi-dof joint's."""
    names = [f"v[{i}]" for i in range(model.nv)]
    for j in range(1, model.njoints):
        joint, name = model.joints[j], model.names[j]
        kind = joint.shortname()
        if joint.nv == 1:
            names[joint.idx_v] = f"{name} velocity"
            continue
        owner = "base" if j == 1 and kind == "JointModelFreeFlyer" else name
        components = _JOINT_VELOCITY_COMPONENTS.get(kind, tuple(f"v[{i}]" for i in range(joint.nv)))
        for i, component in enumerate(components):
            names[joint.idx_v + i] = f"{owner} {component}"
    return names


def _number(value: float) -> str:
    return f"{value:g}"


def describe_velocity_disturbance(disturbance, model, first: int = 1) -> list[str]:
    """One line per component of a :class:`rh_ddp.legged.VelocityDisturbance`, numbered from ``first``:
    'd1 scales base v_z by (1 + d1)', 'd2 offsets hip_x velocity by 0.1 + d2'."""
    names = velocity_coordinate_names(model)
    lines = []
    for j, (coordinates, kind, nominal) in enumerate(zip(disturbance.coordinates, disturbance.kinds,
                                                         disturbance.nominal)):
        d = f"d{first + j}"
        what = " and ".join(names[i] for i in coordinates)
        if kind == "scale":
            lines.append(f"{d} scales {what} by ({_number(nominal)} + {d})")
        else:
            lines.append(f"{d} offsets {what} by {d}" if nominal == 0 else
                         f"{d} offsets {what} by {_number(nominal)} + {d}")
    return lines


def describe_disturbances(problem) -> list[str]:
    """The lines for every reset of ``problem``, the components of d numbered across the resets in order (as
    the disturbance set stacks them); a reset whose disturbance is not a velocity disturbance (a user function)
    gets one line saying which components it takes."""
    lines, first = [], 1
    for segment in problem.reset_segments:
        reset, nd = segment.node.reset, segment.node.disturbances.nd
        disturbance, model = getattr(reset, "disturbance", None), getattr(reset, "model", None)
        if model is not None and all(hasattr(disturbance, a) for a in ("coordinates", "kinds", "nominal")):
            lines += describe_velocity_disturbance(disturbance, model, first)
        else:
            span = f"d{first}" if nd == 1 else f"d{first}..d{first + nd - 1}"
            lines.append(f"{span}: the impact at step {segment.lo}'s own disturbance function")
        first += nd
    return lines
