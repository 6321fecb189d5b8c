"""Cubic spline segment through waypoints (a :class:`ParametricSegment` with analytic derivatives)."""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from pdilc_gym._kernels import MONO, mono_row
from pdilc_gym.contours._checks import as_points
from pdilc_gym.contours.segments.base import register_segment
from pdilc_gym.contours.segments.parametric import SAG_TOL_MM, ParametricSegment

__all__ = ["SplineSegment"]


@register_segment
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
    sag below ``sag_tol_mm``). With ``param="x"`` the compiled kernels have the segment
    (kernel type ``MONO``: the same polyline, whose x is monotone, and the spline's pieces).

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

    kind = "spline"
    _own_curve = True  # the closures of _build_x / _build_chord: vectorised by construction
    _curve_names = ("SplineSegment's curve", "SplineSegment's first derivative", "SplineSegment's second derivative")

    def __init__(self, waypoints_mm, param="auto", bc_type=None, closed=False, sag_tol_mm=SAG_TOL_MM):
        spline_args = (np.array(waypoints_mm, dtype=float) if not isinstance(waypoints_mm, np.ndarray)
                       else waypoints_mm.copy(), param, bc_type, closed, sag_tol_mm)
        pts, param = _checked_waypoints(waypoints_mm, param, closed)
        if bc_type is None:
            bc_type = "periodic" if closed else "not-a-knot"
        self._param = param
        self._pts = pts
        self._closed = bool(closed)
        try:
            f, d1, d2 = self._build_x(pts, bc_type) if param == "x" else self._build_chord(pts, bc_type)
        except ValueError as exc:
            raise ValueError(f"SplineSegment: cannot build the spline ({exc}); bc_type={bc_type!r}") from exc
        self._bc_type = bc_type
        self._kernel_spec = None
        super().__init__(f, deriv=d1, deriv2=d2, sag_tol_mm=sag_tol_mm)
        self._init_args = spline_args

    def _build_x(self, pts, bc_type):
        """``y(x)``: the spline through the waypoints against x, the curve and its derivatives in ``u``."""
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

        return f, d1, d2

    def _build_chord(self, pts, bc_type):
        """``(x, y)(s)``: the spline against the normalised chord length, the curve and its derivatives."""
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

        return f, d1, d2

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

    def _known_function_of_x(self) -> bool:
        return self._param == "x"  # x(u) linear in u

    def _kernel_params(self):
        if self._param != "x":  # a chord spline's polyline is not monotone in x: numpy path
            return None
        if self._kernel_spec is None:  # one mono_row for the row and the data (both asked for)
            self._kernel_spec = mono_row(self._vx, self._vy, self._spl.x, self._spl.c, self._dspl.c)
        return MONO, self._kernel_spec[0]

    def kernel_data(self) -> np.ndarray:
        if self._kernel_params() is None:
            return np.zeros(0)
        return self._kernel_spec[1].copy()  # a fresh array at every call, as before the memo

    def _y_inside(self, x):
        if self._param == "x":
            return self._spl(x)
        return super()._y_inside(x)

    def _dydx_inside(self, x):
        if self._param == "x":
            return self._dspl(x)
        return super()._dydx_inside(x)


def _checked_waypoints(waypoints_mm, param, closed):
    """The waypoints as an (N, 2) array (closed: the first repeated at the end) and the resolved ``param``.

    Raises ``ValueError`` / ``TypeError`` for a bad ``param``, a non-bool ``closed``, coinciding
    neighbours, too few waypoints, or ``param='x'`` on a closed or non-monotone curve.
    """
    pts = as_points(waypoints_mm, "waypoints_mm", 2)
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
    return pts, param
