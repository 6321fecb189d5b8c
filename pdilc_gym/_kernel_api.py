"""The named interface of the compiled trial kernels (:mod:`pdilc_gym._kernels`).

:class:`pdilc_gym.ilc.ILCBatch` passes a law, a Q-filter, a contour, the closed loops and the
learning state as the named tuples below, and gets the trial's arrays written into
:class:`TrialBuffers` at the rows of the members it names. Each function unpacks them by field name
into one compiled call (numba takes arrays and scalars; no column numbers leak out of here).

Threads (:func:`run_tasks`): the kernels release the GIL and touch only the rows of the members
they are given, so a batch's kernel calls can be split by members over threads with the same
results bit for bit. The rule, in one place here: :func:`kernel_threads` threads at most
(``numba.get_num_threads()``, i.e. ``NUMBA_NUM_THREADS`` or ``numba.set_num_threads``, capped by
the CPUs the process may run on), and only as many as give every thread at least
:data:`MIN_MEMBERS_PER_THREAD` members; smaller batches run serially in the calling thread (no
handoff at batch 1). ``numba.set_num_threads(1)`` makes every call serial.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, wait
from typing import NamedTuple

import numba
import numpy as np

from pdilc_gym._kernels import _metrics, _step_linear, _step_nonlinear, _trial, _update, simulate_members

__all__ = ["KernelLaw", "KernelQ", "KernelGeometry", "ClosedLoop", "NonlinearLoop", "Noise", "LearningState",
           "TrialBuffers", "update", "trial", "metrics", "step_linear", "step_nonlinear", "simulate", "simulate_noisy",
           "plan_noise", "run_tasks", "kernel_threads", "MIN_MEMBERS_PER_THREAD"]

#: Fewest members per thread of :func:`run_tasks`: a thread handoff costs tens of µs, a member's
#: kernels about 100 µs (linear) to 400 µs (nonlinear, spline contour) at N = 2800.
MIN_MEMBERS_PER_THREAD = 4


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


class NonlinearLoop(NamedTuple):
    """The nonlinear trial per member (``Stage._nonlinear_loop``): the plant in state space, its rest
    state and holding voltage at the start point, the PID, the sensor and actuator (the sample time is
    the learning state's)."""

    a_mat: np.ndarray  #: (B, 2, n, n) discrete plant, D = 0
    b_vec: np.ndarray  #: (B, 2, n)
    c_vec: np.ndarray  #: (B, 2, n)
    x0: np.ndarray  #: (B, 2, n) the rest state at the start point
    u_hold: np.ndarray  #: (B, 2) the voltage holding it [V]
    pid: np.ndarray  #: (B, 2, 3) kp, ki, kd
    reference_mm: np.ndarray  #: (B, 2, N) absolute reference
    resolution_mm: float  #: encoder resolution (0: ideal)
    saturation_v: float  #: actuator limit (inf: none)


class Noise(NamedTuple):
    """A trial's measurement noise (:func:`plan_noise`): ``noise_mm`` rows already drawn, or drawn by the
    tasks from ``generators[i]`` (one distinct generator per member) as ``sd_mm * standard_normal``."""

    noise_mm: np.ndarray  #: (B, 2, N) [mm]
    generators: Sequence[np.random.Generator | None] | None  #: per row, when the tasks draw
    sd_mm: float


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
    stats: np.ndarray  #: (B, 4) the trial's sums, :data:`pdilc_gym.trial.STATS_FIELDS`


def update(members: np.ndarray, law: KernelLaw, state: LearningState, geo: KernelGeometry, q: KernelQ,
           max_feedforward_v: float, new_u: np.ndarray, finite: np.ndarray) -> None:
    """Learning increment + Q-filter + finite check for ``members``; writes ``new_u[i]`` and ``finite[i]``.

    Equivalent to the law's ``increment``, :meth:`pdilc_gym.qfilters.QOperator.apply` and the finite
    check of :meth:`pdilc_gym.ilc.ILCBatch.step` (a member whose feedforward is non-finite or reaches
    ``max_feedforward_v`` keeps ``state.feedforward_v[i]``). ``ILCBatch`` runs it fused with the trial
    (:func:`step_linear`, :func:`step_nonlinear`); alone, it is the first part those are tested against.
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
             out.position_mm, out.measured_mm, out.contour_error_mm, out.learning_error_mm, out.axis_error_mm, out.stats)


def step_linear(members: np.ndarray, law: KernelLaw, state: LearningState, geo: KernelGeometry, q: KernelQ,
                max_feedforward_v: float, loop: ClosedLoop, new_u: np.ndarray, finite: np.ndarray,
                out: TrialBuffers) -> None:
    """:func:`update`, :func:`trial` and :func:`metrics` fused: one compiled pass per member (linear stage)."""
    _step_linear(members, law.code, state.gains, state.lead, state.ts_s, law.dx_floor_mm, state.feedforward_v,
                 state.measured_mm, state.learning_error_mm, geo.sin_t, geo.cos_t, geo.kappa, q.mode, q.b, q.a, q.ut,
                 q.v, q.sos, max_feedforward_v, new_u, finite, loop.ref_response_mm, loop.start_mm, loop.ff_b, loop.cl_a,
                 law.position_domain, geo.types, geo.params, geo.aux, geo.aux_start, geo.seg_start, geo.seg_stop, geo.ref,
                 out.position_mm, out.contour_error_mm, out.learning_error_mm, out.axis_error_mm, out.stats)


def step_nonlinear(members: np.ndarray, law: KernelLaw, state: LearningState, geo: KernelGeometry, q: KernelQ,
                   max_feedforward_v: float, loop: NonlinearLoop, noise: Noise, volt: np.ndarray, new_u: np.ndarray,
                   finite: np.ndarray, out: TrialBuffers) -> None:
    """:func:`update`, the nonlinear :func:`simulate` and :func:`metrics` fused: one compiled pass per member (per
    two members on a second-order plant), after drawing the members' noise rows if ``noise.generators`` (as
    :func:`simulate_noisy`)."""
    _draw_noise(members, noise)
    _step_nonlinear(members, law.code, state.gains, state.lead, state.ts_s, law.dx_floor_mm, state.feedforward_v,
                    state.measured_mm, state.learning_error_mm, geo.sin_t, geo.cos_t, geo.kappa, q.mode, q.b, q.a,
                    q.ut, q.v, q.sos, max_feedforward_v, new_u, finite, loop.a_mat, loop.b_vec, loop.c_vec, loop.x0,
                    loop.u_hold, loop.pid, loop.reference_mm, noise.noise_mm, loop.resolution_mm, loop.saturation_v,
                    volt, law.position_domain, geo.types, geo.params, geo.aux, geo.aux_start, geo.seg_start,
                    geo.seg_stop, geo.ref, out.position_mm, out.measured_mm, out.contour_error_mm,
                    out.learning_error_mm, out.axis_error_mm, out.stats)


update.kernel, trial.kernel, metrics.kernel, step_linear.kernel = _update, _trial, _metrics, _step_linear
step_nonlinear.kernel = _step_nonlinear


def simulate(members: np.ndarray, a_mat, b_vec, c_vec, x0, u_hold, pid, ts_s: float, ref, u_ff, noise, res_mm: float,
             sat_v: float, position_mm: np.ndarray, measured_mm: np.ndarray, voltage_v: np.ndarray) -> None:
    """Nonlinear trial of ``members`` (:func:`pdilc_gym._kernels.simulate_loop`, arguments as there)
    into their rows of the three outputs (B, 2, N)."""
    simulate_members(members, a_mat, b_vec, c_vec, x0, u_hold, pid, ts_s, ref, u_ff, noise, res_mm, sat_v,
                     position_mm, measured_mm, voltage_v)


simulate.kernel = simulate_members


def simulate_noisy(members: np.ndarray, generators: Sequence[np.random.Generator], noise_sd_mm: float, a_mat,
                   b_vec, c_vec, x0, u_hold, pid, ts_s: float, ref, u_ff, noise, res_mm: float, sat_v: float,
                   position_mm: np.ndarray, measured_mm: np.ndarray, voltage_v: np.ndarray) -> None:
    """:func:`simulate` of ``members`` after drawing each one's measurement noise into its row of
    ``noise`` (B, 2, N) from its own generator: ``generators[i].normal(0, sd, (2, N))``, the same
    numbers (``sd * standard_normal``, drawn in place). Member by member, so a task on a thread draws
    and simulates its own members (numpy releases the GIL while it fills)."""
    _draw_noise(members, Noise(noise, generators, noise_sd_mm))
    simulate(members, a_mat, b_vec, c_vec, x0, u_hold, pid, ts_s, ref, u_ff, noise, res_mm, sat_v, position_mm,
             measured_mm, voltage_v)


def plan_noise(batch: int, rows: np.ndarray, n: int, rng, noise_std_um: float) -> Noise:
    """The measurement noise of a trial of the members ``rows`` of a batch of ``batch`` (the one rule of the
    stage's noise; :meth:`pdilc_gym.stage.Stage.simulate` documents it). ``rng``: None, one Generator (the
    rows' block ``normal(0, sd, (len(rows), 2, N))`` drawn here) or one generator per row of ``rows``: a
    distinct one each is drawn from in the members' tasks (threads: any order), generators shared by
    members draw here, in member order."""
    if noise_std_um <= 0:
        return Noise(np.zeros((batch, 2, n)), None, 0.0)
    if rng is None:
        raise ValueError("measurement noise needs a numpy Generator (rng)")
    sd_mm = noise_std_um * 1e-3
    full = rows.size == batch
    if isinstance(rng, np.random.Generator):
        block = rng.normal(0.0, sd_mm, size=(rows.size, 2, n))
        return Noise(block if full else _rows_into(batch, rows, block), None, sd_mm)
    rngs = list(rng)
    if len(rngs) != rows.size:
        raise ValueError(f"got {len(rngs)} noise generators for a batch of {rows.size}")
    bad = [type(g).__name__ for g in rngs if not isinstance(g, np.random.Generator)]
    if bad:
        raise ValueError(f"noise generators must be numpy.random.Generator objects (np.random.default_rng), got {bad[0]}")
    if len({id(g.bit_generator) for g in rngs}) == rows.size:  # Generators sharing a bit generator are one stream
        generators: list = [None] * batch
        for i, g in zip(rows.tolist(), rngs, strict=True):
            generators[i] = g
        return Noise(np.empty((batch, 2, n)), generators, sd_mm)
    block = np.stack([g.normal(0.0, sd_mm, size=(2, n)) for g in rngs])
    return Noise(block if full else _rows_into(batch, rows, block), None, sd_mm)


def _rows_into(batch: int, rows: np.ndarray, block: np.ndarray) -> np.ndarray:
    out = np.zeros((batch,) + block.shape[1:])
    out[rows] = block
    return out


def _draw_noise(members: np.ndarray, noise: Noise) -> None:
    """Each member's noise row from its own generator, ``sd * standard_normal`` drawn in place (the same numbers
    as ``normal(0, sd)``; numpy releases the GIL while it fills)."""
    if noise.generators is None:
        return
    for i in members.tolist():
        row = noise.noise_mm[i]
        noise.generators[i].standard_normal(out=row)
        row *= noise.sd_mm


# ---------------------------------------------------------------------- threads
#: A kernel call: ``fn(members, *args)`` with ``members`` an int64 array of batch rows.
Task = tuple[Callable[..., None], np.ndarray, tuple]

_pool_lock = threading.Lock()
_pool: tuple[int, int, ThreadPoolExecutor] | None = None  # (pid, workers, pool): a forked child makes its own


def kernel_threads() -> int:
    """Largest number of threads :func:`run_tasks` uses: ``numba.get_num_threads()``, at most the
    CPUs this process may run on."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    return max(1, min(int(numba.get_num_threads()), cpus))


def _serial(tasks: Sequence[Task]) -> None:
    for fn, members, args in tasks:
        fn(members, *args)


def _forget_pool() -> None:
    """In a forked child: the parent's pool threads do not exist there (and its lock may be held)."""
    global _pool, _pool_lock
    _pool, _pool_lock = None, threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


def _workers(n: int) -> ThreadPoolExecutor:
    global _pool
    with _pool_lock:
        if _pool is None or _pool[0] != os.getpid() or _pool[1] < n:
            _pool = (os.getpid(), n, ThreadPoolExecutor(max_workers=n, thread_name_prefix="pdilc-kernels"))
        return _pool[2]


def run_tasks(tasks: Sequence[Task]) -> None:
    """Run kernel calls ``fn(members, *args)``, spread over threads when the batch is large enough.

    The calls must write disjoint rows (each kernel touches only its members' rows). With ``t``
    threads (:func:`kernel_threads`, fewer for small batches: :data:`MIN_MEMBERS_PER_THREAD`), a
    call with more than a thread's share of the members is split into chunks; the calling thread and
    ``t - 1`` pool threads then take the calls one at a time from a shared list, largest first, until
    it is empty (members of different contours cost very different times: a spline contour's distance
    several times a polyline's, so a split fixed in advance left a thread idle). The function returns
    when all are done (an exception of a call is re-raised).
    """
    total = sum(m.size for _, m, _ in tasks)
    if total < 2 * MIN_MEMBERS_PER_THREAD:  # no thread count asked: it costs µs at batch 1
        _serial(tasks)
        return
    threads = min(kernel_threads(), total // MIN_MEMBERS_PER_THREAD)
    if threads <= 1:
        _serial(tasks)
        return
    share = -(-total // threads)
    pieces = []
    for fn, members, args in tasks:
        if members.size > share:
            pieces.extend((fn, members[a : a + share], args) for a in range(0, members.size, share))
        else:
            pieces.append((fn, members, args))
    pieces.sort(key=lambda p: -p[1].size)  # stable: calls of equal size keep their order
    _run_threaded(pieces, min(threads, len(pieces)))


def _run_threaded(pieces: list[Task], threads: int) -> None:
    """``pieces`` on ``threads`` threads (the calling one and ``threads - 1`` of the pool), each taking
    the next call from the shared list until it is empty; returns when all are done. After a call
    raises, no thread takes another one, and the first exception is re-raised once every thread has
    stopped (the caller's arrays are not written behind its back). (One function, so that
    :mod:`pdilc_gym.benchmarks.phases` can time the threaded region.)"""
    pool = _workers(threads - 1)
    queue = iter(pieces)
    lock = threading.Lock()
    errors: list[BaseException] = []

    def drain() -> None:
        while True:
            with lock:
                task = None if errors else next(queue, None)
            if task is None:
                return
            fn, members, args = task
            try:
                fn(members, *args)
            except BaseException as exc:
                with lock:
                    errors.append(exc)
                return

    futures = []
    for _ in range(threads - 1):  # a loop, not a comprehension: its time stays in this frame (the profile's kernel region)
        futures.append(pool.submit(drain))
    drain()
    wait(futures)
    if errors:
        raise errors[0]
