"""A straightforward implementation of one ILC trial, the yardstick of the benchmarks.

This is how one would write the trial without the project's core: python-control for the loops,
SciPy's ``filtfilt`` for the Q-filter and the learning law written out with index arrays. It is
deliberately independent of :mod:`pdilc_gym.stage`, :mod:`pdilc_gym.laws` and
:mod:`pdilc_gym.qfilters`; only the contour geometry (the exact contour error of D4 and the
position-domain reference ``y_ref(x)`` of D6) comes from :class:`pdilc_gym.contours.Contour`, and
the paper's plant and PID numbers from :mod:`pdilc_gym.stage`.

One trial (PAPER-NOTES D1, D2, D5-D7):

* each axis: plant ``control.tf`` -> ``control.c2d(..., "zoh")``; PID
  ``C(z) = (c0 z^2 + c1 z + c2) / (z^2 - z)``; closed loops ``control.feedback(P C, 1)``
  (reference -> position) and ``control.feedback(P, C)`` (feedforward -> position), put side by
  side with ``control.append`` so that **one** ``control.forced_response`` per axis and trial
  simulates both inputs (deviation coordinates: the stage rests on the first reference point);
* the learning update ``du(k) = alpha e(k+lambda) + beta e(k+lambda-1)`` (clamped indices), with
  the position-domain slave error and ``dx``-dependent gains for PDILC and the tangent
  cross-coupling for CCILC;
* ``u_{j+1} = filtfilt(b, a, u_j + du_j, method="gust")`` with the Butterworth ``b, a``.

:func:`check_against_core` runs it next to :func:`pdilc_gym.ilc.run_ilc` and compares the contour
RMS of every trial.

>>> ref = ReferenceTrial("sector", "pdilc")
>>> rms0 = ref.reset()
>>> rms1 = ref.step()
>>> bool(rms1 < rms0)
True
"""

from __future__ import annotations

from collections.abc import Mapping

import control
import numpy as np
import scipy.linalg
import scipy.signal

from pdilc_gym import paper
from pdilc_gym.contours import Contour, make_contour
from pdilc_gym.divergence import MAX_FEEDFORWARD_V
from pdilc_gym.ilc import resolve_gains, run_ilc
from pdilc_gym.laws import DEFAULT_DX_FLOOR_MM, DEFAULT_LEAD_SAMPLES
from pdilc_gym.qfilters import DEFAULT_Q_CUTOFF_HZ, DEFAULT_Q_ORDER, QFilter
from pdilc_gym.stage import PAPER_PID, PAPER_PLANT_X, PAPER_PLANT_Y

__all__ = ["ReferenceTrial", "check_against_core", "dense_axis_matrix"]


class ReferenceTrial:
    """One ILC run, trial by trial, with python-control and SciPy (no project core).

    Parameters
    ----------
    contour : str or Contour
        Reference contour (default the paper's sector).
    law : str
        ``"pdilc"``, ``"tdilc"`` or ``"ccilc"`` (tangent coupling).
    gains : "paper" or dict
        Learning gains by name (``"paper"``: Table 1's row for the contour).
    q_cutoff_hz, q_order : float, int
        Zero-phase Butterworth Q-filter (Gustafsson edges).
    lead : int
        Lead lambda [samples].
    ts_s : float
        Sample time [s].
    dx_floor_mm : float
        Floor on the master increment of the position-domain law [mm].
    """

    def __init__(self, contour: str | Contour = "sector", law: str = "pdilc",
                 gains: str | Mapping[str, float] = "paper",
                 q_cutoff_hz: float = DEFAULT_Q_CUTOFF_HZ, q_order: int = DEFAULT_Q_ORDER, lead: int = DEFAULT_LEAD_SAMPLES,
                 ts_s: float = paper.TS_S, dx_floor_mm: float = DEFAULT_DX_FLOOR_MM) -> None:
        self.contour = make_contour(contour, ts_s=ts_s) if isinstance(contour, str) else contour
        self.law = law
        self.gains = resolve_gains(gains, self.contour.name, law)
        self.ts = ts_s
        self.lead = int(lead)
        self.dx_floor = dx_floor_mm
        n = self.contour.n_samples
        self.n = n
        self.t = np.arange(n) * ts_s
        self.ref = np.stack([self.contour.x_mm, self.contour.y_mm])  # (2, N)
        self.q_b, self.q_a = scipy.signal.butter(q_order, q_cutoff_hz, btype="low", fs=1.0 / ts_s)
        self.loops = []
        for (num, den), pid in ((PAPER_PLANT_X, PAPER_PID), (PAPER_PLANT_Y, PAPER_PID)):
            plant = control.c2d(control.tf(list(num), list(den)), ts_s, method="zoh")
            c0 = pid.kp + pid.ki * ts_s + pid.kd / ts_s
            c1 = -pid.kp - 2.0 * pid.kd / ts_s
            c2 = pid.kd / ts_s
            pid_tf = control.tf([c0, c1, c2], [1.0, -1.0, 0.0], ts_s)
            ref_loop = control.feedback(plant * pid_tf, 1)  # reference -> position
            ff_loop = control.feedback(plant, pid_tf)       # feedforward (V) -> position (mm)
            self.loops.append(control.append(control.ss(ref_loop), control.ss(ff_loop)))
        self.u = np.zeros((2, n))
        self.position = None
        self.trial = -1

    # ------------------------------------------------------------------ one trial
    def simulate(self, u: np.ndarray) -> np.ndarray:
        """Positions (2, N) [mm] for feedforward ``u`` (2, N) [V]: one forced_response per axis."""
        pos = np.empty((2, self.n))
        for ax in range(2):
            inputs = np.stack([self.ref[ax] - self.ref[ax, 0], u[ax]])
            out = control.forced_response(self.loops[ax], T=self.t, U=inputs).outputs  # (2, N)
            pos[ax] = self.ref[ax, 0] + out[0] + out[1]
        return pos

    def contour_rms_um(self, pos: np.ndarray) -> float:
        err = self.contour.contour_error_mm(pos[0], pos[1])
        return float(1e3 * np.sqrt(np.mean(err**2)))

    def reset(self) -> float:
        """Zero feedforward, trial 0 (PID only); returns its contour RMS [µm]."""
        self.u = np.zeros((2, self.n))
        self.position = self.simulate(self.u)
        self.trial = 0
        return self.contour_rms_um(self.position)

    def step(self) -> float:
        """Learning update from the last trial, Q-filter, the next trial; returns its contour RMS [µm]."""
        du = self.increment(self.position)
        raw = self.u + du
        new_u = np.stack([scipy.signal.filtfilt(self.q_b, self.q_a, raw[ax], method="gust") for ax in range(2)])
        if np.all(np.isfinite(new_u)) and np.max(np.abs(new_u)) < MAX_FEEDFORWARD_V:
            self.u = new_u
        self.position = self.simulate(self.u)
        self.trial += 1
        return self.contour_rms_um(self.position)

    # ------------------------------------------------------------------ the learning law, plainly
    def increment(self, pos: np.ndarray) -> np.ndarray:
        """Delta u (2, N) [V] before the Q-filter, from the positions of the last trial."""
        g, ts, n = self.gains, self.ts, self.n
        k = np.arange(n)
        k1 = np.clip(k + self.lead, 0, n - 1)      # k + lambda, clamped
        k0 = np.clip(k + self.lead - 1, 0, n - 1)  # k + lambda - 1, clamped
        ex = self.ref[0] - pos[0]
        ey = self.ref[1] - pos[1]
        du = np.empty((2, n))
        alpha_x = g["kp_x"] + g["ki_x"] * ts / 2 + g["kd_x"] / ts
        beta_x = g["ki_x"] * ts / 2 - g["kd_x"] / ts
        du[0] = alpha_x * ex[k1] + beta_x * ex[k0]
        if self.law == "pdilc":
            x = pos[0]
            ey_pos = self.contour.y_ref_of_x_mm(x) - pos[1]  # position-domain slave error (D6)
            dx = np.empty(n)
            dx[0] = 0.0
            dx[1:] = np.abs(x[1:] - x[:-1])
            dx = np.maximum(dx, self.dx_floor)[k1]
            alpha_y = g["kp_y"] + g["ki_y"] * dx / 2 + g["kd_y"] / dx
            beta_y = g["ki_y"] * dx / 2 - g["kd_y"] / dx
            du[1] = alpha_y * ey_pos[k1] + beta_y * ey_pos[k0]
        else:
            alpha_y = g["kp_y"] + g["ki_y"] * ts / 2 + g["kd_y"] / ts
            beta_y = g["ki_y"] * ts / 2 - g["kd_y"] / ts
            du[1] = alpha_y * ey[k1] + beta_y * ey[k0]
        if self.law == "ccilc":
            cx = np.sin(self.contour.tangent_rad)
            cy = np.cos(self.contour.tangent_rad)
            eps = -cx * ex + cy * ey  # Koren's tangent-line contour-error estimate
            alpha_c = g["kp_c"] + g["kd_c"] / ts
            beta_c = -g["kd_c"] / ts
            lc_eps = alpha_c * eps[k1] + beta_c * eps[k0]
            du[0] -= cx[k1] * lc_eps
            du[1] += cy[k1] * lc_eps
        return du


def dense_axis_matrix(ref: ReferenceTrial, axis: int) -> np.ndarray:
    """Dense N x N lifted ``M_i = Q (I - L_ii G_i)`` of one axis, built from dense matrices.

    Independent of :mod:`pdilc_gym.lifted`: the Markov parameters of the feedforward loop come
    from ``control.forced_response`` to a unit pulse, Q is ``filtfilt(..., method="gust")``
    applied to the columns of the identity, and the learning operator ``L_ii`` is written out as
    two shifted diagonals (PDILC's slave gains linearised about the reference master increment,
    as in the lifted analysis; CCILC's tangent coupling adds ``diag(c_out) L_c diag(c)``).
    """
    n, ts, g, lead = ref.n, ref.ts, ref.gains, ref.lead
    pulse = np.zeros((2, n))
    pulse[1, 0] = 1.0
    h = control.forced_response(ref.loops[axis], T=ref.t, U=pulse).outputs[1]  # feedforward -> position
    gmat = scipy.linalg.toeplitz(h, np.zeros(n))
    k = np.arange(n)
    k1 = np.clip(k + lead, 0, n - 1)
    k0 = np.clip(k + lead - 1, 0, n - 1)
    name = "x" if axis == 0 else "y"
    if ref.law == "pdilc" and axis == 1:
        xd = ref.ref[0]
        dx = np.empty(n)
        dx[0] = 0.0
        dx[1:] = np.abs(xd[1:] - xd[:-1])
        step = np.maximum(dx, ref.dx_floor)[k1]
    else:
        step = np.full(n, ts)
    alpha = g[f"kp_{name}"] + g[f"ki_{name}"] * step / 2 + g[f"kd_{name}"] / step
    beta = g[f"ki_{name}"] * step / 2 - g[f"kd_{name}"] / step
    lmat = np.zeros((n, n))
    lmat[k, k1] += alpha
    lmat[k, k0] += beta
    if ref.law == "ccilc":
        c = np.sin(ref.contour.tangent_rad) if axis == 0 else np.cos(ref.contour.tangent_rad)
        lc = np.zeros((n, n))
        lc[k, k1] += g["kp_c"] + g["kd_c"] / ts
        lc[k, k0] += -g["kd_c"] / ts
        lmat += c[k1][:, None] * lc * c[None, :]
    qmat = scipy.signal.filtfilt(ref.q_b, ref.q_a, np.eye(n), axis=0, method="gust")  # column i = Q e_i
    return qmat @ (np.eye(n) - lmat @ gmat)


def check_against_core(trials: int = 5, laws=("pdilc", "tdilc", "ccilc"), contour: str = "sector",
                       rtol: float = 1e-6, duration_s: float | None = None) -> dict:
    """Contour RMS per trial of :class:`ReferenceTrial` against :func:`pdilc_gym.ilc.run_ilc`.

    Both run the named contour (``duration_s`` shortens it; default the full 14 s, N = 2800) with
    Table 1's gains and the default Q-filter. Returns ``{"passed": bool, "rtol": rtol, "trials":
    trials, "n_samples": N, "laws": {law: largest relative difference}}``; ``passed`` when every
    law's largest relative difference over trials 0 to ``trials`` is at most ``rtol``.
    """
    shape = make_contour(contour) if duration_s is None else make_contour(contour, duration_s=duration_s)
    out = {"trials": int(trials), "contour": contour, "n_samples": shape.n_samples, "rtol": rtol, "laws": {}}
    for law in laws:
        ref = ReferenceTrial(shape, law)
        mine = [ref.reset()] + [ref.step() for _ in range(trials)]
        core = run_ilc(shape, law, "paper", trials=trials, q_filter=QFilter()).contour_rms_um
        mine = np.asarray(mine)
        if core.shape != mine.shape:
            out["laws"][law] = float("inf")
            continue
        out["laws"][law] = float(np.max(np.abs(mine - core) / np.abs(core)))
    out["passed"] = bool(all(v <= rtol for v in out["laws"].values()))
    return out
