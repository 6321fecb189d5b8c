"""Compiled per-sample loops (numba) for the parts of a trial that cannot be vectorised, and the
compiled fast path of the linear ILC trial.

The nonlinear stage loop (encoder quantisation, measurement noise and actuator saturation inside
the feedback loop) is a recurrence over samples; it runs here (:func:`simulate_loop`), one
independent lane per batch member and axis (a second-order plant's lanes of two members in one loop,
:func:`_lane2_quad`: the latency of one lane's recurrence hides the others', the same numbers).

The fast path of :class:`pdilc_gym.ilc.ILCBatch` is three kernels, each over the batch members it
is given (and ``_step_linear``, the three fused in one pass per member on a linear stage;
``_step_nonlinear``, the update, the nonlinear loop and the metrics fused on a nonlinear one). Callers
use them through :mod:`pdilc_gym._kernel_api` (named tuples of the inputs, no positional tuples):

``update``
    learning increment (the law's ``increment``, :mod:`pdilc_gym.laws`), Q-filter
    (:meth:`pdilc_gym.qfilters.QOperator.apply`) and the finite check of ``ILCBatch.step``.
``trial``
    linear trial simulation (reference response + ``lfilter(ff_b, cl_a, u)`` + start point, as
    :meth:`pdilc_gym.stage.Stage.simulate` on a linear stage).
``metrics``
    exact contour error (:meth:`pdilc_gym.contours.Contour.contour_error_mm`), learning errors
    (the law's ``errors``) and axis errors, for contours whose segments are lines, arcs, parabolas
    and monotone-x polylines with polynomial pieces (splines ``y = S(x)``; geometry from
    :meth:`pdilc_gym.contours.Contour.kernel_geometry`, distances in :mod:`pdilc_gym._kernels_geometry`).

The numpy implementation stays the reference; these kernels agree with it to rounding (about
1e-9 relative over a run; ``tests/test_kernels.py``).

Threads: every kernel is serial over the members it is given and releases the GIL
(``nogil=True``); a member's work touches only that member's rows. Large batches are spread over
threads by :func:`pdilc_gym._kernel_api.run_tasks`, which hands disjoint member subsets to the
same compiled drivers on a small Python thread pool, so a member's result is bit for bit the same
whatever the split (``tests/test_kernels.py``). Not numba's ``prange``: the threading layers
available here are ``omp`` (the default's choice; no TBB) and ``workqueue``, and ``omp``'s
workers spin-wait after each parallel region: on the shared 2-core benchmark machine under load a
``prange`` driver of the fused linear step was 5 to 25x slower than the serial one at batches 1
to 8 and slower at 64 (and cost 16 ms per call at batch 1 in an earlier measurement); with
``OMP_WAIT_POLICY=passive`` or the ``workqueue`` layer it was about even, but both are process-wide
settings. Idle Python workers sleep on a lock. Compiled on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from pdilc_gym._kernels_geometry import (  # noqa: F401  (re-exported: segment codes and the row layout)
    ARC,
    LINE,
    MONO,
    MONO_CHUNK,
    N_PARAMS,
    PARA,
    _contour_d2_into,
    _contour_error_into,
    _y_ref_into,
    mono_row,
)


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
    pos = np.empty_like(ref)
    meas = np.empty_like(ref)
    volt = np.empty_like(ref)
    simulate_members(np.arange(ref.shape[0]), a_mat, b_vec, c_vec, x0, u_hold, pid, ts, ref, u_ff, noise, res_mm, sat,
                     pos, meas, volt)
    return pos, meas, volt


@numba.njit(cache=True, fastmath=False, nogil=True)
def simulate_members(members, a_mat, b_vec, c_vec, x0, u_hold, pid, ts, ref, u_ff, noise, res_mm, sat, pos, meas,
                     volt):  # pragma: no cover - compiled
    """:func:`simulate_loop` of the batch members ``members`` (int64), written into their rows of
    ``pos``, ``meas``, ``volt`` (B, 2, N); the other rows are not touched. Second-order plants take
    a loop with the state in registers (the same operations in the same order: the same numbers)."""
    xn = np.empty(a_mat.shape[2])
    j = 0
    while j < members.size:
        k = _group_size(members, j, a_mat)
        _simulate_group(members, j, k, a_mat, b_vec, c_vec, x0, u_hold, pid, ts, ref, u_ff, noise, res_mm, sat, pos,
                        meas, volt, xn)
        j += k


@numba.njit(cache=True, fastmath=False, inline="always")
def _group_size(members, j, a_mat):
    """How many members from ``members[j]`` one loop simulates: two on a second-order plant
    (:func:`_lane2_quad`) while two are left, else one"""
    return 2 if a_mat.shape[2] == 2 and j + 1 < members.size else 1


@numba.njit(cache=True, fastmath=False)
def _simulate_group(members, j, k, a_mat, b_vec, c_vec, x0, u_hold, pid, ts, ref, u_ff, noise, res_mm, sat, pos, meas,
                    volt, xn):
    """The nonlinear trial of ``members[j:j + k]`` (k from :func:`_group_size`): two members' lanes in one loop, or
    one member's (the same numbers either way)"""
    if k == 2:
        _lane2_quad(members[j], members[j + 1], a_mat, b_vec, c_vec, x0, u_hold, pid, ts, ref, u_ff, noise, res_mm, sat,
                    pos, meas, volt)
    else:
        _simulate_member(members[j], a_mat, b_vec, c_vec, x0, u_hold, pid, ts, ref, u_ff, noise, res_mm, sat, pos, meas,
                         volt, xn)


@numba.njit(cache=True, fastmath=False)
def _simulate_member(i, a_mat, b_vec, c_vec, x0, u_hold, pid, ts, ref, u_ff, noise, res_mm, sat, pos, meas, volt, xn):
    """The nonlinear trial of member ``i`` (both axes; ``xn``: scratch of the plant order)."""
    if a_mat.shape[2] == 2:
        _lane2_pair(i, a_mat, b_vec, c_vec, x0, u_hold, pid, ts, ref, u_ff, noise, res_mm, sat, pos, meas, volt)
        return
    for ax in range(2):
        _lane(i, ax, a_mat, b_vec, c_vec, x0, u_hold, pid, ts, ref, u_ff, noise, res_mm, sat, pos, meas, volt, xn)


@numba.njit(cache=True, fastmath=False, inline="always")
def _feedback_sample(y, k, i, ax, noise, ref, u_ff, res_mm, hold, kp, ki, kd, ts, sat, integ, e_prev):
    """One sample of the feedback loop, shared by :func:`_lane`, :func:`_lane2_pair` and :func:`_lane2_quad`: the measurement
    (noise, then the encoder's quantisation), the PID voltage plus the feedforward, saturated.
    Returns ``(measured, error, integral, voltage)``; the error is the next sample's ``e_prev``."""
    m = y + noise[i, ax, k]
    if res_mm > 0.0:
        m = np.round(m / res_mm) * res_mm
    e = ref[i, ax, k] - m
    integ += e
    v = hold + kp * e + ki * ts * integ + kd * (e - e_prev) / ts + u_ff[i, ax, k]
    if v > sat:
        v = sat
    elif v < -sat:
        v = -sat
    return m, e, integ, v


@numba.njit(cache=True, fastmath=False, inline="always")
def _lane(i, ax, a_mat, b_vec, c_vec, x0, u_hold, pid, ts, ref, u_ff, noise, res_mm, sat, pos, meas, volt, xn):
    n_samples = ref.shape[2]
    order = a_mat.shape[2]
    x = x0[i, ax].copy()
    kp = pid[i, ax, 0]
    ki = pid[i, ax, 1]
    kd = pid[i, ax, 2]
    integ = 0.0
    e_prev = 0.0
    for k in range(n_samples):
        y = 0.0
        for s in range(order):
            y += c_vec[i, ax, s] * x[s]
        m, e_prev, integ, v = _feedback_sample(y, k, i, ax, noise, ref, u_ff, res_mm, u_hold[i, ax], kp, ki, kd, ts,
                                               sat, integ, e_prev)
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


@numba.njit(cache=True, fastmath=False, inline="always")
def _lane2_pair(i, a_mat, b_vec, c_vec, x0, u_hold, pid, ts, ref, u_ff, noise, res_mm, sat, pos, meas, volt):
    """:func:`_lane` of a second-order plant for both axes in one loop over the samples, the state in
    registers: each axis's operations as there, in the same order (the same numbers); the two
    independent feedback loops overlap in the CPU (about a fifth faster than one axis after the other)"""
    n_samples = ref.shape[2]
    cx0, cx1, bx0, bx1, ax00, ax01, ax10, ax11, sx0, sx1, hx, kpx, kix, kdx = _axis2(i, 0, a_mat, b_vec, c_vec, x0, u_hold, pid)
    cy0, cy1, by0, by1, ay00, ay01, ay10, ay11, sy0, sy1, hy, kpy, kiy, kdy = _axis2(i, 1, a_mat, b_vec, c_vec, x0, u_hold, pid)
    ix = iy = ex = ey = 0.0
    for k in range(n_samples):
        yx = _output2(cx0, cx1, sx0, sx1)
        yy = _output2(cy0, cy1, sy0, sy1)
        mx, ex, ix, vx = _feedback_sample(yx, k, i, 0, noise, ref, u_ff, res_mm, hx, kpx, kix, kdx, ts, sat, ix, ex)
        my, ey, iy, vy = _feedback_sample(yy, k, i, 1, noise, ref, u_ff, res_mm, hy, kpy, kiy, kdy, ts, sat, iy, ey)
        pos[i, 0, k] = yx
        meas[i, 0, k] = mx
        volt[i, 0, k] = vx
        pos[i, 1, k] = yy
        meas[i, 1, k] = my
        volt[i, 1, k] = vy
        sx0, sx1 = _next_state2(bx0, bx1, ax00, ax01, ax10, ax11, sx0, sx1, vx)
        sy0, sy1 = _next_state2(by0, by1, ay00, ay01, ay10, ay11, sy0, sy1, vy)


@numba.njit(cache=True, fastmath=False)
def _lane2_quad(i, j, a_mat, b_vec, c_vec, x0, u_hold, pid, ts, ref, u_ff, noise, res_mm, sat, pos, meas, volt):
    """:func:`_lane2_pair` of members ``i`` and ``j`` in one loop over the samples: each lane's operations as
    there (the same numbers); four independent feedback loops fill the CPU's pipelines (on this machine a
    member's lanes in 0.65 of the time of two calls in a small loop, 0.8 in the env's batch of 64)"""
    n_samples = ref.shape[2]
    cx0, cx1, bx0, bx1, ax00, ax01, ax10, ax11, sx0, sx1, hx, kpx, kix, kdx = _axis2(i, 0, a_mat, b_vec, c_vec, x0, u_hold, pid)
    cy0, cy1, by0, by1, ay00, ay01, ay10, ay11, sy0, sy1, hy, kpy, kiy, kdy = _axis2(i, 1, a_mat, b_vec, c_vec, x0, u_hold, pid)
    Cx0, Cx1, Bx0, Bx1, Ax00, Ax01, Ax10, Ax11, Sx0, Sx1, Hx, Kpx, Kix, Kdx = _axis2(j, 0, a_mat, b_vec, c_vec, x0, u_hold, pid)
    Cy0, Cy1, By0, By1, Ay00, Ay01, Ay10, Ay11, Sy0, Sy1, Hy, Kpy, Kiy, Kdy = _axis2(j, 1, a_mat, b_vec, c_vec, x0, u_hold, pid)
    ix = iy = ex = ey = Ix = Iy = Ex = Ey = 0.0
    for k in range(n_samples):
        yx = _output2(cx0, cx1, sx0, sx1)
        yy = _output2(cy0, cy1, sy0, sy1)
        Yx = _output2(Cx0, Cx1, Sx0, Sx1)
        Yy = _output2(Cy0, Cy1, Sy0, Sy1)
        mx, ex, ix, vx = _feedback_sample(yx, k, i, 0, noise, ref, u_ff, res_mm, hx, kpx, kix, kdx, ts, sat, ix, ex)
        my, ey, iy, vy = _feedback_sample(yy, k, i, 1, noise, ref, u_ff, res_mm, hy, kpy, kiy, kdy, ts, sat, iy, ey)
        Mx, Ex, Ix, Vx = _feedback_sample(Yx, k, j, 0, noise, ref, u_ff, res_mm, Hx, Kpx, Kix, Kdx, ts, sat, Ix, Ex)
        My, Ey, Iy, Vy = _feedback_sample(Yy, k, j, 1, noise, ref, u_ff, res_mm, Hy, Kpy, Kiy, Kdy, ts, sat, Iy, Ey)
        pos[i, 0, k], meas[i, 0, k], volt[i, 0, k] = yx, mx, vx
        pos[i, 1, k], meas[i, 1, k], volt[i, 1, k] = yy, my, vy
        pos[j, 0, k], meas[j, 0, k], volt[j, 0, k] = Yx, Mx, Vx
        pos[j, 1, k], meas[j, 1, k], volt[j, 1, k] = Yy, My, Vy
        sx0, sx1 = _next_state2(bx0, bx1, ax00, ax01, ax10, ax11, sx0, sx1, vx)
        sy0, sy1 = _next_state2(by0, by1, ay00, ay01, ay10, ay11, sy0, sy1, vy)
        Sx0, Sx1 = _next_state2(Bx0, Bx1, Ax00, Ax01, Ax10, Ax11, Sx0, Sx1, Vx)
        Sy0, Sy1 = _next_state2(By0, By1, Ay00, Ay01, Ay10, Ay11, Sy0, Sy1, Vy)


@numba.njit(cache=True, fastmath=False, inline="always")
def _axis2(i, ax, a_mat, b_vec, c_vec, x0, u_hold, pid):
    """member i's axis ``ax`` of a second-order plant as scalars: C, B, A (row-major), the start state, the
    holding voltage and kp, ki, kd"""
    return (c_vec[i, ax, 0], c_vec[i, ax, 1], b_vec[i, ax, 0], b_vec[i, ax, 1], a_mat[i, ax, 0, 0], a_mat[i, ax, 0, 1],
            a_mat[i, ax, 1, 0], a_mat[i, ax, 1, 1], x0[i, ax, 0], x0[i, ax, 1], u_hold[i, ax], pid[i, ax, 0],
            pid[i, ax, 1], pid[i, ax, 2])


@numba.njit(cache=True, fastmath=False, inline="always")
def _output2(c0, c1, s0, s1):
    """y = C x of a second-order lane, as :func:`_lane` sums it"""
    y = 0.0
    y += c0 * s0
    y += c1 * s1
    return y


@numba.njit(cache=True, fastmath=False, inline="always")
def _next_state2(b0, b1, a00, a01, a10, a11, s0, s1, v):
    """x' = B v + A x of a second-order lane, as :func:`_lane` sums it"""
    n0 = b0 * v
    n0 += a00 * s0
    n0 += a01 * s1
    n1 = b1 * v
    n1 += a10 * s0
    n1 += a11 * s1
    return n0, n1


#: Law codes of the update kernel (each law's ``kernel_code``, :mod:`pdilc_gym.laws`): the
#: position-domain law, the time-domain law, and the cross-coupled law with tangent or circular gains.
LAW_PDILC, LAW_TDILC, LAW_CCILC_TANGENT, LAW_CCILC_CIRCULAR = 0, 1, 2, 3


# The filter loops below are ordinary compiled functions, called once per pass (not per sample), so a call
# costs nothing measurable. They are not numba-inlined (inline="always") on purpose: inlined, numba typed
# them again at each of their call sites, and that took about half of the first-use compile time of a
# fresh clone (26 s -> 13 s; benchmarks/compile_time.py). The results are the same operations, bit for bit.
@numba.njit(cache=True, fastmath=False)
def _iir_generic(b, a, x, y, reverse):
    n = x.size
    m = a.size
    z = np.zeros(m)
    for kk in range(n):
        k = n - 1 - kk if reverse else kk
        xk = x[k]
        yk = z[0] + b[0] * xk
        for j in range(m - 2):
            z[j] = z[j + 1] + b[j + 1] * xk - a[j + 1] * yk
        z[m - 2] = b[m - 1] * xk - a[m - 1] * yk
        y[k] = yk


@numba.njit(cache=True, fastmath=False)
def _iir4(b, a, x, y, reverse):
    """order 3 (4 coefficients), state in registers"""
    n = x.size
    b0, b1, b2, b3 = b[0], b[1], b[2], b[3]
    a1, a2, a3 = a[1], a[2], a[3]
    z0 = 0.0
    z1 = 0.0
    z2 = 0.0
    for kk in range(n):
        k = n - 1 - kk if reverse else kk
        xk = x[k]
        yk = z0 + b0 * xk
        z0 = z1 + b1 * xk - a1 * yk
        z1 = z2 + b2 * xk - a2 * yk
        z2 = b3 * xk - a3 * yk
        y[k] = yk


@numba.njit(cache=True, fastmath=False)
def _iir5(b, a, x, y, reverse):
    """order 4 (5 coefficients), state in registers"""
    n = x.size
    b0, b1, b2, b3, b4 = b[0], b[1], b[2], b[3], b[4]
    a1, a2, a3, a4 = a[1], a[2], a[3], a[4]
    z0 = 0.0
    z1 = 0.0
    z2 = 0.0
    z3 = 0.0
    for kk in range(n):
        k = n - 1 - kk if reverse else kk
        xk = x[k]
        yk = z0 + b0 * xk
        z0 = z1 + b1 * xk - a1 * yk
        z1 = z2 + b2 * xk - a2 * yk
        z2 = z3 + b3 * xk - a3 * yk
        z3 = b4 * xk - a4 * yk
        y[k] = yk


@numba.njit(cache=True, fastmath=False)
def _iir(b, a, x, y, reverse):
    """scipy.signal.lfilter (direct form II transposed), zero initial state; a[0] == 1."""
    if a.size == 4 and b.size == 4:
        _iir4(b, a, x, y, reverse)
    elif a.size == 5 and b.size == 5:
        _iir5(b, a, x, y, reverse)
    else:
        _iir_generic(b, a, x, y, reverse)


@numba.njit(cache=True, fastmath=False)
def _iir4_pair(b, a, c, d, x, xx, y, yy, reverse):
    """two order-3 DF2T filters (b,a) on x -> y and (c,d) on xx -> yy, interleaved"""
    n = x.size
    b0, b1, b2, b3 = b[0], b[1], b[2], b[3]
    a1, a2, a3 = a[1], a[2], a[3]
    c0, c1, c2, c3 = c[0], c[1], c[2], c[3]
    d1, d2, d3 = d[1], d[2], d[3]
    z0 = 0.0
    z1 = 0.0
    z2 = 0.0
    w0 = 0.0
    w1 = 0.0
    w2 = 0.0
    for kk in range(n):
        k = n - 1 - kk if reverse else kk
        xk = x[k]
        vk = xx[k]
        yk = z0 + b0 * xk
        uk = w0 + c0 * vk
        z0 = z1 + b1 * xk - a1 * yk
        w0 = w1 + c1 * vk - d1 * uk
        z1 = z2 + b2 * xk - a2 * yk
        w1 = w2 + c2 * vk - d2 * uk
        z2 = b3 * xk - a3 * yk
        w2 = c3 * vk - d3 * uk
        y[k] = yk
        yy[k] = uk


@numba.njit(cache=True, fastmath=False)
def _iir5_pair(b, a, c, d, x, xx, y, yy, reverse):
    n = x.size
    b0, b1, b2, b3, b4 = b[0], b[1], b[2], b[3], b[4]
    a1, a2, a3, a4 = a[1], a[2], a[3], a[4]
    c0, c1, c2, c3, c4 = c[0], c[1], c[2], c[3], c[4]
    d1, d2, d3, d4 = d[1], d[2], d[3], d[4]
    z0 = 0.0
    z1 = 0.0
    z2 = 0.0
    z3 = 0.0
    w0 = 0.0
    w1 = 0.0
    w2 = 0.0
    w3 = 0.0
    for kk in range(n):
        k = n - 1 - kk if reverse else kk
        xk = x[k]
        vk = xx[k]
        yk = z0 + b0 * xk
        uk = w0 + c0 * vk
        z0 = z1 + b1 * xk - a1 * yk
        w0 = w1 + c1 * vk - d1 * uk
        z1 = z2 + b2 * xk - a2 * yk
        w1 = w2 + c2 * vk - d2 * uk
        z2 = z3 + b3 * xk - a3 * yk
        w2 = w3 + c3 * vk - d3 * uk
        z3 = b4 * xk - a4 * yk
        w3 = c4 * vk - d4 * uk
        y[k] = yk
        yy[k] = uk


@numba.njit(cache=True, fastmath=False)
def _iir_pair(b, a, c, d, x, xx, y, yy, reverse):
    if a.size == 4 and b.size == 4 and c.size == 4 and d.size == 4:
        _iir4_pair(b, a, c, d, x, xx, y, yy, reverse)
    elif a.size == 5 and b.size == 5 and c.size == 5 and d.size == 5:
        _iir5_pair(b, a, c, d, x, xx, y, yy, reverse)
    else:
        _iir(b, a, x, y, reverse)
        _iir(c, d, xx, yy, reverse)


@numba.njit(cache=True, fastmath=False)
def _sos_generic(sos, x, y, reverse):
    """scipy.signal.sosfilt (its loop: direct form II transposed per section), zero initial state."""
    n = x.size
    m = sos.shape[0]
    z = np.zeros((m, 2))
    for kk in range(n):
        k = n - 1 - kk if reverse else kk
        x_cur = x[k]
        for s in range(m):
            x_new = sos[s, 0] * x_cur + z[s, 0]
            z[s, 0] = sos[s, 1] * x_cur - sos[s, 4] * x_new + z[s, 1]
            z[s, 1] = sos[s, 2] * x_cur - sos[s, 5] * x_new
            x_cur = x_new
        y[k] = x_cur


@numba.njit(cache=True, fastmath=False)
def _sos2_pair(sos, x, xx, y, yy, reverse):
    """two sections (orders 3 and 4) on x -> y and xx -> yy, interleaved, state in registers;
    the operations of scipy.signal.sosfilt in its order"""
    n = x.size
    b00, b01, b02, a01, a02 = sos[0, 0], sos[0, 1], sos[0, 2], sos[0, 4], sos[0, 5]
    b10, b11, b12, a11, a12 = sos[1, 0], sos[1, 1], sos[1, 2], sos[1, 4], sos[1, 5]
    z00 = 0.0
    z01 = 0.0
    z10 = 0.0
    z11 = 0.0
    w00 = 0.0
    w01 = 0.0
    w10 = 0.0
    w11 = 0.0
    for kk in range(n):
        k = n - 1 - kk if reverse else kk
        xc = x[k]
        vc = xx[k]
        xn = b00 * xc + z00
        vn = b00 * vc + w00
        z00 = b01 * xc - a01 * xn + z01
        w00 = b01 * vc - a01 * vn + w01
        z01 = b02 * xc - a02 * xn
        w01 = b02 * vc - a02 * vn
        xc = xn
        vc = vn
        xn = b10 * xc + z10
        vn = b10 * vc + w10
        z10 = b11 * xc - a11 * xn + z11
        w10 = b11 * vc - a11 * vn + w11
        z11 = b12 * xc - a12 * xn
        w11 = b12 * vc - a12 * vn
        y[k] = xn
        yy[k] = vn


@numba.njit(cache=True, fastmath=False)
def _sos_pair(sos, x, xx, y, yy, reverse):
    """scipy.signal.sosfilt of x -> y and xx -> yy (the same sections), zero initial state."""
    if sos.shape[0] == 2:
        _sos2_pair(sos, x, xx, y, yy, reverse)
    else:
        _sos_generic(sos, x, y, reverse)
        _sos_generic(sos, xx, yy, reverse)


@numba.njit(cache=True, fastmath={"reassoc", "contract"})
def _lowrank_add(UT, V, x, y, xx, yy):
    """y += U (V x) and yy += U (V xx), U given transposed (r, N); reassociated dot products (SIMD), both
    signals in one pass over each row of V and of U^T (each signal's operations as alone)."""
    r = V.shape[0]
    n = x.size
    for j in range(r):
        s = 0.0
        ss = 0.0
        for k in range(n):
            s += V[j, k] * x[k]
            ss += V[j, k] * xx[k]
        for k in range(n):
            y[k] += UT[j, k] * s
            yy[k] += UT[j, k] * ss


# one fused numba loop over the samples for every law and Q-filter mode: splitting it into helper
# kernels would add a call per sample to the compiled hot path, so the branch count is accepted here
@numba.njit(cache=True, fastmath=False)
def _update_member(i, law, g, lead, ts, dx_floor, u, meas, learn, sin_t, cos_t, kappa, qmode, qb, qa, qUT,  # noqa: C901
                   qV, qsos, max_ff, new_u, finite, raw, tmp):
    n = u.shape[2]
    kp_x, ki_x, kd_x, kp_y, ki_y, kd_y = g[i, 0], g[i, 1], g[i, 2], g[i, 3], g[i, 4], g[i, 5]
    ax_ = kp_x + 0.5 * ts * ki_x + kd_x / ts
    bx_ = 0.5 * ts * ki_x - kd_x / ts
    ay_ = kp_y + 0.5 * ts * ki_y + kd_y / ts
    by_ = 0.5 * ts * ki_y - kd_y / ts
    ac = 0.0
    bc = 0.0
    if law >= 2:
        ac = g[i, 6] + g[i, 7] / ts
        bc = -g[i, 7] / ts
    ld = lead[i]
    for k in range(n):
        k1 = min(max(k + ld, 0), n - 1)
        k0 = min(max(k + ld - 1, 0), n - 1)
        ex1 = learn[i, 0, k1]
        ex0 = learn[i, 0, k0]
        ey1 = learn[i, 1, k1]
        ey0 = learn[i, 1, k0]
        rx = u[i, 0, k] + (ax_ * ex1 + bx_ * ex0)
        if law == 0:
            dx = 0.0 if k1 == 0 else abs(meas[i, 0, k1] - meas[i, 0, k1 - 1])
            dx = max(dx, dx_floor)
            ry = u[i, 1, k] + ((kp_y + 0.5 * dx * ki_y + kd_y / dx) * ey1 + (0.5 * dx * ki_y - kd_y / dx) * ey0)
        else:
            ry = u[i, 1, k] + (ay_ * ey1 + by_ * ey0)
        if law >= 2:
            cx1 = sin_t[k1]
            cy1 = cos_t[k1]
            cx0 = sin_t[k0]
            cy0 = cos_t[k0]
            if law == 3:
                cx1 -= 0.5 * kappa[k1] * ex1
                cy1 += 0.5 * kappa[k1] * ey1
                cx0 -= 0.5 * kappa[k0] * ex0
                cy0 += 0.5 * kappa[k0] * ey0
            lc = ac * (-cx1 * ex1 + cy1 * ey1) + bc * (-cx0 * ex0 + cy0 * ey0)
            rx -= cx1 * lc
            ry += cy1 * lc
        raw[0, k] = rx
        raw[1, k] = ry
    if qmode == 0:
        for ax in range(2):
            for k in range(n):
                new_u[i, ax, k] = raw[ax, k]
    elif qmode == 1:
        _iir_pair(qb, qa, qb, qa, raw[0], raw[1], new_u[i, 0], new_u[i, 1], False)
    elif qmode == 2:
        _iir_pair(qb, qa, qb, qa, raw[0], raw[1], tmp[0], tmp[1], False)
        _iir_pair(qb, qa, qb, qa, tmp[0], tmp[1], new_u[i, 0], new_u[i, 1], True)
        _lowrank_add(qUT, qV, raw[0], new_u[i, 0], raw[1], new_u[i, 1])
    else:  # zero-phase on second-order sections
        _sos_pair(qsos, raw[0], raw[1], tmp[0], tmp[1], False)
        _sos_pair(qsos, tmp[0], tmp[1], new_u[i, 0], new_u[i, 1], True)
        _lowrank_add(qUT, qV, raw[0], new_u[i, 0], raw[1], new_u[i, 1])
    ok = True
    big = 0.0
    for ax in range(2):
        for k in range(n):
            s = new_u[i, ax, k]
            if not math.isfinite(s):
                ok = False
            elif abs(s) > big:
                big = abs(s)
    finite[i] = ok and big < max_ff
    if not finite[i]:
        for ax in range(2):
            for k in range(n):
                new_u[i, ax, k] = u[i, ax, k]


@numba.njit(cache=True, fastmath=False)
def _trial_member(i, u, refresp, ref0, ffb, cla, pos, tmp):
    n = u.shape[2]
    _iir_pair(ffb[i, 0], cla[i, 0], ffb[i, 1], cla[i, 1], u[i, 0], u[i, 1], tmp[0], tmp[1], False)
    for ax in range(2):
        r0 = ref0[i, ax]
        for k in range(n):
            pos[i, ax, k] = refresp[i, ax, k] + tmp[ax, k] + r0


@numba.njit(cache=True, fastmath=False)
def _metrics_member(i, pdilc, stype, spar, aux, aux_start, seg_start, seg_stop, ref, pos, meas, ce, learn, axerr,
                    stats):
    n = pos.shape[2]
    _contour_d2_into(stype, spar, aux, aux_start, pos[i, 0], pos[i, 1], ce[i])
    # one pass for the root of the contour error, the axis and learning errors and the trial's sums
    # (pdilc_gym.trial.STATS_FIELDS): sum ce^2, max ce (NaN if any sample is NaN, as numpy's max), sum of
    # each axis error^2; each sum in sample order, as separate loops would take it (the same numbers),
    # the independent sums overlapping in the CPU
    ss = 0.0
    peak = math.sqrt(ce[i, 0])
    nan = False
    sa0 = 0.0
    sa1 = 0.0
    for k in range(n):
        v = math.sqrt(ce[i, k])
        ce[i, k] = v
        ss += v * v
        if v != v:
            nan = True
        elif v > peak:
            peak = v
        d0 = ref[0, k] - pos[i, 0, k]
        d1 = ref[1, k] - pos[i, 1, k]
        axerr[i, 0, k] = d0
        axerr[i, 1, k] = d1
        sa0 += d0 * d0
        sa1 += d1 * d1
        learn[i, 0, k] = ref[0, k] - meas[i, 0, k]
        if not pdilc:
            learn[i, 1, k] = ref[1, k] - meas[i, 1, k]
    stats[i, 0] = ss
    stats[i, 1] = np.nan if nan else peak
    stats[i, 2] = sa0
    stats[i, 3] = sa1
    if pdilc:
        _y_ref_into(stype, spar, aux, aux_start, seg_start, seg_stop, meas[i, 0], meas[i, 1], learn[i, 1])


# ---- compiled drivers: serial over their members, GIL released (threads: see the module notes)
@numba.njit(cache=True, fastmath=False, nogil=True)
def _update(members, law, g, lead, ts, dx_floor, u, meas, learn, sin_t, cos_t, kappa, qmode, qb, qa, qUT, qV,
            qsos, max_ff, new_u, finite):  # pragma: no cover - compiled
    n = u.shape[2]
    raw = np.empty((2, n))
    tmp = np.empty((2, n))
    for j in range(members.size):
        _update_member(members[j], law, g, lead, ts, dx_floor, u, meas, learn, sin_t, cos_t, kappa, qmode, qb, qa,
                       qUT, qV, qsos, max_ff, new_u, finite, raw, tmp)


@numba.njit(cache=True, fastmath=False, nogil=True)
def _trial(members, u, refresp, ref0, ffb, cla, pos):  # pragma: no cover - compiled
    tmp = np.empty((2, u.shape[2]))
    for j in range(members.size):
        _trial_member(members[j], u, refresp, ref0, ffb, cla, pos, tmp)


@numba.njit(cache=True, fastmath=False, nogil=True)
def _metrics(members, pdilc, stype, spar, aux, aux_start, seg_start, seg_stop, ref, pos, meas, ce, learn,
             axerr, stats):  # pragma: no cover
    for j in range(members.size):
        _metrics_member(members[j], pdilc, stype, spar, aux, aux_start, seg_start, seg_stop, ref, pos, meas, ce, learn,
                        axerr, stats)


@numba.njit(cache=True, fastmath=False, nogil=True)
def _step_linear(members, law, g, lead, ts, dx_floor, u, meas, learn, sin_t, cos_t, kappa, qmode, qb, qa, qUT, qV,
                 qsos, max_ff, new_u, finite, refresp, ref0, ffb, cla, pdilc, stype, spar, aux, aux_start, seg_start,
                 seg_stop, ref, pos, ce, learn_out, axerr, stats):  # pragma: no cover - compiled
    n = u.shape[2]
    raw = np.empty((2, n))
    tmp = np.empty((2, n))
    for j in range(members.size):
        i = members[j]
        _update_member(i, law, g, lead, ts, dx_floor, u, meas, learn, sin_t, cos_t, kappa, qmode, qb, qa,
                       qUT, qV, qsos, max_ff, new_u, finite, raw, tmp)
        _trial_member(i, new_u, refresp, ref0, ffb, cla, pos, tmp)
        _metrics_member(i, pdilc, stype, spar, aux, aux_start, seg_start, seg_stop, ref, pos, pos, ce, learn_out, axerr,
                        stats)


@numba.njit(cache=True, fastmath=False, nogil=True)
def _step_nonlinear(members, law, g, lead, ts, dx_floor, u, meas, learn, sin_t, cos_t, kappa, qmode, qb, qa, qUT, qV,
                    qsos, max_ff, new_u, finite, a_mat, b_vec, c_vec, x0, u_hold, pid, ref_b, noise, res_mm, sat, volt,
                    pdilc, stype, spar, aux, aux_start, seg_start, seg_stop, ref, pos, meas_out, ce, learn_out, axerr,
                    stats):  # pragma: no cover - compiled
    """The nonlinear stage's step, one compiled pass per member (per two members on a second-order plant):
    :func:`_update`, :func:`simulate_members` (reference ``ref_b`` (B, 2, N), the new feedforward) and
    :func:`_metrics`, each member's operations as there."""
    n = u.shape[2]
    raw = np.empty((2, n))
    tmp = np.empty((2, n))
    xn = np.empty(a_mat.shape[2])
    j = 0
    while j < members.size:
        k = _group_size(members, j, a_mat)  # a second-order plant: two members' updates, one loop, their metrics
        for i in members[j:j + k]:
            _update_member(i, law, g, lead, ts, dx_floor, u, meas, learn, sin_t, cos_t, kappa, qmode, qb, qa,
                           qUT, qV, qsos, max_ff, new_u, finite, raw, tmp)
        _simulate_group(members, j, k, a_mat, b_vec, c_vec, x0, u_hold, pid, ts, ref_b, new_u, noise, res_mm, sat, pos,
                        meas_out, volt, xn)
        for i in members[j:j + k]:
            _metrics_member(i, pdilc, stype, spar, aux, aux_start, seg_start, seg_stop, ref, pos, meas_out, ce,
                            learn_out, axerr, stats)
        j += k
