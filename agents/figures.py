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

__all__ = ["plot_rms", "plot_training", "plot_schedule"]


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
        ax.set_xlabel("training steps (ILC trials)")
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
