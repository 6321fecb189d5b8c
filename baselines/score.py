"""Score policies on ``PDILCStage-v0``: one command, fixed seeds and contours, a table and plots.

``python -m baselines.score`` (console command ``pdilc-score``) with no arguments scores every
baseline of :mod:`baselines.policies` on the paper's contours (``sector``, ``parabola``), each on
the law(s) it applies to, with seeds 0, 1, 2 and the default 20 trials, adds the norm-optimal ILC
reference line and writes to ``results/score``:

* ``scores.json``: every run (schema :data:`SCORES_SCHEMA`, checked by :func:`validate_scores`);
* ``scores.csv``: one row per run, the curve in columns ``rms_trial_<j>``;
* ``SCORES.md``: one table per contour, mean and spread over the seeds;
* ``figures/scores_rms_<contour>.png``: contour RMS versus trial (log scale), one panel per law;
* ``figures/scores_path_<contour>.png``: for the best policy on the contour, the contour coloured
  by the contour error of the last trial, and the error along the path in trial 0 and the last.

How a run is scored
-------------------
For each (policy, contour, law, seed): ``env = gym.make("PDILCStage-v0", contour=..., law=...,
max_trials=--trials, **env options)``, ``obs, info = env.reset(seed=seed)`` (the seed is passed to
*every* reset), then ``action, state = policy.predict(obs, state, episode_start, deterministic=True)``
and ``env.step(action)`` until ``terminated`` or ``truncated``. Every number comes from ``info``
(``contour_rms_um`` of the reset and of each step: trial 0 is the PID-only pass), never from the
reward. Per run: the contour RMS per trial [µm], the final RMS, the reduction from trial 0 [%], the
first trial at which the RMS is at least 90 / 95 / 99 % below trial 0's (null if never), and the
divergence flag (the env terminated the episode: RMS above ``divergence_factor`` times trial 0's
or non-finite; such a run's final RMS and reduction are null).

A baseline applies to the laws listed in :data:`baselines.policies.POLICIES` (``paper-pdilc`` to
``pdilc`` only, ...); other (policy, law) pairs are skipped and listed as *n/a*, not as failures. A
model file (SB3 ``.zip``) is scored on the laws of ``--laws`` whose action space has its shape
(the others are n/a too). A run that raises is recorded with
its error (status ``failed``); the other runs carry on and every output is still written.

The norm-optimal reference (``--no-reference`` to skip) runs on the physics core, not in the
environment: :class:`pdilc_gym.normopt.NormOptimalLaw` (lifted model of the nominal plant, no
Q-filter) in :class:`pdilc_gym.ilc.ILCBatch`, on the same stage options, seeded with the run's seed.
It needs the plant model, so it is *outside the action space* and is labelled so everywhere.

Outputs are written atomically (``X.tmp`` then ``os.replace``). JSON is written with
``allow_nan=False``: non-finite values are null. ``--out docs`` (the repository's ``docs``
directory: the committed report) writes only ``SCORES.md`` and ``figures/scores_*.png`` unless
``--data`` is given.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import platform
import re
import shlex
import sys
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from baselines.policies import BASELINES, POLICIES, is_model_path, make_policy, model_laws, supported_laws
from baselines.tune import atomic_write_text, git_commit, git_dirty
from pdilc_gym._io import atomic_write

__all__ = [
    "main",
    "score",
    "run_job",
    "make_env",
    "resolve_contour",
    "curve_metrics",
    "summarise",
    "validate",
    "validate_scores",
    "SCORES_SCHEMA",
    "SCHEMA_ID",
    "ENV_ID",
    "DEFAULT_CONTOURS",
    "DEFAULT_SEEDS",
    "DEFAULT_TRIALS",
    "THRESHOLDS_PCT",
    "REFERENCE_NAME",
    "REFERENCE_LABEL",
]

ENV_ID = "PDILCStage-v0"
SCHEMA_ID = "pdilc-gym/scores/1"
DEFAULT_CONTOURS = ("sector", "parabola")
DEFAULT_SEEDS = (0, 1, 2)
DEFAULT_TRIALS = 20
DEFAULT_OUT = "results/score"
#: Reduction thresholds [%] of ``trials_to``.
THRESHOLDS_PCT = (90, 95, 99)
REFERENCE_NAME = "norm-optimal"
REFERENCE_LABEL = "norm-optimal (model-based reference, outside the action space)"
#: The environment options the command line exposes (``gym.make`` keyword arguments).
ENV_OPTIONS = ("noise_std_um", "encoder_resolution_um", "plant_perturbation", "saturation_v", "q_filter",
               "q_cutoff_hz", "q_order", "lead", "coupling", "divergence_factor")
_REPO_ROOT = Path(__file__).resolve().parents[1]

# ---------------------------------------------------------------------------- schema
_NUM_OR_NULL = {"type": ["number", "null"]}
_INT_OR_NULL = {"type": ["integer", "null"]}
_TRIALS_TO = {
    "type": "object",
    "required": [str(p) for p in THRESHOLDS_PCT],
    "properties": {str(p): _INT_OR_NULL for p in THRESHOLDS_PCT},
}

#: The schema of ``scores.json`` (a JSON-Schema subset: type, required, properties, items, enum,
#: minItems, additionalProperties), checked by :func:`validate`.
SCORES_SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": ["schema", "package_version", "git_commit", "command", "env_id", "config", "thresholds_pct",
                 "records", "not_applicable", "summary", "created_utc", "elapsed_s", "versions"],
    "properties": {
        "schema": {"type": "string", "enum": [SCHEMA_ID]},
        "package_version": {"type": "string"},
        "git_commit": {"type": ["string", "null"]},  # null outside a repository or before the first commit
        "git_dirty": {"type": ["boolean", "null"]},  # pdilc_gym/ or baselines/ differ from that commit
        "command": {"type": "string"},
        "env_id": {"type": "string"},
        "created_utc": {"type": "string"},
        "elapsed_s": {"type": "number"},
        "versions": {"type": "object"},  # python, numpy, gymnasium, ...
        "config": {
            "type": "object",
            "required": ["policies", "contours", "laws", "trials", "seeds", "env_options", "workers", "reference"],
            "properties": {
                "policies": {"type": "array", "items": {"type": "string"}, "minItems": 1},
                "contours": {"type": "array", "items": {"type": "string"}, "minItems": 1},
                "laws": {"type": "array", "items": {"type": "string", "enum": ["pdilc", "ccilc", "tdilc"]}},
                "trials": {"type": "integer"},
                "seeds": {"type": "array", "items": {"type": "integer"}, "minItems": 1},
                "env_options": {"type": "object"},  # the gym.make keyword arguments given (besides contour, law, max_trials)
                "workers": {"type": "integer"},
                "reference": {"type": "boolean"},
            },
        },
        "thresholds_pct": {"type": "array", "items": {"type": "integer"}},
        "records": {
            "type": "array",
            "items": {
                "type": "object",
                "required": ["policy", "kind", "contour", "law", "seed", "status", "error", "contour_rms_um",
                             "axis_rms_um", "max_contour_error_um", "gain_names", "gains_per_trial",
                             "final_rms_um", "reduction_pct", "trials_to", "trials_run", "diverged",
                             "env_spec_kwargs", "wall_s"],
                "properties": {
                    "policy": {"type": "string"},
                    "kind": {"type": "string", "enum": ["baseline", "model", "registered", "reference"]},
                    "contour": {"type": "string"},
                    "law": {"type": "string"},  # "norm-optimal" for the reference
                    "seed": {"type": "integer"},
                    "status": {"type": "string", "enum": ["ok", "failed"]},
                    "error": {"type": ["string", "null"]},
                    "contour_rms_um": {"type": "array", "items": _NUM_OR_NULL},  # trial 0 first, [µm]
                    "axis_rms_um": {"type": "array", "items": {"type": "array", "items": _NUM_OR_NULL}},  # [[x, y]] per trial
                    "max_contour_error_um": {"type": "array", "items": _NUM_OR_NULL},
                    "gain_names": {"type": "array", "items": {"type": "string"}},
                    "gains_per_trial": {"type": "array", "items": {"type": "array", "items": _NUM_OR_NULL}},  # trials 1..
                    "final_rms_um": _NUM_OR_NULL,  # null when diverged or failed
                    "reduction_pct": _NUM_OR_NULL,
                    "trials_to": {"type": ["object", "null"], "properties": _TRIALS_TO["properties"]},
                    "trials_run": {"type": "integer"},  # learning trials done (steps)
                    "diverged": {"type": "boolean"},
                    "env_spec_kwargs": {"type": ["object", "null"]},  # the env's full configuration
                    "wall_s": {"type": "number"},
                },
            },
        },
        "not_applicable": {
            "type": "array",
            "items": {"type": "object", "required": ["policy", "law", "reason"],
                      "properties": {"policy": {"type": "string"}, "law": {"type": "string"}, "reason": {"type": "string"}}},
        },
        "summary": {
            "type": "array",
            "items": {
                "type": "object",
                "required": ["policy", "kind", "contour", "law", "n_seeds", "n_ok", "n_failed", "n_diverged",
                             "final_rms_um_mean", "final_rms_um_std", "reduction_pct_mean", "reduction_pct_std",
                             "trials_to_mean", "trials_to_reached", "mean_curve_um"],
                "properties": {
                    "policy": {"type": "string"},
                    "kind": {"type": "string"},
                    "contour": {"type": "string"},
                    "law": {"type": "string"},
                    "n_seeds": {"type": "integer"},
                    "n_ok": {"type": "integer"},
                    "n_failed": {"type": "integer"},
                    "n_diverged": {"type": "integer"},
                    "final_rms_um_mean": _NUM_OR_NULL,  # over converged seeds
                    "final_rms_um_std": _NUM_OR_NULL,  # sample std (ddof=1; 0 for one seed)
                    "reduction_pct_mean": _NUM_OR_NULL,
                    "reduction_pct_std": _NUM_OR_NULL,
                    "trials_to_mean": {"type": "object", "properties": {str(p): _NUM_OR_NULL for p in THRESHOLDS_PCT}},
                    "trials_to_reached": {"type": "object", "properties": {str(p): {"type": "integer"} for p in THRESHOLDS_PCT}},
                    "mean_curve_um": {"type": "array", "items": _NUM_OR_NULL},
                },
            },
        },
    },
}

_TYPES = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list),
    "string": lambda v: isinstance(v, str),
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v),
    "boolean": lambda v: isinstance(v, bool),
    "null": lambda v: v is None,
}


def validate(instance: Any, schema: Mapping[str, Any], path: str = "$") -> list[str]:
    """Structural check of ``instance`` against a JSON-Schema subset; returns the problems found.

    >>> validate({"a": 1}, {"type": "object", "required": ["a", "b"]})
    ["$: missing key 'b'"]
    """
    errors: list[str] = []
    types = schema.get("type")
    if types is not None:
        types = [types] if isinstance(types, str) else list(types)
        if not any(_TYPES[t](instance) for t in types):
            return [f"{path}: expected {' or '.join(types)}, got {type(instance).__name__} {instance!r:.60}"]
    if "enum" in schema and instance not in schema["enum"]:
        errors.append(f"{path}: {instance!r} not one of {schema['enum']}")
    if isinstance(instance, dict):
        for key in schema.get("required", ()):
            if key not in instance:
                errors.append(f"{path}: missing key {key!r}")
        props = schema.get("properties", {})
        for key, sub in props.items():
            if key in instance:
                errors.extend(validate(instance[key], sub, f"{path}.{key}"))
        if schema.get("additionalProperties") is False:
            for key in set(instance) - set(props):
                errors.append(f"{path}: unexpected key {key!r}")
    if isinstance(instance, list):
        if len(instance) < schema.get("minItems", 0):
            errors.append(f"{path}: fewer than {schema['minItems']} items")
        if "items" in schema:
            for i, item in enumerate(instance):
                errors.extend(validate(item, schema["items"], f"{path}[{i}]"))
    return errors


def validate_scores(doc: Mapping[str, Any]) -> None:
    """Raise ``ValueError`` listing every problem if ``doc`` does not follow :data:`SCORES_SCHEMA`."""
    errors = validate(doc, SCORES_SCHEMA)
    if errors:
        more = f"\n... and {len(errors) - 20} more" if len(errors) > 20 else ""
        raise ValueError("scores.json does not follow the schema:\n" + "\n".join(errors[:20]) + more)


# ---------------------------------------------------------------------------- helpers
def _finite(x) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _json_safe(obj: Any) -> Any:
    """Plain JSON values: numpy to Python, non-finite floats to None, Contours to their names."""
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_safe(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _finite(obj)
    if obj is None or isinstance(obj, str):
        return obj
    name = getattr(obj, "name", None)
    return name if isinstance(name, str) else repr(obj)


def curve_metrics(rms: Sequence[float | None], diverged: bool) -> dict[str, Any]:
    """Final RMS, reduction [%] and trials to 90/95/99 % of one curve (trial 0 first).

    >>> m = curve_metrics([100.0, 50.0, 9.0, 4.0, 0.5], diverged=False)
    >>> m["final_rms_um"], m["reduction_pct"], m["trials_to"]
    (0.5, 99.5, {'90': 2, '95': 3, '99': 4})
    """
    r0 = _finite(rms[0]) if len(rms) else None
    trials_to: dict[str, int | None] = {}
    for p in THRESHOLDS_PCT:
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


def resolve_contour(spec: str):
    """A ``--contours`` item to what ``gym.make`` takes: a registered name, or a Contour from a CSV file.

    Raises ``ValueError`` listing the valid names for anything else.
    """
    from pdilc_gym.contours import CONTOURS, from_csv

    if spec in CONTOURS:
        return spec
    if spec == "figure_eight":
        return "figure-eight"
    if os.path.isfile(spec):
        return from_csv(spec)
    raise ValueError(f"unknown contour {spec!r}; valid: {', '.join(CONTOURS)}, or a CSV file of x, y [mm]")


def contour_label(spec: str) -> str:
    c = resolve_contour(spec)
    return c if isinstance(c, str) else c.name


def make_env(contour: str, law: str, trials: int, env_options: Mapping[str, Any] | None = None):
    """``gym.make(ENV_ID, contour=..., law=..., max_trials=trials, **env_options)``."""
    import gymnasium as gym

    import pdilc_gym  # noqa: F401  (registers the ids)

    return gym.make(ENV_ID, contour=resolve_contour(contour), law=law, max_trials=int(trials), **dict(env_options or {}))


def _policy_kind(name: str) -> str:
    if name == REFERENCE_NAME:
        return "reference"
    if name in BASELINES:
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
        "policy": job["policy"], "kind": _policy_kind(job["policy"]), "contour": job["contour_label"],
        "law": job["law"], "seed": int(job["seed"]), "status": "failed", "error": None,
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
        policy = make_policy(job["policy"], env)
        obs, info = env.reset(seed=int(job["seed"]))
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


def _contour_object(spec: str):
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
    from pdilc_gym.envs.config import EnvConfig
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
    rng = np.random.default_rng(int(job["seed"]))
    plants = [stage.draw_plant(rng)] if stage.config.plant_perturbation > 0 else None
    m = batch.reset(plants=plants, rng=rng)
    rec["env_spec_kwargs"] = None
    pos0 = np.array(m.position_mm[0])
    rms0 = float(m.contour_rms_um[0])
    rec["contour_rms_um"].append(_finite(rms0))
    rec["axis_rms_um"].append([_finite(v) for v in m.axis_rms_um[0]])
    rec["max_contour_error_um"].append(_finite(m.max_contour_error_um[0]))
    factor = float(job["env_options"].get("divergence_factor", 10.0))
    for _ in range(int(job["trials"])):
        m = batch.step(np.zeros((1, 0)), rng=rng)
        rec["trials_run"] += 1
        rec["gains_per_trial"].append([])
        rms = _finite(m.contour_rms_um[0])
        rec["contour_rms_um"].append(rms)
        rec["axis_rms_um"].append([_finite(v) for v in m.axis_rms_um[0]])
        rec["max_contour_error_um"].append(_finite(m.max_contour_error_um[0]))
        if not m.finite[0] or rms is None or rms > factor * rms0:
            rec["diverged"] = True
            break
    if job.get("capture_path"):
        rec["_path"] = _path_data(job["contour"], pos0, np.array(m.position_mm[0]))


# ---------------------------------------------------------------------------- aggregation
def _mean_std(values: Sequence[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    a = np.asarray(values, dtype=float)
    return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0


def summarise(records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per (contour, policy, law): counts, mean and sample std over seeds, the mean curve."""
    groups: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for r in records:
        groups.setdefault((r["contour"], r["policy"], r["law"]), []).append(r)
    out = []
    for (contour, policy, law), rs in groups.items():
        ok = [r for r in rs if r["status"] == "ok"]
        conv = [r for r in ok if not r["diverged"] and r["final_rms_um"] is not None]
        fm, fs = _mean_std([r["final_rms_um"] for r in conv])
        rm, rsd = _mean_std([r["reduction_pct"] for r in conv])
        tt_mean, tt_reached = {}, {}
        for p in THRESHOLDS_PCT:
            hits = [r["trials_to"][str(p)] for r in ok if r["trials_to"] and r["trials_to"][str(p)] is not None]
            tt_mean[str(p)] = float(np.mean(hits)) if hits else None
            tt_reached[str(p)] = len(hits)
        length = max((len(r["contour_rms_um"]) for r in ok), default=0)
        curve = []
        for j in range(length):
            vals = [r["contour_rms_um"][j] for r in ok if j < len(r["contour_rms_um"]) and r["contour_rms_um"][j] is not None]
            curve.append(float(np.mean(vals)) if vals else None)
        out.append({
            "policy": policy, "kind": rs[0]["kind"], "contour": contour, "law": law, "n_seeds": len(rs),
            "n_ok": len(ok), "n_failed": len(rs) - len(ok), "n_diverged": sum(bool(r["diverged"]) for r in ok),
            "final_rms_um_mean": fm, "final_rms_um_std": fs, "reduction_pct_mean": rm, "reduction_pct_std": rsd,
            "trials_to_mean": tt_mean, "trials_to_reached": tt_reached, "mean_curve_um": curve,
        })
    return out


# ---------------------------------------------------------------------------- scoring
def _laws_of(name: str, env_options: Mapping[str, Any]) -> tuple[str, ...]:
    if name not in POLICIES and is_model_path(name):
        return model_laws(name, str(env_options.get("action_set", "gains")))
    return supported_laws(name)


def _jobs(policies, contours, laws, seeds, trials, env_options, reference) -> tuple[list[dict], list[dict]]:
    jobs, na = [], []
    labels = {c: contour_label(c) for c in contours}
    for name in policies:
        ok_laws = _laws_of(name, env_options)
        for law in laws:
            if law not in ok_laws:
                why = (f"the model's action space fits {', '.join(ok_laws) or 'no law'}" if name not in POLICIES
                       else f"{name} applies to {', '.join(ok_laws)} only")
                na.append({"policy": name, "law": law, "reason": why})
    for c in contours:
        for name in policies:
            ok_laws = _laws_of(name, env_options)
            for law in laws:
                if law not in ok_laws:
                    continue
                for i, seed in enumerate(seeds):
                    jobs.append(dict(policy=name, contour=c, contour_label=labels[c], law=law, seed=int(seed),
                                     trials=int(trials), env_options=dict(env_options), capture_path=i == 0))
        if reference:
            for i, seed in enumerate(seeds):
                jobs.append(dict(policy=REFERENCE_NAME, contour=c, contour_label=labels[c], law=REFERENCE_NAME,
                                 seed=int(seed), trials=int(trials), env_options=dict(env_options), capture_path=i == 0))
    return jobs, na


def score(policies: Sequence[str] = BASELINES, contours: Sequence[str] = DEFAULT_CONTOURS,
          laws: Sequence[str] | None = None, seeds: Sequence[int] = DEFAULT_SEEDS, trials: int = DEFAULT_TRIALS,
          env_options: Mapping[str, Any] | None = None, workers: int = 1, reference: bool = True,
          progress: bool = False, command: str = "baselines.score.score(...)") -> dict[str, Any]:
    """Run every (policy, contour, law, seed) and return the ``scores.json`` document.

    Path-plot data of the first seed's runs is returned under the private key ``_paths`` (removed
    before writing).
    """
    from pdilc_gym.laws import LAWS

    import pdilc_gym

    laws = list(LAWS if laws is None else laws)
    env_options = dict(env_options or {})
    _check_args(policies, contours, laws, seeds, trials, workers)
    t0 = time.perf_counter()
    jobs, na = _jobs(policies, contours, laws, seeds, trials, env_options, reference)
    results: list[dict | None] = [None] * len(jobs)
    bar = _progress(len(jobs), progress)
    try:
        if workers <= 1:
            for i, job in enumerate(jobs):
                bar.set_postfix_str(f"{job['policy']} {job['contour_label']} {job['law']} s{job['seed']}", refresh=False)
                results[i] = run_job(job)
                bar.update(1)
        else:
            # the norm-optimal reference is the slowest job (its lifted gain matrix): start it first
            order = sorted(range(len(jobs)), key=lambda i: jobs[i]["policy"] != REFERENCE_NAME)
            with ProcessPoolExecutor(max_workers=int(workers)) as pool:
                futures = {pool.submit(run_job, jobs[i]): i for i in order}
                for fut in as_completed(futures):
                    i = futures[fut]
                    try:
                        results[i] = fut.result()
                    except Exception as exc:  # noqa: BLE001 - e.g. a worker process died
                        rec = _empty_record(jobs[i])
                        rec["error"] = f"{type(exc).__name__}: {exc}"
                        results[i] = rec
                    bar.update(1)
    finally:
        bar.close()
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
        "git_commit": git_commit(_REPO_ROOT),
        "git_dirty": git_dirty(_REPO_ROOT),
        "command": command,
        "env_id": ENV_ID,
        "created_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "elapsed_s": round(time.perf_counter() - t0, 2),
        "versions": {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
                     "gymnasium": gymnasium.__version__},
        "config": {
            "policies": list(policies), "contours": [contour_label(c) for c in contours], "laws": laws,
            "trials": int(trials), "seeds": [int(s) for s in seeds], "env_options": _json_safe(env_options),
            "workers": int(workers), "reference": bool(reference),
        },
        "thresholds_pct": list(THRESHOLDS_PCT),
        "records": _json_safe(records),
        "not_applicable": na,
        "summary": _json_safe(summarise(records)),
    }
    doc["_paths"] = paths
    return doc


def _check_args(policies, contours, laws, seeds, trials, workers) -> None:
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
    if not (isinstance(trials, (int, np.integer)) and trials >= 1):
        raise ValueError(f"--trials must be a positive integer, got {trials!r}")
    if not (isinstance(workers, (int, np.integer)) and workers >= 1):
        raise ValueError(f"--workers must be a positive integer, got {workers!r}")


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


# ---------------------------------------------------------------------------- writing
def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (:func:`pdilc_gym._io.atomic_write`)."""
    atomic_write(path, data)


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


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "contour"


def _fmt(v: float | None) -> str:
    if v is None:
        return "—"
    a = abs(v)
    if a >= 100:
        return f"{v:.1f}"
    if a >= 1:
        return f"{v:.2f}"
    return f"{v:.3g}"


def _fmt_pm(mean: float, std: float | None) -> str:
    """``mean ± std`` with the std at the mean's number of decimals."""
    text = _fmt(mean)
    decimals = len(text.split(".")[1]) if "." in text else 0
    if "e" in text:
        return f"{text} ± {std:.2g}"
    return f"{text} ± {(std or 0.0):.{decimals}f}"


def _policy_label(name: str) -> str:
    if name == REFERENCE_NAME:
        return REFERENCE_LABEL
    return os.path.basename(name) if is_model_path(name) and name not in POLICIES else name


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


def render_markdown(doc: Mapping[str, Any], figures: Mapping[str, Mapping[str, str]], data_files: Sequence[str]) -> str:
    """``SCORES.md``: the command and configuration, then one table per contour."""
    cfg = doc["config"]
    summary = doc["summary"]
    seeds = ", ".join(str(s) for s in cfg["seeds"])
    opts = ", ".join(f"`{k}={v!r}`" for k, v in cfg["env_options"].items()) or "defaults"
    lines = [
        "# Scores",
        "",
        f"Generated by `{doc['command']}` (pdilc-gym {doc['package_version']}, git commit "
        f"{(doc['git_commit'] or 'none')[:12]}{' with uncommitted changes' if doc.get('git_dirty') else ''}); "
        "regenerate with the same command.",
        "",
        f"* Environment `{doc['env_id']}`, {cfg['trials']} learning trials after trial 0 (PID only), "
        f"seeds {seeds} (each passed to `reset`), env options: {opts}.",
        f"* Policies: {', '.join(cfg['policies'])}; laws: {', '.join(cfg['laws'])}; each baseline runs on the law(s) it "
        "applies to (see *n/a* below).",
        "* Every number comes from the environment's `info` (`contour_rms_um`, the RMS of the exact contour error "
        "over a trial, in µm), never from the reward. *final RMS*: trial "
        f"{cfg['trials']}; mean ± sample standard deviation over the seeds that did not diverge. *reduction*: "
        "from trial 0, in %. *trials to X %*: first trial whose RMS is at least X % below trial 0's, mean over the "
        "seeds that reached it (their count in brackets when not all did; — if none).",
        f"* {REFERENCE_LABEL}: the lifted-model update of `pdilc_gym.normopt` run on the physics core with the same "
        "stage options and no Q-filter. It needs the plant model and chooses the whole feedforward, not gains: a "
        "reference line, not a competitor.",
    ]
    if data_files:
        lines.append(f"* Data: {', '.join(f'[`{f}`]({f})' for f in data_files)} (schema in `baselines/score.py`).")
    lines.append("")
    contours = cfg["contours"]
    best = best_policies(summary)
    for contour in contours:
        rows = [s for s in summary if s["contour"] == contour]
        lines += [f"## {contour}", ""]
        figs = figures.get(contour, {})
        if "rms" in figs:
            lines += [f"![contour RMS versus trial on {contour}]({figs['rms']})", ""]
        lines += [
            "| policy | law | final RMS [µm] | reduction [%] | trials to 90 % | trials to 95 % | trials to 99 % | diverged | failed |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        ref = [s for s in rows if s["kind"] == "reference"]
        rest = [s for s in rows if s["kind"] != "reference"]
        rest.sort(key=lambda s: (s["final_rms_um_mean"] is None, s["final_rms_um_mean"] or 0.0))
        for s in rest + ref:
            lines.append(_table_row(s))
        lines.append("")
        if contour in best:
            b = best[contour]
            lines.append(f"Best in the action space: **{_policy_label(b['policy'])}** ({b['law']}), "
                         f"{_fmt(b['final_rms_um_mean'])} µm after {cfg['trials']} trials.")
            lines.append("")
            if "path" in figs:
                lines += [f"![contour error along the path, {_policy_label(b['policy'])} on {contour}]({figs['path']})", ""]
    if doc["not_applicable"]:
        byp: dict[str, list[str]] = {}
        for n in doc["not_applicable"]:
            byp.setdefault(n["policy"], []).append(n["law"])
        lines += ["## n/a", "", "Pairs skipped because the policy does not apply to the law (not failures): "
                  + "; ".join(f"{p} × {', '.join(ls)}" for p, ls in byp.items()) + ".", ""]
    failed = [r for r in doc["records"] if r["status"] == "failed"]
    if failed:
        lines += ["## Failures", "", "| policy | contour | law | seed | error |", "|---|---|---|---|---|"]
        for r in failed:
            err = (r["error"] or "").replace("|", "\\|").replace("\n", " ")
            lines.append(f"| {_policy_label(r['policy'])} | {r['contour']} | {r['law']} | {r['seed']} | {err[:300]} |")
        lines.append("")
    return "\n".join(lines)


def _table_row(s: Mapping[str, Any]) -> str:
    n = s["n_seeds"]
    if s["final_rms_um_mean"] is None:
        final = "failed" if s["n_ok"] == 0 else "diverged"
        red = "—"
    else:
        final = _fmt_pm(s["final_rms_um_mean"], s["final_rms_um_std"])
        red = f"{s['reduction_pct_mean']:.1f} ± {s['reduction_pct_std']:.1f}"
    tts = []
    for p in THRESHOLDS_PCT:
        m, k = s["trials_to_mean"][str(p)], s["trials_to_reached"][str(p)]
        if m is None:
            tts.append("—")
        else:
            txt = f"{m:.0f}" if float(m).is_integer() else f"{m:.1f}"
            tts.append(txt if k == s["n_ok"] else f"{txt} ({k}/{n})")
    law = "—" if s["kind"] == "reference" else s["law"]
    name = _policy_label(s["policy"])
    name = f"*{name}*" if s["kind"] == "reference" else name
    return (f"| {name} | {law} | {final} | {red} | {' | '.join(tts)} | {s['n_diverged']}/{n} | "
            f"{s['n_failed']}/{n} |")


# ---------------------------------------------------------------------------- plots
_COLORS = {"pid-only": "0.45", "paper-pdilc": "tab:blue", "paper-ccilc": "tab:orange", "paper-tdilc": "tab:green",
           "tuned-fixed": "tab:red", "schedule": "tab:purple"}
_EXTRA = ("tab:brown", "tab:pink", "tab:olive", "tab:cyan", "gold", "navy")


def _figure(size, dpi: int = 90):
    """A matplotlib figure on the Agg canvas (no display, no pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def _png(fig, dpi: int = 90) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    return buf.getvalue()


def plot_rms(doc: Mapping[str, Any], contour: str) -> bytes:
    """Contour RMS versus trial (log scale), one panel per law; mean over seeds, min-max band."""
    from matplotlib.ticker import MaxNLocator

    recs = [r for r in doc["records"] if r["contour"] == contour and r["status"] == "ok"]
    laws = [law for law in doc["config"]["laws"] if any(r["law"] == law for r in recs)]
    ref = [r for r in recs if r["kind"] == "reference"]
    fig = _figure((4.2 * max(len(laws), 1), 3.9))
    fig.set_layout_engine("constrained")
    axes = fig.subplots(1, max(len(laws), 1), sharey=True, squeeze=False)[0]
    extra = iter(_EXTRA * 10)
    colors = dict(_COLORS)
    for ax, law in zip(axes, laws or [""]):
        names = list(dict.fromkeys(r["policy"] for r in recs if r["law"] == law))
        for name in names + ([REFERENCE_NAME] if ref else []):
            rs = ref if name == REFERENCE_NAME else [r for r in recs if r["policy"] == name and r["law"] == law]
            length = max(len(r["contour_rms_um"]) for r in rs)
            arr = np.full((len(rs), length), np.nan)
            for i, r in enumerate(rs):
                arr[i, : len(r["contour_rms_um"])] = [np.nan if v is None else v for v in r["contour_rms_um"]]
            with np.errstate(all="ignore"), _quiet():
                mean, lo, hi = np.nanmean(arr, 0), np.nanmin(arr, 0), np.nanmax(arr, 0)
            x = np.arange(length)
            if name == REFERENCE_NAME:
                ax.plot(x, mean, "k--", lw=1.3, label="norm-optimal (model-based reference, outside the action space)")
                continue
            c = colors.setdefault(name, next(extra))
            ax.plot(x, mean, "-o", ms=2.5, lw=1.4, color=c, label=_policy_label(name))
            if np.any(hi > lo * 1.0001):
                ax.fill_between(x, lo, hi, color=c, alpha=0.18, lw=0)
            for r in rs:
                if r["diverged"]:  # mark where the env terminated the run
                    j = len(r["contour_rms_um"]) - 1
                    ax.plot(j, arr[rs.index(r), j], "x", color=c, ms=8)
        ax.set_yscale("log")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_title(f"{contour}, {law}", fontsize=10)
        ax.set_xlabel("trial")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("contour RMS [µm]")
    handles: dict[str, Any] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    for lab in [k for k in handles if k.startswith(REFERENCE_NAME)]:
        handles[lab] = handles.pop(lab)  # the reference last
    fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncol=min(len(handles), 7),
               fontsize=8, frameon=False)
    return _png(fig)


def plot_path(path: Mapping[str, np.ndarray], contour: str, label: str, trials: int) -> bytes:
    """The contour coloured by the last trial's contour error, and the error along the path."""
    from matplotlib.collections import LineCollection
    from matplotlib.colors import LogNorm

    ref, t = np.asarray(path["ref"], float), np.asarray(path["t"], float)
    e0, e = np.asarray(path["err0_um"], float), np.asarray(path["err_um"], float)
    fig = _figure((10.0, 4.2))
    fig.set_layout_engine("constrained")
    ax_xy, ax_t = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.0, 1.2]})
    pts = ref.T.reshape(-1, 1, 2)
    segs = np.concatenate([pts[:-1], pts[1:]], axis=1)
    peak = float(max(np.nanmax(e), np.nanmax(e0), 1e-3))
    floor = 1e-4 * peak  # the log scales show four decades below the peak
    ev = np.maximum(0.5 * (e[:-1] + e[1:]), floor)
    vmax = max(float(ev.max()), 2 * floor)
    lc = LineCollection(segs, cmap="plasma", norm=LogNorm(vmin=max(float(np.percentile(ev, 2)), vmax * 1e-3), vmax=vmax), lw=3)
    lc.set_array(ev)
    ax_xy.add_collection(lc)
    ax_xy.autoscale_view()
    ax_xy.margins(0.05)
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.set_xlabel("x [mm]")
    ax_xy.set_ylabel("y [mm]")
    ax_xy.set_title(f"{contour}: contour error, trial {trials}", fontsize=10)
    fig.colorbar(lc, ax=ax_xy, label=f"contour error in trial {trials} [µm]", orientation="horizontal",
                 fraction=0.06, pad=0.12)
    ax_t.semilogy(t, np.maximum(e0, floor), color="0.5", lw=1, label="trial 0 (PID only)")
    ax_t.semilogy(t, np.maximum(e, floor), color="tab:red", lw=1, label=f"trial {trials}")
    ax_t.set_ylim(floor, 2 * peak)
    ax_t.set_xlabel("t [s]")
    ax_t.set_ylabel("contour error [µm]")
    ax_t.set_title(f"best in the action space: {label}", fontsize=10)
    ax_t.grid(True, which="both", alpha=0.3)
    ax_t.legend(fontsize=8)
    return _png(fig)


class _quiet:
    def __enter__(self):
        import warnings

        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        self._w.__exit__(*exc)


def write_outputs(doc: dict[str, Any], out: str | os.PathLike, data: bool = True) -> list[Path]:
    """Write ``SCORES.md``, the figures and (``data``) ``scores.json`` / ``scores.csv`` to ``out``.

    Each file is written atomically; a figure that fails is reported on stderr and left out, the
    rest are still written. Returns the paths written.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    paths = doc.get("_paths", {})
    validate_scores({k: v for k, v in doc.items() if not k.startswith("_")})
    if data:
        atomic_write_text(out / "scores.json", dumps_scores(doc))
        atomic_write_text(out / "scores.csv", to_csv(doc))
        written += [out / "scores.json", out / "scores.csv"]
    figures: dict[str, dict[str, str]] = {}
    best = best_policies(doc["summary"])
    for contour in doc["config"]["contours"]:
        slug = _slug(contour)
        try:
            name = f"figures/scores_rms_{slug}.png"
            atomic_write_bytes(out / name, plot_rms(doc, contour))
            figures.setdefault(contour, {})["rms"] = name
            written.append(out / name)
        except Exception as exc:  # noqa: BLE001
            print(f"warning: RMS plot for {contour} failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        b = best.get(contour)
        p = paths.get((contour, b["policy"], b["law"])) if b else None
        if p is not None:
            try:
                name = f"figures/scores_path_{slug}.png"
                label = f"{_policy_label(b['policy'])} ({b['law']}), seed {doc['config']['seeds'][0]}"
                atomic_write_bytes(out / name, plot_path(p, contour, label, doc["config"]["trials"]))
                figures[contour]["path"] = name
                written.append(out / name)
            except Exception as exc:  # noqa: BLE001
                print(f"warning: path plot for {contour} failed: {type(exc).__name__}: {exc}", file=sys.stderr)
    md = render_markdown(doc, figures, ["scores.json", "scores.csv"] if data else [])
    atomic_write_text(out / "SCORES.md", md)
    written.append(out / "SCORES.md")
    return written


# ---------------------------------------------------------------------------- command line
def _seeds(tokens: Iterable[str]) -> list[int]:
    seeds: list[int] = []
    for tok in tokens:
        for part in str(tok).split(","):
            part = part.strip()
            if not part:
                continue
            m = re.fullmatch(r"(\d+)-(\d+)", part)
            try:
                seeds.extend(range(int(m.group(1)), int(m.group(2)) + 1) if m else [int(part)])
            except ValueError:
                raise argparse.ArgumentTypeError(f"seed {part!r} is not an integer (or a range like 0-9)") from None
    return seeds


def parse_key_value(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of a command-line option; VALUE is JSON when it parses, else the string.

    >>> parse_key_value("noise_std_um=0.5"), parse_key_value("contour=sector")
    (('noise_std_um', 0.5), ('contour', 'sector'))
    """
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    key, value = text.split("=", 1)
    try:
        return key.strip(), json.loads(value)
    except json.JSONDecodeError:
        return key.strip(), value


def _parser() -> argparse.ArgumentParser:
    from pdilc_gym.laws import LAWS

    p = argparse.ArgumentParser(prog="python -m baselines.score", description=__doc__.split("\n\n")[0],
                                epilog="Outputs: scores.json, scores.csv, SCORES.md, figures/scores_*.png in --out.")
    p.add_argument("--policies", nargs="+", default=list(BASELINES), metavar="NAME",
                   help=f"baselines ({', '.join(POLICIES)}) and/or paths to SB3 model .zip files "
                        "(optionally algo:path.zip); default: every baseline")
    p.add_argument("--contours", nargs="+", default=list(DEFAULT_CONTOURS), metavar="CONTOUR",
                   help="contour names (sector, parabola, circle, line, figure-eight, polygon, spline) or CSV files "
                        "of x, y [mm]; default: sector parabola")
    p.add_argument("--laws", nargs="+", default=list(LAWS), choices=LAWS, help="default: all three")
    p.add_argument("--trials", type=int, default=DEFAULT_TRIALS, help="learning trials per episode (max_trials)")
    p.add_argument("--seeds", nargs="+", default=[str(s) for s in DEFAULT_SEEDS], metavar="SEED",
                   help="seeds passed to every reset (integers, 'a,b' or ranges 'a-b'); default: 0 1 2")
    g = p.add_argument_group("environment options (gym.make keyword arguments)")
    g.add_argument("--noise-std-um", type=float, help="measurement noise std [µm]")
    g.add_argument("--encoder-resolution-um", type=float, help="encoder quantisation step [µm] (paper stage: 0.5)")
    g.add_argument("--plant-perturbation", type=float, help="relative plant spread drawn at each reset")
    g.add_argument("--saturation-v", type=float, help="actuator limit [V]")
    g.add_argument("--q-filter", help="Q-filter kind (butter, none, paper-eq17, paper-eq17-dc)")
    g.add_argument("--q-cutoff-hz", type=float, help="Butterworth cutoff [Hz]")
    g.add_argument("--q-order", type=int, help="Butterworth order")
    g.add_argument("--lead", type=int, help="learning lead [samples]")
    g.add_argument("--coupling", help="CCILC coupling gains: tangent or circular")
    g.add_argument("--divergence-factor", type=float, help="divergence threshold, multiple of trial 0's RMS")
    g.add_argument("--env-kwarg", type=parse_key_value, action="append", default=[], metavar="KEY=VALUE",
                   help="any other gym.make keyword argument (VALUE parsed as JSON when it can be)")
    p.add_argument("--no-reference", action="store_true", help="skip the norm-optimal reference line")
    p.add_argument("--workers", type=int, default=1, help="parallel processes (default 1)")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"output directory (default {DEFAULT_OUT})")
    p.add_argument("--data", action=argparse.BooleanOptionalAction, default=None,
                   help="write scores.json and scores.csv (default: yes, except for the repository's docs/)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (``pdilc-score``); returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    try:
        args = parser.parse_args(argv)
        seeds = _seeds(args.seeds)
    except argparse.ArgumentTypeError as exc:
        parser.error(str(exc))
    env_options = {k: getattr(args, k) for k in ENV_OPTIONS if getattr(args, k) is not None}
    env_options.update(dict(args.env_kwarg))
    for bad in ("contour", "law", "max_trials"):
        if bad in env_options:
            print(f"error: set {bad} with --contours/--laws/--trials, not --env-kwarg", file=sys.stderr)
            return 2
    out = Path(args.out)
    data = args.data
    if data is None:
        data = out.resolve() != (_REPO_ROOT / "docs").resolve()
    command = "python -m baselines.score" + (" " + shlex.join(argv) if argv else "")
    try:
        _check_args(args.policies, args.contours, args.laws, seeds, args.trials, args.workers)
        _check_env_options(env_options)
    except (ValueError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    doc = score(args.policies, args.contours, args.laws, seeds, args.trials, env_options, args.workers,
                reference=not args.no_reference, progress=not args.no_progress, command=command)
    written = write_outputs(doc, out, data=data)
    n_fail = sum(r["status"] == "failed" for r in doc["records"])
    print(f"scored {len(doc['records'])} runs in {time.perf_counter() - t0:.1f} s"
          + (f", {n_fail} failed (see SCORES.md)" if n_fail else "") + "; wrote "
          + ", ".join(str(p) for p in written), file=sys.stderr)
    return 0


def _check_env_options(env_options: Mapping[str, Any]) -> None:
    """Let the env's configuration reject bad options before any run."""
    from pdilc_gym.envs.config import EnvConfig

    EnvConfig.from_kwargs(**env_options)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
