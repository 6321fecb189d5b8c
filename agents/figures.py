"""The figures of ``docs/AGENTS.md`` (:mod:`pdilc_gym.agents.evaluate` writes them): the contour RMS per
trial of every model and baseline, the deterministic evaluation curves during training, and the learned
gain schedules; small PNGs drawn with the scorer's :func:`pdilc_gym.baselines.score.figure` / ``png``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pdilc_gym.baselines.score import figure as score_figure
from pdilc_gym.baselines.score import png as score_png
from pdilc_gym.baselines.score.plots import plain_log_ticks

__all__ = ["plot_rms", "plot_training", "plot_schedule", "plot_suite_curves", "plot_families", "plot_training_runs",
           "training_curve", "report_figures"]


_COLORS = {"paper": "tab:blue", "tuned-fixed": "tab:red", "schedule": "tab:purple", "pid-only": "0.45"}
_MODEL_COLORS = ("tab:green", "tab:orange", "tab:brown", "tab:cyan", "tab:pink", "tab:olive")


def _figure(size):
    fig = score_figure(size)
    fig.set_layout_engine("constrained")  # titles, labels and legends do not overlap
    return fig


def _png(fig) -> bytes:
    return score_png(fig)  # print resolution (pdilc_gym.baselines.score.plots.DPI)


def _color(policy: str, models: Sequence[str]) -> str:
    if policy.startswith("paper-"):
        return _COLORS["paper"]
    if policy in _COLORS:
        return _COLORS[policy]
    return _MODEL_COLORS[models.index(policy) % len(_MODEL_COLORS)] if policy in models else "k"


def plot_rms(summary: Mapping[str, Any], models: Sequence[str]) -> bytes:
    """Mean contour RMS versus trial (log scale), one panel per contour: models and baselines."""
    contours = summary["contours"]
    fig = _figure((4.0 * len(contours), 3.1))
    axes = fig.subplots(1, len(contours), squeeze=False)[0]
    for ax, contour in zip(axes, contours):
        for r in summary["results"]:
            if r["contour"] != contour or not r["mean_curve_um"]:
                continue
            y = np.array([np.nan if v is None else v for v in r["mean_curve_um"]], float)
            is_model = r["kind"] == "model"
            label = f"{r['policy']} ({r['law']})" if len(summary["laws"]) > 1 else r["policy"]
            ax.plot(np.arange(y.size), y, "-o" if is_model else "-", ms=2.5, lw=1.8 if is_model else 1.2,
                    color=_color(r["policy"], models), label=label)
        ax.set_yscale("log")
        plain_log_ticks(ax.yaxis)
        ax.set_title(contour, fontsize=10)
        ax.set_xlabel("trial")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6.5, loc="upper right")
    axes[0].set_ylabel("contour RMS [µm]")
    return _png(fig)


def plot_training(metas: Mapping[str, Mapping[str, Any]], summary: Mapping[str, Any]) -> bytes:
    """Deterministic-evaluation contour RMS at the last trial versus training steps, per contour,
    with the paper's and ``tuned-fixed``'s final RMS as horizontal lines."""
    contours = summary["contours"]
    models = list(metas)
    fig = _figure((4.0 * len(contours), 3.0))
    axes = fig.subplots(1, len(contours), squeeze=False)[0]
    for ax, contour in zip(axes, contours):
        for name, meta in metas.items():
            curve = (meta.get("training") or {}).get("eval_curve") or []
            pts = [(row["timesteps"], row.get(contour)) for row in curve if contour in row]
            if not pts:
                continue
            x = np.array([p[0] for p in pts], float)
            y = np.array([np.nan if p[1] is None else p[1] for p in pts], float)
            ax.plot(x, y, "-", lw=1.5, color=_color(name, models), label=name)
        for r in summary["results"]:
            if r["contour"] == contour and (r["policy"].startswith("paper-") or r["policy"] == "tuned-fixed") \
                    and r["final_rms_um_mean"] is not None:
                ax.axhline(r["final_rms_um_mean"], ls="--", lw=1, color=_color(r["policy"], models), label=r["policy"])
        ax.set_yscale("log")
        plain_log_ticks(ax.yaxis)
        ax.set_title(f"{contour}: RMS at trial {summary['trials']} (deterministic)", fontsize=9)
        _steps_axis(ax)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6.5)
    axes[0].set_ylabel("contour RMS [µm]")
    return _png(fig)


def plot_schedule(summary: Mapping[str, Any], models: Sequence[str]) -> bytes:
    """The learned gains per trial (seed of the first record), one panel per (model, contour)."""
    rows = [r for r in summary["results"] if r["kind"] == "model" and r.get("gains_per_trial")]
    n = max(len(rows), 1)
    fig = _figure((3.6 * min(n, 3), 2.8 * math.ceil(n / 3)))
    axes = fig.subplots(math.ceil(n / 3), min(n, 3), squeeze=False).ravel()
    styles = {"kp": "-", "ki": "--", "kd": ":"}
    for ax, r in zip(axes, rows):
        seed = sorted(r["gains_per_trial"], key=int)[0]
        g = np.array([[np.nan if v is None else v for v in t] for t in r["gains_per_trial"][seed]], float)
        trials = np.arange(1, g.shape[0] + 1)
        for j, name in enumerate(r["gain_names"]):
            kind, _, axis = name.partition("_")
            color = {"x": "tab:blue", "y": "tab:red", "c": "tab:green"}.get(axis, "k")
            ax.plot(trials, g[:, j], styles.get(kind, "-."), color=color, lw=1.4, label=name)
        ax.set_title(f"{r['policy']} on {r['contour']}", fontsize=9)
        ax.set_xlabel("trial")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, ncol=2)
    axes[0].set_ylabel("learning gain\n(kp [V/mm], ki [V/(mm s)], kd [V s/mm])")
    for ax in axes[len(rows):]:
        ax.set_visible(False)
    return _png(fig)


# ---------------------------------------------------------------------------- the suites' report
_BASE_COLORS = {"tuned-robust": "tab:pink", "tuned-extended": "tab:brown", "tuned-fixed": "tab:red",
                "paper-pdilc": "tab:blue", "pid-only": "0.45"}


def log_ticks(ax) -> None:
    """Log y axis with plain-number labels dense enough for the data's span (at least two labels)."""
    ax.set_yscale("log")
    ax.autoscale_view()
    lo, hi = ax.get_ylim()
    span = np.log10(hi / lo) if lo > 0 and hi > lo else 3.0
    if span >= 1:
        plain_log_ticks(ax.yaxis, numticks=12, subs=(1.0,) if span >= 3 else (1.0, 2.0, 5.0))
        return
    from matplotlib.ticker import FixedLocator, FuncFormatter, MaxNLocator, NullFormatter

    ticks = [t for t in MaxNLocator(nbins=5, steps=[1, 2, 2.5, 5, 10]).tick_values(lo, hi) if lo <= t <= hi and t > 0]
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())


def _legend_outside(ax) -> None:
    """The legend right of the axes, never over the data."""
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, frameon=False)


def _curve_panel(ax, curves: Mapping[str, Mapping[str, Any]], title: str) -> None:
    from matplotlib.ticker import MaxNLocator

    agent_i = 0
    for name, c in curves.items():
        y = np.array([np.nan if v is None else v for v in c["curve"]], float)
        x = np.arange(y.size)
        if c["kind"] == "agent":
            color = _MODEL_COLORS[agent_i % len(_MODEL_COLORS)]
            agent_i += 1
            lo = np.array([np.nan if v is None else v for v in c.get("min", [])], float)
            hi = np.array([np.nan if v is None else v for v in c.get("max", [])], float)
            if lo.size == y.size and np.any(lo != hi):
                ax.fill_between(x, lo, hi, color=color, alpha=0.25, lw=0, label=f"{name}: seed min–max")
            ax.plot(x, y, "-o", ms=2.5, lw=1.8, color=color, label=f"{name} (median over seeds)")
        else:
            ax.plot(x, y, "-", lw=1.2, color=_BASE_COLORS.get(name, "k"), label=name)
    log_ticks(ax)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("trial")
    ax.set_ylabel("mean contour RMS [µm]")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)


def plot_suite_curves(suite: str, s: Mapping[str, Any]) -> bytes:
    """Mean contour RMS per trial over the suite's episodes (paper: one panel per contour): the agents'
    median over seeds with the seed min-max band, and the baselines."""
    panels = ([(f"paper: {c}", cv) for c, cv in s["curves_per_contour"].items()] if s.get("curves_per_contour")
              else [(f"{suite}: mean over {len(s['contours'])} contours", s["curves"])])
    fig = _figure((3.6 * len(panels) + 2.2, 3.0))
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, (title, curves) in zip(axes, panels):
        _curve_panel(ax, curves, title)
    _legend_outside(axes[-1])
    return _png(fig)


def plot_families(suite: str, families: Mapping[str, Sequence[Mapping[str, Any]]]) -> bytes:
    """Median final RMS per contour family: each agent (bar: median over seeds, whisker: seed min-max)
    beside tuned-robust."""
    labels = list(families)
    fams = [f["family"] for f in next(iter(families.values()))]
    n = len(labels) + 1
    width = 0.8 / n
    fig = _figure((max(4.5, 1.3 * len(fams)) + 2.0, 3.0))
    ax = fig.subplots()
    x = np.arange(len(fams))
    ref = [next(f for f in families[labels[0]] if f["family"] == fam)["ref_median_um"] for fam in fams]
    ax.bar(x - 0.4 + width / 2, [np.nan if v is None else v for v in ref], width, color=_BASE_COLORS["tuned-robust"],
           label="tuned-robust")
    for i, label in enumerate(labels):
        rows = {f["family"]: f for f in families[label]}
        med = np.array([np.nan if rows[f]["median_um"] is None else rows[f]["median_um"] for f in fams], float)
        lo = np.array([np.nan if rows[f]["min_um"] is None else rows[f]["min_um"] for f in fams], float)
        hi = np.array([np.nan if rows[f]["max_um"] is None else rows[f]["max_um"] for f in fams], float)
        pos = x - 0.4 + width * (i + 1.5)
        ax.bar(pos, med, width, color=_MODEL_COLORS[i % len(_MODEL_COLORS)], label=f"{label} (median over seeds)")
        ax.errorbar(pos, med, yerr=[med - lo, hi - med], fmt="none", ecolor="k", lw=0.8, capsize=2)
    log_ticks(ax)
    ax.set_xticks(x, fams)
    ax.set_xlabel("contour family")
    ax.set_ylabel("median final RMS [µm]")
    ax.set_title(f"{suite}: median final RMS per family", fontsize=9)
    ax.grid(True, axis="y", which="both", alpha=0.3)
    _legend_outside(ax)
    return _png(fig)


_X_KEYS = ("timesteps", "num_timesteps", "step", "steps")
_Y_KEYS = ("median_final_rms_um", "final_rms_um_median", "validation_median_final_rms_um", "metric", "value",
           "mean_final_rms_um", "final_rms_um", "median_um")
_METRIC_LABELS = {"median_final_rms_um": "median final RMS [µm]", "final_rms_um_median": "median final RMS [µm]",
                  "validation_median_final_rms_um": "median final RMS [µm]", "mean_final_rms_um": "mean final RMS [µm]",
                  "final_rms_um": "final RMS [µm]", "median_um": "median final RMS [µm]"}
_CURVE_PATHS = ("curves.validation", "validation_curve", "curves.eval", "eval_curve", "training.eval_curve",
                "training.validation_curve")


def training_curve(run) -> tuple[np.ndarray, np.ndarray, str] | None:
    """(steps, metric, metric name) of a run's validation curve from its record, or None.

    Rows are dicts with a step key (``timesteps``, ``step``...) and a metric (``median_final_rms_um``,
    ``metric``...; else the mean of the row's other numbers, e.g. one RMS per contour)."""
    for path in _CURVE_PATHS:
        rows = run.get(path)
        if not isinstance(rows, list) or not rows or not all(isinstance(r, Mapping) for r in rows):
            continue
        xk = next((k for k in _X_KEYS if k in rows[0]), None)
        if xk is None:
            continue
        yk = next((k for k in _Y_KEYS if k in rows[0]), None)
        xs, ys = [], []
        for r in rows:
            if yk is not None:
                y = r.get(yk)
            else:
                vals = [v for k, v in r.items() if k not in _X_KEYS and "wall" not in k and isinstance(v, (int, float))
                        and not isinstance(v, bool)]
                y = float(np.mean(vals)) if vals else None
            if isinstance(r.get(xk), (int, float)) and isinstance(y, (int, float)):
                xs.append(float(r[xk]))
                ys.append(float(y))
        if xs:
            return np.array(xs), np.array(ys), yk or "mean of the row's RMS values [µm]"
    return None


def _steps_axis(ax) -> None:
    """The training-steps axis: at most six ticks, written 50k, 1.5M (the plain numbers ran together)."""
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    def label(v: float, _pos) -> str:
        return f"{v / 1e6:g}M" if abs(v) >= 1e6 else f"{v / 1e3:g}k" if abs(v) >= 1e3 else f"{v:g}"

    ax.xaxis.set_major_locator(MaxNLocator(nbins=6, steps=[1, 2, 2.5, 5, 10]))
    ax.xaxis.set_major_formatter(FuncFormatter(label))
    ax.set_xlabel("training steps (ILC trials)")


def plot_training_runs(agents: Sequence[Any]) -> bytes | None:
    """Validation metric versus training steps, one line per run (colour per agent); None without curves."""
    fig = _figure((6.0, 3.2))
    ax = fig.subplots()
    drawn, names = 0, set()
    styles = ("-", "--", ":", "-.")
    for i, a in enumerate(agents):
        for k, r in enumerate(a.runs):
            c = training_curve(r)
            if c is None:
                continue
            x, y, name = c
            names.add(name)
            ax.plot(x, y, styles[k % len(styles)], lw=1.4, color=_MODEL_COLORS[i % len(_MODEL_COLORS)],
                    label=f"{a.label} seed {r.seed}")
            drawn += 1
    if not drawn:
        return None
    if all(np.all(np.asarray(line.get_ydata()) > 0) for line in ax.get_lines()):
        log_ticks(ax)
    _steps_axis(ax)
    name = names.pop() if len(names) == 1 else "metric"
    ax.set_ylabel("validation " + _METRIC_LABELS.get(name, name))
    ax.set_title("validation during training (deterministic, validation split)", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    _legend_outside(ax)
    return _png(fig)


def report_figures(result: Mapping[str, Any], agents: Sequence[Any]) -> dict[str, Any]:
    """``{key: draw()}`` of the report's figures (written as ``figures/agents_<key>.png``)."""
    out: dict[str, Any] = {}
    for suite, s in result["suites"].items():
        out[f"curves_{suite}"] = lambda suite=suite, s=s: plot_suite_curves(suite, s)
        if s.get("families") and suite != "paper":
            out[f"families_{suite}"] = lambda suite=suite, s=s: plot_families(suite, s["families"])
    if any(training_curve(r) is not None for a in agents for r in a.runs):
        out["training"] = lambda: plot_training_runs(agents)
    return out
