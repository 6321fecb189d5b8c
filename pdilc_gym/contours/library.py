"""The contour library: the paper's sector and parabola (D3) and other named contours.

Every factory is registered by name in :data:`pdilc_gym.contours.CONTOURS`
(:func:`pdilc_gym.contours.catalog.register_contour`); :func:`make_contour` builds one by name.
"""

from __future__ import annotations

import functools
import inspect
import math

import numpy as np

from pdilc_gym import paper
from pdilc_gym._checks import is_real
from pdilc_gym.contours._checks import as_bool, as_float, as_point
from pdilc_gym.contours.builders import from_waypoints
from pdilc_gym.contours.catalog import CONTOURS, contour_key, random_family, register_contour
from pdilc_gym.contours.contour import Contour
from pdilc_gym.contours.procedural import (
    PROCEDURAL_FAMILIES,
    procedural_contour,
    sample_contour,
)
from pdilc_gym.contours.segments import (
    ArcSegment,
    LineSegment,
    ParabolaSegment,
    ParametricSegment,
)
from pdilc_gym.contours.timing import DEFAULT_DURATION_S, DEFAULT_TS_S

__all__ = ["sector", "parabola", "circle", "line", "figure_eight", "polygon", "spline", "CONTOURS", "make_contour"]

_TWO_PI = 2.0 * math.pi


@register_contour("sector")
def sector(radius_mm=paper.SECTOR_RADIUS_MM, theta0_deg=paper.SECTOR_THETA0_DEG, theta1_deg=paper.SECTOR_THETA1_DEG,
           duration_s=DEFAULT_DURATION_S, ts_s=DEFAULT_TS_S, name="sector"):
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
    r = as_float(radius_mm, "radius_mm", positive=True)
    t0 = math.radians(as_float(theta0_deg, "theta0_deg"))
    t1 = math.radians(as_float(theta1_deg, "theta1_deg"))
    arc = ArcSegment((0.0, 0.0), r, t0, t1)
    segs = (LineSegment((0.0, 0.0), arc.start_mm), arc, LineSegment(arc.end_mm, (0.0, 0.0)))
    return Contour(name, segs, duration_s=duration_s, ts_s=ts_s)


@register_contour("parabola")
def parabola(a_per_mm=paper.PARABOLA_A_PER_MM, x0_mm=paper.PARABOLA_X0_MM, x1_mm=paper.PARABOLA_X1_MM,
             duration_s=DEFAULT_DURATION_S, ts_s=DEFAULT_TS_S, name="parabola"):
    """The paper's parabola ``y = a x^2``, x from ``x0_mm`` to ``x1_mm`` in one rest-to-rest quintic (D3).

    Examples
    --------
    >>> c = parabola()
    >>> c.start_mm, c.end_mm, c.n_samples
    ((-20.0, 16.0), (20.0, 16.0), 2800)
    """
    seg = ParabolaSegment(a_per_mm, 0.0, 0.0, x0_mm, x1_mm)
    return Contour(name, (seg,), duration_s=duration_s, ts_s=ts_s)


@register_contour("circle")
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
    ccw = as_bool(ccw, "ccw")
    t0 = math.radians(as_float(start_deg, "start_deg"))
    t1 = t0 + (_TWO_PI if ccw else -_TWO_PI)
    return Contour(name, (ArcSegment(center_mm, radius_mm, t0, t1),), duration_s=duration_s, ts_s=ts_s)


@register_contour("line")
def line(length_mm=30.0, angle_deg=30.0, start_mm=(0.0, 0.0), duration_s=DEFAULT_DURATION_S,
         ts_s=DEFAULT_TS_S, name="line"):
    """A straight line of ``length_mm`` at ``angle_deg`` from ``start_mm``, one rest-to-rest move.

    Examples
    --------
    >>> c = line()
    >>> [round(v, 4) for v in c.end_mm]
    [25.9808, 15.0]
    """
    L = as_float(length_mm, "length_mm", positive=True)
    a = math.radians(as_float(angle_deg, "angle_deg"))
    p0 = as_point(start_mm, "start_mm")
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


@register_contour("figure-eight")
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
    ax = as_float(ax_mm, "ax_mm", positive=True)
    ay = as_float(ay_mm, "ay_mm", positive=True)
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


@register_contour("polygon")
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


@register_contour("spline")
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


def _random(key: str, kwargs: dict) -> Contour:
    """``make_contour("random[:family]", seed=..., split=..., ts_s=..., duration_s=...)``."""
    family = key.partition(":")[2] or "any"
    valid = {"seed", "rng", "split", "ts_s", "duration_s"} | ({"family"} if family == "any" else set())
    bad = sorted(set(kwargs) - valid)
    if bad:
        raise TypeError(f"unknown keyword argument(s) {bad} for contour {key!r}; valid: {', '.join(sorted(valid))}")
    kw = dict(kwargs)
    family = kw.pop("family", family)
    seed, rng = kw.pop("seed", None), kw.pop("rng", None)
    if (seed is None) == (rng is None):
        raise TypeError(f"contour {key!r} needs exactly one of seed=<int> or rng=<numpy Generator> (the draw "
                        "comes from it); for a new contour per episode pass the episode's generator")
    if rng is None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise TypeError(f"seed must be an int >= 0, got {seed!r}")
        rng = np.random.default_rng(int(seed))
    return sample_contour(rng, family=family, **kw)


#: Largest dimension (``*_mm`` keyword) :func:`make_contour` hands to a factory [mm]: far beyond the stroke, below any
#: overflow; the stroke check of the contour refuses the rest.
_MAX_MM = 1e6


def make_contour(name_or_contour, **kwargs) -> Contour:
    """Return a Contour from a registry name (with factory keyword arguments) or pass one through.

    Parameters
    ----------
    name_or_contour : str or Contour
        A key of :data:`CONTOURS` (``"figure_eight"`` is accepted for ``"figure-eight"``); or
        ``"random"`` / ``"random:<family>"`` (a procedural contour, :func:`sample_contour`, with
        keyword arguments ``seed`` or ``rng``, ``split``, ``ts_s``, ``duration_s``, and ``family``
        for ``"random"``); or the name of a fixed-split contour such as ``"test/smooth/007"``
        (keyword arguments ``ts_s``, ``duration_s``); or a Contour.  With a Contour only
        ``duration_s`` and ``ts_s`` may be given (re-timed with :meth:`Contour.with_timing`);
        without them it is returned unchanged.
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
    >>> make_contour("hexagon")  # doctest: +NORMALIZE_WHITESPACE
    Traceback (most recent call last):
    ...
    ValueError: unknown contour 'hexagon'; valid names: sector, parabola, circle, line, figure-eight, polygon,
    spline; or 'random', 'random:<family>' (families: smooth, polyline, arcs, mixed) with seed=..., or a
    fixed-split name such as 'test/smooth/007'
    >>> make_contour("random:arcs", seed=1, split="test").name.startswith("test/arcs/")
    True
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
    if name_or_contour.strip().lower().endswith(".csv"):
        raise ValueError(f"contour {name_or_contour!r} is a file name, not a contour name: load it with "
                         f"pdilc_gym.contours.from_csv({name_or_contour.strip()!r}) and pass the Contour (the command "
                         "lines' --contour read a CSV file themselves)")
    key = contour_key(name_or_contour)
    if random_family(key) is not None:
        return _random(key, kwargs)
    if key.count("/") == 2:
        bad = sorted(set(kwargs) - {"ts_s", "duration_s"})
        if bad:
            raise TypeError(f"unknown keyword argument(s) {bad} for contour {name_or_contour!r}; valid: duration_s, ts_s")
        try:
            return procedural_contour(key, **kwargs)
        except ValueError as exc:  # the message names the contour as the user wrote it
            raise ValueError(str(exc).replace(repr(key), repr(name_or_contour), 1)) from None
    if key not in CONTOURS:
        raise ValueError(
            f"unknown contour {name_or_contour!r}; valid names: {', '.join(CONTOURS)}; or 'random', "
            f"'random:<family>' (families: {', '.join(PROCEDURAL_FAMILIES)}) with seed=..., or a fixed-split "
            "name such as 'test/smooth/007'"
        )
    factory = CONTOURS[key]
    params = inspect.signature(factory).parameters
    bad = sorted(set(kwargs) - set(params))
    if bad:
        raise TypeError(
            f"unknown keyword argument(s) {bad} for contour {key!r}; valid: {', '.join(params)}"
        )
    huge = [f"{k}={v!r}" for k, v in kwargs.items() if k.endswith("_mm") and is_real(v) and _MAX_MM < abs(v) < math.inf]
    if huge:  # (1e200 overflowed the segments' arithmetic: a bare OverflowError, or a non-finite duration)
        raise ValueError(f"contour {key!r} with {', '.join(huge)} exceeds the {paper.STROKE_MM:g} mm stroke")
    c = factory(**kwargs)
    if not isinstance(c, Contour):  # (a user factory: an AttributeError far from it before)
        raise TypeError(f"the factory of contour {key!r} ({getattr(factory, '__name__', factory)!r}) returned a "
                        f"{type(c).__name__}, not a Contour")
    return c
