"""The scorer's command line: ``python -m pdilc_gym.baselines.score`` (console command ``pdilc-score``).

Every argument and the output location are checked before any run (one ``error:`` line, exit
code 2); the exit code is 1 when any run failed (the outputs are still written, the failures
listed in ``SCORES.md``), 0 otherwise. ``SIGTERM`` is handled like ``Ctrl-C``: the partly written
output set is removed and the previous one left in place.
"""

from __future__ import annotations

import argparse
import json
import re
import shlex
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from pdilc_gym import _ray
from pdilc_gym._argparse import ArgumentParser, finite_float_arg, int_arg, interrupted, sigterm_as_interrupt
from pdilc_gym._checks import int_from_text
from pdilc_gym._io import OutputLocationError, check_output_dir
from pdilc_gym.baselines.policies import BASELINES, POLICIES, is_model_path
from pdilc_gym.baselines.score.config import (
    DEFAULT_CONTOURS,
    DEFAULT_OUT,
    DEFAULT_SEEDS,
    DEFAULT_TRIALS,
    ENV_OPTIONS,
    REPO_ROOT,
    SUITES,
)
from pdilc_gym.baselines.score.env_checks import check_q_filters
from pdilc_gym.baselines.score.output import write_outputs
from pdilc_gym.baselines.score.runner import check_args, check_policies, policy_laws, score
from pdilc_gym.baselines.score.suites import SuiteUnavailableError, suite_contours, suite_env_options, suite_summary
from pdilc_gym.contours import CONTOURS
from pdilc_gym.envs.config import TRAIN_DRAW_OPTIONS
from pdilc_gym.laws import LAWS, law_class, law_names

__all__ = ["main", "build_parser", "parse_seeds", "parse_key_value", "check_env_options", "check_ray"]

_DESCRIPTION = "Score policies on PDILCStage-v0: one command, fixed seeds and contours, a table and plots."


#: Most seeds one ``--seeds`` may give (``0-30000000`` grew to 3 GB before any run; the range is checked first).
MAX_SEEDS = 10_000


def parse_seeds(tokens: Iterable[str]) -> list[int]:
    """``--seeds`` items (integers, ``a,b`` lists, ``a-b`` ranges) to a list; negatives are refused, and so are
    more than :data:`MAX_SEEDS` seeds.

    >>> parse_seeds(["0", "3-5", "7,9"])
    [0, 3, 4, 5, 7, 9]
    """
    seeds: list[int] = []
    for tok in tokens:
        for part in str(tok).split(","):
            part = part.strip()
            if not part:
                continue
            m = re.fullmatch(r"(\d+)-(\d+)", part)
            count = int(m.group(2)) - int(m.group(1)) + 1 if m else 1
            if len(seeds) + count > MAX_SEEDS:
                raise argparse.ArgumentTypeError(f"--seeds gives more than {MAX_SEEDS:,} seeds ({part!r}: {count:,}); "
                                                 "score fewer seeds per run")
            try:
                values = list(range(int(m.group(1)), int(m.group(2)) + 1)) if m else [int_from_text(part)]
            except ValueError:
                raise argparse.ArgumentTypeError(f"seed {part!r} is not an integer (or a range like 0-9)") from None
            if not values:
                raise argparse.ArgumentTypeError(f"seed range {part!r} is empty (write low-high)")
            if values[0] < 0:
                raise argparse.ArgumentTypeError(f"seed {part!r} is negative; seeds are integers >= 0")
            seeds.extend(values)
    return seeds


_seeds = parse_seeds


def parse_key_value(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of a command-line option; VALUE is JSON when it parses (Python's ``True``, ``False``
    and ``None`` too), else the string.

    >>> parse_key_value("noise_std_um=0.5"), parse_key_value("contour=sector")
    (('noise_std_um', 0.5), ('contour', 'sector'))
    >>> parse_key_value("observe_scale=True"), parse_key_value("observe_scale=true"), parse_key_value("saturation_v=None")
    (('observe_scale', True), ('observe_scale', True), ('saturation_v', None))
    """
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    key, value = text.split("=", 1)
    if value.strip() in _PYTHON_LITERALS:
        return key.strip(), _PYTHON_LITERALS[value.strip()]
    try:
        return key.strip(), json.loads(value)
    except json.JSONDecodeError:
        return key.strip(), value


#: Python's spellings of JSON's true, false and null, as a user of Python writes them on a command line.
_PYTHON_LITERALS = {"True": True, "False": False, "None": None}


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m pdilc_gym.baselines.score``."""
    p = ArgumentParser(prog="python -m pdilc_gym.baselines.score", description=_DESCRIPTION,
                                epilog="Outputs: scores.json, scores.csv, SCORES.md, figures/scores_*.png in --out.")
    p.add_argument("--policies", nargs="+", default=list(BASELINES), metavar="NAME",
                   help=f"baselines ({', '.join(POLICIES)}) and/or paths to SB3 model .zip files "
                        "(optionally algo:path.zip); default: "
                        f"{' '.join(BASELINES)} (tuned-extended and tuned-robust run in envs made with "
                        "action_set=gains+filter)")
    p.add_argument("--suite", choices=SUITES,
                   help="a scoring suite: paper (the default contours), generalization (the test split of the "
                        "procedural contours), robust (paper contours and test split, perturbed plant, encoder "
                        "0.5 µm, noise 0.5 µm); adds a summary per policy (mean, median, worst, divergences, "
                        "trials to 90/99/99.9 %%)")
    p.add_argument("--contours", nargs="+", default=None, metavar="CONTOUR",
                   help=f"contour names ({', '.join(CONTOURS)}), fixed procedural contours (test/<family>/<index>, "
                        "validation/<family>/<index>: python -m pdilc_gym contours) or CSV files of x, y [mm]; "
                        "default: sector parabola (not with --suite)")
    p.add_argument("--laws", nargs="+", default=None, choices=LAWS,
                   help="default: all three (a model file without a training record that fits more than one needs "
                        "--laws: the record names the law a model was trained for)")
    p.add_argument("--trials", type=int_arg, default=DEFAULT_TRIALS, help="learning trials per episode (max_trials)")
    p.add_argument("--seeds", nargs="+", default=[str(s) for s in DEFAULT_SEEDS], metavar="SEED",
                   help="seeds passed to every reset (non-negative integers, 'a,b' or ranges 'a-b'; at most "
                        f"{MAX_SEEDS:,} seeds); default: 0 1 2. With a perturbed plant or noise a seed draws what any env "
                        "reset with it draws (a training run's member reset with it too); the robust suite resets "
                        "with a seed of its own per contour and seed (episode_seed)")
    p.add_argument("--tuned", nargs="+", default=[], metavar="FILE",
                   help="data files of python -m pdilc_gym.baselines.tune to use instead of the packaged ones (each replaces "
                        "the file of its search space: tuned-fixed, tuned-extended or tuned-robust; that policy must be scored, "
                        "on the gain ranges the file was tuned on)")
    p.add_argument("--trust-model", action="store_true",
                   help="load model .zip files (SB3's full load) and their vecnormalize.pkl with full unpickling: "
                        "this RUNS CODE FROM THE FILES; only for files you made or trust (default: nothing is "
                        "unpickled: the policy is rebuilt from the environment's spaces and the saved configuration, "
                        "the weights read with torch.load(weights_only=True), the statistics by an allow-list; a file "
                        "that cannot be read that way is refused)")
    g = p.add_argument_group("environment options (gym.make keyword arguments)")
    g.add_argument("--noise-std-um", type=finite_float_arg, help="measurement noise std [µm]")
    g.add_argument("--encoder-resolution-um", type=finite_float_arg, help="encoder quantisation step [µm] (paper stage: 0.5)")
    g.add_argument("--plant-perturbation", type=finite_float_arg, help="relative plant spread drawn at each reset")
    g.add_argument("--saturation-v", type=finite_float_arg, help="actuator limit [V]")
    g.add_argument("--q-filter", help="Q-filter kind (butter, none, paper-eq17, paper-eq17-dc)")
    g.add_argument("--q-cutoff-hz", type=finite_float_arg, help="Butterworth cutoff [Hz]")
    g.add_argument("--q-order", type=int_arg, help="Butterworth order")
    g.add_argument("--lead", type=int_arg, help="learning lead [samples]")
    g.add_argument("--coupling", help="CCILC coupling gains: tangent or circular")
    g.add_argument("--divergence-factor", type=finite_float_arg, help="divergence threshold, multiple of trial 0's RMS")
    g.add_argument("--gain-ranges", choices=("standard", "wide"),
                   help="the action ranges of the gains (standard; wide: PDILCBench-v1's, kp to 6.4); every policy "
                        "runs in them, the tuned-* baselines read their data for them, and a model must have been "
                        "trained with them")
    g.add_argument("--env-kwarg", type=parse_key_value, action="append", default=[], metavar="KEY=VALUE",
                   help="any other gym.make keyword argument (VALUE parsed as JSON when it can be; True, False and None too)")
    p.add_argument("--no-reference", action="store_true", help="skip the norm-optimal reference line")
    p.add_argument("--workers", type=int_arg, default=1, help="parallel processes (default 1)")
    p.add_argument("--ray", action="store_true",
                   help="run the jobs as Ray tasks instead of --workers processes: start a local Ray, or join the "
                        "cluster named by RAY_ADDRESS or --ray-address; the same records as a local run (needs the "
                        "ray extra: pip install -e '.[ray]')")
    p.add_argument("--ray-address", metavar="ADDRESS",
                   help="the Ray cluster to join with --ray (e.g. ray://head:10001 or auto; default: RAY_ADDRESS, "
                        "else a local Ray is started)")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"output directory (default {DEFAULT_OUT}); its previous "
                                                      "scoring files are replaced as a whole, other files are kept")
    p.add_argument("--data", action=argparse.BooleanOptionalAction, default=None,
                   help="write scores.json and scores.csv (default: yes, except for the repository's docs/)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (``pdilc-score``); returns the exit code (0 ok, 1 a run failed, 2 bad input)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        seeds = parse_seeds(args.seeds)
    except argparse.ArgumentTypeError as exc:
        parser.error(str(exc))
    try:
        plan = _plan(args, seeds)
    except (ValueError, TypeError, OutputLocationError, SuiteUnavailableError, _ray.RayMissingError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    command = "python -m pdilc_gym.baselines.score" + (" " + shlex.join(argv) if argv else "")
    try:
        with sigterm_as_interrupt():
            t0 = time.perf_counter()
            doc = score(args.policies, plan["contours"], args.laws, seeds, args.trials, plan["env_options"], args.workers,
                        reference=not args.no_reference, progress=not args.no_progress, command=command,
                        tuned=args.tuned, trust_model=args.trust_model, suite=args.suite, ray=args.ray,
                        ray_address=args.ray_address)
            if args.suite:
                doc["suite_summary"] = suite_summary(doc["records"])
                doc["suite_notes"] = plan["notes"]
            written = write_outputs(doc, plan["out"], data=plan["data"])
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: the output set is the old one or the new one, never half
        return interrupted(f"{plan['out']} holds what it held before this run (nothing of it was written)")
    except OSError as exc:  # writing the files (a full disk): the old set is kept
        print(f"error: writing the scoring files to {str(plan['out'])!r} (--out) failed: {exc.strerror or exc}"
              f"{f' ({exc.filename})' if exc.filename else ''}; it holds what it held before this run", file=sys.stderr)
        return 1
    n_fail = sum(r["status"] == "failed" for r in doc["records"])
    print(f"scored {len(doc['records'])} runs in {time.perf_counter() - t0:.1f} s; wrote "
          + ", ".join(str(p) for p in written), file=sys.stderr)
    if n_fail:
        print(f"error: {n_fail} of {len(doc['records'])} runs failed (listed under Failures in "
              f"{plan['out'] / 'SCORES.md'})", file=sys.stderr)
        return 1
    return 0


def _plan(args: argparse.Namespace, seeds: list[int]) -> dict[str, Any]:
    """Check everything before any run: the output location, the arguments, the env options, the suite."""
    out = check_output_dir(Path(args.out), swapped=True)
    data = args.data
    if data is None:
        data = out.resolve() != (REPO_ROOT / "docs").resolve()
    env_options = {k: getattr(args, k) for k in ENV_OPTIONS if getattr(args, k) is not None}
    both = sorted(set(env_options) & set(dict(args.env_kwarg)))
    if both:  # the --env-kwarg value won, whatever the order, without a word
        raise ValueError(f"{', '.join(both)} given twice: with --{both[0].replace('_', '-')} and with --env-kwarg "
                         f"{both[0]}=...; give one")
    env_options.update(dict(args.env_kwarg))
    for bad in OWN_ENV_OPTIONS:
        if bad in env_options:
            raise ValueError(f"set {bad} with --contours/--laws/--trials, not --env-kwarg")
    notes: list[str] = []
    if args.suite:
        if args.contours is not None:
            raise ValueError(f"--suite {args.suite} sets the contours; drop --contours")
        contours, notes = suite_contours(args.suite)
        env_options = {**suite_env_options(args.suite), **env_options}
    else:
        contours = list(args.contours if args.contours is not None else DEFAULT_CONTOURS)
    for path in args.tuned:
        if not Path(path).is_file():
            raise ValueError(f"--tuned file not found: {path!r}")
    laws_given = args.laws is not None
    args.laws = list(LAWS) if args.laws is None else args.laws
    if "coupling" in env_options and not any(law_class(law).uses_coupling for law in args.laws):
        raise ValueError(f"--env-kwarg coupling=... sets CCILC's coupling gains; --laws {' '.join(args.laws)} runs no CCILC")
    check_args(args.policies, contours, args.laws, seeds, args.trials, args.workers)
    check_ray(args.ray, args.ray_address, args.workers)
    check_env_options(env_options)
    check_q_filters(env_options, contours, args.policies)
    check_policies(args.policies, contours, args.laws, seeds, args.trials, env_options, args.tuned, args.trust_model)
    if not laws_given:
        check_law_known(args.policies, env_options)
    return {"out": out, "data": data, "env_options": env_options, "contours": contours, "notes": notes}


def check_law_known(policies: Sequence[str], env_options: Mapping[str, Any]) -> None:
    """Without ``--laws``: refuse a model file whose law no training record names while its spaces fit more
    than one law (a model run on a law it was not trained for reads its actions as other gains: numbers
    without meaning, a new-user trial's CCILC row of a PDILC model)."""
    for name in policies:
        if name in POLICIES or not is_model_path(name):
            continue
        fits = policy_laws(name, env_options)  # (one law at most when a record names it)
        if len(fits) > 1:
            raise ValueError(f"{name}: no training record names the law the model was trained for, and its spaces "
                             f"fit {', '.join(fits)}: give --laws with its law (e.g. --laws {fits[0]}); scored on a law "
                             "it was not trained for, its actions would be read as that law's gains")


def check_ray(ray: bool, address: str | None, workers: int) -> None:
    """``--ray`` needs the ray extra; ``--ray-address`` needs ``--ray``; ``--workers`` is the local alternative."""
    if address is not None and not ray:
        raise ValueError("--ray-address needs --ray")
    if ray and workers > 1:
        raise ValueError("--ray and --workers are alternatives: drop --workers (Ray uses the cluster's CPUs)")
    if ray:
        _ray.require()


#: The env options the scorer sets from its own flags (``--contours``, ``--laws``, ``--trials``), never from --env-kwarg.
OWN_ENV_OPTIONS = ("contour", "law", "max_trials")
#: The env options of ``contour="random"`` draws: every scored contour is a fixed one, so they are refused.
RANDOM_DRAW_OPTIONS = ("contour_split",) + TRAIN_DRAW_OPTIONS


def check_env_options(env_options: Mapping[str, Any], set_here: Sequence[str] = OWN_ENV_OPTIONS,
                      why: str = "contour, law and max_trials come from --contours, --laws and --trials") -> None:
    """Let the env's configuration reject bad options before any run; an unknown name is refused as the
    command line's ``--env-kwarg``, offering the env's options but ``set_here`` (those the command sets
    itself, ``why``)."""
    from pdilc_gym.envs.config import EnvConfig

    for bad in RANDOM_DRAW_OPTIONS:
        if bad in env_options:
            raise ValueError(f"--env-kwarg {bad}=... shapes the envs' contour='random' draws, which no score makes: every "
                             "scored contour is a fixed one (--contours, or a suite's: test/<family>/<index>, ...)")
    names = EnvConfig.field_names()
    unknown = [k for k in env_options if k not in names]
    if unknown:
        offered = sorted(set(names) - set(set_here) - set(RANDOM_DRAW_OPTIONS))
        raise ValueError(f"unknown env option(s) {', '.join(map(repr, unknown))} (--env-kwarg); valid: {', '.join(offered)} "
                         f"({why})")
    coupled = next(law for law in law_names() if law_class(law).uses_coupling)  # (its option: checked on its env)
    EnvConfig.from_kwargs(**env_options, **({"law": coupled} if "coupling" in env_options else {}))


_parser = build_parser
_check_env_options = check_env_options
