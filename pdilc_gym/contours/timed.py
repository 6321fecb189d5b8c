"""Timed trajectories (PAPER-NOTES D10): a reference given sample by sample, used as it is.

:func:`from_samples` takes the stage's samples ``x_mm[k], y_mm[k]`` at ``t_k = k ts_s`` and makes a
:class:`TimedContour`: the reference *is* the samples (no re-timing). Its geometry is the polyline
through the samples, so the contour error (D4) is the exact distance to that polyline. The
polyline is cut into segments where the master x reverses direction (like the sector's corners) by
more than ``reversal_tol_mm`` (default :data:`REVERSAL_TOL_MM`, 1 µm: smaller reversals are noise,
and a piece of a few noisy samples would give the position-domain law a wild tangent extension), so
that the position-domain law (D6) can use the trajectory wherever y is a function of x on each
piece; sample ``k`` belongs to the piece that starts at or before it (a reversal sample starts the
next piece). ``y_ref(x)`` on a piece is the piecewise-linear interpolant through its samples that
advance x (all of them on a strictly monotone piece); a piece whose other samples lie further than
the tolerance from it in y (e.g. y moving while x rests) is not a function of x.

Velocities and accelerations are central differences of the samples (``numpy.gradient``). The
tangent direction (CCILC) is the direction of the central difference along the piece, carried over
samples at rest; the curvature is the rate of change of that direction per arc length, carried
over samples that move less than 1e-6 mm.
"""

from __future__ import annotations

import math

import numpy as np

from pdilc_gym.contours._checks import as_float, as_float_array
from pdilc_gym.contours.contour import STROKE_MM, Contour, check_chain, check_point_extents
from pdilc_gym.contours.segments import PolylineSegment
from pdilc_gym.contours.segments._polyline import PolylineDistance, monotone_pieces
from pdilc_gym.contours.timing import DEFAULT_TS_S

__all__ = ["TimedContour", "from_samples", "monotone_pieces", "REVERSAL_TOL_MM"]

_REST_MM = 1e-6  # arc length per sample below which the curvature is carried over

#: Default x reversal [mm] below which a timed trajectory is not cut into a new piece: noise on a
#: logged or computed trajectory, not a corner (``reversal_tol_mm`` of :func:`from_samples`).
REVERSAL_TOL_MM = 1e-3


def _fill_gaps(values: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Replace ``values[~ok]`` by the nearest earlier valid value (the first valid one before it)."""
    if ok.all() or not ok.any():
        return values
    idx = np.where(ok, np.arange(values.size), 0)
    np.maximum.accumulate(idx, out=idx)
    first = int(np.argmax(ok))
    idx[:first] = first
    return values[idx]


def _piece_geometry(px, py):
    """Tangent (rad), curvature (1/mm) and arc-length parameter u of the vertices of one piece."""
    gx, gy = np.gradient(px), np.gradient(py)
    moving = np.hypot(gx, gy) > 0.0
    theta = _fill_gaps(np.arctan2(gy, gx), moving)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(px), np.diff(py)))])
    ds = np.gradient(s)
    th = np.unwrap(theta)
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.gradient(th) / ds
    kappa = _fill_gaps(kappa, ds > _REST_MM)
    if not np.any(ds > _REST_MM):
        kappa = np.zeros_like(kappa)
    return theta, kappa, s / s[-1] if s[-1] > 0 else s


class TimedContour(Contour):
    """A :class:`Contour` whose reference is given sample by sample (see the module docstring).

    Build it with :func:`from_samples` (or :func:`pdilc_gym.contours.from_csv` for a file).
    :meth:`with_timing` refuses new timing (the samples fix it); :meth:`evaluate` interpolates the
    samples linearly in time.
    """

    __slots__ = ("_path", "_reversal_tol")

    def __init__(self, name, x_mm, y_mm, ts_s=DEFAULT_TS_S, stroke_mm=STROKE_MM, reversal_tol_mm=REVERSAL_TOL_MM):
        s = object.__setattr__
        tol = as_float(reversal_tol_mm, "reversal_tol_mm", nonnegative=True)
        x = np.array(as_float_array(x_mm, "x_mm"), dtype=np.float64)
        y = np.array(as_float_array(y_mm, "y_mm"), dtype=np.float64)
        if x.ndim != 1 or x.shape != y.shape:
            raise ValueError(f"x_mm and y_mm must be 1-D arrays of one length, got shapes {x.shape} and {y.shape}")
        n = x.size
        if n < 2:
            raise ValueError(f"a timed trajectory needs at least 2 samples, got {n}")
        ts = as_float(ts_s, "ts_s", positive=True)
        check_point_extents(name, x, y, stroke_mm)  # the stroke first
        if not np.any((np.diff(x) != 0.0) | (np.diff(y) != 0.0)):
            raise ValueError(f"timed trajectory {name!r} does not move (all {n} samples at one point)")
        starts = monotone_pieces(x, tol)
        stops = np.append(starts[1:], n - 1)
        segs = check_chain(name, [PolylineSegment(np.column_stack([x[a:b + 1], y[a:b + 1]]), x_tol_mm=tol)
                                  for a, b in zip(starts, stops)])
        ends = np.append(starts[1:], n)
        slices = tuple(slice(int(a), int(b)) for a, b in zip(starts, ends))
        bounds = np.append(starts * ts, (n - 1) * ts)
        durations = np.diff(bounds)
        seg_idx = np.repeat(np.arange(len(segs)), ends - starts)
        out = {"x": x, "y": y, "vx": np.gradient(x, ts), "vy": np.gradient(y, ts)}
        out["ax"], out["ay"] = np.gradient(out["vx"], ts), np.gradient(out["vy"], ts)
        for key in ("u", "th", "kap"):
            out[key] = np.zeros(n)
        for sl, a, b in zip(slices, starts, stops):
            th, kap, u = _piece_geometry(x[a:b + 1], y[a:b + 1])
            m = sl.stop - sl.start
            out["th"][sl], out["kap"][sl], out["u"][sl] = th[:m], kap[:m], u[:m]
        out["th"][-1], out["kap"][-1], out["u"][-1] = th[-1], kap[-1], 1.0
        for key, value in (("_name", name), ("_segments", segs), ("_ts", ts), ("_n", n),
                           ("_durations", durations), ("_weights", durations), ("_bounds", bounds),
                           ("segment_index", seg_idx.astype(np.intp)), ("_slices", slices),
                           ("t_s", np.arange(n) * ts), ("_reversal_tol", tol)):
            s(self, key, value)
        for arr in (durations, bounds, self.segment_index, self.t_s):
            arr.setflags(write=False)
        keep = np.concatenate([[True], (np.diff(x) != 0.0) | (np.diff(y) != 0.0)])
        s(self, "_path", PolylineDistance(np.ascontiguousarray(x[keep]), np.ascontiguousarray(y[keep])))
        self._finish(out, stroke_mm)

    def __reduce__(self):
        return (TimedContour, (self._name, np.asarray(self.x_mm), np.asarray(self.y_mm), self._ts, self._stroke,
                               self._reversal_tol))

    def _not_function_of_x_note(self) -> str:
        """Where x rests while y moves (the first such samples), and the reversal hint if x reverses at all (the
        refusal named only "segment 0" of a trajectory whose x rested and never reversed: a new-user trial)."""
        x, y = np.asarray(self.x_mm), np.asarray(self.y_mm)
        dx, dy = np.diff(x), np.diff(y)
        note = ""
        rest = np.flatnonzero((np.abs(dx) <= 1e-12) & (dy != 0.0))
        if rest.size:
            a = b = int(rest[0])
            while b + 1 < dx.size and abs(dx[b + 1]) <= 1e-12:
                b += 1
            note = (f". x rests at {x[a]:.6g} mm from sample {a} to {b + 1} while y moves from {y[a]:.6g} to "
                    f"{y[b + 1]:.6g} mm: y is not a function of x there")
        signs = np.sign(dx[np.abs(dx) > 1e-12])
        if signs.size > 1 and np.any(signs[1:] != signs[:-1]):
            note += (f". The trajectory's pieces are cut where x reverses by more than reversal_tol_mm="
                     f"{self._reversal_tol:g} mm; if its x reversals there are noise, pass a larger reversal_tol_mm "
                     "(from_samples, from_csv)")
        return note

    @property
    def is_timed(self) -> bool:
        """True: the samples are the reference (D10)."""
        return True

    def with_timing(self, duration_s=None, ts_s=None, durations_s=None) -> Contour:
        """Return self when the timing asked for is this trajectory's own; refuse any other.

        Raises
        ------
        ValueError
            For another ``ts_s`` or ``duration_s``, or any ``durations_s``: the samples fix the timing.
        """
        same_ts = ts_s is None or math.isclose(as_float(ts_s, "ts_s", positive=True), self._ts, rel_tol=1e-12)
        same_n = duration_s is None or round(as_float(duration_s, "duration_s", positive=True) / self._ts) == self._n
        if same_ts and same_n and durations_s is None:
            return self
        raise ValueError(
            f"contour {self._name!r} is a timed trajectory ({self._n} samples at ts_s = {self._ts} s): its samples "
            "fix its timing; resample them yourself and call from_samples(x_mm, y_mm, ts_s=...)"
        )

    def evaluate(self, t_s):
        """Reference position and velocity at times ``t_s`` (s), linear between samples, clamped."""
        t = np.clip(as_float_array(t_s, "t_s"), 0.0, self.motion_duration_s)
        return tuple(np.interp(t, self.t_s, a) for a in (self.x_mm, self.y_mm, self.vx_mm_s, self.vy_mm_s))

    def _contour_error(self, px, py):
        return self._path.distance(px, py)


def from_samples(x_mm, y_mm, ts_s=DEFAULT_TS_S, name="samples", stroke_mm=STROKE_MM,
                 reversal_tol_mm=REVERSAL_TOL_MM) -> TimedContour:
    """A timed trajectory from the stage's samples ``x_mm[k], y_mm[k]`` at ``t_k = k ts_s`` (D10).

    Parameters
    ----------
    x_mm, y_mm : array_like, shape (N,)
        Reference positions (mm), N >= 2, finite, not all at one point.
    ts_s : float
        Sample time (s); must be the stage's.
    name : str
    stroke_mm : float
        Axis stroke (mm) the extents are checked against.
    reversal_tol_mm : float
        x reversals up to this size (mm, >= 0) do not cut a new piece (default :data:`REVERSAL_TOL_MM`,
        1 µm; raise it for noisier samples, 0 cuts at every reversal); see the module docstring.

    Returns
    -------
    TimedContour
        ``n_samples == N``; ``x_mm``, ``y_mm`` equal the input exactly; contour error against the
        polyline through the samples.

    Examples
    --------
    >>> t = np.arange(400) * 0.005
    >>> c = from_samples(10 * np.sin(t), 5 * np.sin(t) ** 2, name="arc")
    >>> c.n_samples, c.is_function_of_x, float(c.contour_error_mm(c.x_mm[7], c.y_mm[7]))
    (400, True, 0.0)
    """
    return TimedContour(name, x_mm, y_mm, ts_s=ts_s, stroke_mm=stroke_mm, reversal_tol_mm=reversal_tol_mm)
