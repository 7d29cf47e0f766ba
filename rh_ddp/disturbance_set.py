"""The disturbance set of an uncertain reset, :class:`DisturbanceSet`: a polytope D = conv{d_1..d_v} given by its
vertices (or a box by its bounds), with the grids and the membership test the evaluation and the verification over D
use. :mod:`rh_ddp.problem` holds it in each uncertain reset node (and re-exports it).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .arrays import as_finite_array
from .errors import DisturbanceSetError, ShapeError

__all__ = ["DisturbanceSet"]


class DisturbanceSet:
    """The polytope D = conv{d_1, ..., d_v}, given by its vertices (v, nd); 0 must lie in D."""

    def __init__(self, vertices, *, box: tuple[np.ndarray, np.ndarray] | None = None):
        V = as_finite_array(vertices, None, "disturbance vertices")
        if V.ndim == 1:
            V = V[:, None]
        if V.ndim != 2 or V.shape[0] == 0 or V.shape[1] == 0:
            raise DisturbanceSetError(
                f"disturbance vertices must have shape (v, nd) with v >= 1 and nd >= 1, got {V.shape}.")
        self.vertices = V
        self._box = box
        if not self.contains(np.zeros(V.shape[1])):
            raise DisturbanceSetError(
                "the disturbance set does not contain 0 (the nominal disturbance); shift or enlarge its vertices.")

    @classmethod
    def box(cls, lower, upper) -> "DisturbanceSet":
        """The axis-aligned box [lower, upper] with its 2**nd corners as vertices (first coordinate slowest)."""
        lo = np.atleast_1d(as_finite_array(lower, None, "lower bound of the disturbance box"))
        hi = np.atleast_1d(as_finite_array(upper, None, "upper bound of the disturbance box"))
        if lo.ndim != 1 or lo.shape != hi.shape:
            raise DisturbanceSetError(
                f"box bounds must be 1-D arrays of equal length, got shapes {lo.shape} and {hi.shape}.")
        if np.any(lo > hi):
            raise DisturbanceSetError("each lower bound of the disturbance box must be <= its upper bound.")
        if np.any(lo > 0) or np.any(hi < 0):
            raise DisturbanceSetError(
                f"the disturbance box [{lo.tolist()}, {hi.tolist()}] does not contain 0 (the nominal disturbance).")
        corners = np.array(np.meshgrid(*zip(lo, hi), indexing="ij")).reshape(len(lo), -1).T
        corners = np.unique(corners, axis=0)  # a degenerate side (lo == hi) gives repeated corners
        return cls(corners, box=(lo, hi))

    @classmethod
    def product(cls, sets: Sequence["DisturbanceSet"]) -> "DisturbanceSet":
        """D_1 × D_2 × ...: a scenario holds one d from each set (independent disturbances at successive resets).
        Its vertices are every combination of the parts' vertices (the first set's slowest)."""
        sets = list(sets)
        grids = np.meshgrid(*[np.arange(S.num_vertices) for S in sets], indexing="ij")
        index = [g.ravel() for g in grids]
        vertices = np.hstack([S.vertices[i] for S, i in zip(sets, index)])
        if all(S._box is not None for S in sets):
            box = (np.concatenate([S._box[0] for S in sets]), np.concatenate([S._box[1] for S in sets]))
            return cls(vertices, box=box)
        out = cls.__new__(cls)
        out.vertices, out._box, out._parts = vertices, None, sets
        return out

    @classmethod
    def nominal(cls, nd: int) -> "DisturbanceSet":
        """D = {0}: with it the solver is HS-DDP."""
        return cls(np.zeros((1, nd)))

    @property
    def nd(self) -> int:
        return self.vertices.shape[1]

    @property
    def num_vertices(self) -> int:
        return self.vertices.shape[0]

    @property
    def is_nominal(self) -> bool:
        return bool(np.all(self.vertices == 0.0))

    def contains(self, d, tol: float = 1e-9) -> bool:
        """Whether d lies in conv(vertices), by a feasibility LP on the barycentric weights."""
        d = np.asarray(d, dtype=float)
        V = self.vertices
        parts = getattr(self, "_parts", None)
        if parts is not None:  # a product: each part contains its slice
            cuts = np.cumsum([0] + [S.nd for S in parts])
            return all(S.contains(d[a:b], tol) for S, a, b in zip(parts, cuts[:-1], cuts[1:]))
        if self._box is not None:
            lo, hi = self._box
            return bool(np.all(d >= lo - tol) and np.all(d <= hi + tol))
        if V.shape[0] == 1:
            return bool(np.allclose(V[0], d, atol=tol))
        from scipy.optimize import linprog

        A_eq = np.vstack([V.T, np.ones((1, V.shape[0]))])
        b_eq = np.concatenate([d, [1.0]])
        res = linprog(np.zeros(V.shape[0]), A_eq=A_eq, b_eq=b_eq, bounds=(0, None), method="highs")
        return bool(res.status == 0)

    def grid(self, num: int | Sequence[int] = 21) -> np.ndarray:
        """Points on a regular grid over D, (g, nd), including every vertex of a box.

        For a box this is the tensor grid with ``num`` points per axis (one on an axis of zero width: a box with
        lower = upper there, an impact planned as it comes, holds one value); for a general polytope, the points of
        the bounding box's grid that lie in D, plus the vertices.
        """
        nums = np.broadcast_to(np.asarray(num, dtype=int), (self.nd,))
        if np.any(nums < 1):
            raise ShapeError("grid sizes must be positive integers.")
        if self._box is not None:
            lo, hi = self._box
        else:
            lo, hi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        axes = [np.linspace(a, b, k) if k > 1 and b > a else np.array([0.5 * (a + b)]) for a, b, k in zip(lo, hi, nums)]
        pts = np.array(np.meshgrid(*axes, indexing="ij")).reshape(self.nd, -1).T
        if self._box is None:
            pts = np.array([p for p in pts if self.contains(p)] + list(self.vertices))
            pts = np.unique(pts, axis=0)
        return pts
