"""Timing of a contour (PAPER-NOTES D1, D3): sample time, duration and the rest-to-rest layout.

Every segment of a :class:`pdilc_gym.contours.Contour` is traversed rest-to-rest with the quintic
time scaling ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5``; segment durations are proportional to
given weights (by default the segment lengths) and laid out on the motion time ``(N - 1) ts_s``,
so the contour's end is reached at the last sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pdilc_gym import paper
from pdilc_gym.contours._checks import as_float, as_float_array, readonly

__all__ = ["DEFAULT_TS_S", "DEFAULT_DURATION_S", "quintic_time_scaling", "RestToRestLayout", "rest_to_rest_layout"]

#: Default sample time (s), PAPER-NOTES D1.
DEFAULT_TS_S = paper.TS_S
#: Default nominal contour duration (s); with ``DEFAULT_TS_S`` this gives N = 2800 samples.
DEFAULT_DURATION_S = paper.DURATION_S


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
    t = np.clip(as_float_array(tau, "tau"), 0.0, 1.0)
    t2 = t * t
    s = t2 * t * (10.0 + t * (-15.0 + 6.0 * t))
    ds = t2 * (30.0 + t * (-60.0 + 30.0 * t))
    d2s = t * (60.0 + t * (-180.0 + 120.0 * t))
    return s, ds, d2s


@dataclass(frozen=True)
class RestToRestLayout:
    """Sample layout of a chain of rest-to-rest segments (D3), see :func:`rest_to_rest_layout`.

    Attributes
    ----------
    ts_s : float
        Sample time (s).
    n_samples : int
        N = round(duration_s / ts_s).
    weights : ndarray, shape (S,)
        Relative segment durations as given (read-only).
    durations_s : ndarray, shape (S,)
        Segment durations (s), summing to ``(N - 1) ts_s``.
    bounds_s : ndarray, shape (S + 1,)
        Segment time boundaries (s), from 0 to ``(N - 1) ts_s``.
    segment_index : ndarray of int, shape (N,)
        Segment of each sample.
    slices : tuple of slice
        Samples of each segment.
    """

    ts_s: float
    n_samples: int
    weights: np.ndarray
    durations_s: np.ndarray
    bounds_s: np.ndarray
    segment_index: np.ndarray
    slices: tuple


def rest_to_rest_layout(weights, duration_s, ts_s) -> RestToRestLayout:
    """Lay out segments of relative durations ``weights`` on ``N = round(duration_s / ts_s)`` samples.

    Sample ``k`` (time ``k ts_s``) belongs to the segment whose interval ``[start, end)`` holds it;
    a boundary within 1e-9 sample of a sample gives that sample to the later segment; the last
    sample belongs to the last segment.

    Parameters
    ----------
    weights : array_like, shape (S,)
        Relative segment durations, all > 0 (only their proportions matter).
    duration_s : float
        Nominal duration (s), > 0.
    ts_s : float
        Sample time (s), > 0.

    Returns
    -------
    RestToRestLayout

    Raises
    ------
    ValueError
        If a weight is not > 0 or the duration gives fewer than 2 samples.

    Examples
    --------
    >>> lay = rest_to_rest_layout([1.0, 1.0], 1.0, 0.01)
    >>> lay.n_samples, lay.durations_s.round(3).tolist(), lay.slices
    (100, [0.495, 0.495], (slice(0, 50, None), slice(50, 100, None)))
    """
    ts = as_float(ts_s, "ts_s", positive=True)
    w = as_float_array(weights, "durations_s").astype(float).ravel()
    if np.any(w <= 0.0):
        raise ValueError(f"durations_s must all be > 0, got {w.tolist()}")
    duration = as_float(duration_s, "duration_s", positive=True)
    n = int(round(duration / ts))
    if n < 2:
        raise ValueError(f"duration_s / ts_s = {duration / ts:.3g} gives fewer than 2 samples")
    t_motion = (n - 1) * ts
    durations = w / w.sum() * t_motion
    bounds = np.concatenate([[0.0], np.cumsum(durations)])
    bounds[-1] = t_motion
    # sample -> segment (interior boundaries in sample units, snapped near integers)
    k = np.arange(n)
    b_k = bounds[1:-1] / ts
    b_round = np.round(b_k)
    b_k = np.where(np.abs(b_k - b_round) < 1e-9, b_round, b_k)
    seg_idx = np.searchsorted(b_k, k, side="right")
    starts = np.searchsorted(seg_idx, np.arange(w.size), side="left")
    ends = np.searchsorted(seg_idx, np.arange(w.size), side="right")
    slices = tuple(slice(int(a), int(b)) for a, b in zip(starts, ends))
    return RestToRestLayout(ts, n, readonly(w.copy()), readonly(durations), readonly(bounds),
                            readonly(seg_idx.astype(np.intp)), slices)
