"""Parabola segment ``y = a x^2 + b x + c`` with a closed-form exact distance (kernel type ``PARA``)."""

from __future__ import annotations

import math

import numpy as np

from pdilc_gym._kernels import PARA
from pdilc_gym.contours._checks import as_float
from pdilc_gym.contours.segments.base import Segment, register_segment
from pdilc_gym.contours.segments.line import LineSegment

__all__ = ["ParabolaSegment"]



@register_segment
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

    kind = "parabola"

    def __init__(self, a_per_mm, b, c_mm, x0_mm, x1_mm):
        self._a = as_float(a_per_mm, "a_per_mm")
        self._b = as_float(b, "b")
        self._c = as_float(c_mm, "c_mm")
        self._x0 = as_float(x0_mm, "x0_mm")
        self._x1 = as_float(x1_mm, "x1_mm")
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

    def _kernel_params(self):
        if self._linear:  # a degenerate parabola: the kernels have no row for it (numpy path)
            return None
        return PARA, (self._a, self._b, self._c, self._xv, self._yv, self._X0, self._X1)

    def _y_inside(self, x):
        return self._f(x)

    def _dydx_inside(self, x):
        return 2.0 * self._a * x + self._b

