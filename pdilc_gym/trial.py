"""What one trial produced (:class:`TrialMetrics`), the checks of trial 0, and a run's learning curve (:class:`LearningCurve`).

Trial 0 is the PID-only pass every ILC run starts from; its contour RMS is the yardstick of the
divergence rule (:mod:`pdilc_gym.divergence`) and of the rewards. :func:`check_trial0` refuses
the two ways it can be meaningless (issue 11): a stage that cannot move (a stage resting on the
start point is on the curve, so its contour error is tiny while the axis errors are the whole
reference), and a contour along one axis (the PID's lag along the line is no contour error, so
the RMS is zero to rounding and every later trial reads as divergence).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from pdilc_gym._checks import is_real

if TYPE_CHECKING:  # annotations only
    from pdilc_gym.contours import Contour
    from pdilc_gym.qfilters import QFilter

__all__ = ["TrialMetrics", "LearningCurve", "check_trial0", "reference_extent_mm", "trial_stats", "STATS_FIELDS",
           "MIN_TRIAL0_CONTOUR_RMS_UM", "MIN_TRAVEL_FRACTION"]

#: The columns of :attr:`TrialMetrics.stats`, the sums a trial's scalar metrics come from.
STATS_FIELDS = ("contour_error_ss_mm2", "max_contour_error_mm", "axis_error_ss_x_mm2", "axis_error_ss_y_mm2")

#: Trial 0 (PID only) with a contour RMS below this [µm] is refused: every later trial would read as
#: divergence against it (a contour along one axis, or a reference the PID alone tracks exactly).
MIN_TRIAL0_CONTOUR_RMS_UM = 1e-3

#: Trial 0 in which the stage travels less than this fraction of the reference's extent is refused:
#: the stage cannot move (e.g. a tiny ``saturation_v``), so its contour error (a stage resting on the
#: start point is on the curve) says nothing while the axis errors are the whole reference.
MIN_TRAVEL_FRACTION = 0.01


@dataclass
class TrialMetrics:
    """What one batched trial produced (all arrays have the batch as leading axis).

    Attributes
    ----------
    trial : int
        Trial index (0 = the PID-only pass; the batch's count of steps since the last full reset).
    position_mm : ndarray (B, 2, N)
        True positions [mm].
    measured_mm : ndarray (B, 2, N)
        Encoder readings [mm].
    contour_error_mm : ndarray (B, N)
        Exact shortest distance of the true position to the reference curve (D4) [mm].
    axis_error_mm : ndarray (B, 2, N)
        Reference minus true position per axis [mm].
    learning_error_mm : ndarray (B, 2, N)
        The errors the law learns from (measured; position-domain for PDILC's y) [mm].
    feedforward_v : ndarray (B, 2, N)
        Feedforward used in this trial [V] (from :class:`pdilc_gym.ilc.ILCBatch`: a read-only view of
        the batch's own feedforward, which no later step changes; copy it to modify it).
    finite : ndarray (B,) bool
        False where the update produced non-finite or absurd (>= :data:`pdilc_gym.divergence.MAX_FEEDFORWARD_V`)
        feedforward; such a member was simulated with its last finite feedforward and must be
        treated as diverged.
    stats : ndarray (B, 4) or None
        The trial's sums (:data:`STATS_FIELDS`: sum of the squared contour error [mm²], its peak
        [mm], the sums of the squared axis errors [mm²]), accumulated by the core while it writes
        the error arrays (the compiled kernels) or by :func:`trial_stats` (the numpy backend); the
        scalar metrics below read them. None: the metrics are computed from the arrays.
    """

    trial: int
    position_mm: np.ndarray
    measured_mm: np.ndarray
    contour_error_mm: np.ndarray
    axis_error_mm: np.ndarray
    learning_error_mm: np.ndarray
    feedforward_v: np.ndarray
    finite: np.ndarray
    stats: np.ndarray | None = None

    def _stats(self) -> np.ndarray:
        if self.stats is None:
            return trial_stats(self.contour_error_mm, self.axis_error_mm)
        return self.stats

    @property
    def contour_rms_um(self) -> np.ndarray:
        """RMS contour error over the trial [µm], shape (B,)."""
        return self.scalar_metrics()[0]

    @property
    def axis_rms_um(self) -> np.ndarray:
        """RMS axis error [µm], shape (B, 2)."""
        return self.scalar_metrics()[1]

    @property
    def max_contour_error_um(self) -> np.ndarray:
        """Peak contour error [µm], shape (B,)."""
        return self.scalar_metrics()[2]

    def scalar_metrics(self, rows=slice(None)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(:attr:`contour_rms_um`, :attr:`axis_rms_um`, :attr:`max_contour_error_um`) of the members
        ``rows`` (an index or a slice), fresh arrays, from one read of the sums (the one place of the
        three formulas)."""
        st = self._stats()[rows]
        return (1e3 * np.sqrt(st[:, 0] / self.contour_error_mm.shape[-1]),
                1e3 * np.sqrt(st[:, 2:4] / self.axis_error_mm.shape[-1]), 1e3 * st[:, 1])


def trial_stats(contour_error_mm: np.ndarray, axis_error_mm: np.ndarray) -> np.ndarray:
    """The sums of :data:`STATS_FIELDS` from the error arrays (B, N) and (B, 2, N): shape (B, 4).

    The reference of the compiled kernels' running sums (the same numbers to rounding).

    >>> ce = np.array([[3e-3, 4e-3]]); ax = np.array([[[1e-3, 1e-3], [0.0, 2e-3]]])
    >>> trial_stats(ce, ax).round(12).tolist()
    [[2.5e-05, 0.004, 2e-06, 4e-06]]
    """
    ce = np.asarray(contour_error_mm, dtype=float)
    ax = np.asarray(axis_error_mm, dtype=float)
    out = np.empty((ce.shape[0], len(STATS_FIELDS)))
    out[:, 0] = np.einsum("bn,bn->b", ce, ce)
    out[:, 1] = np.max(ce, axis=-1)
    out[:, 2:4] = np.einsum("ban,ban->ba", ax, ax)
    return out


def reference_extent_mm(reference_mm: np.ndarray) -> np.ndarray:
    """The diagonal of each reference's bounding box, (B,) [mm] (for :func:`check_trial0`)."""
    return np.linalg.norm(np.ptp(reference_mm, axis=-1), axis=-1)


def check_trial0(m: TrialMetrics, members: np.ndarray | None, extent_mm: np.ndarray, contours, saturation_v) -> None:
    """Refuse a degenerate trial 0 (PID only) of ``members``: a stage that cannot move, or no contour error.

    Parameters
    ----------
    m : TrialMetrics
        Trial 0 of the batch.
    members : ndarray of int or None
        The members to check (those just reset; None: all).
    extent_mm : ndarray (B,)
        The references' extents (:func:`reference_extent_mm`).
    contours : sequence of B Contour
        For the message.
    saturation_v : float or None
        The stage's actuator limit, for the message.

    Raises
    ------
    ValueError
        If the stage travelled less than :data:`MIN_TRAVEL_FRACTION` of the reference's extent, or
        the contour RMS is below :data:`MIN_TRIAL0_CONTOUR_RMS_UM`, naming the cause and the fix.
    """
    rows = np.arange(extent_mm.size) if members is None else members
    pos = m.position_mm if members is None else m.position_mm[members]
    span = pos.max(axis=-1) - pos.min(axis=-1)
    travel = np.sqrt(span[:, 0] ** 2 + span[:, 1] ** 2)
    extent = extent_mm[rows]
    stuck = travel < MIN_TRAVEL_FRACTION * extent
    if np.any(stuck):
        k = int(np.flatnonzero(stuck)[0])
        i = int(rows[k])
        c = contours[i]
        fix = ("raise saturation_v, slow the reference down" if saturation_v is not None
               else "the actuator is unlimited (saturation_v=None): slow the reference down")
        raise ValueError(
            f"trial 0 of member {i}: the stage moved {travel[k]:.3g} mm of the reference's {extent[k]:.3g} mm "
            f"(axis RMS errors {m.axis_rms_um[i, 0]:.4g} and {m.axis_rms_um[i, 1]:.4g} µm, contour RMS only "
            f"{m.contour_rms_um[i]:.3g} µm: a stage resting on the start point is on the curve). The stage "
            f"cannot follow the reference {c.name!r} ({extent[k]:.3g} mm in {c.motion_duration_s:.3g} s, "
            f"{c.n_samples} samples; saturation_v={saturation_v!r}): {fix} (more samples or a longer "
            "duration_s) or check the plants and PID gains.")
    rms0 = m.contour_rms_um if members is None else m.contour_rms_um[members]
    flat = ~(rms0 >= MIN_TRIAL0_CONTOUR_RMS_UM)
    if np.any(flat):
        i = int(rows[np.flatnonzero(flat)[0]])
        c = contours[i]
        raise ValueError(
            f"trial 0 of member {i} on contour {c.name!r}: the contour RMS is {m.contour_rms_um[i]:.3g} µm "
            f"(below {MIN_TRIAL0_CONTOUR_RMS_UM} µm) while the axis RMS errors are {m.axis_rms_um[i, 0]:.4g} "
            f"and {m.axis_rms_um[i, 1]:.4g} µm: the contour runs along one axis (or the PID alone tracks it "
            "exactly), so every later trial would read as divergence against trial 0. Use a contour that "
            "moves both axes (e.g. a line at an angle other than 0 or 90 degrees).")


@dataclass
class LearningCurve:
    """Result of :func:`pdilc_gym.ilc.run_ilc`: one run's per-trial metrics (trial 0 = PID only first)."""

    contour: Contour
    law: str
    gains: dict[str, float]
    q_filter: QFilter
    lead: int
    contour_rms_um: np.ndarray
    axis_rms_um: np.ndarray
    max_contour_error_um: np.ndarray
    diverged: bool
    last: TrialMetrics = field(repr=False)
    first: TrialMetrics = field(repr=False)

    def reduction_pct(self) -> float:
        """Contour RMS reduction of the last trial from trial 0 [%]."""
        return float(100.0 * (1.0 - self.contour_rms_um[-1] / self.contour_rms_um[0]))

    def trials_to_reduction(self, pct: float) -> int | None:
        """First trial whose contour RMS is at least ``pct`` % below trial 0's (None if never); ``pct`` is a
        number from 0 to 100."""
        if not (is_real(pct) and 0 <= pct <= 100):
            raise ValueError(f"pct must be a number from 0 to 100 (a reduction in %), got {pct!r}")
        hit = np.flatnonzero(self.contour_rms_um <= self.contour_rms_um[0] * (1 - pct / 100.0))
        return int(hit[0]) if hit.size else None
