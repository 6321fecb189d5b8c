"""The scorer's aggregation over seeds: per (contour, policy, law) counts, means and the mean curve."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pdilc_gym.baselines.score.config import THRESHOLDS_PCT

__all__ = ["summarise", "mean_curve_um", "finished_first"]


def _mean_std(values: Sequence[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    a = np.asarray(values, dtype=float)
    return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0


def mean_curve_um(records: Sequence[Mapping[str, Any]]) -> list[float | None]:
    """The mean contour RMS per trial over the finished runs (status ``ok``); a run the env ended as diverged counts
    at its last trial's RMS from there on (the one rule of the reports' mean curves: a mean over the survivors alone
    fell as if the diverged had converged).

    >>> mean_curve_um([dict(status="ok", diverged=False, contour_rms_um=[100.0, 10.0, 1.0]),
    ...                dict(status="ok", diverged=True, contour_rms_um=[100.0, 2000.0])])
    [100.0, 1005.0, 1000.5]
    """
    ok = [r for r in records if r["status"] == "ok"]
    length = max((len(r["contour_rms_um"]) for r in ok), default=0)
    out = []
    for j in range(length):
        vals = [c[min(j, len(c) - 1)] for r in ok for c in [r["contour_rms_um"]]
                if (r["diverged"] or j < len(c)) and c[min(j, len(c) - 1)] is not None]
        out.append(float(np.mean(vals)) if vals else None)
    return out


def finished_first(s: Mapping[str, Any]) -> tuple:
    """The reports' ranking of a summary row (:func:`summarise`, ``suite_summary``): by the share of its runs that did
    not finish (diverged or failed; every run finished first), then by mean final RMS (the survivors' mean of a
    policy that diverged more often never ranks it above one that diverged less).

    >>> rows = [dict(n_seeds=6, n_diverged=5, n_failed=0, final_rms_um_mean=80.0),
    ...         dict(n_seeds=6, n_diverged=4, n_failed=0, final_rms_um_mean=146.0),
    ...         dict(n_seeds=6, n_diverged=0, n_failed=0, final_rms_um_mean=300.0)]
    >>> [r["n_diverged"] for r in sorted(rows, key=finished_first)]
    [0, 4, 5]
    """
    runs = s["n_runs"] if "n_runs" in s else s["n_seeds"]
    lost = (s["n_diverged"] + s["n_failed"]) / max(runs, 1)
    return lost, s["final_rms_um_mean"] is None, s["final_rms_um_mean"] or 0.0


def summarise(records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per (contour, policy, law): counts, mean and sample std over seeds, the mean curve (:func:`mean_curve_um`)."""
    groups: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for r in records:
        groups.setdefault((r["contour"], r["policy"], r["law"]), []).append(r)
    out = []
    for (contour, policy, law), rs in groups.items():
        rs = sorted(rs, key=lambda r: r["seed"])  # sums in seed order: the numbers do not depend on --seeds' order
        ok = [r for r in rs if r["status"] == "ok"]
        conv = [r for r in ok if not r["diverged"] and r["final_rms_um"] is not None]
        fm, fs = _mean_std([r["final_rms_um"] for r in conv])
        rm, rsd = _mean_std([r["reduction_pct"] for r in conv])
        tt_mean, tt_reached = {}, {}
        for p in THRESHOLDS_PCT:
            hits = [r["trials_to"][str(p)] for r in ok if r["trials_to"] and r["trials_to"][str(p)] is not None]
            tt_mean[str(p)] = float(np.mean(hits)) if hits else None
            tt_reached[str(p)] = len(hits)
        out.append({
            "policy": policy, "kind": rs[0]["kind"], "contour": contour, "law": law, "n_seeds": len(rs),
            "n_ok": len(ok), "n_failed": len(rs) - len(ok), "n_diverged": sum(bool(r["diverged"]) for r in ok),
            "final_rms_um_mean": fm, "final_rms_um_std": fs, "reduction_pct_mean": rm, "reduction_pct_std": rsd,
            "trials_to_mean": tt_mean, "trials_to_reached": tt_reached, "mean_curve_um": mean_curve_um(ok),
        })
    return out
