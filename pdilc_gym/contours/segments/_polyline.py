"""Exact distance from points to a polyline (a k-d tree over its vertices, certified search).

Shared by :class:`~pdilc_gym.contours.segments.parametric.ParametricSegment` (a dense polyline of
a smooth curve) and :class:`~pdilc_gym.contours.segments.polyline.PolylineSegment` (the polyline
through a timed trajectory's samples).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from pdilc_gym.contours.segments.base import point_edge_distance

__all__ = ["PolylineDistance", "monotone_pieces", "advancing_samples"]


def monotone_pieces(x_mm: np.ndarray, tol_mm: float = 0.0) -> np.ndarray:
    """First samples of the pieces on which ``x_mm`` does not reverse direction by more than ``tol_mm``.

    A piece ends at its last sample at its extreme in its direction (the furthest x reached) once x has
    come back from that extreme by more than ``tol_mm``; the next piece starts there. Steps with no
    change of x continue the current direction; the first piece takes the direction of the first move
    beyond ``tol_mm``. With ``tol_mm=0`` every reversal starts a piece, at the sample where the first step
    of the new direction begins.

    Examples
    --------
    >>> monotone_pieces(np.array([0.0, 1.0, 2.0, 2.0, 1.0, 0.0, 0.5])).tolist()
    [0, 3, 5]
    >>> monotone_pieces(np.array([0.0, 1.0, 0.9999, 2.0, 1.0, 0.0]), tol_mm=1e-3).tolist()
    [0, 3]
    """
    x = np.asarray(x_mm, dtype=float)
    tol = float(tol_mm)
    starts = [0]
    direction = 0
    hi = lo = x[0]
    ext, ext_i = x[0], 0
    for k, v in enumerate(x.tolist()):
        if direction == 0:  # the first move beyond tol sets the first piece's direction
            hi, lo = max(hi, v), min(lo, v)
            if v - lo > tol or hi - v > tol:
                direction = 1 if v - lo > tol else -1
                ext, ext_i = v, k
            continue
        if (v >= ext) if direction > 0 else (v <= ext):
            ext, ext_i = v, k
        elif abs(v - ext) > tol:  # back from the extreme by more than tol: a new piece from the extreme
            starts.append(ext_i)
            direction = -direction
            seg = x[ext_i:k + 1]
            j = seg.size - 1 - int(np.argmax(seg[::-1]) if direction > 0 else np.argmin(seg[::-1]))  # last extreme
            ext, ext_i = float(seg[j]), ext_i + j
    return np.asarray(starts, dtype=np.intp)


def advancing_samples(x_mm: np.ndarray) -> np.ndarray:
    """Indices of the samples whose x goes beyond every earlier one in the direction of ``x[-1] - x[0]``
    (the first sample included): strictly monotone x on which ``y(x)`` can be interpolated."""
    x = np.asarray(x_mm, dtype=float)
    v = x if x[-1] >= x[0] else -x
    prior = np.maximum.accumulate(v)
    return np.concatenate([[0], np.flatnonzero(v[1:] > prior[:-1]) + 1])


class PolylineDistance:
    """Exact distances to the polyline through vertices ``(vx, vy)`` (mm).

    The nearest vertices come from :class:`scipy.spatial.cKDTree`, the edges adjacent to them are
    checked exactly, and the result is certified: every vertex within ``sqrt(d^2 + h_max^2 / 4)``
    of the point (``d`` the candidate distance, ``h_max`` the longest edge) must have been
    examined; otherwise a wider search is made.

    Parameters
    ----------
    vx, vy : ndarray, shape (M,)
        Vertices (mm), M >= 2, consecutive vertices distinct.

    Examples
    --------
    >>> p = PolylineDistance(np.array([0.0, 1.0, 1.0]), np.array([0.0, 0.0, 1.0]))
    >>> p.distance(np.array([0.5, 2.0]), np.array([1.0, 0.5])).tolist()
    [0.5, 1.0]
    """

    def __init__(self, vx: np.ndarray, vy: np.ndarray):
        ex, ey = np.diff(vx), np.diff(vy)
        len2 = ex * ex + ey * ey
        if vx.size < 2 or np.any(len2 <= 0.0):
            raise ValueError("a polyline needs at least 2 vertices and distinct consecutive vertices")
        self.vx, self.vy = vx, vy
        self.ex, self.ey, self.inv_len2 = ex, ey, 1.0 / len2
        self.hmax2 = float(np.max(len2))
        self._tree: cKDTree | None = None

    @property
    def tree(self) -> cKDTree:
        """The k-d tree of the vertices, built at the first query (the compiled kernels never query it)."""
        if self._tree is None:
            # sliding-midpoint tree with non-compact nodes: faster queries for points far from the curve
            self._tree = cKDTree(np.column_stack([self.vx, self.vy]), leafsize=32, compact_nodes=False,
                                 balanced_tree=False)
        return self._tree

    @property
    def n_edges(self) -> int:
        """Number of edges."""
        return int(self.ex.size)

    def edge_distance(self, px, py, e):
        """Distance from points to edges ``e`` (broadcast)."""
        return point_edge_distance(px, py, self.vx[e], self.vy[e], self.ex[e], self.ey[e], self.inv_len2[e])

    def distance(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """Exact distance (mm) from float arrays of points of one shape, that shape."""
        shape = px.shape
        qx = px.ravel()
        qy = py.ravel()
        m = qx.size
        if m == 0:
            return np.zeros(shape)
        n_v = self.vx.size
        n_e = n_v - 1
        out = np.empty(m)
        todo = np.arange(m)
        workers = -1 if m > 20000 else 1
        for k in (4, 32):
            k = min(k, n_v)
            pts = np.column_stack([qx[todo], qy[todo]])
            dk, idx = self.tree.query(pts, k=k, workers=workers)
            if k == 1:
                dk, idx = dk[:, None], idx[:, None]
            e = np.concatenate([np.maximum(idx - 1, 0), np.minimum(idx, n_e - 1)], axis=1)
            d = self.edge_distance(qx[todo, None], qy[todo, None], e).min(axis=1)
            out[todo] = d
            if k == n_v:
                return out.reshape(shape)
            ok = dk[:, -1] * dk[:, -1] > d * d + 0.25 * self.hmax2
            todo = todo[~ok]
            if todo.size == 0:
                return out.reshape(shape)
        # rare: points near a centre of curvature or a self-crossing; exhaustive local search
        for i in todo:
            r = math.sqrt(out[i] ** 2 + 0.25 * self.hmax2) * (1.0 + 1e-12) + 1e-12
            v = np.asarray(self.tree.query_ball_point([qx[i], qy[i]], r), dtype=np.intp)
            if v.size:
                e = np.unique(np.concatenate([np.maximum(v - 1, 0), np.minimum(v, n_e - 1)]))
                out[i] = min(out[i], float(self.edge_distance(qx[i], qy[i], e).min()))
        return out.reshape(shape)
