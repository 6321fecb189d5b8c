"""The one divergence rule of the project (the env, :func:`pdilc_gym.run_ilc`, the tuner, the scorer).

A run has *diverged* at a trial when either

* its learned feedforward is not finite or exceeds :data:`MAX_FEEDFORWARD_V` anywhere (numerical
  blow-up; the core reports this as ``finite = False``), or
* its contour RMS is not finite or exceeds ``factor`` times the RMS of trial 0 (the PID-only pass),
  ``factor`` defaulting to :data:`DIVERGENCE_FACTOR`.

``factor=None`` applies only the first clause (used where a report follows a run until it blows up
numerically). The rule is one compiled function, :func:`diverged` (one run); :func:`is_diverged` applies
it elementwise, and the envs' compiled step rules (:mod:`pdilc_gym.envs.rules`) call it per member. This
module is a leaf: it imports nothing of the package.

>>> bool(is_diverged(50.0, 100.0))
False
>>> bool(is_diverged(1001.0, 100.0))
True
>>> bool(is_diverged(1001.0, 100.0, factor=None))
False
>>> is_diverged(np.array([1.0, np.nan, 5.0]), 1.0, finite=np.array([True, True, False])).tolist()
[False, True, True]
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["DIVERGENCE_FACTOR", "MAX_FEEDFORWARD_V", "diverged", "is_diverged"]

#: Contour RMS above this multiple of trial 0's counts as divergence [-].
DIVERGENCE_FACTOR = 10.0

#: Feedforward magnitude [V] above which a member is numerically diverged (the paper's stage runs on
#: a few volts; 1e6 V is far beyond anything physical but finite).
MAX_FEEDFORWARD_V = 1e6


@numba.njit(cache=True, nogil=True)
def diverged(rms_um: float, rms0_um: float, finite: bool, factor: float) -> bool:  # pragma: no cover - compiled
    """The rule for one run at one trial (compiled; ``factor`` a float > 1, as :func:`is_diverged` checks it):
    not ``finite``, or a contour RMS that is not finite or above ``factor`` times trial 0's (NaN compares false).
    """
    return (not finite) or not (rms_um <= factor * rms0_um)


@numba.njit(cache=True, nogil=True)
def _diverged_into(rms_um, rms0_um, finite, factor, out):  # pragma: no cover - compiled
    for k in range(out.size):
        out[k] = diverged(rms_um[k], rms0_um[k], finite[k], factor)


def is_diverged(rms_um, rms0_um, finite=True, factor: float | None = DIVERGENCE_FACTOR):
    """Apply the divergence rule (:func:`diverged`) elementwise.

    Parameters
    ----------
    rms_um : float or ndarray
        Contour RMS of the trial(s) under test [µm].
    rms0_um : float or ndarray
        Contour RMS of trial 0 (PID only) of the same run(s) [µm], broadcastable to ``rms_um``.
    finite : bool or ndarray of bool
        The core's finite flag (False: the feedforward is non-finite or above MAX_FEEDFORWARD_V).
    factor : float > 1 or None
        Divergence factor; None checks only the finite flag.

    Returns
    -------
    bool ndarray (0-d for scalar input)
    """
    finite = np.asarray(finite, dtype=bool)
    if factor is None:
        return ~finite
    if not (isinstance(factor, (int, float, np.integer, np.floating)) and math.isfinite(factor) and factor > 1):
        raise ValueError(f"factor must be a finite number > 1 or None, got {factor!r}")
    rms, rms0, fin = np.broadcast_arrays(np.asarray(rms_um, dtype=float), np.asarray(rms0_um, dtype=float), finite)
    out = np.empty(rms.shape, dtype=bool)
    _diverged_into(np.ascontiguousarray(rms).ravel(), np.ascontiguousarray(rms0).ravel(),
                   np.ascontiguousarray(fin).ravel(), float(factor), out.reshape(-1))
    return out
