"""The scorer's constants: env id, schema id, defaults, thresholds and the reference's name (a leaf)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["ENV_ID", "SCHEMA_ID", "DEFAULT_CONTOURS", "DEFAULT_SEEDS", "DEFAULT_TRIALS", "DEFAULT_OUT",
           "THRESHOLDS_PCT", "SUITE_THRESHOLDS_PCT", "REFERENCE_NAME", "REFERENCE_LABEL", "ENV_OPTIONS", "REPO_ROOT",
           "SUITES", "ROBUST_OPTIONS", "SUITE_DESCRIPTIONS", "MAX_DETAILED_CONTOURS", "MAX_WORKERS", "check_workers",
           "SAME_EPISODE_NOTE",
           "nominal_noise_free", "SUITE_STAGE_OPTIONS", "SUITE_CONTOURS_TEXT", "suite_changes"]

ENV_ID = "PDILCStage-v0"
SCHEMA_ID = "pdilc-gym/scores/1"
DEFAULT_CONTOURS = ("sector", "parabola")
DEFAULT_SEEDS = (0, 1, 2)
DEFAULT_TRIALS = 20
DEFAULT_OUT = "results/score"
#: Reduction thresholds [%] of ``trials_to``.
THRESHOLDS_PCT = (90, 95, 99)
#: Reduction thresholds [%] of the suites' summaries (``--suite``).
SUITE_THRESHOLDS_PCT = (90, 99, 99.9)
REFERENCE_NAME = "norm-optimal"
REFERENCE_LABEL = "norm-optimal (model-based reference, outside the action space)"
#: The environment options the command line exposes (``gym.make`` keyword arguments).
ENV_OPTIONS = ("noise_std_um", "encoder_resolution_um", "plant_perturbation", "saturation_v", "q_filter",
               "q_cutoff_hz", "q_order", "lead", "coupling", "divergence_factor",
               "gain_ranges")
#: The repository root (``--out docs`` there is the committed report).
REPO_ROOT = Path(__file__).resolve().parents[2]

#: Above this many contours a report shows the summary only: no per-contour sections or figures (the
#: per-run numbers stay in scores.json / scores.csv).
MAX_DETAILED_CONTOURS = 8

#: Most ``--workers`` processes (each imports numpy, scipy and the kernels: about 150 MB): 64, or the CPUs where
#: there are more. (A fork-started pool starts all its processes at once: 100000 hung the machine.)
MAX_WORKERS = max(64, os.cpu_count() or 1)


def check_workers(workers) -> None:
    """Refuse a ``--workers`` that is not an integer from 1 to :data:`MAX_WORKERS` (``ValueError``)."""
    from pdilc_gym._checks import is_int

    if not (is_int(workers) and 1 <= workers <= MAX_WORKERS):
        raise ValueError(f"--workers must be an integer from 1 to {MAX_WORKERS} (processes on this machine; --ray "
                         f"for a cluster), got {workers!r}")


#: The scoring suites (``--suite``).
SUITES = ("paper", "generalization", "robust")
#: Stage options of the ``robust`` suite (``gym.make`` keyword arguments).
ROBUST_OPTIONS: dict[str, float] = {"plant_perturbation": 0.2, "encoder_resolution_um": 0.5, "noise_std_um": 0.5}
#: One line per suite for the report.
SUITE_CONTOURS_TEXT = {
    "paper": "The paper's contours (sector, parabola)",
    "generalization": "The test split of the procedural contours (never seen in training)",
    "robust": "The paper's contours and the test split",
}
SUITE_DESCRIPTIONS = {
    suite: text + (", stage with " + ", ".join(f"`{k}={v:g}`" for k, v in ROBUST_OPTIONS.items())
                   + " (the plant drawn at each reset)" if suite == "robust" else ", nominal stage")
    for suite, text in SUITE_CONTOURS_TEXT.items()
}


#: The options that make a suite's stage and its scoring rule: the robust suite's :data:`ROBUST_OPTIONS`,
#: the other suites' nominal stage (the env's defaults), the project's divergence rule.
SUITE_STAGE_OPTIONS = ("plant_perturbation", "encoder_resolution_um", "noise_std_um", "saturation_v", "divergence_factor")


def suite_changes(suite: str, env_options: Mapping[str, Any]) -> dict[str, Any]:
    """The :data:`SUITE_STAGE_OPTIONS` among ``env_options`` (the run's ``gym.make`` keywords) whose value is not
    the suite's own: a run with any is not the suite's stage, and its numbers are not the suite's.

    >>> suite_changes("robust", {**ROBUST_OPTIONS, "lead": 5}), suite_changes("paper", {"noise_std_um": 5.0})
    ({}, {'noise_std_um': 5.0})
    """
    import dataclasses

    from pdilc_gym.envs.config import EnvConfig

    own = {f.name: f.default for f in dataclasses.fields(EnvConfig) if f.name in SUITE_STAGE_OPTIONS}
    if suite == "robust":
        own.update(ROBUST_OPTIONS)
    return {k: env_options[k] for k in SUITE_STAGE_OPTIONS if k in env_options and env_options[k] != own[k]}


#: The reports' note on a nominal, noise-free stage (:func:`nominal_noise_free`).
SAME_EPISODE_NOTE = "nominal, noise-free stage: every seed gives the same episode"


def nominal_noise_free(env_options: Mapping[str, Any]) -> bool:
    """Whether ``env_options`` (``gym.make`` keywords of :data:`ENV_ID`; absent: its defaults) leave the
    stage nominal and noise-free: no plant perturbation, no measurement noise, an ideal encoder. The reset
    seed then draws nothing, so every seed gives the same episode of a contour (:data:`SAME_EPISODE_NOTE`).

    >>> nominal_noise_free({}), nominal_noise_free({"saturation_v": 5.0}), nominal_noise_free(ROBUST_OPTIONS)
    (True, True, False)
    """
    return not (env_options.get("plant_perturbation") or env_options.get("noise_std_um")
                or env_options.get("encoder_resolution_um"))
