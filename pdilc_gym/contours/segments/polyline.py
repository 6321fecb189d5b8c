"""Polyline segment: straight edges through given vertices, e.g. the samples of a timed trajectory.

The distance is exact (to the polyline, :class:`~pdilc_gym.contours.segments._polyline.PolylineDistance`);
``y(x)`` is the piecewise-linear interpolant through the vertices when their x is strictly
monotone, or monotone to within a tolerance (``x_tol_mm``: measured or noisy samples). No kernel
row: contours with it use the numpy path.
"""

from __future__ import annotations

import numpy as np

from pdilc_gym.contours._checks import as_float, as_points
from pdilc_gym.contours.segments._polyline import PolylineDistance, advancing_samples, monotone_pieces
from pdilc_gym.contours.segments.base import Segment, register_segment

__all__ = ["PolylineSegment"]


@register_segment
class PolylineSegment(Segment):
    """Straight edges through vertices ``(M, 2)`` (mm); ``u`` proportional to arc length.

    Consecutive coincident vertices (a trajectory at rest) are merged. The segment is a function of
    x when the x of the merged vertices is strictly monotone; :meth:`y_of_x` is then the
    piecewise-linear interpolant, continued along the first/last edge outside the x range.

    With ``x_tol_mm > 0`` it is also a function of x when x never comes back by more than
    ``x_tol_mm`` (noise on a measured trajectory) and the vertices that do not advance x lie within
    ``x_tol_mm`` of the interpolant in y too; :meth:`y_of_x` then interpolates the vertices that
    advance x beyond every earlier one.

    Parameters
    ----------
    vertices_mm : array_like, shape (M, 2)
        Vertices (mm), at least two distinct.
    x_tol_mm : float
        Tolerance of the function-of-x test (mm, >= 0; 0: strictly monotone x).

    Examples
    --------
    >>> p = PolylineSegment([(0, 0), (1, 1), (1, 1), (3, 2)])
    >>> p.n_edges, round(p.length_mm, 6), p.is_function_of_x
    (2, 3.650282, True)
    >>> float(p.y_of_x(2.0)), float(p.dydx(2.0)), float(p.distance_mm(1.0, 0.0))
    (1.5, 0.5, 0.7071067811865476)
    """

    kind = "polyline"

    def __init__(self, vertices_mm, x_tol_mm: float = 0.0):
        self._x_tol = tol = as_float(x_tol_mm, "x_tol_mm", nonnegative=True)
        pts = as_points(vertices_mm, "vertices_mm", 2)
        step = np.any(np.diff(pts, axis=0) != 0.0, axis=1)
        pts = pts[np.concatenate([[True], step])]
        if pts.shape[0] < 2:
            raise ValueError("PolylineSegment needs at least two distinct vertices (the path does not move)")
        self._vx, self._vy = np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1])
        self._poly = PolylineDistance(self._vx, self._vy)
        edge = np.hypot(self._poly.ex, self._poly.ey)
        self._s = np.concatenate([[0.0], np.cumsum(edge)])
        self._len = float(self._s[-1])
        self._ux, self._uy = self._poly.ex / edge * self._len, self._poly.ey / edge * self._len
        dx = np.diff(self._vx)
        self._func_of_x = bool(np.all(dx > 0.0) or np.all(dx < 0.0))
        if self._func_of_x:
            order = slice(None) if dx[0] > 0 else slice(None, None, -1)
            self._xs, self._ys = self._vx[order], self._vy[order]
        elif tol > 0 and self._vx[-1] != self._vx[0] and monotone_pieces(self._vx, tol).size == 1:
            keep = advancing_samples(self._vx)  # strictly monotone x: the interpolant's vertices
            order = slice(None) if self._vx[-1] > self._vx[0] else slice(None, None, -1)
            xs, ys = self._vx[keep][order], self._vy[keep][order]
            if keep.size >= 2 and np.all(np.abs(np.interp(self._vx, xs, ys) - self._vy) <= tol):
                self._func_of_x, self._xs, self._ys = True, xs, ys

    def __repr__(self) -> str:
        return f"PolylineSegment(n_vertices={self._vx.size}, start_mm={self.start_mm}, end_mm={self.end_mm})"

    def __reduce__(self):
        return (type(self), (np.column_stack([self._vx, self._vy]), self._x_tol))

    @property
    def n_edges(self) -> int:
        """Number of edges (after merging coincident vertices)."""
        return self._poly.n_edges

    def vertices_mm(self) -> np.ndarray:
        """The merged vertices (mm), shape (M, 2) (a copy)."""
        return np.column_stack([self._vx, self._vy])

    def _edge(self, u):
        e = np.searchsorted(self._s, u * self._len, side="right") - 1
        return np.clip(e, 0, self._poly.n_edges - 1)

    def _xy(self, u):
        s = u * self._len
        return np.interp(s, self._s, self._vx), np.interp(s, self._s, self._vy)

    def _dxy(self, u):
        e = self._edge(u)
        return self._ux[e], self._uy[e]

    def _d2xy(self, u):
        return np.zeros_like(u), np.zeros_like(u)

    def _distance2(self, px, py):
        d = self._poly.distance(px, py)
        return d * d

    def _distance(self, px, py):
        return self._poly.distance(px, py)

    @property
    def length_mm(self) -> float:
        return self._len

    @property
    def is_function_of_x(self) -> bool:
        return self._func_of_x

    def bounds_mm(self):
        return float(self._vx.min()), float(self._vx.max()), float(self._vy.min()), float(self._vy.max())

    def _y_inside(self, x):
        return np.interp(x, self._xs, self._ys)

    def _dydx_inside(self, x):
        e = np.clip(np.searchsorted(self._xs, x, side="right") - 1, 0, self._xs.size - 2)
        return (self._ys[e + 1] - self._ys[e]) / (self._xs[e + 1] - self._xs[e])
