"""Score policies on ``PDILCStage-v0``: one command, fixed seeds and contours, a table and plots.

``python -m pdilc_gym.baselines.score`` (console command ``pdilc-score``) with no arguments scores every
baseline of :mod:`pdilc_gym.baselines.policies` on the paper's contours (``sector``, ``parabola``), each on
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

A baseline applies to the laws listed in :data:`pdilc_gym.baselines.policies.POLICIES` (``paper-pdilc`` to
``pdilc`` only, ...); other (policy, law) pairs are skipped and listed as *n/a*, not as failures. A
model file (SB3 ``.zip``) is scored on the laws of ``--laws`` whose action space has its shape,
in an env made with the action set of that shape (``gains``, else ``gains+filter``: an 8-component
PDILC model runs with ``action_set="gains+filter"``; :func:`model_action_sets`); the others are n/a too.
A run that raises is recorded with its error (status ``failed``); the other runs carry on and every output is still written.

The norm-optimal reference (``--no-reference`` to skip) runs on the physics core, not in the
environment: :class:`pdilc_gym.normopt.NormOptimalLaw` (lifted model of the nominal plant, no
Q-filter) in :class:`pdilc_gym.ilc.ILCBatch`, on the same stage options, seeded with the run's seed.
It needs the plant model, so it is *outside the action space* and is labelled so everywhere.

A run's outputs are written as one set (:mod:`pdilc_gym.baselines.score.output`): built in a hidden folder
beside ``--out`` and swapped in, so a reader sees the previous run's files or the new run's, and an
interrupted run leaves neither a mix nor temporary files. JSON is written with ``allow_nan=False``:
non-finite values are null. ``--out docs`` (the repository's ``docs``
directory: the committed report) writes only ``SCORES.md`` and ``figures/scores_*.png`` unless
``--data`` is given.

``--suite paper | generalization | robust`` runs a fixed suite and adds its summary
(:mod:`pdilc_gym.baselines.score.suites`); ``--tuned FILE`` scores the ``tuned-*`` baselines from another
data file of :mod:`pdilc_gym.baselines.tune`; model files with an rl-zoo ``vecnormalize.pkl`` beside them
are scored with its observation statistics (:mod:`pdilc_gym.baselines.policies`).

Modules
-------
=====================  =====================================================================
``config``             constants: env id, schema id, defaults, thresholds, suites
``schema``             :data:`SCORES_SCHEMA` and its validator :func:`validate_scores`
``checks``             argument checks that need no run: repeats, seeds, trials, ``--tuned`` files
``runner``             jobs, one episode per job (failures isolated), the reference, :func:`score`
``suites``             the suites' contours, options and summary
``report``             ``scores.json`` / ``scores.csv`` / ``SCORES.md`` text from the numbers
``plots``              the figures (public helpers :func:`figure`, :func:`png`, :func:`plot_rms`, ...)
``output``             :func:`write_outputs`: the run's files as one set
``cli``                the command line (:func:`main`)
=====================  =====================================================================

Every name of the former single module ``baselines/score.py`` is importable from here.
"""

from __future__ import annotations

from pdilc_gym._io import atomic_write_bytes, atomic_write_text
from pdilc_gym._io import finite as _finite  # noqa: F401  (former private name)
from pdilc_gym._io import json_safe as _json_safe  # noqa: F401  (former private name)
from pdilc_gym.baselines.score.checks import check_distinct, check_seeds, check_trials, check_tuned_use
from pdilc_gym.baselines.score.cli import build_parser, check_env_options, main, parse_key_value, parse_seeds
from pdilc_gym.baselines.score.config import (
                                    DEFAULT_CONTOURS,
                                    DEFAULT_OUT,
                                    DEFAULT_SEEDS,
                                    DEFAULT_TRIALS,
                                    ENV_ID,
                                    ENV_OPTIONS,
                                    MAX_WORKERS,
                                    REFERENCE_LABEL,
                                    REFERENCE_NAME,
                                    REPO_ROOT,
                                    ROBUST_OPTIONS,
                                    SCHEMA_ID,
                                    SUITE_STAGE_OPTIONS,
                                    SUITE_THRESHOLDS_PCT,
                                    SUITES,
                                    THRESHOLDS_PCT,
                                    suite_changes,
)
from pdilc_gym.baselines.score.output import run_output_files, write_outputs
from pdilc_gym.baselines.score.plots import figure, plot_path, plot_rms, png, quiet
from pdilc_gym.baselines.score.report import (
                                    best_policies,
                                    dumps_scores,
                                    fmt_value,
                                    policy_label,
                                    policy_labels,
                                    render_markdown,
                                    render_suite,
                                    slug,
                                    to_csv,
)
from pdilc_gym.baselines.score.runner import (
                                    check_args,
                                    contour_label,
                                    curve_metrics,
                                    make_env,
                                    model_action_sets,
                                    policy_kind,
                                    resolve_contour,
                                    run_job,
                                    score,
                                    summarise,
)
from pdilc_gym.baselines.score.schema import SCORES_SCHEMA, validate, validate_scores
from pdilc_gym.baselines.score.suites import suite_contours, suite_env_options, suite_summary, test_split_contours

# the former private names (pdilc_gym.agents.evaluate and older scripts import some of them)
_figure, _png, _quiet = figure, png, quiet
_seeds, _parser, _check_args, _check_env_options = parse_seeds, build_parser, check_args, check_env_options
_policy_label, _slug, _fmt, _policy_kind = policy_label, slug, fmt_value, policy_kind
_REPO_ROOT = REPO_ROOT

__all__ = [
    "main", "score", "run_job", "make_env", "resolve_contour", "contour_label", "curve_metrics", "summarise",
    "validate", "validate_scores", "SCORES_SCHEMA", "SCHEMA_ID", "ENV_ID", "DEFAULT_CONTOURS", "DEFAULT_SEEDS",
    "DEFAULT_TRIALS", "DEFAULT_OUT", "THRESHOLDS_PCT", "SUITE_THRESHOLDS_PCT", "REFERENCE_NAME", "REFERENCE_LABEL",
    "ENV_OPTIONS", "MAX_WORKERS", "SUITES", "ROBUST_OPTIONS", "write_outputs", "run_output_files", "dumps_scores", "to_csv",
    "render_markdown", "render_suite", "best_policies", "policy_label", "policy_labels", "slug", "fmt_value",
    "figure", "png", "plot_rms", "plot_path", "quiet", "parse_seeds", "parse_key_value", "build_parser",
    "check_args", "check_distinct", "check_seeds", "check_trials", "check_tuned_use", "check_env_options",
    "policy_kind", "suite_contours", "suite_env_options", "suite_summary", "suite_changes", "SUITE_STAGE_OPTIONS",
    "test_split_contours", "atomic_write_bytes", "atomic_write_text", "model_action_sets",
]
