"""Train a Stable-Baselines3 agent that schedules the ILC learning of ``PDILCBench-v2`` (or ``-v1``, ``-v0``, ``PDILCStage-v0``).

``python -m pdilc_gym.agents.train`` (console command ``pdilc-train``). A full benchmark run::

    python -m pdilc_gym.agents.train --algo ppo --seeds 0 1 2 --tensorboard results/tb --out results/agents

trains PPO on the benchmark setting (``PDILCBench-v2``: a new procedural contour of the TRAIN split at every reset,
plant perturbation 0.2, a 0.5 um encoder, 0.5 um noise, the ``gains+filter`` action set with the wide gain ranges,
trial 0's contour and axis RMS observed, PDILC, 20 trials) in :class:`pdilc_gym.agents.vec_env.BatchedPDILCVecEnv`
(the ``n_envs`` stages stepped in one batched physics call), one run per seed, one after the other. Each run writes
its directory ``<out>/<name>/`` (``name`` defaults to ``<algo>_<law>_<bench_v2|bench_v1|bench|contour>_s<seed>``,
``bench`` for PDILCBench-v0; files: :mod:`pdilc_gym.agents.runs`):

* ``model.zip``, ``vecnormalize.pkl`` (only when normalizing) and ``config.json``: the final model
  and its full configuration (versions, git commit, command line, the hyper-parameters as used,
  the env options, timings, the training curve and the validation curve);
* ``best/``: the same three files for the model with the best validation score;
* ``checkpoints/<steps>/``: the model, ``vecnormalize.pkl``, the replay buffer (off-policy
  algorithms, latest checkpoint only) and the configuration, every ``--checkpoint-freq`` steps.

Options
-------
``--algo``: ``ppo``, ``sac``, ``td3`` (Stable-Baselines3) or an sb3-contrib algorithm if installed
(``tqc``, ``trpo``, ``crossq``, ``ars``). ``--env PDILCBench-v2`` (default), ``PDILCBench-v1`` (without trial 0's
axis RMS observed), ``PDILCBench-v0`` (the standard gain ranges, kp to 3.2) or ``PDILCStage-v0`` (the paper's nominal
stage on ``--contour sector|parabola|mixed``, gains only); ``--env-kwarg KEY=VALUE`` overrides an env option (e.g.
``plant_perturbation=0.1``, ``contour=random:arcs``; training always draws from the train split, and a validation or
test contour such as ``test/smooth/001`` is refused); ``--law``, ``--max-trials``.

Hyper-parameters are data: ``--hyperparams-file FILE`` (default the packaged ``agents/hyperparams/<algo>.yml``),
rl-baselines3-zoo's format, the entry of the env id (:mod:`pdilc_gym.agents.hparams`; the same file works with
``python -m rl_zoo3.train --algo ppo --env PDILCBench-v0 --gym-packages pdilc_gym -conf FILE``). Its ``n_envs`` and
``n_timesteps`` are the defaults of ``--n-envs`` and ``--timesteps``, its ``normalize`` that of ``--normalize`` /
``--no-normalize``; ``--hp KEY=VALUE`` overrides a constructor argument (VALUE parsed as JSON, or zoo's string form
for ``policy_kwargs``: ``--hp 'policy_kwargs=dict(net_arch=[32, 32])'``). The file's and the overrides' values are
checked before any work (:func:`pdilc_gym.agents.hparams.check_values`: kinds, ranges such as ``n_steps >= 1`` and
``gamma`` in [0, 1], ``net_arch``), so SB3 never meets one it would crash on.

Validation: every ``--eval-freq`` steps (and at the end) the model plays ``--eval-episodes`` (default 16)
deterministic episodes on the VALIDATION split (never the test split), always the same seeds (``--eval-seed`` ..),
with the training's plant perturbation and sensor settings, the scorer's divergence rule (not a run's own
``divergence_factor``) and ``VecNormalize`` in eval mode; the score is the median
final contour RMS (a diverged episode counts as infinite), and the best model, kept in ``best/``, is the one with the
fewest diverged validation episodes and, among those, the lowest median. ``PDILCStage-v0`` evaluates on its own
contour(s) (its named contours have no split).

Checkpoints and resume: ``--checkpoint-freq K`` (steps); ``--resume`` continues a run from its latest checkpoint (its
weights, ``VecNormalize`` statistics, replay buffer, curves and step count: ``--timesteps`` is the run's total, the
model's ``num_timesteps`` goes on from the checkpoint's step; the checkpoint's hyper-parameters are used (a note says
so when the file or ``--hp`` differ); the algorithm, env options and ``n_envs`` must be the run's own, checked before
any work). The end of a run (its budget of steps or of time) is checkpointed too, so ``--resume --timesteps <more>``
extends a finished run. A run directory that exists is refused without ``--resume`` or ``--overwrite``.
``--trained-agent MODEL.zip`` (``-i``, rl-zoo's) starts a new run from a model, in a setting that may differ
(:mod:`pdilc_gym.agents.finetune`).

``--tensorboard DIR``: SB3's TensorBoard logs (``DIR/<name>_<N>``, the next free N; a resumed run goes on in its own,
``training.tensorboard_dir`` of its record) plus ``pdilc/train_final_rms_um_median``,
``pdilc/train_diverged_fraction``, ``eval/median_final_rms_um`` and ``eval/diverged_fraction``. ``--time-budget-s``
(default 3600) stops a run early (saved anyway, the configuration says so). ``--final-eval`` (``PDILCStage-v0`` only)
scores the final model against the baselines with :func:`pdilc_gym.agents.evaluate.score_models`; the benchmark's
suites are scored by ``python -m pdilc_gym.agents.evaluate``.

The task
--------
One episode is one ILC run of ``max_trials`` trials after the PID-only trial 0; each step the agent picks the gains
(and, in ``gains+filter``, the Q cutoff and the lead) of the next update. The reward ``log(RMS_{j-1} / RMS_j)``
telescopes: the undiscounted return is ``log(RMS_0 / RMS_final)``, hence ``gamma = 1.0`` for PPO; SAC/TD3 keep ``gamma
= 0.99`` (soft values add an entropy term per step). The end of the run is a termination (the env's
``end_of_run="terminate"``). Compute: ``torch.set_num_threads(1)`` (``--threads``), CPU only; ``--vec-env
dummy|subproc`` for SB3's own VecEnvs (``PDILCStage-v0``). """

from __future__ import annotations

import argparse
import dataclasses
import os
import shlex
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import gymnasium as gym

from pdilc_gym._argparse import INTERRUPTED, ArgumentParser, float_arg, int_arg, interrupted, sigterm_as_interrupt
from pdilc_gym._io import git_commit, made_dir
from pdilc_gym._ray import extra_hint
from pdilc_gym.agents import CONTOUR_CHOICES, MIXED_CONTOURS
from pdilc_gym.agents import finetune as FT
from pdilc_gym.agents import hparams as H
from pdilc_gym.agents import runs as R
from pdilc_gym.agents.evaluate import compact_summary, default_baselines, format_table, score_models
from pdilc_gym.agents.hparams import hyperparams, whole_rollouts_note  # noqa: F401  (part of this module's API)
from pdilc_gym.agents.jsonfmt import dumps
from pdilc_gym.agents.train_checks import ENV_ID, VEC_ENVS, check_env_options, check_ints, rl_missing

try:  # the rl extra (stable-baselines3, torch): without it --help still works and a run says what to install
    from pdilc_gym.agents.callbacks import VALIDATION_METRIC, ValidationEval, make_callback
    from pdilc_gym.agents.vec_env import BatchedPDILCVecEnv
    _RL_MISSING: str | None = None
except ModuleNotFoundError as _exc:
    _RL_MISSING = rl_missing(_exc)
from pdilc_gym.agents.wrappers import EndOfRunTermination, MixedContour  # noqa: F401  (re-exported)
from pdilc_gym.baselines.score import parse_key_value
from pdilc_gym.divergence import DIVERGENCE_FACTOR

__all__ = ["ENV_ID", "ENV_IDS", "BENCH_ID", "SCHEMA_ID", "DEFAULT_OUT", "TrainConfig", "MixedContour", "EndOfRunTermination",
           "make_env", "make_vec", "env_options", "eval_contours", "hyperparams", "dumps", "train", "whole_rollouts_note",
           "main"]

#: The default env: the benchmark preset with the wide gain ranges and trial 0's scales observed.
BENCH_ID = "PDILCBench-v2"
#: The benchmark presets (each trains on the train split and validates on the validation split).
BENCH_IDS = (BENCH_ID, "PDILCBench-v1", "PDILCBench-v0")
ENV_IDS = (*BENCH_IDS, ENV_ID)
SCHEMA_ID = "pdilc-gym/agent/2"
DEFAULT_OUT = "results/agents"
_RUN_WHERE = {"PDILCBench-v0": "bench", "PDILCBench-v1": "bench_v1", "PDILCBench-v2": "bench_v2"}  # run names


def _bench_kwargs(env_id: str = BENCH_ID) -> dict[str, Any]:
    """The registered keywords of a benchmark preset."""
    import gymnasium as gym

    import pdilc_gym  # noqa: F401  (registers the ids)

    return dict(gym.spec(env_id).kwargs)


# ---------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class TrainConfig:
    """One training run (frozen; :meth:`validate` raises ``ValueError`` with a clear message).

    ``None`` fields take their value from the env preset or the hyper-parameter file
    (:meth:`resolved`). See the module docstring for the meaning of each option.

    Parameters
    ----------
    algo : str
        A name of :func:`pdilc_gym.agents.hparams.available_algos`.
    env_id : str or None
        ``"PDILCBench-v0"`` or ``"PDILCStage-v0"``; None: ``PDILCStage-v0`` if ``contour`` is given, else the benchmark.
    contour : str or None
        ``PDILCStage-v0`` only: ``"sector"`` (default), ``"parabola"`` or ``"mixed"``.
    law : str or None
        Learning law (default: the preset's, ``"pdilc"``).
    timesteps, n_envs : int or None
        Total environment steps of the run and parallel envs (default: the YAML's ``n_timesteps``, ``n_envs``).
    max_trials : int or None
        Learning trials per episode (default 20).
    env_kwargs : mapping
        Other env options (``contour`` too for ``PDILCBench-v0``).
    hyperparams : mapping
        ``--hp`` overrides of the YAML entry.
    hyperparams_file : str or None
        The zoo YAML file (default the packaged one of ``algo``).
    normalize : bool or None
        ``VecNormalize`` (observations and rewards); None: the YAML's ``normalize``.
    eval_freq, eval_episodes, eval_seed : int
        Validation evaluations every ``eval_freq`` steps and at the end (``eval_freq=0``: none), of
        ``eval_episodes`` episodes seeded ``eval_seed + i``.
    checkpoint_freq : int
        Steps between checkpoints (0: none).
    tensorboard : str or None
        SB3's ``tensorboard_log`` directory.
    resume, overwrite : bool
        Continue the run from its latest checkpoint / remove an existing run directory first.
    eval_seeds : tuple of int
        Seeds of the optional final scorer evaluation (``final_eval``).
    time_budget_s : float
        Wall-clock limit of this invocation's training [s].
    trained_agent : str or None
        A model ``.zip`` to start from (rl-zoo's ``--trained-agent``): its weights and saved
        hyper-parameters, loaded without unpickling (:func:`pdilc_gym.baselines.model_loading.load_sb3_model`),
        trained on in this run's env (its options may differ, e.g. a stricter ``divergence_factor``);
        ``{seed}`` in the path is the run's seed. Excludes ``resume``, ``hyperparams`` and ``normalize``.
    """

    algo: str = "ppo"
    env_id: str | None = None
    contour: str | None = None
    law: str | None = None
    timesteps: int | None = None
    seed: int = 0
    out: str = DEFAULT_OUT
    name: str | None = None
    n_envs: int | None = None
    vec_env: str = "batched"
    max_trials: int | None = None
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    hyperparams: Mapping[str, Any] = field(default_factory=dict)
    hyperparams_file: str | None = None
    normalize: bool | None = None
    eval_freq: int = 10_000
    eval_episodes: int = 16
    eval_seed: int = 1000
    checkpoint_freq: int = 50_000
    tensorboard: str | None = None
    resume: bool = False
    overwrite: bool = False
    eval_seeds: tuple[int, ...] = (0, 1, 2)
    time_budget_s: float = 3600.0
    final_eval: bool = False
    threads: int = 1
    progress: bool = True
    trained_agent: str | None = None

    @property
    def trained_agent_path(self) -> Path | None:
        """``trained_agent`` with ``{seed}`` replaced by the run's seed (None without one)."""
        return None if self.trained_agent is None else Path(str(self.trained_agent).replace("{seed}", str(self.seed)))

    # ------------------------------------------------------------------ derived
    @property
    def env(self) -> str:
        """``env_id``, or (None) ``PDILCStage-v0`` when a ``contour`` is given (the old command lines), else the benchmark."""
        return self.env_id or (ENV_ID if self.contour is not None else BENCH_ID)

    @property
    def is_bench(self) -> bool:
        return self.env in BENCH_IDS

    @property
    def run_name(self) -> str:
        where = _RUN_WHERE.get(self.env, self.contour or "sector")
        return self.name or f"{self.algo}_{self.law or 'pdilc'}_{where}_s{self.seed}"

    @property
    def run_dir(self) -> Path:
        return Path(self.out) / self.run_name

    @property
    def model_path(self) -> Path:
        return self.run_dir / R.MODEL_FILE

    @property
    def json_path(self) -> Path:
        return self.run_dir / R.CONFIG_FILE

    def hyperparams_used(self) -> dict[str, Any]:
        """The YAML entry of ``env_id`` with the ``--hp`` overrides and ``normalize`` (checked)."""
        hp = H.load_hyperparams(self.algo, self.env, self.hyperparams_file)
        if self.hyperparams:
            hp = H.merge_overrides(hp, self.hyperparams, self.algo)
        if self.normalize is not None:
            hp["normalize"] = H.normalize_options(self.normalize) or False
        return hp

    def resolved(self) -> TrainConfig:
        """The configuration with every ``None`` filled in (preset, YAML)."""
        hp = self.hyperparams_used()
        return dataclasses.replace(
            self,
            env_id=self.env,
            contour=self.contour if self.contour is not None or self.is_bench else "sector",
            law=self.law or (_bench_kwargs(self.env)["law"] if self.is_bench else "pdilc"),
            max_trials=int(self.max_trials or (_bench_kwargs(self.env)["max_trials"] if self.is_bench else 20)),
            timesteps=int(self.timesteps or hp.get("n_timesteps", 30_000)),
            n_envs=int(self.n_envs or hp.get("n_envs", 4)),
        )

    def validate(self) -> TrainConfig:
        """Check every option (before any work); returns ``self``."""
        from pdilc_gym.envs.config import TRAIN_DRAW_OPTIONS, EnvConfig
        from pdilc_gym.laws import LAWS

        algos = H.available_algos()
        if self.algo not in algos:
            raise ValueError(f"unknown algo {self.algo!r}; valid: {', '.join(algos)}")
        if self.env not in ENV_IDS:
            raise ValueError(f"unknown env {self.env_id!r}; valid: {', '.join(ENV_IDS)}")
        if self.contour is not None and self.is_bench:
            raise ValueError(f"--contour is for {ENV_ID}; {self.env} draws contour='random' from the train split "
                             "(override with --env-kwarg contour=random:<family>)")
        if self.contour is not None and self.contour not in CONTOUR_CHOICES:
            raise ValueError(f"unknown contour {self.contour!r}; valid: {', '.join(CONTOUR_CHOICES)}")
        if self.law is not None and self.law not in LAWS:
            raise ValueError(f"unknown law {self.law!r}; valid: {', '.join(LAWS)}")
        check_ints(self)
        check_env_options(self)
        if self.name is not None and (not self.name or os.sep in self.name or self.name.endswith(".zip")
                                      or self.name in (".", "..")):
            raise ValueError(f"name must be a plain file stem (a directory name: no '/', no .zip), got {self.name!r}")
        if self.resume and self.overwrite:
            raise ValueError("--resume and --overwrite exclude each other")
        if self.resume and self.trained_agent is not None:
            raise ValueError("--trained-agent starts a new run from a model; --resume continues a run from its "
                             "checkpoint: give one of them")
        res = self.resolved()  # the YAML file and the --hp overrides raise here
        H.check_values(res.algo, res.hyperparams_used(), n_envs=res.n_envs)  # and with the run's n_envs (--n-envs)
        EnvConfig.from_kwargs(**env_options(res))  # unknown or bad env options raise here
        R.check_run_dir(res, R.resume_options(res, recorded_env_kwargs(res)) if res.resume else None)
        if self.trained_agent is not None:
            kw = {k: v for k, v in env_options(res).items() if k not in ("contour", "contour_split", *TRAIN_DRAW_OPTIONS)}
            FT.check_trained_agent(res.trained_agent_path, res.algo, kw, bool(self.hyperparams or self.normalize))
        return self


def recorded_env_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    """``config.env_kwargs`` of the record: the env options but the contour, law and trials (their own options)."""
    return {k: v for k, v in env_options(cfg).items() if k not in ("contour", "law", "max_trials")}


def eval_contours(contour: str) -> tuple[str, ...]:
    """The contours a ``PDILCStage-v0`` model trained on ``contour`` is evaluated on (both for ``"mixed"``)."""
    return MIXED_CONTOURS if contour == "mixed" else (contour,)


def env_options(cfg: TrainConfig) -> dict[str, Any]:
    """The env keywords of a resolved ``cfg`` (``contour`` of ``"mixed"``: its first contour)."""
    base = _bench_kwargs(cfg.env) if cfg.is_bench else {}
    contour = cfg.contour if not cfg.is_bench else base.get("contour")
    if contour == "mixed":
        contour = MIXED_CONTOURS[0]
    return {**base, "contour": contour, **dict(cfg.env_kwargs), "law": cfg.law, "max_trials": int(cfg.max_trials)}


# ---------------------------------------------------------------------------- environments
def make_env(contour: str, law: str, max_trials: int = 20, env_kwargs: Mapping[str, Any] | None = None) -> gym.Env:
    """``gym.make(ENV_ID, ...)`` for ``contour`` (wrapped in :class:`MixedContour` for ``"mixed"``)."""
    import pdilc_gym  # noqa: F401  (registers the ids)

    base = MIXED_CONTOURS[0] if contour == "mixed" else contour
    env = gym.make(ENV_ID, contour=base, law=law, max_trials=int(max_trials), **dict(env_kwargs or {}))
    if contour == "mixed":
        env = MixedContour(env, MIXED_CONTOURS)
    return env


def make_vec(cfg: TrainConfig, seed: int | None = None):
    """The training ``VecEnv`` of a resolved ``cfg``, member ``i`` seeded ``seed + i`` (default ``cfg.seed``).

    ``"batched"``: :class:`pdilc_gym.agents.vec_env.BatchedPDILCVecEnv` (``mixed_contours`` stands in for
    :class:`MixedContour`, with the ``Monitor`` statistics); ``"dummy"`` / ``"subproc"``
    (``PDILCStage-v0``): SB3's ``make_vec_env`` (each env in a ``Monitor``). ``batched`` and ``dummy``
    give exactly the same observations, rewards, dones and infos (``tests/test_agents_vec_env.py``)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    cfg = cfg.resolved()
    seed = cfg.seed if seed is None else int(seed)
    mixed = MIXED_CONTOURS if cfg.contour == "mixed" else None
    if cfg.vec_env == "batched":
        return BatchedPDILCVecEnv(int(cfg.n_envs), seed=seed, mixed_contours=mixed, **env_options(cfg))
    kwargs = dict(contour=cfg.contour, law=cfg.law, max_trials=cfg.max_trials, env_kwargs=dict(cfg.env_kwargs))
    if cfg.vec_env == "subproc":
        return make_vec_env(make_env, n_envs=cfg.n_envs, seed=seed, env_kwargs=kwargs, vec_env_cls=SubprocVecEnv,
                            vec_env_kwargs=dict(start_method="fork" if hasattr(os, "fork") else "spawn"))
    return make_vec_env(make_env, n_envs=cfg.n_envs, seed=seed, env_kwargs=kwargs, vec_env_cls=DummyVecEnv)


# ---------------------------------------------------------------------------- the run's document
def _document(cfg: TrainConfig, hp: Mapping[str, Any], run: Mapping[str, Any], model, log: Mapping[str, Any]):
    """The ``config.json`` of the run now (also written beside each checkpoint and the best model)."""
    wall = log.get("wall_offset_s", 0.0) + (time.perf_counter() - run["t_train"] if run.get("t_train") else 0.0)
    done = int(model.num_timesteps)
    return {
        "schema": SCHEMA_ID, "name": cfg.run_name, "env_id": cfg.env, "algo": cfg.algo, "model": R.MODEL_FILE,
        "vecnormalize": R.VECNORM_FILE if hp.get("normalize") else None,
        "command": run["command"],
        "commands": [*log.get("commands_before", []), run["command"]],  # a resumed run: every command, in order
        "created_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "git_commit": run["git_commit"],
        "git_dirty": run["git_dirty"],
        "versions": run["versions"],
        "config": {**asdict(cfg), "env_kwargs": recorded_env_kwargs(cfg), "hyperparams": dict(cfg.hyperparams),
                   "eval_seeds": [int(s) for s in cfg.eval_seeds]},
        "eval_contours": list(eval_contours(cfg.contour)) if not cfg.is_bench else [],
        "hyperparams_file": run["hyperparams_file"],
        "hyperparams": {**dict(hp), "n_envs": int(cfg.n_envs), "n_timesteps": int(cfg.timesteps)},
        "policy_kwargs": dict(hp.get("policy_kwargs") or {}),
        "env_spec_kwargs": run["env_spec_kwargs"],
        "validation": {"split": "validation" if cfg.is_bench or str(cfg.contour).startswith("random") else None,
                       "episodes": int(cfg.eval_episodes), "seeds": [cfg.eval_seed, cfg.eval_seed + cfg.eval_episodes - 1],
                       "metric": VALIDATION_METRIC, "divergence_factor": DIVERGENCE_FACTOR,  # the scorer's rule
                       "contours": list(log.get("eval_contours") or [])},
        "training": {
            "timesteps_requested": int(cfg.timesteps),
            "timesteps_done": done,
            "episodes": int(log["episodes"]),
            "wall_s": round(wall, 2),
            "setup_s": round(run.get("setup_s", 0.0), 2),
            "steps_per_s": round(done / max(wall, 1e-9), 1),  # over the whole run (every segment, evaluations too)
            "stopped_by_budget": bool(log["stopped_by_budget"]),
            "interrupted": bool(log.get("interrupted")),
            "resumed_from": list(log.get("resumed_from", [])),
            "validation_changed": list(log.get("validation_changed", [])), "tensorboard_dir": log.get("tensorboard_dir"),
            "curve": log["curve"],
            "eval_curve": log["eval_curve"],
        },
        "trained_agent": log.get("trained_agent"),
        "best": dict(log["best"], path="best/model.zip") if log.get("best") else None,
        "checkpoints": list(log["checkpoints"]),
        "eval": None,
    }


# ---------------------------------------------------------------------------- training
def _build_model(cfg: TrainConfig, hp: Mapping[str, Any], venv, log: dict[str, Any]):
    """A new model (and ``VecNormalize``), or the latest checkpoint's with ``cfg.resume``."""
    from stable_baselines3.common.vec_env import VecNormalize

    cls = H.algo_class(cfg.algo)
    tb = str(cfg.tensorboard) if cfg.tensorboard else None
    norm = hp.get("normalize") or None
    if cfg.resume:
        ckpt = R.latest_checkpoint(cfg.run_dir)
        prev = R.read_config(ckpt)
        R.restore_log(prev, log)
        log["commands_before"] = list(prev.get("commands") or [prev["command"]])
        log["trained_agent"] = prev.get("trained_agent")
        before = {k: prev["config"].get(k) for k in ("eval_episodes", "eval_seed")}
        if before != {"eval_episodes": cfg.eval_episodes, "eval_seed": cfg.eval_seed}:
            # another validation set: the old best score is not comparable, so the next evaluation sets it
            log["best"], log["eval_contours"] = None, []
            log["validation_changed"] = [*prev["training"].get("validation_changed", []),
                                         {"step": int(prev["training"].get("timesteps_done", 0)), "before": before}]
        vecnorm = None
        if (ckpt / R.VECNORM_FILE).is_file():
            vecnorm = VecNormalize.load(str(ckpt / R.VECNORM_FILE), venv)
            vecnorm.training = True
        model = cls.load(str(ckpt / R.MODEL_FILE), env=vecnorm or venv, device="cpu", tensorboard_log=tb,
                         print_system_info=False)
        if (ckpt / R.REPLAY_FILE).is_file() and hasattr(model, "load_replay_buffer"):
            model.load_replay_buffer(str(ckpt / R.REPLAY_FILE))
        model.set_random_seed(int(cfg.seed) + int(model.num_timesteps))  # a new stream, reproducible
        log["resumed_from"] = [*prev["training"].get("resumed_from", []),
                               {"step": int(model.num_timesteps), "checkpoint": str(ckpt),
                                "params_sha256": R.params_sha256(model)}]
        return model, vecnorm, prev["hyperparams"]
    if cfg.trained_agent is not None:
        return FT.load_trained_agent(cfg.trained_agent_path, cfg.algo, int(cfg.seed), venv, tb, log)
    vecnorm = VecNormalize(venv, gamma=float(hp.get("gamma", 0.99)), **norm) if norm else None
    kwargs = H.sb3_kwargs(hp, int(venv.action_space.shape[0]))
    model = cls("MlpPolicy", vecnorm or venv, seed=int(cfg.seed), device="cpu", verbose=0, tensorboard_log=tb, **kwargs)
    return model, vecnorm, None


def train(cfg: TrainConfig, command: str | None = None) -> dict[str, Any]:
    """Train one run (see the module docstring); returns the final ``config.json`` document."""
    import torch

    cfg.validate()
    cfg = cfg.resolved()
    torch.set_num_threads(int(cfg.threads))
    hp = cfg.hyperparams_used()
    t_start, start_step = time.perf_counter(), R.checkpoint_steps(cfg.run_dir)[-1] if cfg.resume else 0
    # the envs first (a resumed run does not replay its first episodes): options they refuse end it before --overwrite
    venv = R.built_env(lambda: make_vec(cfg, seed=cfg.seed + start_step))
    try:
        if cfg.overwrite:
            R.remove_run(cfg.run_dir)
        with made_dir(cfg.run_dir):  # a run that fails before writing anything leaves no empty directory behind
            return _train(cfg, hp, command, venv, start_step, t_start)
    finally:
        venv.close()


def _train(cfg: TrainConfig, hp: dict[str, Any], command: str | None, venv, start_step: int,
           t_start: float) -> dict[str, Any]:
    """:func:`train` of a validated, resolved ``cfg`` whose run directory exists, in ``venv``."""
    log: dict[str, Any] = {"curve": [], "eval_curve": [], "episodes": 0, "stopped_by_budget": False,
                           "best": None, "checkpoints": []}
    try:
        env_spec_kwargs = venv.get_attr("config", indices=[0])[0].to_kwargs()
    except Exception:  # noqa: BLE001 - informative only
        env_spec_kwargs = None
    model, vecnorm, hp_saved = _build_model(cfg, hp, venv, log)
    log["tensorboard_dir"] = R.own_tensorboard(model, cfg.tensorboard, cfg.run_name, log.get("tensorboard_dir"))
    if hp_saved is not None:
        hp_saved = {k: v for k, v in hp_saved.items() if k not in ("n_envs", "n_timesteps")}
        if hp_saved != {k: v for k, v in hp.items() if k not in ("n_envs", "n_timesteps")}:
            which = "the trained agent's" if cfg.trained_agent is not None and not cfg.resume else "the checkpoint's"
            print(f"note: {cfg.run_name} trains with {which} hyper-parameters (the file or --hp differ)",
                  file=sys.stderr)
        hp = hp_saved
    run = {"command": command or f"pdilc_gym.agents.train.train({cfg.run_name!r})",
           "git_commit": git_commit(Path(__file__).resolve().parents[1]), "git_dirty": R.sources_dirty(),
           "versions": R.versions(), "env_spec_kwargs": env_spec_kwargs, "start_step": int(model.num_timesteps),
           "hyperparams_file": R.repo_relative(cfg.hyperparams_file or H.default_hyperparams_file(cfg.algo))}
    evaluator = None
    if cfg.eval_freq:
        evaluator = ValidationEval(env_options(cfg), cfg.eval_episodes, cfg.eval_seed,
                                   mixed_contours=MIXED_CONTOURS if cfg.contour == "mixed" else None)

    def snapshot() -> dict[str, Any]:
        return _document(cfg, hp, run, model, log)

    opts = dict(name=cfg.run_name, n_envs=cfg.n_envs, max_trials=cfg.max_trials, eval_freq=cfg.eval_freq,
                checkpoint_freq=cfg.checkpoint_freq, time_budget_s=cfg.time_budget_s, timesteps=cfg.timesteps,
                progress=cfg.progress, replay_buffer=hasattr(model, "replay_buffer"))
    callback = make_callback(opts, log, cfg.run_dir, vecnorm, evaluator, snapshot)
    remaining = int(cfg.timesteps) - int(model.num_timesteps)
    note = whole_rollouts_note(model, remaining)
    if note:
        print(f"note: {cfg.run_name}: {note}", file=sys.stderr)
    run["setup_s"] = time.perf_counter() - t_start
    run["t_train"] = time.perf_counter()
    try:
        try:
            if remaining > 0:
                model.learn(total_timesteps=remaining, callback=callback, progress_bar=False, tb_log_name=cfg.run_name,
                            reset_num_timesteps=not cfg.resume)
        except KeyboardInterrupt:  # as rl-zoo: what was learned is saved (no checkpoint: a rollout was cut)
            log["interrupted"] = True
        if cfg.checkpoint_freq and not log.get("interrupted") and int(model.num_timesteps) not in log["checkpoints"]:
            callback.checkpoint()  # the end (of the budget) too: --resume goes on from here
        doc = snapshot()
        run["t_train"] = None
        log["wall_offset_s"] = doc["training"]["wall_s"]
        R.write_bundle_files(cfg.run_dir, model, vecnorm, doc)
        R.write_best_record(cfg.run_dir, doc)
    finally:  # (train closes venv)
        if evaluator is not None:
            evaluator.close()
    if log.get("interrupted"):
        raise R.TrainingInterrupted(cfg.model_path, doc)
    if cfg.final_eval:
        doc["eval"] = _final_eval(cfg)
        R.write_bundle_files(cfg.run_dir, model, vecnorm, doc)
        R.write_best_record(cfg.run_dir, doc)
    return doc


def _final_eval(cfg: TrainConfig) -> dict[str, Any]:
    """The saved model scored against the baselines (``PDILCStage-v0``, :func:`pdilc_gym.agents.evaluate.score_models`)."""
    t_eval = time.perf_counter()
    score_doc = score_models([str(cfg.model_path)], contours=eval_contours(cfg.contour), laws=[cfg.law],
                             seeds=cfg.eval_seeds, trials=cfg.max_trials, env_options=recorded_env_kwargs(cfg),
                             baselines=default_baselines([cfg.law]), progress=False)
    ev = compact_summary(score_doc, names={str(cfg.model_path): cfg.run_name})
    ev["wall_s"] = round(time.perf_counter() - t_eval, 2)
    return ev


# ---------------------------------------------------------------------------- command line
def _algo(name: str) -> str:
    valid = H.available_algos()
    if name not in valid:
        raise argparse.ArgumentTypeError(f"invalid algo {name!r}; valid: {', '.join(valid)}")
    return name


def _parser() -> argparse.ArgumentParser:
    from pdilc_gym.laws import LAWS

    p = ArgumentParser(prog="python -m pdilc_gym.agents.train", description=__doc__.split("\n\n")[0])
    p.add_argument("--algo", type=_algo, default="ppo", help="ppo, sac, td3 or an sb3-contrib algorithm")
    p.add_argument("--env", choices=ENV_IDS, default=None, dest="env_id",
                   help=f"{BENCH_ID} (default, the benchmark setting), PDILCBench-v1 (without trial 0's axis RMS observed), "
                        f"PDILCBench-v0 (standard gain ranges) or {ENV_ID} (paper contours; the default with --contour)")
    p.add_argument("--contour", choices=CONTOUR_CHOICES, default=None,
                   help=f"{ENV_ID} only: training contour (default sector); 'mixed' draws sector or parabola per episode")
    p.add_argument("--law", choices=LAWS, default=None, help="learning law (default pdilc)")
    p.add_argument("--timesteps", type=int_arg, default=None,
                   help="total environment steps of the run (default: the YAML's n_timesteps); PPO and TRPO train "
                        "whole rollouts of n_envs x n_steps, ARS whole iterations: they round it up (a note says so)")
    seeds = p.add_mutually_exclusive_group()
    seeds.add_argument("--seed", type=int_arg, default=None, help="training seed (default 0)")
    seeds.add_argument("--seeds", type=int_arg, nargs="+", default=None, metavar="SEED",
                       help="train one run per seed, one after the other")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"output directory (default {DEFAULT_OUT})")
    p.add_argument("--name", default=None, help="run directory name (default <algo>_<law>_<setting>_s<seed>, setting bench_v2, "
                                                "bench_v1, bench (v0) or the contour; several --seeds: <name>_s<seed>)")
    p.add_argument("--n-envs", type=int_arg, default=None, help="parallel envs (default: the YAML's n_envs)")
    p.add_argument("--vec-env", choices=VEC_ENVS, default="batched",
                   help=f"batched (default): all envs in one batched physics call; dummy / subproc ({ENV_ID} only)")
    p.add_argument("--max-trials", type=int_arg, default=None, help="learning trials per episode (default 20)")
    p.add_argument("--env-kwarg", type=parse_key_value, action="append", default=[], metavar="KEY=VALUE",
                   help="other env option, e.g. plant_perturbation=0.1 (VALUE parsed as JSON)")
    p.add_argument("--hyperparams-file", default=None, metavar="FILE.yml",
                   help="rl-baselines3-zoo YAML file (default: the packaged agents/hyperparams/<algo>.yml)")
    p.add_argument("--hp", type=parse_key_value, action="append", default=[], metavar="KEY=VALUE",
                   help="hyper-parameter override (SB3 constructor argument, VALUE as JSON; --resume uses the checkpoint's)")
    norm = p.add_mutually_exclusive_group()
    norm.add_argument("--normalize", action="store_true", default=None, help="VecNormalize observations and rewards")
    norm.add_argument("--no-normalize", action="store_false", dest="normalize", help="no VecNormalize")
    p.add_argument("--eval-freq", type=int_arg, default=TrainConfig.eval_freq,
                   help=f"steps between validation evaluations (default {TrainConfig.eval_freq:,}; 0: none)")
    p.add_argument("--eval-episodes", type=int_arg, default=16, help="validation episodes per evaluation (default 16)")
    p.add_argument("--eval-seed", type=int_arg, default=1000, help="first seed of the validation episodes (default 1000)")
    p.add_argument("--checkpoint-freq", type=int_arg, default=TrainConfig.checkpoint_freq,
                   help=f"steps between checkpoints (default {TrainConfig.checkpoint_freq:,}; 0: none)")
    p.add_argument("--tensorboard", default=None, metavar="DIR", help="TensorBoard log directory")
    p.add_argument("--resume", action="store_true", help="continue the run from its latest checkpoint")
    p.add_argument("-i", "--trained-agent", default=None, metavar="MODEL.zip",
                   help="start from this model (rl-zoo's option): its weights and saved hyper-parameters, loaded "
                        "without unpickling, trained on in this run's env; '{seed}' in the path is the run's seed")
    p.add_argument("--overwrite", action="store_true", help="remove an existing run directory first")
    p.add_argument("--time-budget-s", type=float_arg, default=TrainConfig.time_budget_s,
                   help=f"wall-clock cap of each run's training [s] (default {TrainConfig.time_budget_s:,.0f} s); "
                        "the run stops there and is saved")
    p.add_argument("--final-eval", action="store_true",
                   help=f"{ENV_ID}: score the final model against the baselines on --eval-seeds")
    p.add_argument("--no-eval", action="store_true", help="no final scorer evaluation (the default; kept for old scripts)")
    p.add_argument("--eval-seeds", type=int_arg, nargs="+", default=None, metavar="SEED", help="--final-eval's (default 0 1 2)")
    p.add_argument("--threads", type=int_arg, default=1, help="torch threads (default 1)")
    p.add_argument("--no-progress", action="store_true")
    return p


def configs_from_args(args: argparse.Namespace) -> list[TrainConfig]:
    """One :class:`TrainConfig` per seed of the parsed command line."""
    seeds = args.seeds if args.seeds is not None else [0 if args.seed is None else args.seed]
    base = dict(
        algo=args.algo, env_id=args.env_id, contour=args.contour, law=args.law, timesteps=args.timesteps,
        out=args.out, n_envs=args.n_envs, vec_env=args.vec_env, max_trials=args.max_trials,
        env_kwargs=dict(args.env_kwarg), hyperparams=dict(args.hp), hyperparams_file=args.hyperparams_file,
        normalize=args.normalize, eval_freq=args.eval_freq, eval_episodes=args.eval_episodes,
        eval_seed=args.eval_seed, checkpoint_freq=args.checkpoint_freq, tensorboard=args.tensorboard,
        resume=args.resume, overwrite=args.overwrite, eval_seeds=tuple(args.eval_seeds or (0, 1, 2)),
        time_budget_s=args.time_budget_s, final_eval=args.final_eval and not args.no_eval, threads=args.threads,
        progress=not args.no_progress, trained_agent=args.trained_agent,
    )
    if len(seeds) != len(set(seeds)):
        raise ValueError(f"--seeds must differ, got {seeds}")
    if args.eval_seeds is not None and not base["final_eval"]:  # they were accepted and ran nothing
        raise ValueError("--eval-seeds are the seeds of --final-eval: give --final-eval too, or drop them")
    name = (lambda s: f"{args.name}_s{s}") if args.name and len(seeds) > 1 else (lambda s: args.name)
    return [TrainConfig(seed=s, name=name(s), **base) for s in seeds]


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The (first) :class:`TrainConfig` of the parsed command line."""
    return configs_from_args(args)[0]


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (``pdilc-train``); returns the exit code (2 for bad arguments)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    if _RL_MISSING is not None:
        print(f"error: training needs the rl extra ({_RL_MISSING} is not installed): {extra_hint('rl')}", file=sys.stderr)
        return 2
    try:
        cfgs = [c.validate() for c in configs_from_args(args)]
    except (ValueError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    command = "python -m pdilc_gym.agents.train" + (" " + shlex.join(argv) if argv else "")
    for cfg in cfgs:
        try:
            with sigterm_as_interrupt():  # SIGTERM saves as Ctrl-C does (it killed the run, nothing saved)
                doc = train(cfg, command=command)
        except R.TrainingInterrupted as exc:
            print(f"{cfg.run_name}: {exc}", file=sys.stderr)
            return INTERRUPTED
        except KeyboardInterrupt:  # in the set-up, before the first step: nothing to save
            return interrupted(f"{cfg.run_name}: stopped in its set-up, before any training step: nothing saved")
        except R.EnvOptionsError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        tr = doc["training"]
        best = doc["best"]
        print(f"trained {cfg.run_name}: {tr['timesteps_done']} steps in {tr['wall_s']:.1f} s "
              f"({tr['steps_per_s']:.0f} steps/s)" + (" (stopped by the time budget)" if tr["stopped_by_budget"] else "")
              + (f"; best validation median {best['median_final_rms_um']:.3g} um at {best['timesteps']} steps"
                 if best else "") + f"; wrote {cfg.run_dir}", file=sys.stderr)
        if doc["eval"]:
            print(format_table(doc["eval"]), file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
