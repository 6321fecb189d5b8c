"""Train a Stable-Baselines3 agent that schedules the ILC learning gains of ``PDILCStage-v0``.

``python -m pdilc_gym.agents.train --algo ppo --contour sector --law pdilc --timesteps 30000 --seed 0 --out
results/agents`` (console command ``pdilc-train``) trains one agent and writes

* ``<out>/<name>.zip``: the SB3 model (``name`` defaults to ``<algo>_<law>_<contour>_s<seed>``);
  the scorer takes it as a policy (``python -m pdilc_gym.baselines.score --policies <out>/<name>.zip``);
* ``<out>/<name>.json``: the configuration, the hyper-parameters, the timesteps done, the wall
  times, the training curve and the final deterministic evaluation (contour RMS per trial,
  reduction, learned gains per trial) of the saved model next to the paper's gains (and
  ``tuned-fixed``, ``pid-only``) on the same seeds, scored by :mod:`pdilc_gym.baselines.score`.

The task
--------
One episode is one ILC run of ``max_trials`` (default 20) learning trials after the PID-only
trial 0; each step the agent picks the six (PDILC, TDILC) or eight (CCILC) learning gains of the
next update, so a policy is a gain *schedule* that may react to the observed errors. The default
reward ``log(RMS_{j-1} / RMS_j)`` telescopes: the undiscounted return is ``log(RMS_0 /
RMS_final)``, exactly the score at the last trial. Hence:

* ``gamma = 1.0`` for PPO (the objective is the final RMS, not an early one; with 20 steps the
  variance cost is small and GAE ``lambda = 0.95`` tempers it). SAC keeps ``gamma = 0.99`` (its
  soft values add an entropy term per step, which ``gamma = 1`` would accumulate undamped).
* The end of the run is a *termination*, not a time-limit truncation (the env's own
  ``end_of_run="terminate"``, its default; :class:`EndOfRunTermination` is kept as an equivalent
  wrapper): the observation holds ``trial_fraction = j / max_trials``, the horizon is part of the
  task, and nothing follows the last trial. SB3 would otherwise bootstrap the return with the
  value of the final observation, a state it never trains on.
* Observations are scale-free (log RMS ratios, energy shares, the last action), rewards are
  ``O(0.1-1)``: no ``VecNormalize`` (so the model ``.zip`` alone is the policy the scorer loads).

``--contour mixed`` draws ``sector`` or ``parabola`` at every reset (wrapper :class:`MixedContour`,
``reset(options={"contour": ...})`` with the environment's own ``np_random``; a seeded reset
reseeds it first, so the draw reproduces) and is evaluated on both.

Hyper-parameters
----------------
:data:`DEFAULT_HYPERPARAMS`; ``--hp KEY=VALUE`` overrides one (JSON values, e.g. ``--hp
learning_rate=1e-4 --hp 'policy_kwargs={"net_arch": [32, 32]}'``); unknown keys are an error.
PPO: ``n_envs=4`` environments x ``n_steps=80`` (4 episodes each) = 320 steps (16 episodes) per
update (many small updates: the budget is a few tens of thousands of steps), 10 epochs of
minibatches of 80, learning rate 5e-4, clip 0.2, no entropy bonus, a
64-64 tanh MLP for the policy and the value, initial action std ``exp(-0.5) = 0.61`` (on the
``[-1, 1]`` action scale; the mean starts at 0, the middle of every gain range).

Compute
-------
``torch.set_num_threads(1)`` (``--threads``), CPU only. ``--vec-env batched`` (default):
:class:`pdilc_gym.agents.vec_env.BatchedPDILCVecEnv`, the ``n_envs`` stages stepped in one batched physics
call (the same observations, rewards, dones and infos as ``dummy``, faster); ``dummy``: SB3's
``DummyVecEnv`` over ``make_vec_env`` (one env after the other, each in a ``Monitor``); ``subproc``:
``SubprocVecEnv``, one worker process per env. ``--time-budget-s`` (default 900) stops the training
early, the model is saved anyway and the JSON says so. A progress bar (tqdm) is drawn on a terminal.
"""

from __future__ import annotations

import argparse
import json
import math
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
import numpy as np

from pdilc_gym._argparse import ArgumentParser
from pdilc_gym.agents import ALGOS, CONTOUR_CHOICES, MIXED_CONTOURS
from pdilc_gym.agents.evaluate import compact_summary, default_baselines, format_table, score_models
from pdilc_gym.agents.jsonfmt import dumps
from pdilc_gym.agents.vec_env import BatchedPDILCVecEnv
from pdilc_gym.agents.wrappers import EndOfRunTermination, MixedContour  # noqa: F401  (EndOfRunTermination: re-exported)
from pdilc_gym.baselines.score import parse_key_value

__all__ = [
    "ENV_ID",
    "SCHEMA_ID",
    "DEFAULT_HYPERPARAMS",
    "DEFAULT_OUT",
    "TrainConfig",
    "MixedContour",
    "EndOfRunTermination",
    "make_env",
    "make_vec",
    "eval_contours",
    "dumps",
    "train",
    "main",
]

ENV_ID = "PDILCStage-v0"
SCHEMA_ID = "pdilc-gym/agent/1"
DEFAULT_OUT = "results/agents"
VEC_ENVS = ("batched", "dummy", "subproc")

#: Hyper-parameters per algorithm (SB3 constructor keyword arguments), see the module docstring.
DEFAULT_HYPERPARAMS: dict[str, dict[str, Any]] = {
    "ppo": dict(
        learning_rate=5e-4, n_steps=80, batch_size=80, n_epochs=10, gamma=1.0, gae_lambda=0.95,
        clip_range=0.2, ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5,
        policy_kwargs=dict(net_arch=[64, 64], log_std_init=-0.5),
    ),
    "sac": dict(
        learning_rate=3e-4, buffer_size=50_000, learning_starts=400, batch_size=256, tau=0.005, gamma=0.99,
        train_freq=1, gradient_steps=1, ent_coef="auto",
        policy_kwargs=dict(net_arch=[64, 64]),
    ),
}


# ---------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class TrainConfig:
    """One training run (frozen; :meth:`validate` raises ``ValueError`` with a clear message).

    Parameters
    ----------
    algo : str
        ``"ppo"`` or ``"sac"``.
    contour : str
        ``"sector"``, ``"parabola"`` or ``"mixed"`` (both, drawn per episode).
    law : str
        ``"pdilc"``, ``"ccilc"`` or ``"tdilc"``.
    timesteps : int
        Environment steps (one step = one ILC trial) to train for (PPO rounds up to whole rollouts).
    seed : int
        Seed of the model, the environments' first resets and the action spaces.
    out : str
        Output directory.
    name : str or None
        File stem; default ``<algo>_<law>_<contour>_s<seed>``.
    n_envs : int
        Parallel environments (default 4).
    vec_env : str
        ``"batched"`` (default, :class:`pdilc_gym.agents.vec_env.BatchedPDILCVecEnv`), ``"dummy"`` or ``"subproc"``.
    max_trials : int
        Learning trials per episode (default 20; the model's observation encodes it).
    env_kwargs : dict
        Other ``gym.make`` keyword arguments (e.g. ``plant_perturbation``), recorded in the JSON.
    hyperparams : dict
        Overrides of :data:`DEFAULT_HYPERPARAMS`.
    eval_seeds : tuple of int
        Seeds of the final evaluation (each passed to ``reset``).
    eval_freq : int
        Steps between the deterministic evaluations of the training curve (0: none).
    time_budget_s : float
        Wall-clock limit of the training [s] (the evaluation comes on top).
    final_eval : bool
        Score the saved model against the baselines at the end.
    threads : int
        ``torch.set_num_threads``.
    progress : bool
        Draw a tqdm progress bar (on a terminal).
    """

    algo: str = "ppo"
    contour: str = "sector"
    law: str = "pdilc"
    timesteps: int = 30_000
    seed: int = 0
    out: str = DEFAULT_OUT
    name: str | None = None
    n_envs: int = 4
    vec_env: str = "batched"
    max_trials: int = 20
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    hyperparams: Mapping[str, Any] = field(default_factory=dict)
    eval_seeds: tuple[int, ...] = (0, 1, 2)
    eval_freq: int = 2000
    time_budget_s: float = 900.0
    final_eval: bool = True
    threads: int = 1
    progress: bool = True

    def validate(self) -> TrainConfig:
        from pdilc_gym.envs.config import EnvConfig
        from pdilc_gym.laws import LAWS

        if self.algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}; valid: {', '.join(ALGOS)}")
        if self.contour not in CONTOUR_CHOICES:
            raise ValueError(f"unknown contour {self.contour!r}; valid: {', '.join(CONTOUR_CHOICES)}")
        if self.law not in LAWS:
            raise ValueError(f"unknown law {self.law!r}; valid: {', '.join(LAWS)}")
        for name, lo in (("timesteps", 1), ("n_envs", 1), ("max_trials", 1), ("threads", 1), ("eval_freq", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        if self.vec_env not in VEC_ENVS:
            raise ValueError(f"unknown vec_env {self.vec_env!r}; valid: {', '.join(VEC_ENVS)}")
        if not (isinstance(self.time_budget_s, (int, float)) and self.time_budget_s > 0):
            raise ValueError(f"time_budget_s must be a positive number of seconds, got {self.time_budget_s!r}")
        if not self.eval_seeds or any(isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0
                                      for s in self.eval_seeds):
            raise ValueError(f"eval_seeds must be one or more non-negative integers, got {self.eval_seeds!r}")
        for bad in ("contour", "law", "max_trials"):
            if bad in self.env_kwargs:
                raise ValueError(f"set {bad} with its own option, not in env_kwargs")
        EnvConfig.from_kwargs(**dict(self.env_kwargs))  # unknown or bad env options raise here
        hyperparams(self.algo, self.hyperparams)  # unknown hyper-parameters raise here
        if self.name is not None and (not self.name or os.sep in self.name or self.name.endswith(".zip")):
            raise ValueError(f"name must be a plain file stem (no directory, no .zip), got {self.name!r}")
        return self

    @property
    def run_name(self) -> str:
        return self.name or f"{self.algo}_{self.law}_{self.contour}_s{self.seed}"

    @property
    def model_path(self) -> Path:
        return Path(self.out) / f"{self.run_name}.zip"

    @property
    def json_path(self) -> Path:
        return Path(self.out) / f"{self.run_name}.json"


def hyperparams(algo: str, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """:data:`DEFAULT_HYPERPARAMS` of ``algo`` with ``overrides``; unknown names raise ``ValueError``."""
    import inspect

    import stable_baselines3 as sb3

    hp = json.loads(json.dumps(DEFAULT_HYPERPARAMS[algo]))  # deep copy
    overrides = dict(overrides or {})
    valid = set(inspect.signature(getattr(sb3, algo.upper()).__init__).parameters) - {
        "self", "policy", "env", "seed", "device", "verbose", "tensorboard_log", "_init_setup_model"}
    unknown = sorted(set(overrides) - valid)
    if unknown:
        raise ValueError(f"unknown {algo.upper()} hyper-parameter(s) {unknown}; valid: {', '.join(sorted(valid))}")
    if "policy_kwargs" in overrides and isinstance(overrides["policy_kwargs"], Mapping):
        hp["policy_kwargs"] = {**hp.get("policy_kwargs", {}), **overrides.pop("policy_kwargs")}
    hp.update(overrides)
    return hp


def eval_contours(contour: str) -> tuple[str, ...]:
    """The contours a model trained on ``contour`` is evaluated on (both for ``"mixed"``)."""
    return MIXED_CONTOURS if contour == "mixed" else (contour,)


# ---------------------------------------------------------------------------- environments
def make_env(contour: str, law: str, max_trials: int = 20, env_kwargs: Mapping[str, Any] | None = None) -> gym.Env:
    """``gym.make(ENV_ID, ...)`` for ``contour`` (wrapped in :class:`MixedContour` for ``"mixed"``)."""
    import pdilc_gym  # noqa: F401  (registers the ids)

    base = MIXED_CONTOURS[0] if contour == "mixed" else contour
    env = gym.make(ENV_ID, contour=base, law=law, max_trials=int(max_trials), **dict(env_kwargs or {}))
    if contour == "mixed":
        env = MixedContour(env, MIXED_CONTOURS)
    return env


def make_vec(cfg: TrainConfig):
    """The training ``VecEnv``, seeded ``seed + i``, the end of the run a termination (the env
    option ``end_of_run``, default ``"terminate"``), with the ``Monitor`` episode statistics SB3 logs.

    ``"batched"``: :class:`pdilc_gym.agents.vec_env.BatchedPDILCVecEnv` (``mixed_contours`` stands in for
    :class:`MixedContour`); ``"dummy"`` / ``"subproc"``: SB3's ``make_vec_env`` (each env in a
    ``Monitor``). ``batched`` and ``dummy`` give exactly the same observations, rewards, dones and
    infos (``tests/test_agents_vec_env.py``)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    if cfg.vec_env == "batched":
        base = MIXED_CONTOURS[0] if cfg.contour == "mixed" else cfg.contour
        return BatchedPDILCVecEnv(cfg.n_envs, seed=cfg.seed, contour=base, law=cfg.law, max_trials=cfg.max_trials,
                                  mixed_contours=MIXED_CONTOURS if cfg.contour == "mixed" else None,
                                  **dict(cfg.env_kwargs))
    kwargs = dict(contour=cfg.contour, law=cfg.law, max_trials=cfg.max_trials, env_kwargs=dict(cfg.env_kwargs))
    if cfg.vec_env == "subproc":
        return make_vec_env(make_env, n_envs=cfg.n_envs, seed=cfg.seed, env_kwargs=kwargs, vec_env_cls=SubprocVecEnv,
                            vec_env_kwargs=dict(start_method="fork" if hasattr(os, "fork") else "spawn"))
    return make_vec_env(make_env, n_envs=cfg.n_envs, seed=cfg.seed, env_kwargs=kwargs, vec_env_cls=DummyVecEnv)


# ---------------------------------------------------------------------------- callbacks
class _EpisodeStats:
    """Episode ends of the training envs (stochastic actions) since the last flush."""

    def __init__(self, default_contour: str) -> None:
        self.default_contour = default_contour
        self.clear()

    def clear(self) -> None:
        self.returns: list[float] = []
        self.finals: dict[str, list[float]] = {}
        self.diverged = 0
        self.episodes = 0

    def add(self, infos: Sequence[Mapping[str, Any]], dones: Sequence[bool]) -> None:
        for info, done in zip(infos, dones):
            if not done:
                continue
            self.episodes += 1
            ep = info.get("episode")
            if ep is not None:
                self.returns.append(float(ep["r"]))
            if info.get("diverged"):
                self.diverged += 1
            else:
                contour = str(info.get("contour", self.default_contour))
                self.finals.setdefault(contour, []).append(float(info["contour_rms_um"]))

    def row(self, timesteps: int, wall_s: float) -> dict[str, Any]:
        return {
            "timesteps": int(timesteps),
            "wall_s": round(wall_s, 2),
            "episodes": self.episodes,
            "ep_return_mean": float(np.mean(self.returns)) if self.returns else None,
            "final_rms_um_mean": {c: float(np.mean(v)) for c, v in sorted(self.finals.items())},
            "diverged_fraction": self.diverged / self.episodes,
        }


def _eval_episode(model, env: gym.Env, seed: int) -> float | None:
    """The contour RMS at the last trial of one deterministic episode (None if it diverged)."""
    obs, info = env.reset(seed=seed)
    done = False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    return None if info["diverged"] else float(info["contour_rms_um"])


def _eval_row(model, cfg: TrainConfig, envs: dict[str, gym.Env], timesteps: int, wall_s: float) -> dict[str, Any]:
    """One deterministic evaluation episode per contour of ``cfg`` (the envs made once, kept in ``envs``)."""
    row: dict[str, Any] = {"timesteps": int(timesteps), "wall_s": round(wall_s, 2)}
    for c in eval_contours(cfg.contour):
        env = envs.get(c)
        if env is None:
            env = envs[c] = make_env(c, cfg.law, cfg.max_trials, cfg.env_kwargs)
        row[c] = _eval_episode(model, env, int(cfg.eval_seeds[0]))
    return row


def _show_eval(cfg: TrainConfig, row: Mapping[str, Any], bar) -> None:
    """The evaluation's RMS in the progress bar, or on stderr without one."""
    text = ", ".join(f"{c} {row[c]:.1f} um" if row[c] is not None else f"{c} diverged"
                     for c in eval_contours(cfg.contour))
    if bar is not None and not bar.disable:
        bar.set_postfix_str(f"eval trial {cfg.max_trials}: {text}", refresh=False)
    else:
        print(f"[{cfg.run_name}] {row['timesteps']} steps, {row['wall_s']:.0f} s: deterministic eval, "
              f"contour RMS at trial {cfg.max_trials}: {text}", file=sys.stderr, flush=True)


def _progress_bar(cfg: TrainConfig):
    """A tqdm bar over the training steps, or None (no ``progress`` or no tqdm)."""
    if not cfg.progress:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=cfg.timesteps, desc=cfg.run_name, unit="step", file=sys.stderr, dynamic_ncols=True, disable=None)


def _close(bar, envs: Mapping[str, gym.Env]) -> None:
    if bar is not None:
        bar.close()
    for env in envs.values():
        env.close()


def _callbacks(cfg: TrainConfig, log: dict[str, Any]):
    from stable_baselines3.common.callbacks import BaseCallback

    class TrainingLog(BaseCallback):
        """Episode ends of the training envs (stochastic actions), flushed every ``every`` steps,
        and a deterministic evaluation episode per contour every ``eval_freq`` steps; stops the
        training when the wall-clock budget is spent."""

        def __init__(self) -> None:
            super().__init__()
            self.every = max(cfg.n_envs * cfg.max_trials * 8, 1)
            self._next_flush = self.every
            self._next_eval = cfg.eval_freq if cfg.eval_freq else math.inf
            self._stats = _EpisodeStats(cfg.contour)
            self._eval_envs: dict[str, gym.Env] = {}
            self.t0 = time.perf_counter()
            self.bar = None

        def _on_training_start(self) -> None:
            self.t0 = time.perf_counter()
            self.bar = _progress_bar(cfg)

        def _on_step(self) -> bool:
            self._stats.add(self.locals["infos"], self.locals["dones"])
            if self.bar is not None:
                self.bar.update(self.training_env.num_envs)
            if self.num_timesteps >= self._next_flush:
                self._flush()
                self._next_flush += self.every
            if self.num_timesteps >= self._next_eval:
                self._evaluate()
                self._next_eval += cfg.eval_freq
            if time.perf_counter() - self.t0 > cfg.time_budget_s:
                log["stopped_by_budget"] = True
                return False
            return True

        def _flush(self) -> None:
            if not self._stats.episodes:
                return
            log["curve"].append(self._stats.row(self.num_timesteps, time.perf_counter() - self.t0))
            log["episodes"] += self._stats.episodes
            self._stats.clear()

        def _evaluate(self) -> None:
            row = _eval_row(self.model, cfg, self._eval_envs, self.num_timesteps, time.perf_counter() - self.t0)
            log["eval_curve"].append(row)
            _show_eval(cfg, row, self.bar)

        def _on_training_end(self) -> None:
            self._flush()
            if cfg.eval_freq:  # the saved model: after the last update (an eval at the same step came before it)
                if log["eval_curve"] and log["eval_curve"][-1]["timesteps"] == self.num_timesteps:
                    log["eval_curve"].pop()
                self._evaluate()
            _close(self.bar, self._eval_envs)

    return TrainingLog()


# ---------------------------------------------------------------------------- training
def _versions() -> dict[str, str]:
    import platform

    import stable_baselines3
    import torch

    import pdilc_gym

    return {"python": platform.python_version(), "numpy": np.__version__, "gymnasium": gym.__version__,
            "stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
            "pdilc_gym": pdilc_gym.__version__}


def train(cfg: TrainConfig, command: str | None = None) -> dict[str, Any]:
    """Train, save ``cfg.model_path``, evaluate (``cfg.final_eval``), write ``cfg.json_path``; return the JSON document."""
    cfg.validate()
    import stable_baselines3 as sb3
    import torch

    from pdilc_gym.baselines.tune import atomic_write_text, git_commit

    torch.set_num_threads(int(cfg.threads))
    hp = hyperparams(cfg.algo, cfg.hyperparams)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    log: dict[str, Any] = {"curve": [], "eval_curve": [], "episodes": 0, "stopped_by_budget": False}
    t_start = time.perf_counter()
    venv = make_vec(cfg)
    try:  # the full env configuration (for "mixed": that of the first contour; resets switch it)
        env_spec_kwargs = venv.get_attr("config", indices=[0])[0].to_kwargs()
    except Exception:  # noqa: BLE001 - informative only
        env_spec_kwargs = None
    model = getattr(sb3, cfg.algo.upper())("MlpPolicy", venv, seed=int(cfg.seed), device="cpu", verbose=0, **hp)
    t_train = time.perf_counter()
    try:
        model.learn(total_timesteps=int(cfg.timesteps), callback=_callbacks(cfg, log), progress_bar=False)
    finally:
        venv.close()
    train_wall = time.perf_counter() - t_train
    model.save(cfg.model_path)
    doc: dict[str, Any] = {
        "schema": SCHEMA_ID,
        "name": cfg.run_name,
        "model": str(cfg.model_path),
        "command": command or f"pdilc_gym.agents.train.train({cfg.run_name!r})",
        "created_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "git_commit": git_commit(Path(__file__).resolve().parents[1]),
        "versions": _versions(),
        "env_id": ENV_ID,
        "config": {**asdict(cfg), "env_kwargs": dict(cfg.env_kwargs), "hyperparams": dict(cfg.hyperparams),
                   "eval_seeds": [int(s) for s in cfg.eval_seeds]},
        "eval_contours": list(eval_contours(cfg.contour)),
        "hyperparams": hp,
        "env_spec_kwargs": env_spec_kwargs,
        "training": {
            "timesteps_requested": int(cfg.timesteps),
            "timesteps_done": int(model.num_timesteps),
            "episodes": int(log["episodes"]),
            "wall_s": round(train_wall, 2),
            "setup_s": round(t_train - t_start, 2),
            "steps_per_s": round(model.num_timesteps / max(train_wall, 1e-9), 1),
            "stopped_by_budget": bool(log["stopped_by_budget"]),
            "curve": log["curve"],
            "eval_curve": log["eval_curve"],
        },
        "eval": None,
    }
    if cfg.final_eval:
        t_eval = time.perf_counter()
        score_doc = score_models([str(cfg.model_path)], contours=eval_contours(cfg.contour), laws=[cfg.law],
                                 seeds=cfg.eval_seeds, trials=cfg.max_trials, env_options=dict(cfg.env_kwargs),
                                 baselines=default_baselines([cfg.law]), progress=False)
        doc["eval"] = compact_summary(score_doc, names={str(cfg.model_path): cfg.run_name})
        doc["eval"]["wall_s"] = round(time.perf_counter() - t_eval, 2)
    atomic_write_text(cfg.json_path, dumps(doc))
    return doc


# ---------------------------------------------------------------------------- command line
def _parser() -> argparse.ArgumentParser:
    from pdilc_gym.laws import LAWS

    p = ArgumentParser(prog="python -m pdilc_gym.agents.train", description=__doc__.split("\n\n")[0])
    p.add_argument("--algo", choices=ALGOS, default="ppo")
    p.add_argument("--contour", choices=CONTOUR_CHOICES, default="sector",
                   help="training contour; 'mixed' draws sector or parabola per episode")
    p.add_argument("--law", choices=LAWS, default="pdilc")
    p.add_argument("--timesteps", type=int, default=30_000, help="environment steps (ILC trials) to train for")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=DEFAULT_OUT, help=f"output directory (default {DEFAULT_OUT})")
    p.add_argument("--name", default=None, help="file stem (default <algo>_<law>_<contour>_s<seed>)")
    p.add_argument("--n-envs", type=int, default=4)
    p.add_argument("--vec-env", choices=VEC_ENVS, default="batched",
                   help="batched (default): all envs in one batched physics call; dummy: SB3 DummyVecEnv; "
                        "subproc: SubprocVecEnv")
    p.add_argument("--max-trials", type=int, default=20, help="learning trials per episode")
    p.add_argument("--env-kwarg", type=parse_key_value, action="append", default=[], metavar="KEY=VALUE",
                   help="other gym.make keyword argument, e.g. plant_perturbation=0.1 (VALUE parsed as JSON)")
    p.add_argument("--hp", type=parse_key_value, action="append", default=[], metavar="KEY=VALUE",
                   help="hyper-parameter override (SB3 constructor argument, VALUE parsed as JSON)")
    p.add_argument("--eval-seeds", type=int, nargs="+", default=[0, 1, 2], metavar="SEED")
    p.add_argument("--eval-freq", type=int, default=2000, help="steps between training-curve evaluations (0: none)")
    p.add_argument("--time-budget-s", type=float, default=900.0, help="wall-clock limit of the training [s]")
    p.add_argument("--no-eval", action="store_true", help="skip the final evaluation against the baselines")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--no-progress", action="store_true")
    return p


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    return TrainConfig(
        algo=args.algo, contour=args.contour, law=args.law, timesteps=args.timesteps, seed=args.seed, out=args.out,
        name=args.name, n_envs=args.n_envs, vec_env=args.vec_env, max_trials=args.max_trials,
        env_kwargs=dict(args.env_kwarg), hyperparams=dict(args.hp), eval_seeds=tuple(args.eval_seeds),
        eval_freq=args.eval_freq, time_budget_s=args.time_budget_s, final_eval=not args.no_eval,
        threads=args.threads, progress=not args.no_progress,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (``pdilc-train``); returns the exit code (2 for bad arguments)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        cfg = config_from_args(args).validate()
    except (ValueError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    command = "python -m pdilc_gym.agents.train" + (" " + shlex.join(argv) if argv else "")
    doc = train(cfg, command=command)
    tr = doc["training"]
    print(f"trained {cfg.run_name}: {tr['timesteps_done']} steps in {tr['wall_s']:.1f} s"
          + (" (stopped by the time budget)" if tr["stopped_by_budget"] else "")
          + f"; wrote {cfg.model_path}, {cfg.json_path}", file=sys.stderr)
    if doc["eval"]:
        print(format_table(doc["eval"]), file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
