"""User curve segment ``u -> (x_mm, y_mm)``: derivatives by finite differences, distance on a dense
polyline with a certified sag bound (no kernel row: contours with it use the numpy path)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from pdilc_gym.contours._checks import as_float
from pdilc_gym.contours.segments._polyline import PolylineDistance
from pdilc_gym.contours.segments.base import (
    Segment,
    curvature_of,
    point_edge_distance,
    register_segment,
)

__all__ = ["ParametricSegment", "SAG_TOL_MM", "wrap_user_func"]

#: Default bound on the chord sag of the polylines of :class:`ParametricSegment` (mm), 1 nm.
SAG_TOL_MM = 1e-6
_MAX_POLY_EDGES = 4_000_000


def wrap_user_func(func: Callable, name: str, probe: bool = True) -> Callable:
    """Return f(u_array) -> (x, y) float arrays of u's shape, vectorising func if needed.

    ``probe=False`` (the package's own vectorised curves, e.g. :class:`SplineSegment`'s): take ``func``
    as vectorised without calling it on the probe points first (every call still checks finiteness)."""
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

    def wrapped(u):
        x, y = impl(u)
        if not (np.isfinite(x).all() and np.isfinite(y).all()):
            raise ValueError(f"{name} returned non-finite values (NaN or inf) for u in [0, 1]")
        return x, y

    impl = call_vectorised
    if not probe:
        return wrapped
    points = np.array([0.0, 0.25, 0.5, 1.0])
    try:
        x, y = call_vectorised(points)
        xl, yl = call_loop(points)
        vectorised = np.allclose(x, xl, rtol=1e-12, atol=1e-12) and np.allclose(y, yl, rtol=1e-12, atol=1e-12)
    except Exception:
        vectorised = False
    impl = call_vectorised if vectorised else call_loop
    try:
        wrapped(points)
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"{name} must map u in [0, 1] to (x_mm, y_mm): {exc}") from exc
    return wrapped


@register_segment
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

    kind = "parametric"

    _H1 = 1e-5
    _H2 = 1e-4
    #: A subclass's own vectorised curve and derivatives (not a user's): not probed (:func:`wrap_user_func`).
    _own_curve = False
    #: The curve's and its derivatives' names in error messages (a user's: the arguments).
    _curve_names = ("func", "deriv", "deriv2")

    def _known_function_of_x(self) -> bool:
        """Whether a subclass knows the curve to be a function of x (x(u) strictly monotone): the check on
        the polyline is then skipped (it would find the same)."""
        return False

    def __init__(self, func, n_poly=None, deriv=None, deriv2=None, sag_tol_mm=SAG_TOL_MM):
        self._init_args = (func, n_poly, deriv, deriv2, sag_tol_mm)
        probe = not self._own_curve
        names = self._curve_names
        self._func = wrap_user_func(func, names[0], probe)
        self._deriv = None if deriv is None else wrap_user_func(deriv, names[1], probe)
        self._deriv2 = None if deriv2 is None else wrap_user_func(deriv2, names[2], probe)
        self._sag_tol = as_float(sag_tol_mm, "sag_tol_mm", positive=True)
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
        kappa = np.abs(curvature_of(dx, dy, ddx, ddy))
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
            sag = float(np.max(point_edge_distance(mx, my, vx[:-1], vy[:-1], ex, ey, inv)))
            if sag <= self._sag_tol:
                break
            n = int(math.ceil(n * max(1.5, 1.1 * math.sqrt(sag / self._sag_tol))))
        self._u = u
        self._vx, self._vy = vx, vy
        self._sag = sag
        self._poly = PolylineDistance(vx, vy)
        # arc length: 3-point Gauss-Legendre on every edge's parameter interval
        gl_x = np.array([-math.sqrt(0.6), 0.0, math.sqrt(0.6)])
        gl_w = np.array([5.0, 8.0, 5.0]) / 9.0
        du = np.diff(u)
        uq = (um[:, None] + 0.5 * du[:, None] * gl_x[None, :]).ravel()
        sx, sy = self._dxy(uq)
        self._length = float(np.sum(np.hypot(sx, sy).reshape(-1, 3) * gl_w * (0.5 * du[:, None])))
        # function of x: dx/du of one strict sign on the dense grid (ends included)
        if self._known_function_of_x():
            self._func_of_x = True
        else:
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
        return self._poly.n_edges

    @property
    def sag_mm(self) -> float:
        """Largest measured chord sag of the distance polyline (mm), <= ``sag_tol_mm``."""
        return self._sag

    def polyline_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """Vertices ``(x_mm, y_mm)`` of the distance polyline, each of shape (n_edges + 1,)."""
        return self._vx.copy(), self._vy.copy()

    def _distance2(self, px, py):
        d = self._distance(px, py)
        return d * d

    def _distance(self, px, py):
        return self._poly.distance(px, py)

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
