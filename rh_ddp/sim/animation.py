"""The MuJoCo rollouts animated beside the plan's own closed loop: ``rh-ddp simulate --html`` and
``rh-ddp show RESULT.npz --simulation S.npz``.

One lane per method and engine ("HS-DDP plan", "HS-DDP MuJoCo", "RH-DDP plan", "RH-DDP MuJoCo"), one column per
case (d = 0 and the non-zero vertices of D that are on the simulation's grid), on the plan's ground height, in the
case colours of ``rh-ddp show`` (:func:`rh_ddp.viz.meshcat.animate_cases`: a case has one colour in every lane).
The MuJoCo robots are drawn from MuJoCo's state in Pinocchio's coordinates at the plan's steps (terrain offset 0),
before any relabelling, so each drawn link is the physical one; the plan's as ``rh-ddp show`` draws them
(:func:`rh_ddp.viz.meshcat.display_trajectories`).

A simulation file (``rh-ddp simulate --out S.npz``) is read with :func:`load_simulation`, which checks that it
holds the MuJoCo states of every method of the plan, on a grid over this problem's D, starting from this
problem's x0 (one sentence naming the file and the member otherwise).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import RhDdpError
from ..rollout import animated_disturbances

#: The members of a simulation file the animation reads ({method} for each method of the plan).
SIMULATION_MEMBERS = ("ds", "{method}.offset_0.physical_xs", "{method}.plan_xs")


class SimulationFileError(RhDdpError):
    """A simulation file cannot be drawn beside a plan: missing, not a simulation file, or of another problem."""


def mujoco_lane_trajectories(ds: np.ndarray, physical_xs: np.ndarray, cases: np.ndarray) -> dict[str, np.ndarray]:
    """{case label: MuJoCo states (n+1, nx)} of the grid rows ``ds`` that are the animated ``cases``."""
    from ..viz.cases import case_label

    out = {}
    for d in cases:
        rows = np.flatnonzero(np.all(np.isclose(ds, d, rtol=0, atol=1e-12), axis=1))
        if len(rows):
            out[case_label(d)] = physical_xs[rows[0]]
    return out


def simulation_lanes(problem, results: dict, robot, arrays) -> dict[str, dict[str, np.ndarray]]:
    """{lane: {case label: xs}}: for each method its plan's closed loop, then MuJoCo's, under the animated cases."""
    from ..viz import meshcat as viz

    cases = animated_disturbances(problem)
    plan = viz.display_trajectories(problem, results, robot, cases)
    lanes = {}
    for method in results:
        name = viz.METHOD_DISPLAY_NAMES.get(method, method.upper())
        lanes[f"{name} plan"] = plan[method]
        lanes[f"{name} MuJoCo"] = mujoco_lane_trajectories(arrays["ds"], arrays[f"{method}.offset_0.physical_xs"],
                                                           cases)
    return lanes


def animate_simulation(config, problem, results: dict, arrays, **options):
    """(the robot's name, the visualizer) of the plan's lanes beside MuJoCo's (module docstring); ``options`` go to
    :func:`rh_ddp.viz.meshcat.animate_cases`."""
    from ..viz import meshcat as viz
    from ..viz.disturbance_text import describe_disturbances

    robot = config.visual()
    if not isinstance(robot, viz.RobotVisual):  # example-robot-data's RobotWrapper
        robot = viz.RobotVisual(robot.model, robot.visual_model)
    name = viz.robot_name(config.robot_label, robot)
    options.setdefault("title", f"{name}: the plan's closed loop and MuJoCo's, under each d")
    options.setdefault("notes", list(describe_disturbances(problem)))
    options.setdefault("ground_height", config.ground_height)
    lanes = simulation_lanes(problem, results, robot, arrays)
    return name, viz.animate_cases(robot, lanes, float(config.dt), **options)


def write_animation(path, config, problem, results: dict, arrays: dict, nominal: int, force: bool = False,
                    outputs=None):
    """Write the animation (module docstring) to ``path`` (staged in ``outputs`` if given); returns the path."""
    from ..viz import meshcat as viz

    _, vis = animate_simulation(config, problem, results, arrays)
    return viz.write_html(path, vis, title=f"rh-ddp simulate: {config.robot_label}", force=force, outputs=outputs)


def load_simulation(path, problem, methods) -> dict[str, np.ndarray]:
    """The members of the simulation file ``path`` the animation reads (:data:`SIMULATION_MEMBERS`), checked against
    ``problem`` and the plan's ``methods``; :class:`SimulationFileError` (one sentence) if they do not fit."""
    path = Path(path)
    if not path.is_file():
        raise SimulationFileError(f"the simulation file {path} does not exist (write one with rh-ddp simulate "
                                  f"RESULT.npz --out {path.name}).")
    try:
        with np.load(path, allow_pickle=False) as data:
            names = [m.format(method=method) for method in methods for m in SIMULATION_MEMBERS]
            missing = [name for name in dict.fromkeys(names) if name not in data.files]
            if missing:
                raise SimulationFileError(f"{path} is not a simulation of this plan: it has no member {missing[0]} "
                                          f"(rh-ddp simulate --out writes one for each of {', '.join(methods)}).")
            arrays = {name: np.asarray(data[name]) for name in dict.fromkeys(names)}
    except (OSError, ValueError) as exc:
        raise SimulationFileError(f"{path} is not a simulation file rh-ddp can read ({exc}).") from None
    _check_fits(path, arrays, problem, methods)
    return arrays


def _check_fits(path: Path, arrays: dict, problem, methods) -> None:
    ds = arrays["ds"]
    if not (ds.ndim == 2 and ds.shape[1] == problem.disturbance_set.nd and np.all(np.isfinite(ds))):
        raise SimulationFileError(f"{path}: member ds holds {ds.shape} disturbances, not a grid over this plan's D "
                                  f"(nd = {problem.disturbance_set.nd}).")
    shape = (len(ds), problem.horizon + 1, problem.nx)
    for method in methods:
        for member in (f"{method}.offset_0.physical_xs", f"{method}.plan_xs"):
            if arrays[member].shape != shape:
                raise SimulationFileError(f"{path}: member {member} has shape {arrays[member].shape}, this plan's "
                                          f"rollouts over its grid have {shape}: it simulates another plan.")
        if not np.allclose(arrays[f"{method}.plan_xs"][:, 0], problem.x0, rtol=0, atol=1e-9):
            raise SimulationFileError(f"{path}: member {method}.plan_xs starts from another x0 than this plan's: it "
                                      f"simulates another plan.")
