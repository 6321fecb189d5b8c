"""Evaluate trained agents with the project's scorer, next to the baselines; write ``docs/AGENTS.md``.

``python -m pdilc_gym.agents.evaluate MODEL.zip [MODEL.zip ...] [--contours ...] [--seeds ...] --out DIR
[--report docs/AGENTS.md] [--perturbed]`` is a thin wrapper over :func:`pdilc_gym.baselines.score.score`
(the same scorer as the baselines: each run resets with the listed seed and every number comes
from ``info["contour_rms_um"]``, never from the reward; the learned gains per trial from
``info["gains"]``). It scores every model on every contour of ``--contours`` and the matching
``paper-<law>``, ``tuned-fixed``, ``schedule`` and ``pid-only`` baselines (``--baselines``) on
the same seeds and writes to ``DIR``:

* the scorer's own outputs (``scores.json``, ``scores.csv``, ``SCORES.md``, ``figures/``);
* ``agents_eval.json``: the compact summary (:func:`compact_summary`): mean ± sample std over the
  seeds of the contour RMS at the last trial and of the reduction, per-seed curves, the learned
  gain schedule, and the comparison of each model with the paper's gains and ``tuned-fixed``.

Defaults come from each model's training JSON (``MODEL.json`` beside ``MODEL.zip``, written by
:mod:`pdilc_gym.agents.train`): the contours it was trained for, its law, ``max_trials`` and environment
options. ``--perturbed`` adds a second scoring on a perturbed stage the agents were not trained on
(:data:`PERTURBED_ENV`: +-10 % plant spread drawn per seed, 0.5 µm encoder, 0.5 µm noise), where
the seeds differ. ``--report PATH`` renders the report (``docs/AGENTS.md``) with small figures in
``<PATH dir>/figures/agents_*.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from pdilc_gym._argparse import ArgumentParser
from pdilc_gym._io import OutputLocationError, check_output_dir
from pdilc_gym.agents.figures import plot_rms, plot_schedule, plot_training
from pdilc_gym.agents.jsonfmt import dumps
from pdilc_gym.baselines.model_loading import check_model_env
from pdilc_gym.baselines.score import parse_key_value, parse_seeds
from pdilc_gym.envs.config import EnvConfig, default_config

__all__ = [
    "PERTURBED_ENV",
    "default_baselines",
    "load_training_json",
    "score_models",
    "compact_summary",
    "format_table",
    "render_report",
    "main",
]

#: Environment options of ``--perturbed`` (on top of the models' own): the paper's 0.5 µm encoder,
#: 0.5 µm measurement noise and a +-10 % plant spread drawn at each (seeded) reset.
PERTURBED_ENV: dict[str, Any] = {"plant_perturbation": 0.1, "encoder_resolution_um": 0.5, "noise_std_um": 0.5}
#: Baselines besides ``paper-<law>`` (``max-gains`` is :class:`MaxGainsPolicy`, registered here).
OTHER_BASELINES = ("tuned-fixed", "schedule", "max-gains", "pid-only")
DEFAULT_SEEDS = (0, 1, 2)
_REPO_ROOT = Path(__file__).resolve().parents[1]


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


def _model_name(path: str, meta: Mapping[str, Any] | None) -> str:
    return (meta or {}).get("name") or Path(path).stem


# ---------------------------------------------------------------------------- scoring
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
            lines.append(f"{contour} / {law}: contour RMS at trial {t} [um] over seeds {summary['seeds']}")
            for r in rows:
                extra = f"  diverged {r['n_diverged']}/{r['n_seeds']}" if r["n_diverged"] else ""
                extra += f"  failed {r['n_failed']}/{r['n_seeds']}" if r["n_failed"] else ""
                lines.append(f"  {r['policy']:<28} {_pm(r['final_rms_um_mean'], r['final_rms_um_std']):>20}   "
                             f"reduction {_pm(r['reduction_pct_mean'], r['reduction_pct_std'], 2)} %{extra}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- report
def _fmt_hp(v: Any) -> str:
    return f"`{json.dumps(v)}`"


def render_report(summary: Mapping[str, Any], metas: Mapping[str, Mapping[str, Any]], command: str,
                  figures: Mapping[str, str], perturbed: Mapping[str, Any] | None = None,
                  eval_wall_s: float | None = None) -> str:
    """The text of ``docs/AGENTS.md``."""
    L = _section_intro(command)
    L += _section_scoring(summary, metas)
    L += _section_training(summary, metas, figures, perturbed, eval_wall_s)
    L += _section_hyperparams(summary, metas)
    L += _section_env_options(summary.get("env_options") or {})
    L += _result_tables(summary, "Results (nominal stage, as trained)", figures.get("rms"))
    if perturbed is not None:
        opts = ", ".join(f"`{k}={v}`" for k, v in PERTURBED_ENV.items())
        L += _result_tables(perturbed, f"Results on a perturbed stage (not trained on: {opts})",
                            figures.get("rms_perturbed"),
                            note="Each seed draws its own plant (±10 % spread) and noise; the agents were trained on "
                                 "the nominal stage, so this is a robustness check, not a tuned result.")
    L += _section_schedules(summary, figures)
    L += _section_reproduce(metas, command)
    return "\n".join(L)


def _section_intro(command: str) -> list[str]:
    return [
        "# Agents: learned ILC gain schedules",
        "",
        "<!-- Generated; do not edit by hand. Regenerate with the commands under \"Reproduce\". -->",
        "",
        "Reinforcement-learning agents (Stable-Baselines3) that choose the learning gains of every ILC trial of "
        "`PDILCStage-v0`, i.e. learn a gain *schedule* over the trials, compared with the paper's fixed gains "
        "(Table 1), the best fixed gains of the optuna search (`tuned-fixed`), the hand-written `schedule` and "
        "the PID alone (`pid-only`).",
        "",
        "Generated by `python -m pdilc_gym.agents.train ...` (one run per model, commands below) and",
        "",
        "```",
        command,
        "```",
        "",
    ]


def _one_training_seed_each(metas: Mapping[str, Mapping[str, Any]]) -> bool:
    """True if every (algo, law, contour) was trained with a single seed."""
    n_train: dict[tuple, set] = {}
    for m in metas.values():
        c = m.get("config", {})
        n_train.setdefault((c.get("algo"), c.get("law"), c.get("contour")), set()).add(c.get("seed"))
    return all(len(v) == 1 for v in n_train.values())


def _section_scoring(summary: Mapping[str, Any], metas: Mapping[str, Mapping[str, Any]]) -> list[str]:
    t = summary["trials"]
    seeds = ", ".join(str(s) for s in summary["seeds"])
    L = [
        "## How it is scored",
        "",
        f"* The project's scorer (`pdilc_gym.baselines.score`), the same for agents and baselines: `PDILCStage-v0`, {t} "
        f"learning trials after trial 0 (PID only), seeds {seeds}, each passed to `reset`; deterministic actions; "
        "every number from `info[\"contour_rms_um\"]` (RMS of the exact contour error over a trial), never from "
        "the reward; the learned gains from `info[\"gains\"]`.",
        f"* *RMS at trial {t}*: mean ± sample standard deviation over the seeds. *reduction*: from trial 0. "
        "*vs paper* / *vs tuned-fixed*: change of the mean RMS at the last trial (negative is better).",
    ]
    opts = summary.get("env_options") or {}
    if not (opts.get("plant_perturbation") or opts.get("noise_std_um")):
        L.append("* The default stage is nominal and noise-free, so every seed runs the same episode and the standard "
                 "deviations over seeds are 0 there. The perturbed table below (if present) draws a plant and noise "
                 "per seed, so its spread is real.")
    if _one_training_seed_each(metas):
        L.append("* Each model is **one training seed**: the variance over training seeds is not measured here "
                 "(another seed may learn a better or worse schedule).")
    L += [f"* `max-gains` (every gain at the top of its action range in every trial) is the divergence check of "
          "the evaluated Q-filter: it shows whether the highest gains the agent can pick diverge within "
          f"{t} trials.", ""]
    return L


def _section_training(summary: Mapping[str, Any], metas: Mapping[str, Mapping[str, Any]],
                      figures: Mapping[str, str], perturbed: Mapping[str, Any] | None,
                      eval_wall_s: float | None) -> list[str]:
    t = summary["trials"]
    seeds = ", ".join(str(s) for s in summary["seeds"])
    L = ["## Training runs", "",
         "| model | algo | law | trained on | steps done | training wall [s] | steps/s | final eval wall [s] "
         "| stopped by budget |",
         "|---|---|---|---|---|---|---|---|---|"]
    for name, m in metas.items():
        cfg, tr = m.get("config", {}), m.get("training", {})
        ev = m.get("eval") or {}
        L.append(f"| {name} | {cfg.get('algo', '?')} | {cfg.get('law', '?')} | {cfg.get('contour', '?')} | "
                 f"{tr.get('timesteps_done', '?')} | {tr.get('wall_s', '?')} | {tr.get('steps_per_s', '?')} | "
                 f"{ev.get('wall_s', '—')} | {'yes' if tr.get('stopped_by_budget') else 'no'} |")
    L += ["", "Training commands (each writes `<out>/<name>.zip` and `<out>/<name>.json`):", "", "```"]
    L += [m.get("command", "?") for m in metas.values()]
    L += ["```", ""]
    if eval_wall_s is not None:
        L += [f"This evaluation (all models and baselines{', both tables' if perturbed else ''}) took "
              f"{eval_wall_s:.1f} s of wall-clock time.", ""]
    if "training" in figures:
        L += [f"![training curves]({figures['training']})", "",
              f"Deterministic evaluation during training (seed {seeds.split(',')[0]}): contour RMS at trial {t}; "
              "dashed: the paper's gains and `tuned-fixed`.", ""]
    return L


_VEC_TEXT = {"batched": "`pdilc_gym.agents.vec_env.BatchedPDILCVecEnv`: the envs stepped in one batched physics call",
             "dummy": "`make_vec_env`, `DummyVecEnv`, each env in a `Monitor`",
             "subproc": "`make_vec_env`, `SubprocVecEnv`, each env in a `Monitor`"}


def _vec_settings(metas: Mapping[str, Mapping[str, Any]]) -> tuple[list[int], list[str]]:
    """The sorted distinct ``n_envs`` and ``vec_env`` values of the training runs."""
    n_envs = {m.get("config", {}).get("n_envs") for m in metas.values()}
    vec = sorted({str(m.get("config", {}).get("vec_env", "dummy")) for m in metas.values()})
    return sorted(x for x in n_envs if x is not None), vec


def _section_hyperparams(summary: Mapping[str, Any], metas: Mapping[str, Mapping[str, Any]]) -> list[str]:
    hps = {name: m.get("hyperparams") for name, m in metas.items() if m.get("hyperparams")}
    if not hps:
        return []
    t = summary["trials"]
    keys = list(dict.fromkeys(k for hp in hps.values() for k in hp))
    L = ["## Hyper-parameters", "", "| | " + " | ".join(hps) + " |", "|---|" + "---|" * len(hps)]
    for k in keys:
        L.append(f"| `{k}` | " + " | ".join(_fmt_hp(hp[k]) if k in hp else "—" for hp in hps.values()) + " |")
    n_envs, vec = _vec_settings(metas)
    L += ["", f"`n_envs` = {', '.join(str(n) for n in n_envs)} "
          f"(`--vec-env {'/'.join(vec)}`: {'; '.join(_VEC_TEXT.get(v, v) for v in vec)}), `MlpPolicy`, "
          "`torch.set_num_threads(1)`, "
          "CPU. `gamma = 1` for PPO: the per-trial reward `log(RMS_{j-1}/RMS_j)` telescopes, so the undiscounted "
          f"return is `log(RMS_0/RMS_{t})`, exactly the objective at the last trial. The end of the run is "
          "passed to SB3 as a termination (the observation's `trial_fraction` encodes the horizon), so no value "
          "is bootstrapped after the last trial. No `VecNormalize`: the observations are scale-free, and the "
          "`.zip` alone is the policy the scorer loads.", ""]
    return L


def _section_env_options(opts: Mapping[str, Any]) -> list[str]:
    if not opts:
        return []
    d = default_config()
    return ["Environment options of this evaluation (the models' training configuration where it differs from "
            "the current defaults): "
            + ", ".join(f"`{k}={v!r}` (current default `{d.get(k)!r}`)" for k, v in opts.items())
            + ". Models trained under another default must be retrained (same commands) to be scored on it.", ""]


def _first_seed_schedule(r: Mapping[str, Any]) -> tuple[list, list]:
    """The gains per trial and the contour RMS curve of a model's first seed."""
    seed = sorted(r["gains_per_trial"], key=int)[0]
    curve = next((p["contour_rms_um"] for p in r["per_seed"] if str(p["seed"]) == seed), [])
    return r["gains_per_trial"][seed], curve


def _section_schedules(summary: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
    L = ["## Learned gain schedules", "",
         f"Gains applied in each trial (from `info[\"gains\"]`, seed {summary['seeds'][0]} of the nominal "
         "evaluation; units of `pdilc_gym.laws`: V/mm, V/(mm s), V s/mm; the action range is kp in [0, 3.2], "
         "ki in [0, 1.6], kd in [0, 0.05]). The paper's gains for comparison: kp = 0.2 (sector) / 0.3 (parabola), "
         "ki = 0.1, kd = 0 on both axes.", ""]
    if "schedule" in figures:
        L += [f"![learned gain schedules]({figures['schedule']})", ""]
    for r in summary["results"]:
        if r["kind"] != "model" or not r.get("gains_per_trial"):
            continue
        g, curve = _first_seed_schedule(r)
        L += [f"### {r['policy']} on {r['contour']} ({r['law']})", "",
              "| trial | " + " | ".join(r["gain_names"]) + " | contour RMS [µm] |",
              "|---|" + "---|" * (len(r["gain_names"]) + 1)]
        for j, row in enumerate(g, start=1):
            rms = curve[j] if j < len(curve) and curve[j] is not None else None
            L.append(f"| {j} | " + " | ".join("—" if v is None else f"{v:.3f}" for v in row)
                     + f" | {'—' if rms is None else f'{rms:.1f}'} |")
        L.append("")
    return L


def _section_reproduce(metas: Mapping[str, Mapping[str, Any]], command: str) -> list[str]:
    return ["## Reproduce", "",
            "```",
            *[m.get("command", "?") for m in metas.values()],
            command,
            "```", "",
            "Models and their JSON go to `results/agents/` (not committed). `python -m pdilc_gym.baselines.score "
            "--policies results/agents/<name>.zip ...` scores a model with the baselines' own command. Training is "
            "seeded but PyTorch on another machine or thread count may not reproduce the exact same weights; the "
            "evaluation of a given `.zip` is deterministic.", ""]


def _result_tables(summary, title, figure, note=None) -> list[str]:
    t = summary["trials"]
    L = [f"## {title}", ""]
    if note:
        L += [note, ""]
    if figure:
        L += [f"![contour RMS versus trial]({figure})", ""]
    comp = {(c["model"], c["contour"], c["law"]): c for c in summary["comparison"]}
    for contour in summary["contours"]:
        for law in summary["laws"]:
            rows = [r for r in summary["results"] if r["contour"] == contour and r["law"] == law]
            if not rows:
                continue
            rows.sort(key=lambda r: (r["final_rms_um_mean"] is None, r["final_rms_um_mean"] or 0.0))
            L += [f"### {contour}, {law}", "",
                  f"| policy | RMS at trial {t} [µm] | reduction [%] | vs paper | vs tuned-fixed | diverged |",
                  "|---|---|---|---|---|---|"]
            for r in rows:
                c = comp.get((r["policy"], contour, law))
                vs_p = "—" if not c or c["vs_paper_pct"] is None else f"{c['vs_paper_pct']:+.1f} %"
                vs_t = "—" if not c or c["vs_tuned_fixed_pct"] is None else f"{c['vs_tuned_fixed_pct']:+.1f} %"
                name = f"**{r['policy']}** (agent)" if r["kind"] == "model" else r["policy"]
                final = _pm(r["final_rms_um_mean"], r["final_rms_um_std"]) if r["final_rms_um_mean"] is not None else (
                    "failed" if r["n_failed"] == r["n_seeds"] else "diverged")
                L.append(f"| {name} | {final} | {_pm(r['reduction_pct_mean'], r['reduction_pct_std'], 2)} | {vs_p} | "
                         f"{vs_t} | {r['n_diverged']}/{r['n_seeds']} |")
            L.append("")
            for r in rows:
                c = comp.get((r["policy"], contour, law))
                if not c:
                    continue
                verdict = []
                if c["beats_paper"] is not None:
                    verdict.append(("beats" if c["beats_paper"] else "does **not** beat") + " the paper's gains")
                if c["beats_tuned_fixed"] is not None:
                    verdict.append(("beats" if c["beats_tuned_fixed"] else "does **not** beat") + " `tuned-fixed`")
                if verdict:
                    L.append(f"* {r['policy']}: {' and '.join(verdict)} at trial {t} on {contour}.")
            L.append("")
    return L


# ---------------------------------------------------------------------------- command line
def _seeds(tokens: Iterable[str]) -> list[int]:
    return parse_seeds(tokens)


def _parser() -> argparse.ArgumentParser:
    from pdilc_gym.laws import LAWS

    p = ArgumentParser(prog="python -m pdilc_gym.agents.evaluate", description=__doc__.split("\n\n")[0])
    p.add_argument("models", nargs="+", metavar="MODEL.zip", help="trained SB3 models (pdilc_gym.agents.train outputs)")
    p.add_argument("--contours", nargs="+", default=None,
                   help="contours to score on (default: those the models were trained for, from MODEL.json)")
    p.add_argument("--laws", nargs="+", choices=LAWS, default=None, help="default: the models' laws (MODEL.json)")
    p.add_argument("--seeds", nargs="+", default=[str(s) for s in DEFAULT_SEEDS], metavar="SEED",
                   help="seeds passed to every reset (integers, 'a,b' or 'a-b'); default 0 1 2")
    p.add_argument("--trials", type=int, default=None, help="learning trials (default: the models' max_trials)")
    p.add_argument("--baselines", nargs="*", default=None,
                   help="baselines to score alongside (default: paper-<law>, tuned-fixed, schedule, pid-only)")
    p.add_argument("--env-kwarg", type=parse_key_value, action="append", default=[], metavar="KEY=VALUE",
                   help="gym.make keyword argument on top of the models' own")
    p.add_argument("--perturbed", action="store_true",
                   help=f"also score on a perturbed stage ({', '.join(f'{k}={v}' for k, v in PERTURBED_ENV.items())})")
    p.add_argument("--reference", action="store_true", help="add the scorer's norm-optimal reference line (slow)")
    p.add_argument("--out", default="results/agents/eval", help="output directory (default results/agents/eval)")
    p.add_argument("--report", default=None, metavar="AGENTS.md",
                   help="also write this report (figures in <its dir>/figures/agents_*.png)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--trust-model", action="store_true", help="load the models with SB3's full load (RUNS CODE FROM "
                   "THE FILES; default: nothing unpickled, see pdilc_gym.baselines.model_loading)")
    return p


def _resolve(args, parser) -> tuple[list[str], dict[str, dict], list[str], list[str], int, dict[str, Any]]:
    from pdilc_gym.baselines.policies import model_laws
    from pdilc_gym.baselines.score import resolve_contour

    models, metas = _resolve_models(args.models)
    contours = args.contours
    if contours is None:
        contours = list(dict.fromkeys(c for m in metas.values()
                                      for c in (m.get("eval_contours") or ["sector", "parabola"])))
    for c in contours:
        resolve_contour(c)  # raises ValueError listing the valid names
    laws = args.laws
    if laws is None:
        laws = list(dict.fromkeys(m.get("config", {}).get("law") or model_laws(p)[0] for p, m in metas.items()))
    trials = _resolve_trials(args.trials, metas)
    env_options = _resolve_env_options(dict(args.env_kwarg), metas)
    return models, metas, contours, laws, trials, env_options


def _resolve_models(names: Sequence[str]) -> tuple[list[str], dict[str, dict]]:
    """The model arguments (``[algo:]path.zip``), checked, and their training JSON (``{}`` if none)."""
    models, metas = [], {}
    for m in names:
        algo, sep, rest = m.partition(":")
        path = rest if sep and not os.path.isfile(m) and algo in ("ppo", "sac", "td3", "a2c") else m
        if not path.endswith(".zip"):
            raise ValueError(f"{m!r} is not a model .zip (pdilc_gym.agents.train writes <out>/<name>.zip)")
        if not os.path.isfile(path):
            raise ValueError(f"model file not found: {path!r}")
        meta = load_training_json(path) or {}
        models.append(m)
        metas[m] = meta
    return models, metas


def _resolve_trials(trials: int | None, metas: Mapping[str, Mapping[str, Any]]) -> int:
    """``--trials``, or the models' common ``max_trials``."""
    trials_all = {int(m.get("config", {}).get("max_trials", 20)) for m in metas.values()}
    if trials is None:
        if len(trials_all) > 1:
            raise ValueError(f"the models were trained with different max_trials {sorted(trials_all)}; give --trials")
        trials = trials_all.pop()
    if trials < 1:
        raise ValueError(f"--trials must be a positive integer, got {trials}")
    return trials


def _resolve_env_options(given: Mapping[str, Any], metas: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The env options: the models' full training configuration, pinned where it differs from today's
    defaults (a default that changed since the training must not silently change the evaluation env),
    under the ``--env-kwarg`` ones; checked by :class:`EnvConfig`."""
    defaults = default_config()
    env_all = set()
    for m in metas.values():
        opts = dict(m.get("config", {}).get("env_kwargs") or {})
        for k, v in (m.get("env_spec_kwargs") or {}).items():
            if k not in ("contour", "law", "max_trials") and k in defaults and defaults[k] != v:
                opts.setdefault(k, v)
        env_all.add(json.dumps(opts, sort_keys=True))
    if len(env_all) > 1:
        raise ValueError(f"the models were trained with different env options ({' vs '.join(sorted(env_all))}); "
                         "score them separately")
    trained = json.loads(env_all.pop())
    for k, v in trained.items():
        if k not in given and defaults.get(k) != v:
            print(f"note: evaluating with {k}={v!r}, the models' training value (current default {defaults.get(k)!r})",
                  file=sys.stderr)
    env_options = {**trained, **given}
    for bad in ("contour", "law", "max_trials"):
        if bad in env_options:
            raise ValueError(f"set {bad} with --contours/--laws/--trials, not --env-kwarg")
    EnvConfig.from_kwargs(**env_options)
    return env_options


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit code (0 ok, 1 a run failed, 2 bad arguments)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        seeds = _seeds(args.seeds)
        if not seeds:
            raise ValueError("no seeds given")
        models, metas, contours, laws, trials, env_options = _resolve(args, parser)
        for m in models:  # a model whose spaces fit none of the laws' envs: refused before any run
            check_model_env(m, laws, env_options, trust=args.trust_model)
        baselines = default_baselines(laws) if args.baselines is None else list(args.baselines)
        from pdilc_gym.baselines.policies import POLICIES

        _register_max_gains()
        unknown = [b for b in baselines if b not in POLICIES]
        if unknown:
            raise ValueError(f"unknown baseline(s) {unknown}; valid: {', '.join(POLICIES)}")
        check_output_dir(Path(args.out))  # before any run: a file, a path under a file, an unwritable place
        if args.report:
            check_output_dir(Path(args.report).parent)
    except (ValueError, TypeError, argparse.ArgumentTypeError, OutputLocationError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from pdilc_gym.baselines.score import write_outputs
    from pdilc_gym.baselines.tune import atomic_write_text

    command = "python -m pdilc_gym.agents.evaluate " + shlex.join(argv)
    names = {m: _model_name(m, metas[m]) for m in models}
    t0 = time.perf_counter()
    doc = score_models(models, contours, laws, seeds, trials, env_options, baselines, progress=not args.no_progress,
                       reference=args.reference, trust_model=args.trust_model)
    doc["command"] = command
    out = Path(args.out)
    write_outputs(doc, out, data=True)
    summary = compact_summary(doc, names)
    summary["command"] = command
    perturbed = None
    if args.perturbed:
        pdoc = score_models(models, contours, laws, seeds, trials, {**env_options, **PERTURBED_ENV}, baselines,
                            progress=not args.no_progress, trust_model=args.trust_model)
        pdoc["command"] = command + "  # --perturbed part"
        write_outputs(pdoc, out / "perturbed", data=True)
        perturbed = compact_summary(pdoc, names)
    wall = time.perf_counter() - t0
    atomic_write_text(out / "agents_eval.json", dumps({"nominal": summary, "perturbed": perturbed,
                                                       "models": {names[m]: m for m in models}, "wall_s": round(wall, 2)}))
    print(format_table(summary), file=sys.stderr)
    if perturbed is not None:
        print("perturbed stage (" + ", ".join(f"{k}={v}" for k, v in PERTURBED_ENV.items()) + "):", file=sys.stderr)
        print(format_table(perturbed), file=sys.stderr)
    if args.report:
        report = Path(args.report)
        figdir = report.parent / "figures"
        figures: dict[str, str] = {}
        from pdilc_gym.baselines.score import atomic_write_bytes

        named_metas = {names[m]: metas[m] for m in models}
        model_names = list(named_metas)
        for key, make in (("training", lambda: plot_training(named_metas, summary)),
                          ("rms", lambda: plot_rms(summary, model_names)),
                          ("schedule", lambda: plot_schedule(summary, model_names)),
                          ("rms_perturbed", (lambda: plot_rms(perturbed, model_names)) if perturbed else None)):
            if make is None:
                continue
            try:
                atomic_write_bytes(figdir / f"agents_{key}.png", make())
                figures[key] = f"figures/agents_{key}.png"
            except Exception as exc:  # noqa: BLE001 - a figure must not lose the report
                print(f"warning: figure {key} failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        atomic_write_text(report, render_report(summary, named_metas, command, figures, perturbed, eval_wall_s=wall))
        print(f"wrote {report} and {', '.join(str(figdir / Path(f).name) for f in figures.values())}", file=sys.stderr)
    print(f"evaluated {len(models)} model(s) in {wall:.1f} s; wrote {out}/", file=sys.stderr)
    records = list(doc["records"]) + (list(pdoc["records"]) if args.perturbed else [])
    n_fail = sum(r["status"] == "failed" for r in records)
    if n_fail:
        print(f"error: {n_fail} of {len(records)} runs failed (listed under Failures in {out / 'SCORES.md'})",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
