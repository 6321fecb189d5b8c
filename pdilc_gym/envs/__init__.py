"""Gymnasium environments of pdilc-gym.

* ``PDILCStage-v0`` (:class:`PDILCStageEnv`, vector: :class:`PDILCStageVectorEnv`): one step per
  ILC trial; the agent chooses the learning gains.
* ``PDILCGainTuning-v0`` (:class:`PDILCGainTuningEnv`, vector: :class:`PDILCGainTuningVectorEnv`):
  one step per episode; the action fixes the gains of a whole run of ``max_trials`` trials.
* ``PDILCBench-v0``: the first benchmark preset (start from ``PDILCBench-v2`` below): ``PDILCStage-v0`` with the keywords of
  :data:`BENCH_KWARGS` (the extended action set, lead and Q cutoff included, on a perturbed plant
  with a real sensor and a new procedural train contour at every reset), where fixed gains leave
  room for a learned schedule. Score it on contours it never saw with ``contour_split="test"``.
* ``PDILCBench-v1``: ``PDILCBench-v0`` with ``gain_ranges="wide"`` and ``observe_scale=True``
  (:data:`BENCH_V1_KWARGS`): the proportional learning gains reach 6.4 instead of 3.2, because the
  best fixed settings and the trained agents of v0 sit at its bound
  (:data:`pdilc_gym.envs.features.GAIN_RANGE_SETS`), and the observation ends with the run's
  absolute scale (``log_rms0_um``), without which a policy cannot tell a small contour, whose
  first trials' transient trips the relative divergence rule, from a large one. v0 stays
  registered, unchanged, for the models and scores made with it.
* ``PDILCBench-v2``: ``PDILCBench-v1`` with ``observe_axis_scale=True`` (:data:`BENCH_V2_KWARGS`): the
  observation ends with trial 0's axis RMS too (``log_axis_rms0_um_x``, ``_y``). The first learning
  update is driven by the axis errors, 2 to 20 times the contour error at trial 0 on the test split (a train
  draw's up to about 50), so their ratio to trial 0's
  contour RMS tells how far the first trials' transient goes towards the divergence rule's 10x;
  v1 stays registered, unchanged.

``import pdilc_gym`` registers them (idempotently); ``gym.make("pdilc_gym:PDILCStage-v0")`` works
without the import.

The registry's ``max_episode_steps`` is None: the budget is the ``max_trials`` keyword, and
``gym.make`` would otherwise add a ``TimeLimit`` of the registered value to an env made with
another one. Each instance reports its budget as ``env.spec.max_episode_steps``.

>>> import gymnasium as gym
>>> from pdilc_gym.envs import ENV_IDS, register_envs
>>> register_envs()
>>> all(env_id in gym.registry for env_id in ENV_IDS)
True
>>> gym.spec("PDILCStage-v0").max_episode_steps is None
True
>>> gym.make("PDILCStage-v0", max_trials=7).spec.max_episode_steps
7
>>> gym.spec("PDILCBench-v0").kwargs["action_set"], gym.spec("PDILCBench-v0").kwargs["contour"]
('gains+filter', 'random')
>>> gym.make("PDILCBench-v1").unwrapped.action_to_gains([1, 1, 1, 1, 1, 1, 0, 0])["kp_y"]
6.4
"""

from __future__ import annotations

__all__ = [
    "ENV_IDS",
    "BENCH_KWARGS",
    "BENCH_V1_KWARGS",
    "BENCH_V2_KWARGS",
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
    "PDILCBench-v0": (
        "pdilc_gym.envs.stage_env:PDILCStageEnv",
        "pdilc_gym.envs.vector_env:PDILCStageVectorEnv",
    ),
    "PDILCBench-v1": (
        "pdilc_gym.envs.stage_env:PDILCStageEnv",
        "pdilc_gym.envs.vector_env:PDILCStageVectorEnv",
    ),
    "PDILCBench-v2": (
        "pdilc_gym.envs.stage_env:PDILCStageEnv",
        "pdilc_gym.envs.vector_env:PDILCStageVectorEnv",
    ),
}
ENV_IDS = tuple(_SPECS)

#: The keywords of the benchmark preset ``PDILCBench-v0`` (issue 9): phase-lead ILC with the Q
#: cutoff and the lead in the action, a new procedural contour of the train split and a plant
#: drawn within +-20 % at each reset, a 0.5 µm encoder and 0.5 µm measurement noise, PDILC, 20 trials.
BENCH_KWARGS: dict = {
    "contour": "random",
    "contour_split": "train",
    "action_set": "gains+filter",
    "plant_perturbation": 0.2,
    "encoder_resolution_um": 0.5,
    "noise_std_um": 0.5,
    "law": "pdilc",
    "max_trials": 20,
}
#: The keywords of ``PDILCBench-v1``: :data:`BENCH_KWARGS` with the wide gain ranges.
BENCH_V1_KWARGS: dict = {**BENCH_KWARGS, "gain_ranges": "wide", "observe_scale": True}
#: The keywords of ``PDILCBench-v2``: :data:`BENCH_V1_KWARGS` with trial 0's axis RMS observed too.
BENCH_V2_KWARGS: dict = {**BENCH_V1_KWARGS, "observe_axis_scale": True}
_KWARGS = {"PDILCBench-v0": BENCH_KWARGS, "PDILCBench-v1": BENCH_V1_KWARGS, "PDILCBench-v2": BENCH_V2_KWARGS}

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
    environments end their episodes themselves after ``max_trials`` and report the budget in
    their instance's ``spec``, so no ``TimeLimit`` wrapper is added.
    """
    from gymnasium.envs.registration import register, registry

    for env_id, (entry_point, vector_entry_point) in _SPECS.items():
        if env_id in registry:
            continue
        register(id=env_id, entry_point=entry_point, vector_entry_point=vector_entry_point, max_episode_steps=None,
                 kwargs=dict(_KWARGS.get(env_id, {})))


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
