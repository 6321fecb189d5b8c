"""The scorer's figures (public helpers): contour RMS versus trial, and the error along the best run's path.

Every function returns PNG bytes drawn on the Agg canvas (no display, no pyplot state).
"""

from __future__ import annotations

import io
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pdilc_gym.baselines.score.config import REFERENCE_LABEL, REFERENCE_NAME
from pdilc_gym.baselines.score.report import policy_labels

__all__ = ["figure", "png", "rms_records", "plot_rms", "plot_path", "plain_log_ticks", "quiet", "COLORS", "DPI"]

#: Fixed colours of the built-in baselines (others get the next of :data:`_EXTRA`).
COLORS = {"pid-only": "0.45", "paper-pdilc": "tab:blue", "paper-ccilc": "tab:orange", "paper-tdilc": "tab:green",
           "tuned-fixed": "tab:red", "schedule": "tab:purple", "tuned-extended": "tab:brown", "tuned-robust": "tab:pink"}
_EXTRA = ("tab:olive", "tab:cyan", "gold", "navy", "teal", "crimson")
#: Resolution of the saved figures [dpi] (print quality).
DPI = 200


def figure(size, dpi: int = 90):
    """A matplotlib figure on the Agg canvas (no display, no pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def plain_log_ticks(axis, numticks: int = 8, subs=(1.0,)) -> None:
    """Label a log axis with plain numbers (0.1, 1, 10, 1000) at ``subs`` x the decades, no minor labels; an axis
    that reaches 1e5 or below 1e-3 is labelled in powers of ten throughout (``{v:g}`` wrote 100000 beside 1e+06)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    def label(v: float, _pos) -> str:
        lo, hi = sorted(axis.get_view_interval())
        if v <= 0 or (1e-3 <= lo and hi < 1e5):
            return f"{v:g}"
        k = int(np.floor(np.log10(v) + 1e-9))
        m = v / 10.0**k
        return f"$10^{{{k}}}$" if abs(m - 1) < 1e-6 else f"${m:g}\\times10^{{{k}}}$"

    axis.set_major_locator(LogLocator(base=10.0, subs=subs, numticks=numticks))
    axis.set_major_formatter(FuncFormatter(label))
    axis.set_minor_formatter(NullFormatter())


def png(fig, dpi: int = DPI) -> bytes:
    """The figure as PNG bytes (tight bounding box)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    return buf.getvalue()


def rms_records(doc: Mapping[str, Any], contour: str) -> list[Mapping[str, Any]]:
    """The records :func:`plot_rms` draws for ``contour``: its finished runs (status ``ok``; failed runs are left out)."""
    return [r for r in doc["records"] if r["contour"] == contour and r["status"] == "ok"]


def plot_rms(doc: Mapping[str, Any], contour: str) -> bytes:
    """Contour RMS versus trial (log scale), one panel per law; mean over seeds (solid while every seed runs, dashed
    over the seeds still running once one has diverged), min-max band, a cross where the env ended a diverged run.

    Raises ``ValueError`` when ``contour`` has no finished run (:func:`rms_records` is empty): nothing to draw.
    """
    from matplotlib.ticker import MaxNLocator

    recs = rms_records(doc, contour)
    if not recs:
        raise ValueError(f"no finished runs of contour {contour!r} to plot")
    laws = [law for law in doc["config"]["laws"] if any(r["law"] == law for r in recs)]
    ref = [r for r in recs if r["kind"] == "reference"]
    fig = figure((max(2.7 * max(len(laws), 1), 4.6), 3.3))  # print size: about the width of a page's text
    fig.set_layout_engine("constrained")
    axes = fig.subplots(1, max(len(laws), 1), sharey=True, squeeze=False)[0]
    extra = iter(_EXTRA * 10)
    labels = policy_labels(list(doc["config"]["policies"]))
    colors = dict(COLORS)
    seen: set[str] = set()  # the markings drawn: each gets a legend entry
    for ax, law in zip(axes, laws or [""]):
        names = list(dict.fromkeys(r["policy"] for r in recs if r["law"] == law))
        for rank, name in enumerate(names + ([REFERENCE_NAME] if ref else [])):
            rs = ref if name == REFERENCE_NAME else [r for r in recs if r["policy"] == name and r["law"] == law]
            if name == REFERENCE_NAME:
                mean = _seed_mean(_curves(rs))
                ax.plot(np.arange(mean.size), mean, "k--", lw=1.2, label=REFERENCE_LABEL)
                continue
            dodge = 0.12 * (rank - (len(names) - 1) / 2)  # crosses of policies ended at one trial side by side
            seen |= _draw_policy(ax, rs, colors.setdefault(name, next(extra)), labels.get(name, name), dodge)
        ax.set_yscale("log")
        plain_log_ticks(ax.yaxis)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_title(f"{contour}, {law}", fontsize=9)
        ax.set_xlabel("trial")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("contour RMS [µm]")
    _rms_legend(fig, axes, seen)
    return png(fig)


def _curves(rs: Sequence[Mapping[str, Any]]) -> np.ndarray:
    """The runs' contour RMS per trial (runs, trials), NaN after a run's end."""
    arr = np.full((len(rs), max(len(r["contour_rms_um"]) for r in rs)), np.nan)
    for i, r in enumerate(rs):
        arr[i, : len(r["contour_rms_um"])] = [np.nan if v is None else v for v in r["contour_rms_um"]]
    return arr


def _seed_mean(arr: np.ndarray) -> np.ndarray:
    with np.errstate(all="ignore"), quiet():
        return np.nanmean(arr, 0)


def _draw_policy(ax, rs: Sequence[Mapping[str, Any]], color, label: str, dodge: float) -> set[str]:
    """One policy's curve on ``ax``; returns the markings it drew (``partial``, ``band``, ``diverged``)."""
    arr = _curves(rs)
    x, mean = np.arange(arr.shape[1]), _seed_mean(arr)
    with np.errstate(all="ignore"), quiet():
        lo, hi = np.nanmin(arr, 0), np.nanmax(arr, 0)
    every = np.all(np.isfinite(arr), axis=0)  # every seed still running: the mean of them all
    end = arr.shape[1] if every.all() else int(np.argmin(every))
    seen = set()
    ax.plot(x[:end], mean[:end], "-o", ms=2.0, lw=1.2, color=color, label=label)
    if end < arr.shape[1]:  # after a seed diverged: the mean of the survivors only, drawn apart
        ax.plot(x[max(end - 1, 0):], mean[max(end - 1, 0):], "--", lw=1.0, color=color)
        seen.add("partial")
    if np.any(hi > lo * 1.0001):
        ax.fill_between(x, lo, hi, color=color, alpha=0.18, lw=0)
        seen.add("band")
    for i, r in enumerate(rs):
        if r["diverged"]:  # mark where the env terminated the run
            j = len(r["contour_rms_um"]) - 1
            ax.plot(j + dodge, arr[i, j], "x", color=color, ms=6, mew=1.3)
            seen.add("diverged")
    return seen


def _rms_legend(fig, axes, seen: set[str]) -> None:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles: dict[str, Any] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    for lab in [k for k in handles if k.startswith(REFERENCE_NAME)]:
        handles[lab] = handles.pop(lab)  # the reference last
    grey = "0.35"
    marks = {"band": ("min-max over seeds", Patch(color=grey, alpha=0.25, lw=0)),
             "partial": ("mean of the seeds still running", Line2D([], [], ls="--", lw=1.0, color=grey)),
             "diverged": ("diverged: the env ended the run", Line2D([], [], ls="", marker="x", ms=6, mew=1.3, color=grey))}
    for key, (text, handle) in marks.items():
        if key in seen:
            handles[text] = handle
    fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncol=min(len(handles), 3),
               fontsize=7.5, frameon=False)


def plot_path(path: Mapping[str, np.ndarray], contour: str, label: str, trials: int) -> bytes:
    """The contour coloured by the last trial's contour error, and the error along the path."""
    from matplotlib.collections import LineCollection
    from matplotlib.colors import LogNorm

    ref, t = np.asarray(path["ref"], float), np.asarray(path["t"], float)
    e0, e = np.asarray(path["err0_um"], float), np.asarray(path["err_um"], float)
    fig = figure((7.6, 3.3))  # print size: about the width of a page's text
    fig.set_layout_engine("constrained")
    ax_xy, ax_t = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.0, 1.2]})
    pts = ref.T.reshape(-1, 1, 2)
    segs = np.concatenate([pts[:-1], pts[1:]], axis=1)
    peak = float(max(np.nanmax(e), np.nanmax(e0), 1e-3))
    # the log scales reach down to the last trial's typical error (at most six decades below the peak)
    low = float(np.nanpercentile(e, 5)) if np.any(e > 0) else peak
    floor = min(1e-4 * peak, max(0.5 * low, 1e-6 * peak))
    ev = np.maximum(0.5 * (e[:-1] + e[1:]), floor)
    vmax = max(float(ev.max()), 2 * floor)
    lc = LineCollection(segs, cmap="plasma", norm=LogNorm(vmin=max(float(np.percentile(ev, 2)), vmax * 1e-3), vmax=vmax), lw=3)
    lc.set_array(ev)
    ax_xy.add_collection(lc)
    ax_xy.autoscale_view()
    ax_xy.margins(0.05)
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.set_xlabel("x [mm]")
    ax_xy.set_ylabel("y [mm]")
    ax_xy.set_title(f"{contour}: contour error, trial {trials}", fontsize=9)
    cb = fig.colorbar(lc, ax=ax_xy, label=f"contour error in trial {trials} [µm]", orientation="horizontal",
                      fraction=0.06, pad=0.12)
    lo, hi = lc.norm.vmin, lc.norm.vmax
    plain_log_ticks(cb.ax.xaxis, numticks=5, subs=(1.0, 2.0, 5.0) if hi / lo < 100 else (1.0,))
    ax_t.semilogy(t, np.maximum(e0, floor), color="0.5", lw=1, label="trial 0 (PID only)")
    ax_t.semilogy(t, np.maximum(e, floor), color="tab:red", lw=1, label=f"trial {trials}")
    ax_t.set_ylim(floor, 2 * peak)
    plain_log_ticks(ax_t.yaxis)
    ax_t.set_xlabel("t [s]")
    ax_t.set_ylabel("contour error [µm]")
    ax_t.set_title(f"best in the action space: {label}", fontsize=9)
    ax_t.grid(True, which="both", alpha=0.3)
    ax_t.legend(fontsize=7.5)
    return png(fig)


class quiet:
    """Context manager: ignore RuntimeWarnings (all-NaN means of diverged runs) inside."""

    def __enter__(self):
        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        self._w.__exit__(*exc)


#: Old private names (``pdilc_gym.agents.evaluate`` imports them).
_figure, _png, _quiet = figure, png, quiet
