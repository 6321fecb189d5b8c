"""Section 8 of the reproduction report, beyond the paper: phase-lead learning (PAPER-NOTES D9).

The paper's law learns with a lead of one sample. Both closed loops (feedforward -> position) lag
the reference by a large phase, so the same PID-type law with a lead of tens of samples learns
content the one-sample law cannot. This module computes, for kp = 3 on both axes (ki = kd = 0):

* the phase of the two closed loops against frequency and the equivalent delay in samples;
* the frequency-domain learning condition |Q (1 - z^lead L G)| <= 1 on a (lead, cutoff) grid;
* the final contour RMS after :data:`MAP_TRIALS` trials on a (lead, cutoff) grid for TDILC and
  PDILC on both paper contours, with the divergence rule of :mod:`pdilc_gym.divergence`;
* sigma_max of the lifted M at the best cell of each map (:func:`pdilc_gym.lifted.sigma_max`).

Everything goes through the core's public API (``run_ilc``, ``lifted.frequency_check``,
``lifted.sigma_max``). The grids reach :data:`MAX_LEAD_SAMPLES`, the largest lead of the env's
``action_set="gains+filter"``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pdilc_gym.envs.features import LEAD_MAX_SAMPLES
from pdilc_gym.ilc import LearningCurve, run_ilc
from pdilc_gym.laws import gain_names
from pdilc_gym.lifted import frequency_check, sigma_max
from pdilc_gym.qfilters import QFilter
from pdilc_gym.stage import Stage

__all__ = ["CHECK_POINTS", "MAP_TRIALS", "MAX_LEAD_SAMPLES", "PHASE_LAWS", "PhaseLeadResult", "compute_phaselead",
           "condition_cell", "kp_only_gains", "map_run", "q_of"]

#: The largest lead [samples] of the maps: the env's ``gains+filter`` range (1.5 s at 5 ms).
MAX_LEAD_SAMPLES = LEAD_MAX_SAMPLES
#: Proportional learning gain on both axes for this section [V/mm] (ki = kd = 0).
KP = 3.0
#: Learning trials per map cell.
MAP_TRIALS = 20
#: Laws of the map (the paper's contours with the time- and the position-domain law).
PHASE_LAWS = ("tdilc", "pdilc")
#: Butterworth order of the map's Q-filters (zero-phase, like the default).
Q_ORDER = 3
#: Cutoff range of the map [Hz] (log-spaced).
CUTOFF_RANGE_HZ = (0.1, 5.0)
#: (cutoff [Hz], lead [samples]) points quoted in issue 9, run when the core accepts the lead.
CHECK_POINTS = ((0.5, 1), (2.0, 100), (2.0, 150))
#: Frequencies [Hz] of the phase table.
PHASE_TABLE_HZ = (0.05, 0.1, 0.17, 0.3, 0.5, 0.7, 1.0, 2.0, 5.0)
#: Frequency grid of the learning condition per (lead, cutoff) cell (0.0125 Hz resolution).
COND_N_FREQ = 8001
#: Magnitude above 1 that counts as a violated learning condition (round-off margin).
COND_TOL = 1e-6


def kp_only_gains(law: str, kp: float = KP) -> dict[str, float]:
    """Gains of ``law`` with kp on both axes and every other gain 0.

    >>> kp_only_gains("tdilc")
    {'kp_x': 3.0, 'ki_x': 0.0, 'kd_x': 0.0, 'kp_y': 3.0, 'ki_y': 0.0, 'kd_y': 0.0}
    """
    return {name: (float(kp) if name.startswith("kp_") else 0.0) for name in gain_names(law)}


def q_of(cutoff_hz: float) -> QFilter:
    """The map's Q-filter at one cutoff."""
    return QFilter("butter", cutoff_hz=float(cutoff_hz), order=Q_ORDER)


def grids(quick: bool, max_lead: int = MAX_LEAD_SAMPLES) -> dict[str, np.ndarray]:
    """Lead [samples] and cutoff [Hz] grids of the RMS map and of the learning condition.

    >>> g = grids(True, 50)
    >>> g["map_leads"].tolist(), g["map_cutoffs_hz"].round(3).tolist()
    ([0, 10, 20, 30, 40, 50], [0.1, 0.266, 0.707, 1.88, 5.0])
    """
    n_lead, n_cut = (6, 5) if quick else (26, 16)
    lo, hi = np.log10(CUTOFF_RANGE_HZ[0]), np.log10(CUTOFF_RANGE_HZ[1])
    return dict(map_leads=np.unique(np.linspace(0, max_lead, n_lead).round().astype(int)),
                map_cutoffs_hz=np.logspace(lo, hi, n_cut),
                cond_leads=np.unique(np.linspace(0, max_lead, 11 if quick else min(max_lead + 1, 101)).round().astype(int)),
                cond_cutoffs_hz=np.logspace(lo, hi, 9 if quick else 41))


@dataclass
class PhaseLeadResult:
    """Numbers of section 8 (arrays indexed [lead, cutoff] unless noted)."""

    max_lead: int
    kp: float
    trials: int
    ts_s: float
    freq_hz: np.ndarray                      # phase plot grid [Hz]
    phase_deg: np.ndarray                    # (2, F) unwrapped phase of G_x, G_y [deg]
    delay_samples: np.ndarray                # (2, F) -phase / (w Ts) [samples]
    magnitude: np.ndarray                    # (2, F) |G| [mm/V]
    cond_leads: np.ndarray
    cond_cutoffs_hz: np.ndarray
    cond_max: np.ndarray                     # max over f and both axes of |Q (1 - z^lead L G)|
    cond_first_exceed_hz: np.ndarray         # lowest f where it exceeds 1 (NaN: holds everywhere)
    noq_first_exceed_hz: np.ndarray          # per cond lead, Q none: (L, 2) for x, y (NaN: never)
    map_leads: np.ndarray
    map_cutoffs_hz: np.ndarray
    rms_um: dict = field(default_factory=dict)       # (contour, law) -> final RMS [µm]
    rms0_um: dict = field(default_factory=dict)      # (contour, law) -> trial-0 RMS [µm] (one value)
    diverged: dict = field(default_factory=dict)     # (contour, law) -> bool array
    map_cond_holds: np.ndarray | None = None         # condition holds at each map cell
    best: dict = field(default_factory=dict)         # (contour, law) -> dict(lead, cutoff_hz, rms_um, ...)
    checks: list = field(default_factory=list)       # issue 9's points: dict(contour, law, cutoff_hz, lead, ...)


def map_run(stage: Stage, contour, law: str, lead: int, cutoff_hz: float, trials: int = MAP_TRIALS) -> LearningCurve:
    """One map cell: ``run_ilc`` with kp = 3 on both axes."""
    return run_ilc(contour, law, kp_only_gains(law), trials=trials, q_filter=q_of(cutoff_hz), lead=int(lead),
                   stage=stage)


def _phase(stage: Stage) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    f = np.logspace(-2.5, np.log10(0.5 / stage.ts_s), 4000)
    z = np.exp(2j * np.pi * f * stage.ts_s)
    g = np.array([np.polyval(ax.ff_b[::-1], 1 / z) / np.polyval(ax.cl_a[::-1], 1 / z) for ax in stage.axes])
    ph = np.unwrap(np.angle(g), axis=1)
    delay = -ph / (2 * np.pi * f * stage.ts_s)
    return f, np.degrees(ph), delay, np.abs(g)


def condition_cell(stage: Stage, contour, lead: int, q: QFilter) -> tuple[float, float, float]:
    """Learning condition of kp-only learning at one (lead, Q): (max over f > 0 and both axes of
    |Q (1 - z^lead L G)|, lowest f [Hz] where x exceeds 1 + :data:`COND_TOL`, the same for y; NaN: never).

    DC is left out: there G(1) = 0 (the PID's integrator) and the magnitude is |Q(1)| = 1 up to the
    round-off of the filter's polynomials (about 3e-9 at a 0.1 Hz cutoff).
    """
    fcheck = frequency_check(stage, "tdilc", kp_only_gains("tdilc"), q, int(lead), contour, n_freq=COND_N_FREQ)
    pos = fcheck.freq_hz > 0
    out = [float(max(fcheck.magnitude_x[pos].max(), fcheck.magnitude_y[pos].max()))]
    for mag in (fcheck.magnitude_x, fcheck.magnitude_y):
        ex = fcheck.freq_hz[pos][mag[pos] > 1 + COND_TOL]
        out.append(float(ex[0]) if ex.size else float("nan"))
    return out[0], out[1], out[2]


def _condition(stage: Stage, contour, g: dict) -> tuple:
    """Learning condition on the condition grid (tdilc with kp only; PDILC's is the same, see render)."""
    leads, cuts = g["cond_leads"], g["cond_cutoffs_hz"]
    cmax = np.zeros((leads.size, cuts.size))
    first = np.full((leads.size, cuts.size), np.nan)
    noq = np.full((leads.size, 2), np.nan)
    for i, lead in enumerate(leads):
        for j, fc in enumerate(cuts):
            cmax[i, j], fx, fy = condition_cell(stage, contour, int(lead), q_of(fc))
            first[i, j] = np.nanmin([fx, fy]) if np.isfinite([fx, fy]).any() else np.nan
        noq[i] = condition_cell(stage, contour, int(lead), QFilter("none"))[1:]
    return cmax, first, noq


def _map(stage: Stage, contours: dict, res: PhaseLeadResult) -> None:
    for cname, c in contours.items():
        for law in PHASE_LAWS:
            rms = np.full((res.map_leads.size, res.map_cutoffs_hz.size), np.nan)
            div = np.zeros(rms.shape, dtype=bool)
            for i, lead in enumerate(res.map_leads):
                for j, fc in enumerate(res.map_cutoffs_hz):
                    cur = map_run(stage, c, law, int(lead), float(fc), res.trials)
                    rms[i, j] = float(cur.contour_rms_um[-1])
                    div[i, j] = cur.diverged
                    res.rms0_um[(cname, law)] = float(cur.contour_rms_um[0])
            res.rms_um[(cname, law)] = rms
            res.diverged[(cname, law)] = div


def _best(stage: Stage, contours: dict, res: PhaseLeadResult, with_sigma: set) -> None:
    for (cname, law), rms in res.rms_um.items():
        ok = ~res.diverged[(cname, law)] & np.isfinite(rms)
        entry: dict = {}
        for key, mask in (("best", ok), ("best_safe", ok & res.map_cond_holds)):
            if not mask.any():
                entry[key] = None
                continue
            i, j = np.unravel_index(np.argmin(np.where(mask, rms, np.inf)), rms.shape)
            entry[key] = dict(lead=int(res.map_leads[i]), cutoff_hz=float(res.map_cutoffs_hz[j]),
                              rms_um=float(rms[i, j]), cond_holds=bool(res.map_cond_holds[i, j]))
        b = entry["best"]
        entry["sigma"] = None
        if b is not None and (cname, law) in with_sigma:
            entry["sigma"] = sigma_max(stage, contours[cname], law, kp_only_gains(law), q_of(b["cutoff_hz"]), b["lead"])
        res.best[(cname, law)] = entry


def _checks(stage: Stage, contours: dict, res: PhaseLeadResult) -> None:
    for cname, c in contours.items():
        for law in PHASE_LAWS:
            for fc, lead in CHECK_POINTS:
                row = dict(contour=cname, law=law, cutoff_hz=fc, lead=lead, run=lead <= res.max_lead)
                if row["run"]:
                    cur = map_run(stage, c, law, lead, fc, res.trials)
                    row.update(rms_um=float(cur.contour_rms_um[-1]), rms0_um=float(cur.contour_rms_um[0]),
                               diverged=cur.diverged, growing=bool(cur.contour_rms_um[-1] > cur.contour_rms_um[0]))
                res.checks.append(row)


def compute_phaselead(stage: Stage, contours: dict, quick: bool = False,
                      max_lead: int = MAX_LEAD_SAMPLES) -> PhaseLeadResult:
    """All numbers of section 8.

    Parameters
    ----------
    stage : Stage
    contours : dict
        Name -> Contour (the paper's two).
    quick : bool
        Coarse grids and sigma_max only for the first contour's TDILC best cell.
    max_lead : int
        Largest lead of the grids [samples], at most :data:`MAX_LEAD_SAMPLES`.
    """
    if not (isinstance(max_lead, (int, np.integer)) and 1 <= max_lead <= MAX_LEAD_SAMPLES):
        raise ValueError(f"max_lead must be an integer from 1 to {MAX_LEAD_SAMPLES}, got {max_lead!r}")
    g = grids(quick, int(max_lead))
    first_contour = next(iter(contours.values()))
    f, ph, delay, mag = _phase(stage)
    cmax, first, noq = _condition(stage, first_contour, g)
    res = PhaseLeadResult(int(max_lead), KP, MAP_TRIALS, stage.ts_s, f, ph, delay, mag, g["cond_leads"],
                          g["cond_cutoffs_hz"], cmax, first, noq, g["map_leads"], g["map_cutoffs_hz"])
    res.map_cond_holds = np.array([[condition_cell(stage, first_contour, int(lead), q_of(fc))[0] <= 1 + COND_TOL
                                    for fc in res.map_cutoffs_hz] for lead in res.map_leads])
    _map(stage, contours, res)
    with_sigma = {(next(iter(contours)), PHASE_LAWS[0])} if quick else {(c, law) for c in contours for law in PHASE_LAWS}
    _best(stage, contours, res, with_sigma)
    _checks(stage, contours, res)
    return res
