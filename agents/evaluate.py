"""Evaluate trained agents through the scorer's suites, next to the baselines; write ``docs/AGENTS.md``.

``python -m pdilc_gym.agents.evaluate RUN/model.zip [RUN/model.zip ...] [--suites generalization robust paper]
[--baselines ...] [--out DIR] [--report docs/AGENTS.md] [--readme README.md]`` (console command
``pdilc-evaluate``) scores every model and the baselines (default :data:`DEFAULT_BASELINES`) on each
suite of :mod:`pdilc_gym.baselines.score.suites` with the scorer itself
(:func:`pdilc_gym.baselines.score.score`: each run resets with the listed seed, deterministic actions,
every number from ``info["contour_rms_um"]``, never from the reward): ``generalization`` (the 200
contours of the procedural *test* split, nominal stage), ``robust`` (the paper's contours and the
test split on a perturbed plant with encoder and noise) and ``paper`` (sector and parabola, nominal).

Models (:mod:`pdilc_gym.agents.trained`): ``<run>/model.zip`` with ``<run>/config.json`` (the trainer's
run directory; a directory argument means its ``model.zip``), or the older ``<name>.zip`` with
``<name>.json``. They are grouped into *agents* by (algorithm, setting); an agent's value of a
metric is the median over its training seeds (min-max beside it). Each model is scored in an env made
with the action set its action shape fits (``gains``, or ``gains+filter`` for 8 PDILC actions).

Writes to ``--out`` (default ``results/agents/eval``): the scorer's outputs per suite
(``<suite>/scores.json``, ``scores.csv``, ``SCORES.md``) and ``agents_eval.json`` (every table of the
report, the targets and their PASS / MISS); with ``--report`` the report and its figures
(``<report dir>/figures/agents_*.png``); with ``--readme`` the README's results table between
``<!-- agents-table:start -->`` and ``<!-- agents-table:end -->``. Every file is written atomically.

Bad input (a missing model file, a model whose spaces do not fit the env, an unknown suite or
baseline, README markers missing, an unusable output place) is one ``error:`` line and exit 2 before
any run; exit 1 when a run failed (the outputs are still written), else 0.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pdilc_gym._argparse import ArgumentParser, int_arg, interrupted, sigterm_as_interrupt
from pdilc_gym._io import OutputLocationError, atomic_write_bytes, atomic_write_text, check_output_dir, check_output_file
from pdilc_gym.agents import analysis as A
from pdilc_gym.agents import figures as F
from pdilc_gym.agents import report as R
from pdilc_gym.agents.compact import (  # re-exported: pdilc_gym.agents.train scores its models with them
    OTHER_BASELINES,
    PERTURBED_ENV,
    compact_summary,
    default_baselines,
    format_table,
    load_training_json,
    score_models,
)
from pdilc_gym.agents.jsonfmt import dumps
from pdilc_gym.agents.trained import Agent, ModelRun, check_model_env, group_agents, resolve_run
from pdilc_gym.baselines.score.config import ROBUST_OPTIONS, SUITE_STAGE_OPTIONS, check_workers

__all__ = [
    "PERTURBED_ENV", "OTHER_BASELINES", "DEFAULT_SUITES", "DEFAULT_BASELINES", "default_baselines",
    "load_training_json", "score_models", "compact_summary", "format_table", "render_report", "limit_contours",
    "score_suites", "analyse", "main",
]

#: The suites scored by default, in report order.
DEFAULT_SUITES = ("generalization", "robust", "paper")
#: The baselines scored beside the agents by default.
DEFAULT_BASELINES = ("tuned-robust", "tuned-extended", "tuned-fixed", "paper-pdilc", "pid-only")
render_report = R.render_report


def limit_contours(contours: Sequence[Any], n: int | None) -> list[Any]:
    """The first ``n`` contours taken round-robin over the families (all of them for None).

    >>> limit_contours(["sector", "parabola", "test/smooth/000", "test/smooth/001", "test/arcs/000"], 3)
    ['sector', 'test/smooth/000', 'test/arcs/000']
    """
    contours = list(contours)
    if n is None or n >= len(contours):
        return contours
    groups: dict[str, list[Any]] = {}
    for c in contours:
        groups.setdefault(A.family(getattr(c, "name", c)), []).append(c)
    out: list[Any] = []
    while len(out) < n:
        for g in groups.values():
            if g and len(out) < n:
                out.append(g.pop(0))
    return out


def _suite_plan(suite: str, limit: int | None, extra_options: Mapping[str, Any]) -> tuple[list[Any], dict, list[str]]:
    from pdilc_gym.baselines.score import suite_contours, suite_env_options

    contours, notes = suite_contours(suite)
    picked = limit_contours(contours, limit)
    if len(picked) < len(contours):
        notes = list(notes) + [f"quick run: {len(picked)} of the suite's {len(contours)} contours "
                               "(--contours-limit, round-robin over the families)"]
    return picked, {**suite_env_options(suite), **dict(extra_options)}, list(notes)


def score_suites(runs: Sequence[ModelRun], suites: Sequence[str], baselines: Sequence[str], law: str,
                 seeds: Sequence[int], trials: int, *, contours_limit: int | None = None,
                 env_options: Mapping[str, Any] | None = None, workers: int = 1, ray: bool = False,
                 ray_address: str | None = None, trust_model: bool = False, tuned: Sequence[str] = (),
                 reference: bool = False, progress: bool = True, command: str = "",
                 robust_seeds: Sequence[int] | None = None) -> dict[str, dict[str, Any]]:
    """The scorer's document of each suite (with its ``suite_summary`` and ``suite_notes``).

    ``robust_seeds``: the seeds of the ``robust`` suite (default ``seeds``). Each (contour, seed) resets
    with its own seed (the scorer's ``episode_seed``), so each seed adds one plant draw per contour."""
    import torch

    from pdilc_gym.baselines import score as S

    torch.set_num_threads(1)
    docs = {}
    for suite in suites:
        contours, opts, notes = _suite_plan(suite, contours_limit, env_options or {})
        suite_seeds = list(robust_seeds if suite == "robust" and robust_seeds else seeds)
        doc = S.score([r.path for r in runs] + list(baselines), contours, [law], suite_seeds, int(trials), opts,
                      workers=workers, reference=reference, progress=progress,
                      command=f"{command}  # suite {suite}", tuned=tuned, trust_model=trust_model, suite=suite,
                      ray=ray, ray_address=ray_address)
        doc["suite_summary"] = S.suite_summary(doc["records"])
        doc["suite_notes"] = notes
        docs[suite] = doc
    return docs


def analyse(docs: Mapping[str, Mapping[str, Any]], agents: Sequence[Agent], baselines: Sequence[str], law: str,
            trials: int) -> dict[str, Any]:
    """Every table of the report from the suites' documents (``agents_eval.json``)."""
    out: dict[str, Any] = {"law": law, "trials": int(trials), "suites": {}}
    rows = {}
    for suite, doc in docs.items():
        rows[suite] = A.suite_rows(doc, agents, baselines, law)
        s: dict[str, Any] = {"rows": rows[suite], "contours": list(doc["config"]["contours"]),
                             "seeds": list(doc["config"]["seeds"]), "env_options": doc["config"]["env_options"],
                             "notes": list(doc.get("suite_notes") or []), "elapsed_s": doc["elapsed_s"],
                             "curves": A.mean_curves(doc, agents, baselines, law)}
        if suite == "paper":
            s["paper"] = A.paper_finals(doc, agents, law)
            s["curves_per_contour"] = {c: A.mean_curves(doc, agents, baselines, law, contour=c)
                                       for c in doc["config"]["contours"]}
        if "tuned-robust" in baselines:
            s["families"] = {a.label: A.family_breakdown(doc, a, law) for a in agents}
            s["losses"] = {a.label: A.contour_losses(doc, a, law) for a in agents}
        out["suites"][suite] = s
    paper = out["suites"].get("paper", {}).get("paper")
    out["targets"] = A.evaluate_targets(rows, paper, [a.label for a in agents], trials, law)
    return out


# ---------------------------------------------------------------------------- command line
def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="python -m pdilc_gym.agents.evaluate", description=__doc__.split("\n\n")[0])
    p.add_argument("models", nargs="+", metavar="MODEL",
                   help="trained models: <run>/model.zip (or the run directory) or <name>.zip with <name>.json")
    p.add_argument("--suites", nargs="+", default=list(DEFAULT_SUITES), metavar="SUITE",
                   help=f"suites to score ({', '.join(DEFAULT_SUITES)}; default all three)")
    p.add_argument("--baselines", nargs="*", default=list(DEFAULT_BASELINES), metavar="NAME",
                   help=f"baselines scored beside the agents (default: {' '.join(DEFAULT_BASELINES)})")
    p.add_argument("--seeds", nargs="+", default=["0"], metavar="SEED",
                   help="seeds passed to every reset (integers, 'a,b' or 'a-b'; default 0, as the suites' reports)")
    p.add_argument("--robust-seeds", nargs="+", default=None, metavar="SEED",
                   help="seeds of the robust suite (default: --seeds); each (contour, seed) runs on a plant draw of "
                        "its own, so N seeds test N draws per contour")
    p.add_argument("--trials", type=int_arg, default=20, help="learning trials per episode (default 20)")
    p.add_argument("--contours-limit", type=int_arg, default=None, metavar="N",
                   help="quick run: only N contours of each suite (round-robin over the families)")
    p.add_argument("--env-kwarg", action="append", default=[], metavar="KEY=VALUE",
                   help="gym.make keyword argument on top of the suite's options (not the suites' stage options, "
                        f"{', '.join(SUITE_STAGE_OPTIONS)}: the targets are judged on the suites' stage)")
    p.add_argument("--tuned", nargs="+", default=[], metavar="FILE", help="the scorer's --tuned data files")
    p.add_argument("--trust-model", action="store_true",
                   help="the scorer's --trust-model: load the models with full unpickling (RUNS CODE FROM THE FILES)")
    p.add_argument("--reference", action="store_true", help="add the scorer's norm-optimal reference (slow)")
    p.add_argument("--workers", type=int_arg, default=1, help="parallel processes of the scorer (default 1)")
    p.add_argument("--ray", action="store_true", help="run the scorer's jobs as Ray tasks (the scorer's --ray)")
    p.add_argument("--ray-address", metavar="ADDRESS", help="the Ray cluster to join with --ray")
    p.add_argument("--out", default="results/agents/eval", help="output directory (default results/agents/eval)")
    p.add_argument("--report", default=None, metavar="AGENTS.md",
                   help="write this report (figures in <its dir>/figures/agents_*.png)")
    p.add_argument("--readme", default=None, metavar="README.md",
                   help="rewrite the results table between the agents-table markers of this file")
    p.add_argument("--no-progress", action="store_true")
    return p


def _use_models_env_options(runs: Sequence[ModelRun], env_options: dict[str, Any]) -> None:
    """Every policy (the baselines too) runs with the gain ranges and observation options the models
    were trained with (their records', :data:`~pdilc_gym.baselines.model_loading.MODEL_ENV_OPTIONS`);
    models that differ in them are refused. ``env_options`` is updated in place (defaults left out)."""
    from pdilc_gym.baselines.model_loading import MODEL_ENV_OPTIONS, model_env_options

    found = [model_env_options(r.path) for r in runs]
    for key, default in MODEL_ENV_OPTIONS.items():
        values = sorted({repr(f[key]) for f in found})
        if len(values) > 1:
            raise ValueError(f"the models were trained with different {key} ({', '.join(values)}); evaluate each "
                             "separately")
        if found and found[0][key] != default:
            env_options.setdefault(key, found[0][key])


def _check_readme(args, suites: Sequence[str]) -> None:
    """``--readme`` rewrites the README's table of every suite and links the report: it needs
    ``--report`` and all of :data:`DEFAULT_SUITES` (a partial run must not drop the other rows)."""
    if not args.readme:
        return
    if not args.report:
        raise ValueError("--readme needs --report (the README's table links the report it comes from)")
    missing = [s for s in DEFAULT_SUITES if s not in suites]
    if missing:
        raise ValueError(f"--readme rewrites the README's table of every suite; this run leaves out {', '.join(missing)} "
                         "(run all of " + ", ".join(DEFAULT_SUITES) + ", or drop --readme)")
    check_output_file(args.readme, "--readme")
    R.readme_block_bounds(Path(args.readme).read_text(encoding="utf-8") if Path(args.readme).is_file() else None,
                          args.readme)


#: The env options a suite or the model's record sets, never --env-kwarg.
_SET_BY_SUITE_OR_MODEL = ("contour", "law", "max_trials", "action_set")


def _env_kwargs(items: Sequence[str]) -> dict[str, Any]:
    """``--env-kwarg`` items, refused where a suite or the model sets the option (ValueError, one line)."""
    from pdilc_gym.baselines import score as S

    env_options = dict(S.parse_key_value(kv) for kv in items)
    for key in _SET_BY_SUITE_OR_MODEL:
        if key in env_options:
            raise ValueError(f"--env-kwarg {key}=... is set by the suite or the model, not by hand")
    changed = [k for k in SUITE_STAGE_OPTIONS if k in env_options]
    if changed:  # the report described the suite's stage, and the targets were judged on the changed one
        raise ValueError(f"--env-kwarg {changed[0]}=... changes the suites' stage (robust: "
                         + ", ".join(f"{k}={v:g}" for k, v in ROBUST_OPTIONS.items()) + "; paper and generalization: "
                         "the nominal stage) or their divergence rule, on which the targets are judged; score a "
                         "changed stage with python -m pdilc_gym.baselines.score")
    S.check_env_options(env_options, _SET_BY_SUITE_OR_MODEL,
                        "contour, law, max_trials and action_set are set by the suite or the model")
    return env_options


def _check(args) -> dict[str, Any]:
    """Everything checked before any run; returns the plan. Raises ValueError (one line)."""
    from pdilc_gym.baselines import score as S
    from pdilc_gym.baselines.policies import POLICIES
    from pdilc_gym.baselines.score.cli import check_ray

    bad = [s for s in args.suites if s not in S.SUITES]
    if bad:
        raise ValueError(f"unknown suite(s) {bad}; valid: {', '.join(S.SUITES)}")
    suites = list(dict.fromkeys(args.suites))
    seeds = S.parse_seeds(args.seeds)
    robust_seeds = S.parse_seeds(args.robust_seeds) if args.robust_seeds is not None else None
    if not seeds or robust_seeds == []:
        raise ValueError("no seeds given")
    S.check_distinct("seed", seeds)
    S.check_distinct("robust seed", robust_seeds or [])
    if robust_seeds is not None and "robust" not in suites:  # they were accepted and ran nothing
        raise ValueError(f"--robust-seeds are the robust suite's seeds, and --suites {' '.join(suites)} does not run it")
    for name in ("trials", "workers", "contours_limit"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be a positive integer, got {value}")
    check_workers(args.workers)
    unknown = [b for b in args.baselines if b not in POLICIES]
    if unknown:
        raise ValueError(f"unknown baseline(s) {unknown}; valid: {', '.join(POLICIES)}")
    env_options = _env_kwargs(args.env_kwarg)
    for path in args.tuned:
        if not Path(path).is_file():
            raise ValueError(f"--tuned file not found: {path!r}")
    check_ray(args.ray, args.ray_address, args.workers)
    runs = [resolve_run(m) for m in args.models]
    paths = [r.path for r in runs]
    if len(set(paths)) < len(paths):
        raise ValueError(f"a model is given twice: {sorted({p for p in paths if paths.count(p) > 1})}")
    laws = sorted({r.law for r in runs})
    if len(laws) > 1:
        raise ValueError(f"the models were trained for different laws {laws}; evaluate each law separately")
    agents = group_agents(runs)
    _use_models_env_options(runs, env_options)
    S.check_distinct("baseline", args.baselines)
    S.check_trials(args.trials)
    S.check_tuned_use(args.baselines, args.tuned, str(env_options.get("gain_ranges", "standard")), "--baselines",
                      "the models' gain ranges, from their training records")
    for r in runs:
        r.action_set = check_model_env(r, env_options, args.trials, args.trust_model)
    check_output_dir(Path(args.out))
    if args.report:
        check_output_file(args.report, "--report")
    _check_readme(args, suites)
    return {"suites": suites, "seeds": seeds, "robust_seeds": robust_seeds, "runs": runs, "agents": agents, "law": laws[0],
            "env_options": env_options}


def _write_figures(result: Mapping[str, Any], agents: Sequence[Agent], figdir: Path) -> dict[str, str]:
    """Write the report's figures; remove the ``agents_*.png`` of an earlier report that this one does not
    draw (the report owns that name pattern in its figure folder), so no stale figure is left beside it."""
    figures: dict[str, str] = {}
    for key, make in F.report_figures(result, agents).items():
        try:
            atomic_write_bytes(figdir / f"agents_{key}.png", make())
            figures[key] = f"figures/agents_{key}.png"
        except Exception as exc:  # noqa: BLE001 - a figure must not lose the report
            print(f"warning: figure {key} failed: {type(exc).__name__}: {exc}", file=sys.stderr)
    keep = {Path(f).name for f in figures.values()}
    for old in figdir.glob("agents_*.png"):
        if old.name not in keep:
            old.unlink()
    return figures


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit code (0 ok, 1 a run failed, 2 bad input)."""
    from pdilc_gym.baselines import score as S

    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    try:
        plan = _check(args)
    except (ValueError, TypeError, OSError, argparse.ArgumentTypeError, OutputLocationError) as exc:
        print(f"error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - e.g. ray missing: still one line, before any run
        print(f"error: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}", file=sys.stderr)
        return 2
    command = "python -m pdilc_gym.agents.evaluate " + shlex.join(argv)
    try:
        with sigterm_as_interrupt():
            t0 = time.perf_counter()
            docs = score_suites(plan["runs"], plan["suites"], args.baselines, plan["law"], plan["seeds"], args.trials,
                                contours_limit=args.contours_limit, env_options=plan["env_options"], workers=args.workers,
                                ray=args.ray, ray_address=args.ray_address, trust_model=args.trust_model, tuned=args.tuned,
                                reference=args.reference, progress=not args.no_progress, command=command,
                                robust_seeds=plan["robust_seeds"])
            out = Path(args.out)
            for suite, doc in docs.items():
                S.write_outputs(doc, out / suite, data=True)
            result = analyse(docs, plan["agents"], args.baselines, plan["law"], args.trials)
            result.update(command=command, wall_s=round(time.perf_counter() - t0, 1), baselines=list(args.baselines),
                          agents=R.agent_records(plan["agents"]))
            atomic_write_text(out / "agents_eval.json", dumps(result))
            print(R.format_targets(result), file=sys.stderr)
            if args.report:
                report = Path(args.report)
                figures = _write_figures(result, plan["agents"], report.parent / "figures")
                atomic_write_text(report, R.render_report(result, plan["agents"], figures))
                print(f"wrote {report} and {len(figures)} figure(s) in {report.parent / 'figures'}", file=sys.stderr)
            if args.readme:
                link = os.path.relpath(Path(args.report).resolve(), Path(args.readme).resolve().parent)
                R.write_readme_block(Path(args.readme), R.readme_table(result, report=Path(link).as_posix()))
                print(f"rewrote the agents table of {args.readme}", file=sys.stderr)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: each file is written whole (atomically) or not at all
        return interrupted(f"the files under {args.out} written before the interrupt are whole, the others hold "
                           "what they held before this run")
    stale = [f"{out / s}/" for s in S.SUITES if s not in docs and (out / s / "SCORES.md").is_file()]
    if stale:  # an earlier run's suites beside this run's agents_eval.json, which does not list them
        print(f"note: {', '.join(stale)} {'holds' if len(stale) == 1 else 'hold'} an earlier run's scores: this run "
              f"scored {', '.join(docs)}, and {out / 'agents_eval.json'} lists those only", file=sys.stderr)
    n_fail = sum(r["status"] == "failed" for d in docs.values() for r in d["records"])
    print(f"evaluated {len(plan['runs'])} model(s) on {', '.join(docs)} in {result['wall_s']:.1f} s; wrote {out}/",
          file=sys.stderr)
    if n_fail:
        n = sum(len(d["records"]) for d in docs.values())
        print(f"error: {n_fail} of {n} runs failed (listed under Failures in {out}/<suite>/SCORES.md)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
