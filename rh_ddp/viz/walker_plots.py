"""Figures of the two-link walker's swing and steps scenarios: how the plans differ before the impact, and, over
K uncertain impacts (d = (d_1, …, d_K) ∈ D^K ⊂ R^{2K}), the paper's Figure 4 as slices of the cost through one
point of D^K and the closed-loop costs leaf by leaf against the plan that knows the leaf's d.

The walker (and so Pinocchio) is imported only when a figure is drawn.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .plots import (METHOD_STYLE, cost_map_panels, draw_cost_maps, figure, method_label, method_styles, plt,
                    save_figure)

#: The pre-impact quantities compared as bars: (label, index into x).
PRE_IMPACT_STATE = (("θ1 (rad)", 2), ("θ2 (rad)", 3), ("θ̇1 (rad/s)", 6), ("θ̇2 (rad/s)", 7), ("v_x (m/s)", 4))


@figure
def plot_pre_impact_states(trajectories: dict[str, np.ndarray], reset_step: int, path, title: str = "",
                           outputs=None) -> Path:
    """How each plan arrives at the impact: one (n+1, nx) trajectory per method (any disturbance: they are the
    same up to x_m), the impact at ``reset_step`` = m.

    Left: the swing foot in the x–z plane from x_0 to the pre-impact state x_m (marked; its x is the new stance
    foot's), and the stance foot. Middle: the pre-impact (θ1, θ2, θ̇1, θ̇2, v_x) of each plan as bars, and the two
    post-impact velocities the disturbance scales, v_x⁺ and θ̇2⁺ of the nominal impact (d = 0), hatched. Right:
    the same quantities of each other plan minus the first plan's (with two or more plans).
    """
    from ..robots import two_link_walker as walker

    m = int(reset_step)
    impact = walker.impact_reset()
    methods = list(trajectories)
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8), gridspec_kw=dict(width_ratios=[1.2, 1.0, 0.8]))
    ax_path, ax_bar, ax_diff = axes
    reference = None
    width = 0.8 / max(len(methods), 1)
    labels = [name for name, _ in PRE_IMPACT_STATE] + ["v_x⁺ (d = 0)", "θ̇2⁺ (d = 0)"]
    swings = {method: np.array([walker.foot_positions(x)[1] for x in np.asarray(trajectories[method])[:m + 1]])
              for method in methods}
    path_styles = method_styles({method: (swing[:, 0], 1e3 * swing[:, 1]) for method, swing in swings.items()})
    for j, method in enumerate(methods):
        xs = np.asarray(trajectories[method])[:m + 1]
        style = METHOD_STYLE.get(method, dict(label=method))
        color = style.get("color")
        swing = swings[method]
        stance = walker.foot_positions(xs[0])[0]
        ax_path.plot(swing[:, 0], 1e3 * swing[:, 1], lw=2, **path_styles[method])
        ax_path.plot(swing[-1, 0], 1e3 * swing[-1, 1], "o", color=color, ms=7)
        ax_path.annotate(f"x_m: foot at x = {swing[-1, 0]:.4f} m, z = {1e3 * swing[-1, 1]:+.2f} mm",
                         (swing[-1, 0], 1e3 * swing[-1, 1]), textcoords="offset points", xytext=(-210, 14 + 14 * j),
                         fontsize=8, color=color)
        ax_path.plot(stance[0], 1e3 * stance[1], "^", color=color, ms=8)
        x_plus = impact.apply(xs[m], np.zeros(walker.ND))
        values = [xs[m, i] for _, i in PRE_IMPACT_STATE] + [x_plus[4], x_plus[7]]
        pos = np.arange(len(values)) + (j - (len(methods) - 1) / 2) * width
        bars = ax_bar.bar(pos, values, width, color=color, label=style.get("label", method))
        for b in bars[len(PRE_IMPACT_STATE):]:
            b.set_hatch("//")
            b.set_alpha(0.7)
        for p, val in zip(pos, values):
            ax_bar.annotate(f"{val:.3f}", (p, val), textcoords="offset points", xytext=(0, 2 if val >= 0 else -10),
                            ha="center", fontsize=7, rotation=90 if len(methods) > 2 else 0)
        values = np.array(values)
        if reference is None:
            reference = (methods[0], values)
        else:
            diff = values - reference[1]
            pos = np.arange(len(values)) + (j - 1 - (len(methods) - 2) / 2) * (0.8 / max(len(methods) - 1, 1))
            bars = ax_diff.bar(pos, diff, 0.8 / max(len(methods) - 1, 1), color=color,
                               label=f"{style.get('label', method)} − {METHOD_STYLE.get(reference[0], {}).get('label', reference[0])}")
            for b in bars[len(PRE_IMPACT_STATE):]:
                b.set_hatch("//")
                b.set_alpha(0.7)
            for p, val in zip(pos, diff):
                ax_diff.annotate(f"{val:+.4f}", (p, val), textcoords="offset points",
                                 xytext=(0, 2 if val >= 0 else -10), ha="center", fontsize=7)
    ax_path.axhline(0.0, color="k", lw=0.8)
    ax_path.set_xlabel("x (m)")
    ax_path.set_ylabel("z (mm)")
    ax_path.set_title(f"swing foot from x_0 to the impact at m = {m} (● x_m); stance foot ▲", fontsize=9)
    ax_path.legend(fontsize=8, loc="upper left")
    ax_bar.axhline(0.0, color="k", lw=0.8)
    ax_bar.set_xticks(np.arange(len(labels)))
    ax_bar.set_xticklabels(labels, rotation=30, ha="right", fontsize=8)
    ax_bar.set_title("pre-impact state x_m; post-impact velocities the disturbance scales (hatched)", fontsize=9)
    ax_bar.legend(fontsize=8)
    ax_diff.axhline(0.0, color="k", lw=0.8)
    ax_diff.set_xticks(np.arange(len(labels)))
    ax_diff.set_xticklabels(labels, rotation=30, ha="right", fontsize=8)
    ax_diff.set_title("difference between the plans", fontsize=9)
    if len(methods) > 1:
        ax_diff.legend(fontsize=8)
    else:
        ax_diff.set_visible(False)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path, outputs)


@figure
def plot_cost_slices(d: np.ndarray, costs: dict[str, np.ndarray], through: np.ndarray, path, labels=("d1", "d2"),
                     title: str = "", outputs=None) -> Path:
    """The paper's Figure 4 over K impacts: row j the cost maps over impact j's own d_j (and RH − HS), the other
    impacts' d held at ``through``'s, on the rows of the tensor grid ``d`` (points, 2K) that lie on that slice.
    ``labels``: the names of one impact's two coordinates (the row's impact number is added)."""
    d, through = np.asarray(d), np.asarray(through)
    K = d.shape[1] // 2
    panels = cost_map_panels(costs)
    fig, axes = plt.subplots(K, len(panels), figsize=(4.6 * len(panels), 4 * K), squeeze=False)
    for j in range(K):
        own = slice(2 * j, 2 * j + 2)
        others = np.ones(d.shape[1], dtype=bool)
        others[own] = False
        on_slice = np.all(d[:, others] == through[others], axis=1)
        draw_cost_maps(fig, axes[j], d[on_slice][:, own], {k: np.asarray(c)[on_slice] for k, c in costs.items()},
                        tuple(f"{label}, impact {j + 1}" for label in labels))
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path, outputs)


@figure
def plot_leaf_costs(leaves: np.ndarray, costs: dict[str, np.ndarray], bound: np.ndarray, path, title: str = "",
                    outputs=None) -> Path:
    """Each method's closed-loop cost at every leaf (a combination of vertices, one a row of ``leaves``) as bars,
    and V*(leaf), the cost of the plan that knows the leaf's d in advance (black ticks): no policy is below it, and
    its maximum bounds every policy's worst case (dashed)."""
    leaves = np.asarray(leaves)
    methods = list(costs)
    n = len(leaves)
    width = 0.8 / max(len(methods), 1)
    fig, ax = plt.subplots(figsize=(max(8.0, 0.45 * n + 2), 4.8))
    x = np.arange(n)
    for j, method in enumerate(methods):
        style = METHOD_STYLE.get(method, {})
        ax.bar(x + (j - (len(methods) - 1) / 2) * width, costs[method], width, color=style.get("color"),
               label=f"{method_label(method)} (closed loop): worst {np.max(costs[method]):.2f}")
    ax.plot(x, bound, "_", color="k", ms=18, mew=2.5, linestyle="none",
            label="V*(leaf): the plan knowing every d_j")
    ax.axhline(np.max(bound), color="k", lw=0.8, ls="--", label=f"lower bound max V* = {np.max(bound):.2f}")
    ax.set_xticks(x)
    ax.set_xticklabels([" | ".join("".join("+" if v > 0 else "−" for v in leaf[i:i + 2])
                                   for i in range(0, len(leaf), 2)) for leaf in leaves],
                       rotation=60, ha="right", fontsize=8)
    ax.set_xlabel("leaf: the sign of (d1, d2) at each impact, | between the impacts")
    ax.set_ylabel("cost J (eq. 2)")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path, outputs)


@figure
def plot_cost_over_ground(landed: dict[str, np.ndarray], fell: dict[str, np.ndarray], planned: np.ndarray,
                          per_ground: np.ndarray, path, title: str = "", outputs=None,
                          mujoco: dict[str, np.ndarray] | None = None) -> Path:
    """Each plan's cost over the ground's offset, executed event-triggered (``landed[plan]``: rows (offset m, cost)
    of the grounds it lands on; ``fell[plan]``: the offsets where it falls or never touches down, marked on the
    axis), the same in MuJoCo (``mujoco[plan]``, rows as ``landed``'s, dashed in the plan's colour), and the
    per-ground optimum at the ``planned`` offsets (black ticks: the plan knowing the ground)."""
    fig, ax = plt.subplots(figsize=(12.0, 4.8))
    for plan, rows in landed.items():
        rows = np.asarray(rows, dtype=float).reshape(-1, 2)
        line, = ax.plot(100 * rows[:, 0], rows[:, 1], "o-", ms=3,
                        label=f"{plan}: worst {rows[:, 1].max():.3g}" if len(rows) else plan)
        sim = np.asarray((mujoco or {}).get(plan, []), dtype=float).reshape(-1, 2)
        if len(sim):
            ax.plot(100 * sim[:, 0], sim[:, 1], "--", color=line.get_color(), lw=1,
                    label=f"{plan} in MuJoCo: worst {sim[:, 1].max():.3g}")
        falls = np.asarray(fell.get(plan, []), dtype=float)
        if falls.size:
            ax.plot(100 * falls, np.full(falls.size, ax.get_ylim()[0]), "x", color=line.get_color(), ms=8,
                    label=f"{plan}: falls at {falls.size} grounds")
    ax.plot(100 * np.asarray(planned), per_ground, "_", color="k", ms=18, mew=2.5, linestyle="none",
            label="per-ground optimum (the plan knowing the ground)")
    ax.set_yscale("log")
    ax.set_xlabel("ground offset h (cm)")
    ax.set_ylabel("cost J (eq. T7)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(alpha=0.3, which="both")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path, outputs)
