"""User input made an array, once, at construction: :func:`as_finite_array` converts to float64, checks the shape and
refuses NaN and Inf in one sentence naming what the array is, so that models, sets and problems hold only finite
data and the solvers never check it again."""

from __future__ import annotations

import numpy as np

from .errors import ShapeError

__all__ = ["as_finite_array"]


def as_finite_array(value, shape: tuple[int, ...] | None, name: str) -> np.ndarray:
    """``value`` as a float64 array of the given shape (``None`` entries match any size), or a ShapeError."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ShapeError(f"{name} must be an array of numbers, got {type(value).__name__}.") from None
    if shape is not None:
        ok = arr.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, arr.shape))
        if not ok:
            want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
            raise ShapeError(f"{name} must have shape {want}, got {arr.shape}.")
    if not np.isfinite(arr).all():  # the method: np.all's dispatch doubles the cost of this check
        raise ShapeError(f"{name} contains NaN or Inf.")
    return arr
