"""Figures of the reproduction report (``DIR/figures/reproduction_*.png``), at print resolution
(sections 3, 4, 6 here; section 8 in :mod:`pdilc_gym.baselines.reproduce.plots_phaselead`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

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
from pdilc_gym.baselines.reproduce.figstyle import STYLE, mark_inset, plain_log_ticks, plt, save_fig

__all__ = ["make_figures"]


def _learning(res, path: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6), sharey=True)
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
        ax.text(res.trials, claim * 1.08, f"−{PAPER_REDUCTION_PCT[cname]:.0f} %", ha="right", va="bottom", fontsize=8)
        ax.set_yscale("log")
        ax.set_xlabel("trial (0 = PID only)")
        ax.set_title(cname)
        ax.grid(True, which="both", alpha=0.3)
        ax.set_xlim(0, res.trials)
    axes[0].set_ylabel("contour RMS error [µm]")
    plain_log_ticks(axes[0], "y")  # shared y: after both panels set their limits
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, frameon=False, bbox_to_anchor=(0.5, -0.02))
    fig.suptitle(f"Contour RMS versus trial: Table 1 gains, Q {q_name(DEFAULT_Q)}, lead {LEAD} sample, simulation")
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    save_fig(fig, path)


def _contour(res, cname: str, path: Path) -> None:
    c = res.contours[cname]
    pd_, cc = res.curves[(cname, "pdilc")], res.curves[(cname, "ccilc")]
    runs = [("pid", pd_.first), ("pdilc", pd_.last), ("ccilc", cc.last)]
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.8), gridspec_kw=dict(width_ratios=[1, 1.25]))
    ax0.plot(c.x_mm, c.y_mm, color="k", lw=1.0, ls="--", label="reference", zorder=5)
    for key, m in runs:
        lab = LABEL[key] + ("" if key == "pid" else f" (trial {m.trial})")
        ax0.plot(m.position_mm[0, 0], m.position_mm[0, 1], color=COLOR[key], lw=1.2, label=lab)
    ax0.set_aspect("equal", adjustable="datalim")
    ax0.set_xlabel("x [mm]")
    ax0.set_ylabel("y [mm]")
    ax0.set_title(f"{cname}: measured versus reference contour")
    ax0.grid(True, alpha=0.3)
    ax0.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, frameon=False)
    k = int(np.argmax(pd_.last.contour_error_mm[0]))
    cx, cy = float(pd_.last.position_mm[0, 0, k]), float(pd_.last.position_mm[0, 1, k])
    half = max(0.5, 2.5e-3 * max(float(pd_.last.max_contour_error_um[0]), float(cc.last.max_contour_error_um[0])))
    # the zoom window inside the plotted paths' extent (its box and connectors ran below the frame, its half empty)
    xs = np.concatenate([c.x_mm] + [m.position_mm[0, 0] for _, m in runs])
    ys = np.concatenate([c.y_mm] + [m.position_mm[0, 1] for _, m in runs])
    cx, cy = (float(np.clip(v, lo + half, hi - half)) if hi - lo > 2 * half else 0.5 * (lo + hi)
              for v, lo, hi in ((cx, xs.min(), xs.max()), (cy, ys.min(), ys.max())))
    ins = ax0.inset_axes([0.33, 0.45, 0.34, 0.34] if cname == "parabola" else [0.37, 0.45, 0.26, 0.32])
    ins.plot(c.x_mm, c.y_mm, color="k", lw=1.0, ls="--")
    for key, m in runs:
        ins.plot(m.position_mm[0, 0], m.position_mm[0, 1], color=COLOR[key], lw=1.0)
    ins.set_xlim(cx - half, cx + half)
    ins.set_ylim(cy - half, cy + half)
    ins.set_aspect("equal")
    from matplotlib.ticker import MaxNLocator

    for axis in (ins.xaxis, ins.yaxis):  # three ticks a side, legible at print size (six 6-pt labels touched)
        axis.set_major_locator(MaxNLocator(nbins=3))
    ins.tick_params(labelsize=7.5)
    ins.set_title(f"zoom ±{half:.2g} mm", fontsize=8)
    mark_inset(ax0, ins, loc1=2, loc2=4, fc="none", ec="0.5", lw=0.6)
    for key, m in runs:
        err = 1e3 * m.contour_error_mm[0]
        ax1.plot(c.t_s, np.maximum(err, 1e-3), color=COLOR[key], lw=1.0,
                 label=f"{LABEL[key]}: RMS {um(float(m.contour_rms_um[0]))} µm")
    for b in c.segment_times_s[1:-1]:
        ax1.axvline(b, color="0.6", lw=0.6, ls=":")
    ax1.set_yscale("log")
    ax1.set_ylim(1e-1, None)
    plain_log_ticks(ax1, "y", subs=(1.0,))
    ax1.set_xlabel("time [s]")
    ax1.set_ylabel("contour error [µm]")
    ax1.set_title("contour error along the path (exact distance to the curve)")
    ax1.grid(True, which="both", alpha=0.3)
    ax1.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, frameon=False)
    fig.tight_layout()
    save_fig(fig, path)


def _frequency(res, path: Path) -> None:
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(10, 4.4))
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
    a0.set_title("learning condition near 1 (sector, PDILC gains, lead 1)")
    a1.set_ylim(0, 1.1)
    a1.set_xlim(res.freq[("sector", "pdilc", "none")].freq_hz[1], 100)
    plain_log_ticks(a1, "x", subs=(1.0,))
    a1.set_title("whole band up to the 100 Hz Nyquist rate")
    handles, labels = a0.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, frameon=False, bbox_to_anchor=(0.5, -0.02))
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    save_fig(fig, path)


def make_figures(res, figdir: Path) -> dict[str, str]:
    """Write every figure of the report into ``figdir``; returns key -> file name."""
    plt.rcParams.update(STYLE)
    names = {"learning": "reproduction_learning_curves.png", "frequency": "reproduction_frequency.png"}
    _learning(res, figdir / names["learning"])
    for cname in CONTOURS:
        names[f"contour_{cname}"] = f"reproduction_contour_{cname}.png"
        _contour(res, cname, figdir / names[f"contour_{cname}"])
    _frequency(res, figdir / names["frequency"])
    if res.phaselead is not None:
        names.update(plots_phaselead.make_phaselead_figures(res.phaselead, figdir))
    return names

