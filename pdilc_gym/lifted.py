"""Lifted (trial-domain) analysis of the ILC laws: eqs. 11-15 and PAPER-NOTES D8.

Over one trial of N samples the closed loop from feedforward to position is the lower-triangular
Toeplitz matrix G of its Markov parameters (h[0] = 0: the plant has relative degree 1), and a
learning law with lead lambda is

.. math:: u_{j+1} = Q\\,(I - \\mathcal{L}\\, T\\, G)\\, u_j + \\text{const} = M u_j + \\text{const},

with :math:`\\mathcal{L}` the learning operator (diagonal gains times clamped shifts, exactly the
indexing of :mod:`pdilc_gym.laws`; each law builds its own, ``law.lifted_learning``), T the error
transform (identity, or for PDILC the linearised position-domain error
:math:`\\tilde e_y = e_y - (dy/dx)\\, e_x`) and Q the very operator
:class:`~pdilc_gym.qfilters.QOperator` that the simulation applies. Monotonic convergence in the
2-norm holds if :math:`\\bar\\sigma(M) < 1` (eq. 15).

Reported (D8): ``x`` and ``y`` (the diagonal blocks M_x, M_y), ``block`` (the larger of the two:
the block-diagonal combination), ``stacked`` (the 2N x N matrix [M_x; M_y] printed in eq. 15) and
``coupled`` (the full 2N x 2N M, with PDILC's cross term from the master's error and CCILC's
contour coupling), plus the spectral radius of the coupled M (asymptotic convergence).

sigma_max comes from a structured operator (Toeplitz products by FFT, the Q-filter by its own
filter passes plus low-rank edge correction) and PROPACK (``scipy.sparse.linalg.svds``); tests
check it against dense SVD.

For PDILC the time-varying alpha_y(k), beta_y(k) use the reference master increment
dx_d(k) = |x_d(k) - x_d(k-1)| (floored as in the law): the analysis linearises about the
reference, the simulation uses the measured x_j.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
import scipy.linalg
import scipy.signal
from scipy.sparse.linalg import LinearOperator, svds

from pdilc_gym._checks import is_int
from pdilc_gym.contours import Contour, make_contour
from pdilc_gym.laws import DEFAULT_LEAD_SAMPLES, LearningLaw, LiftedLearning, gains_to_array
from pdilc_gym.laws.base import check_frequency, check_lifted
from pdilc_gym.qfilters import QFilter, QOperator, as_qfilter
from pdilc_gym.stage import PlantDraw, Stage

__all__ = ["LiftedModel", "SigmaMax", "sigma_max", "frequency_check", "FrequencyCheck", "toeplitz_lower"]


def toeplitz_lower(h: np.ndarray) -> np.ndarray:
    """Dense lower-triangular Toeplitz matrix with first column ``h`` (for tests and small N)."""
    return scipy.linalg.toeplitz(h, np.zeros_like(h))


class _Toeplitz:
    """Lower-triangular Toeplitz operator by FFT (exact linear convolution truncated to N)."""

    def __init__(self, h: np.ndarray) -> None:
        self.n = h.size
        self.nfft = scipy.fft.next_fast_len(2 * self.n, real=True)
        self._hf = scipy.fft.rfft(h, self.nfft)

    def mv(self, v: np.ndarray) -> np.ndarray:
        return scipy.fft.irfft(self._hf * scipy.fft.rfft(v, self.nfft), self.nfft)[: self.n]

    def rmv(self, v: np.ndarray) -> np.ndarray:
        return self.mv(v[::-1])[::-1]


@dataclass
class SigmaMax:
    """sigma_max of M for one setting (D8), with the setting it was computed for."""

    x: float
    y: float
    block: float
    stacked: float
    coupled: float
    spectral_radius: float | None  # None: not computable (ARPACK did not converge)
    law: str
    q_filter: str
    lead: int

    def as_dict(self) -> dict:
        return dict(x=self.x, y=self.y, block=self.block, stacked=self.stacked, coupled=self.coupled,
                    spectral_radius=self.spectral_radius, law=self.law, q_filter=self.q_filter, lead=self.lead)


class LiftedModel:
    """The lifted M of one law, contour, gain set, Q-filter and lead, as structured operators.

    Parameters
    ----------
    stage : Stage
    contour : Contour or str
        A contour, or a name :func:`pdilc_gym.contours.make_contour` knows (at the stage's ``ts_s``).
    law : LearningLaw, str or law object
        Any law with ``lifted_learning`` (:mod:`pdilc_gym.laws.base`).
    gains : dict
        By gain name (see :func:`pdilc_gym.laws.gain_names`).
    q_filter : QFilter
    lead : int
    plant : PlantDraw, optional
        Default: the nominal plant.
    """

    def __init__(self, stage: Stage, contour, law, gains, q_filter: QFilter | None = None, lead: int = DEFAULT_LEAD_SAMPLES,
                 plant: PlantDraw | None = None) -> None:
        self.law = LearningLaw(law) if isinstance(law, str) else law
        if isinstance(contour, str):  # a name, as run_ilc takes (an AttributeError before)
            contour = make_contour(contour, ts_s=stage.ts_s)
        elif not isinstance(contour, Contour):
            raise TypeError(f"contour must be a Contour or a contour name, got {type(contour).__name__}")
        self.contour = contour
        n = contour.n_samples
        _check_lead(lead, n)
        self.lead = int(lead)
        self.n = n
        ts = stage.ts_s
        self.q_filter = as_qfilter(q_filter)
        self.q: QOperator = self.q_filter.operator(n, ts)
        plant = plant if plant is not None else stage.nominal
        self.h = [plant.axes[i].markov_ff(n) for i in range(2)]
        self.g = [_Toeplitz(h) for h in self.h]
        check_lifted(self.law)  # (a subclass that changes the update but not the operator)
        self.learning: LiftedLearning = self.law.lifted_learning(contour, _gain_array(gains, self.law), self.lead, ts)

    # -------------------------------------------------------------- learning operator L T
    def _learn(self, ex: np.ndarray, ey: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(L T) applied to the error pair (ex, ey) -> (du_x, du_y)."""
        return self.learning.mv(ex, ey)

    def _learn_T(self, vx: np.ndarray, vy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Adjoint of :meth:`_learn`."""
        return self.learning.rmv(vx, vy)

    def _axis_learn(self, axis: int, e: np.ndarray) -> np.ndarray:
        """Diagonal block of L T for one axis."""
        z = np.zeros_like(e)
        return self._learn(e, z)[0] if axis == 0 else self._learn(z, e)[1]

    def _axis_learn_T(self, axis: int, v: np.ndarray) -> np.ndarray:
        z = np.zeros_like(v)
        return self._learn_T(v, z)[0] if axis == 0 else self._learn_T(z, v)[1]

    # -------------------------------------------------------------- operators
    def axis_operator(self, axis: int) -> LinearOperator:
        """M_i = Q (I - [L T]_ii G_i) as an N x N LinearOperator."""
        g, q = self.g[axis], self.q

        def mv(v):
            v = np.ravel(v)
            return q.apply(v - self._axis_learn(axis, g.mv(v)))

        def rmv(v):
            z = q.apply_transpose(np.ravel(v))
            return z - g.rmv(self._axis_learn_T(axis, z))

        return LinearOperator((self.n, self.n), matvec=mv, rmatvec=rmv, dtype=float)

    def stacked_operator(self) -> LinearOperator:
        """[M_x; M_y] as printed in eq. 15 (2N x N)."""
        mx, my = self.axis_operator(0), self.axis_operator(1)
        n = self.n
        return LinearOperator((2 * n, n), matvec=lambda v: np.concatenate([mx.matvec(v), my.matvec(v)]),
                              rmatvec=lambda v: mx.rmatvec(np.ravel(v)[:n]) + my.rmatvec(np.ravel(v)[n:]), dtype=float)

    def coupled_operator(self) -> LinearOperator:
        """The full 2N x 2N M (cross terms included)."""
        n, q = self.n, self.q

        def mv(v):
            v = np.ravel(v)
            ux, uy = v[:n], v[n:]
            dx, dy = self._learn(self.g[0].mv(ux), self.g[1].mv(uy))
            return np.concatenate([q.apply(ux - dx), q.apply(uy - dy)])

        def rmv(v):
            v = np.ravel(v)
            zx, zy = q.apply_transpose(v[:n]), q.apply_transpose(v[n:])
            ex, ey = self._learn_T(zx, zy)
            return np.concatenate([zx - self.g[0].rmv(ex), zy - self.g[1].rmv(ey)])

        return LinearOperator((2 * n, 2 * n), matvec=mv, rmatvec=rmv, dtype=float)

    def dense_coupled(self) -> np.ndarray:
        """Dense 2N x 2N M built from dense matrices (independent of the FFT path; small N)."""
        n = self.n
        q = self.q.dense()
        gx, gy = toeplitz_lower(self.h[0]), toeplitz_lower(self.h[1])
        lt = self.learning.dense()
        gg = np.zeros((2 * n, 2 * n))
        gg[:n, :n] = gx
        gg[n:, n:] = gy
        qq = np.kron(np.eye(2), q)
        return qq @ (np.eye(2 * n) - lt @ gg)

    def sigma_max(self, tol: float = 1e-10) -> SigmaMax:
        """sigma_max of M_x, M_y, the stacked and the coupled M, and rho(M) (D8).

        ``spectral_radius`` is None when it cannot be computed (:meth:`spectral_radius_and_method`
        raises: ARPACK did not converge).
        """
        sx = _top_sv(self.axis_operator(0), tol)
        sy = _top_sv(self.axis_operator(1), tol)
        st = _top_sv(self.stacked_operator(), tol)
        sc = _top_sv(self.coupled_operator(), tol)
        try:
            rho: float | None = self.spectral_radius()
        except RuntimeError:
            rho = None
        return SigmaMax(sx, sy, max(sx, sy), st, sc, rho, self.law.name, self.q_filter.label(), self.lead)

    def spectral_radius(self) -> float:
        """Largest |eigenvalue| of the coupled M (asymptotic convergence iff < 1): the value of
        :meth:`spectral_radius_and_method`."""
        return self.spectral_radius_and_method()[0]

    def spectral_radius_and_method(self) -> tuple[float, str]:
        """The spectral radius of the coupled M and how it was found.

        * ``"exact (block-triangular)"``: with a causal Q (none, eq. 17 variants) every
          N x N block of M is lower triangular, so the eigenvalues are those of the N 2 x 2 matrices of
          the blocks' diagonal entries (found by probing the 2N columns; without a low-pass Q they
          cluster at 1 - alpha h_1, which iterative solvers cannot resolve);
        * ``"dense"``: ``numpy.linalg.eigvals`` up to 2N = 1200;
        * ``"ARPACK"``: above that (3000 iterations at most).

        Raises ``RuntimeError`` when ARPACK does not converge (its clustered eigenvalues are then
        ill-conditioned); :meth:`sigma_max` reports that as a spectral radius of None.
        """
        from scipy.sparse.linalg import ArpackNoConvergence, eigs

        if self.q_filter.kind != "butter":
            exact = self._block_triangular_rho()
            if exact is not None:
                return exact, "exact (block-triangular)"
        if 2 * self.n <= 1200:
            return float(np.abs(np.linalg.eigvals(self.dense_coupled())).max()), "dense"
        try:
            vals = eigs(self.coupled_operator(), k=1, which="LM", return_eigenvectors=False, tol=1e-8, maxiter=3000,
                        v0=np.ones(2 * self.n))
        except ArpackNoConvergence as exc:
            vals = exc.eigenvalues
            if vals.size == 0:
                raise RuntimeError(
                    f"the spectral radius of M ({self.law.name}, Q {self.q_filter.label()}, lead {self.lead}, "
                    f"2N = {2 * self.n}) did not converge in ARPACK's 3000 iterations: its largest eigenvalues "
                    "are clustered and ill-conditioned; sigma_max (the monotone-convergence bound) is available"
                ) from None
        return float(np.abs(vals).max()), "ARPACK"

    def _block_triangular_rho(self) -> float | None:
        """The exact spectral radius when each of the coupled M's four N x N blocks is lower triangular
        (probed column by column, 2N matvecs); None when the probe finds an entry above a diagonal."""
        op, n = self.coupled_operator(), self.n
        diag = np.zeros((n, 2, 2))
        upper = scale = 0.0
        e = np.zeros(2 * n)
        for j in range(2 * n):
            e[j] = 1.0
            col = op.matvec(e)
            e[j] = 0.0
            k, b = j % n, j // n
            diag[k, 0, b] = col[k]
            diag[k, 1, b] = col[n + k]
            if k:
                upper = max(upper, float(np.abs(col[:k]).max()), float(np.abs(col[n:n + k]).max()))
            scale = max(scale, float(np.abs(col).max()))
        if upper > 1e-9 * max(scale, 1e-300):
            return None
        return float(np.abs(np.linalg.eigvals(diag)).max())


def _gain_array(gains, law) -> np.ndarray:
    """Gains by name to the law's ordered array (registered laws through :func:`gains_to_array`)."""
    if isinstance(law, LearningLaw):
        return gains_to_array(gains, law.name)
    names = tuple(law.gain_names)
    if set(gains) != set(names):
        raise ValueError(f"gains for {law.name} must name exactly {', '.join(names) or 'nothing'}, got {sorted(gains)}")
    return np.array([float(gains[n]) for n in names])


def _check_lead(lead: int, n: int) -> None:
    if not (isinstance(lead, (int, np.integer)) and 0 <= lead <= n - 1):
        raise ValueError(f"lead must be an integer number of samples from 0 to N - 1 = {n - 1}, got {lead!r}")


def _top_sv(op: LinearOperator, tol: float) -> float:
    """Largest singular value: PROPACK (robust when the top singular values form a plateau, as
    they do without a low-pass Q), ARPACK as the fallback."""
    v0 = np.ones(op.shape[1]) / np.sqrt(op.shape[1])
    with np.errstate(over="ignore", invalid="ignore"):
        w = op.matvec(v0)
        finite = bool(np.all(np.isfinite(w)) and np.all(np.isfinite(op.rmatvec(w))))
    if not finite:  # (huge gains: the solvers iterate on M^T M, and LAPACK and ARPACK fail on it with a traceback)
        raise ValueError("the lifted operator M overflows for these gains (M^T M v is not finite for a unit vector v): "
                         "sigma_max has no finite value; use smaller gains")
    # the start vectors each solver takes: PROPACK a column (length rows), ARPACK one of length min(shape) (a
    # unit vector of the stacked operator's 2N x N shape was refused by PROPACK, which fell back to ARPACK)
    start = {n: np.ones(n) / np.sqrt(n) for n in (op.shape[0], min(op.shape))}
    try:
        s = svds(op, k=1, which="LM", return_singular_vectors=False, solver="propack", tol=tol,
                 maxiter=20000, v0=start[op.shape[0]])
    except Exception:  # pragma: no cover - PROPACK unavailable or failed: ARPACK
        s = svds(op, k=1, which="LM", return_singular_vectors=False, solver="arpack", tol=tol,
                 maxiter=20000, v0=start[min(op.shape)])
    return float(s[0])


def sigma_max(stage: Stage, contour, law, gains, q_filter: QFilter | None = None, lead: int = DEFAULT_LEAD_SAMPLES) -> SigmaMax:
    """Shorthand for ``LiftedModel(...).sigma_max()``."""
    return LiftedModel(stage, contour, law, gains, q_filter, lead).sigma_max()


@dataclass
class FrequencyCheck:
    """|Q(e^{jw}) (1 - L(e^{jw}) G(e^{jw}))| per axis on a frequency grid [Hz]."""

    freq_hz: np.ndarray
    magnitude_x: np.ndarray
    magnitude_y: np.ndarray

    def exceeds(self, axis: str = "x") -> np.ndarray:
        """Frequencies [Hz] where the magnitude exceeds 1 (by more than 1e-9: at DC it is 1 exactly,
        the PID's integrator makes G(1) = 0)."""
        if axis not in ("x", "y"):
            raise ValueError(f"axis must be 'x' or 'y', got {axis!r}")
        mag = self.magnitude_x if axis == "x" else self.magnitude_y
        return self.freq_hz[mag > 1.0 + 1e-9]

    def first_exceed_hz(self, axis: str = "x") -> float | None:
        f = self.exceeds(axis)
        return float(f[0]) if f.size else None


def frequency_check(stage: Stage, law, gains, q_filter: QFilter | None = None, lead: int = DEFAULT_LEAD_SAMPLES,
                    contour=None, n_freq: int = 40001) -> FrequencyCheck:
    """Frequency-domain learning condition per axis (time-invariant part of the law).

    For PDILC's y axis alpha_y, beta_y use the median master increment of ``contour`` (required
    for ``pdilc``); CCILC's contour term is not included (it is time-varying).
    """
    law = LearningLaw(law) if isinstance(law, str) else law
    check_frequency(law)  # (a subclass that changes the update but not the learning filter)
    ts = stage.ts_s
    if not (isinstance(lead, (int, np.integer)) and lead >= 0):
        raise ValueError(f"lead must be a non-negative integer number of samples, got {lead!r}")
    if not (is_int(n_freq) and n_freq >= 2):  # (0 gave an empty grid, and every check passed on it)
        raise ValueError(f"n_freq must be an integer of at least 2 (grid points from 0 to Nyquist), got {n_freq!r}")
    g = _gain_array(gains, law)
    q_filter = as_qfilter(q_filter)
    freq = np.linspace(0.0, 0.5 / ts, n_freq)
    z = np.exp(2j * np.pi * freq * ts)
    qop = q_filter.operator(contour.n_samples if contour is not None else 64, ts)
    qb, qa = qop.filter_ba
    qresp = np.polyval(qb[::-1], 1 / z) / np.polyval(qa[::-1], 1 / z)
    if qop.zero_phase:
        qresp = np.abs(qresp) ** 2
    mags = []
    for axis in range(2):
        model = stage.axes[axis]
        gz = np.polyval(model.ff_b[::-1], 1 / z) / np.polyval(model.cl_a[::-1], 1 / z)
        lz = law.learning_response(g, axis, z, lead, ts, contour)
        mags.append(np.abs(qresp * (1 - lz * gz)))
    return FrequencyCheck(freq, mags[0], mags[1])
