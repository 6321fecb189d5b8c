"""Reference contours for the 2-axis stage (x master, y slave).

A :class:`Contour` is a chain of geometric :class:`Segment` objects (lines, circular arcs,
parabolas, splines, arbitrary parametric curves), each traversed rest-to-rest with the quintic
time scaling ``u(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5``, and sampled at ``ts_s``.  It offers what
the learning laws and the scoring need:

* the sampled reference (``t_s``, ``x_mm``, ``y_mm``, ``vx_mm_s``, ``vy_mm_s``, ...);
* the exact contour error, the shortest distance from measured points to the whole reference
  curve (PAPER-NOTES D4), :meth:`Contour.contour_error_mm`;
* the position-domain slave reference ``y_ref(x)`` (D6), :meth:`Contour.y_ref_of_x_mm`;
* Koren's tangent-line and Koren and Lo's circular contour-error estimates with their
  cross-coupling gains, for the CCILC law.

All positions are in mm, times in s, angles in rad (``_deg`` where degrees are asked for),
curvatures in 1/mm.

Time axis (PAPER-NOTES D3)
--------------------------
``n_samples = round(duration_s / ts_s)`` (14 s / 0.005 s gives N = 2800) and the sample times are
``t_k = k ts_s`` for ``k = 0 ... N-1``.  The motion is scaled so that the contour's end is reached
at the *last sample*: the segment time boundaries are laid out on a total motion time of
``(N - 1) ts_s`` (13.995 s for the defaults), not on ``duration_s``.  ``Contour.duration_s`` is the
nominal trial length ``N ts_s`` (14 s); ``Contour.motion_duration_s`` is ``(N-1) ts_s``, the sum of
``Contour.durations_s``.  Sample ``k`` belongs to the segment whose interval ``[start, end)`` holds
``t_k`` (a boundary that falls on a sample, to within 1e-9 sample, gives that sample to the later
segment); the last sample belongs to the last segment.

Examples
--------
>>> c = sector()
>>> c.n_samples, c.ts_s, c.duration_s, round(c.motion_duration_s, 3)
(2800, 0.005, 14.0, 13.995)
>>> float(c.x_mm[0]), float(c.y_mm[0]), float(c.x_mm[-1]), float(c.y_mm[-1])
(0.0, 0.0, 0.0, 0.0)
>>> err = c.contour_error_mm(c.x_mm + 0.01, c.y_mm)
>>> bool(err.max() <= 0.01 + 1e-12)
True
"""

from __future__ import annotations

import abc
import csv
import functools
import inspect
import io
import math
import os
from typing import Callable

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from pdilc_gym import paper

__all__ = [
    "DEFAULT_TS_S",
    "DEFAULT_DURATION_S",
    "STROKE_MM",
    "SAG_TOL_MM",
    "quintic_time_scaling",
    "Segment",
    "LineSegment",
    "ArcSegment",
    "ParabolaSegment",
    "ParametricSegment",
    "SplineSegment",
    "Contour",
    "sector",
    "parabola",
    "circle",
    "line",
    "figure_eight",
    "polygon",
    "spline",
    "from_waypoints",
    "from_parametric",
    "from_csv",
    "CONTOURS",
    "make_contour",
]

#: Default sample time (s), PAPER-NOTES D1.
DEFAULT_TS_S = paper.TS_S
#: Default nominal contour duration (s); with ``DEFAULT_TS_S`` this gives N = 2800 samples.
DEFAULT_DURATION_S = paper.DURATION_S
#: Stroke of each axis (mm).
STROKE_MM = paper.STROKE_MM
#: Default bound on the chord sag of the polylines of :class:`ParametricSegment` (mm), 1 nm.
SAG_TOL_MM = 1e-6

_TWO_PI = 2.0 * math.pi
_MAX_POLY_EDGES = 4_000_000
_CHUNK = 16384  # points per chunk in Contour.contour_error_mm


# --------------------------------------------------------------------------------------------
# input checking helpers
# --------------------------------------------------------------------------------------------
def _as_float_array(value, name: str) -> np.ndarray:
    """Return ``value`` as a finite float ndarray, or raise TypeError / ValueError."""
    if isinstance(value, np.ndarray) and value.dtype.kind == "f":
        arr = value
    else:
        try:
            arr = np.asarray(value)
        except Exception as exc:  # pragma: no cover - exotic inputs
            raise TypeError(f"{name} must be a real numeric array, got {type(value).__name__}") from exc
        if arr.dtype.kind not in "iuf":
            raise TypeError(
                f"{name} must be a real numeric array (int or float), got dtype {arr.dtype} "
                f"from {type(value).__name__}"
            )
        arr = arr.astype(np.float64, copy=False)
    if not np.isfinite(arr).all():
        n_bad = int(arr.size - np.count_nonzero(np.isfinite(arr)))
        raise ValueError(f"{name} contains {n_bad} non-finite value(s) (NaN or inf)")
    return arr


def _as_float(value, name: str, *, positive: bool = False, nonnegative: bool = False) -> float:
    """Return ``value`` as a finite Python float, or raise TypeError / ValueError."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__} {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {out!r}")
    if positive and not out > 0.0:
        raise ValueError(f"{name} must be > 0, got {out!r}")
    if nonnegative and out < 0.0:
        raise ValueError(f"{name} must be >= 0, got {out!r}")
    return out


def _as_point(value, name: str) -> tuple[float, float]:
    arr = _as_float_array(value, name)
    if arr.shape != (2,):
        raise ValueError(f"{name} must be a point (x_mm, y_mm) of shape (2,), got shape {arr.shape}")
    return float(arr[0]), float(arr[1])


def _as_points(value, name: str, min_points: int) -> np.ndarray:
    arr = _as_float_array(value, name)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (M, 2) (columns x_mm, y_mm), got shape {arr.shape}")
    if arr.shape[0] < min_points:
        raise ValueError(f"{name} needs at least {min_points} points, got {arr.shape[0]}")
    return np.array(arr, dtype=np.float64)


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr = np.ascontiguousarray(arr)
    arr.setflags(write=False)
    return arr


def quintic_time_scaling(tau):
    """Rest-to-rest quintic time scaling and its derivatives.

    ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` with ``s(0) = 0``, ``s(1) = 1`` and zero first
    and second derivatives at both ends.

    Parameters
    ----------
    tau : array_like
        Normalised time in [0, 1] (dimensionless), any shape. Values outside are clipped.

    Returns
    -------
    s, ds_dtau, d2s_dtau2 : ndarray
        Arrays of the shape of ``tau`` (dimensionless).

    Examples
    --------
    >>> s, ds, d2s = quintic_time_scaling([0.0, 0.5, 1.0])
    >>> s.tolist(), ds.tolist(), d2s.tolist()
    ([0.0, 0.5, 1.0], [0.0, 1.875, 0.0], [0.0, 0.0, 0.0])
    """
    t = np.clip(_as_float_array(tau, "tau"), 0.0, 1.0)
    t2 = t * t
    s = t2 * t * (10.0 + t * (-15.0 + 6.0 * t))
    ds = t2 * (30.0 + t * (-60.0 + 30.0 * t))
    d2s = t * (60.0 + t * (-180.0 + 120.0 * t))
    return s, ds, d2s


def _point_edge_distance2(px, py, ax, ay, dx, dy, inv_len2):
    """Squared distance from points to edges a + t d, t in [0, 1] (all arrays broadcast)."""
    qx = np.subtract(px, ax)
    qy = np.subtract(py, ay)
    t = qx * dx
    t += qy * dy
    t *= inv_len2
    np.clip(t, 0.0, 1.0, out=t)
    qx -= t * dx
    qy -= t * dy
    qx *= qx
    qy *= qy
    qx += qy
    return qx


def _point_edge_distance(px, py, ax, ay, dx, dy, inv_len2):
    """Distance from points to edges a + t d, t in [0, 1] (all arrays broadcast)."""
    return np.sqrt(_point_edge_distance2(px, py, ax, ay, dx, dy, inv_len2))


# --------------------------------------------------------------------------------------------
# segments
# --------------------------------------------------------------------------------------------
class Segment(abc.ABC):
    """A smooth planar curve piece ``u -> (x_mm(u), y_mm(u))``, ``u`` in [0, 1].

    Subclasses implement the geometry; the base class provides the vectorised public API with
    input checking.  All methods accept arrays of any shape and return arrays of that shape
    (for two inputs: of their broadcast shape).

    Notes
    -----
    *Function of x.*  :attr:`is_function_of_x` is True when ``x(u)`` is strictly monotone with
    ``dx/du != 0`` on the whole closed interval ``[0, 1]``, so that ``y = f(x)`` is single valued
    with a finite slope everywhere on the segment, its ends included.  A vertical line, or an arc
    that reaches or crosses 0 or 180 deg, is not.

    *Tangent-line extension.*  :meth:`y_of_x` and :meth:`dydx` are defined for every real x: for
    x outside :attr:`x_range_mm` they continue the curve along its tangent line at the nearer end,
    ``y(x) = y(x_end) + y'(x_end) (x - x_end)`` (a first-order extension, continuous with a
    continuous slope).  The position-domain ILC law (PAPER-NOTES D6) needs this when the measured
    master position overshoots the segment's end.
    """

    # ---- to implement -------------------------------------------------------------------
    @abc.abstractmethod
    def _xy(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Point at float array u."""

    @abc.abstractmethod
    def _dxy(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First derivative d/du at float array u (mm)."""

    @abc.abstractmethod
    def _d2xy(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Second derivative d2/du2 at float array u (mm)."""

    @abc.abstractmethod
    def _distance2(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """Squared distance (mm^2) from broadcast float arrays of points (a new array)."""

    def _distance(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        return np.sqrt(self._distance2(px, py))

    @abc.abstractmethod
    def _y_inside(self, x: np.ndarray) -> np.ndarray:
        """y(x) for x inside x_range_mm (only called when is_function_of_x)."""

    @abc.abstractmethod
    def _dydx_inside(self, x: np.ndarray) -> np.ndarray:
        """dy/dx for x inside x_range_mm (only called when is_function_of_x)."""

    @property
    @abc.abstractmethod
    def length_mm(self) -> float:
        """Arc length of the segment (mm)."""

    @property
    @abc.abstractmethod
    def is_function_of_x(self) -> bool:
        """True if y is a single-valued function of x with finite slope on the segment."""

    @abc.abstractmethod
    def bounds_mm(self) -> tuple[float, float, float, float]:
        """Bounding box ``(x_min, x_max, y_min, y_max)`` of the segment (mm)."""

    # ---- public API ---------------------------------------------------------------------
    def point(self, u):
        """Point of the segment at parameter ``u``.

        Parameters
        ----------
        u : array_like
            Curve parameter in [0, 1] (dimensionless), any shape.

        Returns
        -------
        x_mm, y_mm : ndarray
            Coordinates (mm), each of the shape of ``u``.
        """
        return self._xy(_as_float_array(u, "u"))

    def deriv(self, u):
        """First derivative ``(dx/du, dy/du)`` (mm) at ``u``, arrays of the shape of ``u``."""
        return self._dxy(_as_float_array(u, "u"))

    def deriv2(self, u):
        """Second derivative ``(d2x/du2, d2y/du2)`` (mm) at ``u``, arrays of the shape of ``u``."""
        return self._d2xy(_as_float_array(u, "u"))

    def tangent_rad(self, u):
        """Direction ``atan2(dy/du, dx/du)`` of the geometric tangent (rad), shape of ``u``."""
        u = _as_float_array(u, "u")
        return _tangent(*self._dxy(u), *self._d2xy(u))

    def curvature_per_mm(self, u):
        """Signed curvature ``(x'y'' - y'x'') / |p'|^3`` (1/mm, > 0 counter-clockwise)."""
        u = _as_float_array(u, "u")
        return _curvature(*self._dxy(u), *self._d2xy(u))

    @property
    def start_mm(self) -> tuple[float, float]:
        """First point ``(x_mm, y_mm)`` (u = 0)."""
        x, y = self._xy(np.zeros(1))
        return float(x[0]), float(y[0])

    @property
    def end_mm(self) -> tuple[float, float]:
        """Last point ``(x_mm, y_mm)`` (u = 1)."""
        x, y = self._xy(np.ones(1))
        return float(x[0]), float(y[0])

    @property
    def x_range_mm(self) -> tuple[float, float]:
        """``(min, max)`` of x on the segment (mm)."""
        b = self.bounds_mm()
        return b[0], b[1]

    def distance_mm(self, px_mm, py_mm):
        """Exact shortest distance from points to this segment (its ends included).

        Parameters
        ----------
        px_mm, py_mm : array_like
            Point coordinates (mm), any shapes that broadcast together.

        Returns
        -------
        ndarray
            Non-negative distances (mm) of the broadcast shape.
        """
        px = _as_float_array(px_mm, "px_mm")
        py = _as_float_array(py_mm, "py_mm")
        px, py = np.broadcast_arrays(px, py)
        if px.ndim == 0:
            return self._distance(px.reshape(1), py.reshape(1)).reshape(())
        return self._distance(px, py)

    def _require_function_of_x(self) -> None:
        if not self.is_function_of_x:
            raise ValueError(
                f"{self!r} is not a function of x (dx/du = 0 somewhere on it, e.g. a vertical line "
                "or an arc reaching 0 or 180 deg); y_of_x / the position-domain (PDILC) reference "
                "needs y = f(x) with finite slope on every segment"
            )

    def y_of_x(self, x_mm):
        """The segment's y as a function of x, with tangent-line extension outside its x range.

        Parameters
        ----------
        x_mm : array_like
            Abscissae (mm), any shape; values outside :attr:`x_range_mm` are allowed
            (first-order extension along the end tangent, see the class notes).

        Returns
        -------
        ndarray
            y (mm), shape of ``x_mm``.

        Raises
        ------
        ValueError
            If the segment is not a function of x (:attr:`is_function_of_x` is False).
        """
        self._require_function_of_x()
        x = _as_float_array(x_mm, "x_mm")
        return self._y_of_x(x)

    def dydx(self, x_mm):
        """Slope dy/dx (dimensionless) of :meth:`y_of_x`; constant outside the x range.

        Raises ValueError if the segment is not a function of x.
        """
        self._require_function_of_x()
        x = _as_float_array(x_mm, "x_mm")
        return self._dydx(x)

    def _y_of_x(self, x: np.ndarray) -> np.ndarray:
        lo, hi = self.x_range_mm
        xc = np.clip(x, lo, hi)
        return self._y_inside(xc) + self._dydx_inside(xc) * (x - xc)

    def _dydx(self, x: np.ndarray) -> np.ndarray:
        lo, hi = self.x_range_mm
        return self._dydx_inside(np.clip(x, lo, hi))


def _tangent(dx, dy, ddx, ddy):
    speed = np.hypot(dx, dy)
    # at a (geometrically) singular point use the direction of p'' (the limiting tangent)
    tiny = speed < 1e-12 * max(float(np.max(speed, initial=0.0)), 1e-300)
    if np.any(tiny):
        dx = np.where(tiny, ddx, dx)
        dy = np.where(tiny, ddy, dy)
    return np.arctan2(dy, dx)


def _curvature(dx, dy, ddx, ddy):
    speed = np.hypot(dx, dy)
    with np.errstate(divide="ignore", invalid="ignore"):
        k = (dx * ddy - dy * ddx) / speed**3
    return np.where(speed > 0.0, k, 0.0)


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

    def __init__(self, p0_mm, p1_mm):
        self._p0 = _as_point(p0_mm, "p0_mm")
        self._p1 = _as_point(p1_mm, "p1_mm")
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
        return _point_edge_distance2(px, py, self._p0[0], self._p0[1], self._d[0], self._d[1], self._inv_len2)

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

    def _y_inside(self, x):
        return self._p0[1] + (x - self._p0[0]) * (self._d[1] / self._d[0])

    def _dydx_inside(self, x):
        return np.full_like(x, self._d[1] / self._d[0])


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

    def __init__(self, center_mm, radius_mm, theta0_rad, theta1_rad):
        self._c = _as_point(center_mm, "center_mm")
        self._r = _as_float(radius_mm, "radius_mm", positive=True)
        self._t0 = _as_float(theta0_rad, "theta0_rad")
        self._t1 = _as_float(theta1_rad, "theta1_rad")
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

    def _y_inside(self, x):
        dx = x - self._c[0]
        return self._c[1] + self._upper * np.sqrt(np.maximum(self._r * self._r - dx * dx, 0.0))

    def _dydx_inside(self, x):
        dx = x - self._c[0]
        return -dx / (self._upper * np.sqrt(np.maximum(self._r * self._r - dx * dx, 1e-300)))


class ParabolaSegment(Segment):
    """Parabola ``y = a x^2 + b x + c`` for x from ``x0_mm`` to ``x1_mm``; ``u`` proportional to x.

    ``x(u) = x0 + u (x1 - x0)``, so the segment is always a function of x.  The distance is exact:
    the stationarity condition of the squared distance is a cubic in x, solved in closed form
    (vectorised Cardano / trigonometric form); all real roots, clamped to the segment, and both ends
    are candidates.

    Parameters
    ----------
    a_per_mm : float
        Quadratic coefficient (1/mm). ``a = 0`` (or ``|a| < 1e-30``) is handled as a line.
    b : float
        Linear coefficient (dimensionless).
    c_mm : float
        Constant (mm).
    x0_mm, x1_mm : float
        Start and end abscissae (mm), distinct; ``x1 < x0`` runs the parabola backwards.

    Examples
    --------
    >>> p = ParabolaSegment(0.04, 0.0, 0.0, -20.0, 20.0)
    >>> p.start_mm, p.end_mm
    ((-20.0, 16.0), (20.0, 16.0))
    >>> float(p.distance_mm(0.0, -3.0)), float(p.distance_mm(0.0, 5.0))   # below / above vertex
    (3.0, 5.0)
    >>> round(float(p.curvature_per_mm(0.5)), 6)   # 2a at the vertex
    0.08
    """

    def __init__(self, a_per_mm, b, c_mm, x0_mm, x1_mm):
        self._a = _as_float(a_per_mm, "a_per_mm")
        self._b = _as_float(b, "b")
        self._c = _as_float(c_mm, "c_mm")
        self._x0 = _as_float(x0_mm, "x0_mm")
        self._x1 = _as_float(x1_mm, "x1_mm")
        if self._x0 == self._x1:
            raise ValueError(f"ParabolaSegment needs x0_mm != x1_mm, got both {self._x0!r}")
        self._dx = self._x1 - self._x0
        self._linear = abs(self._a) < 1e-30
        if not self._linear:
            self._xv = -self._b / (2.0 * self._a)
            self._yv = self._c - self._b * self._b / (4.0 * self._a)
            self._X0 = min(self._x0, self._x1) - self._xv
            self._X1 = max(self._x0, self._x1) - self._xv
        else:
            self._line = LineSegment((self._x0, self._f(self._x0)), (self._x1, self._f(self._x1)))

    def __repr__(self) -> str:
        return (
            f"ParabolaSegment(a_per_mm={self._a!r}, b={self._b!r}, c_mm={self._c!r}, "
            f"x0_mm={self._x0!r}, x1_mm={self._x1!r})"
        )

    def _f(self, x):
        return (self._a * x + self._b) * x + self._c

    def _xy(self, u):
        x = self._x0 + u * self._dx
        return x, self._f(x)

    def _dxy(self, u):
        x = self._x0 + u * self._dx
        return np.full_like(u, self._dx), (2.0 * self._a * x + self._b) * self._dx

    def _d2xy(self, u):
        return np.zeros_like(u), np.full_like(u, 2.0 * self._a * self._dx * self._dx)

    def _distance2(self, px, py):
        if self._linear:
            return self._line._distance2(px, py)
        a = self._a
        shape = np.broadcast_shapes(np.shape(px), np.shape(py))
        # vertex coordinates: Y = a X^2, point (P, Q); flat contiguous work arrays
        P = np.subtract(px, self._xv).reshape(-1)
        Q = np.subtract(py, self._yv).reshape(-1)
        # d/dX [(X-P)^2 + (aX^2-Q)^2] / 2 = 2a^2 X^3 + (1 - 2aQ) X - P = 0  ->  X^3 + p X + q = 0
        inv = 1.0 / (2.0 * a * a)
        p3 = Q * (-2.0 * a * inv / 3.0)
        p3 += inv / 3.0  # p / 3
        hq = P * (-0.5 * inv)  # q / 2
        D = hq * hq
        D += p3 * p3 * p3
        X0, X1 = self._X0, self._X1

        def d2(X):
            ex = P - X
            ey = Q - a * X * X
            ex *= ex
            ey *= ey
            ex += ey
            return ex

        best = np.minimum(d2(X0), d2(X1))
        # one real root (D >= 0): numerically stable Cardano, A = -sign(q) cbrt(|q|/2 + sqrt(D)),
        # X = A - p / (3 A); 1e-300 keeps A != 0 (A = 0 only for p = q = 0, where X = 0).
        w = np.sqrt(np.maximum(D, 0.0))
        w += np.abs(hq)
        A = np.cbrt(w)
        A += 1e-300
        A = np.copysign(A, hq, out=A)
        A = np.negative(A, out=A)
        r = p3 / A
        np.subtract(A, r, out=r)
        rr = r * -0.5  # real part of the complex pair: a near-double root where D ~ 0
        np.clip(r, X0, X1, out=r)
        np.clip(rr, X0, X1, out=rr)
        np.minimum(best, d2(r), out=best)
        np.minimum(best, d2(rr), out=best)
        # three real roots (D < 0, inside the evolute): trigonometric form, on those points only
        idx = np.flatnonzero(D < 0.0)
        if idx.size:
            pn = p3[idx]
            sq = np.sqrt(-pn)
            m = 2.0 * sq
            c = np.cos(np.arccos(np.clip(hq[idx] / (pn * sq), -1.0, 1.0)) / 3.0)
            s_ = np.sqrt(np.maximum(1.0 - c * c, 0.0)) * (math.sqrt(3.0) / 2.0)
            Ps, Qs = P[idx], Q[idx]
            sub = best[idx]
            for X in (m * c, m * (-0.5 * c + s_), m * (-0.5 * c - s_)):
                np.clip(X, X0, X1, out=X)
                ex = Ps - X
                ey = Qs - a * X * X
                np.minimum(sub, ex * ex + ey * ey, out=sub)
            best[idx] = sub
        return best.reshape(shape)

    @property
    def length_mm(self) -> float:
        if self._linear:
            return self._line.length_mm
        k = 2.0 * self._a

        def F(X):  # antiderivative of sqrt(1 + (2 a X)^2)
            s = math.sqrt(1.0 + (k * X) ** 2)
            return 0.5 * X * s + math.asinh(k * X) / (2.0 * k)

        return abs(F(self._x1 - self._xv) - F(self._x0 - self._xv))

    @property
    def is_function_of_x(self) -> bool:
        return True

    def bounds_mm(self):
        xs = [self._x0, self._x1]
        ys = [self._f(self._x0), self._f(self._x1)]
        if not self._linear and min(xs) < self._xv < max(xs):
            ys.append(self._yv)
        return min(xs), max(xs), min(ys), max(ys)

    def _y_inside(self, x):
        return self._f(x)

    def _dydx_inside(self, x):
        return 2.0 * self._a * x + self._b


def _wrap_user_func(func: Callable, name: str) -> Callable:
    """Return f(u_array) -> (x, y) float arrays of u's shape, vectorising func if needed."""
    if not callable(func):
        raise TypeError(f"{name} must be callable u -> (x_mm, y_mm), got {type(func).__name__}")

    def call_vectorised(u):
        out = func(u)
        if isinstance(out, np.ndarray) and out.ndim >= 1 and out.shape[0] == 2:
            x, y = out[0], out[1]
        else:
            x, y = out
        x = np.broadcast_to(np.asarray(x, dtype=np.float64), u.shape)
        y = np.broadcast_to(np.asarray(y, dtype=np.float64), u.shape)
        return x, y

    def call_loop(u):
        flat = u.ravel()
        x = np.empty(flat.shape)
        y = np.empty(flat.shape)
        for i, ui in enumerate(flat):
            xi, yi = func(float(ui))
            x[i], y[i] = float(xi), float(yi)
        return x.reshape(u.shape), y.reshape(u.shape)

    probe = np.array([0.0, 0.25, 0.5, 1.0])
    try:
        x, y = call_vectorised(probe)
        xl, yl = call_loop(probe)
        vectorised = np.allclose(x, xl, rtol=1e-12, atol=1e-12) and np.allclose(y, yl, rtol=1e-12, atol=1e-12)
    except Exception:
        vectorised = False
    impl = call_vectorised if vectorised else call_loop

    def wrapped(u):
        x, y = impl(u)
        if not (np.isfinite(x).all() and np.isfinite(y).all()):
            raise ValueError(f"{name} returned non-finite values (NaN or inf) for u in [0, 1]")
        return x, y

    try:
        wrapped(probe)
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"{name} must map u in [0, 1] to (x_mm, y_mm): {exc}") from exc
    return wrapped


class ParametricSegment(Segment):
    """A user curve ``u -> (x_mm, y_mm)`` on [0, 1].

    Derivatives come from the given callables, else from finite differences (second order:
    central inside, one-sided at the ends so ``func`` is never called outside [0, 1]; step 1e-5
    for d/du, 1e-4 for d2/du2).  The distance is computed on a dense polyline of the curve whose
    chord sag (the deviation of the curve from each edge, measured at every edge's parameter
    midpoint, where it peaks to leading order, ``~ kappa h^2 / 8``) is below ``sag_tol_mm``
    (default 1 nm): starting from ``n_poly`` edges (or an estimate from the curvature), the number
    of edges is increased until the measured sag is below the bound.  The distance to the curve
    then equals the exact distance to the polyline to within ``sag_tol_mm``.  The polyline
    distance itself is exact: the nearest vertices come from :class:`scipy.spatial.cKDTree`, the
    edges adjacent to them are checked exactly, and the result is certified (every vertex within
    ``sqrt(d^2 + h_max^2 / 4)`` of the point, ``d`` the candidate distance, ``h_max`` the longest
    edge, must have been examined; otherwise a wider search is made).

    Parameters
    ----------
    func : callable
        ``func(u) -> (x_mm, y_mm)``; preferably vectorised over a float array ``u``.  A scalar-only
        function is detected and looped over (slow).
    n_poly : int, optional
        Minimum number of polyline edges; refined until the sag bound holds.
    deriv, deriv2 : callable, optional
        ``deriv(u) -> (dx/du, dy/du)`` and ``deriv2(u) -> (d2x/du2, d2y/du2)`` (mm).
    sag_tol_mm : float, optional
        Bound on the polyline sag (mm), default :data:`SAG_TOL_MM` = 1e-6 mm.

    Raises
    ------
    ValueError
        If ``func`` returns non-finite values, the curve has zero length, or the parametrisation is
        not regular (``dp/du = 0`` somewhere).

    Examples
    --------
    >>> import numpy as np
    >>> s = ParametricSegment(lambda u: (10 * np.cos(np.pi * u), 10 * np.sin(np.pi * u)))
    >>> round(s.length_mm, 6)
    31.415927
    >>> round(float(s.distance_mm(0.0, 4.0)), 5)   # exact value 6, polyline sag <= 1e-6 mm
    6.0
    >>> s.is_function_of_x   # vertical tangents at both ends (dx/du = 0 at u = 0 and 1)
    False
    """

    _H1 = 1e-5
    _H2 = 1e-4

    def __init__(self, func, n_poly=None, deriv=None, deriv2=None, sag_tol_mm=SAG_TOL_MM):
        self._init_args = (func, n_poly, deriv, deriv2, sag_tol_mm)
        self._func = _wrap_user_func(func, "func")
        self._deriv = None if deriv is None else _wrap_user_func(deriv, "deriv")
        self._deriv2 = None if deriv2 is None else _wrap_user_func(deriv2, "deriv2")
        self._sag_tol = _as_float(sag_tol_mm, "sag_tol_mm", positive=True)
        if n_poly is not None:
            if isinstance(n_poly, bool) or not isinstance(n_poly, (int, np.integer)):
                raise TypeError(f"n_poly must be an int (number of polyline edges), got {n_poly!r}")
            if n_poly < 1:
                raise ValueError(f"n_poly must be >= 1, got {n_poly}")
        self._build(None if n_poly is None else int(n_poly))

    def __reduce__(self):
        # rebuild from the user's callables (the wrappers and the tree are derived data)
        return (type(self), self._init_args)

    def __repr__(self) -> str:
        name = getattr(self._init_args[0], "__qualname__", type(self._init_args[0]).__name__)
        return f"{type(self).__name__}(func={name}, n_edges={self.n_edges})"

    # ---- geometry ----------------------------------------------------------------------
    def _xy(self, u):
        return self._func(u)

    def _dxy(self, u):
        if self._deriv is not None:
            return self._deriv(u)
        h = self._H1
        lo = u < h
        hi = u > 1.0 - h
        uc = np.clip(u, h, 1.0 - h)
        xp, yp = self._func(uc + h)
        xm, ym = self._func(uc - h)
        dx, dy = (xp - xm) / (2 * h), (yp - ym) / (2 * h)
        if np.any(lo | hi):
            s = np.where(hi, -1.0, 1.0)  # one-sided stencil pointing into [0, 1]
            ue = np.where(hi, np.minimum(u, 1.0), np.maximum(u, 0.0))
            x0, y0 = self._func(ue)
            x1, y1 = self._func(ue + s * h)
            x2, y2 = self._func(ue + 2 * s * h)
            ex = s * (-3 * x0 + 4 * x1 - x2) / (2 * h)
            ey = s * (-3 * y0 + 4 * y1 - y2) / (2 * h)
            m = lo | hi
            dx, dy = np.where(m, ex, dx), np.where(m, ey, dy)
        return dx, dy

    def _d2xy(self, u):
        if self._deriv2 is not None:
            return self._deriv2(u)
        h = self._H2
        lo = u < h
        hi = u > 1.0 - h
        uc = np.clip(u, h, 1.0 - h)
        xp, yp = self._func(uc + h)
        x0, y0 = self._func(uc)
        xm, ym = self._func(uc - h)
        ddx, ddy = (xp - 2 * x0 + xm) / h**2, (yp - 2 * y0 + ym) / h**2
        if np.any(lo | hi):
            s = np.where(hi, -1.0, 1.0)
            ue = np.where(hi, np.minimum(u, 1.0), np.maximum(u, 0.0))
            f = [self._func(ue + j * s * h) for j in range(4)]
            ex = (2 * f[0][0] - 5 * f[1][0] + 4 * f[2][0] - f[3][0]) / h**2
            ey = (2 * f[0][1] - 5 * f[1][1] + 4 * f[2][1] - f[3][1]) / h**2
            m = lo | hi
            ddx, ddy = np.where(m, ex, ddx), np.where(m, ey, ddy)
        return ddx, ddy

    # ---- polyline ----------------------------------------------------------------------
    def _build(self, n_min):
        m = 4096
        ug = np.linspace(0.0, 1.0, m + 1)
        dx, dy = self._dxy(ug)
        ddx, ddy = self._d2xy(ug)
        speed = np.hypot(dx, dy)
        vmax = float(speed.max())
        if vmax <= 0.0:
            raise ValueError("ParametricSegment: the curve has zero length (dp/du = 0 everywhere)")
        if float(speed.min()) <= 1e-9 * vmax:
            k = int(np.argmin(speed))
            raise ValueError(
                f"ParametricSegment: the parametrisation is not regular (dp/du = 0 near u = {ug[k]:.4g}); "
                "split the curve there or reparametrise"
            )
        kappa = np.abs(_curvature(dx, dy, ddx, ddy))
        # chord h = |p'| du with sag kappa h^2 / 8 < tol  ->  du < sqrt(8 tol / kappa) / |p'|
        need = float(np.max(speed * np.sqrt(kappa / (8.0 * self._sag_tol))))
        n = max(int(math.ceil(1.25 * need)) + 16, 64, n_min or 0)
        while True:
            if n > _MAX_POLY_EDGES:
                raise ValueError(
                    f"ParametricSegment: more than {_MAX_POLY_EDGES} polyline edges needed for a sag below "
                    f"{self._sag_tol} mm; the curve is too long or too sharply curved (raise sag_tol_mm)"
                )
            u = np.linspace(0.0, 1.0, n + 1)
            vx, vy = self._func(u)
            um = 0.5 * (u[:-1] + u[1:])
            mx, my = self._func(um)
            ex, ey = np.diff(vx), np.diff(vy)
            len2 = ex * ex + ey * ey
            if np.any(len2 <= 0.0):
                raise ValueError("ParametricSegment: the curve revisits a point at consecutive vertices "
                                 "(dp/du = 0); reparametrise")
            inv = 1.0 / len2
            sag = float(np.max(_point_edge_distance(mx, my, vx[:-1], vy[:-1], ex, ey, inv)))
            if sag <= self._sag_tol:
                break
            n = int(math.ceil(n * max(1.5, 1.1 * math.sqrt(sag / self._sag_tol))))
        self._u = u
        self._vx, self._vy = vx, vy
        self._ex, self._ey, self._inv_len2 = ex, ey, inv
        self._hmax2 = float(np.max(len2))
        self._sag = sag
        # sliding-midpoint tree with non-compact nodes: faster queries for points far from the curve
        self._tree = cKDTree(np.column_stack([vx, vy]), leafsize=32, compact_nodes=False, balanced_tree=False)
        # arc length: 3-point Gauss-Legendre on every edge's parameter interval
        gl_x = np.array([-math.sqrt(0.6), 0.0, math.sqrt(0.6)])
        gl_w = np.array([5.0, 8.0, 5.0]) / 9.0
        du = np.diff(u)
        uq = (um[:, None] + 0.5 * du[:, None] * gl_x[None, :]).ravel()
        sx, sy = self._dxy(uq)
        self._length = float(np.sum(np.hypot(sx, sy).reshape(-1, 3) * gl_w * (0.5 * du[:, None])))
        # function of x: dx/du of one strict sign on the dense grid (ends included)
        dxg, _ = self._dxy(u)
        vmax_g = float(np.max(np.hypot(*self._dxy(u))))
        tol = 1e-9 * vmax_g
        self._func_of_x = bool(np.all(dxg > tol) or np.all(dxg < -tol))
        if self._func_of_x:
            self._xs_inc = vx if vx[-1] > vx[0] else vx[::-1]
            self._us_inc = u if vx[-1] > vx[0] else u[::-1]

    @property
    def n_edges(self) -> int:
        """Number of edges of the distance polyline."""
        return int(self._ex.size)

    @property
    def sag_mm(self) -> float:
        """Largest measured chord sag of the distance polyline (mm), <= ``sag_tol_mm``."""
        return self._sag

    def polyline_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """Vertices ``(x_mm, y_mm)`` of the distance polyline, each of shape (n_edges + 1,)."""
        return self._vx.copy(), self._vy.copy()

    def _edge_dist(self, px, py, e):
        return _point_edge_distance(px, py, self._vx[e], self._vy[e], self._ex[e], self._ey[e], self._inv_len2[e])

    def _distance2(self, px, py):
        d = self._distance(px, py)
        return d * d

    def _distance(self, px, py):
        shape = px.shape
        qx = px.ravel()
        qy = py.ravel()
        m = qx.size
        if m == 0:
            return np.zeros(shape)
        n_v = self._vx.size
        n_e = n_v - 1
        out = np.empty(m)
        todo = np.arange(m)
        workers = -1 if m > 20000 else 1
        for k in (4, 32):
            k = min(k, n_v)
            pts = np.column_stack([qx[todo], qy[todo]])
            dk, idx = self._tree.query(pts, k=k, workers=workers)
            if k == 1:
                dk, idx = dk[:, None], idx[:, None]
            e = np.concatenate([np.maximum(idx - 1, 0), np.minimum(idx, n_e - 1)], axis=1)
            d = self._edge_dist(qx[todo, None], qy[todo, None], e).min(axis=1)
            out[todo] = d
            if k == n_v:
                return out.reshape(shape)
            ok = dk[:, -1] * dk[:, -1] > d * d + 0.25 * self._hmax2
            todo = todo[~ok]
            if todo.size == 0:
                return out.reshape(shape)
        # rare: points near a centre of curvature or a self-crossing; exhaustive local search
        for i in todo:
            r = math.sqrt(out[i] ** 2 + 0.25 * self._hmax2) * (1.0 + 1e-12) + 1e-12
            v = np.asarray(self._tree.query_ball_point([qx[i], qy[i]], r), dtype=np.intp)
            if v.size:
                e = np.unique(np.concatenate([np.maximum(v - 1, 0), np.minimum(v, n_e - 1)]))
                out[i] = min(out[i], float(self._edge_dist(qx[i], qy[i], e).min()))
        return out.reshape(shape)

    @property
    def length_mm(self) -> float:
        return self._length

    @property
    def is_function_of_x(self) -> bool:
        return self._func_of_x

    def bounds_mm(self):
        return (float(self._vx.min()), float(self._vx.max()), float(self._vy.min()), float(self._vy.max()))

    @property
    def x_range_mm(self) -> tuple[float, float]:
        if self._func_of_x:
            a, b = float(self._vx[0]), float(self._vx[-1])
            return min(a, b), max(a, b)
        return super().x_range_mm

    def _u_of_x(self, x):
        u = np.interp(x, self._xs_inc, self._us_inc)
        for _ in range(4):
            xu, _ = self._func(u)
            dxu, _ = self._dxy(u)
            u = np.clip(u - (xu - x) / dxu, 0.0, 1.0)
        return u

    def _y_inside(self, x):
        return self._func(self._u_of_x(x))[1]

    def _dydx_inside(self, x):
        dx, dy = self._dxy(self._u_of_x(x))
        return dy / dx


class SplineSegment(ParametricSegment):
    """Cubic spline (:class:`scipy.interpolate.CubicSpline`) through waypoints.

    Two parametrisations:

    * ``param="x"``: ``y = S(x)``, a spline of y over x, with ``x(u)`` linear in u (like
      :class:`ParabolaSegment`).  Needs strictly monotone waypoint x; the segment is then
      always a function of x and ``y_of_x`` is the spline itself.
    * ``param="chord"``: ``(x(u), y(u))`` splines over the normalised cumulative chord length.
      Works for any waypoints (closed curves with ``closed=True``, periodic end conditions).

    ``param="auto"`` (default) takes ``"x"`` when the curve is open and the waypoint x are strictly
    monotone, else ``"chord"``.  The distance is that of :class:`ParametricSegment` (dense polyline,
    sag below ``sag_tol_mm``).

    Parameters
    ----------
    waypoints_mm : array_like, shape (M, 2)
        Waypoints (mm), M >= 3 (>= 2 for ``param="x"``), consecutive points distinct.
    param : {"auto", "x", "chord"}
    bc_type : str, optional
        Spline end condition, default ``"not-a-knot"`` (``"periodic"`` when closed).
    closed : bool
        Close the curve through the first waypoint again (chord parametrisation, periodic).
    sag_tol_mm : float
        Polyline sag bound (mm).

    Examples
    --------
    >>> s = SplineSegment([(-20, -8), (-10, -6), (0, 0), (10, 6), (20, 8)])
    >>> s.param, s.is_function_of_x
    ('x', True)
    >>> round(float(s.y_of_x(10.0)), 9)
    6.0
    """

    def __init__(self, waypoints_mm, param="auto", bc_type=None, closed=False, sag_tol_mm=SAG_TOL_MM):
        spline_args = (np.array(waypoints_mm, dtype=float) if not isinstance(waypoints_mm, np.ndarray)
                       else waypoints_mm.copy(), param, bc_type, closed, sag_tol_mm)
        pts = _as_points(waypoints_mm, "waypoints_mm", 2)
        if param not in ("auto", "x", "chord"):
            raise ValueError(f"param must be one of 'auto', 'x', 'chord', got {param!r}")
        if not isinstance(closed, (bool, np.bool_)):
            raise TypeError(f"closed must be a bool, got {closed!r}")
        steps = np.hypot(*np.diff(pts, axis=0).T)
        if np.any(steps == 0.0):
            i = int(np.argmin(steps))
            raise ValueError(f"waypoints_mm {i} and {i + 1} coincide at {tuple(pts[i])}; remove duplicates")
        if closed:
            if np.array_equal(pts[0], pts[-1]):
                pts = pts[:-1]
            if pts.shape[0] < 3:
                raise ValueError(f"a closed spline needs at least 3 distinct waypoints, got {pts.shape[0]}")
            pts = np.vstack([pts, pts[:1]])
        dxw = np.diff(pts[:, 0])
        monotone = bool(np.all(dxw > 0) or np.all(dxw < 0))
        if param == "auto":
            param = "x" if (monotone and not closed) else "chord"
        if param == "x":
            if closed or not monotone:
                raise ValueError("param='x' needs an open curve with strictly monotone waypoint x")
        elif pts.shape[0] < 3:
            raise ValueError(
                f"a chord-parametrised spline needs at least 3 waypoints, got {pts.shape[0]} (use a line)"
            )
        if bc_type is None:
            bc_type = "periodic" if closed else "not-a-knot"
        self._param = param
        self._pts = pts
        self._closed = bool(closed)
        try:
            if param == "x":
                order = np.argsort(pts[:, 0])
                self._sx0, self._sx1 = float(pts[0, 0]), float(pts[-1, 0])
                self._spl = CubicSpline(pts[order, 0], pts[order, 1], bc_type=bc_type)
                self._dspl = self._spl.derivative(1)
                self._d2spl = self._spl.derivative(2)
                L = self._sx1 - self._sx0

                def f(u):
                    x = self._sx0 + u * L
                    return x, self._spl(x)

                def d1(u):
                    x = self._sx0 + u * L
                    return np.full_like(x, L), self._dspl(x) * L

                def d2(u):
                    x = self._sx0 + u * L
                    return np.zeros_like(x), self._d2spl(x) * L * L
            else:
                s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
                s /= s[-1]
                self._spl = CubicSpline(s, pts, axis=0, bc_type=bc_type)
                self._dspl = self._spl.derivative(1)
                self._d2spl = self._spl.derivative(2)

                def f(u):
                    v = self._spl(u)
                    return v[..., 0], v[..., 1]

                def d1(u):
                    v = self._dspl(u)
                    return v[..., 0], v[..., 1]

                def d2(u):
                    v = self._d2spl(u)
                    return v[..., 0], v[..., 1]
        except ValueError as exc:
            raise ValueError(f"SplineSegment: cannot build the spline ({exc}); bc_type={bc_type!r}") from exc
        self._bc_type = bc_type
        super().__init__(f, deriv=d1, deriv2=d2, sag_tol_mm=sag_tol_mm)
        self._init_args = spline_args
        if param == "x":
            self._func_of_x = True

    def __repr__(self) -> str:
        return (
            f"SplineSegment(n_waypoints={self._pts.shape[0]}, param={self._param!r}, "
            f"bc_type={self._bc_type!r}, closed={self._closed})"
        )

    @property
    def param(self) -> str:
        """Parametrisation actually used, ``"x"`` or ``"chord"``."""
        return self._param

    @property
    def waypoints_mm(self) -> np.ndarray:
        """Waypoints (mm), shape (M, 2) (the first repeated at the end when closed)."""
        return self._pts.copy()

    @property
    def x_range_mm(self) -> tuple[float, float]:
        if self._param == "x":
            return min(self._sx0, self._sx1), max(self._sx0, self._sx1)
        return super().x_range_mm

    def _y_inside(self, x):
        if self._param == "x":
            return self._spl(x)
        return super()._y_inside(x)

    def _dydx_inside(self, x):
        if self._param == "x":
            return self._dspl(x)
        return super()._dydx_inside(x)


# --------------------------------------------------------------------------------------------
# contour
# --------------------------------------------------------------------------------------------
class Contour:
    """An immutable reference contour: a chain of segments, timed and sampled.

    Each segment is traversed rest-to-rest, ``u(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` with
    ``tau = (t - t_start) / T_segment``.  See the module docstring for the time axis (PAPER-NOTES
    D3): ``N = round(duration_s / ts_s)`` samples ``t_k = k ts_s``, the segments laid out on
    ``(N - 1) ts_s`` so the end is reached at the last sample.

    Parameters
    ----------
    name : str
        Name of the contour.
    segments : sequence of Segment
        Consecutive segments; each must start where the previous one ends (to 1e-6 mm).
    durations_s : sequence of float, optional
        Segment durations (s), all > 0, used as *relative* durations (only their proportions
        matter).  Default: proportional to segment length.  They are rescaled to sum to the motion
        time ``(N - 1) ts_s``; the rescaled values are stored in :attr:`durations_s`.
    duration_s : float, optional
        Nominal duration (s) giving ``N = round(duration_s / ts_s)``.  Default
        ``sum(durations_s)`` when those are given, else :data:`DEFAULT_DURATION_S` (14 s).
    ts_s : float
        Sample time (s), default 0.005.
    stroke_mm : float
        Axis stroke (mm) checked by :meth:`validate_stroke` at construction, default 50.

    Attributes
    ----------
    t_s, x_mm, y_mm, vx_mm_s, vy_mm_s, ax_mm_s2, ay_mm_s2 : ndarray, shape (N,)
        Sample times (s), reference positions (mm), velocities (mm/s), accelerations (mm/s^2).
    u : ndarray, shape (N,)
        Curve parameter of each sample on its segment.
    segment_index : ndarray of int, shape (N,)
        Segment each sample belongs to.
    tangent_rad : ndarray, shape (N,)
        Direction of the geometric tangent d/du of the segment (rad); defined at rest too.
    curvature_per_mm : ndarray, shape (N,)
        Signed curvature (1/mm), positive counter-clockwise.
    start_mm, end_mm : tuple of float
        First and last point ``(x_mm, y_mm)``.
    durations_s : ndarray, shape (n_segments,)
        Segment durations (s), summing to :attr:`motion_duration_s`.
    segment_times_s : ndarray, shape (n_segments + 1,)
        Segment time boundaries (s), from 0 to :attr:`motion_duration_s`.
    segment_slices : tuple of slice
        Samples of each segment (``segment_index[sl] == i``).

    All arrays are read-only.

    Examples
    --------
    >>> c = Contour("L", [LineSegment((0, 0), (10, 0)), LineSegment((10, 0), (10, 10))],
    ...             duration_s=1.0, ts_s=0.01)
    >>> c.n_samples, c.durations_s.round(3).tolist(), c.segment_slices
    (100, [0.495, 0.495], (slice(0, 50, None), slice(50, 100, None)))
    >>> c.is_function_of_x
    False
    """

    __slots__ = (
        "_name", "_segments", "_ts", "_n", "_durations", "_weights", "_bounds", "_slices", "_stroke",
        "t_s", "x_mm", "y_mm", "vx_mm_s", "vy_mm_s", "ax_mm_s2", "ay_mm_s2", "u",
        "segment_index", "tangent_rad", "curvature_per_mm", "start_mm", "end_mm", "_kernel_geo",
    )

    def __init__(self, name, segments, durations_s=None, duration_s=None, ts_s=DEFAULT_TS_S,
                 stroke_mm=STROKE_MM):
        s = object.__setattr__
        if not isinstance(name, str):
            raise TypeError(f"name must be a str, got {type(name).__name__}")
        if not name.strip():
            raise ValueError("name must be a non-empty str")
        if isinstance(segments, Segment):
            segments = (segments,)
        try:
            segs = tuple(segments)
        except TypeError as exc:
            raise TypeError(f"segments must be a sequence of Segment, got {type(segments).__name__}") from exc
        if not segs:
            raise ValueError("a Contour needs at least one segment")
        for i, g in enumerate(segs):
            if not isinstance(g, Segment):
                raise TypeError(f"segments[{i}] must be a Segment, got {type(g).__name__}")
        for i in range(len(segs) - 1):
            e, b = segs[i].end_mm, segs[i + 1].start_mm
            gap = math.hypot(e[0] - b[0], e[1] - b[1])
            if gap > 1e-6:
                raise ValueError(
                    f"contour {name!r} is not continuous: segment {i} ends at ({e[0]:.6g}, {e[1]:.6g}) mm "
                    f"but segment {i + 1} starts at ({b[0]:.6g}, {b[1]:.6g}) mm (gap {gap:.3g} mm)"
                )
        ts = _as_float(ts_s, "ts_s", positive=True)
        if durations_s is not None:
            w = _as_float_array(durations_s, "durations_s").astype(float).ravel()
            if w.size != len(segs):
                raise ValueError(f"durations_s needs one value per segment ({len(segs)}), got {w.size}")
            if np.any(w <= 0.0):
                raise ValueError(f"durations_s must all be > 0, got {w.tolist()}")
            if duration_s is None:
                duration_s = float(w.sum())
        else:
            w = np.array([g.length_mm for g in segs], dtype=float)
            duration_s = DEFAULT_DURATION_S if duration_s is None else duration_s
        duration = _as_float(duration_s, "duration_s", positive=True)
        n = int(round(duration / ts))
        if n < 2:
            raise ValueError(f"duration_s / ts_s = {duration / ts:.3g} gives fewer than 2 samples")
        t_motion = (n - 1) * ts
        durations = w / w.sum() * t_motion
        bounds = np.concatenate([[0.0], np.cumsum(durations)])
        bounds[-1] = t_motion
        s(self, "_name", name)
        s(self, "_segments", segs)
        s(self, "_ts", ts)
        s(self, "_n", n)
        s(self, "_durations", _readonly(durations))
        s(self, "_weights", _readonly(w.copy()))
        s(self, "_bounds", _readonly(bounds))

        # ---- sample -> segment (interior boundaries in sample units, snapped near integers)
        k = np.arange(n)
        b_k = bounds[1:-1] / ts
        b_round = np.round(b_k)
        b_k = np.where(np.abs(b_k - b_round) < 1e-9, b_round, b_k)
        seg_idx = np.searchsorted(b_k, k, side="right")
        s(self, "segment_index", _readonly(seg_idx.astype(np.intp)))
        starts = np.searchsorted(seg_idx, np.arange(len(segs)), side="left")
        ends = np.searchsorted(seg_idx, np.arange(len(segs)), side="right")
        s(self, "_slices", tuple(slice(int(a), int(b)) for a, b in zip(starts, ends)))
        t = k * ts
        s(self, "t_s", _readonly(t))

        out = {name_: np.zeros(n) for name_ in ("x", "y", "vx", "vy", "ax", "ay", "u", "th", "kap")}
        for i, sl in enumerate(self._slices):
            if sl.start == sl.stop:
                continue
            tau = (t[sl] - bounds[i]) / durations[i]
            self._fill(out, sl, i, tau)
        # exact ends: start of the first segment at sample 0, end of the last at sample N-1
        self._fill(out, slice(0, 1), int(seg_idx[0]), np.zeros(1))
        self._fill(out, slice(n - 1, n), len(segs) - 1, np.ones(1))
        for key, attr in (("x", "x_mm"), ("y", "y_mm"), ("vx", "vx_mm_s"), ("vy", "vy_mm_s"),
                          ("ax", "ax_mm_s2"), ("ay", "ay_mm_s2"), ("u", "u"), ("th", "tangent_rad"),
                          ("kap", "curvature_per_mm")):
            s(self, attr, _readonly(out[key]))
        s(self, "start_mm", segs[0].start_mm)
        s(self, "end_mm", segs[-1].end_mm)
        stroke = _as_float(stroke_mm, "stroke_mm", positive=True)
        s(self, "_stroke", stroke)
        self.validate_stroke(stroke)

    def _fill(self, out, sl, i, tau):
        seg = self._segments[i]
        T = self._durations[i]
        u, du, d2u = quintic_time_scaling(tau)
        du = du / T
        d2u = d2u / (T * T)
        x, y = seg._xy(u)
        dx, dy = seg._dxy(u)
        ddx, ddy = seg._d2xy(u)
        out["x"][sl], out["y"][sl] = x, y
        out["vx"][sl], out["vy"][sl] = dx * du, dy * du
        out["ax"][sl], out["ay"][sl] = ddx * du * du + dx * d2u, ddy * du * du + dy * d2u
        out["u"][sl] = u
        out["th"][sl] = _tangent(dx, dy, ddx, ddy)
        out["kap"][sl] = _curvature(dx, dy, ddx, ddy)

    def __reduce__(self):
        # pickling / deepcopy: rebuild from the definition (the arrays are derived data)
        return (Contour, (self._name, self._segments, self._weights, self.duration_s, self._ts, self._stroke))

    def __setattr__(self, key, value):
        raise AttributeError(f"Contour is immutable; cannot set {key!r} (use with_timing() for a new one)")

    def __delattr__(self, key):
        raise AttributeError(f"Contour is immutable; cannot delete {key!r}")

    def __repr__(self) -> str:
        return (
            f"Contour(name={self._name!r}, n_segments={len(self._segments)}, n_samples={self._n}, "
            f"ts_s={self._ts!r}, length_mm={self.length_mm:.6g})"
        )

    # ---- properties ------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self._name

    @property
    def segments(self) -> tuple:
        return self._segments

    @property
    def ts_s(self) -> float:
        return self._ts

    @property
    def n_samples(self) -> int:
        """N = round(duration_s / ts_s)."""
        return self._n

    @property
    def duration_s(self) -> float:
        """Nominal trial length ``N ts_s`` (s), e.g. 14 s."""
        return self._n * self._ts

    @property
    def motion_duration_s(self) -> float:
        """Time the motion takes, ``(N - 1) ts_s`` (s), e.g. 13.995 s; equals ``t_s[-1]``."""
        return float(self._bounds[-1])

    @property
    def durations_s(self) -> np.ndarray:
        return self._durations

    @property
    def segment_times_s(self) -> np.ndarray:
        return self._bounds

    @property
    def segment_slices(self) -> tuple:
        return self._slices

    @property
    def stroke_mm(self) -> float:
        return self._stroke

    @property
    def length_mm(self) -> float:
        """Total arc length (mm)."""
        return float(sum(g.length_mm for g in self._segments))

    @property
    def is_function_of_x(self) -> bool:
        """True if every segment is a function of x (the position-domain law applies)."""
        return all(g.is_function_of_x for g in self._segments)

    def bounds_mm(self) -> tuple[float, float, float, float]:
        """Bounding box ``(x_min, x_max, y_min, y_max)`` of the whole curve (mm)."""
        b = np.array([g.bounds_mm() for g in self._segments])
        return float(b[:, 0].min()), float(b[:, 1].max()), float(b[:, 2].min()), float(b[:, 3].max())

    def validate_stroke(self, stroke_mm=STROKE_MM) -> None:
        """Check that the extents (max - min) of x and of y are each <= ``stroke_mm``.

        Raises
        ------
        ValueError
            Naming both extents, when one exceeds the stroke.
        """
        stroke = _as_float(stroke_mm, "stroke_mm", positive=True)
        x0, x1, y0, y1 = self.bounds_mm()
        ex, ey = x1 - x0, y1 - y0
        if ex > stroke * (1 + 1e-12) or ey > stroke * (1 + 1e-12):
            raise ValueError(
                f"contour {self._name!r} exceeds the {stroke:g} mm stroke: x extent {ex:.4f} mm, "
                f"y extent {ey:.4f} mm (each must be <= {stroke:g} mm)"
            )

    def with_timing(self, duration_s=None, ts_s=None, durations_s=None) -> "Contour":
        """A new Contour with the same geometry and new timing (defaults: the current ones)."""
        if durations_s is None:
            durations_s = self._weights  # keep the proportions
        if duration_s is None:
            duration_s = self.duration_s
        return Contour(self._name, self._segments, durations_s=durations_s, duration_s=duration_s,
                       ts_s=self._ts if ts_s is None else ts_s, stroke_mm=self._stroke)

    # ---- evaluation ------------------------------------------------------------------------
    def evaluate(self, t_s):
        """Reference position and velocity at arbitrary times.

        Parameters
        ----------
        t_s : array_like
            Times (s), any shape; clamped to ``[0, motion_duration_s]`` (at rest outside).
            A time on a segment boundary belongs to the later segment.

        Returns
        -------
        x_mm, y_mm, vx_mm_s, vy_mm_s : ndarray
            Arrays of the shape of ``t_s``.
        """
        t = np.clip(_as_float_array(t_s, "t_s"), 0.0, self.motion_duration_s)
        shape = t.shape
        t = t.ravel()
        idx = np.minimum(np.searchsorted(self._bounds[1:-1], t, side="right"), len(self._segments) - 1)
        res = [np.zeros(t.size) for _ in range(4)]
        for i, seg in enumerate(self._segments):
            m = idx == i
            if not np.any(m):
                continue
            T = self._durations[i]
            u, du, _ = quintic_time_scaling((t[m] - self._bounds[i]) / T)
            x, y = seg._xy(u)
            dx, dy = seg._dxy(u)
            res[0][m], res[1][m], res[2][m], res[3][m] = x, y, dx * du / T, dy * du / T
        return tuple(r.reshape(shape) for r in res)

    # ---- contour error (D4) --------------------------------------------------------------------
    def contour_error_mm(self, x_mm, y_mm):
        """Exact shortest distance from measured points to the whole reference curve (D4).

        Parameters
        ----------
        x_mm, y_mm : array_like
            Measured positions (mm), e.g. shape (N,) or (B, N), or any shapes that broadcast.

        Returns
        -------
        ndarray
            Non-negative distances (mm), of the broadcast shape.  Lines, arcs and parabolas are
            exact to rounding; parametric/spline segments to their polyline sag (<= 1 nm).

        Raises
        ------
        TypeError
            Non-numeric input.
        ValueError
            NaN or inf in the input, or shapes that do not broadcast.

        Notes
        -----
        Vectorised over all points; lines, arcs and parabolas are closed form (squared distances
        per segment, one square root at the end), batches above 32768 points are processed in
        cache-sized chunks.  Parametric and spline segments use a k-d tree and are about 30x
        slower per point than the analytic segments.

        Examples
        --------
        >>> c = circle(radius_mm=15)
        >>> c.contour_error_mm([0.0, 20.0], [0.0, 0.0]).tolist()
        [15.0, 5.0]
        """
        px = _as_float_array(x_mm, "x_mm")
        py = _as_float_array(y_mm, "y_mm")
        if px.shape != py.shape:
            px, py = np.broadcast_arrays(px, py)
        if px.ndim == 0:
            return self._contour_error(px.reshape(1), py.reshape(1)).reshape(())
        if px.size <= 2 * _CHUNK:
            return self._contour_error(px, py)
        # large batches: work in cache-sized chunks (about 3x faster than whole-array numpy)
        shape = px.shape
        xf = px.reshape(-1)
        yf = py.reshape(-1)
        out = np.empty(xf.size)
        for i in range(0, xf.size, _CHUNK):
            out[i:i + _CHUNK] = self._contour_error(xf[i:i + _CHUNK], yf[i:i + _CHUNK])
        return out.reshape(shape)

    def _contour_error(self, px, py):
        segs = self._segments
        if len(segs) == 1:
            return segs[0]._distance(px, py)
        d2 = segs[0]._distance2(px, py)
        for g in segs[1:]:
            np.minimum(d2, g._distance2(px, py), out=d2)
        return np.sqrt(d2, out=d2)

    def contour_error_rms_mm(self, x_mm, y_mm):
        """RMS over the last axis of :meth:`contour_error_mm` (mm), shape ``(...)``."""
        d = self.contour_error_mm(x_mm, y_mm)
        return np.sqrt(np.mean(d * d, axis=-1))

    def kernel_geometry(self):
        """Geometry table for the compiled trial kernels (:mod:`pdilc_gym._kernels`), or None.

        Computed once per contour and cached. Used by :class:`pdilc_gym.ilc.ILCBatch` to choose
        its compiled path; the arrays are internal and must not be modified.

        Returns
        -------
        tuple or None
            ``(types, params, seg_start, seg_stop, sin_t, cos_t, kappa, ref)``: segment type codes
            (S,) int64 (line 0, arc 1, parabola 2), per-segment parameters (S, 20), sample slice
            bounds (S,) int64 of each segment, ``sin``/``cos`` of :attr:`tangent_rad` (N,),
            :attr:`curvature_per_mm` (N,) and the reference ``[x_mm, y_mm]`` (2, N). None when a
            segment is not a line, arc or (non-degenerate) parabola, e.g. parametric or spline
            segments: the caller then uses the numpy path.
        """
        try:
            return self._kernel_geo
        except AttributeError:
            pass
        geo = self._build_kernel_geometry()
        object.__setattr__(self, "_kernel_geo", geo)
        return geo

    def _build_kernel_geometry(self):
        from pdilc_gym._kernels import ARC, LINE, N_PARAMS, PARA

        segs = self._segments
        params = np.zeros((len(segs), N_PARAMS))
        types = np.zeros(len(segs), dtype=np.int64)
        for i, g in enumerate(segs):
            lo, hi = g.x_range_mm if g.is_function_of_x else (0.0, 0.0)
            if type(g) is LineSegment:
                types[i] = LINE
                params[i, :5] = g._p0[0], g._p0[1], g._d[0], g._d[1], g._inv_len2
                params[i, 5] = g._d[1] / g._d[0] if g._d[0] != 0 else 0.0
            elif type(g) is ArcSegment:
                types[i] = ARC
                (ex0, ex1), (ey0, ey1) = g._ends
                params[i, :14] = (g._c[0], g._c[1], g._r, 1.0 if g._full else 0.0, g._dir_lo[0], g._dir_lo[1],
                                  g._dir_hi[0], g._dir_hi[1], 1.0 if g._span <= math.pi else 0.0, ex0, ey0, ex1,
                                  ey1, getattr(g, "_upper", 1.0))
            elif type(g) is ParabolaSegment and not g._linear:
                types[i] = PARA
                params[i, :7] = g._a, g._b, g._c, g._xv, g._yv, g._X0, g._X1
            else:
                return None
            params[i, 18], params[i, 19] = lo, hi
        seg_start = np.array([sl.start for sl in self._slices], dtype=np.int64)
        seg_stop = np.array([sl.stop for sl in self._slices], dtype=np.int64)
        t = np.asarray(self.tangent_rad)
        return (types, params, seg_start, seg_stop, np.ascontiguousarray(np.sin(t)),
                np.ascontiguousarray(np.cos(t)), np.ascontiguousarray(self.curvature_per_mm, dtype=float),
                np.ascontiguousarray(np.stack([self.x_mm, self.y_mm])))

    # ---- position-domain reference (D6) ---------------------------------------------------------
    def _check_last_axis(self, arr, name):
        if arr.ndim == 0 or arr.shape[-1] != self._n:
            raise ValueError(f"{name} must have shape (..., {self._n}) (last axis = samples), got {arr.shape}")

    def _require_function_of_x(self):
        bad = [i for i, g in enumerate(self._segments) if not g.is_function_of_x]
        if bad:
            desc = "; ".join(f"segment {i}: {self._segments[i]!r}" for i in bad)
            raise ValueError(
                f"contour {self._name!r} is not usable by the position-domain law (PAPER-NOTES D6): y is not "
                f"a function of x (with finite slope) on {desc}. Use a time-domain/CCILC law, or a contour "
                "whose every segment is a function of x"
            )

    def y_ref_of_x_mm(self, x_mm):
        """Position-domain slave reference ``y_ref(x)`` (PAPER-NOTES D6).

        For each sample k, ``segments[segment_index[k]].y_of_x(x_mm[..., k])``, with the segment's
        tangent-line extension outside its x range.

        Parameters
        ----------
        x_mm : array_like, shape (..., N)
            Measured master positions (mm).

        Returns
        -------
        ndarray, shape (..., N)
            Slave reference (mm).

        Raises
        ------
        ValueError
            If a segment is not a function of x (the message names the segment(s)), or the last
            axis is not N.

        Examples
        --------
        >>> c = parabola()
        >>> y = c.y_ref_of_x_mm(np.full(c.n_samples, 10.0))
        >>> float(y[0]), float(y[-1])
        (4.0, 4.0)
        """
        self._require_function_of_x()
        x = _as_float_array(x_mm, "x_mm")
        self._check_last_axis(x, "x_mm")
        out = np.empty(x.shape)
        for g, sl in zip(self._segments, self._slices):
            if sl.start != sl.stop:
                out[..., sl] = g._y_of_x(x[..., sl])
        return out

    def dydx_ref(self, x_mm):
        """Slope ``dy_ref/dx`` (dimensionless) at the measured x, shape (..., N); see :meth:`y_ref_of_x_mm`."""
        self._require_function_of_x()
        x = _as_float_array(x_mm, "x_mm")
        self._check_last_axis(x, "x_mm")
        out = np.empty(x.shape)
        for g, sl in zip(self._segments, self._slices):
            if sl.start != sl.stop:
                out[..., sl] = g._dydx(x[..., sl])
        return out

    # ---- contour-error estimates for CCILC ------------------------------------------------------
    def coupling_gains(self, ex_mm=None, ey_mm=None, kind="tangent"):
        """Cross-coupling gains ``(Cx, Cy)`` with ``eps = -Cx ex + Cy ey``.

        ``kind="tangent"`` (Koren): ``Cx = sin(theta)``, ``Cy = cos(theta)``, ``theta =
        tangent_rad``; the errors are not needed.  ``kind="circular"`` (Koren and Lo):
        ``Cx = sin(theta) - kappa ex / 2``, ``Cy = cos(theta) + kappa ey / 2``, ``kappa =
        curvature_per_mm`` (signed).  Errors are ``e = reference - measured`` (mm).

        Parameters
        ----------
        ex_mm, ey_mm : array_like, shape (..., N), optional
            Axis errors (mm); required for ``kind="circular"``.
        kind : {"tangent", "circular"}

        Returns
        -------
        Cx, Cy : ndarray
            Shape (N,) for ``"tangent"``, the broadcast shape of the errors for ``"circular"``
            (dimensionless).
        """
        if kind == "tangent":
            return np.sin(self.tangent_rad), np.cos(self.tangent_rad)
        if kind == "circular":
            if ex_mm is None or ey_mm is None:
                raise ValueError("kind='circular' needs ex_mm and ey_mm (the gains depend on the errors)")
            ex, ey = self._errors(ex_mm, ey_mm)
            k = self.curvature_per_mm
            return np.sin(self.tangent_rad) - 0.5 * k * ex, np.cos(self.tangent_rad) + 0.5 * k * ey
        raise ValueError(f"kind must be 'tangent' or 'circular', got {kind!r}")

    def _errors(self, ex_mm, ey_mm):
        ex = _as_float_array(ex_mm, "ex_mm")
        ey = _as_float_array(ey_mm, "ey_mm")
        ex, ey = np.broadcast_arrays(ex, ey)
        self._check_last_axis(ex, "ex_mm")
        return ex, ey

    def tangent_error_estimate_mm(self, ex_mm, ey_mm):
        """Koren's signed tangent-line contour-error estimate ``eps = -sin(theta) ex + cos(theta) ey``.

        Sign convention: ``e = reference - measured``; ``eps > 0`` when the reference lies to the
        left of the measured point relative to the direction of motion (the measured point is to
        the right of the path).  ``|eps|`` is exact for a straight segment.

        Parameters
        ----------
        ex_mm, ey_mm : array_like, shape (..., N)
            Axis errors, reference minus measured (mm).

        Returns
        -------
        ndarray, shape (..., N)
            Signed estimate (mm).

        Examples
        --------
        >>> c = line(length_mm=30, angle_deg=0)
        >>> eps = c.tangent_error_estimate_mm(np.zeros(c.n_samples), np.full(c.n_samples, 0.1))
        >>> round(float(eps[100]), 12)   # measured below a rightward line: reference to the left
        0.1
        """
        ex, ey = self._errors(ex_mm, ey_mm)
        return -np.sin(self.tangent_rad) * ex + np.cos(self.tangent_rad) * ey

    def circular_error_estimate_mm(self, ex_mm, ey_mm):
        """Koren and Lo's circular contour-error estimate (signed, mm), shape (..., N).

        ``eps = -Cx ex + Cy ey`` with ``Cx = sin(theta) - kappa ex / 2``, ``Cy = cos(theta) +
        kappa ey / 2``, i.e. the tangent estimate plus ``kappa (ex^2 + ey^2) / 2``.  Same sign
        convention as :meth:`tangent_error_estimate_mm`; equals it on lines (``kappa = 0``).
        """
        cx, cy = self.coupling_gains(ex_mm, ey_mm, kind="circular")
        ex, ey = self._errors(ex_mm, ey_mm)
        return -cx * ex + cy * ey


# --------------------------------------------------------------------------------------------
# factories
# --------------------------------------------------------------------------------------------
def sector(radius_mm=paper.SECTOR_RADIUS_MM, theta0_deg=paper.SECTOR_THETA0_DEG, theta1_deg=paper.SECTOR_THETA1_DEG, duration_s=DEFAULT_DURATION_S,
           ts_s=DEFAULT_TS_S, name="sector"):
    """The paper's sector contour (PAPER-NOTES D3).

    From the apex (0, 0) along the ``theta0`` radius to the arc, along the arc (counter-clockwise if
    ``theta1 > theta0``) to ``theta1``, back along the ``theta1`` radius to (0, 0).  Three
    rest-to-rest segments, durations proportional to their lengths.

    Parameters
    ----------
    radius_mm : float
        Radius (mm), default 20.
    theta0_deg, theta1_deg : float
        Angles of the two radii (deg), default 45 and 135.
    duration_s, ts_s : float
        Nominal duration and sample time (s).
    name : str

    Returns
    -------
    Contour

    Examples
    --------
    >>> c = sector()
    >>> [round(v, 3) for v in c.segments[0].end_mm], [round(v, 3) for v in c.segments[1].end_mm]
    ([14.142, 14.142], [-14.142, 14.142])
    >>> c.is_function_of_x, round(c.length_mm, 4)
    (True, 71.4159)
    """
    r = _as_float(radius_mm, "radius_mm", positive=True)
    t0 = math.radians(_as_float(theta0_deg, "theta0_deg"))
    t1 = math.radians(_as_float(theta1_deg, "theta1_deg"))
    arc = ArcSegment((0.0, 0.0), r, t0, t1)
    segs = (LineSegment((0.0, 0.0), arc.start_mm), arc, LineSegment(arc.end_mm, (0.0, 0.0)))
    return Contour(name, segs, duration_s=duration_s, ts_s=ts_s)


def parabola(a_per_mm=paper.PARABOLA_A_PER_MM, x0_mm=paper.PARABOLA_X0_MM, x1_mm=paper.PARABOLA_X1_MM, duration_s=DEFAULT_DURATION_S, ts_s=DEFAULT_TS_S,
             name="parabola"):
    """The paper's parabola ``y = a x^2``, x from ``x0_mm`` to ``x1_mm`` in one rest-to-rest quintic (D3).

    Examples
    --------
    >>> c = parabola()
    >>> c.start_mm, c.end_mm, c.n_samples
    ((-20.0, 16.0), (20.0, 16.0), 2800)
    """
    seg = ParabolaSegment(a_per_mm, 0.0, 0.0, x0_mm, x1_mm)
    return Contour(name, (seg,), duration_s=duration_s, ts_s=ts_s)


def circle(radius_mm=15.0, center_mm=(0.0, 0.0), start_deg=0.0, ccw=True, duration_s=DEFAULT_DURATION_S,
           ts_s=DEFAULT_TS_S, name="circle"):
    """A full circle, one rest-to-rest arc from ``start_deg`` (counter-clockwise if ``ccw``).

    Not a function of x: the position-domain law rejects it.

    Examples
    --------
    >>> c = circle()
    >>> c.start_mm, c.is_function_of_x
    ((15.0, 0.0), False)
    """
    if not isinstance(ccw, (bool, np.bool_)):
        raise TypeError(f"ccw must be a bool, got {ccw!r}")
    t0 = math.radians(_as_float(start_deg, "start_deg"))
    t1 = t0 + (_TWO_PI if ccw else -_TWO_PI)
    return Contour(name, (ArcSegment(center_mm, radius_mm, t0, t1),), duration_s=duration_s, ts_s=ts_s)


def line(length_mm=30.0, angle_deg=30.0, start_mm=(0.0, 0.0), duration_s=DEFAULT_DURATION_S,
         ts_s=DEFAULT_TS_S, name="line"):
    """A straight line of ``length_mm`` at ``angle_deg`` from ``start_mm``, one rest-to-rest move.

    Examples
    --------
    >>> c = line()
    >>> [round(v, 4) for v in c.end_mm]
    [25.9808, 15.0]
    """
    L = _as_float(length_mm, "length_mm", positive=True)
    a = math.radians(_as_float(angle_deg, "angle_deg"))
    p0 = _as_point(start_mm, "start_mm")
    c, s = math.cos(a), math.sin(a)
    c, s = (0.0 if abs(c) < 1e-15 else c), (0.0 if abs(s) < 1e-15 else s)  # exact axis-parallel lines
    p1 = (p0[0] + L * c, p0[1] + L * s)
    return Contour(name, (LineSegment(p0, p1),), duration_s=duration_s, ts_s=ts_s)


def _lissajous(ax, ay, order, u):
    """Figure eight x = ax sin(2 pi u), y = ay sin(4 pi u) and its u-derivatives (picklable)."""
    w = _TWO_PI * u
    if order == 0:
        return ax * np.sin(w), ay * np.sin(2 * w)
    if order == 1:
        return ax * _TWO_PI * np.cos(w), 2 * ay * _TWO_PI * np.cos(2 * w)
    return -ax * _TWO_PI**2 * np.sin(w), -4 * ay * _TWO_PI**2 * np.sin(2 * w)


def figure_eight(ax_mm=20.0, ay_mm=10.0, duration_s=DEFAULT_DURATION_S, ts_s=DEFAULT_TS_S,
                 name="figure-eight"):
    """Lissajous figure eight ``x = ax sin(phi)``, ``y = ay sin(2 phi)``, phi over [0, 2 pi].

    One :class:`ParametricSegment` with ``phi = 2 pi u`` and analytic derivatives, so phi follows
    one rest-to-rest quintic.  Starts and ends at (0, 0); not a function of x.

    Examples
    --------
    >>> c = figure_eight()
    >>> c.start_mm, c.is_function_of_x
    ((0.0, 0.0), False)
    """
    ax = _as_float(ax_mm, "ax_mm", positive=True)
    ay = _as_float(ay_mm, "ay_mm", positive=True)
    f = functools.partial(_lissajous, ax, ay, 0)
    d1 = functools.partial(_lissajous, ax, ay, 1)
    d2 = functools.partial(_lissajous, ax, ay, 2)
    seg = ParametricSegment(f, deriv=d1, deriv2=d2)
    return Contour(name, (seg,), duration_s=duration_s, ts_s=ts_s)


def _regular_pentagon(radius_mm=20.0):
    ang = np.radians(90.0 + 72.0 * np.arange(5))
    pts = np.column_stack([radius_mm * np.cos(ang), radius_mm * np.sin(ang)])
    pts[np.abs(pts) < 1e-12] = 0.0  # exact top vertex (0, R)
    return pts


def polygon(vertices_mm=None, closed=True, duration_s=DEFAULT_DURATION_S, ts_s=DEFAULT_TS_S, name="polygon"):
    """A polygon of line segments, rest-to-rest at every corner.

    Parameters
    ----------
    vertices_mm : array_like, shape (M, 2), optional
        Vertices (mm).  Default: a regular pentagon of circumradius 20 mm centred at the origin,
        starting at its top vertex (0, 20), counter-clockwise; none of its edges is vertical, so it
        is a function of x on every segment.
    closed : bool
        Return to the first vertex.

    Examples
    --------
    >>> c = polygon()
    >>> len(c.segments), c.start_mm, c.is_function_of_x
    (5, (0.0, 20.0), True)
    """
    if vertices_mm is None:
        vertices_mm = _regular_pentagon(20.0)
    return from_waypoints(vertices_mm, kind="line", closed=closed, duration_s=duration_s, ts_s=ts_s, name=name)


_DEFAULT_SPLINE_WAYPOINTS = ((-20.0, -8.0), (-10.0, -6.0), (0.0, 0.0), (10.0, 6.0), (20.0, 8.0))


def spline(waypoints_mm=None, bc_type=None, duration_s=DEFAULT_DURATION_S, ts_s=DEFAULT_TS_S, name="spline"):
    """A smooth cubic spline through waypoints, one rest-to-rest segment.

    Default waypoints: a gentle S-curve (-20, -8), (-10, -6), (0, 0), (10, 6), (20, 8) mm, a
    spline ``y = S(x)`` (a function of x).  See :class:`SplineSegment` for the parametrisation.

    Examples
    --------
    >>> c = spline()
    >>> c.start_mm, c.end_mm, c.is_function_of_x
    ((-20.0, -8.0), (20.0, 8.0), True)
    """
    if waypoints_mm is None:
        waypoints_mm = _DEFAULT_SPLINE_WAYPOINTS
    return from_waypoints(waypoints_mm, kind="spline", bc_type=bc_type, duration_s=duration_s, ts_s=ts_s,
                          name=name)


def from_waypoints(points, kind="line", closed=False, bc_type=None, duration_s=DEFAULT_DURATION_S,
                   ts_s=DEFAULT_TS_S, name="waypoints"):
    """A contour through user waypoints.

    Parameters
    ----------
    points : array_like, shape (M, 2)
        Waypoints (mm); consecutive points must differ.
    kind : {"line", "spline"}
        ``"line"``: straight segments, rest-to-rest at every waypoint (M >= 2), durations
        proportional to lengths.  ``"spline"``: one smooth :class:`SplineSegment` through all
        waypoints (M >= 3, or M >= 2 with monotone x), one rest-to-rest move.
    closed : bool
        Return to the first waypoint.
    bc_type : str, optional
        Spline end condition (``kind="spline"`` only).

    Examples
    --------
    >>> c = from_waypoints([(0, 0), (10, 5), (20, 0)])
    >>> len(c.segments), c.end_mm
    (2, (20.0, 0.0))
    """
    if kind not in ("line", "spline"):
        raise ValueError(f"kind must be 'line' or 'spline', got {kind!r}")
    if not isinstance(closed, (bool, np.bool_)):
        raise TypeError(f"closed must be a bool, got {closed!r}")
    pts = _as_points(points, "points", 2)
    steps = np.hypot(*np.diff(pts, axis=0).T)
    if np.any(steps == 0.0):
        i = int(np.argmin(steps))
        raise ValueError(f"points {i} and {i + 1} coincide at {tuple(pts[i].tolist())}; remove duplicates")
    if kind == "line":
        if closed and not np.array_equal(pts[0], pts[-1]):
            pts = np.vstack([pts, pts[:1]])
        if bc_type is not None:
            raise ValueError("bc_type applies to kind='spline' only")
        segs = tuple(LineSegment(pts[i], pts[i + 1]) for i in range(pts.shape[0] - 1))
    else:
        segs = (SplineSegment(pts, bc_type=bc_type, closed=bool(closed)),)
    return Contour(name, segs, duration_s=duration_s, ts_s=ts_s)


def from_parametric(func, deriv=None, deriv2=None, n_poly=None, duration_s=DEFAULT_DURATION_S,
                    ts_s=DEFAULT_TS_S, name="parametric"):
    """A contour of one :class:`ParametricSegment` ``func(u) -> (x_mm, y_mm)``, u in [0, 1].

    Examples
    --------
    >>> c = from_parametric(lambda u: (20 * u - 10, 5 * np.sin(np.pi * u)))
    >>> c.start_mm, c.is_function_of_x
    ((-10.0, 0.0), True)
    """
    seg = ParametricSegment(func, n_poly=n_poly, deriv=deriv, deriv2=deriv2)
    return Contour(name, (seg,), duration_s=duration_s, ts_s=ts_s)


def _parse_float(text, lineno, col, path):
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{path}: line {lineno}: column {col} is not a number: {text!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{path}: line {lineno}: column {col} is not finite: {text!r}")
    return v


def from_csv(path, kind="line", closed=False, delimiter=None, duration_s=DEFAULT_DURATION_S,
             ts_s=DEFAULT_TS_S, name=None):
    """A contour from a CSV file of waypoints (columns x, y in mm), see :func:`from_waypoints`.

    Blank lines and lines starting with ``#`` are skipped.  An optional header line (any non-numeric
    first row) may name the columns ``x``/``x_mm`` and ``y``/``y_mm`` (case-insensitive); otherwise
    the first two columns are x and y.  The delimiter is detected (comma, semicolon, tab or
    whitespace) unless given.

    Parameters
    ----------
    path : str or os.PathLike
    kind : {"line", "spline"}
    closed : bool
    delimiter : str, optional
    duration_s, ts_s : float
    name : str, optional
        Default: the file's stem.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        For missing/ambiguous columns, non-numeric or non-finite values (with the line number), or
        too few points.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    path_s = os.fspath(path)
    if not os.path.isfile(path_s):
        raise FileNotFoundError(f"contour CSV file not found: {path_s!r}")
    with open(path_s, newline="") as fh:
        text = fh.read()
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise ValueError(f"{path_s}: no data rows (expected columns x, y in mm)")
    if delimiter is None:
        first = lines[0][1]
        delimiter = next((d for d in (",", ";", "\t") if d in first), None)

    def split(ln):
        if delimiter is None:
            return ln.split()
        return [f.strip() for f in next(csv.reader(io.StringIO(ln), delimiter=delimiter))]

    header = split(lines[0][1])
    try:
        [float(h) for h in header]
        has_header = False
    except ValueError:
        has_header = True
    ix, iy = 0, 1
    if has_header:
        names = [h.strip().strip('"').lower() for h in header]
        cx = [i for i, h in enumerate(names) if h in ("x", "x_mm")]
        cy = [i for i, h in enumerate(names) if h in ("y", "y_mm")]
        if len(cx) == 1 and len(cy) == 1:
            ix, iy = cx[0], cy[0]
        elif len(names) == 2 and not cx and not cy:
            ix, iy = 0, 1
        else:
            raise ValueError(
                f"{path_s}: header {header!r} must name exactly one x column ('x' or 'x_mm') and one y column "
                "('y' or 'y_mm'), or have exactly two columns"
            )
        rows = lines[1:]
    else:
        rows = lines
    pts = []
    for lineno, ln in rows:
        fields = split(ln)
        if len(fields) <= max(ix, iy):
            raise ValueError(f"{path_s}: line {lineno}: expected at least {max(ix, iy) + 1} columns (x, y), "
                             f"got {len(fields)}: {ln!r}")
        pts.append((_parse_float(fields[ix], lineno, ix + 1, path_s), _parse_float(fields[iy], lineno, iy + 1, path_s)))
    need = 2 if kind == "line" else 3
    if kind in ("line", "spline") and len(pts) < need:
        raise ValueError(f"{path_s}: {len(pts)} point(s); kind={kind!r} needs at least {need}")
    if name is None:
        name = os.path.splitext(os.path.basename(path_s))[0] or "csv"
    return from_waypoints(np.array(pts, dtype=float).reshape(-1, 2), kind=kind, closed=closed,
                          duration_s=duration_s, ts_s=ts_s, name=name)


#: Registry of the built-in contour factories, name -> factory.
CONTOURS: dict[str, Callable[..., Contour]] = {
    "sector": sector,
    "parabola": parabola,
    "circle": circle,
    "line": line,
    "figure-eight": figure_eight,
    "polygon": polygon,
    "spline": spline,
}


def make_contour(name_or_contour, **kwargs) -> Contour:
    """Return a Contour from a registry name (with factory keyword arguments) or pass one through.

    Parameters
    ----------
    name_or_contour : str or Contour
        A key of :data:`CONTOURS` (``"figure_eight"`` is accepted for ``"figure-eight"``), or a
        Contour.  With a Contour only ``duration_s`` and ``ts_s`` may be given (re-timed with
        :meth:`Contour.with_timing`); without them it is returned unchanged.
    **kwargs
        Keyword arguments of the factory.

    Raises
    ------
    ValueError
        Unknown name (the message lists the valid names).
    TypeError
        Unknown keyword argument (the message lists the valid ones), or a bad type.

    Examples
    --------
    >>> make_contour("parabola", a_per_mm=0.03).end_mm
    (20.0, 12.0)
    >>> make_contour("hexagon")
    Traceback (most recent call last):
    ...
    ValueError: unknown contour 'hexagon'; valid names: sector, parabola, circle, line, figure-eight, polygon, spline
    """
    if isinstance(name_or_contour, Contour):
        bad = sorted(set(kwargs) - {"duration_s", "ts_s"})
        if bad:
            raise TypeError(f"with a Contour only duration_s and ts_s may be given, got {bad}")
        if not kwargs:
            return name_or_contour
        return name_or_contour.with_timing(**kwargs)
    if not isinstance(name_or_contour, str):
        raise TypeError(f"name_or_contour must be a contour name (str) or a Contour, got {type(name_or_contour).__name__}")
    key = name_or_contour.strip().lower().replace("_", "-")
    if key not in CONTOURS:
        raise ValueError(f"unknown contour {name_or_contour!r}; valid names: {', '.join(CONTOURS)}")
    factory = CONTOURS[key]
    params = inspect.signature(factory).parameters
    bad = sorted(set(kwargs) - set(params))
    if bad:
        raise TypeError(
            f"unknown keyword argument(s) {bad} for contour {key!r}; valid: {', '.join(params)}"
        )
    return factory(**kwargs)
