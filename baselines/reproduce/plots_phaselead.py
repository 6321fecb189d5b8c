"""Figures of section 8 (phase-lead learning): closed-loop phase, the learning condition over
(lead, cutoff) and the final-RMS maps with the stability edge."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.colors import BoundaryNorm, LogNorm
from matplotlib.patches import Rectangle
from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter, NullLocator

from pdilc_gym.baselines.reproduce._common import LABEL
from pdilc_gym.baselines.reproduce.figstyle import SMALL, STYLE, WIDTH_ONE, WIDTH_TWO, plain, plt, save_fig
from pdilc_gym.baselines.reproduce.phaselead import COND_TOL

__all__ = ["make_phaselead_figures"]

CUTOFF_TICKS_HZ = (0.1, 0.2, 0.5, 1.0, 2.0, 5.0)


def _edges(v: np.ndarray, log: bool) -> np.ndarray:
    """Cell edges around grid centres (geometric midpoints on a log axis)."""
    w = np.log(v) if log else v.astype(float)
    if w.size == 1:
        e = np.array([w[0] - 0.5, w[0] + 0.5])
    else:
        mid = (w[1:] + w[:-1]) / 2
        e = np.concatenate([[w[0] - (mid[0] - w[0])], mid, [w[-1] + (w[-1] - mid[-1])]])
    return np.exp(e) if log else e


def _cutoff_axis(ax, ts_s: float, left: bool = True, right: bool = True, bottom: bool = True) -> None:
    """Log cutoff axis with plain ticks; lead in samples on the left, in seconds on the right."""
    ax.set_xscale("log")
    ax.xaxis.set_major_locator(FixedLocator(CUTOFF_TICKS_HZ))
    ax.xaxis.set_major_formatter(FuncFormatter(plain))
    ax.xaxis.set_minor_locator(NullLocator())
    ax.xaxis.set_minor_formatter(NullFormatter())
    if bottom:
        ax.set_xlabel("Q cutoff [Hz]")
    if left:
        ax.set_ylabel("lead λ [samples]")
    if right:
        sec = ax.secondary_yaxis("right", functions=(lambda s: s * ts_s, lambda t: t / ts_s))
        sec.set_ylabel("lead [s]")


def _phase(pl, path: Path) -> None:
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(WIDTH_TWO, 4.0), layout="constrained")
    sel = (pl.freq_hz >= 0.01) & (pl.freq_hz <= 10)
    for a, (axis, col) in enumerate((("x", "tab:blue"), ("y", "tab:orange"))):
        a0.semilogx(pl.freq_hz[sel], pl.phase_deg[a, sel], color=col, lw=1.4, label=f"G_{axis} ({axis} axis)")
        a1.semilogx(pl.freq_hz[sel], pl.delay_samples[a, sel], color=col, lw=1.4, label=f"G_{axis} ({axis} axis)")
    for a in (a0, a1):
        a.xaxis.set_major_locator(FixedLocator((0.01, 0.03, 0.1, 0.3, 1, 3, 10)))
        a.xaxis.set_major_formatter(FuncFormatter(plain))
        a.xaxis.set_minor_formatter(NullFormatter())
        a.set_xlabel("frequency [Hz]")
        a.grid(True, which="both", alpha=0.3)
        a.axhline(0, color="k", lw=0.7)
    a0.legend(loc="lower left", framealpha=0.9)
    a1.legend(loc="lower right", framealpha=0.9)
    a0.set_ylabel("phase [°]")
    a0.set_title("phase of the closed loops,\nfeedforward -> position")
    a1.set_ylabel("equivalent delay [samples]")
    a1.set_ylim(-60, 160)
    sec = a1.secondary_yaxis("right", functions=(lambda s: s * pl.ts_s, lambda t: t / pl.ts_s))
    sec.set_ylabel("equivalent delay [s]")
    a1.set_title("equivalent delay\n−phase / (2π f Ts)")
    save_fig(fig, path)


def _condition(pl, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(WIDTH_ONE, 4.2), layout="constrained")
    x, y = _edges(pl.cond_cutoffs_hz, True), _edges(pl.cond_leads, False)
    bounds = [0.9, 0.95, 0.98, 0.99, 0.999, 1 + COND_TOL, 1.02, 1.05, 1.1, 1.2, 1.5]  # five bins each side of 1
    norm = BoundaryNorm(bounds, plt.get_cmap("RdBu_r").N, extend="both")
    mesh = ax.pcolormesh(x, y, pl.cond_max, cmap="RdBu_r", norm=norm, shading="flat")
    if pl.cond_leads.size > 1 and pl.cond_cutoffs_hz.size > 1:
        ax.contour(pl.cond_cutoffs_hz, pl.cond_leads, pl.cond_max, levels=[1 + COND_TOL], colors="k", linewidths=1.2)
    _cutoff_axis(ax, pl.ts_s)
    cb = fig.colorbar(mesh, ax=ax, pad=0.04, spacing="uniform")
    cb.set_ticks(bounds)
    cb.ax.yaxis.set_major_formatter(FuncFormatter(plain))
    cb.set_label(r"max over f > 0 and both axes of $|Q\,(1 - z^{\lambda} L\, G)|$ [-]")
    ax.set_title(f"learning condition, kp = {pl.kp:g}\n(black line: = 1; holds to its left)")
    save_fig(fig, path)


def _leadmap(pl, path: Path) -> None:
    keys = list(pl.rms_um)
    ncol = 2
    nrow = int(np.ceil(len(keys) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(WIDTH_TWO, 2.9 * nrow + 0.6), squeeze=False, sharex=True, sharey=True,
                             layout="constrained")
    vals = np.concatenate([np.where(pl.diverged[k], np.nan, pl.rms_um[k]).ravel() for k in keys])
    vals = vals[np.isfinite(vals) & (vals > 0)]
    norm = LogNorm(vmin=max(float(vals.min()), 1e-3), vmax=float(vals.max())) if vals.size else LogNorm(1, 10)
    x, y = _edges(pl.map_cutoffs_hz, True), _edges(pl.map_leads, False)
    mesh = None
    for ax, key in zip(axes.ravel(), keys):
        rms = np.where(pl.diverged[key], np.nan, pl.rms_um[key])
        mesh = ax.pcolormesh(x, y, rms, cmap="viridis", norm=norm, shading="flat")
        for i, j in zip(*np.nonzero(pl.diverged[key])):
            ax.add_patch(Rectangle((x[j], y[i]), x[j + 1] - x[j], y[i + 1] - y[i], facecolor="0.88", edgecolor="0.4",
                                   hatch="xx", lw=0.0))
        if pl.cond_leads.size > 1 and pl.cond_cutoffs_hz.size > 1:
            ax.contour(pl.cond_cutoffs_hz, pl.cond_leads, pl.cond_max, levels=[1 + COND_TOL], colors="w",
                       linewidths=1.6)
        b = pl.best[key]["best"]
        if b is not None:
            ax.plot(b["cutoff_hz"], b["lead"], marker="*", ms=10, color="tab:red", mec="w", mew=0.7)
            ax.annotate(f"best {b['rms_um']:.3g} µm", (b["cutoff_hz"], b["lead"]), xytext=(-10, -16),
                        textcoords="offset points", ha="right", color="w", fontsize=SMALL,
                        bbox=dict(boxstyle="round,pad=0.2", fc="k", alpha=0.6, lw=0))
        idx = list(axes.ravel()).index(ax)
        _cutoff_axis(ax, pl.ts_s, left=idx % ncol == 0, right=idx % ncol == ncol - 1,
                     bottom=idx // ncol == nrow - 1 or idx + ncol >= len(keys))
        ax.set_title(f"{key[0]}, {LABEL[key[1]]}")
    for ax in axes.ravel()[len(keys):]:
        ax.set_visible(False)
    cb = fig.colorbar(mesh, ax=axes.ravel().tolist(), pad=0.03, fraction=0.04, aspect=40)
    cb.set_label(f"contour RMS after {pl.trials} trials [µm]")
    cb.ax.yaxis.set_major_formatter(FuncFormatter(plain))
    cb.ax.yaxis.set_minor_formatter(NullFormatter())
    fig.suptitle(f"Final contour RMS over lead and Q cutoff, kp = {pl.kp:g} on both axes\n(hatched: diverged; "
                 "white line: learning-condition edge; star: best cell)")
    save_fig(fig, path)


def make_phaselead_figures(pl, figdir: Path) -> dict[str, str]:
    """Write the section's three figures; returns key -> file name."""
    names = {"phase": "reproduction_phase.png", "condition": "reproduction_lead_condition.png",
             "leadmap": "reproduction_lead_map.png"}
    with plt.rc_context(STYLE):  # also when called on its own
        _phase(pl, figdir / names["phase"])
        _condition(pl, figdir / names["condition"])
        _leadmap(pl, figdir / names["leadmap"])
    return names
