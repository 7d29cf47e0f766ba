"""Legend labels that say when a method's curve lies on top of another's.

When HS-DDP and RH-DDP give the same curve (the same policy, or a disturbance the robust update did not change), the
one drawn last hides the other, and a legend listing both names a line nobody can see. The label of the one drawn
on top, the line that is seen, then says that it is both: "RH-DDP (coincides with HS-DDP)".
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

#: Two curves coincide on the figure when no point of one is further from the other's than this fraction of the
#: plotted range (per axis): a 1.8 pt line on an axes about 400 pt wide covers about 0.45 % of it.
VISIBLE_FRACTION = 0.004


def coinciding_labels(curves: Mapping[str, Sequence[np.ndarray]], labels: Mapping[str, str],
                      fraction: float = VISIBLE_FRACTION) -> dict[str, str]:
    """``labels[method]``, with " (coincides with <earlier>)" added for each method whose curve lies on an earlier
    method's (matplotlib draws in order, so the later curve is the one seen, and hides the earlier).

    ``curves[method]`` is the curve's coordinates, one array per axis (e.g. ``(x, y)``), all methods' arrays of
    the same axis measured together for the plotted range. Curves of different lengths never coincide."""
    methods = list(curves)
    out = {m: labels[m] for m in methods}
    axes = len(next(iter(curves.values()), ()))
    scale = []
    for a in range(axes):
        values = np.concatenate([np.ravel(np.asarray(curves[m][a], dtype=float)) for m in methods])
        scale.append(float(np.ptp(values)) if values.size else 0.0)  # (0: the curves coincide only where equal)
    for i, method in enumerate(methods):
        hidden = [labels[earlier] for earlier in methods[:i] if _same(curves[earlier], curves[method], scale, fraction)]
        if hidden:
            out[method] = f"{labels[method]} (coincides with {' and '.join(hidden)})"
    return out


def _same(a: Sequence[np.ndarray], b: Sequence[np.ndarray], scale: list[float], fraction: float) -> bool:
    for axis, (x, y) in enumerate(zip(a, b)):
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        if x.shape != y.shape or np.abs(x - y).max(initial=0.0) > fraction * scale[axis]:
            return False
    return True
