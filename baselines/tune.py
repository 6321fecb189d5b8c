"""The searches behind the ``tuned-*`` baselines: the best fixed settings per contour and law.

``python -m pdilc_gym.baselines.tune`` (``--space fixed``, about 10 s) regenerates
``baselines/data/tuned_gains.json``; ``--space extended`` and ``--space robust`` regenerate
``baselines/data/tuned_extended.json`` and ``baselines/data/tuned_robust.json``. The default
output is the file the policies read (next to this module, whatever the working directory).

Search spaces
-------------
For each contour in ``sector``, ``parabola`` and each law in ``pdilc``, ``ccilc``, ``tdilc``:
one fixed setting for a whole run. The gains are *per axis* (x and y independent, since the two
plants differ), over the environment's action ranges
(:data:`pdilc_gym.envs.features.GAIN_RANGE_SETS`, ``--gain-ranges``): with ``standard`` (default)
``kp`` in [0, 3.2], ``ki`` in [0, 1.6], ``kd`` in [0, 0.05] on each axis, and for CCILC ``kp_c``
in [0, 4], ``kd_c`` in [0, 2]; ``wide`` (``PDILCBench-v1``) has ``kp`` in [0, 6.4]. The wide
searches write ``tuned_gains_wide.json``, ``tuned_extended_wide.json`` and ``tuned_robust_wide.json``
(:func:`pdilc_gym.baselines.policies.tuned_path`), which the ``tuned-*`` policies read in envs
made with ``gain_ranges="wide"``. A wide search has the standard-ranges result of its space among
its first candidates, so it is never worse on its objective than the standard one. Every candidate's
gains are first snapped to what the float32 action can express (through
:class:`~pdilc_gym.envs.features.ActionMap`), so the stored gains are exactly those the
environment applies.

* ``fixed`` (``tuned-fixed``): gains only; lead 1 and the default Q-filter (zero-phase
  Butterworth, order 3, :data:`~pdilc_gym.qfilters.DEFAULT_Q_CUTOFF_HZ`), as ``action_set="gains"``.
  Budget 100 trials; Table 1's gains are the first candidate.
* ``extended`` (``tuned-extended``): the gains, the lead (integer, 0 to :data:`MAX_LEAD` samples)
  and the Butterworth cutoff (the env's log grid of 1/32 decade, 0.0955 to 5 Hz), the
  parameters of ``action_set="gains+filter"``. Budget 150 trials; the first candidates are the
  ``fixed`` result (lead 1, default cutoff) and kp = 3 on both axes at lead 100, 2 Hz.
* ``robust`` (``tuned-robust``): the ``extended`` space, objective averaged over
  :data:`ROBUST_DRAWS` perturbed stages (see below). Budget 150 trials, the same first candidates
  and the ``extended`` result (so it is never worse than ``tuned-extended`` on this objective).

Objective
---------
The contour RMS [µm] of the last trial of :func:`pdilc_gym.ilc.run_ilc` with 20 learning trials
(the environment's default ``max_trials``) on the nominal noise-free stage (seed 0): the physics
core the environment steps. A run that diverges by the project's rule
(:func:`pdilc_gym.divergence.is_diverged` on any trial: non-finite or absurd feedforward, or a
contour RMS above 10 x trial 0's) scores +inf. For ``robust``: the mean over the draws ``seed =
0 .. ROBUST_DRAWS - 1`` of the final RMS on a stage with :data:`ROBUST_STAGE` (plant perturbation
0.2, encoder 0.5 µm, noise 0.5 µm), +inf when any draw diverges.

Search
------
Optuna's TPE sampler (multivariate, seeded) with a budget of ``--n-trials`` objective
evaluations per (contour, law); the searches are independent (each its own seeded sampler), so
``--ray`` runs them as parallel Ray tasks (:func:`search`) with the same results. The output JSON
holds the setting, its action (gains part), the objective, the comparison values, the budget, the
seed, the wall time, the package version, the git commit and the command.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from pdilc_gym import _ray
from pdilc_gym._argparse import ArgumentParser, int_arg, interrupted, sigterm_as_interrupt
from pdilc_gym._io import OutputLocationError, atomic_write_text, check_output_dir, dumps_compact, git_commit, git_dirty
from pdilc_gym.baselines.policies import tuned_path
from pdilc_gym.divergence import DIVERGENCE_FACTOR
from pdilc_gym.envs.features import GAIN_RANGE_SETS, LEAD_MAX_SAMPLES, Q_CUTOFF_GRID_HZ, ActionMap, gain_range_set
from pdilc_gym.ilc import run_ilc
from pdilc_gym.laws import DEFAULT_LEAD_SAMPLES, gain_names, paper_gains
from pdilc_gym.qfilters import DEFAULT_Q_CUTOFF_HZ, QFilter
from pdilc_gym.stage import StageConfig

__all__ = ["main", "search", "tune", "tune_extended", "objective", "objective_extended", "SEARCH_SPACE", "CONTOURS", "LAWS",
           "DEFAULT_N_TRIALS", "TRIALS", "COMMAND", "SPACES", "DATA_DIR", "DEFAULT_OUT", "default_out",
           "search_space", "MAX_LEAD", "MAX_SEED",
           "CUTOFF_RANGE_HZ", "ROBUST_DRAWS", "ROBUST_STAGE", "DIVERGENCE_FACTOR",
           "git_commit", "git_dirty", "atomic_write_text", "dumps_compact"]

#: Contours and laws searched.
CONTOURS = ("sector", "parabola")
LAWS = ("pdilc", "ccilc", "tdilc")
#: Learning trials per run (the environment's default ``max_trials``).
TRIALS = 20
#: Objective evaluations per (contour, law) of the ``fixed`` space.
DEFAULT_N_TRIALS = 100
#: The search spaces and their budgets (objective evaluations per contour x law).
SPACES = {"fixed": 100, "extended": 150, "robust": 150}
#: Where the data files live (the package's ``data`` folder, read by :mod:`pdilc_gym.baselines.policies`).
DATA_DIR = Path(__file__).resolve().parent / "data"
#: Default output per space (standard gain ranges; :func:`default_out` for the others).
DEFAULT_OUT = {space: tuned_path(space) for space in ("fixed", "extended", "robust")}
#: The default output of a (space, gain ranges): the file the ``tuned-*`` policies read, the same function.
default_out = tuned_path
#: The command that regenerates ``baselines/data/tuned_gains.json``.
COMMAND = "python -m pdilc_gym.baselines.tune --out baselines/data/tuned_gains.json"
SCHEMA = "pdilc-gym/tuned-gains/1"
SCHEMA_EXTENDED = "pdilc-gym/tuned-extended/1"
#: Lead [samples] searched by ``extended`` / ``robust``: 0 to this (1.5 s at Ts = 5 ms), the env's range.
MAX_LEAD = LEAD_MAX_SAMPLES
#: Butterworth cutoffs [Hz] searched by ``extended`` / ``robust``: the env's log grid (1/32 decade), so
#: that every tuned setting is an action of ``action_set="gains+filter"``.
CUTOFF_GRID_HZ = Q_CUTOFF_GRID_HZ
CUTOFF_RANGE_HZ = (float(Q_CUTOFF_GRID_HZ[0]), float(Q_CUTOFF_GRID_HZ[-1]))
#: Largest ``--seed``: the TPE sampler seeds numpy's legacy generator, which takes 0 .. 2**32 - 1.
MAX_SEED = 2**32 - 1

#: Plant draws of the ``robust`` objective (seeds 0 .. ROBUST_DRAWS - 1).
ROBUST_DRAWS = 5
#: Stage options of the ``robust`` objective.
ROBUST_STAGE = {"plant_perturbation": 0.2, "encoder_resolution_um": 0.5, "noise_std_um": 0.5}


def search_space(gain_ranges: str = "standard") -> dict[str, tuple[float, float]]:
    """Search interval [low, high] per gain: the env's action ranges of ``gain_ranges``."""
    return {name: (0.0, hi) for name, hi in gain_range_set(gain_ranges).items()}


#: Search interval [low, high] per gain of the standard ranges.
SEARCH_SPACE: dict[str, tuple[float, float]] = search_space()


def _snap(gains: dict[str, float], law: str, gain_ranges: str = "standard") -> dict[str, float]:
    """The gains the env applies for the float32 action of ``gains``."""
    m = ActionMap(law, gain_ranges=gain_ranges)
    return m.action_to_gains(m.gains_to_action(gains))


def objective(contour: str, law: str, gains: dict[str, float], trials: int = TRIALS) -> tuple[float, list[float]]:
    """Final contour RMS [µm] (+inf when diverged) and the whole curve of one ``fixed``-space run."""
    return objective_extended(contour, law, gains, 1, DEFAULT_Q_CUTOFF_HZ, trials)


def objective_extended(contour: str, law: str, gains: dict[str, float], lead: int, cutoff_hz: float,
                       trials: int = TRIALS, stage: dict[str, float] | None = None,
                       seed: int = 0) -> tuple[float, list[float]]:
    """Final contour RMS [µm] (+inf when diverged) and the curve of one run at ``lead``, ``cutoff_hz``.

    ``stage``: :class:`~pdilc_gym.stage.StageConfig` options (default: the nominal noise-free stage).
    """
    cfg = StageConfig(**stage) if stage else None
    curve = run_ilc(contour, law, gains, trials=trials, q_filter=QFilter("butter", float(cutoff_hz)),
                    lead=int(lead), stage_config=cfg, seed=seed)
    rms = [float(v) for v in curve.contour_rms_um]
    return (math.inf if curve.diverged else rms[-1]), rms  # run_ilc stops at the divergence rule


def robust_objective(contour: str, law: str, gains: dict[str, float], lead: int, cutoff_hz: float,
                     trials: int = TRIALS, draws: int = ROBUST_DRAWS) -> tuple[float, list[float]]:
    """Mean final RMS [µm] over ``draws`` perturbed stages (+inf if any diverges), and each draw's."""
    finals = []
    for seed in range(draws):
        value, _ = objective_extended(contour, law, gains, lead, cutoff_hz, trials, ROBUST_STAGE, seed)
        finals.append(value)
        if not math.isfinite(value):
            return math.inf, finals
    return float(np.mean(finals)), finals


class _QuietInterrupt:
    """A filter of Optuna's logger: drops its two warnings about a trial that an interrupt stopped (the first
    with the KeyboardInterrupt's traceback); the tuner's one ``interrupted: ...`` line says what happened."""

    def __init__(self) -> None:
        self.stopped: str | None = None  # "Trial <n> " of the interrupted trial

    def filter(self, record) -> bool:
        text = str(record.msg)
        exc = record.exc_info[0] if record.exc_info else None
        if exc is not None and issubclass(exc, KeyboardInterrupt) or "error: KeyboardInterrupt" in text:
            self.stopped = " ".join(text.split()[:2]) + " "
            return False
        follow_up = self.stopped is not None and text.startswith(self.stopped) and "failed with value" in text
        self.stopped = None  # (the follow-up comes right after its trial's first warning)
        return not follow_up


def _study(seed: int):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    for handler in logging.getLogger("optuna").handlers:  # (the records come from its child loggers: a handler's filter)
        if not any(isinstance(f, _QuietInterrupt) for f in handler.filters):
            handler.addFilter(_QuietInterrupt())
    sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True)
    return optuna.create_study(direction="minimize", sampler=sampler)


def tune(contour: str, law: str, n_trials: int = DEFAULT_N_TRIALS, seed: int = 0, trials: int = TRIALS,
         gain_ranges: str = "standard", standard: dict[str, dict] | None = None) -> dict:
    """Run the seeded TPE search of the ``fixed`` space for one (contour, law); its JSON entry.

    ``standard``: the ``results`` of the standard-ranges file of the space; for a wider search its
    setting is the second candidate (the wider space holds it, so the result is never worse)."""
    names = gain_names(law)
    space = search_space(gain_ranges)
    paper = paper_gains(contour, law)
    n_div = 0

    def fn(trial) -> float:
        nonlocal n_div
        g = {n: trial.suggest_float(n, *space[n]) for n in names}
        value, _ = objective(contour, law, _snap(g, law, gain_ranges), trials)
        n_div += not math.isfinite(value)
        return value

    study = _study(seed)
    study.enqueue_trial(paper)
    if standard and law in standard.get(contour, {}):
        study.enqueue_trial(dict(standard[contour][law]["gains"]))
    study.optimize(fn, n_trials=n_trials)
    best = _snap(dict(study.best_params), law, gain_ranges)
    value, curve = objective(contour, law, best, trials)
    paper_value, paper_curve = objective(contour, law, paper, trials)
    return {
        "gains": best,
        "action": [float(a) for a in ActionMap(law, gain_ranges=gain_ranges).gains_to_action(best)],
        "final_rms_um": value,
        "reduction_pct": 100.0 * (1.0 - value / curve[0]),
        "contour_rms_um": curve,
        "best_trial": int(study.best_trial.number),
        "n_diverged": int(n_div),
        "paper_gains": paper,
        "paper_final_rms_um": paper_value,
    }


def _cutoff_index(value: float) -> int:
    """Index of the grid cutoff nearest to ``value`` [Hz] on the log scale."""
    return int(np.argmin(np.abs(np.log(CUTOFF_GRID_HZ) - math.log(float(value)))))


def _first_candidates(contour: str, law: str, fixed: dict[str, dict] | None,
                      extended: dict[str, dict] | None = None,
                      standard: dict[str, dict] | None = None) -> list[dict[str, Any]]:
    names = gain_names(law)
    start = dict(fixed[contour][law]["gains"]) if fixed and law in fixed.get(contour, {}) else paper_gains(contour, law)
    issue9 = {n: (3.0 if n in ("kp_x", "kp_y") else 0.0) for n in names}
    out = [dict(start, lead=DEFAULT_LEAD_SAMPLES, q_cutoff_index=_cutoff_index(DEFAULT_Q_CUTOFF_HZ)),
           dict(issue9, lead=100, q_cutoff_index=_cutoff_index(2.0))]
    for data in (extended, standard):
        if data and law in data.get(contour, {}):
            e = data[contour][law]
            out.append(dict(e["gains"], lead=int(e["lead"]), q_cutoff_index=_cutoff_index(e["q_cutoff_hz"])))
    return out


def tune_extended(contour: str, law: str, n_trials: int, seed: int = 0, robust: bool = False,
                  trials: int = TRIALS, fixed: dict[str, dict] | None = None,
                  extended: dict[str, dict] | None = None, gain_ranges: str = "standard",
                  standard: dict[str, dict] | None = None) -> dict:
    """Seeded TPE search over gains, lead and cutoff for one (contour, law); its JSON entry.

    ``robust``: the objective is :func:`robust_objective` instead of the nominal run's final RMS.
    ``fixed``: the ``results`` of ``tuned_gains.json`` (their gains are the first candidate);
    ``extended``: those of ``tuned_extended.json`` (a candidate of the robust search);
    ``standard``: those of the space's standard-ranges file (a candidate of a wider search, which
    is then never worse on its objective).
    """
    names = gain_names(law)
    space = search_space(gain_ranges)
    counts = {"diverged": 0, "failed": 0}

    def evaluate(g: dict[str, float], lead: int, cut: float) -> tuple[float, list[float]]:
        if robust:
            return robust_objective(contour, law, g, lead, cut, trials)
        return objective_extended(contour, law, g, lead, cut, trials)

    def fn(trial) -> float:
        g = _snap({n: trial.suggest_float(n, *space[n]) for n in names}, law, gain_ranges)
        lead = trial.suggest_int("lead", 0, MAX_LEAD)
        cut = float(CUTOFF_GRID_HZ[trial.suggest_int("q_cutoff_index", 0, CUTOFF_GRID_HZ.size - 1)])
        try:
            value, _ = evaluate(g, lead, cut)
        except (RuntimeError, FloatingPointError) as exc:  # a numerically unsound filter setting
            counts["failed"] += 1
            trial.set_user_attr("error", f"{type(exc).__name__}: {exc}")
            return math.inf
        counts["diverged"] += not math.isfinite(value)
        return value

    study = _study(seed)
    for cand in _first_candidates(contour, law, fixed, extended if robust else None, standard):
        study.enqueue_trial(cand)
    study.optimize(fn, n_trials=n_trials)
    params = dict(study.best_params)
    lead, cut = int(params.pop("lead")), float(CUTOFF_GRID_HZ[int(params.pop("q_cutoff_index"))])
    best = _snap(params, law, gain_ranges)
    nominal, curve = objective_extended(contour, law, best, lead, cut, trials)
    robust_mean, draws = robust_objective(contour, law, best, lead, cut, trials)
    return {
        "gains": best,
        "lead": lead,
        "q_cutoff_hz": cut,
        "gains_action": [float(a) for a in ActionMap(law, gain_ranges=gain_ranges).gains_to_action(best)],
        "objective": float(study.best_value),
        "final_rms_um": nominal,
        "reduction_pct": 100.0 * (1.0 - nominal / curve[0]) if math.isfinite(nominal) else None,
        "contour_rms_um": curve,
        "robust_mean_final_rms_um": robust_mean,
        "robust_final_rms_um": draws,
        "best_trial": int(study.best_trial.number),
        "n_diverged": int(counts["diverged"]),
        "n_failed": int(counts["failed"]),
    }


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="python -m pdilc_gym.baselines.tune", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--space", choices=tuple(SPACES), default="fixed",
                   help="fixed: gains (tuned-fixed); extended: gains, lead, cutoff (tuned-extended); "
                        "robust: extended, mean over perturbed plants (tuned-robust)")
    p.add_argument("--out", help="output JSON (written atomically); default: the file the policies read, "
                                 "baselines/data/tuned_{gains,extended,robust}.json inside the package")
    p.add_argument("--n-trials", type=int_arg, help="objective evaluations per (contour, law); default 100 (fixed), "
                                                "150 (extended, robust)")
    p.add_argument("--seed", type=int_arg, default=0, help=f"seed of the TPE sampler, 0 to {MAX_SEED:,} (default 0)")
    p.add_argument("--gain-ranges", choices=tuple(GAIN_RANGE_SETS), default="standard",
                   help="the env's gain ranges searched (default standard; wide: PDILCBench-v1's, written to "
                        "baselines/data/tuned_*_wide.json)")
    p.add_argument("--contours", nargs="+", default=list(CONTOURS), choices=CONTOURS)
    p.add_argument("--laws", nargs="+", default=list(LAWS), choices=LAWS)
    p.add_argument("--ray", action="store_true",
                   help="run the (contour, law) searches as parallel Ray tasks (each its own seeded sampler, so "
                        "the same results as a local run): start a local Ray, or join the cluster named by "
                        f"RAY_ADDRESS or --ray-address (needs the ray extra: {_ray.extra_hint('ray')})")
    p.add_argument("--ray-address", metavar="ADDRESS",
                   help="the Ray cluster to join with --ray (default: RAY_ADDRESS, else a local Ray is started)")
    return p


def _command(args, n_trials: int) -> str:
    """The command line that regenerates the file (defaults left out)."""
    ranges = args.gain_ranges
    is_default_out = args.out is None or Path(args.out).resolve() == tuned_path(args.space, ranges).resolve()
    default_sel = (tuple(args.contours), tuple(args.laws)) == (CONTOURS, LAWS)
    if (args.space == "fixed" and ranges == "standard" and is_default_out and default_sel
            and (n_trials, args.seed) == (DEFAULT_N_TRIALS, 0)):
        return COMMAND
    cmd = "python -m pdilc_gym.baselines.tune" + ("" if args.space == "fixed" else f" --space {args.space}")
    cmd += "" if ranges == "standard" else f" --gain-ranges {ranges}"
    cmd += "" if is_default_out else f" --out {args.out}"
    cmd += "" if n_trials == SPACES[args.space] else f" --n-trials {n_trials}"
    cmd += "" if args.seed == 0 else f" --seed {args.seed}"
    cmd += "" if tuple(args.contours) == CONTOURS else " --contours " + " ".join(args.contours)
    cmd += "" if tuple(args.laws) == LAWS else " --laws " + " ".join(args.laws)
    return cmd


def _method_fixed(n_trials: int, seed: int, gain_ranges: str = "standard") -> dict[str, Any]:
    return {
        "sampler": "optuna.samplers.TPESampler(multivariate=True, seed=SEED)",
        "optuna_version": __import__("optuna").__version__,
        "n_trials_per_combination": n_trials,
        "seed": seed,
        "first_candidate": "Table 1 gains of the (contour, law)"
        + ("" if gain_ranges == "standard" else ", then the tuned-fixed gains of the standard ranges"),
        "search_space": {k: list(v) for k, v in search_space(gain_ranges).items()},
        "per_axis": True,
        "objective": (f"contour RMS [um] of the last of {TRIALS} learning trials of "
                      "pdilc_gym.ilc.run_ilc (nominal noise-free stage, default Q-filter, lead 1); "
                      f"divergence or any trial's RMS > {DIVERGENCE_FACTOR:g} x trial 0 = +inf"),
        "trials": TRIALS,
        "q_filter": QFilter().label(),
        "lead": 1,
    }


def _method_extended(space: str, n_trials: int, seed: int, gain_ranges: str = "standard") -> dict[str, Any]:
    robust = space == "robust"
    nominal = (f"contour RMS [um] of the last of {TRIALS} learning trials of pdilc_gym.ilc.run_ilc with "
               "q_filter=QFilter('butter', q_cutoff_hz) (order 3, zero-phase) and the lead")
    return {
        "sampler": "optuna.samplers.TPESampler(multivariate=True, seed=SEED)",
        "optuna_version": __import__("optuna").__version__,
        "n_trials_per_combination": n_trials,
        "seed": seed,
        "first_candidates": [f"tuned-fixed gains (baselines/data/{tuned_path('fixed', gain_ranges).name}), lead 1, "
                             f"{DEFAULT_Q_CUTOFF_HZ:g} Hz", "kp_x = kp_y = 3, other gains 0, lead 100, 2 Hz"]
        + ([f"the tuned-extended setting (baselines/data/{tuned_path('extended', gain_ranges).name})"]
           if robust else [])
        + ([f"the standard-ranges setting (baselines/data/{tuned_path(space).name})"]
           if gain_ranges != "standard" else []),
        "search_space": dict({k: list(v) for k, v in search_space(gain_ranges).items()}, lead=[0, MAX_LEAD],
                             q_cutoff_hz=list(CUTOFF_RANGE_HZ)),
        "lead_integer": True,
        "q_cutoff_grid": "the env's gains+filter grid, 0.5 * 10**(k / 32) Hz (pdilc_gym.envs.features.Q_CUTOFF_GRID_HZ)",
        "per_axis": True,
        "objective": (f"mean over {ROBUST_DRAWS} stage draws (seed 0..{ROBUST_DRAWS - 1}, {ROBUST_STAGE}) of the "
                      + nominal + "; any draw diverged = +inf" if robust else
                      nominal + " on the nominal noise-free stage (seed 0); diverged = +inf")
        + f"; divergence: pdilc_gym.divergence.is_diverged (factor {DIVERGENCE_FACTOR:g}) on any trial",
        "robust_stage": dict(ROBUST_STAGE) if robust else None,
        "robust_draws": ROBUST_DRAWS if robust else None,
        "trials": TRIALS,
        "q_order": 3,
    }


def search(job: dict[str, Any]) -> tuple[dict, float]:
    """One (contour, law) search of :func:`main` (a pure function of ``job``, the unit of ``--ray``).

    ``job``: ``space`` (``fixed``, ``extended``, ``robust``), ``contour``, ``law``, ``n_trials``,
    ``seed``, optionally ``gain_ranges`` (default ``standard``), and for the extended spaces ``fixed``
    and ``extended`` (the first candidates' data, or ``None``). Returns the JSON entry and the wall time [s].
    """
    t = time.perf_counter()
    ranges = job.get("gain_ranges", "standard")
    if job["space"] == "fixed":
        entry = tune(job["contour"], job["law"], job["n_trials"], job["seed"], gain_ranges=ranges,
                     standard=job.get("standard"))
    else:
        entry = tune_extended(job["contour"], job["law"], job["n_trials"], job["seed"], robust=job["space"] == "robust",
                              fixed=job.get("fixed"), extended=job.get("extended"), gain_ranges=ranges,
                              standard=job.get("standard"))
    return entry, time.perf_counter() - t


def _line(job: dict[str, Any], entry: dict, elapsed_s: float) -> str:
    if job["space"] == "fixed":
        extra = f"(paper {entry['paper_final_rms_um']:9.3f} µm)"
    else:
        extra = (f"lead {entry['lead']:3d}, {entry['q_cutoff_hz']:.4g} Hz, "
                 f"robust mean {entry['robust_mean_final_rms_um']:9.3f} µm")
    return f"{job['contour']:8s} {job['law']:5s} final RMS {entry['final_rms_um']:9.3f} µm {extra} in {elapsed_s:5.1f} s"


def _packaged_results(space: str, gain_ranges: str = "standard") -> dict[str, dict] | None:
    """The ``results`` of the packaged data file of ``space`` (:func:`tuned_path`), None if there is none yet."""
    path = tuned_path(space, gain_ranges)
    return json.loads(path.read_text())["results"] if path.is_file() else None


def _argument_problem(args: argparse.Namespace, n_trials: int) -> str | None:
    """What is wrong with the options or the installation for this search (None: nothing)."""
    if n_trials < 1:
        return "--n-trials must be at least 1"
    if not 0 <= args.seed <= MAX_SEED:  # numpy's seeding (the TPE sampler's) takes no other
        return f"--seed must be from 0 to {MAX_SEED} (2**32 - 1), got {args.seed}"
    if args.ray_address is not None and not args.ray:
        return "--ray-address needs --ray"
    if args.ray and not _ray.available():
        return _ray.RAY_MISSING
    try:  # (it crashed at the first search without it)
        import optuna  # noqa: F401
    except ModuleNotFoundError:
        return f"the tuner needs the tune extra (optuna): {_ray.extra_hint('tune')}"
    return None


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit code."""
    args = _parser().parse_args(argv)
    n_trials = SPACES[args.space] if args.n_trials is None else args.n_trials
    problem = _argument_problem(args, n_trials)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    ranges = args.gain_ranges
    out = Path(args.out) if args.out is not None else tuned_path(args.space, ranges)
    if out.is_dir():
        print(f"error: --out {str(out)!r} is a directory; give the path of the JSON file to write, e.g. "
              f"{str(out / 'tuned.json')!r}", file=sys.stderr)
        return 2
    if out.parent.exists() and not out.parent.is_dir():
        print(f"error: --out {str(out)!r} is under the file {str(out.parent)!r}, not in a directory", file=sys.stderr)
        return 2
    try:  # a folder deeper under a file, or one that cannot be written: before the search, not after it
        check_output_dir(out.parent, "--out (its folder)")
    except OutputLocationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    import pdilc_gym

    fixed = _packaged_results("fixed", ranges) if args.space != "fixed" else None
    extended = _packaged_results("extended", ranges) if args.space == "robust" else None
    # a wider search starts from the standard-ranges result (the wider space holds it)
    standard = _packaged_results(args.space) if ranges != "standard" else None
    try:
        with sigterm_as_interrupt():
            t0 = time.perf_counter()
            jobs = [{"space": args.space, "contour": contour, "law": law, "n_trials": n_trials, "seed": args.seed,
                     "gain_ranges": ranges, "fixed": fixed, "extended": extended, "standard": standard}
                    for contour in args.contours for law in args.laws]

            def report(i: int, result: tuple[dict, float]) -> None:
                print(_line(jobs[i], *result), file=sys.stderr)

            if args.ray:  # the searches as parallel Ray tasks, reported as they finish, collected in job order
                done = _ray.map_jobs(search, jobs, address=args.ray_address, on_result=report)
            else:
                done = []
                for i, job in enumerate(jobs):
                    done.append(search(job))
                    report(i, done[-1])
            results: dict[str, dict] = {}
            for job, (entry, _) in zip(jobs, done):
                results.setdefault(job["contour"], {})[job["law"]] = entry
            doc = {
                "schema": SCHEMA if args.space == "fixed" else SCHEMA_EXTENDED,
                "space": args.space,
                "command": _command(args, n_trials),
                "package_version": pdilc_gym.__version__,
                "git_commit": git_commit(),
                "git_dirty": git_dirty(),
                "method": _method_fixed(n_trials, args.seed, ranges) if args.space == "fixed" else
                _method_extended(args.space, n_trials, args.seed, ranges),
                "elapsed_s": round(time.perf_counter() - t0, 1),
                "results": results,
            }
            if args.space == "fixed":
                del doc["space"]  # the tuned_gains.json layout of before
            if ranges != "standard":
                doc["gain_ranges"] = ranges  # absent: standard (the files of before)
            atomic_write_text(out, dumps_compact(doc))
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: the results file is written whole at the end, or not at all
        return interrupted(f"{out} was not written (it holds what it held before this run); the searches of this run are lost")
    print(f"wrote {out} in {doc['elapsed_s']} s", file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
