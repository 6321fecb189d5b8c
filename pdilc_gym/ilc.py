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
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from pdilc_gym import _kernel_api as kapi
from pdilc_gym._checks import is_int
from pdilc_gym._ilc_args import _as_law, _check_contour, _check_lead_range, _groups, _member_index, _rngs, _run_stage
from pdilc_gym.contours import Contour, make_contour
from pdilc_gym.contours.catalog import random_family
from pdilc_gym.divergence import DIVERGENCE_FACTOR, MAX_FEEDFORWARD_V, is_diverged
from pdilc_gym.laws import DEFAULT_LEAD_SAMPLES, PAPER_GAINS, LearningLaw, gain_names, gains_to_array, law_names, paper_gains
from pdilc_gym.laws.base import check_coupling, compiled_update_code
from pdilc_gym.qfilters import QFilter, QOperator, as_qfilter
from pdilc_gym.stage import PlantDraw, Stage, StageConfig
from pdilc_gym.trial import (
    MIN_TRAVEL_FRACTION,
    MIN_TRIAL0_CONTOUR_RMS_UM,
    STATS_FIELDS,
    LearningCurve,
    TrialMetrics,
    check_trial0,
    reference_extent_mm,
    trial_stats,
)

#: Contours with a Table 1 row (``gains="paper"`` on any other contour uses the sector's).
PAPER_CONTOURS = tuple(PAPER_GAINS)

__all__ = ["ILCBatch", "TrialMetrics", "LearningCurve", "run_ilc", "resolve_gains", "MAX_FEEDFORWARD_V",
           "USE_KERNELS", "BACKENDS", "MIN_TRIAL0_CONTOUR_RMS_UM", "MIN_TRAVEL_FRACTION"]

#: Valid ``backend`` arguments of :class:`ILCBatch`.
BACKENDS = ("auto", "numpy", "numba")

#: Whether ``backend="auto"`` may choose the compiled kernels (:mod:`pdilc_gym._kernels`). The
#: environment variable ``PDILC_GYM_NO_KERNELS=1`` sets it to False at import; it is read when an
#: :class:`ILCBatch` is built or given new contours (``set_contours``), never per trial.
def _kernels_allowed(value: str) -> bool:
    """``PDILC_GYM_NO_KERNELS`` to USE_KERNELS: unset, 0, false, no -> True; 1, true, yes -> False."""
    v = value.strip().lower()
    if v in ("", "0", "false", "no"):
        return True
    if v in ("1", "true", "yes"):
        return False
    raise ValueError(f"PDILC_GYM_NO_KERNELS must be one of 0, 1, false, true, no, yes (or unset), got {value!r}")


USE_KERNELS = _kernels_allowed(os.environ.get("PDILC_GYM_NO_KERNELS", ""))

class ILCBatch:
    """B independent ILC runs advanced together, trial by trial.

    Parameters
    ----------
    stage : Stage
        The simulated stage (shared physics core).
    law : LearningLaw or str
        The learning law: a registered name (:func:`pdilc_gym.laws.law_names`) or any object
        with the law protocol (``name``, ``gain_names``, ``errors``, ``increment``; see
        :mod:`pdilc_gym.laws.base`), e.g. :class:`pdilc_gym.normopt.NormOptimalLaw`.
    contours : Contour, str or sequence of them
        One reference for all members, or one per member (all with the same N).
    batch_size : int
        Number of members B.
    q_filter : QFilter
        Q-filter (kind, order, default cutoff); per-member cutoffs may be passed to :meth:`step`.
    lead : int
        Default lead lambda [samples], 0 to N - 1 (per-member leads may be passed to :meth:`step`).
    overwrite_last : bool
        A step or reset of some members (``members=``) writes their rows into the last trial's arrays
        instead of into copies of them (default False). It saves copying the whole batch (6 arrays of
        B x 2 x N) at every partial step and reset; but a :class:`TrialMetrics` returned earlier then
        changes with later partial steps and resets (its ``feedforward_v`` too). For callers that
        keep only the latest trial, as the environments do. A reset refused for a degenerate trial 0
        still leaves the batch as it was.
    backend : {"auto", "numpy", "numba"}
        Implementation of the trial, chosen once here and again by :meth:`set_contours`:
        ``"numpy"`` is the reference; ``"numba"`` the compiled kernels (:mod:`pdilc_gym._kernels`),
        available when the law has a ``kernel_code`` and every contour is made of lines, arcs and
        parabolas (:meth:`Contour.kernel_geometry` is not None), else ``ValueError``; ``"auto"``
        takes ``"numba"`` where available and :data:`USE_KERNELS` is true (the environment
        variable ``PDILC_GYM_NO_KERNELS=1`` makes it false), else ``"numpy"``. See :attr:`backend`.

    Notes
    -----
    On the numba backend each step is one fused compiled pass per member (learning update, Q-filter,
    finite check, the trial: the linear recursion or the stage's nonlinear loop, contour, learning
    and axis errors; a large batch's members are spread over threads, bit for bit the serial results:
    :func:`pdilc_gym._kernel_api.run_tasks`); the numpy backend runs the law's ``increment``,
    :meth:`QOperator.apply` and the stage's simulation (:meth:`Stage.simulate` less its input checks:
    the batch's references and feedforwards are finite by construction). The two agree to rounding
    (about 1e-9 relative over a run; ``tests/test_kernels.py``), not bit for bit.

    ``step(..., members=idx)`` and ``reset(members=idx)`` simulate only those members; the others
    keep their feedforward, metrics and noise generators untouched (bit for bit).

    Trial 0 is checked (:meth:`reset`): a stage that barely moves (:data:`MIN_TRAVEL_FRACTION`) or
    a trial-0 contour RMS below :data:`MIN_TRIAL0_CONTOUR_RMS_UM` raises ``ValueError``.
    """

    def __init__(self, stage: Stage, law: LearningLaw | str = "pdilc", contours: Contour | str | Sequence = "sector",
                 batch_size: int = 1, q_filter: QFilter | None = None, lead: int = DEFAULT_LEAD_SAMPLES, backend: str = "auto",
                 overwrite_last: bool = False) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(map(repr, BACKENDS))}, got {backend!r}")
        self.stage = stage
        self.law = _as_law(law)
        if not (is_int(batch_size) and batch_size >= 1):  # (True is not a count)
            raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
        self.batch_size = int(batch_size)
        self.q_filter = as_qfilter(q_filter)
        self.q_filter.validate(stage.ts_s)
        if not (isinstance(lead, (int, np.integer)) and not isinstance(lead, bool) and lead >= 0):
            raise ValueError(f"lead must be a non-negative integer number of samples, got {lead!r}")
        self.lead = int(lead)
        self._backend_request = backend
        self._overwrite_last = bool(overwrite_last)
        self._all = np.arange(self.batch_size, dtype=np.int64)
        self.set_contours(contours)
        self.plants: tuple[PlantDraw, ...] = (stage.nominal,) * self.batch_size
        self.trial = -1
        self.last: TrialMetrics | None = None
        self._u = np.zeros((self.batch_size, 2, self.n_samples))
        self._ref_resp: np.ndarray | None = None
        self._loop: tuple | None = None  # (plants, reference response, ClosedLoop) of the numba backend

    # ------------------------------------------------------------------ configuration
    @property
    def backend(self) -> str:
        """The implementation in use: ``"numpy"`` or ``"numba"``."""
        return self._backend

    def set_contours(self, contours) -> None:
        """Set the reference(s) and choose the backend again; takes effect at the next :meth:`reset`.

        With the same number of samples as before, only the members given a different contour object
        are updated: their references and, at the next reset, their reference responses (a vector
        env's autoreset draws new contours for a few members at a time); contour objects already in
        the batch are not checked again."""
        if isinstance(contours, (Contour, str)):
            contours = [contours] * self.batch_size
        if not isinstance(contours, Iterable):
            raise TypeError(f"contours must be a contour name, a Contour or a sequence of them (one per member), "
                            f"got {type(contours).__name__}")
        built: dict[str, Contour] = {}  # one object per name: members sharing a contour form one group

        def resolve(c):
            if isinstance(c, str) and c not in built:
                built[c] = make_contour(c, ts_s=self.stage.ts_s)
            return built[c] if isinstance(c, str) else make_contour(c)  # a Contour as it is; else TypeError

        contours = [resolve(c) for c in contours]
        if len(contours) != self.batch_size:
            raise ValueError(f"got {len(contours)} contours for a batch of {self.batch_size}")
        groups = _groups(contours)
        old = getattr(self, "contours", None)
        known = {id(c) for c in old} if old is not None else set()  # validated when they were set
        ts = self.stage.ts_s
        for c, _ in groups:
            if id(c) in known:
                continue
            if not isinstance(c, Contour):
                raise TypeError(f"contours must be Contour objects or names, got {type(c).__name__}")
            if not abs(c.ts_s - ts) <= 1e-8 + 1e-5 * abs(ts):  # numpy.isclose's rule, for two floats
                raise ValueError(f"contour {c.name!r} is sampled at {c.ts_s} s, the stage at {ts} s")
            _check_contour(self.law, c)
        n = {c.n_samples for c, _ in groups}
        if len(n) != 1:
            raise ValueError(f"all contours in a batch need the same number of samples, got {sorted(n)}")
        n_samples = n.pop()
        _check_lead_range(np.asarray(self.lead), n_samples)
        if old is None or self.n_samples != n_samples:  # a Q this N cannot realise: refused here, not at the first step
            self.q_filter.operator(n_samples, ts)
        self._backend, self._kernel_law, self._kernel_geo = _choose_backend(self._backend_request, self.law, groups)
        if old is not None and self.n_samples == n_samples:  # only the members with a new contour change
            changed = np.array([a is not b for a, b in zip(contours, old, strict=True)])
            rows = np.flatnonzero(changed)
            reference, extent = self._reference.copy(), self._extent_mm.copy()
            if rows.size:
                reference[rows] = np.stack([np.stack([contours[i].x_mm, contours[i].y_mm]) for i in rows])
                extent[rows] = reference_extent_mm(reference[rows])
            stale = None if self._ref_stale is None else self._ref_stale | changed  # None stays: all stale
        else:
            reference = np.stack([np.stack([c.x_mm, c.y_mm]) for c in contours])  # (B, 2, N)
            extent = reference_extent_mm(reference)
            stale = None
            self._kernel_q: dict = {}
        self.contours = tuple(contours)
        self.n_samples = n_samples
        self._reference, self._extent_mm = reference, extent
        self._groups = groups
        self._member_group = np.empty(self.batch_size, dtype=np.int64)  # member -> its contour group
        for k, (_, grp) in enumerate(groups):
            self._member_group[grp] = k
        # the members whose reference response the next reset recomputes (None: every member)
        self._ref_stale: np.ndarray | None = stale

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
        return self.q_filter.at(cutoff_hz).operator(self.n_samples, self.stage.ts_s)

    # ------------------------------------------------------------------ running
    def reset(self, plants: Sequence[PlantDraw] | None = None,
              rng: np.random.Generator | Sequence[np.random.Generator] | None = None,
              members: Sequence[int] | None = None) -> TrialMetrics:
        """Start over with zero feedforward and run trial 0 (PID only).

        Parameters
        ----------
        plants : sequence of B PlantDraw, optional
            The members' plants (default: keep the current ones; nominal at first). With
            ``members``, only those members' entries are used.
        rng : numpy.random.Generator or sequence of B Generators, optional
            Noise source (see :meth:`step`); with ``members`` only those members draw.
        members : sequence of int, optional
            Restart only these members (the others keep their state bit for bit; used by the
            vector environment's autoreset). Ignored before the first full reset.

        Returns
        -------
        TrialMetrics
            The whole batch's latest trial (fresh rows for the reset members).

        Raises
        ------
        ValueError
            When trial 0 is degenerate (see the class notes); the batch's state is then unchanged.
        """
        full = members is None or self.last is None
        idx = self._all if full else _member_index(members, self.batch_size)
        if not full and self._u.shape[-1] != self.n_samples:
            raise ValueError(f"the contours now have {self.n_samples} samples, the batch's trials "
                             f"{self._u.shape[-1]}: reset every member (members=None)")
        new_plants = self.plants
        if plants is not None:
            if len(plants) != self.batch_size:
                raise ValueError(f"got {len(plants)} plants for a batch of {self.batch_size}")
            chosen = set(idx.tolist())
            new_plants = tuple(plants) if full else tuple(plants[i] if i in chosen else p
                                                          for i, p in enumerate(self.plants))
        ref_resp = self._ref_resp
        if self.stage.config.is_linear:
            # recompute the members with a new plant or reference only (a row's response depends on its own)
            need = None if ref_resp is None or self._ref_stale is None else self._ref_stale | np.array(
                [a is not b for a, b in zip(new_plants, self.plants, strict=True)])
            if need is None:
                ref_resp = self.stage.reference_response(self._reference, new_plants)
            elif need.any():
                rows = np.flatnonzero(need)
                ref_resp = ref_resp.copy()
                ref_resp[rows] = self.stage.reference_response(self._reference[rows], [new_plants[i] for i in rows])
        kept: list[tuple[np.ndarray, np.ndarray]] = []
        if full:
            u = np.zeros((self.batch_size, 2, self.n_samples))
            finite = np.ones(self.batch_size, dtype=bool)
        else:
            u = self._u if self._overwrite_last else self._u.copy()
            if self._overwrite_last:
                kept = self._rows_of_last(idx, u)  # restored if trial 0 is refused
            u[idx] = 0.0
            finite = self.last.finite.copy()
            finite[idx] = True
        old = (self.plants, self._ref_resp, self._loop)
        self.plants, self._ref_resp = new_plants, ref_resp
        try:
            m = self._simulate(u, finite, idx, full, rng, trial=0 if full else self.trial)
            check_trial0(m, None if full else idx, self._extent_mm, self.contours, self.stage.config.saturation_v)
        except Exception:
            self.plants, self._ref_resp, self._loop = old
            for array, rows in kept:
                array[idx] = rows
            raise
        self._u = u
        self._ref_stale = np.zeros(self.batch_size, dtype=bool)
        if full:
            self.trial = 0
        self.last = m
        return m

    def run_feedforward(self, feedforward_v: np.ndarray, rng: np.random.Generator | None = None) -> TrialMetrics:
        """Run a trial of every member with a given feedforward (B, 2, N) [V]; the next :meth:`step` learns from it.

        Use it to start a run from a previous run's feedforward, or to probe the trial map.
        """
        if self.last is None:
            raise RuntimeError("call reset() before run_feedforward()")
        u = np.array(feedforward_v, dtype=float)
        if u.shape != self._u.shape or not np.all(np.isfinite(u)):
            bad = f"shape {u.shape}" if u.shape != self._u.shape else "non-finite values (NaN or inf)"
            raise ValueError(f"feedforward_v must be finite with shape {self._u.shape}, got {bad}")
        self.last = self._simulate(u, np.ones(self.batch_size, dtype=bool), self._all, True, rng, trial=self.trial)
        self._u = u
        return self.last

    def step(self, gains: np.ndarray | Mapping[str, float],
             rng: np.random.Generator | Sequence[np.random.Generator] | None = None,
             q_cutoff_hz: np.ndarray | None = None, lead: np.ndarray | None = None,
             members: Sequence[int] | None = None) -> TrialMetrics:
        """Learning update from the last trial with ``gains``, then the next trial.

        Parameters
        ----------
        gains : ndarray (B, n_gains) or (n_gains,) or dict
            Per-member gains in the law's ``gain_names`` order (a 1-D array or a dict applies to
            all members).
        rng : numpy.random.Generator or sequence of B Generators, optional
            Noise source for the trial (needed with measurement noise): one for the batch, or
            one per member (member i draws its own noise, as a batch of 1 would).
        q_cutoff_hz : ndarray (B,), optional
            Per-member Butterworth cutoff [Hz] (``q_filter.kind == "butter"``).
        lead : int or ndarray (B,) of int, optional
            Per-member lead [samples], 0 to N - 1 (default: the batch's ``lead``).
        members : sequence of int, optional
            Step only these members (default: all). The rows of ``gains``, ``q_cutoff_hz``,
            ``lead`` and ``rng`` of the other members are ignored, and those members are not
            simulated: their feedforward and metrics stay as they were, bit for bit.

        Returns
        -------
        TrialMetrics
            The whole batch's latest trial (fresh rows for the stepped members).
        """
        if self.last is None or self._u.shape[-1] != self.n_samples:  # (new contours of another N: reset first)
            raise RuntimeError("call reset() before step()")
        full = members is None
        idx = self._all if full else _member_index(members, self.batch_size)
        g = self._gains(gains)
        lead_arr = self._leads(lead)
        cut_groups = self._cut_groups(q_cutoff_hz, idx, full)
        new_u = np.empty_like(self._u) if full else self._u.copy()
        finite = np.empty(self.batch_size, dtype=bool) if full else self.last.finite.copy()
        trial = self.trial + 1
        if self._backend == "numba":
            m = self._step_numba(g, lead_arr, cut_groups, idx, full, new_u, finite, rng, trial)
        else:
            self._update_numpy(g, lead, lead_arr, cut_groups, idx, full, new_u, finite)
            m = self._simulate(new_u, finite, idx, full, rng, trial)
        self._u = new_u
        self.trial = trial
        self.last = m
        return m

    # ------------------------------------------------------------------ argument checks
    def _gains(self, gains) -> np.ndarray:
        names = tuple(self.law.gain_names)
        if not isinstance(gains, np.ndarray) and isinstance(gains, Mapping):  # (an array is never a Mapping)
            unknown, missing = set(gains) - set(names), set(names) - set(gains)
            if unknown or missing:
                raise ValueError(f"gains for {self.law.name} must name exactly {', '.join(names)}; "
                                 f"unknown: {sorted(unknown)}, missing: {sorted(missing)}")
            gains = [float(gains[n]) for n in names]
        g = np.asarray(gains, dtype=float)
        if g.ndim == 1:
            g = np.broadcast_to(g, (self.batch_size, g.size))
        if g.shape != (self.batch_size, len(names)):
            raise ValueError(f"gains must have shape ({self.batch_size}, {len(names)}) for {names}, got {g.shape}")
        if not np.isfinite(g).all():
            raise ValueError("gains must be finite")
        return g

    def _leads(self, lead) -> np.ndarray:
        if lead is None:
            return np.full(self.batch_size, self.lead, dtype=np.int64)
        arr = np.asarray(lead)
        if arr.dtype.kind not in "iu":
            raise ValueError(f"lead must be integers (samples), got dtype {arr.dtype}")
        arr = np.broadcast_to(arr, (self.batch_size,)).astype(np.int64)
        _check_lead_range(arr, self.n_samples)
        return arr

    def _cut_groups(self, q_cutoff_hz, idx: np.ndarray, full: bool) -> list[tuple[float | None, np.ndarray]]:
        """Members ``idx`` grouped by Q cutoff: [(cutoff or None for the default, members)]."""
        if q_cutoff_hz is None:
            return [(None, idx)]
        if self.q_filter.kind != "butter":  # accepted, it had no effect
            raise ValueError(f"q_cutoff_hz sets a Butterworth Q's cutoff; this batch's Q filter is {self.q_filter.kind!r}")
        cut = np.asarray(q_cutoff_hz)
        if cut.dtype.kind not in "fiu":  # (numpy reads the string "1" as 1.0)
            raise TypeError(f"q_cutoff_hz must be numbers [Hz], got dtype {cut.dtype}")
        cut = np.broadcast_to(cut.astype(float), (self.batch_size,))
        cut = cut if full else cut[idx]
        values = cut if cut.size == 1 else np.unique(cut)  # (one member, the single env: no np.unique)
        if values.size == 1:
            return [(float(values[0]), idx)]
        return [(float(v), idx[cut == v]) for v in values]

    # ------------------------------------------------------------------ numpy backend
    def _update_numpy(self, g, lead, lead_arr, cut_groups, idx, full, new_u, finite) -> None:
        """Law increment, Q-filter and finite check of members ``idx`` into ``new_u``, ``finite``."""
        last = self.last
        raw = np.empty_like(self._u)
        ts = self.stage.ts_s
        for contour, grp in self._groups:
            sel = grp if full else np.intersect1d(grp, idx)
            if sel.size == 0:
                continue
            rows = slice(None) if sel.size == self.batch_size else sel
            lead_sel = self.lead if lead is None else lead_arr[rows]
            du = self.law.increment(g[rows], last.learning_error_mm[rows], last.measured_mm[rows], contour, lead_sel, ts)
            if np.shape(du) != self._u[rows].shape:  # it broadcast: one axis' update applied to both
                raise ValueError(f"law {self.law.name!r}: increment() returned shape {np.shape(du)} for "
                                 f"{self._u[rows].shape[0]} members; it must be (members, 2, N) = {self._u[rows].shape}")
            raw[rows] = self._u[rows] + du
        for cut, sel in cut_groups:
            rows = slice(None) if sel.size == self.batch_size else sel
            out = self.q_operator(cut).apply(raw[rows])
            ok = np.all(np.isfinite(out), axis=(1, 2)) & (np.max(np.abs(np.nan_to_num(out)), axis=(1, 2))
                                                         < MAX_FEEDFORWARD_V)
            out[~ok] = self._u[rows][~ok]
            new_u[rows] = out
            finite[rows] = ok

    def _buffers(self, full: bool) -> kapi.TrialBuffers:
        """Output arrays of a trial: fresh (all members run), or the last trial's (``overwrite_last``) or
        copies of them."""
        linear = self.stage.config.is_linear
        if full or self.last is None:
            b, n = self.batch_size, self.n_samples
            pos = np.empty((b, 2, n))
            meas = pos if linear else np.empty((b, 2, n))
            return kapi.TrialBuffers(pos, meas, np.empty((b, n)), np.empty((b, 2, n)), np.empty((b, 2, n)),
                                     np.empty((b, len(STATS_FIELDS))))
        last = self.last
        if self._overwrite_last:
            return kapi.TrialBuffers(last.position_mm, last.measured_mm, last.contour_error_mm,
                                     last.learning_error_mm, last.axis_error_mm, last.stats)
        pos = last.position_mm.copy()
        meas = pos if linear else last.measured_mm.copy()
        return kapi.TrialBuffers(pos, meas, last.contour_error_mm.copy(), last.learning_error_mm.copy(),
                                 last.axis_error_mm.copy(), last.stats.copy())

    def _rows_of_last(self, idx: np.ndarray, u: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """(array, copy of its rows ``idx``) of the feedforward and of every array of the last trial."""
        last = self.last
        arrays = [u, last.position_mm, last.contour_error_mm, last.learning_error_mm, last.axis_error_mm, last.stats]
        if last.measured_mm is not last.position_mm:
            arrays.append(last.measured_mm)
        return [(a, a[idx].copy()) for a in arrays]

    def _simulate(self, u, finite, idx, full, rng, trial) -> TrialMetrics:
        """Trial of members ``idx`` with feedforward ``u`` (B, 2, N); the other rows come from the last trial."""
        out = self._buffers(full)
        rows = slice(None) if full else idx
        if self._backend == "numba" and self.stage.config.is_linear:
            kapi.run_tasks([(kapi.trial, idx, (self._closed_loop(), np.ascontiguousarray(u), out.position_mm))])
        else:
            res = self.stage._trial(self._reference[rows], u[rows], self._plants(idx, full),
                                    _rngs(rng, idx, full, self.batch_size),
                                    None if self._ref_resp is None else self._ref_resp[rows])
            if full:  # the simulation's own arrays, no copy
                out = out._replace(position_mm=res.position_mm, measured_mm=res.measured_mm)
            else:
                out.position_mm[rows] = res.position_mm
                if out.measured_mm is not out.position_mm:
                    out.measured_mm[rows] = res.measured_mm
        self._errors(out, idx, full)
        return self._metrics(trial, out, u, finite)

    def _errors(self, out: kapi.TrialBuffers, idx, full) -> None:
        """Contour, learning and axis errors of members ``idx`` from ``out``'s positions."""
        if self._backend == "numba":  # one task per contour group, spread over threads (kapi.run_tasks)
            kapi.run_tasks([(kapi.metrics, sel.astype(np.int64), (self._kernel_law, self._kernel_geo[k], out))
                            for k, sel in self._group_rows(idx, full)])
            return
        for k, sel in self._group_rows(idx, full):
            contour = self._groups[k][0]
            if sel.size == self.batch_size:  # the whole batch on one contour
                pos = out.position_mm
                out.contour_error_mm[:] = contour.contour_error_mm(pos[:, 0], pos[:, 1])
                out.learning_error_mm[:] = self.law.errors(contour, out.measured_mm)
                np.subtract(self._reference, pos, out=out.axis_error_mm)
            else:
                pos, meas = out.position_mm[sel], out.measured_mm[sel]
                out.contour_error_mm[sel] = contour.contour_error_mm(pos[:, 0], pos[:, 1])
                out.learning_error_mm[sel] = self.law.errors(contour, meas)
                out.axis_error_mm[sel] = self._reference[sel] - pos
            out.stats[sel] = trial_stats(out.contour_error_mm[sel], out.axis_error_mm[sel])

    def _metrics(self, trial, out: kapi.TrialBuffers, u, finite) -> TrialMetrics:
        # u becomes the batch's feedforward and is never written again (each step and reset makes a
        # new array): a read-only view instead of a copy (2.8 MB per step at batch 64)
        view = u.view()
        view.flags.writeable = False
        return TrialMetrics(trial=trial, position_mm=out.position_mm, measured_mm=out.measured_mm,
                            contour_error_mm=out.contour_error_mm, axis_error_mm=out.axis_error_mm,
                            learning_error_mm=out.learning_error_mm, feedforward_v=view, finite=finite.copy(),
                            stats=out.stats)

    def _plants(self, idx, full):
        return self.plants if full else [self.plants[i] for i in idx]

    # ------------------------------------------------------------------ numba backend
    def _step_numba(self, g, lead_arr, cut_groups, idx, full, new_u, finite, rng, trial) -> TrialMetrics:
        """:meth:`step` on the compiled kernels (same semantics as the numpy backend)."""
        last = self.last
        state = kapi.LearningState(np.ascontiguousarray(g), lead_arr, self._u, last.measured_mm,
                                   last.learning_error_mm, float(self.stage.ts_s))
        out = self._buffers(full)
        if self.stage.config.is_linear:
            fn, trial_args = kapi.step_linear, (self._closed_loop(),)
        else:  # the whole batch's set-up (cached) and noise rows: the tasks index them by member
            noise = kapi.plan_noise(self.batch_size, idx, self.n_samples, _rngs(rng, idx, full, self.batch_size),
                                    self.stage.config.noise_std_um)
            fn, trial_args = kapi.step_nonlinear, (self.stage._nonlinear_loop(self._reference, self.plants), noise,
                                                   np.empty(self._u.shape))
        tasks: list[kapi.Task] = []  # one per (cutoff, contour) group, spread over threads (kapi.run_tasks)
        for cut, sel in cut_groups:
            q = self._q_args(cut)
            for k, rows in self._group_rows(sel, False):
                tasks.append((fn, rows, (self._kernel_law, state, self._kernel_geo[k], q, MAX_FEEDFORWARD_V)
                              + trial_args + (new_u, finite, out)))
        kapi.run_tasks(tasks)
        return self._metrics(trial, out, new_u, finite)

    def _group_rows(self, idx: np.ndarray, full: bool) -> list[tuple[int, np.ndarray]]:
        """Members ``idx`` (ascending) split by contour group: [(group, members)], no empty group."""
        if full:
            return [(k, grp) for k, (_, grp) in enumerate(self._groups)]
        if len(self._groups) == 1:
            return [(0, idx)]
        keys = self._member_group[idx]
        order = np.argsort(keys, kind="stable")
        keys = keys[order]
        cuts = (np.flatnonzero(np.diff(keys)) + 1).tolist()
        return [(int(keys[a]), idx[order[a:b]]) for a, b in zip([0, *cuts], [*cuts, keys.size], strict=True)]

    def _q_args(self, cutoff_hz) -> kapi.KernelQ:
        q = self._kernel_q.get(cutoff_hz)
        if q is None:
            q = self._kernel_q[cutoff_hz] = kapi.KernelQ(*self.q_operator(cutoff_hz).kernel_args())
        return q

    def _closed_loop(self) -> kapi.ClosedLoop:
        """Per-member closed-loop filters, zero-padded (B, 2, m), with the reference response and start points."""
        cached = self._loop
        if cached is not None and cached[1] is self._ref_resp:
            return cached[2]
        if cached is not None and all(a is b for a, b in zip(cached[0], self.plants, strict=True)):
            ffb, cla = cached[2].ff_b, cached[2].cl_a
        else:
            m = max(max(ax.ff_b.size, ax.cl_a.size) for p in self.plants for ax in p.axes)
            ffb = np.zeros((self.batch_size, 2, m))
            cla = np.zeros((self.batch_size, 2, m))
            for i, p in enumerate(self.plants):
                for a in range(2):
                    a0 = p.axes[a].cl_a[0]
                    ffb[i, a, : p.axes[a].ff_b.size] = p.axes[a].ff_b / a0
                    cla[i, a, : p.axes[a].cl_a.size] = p.axes[a].cl_a / a0
        loop = kapi.ClosedLoop(ffb, cla, np.ascontiguousarray(self._ref_resp, dtype=float),
                               np.ascontiguousarray(self._reference[:, :, 0]))
        self._loop = (self.plants, self._ref_resp, loop)
        return loop


def _choose_backend(request: str, law, groups) -> tuple[str, kapi.KernelLaw | None, list | None]:
    """("numpy" | "numba", kernel law, kernel geometry per group) for a backend request."""
    if request == "numpy":
        return "numpy", None, None
    reasons = []
    code = compiled_update_code(law)
    if code is None:
        why = ("kernel_code is None" if getattr(law, "kernel_code", None) is None else
               f"it changes the update of the law whose kernel_code={law.kernel_code} it inherits")
        reasons.append(f"law {law.name!r} has no compiled kernel ({why})")
    geos = [c.kernel_geometry() for c, _ in groups]
    bad = [c.name for (c, _), geo in zip(groups, geos, strict=True) if geo is None]
    if bad:
        reasons.append(f"contour(s) {', '.join(map(repr, bad))} are not made of lines, arcs and parabolas only")
    if request == "numba" and reasons:
        raise ValueError(f"backend='numba' is not available: {'; '.join(reasons)}; use backend='auto' or 'numpy'")
    if reasons or not USE_KERNELS and request == "auto":
        return "numpy", None, None
    klaw = kapi.KernelLaw(int(code), float(getattr(law, "dx_floor_mm", 0.0)),
                          bool(getattr(law, "uses_position_domain", False)))
    return "numba", klaw, [geo if isinstance(geo, kapi.KernelGeometry) else kapi.KernelGeometry(*geo)
                           for geo in geos]


def resolve_gains(gains: str | Mapping[str, float], contour_name: str, law) -> dict[str, float]:
    """``"paper"`` to Table 1's gains for (contour, law); a dict is checked and passed through. ``law``: a
    registered name, or a law object (registered or not: a dict of its own ``gain_names``).

    Contours other than the paper's have no Table 1 row: ``"paper"`` then uses the sector's row.
    """
    name, names = getattr(law, "name", law), gain_names(law)
    if isinstance(gains, str):
        if gains != "paper":
            raise ValueError(f"gains must be 'paper' or a dict of {', '.join(names)}, got {gains!r}")
        if not isinstance(law, str) and name not in law_names():
            raise ValueError(f"gains='paper': the paper gives no gains for law {name!r} (not a registered law); "
                             f"pass a dict of its gains: {list(names)}")
        key = contour_name if contour_name in PAPER_CONTOURS else "sector"
        return paper_gains(key, name)
    gains_to_array(gains, law)
    return {k: float(v) for k, v in gains.items()}


def run_ilc(contour: Contour | str = "sector", law: str | LearningLaw = "pdilc",
            gains: str | Mapping[str, float] = "paper", trials: int = 20, q_filter: QFilter | None = None,
            lead: int = DEFAULT_LEAD_SAMPLES, stage: Stage | None = None, stage_config: StageConfig | None = None,
            seed: int | None = 0,
            coupling: str = "tangent", divergence_factor: float | None = DIVERGENCE_FACTOR,
            backend: str = "auto") -> LearningCurve:
    """One ILC run with fixed gains; returns the learning curve (``trials + 1`` values, fewer if it diverged).

    Parameters
    ----------
    contour : Contour or str
        Reference; a name from :data:`pdilc_gym.contours.CONTOURS`, a fixed procedural contour
        (``"test/smooth/007"``), or ``"random"`` / ``"random:<family>"``, a train contour drawn from ``seed``.
    law : str or LearningLaw
        A registered law name (``"pdilc"``, ``"ccilc"``, ``"tdilc"`` built in) or a law object.
    gains : "paper" or dict
        Table 1's gains for the contour and law (for a contour without a Table 1 row, i.e. not in
        :data:`PAPER_CONTOURS`, the sector's row; the curve's ``gains`` say which), or a dict by gain name.
    trials : int
        Learning trials after trial 0.
    q_filter : QFilter, optional
        Default ``QFilter()`` (zero-phase Butterworth at :data:`~pdilc_gym.qfilters.DEFAULT_Q_CUTOFF_HZ`).
    lead : int
        Lead [samples], 0 to N - 1.
    stage, stage_config : optional
        The stage (default: paper plants and PID).
    seed : int or None
        Seed of the noise and plant draw (and of a ``"random..."`` contour's).
    coupling : str
        CCILC coupling gains (when ``law`` is a name).
    divergence_factor : float > 1 or None
        The run stops as diverged at the first trial that :func:`pdilc_gym.divergence.is_diverged`
        flags with this factor (that trial is the curve's last value); default
        :data:`~pdilc_gym.divergence.DIVERGENCE_FACTOR` (10), the rule of the environments and of
        ``python -m pdilc_gym run``. None: the whole curve, however far it grows; only numerical
        blow-up (feedforward non-finite or >= ``MAX_FEEDFORWARD_V``) stops it, and that trial is not
        part of the curve.
    backend : {"auto", "numpy", "numba"}
        See :class:`ILCBatch`.
    """
    if not (is_int(trials) and trials >= 0):
        raise ValueError(f"trials must be a non-negative integer, got {trials!r}")
    if divergence_factor is not None:
        is_diverged(1.0, 1.0, factor=divergence_factor)  # validates the factor before any work
    stage = _run_stage(stage, stage_config, seed)
    random = isinstance(contour, str) and random_family(contour) is not None  # drawn from seed, as the command line
    if random and seed is None:
        raise ValueError(f"contour {contour!r} is drawn from seed: give seed=<int>")
    c = (make_contour(contour, ts_s=stage.ts_s, **({"seed": seed} if random else {})) if isinstance(contour, str)
         else make_contour(contour))  # TypeError
    if isinstance(law, str):
        check_coupling(law, coupling)
    law_obj = LearningLaw(law, coupling=coupling) if isinstance(law, str) else _as_law(law)
    g = resolve_gains(gains, c.name, law_obj)
    batch = ILCBatch(stage, law_obj, c, 1, q_filter, lead, backend=backend)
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
        if divergence_factor is not None and is_diverged(rms[-1], rms[0], factor=divergence_factor):
            diverged = True
            break
    return LearningCurve(c, law_obj.name, g, batch.q_filter, lead, np.array(rms), np.array(axis), np.array(peak),
                         diverged, m, first)
