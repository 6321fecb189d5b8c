"""Compiled per-sample loops (numba) for the parts of a trial that cannot be vectorised.

The nonlinear stage loop (encoder quantisation, measurement noise and actuator saturation inside
the feedback loop) is a recurrence over samples; it runs here, one independent lane per batch
member and axis. Serial on purpose: numba's parallel thread pool spin-waits and cost 16 ms per
call at batch 1 on the benchmark machine (docs/PERFORMANCE.md). Compiled on first use and cached on disk.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, fastmath=False)
def simulate_loop(a_mat, b_vec, c_vec, x0, u_hold, pid, ts, ref, u_ff, noise, res_mm, sat):  # pragma: no cover - compiled
    """Closed-loop trial with the sensor and actuator nonlinearities, absolute coordinates.

    Parameters (B batch, n plant order, N samples)
    ----------
    a_mat (B, 2, n, n), b_vec (B, 2, n), c_vec (B, 2, n) : discrete plant per lane (D = 0)
    x0 (B, 2, n) : equilibrium state holding the start position
    u_hold (B, 2) : voltage that holds the start position [V]
    pid (B, 2, 3) : kp, ki, kd per lane
    ts : sample time [s]
    ref, u_ff, noise (B, 2, N) : reference [mm], feedforward [V], measurement noise [mm]
    res_mm : encoder resolution [mm] (0: ideal); sat : actuator limit [V] (inf: none)

    Returns position (B, 2, N) [mm], measured (B, 2, N) [mm], voltage (B, 2, N) [V].
    """
    batch = ref.shape[0]
    n_samples = ref.shape[2]
    order = a_mat.shape[2]
    pos = np.empty_like(ref)
    meas = np.empty_like(ref)
    volt = np.empty_like(ref)
    for lane in range(batch * 2):
        i = lane // 2
        ax = lane % 2
        x = x0[i, ax].copy()
        xn = np.empty(order)
        kp = pid[i, ax, 0]
        ki = pid[i, ax, 1]
        kd = pid[i, ax, 2]
        integ = 0.0
        e_prev = 0.0
        for k in range(n_samples):
            y = 0.0
            for s in range(order):
                y += c_vec[i, ax, s] * x[s]
            m = y + noise[i, ax, k]
            if res_mm > 0.0:
                m = np.round(m / res_mm) * res_mm
            e = ref[i, ax, k] - m
            integ += e
            v = u_hold[i, ax] + kp * e + ki * ts * integ + kd * (e - e_prev) / ts + u_ff[i, ax, k]
            e_prev = e
            if v > sat:
                v = sat
            elif v < -sat:
                v = -sat
            pos[i, ax, k] = y
            meas[i, ax, k] = m
            volt[i, ax, k] = v
            for r in range(order):
                acc = b_vec[i, ax, r] * v
                for s in range(order):
                    acc += a_mat[i, ax, r, s] * x[s]
                xn[r] = acc
            for r in range(order):
                x[r] = xn[r]
    return pos, meas, volt
