"""Circular arc segment (kernel type ``ARC``)."""

from __future__ import annotations

import math

import numpy as np

from pdilc_gym._kernels import ARC
from pdilc_gym.contours._checks import as_float, as_point
from pdilc_gym.contours.segments.base import Segment, register_segment

__all__ = ["ArcSegment"]

_TWO_PI = 2.0 * math.pi



@register_segment
class ArcSegment(Segment):
    """Circular arc ``center + R (cos theta, sin theta)``, theta from ``theta0_rad`` to ``theta1_rad``.

    ``u`` is proportional to the angle, ``theta = theta0 + u (theta1 - theta0)``; the arc runs
    counter-clockwise when ``theta1 > theta0`` and clockwise otherwise.  ``|theta1 - theta0|``
    must be in (0, 2 pi]; 2 pi is a full circle.

    Parameters
    ----------
    center_mm : array_like, shape (2,)
        Centre (mm).
    radius_mm : float
        Radius R > 0 (mm).
    theta0_rad, theta1_rad : float
        Start and end angles (rad).

    Examples
    --------
    >>> a = ArcSegment((0, 0), 20.0, math.pi / 4, 3 * math.pi / 4)
    >>> round(a.length_mm, 6), a.is_function_of_x
    (31.415927, True)
    >>> float(a.distance_mm(0.0, 5.0))      # inside the angular range: |r - R|
    15.0
    >>> round(float(a.curvature_per_mm(0.5)), 6)
    0.05
    """

    kind = "arc"

    def __init__(self, center_mm, radius_mm, theta0_rad, theta1_rad):
        self._c = as_point(center_mm, "center_mm")
        self._r = as_float(radius_mm, "radius_mm", positive=True)
        self._t0 = as_float(theta0_rad, "theta0_rad")
        self._t1 = as_float(theta1_rad, "theta1_rad")
        self._dt = self._t1 - self._t0
        span = abs(self._dt)
        if span == 0.0 or span > _TWO_PI * (1.0 + 1e-12):
            raise ValueError(
                f"ArcSegment needs 0 < |theta1_rad - theta0_rad| <= 2 pi, got {span!r} rad"
            )
        self._span = min(span, _TWO_PI)
        self._full = self._span >= _TWO_PI * (1.0 - 1e-12)
        self._lo = min(self._t0, self._t1)
        self._ends = tuple(tuple(float(v) for v in w) for w in self._xy(np.array([0.0, 1.0])))
        self._dir_lo = (math.cos(self._lo), math.sin(self._lo))
        self._dir_hi = (math.cos(self._lo + self._span), math.sin(self._lo + self._span))
        # multiples of pi within the closed angular range -> dx/du = 0 there
        tol = 1e-12
        k_lo = math.ceil(self._lo / math.pi - tol)
        k_hi = math.floor((self._lo + self._span) / math.pi + tol)
        self._func_of_x = k_lo > k_hi
        if self._func_of_x:
            mid = self._t0 + 0.5 * self._dt
            self._upper = 1.0 if math.sin(mid) > 0.0 else -1.0

    def __repr__(self) -> str:
        return (
            f"ArcSegment(center_mm={self._c}, radius_mm={self._r}, "
            f"theta0_rad={self._t0!r}, theta1_rad={self._t1!r})"
        )

    @property
    def center_mm(self) -> tuple[float, float]:
        return self._c

    @property
    def radius_mm(self) -> float:
        return self._r

    @property
    def theta0_rad(self) -> float:
        return self._t0

    @property
    def theta1_rad(self) -> float:
        return self._t1

    def _xy(self, u):
        th = self._t0 + u * self._dt
        return self._c[0] + self._r * np.cos(th), self._c[1] + self._r * np.sin(th)

    def _dxy(self, u):
        th = self._t0 + u * self._dt
        k = self._r * self._dt
        return -k * np.sin(th), k * np.cos(th)

    def _d2xy(self, u):
        th = self._t0 + u * self._dt
        k = self._r * self._dt * self._dt
        return -k * np.cos(th), -k * np.sin(th)

    def _distance2(self, px, py):
        rx = px - self._c[0]
        ry = py - self._c[1]
        d_in = rx * rx
        d_in += ry * ry
        np.sqrt(d_in, out=d_in)
        d_in -= self._r
        d_in *= d_in
        if self._full:
            return d_in
        # angular test without atan2: cross products with the radial directions of the ends
        (ax, ay), (bx, by) = self._dir_lo, self._dir_hi
        ca = ax * ry
        ca -= ay * rx  # cross(a, r) >= 0: r at or CCW of the low end
        cb = by * rx
        cb -= bx * ry  # cross(r, b) >= 0: r at or CW of the high end
        if self._span <= math.pi:
            inside = (ca >= 0.0) & (cb >= 0.0)
        else:
            inside = (ca >= 0.0) | (cb >= 0.0)
        (ex0, ex1), (ey0, ey1) = self._ends
        ux = px - ex0
        uy = py - ey0
        ux *= ux
        uy *= uy
        ux += uy
        vx = px - ex1
        vy = py - ey1
        vx *= vx
        vy *= vy
        vx += vy
        np.minimum(ux, vx, out=ux)
        return np.where(inside, d_in, ux)

    @property
    def length_mm(self) -> float:
        return self._r * self._span

    @property
    def is_function_of_x(self) -> bool:
        return self._func_of_x

    def bounds_mm(self):
        (ex0, ex1), (ey0, ey1) = self._ends
        xs, ys = [ex0, ex1], [ey0, ey1]
        k0 = math.ceil(self._lo / (0.5 * math.pi))
        k1 = math.floor((self._lo + self._span) / (0.5 * math.pi))
        for k in range(k0, k1 + 1):
            th = 0.5 * math.pi * k
            xs.append(self._c[0] + self._r * round(math.cos(th)))
            ys.append(self._c[1] + self._r * round(math.sin(th)))
        return min(xs), max(xs), min(ys), max(ys)

    def _kernel_params(self):
        (ex0, ex1), (ey0, ey1) = self._ends
        return ARC, (self._c[0], self._c[1], self._r, 1.0 if self._full else 0.0, self._dir_lo[0],
                     self._dir_lo[1], self._dir_hi[0], self._dir_hi[1], 1.0 if self._span <= math.pi else 0.0,
                     ex0, ey0, ex1, ey1, getattr(self, "_upper", 1.0))

    def _y_inside(self, x):
        dx = x - self._c[0]
        return self._c[1] + self._upper * np.sqrt(np.maximum(self._r * self._r - dx * dx, 0.0))

    def _dydx_inside(self, x):
        dx = x - self._c[0]
        return -dx / (self._upper * np.sqrt(np.maximum(self._r * self._r - dx * dx, 1e-300)))


