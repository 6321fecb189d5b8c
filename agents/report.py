"""The text of ``docs/AGENTS.md`` and of the README's results table, from :func:`pdilc_gym.agents.evaluate.analyse`.

The README block is the text between :data:`README_START` and :data:`README_END`;
:func:`write_readme_block` replaces it (atomically) and nothing else, and refuses a file without
both markers.

>>> text = "a\\n<!-- agents-table:start -->\\nold\\n<!-- agents-table:end -->\\nb\\n"
>>> print(replace_readme_block(text, "| new |"), end="")
a
<!-- agents-table:start -->
| new |
<!-- agents-table:end -->
b
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pdilc_gym._io import atomic_write_text
from pdilc_gym.agents.analysis import MIN_EPISODES
from pdilc_gym.agents.trained import Agent
from pdilc_gym.baselines.score.config import SAME_EPISODE_NOTE, SUITE_DESCRIPTIONS, nominal_noise_free
from pdilc_gym.baselines.score.report import fmt_value
from pdilc_gym.divergence import DIVERGENCE_FACTOR

__all__ = ["README_START", "README_END", "render_report", "loss_summary", "readme_table", "replace_readme_block",
           "readme_block_bounds", "write_readme_block", "format_targets", "agent_records", "training_facts"]

README_START = "<!-- agents-table:start -->"
README_END = "<!-- agents-table:end -->"
_SUITE_ORDER = ("generalization", "robust", "paper")


def _f(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, float) and math.isinf(v):
        return "diverged"
    return fmt_value(float(v))


def _ratio(v: float | None) -> str:
    """A ratio: 3 decimals between 0.1 and 10 (1.004 is a loss, not a tie), a whole number from 1,000 (1.79e+03 stood
    beside 848), else 3 significant digits."""
    if v is None:
        return "—"
    if math.isinf(v):
        return "inf"
    if abs(v) >= 1000:
        return f"{v:,.0f}"
    return f"{v:.3f}" if 0.1 <= abs(v) < 10 else f"{v:.3g}"


def _tt(v: float | None) -> str:
    return "—" if v is None else f"{v:.1f}"


def _spread(row: Mapping[str, Any], key: str, fmt=_f) -> str:
    text = fmt(row.get(key))
    lo, hi = (row.get("spread") or {}).get(key, (None, None))
    if row.get("kind") == "agent" and row.get("n_seeds", 1) > 1 and lo is not None:
        text += f" ({fmt(lo)}–{fmt(hi)})"
    return text


# ---------------------------------------------------------------------------- training records
def training_facts(run) -> dict[str, Any]:
    """The training run's table cells from its record (None where the record has no such key)."""
    g = run.get
    steps = g("training.timesteps_done", "timesteps_done", "timings.timesteps", "num_timesteps", "config.timesteps",
              "config.total_timesteps", "training.timesteps_requested")
    wall = g("timings.train_s", "timings.wall_s", "training.wall_s", "wall_s", "timings.total_s")
    sps = g("timings.steps_per_s", "training.steps_per_s", "steps_per_s")
    if sps is None and steps and wall:
        sps = float(steps) / float(wall)
    best = g("best.metric", "best.value", "best.median_final_rms_um", "best_validation.metric",
             "best_validation.value", "best_validation_metric", "best_metric", "validation.best")
    best_step = g("best.timesteps", "best.step", "best_validation.timesteps", "best_validation.step")
    hp = g("hyperparams", "hyperparameters", "config.hyperparams", "config.hyperparameters")  # the full set first
    return {"name": run.name, "algo": run.algo, "seed": run.seed, "steps": steps, "wall_s": wall, "steps_per_s": sps,
            "best_metric": best, "best_step": best_step, "hyperparams": hp if isinstance(hp, Mapping) else None,
            "hyperparams_file": g("hyperparams_file", "config.hyperparams_file", "config.conf_file", "config.yaml"),
            "command": g("command", "config.command"), "commands": g("commands"),
            "env_id": g("env_id", "config.env_id", "config.env"),
            "env_options": g("config.env_kwargs", "config.env_options", "env_kwargs", "env_options"),
            "metric_name": g("best.metric_name", "best_validation.metric_name", "validation.metric", "config.eval_metric"),
            "validation": g("validation")}


def agent_records(agents: Sequence[Agent]) -> list[dict[str, Any]]:
    """The agents and their runs for ``agents_eval.json``."""
    return [{"label": a.label, "algo": a.algo, "setting": a.setting,
             "runs": [{"path": r.path, "name": r.name, "seed": r.seed, "layout": r.layout, "record": r.record_path,
                       "action_set": r.action_set, **{k: v for k, v in training_facts(r).items()
                                                       if k not in ("name", "algo", "seed", "hyperparams")}}
                      for r in a.runs]} for a in agents]


# ---------------------------------------------------------------------------- targets
def _target_value(t: Mapping[str, Any]) -> str:
    if t["key"] == "divergences":
        return "—" if t["value"] is None else f"{t['value']}"
    return _f(t["value"]) + (" µm" if t["value"] is not None and not math.isinf(t["value"]) else "")


def _target_bound(t: Mapping[str, Any]) -> str:
    if t["bound"] is None:
        return "—"
    return "0" if t["key"] == "divergences" else f"≤ {_f(t['bound'])} µm"


def format_targets(result: Mapping[str, Any]) -> str:
    """Plain-text lines: each agent's targets, PASS / MISS / not measured."""
    lines = []
    for t in result["targets"]:
        note = f" ({t['note']})" if t["note"] else ""
        lines.append(f"{t['agent']:<12} {t['suite']:<15} {t['target']:<48} {_target_value(t):>12} "
                     f"{_target_bound(t):>14}  {t['status']}{note}")
    return "\n".join(lines)


def _section_targets(result) -> list[str]:
    L = ["## Targets", "",
         "The issue's targets, computed from the tables below (an agent's value: the median over its training "
         f"seeds). PASS / MISS; *not measured* when the suite was not run, a baseline is missing, fewer than "
         f"{MIN_EPISODES} distinct episodes were scored (on a nominal noise-free stage every evaluation seed is the same "
         "episode of a contour, and an agent's training seeds run the same episodes), or the paper suite ran "
         "without 20 trials of PDILC.", "",
         "| agent | suite | target | value | bound | status | note |", "|---|---|---|---|---|---|---|"]
    for t in result["targets"]:
        status = f"**{t['status']}**" if t["status"] in ("PASS", "MISS") else t["status"]
        L.append(f"| {t['agent']} | {t['suite']} | {t['target']} | {_target_value(t)} | {_target_bound(t)} | "
                 f"{status} | {t['note']} |")
    return L + [""]


# ---------------------------------------------------------------------------- suites
def _suite_table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    L = ["| policy | median final RMS [µm] | p90 [µm] | worst [µm] | divergences / episodes | mean trials to 99 % "
         "| to 99.9 % | median vs tuned-robust | median vs tuned-fixed |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        name = {"agent": f"**{r['policy']}** (median of {r.get('n_seeds', 1)} seed(s))",
                "seed": f"&nbsp;&nbsp;{r['policy']}"}.get(r["kind"], r["policy"])
        tt99 = _spread(r, "tt99", _tt) + (f" [{r['tt99_reached']}/{r['n_runs']}]" if "tt99_reached" in r else "")
        tt999 = _spread(r, "tt999", _tt) + (f" [{r['tt999_reached']}/{r['n_runs']}]" if "tt999_reached" in r else "")
        L.append(f"| {name} | {_spread(r, 'median_um')} | {_spread(r, 'p90_um')} | {_spread(r, 'worst_um')} | "
                 f"{r['n_diverged']} / {r['n_runs']} | {tt99} | {tt999} | {_ratio(r['vs_tuned_robust'])} | "
                 f"{_ratio(r['vs_tuned_fixed'])} |")
    return L + [""]


def _seconds(t: float) -> str:
    """A run time as read: whole seconds, two digits below 10 s.

    >>> _seconds(0.43), _seconds(7.25), _seconds(219.4)
    ('0.43', '7.2', '219')
    """
    return f"{t:.2g}" if t < 10 else f"{t:.0f}"


def _section_suite(suite: str, s: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
    opts = ", ".join(f"`{k}={v}`" for k, v in s["env_options"].items()) or "defaults"
    L = [f"## Suite `{suite}`", "", f"{SUITE_DESCRIPTIONS.get(suite, suite)}: {len(s['contours'])} contours x "
         f"evaluation seed(s) {', '.join(map(str, s['seeds']))}; env options {opts}. The agents' rows: median over "
         "training seeds (min–max in brackets), then each seed. Trials to 99 / 99.9 %: mean over the episodes that "
         f"reached it [how many did]. Scored in {_seconds(s['elapsed_s'])} s.", ""]
    notes = list(s["notes"])
    opts = s["env_options"]
    if opts.get("plant_perturbation"):
        n = len(s["seeds"]) * len(s["contours"])
        notes.append(f"{n} plant draws: every (contour, evaluation seed) resets with its own seed (the scorer's "
                     "`episode_seed`), so each episode runs on a plant and noise of its own, the same for every "
                     "policy (`--robust-seeds` adds draws)")
    elif nominal_noise_free(opts):
        notes.append(SAME_EPISODE_NOTE)
    L += [f"* {n}" for n in notes] + ([""] if notes else [])
    L += _suite_table(s["rows"])
    if f"curves_{suite}" in figures:
        L += [f"![mean contour RMS per trial, {suite}]({figures[f'curves_{suite}']})", "",
              "(Mean over the suite's episodes; a diverged episode counts at its last trial's RMS from there on.)", ""]
    if suite == "paper" and s.get("paper"):
        L += _paper_table(s["paper"])
    L += _losses(suite, s, figures)
    return L


def _paper_table(paper: Mapping[str, Mapping[str, Any]]) -> list[str]:
    L = ["Final RMS per paper contour (mean over the evaluation seeds), per training seed:", "",
         "| agent | contour | median over seeds [µm] | per seed [µm] |", "|---|---|---|---|"]
    for label, per in paper.items():
        for contour, v in per.items():
            L.append(f"| {label} | {contour} | {_f(v['median_um'])} | {', '.join(_f(x) for x in v['seeds'])} |")
    return L + [""]


def _losses(suite: str, s: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
    if not s.get("families"):
        return []
    L = [f"### Where the agents lose to tuned-robust on `{suite}`", ""]
    L += [f"* {line}" for line in loss_summary(s)] + [""]
    if f"families_{suite}" in figures:
        L += [f"![median final RMS per family, {suite}]({figures[f'families_{suite}']})", ""]
    several = any(len(fams) > 1 for fams in s["families"].values())
    if several:
        L += ["| agent | family | contours | agent median [µm] (seed min–max) | tuned-robust median [µm] | ratio | "
              "divergences |", "|---|---|---|---|---|---|---|"]
    for label, fams in s["families"].items():
        for f in fams if several else ():
            ratio = _ratio(f["ratio"]) + (" **(loses)**" if f["ratio"] is not None and f["ratio"] > 1 else "")
            L.append(f"| {label} | {f['family']} | {f['n_contours']} | {_f(f['median_um'])} ({_f(f['min_um'])}–"
                     f"{_f(f['max_um'])}) | {_f(f['ref_median_um'])} | {ratio} | {f['n_diverged']} / {f['n_runs']} |")
    L += [""] if several else []
    for label, loss in s["losses"].items():
        L += [f"{label}: ends above tuned-robust in {loss['n_worse']} of {loss['n_episodes']} episodes "
              "(same contour and evaluation seed, so the same plant draw and noise on `robust`; the agent's value "
              "is the median over its training seeds).", ""]
        if loss["worst_ratio"]:
            L += ["| largest losses: contour | seed | agent [µm] | tuned-robust [µm] | ratio |", "|---|---|---|---|---|"]
            L += [f"| {w['contour']} | {w['seed']} | {_f(w['agent_um'])} | {_f(w['ref_um'])} | {_ratio(w['ratio'])} |"
                  for w in loss["worst_ratio"]]
            L.append("")
        L += ["| highest final RMS: contour | seed | agent [µm] | tuned-robust [µm] | ratio |", "|---|---|---|---|---|"]
        L += [f"| {w['contour']} | {w['seed']} | {_f(w['agent_um'])} | {_f(w['ref_um'])} | {_ratio(w['ratio'])} |"
              for w in loss["worst_final"]]
        L.append("")
    L += _first_trials(s)
    return L


def loss_summary(s: Mapping[str, Any]) -> list[str]:
    """One line per agent: the families, trials and episodes where it ends above tuned-robust."""
    out = []
    ref = (s["curves"].get("tuned-robust") or {}).get("curve") or []
    for label, fams in s["families"].items():
        bad = [f"{f['family']} ({_f(f['median_um'])} vs {_f(f['ref_median_um'])} µm, x{_ratio(f['ratio'])})"
               for f in fams if f["ratio"] is not None and f["ratio"] > 1]
        bad += [f"{f['family']} ({'its median is a diverged run' if f['median_um'] is not None else 'every run failed'})"
                for f in fams if (f["median_um"] is None or math.isinf(f["median_um"])) and f["n_runs"]]
        c = (s["curves"].get(label) or {}).get("curve") or []
        trials = [j for j in range(1, min(len(c), len(ref))) if c[j] is not None and ref[j] is not None and c[j] > ref[j]]
        loss = s["losses"][label]
        out.append(f"{label}: median above tuned-robust's in {len(bad)} of {len(fams)} families"
                   + (f": {'; '.join(bad)}" if bad else "") + "; mean RMS above tuned-robust's in "
                   + (f"trials {', '.join(map(str, trials))}" if trials else "no trial")
                   + f"; final RMS above tuned-robust's in {loss['n_worse']} of {loss['n_episodes']} episodes.")
    return out


def _first_trials(s: Mapping[str, Any], n: int = 6) -> list[str]:
    curves = s["curves"]
    ref = (curves.get("tuned-robust") or {}).get("curve") or []
    agents = [k for k, v in curves.items() if v["kind"] == "agent"]
    if not ref or not agents:
        return []
    L = ["Mean contour RMS over the suite's episodes in the first trials [µm] (agent: median over seeds; a diverged "
         "episode counts at its last trial's RMS from there on):", "",
         "| trial | " + " | ".join(agents) + " | tuned-robust |", "|---|" + "---|" * (len(agents) + 1)]
    for j in range(min(n, len(ref))):
        cells = []
        for a in agents:
            c = curves[a]["curve"]
            v = c[j] if j < len(c) else None
            worse = v is not None and ref[j] is not None and v > ref[j] and j > 0
            cells.append(_f(v) + (" (higher)" if worse else ""))
        L.append(f"| {j} | " + " | ".join(cells) + f" | {_f(ref[j])} |")
    return L + [""]


# ---------------------------------------------------------------------------- training, commands
def _section_training(agents: Sequence[Agent], figures: Mapping[str, str]) -> list[str]:
    L = ["## Training runs", "", "From each run's training record (`config.json`, or `<name>.json` of the older "
         "layout); — where the record has no such entry.", "",
         "| agent | run | algo | seed | steps | wall [s] | steps/s | best validation metric | at step | model "
         "[size] |", "|---|---|---|---|---|---|---|---|---|---|"]
    for a in agents:
        for r in a.runs:
            t = training_facts(r)
            best = "—" if t["best_metric"] is None else (_f(t["best_metric"]) if isinstance(t["best_metric"], (int, float))
                                                          else str(t["best_metric"]))
            L.append(f"| {a.label} | {r.name} | {r.algo} | {_f0(r.seed)} | {_f0(t['steps'])} | {_f0(t['wall_s'])} | "
                     f"{_f0(t['steps_per_s'])} | {best} | {_f0(t['best_step'])} | `{r.path}` ({r.action_set}; "
                     f"{_size(r.path)}) |")
    L.append("")
    L += _training_env_lines(agents)
    # (the records of earlier runs wrote the unit as [um])
    metrics = {str(training_facts(r)["metric_name"]).replace("[um]", "[µm]")
               for a in agents for r in a.runs if training_facts(r)["metric_name"]}
    if metrics:
        L += [f"Best validation metric: {'; '.join(sorted(metrics))} (the validation split, never the test split).", ""]
    if "training" in figures:
        L += [f"![training curves]({figures['training']})", ""]
    return L


def _training_env_lines(agents: Sequence[Agent]) -> list[str]:
    """The env options each agent was trained with (from its records), and a word where the training's
    divergence factor is not the scoring rule's (a stricter cliff in training is a safety margin)."""
    L = []
    factor_paths = ("env_spec_kwargs.divergence_factor", "config.env_kwargs.divergence_factor")
    for a in agents:
        facts = [training_facts(r) for r in a.runs]
        opts = list(dict.fromkeys(json.dumps(f["env_options"] or {}, sort_keys=True) for f in facts))
        env_ids = sorted({str(f["env_id"]) for f in facts if f["env_id"]})
        text = " / ".join(", ".join(f"`{k}={v}`" for k, v in json.loads(o).items()) or "its defaults" for o in opts)
        # the contour the env drew from (not among the options above: it has its own): the record's env keywords
        contours = list(dict.fromkeys(str(c) for c in (r.get("env_spec_kwargs.contour", "config.contour") for r in a.runs)
                                      if c is not None))
        where = f" (contour {' / '.join(f'`{c}`' for c in contours)})" if contours else ""
        L.append(f"* {a.label}: trained on {', '.join(f'`{e}`' for e in env_ids) or 'its env'}{where} with {text}"
                 + (" (differs between seeds)" if len(opts) > 1 else "") + ".")
        factors = {float(f) for f in (r.get(*factor_paths) for r in a.runs) if f is not None}
        for r in a.runs:
            src = r.get("trained_agent")
            if isinstance(src, Mapping) and src.get("path"):
                L.append(f"  {r.name} started from `{src['path']}` (sha256 {str(src.get('sha256', ''))[:12]}, "
                         f"{_f0(src.get('timesteps'))} steps of its own training; its commands come first under "
                         "Commands), then trained on in this setting: the steps above are this run's.")
        if factors - {DIVERGENCE_FACTOR}:
            stricter = max(factors) < DIVERGENCE_FACTOR
            L.append(f"  Its training episodes ended as diverged above {' / '.join(f'{f:g}' for f in sorted(factors))}"
                     f" x trial 0's RMS, a {'stricter' if stricter else 'different'} cliff than the scoring rule's "
                     f"{DIVERGENCE_FACTOR:g} x (`pdilc_gym.divergence`), which every score here applies"
                     + (": a safety margin learnt in training." if stricter else "."))
            if any(r.get("validation.divergence_factor") is None for r in a.runs):  # records before 4e5892e
                L.append("  Its best models were chosen on validation episodes that ended by the same training cliff "
                         "(validation applies the scoring rule since; these records predate it).")
    return L + [""] if L else []


def _size(path: str) -> str:
    """The model file's size, and whether observation statistics (``vecnormalize.pkl``) come with it."""
    try:
        n = os.path.getsize(path)
    except OSError:
        return "size —"
    norm = "; VecNormalize" if (Path(path).parent / "vecnormalize.pkl").is_file() else ""
    return (f"{n / 1e6:.2f} MB" if n >= 1e6 else f"{n / 1e3:.0f} kB") + norm


def _yaml_hyperparams(path: Any, env_id: Any) -> dict[str, Any] | None:
    """The hyper-parameters of ``env_id`` in an rl-zoo YAML file (None if it cannot be read)."""
    try:
        import yaml

        with open(str(path), encoding="utf-8") as fh:
            doc = yaml.safe_load(fh)
    except Exception:  # noqa: BLE001 - optional: pyyaml missing, file moved, bad YAML
        return None
    if isinstance(doc, Mapping) and env_id in doc and isinstance(doc[env_id], Mapping):
        return dict(doc[env_id])
    if isinstance(doc, Mapping) and len(doc) == 1 and isinstance(next(iter(doc.values())), Mapping):
        return dict(next(iter(doc.values())))
    return None


def _f0(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return fmt_value(v)
    return str(v)


def _section_hyperparams(agents: Sequence[Agent]) -> list[str]:
    L = ["## Hyper-parameters", ""]
    for a in agents:
        facts = [training_facts(r) for r in a.runs]
        hps = [f["hyperparams"] or (_yaml_hyperparams(f["hyperparams_file"], f["env_id"]) if f["hyperparams_file"]
                                    else None) for f in facts]
        hps = [hp for hp in hps if hp]
        files = sorted({str(f["hyperparams_file"]) for f in facts if f["hyperparams_file"]})
        recorded = any(f["hyperparams"] for f in facts)  # the record's values: the file's with the run's overrides
        source = (f"the training records: {', '.join(f'`{x}`' for x in files)} with the runs' overrides (e.g. "
                  "--timesteps)" if recorded else ", ".join(f"`{x}`" for x in files))
        L.append(f"### {a.label}" + (f" (from {source})" if files else ""))
        L.append("")
        if not hps:
            L += ["No hyper-parameters in the training records.", ""]
            continue
        keys = list(dict.fromkeys(k for hp in hps for k in hp))
        L += ["| key | value |", "|---|---|"]
        for k in keys:
            vals = list(dict.fromkeys(json.dumps(hp.get(k), sort_keys=True, default=str) for hp in hps))
            L.append(f"| `{k}` | " + " / ".join(f"`{v}`" for v in vals)
                     + (" (differs between seeds)" if len(vals) > 1 else "") + " |")
        L.append("")
    return L


def _section_commands(result: Mapping[str, Any], agents: Sequence[Agent]) -> list[str]:
    cmds = []
    for a in agents:
        for r in a.runs:
            f = training_facts(r)
            cmds += list(f["commands"]) if isinstance(f["commands"], list) and f["commands"] else [f["command"]]
    cmds = list(dict.fromkeys(c if isinstance(c, str) else ("—" if c is None else shlex_join(c)) for c in cmds))
    L = ["## Commands", "", "Training (each run's commands from its record, in order: a resumed run lists the first "
         "command, then each `--resume`; one command may train several seeds):",
         "", "```"]
    L += cmds
    L += ["```", "", "This report (scores every suite, writes the tables, figures and the README's table):", "", "```",
          result["command"], "```", ""]
    return L


def shlex_join(parts: Sequence[Any]) -> str:
    """A command given as a list, as one shell line."""
    import shlex

    return shlex.join(str(p) for p in parts)


def render_report(result: Mapping[str, Any], agents: Sequence[Agent], figures: Mapping[str, str]) -> str:
    """The text of ``docs/AGENTS.md``."""
    L = ["# Agents: learned ILC tuning on unseen contours and perturbed plants", "",
         f"<!-- Generated file: do not edit by hand. Regenerate with: {result['command']} -->", "",
         "Generated by `pdilc_gym.agents.evaluate`; regenerate with", "", "```", result["command"], "```", ""]
    L += _section_rules(result)
    L += _section_targets(result)
    for suite in [s for s in _SUITE_ORDER if s in result["suites"]]:
        L += _section_suite(suite, result["suites"][suite], figures)
    L += _section_training(agents, figures)
    L += _section_hyperparams(agents)
    L += _section_commands(result, agents)
    return "\n".join(L)


def _section_rules(result) -> list[str]:
    t = result["trials"]
    return ["## How it is scored", "",
            "* The project's scorer (`pdilc_gym.baselines.score`, `--suite generalization | robust | paper`), the same "
            f"for agents and baselines: `PDILCStage-v0`, law `{result['law']}`, {t} learning trials after trial 0 "
            "(PID only), each listed seed passed to `reset`, **deterministic** actions.",
            "* Every number is from `info[\"contour_rms_um\"]` (RMS of the exact contour error over a trial, µm), never "
            "from the reward. *Final RMS*: trial " + str(t) + "; a diverged run (the env's divergence rule, "
            "`pdilc_gym.divergence`) has none: it is counted under divergences and ranks above every finished run in "
            "the median, p90 and worst (*diverged* where one falls on it); means are the finished runs'.",
            "* The procedural contours are the fixed **test** split (`pdilc_gym.contours.split_contours(\"test\")`), "
            "never used in training or validation. The benchmark's design looked at it once (`PDILCBench-v2`'s "
            "`observe_axis_scale` and `focus_axis_ratio` answer the v1 agents' divergences on two test contours, and "
            "the committed agents were adopted after their suite results: docs/DECISIONS.md D11), so the committed "
            "agents' test numbers are not untouched held-out estimates.",
            "* A model is scored in the env made with the action set of its action shape (`gains+filter` for 8 PDILC "
            "actions: gains, Q cutoff and lead), its observation shape checked first; the baselines `tuned-robust` and "
            "`tuned-extended` act in the same space, `tuned-fixed` in the gains only.",
            "* An agent is the training seeds of one (algorithm, setting); its value of each metric is the median over "
            "the seeds, with the min–max over seeds in brackets. Training seeds are not independent draws of the "
            "training data: member i of a run of seed s starts at reset seed s + i (SB3's `make_vec_env` convention, "
            "`pdilc_gym.agents.train`), so with n members the runs of seeds s and s + d share n − d of their members' "
            "episode streams (7 of 8 for seeds 0 and 1): the spread over seeds shows the initialisation and the "
            "updates more than other training data.", ""]


# ---------------------------------------------------------------------------- README
def readme_table(result: Mapping[str, Any], report: str = "docs/AGENTS.md") -> str:
    """The README's results table: suite | agent median (seed spread) | tuned-robust | tuned-fixed | divergences;
    ``report``: the report's path relative to the README (the link under the table)."""
    L = ["| suite | agent: median final RMS [µm] (seed min–max) | tuned-robust [µm] | tuned-fixed [µm] | "
         "agent divergences / episodes |", "|---|---|---|---|---|"]
    for suite in [s for s in _SUITE_ORDER if s in result["suites"]]:
        rows = result["suites"][suite]["rows"]
        base = {r["policy"]: r for r in rows if r["kind"] == "baseline"}
        for r in (x for x in rows if x["kind"] == "agent"):
            L.append(f"| {suite} | {r['policy']}: {_spread(r, 'median_um')} | "
                     f"{_f((base.get('tuned-robust') or {}).get('median_um'))} | "
                     f"{_f((base.get('tuned-fixed') or {}).get('median_um'))} | {r['n_diverged']} / {r['n_runs']} |")
    quick = [f"{name} {n.removeprefix('quick run: ').split(' (')[0]}" for name, suite in result["suites"].items()
             for n in suite.get("notes", ()) if n.startswith("quick run")]
    L += ["", f"From [{report}]({report}) (law {result['law']}, {result['trials']} trials, test split); "
          f"regenerated by `{result['command']}`."]
    if quick:  # its numbers went into the README unmarked (a new-user trial)
        L += ["", f"**Quick run, not the whole suites** (`--contours-limit`): {'; '.join(quick)}."]
    return "\n".join(L)


def readme_block_bounds(text: str | None, path: str = "README.md") -> tuple[int, int]:
    """The start and end offsets of the block's content; ``ValueError`` if the file or a marker is missing."""
    if text is None:
        raise ValueError(f"--readme file not found: {path!r}")
    i, j = text.find(README_START), text.find(README_END)
    if i < 0 or j < 0 or j < i or text.count(README_START) != 1 or text.count(README_END) != 1:
        raise ValueError(f"{path} needs exactly one {README_START} ... {README_END} block for the agents table")
    return i + len(README_START), j


def replace_readme_block(text: str, block: str) -> str:
    """``text`` with the content between the markers replaced by ``block`` (markers kept, rest untouched)."""
    i, j = readme_block_bounds(text)
    return text[:i] + "\n" + block.strip("\n") + "\n" + text[j:]


def write_readme_block(path: Path, block: str) -> None:
    """Rewrite the block of ``path`` atomically (refused, file untouched, if the markers are missing)."""
    text = Path(path).read_text(encoding="utf-8") if Path(path).is_file() else None
    readme_block_bounds(text, str(path))
    atomic_write_text(path, replace_readme_block(text, block))

