"""The weights by which a point d of a disturbance set is blended from the set's vertices (the adaptive policy's
post-impact weights, :mod:`rh_ddp.adaptive_policy`).

Where the vertices are affinely independent (a simplex: an interval's two ends, a triangle) a point's convex
combination is unique and nothing is needed here. A set with more points than a simplex has many convex
combinations for one d, and :class:`VertexBlend` picks one, unique and continuous in d:

- a box's 2^nd corners in :meth:`rh_ddp.problem.DisturbanceSet.box`'s order: the multilinear (tensor-product)
  weights (:func:`multilinear_weights`), symmetric (a quarter each at the centre of a square);
- any other set (a box's corners with the points inside it that the scenario refinement adds, or with the nominal
  leaf d = 0 of a nominal weight; a polygon): the barycentric weights of d in its simplex of the set's Delaunay
  triangulation, in the coordinates of the set's affine hull (on a line, its intervals): exact at each vertex,
  local (a d on an edge of the hull is weighed by that edge's ends alone) and continuous.

Everything that depends on the vertices alone (the box test, the affine hull, the triangulation) is built once,
when the set is given: the weights are asked for at every uncertain reset of every closed-loop rollout.
"""

from __future__ import annotations

import numpy as np

__all__ = ["VertexBlend", "affine_rank", "box_of", "multilinear_weights"]

_AFFINE_TOLERANCE = 1e-10  # a singular value of the vertices below this fraction of the largest: no dimension


def box_of(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(lo, hi) if ``vertices`` (v, nd) are the 2^nd corners of the box [lo, hi] in the order of
    :meth:`rh_ddp.problem.DisturbanceSet.box` (the first coordinate slowest), else None."""
    v, nd = vertices.shape
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    if v != 2 ** nd or np.any(hi <= lo):
        return None
    bits = (np.arange(v)[:, None] >> np.arange(nd - 1, -1, -1)[None]) & 1  # corner i's coordinate j: hi if 1
    return (lo, hi) if np.array_equal(np.where(bits == 1, hi, lo), vertices) else None


def multilinear_weights(d: np.ndarray, box: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The tensor-product barycentric weights (rows, 2^nd) of points d (rows, nd) in the box (lo, hi) (clipped to
    it), over its corners in :func:`box_of`'s order."""
    lo, hi = box
    nd = lo.shape[0]
    t = np.clip((d - lo) / (hi - lo), 0.0, 1.0)
    bits = (np.arange(2 ** nd)[:, None] >> np.arange(nd - 1, -1, -1)[None]) & 1
    return np.prod(np.where(bits[None] == 1, t[:, None, :], 1.0 - t[:, None, :]), axis=2)


def affine_rank(points: np.ndarray) -> int:
    """The dimension of the affine hull of ``points`` (rows)."""
    if points.shape[0] < 2:
        return 0
    s = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    return int(np.count_nonzero(s > _AFFINE_TOLERANCE * max(float(s[0]), 1e-300)))


class VertexBlend:
    """The blend of one vertex set (v, nd), built once: :meth:`weights` of points d. ``unique`` when the vertices
    are a simplex's (every d of their hull has one convex combination, and :meth:`weights` keeps the given ones)."""

    def __init__(self, vertices: np.ndarray):
        self.vertices = np.atleast_2d(np.asarray(vertices, dtype=float))
        self.box = box_of(self.vertices)
        v = self.vertices.shape[0]
        self.rank = affine_rank(self.vertices)
        self.unique = self.box is None and v <= self.rank + 1
        self._center = self.vertices.mean(axis=0)
        self._basis = np.linalg.svd(self.vertices - self._center)[2][:self.rank] if v > 1 else None
        self._line = self._triangulation = None
        if self.box is not None or self.unique:
            return
        P = self._chart(self.vertices)
        if self.rank == 1:
            self._line = np.argsort(P[:, 0], kind="stable")
            self._line_points = P[self._line, 0]
        else:
            from scipy.spatial import Delaunay

            self._triangulation = Delaunay(P)
            self._tolerance = _AFFINE_TOLERANCE * max(float(np.ptp(P)), 1e-300)

    def _chart(self, d: np.ndarray) -> np.ndarray:
        """Points d in the coordinates of the vertices' affine hull."""
        return (d - self._center) @ self._basis.T

    def weights(self, d: np.ndarray, fallback: np.ndarray) -> np.ndarray:
        """The weights (rows, v) of points d (rows, nd) over the vertices (the module docstring). A row that no
        simplex of the triangulation holds (outside the hull by more than rounding), and every row of a set whose
        combinations are unique, keep their ``fallback`` weights (rows, v)."""
        if self.box is not None:
            return multilinear_weights(d, self.box)
        out = np.array(fallback, dtype=float, copy=True)
        if self.unique:
            return out
        Y = self._chart(d)
        if self._line is not None:
            order, p = self._line, self._line_points
            for row, y in enumerate(Y[:, 0]):
                i = int(np.clip(np.searchsorted(p, y, side="right") - 1, 0, len(p) - 2))
                t = float(np.clip((y - p[i]) / (p[i + 1] - p[i]), 0.0, 1.0))
                out[row] = 0.0
                out[row, order[i]], out[row, order[i + 1]] = 1.0 - t, t
            return out
        tri, r = self._triangulation, self.rank
        simplex = tri.find_simplex(Y, tol=self._tolerance)
        for row in np.flatnonzero(simplex >= 0):
            T = tri.transform[simplex[row]]
            b = T[:r] @ (Y[row] - T[r])
            out[row] = 0.0
            out[row, tri.simplices[simplex[row]]] = np.clip(np.append(b, 1.0 - b.sum()), 0.0, 1.0)
            out[row] /= out[row].sum()
        return out
