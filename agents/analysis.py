"""The numbers of ``docs/AGENTS.md``, computed from the scorer's documents (one per suite): per-policy
suite statistics, the agents' spread over training seeds, the issue's targets (PASS / MISS), the
per-family breakdown, the mean RMS per trial and the worst episodes.

Every number comes from the scorer's records (``contour_rms_um`` of ``info``) and its suite summary
(:func:`pdilc_gym.baselines.score.suite_summary`); nothing is re-measured here. An agent's value of a
metric is the **median over its training seeds** of that seed's value, with the min-max over seeds.

>>> runs = [dict(status="ok", diverged=False, final_rms_um=v) for v in (3.0, 1.0, 2.0, 10.0)]
>>> round(final_stats(runs)["p90_um"], 9)  # 3 + 0.7 * (10 - 3)
7.9
>>> final_stats(runs + [dict(status="ok", diverged=True, final_rms_um=None)])["worst_um"] is None  # it diverged
True
>>> family("test/arcs/007"), family("sector")
('arcs', 'paper')
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pdilc_gym.agents.trained import Agent
from pdilc_gym.baselines.score.config import nominal_noise_free
from pdilc_gym.baselines.score.summary import mean_curve_um

__all__ = ["TARGETS", "family", "final_stats", "policy_row", "suite_rows", "evaluate_targets", "paper_finals",
           "family_breakdown", "mean_curves", "worst_episodes", "contour_losses", "seed_spread", "distinct_episodes"]

#: The issue's targets: (suite, key, text); ``key`` picks the rule in :func:`evaluate_targets`.
TARGETS = (
    ("generalization", "vs_tuned_robust", "median final RMS ≤ 0.5 × tuned-robust's"),
    ("generalization", "vs_tuned_fixed", "median final RMS ≤ 0.1 × tuned-fixed's"),
    ("generalization", "divergences", "0 divergences over ≥ 100 test episodes"),
    ("robust", "vs_tuned_robust", "median final RMS ≤ 0.5 × tuned-robust's"),
    ("robust", "vs_tuned_fixed", "median final RMS ≤ 0.1 × tuned-fixed's"),
    ("robust", "divergences", "0 divergences over ≥ 100 test episodes"),
    ("paper", "paper_sector", "≤ 2 µm on the sector after 20 trials (PDILC)"),
    ("paper", "paper_parabola", "≤ 2 µm on the parabola after 20 trials (PDILC)"),
)
_FACTORS = {"vs_tuned_robust": ("tuned-robust", 0.5), "vs_tuned_fixed": ("tuned-fixed", 0.1)}
PAPER_BOUND_UM = 2.0
MIN_EPISODES = 100
#: Metrics of a row that get a seed spread.
_METRICS = ("median_um", "p90_um", "worst_um", "mean_um", "tt99", "tt999")


def family(contour: str) -> str:
    """The family of a contour name: ``<split>/<family>/<index>`` gives the family, a named contour ``paper``."""
    parts = str(contour).split("/")
    return parts[1] if len(parts) == 3 else "paper"


def final_stats(recs) -> dict[str, float | None]:
    """Median, 90th percentile (linear), worst and mean of the runs' final RMS [µm]: the scorer's rule
    (:func:`pdilc_gym.baselines.score.suites.final_stats`: a diverged run ranks above every finished one)."""
    from pdilc_gym.baselines.score.suites import final_stats as rule

    return rule(_finals(recs), sum(bool(r["diverged"]) for r in recs if r["status"] == "ok"))


def _ok(records, policy: str, law: str) -> list[Mapping[str, Any]]:
    return [r for r in records if r["policy"] == policy and r["law"] == law]


def _finals(recs) -> list[float]:
    return [r["final_rms_um"] for r in recs if r["status"] == "ok" and not r["diverged"] and r["final_rms_um"] is not None]


def policy_row(doc: Mapping[str, Any], policy: str, law: str) -> dict[str, Any] | None:
    """One policy's suite statistics: the scorer's suite summary (median, worst, mean, trials to 99 /
    99.9 %, counts) and the 90th percentile of the same final RMS values; None if it has no runs."""
    s = next((x for x in doc.get("suite_summary") or [] if x["policy"] == policy and x["law"] == law), None)
    if s is None:
        return None
    stats = final_stats(_ok(doc["records"], policy, law))
    ranked = functools.partial(_on_diverged_run, diverged=bool(s["n_diverged"]))
    return {
        "policy": policy, "n_runs": s["n_runs"], "n_ok": s["n_ok"], "n_failed": s["n_failed"],
        "n_diverged": s["n_diverged"], "median_um": ranked(s["final_rms_um_median"]), "p90_um": ranked(stats["p90_um"]),
        "worst_um": ranked(s["final_rms_um_worst"]), "mean_um": s["final_rms_um_mean"],
        "tt99": s["trials_to_mean"].get("99"), "tt999": s["trials_to_mean"].get("99.9"),
        "tt99_reached": s["trials_to_reached"].get("99"), "tt999_reached": s["trials_to_reached"].get("99.9"),
    }


def seed_spread(values: Sequence[float | None]) -> tuple[float | None, float | None, float | None]:
    """(median, min, max) of the non-None values.

    >>> seed_spread([3.0, None, 1.0, 2.0])
    (2.0, 1.0, 3.0)
    """
    v = [float(x) for x in values if x is not None]
    if not v:
        return None, None, None
    return float(np.median(v)), min(v), max(v)


def _ratio(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or b <= 0 or math.isinf(a) or math.isinf(b):  # (inf: a median on a diverged run)
        return None
    return a / b


def suite_rows(doc: Mapping[str, Any], agents: Sequence[Agent], baselines: Sequence[str], law: str) -> list[dict[str, Any]]:
    """The rows of a suite's table: per agent the median over seeds (``spread``: min-max), then its
    seeds, then the baselines; each with its ratio to tuned-robust's and tuned-fixed's median."""
    base = {b: policy_row(doc, b, law) for b in baselines}
    refs = {k: (base.get(name) or {}).get("median_um") for k, (name, _) in _FACTORS.items()}
    rows = []
    for a in agents:
        seeds = [(r, policy_row(doc, r.path, law)) for r in a.runs]
        seeds = [(r, row) for r, row in seeds if row is not None]
        if not seeds:
            continue
        agg: dict[str, Any] = {"policy": a.label, "kind": "agent", "agent": a.label, "seed": None, "path": None,
                               "n_seeds": len(seeds), "spread": {}}
        for k in ("n_runs", "n_ok", "n_failed", "n_diverged", "tt99_reached", "tt999_reached"):
            agg[k] = sum(row[k] for _, row in seeds)
        agg["n_episodes"] = distinct_episodes(doc, [r.path for r, _ in seeds], law)
        for k in _METRICS:
            med, lo, hi = seed_spread([row[k] for _, row in seeds])
            agg[k] = med
            agg["spread"][k] = [lo, hi]
        rows.append(agg)
        for r, row in seeds:
            rows.append({**row, "policy": f"{a.label} seed {r.seed}" if r.seed is not None else r.name, "kind": "seed",
                         "agent": a.label, "seed": r.seed, "path": r.path, "name": r.name})
    for b in baselines:
        if base[b] is not None:
            rows.append({**base[b], "kind": "baseline", "agent": None, "seed": None, "path": None})
    for row in rows:
        for k in _FACTORS:
            row[k] = _ratio(row["median_um"], refs[k])
    return rows


def distinct_episodes(doc: Mapping[str, Any], policies: Sequence[str], law: str) -> int:
    """How many different episodes ``policies`` ran: (contour, evaluation seed) pairs, or contours alone where
    the stage is nominal and noise-free (every seed is then the same episode of a contour). Training seeds of
    one agent run the same episodes, so they are counted once.

    >>> recs = [{"policy": p, "law": "pdilc", "contour": c, "seed": s} for p in "ab" for c in "xy" for s in (0, 1)]
    >>> distinct_episodes({"records": recs, "config": {"env_options": {}}}, ["a", "b"], "pdilc")
    2
    >>> distinct_episodes({"records": recs, "config": {"env_options": {"noise_std_um": 0.5}}}, ["a", "b"], "pdilc")
    4
    """
    same = nominal_noise_free(doc.get("config", {}).get("env_options", {}))
    return len({(r["contour"], None if same else r["seed"]) for r in doc["records"]
                if r["policy"] in policies and r["law"] == law})


def paper_finals(doc: Mapping[str, Any], agents: Sequence[Agent], law: str) -> dict[str, dict[str, Any]]:
    """Per agent and paper contour: each seed's final RMS (mean over the evaluation seeds; inf if any
    diverged), the median over seeds and the min-max."""
    out: dict[str, dict[str, Any]] = {}
    for a in agents:
        per: dict[str, Any] = {}
        for contour in doc["config"]["contours"]:
            vals = []
            for r in a.runs:
                s = next((x for x in doc["summary"] if x["policy"] == r.path and x["contour"] == contour
                          and x["law"] == law), None)
                if s is None:
                    continue
                bad = s["n_diverged"] or s["n_failed"] or s["final_rms_um_mean"] is None
                vals.append(math.inf if bad else s["final_rms_um_mean"])
            if vals:
                per[contour] = {"seeds": vals, "median_um": float(np.median(vals)), "min_um": min(vals),
                                "max_um": max(vals)}
        out[a.label] = per
    return out


def _status(ok: bool | None) -> str:
    return "not measured" if ok is None else ("PASS" if ok else "MISS")


def evaluate_targets(rows: Mapping[str, Sequence[Mapping[str, Any]]], paper: Mapping[str, Mapping[str, Any]] | None,
                     agents: Sequence[str], trials: int, law: str) -> list[dict[str, Any]]:
    """Each agent against :data:`TARGETS`: PASS, MISS or ``not measured`` (suite not run, baseline
    missing, fewer than 100 distinct episodes, not 20 trials or not PDILC), with the value and the bound.

    ``rows``: :func:`suite_rows` per suite; ``paper``: :func:`paper_finals` of the paper suite.
    """
    out = []
    for label in agents:
        for suite, key, text in TARGETS:
            res = {"agent": label, "suite": suite, "target": text, "key": key, "value": None, "bound": None,
                   "status": "not measured", "note": ""}
            if suite == "paper":
                contour = key.split("_", 1)[1]
                v = ((paper or {}).get(label) or {}).get(contour)
                if v is None:
                    res["note"] = "paper suite not run" if paper is None else f"{contour} not scored"
                elif trials != 20 or law != "pdilc":
                    res["value"], res["note"] = v["median_um"], f"scored with {trials} trials, law {law}"
                else:
                    res.update(value=v["median_um"], bound=PAPER_BOUND_UM,
                               status=_status(v["median_um"] <= PAPER_BOUND_UM))
                out.append(res)
                continue
            srows = rows.get(suite)
            agent = next((r for r in srows or () if r["kind"] == "agent" and r["agent"] == label), None)
            if agent is None:
                res["note"] = "suite not run"
            elif key == "divergences":
                n, d = agent["n_episodes"], agent["n_diverged"]
                res.update(value=d, bound=0)
                if d > 0:
                    res["status"] = "MISS"
                elif n < MIN_EPISODES:
                    res["note"] = f"only {n} distinct episodes"
                else:
                    res["status"] = "PASS"
                res["note"] = (res["note"] or f"{n} distinct episodes") + f" ({agent['n_runs']} runs over the training seeds)"
            else:
                name, factor = _FACTORS[key]
                ref = next((r for r in srows if r["kind"] == "baseline" and r["policy"] == name), None)
                if ref is None or ref["median_um"] is None:
                    res["note"] = f"{name} not scored"
                elif math.isinf(ref["median_um"]):
                    res["note"] = f"{name}'s median is a diverged run (no bound)"
                else:
                    bound = factor * ref["median_um"]
                    res.update(value=agent["median_um"], bound=bound,
                               status=_status(agent["median_um"] is not None and agent["median_um"] <= bound))
                    if agent["median_um"] is None:
                        res["note"] = "every run diverged or failed"
                    elif math.isinf(agent["median_um"]):
                        res["note"] = "its median is a diverged run"
                    elif agent["n_episodes"] < MIN_EPISODES:  # a median of a few episodes decides nothing
                        res["status"], res["note"] = "not measured", f"only {agent['n_episodes']} distinct episodes"
            out.append(res)
    return out


# ---------------------------------------------------------------------------- where the agent loses
def _final(r: Mapping[str, Any]) -> float:
    if r["status"] != "ok" or r["diverged"] or r["final_rms_um"] is None:
        return math.inf
    return float(r["final_rms_um"])


def _episodes(doc, policy: str, law: str) -> dict[tuple[str, int], float]:
    return {(r["contour"], r["seed"]): _final(r) for r in _ok(doc["records"], policy, law)}


def _agent_episodes(doc, agent: Agent, law: str) -> dict[tuple[str, int], float]:
    """Per (contour, evaluation seed): the median over training seeds of the final RMS (inf: diverged)."""
    per = [_episodes(doc, r.path, law) for r in agent.runs]
    keys = sorted(set().union(*per)) if per else []
    return {k: float(np.median([p[k] for p in per if k in p])) for k in keys}


def _on_diverged_run(value: float | None, diverged: bool) -> float | None:
    """A statistic of :func:`final_stats` as the tables read it: +inf where it fell on a diverged run (None there;
    the report prints "diverged", JSON None), None where there was no run."""
    return math.inf if value is None and diverged else value


def _ranked_median(recs) -> float | None:
    """The runs' median final RMS (:func:`_on_diverged_run`)."""
    return _on_diverged_run(final_stats(recs)["median_um"], any(r["diverged"] for r in recs if r["status"] == "ok"))


def family_breakdown(doc: Mapping[str, Any], agent: Agent, law: str, ref: str = "tuned-robust") -> list[dict[str, Any]]:
    """Per contour family: the agent's median final RMS (median over seeds of the seed's family median)
    and min-max over seeds, ``ref``'s median, their ratio, divergences and contour counts."""
    fams: dict[str, None] = {}
    for c in doc["config"]["contours"]:
        fams.setdefault(family(c), None)
    out = []
    ref_recs = _ok(doc["records"], ref, law)
    for f in fams:
        seed_meds, div, n = [], 0, 0
        for r in agent.runs:
            recs = [x for x in _ok(doc["records"], r.path, law) if family(x["contour"]) == f]
            n += len(recs)
            div += sum(bool(x["diverged"]) for x in recs)
            seed_meds.append(_ranked_median(recs))
        med, lo, hi = seed_spread(seed_meds)
        ref_med = _ranked_median([x for x in ref_recs if family(x["contour"]) == f])
        n_contours = len({c for c in doc["config"]["contours"] if family(c) == f})
        out.append({"family": f, "n_contours": n_contours, "n_runs": n, "n_diverged": div, "median_um": med,
                    "min_um": lo, "max_um": hi, "ref_median_um": ref_med, "ratio": _ratio(med, ref_med)})
    return out


def contour_losses(doc: Mapping[str, Any], agent: Agent, law: str, ref: str = "tuned-robust",
                   n: int = 5) -> dict[str, Any]:
    """Episodes (contour, evaluation seed: on ``robust`` the pair draws the plant and the noise, the same
    for every policy) where the agent ends above ``ref``: their count and the ``n`` worst by ratio."""
    mine, theirs = _agent_episodes(doc, agent, law), _episodes(doc, ref, law)
    both = [(k, mine[k], theirs[k]) for k in mine if k in theirs]
    worse = [(k, a, b) for k, a, b in both if a > b]

    def ratio(a, b):
        return math.inf if not math.isfinite(a) or b <= 0 else a / b

    worse.sort(key=lambda t: -ratio(t[1], t[2]))
    worst = sorted(both, key=lambda t: -t[1])[:n]
    return {
        "n_episodes": len(both), "n_worse": len(worse),
        "worst_ratio": [{"contour": k[0], "seed": k[1], "agent_um": a, "ref_um": b, "ratio": ratio(a, b)}
                        for k, a, b in worse[:n]],
        "worst_final": [{"contour": k[0], "seed": k[1], "agent_um": a, "ref_um": b, "ratio": ratio(a, b)}
                        for k, a, b in worst],
    }


def worst_episodes(doc: Mapping[str, Any], agent: Agent, law: str, ref: str = "tuned-robust", n: int = 5):
    """The ``n`` episodes with the agent's highest final RMS (see :func:`contour_losses`)."""
    return contour_losses(doc, agent, law, ref, n)["worst_final"]


def mean_curves(doc: Mapping[str, Any], agents: Sequence[Agent], baselines: Sequence[str], law: str,
                contour: str | None = None) -> dict[str, dict[str, Any]]:
    """Mean contour RMS per trial over the suite's episodes (or one ``contour``'s): per baseline, and
    per agent the median over seeds with the min-max band."""
    def recs(policy):
        return [r for r in _ok(doc["records"], policy, law) if contour is None or r["contour"] == contour]

    out: dict[str, dict[str, Any]] = {}
    for a in agents:
        curves = [mean_curve_um(recs(r.path)) for r in a.runs]
        length = max((len(c) for c in curves), default=0)
        med, lo, hi = [], [], []
        for j in range(length):
            m, mn, mx = seed_spread([c[j] if j < len(c) else None for c in curves])
            med.append(m)
            lo.append(mn)
            hi.append(mx)
        out[a.label] = {"kind": "agent", "curve": med, "min": lo, "max": hi}
    for b in baselines:
        c = mean_curve_um(recs(b))
        if c:
            out[b] = {"kind": "baseline", "curve": c}
    return out
