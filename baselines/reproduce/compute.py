"""Every number of the reproduction report, computed in one place (:func:`compute`) into one
:class:`Results`; the render modules only format what is here."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from pdilc_gym.baselines.reproduce import phaselead
from pdilc_gym.baselines.reproduce._common import (
    CONTOURS,
    COUPLING_ABLATION,
    DEFAULT_Q,
    EDGE_ORDERS,
    EXTENDED_TRIALS,
    FREQ_GRID,
    LAWS,
    LEAD,
    LOWFREQ_HZ,
    PAPER_BANDWIDTH_HZ,
    SWEEP_CUTOFFS_HZ,
    TABLE2_LAWS,
    TAIL_S,
    q_name,
)
from pdilc_gym.baselines.reproduce.numerics import (
    ff_response,
    first_markov,
    operator_of,
    plant_bandwidth_hz,
    run_norm_optimal,
    sigma_row,
    tail_stats,
    top_sv,
)
from pdilc_gym.contours import make_contour
from pdilc_gym.ilc import run_ilc
from pdilc_gym.laws import paper_gains, pid_learning_coefficients
from pdilc_gym.lifted import LiftedModel, frequency_check
from pdilc_gym.qfilters import DEFAULT_Q_CUTOFF_HZ, PAPER_EQ17, QFilter
from pdilc_gym.stage import Stage

__all__ = ["Results", "compute", "q_variants"]


def _full_run(*args, **kwargs):
    """:func:`~pdilc_gym.ilc.run_ilc` followed to the end or to its numerical blow-up (|u| > 1e6 V), which the
    report states, not stopped at the environments' divergence rule (``divergence_factor=None``)."""
    return run_ilc(*args, divergence_factor=None, **kwargs)


@dataclass
class Results:
    """All numbers of one report run (see the section each field feeds)."""

    trials: int
    quick: bool
    stage: Stage
    contours: dict = field(default_factory=dict)
    plants: list = field(default_factory=list)          # 1: one dict per axis
    sigma: list = field(default_factory=list)           # 2: SigmaRow
    sigma_core: dict = field(default_factory=dict)      # 2: (contour, law) -> SigmaMax of the core
    sigma_q: dict = field(default_factory=dict)         # 2: QFilter -> (sigma_max(Q), method)
    q_dc: dict = field(default_factory=dict)            # 2: QFilter -> DC gain of its operator
    h1: tuple = (float("nan"), float("nan"))            # 1, 2: first Markov parameters [mm/V]
    freq: dict = field(default_factory=dict)            # 3: (contour, law, q kind) -> FrequencyCheck
    curves: dict = field(default_factory=dict)          # 4: (contour, law) -> LearningCurve
    extended: dict = field(default_factory=dict)        # 4, 5: 1000-trial curves
    slow: dict = field(default_factory=dict)            # 4: why the paper's gains learn slowly
    tails: dict = field(default_factory=dict)           # 4, 6: (contour, run) -> TailStats
    paper_q_runs: dict = field(default_factory=dict)    # 7: (q kind, law) -> LearningCurve
    edge: dict = field(default_factory=dict)            # 6: (Q label, law) -> TailStats
    ablation: dict = field(default_factory=dict)        # 5: (contour, kp_c, kd_c) -> LearningCurve
    sweep: list = field(default_factory=list)           # 7: one dict per cutoff
    eq17_poles: np.ndarray = field(default_factory=lambda: np.roots(PAPER_EQ17[1]))
    max_feedforward_v: float = float("nan")             # 7
    phaselead: phaselead.PhaseLeadResult | None = None  # 8
    timings: dict = field(default_factory=dict)


def q_variants(quick: bool) -> list[QFilter]:
    """The Q-filters of Table 2 (only the default in quick mode)."""
    if quick:
        return [DEFAULT_Q]
    out = [QFilter("none"), QFilter("paper-eq17"), QFilter("paper-eq17-dc")]
    for fc in sorted({0.3, 0.5, float(DEFAULT_Q_CUTOFF_HZ)}):
        out.append(QFilter("butter", fc, 3))
    return out


def _plants(stage: Stage) -> list[dict]:
    cfg = stage.config
    h1 = first_markov(stage)
    rows = []
    for i, (plant, pid) in enumerate(((cfg.plant_x, cfg.pid_x), (cfg.plant_y, cfg.pid_y))):
        num, den = (np.asarray(p, dtype=float) for p in plant)
        rows.append(dict(axis="xy"[i], num=num, den=den, dc_gain=float(np.polyval(num, 0) / np.polyval(den, 0)),
                         zeros=np.roots(num), bandwidth_hz=plant_bandwidth_hz(num, den),
                         paper_bandwidth_hz=PAPER_BANDWIDTH_HZ[i], pid=pid, h1=h1[i],
                         max_pole=float(np.abs(stage.axes[i].closed_loop_poles).max())))
    return rows


def _slow_learning(res: Results) -> dict:
    """Section 4's numbers on why the paper's gains learn slowly (Q none, lead 1)."""
    st, ts = res.stage, res.stage.ts_s
    n = res.contours["sector"].n_samples
    coeff = {c: pid_learning_coefficients(paper_gains(c, "pdilc")["kp_x"], paper_gains(c, "pdilc")["ki_x"],
                                          paper_gains(c, "pdilc")["kd_x"], ts) for c in CONTOURS}
    per_freq = []
    for f in LOWFREQ_HZ:
        z = np.exp(2j * np.pi * f * ts)
        row = {}
        for cname in CONTOURS:
            a, b = coeff[cname]
            for axis in (0, 1):
                gz = ff_response(st, axis, f)
                r = abs(1 - (a * z ** LEAD + b * z ** (LEAD - 1)) * gz)
                row[(cname, axis)] = (float(abs(gz)), float(r), math.log(0.05) / math.log(r) if r < 1 else math.inf)
        per_freq.append((f, row))
    fr = np.fft.rfftfreq(n, ts)
    energy = {}
    for cname in CONTOURS:
        spec = np.abs(np.fft.rfft(res.curves[(cname, "pdilc")].first.contour_error_mm[0])) ** 2
        energy[cname] = float(spec[fr <= 0.1].sum() / spec.sum())
    fgrid = np.linspace(1e-3, 5.0, 5000)
    zg = np.exp(2j * np.pi * fgrid * ts)
    peaks = [float(np.abs(ff_response(st, a_, fgrid)).max()) for a_ in (0, 1)]
    best = {}
    for cname in CONTOURS:
        a, b = coeff[cname]
        best[cname] = 1 - min(float(np.abs(1 - (a * zg ** LEAD + b * zg ** (LEAD - 1)) * ff_response(st, a_, fgrid)).min())
                              for a_ in (0, 1))
    return dict(per_freq=per_freq, energy_below_0p1=energy, g_peak=peaks, best_removal=best,
                alpha={c: coeff[c][0] for c in CONTOURS})


def _sweep_task(res: Results, fc: float, n_trials: int) -> None:
    q = QFilter("butter", fc, 3)
    c = res.contours["sector"]
    st = res.stage
    model = LiftedModel(st, c, "pdilc", paper_gains("sector", "pdilc"), q, LEAD)
    sx, sy, sc = (top_sv(op)[0] for op in (model.axis_operator(0), model.axis_operator(1), model.coupled_operator()))
    fcheck = frequency_check(st, "pdilc", paper_gains("sector", "pdilc"), q, LEAD, c, n_freq=FREQ_GRID)
    row = dict(cutoff=fc, sx=sx, sy=sy, sc=sc, fx=fcheck.first_exceed_hz("x"), fy=fcheck.first_exceed_hz("y"))
    for law in ("pdilc", "ccilc"):
        row[law] = _full_run(c, law, "paper", trials=n_trials, q_filter=q, lead=LEAD, stage=st)
    res.sweep.append(row)


def _edge_task(res: Results, trials: int) -> None:
    c, st = res.contours["sector"], res.stage
    k_tail = int(round(TAIL_S / st.ts_s))
    for order in EDGE_ORDERS:
        q = QFilter("butter", DEFAULT_Q_CUTOFF_HZ, order)
        for law in ("pdilc", "ccilc"):
            if order == 3:
                m, label = res.curves[("sector", law)].last, q_name(q)
            else:
                label = f"butter {order}, {DEFAULT_Q_CUTOFF_HZ:g} Hz"
                m = _full_run(c, law, "paper", trials=trials, q_filter=q, lead=LEAD, stage=st).last
            res.edge[(label, law)] = tail_stats(m, c.t_s, k_tail)
    n_none = min(trials, 40)
    for law in ("pdilc", "ccilc"):
        m = _full_run(c, law, "paper", trials=n_none, q_filter=QFilter("none"), lead=LEAD, stage=st).last
        res.edge[(f"none ({n_none} trials, before it diverges)", law)] = tail_stats(m, c.t_s, k_tail)


def _paper_tasks(res: Results, qs: list[QFilter], ext: int) -> list[tuple[str, Callable[[], None]]]:
    """Sections 2-3: Table 2, the core's cross-check, sigma_max(Q) and the frequency check."""
    st, contours = res.stage, res.contours
    tasks: list[tuple[str, Callable[[], None]]] = []
    for cname in CONTOURS:
        for law in TABLE2_LAWS:
            for q in qs:
                tasks.append((f"sigma {cname} {law} {q_name(q)}",
                              lambda cname=cname, law=law, q=q: res.sigma.append(sigma_row(st, contours[cname], law, q))))

    def core_check():
        for cname in CONTOURS:
            for law in TABLE2_LAWS:
                res.sigma_core[(cname, law)] = LiftedModel(st, contours[cname], law, paper_gains(cname, law),
                                                           DEFAULT_Q, LEAD).sigma_max()

    def sigma_q():
        n = contours["sector"].n_samples
        for q in qs:
            qop = q.operator(n, st.ts_s)
            res.q_dc[q] = float(qop.dc_gain())
            res.sigma_q[q] = (1.0, "identity") if q.kind == "none" else top_sv(operator_of(qop))

    def freq():
        for cname in CONTOURS:
            for law in ("pdilc", "ccilc"):
                for q in (QFilter("none"), DEFAULT_Q):
                    res.freq[(cname, law, q.kind)] = frequency_check(st, law, paper_gains(cname, law), q, LEAD,
                                                                     contours[cname], n_freq=FREQ_GRID)
    return tasks + [("sigma cross-check (core)", core_check), ("sigma_max(Q)", sigma_q), ("frequency check", freq)]


def _learning_tasks(res: Results, trials: int, ext: int) -> list[tuple[str, Callable[[], None]]]:
    """Sections 4-7: learning curves, norm-optimal, the paper's Q variants, trial end, ablation."""
    st, contours = res.stage, res.contours
    tasks: list[tuple[str, Callable[[], None]]] = []
    for cname in CONTOURS:
        for law in LAWS:
            def task(cname=cname, law=law):
                res.curves[(cname, law)] = _full_run(contours[cname], law, "paper", trials=trials, q_filter=DEFAULT_Q,
                                                   lead=LEAD, stage=st)
                if ext:
                    res.extended[(cname, law)] = _full_run(contours[cname], law, "paper", trials=ext,
                                                         q_filter=DEFAULT_Q, lead=LEAD, stage=st)
            tasks.append((f"ILC {cname} {law}", task))
        if not res.quick:
            tasks.append((f"norm-optimal {cname}", lambda cname=cname: res.curves.__setitem__(
                (cname, "norm-optimal"), run_norm_optimal(st, contours[cname], trials))))

    def paper_q():
        for q in (QFilter("none"), QFilter("paper-eq17"), QFilter("paper-eq17-dc")):
            for law in ("pdilc", "ccilc"):
                res.paper_q_runs[(q.kind, law)] = _full_run(contours["sector"], law, "paper", trials=ext or trials,
                                                          q_filter=q, lead=LEAD, stage=st)

    def ablation():
        for cname in CONTOURS:
            for kp_c, kd_c in COUPLING_ABLATION:
                g = paper_gains(cname, "ccilc")
                g.update(kp_c=kp_c, kd_c=kd_c)
                res.ablation[(cname, kp_c, kd_c)] = _full_run(contours[cname], "ccilc", g, trials=trials,
                                                            q_filter=DEFAULT_Q, lead=LEAD, stage=st)
    return tasks + [("paper Q variants in simulation", paper_q), ("trial-end check", lambda: _edge_task(res, trials)),
                    ("CCILC coupling ablation", ablation)]


def _derive(res: Results) -> None:
    """Numbers derived from the runs (no new simulation)."""
    k_tail = int(round(TAIL_S / res.stage.ts_s))
    for cname in CONTOURS:
        t_s = res.contours[cname].t_s
        res.tails[(cname, "pid")] = tail_stats(res.curves[(cname, "pdilc")].first, t_s, k_tail)
        for law in ("pdilc", "ccilc"):
            res.tails[(cname, law)] = tail_stats(res.curves[(cname, law)].last, t_s, k_tail)
            if (cname, law) in res.extended:
                res.tails[(cname, law, "extended")] = tail_stats(res.extended[(cname, law)].last, t_s, k_tail)
    res.slow = _slow_learning(res)
    res.max_feedforward_v = max(float(np.abs(c.last.feedforward_v).max()) for c in res.curves.values())


def compute(trials: int, quick: bool) -> Results:
    """Run everything the report shows.

    Parameters
    ----------
    trials : int
        Learning trials per curve (100 for the committed report).
    quick : bool
        Reduced run for tests: only the default Q in Table 2, no norm-optimal, no extended runs,
        two sweep cutoffs and a coarse phase-lead grid.
    """
    stage = Stage()
    res = Results(trials=trials, quick=quick, stage=stage)
    res.contours = {name: make_contour(name, ts_s=stage.ts_s) for name in CONTOURS}
    res.plants = _plants(stage)
    res.h1 = first_markov(stage)
    cutoffs = (sorted({0.3, float(DEFAULT_Q_CUTOFF_HZ)}) if quick
               else sorted(set(SWEEP_CUTOFFS_HZ) | {float(DEFAULT_Q_CUTOFF_HZ)}))
    ext = 0 if quick else max(EXTENDED_TRIALS, trials)
    tasks = _paper_tasks(res, q_variants(quick), ext) + _learning_tasks(res, trials, ext)
    tasks += [(f"Q sweep {fc:g} Hz", lambda fc=fc: _sweep_task(res, fc, ext or trials)) for fc in cutoffs]
    tasks.append(("derived numbers", lambda: _derive(res)))
    tasks.append(("phase-lead section", lambda: setattr(res, "phaselead", phaselead.compute_phaselead(
        stage, res.contours, quick))))
    with tqdm(total=len(tasks), file=sys.stderr, desc="reproduce", unit="task", dynamic_ncols=True) as bar:
        for desc, fn in tasks:
            bar.set_postfix_str(desc, refresh=True)
            t0 = time.perf_counter()
            fn()
            res.timings[desc] = time.perf_counter() - t0
            bar.update(1)
    return res
