"""ILC learning laws: TDILC (eq. 5), PDILC (eq. 6), CCILC (Barton and Alleyne 2008), norm-optimal.

Every law maps the last trial's feedforward and measured errors to the next feedforward,
batched over a leading axis with per-member gains:

.. math:: u_{j+1} = Q\\,[\\,u_j + \\Delta u_j\\,].

PID-type learning with lead :math:`\\lambda` and :math:`\\Delta k = 1` sample (D5):

.. math:: \\Delta u_j(k) = \\alpha\\, e_j(k+\\lambda) + \\beta\\, e_j(k+\\lambda-1),
          \\quad \\alpha = k_p + k_i T_s / 2 + k_d / T_s,\\ \\beta = k_i T_s / 2 - k_d / T_s,

indices clamped to [0, N-1].

* ``tdilc``: that law on each axis with its own axis error ``e = r - measured`` (the
  individual-axis reference).
* ``pdilc``: the master x as ``tdilc``; the slave y learns from the position-domain error (D6)
  ``e_y(k) = y_ref(x_j(k)) - y_j(k)`` with ``alpha_y(k) = kp + ki dx(k)/2 + kd/dx(k)``,
  ``beta_y(k) = ki dx(k)/2 - kd/dx(k)``, ``dx(k) = max(|x_j(k) - x_j(k-1)|, dx_floor_mm)``
  (the master's measured increment), all evaluated at ``k + lead``.
* ``ccilc``: ``tdilc`` on both axes plus learning from the estimated contour error
  ``eps = -Cx ex + Cy ey`` (Koren's tangent gains ``Cx = sin theta``, ``Cy = cos theta``, or
  Koren and Lo's circular gains), entering as ``ux += -Cx Lc eps``, ``uy += Cy Lc eps`` with
  ``Lc`` PD-type (``kp_c``, ``kd_c``), the coupling gains taken at ``k + lead``.

Gain names (the action space of the environments): ``kp_x, ki_x, kd_x, kp_y, ki_y, kd_y`` and, for
CCILC, ``kp_c, kd_c``. Units: volts of feedforward per mm of error (per mm s for ``ki`` in the
time domain, per mm^2 in the position domain; V s/mm for ``kd`` in time, V/1 in position).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from pdilc_gym import paper

__all__ = [
    "LAWS",
    "AXIS_GAINS",
    "CCILC_GAINS",
    "gain_names",
    "PAPER_GAINS",
    "paper_gains",
    "DEFAULT_DX_FLOOR_MM",
    "pid_learning_coefficients",
    "shifted",
    "LearningLaw",
    "gains_to_array",
]

#: Valid law names.
LAWS = ("pdilc", "ccilc", "tdilc")
AXIS_GAINS = ("kp_x", "ki_x", "kd_x", "kp_y", "ki_y", "kd_y")
CCILC_GAINS = AXIS_GAINS + ("kp_c", "kd_c")

#: Floor on the master's per-sample increment |dx| [mm] in the position-domain law (D6): 2 µm per
#: sample (0.4 mm/s at Ts = 5 ms, about 5 % of the master's peak speed on the paper contours).
#: It bounds the kd/dx term while the master is at rest (start, corners, end).
DEFAULT_DX_FLOOR_MM = 2e-3

#: Table 1 of the paper. For ``tdilc`` the PDILC row's P, I, D on both axes.
PAPER_GAINS: dict[str, dict[str, dict[str, float]]] = paper.TABLE1_GAINS


def gain_names(law: str) -> tuple[str, ...]:
    """The gain names of ``law`` in action order."""
    _check_law(law)
    return CCILC_GAINS if law == "ccilc" else AXIS_GAINS


def _check_law(law: str) -> None:
    if law not in LAWS:
        raise ValueError(f"unknown law {law!r}; valid: {', '.join(LAWS)}")


def paper_gains(contour: str, law: str) -> dict[str, float]:
    """Table 1's gains for a paper contour (``"sector"`` or ``"parabola"``) and law.

    For other contours there is no paper setting; the sector's row is the documented stand-in
    used by the ``paper-*`` baselines (raises ``ValueError`` here so callers decide).

    >>> paper_gains("parabola", "ccilc")["kp_c"]
    1.0
    """
    _check_law(law)
    if contour not in PAPER_GAINS:
        raise ValueError(f"the paper gives gains for 'sector' and 'parabola' only, not {contour!r}")
    return dict(PAPER_GAINS[contour][law])


def gains_to_array(gains: Mapping[str, float], law: str) -> np.ndarray:
    """A gain dict to the law's ordered array; unknown or missing names raise ``ValueError``."""
    names = gain_names(law)
    unknown = set(gains) - set(names)
    missing = set(names) - set(gains)
    if unknown or missing:
        raise ValueError(
            f"gains for {law} must name exactly {', '.join(names)}; "
            f"unknown: {sorted(unknown)}, missing: {sorted(missing)}"
        )
    arr = np.array([float(gains[n]) for n in names])
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"gains must be finite, got {dict(gains)}")
    return arr


def pid_learning_coefficients(kp, ki, kd, step):
    """alpha, beta of eq. 5 / eq. 6: ``alpha = kp + step ki/2 + kd/step``, ``beta = step ki/2 - kd/step``.

    ``step`` is Ts [s] for the time-domain law and the master increment dx [mm] for the
    position-domain law. Broadcasts.
    """
    return kp + 0.5 * step * ki + kd / step, 0.5 * step * ki - kd / step


def shifted(signal: np.ndarray, lead: np.ndarray | int) -> np.ndarray:
    """``signal[..., clip(k + lead)]`` along the last axis; ``lead`` scalar or shape (B,)."""
    n = signal.shape[-1]
    lead_arr = np.asarray(lead)
    if lead_arr.ndim == 0:
        return signal[..., _shift_index(n, int(lead_arr))]
    idx = np.clip(np.arange(n)[None, :] + lead_arr[:, None], 0, n - 1)  # (B, N)
    idx = idx.reshape(idx.shape[:1] + (1,) * (signal.ndim - 2) + idx.shape[1:])
    return np.take_along_axis(signal, np.broadcast_to(idx, signal.shape), axis=-1)


@functools.lru_cache(maxsize=256)
def _shift_index(n: int, lead: int) -> np.ndarray:
    """clip(arange(n) + lead, 0, n - 1), cached (read-only)."""
    idx = np.clip(np.arange(n) + lead, 0, n - 1)
    idx.flags.writeable = False
    return idx


def _pid_update(err: np.ndarray, alpha, beta, lead) -> np.ndarray:
    """alpha e(k+lead) + beta e(k+lead-1), err shape (B, N); alpha, beta (B, 1) or (B, N)."""
    lead_arr = np.asarray(lead)
    return alpha * shifted(err, lead_arr) + beta * shifted(err, lead_arr - 1)


@dataclass(frozen=True)
class LearningLaw:
    """A PID-type learning law (``pdilc``, ``ccilc`` or ``tdilc``) and its fixed options.

    Parameters
    ----------
    name : str
        One of :data:`LAWS`.
    dx_floor_mm : float
        Floor on the master's increment in the position-domain law [mm] (``pdilc`` only).
    coupling : str
        CCILC coupling gains: ``"tangent"`` (Koren) or ``"circular"`` (Koren and Lo).
    """

    name: str = "pdilc"
    dx_floor_mm: float = DEFAULT_DX_FLOOR_MM
    coupling: str = "tangent"

    def __post_init__(self) -> None:
        _check_law(self.name)
        if not (np.isfinite(self.dx_floor_mm) and self.dx_floor_mm > 0):
            raise ValueError(f"dx_floor_mm must be a positive length in mm, got {self.dx_floor_mm!r}")
        if self.coupling not in ("tangent", "circular"):
            raise ValueError(f"coupling must be 'tangent' or 'circular', got {self.coupling!r}")

    @property
    def gain_names(self) -> tuple[str, ...]:
        return gain_names(self.name)

    def errors(self, contour, measured_mm: np.ndarray) -> np.ndarray:
        """The errors the law learns from, shape (B, 2, N) [mm].

        ``e_x = x_ref - x`` always; ``e_y = y_ref - y`` except for ``pdilc``, where it is the
        position-domain error ``y_ref(x) - y`` against the measured master position (D6).
        """
        ref = np.stack([contour.x_mm, contour.y_mm])
        err = ref - measured_mm
        if self.name == "pdilc":
            err[:, 1] = contour.y_ref_of_x_mm(measured_mm[:, 0]) - measured_mm[:, 1]
        return err

    def increment(self, gains: np.ndarray, errors: np.ndarray, measured_mm: np.ndarray, contour,
                  lead: np.ndarray | int, ts_s: float) -> np.ndarray:
        """Delta u before the Q-filter, shape (B, 2, N) [V].

        Parameters
        ----------
        gains : ndarray, shape (B, n_gains)
            Per-member gains in :attr:`gain_names` order.
        errors : ndarray, shape (B, 2, N)
            From :meth:`errors` [mm].
        measured_mm : ndarray, shape (B, 2, N)
            Measured positions of the last trial (for dx of the position-domain law).
        contour : Contour
            The reference (tangent and curvature for CCILC).
        lead : int or ndarray (B,)
            Lead lambda in samples.
        ts_s : float
            Sample time [s].
        """
        g = np.asarray(gains, dtype=float)
        kp_x, ki_x, kd_x, kp_y, ki_y, kd_y = (g[:, i : i + 1] for i in range(6))
        du = np.empty_like(errors)
        ax, bx = pid_learning_coefficients(kp_x, ki_x, kd_x, ts_s)
        du[:, 0] = _pid_update(errors[:, 0], ax, bx, lead)
        if self.name == "pdilc":
            x = measured_mm[:, 0]
            dx = np.abs(np.diff(x, axis=-1, prepend=x[:, :1]))
            dx = np.maximum(dx, self.dx_floor_mm)
            dx_lead = shifted(dx, lead)
            ay, by = pid_learning_coefficients(kp_y, ki_y, kd_y, dx_lead)
            du[:, 1] = _pid_update(errors[:, 1], ay, by, lead)
        else:
            ay, by = pid_learning_coefficients(kp_y, ki_y, kd_y, ts_s)
            du[:, 1] = _pid_update(errors[:, 1], ay, by, lead)
        if self.name == "ccilc":
            kp_c, kd_c = g[:, 6:7], g[:, 7:8]
            ex, ey = errors[:, 0], errors[:, 1]
            cx, cy = contour.coupling_gains(ex, ey, kind=self.coupling)
            cx = np.broadcast_to(cx, ex.shape)
            cy = np.broadcast_to(cy, ey.shape)
            eps = -cx * ex + cy * ey
            ac, bc = pid_learning_coefficients(kp_c, 0.0, kd_c, ts_s)
            lc_eps = _pid_update(eps, ac, bc, lead)
            du[:, 0] -= shifted(cx, lead) * lc_eps
            du[:, 1] += shifted(cy, lead) * lc_eps
        return du
