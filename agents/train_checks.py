"""The checks of a training configuration that need no SB3 (:meth:`pdilc_gym.agents.train.TrainConfig.validate`),
and the rl extra's absence (:func:`rl_missing`)."""

from __future__ import annotations

import numpy as np

from pdilc_gym._ray import missing_rl_module
from pdilc_gym.baselines.score import MAX_WORKERS, check_seeds, check_trials
from pdilc_gym.contours.procedural import check_training_contour

__all__ = ["ENV_ID", "VEC_ENVS", "MAX_N_ENVS", "check_env_options", "check_ints", "rl_missing"]

ENV_ID = "PDILCStage-v0"
VEC_ENVS = ("batched", "dummy", "subproc")
#: Most envs of a run (``subproc``: at most the scorer's MAX_WORKERS processes; each member holds about 1 MB).
MAX_N_ENVS = 4096
_OWN_OPTIONS = ("law", "max_trials")  # set with their own options, never in env_kwargs


def rl_missing(exc: ModuleNotFoundError) -> str:
    """The missing module's name when it is the rl extra's (:func:`pdilc_gym._ray.missing_rl_module`); ``exc``
    again otherwise."""
    name = missing_rl_module(exc)
    if name is None:
        raise exc
    return name


def check_env_options(cfg) -> None:
    """The env, vec_env, budget and seed options of ``cfg`` (a :class:`~pdilc_gym.agents.train.TrainConfig`)."""
    if cfg.vec_env not in VEC_ENVS:
        raise ValueError(f"unknown vec_env {cfg.vec_env!r}; valid: {', '.join(VEC_ENVS)}")
    if cfg.vec_env != "batched" and cfg.is_bench:
        raise ValueError(f"vec_env {cfg.vec_env!r} is for {ENV_ID}; {cfg.env} trains in the batched VecEnv")
    if isinstance(cfg.time_budget_s, bool) or not (isinstance(cfg.time_budget_s, (int, float))
                                                   and cfg.time_budget_s > 0):
        raise ValueError(f"time_budget_s must be a positive number of seconds, got {cfg.time_budget_s!r}")
    check_seeds(cfg.eval_seeds, "eval_seeds")  # the final evaluation's scorer would refuse a repeat after training
    if cfg.final_eval and cfg.max_trials is not None:
        check_trials(cfg.max_trials, "max_trials (--final-eval scores them)")
    for bad in _OWN_OPTIONS + (() if cfg.is_bench else ("contour",)):
        if bad in cfg.env_kwargs:
            raise ValueError(f"set {bad} with its own option, not in env_kwargs")
    check_training_contour(cfg.env_kwargs.get("contour"))
    if cfg.env_kwargs.get("contour_split", "train") != "train":
        raise ValueError("training draws its contours from the train split: contour_split must be 'train', "
                         f"got {cfg.env_kwargs['contour_split']!r} (validation is the evaluation's, test the score's)")
    if cfg.final_eval and cfg.is_bench:
        raise ValueError(f"--final-eval scores {ENV_ID} runs; score {cfg.env} models with "
                         "python -m pdilc_gym.agents.evaluate")


def check_ints(cfg) -> None:
    """The integer options of ``cfg`` (a :class:`~pdilc_gym.agents.train.TrainConfig`) and their ranges."""
    for name, lo in (("timesteps", 1), ("n_envs", 1), ("max_trials", 1), ("threads", 1), ("eval_freq", 0),
                     ("eval_episodes", 1), ("checkpoint_freq", 0), ("seed", 0), ("eval_seed", 0)):
        v = getattr(cfg, name)
        if v is None and name in ("timesteps", "n_envs", "max_trials"):
            continue
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
    if cfg.n_envs is not None and cfg.n_envs > (most := MAX_WORKERS if cfg.vec_env == "subproc" else MAX_N_ENVS):
        raise ValueError(f"n_envs must be at most {most} with vec_env={cfg.vec_env!r}, got {cfg.n_envs}")
