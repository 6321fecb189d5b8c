"""The one divergence rule of the project (the env, :func:`pdilc_gym.run_ilc`, the tuner, the scorer).

A run has *diverged* at a trial when either

* its learned feedforward is not finite or exceeds :data:`MAX_FEEDFORWARD_V` anywhere (numerical
  blow-up; the core reports this as ``finite = False``), or
* its contour RMS is not finite or exceeds ``factor`` times the RMS of trial 0 (the PID-only pass),
  ``factor`` defaulting to :data:`DIVERGENCE_FACTOR`.

``factor=None`` applies only the first clause (used where a report follows a run until it blows up
numerically). This module is a leaf: it imports nothing of the package.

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

import numpy as np

__all__ = ["DIVERGENCE_FACTOR", "MAX_FEEDFORWARD_V", "is_diverged"]

#: Contour RMS above this multiple of trial 0's counts as divergence [-].
DIVERGENCE_FACTOR = 10.0

#: Feedforward magnitude [V] above which a member is numerically diverged (the paper's stage runs on
#: a few volts; 1e6 V is far beyond anything physical but finite).
MAX_FEEDFORWARD_V = 1e6


def is_diverged(rms_um, rms0_um, finite=True, factor: float | None = DIVERGENCE_FACTOR):
    """Apply the divergence rule elementwise.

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
    rms = np.asarray(rms_um, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        return ~finite | ~(rms <= factor * np.asarray(rms0_um, dtype=float))
