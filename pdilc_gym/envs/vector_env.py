"""Vector environments: n stages in one batched core call.

:class:`PDILCStageVectorEnv` (``gym.make_vec("PDILCStage-v0", num_envs=n)``) and
:class:`PDILCGainTuningVectorEnv` (``gym.make_vec("PDILCGainTuning-v0", num_envs=n)``) drive one
:class:`~pdilc_gym.envs.episodes.EpisodeBatch` of n members, i.e. one
:class:`~pdilc_gym.ilc.ILCBatch` of batch n. They behave exactly like
``gymnasium.vector.SyncVectorEnv`` over n single environments (next-step autoreset, member i
seeded ``seed + i``, infos as dicts of arrays with ``_key`` masks), and give the same numbers.

>>> import gymnasium as gym
>>> import numpy as np
>>> import pdilc_gym
>>> envs = gym.make_vec("PDILCStage-v0", num_envs=4, max_trials=3)
>>> obs, infos = envs.reset(seed=0)
>>> obs.shape, infos["gains"]["kp_x"].shape, bool(infos["_trial"].all())
((4, 25), (4,), True)
>>> for _ in range(3):
...     obs, rewards, terminated, truncated, infos = envs.step(np.full((4, 6), -0.875, dtype=np.float32))
>>> truncated.tolist(), infos["trial"].tolist()
([True, True, True, True], [3, 3, 3, 3])
>>> obs, rewards, terminated, truncated, infos = envs.step(np.zeros((4, 6), dtype=np.float32))
>>> infos["trial"].tolist(), rewards.tolist()  # next-step autoreset: this step only resets
([0, 0, 0, 0], [0.0, 0.0, 0.0, 0.0])
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from pdilc_gym.envs.config import EnvConfig
from pdilc_gym.envs.episodes import ActionNamesMixin, EpisodeBatch, add_vector_info

__all__ = ["PDILCStageVectorEnv", "PDILCGainTuningVectorEnv"]


class _BatchedVectorEnv(ActionNamesMixin, VectorEnv):
    """The shared vector environment (multi-step or one-shot episodes)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4, "autoreset_mode": AutoresetMode.NEXT_STEP}
    _one_shot = False

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, **kwargs: Any) -> None:
        self.config = EnvConfig.from_kwargs(**kwargs)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {tuple(self.metadata['render_modes'])}, got {render_mode!r}")
        self.render_mode = render_mode
        self._episodes = EpisodeBatch(self.config, num_envs)
        self.num_envs = self._episodes.batch_size
        self.single_action_space = self._episodes.action_space
        self.single_observation_space = self._episodes.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._generators: list[np.random.Generator | None] = [None] * self.num_envs
        self._autoreset = np.zeros(self.num_envs, dtype=np.bool_)
        self._obs = np.zeros((self.num_envs,) + self.single_observation_space.shape, dtype=np.float32)
        self._started = False

    # ------------------------------------------------------------------ Gymnasium API
    def reset(self, *, seed: int | list[int | None] | None = None, options: Mapping[str, Any] | None = None):
        """Reset all members (or those of ``options["reset_mask"]``); member i gets ``seed + i``."""
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"If seeds are passed as a list the length must match num_envs={n} but got length={len(seeds)}.")
        opts = dict(options or {})
        mask = opts.pop("reset_mask", None)
        if mask is None:
            idx = np.arange(n)
        else:
            if not isinstance(mask, np.ndarray) or mask.shape != (n,) or mask.dtype != np.bool_:
                raise TypeError(f"options['reset_mask'] must be a bool numpy array of shape ({n},)")
            if not mask.any():
                raise ValueError("options['reset_mask'] must contain at least one True value")
            if not self._started and not mask.all():
                raise RuntimeError("the first reset() must reset every member")
            idx = np.flatnonzero(mask)
        for i in idx:
            if seeds[i] is not None or self._generators[i] is None:
                self._generators[i] = seeding.np_random(seeds[i])[0]
        obs, info = self._reset_members(idx, opts)
        self._started = True
        self._autoreset[idx] = False
        self._obs[idx] = obs
        return self._obs.copy(), add_vector_info({}, info, idx, n)

    def step(self, actions):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        n = self.num_envs
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise ValueError(f"actions must have shape {self.action_space.shape}, got {actions.shape}")
        reset_idx = np.flatnonzero(self._autoreset)
        step_idx = np.flatnonzero(~self._autoreset)
        rewards = np.zeros(n, dtype=np.float64)
        terminated = np.zeros(n, dtype=np.bool_)
        truncated = np.zeros(n, dtype=np.bool_)
        infos: dict[str, Any] = {}
        if step_idx.size:  # step first: a reset after it overwrites the reset members' trial
            if self._one_shot:
                obs, rew, info = self._episodes.one_shot(actions, step_idx)
                term, trunc = np.ones(step_idx.size, dtype=np.bool_), np.zeros(step_idx.size, dtype=np.bool_)
            else:
                obs, rew, term, trunc, info = self._episodes.step(actions, step_idx)
            self._obs[step_idx] = obs
            rewards[step_idx] = rew
            terminated[step_idx] = term
            truncated[step_idx] = trunc
            add_vector_info(infos, info, step_idx, n)
        if reset_idx.size:
            obs, info = self._reset_members(reset_idx, None)
            self._obs[reset_idx] = obs
            add_vector_info(infos, info, reset_idx, n)
        self._autoreset = terminated | truncated
        return self._obs.copy(), rewards, terminated, truncated, infos

    def render(self):
        if self.render_mode is None:
            return None
        from pdilc_gym.envs.render import render_frame

        return tuple(render_frame(*self._episodes.render_data(i)) for i in range(self.num_envs))

    # ------------------------------------------------------------------ helpers
    def _reset_members(self, idx: np.ndarray, options):
        obs, info = self._episodes.reset(idx, [self._generators[i] for i in idx], options)
        if self._one_shot:
            info.update(self._episodes.curve_info(idx))
        return obs, info


class PDILCStageVectorEnv(_BatchedVectorEnv):
    """``PDILCStage-v0`` for ``num_envs`` stages in one batched core call.

    Keyword arguments: ``num_envs``, ``render_mode`` and those of
    :class:`~pdilc_gym.envs.stage_env.PDILCStageEnv`. Next-step autoreset
    (``metadata["autoreset_mode"] = AutoresetMode.NEXT_STEP``): the step after a member's episode
    ended resets it (reward 0, not done, the reset info). Every member counts its own trials;
    ``reset(seed=s)`` seeds member i with ``s + i``, so member i equals a single environment reset
    with ``seed=s + i``. ``options["reset_mask"]`` resets some members only; ``"contour"`` and
    ``"plant"`` apply to the members reset.
    """


class PDILCGainTuningVectorEnv(_BatchedVectorEnv):
    """``PDILCGainTuning-v0`` for ``num_envs`` runs in one batched core call.

    Each step runs every member's whole run (``max_trials`` trials, gains fixed by its action)
    and ends all episodes; with next-step autoreset the following step resets them.
    """

    _one_shot = True
