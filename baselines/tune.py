"""The search behind the ``tuned-fixed`` baseline: the best fixed gains per contour and law.

``python -m baselines.tune --out baselines/data/tuned_gains.json`` (about 2 minutes on one core)

What is searched
----------------
For each contour in ``sector``, ``parabola`` and each law in ``pdilc``, ``ccilc``, ``tdilc``:
one fixed set of learning gains for a whole run, *per axis* (x and y gains independent, since the
two plants differ), over the environment's action ranges
(:data:`pdilc_gym.envs.features.GAIN_RANGES`): ``kp`` in [0, 3.2], ``ki`` in [0, 1.6], ``kd`` in
[0, 0.05] on each axis, and for CCILC ``kp_c`` in [0, 4], ``kd_c`` in [0, 2].

Objective
---------
The contour RMS [µm] of the last trial of :func:`pdilc_gym.ilc.run_ilc` with 20 learning trials
(the environment's default ``max_trials``), the environment's default Q-filter (zero-phase
Butterworth, :data:`~pdilc_gym.qfilters.DEFAULT_Q_CUTOFF_HZ`, order 3), lead 1, the nominal noise-
free stage: the same physics core the environment steps. A run that diverges (non-finite or
absurd feedforward, or any trial's RMS above the environment's divergence threshold, 10 x trial 0)
scores +inf. Every candidate is first snapped to what the float32 action can express
(through :class:`~pdilc_gym.envs.features.ActionMap`), so the stored gains are exactly the gains the
environment applies.

Search
------
Optuna's TPE sampler (multivariate, seeded) with a budget of ``--n-trials`` (default 100)
objective evaluations per (contour, law). Table 1's gains for the pair are enqueued as the first
candidate, so the result is never worse than the paper's gains. The output JSON holds the gains,
their action, the objective, the paper gains' objective for comparison, the budget, the seed, the
package version, the git commit and this command.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

from pdilc_gym._io import atomic_write

from pdilc_gym.ilc import run_ilc
from pdilc_gym.laws import gain_names, paper_gains
from pdilc_gym.qfilters import QFilter

__all__ = ["main", "tune", "objective", "SEARCH_SPACE", "CONTOURS", "LAWS", "DEFAULT_N_TRIALS", "TRIALS",
           "COMMAND", "git_commit", "git_dirty", "atomic_write_text", "dumps_compact"]

#: Contours and laws searched.
CONTOURS = ("sector", "parabola")
LAWS = ("pdilc", "ccilc", "tdilc")
#: Learning trials per run (the environment's default ``max_trials``).
TRIALS = 20
#: Objective evaluations per (contour, law).
DEFAULT_N_TRIALS = 100
#: The environment's divergence threshold: final RMS above this multiple of trial 0 is divergence.
DIVERGENCE_FACTOR = 10.0
#: The command that regenerates ``baselines/data/tuned_gains.json``.
COMMAND = "python -m baselines.tune --out baselines/data/tuned_gains.json"
SCHEMA = "pdilc-gym/tuned-gains/1"


def _ranges() -> dict[str, float]:
    from pdilc_gym.envs.features import GAIN_RANGES

    return dict(GAIN_RANGES)


#: Search interval [low, high] per gain (the env's action ranges).
SEARCH_SPACE: dict[str, tuple[float, float]] = {name: (0.0, hi) for name, hi in _ranges().items()}


def _snap(gains: dict[str, float], law: str) -> dict[str, float]:
    """The gains the env applies for the float32 action of ``gains``."""
    from pdilc_gym.envs.features import ActionMap

    m = ActionMap(law)
    return m.action_to_gains(m.gains_to_action(gains))


def objective(contour: str, law: str, gains: dict[str, float], trials: int = TRIALS) -> tuple[float, list[float]]:
    """Final contour RMS [µm] (+inf when diverged) and the whole curve of one run."""
    curve = run_ilc(contour, law, gains, trials=trials, q_filter=QFilter(), lead=1, seed=0)
    rms = [float(v) for v in curve.contour_rms_um]
    final = rms[-1]
    if curve.diverged or not all(math.isfinite(v) and v <= DIVERGENCE_FACTOR * rms[0] for v in rms):
        return math.inf, rms
    return final, rms


def tune(contour: str, law: str, n_trials: int = DEFAULT_N_TRIALS, seed: int = 0, trials: int = TRIALS) -> dict:
    """Run the seeded TPE search for one (contour, law) and return its JSON entry."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    names = gain_names(law)
    paper = paper_gains(contour, law)
    n_div = 0

    def fn(trial: "optuna.Trial") -> float:
        nonlocal n_div
        g = {n: trial.suggest_float(n, *SEARCH_SPACE[n]) for n in names}
        value, _ = objective(contour, law, _snap(g, law), trials)
        n_div += not math.isfinite(value)
        return value

    sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True)
    study = optuna.create_study(direction="minimize", sampler=sampler)
    study.enqueue_trial(paper)
    study.optimize(fn, n_trials=n_trials)
    best = _snap(dict(study.best_params), law)
    value, curve = objective(contour, law, best, trials)
    paper_value, paper_curve = objective(contour, law, paper, trials)
    from pdilc_gym.envs.features import ActionMap

    return {
        "gains": best,
        "action": [float(a) for a in ActionMap(law).gains_to_action(best)],
        "final_rms_um": value,
        "reduction_pct": 100.0 * (1.0 - value / curve[0]),
        "contour_rms_um": curve,
        "best_trial": int(study.best_trial.number),
        "n_diverged": int(n_div),
        "paper_gains": paper,
        "paper_final_rms_um": paper_value,
    }


def git_commit(path: str | os.PathLike | None = None) -> str | None:
    """The git commit of the source tree (None outside a repository or before the first commit)."""
    cwd = Path(path) if path is not None else Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else None


def git_dirty(path: str | os.PathLike | None = None) -> bool | None:
    """True when the package or baseline sources differ from the commit (None if git cannot tell)."""
    cwd = Path(path) if path is not None else Path(__file__).resolve().parents[1]
    try:
        out = subprocess.run(["git", "status", "--porcelain", "--", "pdilc_gym", "baselines"], cwd=cwd,
                             capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return bool(out.stdout.strip()) if out.returncode == 0 else None


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`pdilc_gym._io.atomic_write`)."""
    atomic_write(path, text)


def dumps_compact(doc) -> str:
    """JSON (``allow_nan=False``) indented, with lists of numbers kept on one line."""
    text = json.dumps(doc, indent=1, allow_nan=False)
    return re.sub(r"\[\s*([-0-9.eE+,\s]*?)\s*\]",
                  lambda m: "[" + ", ".join(x.strip() for x in m.group(1).split(",")) + "]", text) + "\n"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m baselines.tune", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="baselines/data/tuned_gains.json", help="output JSON (written atomically)")
    p.add_argument("--n-trials", type=int, default=DEFAULT_N_TRIALS, help="objective evaluations per (contour, law)")
    p.add_argument("--seed", type=int, default=0, help="seed of the TPE sampler")
    p.add_argument("--contours", nargs="+", default=list(CONTOURS), choices=CONTOURS)
    p.add_argument("--laws", nargs="+", default=list(LAWS), choices=LAWS)
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.n_trials < 1:
        print("error: --n-trials must be at least 1", file=sys.stderr)
        return 2
    import pdilc_gym

    t0 = time.perf_counter()
    results: dict[str, dict] = {}
    for contour in args.contours:
        for law in args.laws:
            t = time.perf_counter()
            entry = tune(contour, law, args.n_trials, args.seed)
            results.setdefault(contour, {})[law] = entry
            print(f"{contour:8s} {law:5s} final RMS {entry['final_rms_um']:9.3f} µm "
                  f"(paper {entry['paper_final_rms_um']:9.3f} µm) in {time.perf_counter() - t:5.1f} s", file=sys.stderr)
    doc = {
        "schema": SCHEMA,
        "command": COMMAND if (args.n_trials, args.seed) == (DEFAULT_N_TRIALS, 0) else
        f"python -m baselines.tune --out {args.out} --n-trials {args.n_trials} --seed {args.seed}",
        "package_version": pdilc_gym.__version__,
        "git_commit": git_commit(),
        "git_dirty": git_dirty(),
        "method": {
            "sampler": "optuna.samplers.TPESampler(multivariate=True, seed=SEED)",
            "optuna_version": __import__("optuna").__version__,
            "n_trials_per_combination": args.n_trials,
            "seed": args.seed,
            "first_candidate": "Table 1 gains of the (contour, law)",
            "search_space": {k: list(v) for k, v in SEARCH_SPACE.items()},
            "per_axis": True,
            "objective": (f"contour RMS [um] of the last of {TRIALS} learning trials of "
                          "pdilc_gym.ilc.run_ilc (nominal noise-free stage, default Q-filter, lead 1); "
                          f"divergence or any trial's RMS > {DIVERGENCE_FACTOR:g} x trial 0 = +inf"),
            "trials": TRIALS,
            "q_filter": QFilter().label(),
            "lead": 1,
        },
        "elapsed_s": round(time.perf_counter() - t0, 1),
        "results": results,
    }
    atomic_write_text(args.out, dumps_compact(doc))
    print(f"wrote {args.out} in {doc['elapsed_s']} s", file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
