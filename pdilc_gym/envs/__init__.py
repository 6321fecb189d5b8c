"""Gymnasium environments of pdilc-gym.

* ``PDILCStage-v0`` (:class:`PDILCStageEnv`, vector: :class:`PDILCStageVectorEnv`): one step per
  ILC trial; the agent chooses the learning gains.
* ``PDILCGainTuning-v0`` (:class:`PDILCGainTuningEnv`, vector: :class:`PDILCGainTuningVectorEnv`):
  one step per episode; the action fixes the gains of a whole run of ``max_trials`` trials.

``import pdilc_gym`` registers them (idempotently); ``gym.make("pdilc_gym:PDILCStage-v0")`` works
without the import.

>>> import gymnasium as gym
>>> from pdilc_gym.envs import ENV_IDS, register_envs
>>> register_envs()
>>> all(env_id in gym.registry for env_id in ENV_IDS)
True
>>> gym.spec("PDILCStage-v0").max_episode_steps is None
True
"""

from __future__ import annotations

__all__ = [
    "ENV_IDS",
    "register_envs",
    "EnvConfig",
    "PDILCStageEnv",
    "PDILCStageVectorEnv",
    "PDILCGainTuningEnv",
    "PDILCGainTuningVectorEnv",
]

#: Registered ids, with (entry point, vector entry point).
_SPECS = {
    "PDILCStage-v0": (
        "pdilc_gym.envs.stage_env:PDILCStageEnv",
        "pdilc_gym.envs.vector_env:PDILCStageVectorEnv",
    ),
    "PDILCGainTuning-v0": (
        "pdilc_gym.envs.tuning_env:PDILCGainTuningEnv",
        "pdilc_gym.envs.vector_env:PDILCGainTuningVectorEnv",
    ),
}
ENV_IDS = tuple(_SPECS)

_LAZY = {
    "EnvConfig": "pdilc_gym.envs.config",
    "PDILCStageEnv": "pdilc_gym.envs.stage_env",
    "PDILCStageVectorEnv": "pdilc_gym.envs.vector_env",
    "PDILCGainTuningEnv": "pdilc_gym.envs.tuning_env",
    "PDILCGainTuningVectorEnv": "pdilc_gym.envs.vector_env",
}


def register_envs() -> None:
    """Register :data:`ENV_IDS` with Gymnasium; already registered ids are left alone.

    String entry points (nothing heavy is imported here) and ``max_episode_steps=None``: the
    environments truncate themselves after ``max_trials``, so no ``TimeLimit`` wrapper is added.
    """
    from gymnasium.envs.registration import register, registry

    for env_id, (entry_point, vector_entry_point) in _SPECS.items():
        if env_id in registry:
            continue
        register(id=env_id, entry_point=entry_point, vector_entry_point=vector_entry_point, max_episode_steps=None)


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
