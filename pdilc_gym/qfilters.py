"""Q-filters of the ILC update (PAPER-NOTES D7), as exact linear operators on a trial.

Every filter is a linear map of a length-N trial signal. :class:`QOperator` applies it (batched
along the last axis), applies its transpose, and gives its dense N x N matrix; the simulation and
the lifted analysis use the same object, so the sigma_max of the analysis is the sigma_max of the
operator the learning law really applies.

Kinds
-----
``"none"``
    Identity.
``"paper-eq17"``
    Eq. 17 as printed, discretised by ZOH at ``ts_s`` and applied causally (zero initial
    conditions). Its numerator has no constant term, so Q(0) = 0: a high-pass filter.
``"paper-eq17-dc"``
    Eq. 17 with the constant 2.543e8 added to the numerator, so Q(0) = 1 (unity DC gain).
``"butter"``
    Zero-phase Butterworth low-pass of ``order`` and ``cutoff_hz``: forward-backward filtering
    with Gustafsson's initial conditions, exactly ``scipy.signal.filtfilt(b, a, x,
    method="gust")``. The operator is written as the zero-initial-condition forward-backward
    pass (two ``lfilter`` calls, a symmetric matrix) plus Gustafsson's exact rank-2*order edge
    correction, computed once per (filter, N) from the filter's zero-input responses; it equals
    scipy's gust result to rounding.

>>> import numpy as np
>>> q = QFilter("butter", cutoff_hz=0.5).operator(2800, 0.005)
>>> x = np.random.default_rng(0).normal(size=2800)
>>> import scipy.signal
>>> b, a = q.filter_ba
>>> bool(np.allclose(q.apply(x), scipy.signal.filtfilt(b, a, x, method="gust"), atol=1e-10))
True
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.signal

from pdilc_gym import paper

__all__ = ["Q_FILTER_KINDS", "DEFAULT_Q_CUTOFF_HZ", "QFilter", "QOperator", "PAPER_EQ17"]

#: Valid values of ``QFilter.kind``.
Q_FILTER_KINDS = ("none", "paper-eq17", "paper-eq17-dc", "butter")

#: Default Butterworth cutoff [Hz] (PAPER-NOTES D7). Without Q the learning condition
#: |1 - L(z) G(z)| < 1 fails from 0.45 Hz (y) and 0.70 Hz (x) upwards with the paper's gains; at
#: 0.5 Hz the zero-phase Butterworth keeps |Q (1 - L G)| <= 1 at every frequency for the paper's
#: gains and for kp up to 3.2, the per-axis sigma_max(M) of all four Table 1 settings is below 1,
#: and the cutoff is high enough for the corners of the sector (0.3 Hz leaves ~200 µm RMS that no
#: gain can learn away). See docs/REPRODUCTION.md, "Q-filter".
DEFAULT_Q_CUTOFF_HZ = 0.5

#: Eq. 17 as printed: numerator and denominator in descending powers of s.
PAPER_EQ17 = paper.EQ17_Q_FILTER


@dataclass(frozen=True)
class QFilter:
    """Specification of a Q-filter.

    Parameters
    ----------
    kind : str
        One of :data:`Q_FILTER_KINDS`.
    cutoff_hz : float
        Butterworth cutoff [Hz] (``kind="butter"`` only); must be below the Nyquist rate.
    order : int
        Butterworth order (``kind="butter"`` only), 1 to 8.
    """

    kind: str = "butter"
    cutoff_hz: float = DEFAULT_Q_CUTOFF_HZ
    order: int = 3

    def __post_init__(self) -> None:
        if self.kind not in Q_FILTER_KINDS:
            raise ValueError(f"unknown q_filter {self.kind!r}; valid: {', '.join(Q_FILTER_KINDS)}")
        if self.kind == "butter":
            if not (isinstance(self.order, (int, np.integer)) and 1 <= self.order <= 8):
                raise ValueError(f"q_order must be an integer from 1 to 8, got {self.order!r}")
            if not (np.isfinite(self.cutoff_hz) and self.cutoff_hz > 0):
                raise ValueError(f"q_cutoff_hz must be a positive frequency in Hz, got {self.cutoff_hz!r}")

    def validate(self, ts_s: float) -> None:
        """Raise ``ValueError`` if the cutoff is not below the Nyquist rate of ``ts_s``."""
        nyquist = 0.5 / ts_s
        if self.kind == "butter" and not self.cutoff_hz < nyquist:
            raise ValueError(f"q_cutoff_hz={self.cutoff_hz} Hz must be below the Nyquist rate {nyquist} Hz")

    def operator(self, n: int, ts_s: float) -> "QOperator":
        """The exact linear operator on length-``n`` trials sampled at ``ts_s`` (cached)."""
        self.validate(ts_s)
        cutoff = float(self.cutoff_hz) if self.kind == "butter" else 0.0
        order = int(self.order) if self.kind == "butter" else 0
        return _operator(self.kind, cutoff, order, int(n), float(ts_s))

    def label(self) -> str:
        """Short human-readable name, e.g. ``butter(3, 0.3 Hz, gust)``."""
        if self.kind == "butter":
            return f"butter({self.order}, {self.cutoff_hz:g} Hz, zero-phase, gust)"
        return self.kind


class QOperator:
    """A Q-filter as a linear operator on length-N signals (apply along the last axis)."""

    def __init__(self, kind: str, n: int, ts_s: float, b: np.ndarray | None, a: np.ndarray | None,
                 zero_phase: bool, low_rank: tuple[np.ndarray, np.ndarray] | None) -> None:
        self.kind = kind
        self.n = n
        self.ts_s = ts_s
        self._b = b
        self._a = a
        self.zero_phase = zero_phase
        self._low_rank = low_rank  # (U (N, r), V (r, N)): correction U @ V

    @property
    def filter_ba(self) -> tuple[np.ndarray, np.ndarray]:
        """Discrete filter coefficients (b, a) in powers of z^-1."""
        if self._b is None:
            return np.ones(1), np.ones(1)
        return self._b, self._a

    def _check(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape[-1] != self.n:
            raise ValueError(f"Q operator is for N={self.n} samples, got a signal of {x.shape[-1]}")
        return x

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Q x along the last axis (any leading shape)."""
        x = self._check(x)
        if self._b is None:
            return x.copy()
        b, a = self._b, self._a
        y = scipy.signal.lfilter(b, a, x, axis=-1)
        if self.zero_phase:
            y = scipy.signal.lfilter(b, a, y[..., ::-1], axis=-1)[..., ::-1]
            if self._low_rank is not None:
                u_mat, v_mat = self._low_rank
                y = y + (x @ v_mat.T) @ u_mat.T
        return np.ascontiguousarray(y)

    def kernel_args(self) -> tuple:
        """Arguments for the compiled update kernel (:func:`pdilc_gym._kernels.update`), cached.

        Returns
        -------
        tuple
            ``(mode, b, a, ut, v)``: mode 0 = identity, 1 = causal ``lfilter(b, a)``, 2 = zero-phase
            (forward-backward plus the low-rank correction ``ut.T @ (v @ x)``); ``b`` and ``a`` are
            padded to one length and normalised to ``a[0] = 1``.
        """
        cached = getattr(self, "_kernel_args", None)
        if cached is not None:
            return cached
        empty = np.zeros((0, self.n))
        if self._b is None:
            cached = (0, np.ones(1), np.ones(1), empty, empty)
        else:
            m = max(self._b.size, self._a.size)
            b = np.pad(np.asarray(self._b, dtype=float), (0, m - self._b.size)) / self._a[0]
            a = np.pad(np.asarray(self._a, dtype=float), (0, m - self._a.size)) / self._a[0]
            if not self.zero_phase:
                cached = (1, b, a, empty, empty)
            elif self._low_rank is None:
                cached = (2, b, a, empty, empty)
            else:
                cached = (2, b, a, np.ascontiguousarray(self._low_rank[0].T, dtype=float),
                          np.ascontiguousarray(self._low_rank[1], dtype=float))
        self._kernel_args = cached
        return cached

    def apply_transpose(self, x: np.ndarray) -> np.ndarray:
        """Q^T x along the last axis."""
        x = self._check(x)
        if self._b is None:
            return x.copy()
        b, a = self._b, self._a
        if self.zero_phase:
            # the zero-initial-condition forward-backward pass is a symmetric matrix
            y = scipy.signal.lfilter(b, a, x, axis=-1)
            y = scipy.signal.lfilter(b, a, y[..., ::-1], axis=-1)[..., ::-1]
            if self._low_rank is not None:
                u_mat, v_mat = self._low_rank
                y = y + (x @ u_mat) @ v_mat
            return np.ascontiguousarray(y)
        # causal filter: lower-triangular Toeplitz T, and T^T = J T J (J the flip)
        return np.ascontiguousarray(scipy.signal.lfilter(b, a, x[..., ::-1], axis=-1)[..., ::-1])

    def dense(self) -> np.ndarray:
        """The N x N matrix of the operator (column i is Q e_i)."""
        return self.apply(np.eye(self.n)).T

    def dc_gain(self) -> float:
        b, a = self.filter_ba
        g = b.sum() / a.sum()
        return float(g * g) if self.zero_phase else float(g)


@functools.lru_cache(maxsize=128)
def _operator(kind: str, cutoff_hz: float, order: int, n: int, ts_s: float) -> QOperator:
    if kind == "none":
        return QOperator(kind, n, ts_s, None, None, False, None)
    if kind in ("paper-eq17", "paper-eq17-dc"):
        num, den = (np.array(c, dtype=float) for c in PAPER_EQ17)
        if kind == "paper-eq17-dc":
            num = num.copy()
            num[-1] += den[-1]  # adds the constant 2.543e8: Q(0) = 1
        bd, ad, _ = scipy.signal.cont2discrete((num, den), ts_s, method="zoh")
        b = np.atleast_1d(np.squeeze(bd))
        a = np.atleast_1d(np.squeeze(ad))
        return QOperator(kind, n, ts_s, b / a[0], a / a[0], False, None)
    b, a = scipy.signal.butter(order, cutoff_hz, btype="low", fs=1.0 / ts_s)
    u_mat, v_mat = _gust_low_rank(b, a, n)
    op = QOperator(kind, n, ts_s, b, a, True, (u_mat, v_mat))
    # self-check against scipy on a few signals (cheap; guards against a scipy change of method)
    x = np.random.default_rng(0).normal(size=(4, n))
    err = np.abs(op.apply(x) - scipy.signal.filtfilt(b, a, x, axis=-1, method="gust")).max()
    if not err <= 1e-8 * max(1.0, float(np.abs(x).max())):
        raise RuntimeError(f"Gustafsson correction does not reproduce scipy's filtfilt (error {err:.2e}); please report")
    return op


def _gust_low_rank(b: np.ndarray, a: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Exact rank-2m factors (U, V) of Gustafsson's edge correction, ``Q_gust = Q_0 + U V``.

    With F the causal filter (lower-triangular Toeplitz, ``J F J = F^T``), scipy's
    ``filtfilt(method="gust")`` computes ``y = F^T F x + W M^+ (F F^T - F^T F) x`` (Gustafsson
    1996): the initial states of both passes solve a least-squares problem with the matrix
    M = [S^R - O, O^R - S] built from the filter's zero-input responses O and their filtered,
    reversed copies S, and act on the output through W = [S^R, O^R]. So U = W and
    ``V = M^+ C = R^{-1} (C Qm)^T`` with M = Qm R and C = F F^T - F^T F symmetric: 2m filter passes
    instead of filtering the N x N identity.
    """
    order = max(len(b), len(a)) - 1
    obs = np.zeros((n, order))
    zi = np.zeros(order)
    zi[0] = 1.0
    obs[:, 0] = scipy.signal.lfilter(b, a, np.zeros(n), zi=zi)[0]
    for k in range(1, order):
        obs[k:, k] = obs[:-k, 0]
    s = scipy.signal.lfilter(b, a, obs[::-1], axis=0)
    m_mat = np.hstack((s[::-1] - obs, obs[::-1] - s))
    w_mat = np.hstack((s[::-1], obs[::-1]))
    q, r = np.linalg.qr(m_mat)

    def fwd(x):
        return scipy.signal.lfilter(b, a, x, axis=0)

    def bwd(x):
        return scipy.signal.lfilter(b, a, x[::-1], axis=0)[::-1]

    cq = fwd(bwd(q)) - bwd(fwd(q))
    v = scipy.linalg.solve_triangular(r, cq.T)
    return np.ascontiguousarray(w_mat), np.ascontiguousarray(v)
