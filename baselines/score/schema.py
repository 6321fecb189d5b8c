"""The schema of ``scores.json`` and its validator (a JSON-Schema subset, no dependency)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from pdilc_gym.baselines.score.config import SCHEMA_ID, SUITE_THRESHOLDS_PCT, THRESHOLDS_PCT

__all__ = ["SCORES_SCHEMA", "validate", "validate_scores"]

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
                "ray": {"type": "boolean"},  # --ray: the jobs ran as Ray tasks (absent before --ray existed)
                "reference": {"type": "boolean"},
                "suite": {"type": ["string", "null"]},  # --suite (absent before suites existed)
                "tuned": {"type": ["string", "null"]},  # --tuned FILE of tuned-fixed (null: the packaged data)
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
                    "reset_seed": {"type": "integer"},  # the seed given to reset (robust suite: episode_seed)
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
        "suite_summary": {  # with --suite only: per (policy, law) over the suite's contours and seeds
            "type": "array",
            "items": {
                "type": "object",
                "required": ["policy", "kind", "law", "n_runs", "n_ok", "n_failed", "n_diverged", "n_contours",
                             "final_rms_um_mean", "final_rms_um_median", "final_rms_um_worst", "trials_to_mean",
                             "trials_to_reached"],
                "properties": {
                    "final_rms_um_mean": _NUM_OR_NULL, "final_rms_um_median": _NUM_OR_NULL,
                    "final_rms_um_worst": _NUM_OR_NULL,
                    "trials_to_mean": {"type": "object", "properties": {f"{p:g}": _NUM_OR_NULL for p in SUITE_THRESHOLDS_PCT}},
                    "trials_to_reached": {"type": "object",
                                          "properties": {f"{p:g}": {"type": "integer"} for p in SUITE_THRESHOLDS_PCT}},
                },
            },
        },
        "suite_notes": {"type": "array", "items": {"type": "string"}},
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


