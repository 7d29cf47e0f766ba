"""``rh-ddp simulate``: a plan's stored HS-DDP and RH-DDP policies replayed in MuJoCo over a grid of D and terrain
offsets, beside the plan's own closed loop (:mod:`rh_ddp.sim.run` runs them, :mod:`rh_ddp.sim.report` measures).

:func:`simulate` checks every input before any work (the engine, the grid, the offsets, the output paths, MuJoCo
installed, the result file and the problem its stored config builds now), builds the MuJoCo model and checks it
against Pinocchio (:func:`rh_ddp.sim.model.check_against_pinocchio`), then runs. The grid over D is the plan's
(:meth:`rh_ddp.problem.DisturbanceSet.grid`: every vertex of the box, its centre for an odd count, and interior
points), with d = 0 added when it is not on it; the offsets always include 0 (the plan's ground).
"""

from __future__ import annotations

import importlib
import math
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import RhDdpError
from ..outputs import StagedOutputs, check_distinct, check_output
from ..progress import phase

ENGINES = ("mujoco",)
#: How the stored policies' feedback is executed: "as-planned", u = ū_k + K_k (x ⊖ x̄_k) as the package defines it;
#: "contact-consistent", a diagnostic: the gains' part on the stance contacts' velocity removed
#: (:func:`rh_ddp.legged.contact_feedback.without_contact_velocity_feedback`: what the default ``[solver] feedback``
#: stores unless it verifies worse), to see whether a fall comes from it.
FEEDBACK = ("as-planned", "contact-consistent")


class SimulateError(RhDdpError):
    """A bad input to ``rh-ddp simulate`` (one sentence naming it)."""


def require_mujoco():
    """The mujoco module, or SimulateError saying which extra to install."""
    try:
        return importlib.import_module("mujoco")
    except ImportError:
        raise SimulateError("rh-ddp simulate needs MuJoCo, which is not installed: pip install 'rh-ddp[sim]' "
                            "(the sim extra).") from None


def parse_offsets(text: str | None) -> list[float]:
    """``"0.01,-0.02"`` -> [0.0, 0.01, -0.02]: the terrain offsets (m), 0 first, each finite and once."""
    offsets = [0.0]
    if text is None:
        return offsets
    for part in str(text).split(","):
        try:
            h = float(part)
        except ValueError:
            raise SimulateError(f"--terrain-offset: {part.strip()!r} is not a number (give heights in m, "
                                f"comma-separated, e.g. 0.01,-0.01).") from None
        if not math.isfinite(h) or abs(h) > 1.0:
            raise SimulateError(f"--terrain-offset: {part.strip()!r} is not a height within ±1 m.")
        if h not in offsets:
            offsets.append(h)
    return offsets


def terrain_clearance(problem, ground_height: float) -> tuple[float, str] | None:
    """(the least height above the plan's ground at x0, m, of the contact frames that touch down on the terrain,
    that frame): the frames of the plan's contacts and impacts but those its first mode holds on the ground
    (:func:`rh_ddp.sim.model.stance_frames_of`, which stand on the ground plane a terrain offset does not move).
    A terrain offset at or above it puts the terrain over that foot at the start. None without such a frame."""
    import pinocchio as pin

    from .model import contact_frames_of, stance_frames_of

    stance = set(stance_frames_of(problem))
    frames = [f for f in contact_frames_of(problem) if f not in stance]
    if not frames:
        return None
    model = problem.state.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.asarray(problem.x0[:model.nq], dtype=float))
    heights = {f: float(data.oMf[model.getFrameId(f)].translation[2]) - float(ground_height) for f in frames}
    lowest = min(heights, key=heights.get)
    return heights[lowest], lowest


def check_terrain_offsets(problem, ground_height: float, offsets) -> None:
    """:class:`SimulateError` in one sentence for a terrain offset at or above :func:`terrain_clearance`."""
    clearance = terrain_clearance(problem, ground_height)
    if clearance is None:
        return
    height, frame = clearance
    above = [h for h in offsets if h >= height]
    if above:
        raise SimulateError(f"--terrain-offset {above[0]:g} puts the terrain at or above the foot {frame!r}, which "
                            f"starts {height:.4g} m above the plan's ground: give offsets below {height:.4g} m.")


#: The loosest ``--model-tolerance`` (relative) ``rh-ddp simulate`` accepts: beyond it MuJoCo's robot is another
#: robot, and its replay would judge the plan against the wrong one.
MAX_MODEL_TOLERANCE = 0.05


def check_model_tolerance(model_tolerance) -> None:
    """SimulateError unless ``model_tolerance`` is None or a number in (0, :data:`MAX_MODEL_TOLERANCE`]."""
    if model_tolerance is not None and (isinstance(model_tolerance, bool) or
                                        not isinstance(model_tolerance, (int, float)) or
                                        not 0 < model_tolerance <= MAX_MODEL_TOLERANCE):
        raise SimulateError(f"--model-tolerance {model_tolerance!r}: give a relative tolerance above 0 and at most "
                            f"{MAX_MODEL_TOLERANCE:g}.")


def check_inputs(engine: str, grid, out, html, force: bool, result_path,
                 feedback: str = FEEDBACK[0], model_tolerance: float | None = None) -> tuple[Path | None, Path | None]:
    if engine not in ENGINES:
        raise SimulateError(f"--engine {engine!r}: the engines are {', '.join(ENGINES)}.")
    check_model_tolerance(model_tolerance)
    if feedback not in FEEDBACK:
        raise SimulateError(f"feedback {feedback!r}: give one of {', '.join(FEEDBACK)}.")
    if grid is not None and (isinstance(grid, bool) or not isinstance(grid, int) or not 1 <= grid <= 101):
        raise SimulateError(f"--grid {grid!r}: give a number of points per axis of D from 1 to 101.")
    out = None if out is None else check_output(out, force=force, what="simulation result file")
    html = None if html is None else check_output(html, force=force, what="HTML file")
    check_distinct({"the plan's result file": Path(result_path), "the simulation result file": out,
                    "the HTML file": html})
    return out, html


def load_plan(result_path):
    """(config, problem, {method: SolveResult}) of a plan's result file, checked as ``rh-ddp show`` checks it."""
    from ..config import stored_config
    from ..io import ResultFileError
    from ..plan import load_plan_results

    results, metadata = load_plan_results(result_path)
    config = stored_config(metadata, result_path)
    problem = config.problem
    for method, result in results.items():
        if result.xs.shape != (problem.horizon + 1, problem.nx) or result.Ks.shape[-1] != problem.ndx:
            raise ResultFileError(f"{result_path}: the {method} policy's trajectory has shape {result.xs.shape}, but "
                                  f"the problem its stored config builds now needs "
                                  f"{(problem.horizon + 1, problem.nx)}.")
    return config, problem, results


def sim_model_of(config, problem, tolerance: float | None = None):
    """The :class:`rh_ddp.sim.model.SimModel` of a plan, checked against Pinocchio's to ``tolerance`` (relative;
    default :data:`rh_ddp.sim.model.CHECK_TOL`)."""
    from .model import (CHECK_TOL, SimModelError, build_sim_model, check_against_pinocchio, ground_height_of,
                        robot_urdf)

    sim = build_sim_model(problem, problem.state.model, robot_urdf(config.text, config.base_dir),
                          ground_height=ground_height_of(problem, config.text), friction=config.friction, dt=config.dt)
    try:
        sim.meta["check"] = check_against_pinocchio(sim, tol=CHECK_TOL if tolerance is None else tolerance)
    except SimModelError as exc:
        raise SimModelError(f"{exc} A model loaded with a small known defect (the report of the replay holds every "
                            f"difference measured) is replayed with rh-ddp simulate --model-tolerance T "
                            f"(at most {MAX_MODEL_TOLERANCE:g}).") from None
    return sim


def grid_of(problem, points: int) -> tuple[np.ndarray, int]:
    """(the grid over D with d = 0 on it, the index of d = 0)."""
    ds = problem.disturbance_set.grid(points)
    zero = np.flatnonzero(~np.any(ds, axis=1))
    if not len(zero):
        ds = np.vstack([np.zeros((1, ds.shape[1])), ds])
        zero = [0]
    return ds, int(zero[0])


def simulate(result_path, *, engine: str = "mujoco", grid: int | None = None, terrain_offsets=(0.0,), out=None,
             html=None, force: bool = False, model_tolerance: float | None = None,
             feedback: str = FEEDBACK[0]) -> tuple[dict, dict]:
    """Replay both stored policies of the plan ``result_path`` in MuJoCo (module docstring). Returns (the JSON-ready
    report, the arrays), and writes ``out`` (.npz) and ``html`` if given. ``model_tolerance``: how far (relative)
    the MuJoCo model may differ from Pinocchio's (default :data:`rh_ddp.sim.model.CHECK_TOL`; the report holds
    the differences measured). ``feedback``: one of :data:`FEEDBACK` (the report says which ran; the plan's own
    closed loop beside it is that of the policy run). The report holds each stored policy's feedback on its stance
    contacts' displacement and velocity either way (:func:`rh_ddp.legged.contact_feedback.contact_velocity_gains`)."""
    out, html = check_inputs(engine, grid, out, html, force, result_path, feedback, model_tolerance)
    offsets = [0.0] + [float(h) for h in terrain_offsets if float(h) != 0.0]
    mujoco = require_mujoco()
    from ..rollout import evaluate
    from ..legged.contact_feedback import contact_velocity_gains, without_contact_velocity_feedback
    from .model import FOOT_RADIUS
    from .report import run_record, summary, task_costs
    from .run import PolicyRunner

    config, problem, results = load_plan(result_path)
    sim = sim_model_of(config, problem, model_tolerance)
    check_terrain_offsets(problem, sim.ground_height, offsets)
    ds, nominal = grid_of(problem, grid if grid is not None else config.grid_points)
    arrays = {"ds": ds, "terrain_offsets": np.asarray(offsets)}
    blocks = [{"offset": h, "methods": {}, "runs": {}} for h in offsets]
    gains = {}
    for method, result in results.items():
        policy = result.policy
        gains[method] = _gain_summary(contact_velocity_gains(problem, policy))
        if feedback == "contact-consistent":
            policy = without_contact_velocity_feedback(problem, policy)
        plan = evaluate(problem, policy, ds)
        arrays[f"{method}.plan_xs"] = plan.xs
        plan_costs = task_costs(problem, plan.xs, plan.us)
        runner = PolicyRunner(sim, problem, policy)
        for i, h in enumerate(offsets):
            with phase(f"MuJoCo: {method}, terrain {h:+g} m", total=len(ds), unit="runs") as shown:
                runs = []
                for j, d in enumerate(ds):
                    runs.append(runner.run(d, terrain_offset=h))
                    shown.advance()
            records = [run_record(problem, config.falls, run, plan.xs[j]) for j, run in enumerate(runs)]
            blocks[i]["methods"][method] = summary(records, nominal, plan_costs)
            blocks[i]["runs"][method] = records
            arrays[f"{method}.offset_{i}.xs"] = np.stack([r.xs for r in runs])
            arrays[f"{method}.offset_{i}.us"] = np.stack([r.us for r in runs])
            arrays[f"{method}.offset_{i}.physical_xs"] = np.stack([r.physical_xs for r in runs])
    sim.set_ground(sim.ground_height)
    report = {
        "result": str(result_path), "rh_ddp_version": __version__, "mujoco": mujoco.__version__, "engine": engine,
        "plan": {"robot": config.robot_label, "dt": config.dt, "horizon": problem.horizon,
                 "reset_steps": list(problem.reset_steps), "fall_rule": dict(config.fall_rule)},
        "model": {"urdf": sim.urdf, "timestep": float(sim.mj_model.opt.timestep), "substeps": sim.substeps,
                  "foot_radius": FOOT_RADIUS, "friction": sim.friction, "ground_height": sim.ground_height,
                  "contact_frames": sim.frames, "check": {k: float(v) for k, v in sim.meta["check"].items()}},
        "grid_points": len(ds), "nominal_index": nominal, "ds": ds.tolist(), "offsets": blocks,
        "feedback": feedback, "contact_velocity_gains": gains,
    }
    if out is not None or html is not None:
        from .report import write_result

        with StagedOutputs() as outputs:
            if out is not None:
                report["out"] = str(out)
                write_result(out, report, arrays, force=force, outputs=outputs)
            if html is not None:
                from .animation import write_animation

                report["html"] = str(write_animation(html, config, problem, results, arrays, nominal, force=force,
                                                     outputs=outputs))
    return report, arrays


def _gain_summary(gains: dict) -> dict:
    """The median and the largest over the stance nodes of each gain measure (N·m per m/s; N·m per rad/s), and the
    node of the largest."""
    out = {}
    for key in ("on_contacts", "on_positions", "on_motion"):
        values = gains[key]
        out[f"median_{key}"] = float(np.median(values)) if len(values) else 0.0
        out[f"max_{key}"] = float(values.max()) if len(values) else 0.0
        out[f"max_{key}_step"] = int(gains["steps"][np.argmax(values)]) if len(values) else None
    return out
