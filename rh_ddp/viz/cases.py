"""The cases an animation draws: their labels ('d = 0 (nominal)', 'd = (+0.20, -0.20)'), their colours, and
the names shown for the methods. Shared by the Meshcat animation and the matplotlib overlay, so a case has one
colour everywhere."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

#: The nominal case's colour (dark grey) and the colours of the other cases, in order (matplotlib's tab10 without
#: its grey, which would be confused with the nominal one).
NOMINAL_COLOR = (0.25, 0.25, 0.25)
CASE_COLORS = ((0.122, 0.467, 0.706), (1.000, 0.498, 0.055), (0.173, 0.627, 0.173), (0.839, 0.153, 0.157),
               (0.580, 0.404, 0.741), (0.549, 0.337, 0.294), (0.890, 0.467, 0.761), (0.737, 0.741, 0.133),
               (0.090, 0.745, 0.812))
NOMINAL_LABEL = "d = 0 (nominal)"

#: Names shown for the method keys the demos use; any other key is shown as it is.
METHOD_DISPLAY_NAMES = {"hs-ddp": "HS-DDP", "rh-ddp": "RH-DDP"}


def hex_color(rgb) -> int:
    r, g, b = (int(round(255 * float(c))) for c in rgb[:3])
    return (r << 16) + (g << 8) + b


def label_colors(labels: Sequence[str], given: Mapping[str, tuple] | None) -> dict[str, tuple]:
    colors, palette = {}, iter(CASE_COLORS * (1 + len(labels) // len(CASE_COLORS)))
    for label in labels:
        if given is not None and label in given:
            colors[label] = tuple(float(c) for c in given[label][:3])
        elif label == NOMINAL_LABEL:
            colors[label] = NOMINAL_COLOR
        else:
            colors[label] = next(palette)
    return colors


def display_name(method: str) -> str:
    return METHOD_DISPLAY_NAMES.get(method, method)


def case_label(d) -> str:
    """'d = 0 (nominal)' for the zero disturbance, else 'd = (+0.20, -0.20)'."""
    d = np.atleast_1d(np.asarray(d, dtype=float))
    if np.all(d == 0):
        return NOMINAL_LABEL
    return "d = (" + ", ".join(f"{c:+.2f}" for c in d) + ")"
