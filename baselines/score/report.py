"""The scorer's text outputs, rendered from the computed numbers: ``scores.json``, ``scores.csv``, ``SCORES.md``."""

from __future__ import annotations

import csv
import io
import json
import os
import re
from collections.abc import Mapping, Sequence
from typing import Any

from pdilc_gym.baselines.model_loading import MODEL_ALGOS
from pdilc_gym.baselines.policies import POLICIES, is_model_path
from pdilc_gym.baselines.score.config import (
    MAX_DETAILED_CONTOURS,
    REFERENCE_LABEL,
    REFERENCE_NAME,
    SAME_EPISODE_NOTE,
    SUITE_CONTOURS_TEXT,
    SUITE_DESCRIPTIONS,
    SUITE_THRESHOLDS_PCT,
    THRESHOLDS_PCT,
    nominal_noise_free,
    suite_changes,
)
from pdilc_gym.baselines.score.summary import finished_first

__all__ = ["dumps_scores", "to_csv", "render_markdown", "best_policies", "policy_label", "policy_labels", "slug",
           "fmt_value", "render_suite", "render_summary"]


def dumps_scores(doc: Mapping[str, Any]) -> str:
    """``scores.json`` text: strict JSON (``allow_nan=False``), one record per few lines."""
    clean = {k: v for k, v in doc.items() if not k.startswith("_")}
    text = json.dumps(clean, indent=1, allow_nan=False)
    # keep numeric lists on one line (curves), the rest indented
    return re.sub(r"\[\s*((?:-?[0-9.eE+]+|null)(?:,\s*(?:-?[0-9.eE+]+|null))*)\s*\]",
                  lambda m: "[" + ", ".join(x.strip() for x in m.group(1).split(",")) + "]", text) + "\n"


def to_csv(doc: Mapping[str, Any]) -> str:
    """One row per record; the contour RMS curve in ``rms_trial_0 .. rms_trial_<trials>`` [µm]."""
    trials = int(doc["config"]["trials"])
    cols = ["policy", "kind", "contour", "law", "seed", "status", "final_rms_um", "reduction_pct"]
    cols += [f"trials_to_{p}" for p in THRESHOLDS_PCT]
    cols += ["diverged", "trials_run", "wall_s", "error"] + [f"rms_trial_{j}" for j in range(trials + 1)]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in doc["records"]:
        tt = r["trials_to"] or {}
        row = [r["policy"], r["kind"], r["contour"], r["law"], r["seed"], r["status"], r["final_rms_um"],
               r["reduction_pct"]] + [tt.get(str(p)) for p in THRESHOLDS_PCT]
        row += [r["diverged"], r["trials_run"], r["wall_s"], r["error"]]
        curve = list(r["contour_rms_um"]) + [None] * (trials + 1 - len(r["contour_rms_um"]))
        row += curve[: trials + 1]
        w.writerow(["" if v is None else v for v in row])
    return buf.getvalue()


def slug(name: str) -> str:
    """A file-name-safe form of a contour name."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "contour"


def fmt_value(v: float | None) -> str:
    """A number for the tables: 1 decimal from 100, 2 from 1, else 3 significant digits; — for None."""
    if v is None:
        return "—"
    a = abs(v)
    if a >= 100:
        return f"{v:.1f}"
    if a >= 1:
        return f"{v:.2f}"
    return f"{v:.3g}"


def _fmt_pm(mean: float, std: float | None, n: int = 2) -> str:
    """``mean ± std`` with the std at the mean's number of decimals; the mean alone for ``n`` < 2 values
    (a sample standard deviation needs two)."""
    text = fmt_value(mean)
    if n < 2:
        return text
    decimals = len(text.split(".")[1]) if "." in text else 0
    if "e" in text:
        return f"{text} ± {std:.2g}"
    return f"{text} ± {(std or 0.0):.{decimals}f}"


def _is_model(name: str) -> bool:
    return name not in POLICIES and name != REFERENCE_NAME and is_model_path(name)


def _model_file(name: str) -> str:
    algo, _, rest = name.partition(":")
    return rest if rest and algo.lower() in MODEL_ALGOS and not os.path.isfile(name) else name


def policy_labels(policies: Sequence[str]) -> dict[str, str]:
    """Unique short labels of policy names: baselines as they are, model files by their path relative to
    the models' common folder (the file name alone when that is unique).

    >>> policy_labels(["tuned-fixed", "logs/ppo/Env_1/Env.zip", "logs/ppo/Env_2/Env.zip"])
    {'tuned-fixed': 'tuned-fixed', 'logs/ppo/Env_1/Env.zip': 'Env_1/Env.zip', 'logs/ppo/Env_2/Env.zip': 'Env_2/Env.zip'}
    >>> policy_labels(["a/ppo.zip", "b/sac.zip"])
    {'a/ppo.zip': 'ppo.zip', 'b/sac.zip': 'sac.zip'}
    """
    models = [p for p in dict.fromkeys(policies) if _is_model(p)]
    labels = {p: (REFERENCE_LABEL if p == REFERENCE_NAME else p) for p in policies if p not in models}
    files = {p: os.path.normpath(os.path.abspath(_model_file(p))) for p in models}
    base = {p: os.path.basename(f) for p, f in files.items()}
    unique = len(set(base.values())) == len(base)
    common = os.path.commonpath([os.path.dirname(f) for f in files.values()]) if files else ""
    for p, f in files.items():
        label = base[p] if unique else os.path.relpath(f, common)
        algo = p.partition(":")[0] if _model_file(p) != p else ""
        label = f"{algo}:{label}" if algo else label
        labels[p] = label if label not in labels.values() else p
    return labels


def policy_label(name: str, policies: Sequence[str] | None = None) -> str:
    """The report label of ``name`` (unique among ``policies`` when given; see :func:`policy_labels`)."""
    return policy_labels(list(policies or ()) + [name])[name]


_policy_label = policy_label


def best_policies(summary: Sequence[Mapping[str, Any]]) -> dict[str, Mapping[str, Any]]:
    """Per contour, the action-space (policy, law) with the lowest mean final RMS and no failure or divergence."""
    best: dict[str, Mapping[str, Any]] = {}
    for s in summary:
        if s["kind"] == "reference" or s["n_failed"] or s["n_diverged"] or s["final_rms_um_mean"] is None:
            continue
        cur = best.get(s["contour"])
        if cur is None or s["final_rms_um_mean"] < cur["final_rms_um_mean"]:
            best[s["contour"]] = s
    return best


def _chooses_lead(policy: str, env_options: Mapping[str, Any]) -> bool:
    """Whether ``policy`` acts with ``action_set="gains+filter"`` (a built-in's set, a model file's from its record or
    shape: then its actions choose the lead and the Q cutoff); a model file no longer there counts as not."""
    if policy in POLICIES:
        return getattr(POLICIES[policy], "action_set", None) == "gains+filter"
    if not is_model_path(policy):
        return False
    from pdilc_gym.baselines.score.runner import model_action_sets  # (the runner renders through this module)

    try:
        return "gains+filter" in model_action_sets(policy, env_options).values()
    except (OSError, ValueError):
        return False


def _env_options_text(cfg: Mapping[str, Any]) -> str:
    """The env options of a report's runs, and which of them a policy's own actions override."""
    opts = ", ".join(f"`{k}={v!r}`" for k, v in cfg["env_options"].items()) or "defaults"
    choosing = [p for p in cfg["policies"] if _chooses_lead(p, cfg["env_options"])]
    unused = [f"`{k}`" for k in ("lead", "q_cutoff_hz") if k in cfg["env_options"]]
    if choosing and unused:  # the env's lead and cutoff are the default of an action that sets its own
        opts += (f" ({' and '.join(unused)} {'do' if len(unused) > 1 else 'does'} not act on {', '.join(choosing)}: "
                 "their actions choose the lead and the Q cutoff at every trial)")
    return opts


def render_markdown(doc: Mapping[str, Any], figures: Mapping[str, Mapping[str, str]], data_files: Sequence[str]) -> str:
    """``SCORES.md``: the command and configuration, then one table per contour."""
    cfg = doc["config"]
    summary = doc["summary"]
    labels = policy_labels(list(cfg["policies"]) + [REFERENCE_NAME])
    seeds = ", ".join(str(s) for s in cfg["seeds"])
    opts = _env_options_text(cfg)
    lines = [
        "# Scores",
        "",
        f"Generated by `{doc['command']}` (pdilc-gym {doc['package_version']}, git commit "
        f"{(doc['git_commit'] or 'none')[:12]}{' with uncommitted changes' if doc.get('git_dirty') else ''}); "
        "regenerate with the same command.",
        "",
        f"* Environment `{doc['env_id']}`, {cfg['trials']} learning trial{'s' * (cfg['trials'] != 1)} after trial 0 "
        "(PID only), "
        f"seeds {seeds} (each passed to `reset`), env options: {opts}"
        + (f"; {SAME_EPISODE_NOTE}." if nominal_noise_free(cfg["env_options"]) else "."),
        f"* Policies: {', '.join(cfg['policies'])}; laws: {', '.join(cfg['laws'])}; each baseline runs on the law(s) it "
        "applies to (see *n/a* below).",
        "* Every number comes from the environment's `info` (`contour_rms_um`, the RMS of the exact contour error "
        "over a trial, in µm), never from the reward. *final RMS*: trial "
        f"{cfg['trials']}; mean ± sample standard deviation over the seeds that did not diverge (the mean alone "
        "where only one of them is left). *reduction*: "
        "from trial 0, in %. *trials to X %*: first trial whose RMS is at least X % below trial 0's, mean over the "
        "seeds that reached it (their count in brackets when not all did; — if none).",
    ]
    if cfg.get("reference", any(s["kind"] == "reference" for s in summary)):
        lines.append(f"* {REFERENCE_LABEL}: the lifted-model update of `pdilc_gym.normopt` run on the physics core "
                     "with the same stage options and no Q-filter. It needs the plant model and chooses the whole "
                     "feedforward, not gains: a reference line, not a competitor.")
    lines.append(f"* Data: {', '.join(f'[`{f}`]({f})' for f in data_files)} (schema in `baselines/score/schema.py`)."
                 if data_files else "* Data: none written (`--no-data`, the default of `--out docs`): the tables are "
                 "the record; score into another folder for every run's numbers (scores.json, scores.csv).")
    lines.append("")
    if cfg.get("suite") and doc.get("suite_summary") is not None:
        lines += render_suite(cfg["suite"], doc["suite_summary"], labels, doc.get("suite_notes", ()),
                              changes=suite_changes(cfg["suite"], cfg.get("env_options") or {}))
    contours = cfg["contours"]
    best = best_policies(summary)
    if len(contours) > MAX_DETAILED_CONTOURS:
        lines += _many_contours(doc, data_files, labels)
        contours = []
    for contour in contours:
        rows = [s for s in summary if s["contour"] == contour]
        lines += [f"## {contour}", ""]
        figs = figures.get(contour, {})
        if "rms" in figs:
            lines += [f"![contour RMS versus trial on {contour}]({figs['rms']})", ""]
        lines += [
            "| policy | law | final RMS [µm] | reduction [%] | trials to 90 % | trials to 95 % | trials to 99 % "
            "| diverged | failed |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        ref = [s for s in rows if s["kind"] == "reference"]
        rest = [s for s in rows if s["kind"] != "reference"]
        rest.sort(key=finished_first)
        for s in rest + ref:
            lines.append(_table_row(s, labels))
        lines.append("")
        if contour in best:
            b = best[contour]
            lines.append(f"Best in the action space (the lowest mean final RMS of the policies with no divergence or "
                         f"failure): **{labels.get(b['policy'], b['policy'])}** ({b['law']}), "
                         f"{fmt_value(b['final_rms_um_mean'])} µm after {cfg['trials']} trials.")
            lines.append("")
            if "path" in figs:
                who = labels.get(b["policy"], b["policy"])
                lines += [f"![contour error along the path, {who} on {contour}]({figs['path']})", ""]
    if doc["not_applicable"]:
        byr: dict[str, list[str]] = {}
        for n in doc["not_applicable"]:
            pair = f"{n['policy']} × {n['law']}"
            if pair not in byr.setdefault(n["reason"], []):
                byr[n["reason"]].append(pair)
        lines += ["## n/a", "", "Runs skipped before they started (not failures):", ""]
        lines += [f"* {', '.join(pairs)}: {reason}." for reason, pairs in byr.items()] + [""]
    failed = [r for r in doc["records"] if r["status"] == "failed"]
    if failed:
        lines += ["## Failures", "", "| policy | contour | law | seed | error |", "|---|---|---|---|---|"]
        for r in failed:
            err = (r["error"] or "").replace("|", "\\|").replace("\n", " ")
            lines.append(f"| {labels.get(r['policy'], r['policy'])} | {r['contour']} | {r['law']} | {r['seed']} | {err[:300]} |")
        lines.append("")
    return "\n".join(lines)


def _table_row(s: Mapping[str, Any], labels: Mapping[str, str]) -> str:
    n = s["n_seeds"]
    if s["final_rms_um_mean"] is None:
        final = "failed" if s["n_ok"] == 0 else "diverged"
        red = "—"
    else:
        n_values = s["n_ok"] - s["n_diverged"]  # the seeds the mean is over (those that did not diverge)
        final = _fmt_pm(s["final_rms_um_mean"], s["final_rms_um_std"], n_values)
        red = f"{s['reduction_pct_mean']:.1f}" + (f" ± {s['reduction_pct_std']:.1f}" if n_values > 1 else "")
    tts = []
    for p in THRESHOLDS_PCT:
        m, k = s["trials_to_mean"][str(p)], s["trials_to_reached"][str(p)]
        if m is None:
            tts.append("—")
        else:
            txt = f"{m:.0f}" if float(m).is_integer() else f"{m:.1f}"
            tts.append(txt if k == s["n_ok"] else f"{txt} ({k}/{n})")
    law = "—" if s["kind"] == "reference" else s["law"]
    name = labels.get(s["policy"], policy_label(s["policy"]))
    name = f"*{name}*" if s["kind"] == "reference" else name
    return (f"| {name} | {law} | {final} | {red} | {' | '.join(tts)} | {s['n_diverged']}/{n} | "
            f"{s['n_failed']}/{n} |")


def _many_contours(doc: Mapping[str, Any], data_files: Sequence[str], labels: Mapping[str, str]) -> list[str]:
    """The lines in place of the per-contour sections of more than :data:`MAX_DETAILED_CONTOURS` contours: where the
    numbers are, and without a suite its summary over every contour (such a report had no results at all)."""
    cfg = doc["config"]
    n = len(cfg["contours"])
    where = (f"every run's numbers are in {' and '.join(data_files)}." if data_files else
             "this run wrote no data files (`--no-data`); score without it to keep every run's numbers.")
    lines = [f"The {n} contours' own tables are left out (more than {MAX_DETAILED_CONTOURS}); " + where, ""]
    if not cfg.get("suite"):
        from pdilc_gym.baselines.score.suites import suite_summary  # (the suites import the runner)

        lines += render_summary(f"All {n} contours", "Over the contours", suite_summary(doc["records"]), labels)
    return lines


def render_suite(suite: str, summary: Sequence[Mapping[str, Any]], labels: Mapping[str, str],
                 notes: Sequence[str] = (), thresholds: Sequence[float] = SUITE_THRESHOLDS_PCT,
                 changes: Mapping[str, Any] | None = None) -> list[str]:
    """The ``SCORES.md`` lines of a suite's summary table (:func:`pdilc_gym.baselines.score.suites.suite_summary`);
    ``changes``: the suite's stage options the run changed (:func:`~pdilc_gym.baselines.score.config.suite_changes`),
    named in place of the suite's stage."""
    what = SUITE_DESCRIPTIONS.get(suite, suite)
    if changes:
        what = (f"{SUITE_CONTOURS_TEXT[suite]}, on a stage this run changed from the suite's: "
                f"{', '.join(f'`{k}={v}`' for k, v in changes.items())} (not the `{suite}` suite's numbers)")
    return render_summary(f"Suite `{suite}`", what, summary, labels, notes, thresholds)


def render_summary(title: str, what: str, summary: Sequence[Mapping[str, Any]], labels: Mapping[str, str],
                   notes: Sequence[str] = (), thresholds: Sequence[float] = SUITE_THRESHOLDS_PCT) -> list[str]:
    """A section ``title`` of the per-(policy, law) summary over contours and seeds (:func:`render_suite`'s table),
    introduced by ``what``."""
    heads = " | ".join(f"trials to {p:g} %" for p in thresholds)
    lines = [f"## {title}", "", f"{what}. Per policy and law over every contour and seed: final RMS [µm] (the mean "
             "of the runs that did not diverge; the median and the worst of every run, a diverged run ranking above "
             "every finished one: *diverged* where the statistic falls on one), divergences, failures, and the trials "
             "needed for each reduction from trial 0 (mean over the runs that reached it; their count in brackets "
             "when not all did).", ""]
    lines += [f"* {n}" for n in notes] + ([""] if notes else [])
    lines += [f"| policy | law | runs | mean [µm] | median [µm] | worst [µm] | diverged | failed | {heads} |",
              "|---" * (8 + len(thresholds)) + "|"]
    for s in summary:
        tts = []
        for p in thresholds:
            m, k = s["trials_to_mean"][str(p)], s["trials_to_reached"][str(p)]
            tts.append("—" if m is None else (f"{m:.1f}" if k == s["n_ok"] else f"{m:.1f} ({k}/{s['n_runs']})"))
        name = labels.get(s["policy"], s["policy"])
        law = "—" if s["policy"] == REFERENCE_NAME else s["law"]
        ranked = ["diverged" if v is None and s["n_diverged"] else fmt_value(v)  # (suites.final_stats: it fell on one)
                  for v in (s["final_rms_um_median"], s["final_rms_um_worst"])]
        lines.append(f"| {name} | {law} | {s['n_runs']} | {fmt_value(s['final_rms_um_mean'])} | "
                     f"{ranked[0]} | {ranked[1]} | "
                     f"{s['n_diverged']}/{s['n_runs']} | {s['n_failed']}/{s['n_runs']} | {' | '.join(tts)} |")
    lines.append("")
    return lines
