"""Scoring suites (``python -m pdilc_gym.baselines.score --suite paper | generalization | robust``).

* ``paper``: today's default run: the paper's contours (sector, parabola), nominal stage.
* ``generalization``: the *test* split of the procedural contours
  (``pdilc_gym.contours.split_contours("test")``), nominal stage: contours a policy never saw.
* ``robust``: the paper's contours and the test split, on a stage
  with :data:`ROBUST_OPTIONS` (plant perturbation 0.2 drawn at each reset, encoder 0.5 µm, noise
  0.5 µm). Every contour runs on a plant draw of its own: the episode of seed ``s`` on contour
  ``c`` resets with :func:`pdilc_gym.baselines.score.runner.episode_seed` ``(s, c)`` (the same for
  every policy, recorded as ``reset_seed``), so one seed covers as many plant draws as contours.

Each suite's summary (:func:`suite_summary`) gives, per (policy, law) over every contour and
seed of the suite: the mean, median and worst final RMS of the runs that did not diverge, the
divergence and failure counts, and the trials needed for 90 / 99 / 99.9 % reduction from trial 0
(mean over the runs that reached it, and how many did).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pdilc_gym import contours as _contours
from pdilc_gym.baselines.score.config import DEFAULT_CONTOURS, ROBUST_OPTIONS, SUITE_THRESHOLDS_PCT, SUITES
from pdilc_gym.baselines.score.runner import curve_metrics
from pdilc_gym.baselines.score.summary import finished_first

__all__ = ["SUITES", "ROBUST_OPTIONS", "SuiteUnavailableError", "suite_contours", "suite_env_options",
           "test_split_contours", "suite_summary", "final_stats"]



class SuiteUnavailableError(RuntimeError):
    """The suite's contours cannot be had (the test split came back empty)."""


def test_split_contours() -> list[Any]:
    """The fixed test split of the procedural contours (:func:`pdilc_gym.contours.split_contours`)."""
    contours = list(_contours.split_contours("test"))
    if not contours:
        raise SuiteUnavailableError("pdilc_gym.contours.split_contours('test') returned no contours")
    return contours


def suite_contours(suite: str) -> tuple[list[Any], list[str]]:
    """The contours of ``suite`` and notes on what was left out (none today; the report prints them)."""
    if suite == "paper":
        return list(DEFAULT_CONTOURS), []
    if suite == "generalization":
        return test_split_contours(), []
    if suite == "robust":
        return list(DEFAULT_CONTOURS) + test_split_contours(), []
    raise ValueError(f"unknown suite {suite!r}; valid: {', '.join(SUITES)}")


def suite_env_options(suite: str) -> dict[str, Any]:
    """The ``gym.make`` options of ``suite`` (the command line's options are added on top)."""
    if suite not in SUITES:
        raise ValueError(f"unknown suite {suite!r}; valid: {', '.join(SUITES)}")
    return dict(ROBUST_OPTIONS) if suite == "robust" else {}


def final_stats(finals: Sequence[float], n_diverged: int = 0) -> dict[str, float | None]:
    """The one rule of a suite's final-RMS statistics [µm]: the mean of the finished runs' ``finals``; the median,
    90th percentile (linear) and worst over every run, a diverged run (it has no final RMS) ranking above every
    finished one, so a statistic that falls on a diverged run is None (the worst, once any run diverged; the
    tables print "diverged"). Diverging on the hardest contours can no longer lower the median or the worst.

    >>> s = final_stats([1.0, 2.0, 3.0], n_diverged=1)
    >>> s["mean_um"], s["median_um"], s["worst_um"]
    (2.0, 2.5, None)
    >>> final_stats([1.0, 2.0, 3.0])["worst_um"], final_stats([1.0], n_diverged=2)["median_um"]
    (3.0, None)
    """
    n = len(finals) + n_diverged
    if n == 0:
        return {"mean_um": None, "median_um": None, "p90_um": None, "worst_um": None}
    a = np.asarray(finals, dtype=float)

    def ranked(q: float) -> float | None:
        if math.ceil(q / 100 * (n - 1)) >= a.size:  # its rank (or the upper one it interpolates to) is a diverged run's
            return None
        # the finished runs' values fill the lower ranks: numpy's on them padded with any larger value, same numbers
        full = np.concatenate([a, np.full(n_diverged, np.finfo(float).max)]) if n_diverged else a
        return float(np.median(full) if q == 50 else np.percentile(full, q))

    return {"mean_um": float(a.mean()) if a.size else None, "median_um": ranked(50), "p90_um": ranked(90),
            "worst_um": ranked(100)}


def suite_summary(records: Sequence[Mapping[str, Any]],
                  thresholds: Sequence[float] = SUITE_THRESHOLDS_PCT) -> list[dict[str, Any]]:
    """Per (policy, law) over all contours and seeds: mean / median / worst final RMS (:func:`final_stats`: a
    diverged run ranks above every finished one), counts, trials-to.

    >>> recs = [{"policy": "p", "law": "pdilc", "kind": "baseline", "status": "ok", "diverged": False,
    ...          "contour_rms_um": c} for c in ([100.0, 5.0, 0.5], [10.0, 0.009, 0.005])]
    >>> s = suite_summary(recs)[0]
    >>> s["final_rms_um_mean"], s["final_rms_um_median"], s["final_rms_um_worst"], s["n_runs"]
    (0.2525, 0.2525, 0.5, 2)
    >>> s["trials_to_mean"], s["trials_to_reached"]
    ({'90': 1.0, '99': 1.5, '99.9': 1.0}, {'90': 2, '99': 2, '99.9': 1})
    """
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in records:
        groups.setdefault((r["policy"], r["law"]), []).append(r)
    out = []
    for (policy, law), rs in groups.items():
        ok = [r for r in rs if r["status"] == "ok"]
        metrics = [curve_metrics(r["contour_rms_um"], bool(r["diverged"]), thresholds) for r in ok]
        finals = [m["final_rms_um"] for r, m in zip(ok, metrics) if not r["diverged"] and m["final_rms_um"] is not None]
        stats = final_stats(finals, sum(bool(r["diverged"]) for r in ok))
        mean, median, worst = stats["mean_um"], stats["median_um"], stats["worst_um"]
        tt_mean, tt_reached = {}, {}
        for p in thresholds:
            hits = [m["trials_to"][str(p)] for m in metrics if m["trials_to"][str(p)] is not None]
            tt_mean[str(p)] = float(np.mean(hits)) if hits else None
            tt_reached[str(p)] = len(hits)
        out.append({
            "policy": policy, "kind": rs[0]["kind"], "law": law, "n_runs": len(rs), "n_ok": len(ok),
            "n_failed": len(rs) - len(ok), "n_diverged": sum(bool(r["diverged"]) for r in ok),
            "n_contours": len({r.get("contour") for r in rs}),
            "final_rms_um_mean": mean, "final_rms_um_median": median, "final_rms_um_worst": worst,
            "trials_to_mean": tt_mean, "trials_to_reached": tt_reached,
        })
    out.sort(key=lambda s: (s["kind"] == "reference", *finished_first(s)))
    return out
