"""``--trained-agent``: a training run that starts from a model (rl-baselines3-zoo's option).

The model is loaded without unpickling (:func:`pdilc_gym.baselines.model_loading.load_sb3_model`) into
the run's VecEnv, keeps its saved hyper-parameters (its schedules, action noise and ``train_freq`` rebuilt
from the file, or the model refused: :mod:`pdilc_gym.baselines.model_entries`) and starts this run's step count at 0; the run's
env may differ in its other options (e.g. a stricter ``divergence_factor`` or a ``divergence_penalty``
as a safety margin). The run's record gets ``trained_agent`` (the model's path, sha256 and steps) and
the model's commands before its own. Used by :mod:`pdilc_gym.agents.train`.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pdilc_gym.agents import runs as R

__all__ = ["check_trained_agent", "load_trained_agent"]


_NO_TRUST = ("the trainer starts only from a model the safe loader rebuilds (it has no --trust-model): an MlpPolicy "
             "model with constant or linear schedules, as this package's trainer saves")


def check_trained_agent(path: Path, algo: str, env_kwargs: Mapping[str, Any], overrides: bool) -> None:
    """Refuse (``ValueError``) a model that cannot start this run: missing, with ``vecnormalize.pkl``, of
    another algorithm, with other spaces or gain ranges / observation than ``PDILCStage-v0`` with
    ``env_kwargs``; ``overrides``: ``--hp`` or ``--normalize`` were given (the model keeps its own)."""
    from pdilc_gym.baselines import model_loading as ML

    if overrides:
        raise ValueError("--trained-agent trains the model with its own saved hyper-parameters and without "
                         "VecNormalize: drop --hp / --normalize")
    if not path.is_file():
        raise ValueError(f"--trained-agent: no model file {str(path)!r}")
    ML.check_model_zip(path.read_bytes(), path)  # damaged: a traceback after the set-up
    if (path.parent / R.VECNORM_FILE).is_file():
        raise ValueError(f"--trained-agent: {str(path)!r} comes with {R.VECNORM_FILE} (observation statistics, a "
                         "pickle, which is never loaded): start from a model trained without --normalize")
    found = ML.detect_sb3_algo(path)
    if found != algo:
        raise ValueError(f"--trained-agent: {str(path)!r} is a {found} model; give --algo {found}")
    kw = dict(env_kwargs)
    ML.check_model_env(str(path), [kw.pop("law")], kw, advice="train")  # its gain ranges / observation options, then spaces
    import gymnasium as gym

    env = gym.make("PDILCStage-v0", **dict(env_kwargs))
    try:  # its policy class and schedules: refused here, before --overwrite removes anything
        ML.check_safe_load(path, algo, env, training=True, hint=_NO_TRUST)
    except ML.UnsafeFileError as exc:
        raise ValueError(f"--trained-agent: {exc}") from None
    finally:
        env.close()


def load_trained_agent(path: Path, algo: str, seed: int, venv, tensorboard_log: str | None, log: dict[str, Any]):
    """The model loaded safely into ``venv`` (weights and saved hyper-parameters; the step count at 0,
    the random seed ``seed``); puts its commands and ``trained_agent`` into the run ``log``. Returns
    ``(model, None, its recorded hyper-parameters or None)``, the shape of the trainer's model builder."""
    from pdilc_gym.baselines import model_loading as ML

    model = ML.load_sb3_model(path, venv, algo=algo, attach_env=True)
    source_steps = int(model.num_timesteps)
    model.num_timesteps = 0
    model.tensorboard_log = tensorboard_log
    model.verbose = 0
    model.set_random_seed(int(seed))
    record = ML.find_model_config(path)[0] or {}
    log["commands_before"] = list(record.get("commands") or ([record["command"]] if record.get("command") else []))
    snapshot = record.get("snapshot") or {}
    log["trained_agent"] = {"path": R.repo_relative(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
                            "timesteps": int(snapshot.get("timesteps", source_steps)),
                            "env_id": record.get("env_id"), "env_kwargs": (record.get("config") or {}).get("env_kwargs"),
                            "params_sha256": R.params_sha256(model)}
    hp = record.get("hyperparams")
    return model, None, dict(hp) if isinstance(hp, Mapping) else None
