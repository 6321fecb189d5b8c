"""The training-time evaluation of :mod:`pdilc_gym.agents.train`: score a model with the project's scorer
on a few contours next to the baselines (:func:`score_models`) and its compact summary
(:func:`compact_summary`, :func:`format_table`). Re-exported by :mod:`pdilc_gym.agents.evaluate`.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["PERTURBED_ENV", "OTHER_BASELINES", "default_baselines", "load_training_json", "score_models",
           "compact_summary", "format_table"]

#: Environment options of the former ``--perturbed`` table: the paper's 0.5 µm encoder, 0.5 µm
#: measurement noise and a +-10 % plant spread drawn at each (seeded) reset.
PERTURBED_ENV: dict[str, Any] = {"plant_perturbation": 0.1, "encoder_resolution_um": 0.5, "noise_std_um": 0.5}
#: Baselines besides ``paper-<law>`` (``max-gains`` is :class:`MaxGainsPolicy`, registered here).
OTHER_BASELINES = ("tuned-fixed", "schedule", "max-gains", "pid-only")


def _register_max_gains() -> None:
    """Register :class:`MaxGainsPolicy` with the scorer's policy registry (idempotent)."""
    from pdilc_gym.baselines.policies import POLICIES, FixedGainPolicy, register_policy

    if "max-gains" in POLICIES:
        return

    class MaxGainsPolicy(FixedGainPolicy):
        """Every gain at the top of its action range in every trial: a divergence check of the
        Q-filter (a check that the highest gains an agent can pick stay bounded, not a proof that
        every schedule does)."""

        name = "max-gains"
        description = "every gain at the top of its action range (kp 3.2, ki 1.6, kd 0.05; kp_c 4, kd_c 2)"

        def fixed_gains(self):
            from pdilc_gym.envs.features import GAIN_RANGES
            from pdilc_gym.laws import gain_names

            return {n: float(GAIN_RANGES[n]) for n in gain_names(self.settings.law)}

    register_policy(MaxGainsPolicy)


def default_baselines(laws: Iterable[str]) -> list[str]:
    """``paper-<law>`` for each law, then :data:`OTHER_BASELINES`."""
    return [f"paper-{law}" for law in dict.fromkeys(laws)] + list(OTHER_BASELINES)


def load_training_json(model: str) -> dict[str, Any] | None:
    """The training JSON beside a model ``.zip`` (``X.zip`` -> ``X.json``), or None."""
    p = Path(model)
    j = p.with_suffix(".json")
    if j.is_file():
        with open(j) as fh:
            return json.load(fh)
    return None


def score_models(models: Sequence[str], contours: Sequence[str], laws: Sequence[str], seeds: Sequence[int],
                 trials: int = 20, env_options: Mapping[str, Any] | None = None,
                 baselines: Sequence[str] | None = None, progress: bool = True,
                 reference: bool = False, trust_model: bool = False) -> dict[str, Any]:
    """The scorer's document (:func:`pdilc_gym.baselines.score.score`) for ``models`` + ``baselines``."""
    import torch

    from pdilc_gym.baselines import score as S

    torch.set_num_threads(1)
    _register_max_gains()
    policies = list(models) + [b for b in (baselines if baselines is not None else default_baselines(laws))
                               if b not in models]
    return S.score(policies, list(contours), list(laws), [int(s) for s in seeds], int(trials), dict(env_options or {}),
                   workers=1, reference=reference, progress=progress, trust_model=trust_model,
                   command="pdilc_gym.agents.evaluate.score_models(...)")


def compact_summary(doc: Mapping[str, Any], names: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The agents' view of a scorer document: per (contour, law, policy) mean ± std and per-seed
    curves; the models' learned gains per trial; each model against ``paper-<law>`` and ``tuned-fixed``.

    ``names`` maps model paths to short names (default: the file stem).
    """
    names = dict(names or {})
    cfg = doc["config"]

    def label(policy: str) -> str:
        if policy in names:
            return names[policy]
        return Path(policy).stem if policy.endswith(".zip") else policy

    results = []
    for s in doc["summary"]:
        recs = sorted((r for r in doc["records"] if r["contour"] == s["contour"] and r["policy"] == s["policy"]
                       and r["law"] == s["law"]), key=lambda r: r["seed"])
        row = {
            "contour": s["contour"], "law": s["law"], "policy": label(s["policy"]), "kind": s["kind"],
            "path": s["policy"] if s["kind"] == "model" else None,
            "n_seeds": s["n_seeds"], "n_failed": s["n_failed"], "n_diverged": s["n_diverged"],
            "final_rms_um_mean": s["final_rms_um_mean"], "final_rms_um_std": s["final_rms_um_std"],
            "reduction_pct_mean": s["reduction_pct_mean"], "reduction_pct_std": s["reduction_pct_std"],
            "trials_to_mean": s["trials_to_mean"], "mean_curve_um": s["mean_curve_um"],
            "per_seed": [{"seed": r["seed"], "status": r["status"], "error": r["error"], "diverged": r["diverged"],
                          "final_rms_um": r["final_rms_um"], "reduction_pct": r["reduction_pct"],
                          "contour_rms_um": r["contour_rms_um"]} for r in recs],
        }
        if s["kind"] == "model" and recs:
            row["gain_names"] = recs[0]["gain_names"]
            row["gains_per_trial"] = {str(r["seed"]): r["gains_per_trial"] for r in recs}
        results.append(row)
    comparison = []
    for row in results:
        if row["kind"] != "model":
            continue
        ref = {r["policy"]: r for r in results if r["contour"] == row["contour"] and r["law"] == row["law"]}
        paper, tuned = ref.get(f"paper-{row['law']}"), ref.get("tuned-fixed")
        comparison.append({
            "model": row["policy"], "contour": row["contour"], "law": row["law"],
            "final_rms_um_mean": row["final_rms_um_mean"],
            "paper_final_rms_um_mean": paper and paper["final_rms_um_mean"],
            "tuned_final_rms_um_mean": tuned and tuned["final_rms_um_mean"],
            "beats_paper": _better(row, paper),
            "beats_tuned_fixed": _better(row, tuned),
            "vs_paper_pct": _rel(row, paper),
            "vs_tuned_fixed_pct": _rel(row, tuned),
        })
    return {
        "seeds": cfg["seeds"], "trials": cfg["trials"], "contours": cfg["contours"], "laws": cfg["laws"],
        "env_options": cfg["env_options"], "scorer_elapsed_s": doc["elapsed_s"],
        "not_applicable": doc["not_applicable"], "results": results, "comparison": comparison,
    }


def _better(row, other) -> bool | None:
    """Every seed of ``row`` ended (converged) below the mean of ``other``; None if either is missing."""
    if other is None or row["final_rms_um_mean"] is None:
        return None if other is None else False
    if other["final_rms_um_mean"] is None:
        return True
    return row["n_diverged"] == 0 and row["final_rms_um_mean"] < other["final_rms_um_mean"]


def _rel(row, other) -> float | None:
    """Change of the mean final RMS relative to ``other`` [%] (negative: lower, i.e. better)."""
    if other is None or row["final_rms_um_mean"] is None or not other["final_rms_um_mean"]:
        return None
    return 100.0 * (row["final_rms_um_mean"] / other["final_rms_um_mean"] - 1.0)


def _pm(mean, std, digits=1) -> str:
    if mean is None:
        return "—"
    mean = 0.0 if abs(mean) < 0.5 * 10.0 ** -digits else mean  # no "-0.00"
    return f"{mean:.{digits}f} ± {(std or 0.0):.{digits}f}"


def format_table(summary: Mapping[str, Any]) -> str:
    """Plain-text table of :func:`compact_summary` (one block per contour and law)."""
    lines = []
    t = summary["trials"]
    for contour in summary["contours"]:
        for law in summary["laws"]:
            rows = [r for r in summary["results"] if r["contour"] == contour and r["law"] == law]
            if not rows:
                continue
            rows.sort(key=lambda r: (r["final_rms_um_mean"] is None, r["final_rms_um_mean"] or 0.0))
            lines.append(f"{contour} / {law}: contour RMS at trial {t} [µm] over seeds {summary['seeds']}")
            for r in rows:
                extra = f"  diverged {r['n_diverged']}/{r['n_seeds']}" if r["n_diverged"] else ""
                extra += f"  failed {r['n_failed']}/{r['n_seeds']}" if r["n_failed"] else ""
                lines.append(f"  {r['policy']:<28} {_pm(r['final_rms_um_mean'], r['final_rms_um_std']):>20}   "
                             f"reduction {_pm(r['reduction_pct_mean'], r['reduction_pct_std'], 2)} %{extra}")
    return "\n".join(lines)


