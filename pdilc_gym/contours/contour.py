"""The :class:`Contour`: a chain of segments, timed rest-to-rest (D3) and sampled at ``ts_s``.

It offers the sampled reference, the exact contour error (D4), the position-domain reference
``y_ref(x)`` (D6), the CCILC contour-error estimates (:mod:`pdilc_gym.contours.estimates`) and the
geometry table of the compiled kernels (each segment's :meth:`Segment.kernel_row`).
"""

from __future__ import annotations

import math

import numpy as np

from pdilc_gym import paper
from pdilc_gym.contours import estimates as est
from pdilc_gym.contours._checks import as_float, as_float_array, readonly
from pdilc_gym.contours.catalog import pdilc_hint
from pdilc_gym.contours.segments import LineSegment, Segment  # noqa: F401  (LineSegment: doctest)
from pdilc_gym.contours.segments.base import curvature_of, tangent_of
from pdilc_gym.contours.timing import (
    DEFAULT_DURATION_S,
    DEFAULT_TS_S,
    quintic_time_scaling,
    rest_to_rest_layout,
)

__all__ = ["Contour", "STROKE_MM", "check_chain", "check_extents", "check_point_extents"]

#: Stroke of each axis (mm).
STROKE_MM = paper.STROKE_MM
_CHUNK = 16384  # points per chunk in Contour.contour_error_mm


def check_chain(name, segments) -> tuple:
    """Check the contour's name and that ``segments`` is a continuous chain of Segments."""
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
    return segs


def check_extents(name: str, x_extent_mm: float, y_extent_mm: float, stroke_mm=STROKE_MM) -> None:
    """The stroke rule: refuse (``ValueError``, naming both extents) a contour whose x or y extent exceeds ``stroke_mm``.

    >>> check_extents("wide", 60.0, 1e200)
    Traceback (most recent call last):
    ...
    ValueError: contour 'wide' exceeds the 50 mm stroke: x extent 60.0000 mm, y extent 1e+200 mm (each must be <= 50 mm)
    """
    stroke = as_float(stroke_mm, "stroke_mm", positive=True)
    if x_extent_mm > stroke * (1 + 1e-12) or y_extent_mm > stroke * (1 + 1e-12):
        ex, ey = (f"{e:.4f}" if e < 1e6 else f"{e:.4g}" for e in (x_extent_mm, y_extent_mm))
        raise ValueError(f"contour {name!r} exceeds the {stroke:g} mm stroke: x extent {ex} mm, y extent {ey} mm "
                         f"(each must be <= {stroke:g} mm)")


def check_point_extents(name: str, x_mm, y_mm, stroke_mm=STROKE_MM) -> None:
    """:func:`check_extents` of the points ``x_mm``, ``y_mm`` (samples or waypoints) before anything else reads them: an
    extent beyond the float range reads as inf (huge points overflowed the segments' arithmetic)."""
    with np.errstate(over="ignore"):
        check_extents(name, float(np.ptp(x_mm)), float(np.ptp(y_mm)), stroke_mm)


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
        segs = check_chain(name, segments)
        if durations_s is not None:
            w = as_float_array(durations_s, "durations_s").astype(float).ravel()
            if w.size != len(segs):
                raise ValueError(f"durations_s needs one value per segment ({len(segs)}), got {w.size}")
            if duration_s is None and np.all(w > 0.0):
                duration_s = float(w.sum())
        else:
            w = np.array([g.length_mm for g in segs], dtype=float)
            duration_s = DEFAULT_DURATION_S if duration_s is None else duration_s
        lay = rest_to_rest_layout(w, duration_s, ts_s)
        ts, n, durations, bounds = lay.ts_s, lay.n_samples, lay.durations_s, lay.bounds_s
        s(self, "_name", name)
        s(self, "_segments", segs)
        s(self, "_ts", ts)
        s(self, "_n", n)
        s(self, "_durations", durations)
        s(self, "_weights", lay.weights)
        s(self, "_bounds", bounds)
        s(self, "segment_index", lay.segment_index)
        s(self, "_slices", lay.slices)
        seg_idx = lay.segment_index
        k = np.arange(n)
        t = k * ts
        s(self, "t_s", readonly(t))

        out = {name_: np.zeros(n) for name_ in ("x", "y", "vx", "vy", "ax", "ay", "u", "th", "kap")}
        for i, sl in enumerate(self._slices):
            if sl.start == sl.stop:
                continue
            tau = (t[sl] - bounds[i]) / durations[i]
            self._fill(out, sl, i, tau)
        # exact ends: start of the first segment at sample 0, end of the last at sample N-1
        self._fill(out, slice(0, 1), int(seg_idx[0]), np.zeros(1))
        self._fill(out, slice(n - 1, n), len(segs) - 1, np.ones(1))
        self._finish(out, stroke_mm)

    def _finish(self, out, stroke_mm) -> None:
        """Store the sample arrays of ``out`` (read-only), the ends and the stroke; check the stroke."""
        s = object.__setattr__
        for key, attr in (("x", "x_mm"), ("y", "y_mm"), ("vx", "vx_mm_s"), ("vy", "vy_mm_s"),
                          ("ax", "ax_mm_s2"), ("ay", "ay_mm_s2"), ("u", "u"), ("th", "tangent_rad"),
                          ("kap", "curvature_per_mm")):
            s(self, attr, readonly(out[key]))
        s(self, "start_mm", self._segments[0].start_mm)
        s(self, "end_mm", self._segments[-1].end_mm)
        stroke = as_float(stroke_mm, "stroke_mm", positive=True)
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
        out["th"][sl] = tangent_of(dx, dy, ddx, ddy)
        out["kap"][sl] = curvature_of(dx, dy, ddx, ddy)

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
    def is_timed(self) -> bool:
        """False: timed by the D3 rules from the geometry (a :class:`TimedContour` is True)."""
        return False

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
        x0, x1, y0, y1 = self.bounds_mm()
        check_extents(self._name, x1 - x0, y1 - y0, stroke_mm)

    def with_timing(self, duration_s=None, ts_s=None, durations_s=None) -> Contour:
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
        t = np.clip(as_float_array(t_s, "t_s"), 0.0, self.motion_duration_s)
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
        >>> from pdilc_gym.contours import circle
        >>> c = circle(radius_mm=15)
        >>> c.contour_error_mm([0.0, 20.0], [0.0, 0.0]).tolist()
        [15.0, 5.0]
        """
        px = as_float_array(x_mm, "x_mm")
        py = as_float_array(y_mm, "y_mm")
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
            ``(types, params, seg_start, seg_stop, sin_t, cos_t, kappa, ref, aux, aux_start)``:
            segment type codes (S,) int64 (line 0, arc 1, parabola 2, monotone-x polyline with
            polynomial pieces 3), per-segment parameters (S, 20), sample slice bounds (S,) int64
            of each segment, ``sin``/``cos`` of :attr:`tangent_rad` (N,), :attr:`curvature_per_mm`
            (N,), the reference ``[x_mm, y_mm]`` (2, N), and the segments' variable-length data
            (:meth:`Segment.kernel_data`, concatenated) with each segment's first index (S,) int64.
            None when a segment has no kernel row (parametric segments, chord-parametrised
            splines, degenerate parabolas): the caller then uses the numpy path.
        """
        try:
            return self._kernel_geo
        except AttributeError:
            pass
        geo = self._build_kernel_geometry()
        object.__setattr__(self, "_kernel_geo", geo)
        return geo

    def _build_kernel_geometry(self):
        rows = [g.kernel_row() for g in self._segments]
        if any(r is None for r in rows):
            return None
        types = np.array([code for code, _ in rows], dtype=np.int64)
        params = np.stack([row for _, row in rows])
        seg_start = np.array([sl.start for sl in self._slices], dtype=np.int64)
        seg_stop = np.array([sl.stop for sl in self._slices], dtype=np.int64)
        data = [np.asarray(g.kernel_data(), dtype=float) for g in self._segments]
        aux_start = np.cumsum([0] + [d.size for d in data[:-1]]).astype(np.int64)
        t = np.asarray(self.tangent_rad)
        return (types, params, seg_start, seg_stop, np.ascontiguousarray(np.sin(t)),
                np.ascontiguousarray(np.cos(t)), np.ascontiguousarray(self.curvature_per_mm, dtype=float),
                np.ascontiguousarray(np.stack([self.x_mm, self.y_mm])), np.ascontiguousarray(np.concatenate(data)),
                aux_start)

    # ---- position-domain reference (D6) ---------------------------------------------------------
    def _check_last_axis(self, arr, name):
        if arr.ndim == 0 or arr.shape[-1] != self._n:
            raise ValueError(f"{name} must have shape (..., {self._n}) (last axis = samples), got {arr.shape}")

    def _require_function_of_x(self):
        bad = [i for i, g in enumerate(self._segments) if not g.is_function_of_x]
        if bad:
            desc = "; ".join(f"segment {i}: {self._segments[i]!r}" for i in bad)
            raise ValueError(
                f"contour {self._name!r} is not usable by the position-domain law: y is not "
                f"a function of x (with finite slope) on {desc}. Use a time-domain/CCILC law, or a contour "
                f"whose every segment is a function of x ({pdilc_hint()}){self._not_function_of_x_note()}"
            )

    def _not_function_of_x_note(self) -> str:
        """More on a refusal of :meth:`_require_function_of_x` (a subclass's remedy)."""
        return ""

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
        >>> from pdilc_gym.contours import parabola
        >>> c = parabola()
        >>> y = c.y_ref_of_x_mm(np.full(c.n_samples, 10.0))
        >>> float(y[0]), float(y[-1])
        (4.0, 4.0)
        """
        self._require_function_of_x()
        x = as_float_array(x_mm, "x_mm")
        self._check_last_axis(x, "x_mm")
        out = np.empty(x.shape)
        for g, sl in zip(self._segments, self._slices):
            if sl.start != sl.stop:
                out[..., sl] = g._y_of_x(x[..., sl])
        return out

    def dydx_ref(self, x_mm):
        """Slope ``dy_ref/dx`` (dimensionless) at the measured x, shape (..., N); see :meth:`y_ref_of_x_mm`."""
        self._require_function_of_x()
        x = as_float_array(x_mm, "x_mm")
        self._check_last_axis(x, "x_mm")
        out = np.empty(x.shape)
        for g, sl in zip(self._segments, self._slices):
            if sl.start != sl.stop:
                out[..., sl] = g._dydx(x[..., sl])
        return out

    # ---- contour-error estimates for CCILC (pdilc_gym.contours.estimates) -----------------------
    def coupling_gains(self, ex_mm=None, ey_mm=None, kind="tangent"):
        """Cross-coupling gains ``(Cx, Cy)`` with ``eps = -Cx ex + Cy ey``.

        See :func:`pdilc_gym.contours.estimates.coupling_gains`.
        """
        if kind == "circular" and ex_mm is not None and ey_mm is not None:
            ex_mm, ey_mm = self._errors(ex_mm, ey_mm)
        return est.coupling_gains(self.tangent_rad, self.curvature_per_mm, ex_mm, ey_mm, kind=kind)

    def _errors(self, ex_mm, ey_mm):
        ex = as_float_array(ex_mm, "ex_mm")
        ey = as_float_array(ey_mm, "ey_mm")
        ex, ey = np.broadcast_arrays(ex, ey)
        self._check_last_axis(ex, "ex_mm")
        return ex, ey

    def tangent_error_estimate_mm(self, ex_mm, ey_mm):
        """Koren's signed tangent-line contour-error estimate (mm), shape (..., N).

        See :func:`pdilc_gym.contours.estimates.tangent_error_estimate_mm` (errors are reference
        minus measured).

        Examples
        --------
        >>> from pdilc_gym.contours import line
        >>> c = line(length_mm=30, angle_deg=0)
        >>> eps = c.tangent_error_estimate_mm(np.zeros(c.n_samples), np.full(c.n_samples, 0.1))
        >>> round(float(eps[100]), 12)   # measured below a rightward line: reference to the left
        0.1
        """
        ex, ey = self._errors(ex_mm, ey_mm)
        return est.tangent_error_estimate_mm(self.tangent_rad, ex, ey)

    def circular_error_estimate_mm(self, ex_mm, ey_mm):
        """Koren and Lo's circular contour-error estimate (signed, mm), shape (..., N).

        See :func:`pdilc_gym.contours.estimates.circular_error_estimate_mm`.
        """
        ex, ey = self._errors(ex_mm, ey_mm)
        return est.circular_error_estimate_mm(self.tangent_rad, self.curvature_per_mm, ex, ey)
