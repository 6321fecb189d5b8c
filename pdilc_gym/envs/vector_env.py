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
>>> terminated.tolist(), infos["trial"].tolist()  # the end of the trial budget (end_of_run="terminate")
([True, True, True, True], [3, 3, 3, 3])
>>> obs, rewards, terminated, truncated, infos = envs.step(np.zeros((4, 6), dtype=np.float32))
>>> infos["trial"].tolist(), rewards.tolist()  # next-step autoreset: this step only resets
([0, 0, 0, 0], [0.0, 0.0, 0.0, 0.0])
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from pdilc_gym._checks import is_int
from pdilc_gym.envs.config import EnvConfig, check_one_shot
from pdilc_gym.envs.episodes import ActionNamesMixin, EpisodeBatch, add_vector_info, reset_options
from pdilc_gym.envs.members import MemberView

__all__ = ["PDILCStageVectorEnv", "PDILCGainTuningVectorEnv", "BatchedEpisodesMixin"]


_METADATA = {"render_modes": ["rgb_array"], "render_fps": 4, "autoreset_mode": AutoresetMode.NEXT_STEP}


class BatchedEpisodesMixin(ActionNamesMixin):
    """The implementation both vector environments share (multi-step or one-shot episodes).

    A mixin, not a base class: each public class derives from :class:`gymnasium.vector.VectorEnv`
    directly (clients such as skrl recognise a vector environment by its direct base).
    """

    _one_shot = False
    num_envs: int

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, max_episode_steps: int | None = None,
                 **kwargs: Any) -> None:
        self._spec = None
        self.config = EnvConfig.from_kwargs(f"{type(self).__name__}.__init__", **kwargs)
        if self._one_shot:
            check_one_shot(self.config)
        # gym.make_vec passes a spec's max_episode_steps to a vector entry point (env.spec's is the budget, so
        # gym.make_vec(env.spec) round-trips); the episodes end at the budget: another value is refused
        if max_episode_steps is not None and max_episode_steps != self.max_episode_steps:
            budget = "1 step (the one-shot run)" if self._one_shot else f"max_trials = {self.config.max_trials}"
            raise ValueError(f"max_episode_steps={max_episode_steps!r}: the episodes end at {budget}; set the budget with "
                             "max_trials= instead")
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
        self._members = [MemberView(self, i) for i in range(self.num_envs)]

    # ------------------------------------------------------------------ Gymnasium API
    def reset(self, *, seed: int | list[int | None] | None = None, options: Mapping[str, Any] | None = None):
        """Reset all members (or those of ``options["reset_mask"]``); member i gets ``seed + i``."""
        n = self.num_envs
        seeds = _member_seeds(seed, n)
        opts = reset_options(options, extra=("reset_mask",))  # every check before the seeds change anything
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
        saved = list(self._generators), self._np_random, self._np_random_seed
        if is_int(seed):  # the vector env's own np_random and np_random_seed, as VectorEnv.reset
            VectorEnv.reset(self, seed=int(seed))
        for i in idx:
            if seeds[i] is not None or self._generators[i] is None:
                self._generators[i] = seeding.np_random(seeds[i])[0]
        try:
            obs, info = self._reset_members(idx, opts)
        except Exception:  # (e.g. an option's contour that the env cannot run): the generators as they were
            self._generators, self._np_random, self._np_random_seed = saved
            raise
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
        if not np.all(np.isfinite(actions.astype(np.float64))):  # every row, also of members being reset
            raise ValueError("actions must be finite")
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

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """Each member's attribute ``name``, or its method ``name`` called with the arguments, as
        ``SyncVectorEnv.call`` (the names of :mod:`pdilc_gym.envs.members`, e.g. ``call("render")``)."""
        values = (getattr(m, name) for m in self._members)
        return tuple(v(*args, **kwargs) if callable(v) else v for v in values)

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """Each member's attribute ``name`` (``SyncVectorEnv.get_attr``)."""
        return self.call(name)

    def set_attr(self, name: str, values: Any) -> None:
        """Set ``name`` on each member (``SyncVectorEnv.set_attr``): a list or tuple gives one value per member,
        anything else the same value to all; ``np_random`` is the member's generator, the shared names raise."""
        if not isinstance(values, (list, tuple)):
            values = [values] * self.num_envs
        if len(values) != self.num_envs:
            raise ValueError(f"values must be a list or tuple with length equal to the number of environments. "
                             f"Got `{len(values)}` values for {self.num_envs} environments.")
        for member, value in zip(self._members, values, strict=True):
            setattr(member, name, value)

    @property
    def autoreset_mode(self) -> AutoresetMode:
        """``AutoresetMode.NEXT_STEP``, as Gymnasium's own vector envs expose it (torchrl reads this attribute)."""
        return self.metadata["autoreset_mode"]

    @property
    def max_episode_steps(self) -> int:
        """Steps of a member's full episode: ``max_trials`` (1 for the one-shot env)."""
        return 1 if self._one_shot else self.config.max_trials

    @property
    def spec(self):
        """The spec set by ``gym.make_vec``, with ``max_episode_steps`` = :attr:`max_episode_steps`."""
        return getattr(self, "_spec", None)

    @spec.setter
    def spec(self, value) -> None:
        if value is not None and value.max_episode_steps != self.max_episode_steps:
            value = dataclasses.replace(value, max_episode_steps=self.max_episode_steps)
        self._spec = value

    # ------------------------------------------------------------------ helpers
    def _reset_members(self, idx: np.ndarray, options):
        obs, info = self._episodes.reset(idx, [self._generators[i] for i in idx], options)
        if self._one_shot:
            info.update(self._episodes.curve_info(idx))
        return obs, info


def _member_seeds(seed: Any, n: int) -> list[int | None]:
    """The members' seeds of ``reset(seed=...)``: None (each keeps its generator, or draws an unseeded one), an
    int ``s`` (member i gets ``s + i``, as ``SyncVectorEnv``) or a list of ``n`` ints or None."""
    if seed is None:
        return [None] * n
    if is_int(seed):
        return [int(seed) + i for i in range(n)]
    if not isinstance(seed, (list, tuple)) or not all(s is None or is_int(s) for s in seed):
        raise TypeError(f"seed must be None, an int or a list of num_envs={n} ints or None, got {seed!r}")
    if len(seed) != n:
        raise ValueError(f"If seeds are passed as a list the length must match num_envs={n} but got length={len(seed)}.")
    return [None if s is None else int(s) for s in seed]


_MODES_DOC = """
    Vectorization modes of ``gym.make_vec``: the default (``"vector_entry_point"``) builds this
    class, one batched core call for all members; it refuses ``wrappers=`` and
    ``vector_kwargs=`` (a Gymnasium rule for vector entry points). For per-member wrappers or
    ``SyncVectorEnv`` options use ``vectorization_mode="sync"`` (or ``"async"``), which step
    ``num_envs`` single environments, with the same numbers.
"""


class PDILCStageVectorEnv(BatchedEpisodesMixin, VectorEnv):
    __doc__ = """``PDILCStage-v0`` for ``num_envs`` stages in one batched core call.

    Keyword arguments: ``num_envs``, ``render_mode`` and those of
    :class:`~pdilc_gym.envs.stage_env.PDILCStageEnv`. Next-step autoreset, advertised as
    ``metadata["autoreset_mode"] = gymnasium.vector.AutoresetMode.NEXT_STEP``: the step after a
    member's episode ended resets it (reward 0, not done, the reset info). Every member counts
    its own trials; ``reset(seed=s)`` seeds member i with ``s + i``, so member i equals a single
    environment reset with ``seed=s + i``. ``options["reset_mask"]`` resets some members only;
    ``"contour"`` and ``"plant"`` apply to the members reset.
    """ + _MODES_DOC

    metadata = dict(_METADATA)


class PDILCGainTuningVectorEnv(BatchedEpisodesMixin, VectorEnv):
    __doc__ = """``PDILCGainTuning-v0`` for ``num_envs`` runs in one batched core call.

    Each step runs every member's whole run (``max_trials`` trials, gains fixed by its action)
    and ends all episodes; with next-step autoreset (``metadata["autoreset_mode"]``) the
    following step resets them.
    """ + _MODES_DOC

    metadata = dict(_METADATA)
    _one_shot = True
