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
    Zero-phase Butterworth low-pass of ``order`` (1 to 8) and ``cutoff_hz``: forward-backward
    filtering with Gustafsson's initial conditions, ``scipy.signal.filtfilt(b, a, x,
    method="gust")`` computed soundly. The operator is the zero-initial-condition
    forward-backward pass (a symmetric matrix) plus Gustafsson's exact rank-2*order edge
    correction, computed once per (filter, N) in the filter's modal basis. The passes run on the
    transfer function ``(b, a)`` where that form reproduces the second-order sections to
    :data:`BA_FORM_RTOL` (then the result equals scipy's to rounding), and on second-order
    sections elsewhere (high order, low cutoff), where scipy's ``(b, a)`` result is itself wrong
    (see :class:`QOperator`). Every order 1 to 8 with a cutoff from 0.1 Hz to below the Nyquist
    rate is sound on the built-in contours (N = 2800, Ts = 5 ms); a setting whose edge correction
    is too ill-conditioned for its N (a very low cutoff on a short trial) is refused with
    ``ValueError`` when the operator is built (:meth:`QFilter.validate` with ``n_samples``).

>>> import numpy as np
>>> q = QFilter("butter", cutoff_hz=0.5).operator(2800, 0.005)
>>> x = np.random.default_rng(0).normal(size=2800)
>>> import scipy.signal
>>> b, a = q.filter_ba
>>> bool(np.allclose(q.apply(x), scipy.signal.filtfilt(b, a, x, method="gust"), atol=1e-10))
True
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.signal

from pdilc_gym import paper

__all__ = ["Q_FILTER_KINDS", "DEFAULT_Q_CUTOFF_HZ", "QFilter", "as_qfilter", "QOperator", "PAPER_EQ17", "BA_FORM_RTOL",
           "MAX_GUST_CONDITION", "Q_ORDERS", "DEFAULT_Q_ORDER"]

#: Valid values of ``QFilter.kind``.
Q_FILTER_KINDS = ("none", "paper-eq17", "paper-eq17-dc", "butter")

#: Default Butterworth cutoff [Hz] (PAPER-NOTES D7). Without Q the learning condition
#: |1 - L(z) G(z)| < 1 fails from 0.45 Hz (y) and 0.70 Hz (x) upwards with the paper's gains; at
#: 0.5 Hz the zero-phase Butterworth keeps |Q (1 - L G)| <= 1 at every frequency for the paper's
#: gains and for kp up to 3.2, the per-axis sigma_max(M) of all four Table 1 settings is below 1,
#: and the cutoff is high enough for the corners of the sector (0.3 Hz leaves ~200 µm RMS that no
#: gain can learn away). See docs/REPRODUCTION.md, "Q-filter".
DEFAULT_Q_CUTOFF_HZ = 0.5

#: Valid Butterworth orders.
Q_ORDERS = range(1, 9)

#: Default Butterworth order (D7).
DEFAULT_Q_ORDER = 3

#: The passes use the transfer function ``(b, a)`` where ``lfilter(b, a)`` reproduces the
#: second-order sections to this relative accuracy on a random probe, else the sections.
BA_FORM_RTOL = 1e-9

#: In the ``(b, a)`` form, the earlier edge-correction factors (scipy's state basis: the result
#: equals ``scipy.signal.filtfilt(b, a, method="gust")`` to rounding) are kept where they agree with
#: the modal ones to this relative accuracy; beyond it scipy's own result is wrong and the modal
#: factors are used. So the default filter's numbers (and stored golden values) are unchanged, and
#: every operator is within about 3e-9 of the exact result (5e-10 in the modal form).
LEGACY_RTOL = 3e-9

#: Largest condition number of Gustafsson's least-squares matrix M (modal basis) that is
#: accepted: the operator's error against an 80-digit reference grows about like
#: 1e-18 x cond(M) (4e-11 at cond 3.5e7: order 8, 0.1 Hz, N = 2800).
MAX_GUST_CONDITION = 1e9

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

    Raises
    ------
    ValueError
        An unknown kind, an order outside 1 to 8, a cutoff that is not a positive finite number
        (here); a cutoff at or above the Nyquist rate, or an (order, cutoff) that is unsound on
        the trial length (:meth:`validate`, :meth:`operator`).
    """

    kind: str = "butter"
    cutoff_hz: float = DEFAULT_Q_CUTOFF_HZ
    order: int = DEFAULT_Q_ORDER

    def __post_init__(self) -> None:
        if self.kind not in Q_FILTER_KINDS:
            raise ValueError(f"unknown q_filter {self.kind!r}; valid: {', '.join(Q_FILTER_KINDS)}")
        if self.kind != "butter":  # a cutoff or order of a Q that has none was accepted and had no effect
            set_ = [f"q_{f.name}" for f in dataclasses.fields(self) if f.name in ("cutoff_hz", "order")
                    and getattr(self, f.name) != f.default]
            if set_:
                raise ValueError(f"{' and '.join(set_)} {'set' if len(set_) > 1 else 'sets'} the Butterworth Q; "
                                 f"q_filter={self.kind!r} has no cutoff or order")
        if self.kind == "butter":
            if not (isinstance(self.order, (int, np.integer)) and not isinstance(self.order, bool)
                    and 1 <= self.order <= 8):
                raise ValueError(f"q_order must be an integer from 1 to 8, got {self.order!r}")
            if not (isinstance(self.cutoff_hz, (int, float, np.integer, np.floating))
                    and not isinstance(self.cutoff_hz, bool) and np.isfinite(self.cutoff_hz) and self.cutoff_hz > 0):
                raise ValueError(f"q_cutoff_hz must be a positive frequency in Hz, got {self.cutoff_hz!r}")

    def at(self, cutoff_hz: float | None) -> QFilter:
        """This filter at an action's cutoff ``cutoff_hz`` (a Butterworth's other cutoff); itself for None, for its
        own cutoff and for a kind without one.

        >>> QFilter("butter", 0.5).at(2.0), QFilter("none").at(2.0)
        (QFilter(kind='butter', cutoff_hz=2.0, order=3), QFilter(kind='none', cutoff_hz=0.5, order=3))
        """
        if cutoff_hz is None or self.kind != "butter" or cutoff_hz == self.cutoff_hz:
            return self
        return QFilter(self.kind, float(cutoff_hz), self.order)

    def validate(self, ts_s: float, n_samples: int | None = None) -> None:
        """Raise ``ValueError`` if the filter cannot be used at ``ts_s`` (and on ``n_samples``).

        The cutoff must be below the Nyquist rate. With ``n_samples`` the operator is built
        (and cached), which also refuses an (order, cutoff) whose Gustafsson edge correction is
        numerically unsound on trials of that length, naming the valid cutoffs.
        """
        nyquist = 0.5 / ts_s
        if self.kind == "butter" and not self.cutoff_hz < nyquist:
            raise ValueError(f"q_cutoff_hz={self.cutoff_hz} Hz must be below the Nyquist rate {nyquist} Hz "
                             f"(valid: 0 < q_cutoff_hz < {nyquist:g} Hz at ts_s={ts_s:g} s)")
        if n_samples is not None:
            self.operator(n_samples, ts_s)

    def operator(self, n: int, ts_s: float) -> QOperator:
        """The exact linear operator on length-``n`` trials sampled at ``ts_s`` (cached).

        Raises ``ValueError`` for a cutoff at or above the Nyquist rate, or an (order, cutoff)
        that is numerically unsound on ``n`` samples (the message names the valid cutoffs).
        """
        self.validate(ts_s)
        cutoff = float(self.cutoff_hz) if self.kind == "butter" else 0.0
        order = int(self.order) if self.kind == "butter" else 0
        return _operator(self.kind, cutoff, order, int(n), float(ts_s))

    def label(self) -> str:
        """Short human-readable name, e.g. ``butter(3, 0.3 Hz, gust)``."""
        if self.kind == "butter":
            return f"butter({self.order}, {self.cutoff_hz:g} Hz, zero-phase, gust)"
        return self.kind


def as_qfilter(q_filter: QFilter | None) -> QFilter:
    """``q_filter``, or the default ``QFilter()`` for None; anything else is a ``TypeError``.

    >>> as_qfilter("butter")
    Traceback (most recent call last):
    ...
    TypeError: q_filter must be a QFilter (e.g. QFilter('butter', cutoff_hz=2.0)) or None, got str 'butter'
    """
    if q_filter is None:
        return QFilter()
    if not isinstance(q_filter, QFilter):
        raise TypeError(f"q_filter must be a QFilter (e.g. QFilter('butter', cutoff_hz=2.0)) or None, "
                        f"got {type(q_filter).__name__} {q_filter!r}")
    return q_filter


class QOperator:
    """A Q-filter as a linear operator on length-N signals (apply along the last axis).

    Built by :meth:`QFilter.operator`. A zero-phase Butterworth runs its forward and backward
    passes in one of two numerical forms, chosen once per (order, cutoff, ``ts_s``):

    ``form == "ba"``
        the transfer function ``(b, a)`` of :attr:`filter_ba` (``scipy.signal.lfilter``), used
        where it reproduces the second-order-section filter to :data:`BA_FORM_RTOL`: low orders
        and cutoffs that are not far below the Nyquist rate (the default, order 3 at 0.5 Hz);
    ``form == "sos"``
        second-order sections (:attr:`sos`, ``scipy.signal.sosfilt``) everywhere else: a high
        order at a low cutoff puts the poles of ``(b, a)`` so close together that the polynomial
        coefficients no longer define the filter (at order 8 and 0.1 Hz, ``lfilter(b, a)`` is
        unstable).

    Gustafsson's edge correction is computed in the filter's modal basis (see
    :func:`_gust_low_rank`); in the ``"ba"`` form the earlier factors in scipy's state basis are
    kept where they agree with it to :data:`LEGACY_RTOL` (so the default filter's numbers are
    unchanged).
    """

    def __init__(self, kind: str, n: int, ts_s: float, b: np.ndarray | None, a: np.ndarray | None,
                 zero_phase: bool, low_rank: tuple[np.ndarray, np.ndarray] | None,
                 sos: np.ndarray | None = None, sos_passes: bool = False) -> None:
        self.kind = kind
        self.n = n
        self.ts_s = ts_s
        self._b = b
        self._a = a
        self._sos = sos
        self._sos_passes = bool(sos_passes and sos is not None)
        self.zero_phase = zero_phase
        self._low_rank = low_rank  # (U (N, r), V (r, N)): correction U @ V

    @property
    def form(self) -> str:
        """Numerical form of the filter passes: ``"identity"``, ``"ba"`` or ``"sos"``."""
        if self._b is None:
            return "identity"
        return "sos" if self._sos_passes else "ba"

    @property
    def filter_ba(self) -> tuple[np.ndarray, np.ndarray]:
        """Discrete filter coefficients (b, a) in powers of z^-1.

        Where :attr:`form` is ``"sos"`` these coefficients are too ill-conditioned to filter
        with or to evaluate near the cutoff; use :attr:`sos` or :meth:`frequency_response`.
        """
        if self._b is None:
            return np.ones(1), np.ones(1)
        return self._b, self._a

    @property
    def sos(self) -> np.ndarray | None:
        """Second-order sections of the Butterworth filter (None for the other kinds)."""
        return self._sos

    def frequency_response(self, freq_hz: np.ndarray) -> np.ndarray:
        """Complex response of Q at ``freq_hz`` [Hz]: ``|H|^2`` (real) for a zero-phase filter.

        Evaluated from the second-order sections where :attr:`form` is ``"sos"``.

        >>> q = QFilter("butter", 0.5, 8).operator(2800, 0.005)
        >>> round(float(q.frequency_response(np.array([0.5]))[0].real), 6)
        0.5
        """
        f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
        if self._b is None:
            return np.ones(f.shape, dtype=complex)
        if self._sos is not None:  # the sections are exact for both forms
            _, h = scipy.signal.sosfreqz(self._sos, worN=f, fs=1.0 / self.ts_s)
        else:
            _, h = scipy.signal.freqz(self._b, self._a, worN=f, fs=1.0 / self.ts_s)
        return (np.abs(h) ** 2).astype(complex) if self.zero_phase else h

    def _check(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape[-1] != self.n:
            raise ValueError(f"Q operator is for N={self.n} samples, got a signal of {x.shape[-1]}")
        return x

    def _fwd(self, x: np.ndarray) -> np.ndarray:
        """Causal pass, zero initial conditions, along the last axis."""
        if self._sos_passes:
            return scipy.signal.sosfilt(self._sos, x, axis=-1)
        return scipy.signal.lfilter(self._b, self._a, x, axis=-1)

    def _fwd_bwd(self, x: np.ndarray) -> np.ndarray:
        """Zero-initial-condition forward-backward pass ``F^T F x`` (a symmetric matrix)."""
        y = self._fwd(x)
        return self._fwd(y[..., ::-1])[..., ::-1]

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Q x along the last axis (any leading shape)."""
        x = self._check(x)
        if self._b is None:
            return x.copy()
        if not self.zero_phase:
            return np.ascontiguousarray(self._fwd(x))
        y = self._fwd_bwd(x)
        if self._low_rank is not None:
            u_mat, v_mat = self._low_rank
            y = y + (x @ v_mat.T) @ u_mat.T
        return np.ascontiguousarray(y)

    def apply_transpose(self, x: np.ndarray) -> np.ndarray:
        """Q^T x along the last axis."""
        x = self._check(x)
        if self._b is None:
            return x.copy()
        if self.zero_phase:
            y = self._fwd_bwd(x)
            if self._low_rank is not None:
                u_mat, v_mat = self._low_rank
                y = y + (x @ u_mat) @ v_mat
            return np.ascontiguousarray(y)
        # causal filter: lower-triangular Toeplitz T, and T^T = J T J (J the flip)
        return np.ascontiguousarray(self._fwd(x[..., ::-1])[..., ::-1])

    def kernel_args(self) -> tuple:
        """Arguments for the compiled update kernel (:func:`pdilc_gym._kernels.update`), cached.

        Returns
        -------
        tuple
            ``(mode, b, a, ut, v, sos)``: mode 0 = identity, 1 = causal ``lfilter(b, a)``, 2 = zero-phase
            on ``(b, a)`` (forward-backward plus the low-rank correction ``ut.T @ (v @ x)``), 3 =
            zero-phase on the second-order sections ``sos`` (where :attr:`form` is ``"sos"``: the
            kernels run ``scipy.signal.sosfilt``'s recursion each way, then the same correction);
            ``b`` and ``a`` are padded to one length and normalised to ``a[0] = 1`` (``[1], [1]`` in
            mode 3); ``sos`` is ``(S, 6)``, empty outside mode 3.
        """
        cached = getattr(self, "_kernel_args", None)
        if cached is not None:
            return cached
        empty = np.zeros((0, self.n))
        no_sos = np.zeros((0, 6))
        if self._b is None:
            cached = (0, np.ones(1), np.ones(1), empty, empty, no_sos)
        elif self._sos_passes:  # only a zero-phase Butterworth has the sections form
            cached = (3, np.ones(1), np.ones(1), np.ascontiguousarray(self._low_rank[0].T, dtype=float),
                      np.ascontiguousarray(self._low_rank[1], dtype=float), np.ascontiguousarray(self._sos, dtype=float))
        else:
            m = max(self._b.size, self._a.size)
            b = np.pad(np.asarray(self._b, dtype=float), (0, m - self._b.size)) / self._a[0]
            a = np.pad(np.asarray(self._a, dtype=float), (0, m - self._a.size)) / self._a[0]
            if not self.zero_phase:
                cached = (1, b, a, empty, empty, no_sos)
            elif self._low_rank is None:
                cached = (2, b, a, empty, empty, no_sos)
            else:
                cached = (2, b, a, np.ascontiguousarray(self._low_rank[0].T, dtype=float),
                          np.ascontiguousarray(self._low_rank[1], dtype=float), no_sos)
        self._kernel_args = cached
        return cached

    def dense(self) -> np.ndarray:
        """The N x N matrix of the operator (column i is Q e_i)."""
        return self.apply(np.eye(self.n)).T

    def dc_gain(self) -> float:
        """Gain of Q at 0 Hz (1 for the Butterworth low-pass and ``paper-eq17-dc``)."""
        if self._sos is not None:
            g = float(np.prod(self._sos[:, :3].sum(axis=1) / self._sos[:, 3:].sum(axis=1)))
        else:
            b, a = self.filter_ba
            g = b.sum() / a.sum()
        return float(g * g) if self.zero_phase else float(g)


@functools.lru_cache(maxsize=64)
def _operator(kind: str, cutoff_hz: float, order: int, n: int, ts_s: float) -> QOperator:
    """Build (and cache: 64 operators, at most ~1.5 MB each at N = 2800) the operator."""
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
    if n < 2 * order:  # the edge correction solves for 2 x order initial states from the trial's samples
        raise ValueError(
            f"q_order={order} needs trials of at least {2 * order} samples (the zero-phase filter's edge correction "
            f"has {2 * order} initial states), got {n}; use a lower q_order (at most {n // 2}) or q_filter='none'"
            if n >= 2 else f"the zero-phase Q filter needs trials of at least 2 samples, got {n}")
    fs = 1.0 / ts_s
    zeros, poles, gain = scipy.signal.butter(order, cutoff_hz, btype="low", fs=fs, output="zpk")
    b, a = scipy.signal.zpk2tf(zeros, poles, gain)  # what butter(..., output="ba") returns
    sos = scipy.signal.zpk2sos(zeros, poles, gain)  # what butter(..., output="sos") returns
    use_sos = _ba_form_error(b, a, sos, n) > BA_FORM_RTOL
    op = QOperator(kind, n, ts_s, b, a, True, None, sos, sos_passes=use_sos)
    u_mat, v_mat, cond = _gust_low_rank(op._fwd, poles, n)
    if not use_sos:
        # keep the earlier (b, a)-basis factors where they agree with the modal ones to the accuracy
        # target, so results (and stored golden numbers) stay bit-identical with earlier versions
        legacy = _gust_low_rank_ba(b, a, n)
        if legacy is not None and _low_rank_gap(legacy, (u_mat, v_mat), n) <= LEGACY_RTOL:
            u_mat, v_mat = legacy
    if not cond <= MAX_GUST_CONDITION:
        low = _lowest_sound_cutoff_hz(order, n, ts_s)
        raise ValueError(
            f"q_order={order} with q_cutoff_hz={cutoff_hz:g} Hz is numerically unsound on a trial of {n} "
            f"samples at ts_s={ts_s:g} s (the zero-phase filter's edge correction has condition number "
            f"{cond:.1e}); valid at q_order={order}: q_cutoff_hz from {low:.3g} Hz to below the Nyquist "
            f"rate {0.5 / ts_s:g} Hz, or a lower q_order"
        )
    op._low_rank = (u_mat, v_mat)
    return op


def _ba_form_error(b: np.ndarray, a: np.ndarray, sos: np.ndarray, n: int) -> float:
    """Relative max difference of ``lfilter(b, a)`` and ``sosfilt(sos)`` on a fixed random probe."""
    probe = np.random.default_rng(0).normal(size=n)
    with np.errstate(all="ignore"):
        ref = scipy.signal.sosfilt(sos, probe)
        err = float(np.max(np.abs(scipy.signal.lfilter(b, a, probe) - ref)))
    return err / float(np.max(np.abs(ref))) if np.isfinite(err) else np.inf


def _low_rank_gap(first: tuple, second: tuple, n: int) -> float:
    """Relative max difference of two low-rank corrections ``U V x`` on a fixed random probe."""
    probe = np.random.default_rng(1).normal(size=(2, n))
    with np.errstate(all="ignore"):
        gap = float(np.max(np.abs((probe @ first[1].T) @ first[0].T - (probe @ second[1].T) @ second[0].T)))
    return gap / float(np.max(np.abs(probe))) if np.isfinite(gap) else np.inf


def _gust_low_rank_ba(b: np.ndarray, a: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray] | None:
    """The earlier factors of :func:`_gust_low_rank`, in the unit-state basis of the ``(b, a)`` form
    (scipy's basis): accurate at low order and high cutoff only. None if they are not finite."""
    order = max(len(b), len(a)) - 1
    with np.errstate(all="ignore"):
        obs = np.zeros((n, order))
        zi = np.zeros(order)
        zi[0] = 1.0
        obs[:, 0] = scipy.signal.lfilter(b, a, np.zeros(n), zi=zi)[0]
        for k in range(1, order):
            obs[k:, k] = obs[:-k, 0]
        s = scipy.signal.lfilter(b, a, obs[::-1], axis=0)
        m_mat = np.hstack((s[::-1] - obs, obs[::-1] - s))
        w_mat = np.hstack((s[::-1], obs[::-1]))
        if not (np.all(np.isfinite(m_mat)) and np.all(np.isfinite(w_mat))):
            return None
        q, r = np.linalg.qr(m_mat)

        def fwd(x):
            return scipy.signal.lfilter(b, a, x, axis=0)

        def bwd(x):
            return scipy.signal.lfilter(b, a, x[::-1], axis=0)[::-1]

        cq = fwd(bwd(q)) - bwd(fwd(q))
        try:
            v = scipy.linalg.solve_triangular(r, cq.T)
        except (np.linalg.LinAlgError, ValueError):
            return None
    if not np.all(np.isfinite(v)):
        return None
    return np.ascontiguousarray(w_mat), np.ascontiguousarray(v)


def _modal_basis(poles: np.ndarray, n: int) -> np.ndarray:
    """(n, m) real basis of the filter's zero-input responses: Re/Im of p^k per pole pair, unit columns."""
    k = np.arange(n)
    with np.errstate(under="ignore"):  # a fast pole's p^k underflows to 0 late in the trial: harmless
        obs = _modal_columns(poles, k)
        return obs / np.sqrt(np.einsum("ij,ij->j", obs, obs))


def _modal_columns(poles: np.ndarray, k: np.ndarray) -> np.ndarray:
    cols = []
    for p in poles:
        if p.imag > 0:
            w = np.exp(k * np.log(complex(p)))
            cols += [w.real, w.imag]
        elif p.imag == 0:
            cols.append(np.exp(k * np.log(complex(p.real))).real)
    return np.array(cols).T


def _gust_low_rank(fwd, poles: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Exact rank-2m factors (U, V) of Gustafsson's edge correction, ``Q_gust = Q_0 + U V``.

    With F the causal filter (lower-triangular Toeplitz, ``J F J = F^T``), scipy's
    ``filtfilt(method="gust")`` computes ``y = F^T F x + W M^+ (F F^T - F^T F) x`` (Gustafsson
    1996): the initial states of both passes solve a least-squares problem with the matrix
    M = [S^R - O, O^R - S] built from the filter's zero-input responses O and their filtered,
    reversed copies S, and act on the output through W = [S^R, O^R]. So U = W and
    ``V = M^+ C = R^{-1} (C Qm)^T`` with M = Qm R and C = F F^T - F^T F symmetric: 2m filter passes
    instead of filtering the N x N identity.

    The result does not depend on the basis of the initial states (W M^+ is invariant under
    O -> O T). scipy's basis (unit initial states of the ``(b, a)`` form) makes O nearly
    singular at high order and low cutoff (condition numbers 1e13 to 1e20: the cause of the
    errors); O here is the modal basis, Re/Im of ``p_i^k`` from the poles, which is well
    conditioned (at order 8 and 0.1 Hz on 2800 samples: cond(O) ~ 1e3, cond(M) ~ 4e7, error
    against a 80-digit reference 4e-11). Also returns cond(M).
    """
    obs = _modal_basis(poles, n)
    s = fwd(obs[::-1].T).T  # filtered reversed responses, (n, m)
    m_mat = np.hstack((s[::-1] - obs, obs[::-1] - s))
    w_mat = np.hstack((s[::-1], obs[::-1]))
    q, r = np.linalg.qr(m_mat)
    cond = float(np.linalg.cond(r))
    qt = np.ascontiguousarray(q.T)
    cq = fwd(fwd(qt[:, ::-1])[:, ::-1]) - fwd(fwd(qt)[:, ::-1])[:, ::-1]  # (F F^T - F^T F) q, as rows
    v = scipy.linalg.solve_triangular(r, cq)
    return np.ascontiguousarray(w_mat), np.ascontiguousarray(v), cond


def _lowest_sound_cutoff_hz(order: int, n: int, ts_s: float) -> float:
    """Lowest cutoff [Hz] (to 2 %) at which ``order`` is sound on ``n`` samples (bisection in log)."""
    fs = 1.0 / ts_s
    lo, hi = 1e-4 * fs, 0.45 * fs

    def sound(cut: float) -> bool:
        sos = scipy.signal.butter(order, cut, fs=fs, output="sos")
        _, poles, _ = scipy.signal.butter(order, cut, fs=fs, output="zpk")
        return _gust_low_rank(lambda x: scipy.signal.sosfilt(sos, x, axis=-1), poles, n)[2] <= MAX_GUST_CONDITION

    if sound(lo):
        return lo
    while hi / lo > 1.02:
        mid = float(np.sqrt(lo * hi))
        lo, hi = (lo, mid) if sound(mid) else (mid, hi)
    return hi
