"""Two-axis precision stage: plants, discrete PID feedback and the batched trial simulator.

This module owns the stage's physics: the plants, the PID, the closed loops and the trial
simulator. :class:`pdilc_gym.ilc.ILCBatch` (which the environments, the baselines, the command line
and the reports drive) simulates through :meth:`Stage.simulate` on its numpy backend and on the
nonlinear path; its compiled backend runs the same closed-loop recursion, built from
:class:`AxisModel`'s coefficients, inside its fused trial kernel (an equivalence test guards the two).

The model (PAPER-NOTES D1, D2):

* each axis is the paper's identified plant (eq. 16), input in volts, output in mm,
  discretised by zero-order hold at ``ts_s`` (0.005 s by default);
* each axis is under the discrete PID

  .. math:: u(k) = k_p e(k) + k_i T_s \\sum_{i \\le k} e(i) + k_d \\frac{e(k) - e(k-1)}{T_s},
            \\quad e(-1) = 0,

  and the ILC feedforward adds to the PID output at the plant input (eq. 7);
* the stage starts at rest on the contour's first point: the linear path simulates in
  deviation coordinates, so trial 0 begins with zero error.

The linear path (ideal sensor, no saturation) is two ``scipy.signal.lfilter`` calls per axis:
the closed loop from reference to position and from feedforward to position, precomputed once.
The nonlinear path (encoder quantisation, measurement noise, actuator saturation) is a compiled
per-sample loop (numba), vectorised over the batch.

Examples
--------
>>> import numpy as np
>>> from pdilc_gym.stage import Stage, StageConfig
>>> stage = Stage(StageConfig())
>>> stage.axes[0].closed_loop_poles.shape
(4,)
>>> bool(np.all(np.abs(stage.axes[0].closed_loop_poles) < 1))
True
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.signal
from threadpoolctl import ThreadpoolController

from pdilc_gym import paper
from pdilc_gym._checks import real
from pdilc_gym._plant_forms import (
    _align_discrete,
    _as_plant,
    _padded_ss,
    _perturb_continuous,
    _rest_state,
    _ss_cached,
    _zoh,
)

__all__ = [
    "PAPER_PLANT_X",
    "PAPER_PLANT_Y",
    "PAPER_PID",
    "PIDGains",
    "StageConfig",
    "AxisModel",
    "Stage",
    "TrialResult",
    "pid_polynomials",
]

#: Paper eq. 16, x axis: continuous transfer function (numerator, denominator), V -> mm.
PAPER_PLANT_X = paper.PLANT_X
#: Paper eq. 16, y axis: continuous transfer function (numerator, denominator), V -> mm.
PAPER_PLANT_Y = paper.PLANT_Y


@dataclass(frozen=True)
class PIDGains:
    """Discrete PID feedback gains of one axis (D1).

    Parameters
    ----------
    kp : float
        Proportional gain [V/mm].
    ki : float
        Integral gain [V/(mm s)].
    kd : float
        Derivative gain [V s/mm].
    """

    kp: float = 3.0
    ki: float = 0.8
    kd: float = 0.05

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            value = real(f"PID gain {name}", getattr(self, name))
            if not np.isfinite(value):
                raise ValueError(f"PID gain {name} must be finite, got {value!r}")


#: The paper's PID gains, the same on both axes (section 4.2): kp = 3, ki = 0.8, kd = 0.05.
PAPER_PID = PIDGains(*paper.PID_GAINS)


@dataclass(frozen=True)
class StageConfig:
    """Configuration of the simulated stage (frozen; one source of truth per parameter).

    Parameters
    ----------
    ts_s : float
        Sample time [s] of the controller and the simulation (D1). Default 0.005.
    plant_x, plant_y :
        Plant of each axis, V -> mm: a continuous ``(num, den)`` pair in descending powers of s,
        or a python-control ``TransferFunction``/``StateSpace`` (continuous, discretised by ZOH;
        or discrete with ``dt == ts_s``). Default: the paper's eq. 16.
    pid_x, pid_y : PIDGains
        Feedback gains per axis. Default: the paper's (3, 0.8, 0.05).
    encoder_resolution_um : float
        Encoder quantisation step [µm] in the loop; 0 is an ideal sensor. The paper's stage
        has 0.5 µm. At most the stroke (50,000 µm), as ``noise_std_um``.
    noise_std_um : float
        Standard deviation [µm] of white Gaussian measurement noise in the loop; 0 is none; at most
        the stroke (50,000 µm).
    saturation_v : float or None
        Actuator limit [V]: the total plant input (PID + ILC + the voltage that holds the start
        position) is clipped to ``[-saturation_v, saturation_v]``. None is no limit.
    plant_perturbation : float
        Relative spread of the plant drawn for a run (once per ``run_ilc`` run or env episode, fixed
        over its trials; :meth:`Stage.draw_plant`): the DC gain
        and every pole magnitude are each multiplied by an independent ``1 + d``,
        ``d ~ U(-plant_perturbation, plant_perturbation)``; 0 is the nominal plant. Must be < 1.
    """

    ts_s: float = paper.TS_S
    plant_x: Any = PAPER_PLANT_X
    plant_y: Any = PAPER_PLANT_Y
    pid_x: PIDGains = PAPER_PID
    pid_y: PIDGains = PAPER_PID
    encoder_resolution_um: float = 0.0
    noise_std_um: float = 0.0
    saturation_v: float | None = None
    plant_perturbation: float = 0.0

    def __post_init__(self) -> None:
        for name in ("ts_s", "encoder_resolution_um", "noise_std_um", "plant_perturbation"):
            real(name, getattr(self, name))
        if self.saturation_v is not None:
            real("saturation_v (or None: no limit)", self.saturation_v)
        if not (np.isfinite(self.ts_s) and self.ts_s > 0):
            raise ValueError(f"ts_s must be a positive finite sample time in seconds, got {self.ts_s!r}")
        stroke_um = paper.STROKE_MM * 1e3  # a sensor step or noise beyond the whole stroke measures nothing
        for name in ("encoder_resolution_um", "noise_std_um"):
            value = getattr(self, name)
            if not (np.isfinite(value) and 0 <= value <= stroke_um):
                raise ValueError(f"{name} must be from 0 to {stroke_um:g} µm (the stage's stroke, "
                                 f"{paper.STROKE_MM:g} mm), got {value!r}")
        if self.saturation_v is not None and not (np.isfinite(self.saturation_v) and self.saturation_v > 0):
            raise ValueError(f"saturation_v must be None or a positive number of volts, got {self.saturation_v!r}")
        if not (np.isfinite(self.plant_perturbation) and 0 <= self.plant_perturbation < 1):
            raise ValueError(
                f"plant_perturbation must be a relative spread in [0, 1), got {self.plant_perturbation!r}"
            )
        for name in ("pid_x", "pid_y"):
            if not isinstance(getattr(self, name), PIDGains):
                raise TypeError(f"{name} must be a PIDGains, got {type(getattr(self, name)).__name__}")
        _nominal_axes(self)  # refuses unusable plants and gains here, before any simulation

    @property
    def is_linear(self) -> bool:
        """True when the loop is linear: ideal encoder, no noise, no saturation."""
        return self.encoder_resolution_um == 0 and self.noise_std_um == 0 and self.saturation_v is None

    def replace(self, **changes: Any) -> StageConfig:
        """A copy with some fields changed (unknown names raise ``TypeError``)."""
        valid = {f.name for f in dataclasses.fields(self)}
        unknown = set(changes) - valid
        if unknown:
            raise TypeError(f"unknown StageConfig field(s) {sorted(unknown)}; valid: {sorted(valid)}")
        return dataclasses.replace(self, **changes)


def _nominal_axes(config: StageConfig) -> tuple[list, list]:
    """Discretised nominal axis models of ``config`` and the continuous plants (None if discrete).

    Refuses (``ValueError``) an unstable closed loop and a closed loop whose transfer-function
    form is numerically unsound (:func:`closed_loop_tf_error` above :data:`CLOSED_LOOP_RTOL`).
    Cached on the (frozen) config, which calls it when it is built with user plants or gains.
    """
    cached = config.__dict__.get("_nominal_cache")
    if cached is not None:
        return list(cached[0]), list(cached[1])
    ts = config.ts_s
    axes, continuous = [], []
    for name, plant, pid in (("x", config.plant_x, config.pid_x), ("y", config.plant_y, config.pid_y)):
        num, den, discrete = _as_plant(plant, ts, name)
        continuous.append(None if discrete else (num, den))
        model = _checked_axis(tuple(num), tuple(den), discrete, pid, ts, name)
        axes.append(model)
    object.__setattr__(config, "_nominal_cache", (tuple(axes), tuple(continuous)))
    return axes, continuous


@functools.lru_cache(maxsize=64)
def _checked_axis(num: tuple, den: tuple, discrete: bool, pid: PIDGains, ts: float, name: str) -> AxisModel:
    """Discretisation, :meth:`AxisModel.build` and the soundness check of the closed loop (cached:
    configs repeat, and the matrix exponential of the ZOH is the costly part)."""
    if discrete:
        b, a = _align_discrete(np.array(num), np.array(den))
    else:
        b, a = _zoh(np.array(num), np.array(den), ts)
    model = AxisModel.build(b, a, pid, ts, name)
    err = closed_loop_tf_error(model, pid)
    if not err <= CLOSED_LOOP_RTOL:
        raise ValueError(
            f"plant_{name} under pid_{name} = {pid} at ts_s={ts} s is numerically unsound: the sampled "
            f"closed loop's transfer-function form (used by the simulation) differs from its state-space "
            f"form by {err:.1e} relative (limit {CLOSED_LOOP_RTOL:g}); its poles are too close together "
            f"near z = 1 (|z| = {np.array2string(np.abs(model.closed_loop_poles), precision=6)}). Use a "
            "lower-order plant, other gains or a longer ts_s"
        )
    return model


def pid_polynomials(gains: PIDGains, ts_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Discrete PID of D1 as a transfer function in powers of z^-1.

    Returns ``(num, den)`` with ``C(z) = num(z^-1) / den(z^-1)``, ``den = [1, -1]``.

    >>> num, den = pid_polynomials(PIDGains(3.0, 0.8, 0.05), 0.005)
    >>> np.round(num, 6).tolist(), den.tolist()
    ([13.004, -23.0, 10.0], [1.0, -1.0])
    """
    kp, ki, kd = gains.kp, gains.ki, gains.kd
    num = np.array([kp + ki * ts_s + kd / ts_s, -kp - 2.0 * kd / ts_s, kd / ts_s])
    return num, np.array([1.0, -1.0])


@dataclass(frozen=True)
class AxisModel:
    """One axis under PID feedback, discretised: the pieces the simulator and the analysis share.

    Attributes
    ----------
    plant_b, plant_a : ndarray
        Discrete plant in powers of z^-1 (lfilter alignment, ``plant_b[0] == 0``), V -> mm.
    pid_b, pid_a : ndarray
        Discrete PID (:func:`pid_polynomials`), mm -> V.
    ref_b, ff_b, cl_a : ndarray
        Closed loop: reference -> position ``ref_b / cl_a`` and feedforward (V) -> position
        ``ff_b / cl_a`` (mm/V), in powers of z^-1.
    dc_gain_mm_per_v : float
        Plant DC gain (voltage that holds a position is ``position / dc_gain``); ``inf`` for an
        integrating plant (no holding voltage).
    """

    plant_b: np.ndarray
    plant_a: np.ndarray
    pid_b: np.ndarray
    pid_a: np.ndarray
    ref_b: np.ndarray
    ff_b: np.ndarray
    cl_a: np.ndarray
    dc_gain_mm_per_v: float
    ts_s: float

    @classmethod
    def build(cls, plant_b: np.ndarray, plant_a: np.ndarray, pid: PIDGains, ts_s: float, axis: str = "x") -> AxisModel:
        pid_b, pid_a = pid_polynomials(pid, ts_s)
        if pid.ki == 0:
            # a PD controller: the integrator's pole at z = 1 cancels the numerator's zero there;
            # kept, it would be a closed-loop pole on the unit circle and the loop refused
            pid_b, pid_a = np.array([pid.kp + pid.kd / ts_s, -pid.kd / ts_s]), np.ones(1)
        n = max(plant_b.size, plant_a.size)
        pb, pa = _padded(plant_b, n), _padded(plant_a, n)
        ol_num = np.convolve(pb, pid_b)  # P C numerator
        ol_den = np.convolve(pa, pid_a)  # P C denominator
        m = max(ol_num.size, ol_den.size)
        ol_num, ol_den = _padded(ol_num, m), _padded(ol_den, m)
        cl_a = ol_den + ol_num
        ff_b = np.convolve(pb, pid_a)
        ff_b = _padded(ff_b, m)
        ref_b = ol_num
        a0 = cl_a[0]
        model = cls(
            plant_b=pb / pa[0], plant_a=pa / pa[0], pid_b=pid_b, pid_a=pid_a,
            ref_b=ref_b / a0, ff_b=ff_b / a0, cl_a=cl_a / a0,
            dc_gain_mm_per_v=_dc_gain(pb, pa), ts_s=ts_s,
        )
        poles = model.closed_loop_poles
        if not np.all(np.abs(poles) < 1.0 - 1e-12):
            raise ValueError(
                f"the closed loop of axis {axis} under PID {pid} is unstable: poles "
                f"{np.array2string(poles, precision=4)} (|z| = {np.array2string(np.abs(poles), precision=4)}); "
                f"choose other PID gains, another plant or a shorter sample time (ts_s = {ts_s} s)"
            )
        return model

    @property
    def closed_loop_poles(self) -> np.ndarray:
        """Closed-loop poles in the z-plane (all inside the unit circle by construction)."""
        return np.roots(np.trim_zeros(self.cl_a, "b"))

    def markov_ff(self, n: int) -> np.ndarray:
        """First ``n`` Markov parameters of feedforward -> position [mm/V] (h[0] == 0)."""
        impulse = np.zeros(n)
        impulse[0] = 1.0
        return scipy.signal.lfilter(self.ff_b, self.cl_a, impulse)

    def markov_ref(self, n: int) -> np.ndarray:
        """First ``n`` Markov parameters of reference -> position (dimensionless)."""
        impulse = np.zeros(n)
        impulse[0] = 1.0
        return scipy.signal.lfilter(self.ref_b, self.cl_a, impulse)

    def markov_pid(self, n: int) -> np.ndarray:
        """First ``n`` Markov parameters of the PID, error -> voltage [V/mm]."""
        impulse = np.zeros(n)
        impulse[0] = 1.0
        return scipy.signal.lfilter(self.pid_b, self.pid_a, impulse)

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Discrete plant as (A, B, C) of controllable canonical form (D = 0)."""
        return _ss_cached(tuple(self.plant_b), tuple(self.plant_a))


#: Largest accepted relative error of the closed loop's transfer-function form (the linear path and
#: the compiled trial filter with ``ref_b / cl_a`` and ``ff_b / cl_a``) against the same loop run in
#: state space (the nonlinear path's form): sum |h_tf - h_ss| / sum |h_ss| over the impulse responses.
#: It bounds the simulated positions' error at about 1e-7 of the motion (5 nm on a 50 mm contour),
#: far below the ±20 % plant draws and the errors scored; a loop above it has lost most of its digits
#: (errors of 1e-6 to 1e-2). The paper's stage reads 4e-10 at 5 ms, 2e-8 at 1 ms, 2e-7 at 0.5 ms (refused).
#: (A limit of 1e-9 refused the paper's stage at 1-4 ms: docs/ROBUSTNESS.md.)
CLOSED_LOOP_RTOL = 1e-7


def closed_loop_tf_error(model: AxisModel, pid: PIDGains, n: int = 4000) -> float:
    """Relative l1 error of the closed loop's ``(b, a)`` form against its state-space form.

    Both use the same discrete plant; the state-space loop iterates ``x+ = A x + B v`` with the
    plant's controllable canonical form and the PID's integral and previous-error states, so it
    forms no polynomial of the closed loop. A high-order loop with poles close to z = 1 (slow,
    lightly damped plants at a short sample time) makes the polynomial ``cl_a`` too ill-conditioned
    to filter with.
    """
    a, b, c = _ss_cached(tuple(model.plant_b), tuple(model.plant_a))
    ts = model.ts_s
    kp, ki, kd = pid.kp, pid.ki, pid.kd
    k0 = kp + ki * ts + kd / ts
    m = a.shape[0]
    amat = np.zeros((m + 2, m + 2))  # state [x, integral of e, previous e]; e = r - C x
    amat[:m, :m] = a - k0 * np.outer(b, c)
    amat[:m, m] = b * ki * ts
    amat[:m, m + 1] = -b * kd / ts
    amat[m, :m] = -c
    amat[m, m] = 1.0
    amat[m + 1, :m] = -c
    bmat = np.zeros((m + 2, 2))  # inputs: reference, feedforward
    bmat[:m, 0] = b * k0
    bmat[m, 0] = bmat[m + 1, 0] = 1.0
    bmat[:m, 1] = b
    h_ss = np.zeros((n, 2))
    state = bmat
    for k in range(1, n):  # once per (plant, gains, ts_s): the result is cached by _checked_axis
        h_ss[k] = c @ state[:m]
        state = amat @ state
    impulse = np.zeros(n)
    impulse[0] = 1.0
    h_tf = np.stack([scipy.signal.lfilter(model.ref_b, model.cl_a, impulse),
                     scipy.signal.lfilter(model.ff_b, model.cl_a, impulse)], axis=1)
    err = np.abs(h_tf - h_ss).sum(axis=0) / np.maximum(np.abs(h_ss).sum(axis=0), 1e-300)
    return float(err.max())


def _padded(x: np.ndarray, n: int) -> np.ndarray:
    """``np.pad(x, (0, n - x.size))`` (zeros after), without its overhead (a plant draw pads ten times)."""
    out = np.zeros(n, dtype=x.dtype)
    out[: x.size] = x
    return out


def _dc_gain(b: np.ndarray, a: np.ndarray) -> float:
    den = a.sum()
    if abs(den) < 1e-14:
        return float("inf")
    return float(b.sum() / den)


@dataclass
class TrialResult:
    """Positions of one batched trial.

    Attributes
    ----------
    position_mm : ndarray, shape (B, 2, N)
        True stage position (x, y) [mm], absolute coordinates.
    measured_mm : ndarray, shape (B, 2, N)
        What the encoder reported (equal to ``position_mm`` for an ideal sensor) [mm].
    voltage_v : ndarray or None, shape (B, 2, N)
        Total plant input [V] (only from the nonlinear path; None on the linear path).
    """

    position_mm: np.ndarray
    measured_mm: np.ndarray
    voltage_v: np.ndarray | None = None


@dataclass(frozen=True)
class PlantDraw:
    """The discrete axis models of one stage instance (nominal or perturbed)."""

    axes: tuple[AxisModel, AxisModel]



@functools.lru_cache(maxsize=1)
def _blas_controller() -> ThreadpoolController:
    """The process's BLAS thread pools (:mod:`threadpoolctl`).

    A plant draw (:meth:`Stage.draw_plant`: ZOH discretisation, polynomial roots, eigenvalues of
    3x3 and 4x4 matrices) runs with one BLAS thread: on tiny matrices OpenBLAS's threads only
    synchronise, and on a busy 2-core machine a draw took ~23 ms with the default 2 threads and
    ~3 ms with one (the same numbers; ``benchmarks``' setting rows reset a perturbed plant per
    episode)."""
    return ThreadpoolController()


#: Lanes (plant draw, start point) :meth:`Stage._nonlinear_setup` keeps set up (at least twice the
#: batch); cleared when full.
_LANE_SETUP_CACHE = 1024

#: The caches a :class:`Stage` keeps in its ``__dict__`` (left out of a pickle: they rebuild).
_STAGE_CACHES = ("_setup_cache", "_lane_setup_cache", "_last_loop")


class Stage:
    """The simulated two-axis stage under PID feedback (x master, y slave).

    Parameters
    ----------
    config : StageConfig
        Plants, PID gains, sample time, sensor and actuator options.

    Notes
    -----
    :meth:`simulate` runs a batch of trials: given the reference (N samples per axis) and the
    feedforward of each batch member, it returns the positions. The linear path filters with the
    precomputed closed loop (``scipy.signal.lfilter`` along the last axis, all batch members at
    once when they share a plant); the nonlinear path runs the compiled loop of
    :func:`pdilc_gym._kernels.simulate_loop` member by member (spread over threads for a large batch,
    :func:`pdilc_gym._kernel_api.run_tasks`).
    """

    def __init__(self, config: StageConfig | None = None) -> None:
        self.config = config if config is not None else StageConfig()
        axes, self._continuous = _nominal_axes(self.config)
        self.nominal = PlantDraw(tuple(axes))

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in _STAGE_CACHES}

    @property
    def axes(self) -> tuple[AxisModel, AxisModel]:
        """Nominal discrete models of the x and y axes."""
        return self.nominal.axes

    @property
    def ts_s(self) -> float:
        return self.config.ts_s

    def draw_plant(self, rng: np.random.Generator | None, spread: float | None = None) -> PlantDraw:
        """One stage instance: the nominal plant, or a perturbed one drawn from ``rng``.

        Parameters
        ----------
        rng : numpy.random.Generator or None
            Source of the perturbation; required when the spread is positive.
        spread : float, optional
            Relative spread; defaults to ``config.plant_perturbation``.

        A draw whose closed loop is unstable is redrawn (up to 100 times, from the same ``rng``).
        Discrete user plants cannot be perturbed (``ValueError``).
        """
        spread = self.config.plant_perturbation if spread is None else float(spread)
        if spread == 0:
            return self.nominal
        if not 0 < spread < 1:
            raise ValueError(f"plant perturbation spread must be in [0, 1), got {spread!r}")
        if rng is None:
            raise ValueError("a perturbed plant needs a numpy Generator (rng)")
        if any(c is None for c in self._continuous):
            raise ValueError("plant perturbation needs continuous plants; a discrete plant was given")
        pids = (self.config.pid_x, self.config.pid_y)
        with _blas_controller().limit(limits=1, user_api="blas"):  # tiny matrices: threads only cost
            return self._draw_perturbed(rng, spread, pids)

    def _draw_perturbed(self, rng: np.random.Generator, spread: float, pids) -> PlantDraw:
        for _ in range(100):
            try:
                axes = []
                for (num, den), pid, name in zip(self._continuous, pids, "xy"):
                    pn, pd = _perturb_continuous(num, den, spread, rng)
                    b, a = _zoh(pn, pd, self.ts_s)
                    axes.append(AxisModel.build(b, a, pid, self.ts_s, name))
                return PlantDraw(tuple(axes))
            except ValueError:
                continue
        raise ValueError(f"no stable closed loop in 100 perturbed draws with spread {spread}")

    # ------------------------------------------------------------------ simulation
    def simulate(
        self,
        reference_mm: np.ndarray,
        feedforward_v: np.ndarray,
        plants: Sequence[PlantDraw] | None = None,
        rng: np.random.Generator | Sequence[np.random.Generator] | None = None,
        reference_response_mm: np.ndarray | None = None,
    ) -> TrialResult:
        """Run one trial for each batch member.

        Parameters
        ----------
        reference_mm : ndarray, shape (B, 2, N) or (2, N)
            Reference positions (x, y) [mm]; sample 0 is the start point where the stage rests.
        feedforward_v : ndarray, shape (B, 2, N)
            ILC feedforward [V] added at the plant input.
        plants : sequence of PlantDraw, optional
            One per batch member (default: the nominal plant for all).
        rng : numpy.random.Generator or sequence of B Generators, optional
            Source of measurement noise (required when ``noise_std_um > 0``): one generator for
            the whole batch (draws shape (B, 2, N)), or one per member (member i draws
            ``rng[i].normal(0, sd, size=(2, N))``).
        reference_response_mm : ndarray, shape (B, 2, N), optional
            The linear path's response to the reference alone (deviation coordinates), as returned
            by :meth:`reference_response`; passing it saves two filter calls per axis.

        Returns
        -------
        TrialResult
        """
        u = np.asarray(feedforward_v, dtype=float)
        if u.ndim != 3 or u.shape[1] != 2:
            raise ValueError(f"feedforward_v must have shape (B, 2, N), got {u.shape}")
        batch, _, n = u.shape
        ref = np.broadcast_to(np.asarray(reference_mm, dtype=float), (batch, 2, n))
        if plants is None:
            plants = (self.nominal,) * batch
        elif len(plants) != batch:
            raise ValueError(f"got {len(plants)} plants for a batch of {batch}")
        if not np.all(np.isfinite(u)):
            raise ValueError("feedforward_v contains non-finite values (NaN or inf); the stage simulates finite "
                             "voltages only")
        if not np.all(np.isfinite(ref)):
            raise ValueError("reference_mm contains non-finite values (NaN or inf)")
        return self._trial(ref, u, plants, rng, reference_response_mm)

    def _trial(self, ref: np.ndarray, u: np.ndarray, plants: Sequence[PlantDraw], rng,
               reference_response_mm: np.ndarray | None = None) -> TrialResult:
        """:meth:`simulate` of checked inputs: ``ref`` and ``u`` finite float arrays (B, 2, N), one plant
        per member (:class:`pdilc_gym.ilc.ILCBatch` calls it: its references and feedforwards are finite
        by construction, and it checks a given feedforward)."""
        if self.config.is_linear:
            if reference_response_mm is None:
                reference_response_mm = self.reference_response(ref, plants)
            pos = reference_response_mm + self._filter(u, plants, "ff_b")
            pos += ref[:, :, :1]
            return TrialResult(position_mm=pos, measured_mm=pos)
        return self._simulate_nonlinear(ref, u, plants, rng)

    def reference_response(self, reference_mm: np.ndarray, plants: Sequence[PlantDraw] | None = None) -> np.ndarray:
        """Linear closed-loop response to the reference alone, deviation coordinates, (B, 2, N) [mm]."""
        ref = np.asarray(reference_mm, dtype=float)
        if ref.ndim == 2:
            ref = ref[None]
        batch = ref.shape[0] if plants is None else len(plants)
        ref = np.broadcast_to(ref, (batch,) + ref.shape[1:])
        if plants is None:
            plants = (self.nominal,) * batch
        return self._filter(ref - ref[:, :, :1], plants, "ref_b")

    @staticmethod
    def _filter(signal: np.ndarray, plants: Sequence[PlantDraw], which: str) -> np.ndarray:
        """Filter (B, 2, N) through each member's closed loop; one call per axis per distinct plant."""
        out = np.empty(signal.shape)
        groups: dict[int, list[int]] = {}
        for i, p in enumerate(plants):
            groups.setdefault(id(p), []).append(i)
        for members in groups.values():
            draw = plants[members[0]]
            idx = members if len(members) < len(plants) else slice(None)
            for ax in range(2):
                model = draw.axes[ax]
                out[idx, ax] = scipy.signal.lfilter(getattr(model, which), model.cl_a, signal[idx, ax], axis=-1)
        return out

    def _simulate_nonlinear(
        self, ref: np.ndarray, u: np.ndarray, plants: Sequence[PlantDraw],
        rng: np.random.Generator | Sequence[np.random.Generator] | None,
    ) -> TrialResult:
        from pdilc_gym import _kernel_api

        batch, _, n = u.shape
        members = np.arange(batch, dtype=np.int64)
        noise = _kernel_api.plan_noise(batch, members, n, rng, self.config.noise_std_um)
        lp = self._nonlinear_loop(ref, plants)
        pos, meas, volt = np.empty(u.shape), np.empty(u.shape), np.empty(u.shape)
        # _kernels.simulate_loop member by member, spread over threads for a large batch (bit for bit the same)
        args = (lp.a_mat, lp.b_vec, lp.c_vec, lp.x0, lp.u_hold, lp.pid, self.ts_s, ref, u, noise.noise_mm,
                lp.resolution_mm, lp.saturation_v, pos, meas, volt)
        if noise.generators is None:
            _kernel_api.run_tasks([(_kernel_api.simulate, members, args)])
        else:  # each task draws its members' noise first (numpy releases the GIL while it fills)
            _kernel_api.run_tasks([(_kernel_api.simulate_noisy, members, (noise.generators, noise.sd_mm) + args)])
        return TrialResult(position_mm=pos, measured_mm=meas, voltage_v=volt)

    def _nonlinear_loop(self, reference_mm: np.ndarray, plants: Sequence[PlantDraw]):
        """The compiled nonlinear trial's set-up (:class:`pdilc_gym._kernel_api.NonlinearLoop`) of the lanes
        (reference (B, 2, N) [mm], one plant each), from the set-up caches (:meth:`_nonlinear_setup`). The
        last one is kept for a call with the same reference and plants objects (an ILC batch's, step after
        step: it replaces either object when it changes, never writes them in place)."""
        last = self.__dict__.get("_last_loop")
        if last is not None and last[0] is reference_mm and last[1] is plants:
            return last[2]
        from pdilc_gym._kernel_api import NonlinearLoop

        if reference_mm.ndim != 3 or reference_mm.shape[:2] != (len(plants), 2):
            raise ValueError(f"a reference of shape (B, 2, N) for {len(plants)} plants needed, got {reference_mm.shape}")
        cfg = self.config
        sat = np.inf if cfg.saturation_v is None else float(cfg.saturation_v)
        loop = NonlinearLoop(*self._nonlinear_setup(reference_mm[:, :, 0], plants), reference_mm,
                             cfg.encoder_resolution_um * 1e-3, sat)
        self._last_loop = (reference_mm, plants, loop)
        return loop

    def _nonlinear_setup(self, start_mm: np.ndarray, plants: Sequence[PlantDraw]) -> tuple:
        """State-space matrices, equilibrium states, holding voltages and PID gains per lane.

        Cached twice: the whole batch for the last few (plants, start points), since an ILC run
        simulates the same stage from the same start trial after trial; and each lane by (plant
        draw, start point), so that a batch in which some members were reset with a new plant or
        contour only sets up those lanes. A hit is checked by identity of the plant draws.
        """
        key = (tuple(id(p) for p in plants), start_mm.tobytes())
        cache = self.__dict__.setdefault("_setup_cache", {})
        hit = cache.get(key)
        if hit is not None and all(a is b for a, b in zip(hit[0], plants)):
            return hit[1]
        order = max(m.plant_a.size for p in plants for m in p.axes) - 1
        lanes = self.__dict__.setdefault("_lane_setup_cache", {})
        if len(lanes) + len(plants) > max(_LANE_SETUP_CACHE, 2 * len(plants)):
            lanes.clear()
        rows = []
        for i, draw in enumerate(plants):
            lane_key = (id(draw), order, start_mm[i].tobytes())
            entry = lanes.get(lane_key)
            if entry is None or entry[0] is not draw:
                entry = (draw, self._lane_setup(draw, start_mm[i], order))
                lanes[lane_key] = entry
            rows.append(entry[1])
        flat = np.stack(rows)  # one row per lane: A, B, C, x0 per axis, then the holding voltages and PID gains
        batch, sq, vec = len(plants), 2 * order * order, 2 * order
        cols = np.cumsum([0, sq, vec, vec, vec, 2, 6])
        shapes = ((2, order, order), (2, order), (2, order), (2, order), (2,), (2, 3))
        out = tuple(np.ascontiguousarray(flat[:, cols[j]:cols[j + 1]]).reshape((batch,) + shape)
                    for j, shape in enumerate(shapes))
        if len(cache) >= 8:
            cache.clear()
        cache[key] = (tuple(plants), out)
        return out

    def _lane_setup(self, draw: PlantDraw, start_mm: np.ndarray, order: int) -> np.ndarray:
        """One lane of :meth:`_nonlinear_setup`, flat: ``A`` (2, n, n), ``B``, ``C``, ``x0`` (2, n) per
        axis, the holding voltages (2,) and the PID gains (2, 3)."""
        a_mat = np.zeros((2, order, order))
        b_vec = np.zeros((2, order))
        c_vec = np.zeros((2, order))
        x0 = np.zeros((2, order))
        u_hold = np.zeros(2)
        pid = np.zeros((2, 3))
        pid_gains = (self.config.pid_x, self.config.pid_y)
        for ax in range(2):
            model = draw.axes[ax]
            a, b, c = _padded_ss(model, order)
            a_mat[ax], b_vec[ax], c_vec[ax] = a, b, c
            y0 = float(start_mm[ax])
            dc = model.dc_gain_mm_per_v
            if np.isfinite(dc) and dc != 0:
                # equilibrium holding y0 with the constant input y0 / dc: x = (I - A)^-1 B uh
                u_hold[ax] = y0 / dc
                x0[ax] = np.linalg.solve(np.eye(order) - a, b * u_hold[ax])
            else:  # integrating plant (or zero DC gain): the rest state from Rosenbrock's system
                x0[ax], u_hold[ax] = _rest_state(a, b, c, y0, "xy"[ax])
            pid[ax] = (pid_gains[ax].kp, pid_gains[ax].ki, pid_gains[ax].kd)
        return np.concatenate([a_mat.ravel(), b_vec.ravel(), c_vec.ravel(), x0.ravel(), u_hold, pid.ravel()])


