"""``rh-ddp simulate --html``: the MuJoCo rollouts animated beside the plan's own closed loop.

One lane per method and engine ("HS-DDP plan", "HS-DDP MuJoCo", "RH-DDP plan", "RH-DDP MuJoCo"), one column per
case (d = 0 and the non-zero vertices of D, on the plan's ground), in the case colours of ``rh-ddp show``
(:func:`rh_ddp.viz.meshcat.animate_cases`). The MuJoCo robots are drawn from MuJoCo's state in Pinocchio's
coordinates at the plan's steps, before any relabelling, so each drawn link is the physical one; the plan's as
``rh-ddp show`` draws them (:func:`rh_ddp.viz.meshcat.display_trajectories`).
"""

from __future__ import annotations

import numpy as np

from ..rollout import animated_disturbances


def mujoco_lane_trajectories(ds: np.ndarray, physical_xs: np.ndarray, cases: np.ndarray) -> dict[str, np.ndarray]:
    """{case label: MuJoCo states (n+1, nx)} of the grid rows ``ds`` that are the animated ``cases``."""
    from ..viz.cases import case_label

    out = {}
    for d in cases:
        rows = np.flatnonzero(np.all(np.isclose(ds, d, rtol=0, atol=1e-12), axis=1))
        if len(rows):
            out[case_label(d)] = physical_xs[rows[0]]
    return out


def write_animation(path, config, problem, results: dict, arrays: dict, nominal: int, force: bool = False,
                    outputs=None):
    """Write the animation (module docstring) to ``path`` (staged in ``outputs`` if given); returns the path."""
    from ..viz import meshcat as viz

    cases = animated_disturbances(problem)
    robot = config.visual()
    if not isinstance(robot, viz.RobotVisual):  # example-robot-data's RobotWrapper
        robot = viz.RobotVisual(robot.model, robot.visual_model)
    plan = viz.display_trajectories(problem, results, robot, cases)
    lanes = {}
    for method in results:
        name = method.upper()
        lanes[f"{name} plan"] = plan[method]
        lanes[f"{name} MuJoCo"] = mujoco_lane_trajectories(arrays["ds"], arrays[f"{method}.offset_0.physical_xs"],
                                                           cases)
    vis = viz.animate_cases(robot, lanes, float(config.dt),
                            title=f"{config.robot_label}: the plan's closed loop and MuJoCo's, under each d",
                            notes=_notes(problem))
    return viz.write_html(path, vis, title=f"rh-ddp simulate: {config.robot_label}", force=force, outputs=outputs)


def _notes(problem) -> list[str]:
    from ..viz.disturbance_text import describe_disturbances

    return list(describe_disturbances(problem))
