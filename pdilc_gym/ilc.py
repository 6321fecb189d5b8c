"""The batched ILC run: trial after trial of stage simulation, contour error and learning update.

:class:`ILCBatch` is the one loop that the environments (single: batch 1, vector: batch n), the
baselines, the command line and the reproduction report all drive. :func:`run_ilc` is the
convenience wrapper for a whole run with fixed gains.

>>> from pdilc_gym.ilc import run_ilc
>>> curve = run_ilc("sector", "pdilc", "paper", trials=3)
>>> curve.contour_rms_um.shape
(4,)
>>> bool(curve.contour_rms_um[3] < curve.contour_rms_um[0])
True
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from pdilc_gym import _kernels
from pdilc_gym.contours import Contour, make_contour
from pdilc_gym.laws import LearningLaw, gain_names, gains_to_array, paper_gains
from pdilc_gym.qfilters import QFilter, QOperator
from pdilc_gym.stage import PlantDraw, Stage, StageConfig

__all__ = ["ILCBatch", "TrialMetrics", "LearningCurve", "run_ilc", "resolve_gains", "MAX_FEEDFORWARD_V",
           "USE_KERNELS"]

#: Use the compiled kernels (:mod:`pdilc_gym._kernels`) where supported. Read at call time, so it
#: may be switched off at run time (``pdilc_gym.ilc.USE_KERNELS = False``); the environment
#: variable ``PDILC_GYM_NO_KERNELS=1`` sets it to False at import. The numpy path is the reference.
USE_KERNELS = os.environ.get("PDILC_GYM_NO_KERNELS", "").strip().lower() in ("", "0", "false", "no")

#: Feedforward magnitude [V] above which a member is declared numerically diverged (the paper's
#: stage runs on a few volts; 1e6 V is far beyond anything physical but finite).
MAX_FEEDFORWARD_V = 1e6


@dataclass
class TrialMetrics:
    """What one batched trial produced (all arrays have the batch as leading axis).

    Attributes
    ----------
    trial : int
        Trial index (0 = the PID-only pass).
    position_mm : ndarray (B, 2, N)
        True positions [mm].
    measured_mm : ndarray (B, 2, N)
        Encoder readings [mm].
    contour_error_mm : ndarray (B, N)
        Exact shortest distance of the true position to the reference curve (D4) [mm].
    axis_error_mm : ndarray (B, 2, N)
        Reference minus true position per axis [mm].
    learning_error_mm : ndarray (B, 2, N)
        The errors the law learns from (measured; position-domain for PDILC's y) [mm].
    feedforward_v : ndarray (B, 2, N)
        Feedforward used in this trial [V].
    finite : ndarray (B,) bool
        False where the update produced non-finite or absurd (> 1e6 V) feedforward; such a
        member was simulated with its last finite feedforward and must be treated as diverged.
    """

    trial: int
    position_mm: np.ndarray
    measured_mm: np.ndarray
    contour_error_mm: np.ndarray
    axis_error_mm: np.ndarray
    learning_error_mm: np.ndarray
    feedforward_v: np.ndarray
    finite: np.ndarray

    @property
    def contour_rms_um(self) -> np.ndarray:
        """RMS contour error over the trial [µm], shape (B,)."""
        return 1e3 * np.sqrt(np.mean(self.contour_error_mm**2, axis=-1))

    @property
    def axis_rms_um(self) -> np.ndarray:
        """RMS axis error [µm], shape (B, 2)."""
        return 1e3 * np.sqrt(np.mean(self.axis_error_mm**2, axis=-1))

    @property
    def max_contour_error_um(self) -> np.ndarray:
        """Peak contour error [µm], shape (B,)."""
        return 1e3 * np.max(self.contour_error_mm, axis=-1)


class ILCBatch:
    """B independent ILC runs advanced together, trial by trial.

    Parameters
    ----------
    stage : Stage
        The simulated stage (shared physics core).
    law : LearningLaw or str
        The learning law.
    contours : Contour, str or sequence of them
        One reference for all members, or one per member (all with the same N).
    batch_size : int
        Number of members B.
    q_filter : QFilter
        Q-filter (kind, order, default cutoff); per-member cutoffs may be passed to :meth:`step`.
    lead : int
        Default lead lambda [samples] (per-member leads may be passed to :meth:`step`).

    Notes
    -----
    Two implementations of a trial, chosen per call: compiled numba kernels
    (:mod:`pdilc_gym._kernels`) when the law is a built-in :class:`LearningLaw`, every contour
    in the batch is made of lines, arcs and parabolas (:meth:`Contour.kernel_geometry` is not
    None) and :data:`USE_KERNELS` is true, else the numpy path (the reference; parametric and
    spline contours and duck-typed laws such as the norm-optimal one always take it). The kernels do
    the learning update, Q-filter and finite check, the linear trial simulation (a nonlinear stage
    keeps :meth:`Stage.simulate`) and the contour, learning and axis errors; they agree with the
    numpy path to rounding (about 1e-9 relative over a run), not bit for bit.
    """

    def __init__(self, stage: Stage, law: LearningLaw | str = "pdilc", contours: Contour | str | Sequence = "sector",
                 batch_size: int = 1, q_filter: QFilter | None = None, lead: int = 1) -> None:
        self.stage = stage
        self.law = LearningLaw(law) if isinstance(law, str) else law
        if not (isinstance(batch_size, (int, np.integer)) and batch_size >= 1):
            raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
        self.batch_size = int(batch_size)
        self.q_filter = q_filter if q_filter is not None else QFilter()
        self.q_filter.validate(stage.ts_s)
        _check_lead(lead)
        self.lead = int(lead)
        self.set_contours(contours)
        self.plants: tuple[PlantDraw, ...] = (stage.nominal,) * self.batch_size
        self.trial = -1
        self.last: TrialMetrics | None = None
        self._u = np.zeros((self.batch_size, 2, self.n_samples))
        self._ref_resp: np.ndarray | None = None

    # ------------------------------------------------------------------ configuration
    def set_contours(self, contours) -> None:
        """Set the reference(s); takes effect at the next :meth:`reset`."""
        if isinstance(contours, (Contour, str)):
            contours = [contours] * self.batch_size
        built: dict[str, Contour] = {}  # one object per name: members sharing a contour form one group

        def resolve(c):
            if isinstance(c, str):
                if c not in built:
                    built[c] = make_contour(c, ts_s=self.stage.ts_s)
                return built[c]
            return c

        contours = [resolve(c) for c in contours]
        if len(contours) != self.batch_size:
            raise ValueError(f"got {len(contours)} contours for a batch of {self.batch_size}")
        for c in contours:
            if not np.isclose(c.ts_s, self.stage.ts_s):
                raise ValueError(f"contour {c.name!r} is sampled at {c.ts_s} s, the stage at {self.stage.ts_s} s")
            if self.law.name == "pdilc" and not c.is_function_of_x:
                c.y_ref_of_x_mm(c.x_mm)  # raises the contour's own clear error
        n = {c.n_samples for c in contours}
        if len(n) != 1:
            raise ValueError(f"all contours in a batch need the same number of samples, got {sorted(n)}")
        self.contours = tuple(contours)
        self.n_samples = n.pop()
        self._reference = np.stack([np.stack([c.x_mm, c.y_mm]) for c in contours])  # (B, 2, N)
        self._groups = _groups(self.contours)

    @property
    def reference_mm(self) -> np.ndarray:
        """Reference positions (B, 2, N) [mm] (read-only view)."""
        view = self._reference.view()
        view.flags.writeable = False
        return view

    @property
    def feedforward_v(self) -> np.ndarray:
        """Feedforward of the last trial, a copy (B, 2, N) [V]."""
        return self._u.copy()

    def q_operator(self, cutoff_hz: float | None = None) -> QOperator:
        qf = self.q_filter
        if cutoff_hz is not None and qf.kind == "butter" and cutoff_hz != qf.cutoff_hz:
            qf = QFilter(qf.kind, float(cutoff_hz), qf.order)
        return qf.operator(self.n_samples, self.stage.ts_s)

    # ------------------------------------------------------------------ running
    def reset(self, plants: Sequence[PlantDraw] | None = None,
              rng: np.random.Generator | Sequence[np.random.Generator] | None = None,
              members: Sequence[int] | None = None) -> TrialMetrics:
        """Start over with zero feedforward and run trial 0 (PID only).

        ``members`` restarts only those members (the others keep their state; used by the vector
        environment's autoreset). Returns the metrics of the whole batch's latest trial.
        ``rng`` is one noise Generator for the batch or a sequence of B (one per member, see
        :meth:`Stage.simulate`); with ``members`` the whole batch is simulated, so the other
        members' generators are drawn from too (pass throwaway generators for them).
        """
        if plants is not None:
            if len(plants) != self.batch_size:
                raise ValueError(f"got {len(plants)} plants for a batch of {self.batch_size}")
            self.plants = tuple(plants)
        self._ref_resp = self.stage.reference_response(self._reference, self.plants) if self.stage.config.is_linear else None
        if members is None or self.last is None:
            self._u = np.zeros((self.batch_size, 2, self.n_samples))
            self.trial = 0
            self.last = self._run(self._u, np.ones(self.batch_size, dtype=bool), rng, trial=0)
            return self.last
        idx = np.asarray(members, dtype=int)
        self._u[idx] = 0.0
        fresh = self._run(self._u, np.ones(self.batch_size, dtype=bool), rng, trial=0)
        merged = _merge(self.last, fresh, idx)
        self.last = merged
        return merged

    def run_feedforward(self, feedforward_v: np.ndarray, rng: np.random.Generator | None = None) -> TrialMetrics:
        """Run a trial with a given feedforward (B, 2, N) [V]; the next :meth:`step` learns from it.

        Use it to start a run from a previous run's feedforward, or to probe the trial map.
        """
        if self.last is None:
            raise RuntimeError("call reset() before run_feedforward()")
        u = np.array(feedforward_v, dtype=float)
        if u.shape != self._u.shape:
            raise ValueError(f"feedforward_v must have shape {self._u.shape}, got {u.shape}")
        self._u = u
        self.last = self._run(u, np.ones(self.batch_size, dtype=bool), rng, trial=self.trial)
        return self.last

    def step(self, gains: np.ndarray | Mapping[str, float],
             rng: np.random.Generator | Sequence[np.random.Generator] | None = None,
             q_cutoff_hz: np.ndarray | None = None, lead: np.ndarray | None = None) -> TrialMetrics:
        """Learning update from the last trial with ``gains``, then the next trial.

        Parameters
        ----------
        gains : ndarray (B, n_gains) or dict
            Per-member gains in the law's :attr:`~LearningLaw.gain_names` order (a dict applies
            to all members).
        rng : numpy.random.Generator or sequence of B Generators, optional
            Noise source for the trial (needed with measurement noise): one for the batch, or
            one per member (member i draws its own noise, as a batch of 1 would).
        q_cutoff_hz : ndarray (B,), optional
            Per-member Butterworth cutoff [Hz] (``q_filter.kind == "butter"``).
        lead : ndarray (B,) of int, optional
            Per-member lead [samples].
        """
        if self.last is None:
            raise RuntimeError("call reset() before step()")
        if self._use_kernels():
            return self._step_kernels(gains, rng, q_cutoff_hz, lead)
        g = self._gains(gains)
        lead_arr = self.lead if lead is None else np.asarray(lead, dtype=int).reshape(self.batch_size)
        if lead is not None:
            for value in np.unique(lead_arr):
                _check_lead(int(value))
        last = self.last
        du = np.empty_like(self._u)
        for contour, members in self._groups:
            sel = members if len(members) < self.batch_size else slice(None)
            du[sel] = self.law.increment(
                g[sel], last.learning_error_mm[sel], last.measured_mm[sel], contour,
                lead_arr if np.ndim(lead_arr) == 0 else lead_arr[sel], self.stage.ts_s,
            )
        raw = self._u + du
        new_u = np.empty_like(raw)
        if q_cutoff_hz is None or self.q_filter.kind != "butter":
            new_u[:] = self.q_operator().apply(raw)
        else:
            cut = np.asarray(q_cutoff_hz, dtype=float).reshape(self.batch_size)
            for value in np.unique(cut):
                sel = np.flatnonzero(cut == value)
                new_u[sel] = self.q_operator(float(value)).apply(raw[sel])
        finite = np.all(np.isfinite(new_u), axis=(1, 2)) & (np.max(np.abs(np.nan_to_num(new_u)), axis=(1, 2)) < MAX_FEEDFORWARD_V)
        new_u[~finite] = self._u[~finite]
        self._u = new_u
        self.trial += 1
        self.last = self._run(new_u, finite, rng, trial=self.trial)
        return self.last

    def _gains(self, gains) -> np.ndarray:
        names = self.law.gain_names
        if isinstance(gains, Mapping):
            return np.broadcast_to(gains_to_array(gains, self.law.name), (self.batch_size, len(names)))
        g = np.asarray(gains, dtype=float)
        if g.ndim == 1:
            g = np.broadcast_to(g, (self.batch_size, g.size))
        if g.shape != (self.batch_size, len(names)):
            raise ValueError(f"gains must have shape ({self.batch_size}, {len(names)}) for {names}, got {g.shape}")
        if not np.all(np.isfinite(g)):
            raise ValueError("gains must be finite")
        return g

    def _use_kernels(self) -> bool:
        """True when the compiled path applies: kernels on, a built-in law, analytic contours only."""
        return (USE_KERNELS and type(self.law) is LearningLaw and _law_code(self.law) is not None
                and all(c.kernel_geometry() is not None for c, _ in self._groups))

    def _step_kernels(self, gains, rng, q_cutoff_hz, lead) -> TrialMetrics:
        """:meth:`step` with the compiled update kernel (same semantics)."""
        g = np.ascontiguousarray(self._gains(gains), dtype=float)
        B = self.batch_size
        if lead is None:
            lead_arr = np.full(B, self.lead, dtype=np.int64)
        else:
            lead_arr = np.asarray(lead, dtype=int).reshape(B)
            for value in np.unique(lead_arr):
                _check_lead(int(value))
            lead_arr = lead_arr.astype(np.int64)
        last = self.last
        u = np.ascontiguousarray(self._u)
        new_u = np.empty_like(u)
        finite = np.empty(B, dtype=np.bool_)
        if q_cutoff_hz is None or self.q_filter.kind != "butter":
            cut_groups = [(None, np.arange(B))]
        else:
            cut = np.asarray(q_cutoff_hz, dtype=float).reshape(B)
            cut_groups = [(float(v), np.flatnonzero(cut == v)) for v in np.unique(cut)]
        law = _law_code(self.law)
        meas = np.ascontiguousarray(last.measured_mm, dtype=float)
        learn = np.ascontiguousarray(last.learning_error_mm, dtype=float)
        for contour, members in self._groups:
            geo = contour.kernel_geometry()
            for value, sel in cut_groups:
                idx = np.intersect1d(members, sel).astype(np.int64)
                if idx.size == 0:
                    continue
                qmode, qb, qa, qut, qv = self.q_operator(value).kernel_args()
                _kernels.update(idx, law, g, lead_arr, float(self.stage.ts_s), float(self.law.dx_floor_mm), u,
                                meas, learn, geo[4], geo[5], geo[6], qmode, qb, qa, qut, qv, new_u, finite)
        self._u = new_u
        self.trial += 1
        self.last = self._run(new_u, finite, rng, trial=self.trial)
        return self.last

    def _ff_coefficients(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-member closed-loop feedforward filters, zero-padded (B, 2, m), and start points (B, 2)."""
        key = (tuple(id(p) for p in self.plants), id(self._reference))
        cached = getattr(self, "_kernel_ff", None)
        if cached is None or cached[0] != key:
            m = max(max(ax.ff_b.size, ax.cl_a.size) for p in self.plants for ax in p.axes)
            ffb = np.zeros((self.batch_size, 2, m))
            cla = np.zeros((self.batch_size, 2, m))
            for i, p in enumerate(self.plants):
                for a in range(2):
                    a0 = p.axes[a].cl_a[0]
                    ffb[i, a, : p.axes[a].ff_b.size] = p.axes[a].ff_b / a0
                    cla[i, a, : p.axes[a].cl_a.size] = p.axes[a].cl_a / a0
            cached = (key, ffb, cla, np.ascontiguousarray(self._reference[:, :, 0]), self.plants, self._reference)
            self._kernel_ff = cached
        return cached[1], cached[2], cached[3]

    def _run(self, u: np.ndarray, finite: np.ndarray, rng, trial: int) -> TrialMetrics:
        if self._use_kernels():
            return self._run_kernels(u, finite, rng, trial)
        res = self.stage.simulate(self._reference, u, self.plants, rng=rng, reference_response_mm=self._ref_resp)
        pos, meas = res.position_mm, res.measured_mm
        ce = np.empty((self.batch_size, self.n_samples))
        learn = np.empty_like(meas)
        for contour, members in self._groups:
            sel = members if len(members) < self.batch_size else slice(None)
            ce[sel] = contour.contour_error_mm(pos[sel, 0], pos[sel, 1])
            learn[sel] = self.law.errors(contour, meas[sel])
        return TrialMetrics(
            trial=trial, position_mm=pos, measured_mm=meas, contour_error_mm=ce,
            axis_error_mm=self._reference - pos, learning_error_mm=learn,
            feedforward_v=u.copy(), finite=finite.copy(),
        )

    def _run_kernels(self, u: np.ndarray, finite: np.ndarray, rng, trial: int) -> TrialMetrics:
        """:meth:`_run` with the compiled trial (linear stage) and metrics kernels."""
        B, n = self.batch_size, self.n_samples
        u = np.ascontiguousarray(u, dtype=float)
        if self.stage.config.is_linear:
            ffb, cla, ref0 = self._ff_coefficients()
            pos = np.empty((B, 2, n))
            _kernels.trial(u, np.ascontiguousarray(self._ref_resp, dtype=float), ref0, ffb, cla, pos)
            meas = pos
        else:
            res = self.stage.simulate(self._reference, u, self.plants, rng=rng, reference_response_mm=self._ref_resp)
            pos = np.ascontiguousarray(res.position_mm, dtype=float)
            meas = np.ascontiguousarray(res.measured_mm, dtype=float)
        ce = np.empty((B, n))
        learn = np.empty((B, 2, n))
        axerr = np.empty((B, 2, n))
        pdilc = self.law.name == "pdilc"
        for contour, members in self._groups:
            types, params, s0, s1, _, _, _, ref = contour.kernel_geometry()
            _kernels.metrics(np.asarray(members, dtype=np.int64), pdilc, types, params, s0, s1, ref, pos, meas, ce,
                             learn, axerr)
        return TrialMetrics(trial=trial, position_mm=pos, measured_mm=meas, contour_error_mm=ce,
                            axis_error_mm=axerr, learning_error_mm=learn, feedforward_v=u.copy(),
                            finite=finite.copy())


def _law_code(law: LearningLaw) -> int | None:
    """The update kernel's code for a built-in law (None if the kernels do not implement it)."""
    key = law.name if law.name != "ccilc" else ("ccilc", getattr(law, "coupling", None))
    return _kernels.LAW_CODES.get(key)


def _check_lead(lead: int) -> None:
    if not (isinstance(lead, (int, np.integer)) and 0 <= lead <= 300):
        raise ValueError(f"lead must be an integer number of samples from 0 to 300, got {lead!r}")


def _groups(contours: Sequence[Contour]) -> list[tuple[Contour, np.ndarray]]:
    groups: dict[int, list[int]] = {}
    first: dict[int, Contour] = {}
    for i, c in enumerate(contours):
        groups.setdefault(id(c), []).append(i)
        first.setdefault(id(c), c)
    return [(first[k], np.asarray(v)) for k, v in groups.items()]


def _merge(old: TrialMetrics, new: TrialMetrics, idx: np.ndarray) -> TrialMetrics:
    out = TrialMetrics(**{k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in vars(old).items()})
    for name in ("position_mm", "measured_mm", "contour_error_mm", "axis_error_mm", "learning_error_mm",
                 "feedforward_v", "finite"):
        getattr(out, name)[idx] = getattr(new, name)[idx]
    return out


def resolve_gains(gains: str | Mapping[str, float], contour_name: str, law: str) -> dict[str, float]:
    """``"paper"`` to Table 1's gains for (contour, law); a dict is checked and passed through.

    Contours other than the paper's have no Table 1 row: ``"paper"`` then uses the sector's row.
    """
    if isinstance(gains, str):
        if gains != "paper":
            raise ValueError(f"gains must be 'paper' or a dict of {', '.join(gain_names(law))}, got {gains!r}")
        key = contour_name if contour_name in ("sector", "parabola") else "sector"
        return paper_gains(key, law)
    gains_to_array(gains, law)
    return {k: float(v) for k, v in gains.items()}


@dataclass
class LearningCurve:
    """Result of :func:`run_ilc`: one run's per-trial metrics (trial 0 = PID only first)."""

    contour: Contour
    law: str
    gains: dict[str, float]
    q_filter: QFilter
    lead: int
    contour_rms_um: np.ndarray
    axis_rms_um: np.ndarray
    max_contour_error_um: np.ndarray
    diverged: bool
    last: TrialMetrics = field(repr=False)
    first: TrialMetrics = field(repr=False)

    def reduction_pct(self) -> float:
        """Contour RMS reduction of the last trial from trial 0 [%]."""
        return float(100.0 * (1.0 - self.contour_rms_um[-1] / self.contour_rms_um[0]))

    def trials_to_reduction(self, pct: float) -> int | None:
        """First trial whose contour RMS is at least ``pct`` % below trial 0's (None if never)."""
        hit = np.flatnonzero(self.contour_rms_um <= self.contour_rms_um[0] * (1 - pct / 100.0))
        return int(hit[0]) if hit.size else None


def run_ilc(contour: Contour | str = "sector", law: str = "pdilc", gains: str | Mapping[str, float] = "paper",
            trials: int = 20, q_filter: QFilter | None = None, lead: int = 1, stage: Stage | None = None,
            stage_config: StageConfig | None = None, seed: int | None = 0, coupling: str = "tangent") -> LearningCurve:
    """One ILC run with fixed gains; returns the learning curve (``trials + 1`` values).

    Parameters
    ----------
    contour : Contour or str
        Reference; a name from :data:`pdilc_gym.contours.CONTOURS`.
    law : str
        ``"pdilc"``, ``"ccilc"`` or ``"tdilc"``.
    gains : "paper" or dict
        Table 1's gains for the contour and law, or a dict by gain name.
    trials : int
        Learning trials after trial 0.
    q_filter : QFilter, optional
        Default ``QFilter()`` (zero-phase Butterworth at :data:`~pdilc_gym.qfilters.DEFAULT_Q_CUTOFF_HZ`).
    lead : int
        Lead [samples].
    stage, stage_config : optional
        The stage (default: paper plants and PID).
    seed : int or None
        Seed of the noise and plant draw.
    """
    if not (isinstance(trials, (int, np.integer)) and trials >= 0):
        raise ValueError(f"trials must be a non-negative integer, got {trials!r}")
    stage = stage if stage is not None else Stage(stage_config)
    c = make_contour(contour, ts_s=stage.ts_s) if isinstance(contour, str) else contour
    g = resolve_gains(gains, c.name, law)
    batch = ILCBatch(stage, LearningLaw(law, coupling=coupling), c, 1, q_filter, lead)
    rng = np.random.default_rng(seed)
    plants = [stage.draw_plant(rng)] if stage.config.plant_perturbation > 0 else None
    first = batch.reset(plants=plants, rng=rng)
    rms, axis, peak = [first.contour_rms_um[0]], [first.axis_rms_um[0]], [first.max_contour_error_um[0]]
    diverged = False
    m = first
    for _ in range(trials):
        m = batch.step(g, rng=rng)
        if not m.finite[0]:
            diverged = True
            break
        rms.append(m.contour_rms_um[0])
        axis.append(m.axis_rms_um[0])
        peak.append(m.max_contour_error_um[0])
    return LearningCurve(c, law, g, batch.q_filter, lead, np.array(rms), np.array(axis), np.array(peak),
                         diverged, m, first)
