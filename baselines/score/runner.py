"""The scorer's runner: one job per (policy, contour, law, seed), episodes and failures isolated.

:func:`score` builds the jobs, runs them (in-process or in worker processes), and returns the
``scores.json`` document (:mod:`pdilc_gym.baselines.score.schema`); :func:`run_job` runs one and never
raises: a failing run is a record with status ``failed`` and its error.
"""

from __future__ import annotations

import contextlib
import math
import os
import platform
import sys
import time
import traceback
import zlib
from collections import Counter
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from datetime import datetime, timezone
from typing import Any

import numpy as np

from pdilc_gym import _ray
from pdilc_gym._io import finite as _finite
from pdilc_gym._io import git_commit, git_dirty
from pdilc_gym._io import json_safe as _json_safe
from pdilc_gym.baselines.model_loading import check_model_env_options, model_env_kwargs
from pdilc_gym.baselines.models import split_model_name
from pdilc_gym.baselines.policies import BASELINES, BUILTIN, POLICIES, is_model_path, make_policy, model_laws, supported_laws
from pdilc_gym.baselines.score.checks import (
    check_distinct,
    check_figure_names,
    check_held_out,
    check_seeds,
    check_trials,
    check_tuned_use,
)
from pdilc_gym.baselines.score.config import (
    DEFAULT_CONTOURS,
    DEFAULT_SEEDS,
    DEFAULT_TRIALS,
    ENV_ID,
    REFERENCE_NAME,
    REPO_ROOT,
    SCHEMA_ID,
    THRESHOLDS_PCT,
    check_workers,
)
from pdilc_gym.baselines.score.env_checks import check_tuned_entries
from pdilc_gym.baselines.score.summary import summarise
from pdilc_gym.divergence import DIVERGENCE_FACTOR, is_diverged
from pdilc_gym.laws import LAWS, LearningLaw, law_class, law_names

__all__ = ["score", "run_job", "make_env", "resolve_contour", "contour_label", "curve_metrics", "summarise",
           "check_args", "check_policies", "policy_kind", "model_action_sets", "policy_laws"]


def curve_metrics(rms: Sequence[float | None], diverged: bool,
                  thresholds: Sequence[float] = THRESHOLDS_PCT) -> dict[str, Any]:
    """Final RMS, reduction [%] and trials to 90/95/99 % (``thresholds``) of one curve (trial 0 first).

    >>> m = curve_metrics([100.0, 50.0, 9.0, 4.0, 0.5], diverged=False)
    >>> m["final_rms_um"], m["reduction_pct"], m["trials_to"]
    (0.5, 99.5, {'90': 2, '95': 3, '99': 4})
    >>> curve_metrics([100.0, 0.5, 0.05], False, thresholds=(99, 99.9))["trials_to"]
    {'99': 1, '99.9': 2}
    """
    r0 = _finite(rms[0]) if len(rms) else None
    trials_to: dict[str, int | None] = {}
    for p in thresholds:
        hit = None
        if r0 is not None:
            for j, v in enumerate(rms):
                v = _finite(v)
                if v is not None and v <= r0 * (1 - p / 100.0) and not (diverged and j == len(rms) - 1):
                    hit = j
                    break
        trials_to[str(p)] = hit
    final = None if diverged or not len(rms) else _finite(rms[-1])
    red = None if final is None or not r0 else 100.0 * (1.0 - final / r0)
    return {"final_rms_um": final, "reduction_pct": red, "trials_to": trials_to}


def resolve_contour(spec):
    """A ``--contours`` item to what ``gym.make`` takes: a registered name, a Contour (given, from a
    CSV file, or a procedural split spec such as ``test/smooth/007``). Names are read as
    :func:`~pdilc_gym.contours.make_contour` reads them (:func:`~pdilc_gym.contours.catalog.contour_key`), so a
    contour is reported, and its ``robust`` episodes seeded (:func:`episode_seed`), under one spelling.

    Raises ``ValueError`` listing the valid names for anything else.
    """
    from pdilc_gym.contours import CONTOURS, Contour
    from pdilc_gym.contours.catalog import contour_key
    from pdilc_gym.contours.files import from_csv_command_line

    if isinstance(spec, Contour):
        return spec
    # a name as make_contour reads it (" Sector", "TEST/arcs/007", "figure_eight"); a path (a pathlib.Path) as it is
    key = contour_key(spec) if isinstance(spec, str) else spec
    if key in CONTOURS:
        return key
    if os.path.isfile(spec):
        return from_csv_command_line(spec)
    if spec.lower().endswith(".csv"):
        raise ValueError(f"contour CSV file not found: {spec!r}")
    split = _split_contour(key)
    if split is not None:
        return split
    raise ValueError(f"unknown contour {spec!r}; valid: {', '.join(CONTOURS)}, a procedural contour "
                     "(test/<family>/<index>, validation/<family>/<index>; python -m pdilc_gym contours), "
                     "or a CSV file of x, y [mm]")


def _split_contour(spec: str):
    """A procedural contour named ``<split>/<family>/<index>`` (``test/mixed/1`` is ``test/mixed/001``, as for
    ``make_contour``; an index out of range is refused naming the range), None for any other name."""
    from pdilc_gym.contours.procedural import fixed_split_of, procedural_contour

    if not isinstance(spec, str) or os.path.exists(spec) or fixed_split_of(spec) is None:
        return None
    return procedural_contour(spec)


def contour_label(spec) -> str:
    """The name a contour is reported under."""
    c = resolve_contour(spec)
    return c if isinstance(c, str) else c.name


def law_env_options(law: str, env_options: Mapping[str, Any] | None) -> dict[str, Any]:
    """The env options of a run of ``law``: ``coupling`` (CCILC's coupling gains) for the laws it changes only."""
    uses = law in law_names() and law_class(law).uses_coupling
    return {k: v for k, v in dict(env_options or {}).items() if k != "coupling" or uses}


def make_env(contour: str, law: str, trials: int, env_options: Mapping[str, Any] | None = None):
    """``gym.make(ENV_ID, contour=..., law=..., max_trials=trials, **env_options)`` (:func:`law_env_options`)."""
    import gymnasium as gym

    import pdilc_gym  # noqa: F401  (registers the ids)

    return gym.make(ENV_ID, contour=resolve_contour(contour), law=law, max_trials=int(trials),
                    **law_env_options(law, env_options))


def policy_kind(name: str) -> str:
    """``reference``, ``baseline``, ``registered`` (added with register_policy) or ``model``."""
    if name == REFERENCE_NAME:
        return "reference"
    if name in BASELINES or name in BUILTIN:
        return "baseline"
    if name in POLICIES:
        return "registered"
    return "model"


def _final_path(env) -> np.ndarray | None:
    """True positions (2, N) [mm] of the env's last trial, for the path plot only (never for scores)."""
    try:
        _, pos, _, _ = env.unwrapped._episodes.render_data(0)
        return np.asarray(pos, dtype=float)
    except Exception:  # noqa: BLE001 - an env without this hook just gets no path plot
        return None


def _empty_record(job: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "policy": job["policy"], "kind": policy_kind(job["policy"]), "contour": job["contour_label"],
        "law": job["law"], "seed": int(job["seed"]), "reset_seed": int(job.get("reset_seed", job["seed"])),
        "status": "failed", "error": None,
        "contour_rms_um": [], "axis_rms_um": [], "max_contour_error_um": [], "gain_names": [],
        "gains_per_trial": [], "final_rms_um": None, "reduction_pct": None, "trials_to": None,
        "trials_run": 0, "diverged": False, "env_spec_kwargs": None, "wall_s": 0.0,
    }


def run_job(job: Mapping[str, Any]) -> dict[str, Any]:
    """One scored episode (or the norm-optimal reference); never raises.

    ``job``: ``policy``, ``contour`` (the ``--contours`` item), ``contour_label``, ``law``, ``seed``,
    ``trials``, ``env_options``, ``capture_path``. Returns the record (see :data:`SCORES_SCHEMA`);
    with ``capture_path`` it also holds ``_path`` (arrays for the path plot, not written to JSON).
    """
    rec = _empty_record(job)
    t0 = time.perf_counter()
    try:
        if job["policy"] == REFERENCE_NAME:
            _run_reference(job, rec)
        else:
            _run_episode(job, rec)
        rec["status"] = "ok"
    except Exception as exc:  # noqa: BLE001 - a failing policy must not lose the other results
        rec["status"] = "failed"
        rec["error"] = f"{type(exc).__name__}: {exc}"
        rec["traceback"] = traceback.format_exc(limit=6)
    rec["wall_s"] = round(time.perf_counter() - t0, 4)
    rec.update(curve_metrics(rec["contour_rms_um"], rec["diverged"]) if rec["status"] == "ok" else {})
    return rec


def _run_episode(job: Mapping[str, Any], rec: dict[str, Any]) -> None:
    env = make_env(job["contour"], job["law"], job["trials"], job["env_options"])
    try:
        base = env.unwrapped
        cfg = getattr(base, "config", None)
        rec["env_spec_kwargs"] = _json_safe(cfg.to_kwargs() if cfg is not None else dict(env.spec.kwargs))
        rec["gain_names"] = list(getattr(base, "gain_names", ()))
        policy = make_policy(job["policy"], env, tuned=job.get("tuned"), trust_model=bool(job.get("trust_model")))
        obs, info = env.reset(seed=int(job.get("reset_seed", job["seed"])))
        _append_info(rec, info)
        path0 = _final_path(env) if job.get("capture_path") else None
        state, episode_start = None, np.ones((1,), dtype=bool)
        limit = int(job["trials"]) + 1
        terminated = truncated = False
        while not (terminated or truncated):
            action, state = policy.predict(obs, state=state, episode_start=episode_start, deterministic=True)
            episode_start = np.zeros((1,), dtype=bool)
            obs, _reward, terminated, truncated, info = env.step(action)  # the reward is never scored
            _append_info(rec, info)
            g = info.get("gains", {})
            rec["gains_per_trial"].append([_finite(g.get(n)) for n in rec["gain_names"]])
            rec["trials_run"] += 1
            if bool(info.get("diverged", False)):
                rec["diverged"] = True
            if rec["trials_run"] > limit:
                raise RuntimeError(f"the environment did not end the episode after {limit} steps")
        if job.get("capture_path"):
            pos = _final_path(env)
            if pos is not None and path0 is not None:
                rec["_path"] = _path_data(job["contour"], path0, pos)
    finally:
        env.close()


def _append_info(rec: dict[str, Any], info: Mapping[str, Any]) -> None:
    rec["contour_rms_um"].append(_finite(info["contour_rms_um"]))
    rec["axis_rms_um"].append([_finite(v) for v in np.ravel(info.get("axis_rms_um", [math.nan, math.nan]))])
    rec["max_contour_error_um"].append(_finite(info.get("max_contour_error_um")))


def _contour_object(spec):
    from pdilc_gym.contours import make_contour

    c = resolve_contour(spec)
    return make_contour(c) if isinstance(c, str) else c


def _path_data(spec: str, pos0: np.ndarray, pos: np.ndarray) -> dict[str, np.ndarray]:
    c = _contour_object(spec)
    return {
        "ref": np.stack([c.x_mm, c.y_mm]).astype(np.float32),
        "t": np.asarray(c.t_s, dtype=np.float32),
        "err0_um": (1e3 * c.contour_error_mm(pos0[0], pos0[1])).astype(np.float32),
        "err_um": (1e3 * c.contour_error_mm(pos[0], pos[1])).astype(np.float32),
    }


def _run_reference(job: Mapping[str, Any], rec: dict[str, Any]) -> None:
    """Norm-optimal ILC on the core with the env's stage options (no Q-filter: it converges monotonically)."""
    from gymnasium.utils import seeding

    from pdilc_gym.envs.config import EnvConfig
    from pdilc_gym.envs.episodes import episode_rngs
    from pdilc_gym.ilc import ILCBatch
    from pdilc_gym.normopt import NormOptimalLaw
    from pdilc_gym.qfilters import QFilter
    from pdilc_gym.stage import Stage

    opts = {k: v for k, v in dict(job["env_options"]).items()
            if k in ("noise_std_um", "encoder_resolution_um", "plant_perturbation", "saturation_v")}
    cfg = EnvConfig.from_kwargs(contour="sector", **opts)
    stage = Stage(cfg.stage_config)
    contour = _contour_object(job["contour"])
    batch = ILCBatch(stage, NormOptimalLaw(stage, contour.n_samples), contour, 1, QFilter("none"))
    # the policies' env at reset(seed=reset_seed): its np_random, then the episode's plant and noise draws
    plant_rng, rng = episode_rngs(seeding.np_random(int(job.get("reset_seed", job["seed"])))[0])
    plants = [stage.draw_plant(plant_rng)] if stage.config.plant_perturbation > 0 else None
    m = batch.reset(plants=plants, rng=rng)
    rec["env_spec_kwargs"] = None
    pos0 = np.array(m.position_mm[0])
    rms0 = float(m.contour_rms_um[0])
    rec["contour_rms_um"].append(_finite(rms0))
    rec["axis_rms_um"].append([_finite(v) for v in m.axis_rms_um[0]])
    rec["max_contour_error_um"].append(_finite(m.max_contour_error_um[0]))
    factor = float(job["env_options"].get("divergence_factor", DIVERGENCE_FACTOR))
    for _ in range(int(job["trials"])):
        m = batch.step(np.zeros((1, 0)), rng=rng)
        rec["trials_run"] += 1
        rec["gains_per_trial"].append([])
        rms = _finite(m.contour_rms_um[0])
        rec["contour_rms_um"].append(rms)
        rec["axis_rms_um"].append([_finite(v) for v in m.axis_rms_um[0]])
        rec["max_contour_error_um"].append(_finite(m.max_contour_error_um[0]))
        if is_diverged(math.nan if rms is None else rms, rms0, bool(m.finite[0]), factor):
            rec["diverged"] = True
            break
    if job.get("capture_path"):
        rec["_path"] = _path_data(job["contour"], pos0, np.array(m.position_mm[0]))


# ---------------------------------------------------------------------------- scoring
def model_action_sets(name: str, env_options: Mapping[str, Any]) -> dict[str, str]:
    """The laws a model file is scored on, each with its action set.

    A model with a training record (``config.json`` beside it, :func:`model_env_kwargs`) that names
    its ``law`` runs on that law only, with the record's ``action_set`` (none if ``action_set`` among
    the env options differs, or if the shape does not fit it). Without a record the action shape
    decides: with ``action_set`` among the env options only that set is tried; otherwise ``gains``
    first, then ``gains+filter`` (an 8-action PDILC model gets ``gains+filter``, a CCILC one ``gains``),
    so an 8-action model without a record may run on PDILC, TDILC and CCILC.
    """
    trained = model_env_kwargs(split_model_name(name)[1])
    if trained.get("law"):
        law, aset = str(trained["law"]), str(trained.get("action_set") or "gains")
        if str(env_options.get("action_set", aset)) != aset or law not in model_laws(name, aset):
            return {}
        return {law: aset}
    if "action_set" in env_options:
        aset = str(env_options["action_set"])
        return {law: aset for law in model_laws(name, aset)}
    out = {law: "gains" for law in model_laws(name, "gains")}
    for law in model_laws(name, "gains+filter"):
        out.setdefault(law, "gains+filter")
    return out


def _model_fit(name: str, env_options: Mapping[str, Any]) -> str:
    """Why a model file runs on the laws it runs on (the skip reason of the other laws)."""
    trained = model_env_kwargs(split_model_name(name)[1])
    sets = model_action_sets(name, env_options)
    if trained.get("law"):
        aset = trained.get("action_set") or "gains"
        return (f"the model was trained for {trained['law']} with action_set={aset!r} (its training record)"
                + ("" if sets else f"; this run asks for action_set={env_options.get('action_set')!r}"))
    if "action_set" in env_options:
        aset = env_options["action_set"]
        other = {a: model_laws(name, a) for a in ("gains", "gains+filter") if a != aset}
        elsewhere = "; ".join(f"it fits {', '.join(ls)} with action_set={a!r}" for a, ls in other.items() if ls)
        return (f"with action_set={aset!r} the model's action space fits {', '.join(sets) or 'no law'}"
                + (f" ({elsewhere})" if elsewhere else ""))
    return f"the model's action space fits {', '.join(sets) or 'no law'}"


def policy_laws(name: str, env_options: Mapping[str, Any]) -> tuple[str, ...]:
    """The laws a policy runs on: a baseline's supported laws, or a model file's (:func:`model_action_sets`)
    in :data:`LAWS` order."""
    if name not in POLICIES and is_model_path(name):
        sets = model_action_sets(name, env_options)
        return tuple(law for law in LAWS if law in sets)
    return supported_laws(name)


def check_policies(policies: Sequence[str], contours: Sequence[Any], laws: Sequence[str], seeds: Sequence[int],
                   trials: int, env_options: Mapping[str, Any], tuned: Sequence[str] = (),
                   trust_model: bool = False) -> None:
    """Everything about the policies that can be refused before any run (``ValueError``, one line):

    * a model file: readable as an SB3 zip, its ``algo:`` prefix (if any) the file's algorithm, its
      gain ranges the env's, its observation and action spaces those of the env of each law it runs on
      (:func:`pdilc_gym.baselines.model_loading.check_model_env`), and loadable as a run loads it
      (:func:`pdilc_gym.baselines.models.check_model_loads`);
    * ``tuned`` files: JSON data of :mod:`pdilc_gym.baselines.tune`, and every ``tuned-*`` policy has
      an entry for each (contour row, law) it will run;
    * at least one (policy, law, contour) runs; otherwise the reasons why none does.
    """
    from pdilc_gym.baselines.model_loading import check_model_env, detect_sb3_algo, read_model_data
    from pdilc_gym.baselines.models import check_model_trials
    from pdilc_gym.baselines.policies import TunedFixedPolicy

    ranges = str(env_options.get("gain_ranges", "standard"))
    check_tuned_use(policies, tuned, ranges)  # data files of the tuner, each read by a policy scored
    for name in policies:
        cls = POLICIES.get(name)
        if cls is not None and issubclass(cls, TunedFixedPolicy):
            check_tuned_entries(name, [contour_label(c) for c in contours], laws, tuned, ranges)
        if cls is not None or not is_model_path(name):
            continue
        prefix, file = split_model_name(name)
        try:
            data = read_model_data(file)
        except (OSError, ValueError, KeyError) as exc:
            raise ValueError(f"{file}: not a Stable-Baselines3 model zip ({type(exc).__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
        if prefix is not None and prefix != detect_sb3_algo(data) and not trust_model:
            raise ValueError(f"{name}: the file is a {detect_sb3_algo(data).upper()} model, not {prefix.upper()}; "
                             f"drop the prefix (the algorithm is read from the file) or use {detect_sb3_algo(data)}:")
        check_model_env_options(file, env_options)
        trained = model_env_kwargs(file)  # (the model's record, read once here)
        check_model_trials(file, trained.get("max_trials"), trials)
        check_held_out(file, trained, [contour_label(c) for c in contours])
        runs_on = {law: aset for law, aset in model_action_sets(name, env_options).items() if law in laws}
        for law, aset in runs_on.items():
            check_model_env(file, [law], {**dict(env_options), "action_set": aset}, trust=trust_model)
        if runs_on:  # one load, as a run will: the file itself is refused here
            law, aset = next(iter(runs_on.items()))
            _check_loads(name, law, trials, {**dict(env_options), "action_set": aset}, trust_model)
    jobs, na = _jobs(policies, contours, laws, seeds, trials, env_options, reference=False)
    if not jobs:
        reasons = "; ".join(dict.fromkeys(f"{n['policy']} ({n['law']}): {n['reason']}" for n in na))
        raise ValueError(f"nothing to score: {reasons or 'no policy applies'}")


def _check_loads(name: str, law: str, trials: int, env_options: Mapping[str, Any], trust_model: bool) -> None:
    from pdilc_gym.baselines.models import check_model_loads

    env = make_env("sector", law, trials, env_options)
    try:
        check_model_loads(name, env, trust_model)
    finally:
        env.close()


def _policy_env_options(name: str, env_options: Mapping[str, Any], law: str | None = None) -> dict[str, Any]:
    """The env options of a policy's runs: the user's, plus the action set the policy needs if unset
    (a model file's: the set whose shape is the model's for ``law``)."""
    opts = dict(env_options)
    need = getattr(POLICIES.get(name), "action_set", None)
    if need is None and law is not None and name not in POLICIES and is_model_path(name):
        need = model_action_sets(name, env_options).get(law)
    if need is not None and "action_set" not in opts:
        opts["action_set"] = need
    return opts


def _laws_refusing(contour, laws: Sequence[str]) -> dict[str, str]:
    """The laws that cannot learn on ``contour`` (e.g. PDILC where y is not a function of x), with why."""
    obj = _contour_object(contour)
    out = {}
    for law in laws:
        try:
            LearningLaw(law).check_contour(obj)
        except ValueError as exc:  # the law's own message, up to its first detail
            out[law] = str(exc).split(" on segment")[0].split(". ")[0]
    return out


def episode_seed(seed: int, contour_label: str) -> int:
    """The reset seed of a ``robust``-suite episode: one plant draw per (seed, contour), the same for
    every policy (a paired comparison), reproducible across processes (CRC-32 of the label, not ``hash``).

    >>> episode_seed(0, "test/arcs/007") == episode_seed(0, "test/arcs/007") != episode_seed(0, "test/arcs/008")
    True
    """
    return int(np.random.SeedSequence([int(seed), zlib.crc32(contour_label.encode())]).generate_state(1)[0])


def _jobs(policies, contours, laws, seeds, trials, env_options, reference,
          extra: Mapping[str, Any] | None = None, seed_per_contour: bool = False) -> tuple[list[dict], list[dict]]:
    jobs, na = [], []
    extra = dict(extra or {})
    labels = {c: contour_label(c) for c in contours}
    # per policy and law, once (a model's laws and action set read its zip and its training record)
    laws_of = {name: policy_laws(name, env_options) for name in policies}
    opts_of = {(name, law): _policy_env_options(name, env_options, law) for name in policies for law in laws_of[name]}
    for name in policies:
        ok_laws = laws_of[name]
        for law in laws:
            if law not in ok_laws:
                why = (_model_fit(name, env_options) if name not in POLICIES
                       else f"{name} applies to {', '.join(ok_laws)} only")
                na.append({"policy": name, "law": law, "reason": why})
    for c in contours:
        unusable = _laws_refusing(c, laws)
        for name in policies:
            for law in laws:
                if law not in laws_of[name]:
                    continue
                if law in unusable:
                    na.append({"policy": name, "law": law,
                               "reason": f"{law} cannot use the contour {labels[c]} ({unusable[law]})"})
                    continue
                for i, seed in enumerate(seeds):
                    jobs.append(dict(policy=name, contour=c, contour_label=labels[c], law=law, seed=int(seed),
                                     trials=int(trials), env_options=dict(opts_of[(name, law)]),
                                     capture_path=i == 0, **extra))
                    if seed_per_contour:
                        jobs[-1]["reset_seed"] = episode_seed(seed, labels[c])
        if reference:
            for i, seed in enumerate(seeds):
                jobs.append(dict(policy=REFERENCE_NAME, contour=c, contour_label=labels[c], law=REFERENCE_NAME,
                                 seed=int(seed), trials=int(trials), env_options=dict(env_options), capture_path=i == 0))
                if seed_per_contour:
                    jobs[-1]["reset_seed"] = episode_seed(seed, labels[c])
    return jobs, na


def score(policies: Sequence[str] = BASELINES, contours: Sequence[str] = DEFAULT_CONTOURS,
          laws: Sequence[str] | None = None, seeds: Sequence[int] = DEFAULT_SEEDS, trials: int = DEFAULT_TRIALS,
          env_options: Mapping[str, Any] | None = None, workers: int = 1, reference: bool = True,
          progress: bool = False, command: str = "pdilc_gym.baselines.score.score(...)", tuned: Sequence[str] = (),
          trust_model: bool = False, suite: str | None = None, ray: bool = False,
          ray_address: str | None = None) -> dict[str, Any]:
    """Run every (policy, contour, law, seed) and return the ``scores.json`` document.

    ``ray``: run the jobs as Ray tasks (:func:`pdilc_gym._ray.map_jobs`: a local Ray, or the
    cluster ``ray_address``, else ``RAY_ADDRESS``) instead of ``workers`` processes; the records
    are those of a local run.

    ``tuned``: data files of :mod:`pdilc_gym.baselines.tune` to use instead of the packaged ones (each
    replaces the file of its search space); ``trust_model``: load model files with full
    unpickling (runs code from the file). Path-plot data of the first seed's runs is returned
    under the private key ``_paths`` (removed before writing).
    """
    import pdilc_gym
    from pdilc_gym.laws import LAWS

    laws = list(LAWS if laws is None else laws)
    env_options = dict(env_options or {})
    check_args(policies, contours, laws, seeds, trials, workers)
    check_policies(policies, contours, laws, seeds, trials, env_options, tuned, trust_model)
    if ray:
        _ray.require()
    t0 = time.perf_counter()
    extra = {"tuned": [str(t) for t in tuned], "trust_model": bool(trust_model)}
    jobs, na = _jobs(policies, contours, laws, seeds, trials, env_options, reference, extra,
                     seed_per_contour=suite == "robust")
    results: list[dict | None] = [None] * len(jobs)
    _run_all(jobs, results, workers, progress, ray_address if ray else False)
    records = [r for r in results if r is not None]
    paths = {}
    for r in records:
        p = r.pop("_path", None)
        if p is not None:
            paths[(r["contour"], r["policy"], r["law"])] = p
    import gymnasium
    import scipy

    doc = {
        "schema": SCHEMA_ID,
        "package_version": pdilc_gym.__version__,
        "git_commit": git_commit(REPO_ROOT),
        "git_dirty": git_dirty(REPO_ROOT),
        "command": command,
        "env_id": ENV_ID,
        "created_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "elapsed_s": round(time.perf_counter() - t0, 2),
        "versions": {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
                     "gymnasium": gymnasium.__version__},
        "config": {
            "policies": list(policies), "contours": [contour_label(c) for c in contours], "laws": laws,
            "trials": int(trials), "seeds": [int(s) for s in seeds], "env_options": _json_safe(env_options),
            "workers": int(workers), "ray": bool(ray), "reference": bool(reference), "suite": suite,
            "tuned": ", ".join(str(t) for t in tuned) or None,
        },
        "thresholds_pct": list(THRESHOLDS_PCT),
        "records": _json_safe(records),
        "not_applicable": na,
        "summary": _json_safe(summarise(records)),
    }
    doc["_paths"] = paths
    return doc


def _failed(job: Mapping[str, Any], exc: BaseException) -> dict[str, Any]:
    """The record of a job whose worker failed (e.g. died) outside :func:`run_job`."""
    rec = _empty_record(job)
    rec["error"] = f"{type(exc).__name__}: {exc}"
    return rec


def _run_all(jobs: Sequence[dict], results: list, workers: int, progress: bool,
             ray_address: str | None | bool = False) -> None:
    """Run ``jobs`` into ``results`` (same order), in-process, in ``workers`` processes, or as Ray
    tasks (``ray_address`` not ``False``: ``None`` for a local Ray or ``RAY_ADDRESS``)."""
    bar = _progress(len(jobs), progress)
    try:
        if ray_address is not False:
            results[:] = _ray.map_jobs(run_job, jobs, address=ray_address or None,
                                       on_result=lambda i, r: bar.update(1),
                                       on_error=lambda i, exc: _failed(jobs[i], exc))
            return
        if workers <= 1:
            for i, job in enumerate(jobs):
                bar.set_postfix_str(f"{job['policy']} {job['contour_label']} {job['law']} s{job['seed']}", refresh=False)
                results[i] = run_job(job)
                bar.update(1)
            return
        # the norm-optimal reference is the slowest job (its lifted gain matrix): start it first
        order = sorted(range(len(jobs)), key=lambda i: jobs[i]["policy"] != REFERENCE_NAME)
        with _torch_single_thread():  # before the fork: a forked worker hung in torch's OpenMP pool
            pool = ProcessPoolExecutor(max_workers=min(int(workers), len(jobs)))  # no idle processes
            try:
                futures = {pool.submit(run_job, jobs[i]): i for i in order}
                for fut in as_completed(futures):
                    i = futures[fut]
                    try:
                        results[i] = fut.result()
                    except Exception as exc:  # noqa: BLE001 - e.g. a worker process died
                        results[i] = _failed(jobs[i], exc)
                    bar.update(1)
            finally:  # an interrupt: the queued jobs are dropped, not run (the workers end their current one)
                pool.shutdown(wait=True, cancel_futures=True)
    finally:
        bar.close()


@contextlib.contextmanager
def _torch_single_thread():
    """torch on one thread while worker processes are forked, if torch is loaded (a model was read): a worker forked
    from a parent whose OpenMP pool had run (building a policy does) waits forever at its first parallel region, and
    one thread per worker is what a pool of workers wants anyway (``agents.evaluate`` sets it too)."""
    torch = sys.modules.get("torch")
    if torch is None:
        yield
        return
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _contour_key(spec) -> tuple:
    """What tells two ``--contours`` items apart: a name as ``resolve_contour`` makes it, else the samples."""
    c = resolve_contour(spec)
    if isinstance(c, str):
        return ("name", c)
    return ("samples", float(c.ts_s), np.asarray(c.x_mm).tobytes(), np.asarray(c.y_mm).tobytes())


def _check_repeats(policies, contours, laws) -> None:
    labels = [contour_label(c) for c in contours]
    for name in (x for x, n in Counter(labels).items() if n > 1):
        specs = {_contour_key(c) for c, x in zip(contours, labels) if x == name}
        if len(specs) > 1:  # e.g. a/shape.csv and b/shape.csv, or a re-timed Contour beside its name
            raise ValueError(f"two different contours are named {name!r}: the records and reports key contours by "
                             "name, so rename one (a file's name is its file name; a Contour's its .name)")
    # a model file is one policy however it is written (M, ./M, ppo:M)
    files = [os.path.realpath(split_model_name(p)[1]) if p not in POLICIES and is_model_path(p) else p for p in policies]
    for what, items in (("policy", files), ("contour", labels), ("law", laws)):  # seeds: check_seeds
        check_distinct(what, items)
    check_figure_names(labels)


def check_args(policies, contours, laws, seeds, trials, workers) -> None:
    """Refuse bad arguments of :func:`score` before any run (``ValueError`` naming the valid choices)."""
    from pdilc_gym.laws import LAWS

    if not policies:
        raise ValueError("no policies given")
    for name in policies:
        if name in POLICIES:
            continue
        if is_model_path(name):
            file = name.split(":", 1)[1] if ":" in name and not os.path.isfile(name) else name
            if not os.path.isfile(file):
                raise ValueError(f"model file not found: {file!r}")
            continue
        raise ValueError(f"unknown policy {name!r}; valid: {', '.join(POLICIES)}, or a path to an SB3 model .zip")
    if not contours:
        raise ValueError("no contours given")
    for c in contours:
        resolve_contour(c)
    for law in laws:
        if law not in LAWS:
            raise ValueError(f"unknown law {law!r}; valid: {', '.join(LAWS)}")
    if not seeds:
        raise ValueError("no seeds given")
    check_seeds(seeds)
    check_trials(trials)
    _check_repeats(policies, contours, laws)
    check_workers(workers)


class _NoBar:
    def update(self, n=1):
        pass

    def set_postfix_str(self, s="", refresh=True):
        pass

    def close(self):
        pass


def _progress(total: int, enabled: bool):
    if not enabled:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return _NoBar()
    # disable=None: drawn on a terminal, silent when stderr is a file or pipe (CI logs)
    return tqdm(total=total, desc="scoring", unit="run", file=sys.stderr, dynamic_ncols=True, disable=None)


