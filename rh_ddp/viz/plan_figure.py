"""The figure ``rh-ddp plan`` saves beside every result: the gaits under d = 0 and every vertex of D over one
another, and the closed-loop cost over D as a heat map.

One row per method. In each row, from the left: the robot seen from the side (x forward, z up) where the cases
part most after the first touchdown (the disturbance acts at the reset: before it every case is the same) and at
the end, one stick figure per case (each joint joined to
its parent, the contact frames to their joints), semi-transparent, in the case's colour (the animation's:
:mod:`rh_ddp.viz.cases`), over the paths of the base (solid) and of the contact frames (thin) over the whole
motion, each touchdown marked with a cross; then the base's path in the x–z plane from the first touchdown on,
scaled to itself (the centimetres by which the cases part); the base's height against time; then the cost of the method's
closed-loop rollouts on the plan's grid over D, on one colour scale for all rows, its worst point starred.

The cost map: for nd = 1 the curve J(d); for nd = 2 the map over (d1, d2); for nd > 2 its projection onto
(d1, d2), each cell showing the worst cost over the other components at that (d1, d2) (the robust view: the
largest cost the other components can make there). Grid points of a polytope D that is not a box leave the
cells outside it blank.

    fig = draw_plan_figure(problem, {"hs-ddp": r_hs, "rh-ddp": r_rh}, grid_ds, {"hs-ddp": J_hs, "rh-ddp": J_rh},
                           ground_height=0.0)

:func:`write_plan_figure` stages it as a PNG in a :class:`rh_ddp.outputs.StagedOutputs` (published with the
result file, never over an existing file without ``force``); :func:`plan_figure_path` is where the plan puts it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from .cases import METHOD_DISPLAY_NAMES, case_label
from .gait_overlay import case_colours, problem_model, root_frame

#: The opacity of the stick figures (each case over the others).
FIGURE_ALPHA = 0.6
#: Dots per inch of the saved PNG.
DPI = 100


def plan_figure_path(result_path) -> Path:
    """Where ``rh-ddp plan`` saves the figure of the result ``result_path``: beside it, ``<stem>_gaits.png``."""
    result_path = Path(result_path)
    return result_path.with_name(f"{result_path.stem}_gaits.png")


def stick_segments(model, q: np.ndarray, frames=()) -> np.ndarray:
    """The segments (s, 2, 3) of the robot's stick figure at configuration q: each joint's origin joined to its
    parent's (the universe's own joint left out), and each named frame's origin to its parent joint's."""
    import pinocchio as pin

    data = model.createData()
    pin.framesForwardKinematics(model, data, np.asarray(q, dtype=float))
    segments = [(data.oMi[model.parents[j]].translation, data.oMi[j].translation)
                for j in range(2, model.njoints) if model.parents[j] > 0]
    for name in frames:
        if model.existFrame(name):
            frame = model.getFrameId(name)
            segments.append((data.oMi[model.frames[frame].parentJoint].translation, data.oMf[frame].translation))
    return np.array(segments, dtype=float).reshape(-1, 2, 3)


def draw_plan_figure(problem, results: Mapping[str, object], grid_ds, grid_costs: Mapping[str, np.ndarray], *,
                     ground_height: float | None = None, title: str | None = None):
    """The figure (module docstring): ``results`` {method: SolveResult or Policy}, ``grid_ds`` (g, nd) the grid over
    D and ``grid_costs`` {method: (g,)} the closed-loop costs there; a matplotlib Figure."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from ..contact_forces import contact_frames, frame_positions_along
    from ..rollout import animated_disturbances, evaluate

    model = problem_model(problem)
    frames = contact_frames(problem)
    ds = animated_disturbances(problem)
    colours = case_colours(ds)
    dt = next((getattr(node.dynamics, "dt", None) for node in problem.nodes if node.has_control), None) or 1.0
    grid_ds = np.atleast_2d(np.asarray(grid_ds, dtype=float))
    costs = {m: np.asarray(grid_costs[m], dtype=float) for m in results}
    finite = np.concatenate([c[np.isfinite(c)] for c in costs.values()] or [np.zeros(1)])
    scale = (float(finite.min()), float(finite.max()) if finite.max() > finite.min() else float(finite.min()) + 1.0)
    figure, axes = plt.subplots(len(results), 5, figsize=(21.0, 3.6 * len(results)), squeeze=False,
                                gridspec_kw={"width_ratios": [1.0, 1.0, 1.0, 1.0, 0.9]})
    for row, (method, result) in enumerate(results.items()):
        name = METHOD_DISPLAY_NAMES.get(method, method)
        evaluation = evaluate(problem, getattr(result, "policy", result), ds)
        base = frame_positions_along(problem, evaluation.xs, [root_frame(model)])[:, :, 0]  # (cases, n+1, 3)
        feet = frame_positions_along(problem, evaluation.xs, frames) if frames else None
        parted = widest_spread_step(base, problem.reset_steps[0])
        for ax, step, when in ((axes[row][0], parted, f"at t = {dt * parted:.3g} s, where the cases part most"),
                               (axes[row][1], base.shape[1] - 1, "at the end")):
            _draw_side_view(ax, model, frames, evaluation.xs, base, feet, colours, step, problem.reset_steps)
            if ground_height is not None:
                ax.axhline(ground_height, color="0.5", lw=1.0, ls="--")
            ax.set(title=f"{name}: {when}", xlabel="x [m]", ylabel="z [m]")
        _draw_base_path(axes[row][2], base, colours, problem.reset_steps)
        axes[row][2].set_title(f"{name}: base path from the first touchdown (x), end (o)", fontsize=10)
        height = axes[row][3]
        t = dt * np.arange(base.shape[1])
        for case, (d, colour) in enumerate(zip(evaluation.ds, colours)):
            height.plot(t, base[case, :, 2], color=colour, lw=1.5, label=case_label(d))
            for step in problem.reset_steps:
                height.scatter(t[step], base[case, step, 2], color=colour, marker="x", s=36, zorder=3)
        height.set(title=f"{name}: base height ({root_frame(model)})", xlabel="t [s]", ylabel="z [m]")
        height.grid(alpha=0.3)
        draw_cost_over_d(figure, axes[row][4], grid_ds, costs[method], scale, name)
    axes[0][3].legend(loc="best", fontsize=7)
    if title:
        figure.suptitle(title)
    figure.tight_layout()
    return figure


def widest_spread_step(base: np.ndarray, first_reset: int) -> int:
    """The step after ``first_reset`` at which the cases' base positions (cases, n+1, 3) lie furthest apart (the
    largest distance of a case from the cases' mean; diverged rows left out): the disturbance acts at the reset, so
    every case is the same before it."""
    after = base[:, first_reset + 1:]
    if after.shape[1] == 0:
        return base.shape[1] - 1
    with np.errstate(invalid="ignore"):
        spread = np.nanmax(np.linalg.norm(after - np.nanmean(after, axis=0), axis=2), axis=0)
    spread = np.where(np.isfinite(spread), spread, -1.0)
    return first_reset + 1 + int(np.argmax(spread))


def _draw_base_path(ax, base, colours, reset_steps) -> None:
    """The base's path in the x–z plane from the first touchdown to the end, scaled to itself (the cases part by
    centimetres), each case in its colour, the touchdown crossed and the end circled."""
    start = reset_steps[0]
    for case, colour in enumerate(colours):
        ax.plot(base[case, start:, 0], base[case, start:, 2], color=colour, lw=1.5)
        ax.scatter(base[case, start, 0], base[case, start, 2], color=colour, marker="x", s=36, zorder=3)
        ax.scatter(base[case, -1, 0], base[case, -1, 2], color=colour, marker="o", s=24, zorder=3,
                   facecolors="none")
    ax.set(xlabel="x [m]", ylabel="z [m]")
    ax.grid(alpha=0.3)


def _draw_side_view(ax, model, frames, xs, base, feet, colours, step: int, reset_steps) -> None:
    """Every case's stick figure at ``step`` over its base and contact-frame paths, touchdowns crossed."""
    for case, colour in enumerate(colours):
        ax.plot(base[case, :, 0], base[case, :, 2], color=colour, lw=1.4, alpha=0.9)
        if feet is not None:
            for j in range(feet.shape[2]):
                ax.plot(feet[case, :, j, 0], feet[case, :, j, 2], color=colour, lw=0.7, alpha=0.6)
        at = min(step, len(xs[case]) - 1)
        if np.all(np.isfinite(xs[case][at, :model.nq])):
            for a, b in stick_segments(model, xs[case][at, :model.nq], frames):
                ax.plot([a[0], b[0]], [a[2], b[2]], color=colour, lw=2.2, alpha=FIGURE_ALPHA,
                        solid_capstyle="round")
        for reset in reset_steps:
            points = [base[case, reset]] + ([] if feet is None else list(feet[case, reset]))
            points = np.array([p for p in points if np.all(np.isfinite(p))]).reshape(-1, 3)
            ax.scatter(points[:, 0], points[:, 2], color=colour, marker="x", s=30, zorder=3)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)


def cost_cells(ds: np.ndarray, costs: np.ndarray):
    """(d1 values, d2 values, cells (len d1, len d2)) of the cost over the grid, projected onto (d1, d2): each cell
    the worst cost over the points with that (d1, d2) (all of the other components), NaN where there is none."""
    d1, i = np.unique(ds[:, 0], return_inverse=True)
    d2, j = np.unique(ds[:, 1], return_inverse=True)
    cells = np.full((len(d1), len(d2)), np.nan)
    for a, b, c in zip(i.ravel(), j.ravel(), costs):
        cells[a, b] = c if np.isnan(cells[a, b]) else max(cells[a, b], c)
    return d1, d2, cells


def draw_cost_over_d(figure, ax, ds: np.ndarray, costs: np.ndarray, scale: tuple[float, float], name: str) -> None:
    """The cost over D in ``ax`` (module docstring): a curve for nd = 1, a heat map over (d1, d2) otherwise."""
    worst = int(np.nanargmax(np.where(np.isfinite(costs), costs, -np.inf)))
    if ds.shape[1] == 1:
        order = np.argsort(ds[:, 0])
        ax.plot(ds[order, 0], costs[order], color="0.2", lw=1.5)
        ax.plot(ds[worst, 0], costs[worst], "r*", ms=11)
        ax.set(xlabel="d1", ylabel="closed-loop cost J", ylim=(scale[0] - 0.05 * (scale[1] - scale[0]),
                                                               scale[1] + 0.05 * (scale[1] - scale[0])))
        ax.grid(alpha=0.3)
    else:
        d1, d2, cells = cost_cells(ds, costs)
        image = ax.pcolormesh(d1, d2, np.ma.masked_invalid(cells).T, cmap="viridis", vmin=scale[0], vmax=scale[1],
                              shading="nearest")
        ax.plot(ds[worst, 0], ds[worst, 1], "r*", ms=11)
        figure.colorbar(image, ax=ax, label="closed-loop cost J" + (" (worst over d3…)" if ds.shape[1] > 2 else ""))
        ax.set(xlabel="d1", ylabel="d2")
    ax.set_title(f"{name}: cost over D, worst {costs[worst]:.3g} at d = ("
                 + ", ".join(f"{c:+.2f}" for c in ds[worst]) + ")", fontsize=9)


def write_plan_figure(path, problem, results, grid_ds, grid_costs, *, ground_height=None, title=None,
                      force: bool = False, outputs=None) -> Path:
    """Draw the figure and stage it as a PNG at ``path`` in ``outputs`` (a :class:`rh_ddp.outputs.StagedOutputs`;
    written atomically on its own without one). An existing file is kept unless ``force``. Returns the path."""
    import matplotlib.pyplot as plt

    from ..outputs import write_atomically

    figure = draw_plan_figure(problem, results, grid_ds, grid_costs, ground_height=ground_height, title=title)
    try:
        def render(handle):
            figure.savefig(handle, format="png", dpi=DPI)

        publish = write_atomically if outputs is None else outputs.add
        return publish(path, render, force=force, what="figure")
    finally:
        plt.close(figure)
