"""Straight line segment (kernel type ``LINE``)."""

from __future__ import annotations

import math

import numpy as np

from pdilc_gym._kernels import LINE
from pdilc_gym.contours._checks import as_point
from pdilc_gym.contours.segments.base import (
    Segment,
    point_edge_distance2,
    register_segment,
)

__all__ = ["LineSegment"]



@register_segment
class LineSegment(Segment):
    """Straight segment from ``p0_mm`` to ``p1_mm``; ``u`` proportional to arc length.

    Parameters
    ----------
    p0_mm, p1_mm : array_like, shape (2,)
        Start and end points (mm); they must differ.

    Examples
    --------
    >>> s = LineSegment((0, 0), (3, 4))
    >>> s.length_mm
    5.0
    >>> s.distance_mm([0.0, 6.0], [5.0, 8.0]).round(6).tolist()
    [3.0, 5.0]
    >>> float(s.y_of_x(6.0))  # the line itself, extended
    8.0
    """

    kind = "line"

    def __init__(self, p0_mm, p1_mm):
        self._p0 = as_point(p0_mm, "p0_mm")
        self._p1 = as_point(p1_mm, "p1_mm")
        self._d = (self._p1[0] - self._p0[0], self._p1[1] - self._p0[1])
        len2 = self._d[0] ** 2 + self._d[1] ** 2
        if len2 <= 0.0:
            raise ValueError(f"LineSegment needs two distinct points, got p0_mm = p1_mm = {self._p0}")
        self._len = math.sqrt(len2)
        self._inv_len2 = 1.0 / len2

    def __repr__(self) -> str:
        return f"LineSegment(p0_mm={self._p0}, p1_mm={self._p1})"

    @property
    def p0_mm(self) -> tuple[float, float]:
        return self._p0

    @property
    def p1_mm(self) -> tuple[float, float]:
        return self._p1

    def _xy(self, u):
        return self._p0[0] + u * self._d[0], self._p0[1] + u * self._d[1]

    def _dxy(self, u):
        return np.full_like(u, self._d[0]), np.full_like(u, self._d[1])

    def _d2xy(self, u):
        return np.zeros_like(u), np.zeros_like(u)

    def _distance2(self, px, py):
        return point_edge_distance2(px, py, self._p0[0], self._p0[1], self._d[0], self._d[1], self._inv_len2)

    @property
    def length_mm(self) -> float:
        return self._len

    @property
    def is_function_of_x(self) -> bool:
        # |dy/dx| < 1e9: a line within 1e-9 rad of vertical counts as vertical
        return abs(self._d[0]) > 1e-9 * self._len

    def bounds_mm(self):
        (x0, y0), (x1, y1) = self._p0, self._p1
        return min(x0, x1), max(x0, x1), min(y0, y1), max(y0, y1)

    def _kernel_params(self):
        d0, d1 = self._d
        return LINE, (self._p0[0], self._p0[1], d0, d1, self._inv_len2, d1 / d0 if d0 != 0 else 0.0)

    def _y_inside(self, x):
        return self._p0[1] + (x - self._p0[0]) * (self._d[1] / self._d[0])

    def _dydx_inside(self, x):
        return np.full_like(x, self._d[1] / self._d[0])


