"""Paper reproduction report (issue 2): Ling et al. (2018), PID + PDILC versus PID + CCILC.

Runs the paper's setting on the simulated stage and writes ``DIR/REPRODUCTION.md`` and
``DIR/figures/reproduction_*.png``, putting every number we reproduce beside the paper's
(``PAPER-NOTES.md``, decisions D1-D8):

1. the setup as used (plants, PID, Ts, N, contours, Table 1 gains, lead, Q-filter);
2. Table 2, sigma_max(M) of the lifted learning matrix, for several Q-filters;
3. the frequency-domain learning condition |Q (1 - z^lambda L G)| <= 1;
4. learning curves (contour RMS versus trial) and trials to the paper's reductions;
5. PDILC versus CCILC in simulation;
6. contour plots like the paper's Figs. 6 and 8;
7. what differs from the paper and why, with a Q-cutoff sweep.

Usage::

    python -m baselines.reproduce --out docs              # the committed copy (docs/REPRODUCTION.md)
    python -m baselines.reproduce --out /tmp/r --quick    # 10 trials, no norm-optimal, fewer sigma variants

Every file is written atomically (a temporary file in the same directory, then ``os.replace``).
Progress goes to stderr (tqdm).
"""

from __future__ import annotations

import argparse
import io
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import scipy.signal
from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, svds
from tqdm import tqdm

import pdilc_gym
from pdilc_gym import paper
from pdilc_gym._io import atomic_write
from pdilc_gym.contours import make_contour
from pdilc_gym.ilc import ILCBatch, LearningCurve, run_ilc
from pdilc_gym.laws import DEFAULT_DX_FLOOR_MM, paper_gains, pid_learning_coefficients
from pdilc_gym.lifted import LiftedModel, frequency_check
from pdilc_gym.normopt import DEFAULT_NORM_OPTIMAL_WEIGHT, NormOptimalLaw
from pdilc_gym.qfilters import DEFAULT_Q_CUTOFF_HZ, PAPER_EQ17, QFilter
from pdilc_gym.stage import Stage

__all__ = ["main", "PAPER_TABLE2", "PAPER_REDUCTION_PCT", "build_parser"]

#: Table 2 of the paper, sigma_max(M).
PAPER_TABLE2 = paper.TABLE2_SIGMA_MAX
#: The paper's experimental contour-RMS reductions with PID & PDILC [%] (sections 4.3.1, 4.3.2).
PAPER_REDUCTION_PCT = paper.REDUCTION_PCT
#: The paper's open-loop bandwidths of the x and y plants [Hz] (section 4.1).
PAPER_BANDWIDTH_HZ = paper.BANDWIDTH_HZ
#: PAPER-NOTES D7: |1 - alpha G| exceeds 1 from roughly this band upwards [Hz].
D7_ESTIMATE_HZ = (0.5, 0.7)

CONTOURS = ("sector", "parabola")
LAWS = ("tdilc", "pdilc", "ccilc")
TABLE2_LAWS = ("pdilc", "ccilc")
LABEL = {"pid": "PID only", "tdilc": "PID+TDILC", "pdilc": "PID+PDILC", "ccilc": "PID+CCILC",
         "norm-optimal": "norm-optimal"}
COLOR = {"pid": "0.45", "tdilc": "tab:green", "pdilc": "tab:blue", "ccilc": "tab:red", "norm-optimal": "tab:purple"}
REDUCTION_LEVELS = (90, 95, 97, 99)
CHECKPOINTS = (0, 10, 20, 50)
SWEEP_CUTOFFS_HZ = (0.2, 0.3, 0.5, 0.7, 1.0)
EXTENDED_TRIALS = 1000
LEAD = 1
TAIL_S = 0.5  # the trial's end examined in section 6 [s]
EDGE_ORDERS = (1, 2, 3)
COUPLING_ABLATION = ((1.0, 0.5), (1.0, 0.0), (0.0, 0.5), (0.0, 0.0))  # CCILC (kp_c, kd_c): Table 1 first  # Butterworth orders compared at the trial's end (section 6)
FREQ_GRID = 40001  # 0.0025 Hz resolution from 0 to the 100 Hz Nyquist rate
LOWFREQ_HZ = (0.01, 0.03, 0.07, 0.1, 0.2, 0.3, 0.5)
REPO = Path(__file__).resolve().parent.parent


# ================================================================================== numerics
def _top_sv(op: LinearOperator) -> tuple[float, str]:
    """Largest singular value of a LinearOperator and the method that produced it.

    PROPACK (Lanczos bidiagonalisation, scipy ``svds(solver="propack")``) first: it copes with
    the clustered top singular values of M without a low-pass Q, where ARPACK on M^T M does not
    converge (CCILC, Q none) or needs minutes (eq. 17 as printed). ARPACK and then a dense SVD
    are the fallbacks.
    """
    m, n = op.shape
    kmax = int(min(m, n, 2500))
    try:
        s = svds(op, k=1, solver="propack", return_singular_vectors=False, maxiter=kmax, random_state=0, tol=1e-10)
        return float(np.max(s)), "PROPACK"
    except Exception:  # noqa: BLE001 - fall back to the next method
        pass
    try:
        s = svds(op, k=1, which="LM", return_singular_vectors=False, tol=1e-10, maxiter=20000,
                 v0=np.ones(n) / math.sqrt(n))
        return float(np.max(s)), "ARPACK"
    except ArpackNoConvergence:
        pass
    dense = np.column_stack([op.matvec(e) for e in np.eye(n)])
    return float(np.linalg.svd(dense, compute_uv=False)[0]), "dense"


def _operator_of(qop) -> LinearOperator:
    n = qop.n
    return LinearOperator((n, n), matvec=lambda v: qop.apply(np.ravel(v)),
                          rmatvec=lambda v: qop.apply_transpose(np.ravel(v)), dtype=float)


def _block_triangular_rho(model: LiftedModel) -> float | None:
    """Exact spectral radius of the coupled M when each of its four N x N blocks is lower triangular.

    With a causal Q (none, eq. 17) and lead >= 1 every block of M is lower triangular, so the
    eigenvalues are those of the N 2 x 2 matrices formed by the blocks' diagonal entries. Found by
    probing the operator column by column (2N matvecs); returns None when the probed matrix is
    not block lower triangular (then the caller uses ARPACK).
    """
    op = model.coupled_operator()
    n = model.n
    diag = np.zeros((n, 2, 2))
    upper = 0.0
    scale = 0.0
    e = np.zeros(2 * n)
    for j in range(2 * n):
        e[j] = 1.0
        col = op.matvec(e)
        e[j] = 0.0
        k, b = j % n, j // n
        diag[k, 0, b] = col[k]
        diag[k, 1, b] = col[n + k]
        if k:
            upper = max(upper, float(np.abs(col[:k]).max()), float(np.abs(col[n:n + k]).max()))
        scale = max(scale, float(np.abs(col).max()))
    if upper > 1e-9 * max(scale, 1e-300):
        return None
    return float(np.abs(np.linalg.eigvals(diag)).max())


@dataclass
class SigmaRow:
    contour: str
    law: str
    q: QFilter
    x: float
    y: float
    stacked: float
    coupled: float
    rho: float
    rho_method: str
    methods: str
    seconds: float

    @property
    def block(self) -> float:
        return max(self.x, self.y)


def _causal(q: QFilter) -> bool:
    return q.kind != "butter"


def sigma_row(stage: Stage, contour, law: str, q: QFilter, with_rho: bool = True) -> SigmaRow:
    t0 = time.perf_counter()
    model = LiftedModel(stage, contour, law, paper_gains(contour.name, law), q, LEAD)
    vals, methods = [], []
    for op in (model.axis_operator(0), model.axis_operator(1), model.stacked_operator(), model.coupled_operator()):
        v, how = _top_sv(op)
        vals.append(v)
        methods.append(how)
    rho, rho_method = float("nan"), "skipped"
    if with_rho:
        exact = _block_triangular_rho(model) if _causal(q) else None
        if exact is not None:
            rho, rho_method = exact, "exact (block-triangular)"
        else:
            rho, rho_method = float(model.spectral_radius()), "ARPACK"
    return SigmaRow(contour.name, law, q, *vals, rho, rho_method, "/".join(sorted(set(methods))),
                    time.perf_counter() - t0)


def _first_markov(stage: Stage) -> tuple[float, float]:
    return tuple(float(ax.markov_ff(3)[1]) for ax in stage.axes)  # type: ignore[return-value]


def _ff_response(stage: Stage, axis: int, freq_hz) -> np.ndarray:
    model = stage.axes[axis]
    z = np.exp(2j * np.pi * np.asarray(freq_hz, dtype=float) * stage.ts_s)
    return np.polyval(model.ff_b[::-1], 1 / z) / np.polyval(model.cl_a[::-1], 1 / z)


def _plant_bandwidth_hz(num, den) -> float:
    w = np.logspace(-3, 2, 20001) * 2 * np.pi
    _, h = scipy.signal.freqs(num, den, worN=w)
    mag = np.abs(h)
    below = np.flatnonzero(mag < mag[0] / math.sqrt(2))
    return float(w[below[0]] / (2 * np.pi)) if below.size else float("nan")


def run_norm_optimal(stage: Stage, contour, trials: int) -> LearningCurve:
    """Norm-optimal ILC (model-based reference, outside the action space) as a LearningCurve."""
    law = NormOptimalLaw(stage, contour.n_samples, DEFAULT_NORM_OPTIMAL_WEIGHT)
    batch = ILCBatch(stage, law, contour, 1, QFilter("none"))
    first = batch.reset()
    rms, axis, peak = [first.contour_rms_um[0]], [first.axis_rms_um[0]], [first.max_contour_error_um[0]]
    m = first
    for _ in range(trials):
        m = batch.step(np.zeros((1, 0)))
        rms.append(m.contour_rms_um[0])
        axis.append(m.axis_rms_um[0])
        peak.append(m.max_contour_error_um[0])
    return LearningCurve(contour, "norm-optimal", {}, QFilter("none"), LEAD, np.array(rms), np.array(axis),
                         np.array(peak), False, m, first)


# ================================================================================== formatting
def _um(v: float) -> str:
    if not np.isfinite(v):
        return "n/a"
    if v >= 100:
        return f"{v:.1f}"
    if v >= 1:
        return f"{v:.2f}"
    return f"{v:.3g}"


def _pct(v: float) -> str:
    return "n/a" if not np.isfinite(v) else f"{v:.1f}"


def _s(v: float, digits: int = 4) -> str:
    return "n/a" if not np.isfinite(v) else f"{v:.{digits}f}"


def _hz(v) -> str:
    return "never (<= 1 everywhere)" if v is None else f"{v:.3f}"


def _trials_to(curve: LearningCurve, pct: float) -> str:
    t = curve.trials_to_reduction(pct)
    return f"not within {len(curve.contour_rms_um) - 1}" if t is None else str(t)


def _rms_at(curve: LearningCurve, trial: int) -> float:
    r = curve.contour_rms_um
    return float(r[trial]) if trial < len(r) else float("nan")


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    def cell(c) -> str:
        return str(c).replace("|", "\\|")

    out = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(cell(c) for c in row) + " |" for row in rows]
    return out


def _q_edges(q: QFilter) -> str:
    if q.kind == "butter":
        return "zero-phase (forward-backward), Gustafsson edges"
    if q.kind == "none":
        return "none (identity)"
    return "causal, zero initial conditions"


def _q_name(q: QFilter) -> str:
    if q.kind == "butter":
        d = " (default)" if math.isclose(q.cutoff_hz, DEFAULT_Q_CUTOFF_HZ) else ""
        return f"butter {q.order}, {q.cutoff_hz:g} Hz{d}"
    return {"none": "none", "paper-eq17": "eq. 17 as printed", "paper-eq17-dc": "eq. 17 + unity DC"}[q.kind]


def _git_commit() -> str:
    """Short commit of the tree, with a note when the package or baseline sources differ from it."""
    from baselines.tune import git_commit, git_dirty

    head = git_commit(REPO)
    if not head:
        return "unknown"
    return head[:7] + (" (with uncommitted changes)" if git_dirty(REPO) else "")


# ================================================================================== files
def _save_fig(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    import matplotlib.pyplot as plt

    plt.close(fig)
    atomic_write(path, buf.getvalue())


# ================================================================================== the run
@dataclass
class Results:
    trials: int
    quick: bool
    stage: Stage
    contours: dict = field(default_factory=dict)
    sigma: list = field(default_factory=list)
    sigma_core: dict = field(default_factory=dict)
    sigma_q: dict = field(default_factory=dict)
    freq: dict = field(default_factory=dict)
    curves: dict = field(default_factory=dict)
    extended: dict = field(default_factory=dict)
    paper_q_runs: dict = field(default_factory=dict)
    edge: dict = field(default_factory=dict)
    ablation: dict = field(default_factory=dict)
    sweep: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)


def _q_variants(quick: bool) -> list[QFilter]:
    default = QFilter("butter", DEFAULT_Q_CUTOFF_HZ, 3)
    if quick:
        return [default]
    out = [QFilter("none"), QFilter("paper-eq17"), QFilter("paper-eq17-dc")]
    for fc in sorted({0.3, 0.5, float(DEFAULT_Q_CUTOFF_HZ)}):
        out.append(QFilter("butter", fc, 3))
    return out


def compute(trials: int, quick: bool) -> Results:
    stage = Stage()
    res = Results(trials=trials, quick=quick, stage=stage)
    contours = {name: make_contour(name, ts_s=stage.ts_s) for name in CONTOURS}
    res.contours = contours
    default_q = QFilter("butter", DEFAULT_Q_CUTOFF_HZ, 3)
    qs = _q_variants(quick)
    cutoffs = sorted({0.3, float(DEFAULT_Q_CUTOFF_HZ)}) if quick else sorted(set(SWEEP_CUTOFFS_HZ) | {float(DEFAULT_Q_CUTOFF_HZ)})
    sweep_trials = trials
    ext = 0 if quick else max(EXTENDED_TRIALS, trials)

    tasks: list[tuple[str, Callable[[], None]]] = []

    # --- 2. Table 2
    for cname in CONTOURS:
        for law in TABLE2_LAWS:
            for q in qs:
                def task(cname=cname, law=law, q=q):
                    res.sigma.append(sigma_row(stage, contours[cname], law, q))
                tasks.append((f"sigma {cname} {law} {_q_name(q)}", task))

    def core_check():
        # the core's own LiftedModel.sigma_max() (PROPACK, like this report) for the default Q, as a cross-check
        for cname in CONTOURS:
            for law in TABLE2_LAWS:
                s = LiftedModel(stage, contours[cname], law, paper_gains(cname, law), default_q, LEAD).sigma_max()
                res.sigma_core[(cname, law)] = s
    tasks.append(("sigma cross-check (core)", core_check))

    def sigma_q():
        for q in qs:
            if q.kind == "none":
                res.sigma_q[q] = (1.0, "identity")
            else:
                res.sigma_q[q] = _top_sv(_operator_of(q.operator(contours["sector"].n_samples, stage.ts_s)))
    tasks.append(("sigma_max(Q)", sigma_q))

    # --- 3. frequency check
    def freq():
        for cname in CONTOURS:
            for law in ("pdilc", "ccilc"):
                for q in (QFilter("none"), default_q):
                    res.freq[(cname, law, q.kind)] = frequency_check(stage, law, paper_gains(cname, law), q, LEAD,
                                                                     contours[cname], n_freq=FREQ_GRID)
    tasks.append(("frequency check", freq))

    # --- 4. learning curves
    for cname in CONTOURS:
        for law in LAWS:
            def task(cname=cname, law=law):
                res.curves[(cname, law)] = run_ilc(contours[cname], law, "paper", trials=trials, q_filter=default_q,
                                                   lead=LEAD, stage=stage)
                if ext:
                    res.extended[(cname, law)] = run_ilc(contours[cname], law, "paper", trials=ext,
                                                         q_filter=default_q, lead=LEAD, stage=stage)
            tasks.append((f"ILC {cname} {law}", task))
        if not quick:
            def task(cname=cname):
                res.curves[(cname, "norm-optimal")] = run_norm_optimal(stage, contours[cname], trials)
            tasks.append((f"norm-optimal {cname}", task))

    # --- 7. paper's Q variants in simulation, cutoff sweep
    def paper_q():
        for q in (QFilter("none"), QFilter("paper-eq17"), QFilter("paper-eq17-dc")):
            for law in ("pdilc", "ccilc"):
                res.paper_q_runs[(q.kind, law)] = run_ilc(contours["sector"], law, "paper", trials=ext if ext else trials,
                                                          q_filter=q, lead=LEAD, stage=stage)
    tasks.append(("paper Q variants in simulation", paper_q))

    def edge():
        c = contours["sector"]
        for order in EDGE_ORDERS:
            q = QFilter("butter", DEFAULT_Q_CUTOFF_HZ, order)
            for law in ("pdilc", "ccilc"):
                if order == 3:
                    res.edge[(_q_name(q), law)] = res.curves[("sector", law)].last
                else:
                    res.edge[(f"butter {order}, {DEFAULT_Q_CUTOFF_HZ:g} Hz", law)] = run_ilc(
                        c, law, "paper", trials=trials, q_filter=q, lead=LEAD, stage=stage).last
        n_none = min(trials, 40)
        for law in ("pdilc", "ccilc"):
            res.edge[(f"none ({n_none} trials, before it diverges)", law)] = run_ilc(
                c, law, "paper", trials=n_none, q_filter=QFilter("none"), lead=LEAD, stage=stage).last
    tasks.append(("trial-end check", edge))

    def ablation():
        for cname in CONTOURS:
            for kp_c, kd_c in COUPLING_ABLATION:
                g = paper_gains(cname, "ccilc")
                g.update(kp_c=kp_c, kd_c=kd_c)
                res.ablation[(cname, kp_c, kd_c)] = run_ilc(contours[cname], "ccilc", g, trials=trials,
                                                            q_filter=default_q, lead=LEAD, stage=stage)
    tasks.append(("CCILC coupling ablation", ablation))

    for fc in cutoffs:
        def task(fc=fc):
            q = QFilter("butter", fc, 3)
            c = contours["sector"]
            model = LiftedModel(stage, c, "pdilc", paper_gains("sector", "pdilc"), q, LEAD)
            sx, sy, sc = (_top_sv(op)[0] for op in (model.axis_operator(0), model.axis_operator(1), model.coupled_operator()))
            fcheck = frequency_check(stage, "pdilc", paper_gains("sector", "pdilc"), q, LEAD, c, n_freq=FREQ_GRID)
            row = dict(cutoff=fc, sx=sx, sy=sy, sc=sc, fx=fcheck.first_exceed_hz("x"), fy=fcheck.first_exceed_hz("y"))
            for law in ("pdilc", "ccilc"):
                n_tr = ext if ext else sweep_trials
                cur = run_ilc(c, law, "paper", trials=n_tr, q_filter=q, lead=LEAD, stage=stage)
                row[law] = cur
            res.sweep.append(row)
        tasks.append((f"Q sweep {fc:g} Hz", task))

    with tqdm(total=len(tasks), file=sys.stderr, desc="reproduce", unit="task", dynamic_ncols=True) as bar:
        for desc, fn in tasks:
            bar.set_postfix_str(desc, refresh=True)
            t0 = time.perf_counter()
            fn()
            res.timings[desc] = time.perf_counter() - t0
            bar.update(1)
    return res


# ================================================================================== figures
def make_figures(res: Results, figdir: Path) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.axes_grid1.inset_locator import mark_inset

    names: dict[str, str] = {}
    plt.rcParams.update({"font.size": 9, "axes.titlesize": 10, "legend.fontsize": 8})

    # learning curves (paper Figs. 5 and 7)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, cname in zip(axes, CONTOURS):
        base = res.curves[(cname, "pdilc")].contour_rms_um[0]
        trials = np.arange(res.trials + 1)
        ax.plot(trials, np.full(trials.shape, base), color=COLOR["pid"], lw=1.5, ls="-", label=LABEL["pid"])
        for law in LAWS + ("norm-optimal",):
            cur = res.curves.get((cname, law))
            if cur is None:
                continue
            r = cur.contour_rms_um
            lab = LABEL[law] if law != "norm-optimal" else "norm-optimal (model-based reference,\noutside the action space)"
            ax.plot(np.arange(r.size), r, color=COLOR[law], lw=1.5, ls="--" if law == "norm-optimal" else "-",
                    marker="o" if res.trials <= 20 else None, ms=3, label=lab)
        claim = base * (1 - PAPER_REDUCTION_PCT[cname] / 100)
        ax.axhline(claim, color="k", ls=":", lw=1)
        ax.text(res.trials, claim * 1.08, f"paper's claim (experiment): -{PAPER_REDUCTION_PCT[cname]:.0f} %",
                ha="right", va="bottom", fontsize=8)
        ax.set_yscale("log")
        ax.set_xlabel("trial (0 = PID only)")
        ax.set_title(f"{cname}")
        ax.grid(True, which="both", alpha=0.3)
        ax.set_xlim(0, res.trials)
    axes[0].set_ylabel("contour RMS error [µm]")
    axes[0].legend(loc="center right", framealpha=0.9)
    fig.suptitle(f"Contour RMS versus trial (like the paper's Figs. 5 and 7): Table 1 gains, "
                 f"Q {_q_name(QFilter('butter', DEFAULT_Q_CUTOFF_HZ))}, λ = {LEAD}, simulation", fontsize=10)
    fig.tight_layout()
    names["learning"] = "reproduction_learning_curves.png"
    _save_fig(fig, figdir / names["learning"])

    # contour plots (paper Figs. 6 and 8)
    for cname in CONTOURS:
        c = res.contours[cname]
        pd_, cc = res.curves[(cname, "pdilc")], res.curves[(cname, "ccilc")]
        runs = [("pid", pd_.first), ("pdilc", pd_.last), ("ccilc", cc.last)]
        fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.4), gridspec_kw=dict(width_ratios=[1, 1.25]))
        ax0.plot(c.x_mm, c.y_mm, color="k", lw=1.0, ls="--", label="reference", zorder=5)
        for key, m in runs:
            lab = LABEL[key] + ("" if key == "pid" else f" (trial {m.trial})")
            ax0.plot(m.position_mm[0, 0], m.position_mm[0, 1], color=COLOR[key], lw=1.2, label=lab)
        ax0.set_aspect("equal", adjustable="datalim")
        ax0.set_xlabel("x [mm]")
        ax0.set_ylabel("y [mm]")
        ax0.set_title(f"{cname}: measured versus reference contour")
        ax0.grid(True, alpha=0.3)
        ax0.legend(loc="lower left", fontsize=7, framealpha=0.9)
        # inset: zoom where the final PDILC contour error peaks
        k = int(np.argmax(pd_.last.contour_error_mm[0]))
        cx, cy = float(pd_.last.position_mm[0, 0, k]), float(pd_.last.position_mm[0, 1, k])
        half = max(0.5, 2.5e-3 * max(float(pd_.last.max_contour_error_um[0]), float(cc.last.max_contour_error_um[0])))
        ins = ax0.inset_axes([0.33, 0.45, 0.34, 0.34] if cname == "parabola" else [0.64, 0.05, 0.34, 0.34])
        ins.plot(c.x_mm, c.y_mm, color="k", lw=1.0, ls="--")
        for key, m in runs:
            ins.plot(m.position_mm[0, 0], m.position_mm[0, 1], color=COLOR[key], lw=1.0)
        ins.set_xlim(cx - half, cx + half)
        ins.set_ylim(cy - half, cy + half)
        ins.set_aspect("equal")
        ins.tick_params(labelsize=6)
        ins.set_title(f"zoom ±{half:.2g} mm", fontsize=7)
        try:
            mark_inset(ax0, ins, loc1=2, loc2=4, fc="none", ec="0.5", lw=0.6)
        except Exception:  # noqa: BLE001 - cosmetic only
            pass
        for key, m in runs:
            err = 1e3 * m.contour_error_mm[0]
            ax1.plot(c.t_s, np.maximum(err, 1e-3), color=COLOR[key], lw=1.0,
                     label=f"{LABEL[key]}: RMS {_um(float(m.contour_rms_um[0]))} µm")
        for b in c.segment_times_s[1:-1]:
            ax1.axvline(b, color="0.6", lw=0.6, ls=":")
        ax1.set_yscale("log")
        ax1.set_ylim(1e-1, None)
        ax1.set_xlabel("time [s]")
        ax1.set_ylabel("contour error [µm] (log)")
        ax1.set_title("contour error along the path (exact distance, D4)")
        ax1.grid(True, which="both", alpha=0.3)
        ax1.legend(loc="lower center", fontsize=7, framealpha=0.9)
        fig.tight_layout()
        names[f"contour_{cname}"] = f"reproduction_contour_{cname}.png"
        _save_fig(fig, figdir / names[f"contour_{cname}"])

    # frequency check
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(10, 3.8))
    for (cname, law, qk), fc in res.freq.items():
        if cname != "sector" or law != "pdilc":
            continue
        for axis, col in (("x", "tab:blue"), ("y", "tab:orange")):
            mag = fc.magnitude_x if axis == "x" else fc.magnitude_y
            ls = "-" if qk == "none" else "--"
            lab = f"{axis}, Q {'none' if qk == 'none' else _q_name(QFilter('butter', DEFAULT_Q_CUTOFF_HZ))}"
            a0.plot(fc.freq_hz, mag, color=col, ls=ls, lw=1.3, label=lab)
            a1.semilogx(fc.freq_hz[1:], mag[1:], color=col, ls=ls, lw=1.3, label=lab)
    for a in (a0, a1):
        a.axhline(1.0, color="k", lw=0.8, ls=":")
        a.grid(True, which="both", alpha=0.3)
        a.set_xlabel("frequency [Hz]")
    a0.set_xlim(0, 1.5)
    a0.set_ylim(0.9, 1.04)
    a0.axvspan(*D7_ESTIMATE_HZ, color="0.85", zorder=0, label="D7 estimate 0.5-0.7 Hz")
    a0.set_ylabel(r"$|Q\,(1 - z^{\lambda} L\, G)|$")
    a0.set_title("learning condition near 1 (sector, PDILC gains)")
    a0.legend(fontsize=7, loc="lower left")
    a1.set_ylim(0, 1.1)
    a1.set_xlim(res.freq[("sector", "pdilc", "none")].freq_hz[1], 100)
    a1.set_title("whole band up to the 100 Hz Nyquist rate")
    fig.tight_layout()
    names["frequency"] = "reproduction_frequency.png"
    _save_fig(fig, figdir / names["frequency"])
    return names


# ================================================================================== the report
def render(res: Results, figs: dict[str, str], argv: list[str], runtime_s: float) -> str:
    st = res.stage
    cfg = st.config
    default_q = QFilter("butter", DEFAULT_Q_CUTOFF_HZ, 3)
    T = res.trials
    L: list[str] = []
    cmd = "python -m baselines.reproduce " + " ".join(argv)
    L.append("# Reproduction of Ling et al. (2018): PID + PDILC versus PID + CCILC")
    L.append("")
    L.append(f"Generated by `{cmd.strip()}` from commit {_git_commit()}, pdilc-gym {pdilc_gym.__version__}; "
             "do not edit by hand.")
    L.append("")
    mode = ("**Quick mode** (`--quick`): fewer trials, no norm-optimal reference, no extended runs and only the "
            "default Q-filter in Table 2; numbers are not the committed ones." if res.quick else
            f"Full run: {T} trials per learning curve (the default budget), {max(EXTENDED_TRIALS, T)}-trial extended runs, "
            "all Q variants.")
    L.append(mode + f" Run time {runtime_s:.0f} s.")
    L.append("")
    L.append("The paper (Ling, Feng, Ming and Xiao, *Precision contour tracking using feedback-feedforward integrated "
             "control for a 2-DOF manipulation system*, 2018) reports lifted convergence numbers (Table 2) and "
             "experimental contour-RMS reductions; this report runs the same setting in simulation and puts our "
             "numbers beside theirs. Decisions D1-D8 refer to `PAPER-NOTES.md` (copied as `docs/DECISIONS.md`).")
    L.append("")

    # ------------------------------------------------------------------ 1. setup
    L.append("## 1. Setup as used")
    L.append("")
    ts = st.ts_s
    n = res.contours["sector"].n_samples
    h1 = _first_markov(st)
    rows = []
    for i, (axn, plant, pid, bw_paper) in enumerate((("x", cfg.plant_x, cfg.pid_x, PAPER_BANDWIDTH_HZ[0]),
                                                      ("y", cfg.plant_y, cfg.pid_y, PAPER_BANDWIDTH_HZ[1]))):
        if isinstance(plant, tuple):
            num, den = (np.asarray(p, dtype=float) for p in plant)
            tf = (f"({num[0]:g} s + {num[1]:g}) / (s² + {den[1]:g} s + {den[2]:g})" if num.size == 2 and den.size == 3
                  else f"{num.tolist()} / {den.tolist()}")
            zero = np.roots(num)
            zero_s = ", ".join(f"{z.real:.1f} rad/s ({z.real / (2 * np.pi):.2f} Hz)" for z in zero)
            bw = _plant_bandwidth_hz(num, den)
        else:  # pragma: no cover - a user plant
            tf, zero_s, bw = repr(plant), "n/a", float("nan")
        model = st.axes[i]
        rows.append([axn, tf, f"{float(np.polyval(num, 0) / np.polyval(den, 0)):.3f}", zero_s, f"{bw:.3f}",
                     f"{bw_paper:.3f}", f"({pid.kp:g}, {pid.ki:g}, {pid.kd:g})", f"{h1[i]:.3e}",
                     f"{float(np.abs(model.closed_loop_poles).max()):.5f}"])
    L += _table(["axis", "plant (eq. 16), V -> mm", "DC gain [mm/V]", "RHP zero", "-3 dB bandwidth [Hz], ours",
                 "paper (sec. 4.1)", "PID (kp, ki, kd)", "h₁ (first Markov param. ff -> pos.) [mm/V]",
                 "max closed-loop pole |z|"], rows)
    L.append("")
    L.append(f"- Discretisation (D1): zero-order hold at Ts = {ts:g} s; discrete PID "
             "u(k) = kp e(k) + ki Ts Σ e(i) + kd (e(k) − e(k−1))/Ts; the ILC feedforward adds at the plant input (eq. 7). "
             "The stage starts at rest on the contour's first point (D2). Simulation: linear, ideal sensor "
             "(no 0.5 µm encoder quantisation, no noise, no saturation), nominal plant (the model is the plant).")
    L.append(f"- Trials of N = {n} samples ({n * ts:g} s), t_k = k Ts, the contour's end reached at the last sample (D3). "
             "Trial 0 is the PID alone; trial j ≥ 1 uses the feedforward learned from trial j − 1.")
    L.append(f"- Lead λ = {LEAD} sample (the plant's relative degree), Δk = 1 sample, indices clamped to [0, N − 1] (D5). "
             f"PDILC's position-domain α_y(k), β_y(k) use the measured master increment Δx(k), floored at "
             f"{DEFAULT_DX_FLOOR_MM * 1e3:g} µm per sample (D6).")
    L.append("- Contour error: the exact shortest distance from the true position to the reference curve, RMS over the "
             "N samples (D4). CCILC's coupling uses Koren's tangent-line estimate (its gains Cx = sin θ, Cy = cos θ of "
             "the reference tangent).")
    L.append("")
    crow = []
    for cname, c in res.contours.items():
        segs = ", ".join(f"{type(s).__name__.replace('Segment', '').lower()} {s.length_mm:.3f} mm / {d:.3f} s"
                         for s, d in zip(c.segments, c.durations_s))
        crow.append([cname, f"{c.length_mm:.3f}", segs, f"({c.start_mm[0]:g}, {c.start_mm[1]:g}) -> "
                     f"({c.end_mm[0]:g}, {c.end_mm[1]:g})", str(c.n_samples)])
    L.append("Contours (D3; the paper shows them only as figures). Each segment is rest-to-rest with the quintic time "
             "scaling, durations proportional to lengths:")
    L.append("")
    L += _table(["contour", "length [mm]", "segments (length / duration)", "start -> end [mm]", "N"], crow)
    L.append("")
    L.append("- *sector*: apex (0, 0), radius 20 mm from 45° to 135°: out along the 45° radius, counter-clockwise along "
             "the arc, back along the 135° radius. The master x reverses twice and stops at each corner.")
    L.append("- *parabola*: y = 0.04 x², x from −20 to +20 mm, one quintic.")
    L.append("")
    L.append("Table 1 gains as used (the paper's; TDILC, the time-domain law on both axes, uses the PDILC row on both "
             "axes). Units: V/mm (P), V/(mm s) in time or V/mm² in position (I), V s/mm in time or V in position (D):")
    L.append("")
    grow = []
    for cname in CONTOURS:
        for law in LAWS:
            g = paper_gains(cname, law)
            ax_, bx_ = pid_learning_coefficients(g["kp_x"], g["ki_x"], g["kd_x"], ts)
            cc = f"({g['kp_c']:g}, {g['kd_c']:g})" if law == "ccilc" else "-"
            if law == "ccilc":
                ac, bc = pid_learning_coefficients(g["kp_c"], 0.0, g["kd_c"], ts)
                cc += f"; α_c = {ac:g}, β_c = {bc:g}"
            grow.append([cname, LABEL[law], f"({g['kp_x']:g}, {g['ki_x']:g}, {g['kd_x']:g})",
                         f"({g['kp_y']:g}, {g['ki_y']:g}, {g['kd_y']:g})" + (" position domain" if law == "pdilc" else ""),
                         cc, f"{ax_:.5g}, {bx_:.3g}"])
    L += _table(["contour", "law", "x (P, I, D)", "y (P, I, D)", "cross-coupled (P, D)", "α_x, β_x (eq. 5)"], grow)
    L.append("")
    L.append("With D = 0 the position-domain α_y(k) = kp + ki Δx(k)/2 is kp to within 0.1 % (Δx ≈ 0.01 mm per sample), "
             "so PDILC differs from TDILC only through its error, e_y = y_ref(x_j(k)) − y_j(k), taken against the "
             "measured master position (D6). CCILC's derivative coupling gain is large: α_c = kp_c + kd_c/Ts.")
    L.append("")
    L.append("### Q-filter")
    L.append("")
    sweep_by = {round(r["cutoff"], 6): r for r in res.sweep}
    d_row = sweep_by.get(round(DEFAULT_Q_CUTOFF_HZ, 6))
    L.append(f"Default: **{default_q.label()}**, i.e. `scipy.signal.filtfilt(b, a, u, method=\"gust\")` of a "
             f"third-order Butterworth at {DEFAULT_Q_CUTOFF_HZ:g} Hz (`pdilc_gym.qfilters.DEFAULT_Q_CUTOFF_HZ`). Why:")
    L.append("")
    fx_none = res.freq[("sector", "pdilc", "none")]
    div = [f"{_q_name(QFilter(qk))} with {LABEL[law]} (after trial {len(c.contour_rms_um) - 1})"
           for (qk, law), c in res.paper_q_runs.items() if c.diverged]
    n_pq = max((len(c.contour_rms_um) - 1 for c in res.paper_q_runs.values()), default=0)
    n_div = [len(c.contour_rms_um) - 1 for c in res.paper_q_runs.values() if c.diverged]
    if div and len(div) == len(res.paper_q_runs):
        div_txt = (f"every run of the paper's gains on the sector without a low-pass Q (none, eq. 17, eq. 17 + unity DC; "
                   f"PDILC and CCILC) diverges in simulation (|u| > 1e6 V) after {min(n_div)} to {max(n_div)} trials")
    elif div:
        div_txt = "these runs diverge in simulation: " + "; ".join(div)
    else:
        div_txt = f"no run without a low-pass Q diverged within {n_pq} trials"
    L.append(f"- Eq. 17 as printed is a high-pass filter (Q(0) = 0) whose poles sit above the Nyquist rate, and "
             + div_txt + " (section 7). Without a low-pass Q the learning "
             f"condition fails from {fx_none.first_exceed_hz('y'):.3f} Hz (y) and {fx_none.first_exceed_hz('x'):.3f} Hz (x) "
             "upwards (section 3), so Q must attenuate there.")
    d_sig = [r for r in res.sigma if r.q == default_q]
    freq_ok = all(fc.first_exceed_hz("x") is None and fc.first_exceed_hz("y") is None
                  for (c, law, qk), fc in res.freq.items() if qk != "none")
    blocks_ok = bool(d_sig) and all(r.block < 1 for r in d_sig)
    txt = (f"- At {DEFAULT_Q_CUTOFF_HZ:g} Hz the frequency condition |Q (1 − z L G)| ≤ 1 "
           + ("holds at every frequency" if freq_ok else "does **not** hold everywhere") + " (section 3), and the per-axis "
           "σ̄(M_x), σ̄(M_y) of the four Table 1 settings are " + ("all below 1" if blocks_ok else "**not** all below 1")
           + (f" (largest {max(r.block for r in d_sig):.4f}, section 2)" if d_sig else "") + ".")
    if d_row is not None:
        below = [f"{r['cutoff']:g}" for r in sorted(res.sweep, key=lambda r: r["cutoff"]) if r["sc"] < 1]
        txt += (f" For PDILC on the sector the coupled 2N x 2N σ̄ is {_s(d_row['sc'])}; in the sweep of section 7 it is "
                f"below 1 at {', '.join(below) if below else 'no'} Hz.")
    L.append(txt)
    sw_ok = [f"{r['cutoff']:g}" for r in sorted(res.sweep, key=lambda r: r["cutoff"]) if max(r["sx"], r["sy"], r["sc"]) < 1]
    sw_all = [f"{r['cutoff']:g}" for r in sorted(res.sweep, key=lambda r: r["cutoff"])]
    L.append("- The cutoff bounds the reachable error: what Q removes from the feedforward every trial cannot be learned. "
             "The sweep in section 7 shows the trade-off: on the sector the error floor falls as the cutoff rises, while "
             f"every σ̄ of PDILC on the sector (per-axis and coupled) is below 1 only at {', '.join(sw_ok) or 'no'} Hz of "
             f"the swept {', '.join(sw_all)} Hz. The "
             "default is a conservative choice (the convergence guarantees of the analysis first), not the cutoff that "
             "learns most in simulation.")
    L.append("")

    # ------------------------------------------------------------------ 2. Table 2
    L.append("## 2. Table 2: σ̄(M) of the lifted learning matrix")
    L.append("")
    L.append("M is the lifted map u_{j+1} = M u_j + const (eqs. 11-15) of the core (`pdilc_gym.lifted.LiftedModel`), "
             "built from the same Q operator the simulation applies. Columns: σ̄ of the diagonal blocks M_x and M_y, "
             "the block-diagonal combination (the larger of the two), the **stacked** 2N x N matrix [M_x; M_y] as printed "
             "in eq. 15, the **coupled** 2N x 2N M (with PDILC's cross term from the master's error and CCILC's contour "
             "coupling) and the spectral radius ρ of the coupled M (asymptotic convergence iff ρ < 1). Lead λ = 1 "
             "throughout; N = 2800.")
    L.append("")
    srows = []
    for r in res.sigma:
        paper = PAPER_TABLE2[r.contour][r.law]
        srows.append([r.contour, LABEL[r.law], f"{paper:.4f}", _q_name(r.q), _q_edges(r.q), str(LEAD), _s(r.x), _s(r.y),
                      _s(r.block), _s(r.stacked), _s(r.coupled), _s(r.rho, 6 if abs(r.rho - 1) < 1e-3 else 4)])
    L += _table(["contour", "law", "paper σ̄(M)", "Q", "Q edge handling", "λ", "ours σ̄(M_x)", "σ̄(M_y)", "block",
                 "stacked (2N x N)", "coupled (2N x 2N)", "ρ(M)"], srows)
    L.append("")
    dflt = [r for r in res.sigma if r.q == default_q]
    if dflt:
        L.append(f"Paper versus ours (x block, default Q): " + "; ".join(
            f"{r.contour} {LABEL[r.law]} {PAPER_TABLE2[r.contour][r.law]:.4f} vs {r.x:.4f}" for r in dflt) + ".")
        L.append("")
    L.append("Reading the paper's numbers:")
    L.append("")
    lp = [r for r in res.sigma if not _causal(r.q)]
    st_ratio = [r.stacked / r.block for r in lp] or [float("nan")]
    L.append(f"- The stacked 2N x N matrix of eq. 15 has σ̄ = sqrt(λ_max(M_xᵀ M_x + M_yᵀ M_y)). With a low-pass Q both "
             "blocks have their top singular value just below 1 with nearly the same (slow) singular vector, so the "
             f"stacked σ̄ is about √2 ≈ 1.414 times a block's (ours: {min(st_ratio):.3f} to {max(st_ratio):.3f} times, "
             f"stacked σ̄ = {min(r.stacked for r in lp):.3f} to {max(r.stacked for r in lp):.3f}). " if lp else "- ")
    L[-1] += ("A σ̄ of 0.99 can therefore not be the stacked matrix of two such blocks: the paper's values can only be "
              "per-block (per-axis) values, most likely of the x axis (the time-domain master, the same law in PDILC "
              "and CCILC), which is what we compare with.")
    if dflt:
        dev = max(abs(PAPER_TABLE2[r.contour][r.law] - r.x) for r in dflt)
        by = {(r.contour, r.law): r.x for r in dflt}
        order = all(by.get((c, "ccilc"), 0) < by.get((c, "pdilc"), 0) for c in CONTOURS if (c, "pdilc") in by)
        L.append(f"- With the default Q our x-block values are within {dev:.4f} of the paper's"
                 + (" and keep its order (CCILC below PDILC on both contours)" if order else
                    ", but not in the paper's order")
                 + "; our Q differs from the paper's (section 7), so closer agreement is not to be expected.")
    causal = [r for r in res.sigma if _causal(r.q)]
    if causal:
        eq = [r for r in causal if r.q.kind != "none"]
        nq = [r for r in causal if r.q.kind == "none"]
        above = all(r.block > 1 for r in causal)
        L.append(f"- Without a low-pass Q (none, eq. 17, eq. 17 + unity DC) the block σ̄ is "
                 + ("above 1 in every case" if above else "not always above 1")
                 + f" (smallest {min(r.block for r in causal):.4f}): no monotonic convergence. Eq. 17 as printed also "
                 "amplifies high frequencies (its own σ̄(Q) is above 1, below).")
        if eq:
            L.append(f"- With the causal eq. 17 variants ρ = {min(r.rho for r in eq):.4f}-{max(r.rho for r in eq):.4f} < 1 "
                     "while σ̄ > 1: M is block lower triangular, its eigenvalues are set by its diagonal, "
                     "q₀ (1 − α h₁) with q₀ = 0.7294 the filter's high-frequency gain, whatever happens at low "
                     "frequencies. Asymptotic convergence, but after a transient that in simulation exceeds the 1e6 V "
                     "divergence guard first (section 7).")
        if nq:
            L.append(f"- Without Q the diagonal is 1 − α h₁ with h₁ = {h1[0]:.3e} (x) / {h1[1]:.3e} (y) mm/V < 0 (the "
                     "right-half-plane zero makes the first response sample go the wrong way), so ρ = "
                     f"{min(r.rho for r in nq):.6f}-{max(r.rho for r in nq):.6f} is slightly **above** 1: lead-1 PID-type "
                     "learning without a Q-filter is not even asymptotically stable on these plants.")
    L.append("")
    if res.sigma_core:
        diffs = []
        for r in dflt:
            s = res.sigma_core.get((r.contour, r.law))
            if s is not None:
                diffs.append(max(abs(s.x - r.x), abs(s.y - r.y), abs(s.stacked - r.stacked), abs(s.coupled - r.coupled)))
        if diffs:
            L.append(f"σ̄ here is PROPACK's (`scipy.sparse.linalg.svds(solver=\"propack\")`) on the core's structured "
                     f"operators; for the default Q it matches the core's own `LiftedModel.sigma_max()` to "
                     f"{max(diffs):.1e}. ρ is exact for the block-lower-triangular M of a causal Q (the eigenvalues of the "
                     "N 2 x 2 diagonal blocks, found by probing all 2N columns) and ARPACK's (`LiftedModel.spectral_radius()`) "
                     "for the zero-phase Butterworth.")
            L.append("")
    qrows = []
    for q, (v, how) in res.sigma_q.items():
        qop = q.operator(n, ts)
        qrows.append([_q_name(q), _q_edges(q), f"{qop.dc_gain():.4f}", _s(v)])
    L.append("σ̄ of the Q operators themselves (N = 2800):")
    L.append("")
    L += _table(["Q", "edge handling", "DC gain", "σ̄(Q)"], qrows)
    L.append("")
    L.append("The zero-phase Butterworth has unit peak gain as a filter, but its lifted operator with Gustafsson's edge "
             "correction has σ̄ slightly above 1 (the edge correction is not a contraction at the trial's ends); "
             "scipy's default padding would give about 3 (D7).")
    L.append("")

    # ------------------------------------------------------------------ 3. frequency check
    L.append("## 3. Frequency-domain learning condition")
    L.append("")
    L.append("The time-invariant part of each axis's law: |Q(e^{jω}) (1 − e^{jωλ} L(e^{jω}) G(e^{jω}))| with G the closed "
             "loop from feedforward to position and L(z) = α + β z⁻¹ (for PDILC's y axis α_y, β_y at the median master "
             "increment; CCILC's time-varying contour term is not included, so its per-axis check equals TDILC's). "
             f"Grid of {FREQ_GRID} frequencies from 0 to 100 Hz ({100 / (FREQ_GRID - 1):.4f} Hz resolution). "
             "Monotonic convergence in this sense needs the magnitude ≤ 1 at every frequency.")
    L.append("")
    frows = []
    for (cname, law, qk), fc in res.freq.items():
        kx = paper_gains(cname, law)["kp_x"]
        qn = "none" if qk == "none" else _q_name(default_q)
        peak_x = float(fc.magnitude_x.max())
        peak_y = float(fc.magnitude_y.max())
        frows.append([cname, LABEL[law], f"{kx:g}", qn, _hz(fc.first_exceed_hz("x")), _hz(fc.first_exceed_hz("y")),
                      f"{peak_x:.4f} at {fc.freq_hz[np.argmax(fc.magnitude_x)]:.3f} Hz",
                      f"{peak_y:.4f} at {fc.freq_hz[np.argmax(fc.magnitude_y)]:.3f} Hz",
                      f"{D7_ESTIMATE_HZ[0]:g}-{D7_ESTIMATE_HZ[1]:g}" if qk == "none" else "-"])
    L += _table(["contour", "law", "kp", "Q", "first f with |·| > 1, x [Hz]", "y [Hz]", "max |·|, x", "max |·|, y",
                 "PAPER-NOTES D7 estimate [Hz]"], frows)
    L.append("")
    L.append(f"Ours: {fx_none.first_exceed_hz('y'):.3f} Hz (y) and {fx_none.first_exceed_hz('x'):.3f} Hz (x) with the sector "
             f"gains, beside D7's estimate of {D7_ESTIMATE_HZ[0]:g}-{D7_ESTIMATE_HZ[1]:g} Hz: the x axis is at the top of the "
             "estimate, the y axis slightly below it. The exceedance is small (a few per cent)"
             + (", but the Q-less law diverges in simulation (section 7)" if any(
                 c.diverged for (qk, _), c in res.paper_q_runs.items() if qk == "none") else "")
             + ". With the default Q the magnitude is "
             + ("≤ 1 everywhere" if freq_ok else "not ≤ 1 everywhere")
             + "; it equals 1 at DC, where the PID's integrator makes G(1) = 0 (no learning at all at DC).")
    L.append("")
    L.append(f"![learning condition](figures/{figs['frequency']})")
    L.append("")

    # ------------------------------------------------------------------ 4. learning curves
    L.append("## 4. Learning curves")
    L.append("")
    L.append(f"Contour RMS [µm] versus trial with the Table 1 gains and the default Q ({_q_name(default_q)}), "
             f"{T} trials ({'the default budget' if T == 100 else 'the default budget is 100'}; trial 0 = PID only), "
             "like the paper's Figs. 5 and 7. "
             + ("The norm-optimal law (weight "
                f"{DEFAULT_NORM_OPTIMAL_WEIGHT:g}, its default; Q none) is a model-based reference, outside the action "
                "space of the environments." if not res.quick else "Norm-optimal skipped (`--quick`)."))
    L.append("")
    L.append(f"![learning curves](figures/{figs['learning']})")
    L.append("")
    hdr = ["contour", "law"] + [f"trial {t}" for t in CHECKPOINTS] + [f"final ({T})", "reduction [%]"] + \
          [f"trials to {p} %" for p in REDUCTION_LEVELS] + ["paper's claim (experiment)"]
    lrows = []
    for cname in CONTOURS:
        for law in LAWS + ("norm-optimal",):
            cur = res.curves.get((cname, law))
            if cur is None:
                continue
            lab = LABEL[law] + (" (model-based reference, outside the action space)" if law == "norm-optimal" else "")
            claim = (f"-{PAPER_REDUCTION_PCT[cname]:.0f} % (PID & PDILC)" if law == "pdilc" else
                     "less than PDILC" if law == "ccilc" else "-")
            lrows.append([cname, lab] + [_um(_rms_at(cur, t)) for t in CHECKPOINTS] + [_um(float(cur.contour_rms_um[-1])),
                         _pct(cur.reduction_pct())] + [_trials_to(cur, p) for p in REDUCTION_LEVELS] + [claim])
    L += _table(hdr, lrows)
    L.append("")
    no = [res.curves[(c, "norm-optimal")] for c in CONTOURS if (c, "norm-optimal") in res.curves]
    if no:
        L.append(f"Norm-optimal ILC reaches {', '.join(_um(float(c.contour_rms_um[-1])) for c in no)} µm (sector, parabola): "
                 "far below the paper's 0.5 µm encoder resolution, possible only because the simulated plant is exactly "
                 "the model and the sensor is ideal. It shows what the model allows, not what a PID-type law with "
                 "Table 1 gains can do.")
        L.append("")
    L.append("The paper's claims are experimental (model uncertainty, encoder and noise included); the paper says PID & "
             "CCILC reduces less than PID & PDILC (\"a 5 % reduction in RMS contour error from CCC design to PDC design\") "
             "without a number of trials.")
    L.append("")
    if res.extended:
        E = max(len(c.contour_rms_um) - 1 for c in res.extended.values())
        L.append(f"Extended budget ({E} trials, same setting) to see where each law ends up:")
        L.append("")
        erows = []
        for (cname, law), cur in res.extended.items():
            r = cur.contour_rms_um
            erows.append([cname, LABEL[law], _um(float(r[-1])), _pct(cur.reduction_pct()), _um(float(r.min())),
                          str(int(np.argmin(r)))] + [_trials_to(cur, p) for p in REDUCTION_LEVELS] +
                         ["yes" if cur.diverged else "no"])
        L += _table(["contour", "law", f"RMS at {E}", "reduction [%]", "min RMS", "at trial"] +
                    [f"trials to {p} %" for p in REDUCTION_LEVELS] + ["diverged"], erows)
        L.append("")
    # honesty paragraph, with numbers
    g_s = paper_gains("sector", "pdilc")
    alpha = pid_learning_coefficients(g_s["kp_x"], g_s["ki_x"], g_s["kd_x"], ts)
    lf_rows = []
    for f in LOWFREQ_HZ:
        row = [f"{f:g}"]
        for cname in CONTOURS:
            g = paper_gains(cname, "pdilc")
            a, b = pid_learning_coefficients(g["kp_x"], g["ki_x"], g["kd_x"], ts)
            for axis in (0, 1):
                gz = _ff_response(st, axis, f)
                z = np.exp(2j * np.pi * f * ts)
                r = abs(1 - (a * z ** LEAD + b * z ** (LEAD - 1)) * gz)
                if cname == "sector":
                    row.append(f"{abs(gz):.3f}")
                n95 = math.log(0.05) / math.log(r) if r < 1 else float("inf")
                row.append(f"{r:.4f} ({'∞' if not np.isfinite(n95) else f'{n95:.0f}'})")
        lf_rows.append(row)
    # energy of the PID-only error below 0.1 Hz
    fr = np.fft.rfftfreq(n, ts)
    ef = {}
    for cname in CONTOURS:
        e = res.curves[(cname, "pdilc")].first.contour_error_mm[0]
        spec = np.abs(np.fft.rfft(e)) ** 2
        ef[cname] = float(spec[fr <= 0.1].sum() / spec.sum())
    pd_s, pd_p = res.curves[("sector", "pdilc")], res.curves[("parabola", "pdilc")]
    fgrid = np.linspace(1e-3, 5.0, 5000)
    peaks = [float(np.abs(_ff_response(st, a_, fgrid)).max()) for a_ in (0, 1)]
    best = []
    for cname in CONTOURS:
        g = paper_gains(cname, "pdilc")
        a, b = pid_learning_coefficients(g["kp_x"], g["ki_x"], g["kd_x"], ts)
        z = np.exp(2j * np.pi * fgrid * ts)
        best.append(1 - min(float(np.abs(1 - (a * z ** LEAD + b * z ** (LEAD - 1)) * _ff_response(st, a_, fgrid)).min())
                            for a_ in (0, 1)))
    a_par = pid_learning_coefficients(paper_gains("parabola", "pdilc")["kp_x"], paper_gains("parabola", "pdilc")["ki_x"], 0.0, ts)[0]
    L.append("**Why the paper's gains learn slowly.** The closed loop from feedforward to position, G, has the PID's "
             "integrator in its numerator: G(1) = 0, so the learning cannot act at DC and acts weakly at the lowest "
             "frequencies, which is where the PID-only error lives "
             f"({100 * ef['sector']:.0f} % (sector) and {100 * ef['parabola']:.0f} % (parabola) of the contour error's "
             "energy lie below 0.1 Hz; a 14 s contour's fundamental is 0.07 Hz). G's peak gain is only "
             f"{peaks[0]:.2f} (x) / {peaks[1]:.2f} (y) mm/V, so with α = {alpha[0]:.3g} (sector) or {a_par:.3g} (parabola) "
             f"one trial removes at most {100 * best[0]:.1f} % (sector) / {100 * best[1]:.1f} % (parabola) of any "
             "frequency component below 5 Hz. Per frequency (Q none): |G| and |1 − z α G| with, in parentheses, the "
             "trials that this factor needs for a 95 % reduction of that component:")
    L.append("")
    L += _table(["f [Hz]", "|G_x| [mm/V]", "sector x", "|G_y| [mm/V]", "sector y", "parabola x", "parabola y"], lf_rows)
    L.append("")
    tt = {c: {p: res.curves[(c, 'pdilc')].trials_to_reduction(p) for p in (95, 97)} for c in CONTOURS}
    ext_txt = ""
    if res.extended:
        es, ep = res.extended[("sector", "pdilc")], res.extended[("parabola", "pdilc")]

        def _t(c, p):
            v = c.trials_to_reduction(p)
            return f"{v} trials" if v is not None else f"not within {len(c.contour_rms_um) - 1} trials"
        e_ = es.last.contour_error_mm[0]
        k_ = int(round(TAIL_S / ts))
        tail = float((e_[-k_:] ** 2).sum() / (e_ ** 2).sum())
        ext_txt = (f" With the extended budget PDILC needs {_t(ep, 95)} for 95 % and {_t(ep, 97)} for 97 % on the parabola; "
                   f"on the sector it does not reach 95 % ({_t(es, 95)}) and settles at "
                   f"{_um(float(es.contour_rms_um[-1]))} µm ({_pct(es.reduction_pct())} %). That floor is the Q-filter's: "
                   f"{100 * tail:.0f} % of its squared error lies in the trial's last {TAIL_S:g} s, where the zero-phase "
                   "filter's edge handling re-inserts error every trial (section 6), and the floor falls as the cutoff "
                   "rises (section 7).")
    nonmono = []
    for (cname, law), cur in (res.extended.items() if res.extended else res.curves.items()):
        r = cur.contour_rms_um
        if law != "norm-optimal" and r.min() < 0.95 * r[-1]:
            nonmono.append(f"{cname} {LABEL[law]} (best {_um(float(r.min()))} µm at trial {int(np.argmin(r))}, "
                           f"{_um(float(r[-1]))} µm at trial {len(r) - 1})")
    if nonmono:
        coupled = {(r.contour, r.law): r.coupled for r in res.sigma if r.q == default_q}
        ext_txt += (" Not every curve is monotone: " + "; ".join(nonmono) + ". σ̄(M) < 1 bounds the feedforward's "
                    "distance to its limit, not the contour RMS (a nonlinear function of the position), and the coupled "
                    "σ̄ with the default Q is " + ", ".join(f"{v:.4f} ({c} {LABEL[l]})" for (c, l), v in coupled.items())
                    + ".")
    L.append(f"So within {T} trials PID+PDILC reaches {_pct(pd_s.reduction_pct())} % on the sector "
             f"({'reaches 95 % at trial ' + str(tt['sector'][95]) if tt['sector'][95] is not None else 'not 95 %'}) and "
             f"{_pct(pd_p.reduction_pct())} % on the parabola "
             f"({'reaches 97 % at trial ' + str(tt['parabola'][97]) if tt['parabola'][97] is not None else 'not 97 %'})."
             + ext_txt + " The paper's 95 % / 97 % are experimental and the paper does not say after how many trials.")
    L.append("")

    # ------------------------------------------------------------------ 5. PDILC vs CCILC
    L.append("## 5. PDILC versus CCILC in simulation")
    L.append("")
    vrows = []
    verdict = []
    for cname in CONTOURS:
        pd_, cc = res.curves[(cname, "pdilc")], res.curves[(cname, "ccilc")]
        pts = [(t, f"trial {t}") for t in (20,) if t <= T] + [(T, f"final (trial {T})")]
        if res.extended:
            pts.append(("ext", f"extended (trial {len(res.extended[(cname, 'pdilc')].contour_rms_um) - 1})"))
        for t, lab in pts:
            if t == "ext":
                a, b = float(res.extended[(cname, "pdilc")].contour_rms_um[-1]), float(res.extended[(cname, "ccilc")].contour_rms_um[-1])
            else:
                a, b = _rms_at(pd_, t), _rms_at(cc, t)
            win = "PDILC" if a < b else "CCILC"
            ratio = max(a, b) / min(a, b)
            vrows.append([cname, lab, _um(a), _um(b), win, f"{ratio:.2f}x", f"{100 * abs(a - b) / max(a, b):.0f} %"])
            if t == T:
                verdict.append((cname, win, ratio))
    L += _table(["contour", "at", "PID+PDILC RMS [µm]", "PID+CCILC RMS [µm]", "lower", "ratio", "lower by"], vrows)
    L.append("")
    all_wins = {row[4] for row in vrows}
    fin = "; ".join(f"{c}: {w} lower by a factor {r:.2f}" for c, w, r in verdict)
    if all_wins == {"CCILC"}:
        L.append("**Verdict (open question of PAPER-NOTES): with the paper's gains CCILC beats PDILC in simulation** on both "
                 f"contours at every point of the table ({fin} at trial {T}); the paper's experimental ranking (PDILC "
                 "better) is not reproduced.")
    elif all_wins == {"PDILC"}:
        L.append(f"**Verdict: with the paper's gains PDILC beats CCILC in simulation** everywhere in the table ({fin}), as "
                 "the paper claims.")
    else:
        L.append(f"**Verdict: mixed** — the lower law changes with contour or trial; at trial {T}: {fin}.")
    L.append("")
    if res.ablation:
        t_ab = min(20, T)
        L.append(f"What makes CCILC faster: its cross-coupled law on the estimated contour error, with Table 1's "
                 f"(kp_c, kd_c) and with parts of it removed ((0, 0) is TDILC); RMS [µm] at trial "
                 + (f"{t_ab} and {T}:" if t_ab != T else f"{T}:"))
        L.append("")
        arows = []
        for (cname, kp_c, kd_c), cur in res.ablation.items():
            a_c, b_c = pid_learning_coefficients(kp_c, 0.0, kd_c, ts)
            arows.append([cname, f"({kp_c:g}, {kd_c:g})" + (" Table 1" if (kp_c, kd_c) == COUPLING_ABLATION[0] else ""),
                          f"{a_c:g}, {b_c:g}"] + ([_um(_rms_at(cur, t_ab))] if t_ab != T else [])
                         + [_um(float(cur.contour_rms_um[-1]))])
        L += _table(["contour", "(kp_c, kd_c)", "α_c, β_c"] + ([f"RMS @{t_ab}"] if t_ab != T else []) + [f"RMS @{T}"], arows)
        L.append("")
        sec = {k[1:]: v for k, v in res.ablation.items() if k[0] == "sector"}
        full, no_d, no_p = (_rms_at(sec[k], t_ab) for k in ((1.0, 0.5), (1.0, 0.0), (0.0, 0.5)))
        fin = [float(sec[k].contour_rms_um[-1]) for k in ((1.0, 0.5), (1.0, 0.0), (0.0, 0.5))]
        main = "the proportional coupling kp_c" if no_p > no_d else "the derivative coupling kd_c"
        L.append(f"On the sector at trial {t_ab}: without kd_c {_um(no_d)} µm, without kp_c {_um(no_p)} µm, against "
                 f"{_um(full)} µm with both" + (f" (at trial {T}: {_um(fin[1])}, {_um(fin[2])} and {_um(fin[0])} µm)"
                                               if t_ab != T else "")
                 + f". The speed comes mostly from {main}: with kp_c = 1 on the contour error "
                 "CCILC learns the contour-normal error with a gain five (sector) or three (parabola) times the axis "
                 "gain kp, while Table 1 gives PDILC P = 0.2-0.3 and D = 0. It is a difference in learning gain, not a "
                 "property of the position domain.")
        L.append("")
    cmp_ = []
    for cname in CONTOURS:
        td, pd_ = res.curves[(cname, "tdilc")], res.curves[(cname, "pdilc")]
        for t in (20, T):
            if t <= T:
                cmp_.append(f"{cname} trial {t}: TDILC {_um(_rms_at(td, t))}, PDILC {_um(_rms_at(pd_, t))} µm")
    L.append("Position domain versus time domain with the same gains (TDILC is PDILC's law with the y error taken in time): "
             + "; ".join(cmp_) + ".")
    L.append("")

    # ------------------------------------------------------------------ 6. contour plots
    L.append("## 6. Contour plots")
    L.append("")
    L.append(f"Reference versus measured contour in the xy-plane for the PID alone (trial 0) and the final trial ({T}) of "
             "PID+PDILC and PID+CCILC (inset: zoom where PDILC's final contour error peaks), and the contour error along "
             "the path (log scale; dotted lines: segment boundaries), like the paper's Figs. 6 and 8.")
    L.append("")
    for cname in CONTOURS:
        L.append(f"![{cname} contour](figures/{figs[f'contour_{cname}']})")
        L.append("")
    k_tail = int(round(TAIL_S / ts))

    def tail_stats(m):
        ce = 1e3 * m.contour_error_mm[0]
        share = float((ce[-k_tail:] ** 2).sum() / max((ce ** 2).sum(), 1e-300))
        return ce, share, float(np.sqrt(np.mean(ce[:-k_tail] ** 2)))

    prow = []
    for cname in CONTOURS:
        pd_, cc = res.curves[(cname, "pdilc")], res.curves[(cname, "ccilc")]
        for lab, m in (("PID only", pd_.first), (f"PID+PDILC, trial {T}", pd_.last), (f"PID+CCILC, trial {T}", cc.last)):
            ce, share, rms_wo = tail_stats(m)
            k = int(np.argmax(ce))
            prow.append([cname, lab, _um(float(m.contour_rms_um[0])), _um(float(ce.max())), f"{res.contours[cname].t_s[k]:.2f}",
                         _um(float(ce[-1])), _um(rms_wo), f"{100 * share:.1f}"])
    L += _table(["contour", "run", "RMS [µm]", "peak [µm]", "peak at t [s]", "error at the last sample [µm]",
                 f"RMS without the last {TAIL_S:g} s [µm]", f"share of squared error in the last {TAIL_S:g} s [%]"], prow)
    L.append("")
    if res.edge:
        pid_ce, pid_share, _ = tail_stats(res.curves[("sector", "pdilc")].first)
        dd = {law: tail_stats(res.curves[("sector", law)].last) for law in ("pdilc", "ccilc")}
        o1 = {law: tail_stats(m) for (lab, law), m in res.edge.items() if lab.startswith("butter 1,")}
        L.append(f"**The trial's end.** On the sector, after {T} trials with the default Q, the last {TAIL_S:g} s hold "
                 f"{100 * dd['pdilc'][1]:.0f} % (PDILC) and {100 * dd['ccilc'][1]:.0f} % (CCILC) of the squared contour "
                 f"error (PID alone: {100 * pid_share:.1f} %), and the error at the last sample is "
                 f"{_um(float(dd['pdilc'][0][-1]))} / {_um(float(dd['ccilc'][0][-1]))} µm (PID alone: "
                 f"{_um(float(pid_ce[-1]))} µm)"
                 + (": the learned trials end worse than the PID alone, the stage runs past the apex"
                    if dd["pdilc"][0][-1] > pid_ce[-1] and dd["ccilc"][0][-1] > pid_ce[-1] else "")
                 + ". The comparison below (same "
                 f"cutoff and Gustafsson edges, other orders, and no Q; sector, {T} trials unless noted) separates the "
                 "Q-filter's edge handling from the learning laws:")
        L.append("")
        erows = []
        for (label, law), m in res.edge.items():
            ce, share, rms_wo = tail_stats(m)
            erows.append([label, LABEL[law], _um(float(m.contour_rms_um[0])), _um(float(ce[-1])), _um(rms_wo),
                          f"{100 * share:.1f}"])
        L += _table(["Q", "law", "RMS [µm]", "error at the last sample [µm]", f"RMS without the last {TAIL_S:g} s [µm]",
                     f"share in the last {TAIL_S:g} s [%]"], erows)
        L.append("")
        if o1 and all(dd[law][1] > 5 * max(o1[law][1], 1e-3) for law in o1):
            L.append("With order 1 the end of the trial is harmless, with order 3 it dominates: the third-order Gustafsson "
                     "edge correction keeps re-inserting an end-of-trial transient that the learning cannot remove. A core "
                     "follow-up (not changed here): other edge handling for the default Q (e.g. a longer reflected "
                     "extension, or a lower order) would lower the sector's floor.")
        else:
            L.append(f"Within {T} trials the trial's end does not dominate the error with any of these filters.")
        L.append("")

    # ------------------------------------------------------------------ 7. differences
    L.append("## 7. What differs from the paper and why")
    L.append("")
    num_q, den_q = PAPER_EQ17
    poles = np.roots(den_q)
    bws = [float(r[4]) for r in rows]
    L.append("- **Plants' units.** Eq. 16 gives no units; we read input volts, output mm (PAPER-NOTES). The -3 dB "
             f"bandwidths of eq. 16 as printed are {bws[0]:.3f} Hz (x) and {bws[1]:.3f} Hz (y), beside the paper's "
             f"{PAPER_BANDWIDTH_HZ[0]:.3f} / {PAPER_BANDWIDTH_HZ[1]:.3f} Hz (sec. 4.1; "
             f"{100 * (bws[0] / PAPER_BANDWIDTH_HZ[0] - 1):+.0f} % and {100 * (bws[1] / PAPER_BANDWIDTH_HZ[1] - 1):+.0f} %): "
             "the coefficients are used as printed (the paper's x value may be read off its Bode plot or use another "
             "definition). The RHP zeros make the first Markov parameter negative (section 2).")
    L.append(f"- **Q-filter.** Eq. 17 as printed has no constant term in its numerator, so Q(0) = 0: a high-pass filter, "
             f"which stops learning of the slow content that dominates the error. Its poles are at |s| = "
             f"{', '.join(f'{abs(p):.0f}' for p in poles)} rad/s ({min(abs(poles)) / (2 * np.pi):.0f}-"
             f"{max(abs(poles)) / (2 * np.pi):.0f} Hz), above the "
             f"{0.5 / ts:g} Hz Nyquist rate of Ts = {ts:g} s, and its high-frequency gain is 0.7294. Adding the constant "
             "2.543e8 gives unity DC gain (\"eq. 17 + unity DC\"); what they do with the paper's gains is in the table below. "
             f"We use a zero-phase Butterworth (order 3, {DEFAULT_Q_CUTOFF_HZ:g} Hz, forward-backward with Gustafsson's "
             "edges, the usual ILC practice); σ̄ of that operator itself is "
             f"{_s(res.sigma_q.get(default_q, (float('nan'), ''))[0])} because of the edge correction (section 2): "
             "even Q alone is not a 2-norm contraction.")
    L.append("- **Contours' dimensions** (D3): the paper shows the contours only as figures; radius, angles, parabola "
             "coefficient, x range and the quintic timing are ours.")
    L.append("- **Simulation instead of experiment.** The paper's reductions are measured on a stage with model "
             "uncertainty, a 0.5 µm encoder and noise; here the plant is the model, the sensor ideal and the loop "
             "linear, so the numbers are what the model allows, not what the stage did. The paper's Table 2 is a "
             "computation, directly comparable; its learning results are not. No actuator limit is modelled: the "
             f"learned feedforward reaches {max(float(np.abs(c.last.feedforward_v).max()) for c in res.curves.values()):.0f} V "
             "(on the parabola most of it is the voltage that holds the 40 mm travel of x at the PID's DC gain, "
             "which the feedforward takes over from the integrator).")
    L.append("- **Stacked versus per-axis σ̄.** Eq. 15 prints M = [M_x; M_y] (2N x N), whose σ̄ is about √2 times a "
             "block's; Table 2 can only be per-block values (section 2). We report all (D8).")
    L.append("- **Time-varying α_y linearised about the reference.** PDILC's α_y(k), β_y(k) depend on the measured master "
             "increment Δx_j(k) and its error on y_ref(x_j(k)); the lifted analysis uses the reference increment and "
             "linearises the position-domain error as e_y − (dy/dx) e_x. The simulation is the nonlinear law. With D = 0 "
             "the difference is small (α_y ≈ kp).")
    L.append(f"- **Lead and indexing** (D5): λ = {LEAD} sample, Δk = 1 sample, indices clamped at the trial's end; the paper "
             "writes e(k), e(k − Δk) without a lead. Without a lead the law would not learn at all through a plant with "
             "h₀ = 0.")
    L.append("- **CCILC details the paper leaves open**: Koren's tangent coupling gains of the reference, the estimated "
             "(not exact) contour error as its learning signal, the PD coupling law Lc on it (Barton and Alleyne 2008).")
    L.append("- **Contour error** is the exact distance to the curve (D4); the paper does not define its RMS.")
    L.append("")
    L.append("The paper's Q variants in simulation (sector, Table 1 gains):")
    L.append("")
    prow = []
    for (qk, law), cur in res.paper_q_runs.items():
        r = cur.contour_rms_um
        prow.append([_q_name(QFilter(qk)), LABEL[law], _um(float(r.min())), str(int(np.argmin(r))),
                     f"diverged (|u| > 1e6 V) after trial {len(r) - 1}" if cur.diverged else f"no, RMS {_um(float(r[-1]))} at trial {len(r) - 1}"])
    L += _table(["Q", "law", "best RMS [µm]", "at trial", "diverged"], prow)
    L.append("")
    L.append("### Q-cutoff sweep")
    L.append("")
    n_sw = max((len(r["pdilc"].contour_rms_um) - 1 for r in res.sweep), default=0)
    L.append(f"Sector, Table 1 gains, zero-phase Butterworth of order 3 at each cutoff: the lifted σ̄ for PDILC, the "
             f"frequency check, and the contour RMS of PDILC and CCILC after {T} and after {n_sw} trials (the floor).")
    L.append("")
    wrows = []
    for r in sorted(res.sweep, key=lambda r: r["cutoff"]):
        pd_, cc = r["pdilc"], r["ccilc"]
        mark = " (default)" if math.isclose(r["cutoff"], DEFAULT_Q_CUTOFF_HZ) else ""
        wrows.append([f"{r['cutoff']:g}{mark}", _s(r["sx"]), _s(r["sy"]), _s(r["sc"]),
                      "yes" if r["fx"] is None and r["fy"] is None else f"no (from {min(v for v in (r['fx'], r['fy']) if v is not None):.3f} Hz)",
                      _um(_rms_at(pd_, T)), _um(float(pd_.contour_rms_um[-1])), _um(_rms_at(cc, T)),
                      _um(float(cc.contour_rms_um[-1])), "yes" if (pd_.diverged or cc.diverged) else "no"])
    L += _table(["cutoff [Hz]", "σ̄(M_x)", "σ̄(M_y)", "σ̄ coupled", "|Q(1−zLG)| ≤ 1", f"PDILC RMS @{T} [µm]",
                 f"PDILC @{n_sw}", f"CCILC @{T}", f"CCILC @{n_sw}", "diverged"], wrows)
    L.append("")
    sw = sorted(res.sweep, key=lambda r: r["cutoff"])
    all_ok = [f"{r['cutoff']:g}" for r in sw if max(r["sx"], r["sy"], r["sc"]) < 1]
    blk_ok = [f"{r['cutoff']:g}" for r in sw if max(r["sx"], r["sy"]) < 1]
    d = next((r for r in sw if math.isclose(r["cutoff"], DEFAULT_Q_CUTOFF_HZ)), None)
    best = min(sw, key=lambda r: float(r["pdilc"].contour_rms_um[-1])) if sw else None
    txt = (f"For PDILC on the sector the per-axis σ̄ are below 1 at {', '.join(blk_ok) or 'no'} Hz, and the per-axis and "
           f"the coupled σ̄ together at {', '.join(all_ok) or 'no'} Hz. ")
    if d is not None and best is not None:
        d_all = max(d["sx"], d["sy"], d["sc"]) < 1
        txt += (f"The default {DEFAULT_Q_CUTOFF_HZ:g} Hz is the conservative choice: "
                + ("every σ̄ of PDILC on the sector below 1" if d_all else "per-axis σ̄ of PDILC on the sector below 1")
                + " (per-axis σ̄ of all four Table 1 settings: section 2). ")
        if best is d:
            txt += f"It is also the cutoff with the lowest PDILC error after {n_sw} trials in this sweep."
        else:
            b_all = max(best["sx"], best["sy"], best["sc"]) < 1
            txt += (f"It is not the cutoff that learns most: the lowest PDILC error after {n_sw} trials is "
                    f"{_um(float(best['pdilc'].contour_rms_um[-1]))} µm at {best['cutoff']:g} Hz against "
                    f"{_um(float(d['pdilc'].contour_rms_um[-1]))} µm at the default"
                    + (", bought with a σ̄ above 1 (no monotonic-convergence guarantee and less margin for the model "
                       "uncertainty a Q is meant for)." if not b_all else " (with every σ̄ below 1 there too)."))
    L.append(txt)
    L.append("")
    L.append("---")
    L.append("")
    slow = sorted(res.timings.items(), key=lambda kv: -kv[1])[:3]
    L.append("Slowest steps: " + "; ".join(f"{k} {v:.1f} s" for k, v in slow) + ".")
    L.append("")
    return "\n".join(L)


# ================================================================================== CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m baselines.reproduce", description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="output directory (REPRODUCTION.md and figures/)")
    p.add_argument("--trials", type=int, default=None, help="learning trials per curve (default 100, 10 with --quick)")
    p.add_argument("--quick", action="store_true",
                   help="10 trials, no norm-optimal, no extended runs, only the default Q in Table 2 (for tests)")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    trials = args.trials if args.trials is not None else (10 if args.quick else 100)
    if trials < 1:
        raise SystemExit("--trials must be at least 1")
    t0 = time.perf_counter()
    out = Path(args.out)
    figdir = out / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    res = compute(trials, args.quick)
    figs = make_figures(res, figdir)
    text = render(res, figs, argv, time.perf_counter() - t0)
    atomic_write(out / "REPRODUCTION.md", text.encode("utf-8"))
    print(f"wrote {out / 'REPRODUCTION.md'} and {len(figs)} figures in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
