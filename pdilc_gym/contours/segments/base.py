"""The segment protocol: :class:`Segment`, the shared geometry helpers and the segment registry.

A segment type is one module of :mod:`pdilc_gym.contours.segments` holding one :class:`Segment`
subclass decorated with :func:`register_segment`. The subclass implements the geometry (point,
derivatives, exact squared distance, ``y(x)`` and its slope, length, bounding box) and, if the
compiled trial kernels (:mod:`pdilc_gym._kernels`) know it, :meth:`Segment.kernel_row`.
:class:`pdilc_gym.contours.Contour` only talks to segments through this protocol.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import numpy as np

from pdilc_gym._kernels import N_PARAMS
from pdilc_gym._overrides import defined_below
from pdilc_gym.contours._checks import as_float_array

__all__ = ["Segment", "SEGMENT_TYPES", "register_segment", "point_edge_distance2", "point_edge_distance",
           "tangent_of", "curvature_of"]

#: Registered segment types, kind -> class (filled by :func:`register_segment`).
SEGMENT_TYPES: dict[str, type] = {}


def register_segment(cls):
    """Class decorator: register a :class:`Segment` subclass under its ``kind``.

    Raises
    ------
    TypeError
        If ``cls`` is not a Segment subclass.
    ValueError
        If another class is registered under the same kind.
    """
    if not (isinstance(cls, type) and issubclass(cls, Segment)):
        raise TypeError(f"register_segment needs a Segment subclass, got {cls!r}")
    kind = cls.kind
    if not isinstance(kind, str) or not kind:
        raise ValueError(f"{cls.__name__}.kind must be a non-empty str, got {kind!r}")
    if SEGMENT_TYPES.get(kind, cls) is not cls:
        raise ValueError(f"segment kind {kind!r} is already registered by {SEGMENT_TYPES[kind].__name__}")
    SEGMENT_TYPES[kind] = cls
    return cls


def point_edge_distance2(px, py, ax, ay, dx, dy, inv_len2):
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


def point_edge_distance(px, py, ax, ay, dx, dy, inv_len2):
    """Distance from points to edges a + t d, t in [0, 1] (all arrays broadcast)."""
    return np.sqrt(point_edge_distance2(px, py, ax, ay, dx, dy, inv_len2))



def tangent_of(dx, dy, ddx, ddy):
    speed = np.hypot(dx, dy)
    # at a (geometrically) singular point use the direction of p'' (the limiting tangent)
    tiny = speed < 1e-12 * max(float(np.max(speed, initial=0.0)), 1e-300)
    if np.any(tiny):
        dx = np.where(tiny, ddx, dx)
        dy = np.where(tiny, ddy, dy)
    return np.arctan2(dy, dx)


def curvature_of(dx, dy, ddx, ddy):
    speed = np.hypot(dx, dy)
    with np.errstate(divide="ignore", invalid="ignore"):
        k = (dx * ddy - dy * ddx) / speed**3
    return np.where(speed > 0.0, k, 0.0)



#: The methods a segment's geometry comes from (the numpy path's); ``__init__`` for parameters of its own.
_GEOMETRY_METHODS = ("_xy", "_dxy", "_d2xy", "_distance2", "_distance", "_y_inside", "_dydx_inside", "_y_of_x", "_dydx",
                     "length_mm", "is_function_of_x", "bounds_mm", "__init__")


def _geometry_changed_below_kernel(cls: type) -> bool:
    """Whether a class of ``cls``'s MRO below the one giving its kernel row (``_kernel_params``,
    ``kernel_data``) changes its geometry: the compiled row is then its parent's curve (a LineSegment
    subclass moved up 1 mm ran on the parent's line on the compiled backend: a new-user trial), and the
    numpy path runs it."""
    return bool(defined_below(cls, ("_kernel_params", "kernel_data"), _GEOMETRY_METHODS))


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

    *Protocol.*  Subclasses set :attr:`kind` and implement the underscore methods below; they take
    float arrays that are already checked (the public methods check their input and call them;
    :class:`pdilc_gym.contours.Contour` calls them directly on its own float arrays).
    """

    #: Registry name of the segment type (``"line"``, ``"arc"``, ...).
    kind: ClassVar[str] = ""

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

    def _kernel_params(self) -> tuple[int, tuple[float, ...]] | None:
        """``(type code, leading parameters)`` of the compiled kernels' row, or None (default)."""
        return None

    def kernel_data(self) -> np.ndarray:
        """This segment's variable-length block of the kernels' ``aux`` table (empty by default;
        a ``MONO`` row's vertices and polynomial pieces, :func:`pdilc_gym._kernels.mono_row`)."""
        return np.zeros(0)

    def kernel_row(self) -> tuple[int, np.ndarray] | None:
        """This segment's row of the compiled kernels' geometry table, or None if they lack it.

        Returns
        -------
        (int, ndarray of shape (N_PARAMS,)) or None
            The type code of :mod:`pdilc_gym._kernels` (``LINE``, ``ARC``, ``PARA``, ``MONO``) and
            the row: the type's parameters from column 0, and in the last two columns the x range
            ``(lo, hi)`` (mm) when the segment is a function of x, else ``(0, 0)``.
        """
        spec = self._kernel_params()
        if spec is None or _geometry_changed_below_kernel(type(self)):
            return None
        code, values = spec
        row = np.zeros(N_PARAMS)
        row[: len(values)] = values
        if self.is_function_of_x:
            row[N_PARAMS - 2], row[N_PARAMS - 1] = self.x_range_mm
        return int(code), row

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
        return self._xy(as_float_array(u, "u"))

    def deriv(self, u):
        """First derivative ``(dx/du, dy/du)`` (mm) at ``u``, arrays of the shape of ``u``."""
        return self._dxy(as_float_array(u, "u"))

    def deriv2(self, u):
        """Second derivative ``(d2x/du2, d2y/du2)`` (mm) at ``u``, arrays of the shape of ``u``."""
        return self._d2xy(as_float_array(u, "u"))

    def tangent_rad(self, u):
        """Direction ``atan2(dy/du, dx/du)`` of the geometric tangent (rad), shape of ``u``."""
        u = as_float_array(u, "u")
        return tangent_of(*self._dxy(u), *self._d2xy(u))

    def curvature_per_mm(self, u):
        """Signed curvature ``(x'y'' - y'x'') / |p'|^3`` (1/mm, > 0 counter-clockwise)."""
        u = as_float_array(u, "u")
        return curvature_of(*self._dxy(u), *self._d2xy(u))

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
        px = as_float_array(px_mm, "px_mm")
        py = as_float_array(py_mm, "py_mm")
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
        x = as_float_array(x_mm, "x_mm")
        return self._y_of_x(x)

    def dydx(self, x_mm):
        """Slope dy/dx (dimensionless) of :meth:`y_of_x`; constant outside the x range.

        Raises ValueError if the segment is not a function of x.
        """
        self._require_function_of_x()
        x = as_float_array(x_mm, "x_mm")
        return self._dydx(x)

    def _y_of_x(self, x: np.ndarray) -> np.ndarray:
        lo, hi = self.x_range_mm
        xc = np.clip(x, lo, hi)
        return self._y_inside(xc) + self._dydx_inside(xc) * (x - xc)

    def _dydx(self, x: np.ndarray) -> np.ndarray:
        lo, hi = self.x_range_mm
        return self._dydx_inside(np.clip(x, lo, hi))


