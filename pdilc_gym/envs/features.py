"""Observation features and the action <-> gain mapping of the pdilc-gym environments.

One implementation, batched over B members, shared by the single, vector and one-shot
environments (so they cannot drift apart).

Action mapping
--------------
Each gain is affine in its action component on ``[0, hi]``:

.. math:: g = hi \\, (a + 1) / 2, \\qquad a = 2 g / hi - 1, \\qquad a \\in [-1, 1],

computed in float64 and rounded to 12 decimals, with the ranges of :data:`GAIN_RANGES` chosen so
that Table 1's gains sit at dyadic actions (exact in float32): kp 0.2 -> -7/8, 0.3 -> -13/16,
ki 0.1 -> -7/8, kd 0 -> -1, kp_c 1 -> -1/2, kd_c 0.5 -> -1/2.

With ``action_set="gains+filter"`` two more components follow:

* the Butterworth cutoff, log-scaled from 0.0955 Hz to 5 Hz and snapped to a fine log grid of
  1/32 of a decade (7.5 % steps, :data:`Q_CUTOFF_GRID_HZ`, the 56 values ``0.5 * 10**(k / 32)``,
  k = -23 .. 32, which hold the default 0.5 Hz): index ``round((a + 1) / 2 * 55)``; the snapping
  bounds the number of distinct Q operators (each costs a few ms to build once per process,
  then it is cached), and the grid is finer than anything that changes the learning;
* the lead in samples, 0 to ``max_lead`` = :data:`LEAD_MAX_SAMPLES` (300 samples, 1.5 s; less
  only for trials shorter than 301 samples, where it is N - 1): ``lead = round((a + 1) / 2 *
  max_lead)``.

Both round-trip exactly: ``action_to_gains(gains_to_action(g)) == g`` for every grid cutoff and
every lead, and ``a = -1`` / ``a = 1`` give the ends of the ranges.

>>> from pdilc_gym.envs.features import ActionMap
>>> m = ActionMap("pdilc")
>>> a = m.gains_to_action(dict(kp_x=0.2, ki_x=0.1, kd_x=0.0, kp_y=0.3, ki_y=0.1, kd_y=0.0))
>>> a.tolist()
[-0.875, -0.875, -1.0, -0.8125, -0.875, -1.0]
>>> m.action_to_gains(a)["kp_y"]
0.3
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import scipy.fft
from gymnasium import spaces

from pdilc_gym import _kernels_features as kf
from pdilc_gym.laws import DEFAULT_LEAD_SAMPLES, gain_names
from pdilc_gym.qfilters import DEFAULT_Q_CUTOFF_HZ

__all__ = [
    "GAIN_RANGES",
    "GAIN_RANGE_SETS",
    "gain_range_set",
    "Q_CUTOFF_GRID_HZ",
    "Q_CUTOFF_STEPS_PER_DECADE",
    "LEAD_CHOICES",
    "LEAD_MAX_SAMPLES",
    "FREQ_BANDS_HZ",
    "N_PROFILE_CHUNKS",
    "LOG_CLIP",
    "RATIO_FLOOR",
    "ActionMap",
    "FeatureMaker",
]

#: Upper end ``hi`` of each gain's action range ``[0, hi]`` (units of :mod:`pdilc_gym.laws`): the
#: ``"standard"`` ranges of :data:`GAIN_RANGE_SETS`.
GAIN_RANGES: dict[str, float] = {
    "kp_x": 3.2, "ki_x": 1.6, "kd_x": 0.05,
    "kp_y": 3.2, "ki_y": 1.6, "kd_y": 0.05,
    "kp_c": 4.0, "kd_c": 2.0,
}

#: The gain ranges an env can map its actions onto (``gain_ranges=``), by name:
#:
#: * ``"standard"`` (:data:`GAIN_RANGES`, the default of every env id but ``PDILCBench-v1`` and ``-v2``);
#: * ``"wide"``: ``kp_x`` and ``kp_y`` up to 6.4 (the rest as ``"standard"``). With the lead and Q
#:   cutoff in the action, the best fixed settings of the standard ranges sit at its ``kp`` bound
#:   (``tuned-robust``: kp 3.19 and 3.18 of 3.2) and a trained PPO agent holds ``kp_y`` at it in
#:   about 80 % of its trials, so the standard ranges cap the learning; 6.4 leaves the cliff
#:   (divergence beyond about twice the standard bound for the tuned lead) inside the range.
#:
#: Table 1's gains stay dyadic actions in both (kp 0.2 -> -15/16 and 0.3 -> -29/32 in ``"wide"``).
GAIN_RANGE_SETS: dict[str, dict[str, float]] = {
    "standard": GAIN_RANGES,
    "wide": {**GAIN_RANGES, "kp_x": 6.4, "kp_y": 6.4},
}



def gain_range_set(name: str) -> dict[str, float]:
    """The upper ends ``hi`` by gain of the gain ranges ``name`` (:data:`GAIN_RANGE_SETS`); an unknown
    name raises ``ValueError`` naming the valid ones.

    >>> gain_range_set("wide")["kp_x"]
    6.4
    """
    if name not in GAIN_RANGE_SETS:
        raise ValueError(f"unknown gain_ranges {name!r}; valid: {', '.join(GAIN_RANGE_SETS)}")
    return GAIN_RANGE_SETS[name]


#: Steps per decade of the Q-cutoff grid of ``action_set="gains+filter"``.
Q_CUTOFF_STEPS_PER_DECADE = 32

#: The Q cutoffs [Hz] of ``action_set="gains+filter"``: ``0.5 * 10**(k / 32)``, k = -23 .. 32, from
#: 0.0955 Hz (the first grid value at or below 0.1 Hz) to 5 Hz, anchored at the default cutoff
#: :data:`~pdilc_gym.qfilters.DEFAULT_Q_CUTOFF_HZ` = 0.5 Hz so that the paper-faithful filter is on
#: the grid (0.5 and 5 Hz are exact). The action maps linearly onto ``k`` (a log scale).
Q_CUTOFF_GRID_HZ: np.ndarray = np.round(
    DEFAULT_Q_CUTOFF_HZ * 10.0 ** (np.arange(-23, 33) / Q_CUTOFF_STEPS_PER_DECADE), 12
)
Q_CUTOFF_GRID_HZ.flags.writeable = False

#: Largest lead [samples] of ``action_set="gains+filter"`` (1.5 s at 5 ms).
LEAD_MAX_SAMPLES = 300

#: The leads [samples] of ``action_set="gains+filter"``: 0 to :data:`LEAD_MAX_SAMPLES` (for trials of
#: at least 301 samples).
LEAD_CHOICES: np.ndarray = np.arange(LEAD_MAX_SAMPLES + 1)
LEAD_CHOICES.flags.writeable = False

#: Frequency bands [Hz] of the learning error's energy features (the last one ends at Nyquist).
FREQ_BANDS_HZ: tuple[tuple[float, float], ...] = ((0.0, 0.1), (0.1, 0.3), (0.3, 1.0), (1.0, 3.0), (3.0, np.inf))

#: Number of equal chunks of the trial in the contour-error profile.
N_PROFILE_CHUNKS = 8

#: Log features are clipped to ``[-LOG_CLIP, LOG_CLIP]``.
LOG_CLIP = 25.0

#: Ratios are floored at this value before the log.
RATIO_FLOOR = 1e-9


class ActionMap:
    """The documented affine mapping between actions in ``[-1, 1]`` and physical gains.

    Parameters
    ----------
    law : str
        Learning law (fixes the gain names).
    action_set : str
        ``"gains"`` or ``"gains+filter"``.
    default_cutoff_hz, default_lead :
        Used by :meth:`gains_to_action` when a ``"gains+filter"`` dict omits them.
    max_lead : int
        Largest lead [samples] of ``"gains+filter"`` (default :data:`LEAD_MAX_SAMPLES`; the
        environments pass ``min(LEAD_MAX_SAMPLES, N - 1)``).
    gain_ranges : str
        A name of :data:`GAIN_RANGE_SETS` (default ``"standard"``).
    """

    def __init__(self, law: str, action_set: str = "gains", default_cutoff_hz: float = DEFAULT_Q_CUTOFF_HZ,
                 default_lead: int = DEFAULT_LEAD_SAMPLES, max_lead: int = LEAD_MAX_SAMPLES,
                 gain_ranges: str = "standard") -> None:
        if not (isinstance(max_lead, (int, np.integer)) and 1 <= max_lead <= LEAD_MAX_SAMPLES):
            raise ValueError(f"max_lead must be an integer from 1 to {LEAD_MAX_SAMPLES}, got {max_lead!r}")
        hi = gain_range_set(gain_ranges)
        self.gain_ranges = gain_ranges
        self.max_lead = int(max_lead)
        self.gain_names = gain_names(law)
        self.with_filter = action_set == "gains+filter"
        self.names = self.gain_names + (("q_cutoff_hz", "lead") if self.with_filter else ())
        missing = [n for n in self.gain_names if n not in hi]
        if missing:  # (a registered law's new gain: a KeyError here before)
            raise ValueError(f"gain(s) {', '.join(missing)} of law {law!r} have no action range in gain_ranges="
                             f"{gain_ranges!r}: add them to pdilc_gym.envs.features.GAIN_RANGE_SETS[{gain_ranges!r}] "
                             f"(each of its sets: {', '.join(GAIN_RANGE_SETS)})")
        self.hi = np.array([hi[n] for n in self.gain_names])
        self.default_cutoff_hz = float(default_cutoff_hz)
        self.default_lead = int(default_lead)
        self.space = spaces.Box(-1.0, 1.0, shape=(len(self.names),), dtype=np.float32)

    @property
    def dim(self) -> int:
        return len(self.names)

    # ------------------------------------------------------------------ action -> physical
    def to_params(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray]:
        """Batched mapping of actions (B, dim) to (gains, cutoff_hz, lead, effective actions).

        The result: gains (B, G), cutoff_hz (B,) or None, lead (B,) or None, the effective actions (B, dim).

        Actions are clipped to ``[-1, 1]`` (any real dtype; huge values clip to the ends);
        non-finite actions or a wrong number of components raise ``ValueError``. The effective
        action is the clipped one with the filter components snapped to their grids.
        """
        a = np.asarray(actions)
        if a.dtype.kind not in "fiub":  # complex would lose its imaginary part with a warning; object, str fail later
            raise ValueError(f"actions must be real numbers, got dtype {a.dtype}")
        single = a.dtype == np.float32
        a = np.asarray(a, dtype=np.float64)
        if a.ndim == 1:
            a = a[None]
        if a.ndim != 2 or a.shape[-1] != self.dim:
            raise ValueError(f"actions must have {self.dim} components ({', '.join(self.names)}), got shape {a.shape}")
        # one compiled pass (it refuses non-finite actions first): clip first (a float64 beyond float32's range must
        # not overflow), then the action space's precision (float32 actions clip to float32 values: no change)
        a, b, ng = np.ascontiguousarray(a), a.shape[0], len(self.gain_names)
        gains, eff = np.empty((b, ng)), np.empty((b, self.dim), dtype=np.float32)
        k, lead = np.zeros(b, dtype=np.int64), np.zeros(b, dtype=np.int64)
        if not kf.actions_to_params(a, not single, self.hi, ng, self.with_filter, Q_CUTOFF_GRID_HZ.size, self.max_lead,
                                    gains, k, lead, eff):
            raise ValueError("actions must be finite")
        if not self.with_filter:
            return gains, None, None, eff
        eff[:, ng] = _cutoff_action(k)  # the filter components snapped to their grids
        eff[:, ng + 1] = self._lead_action(lead)
        return gains, Q_CUTOFF_GRID_HZ[k], lead, eff

    def action_to_gains(self, action: np.ndarray) -> dict[str, float]:
        """One action to a dict by name: the gains, and with ``"gains+filter"`` also
        ``q_cutoff_hz`` [Hz] (float) and ``lead`` [samples] (int)."""
        action = np.asarray(action)
        if action.shape != (self.dim,):
            raise ValueError(f"action must have shape ({self.dim},), got {action.shape}")
        gains, cut, lead, _ = self.to_params(action)
        out = {n: float(v) for n, v in zip(self.gain_names, gains[0])}
        if self.with_filter:
            out["q_cutoff_hz"] = float(cut[0])
            out["lead"] = int(lead[0])
        return out

    # ------------------------------------------------------------------ physical -> action
    def gains_to_action(self, gains: Mapping[str, float] | Sequence[float] | np.ndarray) -> np.ndarray:
        """Gains (a dict by name, or a sequence in :attr:`names` order) to a float32 action.

        Gains outside their range, unknown or missing names raise ``ValueError``. With
        ``"gains+filter"`` a dict may include ``q_cutoff_hz`` (within the grid's range
        :data:`Q_CUTOFF_GRID_HZ`; a value between grid points maps to the nearest one on the log
        scale, which :meth:`action_to_gains` then reports) and ``lead`` (an integer, 0 to
        :attr:`max_lead`); omitted, they default to the configured ones.
        """
        if isinstance(gains, Mapping):
            allowed = set(self.names)
            unknown = sorted(set(gains) - allowed)
            missing = sorted(set(self.gain_names) - set(gains))
            if unknown or missing:
                optional = self.names[len(self.gain_names):]
                also = f" (and optionally {', '.join(optional)})" if optional else ""
                raise ValueError(f"gains must name {', '.join(self.gain_names)}{also}; unknown: {unknown}, missing: {missing}")
            g = np.array([float(gains[n]) for n in self.gain_names])
            cut = float(gains.get("q_cutoff_hz", self.default_cutoff_hz))
            lead = gains.get("lead", self.default_lead)
        else:
            arr = np.asarray(gains, dtype=float).ravel()
            if arr.size != self.dim:
                raise ValueError(f"gains must have {self.dim} values ({', '.join(self.names)}), got {arr.size}")
            g = arr[: len(self.gain_names)]
            cut = float(arr[len(self.gain_names)]) if self.with_filter else self.default_cutoff_hz
            lead = arr[len(self.gain_names) + 1] if self.with_filter else self.default_lead
        for name, value, hi in zip(self.gain_names, g, self.hi):
            if not (np.isfinite(value) and 0.0 <= value <= hi):
                raise ValueError(f"gain {name}={float(value)!r} is outside its action range [0, {hi:g}]")
        a = (2.0 * g / self.hi - 1.0).astype(np.float32)
        if not self.with_filter:
            return a
        lo, hi = Q_CUTOFF_GRID_HZ[0], Q_CUTOFF_GRID_HZ[-1]
        if not (np.isfinite(cut) and lo * (1 - 1e-9) <= cut <= hi * (1 + 1e-9)):
            raise ValueError(f"q_cutoff_hz={cut!r} is outside the action's range [{lo:g}, {hi:g}] Hz")
        k = int(np.argmin(np.abs(np.log(Q_CUTOFF_GRID_HZ / cut))))
        try:
            lead_ok = float(lead) == int(lead) and 0 <= int(lead) <= self.max_lead
        except (TypeError, ValueError, OverflowError):
            lead_ok = False
        if not lead_ok:
            raise ValueError(f"lead={lead!r} is outside the action's leads: an integer from 0 to {self.max_lead} samples")
        return np.concatenate([a, np.array([_cutoff_action(k), self._lead_action(int(lead))], dtype=np.float32)])

    def _lead_action(self, lead):
        return np.float32(2.0 * np.asarray(lead) / self.max_lead - 1.0)


def _cutoff_action(k):
    return np.float32(2.0 * np.asarray(k) / (Q_CUTOFF_GRID_HZ.size - 1) - 1.0)



class FeatureMaker:
    """The observation vector, batched: see the table in :class:`~pdilc_gym.envs.stage_env.PDILCStageEnv`.

    Parameters
    ----------
    n_samples : int
        Samples per trial N.
    ts_s : float
        Sample time [s].
    action_names : sequence of str
        Names of the action components (after the trial features).
    observe_scale : bool
        Append ``log_rms0_um``, the log of trial 0's contour RMS in µm: the run's absolute scale,
        which every other feature (ratios to trial 0) leaves out (``PDILCBench-v1``, ``-v2``).
    observe_axis_scale : bool
        Append ``log_axis_rms0_um_x`` and ``_y``, the logs of trial 0's axis RMS in µm, last
        (``PDILCBench-v2``).
    """

    def __init__(self, n_samples: int, ts_s: float, action_names: Sequence[str], observe_scale: bool = False,
                 observe_axis_scale: bool = False) -> None:
        self.n_samples = int(n_samples)
        freqs = np.fft.rfftfreq(self.n_samples, ts_s)
        mask = np.zeros((freqs.size, len(FREQ_BANDS_HZ)))
        for j, (lo, hi) in enumerate(FREQ_BANDS_HZ):
            mask[(freqs >= lo) & (freqs < hi), j] = 1.0
        mask[-1, -1] = 1.0  # Nyquist belongs to the last band
        # the bands are contiguous runs of rfft bins: band j sums bins [edges[j], edges[j + 1])
        edges = [0]
        for j in range(mask.shape[1]):
            rows = np.flatnonzero(mask[:, j])
            if rows.size and (rows[0] != edges[-1] or not np.array_equal(rows, np.arange(rows[0], rows[-1] + 1))):
                raise ValueError("frequency bands must be contiguous and ordered")  # pragma: no cover - fixed bands
            edges.append(edges[-1] + rows.size)
        if edges[-1] != freqs.size:
            raise ValueError("frequency bands must cover every rfft bin")  # pragma: no cover - fixed bands
        self._band_edges = np.asarray(edges, dtype=np.int64)
        self._float_band_starts = 2 * self._band_edges[:-1]  # band starts in the (re, im) float view of the rfft
        self._empty_bands = np.flatnonzero(np.diff(self._band_edges) == 0)  # bins 1/T apart: trials under 5 s
        bounds = np.linspace(0, self.n_samples, N_PROFILE_CHUNKS + 1).round().astype(int)
        if np.any(np.diff(bounds) <= 0):
            raise ValueError(f"a trial of {self.n_samples} samples is too short for {N_PROFILE_CHUNKS} profile chunks")
        self._chunk_starts = bounds[:-1].astype(np.int64)
        self._chunk_counts = np.diff(bounds).astype(float)
        bands = [_band_name(lo, hi) for lo, hi in FREQ_BANDS_HZ]
        self.names: tuple[str, ...] = (
            ("trial_fraction", "log_rms_ratio", "log_improvement", "log_axis_rms_ratio_x",
             "log_axis_rms_ratio_y", "log_peak_ratio")
            + tuple(bands)
            + tuple(f"log_profile_rms_ratio_{i}" for i in range(N_PROFILE_CHUNKS))
            + tuple(f"action_{n}" for n in action_names)
            + (("log_rms0_um",) if observe_scale else ())
            + (("log_axis_rms0_um_x", "log_axis_rms0_um_y") if observe_axis_scale else ())
        )
        self.observe_scale = bool(observe_scale)
        self.observe_axis_scale = bool(observe_axis_scale)
        self._n_actions = len(action_names)
        n_base = 6 + len(FREQ_BANDS_HZ) + N_PROFILE_CHUNKS
        low = np.full(len(self.names), -LOG_CLIP, dtype=np.float32)
        high = np.full(len(self.names), LOG_CLIP, dtype=np.float32)
        low[0], high[0] = 0.0, 1.0
        low[6 : 6 + len(FREQ_BANDS_HZ)], high[6 : 6 + len(FREQ_BANDS_HZ)] = 0.0, 1.0
        low[n_base : n_base + self._n_actions], high[n_base : n_base + self._n_actions] = -1.0, 1.0
        self.space = spaces.Box(low, high, dtype=np.float32)
        self._n_base = n_base
        self._low, self._high = low.astype(np.float64), high.astype(np.float64)
        # a NaN (diverged trial) reads as the worst value: +LOG_CLIP for logs, 0 for energy shares
        self._nan_fill = high.astype(np.float64).copy()
        self._nan_fill[6 : 6 + len(FREQ_BANDS_HZ)] = 0.0

    def compute(self, metrics, idx: np.ndarray, trial_fraction: np.ndarray, rms: np.ndarray, prev_rms: np.ndarray,
                axis: np.ndarray, peak: np.ndarray, rms0: np.ndarray, axis0: np.ndarray, peak0: np.ndarray,
                last_action: np.ndarray, compiled: bool = False) -> np.ndarray:
        """Observations (k, D) float32 of the members ``idx`` from the batch's latest trial.

        ``rms``, ``prev_rms``, ``rms0``, ``peak``, ``peak0`` have shape (k,); ``axis``, ``axis0``
        (k, 2); ``last_action`` (k, dim); ``trial_fraction`` (k,). Contour and axis RMS in µm.
        ``compiled``: the same numbers from :mod:`pdilc_gym._kernels_features` (for a batch on the
        compiled backend, which has numba loaded); else numpy, the reference.
        """
        if compiled:
            return self._compute_compiled(metrics, idx, trial_fraction, rms, prev_rms, axis, peak, rms0, axis0, peak0,
                                          last_action)
        k = idx.size
        nb = len(FREQ_BANDS_HZ)
        obs = np.empty((k, len(self.names)), dtype=np.float64)
        obs[:, 0] = trial_fraction
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            # all log-ratio features in one pass: numerators and denominators side by side
            num = np.empty((k, 5 + N_PROFILE_CHUNKS))
            den = np.empty_like(num)
            num[:, 0], den[:, 0] = rms, rms0
            num[:, 1], den[:, 1] = prev_rms, rms
            num[:, 2:4], den[:, 2:4] = axis, axis0
            num[:, 4], den[:, 4] = peak, peak0
            ce = _rows(metrics.contour_error_mm, idx)
            num[:, 5:] = 1e3 * np.sqrt(np.add.reduceat(ce * ce, self._chunk_starts, axis=1) / self._chunk_counts)
            den[:, 5:] = rms0[:, None]
            logs = np.log(np.maximum(num / den, RATIO_FLOOR))  # nan stays nan, +inf stays +inf
            obs[:, 1:6] = logs[:, :5]
            obs[:, 6 + nb : self._n_base] = logs[:, 5:]
            spec = _spectrum(metrics.learning_error_mm, idx)
            # |X|^2 summed over both axes and over each band's bins in one pass: the complex bins viewed as
            # adjacent (re, im) float pairs, so band j is the float range [2 e_j, 2 e_{j+1})
            parts = spec.view(np.float64)
            parts = parts * parts
            energy = np.add.reduceat(parts[:, 0] + parts[:, 1], self._float_band_starts, axis=1)  # (k, bands)
            energy[:, self._empty_bands] = 0.0  # a band without bins (short trials): reduceat would repeat a bin
            total = energy.sum(axis=1, keepdims=True)
            obs[:, 6 : 6 + nb] = energy / total
            obs[:, self._n_base : self._n_base + self._n_actions] = last_action
            scales = ([rms0[:, None]] if self.observe_scale else []) + ([axis0] if self.observe_axis_scale else [])
            if scales:  # the trailing scale features, in the order of the names
                obs[:, self._n_base + self._n_actions :] = np.log(np.maximum(np.hstack(scales), RATIO_FLOOR))
        bad = np.isnan(obs)
        if bad.any():
            obs[bad] = self._nan_fill[np.nonzero(bad)[1]]
        np.minimum(np.maximum(obs, self._low, out=obs), self._high, out=obs)
        return obs.astype(np.float32)

    def _compute_compiled(self, metrics, idx, trial_fraction, rms, prev_rms, axis, peak, rms0, axis0, peak0,
                          last_action) -> np.ndarray:
        k = idx.size
        idx = np.ascontiguousarray(idx, dtype=np.int64)
        ce, le, n = metrics.contour_error_mm, metrics.learning_error_mm, self.n_samples
        frac, rms, prev, axis, peak, rms0, axis0, peak0, act = (
            np.ascontiguousarray(v, dtype=float)
            for v in (trial_fraction, rms, prev_rms, axis, peak, rms0, axis0, peak0, last_action))
        if not (ce.shape[1:] == (n,) and le.shape == (ce.shape[0], 2, n) and act.shape == (k, self._n_actions)
                and axis.shape == axis0.shape == (k, 2)
                and frac.shape == rms.shape == prev.shape == peak.shape == rms0.shape == peak0.shape == (k,)):
            # (the kernels index without bounds checks)
            raise ValueError(f"features of {k} members need errors of {n} samples and per-member values of {k} rows")
        spec = _spectrum(le, idx)
        logs = np.empty((k, 5 + N_PROFILE_CHUNKS + int(self.observe_scale) + 2 * int(self.observe_axis_scale)))
        energy = np.empty((k, len(FREQ_BANDS_HZ)))
        kf.ratios(idx, ce, spec.view(np.float64), self._chunk_starts, self._chunk_counts, self._float_band_starts,
                  rms, prev, axis, peak, rms0, axis0, peak0, self.observe_scale, self.observe_axis_scale, RATIO_FLOOR,
                  logs, energy)
        np.log(logs, out=logs)  # numpy's log, as the numpy path (floored: no argument below RATIO_FLOOR)
        obs = np.empty((k, len(self.names)), dtype=np.float32)
        kf.assemble(logs, energy, frac, act, N_PROFILE_CHUNKS, self._nan_fill, self._low, self._high, obs)
        return obs


def is_every_row(idx: np.ndarray, n: int) -> bool:
    """Whether the member indices ``idx`` are ``0, 1, ..., n - 1`` in order (then a slice of every row
    stands for them: views instead of gathered copies)."""
    return idx.size == n and idx[0] == 0 and (n == 1 or (idx[-1] == n - 1 and bool(np.all(idx[1:] - idx[:-1] == 1))))


def _rows(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``a[idx]`` (read only), without the copy when ``idx`` is every row in order."""
    return a if is_every_row(idx, a.shape[0]) else a[idx]


def _spectrum(learning_error_mm: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """The rfft (k, 2, F) of the members' learning errors, both feature paths' input: on all cores for a
    batch, on 1 for a single member (no pool overhead)."""
    return scipy.fft.rfft(_rows(learning_error_mm, idx), axis=-1, workers=-1 if idx.size >= 8 else 1)


def _band_name(lo: float, hi: float) -> str:
    if not np.isfinite(hi):
        return f"band_energy_{lo:g}_hz_to_nyquist"
    return f"band_energy_{lo:g}_to_{hi:g}_hz"
