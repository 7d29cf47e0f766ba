"""The gaits under every disturbance vertex drawn over one another: what the side-by-side animation cannot show.

The closed-loop rollouts of each method under d = 0 and every vertex of D differ by centimetres; in the animation's
grid each robot is 80 px wide and the differences vanish. Here, one column of panels per method (x
forward, z up, as the animation): the height and forward position of the robot's base (its root joint) against
time, and the paths of its contact frames seen from the side, each panel scaled to its own paths, each case in its
colour (the animation's: :data:`rh_ddp.viz.cases.CASE_COLORS`), the state at each touchdown (x_m, before each
reset) marked with a cross, and the ground's height as a line.

    fig = plot_gait_overlay(problem, {"hs-ddp": r_hs, "rh-ddp": r_rh}, ground_height=0.0)
    fig.savefig("overlay.png")
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .cases import CASE_COLORS, NOMINAL_COLOR, case_label


def problem_model(problem):
    """The Pinocchio model of the problem's dynamics (the first mode that has one)."""
    for node in problem.nodes:
        model = getattr(node.dynamics, "model", None)
        if model is not None and hasattr(model, "nq"):
            return model
    raise ValueError("the problem's dynamics hold no Pinocchio model: there is no robot to trace.")


def root_frame(model) -> str:
    """The frame of the first joint after the universe (a floating base's root, or the first link's joint)."""
    return model.names[1]


def case_colours(ds) -> list[tuple]:
    """The colour of each case, as the animation draws it: d = 0 dark grey, the others in CASE_COLORS order."""
    colours, others = [], iter(CASE_COLORS * (1 + len(ds) // len(CASE_COLORS)))
    for d in ds:
        colours.append(NOMINAL_COLOR if not np.any(d) else next(others))
    return colours


def plot_gait_overlay(problem, results: Mapping[str, object], *, ground_height: float | None = None, ds=None,
                      method_names: Mapping[str, str] | None = None):
    """A matplotlib figure: one side-view panel per method of ``results`` ({method: SolveResult or Policy}), the
    base and contact-frame paths of its closed-loop rollouts under ``ds`` (default: d = 0 and the non-zero
    vertices of D, as the animation) over one another, touchdowns marked; ``ground_height``: a line at that z."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from ..contact_forces import contact_frames, frame_positions_along
    from ..rollout import animated_disturbances, evaluate

    model = problem_model(problem)
    frames = contact_frames(problem)
    ds = animated_disturbances(problem) if ds is None else np.atleast_2d(np.asarray(ds, dtype=float))
    colours = case_colours(ds)
    names = {"hs-ddp": "HS-DDP", "rh-ddp": "RH-DDP", **(method_names or {})}
    # three rows, each scaled to its own paths (the cases differ by centimetres, after the impact): the base's
    # height and its forward position against time, and the contact frames seen from the side
    dt = next((getattr(node.dynamics, "dt", None) for node in problem.nodes if node.has_control), None) or 1.0
    figure, axes = plt.subplots(3, len(results), figsize=(6.0 * len(results), 8.4), squeeze=False)
    for column, (method, result) in enumerate(results.items()):
        height, forward, side = (axes[row][column] for row in range(3))
        evaluation = evaluate(problem, getattr(result, "policy", result), ds)
        base = frame_positions_along(problem, evaluation.xs, [root_frame(model)])[:, :, 0]  # (cases, n+1, 3)
        feet = frame_positions_along(problem, evaluation.xs, frames) if frames else None
        t = dt * np.arange(base.shape[1])
        for case, (d, colour) in enumerate(zip(evaluation.ds, colours)):
            height.plot(t, base[case, :, 2], color=colour, lw=1.6, label=case_label(d))
            forward.plot(t, base[case, :, 0], color=colour, lw=1.6)
            if feet is not None:
                for j in range(len(frames)):
                    side.plot(feet[case, :, j, 0], feet[case, :, j, 2], color=colour, lw=1.0, alpha=0.7)
            for i, step in enumerate(problem.reset_steps):
                touchdown = "touchdown (x_m)" if case == 0 and i == 0 else None
                height.scatter(t[step], base[case, step, 2], color=colour, marker="x", s=40, zorder=3, label=touchdown)
                forward.scatter(t[step], base[case, step, 0], color=colour, marker="x", s=40, zorder=3)
                if feet is not None:
                    side.scatter(feet[case, step, :, 0], feet[case, step, :, 2], color=colour, marker="x", s=40,
                                 zorder=3)
        if ground_height is not None and feet is not None:
            side.axhline(ground_height, color="0.5", lw=1.0, ls="--", label="ground")
            side.legend(loc="best", fontsize=8)
        name = names.get(method, method)
        height.set(title=f"{name}: base height ({root_frame(model)})", xlabel="t [s]", ylabel="z [m]")
        forward.set(title=f"{name}: base forward position", xlabel="t [s]", ylabel="x [m]")
        side.set(title=f"{name}: contact frames, side view" if feet is not None else "no contact frames",
                 xlabel="x [m]", ylabel="z [m]")
        for ax in (height, forward, side):
            ax.grid(alpha=0.3)
    axes[0][-1].legend(loc="best", fontsize=8)
    figure.tight_layout()
    return figure
