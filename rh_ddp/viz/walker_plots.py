"""Figures of the two-link walker's swing scenario: how the plans differ before the impact.

The walker (and so Pinocchio) is imported only when a figure is drawn.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .plots import METHOD_STYLE, _save, _styles, figure, plt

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
    path_styles = _styles({method: (swing[:, 0], 1e3 * swing[:, 1]) for method, swing in swings.items()})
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
    return _save(fig, path, outputs)
