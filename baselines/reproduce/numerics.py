"""Numerical building blocks of the reproduction report: top singular values, Table 2 rows,
closed-loop responses, the norm-optimal reference run and the trial-end statistics."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.signal
from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, svds

from pdilc_gym.baselines.reproduce._common import LEAD
from pdilc_gym.ilc import ILCBatch, LearningCurve
from pdilc_gym.laws import paper_gains
from pdilc_gym.lifted import LiftedModel
from pdilc_gym.normopt import DEFAULT_NORM_OPTIMAL_WEIGHT, NormOptimalLaw
from pdilc_gym.qfilters import QFilter
from pdilc_gym.stage import Stage

__all__ = ["SigmaRow", "TailStats", "ff_response", "first_markov", "operator_of", "plant_bandwidth_hz",
           "run_norm_optimal", "sigma_row", "tail_stats", "top_sv"]


def top_sv(op: LinearOperator) -> tuple[float, str]:
    """Largest singular value of a LinearOperator and the method that produced it.

    PROPACK (Lanczos bidiagonalisation, scipy ``svds(solver="propack")``) first: it copes with
    the clustered top singular values of M without a low-pass Q, where ARPACK on M^T M does not
    converge (CCILC, Q none) or needs minutes (eq. 17 as printed). ARPACK and then a dense SVD
    are the fallbacks.
    """
    m, n = op.shape
    kmax = int(min(m, n, 2500))
    try:
        s = svds(op, k=1, solver="propack", return_singular_vectors=False, maxiter=kmax, random_state=0, tol=1e-10)
        return float(np.max(s)), "PROPACK"
    except Exception:  # noqa: BLE001 - fall back to the next method
        pass
    try:
        s = svds(op, k=1, which="LM", return_singular_vectors=False, tol=1e-10, maxiter=20000,
                 v0=np.ones(n) / math.sqrt(n))
        return float(np.max(s)), "ARPACK"
    except ArpackNoConvergence:
        pass
    dense = np.column_stack([op.matvec(e) for e in np.eye(n)])
    return float(np.linalg.svd(dense, compute_uv=False)[0]), "dense"


def operator_of(qop) -> LinearOperator:
    """A Q operator of the core as a scipy LinearOperator."""
    n = qop.n
    return LinearOperator((n, n), matvec=lambda v: qop.apply(np.ravel(v)),
                          rmatvec=lambda v: qop.apply_transpose(np.ravel(v)), dtype=float)


@dataclass
class SigmaRow:
    """One row of Table 2: sigma_max of the lifted M's parts and its spectral radius."""

    contour: str
    law: str
    q: QFilter
    x: float
    y: float
    stacked: float
    coupled: float
    rho: float
    rho_method: str
    methods: str
    seconds: float

    @property
    def block(self) -> float:
        return max(self.x, self.y)


def sigma_row(stage: Stage, contour, law: str, q: QFilter, with_rho: bool = True) -> SigmaRow:
    """Table 2 row for the paper's gains of ``law`` on ``contour`` with Q-filter ``q`` (lead 1)."""
    t0 = time.perf_counter()
    model = LiftedModel(stage, contour, law, paper_gains(contour.name, law), q, LEAD)
    vals, methods = [], []
    for op in (model.axis_operator(0), model.axis_operator(1), model.stacked_operator(), model.coupled_operator()):
        v, how = top_sv(op)
        vals.append(v)
        methods.append(how)
    rho, rho_method = float("nan"), "skipped"
    if with_rho:
        rho, rho_method = model.spectral_radius_and_method()
    return SigmaRow(contour.name, law, q, *vals, rho, rho_method, "/".join(sorted(set(methods))),
                    time.perf_counter() - t0)


def first_markov(stage: Stage) -> tuple[float, float]:
    """h1, the first Markov parameter (feedforward -> position) of each closed loop [mm/V]."""
    return tuple(float(ax.markov_ff(3)[1]) for ax in stage.axes)  # type: ignore[return-value]


def ff_response(stage: Stage, axis: int, freq_hz) -> np.ndarray:
    """Frequency response G(e^{jwTs}) of one closed loop from feedforward [V] to position [mm]."""
    model = stage.axes[axis]
    z = np.exp(2j * np.pi * np.asarray(freq_hz, dtype=float) * stage.ts_s)
    return np.polyval(model.ff_b[::-1], 1 / z) / np.polyval(model.cl_a[::-1], 1 / z)


def plant_bandwidth_hz(num, den) -> float:
    """-3 dB bandwidth [Hz] of a continuous transfer function (first crossing below DC/sqrt 2)."""
    w = np.logspace(-3, 2, 20001) * 2 * np.pi
    _, h = scipy.signal.freqs(num, den, worN=w)
    mag = np.abs(h)
    below = np.flatnonzero(mag < mag[0] / math.sqrt(2))
    return float(w[below[0]] / (2 * np.pi)) if below.size else float("nan")


def run_norm_optimal(stage: Stage, contour, trials: int) -> LearningCurve:
    """Norm-optimal ILC (model-based reference, outside the action space) as a LearningCurve."""
    law = NormOptimalLaw(stage, contour.n_samples, DEFAULT_NORM_OPTIMAL_WEIGHT)
    batch = ILCBatch(stage, law, contour, 1, QFilter("none"))
    first = batch.reset()
    rms, axis, peak = [first.contour_rms_um[0]], [first.axis_rms_um[0]], [first.max_contour_error_um[0]]
    m = first
    for _ in range(trials):
        m = batch.step(np.zeros((1, 0)))
        rms.append(m.contour_rms_um[0])
        axis.append(m.axis_rms_um[0])
        peak.append(m.max_contour_error_um[0])
    return LearningCurve(contour, "norm-optimal", {}, QFilter("none"), LEAD, np.array(rms), np.array(axis),
                         np.array(peak), False, m, first)


@dataclass(frozen=True)
class TailStats:
    """Contour error of one trial with the share that falls in its last ``k_tail`` samples."""

    rms_um: float
    peak_um: float
    peak_t_s: float
    last_um: float
    rms_without_tail_um: float
    tail_share: float


def tail_stats(metrics, t_s: np.ndarray, k_tail: int) -> TailStats:
    """Trial-end statistics of member 0 of a TrialMetrics (section 6)."""
    ce = 1e3 * metrics.contour_error_mm[0]
    share = float((ce[-k_tail:] ** 2).sum() / max((ce ** 2).sum(), 1e-300))
    k = int(np.argmax(ce))
    return TailStats(float(metrics.contour_rms_um[0]), float(ce.max()), float(t_s[k]), float(ce[-1]),
                     float(np.sqrt(np.mean(ce[:-k_tail] ** 2))), share)
