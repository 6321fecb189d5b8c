"""Figures of the reproduction report (``DIR/figures/reproduction_*.png``), at print size and resolution
(sections 3, 4, 6 here; section 8 in :mod:`pdilc_gym.baselines.reproduce.plots_phaselead`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.ticker import FuncFormatter, MaxNLocator

from pdilc_gym.baselines.reproduce import plots_phaselead
from pdilc_gym.baselines.reproduce._common import (
    COLOR,
    CONTOURS,
    D7_ESTIMATE_HZ,
    DEFAULT_Q,
    LABEL,
    LAWS,
    LEAD,
    PAPER_REDUCTION_PCT,
    q_name,
    um,
)
from pdilc_gym.baselines.reproduce.figstyle import SMALL, STYLE, WIDTH_TWO, mark_inset, plain, plain_log_ticks, plt, save_fig

__all__ = ["make_figures"]


def _learning(res, path: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(WIDTH_TWO, 4.0), sharey=True, layout="constrained")
    for ax, cname in zip(axes, CONTOURS):
        base = res.curves[(cname, "pdilc")].contour_rms_um[0]
        trials = np.arange(res.trials + 1)
        ax.plot(trials, np.full(trials.shape, base), color=COLOR["pid"], lw=1.5, label=LABEL["pid"])
        for law in LAWS + ("norm-optimal",):
            cur = res.curves.get((cname, law))
            if cur is None:
                continue
            r = cur.contour_rms_um
            lab = LABEL[law] if law != "norm-optimal" else "norm-optimal (model-based reference)"
            ax.plot(np.arange(r.size), r, color=COLOR[law], lw=1.5, ls="--" if law == "norm-optimal" else "-",
                    marker="o" if res.trials <= 20 else None, ms=3, label=lab)
        claim = base * (1 - PAPER_REDUCTION_PCT[cname] / 100)
        ax.axhline(claim, color="k", ls=":", lw=1, label="paper's claimed reduction (experiment)")
        ax.text(res.trials, claim / 1.08, f"−{PAPER_REDUCTION_PCT[cname]:.0f} %", ha="right", va="top",
                fontsize=SMALL)  # below the line, clear of the curves ending just above it
        ax.set_yscale("log")
        ax.set_xlabel("trial (0 = PID only)")
        ax.set_title(cname)
        ax.grid(True, which="both", alpha=0.3)
        ax.set_xlim(0, res.trials)
    axes[0].set_ylabel("contour RMS error [µm]")
    plain_log_ticks(axes[0], "y")  # shared y: after both panels set their limits
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, frameon=False)
    fig.suptitle(f"Contour RMS versus trial: Table 1 gains, Q {q_name(DEFAULT_Q)}, lead {LEAD} sample, simulation")
    save_fig(fig, path)


#: Place of the zoom inset in each contour's plot [axes fraction]: the empty middle of the contour.
_INSET = {"sector": (0.40, 0.42, 0.24, 0.29), "parabola": (0.33, 0.45, 0.34, 0.34)}


def _zoom(ax, c, runs, cname: str, pdilc, ccilc) -> None:
    """The inset of the contour plot: the paths around PDILC's largest error, joined to its box on ``ax``."""
    k = int(np.argmax(pdilc.contour_error_mm[0]))
    cx, cy = float(pdilc.position_mm[0, 0, k]), float(pdilc.position_mm[0, 1, k])
    half = max(0.5, 2.5e-3 * max(float(pdilc.max_contour_error_um[0]), float(ccilc.max_contour_error_um[0])))
    # the zoom window inside the plotted paths' extent (its box and connectors ran below the frame, its half empty)
    xs = np.concatenate([c.x_mm] + [m.position_mm[0, 0] for _, m in runs])
    ys = np.concatenate([c.y_mm] + [m.position_mm[0, 1] for _, m in runs])
    cx, cy = (float(np.clip(v, lo + half, hi - half)) if hi - lo > 2 * half else 0.5 * (lo + hi)
              for v, lo, hi in ((cx, xs.min(), xs.max()), (cy, ys.min(), ys.max())))
    rect = _INSET[cname]
    ins = ax.inset_axes(rect)
    ins.plot(c.x_mm, c.y_mm, color="k", lw=1.0, ls="--")
    for key, m in runs:
        ins.plot(m.position_mm[0, 0], m.position_mm[0, 1], color=COLOR[key], lw=1.0)
    ins.set_xlim(cx - half, cx + half)
    ins.set_ylim(cy - half, cy + half)
    ins.set_aspect("equal")
    for axis in (ins.xaxis, ins.yaxis):  # three plain ticks a side, legible at print size (six 6-pt labels touched)
        axis.set_major_locator(MaxNLocator(nbins=3))
        axis.set_major_formatter(FuncFormatter(plain))
    ins.tick_params(labelsize=SMALL, length=2, pad=1.5)
    ins.set_title(f"zoom ±{half:.2g} mm", fontsize=SMALL, pad=2)
    # connectors from the inset's two corners facing the box (roughly: the box's place in the paths' extent)
    dx = (cx - xs.min()) / max(float(np.ptp(xs)), 1e-9) - (rect[0] + rect[2] / 2)
    dy = (cy - ys.min()) / max(float(np.ptp(ys)), 1e-9) - (rect[1] + rect[3] / 2)
    corners = ((1, 4) if dx > 0 else (2, 3)) if abs(dx) > abs(dy) else ((1, 2) if dy > 0 else (3, 4))
    mark_inset(ax, ins, loc1=corners[0], loc2=corners[1], fc="none", ec="0.5", lw=0.6)


def _contour(res, cname: str, path: Path) -> None:
    c = res.contours[cname]
    pd_, cc = res.curves[(cname, "pdilc")], res.curves[(cname, "ccilc")]
    runs = [("pid", pd_.first), ("pdilc", pd_.last), ("ccilc", cc.last)]
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(WIDTH_TWO, 4.2), layout="constrained",
                                   gridspec_kw=dict(width_ratios=[1, 1.15]))
    ax0.plot(c.x_mm, c.y_mm, color="k", lw=1.0, ls="--", label="reference", zorder=5)
    for key, m in runs:  # one legend for both panels (same colours): the run, its trial and its RMS
        lab = LABEL[key] + ("" if key == "pid" else f", trial {m.trial}") + f": RMS {um(float(m.contour_rms_um[0]))} µm"
        ax0.plot(m.position_mm[0, 0], m.position_mm[0, 1], color=COLOR[key], lw=1.0, label=lab)
    ax0.set_aspect("equal", adjustable="datalim")
    ax0.set_xlabel("x [mm]")
    ax0.set_ylabel("y [mm]")
    ax0.set_title(f"{cname}: measured versus reference contour")
    ax0.grid(True, alpha=0.3)
    _zoom(ax0, c, runs, cname, pd_.last, cc.last)
    for key, m in runs:
        err = 1e3 * m.contour_error_mm[0]
        ax1.plot(c.t_s, np.maximum(err, 1e-3), color=COLOR[key], lw=0.9)
    for b in c.segment_times_s[1:-1]:
        ax1.axvline(b, color="0.6", lw=0.6, ls=":")
    ax1.set_yscale("log")
    ax1.set_ylim(1e-1, None)
    plain_log_ticks(ax1, "y", subs=(1.0,))
    ax1.set_xlabel("time [s]")
    ax1.set_ylabel("contour error [µm]")
    ax1.set_title("contour error along the path\n(exact distance to the curve)")
    ax1.grid(True, which="both", alpha=0.3)
    fig.legend(loc="outside lower center", ncol=2, frameon=False)
    save_fig(fig, path)


def _frequency(res, path: Path) -> None:
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(WIDTH_TWO, 4.0), layout="constrained")
    for (cname, law, qk), fc in res.freq.items():
        if cname != "sector" or law != "pdilc":
            continue
        for axis, col in (("x", "tab:blue"), ("y", "tab:orange")):
            mag = fc.magnitude_x if axis == "x" else fc.magnitude_y
            ls = "-" if qk == "none" else "--"
            lab = f"{axis} axis, Q {'none' if qk == 'none' else q_name(DEFAULT_Q)}"
            a0.plot(fc.freq_hz, mag, color=col, ls=ls, lw=1.3, label=lab)
            a1.semilogx(fc.freq_hz[1:], mag[1:], color=col, ls=ls, lw=1.3, label=lab)
    a0.axvspan(*D7_ESTIMATE_HZ, color="0.85", zorder=0, label="planning estimate 0.5-0.7 Hz")
    for a in (a0, a1):
        a.axhline(1.0, color="k", lw=0.8, ls=":")
        a.grid(True, which="both", alpha=0.3)
        a.set_xlabel("frequency [Hz]")
        a.set_ylabel(r"$|Q\,(1 - z^{\lambda} L\, G)|$ [-]")
    a0.set_xlim(0, 1.5)
    a0.set_ylim(0.9, 1.04)
    a0.set_title("learning condition near 1\n(sector, PDILC gains, lead 1)")
    a1.set_ylim(0, 1.1)
    a1.set_xlim(res.freq[("sector", "pdilc", "none")].freq_hz[1], 100)
    plain_log_ticks(a1, "x", subs=(1.0,))
    a1.set_title("whole band up to the 100 Hz Nyquist rate")
    handles, labels = a0.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, frameon=False)
    save_fig(fig, path)


def make_figures(res, figdir: Path) -> dict[str, str]:
    """Write every figure of the report into ``figdir``; returns key -> file name."""
    names = {"learning": "reproduction_learning_curves.png", "frequency": "reproduction_frequency.png"}
    with plt.rc_context(STYLE):
        _learning(res, figdir / names["learning"])
        for cname in CONTOURS:
            names[f"contour_{cname}"] = f"reproduction_contour_{cname}.png"
            _contour(res, cname, figdir / names[f"contour_{cname}"])
        _frequency(res, figdir / names["frequency"])
        if res.phaselead is not None:
            names.update(plots_phaselead.make_phaselead_figures(res.phaselead, figdir))
    return names

