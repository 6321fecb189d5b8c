"""Compiled observation features (numba): :meth:`pdilc_gym.envs.features.FeatureMaker.compute` on the
compiled backend, bit for bit the numpy path's numbers (``tests/test_features_kernel.py`` guards it).

The numpy path is the reference. Two passes bracket the one numpy call the features need besides the
rfft: :func:`ratios` writes every log feature's argument (ratio floored at ``RATIO_FLOOR``) and the band
energies; ``numpy.log`` then takes the logs in place (numpy's log, not the C library's: the two differ in
the last bit for about 1 in 10,000 arguments here); :func:`assemble` writes the float32 observation (NaN
to the worst value, clipped to the space's bounds).

Sums are numpy's: :func:`_pairwise` is numpy's pairwise summation (``DOUBLE_pairwise_sum``: blocks of 8
partial sums up to 128 elements, halves above; a run below 8 starts from -0.0). ``np.add.reduce`` is +0.0
plus the pairwise sum of the whole run, ``np.add.reduceat`` a segment's first element plus the pairwise sum
of the rest (an empty band is set to 0 in both paths). Divisions, square roots, products and casts are
IEEE operations, the same in both.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["ratios", "assemble", "actions_to_params"]


@numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
def _leaf(a, lo, n):  # pragma: no cover - compiled
    """numpy's pairwise sum of ``a[lo:lo + n]`` for ``n <= 128``: one run (below 8), or 8 partial sums."""
    if n < 8:
        res = -0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    stop = n - n % 8
    while i < stop:
        j = lo + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
def _pairwise(a, lo, n):  # pragma: no cover - compiled
    """numpy's pairwise sum of ``a[lo:lo + n]``: above 128 elements, the sum of the two halves' (the first
    half's length rounded down to a multiple of 8), evaluated with an explicit stack (numba's on-disk
    cache does not hold a recursive function)."""
    if n <= 128:
        return _leaf(a, lo, n)
    starts = np.empty(64, dtype=np.int64)  # the path from the root: each halving at least halves n
    sizes = np.empty(64, dtype=np.int64)
    stage = np.zeros(64, dtype=np.int64)  # 0: left half next, 1: right half next, 2: both summed
    values = np.empty(65)
    top, nv = 0, 0
    starts[0], sizes[0] = lo, n
    while top >= 0:
        m = sizes[top]
        if m <= 128:
            values[nv] = _leaf(a, starts[top], m)
            nv += 1
            top -= 1
            continue
        half = m // 2
        half -= half % 8
        if stage[top] == 2:
            values[nv - 2] = values[nv - 2] + values[nv - 1]
            nv -= 1
            top -= 1
            continue
        lo_child = starts[top] + (half if stage[top] == 1 else 0)
        n_child = (m - half) if stage[top] == 1 else half
        stage[top] += 1
        top += 1
        starts[top], sizes[top], stage[top] = lo_child, n_child, 0
    return values[0]


@numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
def _segment_sums(a, starts, out):  # pragma: no cover - compiled
    """``np.add.reduceat(a, starts)`` of a 1-D array (``starts`` non-decreasing from 0) into ``out``, with 0 for an
    empty segment (where reduceat would give ``a[start]``)."""
    for j in range(starts.size):
        lo = starts[j]
        hi = starts[j + 1] if j + 1 < starts.size else a.size
        out[j] = a[lo] + _pairwise(a, lo + 1, hi - lo - 1) if hi > lo else 0.0


@numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
def _floored(x, floor):  # pragma: no cover - compiled
    """``np.maximum(x, floor)``: NaN stays NaN."""
    return floor if x < floor else x


@numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
def ratios(idx, ce, parts, chunk_starts, chunk_counts, band_starts, rms, prev, axis, peak, rms0, axis0, peak0,
           observe_scale, observe_axis_scale, floor, out, energy):  # pragma: no cover - compiled
    """The log features' arguments of members ``idx`` into ``out`` (k, L) and their band energies into
    ``energy`` (k, bands).

    ``ce`` is the batch's contour error (B, N) [mm] (row ``idx[r]`` for output row ``r``); ``parts`` the
    float64 view (k, 2, 2 F) of the members' rfft of the learning error (rows in ``idx`` order). The
    columns of ``out``: contour RMS / trial 0's, previous / current RMS, axis RMS x and y / trial 0's,
    peak / trial 0's, the profile chunks' RMS / trial 0's contour RMS, then trial 0's contour RMS and
    axis RMS where observed; each floored at ``floor``.
    """
    n_chunks = chunk_starts.size
    sq = np.empty(ce.shape[1])
    chunk = np.empty(n_chunks)
    both = np.empty(parts.shape[2])
    for r in range(idx.size):
        row = ce[idx[r]]
        for s in range(row.size):
            sq[s] = row[s] * row[s]
        _segment_sums(sq, chunk_starts, chunk)
        out[r, 0] = _floored(rms[r] / rms0[r], floor)
        out[r, 1] = _floored(prev[r] / rms[r], floor)
        out[r, 2] = _floored(axis[r, 0] / axis0[r, 0], floor)
        out[r, 3] = _floored(axis[r, 1] / axis0[r, 1], floor)
        out[r, 4] = _floored(peak[r] / peak0[r], floor)
        for j in range(n_chunks):
            out[r, 5 + j] = _floored(1e3 * np.sqrt(chunk[j] / chunk_counts[j]) / rms0[r], floor)
        c = 5 + n_chunks
        if observe_scale:
            out[r, c] = _floored(rms0[r], floor)
            c += 1
        if observe_axis_scale:
            out[r, c] = _floored(axis0[r, 0], floor)
            out[r, c + 1] = _floored(axis0[r, 1], floor)
        px, py = parts[r, 0], parts[r, 1]
        for s in range(both.size):
            both[s] = px[s] * px[s] + py[s] * py[s]
        _segment_sums(both, band_starts, energy[r])


@numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
def assemble(logs, energy, trial_fraction, last_action, n_chunks, nan_fill, low, high, obs):  # pragma: no cover - compiled
    """The float32 observations ``obs`` (k, D) from the logs of :func:`ratios`' columns, the band energies,
    the trial fraction and the last actions, in the order of ``FeatureMaker.names``; a NaN becomes
    ``nan_fill`` of its column, then each value is clipped to ``[low, high]`` of its column."""
    nb = energy.shape[1]
    n_act = last_action.shape[1]
    row = np.empty(obs.shape[1])
    for r in range(obs.shape[0]):
        row[0] = trial_fraction[r]
        for j in range(5):
            row[1 + j] = logs[r, j]
        total = 0.0 + _pairwise(energy[r], 0, nb)  # np.add.reduce
        for j in range(nb):
            row[6 + j] = energy[r, j] / total
        base = 6 + nb
        for j in range(n_chunks):
            row[base + j] = logs[r, 5 + j]
        base += n_chunks
        for j in range(n_act):
            row[base + j] = last_action[r, j]
        base += n_act
        for j in range(obs.shape[1] - base):
            row[base + j] = logs[r, 5 + n_chunks + j]
        for c in range(obs.shape[1]):
            v = row[c]
            if v != v:
                v = nan_fill[c]
            if not v >= low[c]:  # np.maximum, then np.minimum (no NaN is left)
                v = low[c]
            if not v <= high[c]:
                v = high[c]
            obs[r, c] = np.float32(v)


@numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
def actions_to_params(a, to_float32, hi, n_gains, with_filter, n_grid, max_lead, gains, grid_k, lead,
                      eff):  # pragma: no cover - compiled
    """:meth:`pdilc_gym.envs.features.ActionMap.to_params`'s arithmetic on finite actions ``a`` (B, dim) float64:
    each component clipped to [-1, 1] (and rounded to float32 if ``to_float32``), the gains
    ``round(hi (a + 1) / 2, 12)`` (``rint(x 1e12) / 1e12``), with a filter the cutoff's grid index and the lead
    (``rint``, half to even); ``eff`` the clipped actions (float32; the caller snaps the filter components).
    Returns False, writing nothing, if any action is not finite."""
    for r in range(a.shape[0]):
        for c in range(a.shape[1]):
            if not np.isfinite(a[r, c]):
                return False
    for r in range(a.shape[0]):
        for c in range(a.shape[1]):
            x = min(max(a[r, c], -1.0), 1.0)
            if to_float32:
                x = np.float64(np.float32(x))
            eff[r, c] = np.float32(x)
            if c < n_gains:
                gains[r, c] = np.rint(hi[c] * (x + 1.0) / 2.0 * 1e12) / 1e12
            elif c == n_gains and with_filter:
                grid_k[r] = np.int64(np.rint((x + 1.0) / 2.0 * (n_grid - 1)))
            elif with_filter:
                lead[r] = np.int64(np.rint((x + 1.0) / 2.0 * max_lead))
    return True
