"""SB3 PPO training speed on the envs against PPO on zero-cost envs with the same spaces.

The zero-cost envs return a constant observation and no reward: PPO on them measures what SB3
itself (rollout buffer, policy forward passes, the update) costs, so the ratio says how much of
the training time the env takes. Two cases:

* ``ppo``: PPO on ``gym.make("PDILCStage-v0")`` against :func:`null_env` (a single env, as
  ``PPO("MlpPolicy", env)`` wraps it in a ``DummyVecEnv`` of one);
* ``ppo_vec``: PPO on :class:`pdilc_gym.agents.vec_env.BatchedPDILCVecEnv` (n members stepped in one
  batched core call) against :func:`null_vec_env` with n members (the target of issue 13).

Without stable-baselines3 (the ``rl`` extra) both figures return no rows and a ``skipped`` note.

>>> import gymnasium as gym
>>> box = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
>>> env = null_env(box, box, horizon=2)
>>> env.reset(seed=0)[0].tolist(), env.step(box.sample())[3], env.step(box.sample())[3]
([0.0, 0.0, 0.0], False, True)
"""

from __future__ import annotations

import importlib.util
import time

import numpy as np

from pdilc_gym.benchmarks.cases import ENV_ID, contour_of
from pdilc_gym.benchmarks.timing import stats, traced

__all__ = ["null_env", "null_vec_env", "fig_ppo", "fig_ppo_vec", "HAVE_SB3"]

#: Whether stable-baselines3 (and torch) can be imported.
HAVE_SB3 = importlib.util.find_spec("stable_baselines3") is not None and importlib.util.find_spec("torch") is not None

_SKIPPED = "stable-baselines3 is not installed (the 'rl' extra): PPO figures skipped"


def null_env(observation_space, action_space, horizon: int):
    """A Gymnasium env with the given spaces that costs nothing (episodes of ``horizon`` steps)."""
    import gymnasium as gym

    class NullEnv(gym.Env):
        def __init__(self):
            self.observation_space = observation_space
            self.action_space = action_space
            self._obs = np.zeros(observation_space.shape, dtype=observation_space.dtype)
            self._t = 0

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self._t = 0
            return self._obs, {}

        def step(self, action):
            self._t += 1
            return self._obs, 0.0, False, self._t >= horizon, {}

    return NullEnv()


def null_vec_env(num_envs: int, observation_space, action_space, horizon: int):
    """An SB3 ``VecEnv`` of ``num_envs`` members with the given spaces that costs nothing.

    Same-step autoreset as SB3's (done members carry ``terminal_observation``), episodes of
    ``horizon`` steps.
    """
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    class NullVecEnv(VecEnv):
        render_mode = None

        def __init__(self):
            super().__init__(num_envs, observation_space, action_space)
            self._obs = np.zeros((num_envs,) + observation_space.shape, dtype=observation_space.dtype)
            self._rew = np.zeros(num_envs, dtype=np.float32)
            self._t = 0

        def reset(self):
            self._t = 0
            return self._obs.copy()

        def step_async(self, actions):
            self._t += 1

        def step_wait(self):
            done = self._t >= horizon
            if done:
                self._t = 0
            infos = [{"terminal_observation": self._obs[i], "TimeLimit.truncated": True} if done else {}
                     for i in range(num_envs)]
            return self._obs.copy(), self._rew.copy(), np.full(num_envs, done), infos

        def close(self):
            pass

        def get_attr(self, attr_name, indices=None):
            return [getattr(self, attr_name)] * len(self._get_indices(indices))

        def set_attr(self, attr_name, value, indices=None):
            setattr(self, attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [None] * len(self._get_indices(indices))

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(self._get_indices(indices))

    return NullVecEnv()


def _timed_learn(make_env, p: dict, repeats: int, warmup: bool) -> tuple[dict, dict]:
    """PPO ``learn(p["total"])`` steps per second (a fresh model per repeat)."""
    from stable_baselines3 import PPO

    def model():
        return PPO("MlpPolicy", make_env(), n_steps=p["n_steps"], batch_size=p["batch_size"], n_epochs=p["n_epochs"],
                   device="cpu", seed=0, verbose=0)

    mem: dict = {}
    if warmup:
        with traced(mem, "py_peak_build_mb"):
            model().learn(p["n_steps"] * p.get("n_envs", 1))  # warm-up: one rollout and one update
    rates = []
    for _ in range(repeats):
        m = model()
        t = time.perf_counter()
        m.learn(p["total"])
        rates.append(p["total"] / (time.perf_counter() - t))
    return stats(rates), mem


def _size(p: dict) -> str:
    envs = f"n_envs={p['n_envs']}, " if "n_envs" in p else ""
    return (f"{envs}n_steps={p['n_steps']}, batch={p['batch_size']}, epochs={p['n_epochs']}, learn({p['total']}); "
            "torch threads=1")


def fig_ppo(spec: dict) -> dict:
    """PPO on the single env against PPO on a zero-cost env with the same spaces."""
    if not HAVE_SB3:
        return dict(rows=[], skipped=_SKIPPED)
    import gymnasium as gym
    import torch

    import pdilc_gym  # noqa: F401

    torch.set_num_threads(1)
    p = spec["ppo"]
    contour = contour_of(spec)
    probe = gym.make(ENV_ID, contour=contour)
    env_stats, mem = _timed_learn(lambda: gym.make(ENV_ID, contour=contour), p, spec["ppo_repeats"], spec["ppo_warmup"])
    null_stats, _ = _timed_learn(lambda: null_env(probe.observation_space, probe.action_space, 20), p,
                                 spec["ppo_repeats"], False)
    return dict(rows=[dict(key="ppo", figure="SB3 PPO training on the single env", size=_size(p), unit="steps/s",
                           stats=env_stats, reference_value=null_stats["median"],
                           reference_label="SB3 PPO on a zero-cost env", **mem)])


def fig_ppo_vec(spec: dict) -> dict:
    """PPO on the batched SB3 VecEnv against PPO on a zero-cost VecEnv with as many members."""
    if not HAVE_SB3:
        return dict(rows=[], skipped=_SKIPPED)
    import torch

    from pdilc_gym.agents.vec_env import BatchedPDILCVecEnv

    torch.set_num_threads(1)
    p = spec["ppo_vec"]
    n = int(p["n_envs"])
    contour = contour_of(spec)
    probe = BatchedPDILCVecEnv(1, seed=0, contour=contour)
    env_stats, mem = _timed_learn(lambda: BatchedPDILCVecEnv(n, seed=0, contour=contour), p, spec["ppo_repeats"],
                                  spec["ppo_warmup"])
    null_stats, _ = _timed_learn(lambda: null_vec_env(n, probe.observation_space, probe.action_space, 20), p,
                                 spec["ppo_repeats"], False)
    return dict(rows=[dict(key="ppo_vec", figure=f"SB3 PPO training on the batched VecEnv ({n} stages)", size=_size(p),
                           unit="steps/s", stats=env_stats, reference_value=null_stats["median"],
                           reference_label=f"SB3 PPO on a zero-cost VecEnv ({n} members)", **mem)])
