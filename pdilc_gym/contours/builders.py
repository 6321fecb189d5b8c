"""Contours built from user data: waypoints (re-timed rest-to-rest, D3) and parametric curves."""

from __future__ import annotations

import numpy as np

from pdilc_gym.contours._checks import as_bool, as_points
from pdilc_gym.contours.contour import Contour, check_point_extents
from pdilc_gym.contours.segments import LineSegment, ParametricSegment, SplineSegment
from pdilc_gym.contours.timing import DEFAULT_DURATION_S, DEFAULT_TS_S

__all__ = ["from_waypoints", "from_parametric"]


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
    closed = as_bool(closed, "closed")
    pts = as_points(points, "points", 2)
    check_point_extents(name, pts[:, 0], pts[:, 1])  # the contour passes through every waypoint: beyond the stroke here too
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
