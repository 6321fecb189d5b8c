"""Norm-optimal ILC: the model-based reference line (outside the environments' action space).

Per axis, with G the lifted closed loop from feedforward to position (lower-triangular Toeplitz
of the nominal model's Markov parameters), each update minimises
:math:`\\|e_{j+1}\\|^2 + w\\,\\|u_{j+1} - u_j\\|^2`:

.. math:: u_{j+1} = u_j + (G^T G + w I)^{-1} G^T e_j .

Both plants are non-minimum-phase, so plain inversion (w = 0) is unusable; for any w > 0 the
error converges monotonically (the singular values of I - G (G^T G + w I)^{-1} G^T are
w / (sigma_i^2 + w) < 1). ``weight`` is relative: w = weight * ||G||_inf^2, the squared peak
gain of the closed loop from feedforward to position (the large-N limit of sigma_max(G)^2).

>>> from pdilc_gym.stage import Stage
>>> law = NormOptimalLaw(Stage(), n_samples=200, weight=1e-3)
>>> law.gain_names
()
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.linalg
import scipy.signal

from pdilc_gym.lifted import toeplitz_lower
from pdilc_gym.stage import Stage

__all__ = ["NormOptimalLaw", "DEFAULT_NORM_OPTIMAL_WEIGHT"]

#: Default relative weight on the update size (w = weight * ||G||_inf^2).
DEFAULT_NORM_OPTIMAL_WEIGHT = 1e-4


@functools.lru_cache(maxsize=8)
def _gain_matrix(ff_b: tuple, cl_a: tuple, n: int, weight: float) -> np.ndarray:
    impulse = np.zeros(n)
    impulse[0] = 1.0
    h = scipy.signal.lfilter(np.array(ff_b), np.array(cl_a), impulse)
    g = toeplitz_lower(h)
    gtg = g.T @ g
    z = np.exp(1j * np.linspace(0.0, np.pi, 4097))
    peak = np.max(np.abs(np.polyval(np.array(ff_b)[::-1], 1 / z) / np.polyval(np.array(cl_a)[::-1], 1 / z)))
    w = weight * peak**2
    gtg[np.diag_indices(n)] += w
    return scipy.linalg.cho_solve(scipy.linalg.cho_factor(gtg), g.T)


class _LiftedNormOptimal:
    """The norm-optimal learning operator per axis, ``du_i = K_i e_i`` (the protocol of :class:`LiftedLearning`)."""

    def __init__(self, k: list[np.ndarray]) -> None:
        self.k = k

    def mv(self, ex, ey):
        return self.k[0] @ ex, self.k[1] @ ey

    def rmv(self, vx, vy):
        return self.k[0].T @ vx, self.k[1].T @ vy

    def dense(self) -> np.ndarray:
        return scipy.linalg.block_diag(*self.k)


class NormOptimalLaw:
    """Norm-optimal update on the time-domain axis errors (model: the stage's nominal plant).

    Implements the law protocol of :mod:`pdilc_gym.laws.base` (no gains, no lead, no compiled
    kernel; use it with ``QFilter("none")``). It is not registered: it needs the stage and N.
    """

    name = "norm-optimal"
    gain_names: tuple[str, ...] = ()
    n_gains = 0
    uses_position_domain = False
    kernel_code = None

    def __init__(self, stage: Stage, n_samples: int, weight: float = DEFAULT_NORM_OPTIMAL_WEIGHT) -> None:
        if not (np.isfinite(weight) and weight > 0):
            raise ValueError("norm-optimal weight must be > 0 (plain inversion of a non-minimum-phase plant "
                             f"diverges), got {weight!r}")
        self.weight = float(weight)
        self.n = int(n_samples)
        self._stage = stage
        self._k = None

    def _gains(self):
        if self._k is None:
            self._k = [
                _gain_matrix(tuple(m.ff_b), tuple(m.cl_a), self.n, self.weight) for m in self._stage.axes
            ]
        return self._k

    def _check_n(self, contour) -> None:
        if contour.n_samples != self.n:
            raise ValueError(f"this norm-optimal law was built for N = {self.n} samples, contour {contour.name!r} "
                             f"has {contour.n_samples}")

    def check_contour(self, contour) -> None:
        """Raise ``ValueError`` unless ``contour`` has the N this law was built for."""
        self._check_n(contour)

    def errors(self, contour, measured_mm: np.ndarray) -> np.ndarray:
        """``reference - measured`` per axis, (B, 2, N) [mm]."""
        ref = np.stack([contour.x_mm, contour.y_mm])
        return ref - measured_mm

    def lifted_learning(self, contour, gains, lead, ts_s) -> _LiftedNormOptimal:
        """The learning operator ``blockdiag(K_x, K_y)`` (``lead`` does not apply)."""
        self._check_n(contour)
        return _LiftedNormOptimal(self._gains())

    def increment(self, gains, errors, measured_mm, contour, lead, ts_s) -> np.ndarray:
        """``du_i = K_i e_i`` per axis, (B, 2, N) [V] (``gains`` empty, ``lead`` unused)."""
        k = self._gains()
        du = np.empty_like(errors)
        for ax in range(2):
            du[:, ax] = errors[:, ax] @ k[ax].T
        return du
