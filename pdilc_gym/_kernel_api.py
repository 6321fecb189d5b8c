"""The named interface of the compiled trial kernels (:mod:`pdilc_gym._kernels`).

:class:`pdilc_gym.ilc.ILCBatch` passes a law, a Q-filter, a contour, the closed loops and the
learning state as the named tuples below, and gets the trial's arrays written into
:class:`TrialBuffers` at the rows of the members it names. Each function unpacks them by field name
into one compiled call (numba takes arrays and scalars; no column numbers leak out of here).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pdilc_gym._kernels import _metrics, _step_linear, _trial, _update

__all__ = ["KernelLaw", "KernelQ", "KernelGeometry", "ClosedLoop", "LearningState", "TrialBuffers", "update",
           "trial", "metrics", "step_linear"]


class KernelLaw(NamedTuple):
    """A law as the update kernel sees it."""

    code: int  #: a law's ``kernel_code`` (``pdilc_gym._kernels.LAW_*``)
    dx_floor_mm: float  #: floor of the master increment (position-domain law) [mm]
    position_domain: bool  #: the y learning error is taken against the measured master position


class KernelQ(NamedTuple):
    """A Q-filter operator (:meth:`pdilc_gym.qfilters.QOperator.kernel_args`)."""

    mode: int  #: 0 identity, 1 causal lfilter(b, a), 2 zero-phase (forward-backward + low rank), 3 the same on sos
    b: np.ndarray  #: numerator, padded to len(a), a[0] = 1
    a: np.ndarray  #: denominator
    ut: np.ndarray  #: low-rank edge correction U^T (r, N)
    v: np.ndarray  #: low-rank edge correction V (r, N)
    sos: np.ndarray = np.zeros((0, 6))  #: second-order sections (S, 6) of mode 3 (``scipy.signal.sosfilt``)


class KernelGeometry(NamedTuple):
    """A contour as the kernels see it (:meth:`pdilc_gym.contours.Contour.kernel_geometry`)."""

    types: np.ndarray  #: segment type codes (S,) int64: LINE, ARC, PARA, MONO
    params: np.ndarray  #: per-segment parameters (S, N_PARAMS)
    seg_start: np.ndarray  #: first sample of each segment (S,) int64
    seg_stop: np.ndarray  #: one past the last sample (S,) int64
    sin_t: np.ndarray  #: sin of the reference tangent (N,)
    cos_t: np.ndarray  #: cos of the reference tangent (N,)
    kappa: np.ndarray  #: reference curvature (N,) [1/mm]
    ref: np.ndarray  #: reference [x_mm, y_mm] (2, N)
    aux: np.ndarray = np.zeros(0)  #: variable-length segment data (MONO: vertices, breaks, coefficients)
    aux_start: np.ndarray = np.zeros(0, dtype=np.int64)  #: first entry of each segment's block in aux (S,)


class ClosedLoop(NamedTuple):
    """The linear trial per member: ``pos = ref_response + lfilter(ff_b, cl_a, u) + start``."""

    ff_b: np.ndarray  #: (B, 2, m) feedforward-to-position numerator, normalised, zero-padded
    cl_a: np.ndarray  #: (B, 2, m) closed-loop denominator, a[0] = 1
    ref_response_mm: np.ndarray  #: (B, 2, N) response to the reference alone (deviation coordinates)
    start_mm: np.ndarray  #: (B, 2) start point


class LearningState(NamedTuple):
    """What the update learns from (the last trial) and with what."""

    gains: np.ndarray  #: (B, n_gains) float64
    lead: np.ndarray  #: (B,) int64 [samples]
    feedforward_v: np.ndarray  #: (B, 2, N) last feedforward [V]
    measured_mm: np.ndarray  #: (B, 2, N) last measured positions
    learning_error_mm: np.ndarray  #: (B, 2, N) last learning errors
    ts_s: float  #: sample time [s]


class TrialBuffers(NamedTuple):
    """Output arrays of a trial, written at the given members' rows."""

    position_mm: np.ndarray  #: (B, 2, N)
    measured_mm: np.ndarray  #: (B, 2, N) (the same array as position_mm on the linear path)
    contour_error_mm: np.ndarray  #: (B, N)
    learning_error_mm: np.ndarray  #: (B, 2, N)
    axis_error_mm: np.ndarray  #: (B, 2, N)


def update(members: np.ndarray, law: KernelLaw, state: LearningState, geo: KernelGeometry, q: KernelQ,
           max_feedforward_v: float, new_u: np.ndarray, finite: np.ndarray) -> None:
    """Learning increment + Q-filter + finite check for ``members``; writes ``new_u[i]`` and ``finite[i]``.

    Equivalent to the law's ``increment``, :meth:`pdilc_gym.qfilters.QOperator.apply` and the finite
    check of :meth:`pdilc_gym.ilc.ILCBatch.step` (a member whose feedforward is non-finite or reaches
    ``max_feedforward_v`` keeps ``state.feedforward_v[i]``).
    """
    _update(members, law.code, state.gains, state.lead, state.ts_s, law.dx_floor_mm, state.feedforward_v,
            state.measured_mm, state.learning_error_mm, geo.sin_t, geo.cos_t, geo.kappa, q.mode, q.b, q.a, q.ut, q.v,
            q.sos, max_feedforward_v, new_u, finite)


def trial(members: np.ndarray, loop: ClosedLoop, u: np.ndarray, position_mm: np.ndarray) -> None:
    """Linear trial of ``members``: ``position_mm[i] = ref_response[i] + lfilter(ff_b[i], cl_a[i], u[i]) + start[i]``.
    """
    _trial(members, u, loop.ref_response_mm, loop.start_mm, loop.ff_b, loop.cl_a, position_mm)


def metrics(members: np.ndarray, law: KernelLaw, geo: KernelGeometry, out: TrialBuffers) -> None:
    """Contour, learning and axis errors of ``members`` (all on the contour ``geo``) from ``out``'s positions."""
    _metrics(members, law.position_domain, geo.types, geo.params, geo.aux, geo.aux_start, geo.seg_start, geo.seg_stop, geo.ref,
             out.position_mm, out.measured_mm, out.contour_error_mm, out.learning_error_mm, out.axis_error_mm)


def step_linear(members: np.ndarray, law: KernelLaw, state: LearningState, geo: KernelGeometry, q: KernelQ,
                max_feedforward_v: float, loop: ClosedLoop, new_u: np.ndarray, finite: np.ndarray,
                out: TrialBuffers) -> None:
    """:func:`update`, :func:`trial` and :func:`metrics` fused: one compiled pass per member (linear stage)."""
    _step_linear(members, law.code, state.gains, state.lead, state.ts_s, law.dx_floor_mm, state.feedforward_v,
                 state.measured_mm, state.learning_error_mm, geo.sin_t, geo.cos_t, geo.kappa, q.mode, q.b, q.a, q.ut,
                 q.v, q.sos, max_feedforward_v, new_u, finite, loop.ref_response_mm, loop.start_mm, loop.ff_b, loop.cl_a,
                 law.position_domain, geo.types, geo.params, geo.aux, geo.aux_start, geo.seg_start, geo.seg_stop, geo.ref,
                 out.position_mm, out.contour_error_mm, out.learning_error_mm, out.axis_error_mm)
