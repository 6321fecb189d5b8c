"""An SB3 ``VecEnv`` over one batched ``PDILCStage-v0`` episode batch: n stages in one physics call.

:class:`BatchedPDILCVecEnv` is what ``DummyVecEnv([lambda: gym.make("PDILCStage-v0", ...)] * n)``
(with SB3's ``Monitor`` and, optionally, :class:`pdilc_gym.agents.wrappers.MixedContour` and
:class:`pdilc_gym.agents.wrappers.EndOfRunTermination`) is, but the n members share one
:class:`~pdilc_gym.envs.episodes.EpisodeBatch`, i.e. one :class:`~pdilc_gym.ilc.ILCBatch` of
batch n, so a ``step`` is one batched simulation instead of n. The episode logic (trial
counting, actions, observations, rewards, divergence, infos) is ``EpisodeBatch``'s, the one the
single and the Gymnasium vector environments use; this module only adds SB3's conventions:

* same-step autoreset: a member whose episode ends is reset within the same ``step_wait``; its
  observation is the new episode's first, ``dones[i]`` is True, ``infos[i]["terminal_observation"]``
  is the last observation and ``infos[i]["TimeLimit.truncated"] = truncated and not terminated``;
  the reset info goes to ``reset_infos[i]``;
* ``reset()`` takes no arguments and uses the seeds of :meth:`seed` (member i gets ``seed + i``,
  as ``DummyVecEnv``) and the options of :meth:`set_options` once; autoresets are unseeded (each
  member's generator goes on);
* rewards are float32 (as ``DummyVecEnv``'s buffer), infos one plain dict per member (the single
  env's info);
* ``monitor=True`` (default) adds the ``Monitor`` episode statistics on done,
  ``infos[i]["episode"] = {"r": return, "l": length, "t": seconds since construction}``, which SB3
  logs as ``ep_rew_mean`` / ``ep_len_mean`` (do not wrap it in ``VecMonitor`` as well).

Every member has its own ``np_random`` (``numpy.random.Generator``), seeded like a single
environment's, so member i reproduces a single environment reset with seed ``seed + i`` exactly
(the tests compare obs, rewards, dones and infos with ``DummyVecEnv`` bit for bit).

Options of the training (:mod:`pdilc_gym.agents.train`):

* ``mixed_contours=("sector", "parabola")``: every reset of a member draws its contour from its
  own generator, exactly as :class:`pdilc_gym.agents.wrappers.MixedContour` (a seeded reset reseeds first; a
  ``"contour"`` in the options of :meth:`set_options` wins). Members reset with different
  contours are reset in one batched call per contour.
* ``end_of_run_termination=True``: the end of the run (truncation after ``max_trials``) is
  reported as a termination, as :class:`pdilc_gym.agents.wrappers.EndOfRunTermination`. The env option
  ``end_of_run="terminate"`` (the default of ``PDILCStage-v0``) already does so; the flag only
  matters with ``end_of_run="truncate"``.

``get_attr`` / ``set_attr`` / ``env_method`` reach each member's view of the single env's public
API (:data:`MEMBER_ATTRIBUTES`, :data:`MEMBER_METHODS`):

* attributes: ``config``, ``render_mode``, ``metadata``, ``spec`` (the single env's, which ``gym.make`` builds
  the member's environment from), ``observation_space``, ``action_space``,
  ``gain_names``, ``action_names``, ``observation_names`` (shared by all members, read-only),
  ``np_random`` (the member's generator; settable), ``learning_curve_um`` (the member's contour
  RMS per trial so far), ``contour`` (the member's current contour name);
* methods: ``gains_to_action(gains)``, ``action_to_gains(action)``, ``trajectory()`` (the
  member's latest trial), ``render()`` (the member's frame);
* ``set_attr`` of any other name stores a per-member value that ``get_attr`` returns (as
  ``DummyVecEnv`` sets it on the outer wrapper: it does not change the environment).

Not supported: ``env_method("reset")`` / ``("step")`` of single members (the batch steps as
one), ``render_mode="human"`` (``render()`` tiles the ``"rgb_array"`` frames, as SB3 does).

>>> import numpy as np
>>> from pdilc_gym.agents.vec_env import BatchedPDILCVecEnv
>>> venv = BatchedPDILCVecEnv(3, seed=0, max_trials=2)
>>> obs = venv.reset()
>>> obs.shape, venv.reset_infos[2]["trial"]
((3, 25), 0)
>>> a = np.stack(venv.env_method("gains_to_action", {"kp_x": 0.2, "ki_x": 0.1, "kd_x": 0.0,
...                                                  "kp_y": 0.2, "ki_y": 0.1, "kd_y": 0.0}))
>>> for _ in range(2):
...     obs, rewards, dones, infos = venv.step(a)
>>> dones.tolist(), infos[0]["trial"], infos[0]["TimeLimit.truncated"], venv.reset_infos[0]["trial"]  # end_of_run="terminate"
([True, True, True], 2, False, 0)
>>> sorted(infos[0]["episode"]), infos[0]["episode"]["l"], infos[0]["terminal_observation"].shape
(['l', 'r', 't'], 2, (25,))
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from pdilc_gym.agents.wrappers import EndOfRunTermination, MixedContour
from pdilc_gym.envs.config import EnvConfig
from pdilc_gym.envs.episodes import EpisodeBatch, infos_for_members, reset_options
from pdilc_gym.envs.members import MEMBER_ATTRIBUTES, MEMBER_METHODS, SINGLE_METADATA, MemberView, member_generator

__all__ = ["BatchedPDILCVecEnv", "MEMBER_ATTRIBUTES", "MEMBER_METHODS"]

class BatchedPDILCVecEnv(VecEnv):
    """``n_envs`` ``PDILCStage-v0`` stages as an SB3 ``VecEnv``, stepped in one batched physics call.

    Parameters
    ----------
    n_envs : int
        Number of members.
    seed : int or None
        Seeds of the first :meth:`reset` (member i: ``seed + i``), as ``make_vec_env(seed=...)``;
        ``None``: unseeded. SB3 models with a ``seed`` reseed it anyway (``VecEnv.seed``).
    mixed_contours : sequence of str or Contour, optional
        Draw each episode's contour from these with the member's own generator (see
        :class:`pdilc_gym.agents.wrappers.MixedContour`); the configured ``contour`` defaults to the first.
    end_of_run_termination : bool
        Report the end of the run as a termination (:class:`pdilc_gym.agents.wrappers.EndOfRunTermination`).
    monitor : bool
        Add the ``Monitor`` episode statistics ``infos[i]["episode"]`` on done (default True).
    render_mode : str or None
        ``"rgb_array"`` or None.
    **env_kwargs
        The keyword arguments of ``gym.make("PDILCStage-v0", ...)`` (``contour``, ``law``,
        ``max_trials``, ``plant_perturbation``, ...).
    """

    def __init__(self, n_envs: int, seed: int | None = None, *, mixed_contours: Sequence[Any] | None = None,
                 end_of_run_termination: bool = False, monitor: bool = True, render_mode: str | None = None,
                 **env_kwargs: Any) -> None:
        if mixed_contours is not None:
            mixed_contours = tuple(mixed_contours)
            if len(mixed_contours) < 1:
                raise ValueError("mixed_contours needs at least one contour")
            env_kwargs.setdefault("contour", mixed_contours[0])
        if render_mode is not None and render_mode not in SINGLE_METADATA["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {tuple(SINGLE_METADATA['render_modes'])}, "
                             f"got {render_mode!r}")
        self.config = EnvConfig.from_kwargs("BatchedPDILCVecEnv.__init__", **env_kwargs)
        self._episodes = EpisodeBatch(self.config, n_envs)
        n = self._episodes.batch_size
        if mixed_contours is not None:
            for c in mixed_contours:
                self._episodes._contour(c)  # unknown contours or other sample counts raise here
        self.mixed_contours = mixed_contours
        self.end_of_run_termination = bool(end_of_run_termination)
        self.monitor = bool(monitor)
        self._render_mode = render_mode
        self._members = [MemberView(self, i) for i in range(n)]
        self._generators: list[np.random.Generator | None] = [None] * n
        self._all = np.arange(n)
        self._obs = np.zeros((n,) + self._episodes.observation_space.shape, dtype=np.float32)
        self._actions: np.ndarray | None = None
        self._started = False
        self._ep_return = np.zeros(n)
        self._ep_length = np.zeros(n, dtype=np.int64)
        self._t_start = time.time()
        super().__init__(n, self._episodes.observation_space, self._episodes.action_space)
        self.metadata = dict(SINGLE_METADATA)  # as DummyVecEnv: the single env's metadata
        if seed is not None:  # as make_vec_env: the first reset's seeds, and the action space's
            self.seed(int(seed))
            self.action_space.seed(int(seed))

    def __repr__(self) -> str:
        cfg = self.config
        return f"BatchedPDILCVecEnv(n_envs={self.num_envs}, law={cfg.law!r}, max_trials={cfg.max_trials})"

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> VecEnvObs:
        """Reset every member with the pending seeds and options (then cleared); returns the observations."""
        # every member's options checked before a seed changes anything (as the Gymnasium vector env's reset)
        options = [reset_options(self._options[i]) for i in range(self.num_envs)]
        groups: dict[tuple, tuple[list[int], dict[str, Any]]] = {}
        for i in range(self.num_envs):
            if self._seeds[i] is not None:
                self._generators[i] = seeding.np_random(int(self._seeds[i]))[0]
            opts = self._member_options(i, options[i])
            groups.setdefault(_options_key(opts), ([], opts))[0].append(i)
        for idx, opts in groups.values():
            self._reset_members(np.asarray(idx), opts)
        self._started = True
        self._reset_seeds()
        self._reset_options()
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        if self._actions is None:
            raise RuntimeError("call step_async() before step_wait()")
        actions, self._actions = self._actions, None
        obs, reward, terminated, truncated, info = self._episodes.step(actions, self._all)
        if self.end_of_run_termination:
            terminated, truncated = terminated | truncated, np.zeros_like(truncated)
        dones = terminated | truncated
        infos = infos_for_members(info)
        self._obs[:] = obs
        self._ep_return += reward  # float64, in step order: Monitor's sum(rewards)
        self._ep_length += 1
        done_idx = np.flatnonzero(dones)
        now = time.time()
        for i in done_idx:
            if self.monitor:
                infos[i]["episode"] = {"r": round(float(self._ep_return[i]), 6), "l": int(self._ep_length[i]),
                                       "t": round(now - self._t_start, 6)}
        for i in range(self.num_envs):
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        for i in done_idx:
            infos[i]["terminal_observation"] = obs[i].copy()
        if done_idx.size:
            groups: dict[tuple, tuple[list[int], dict[str, Any]]] = {}
            for i in done_idx:
                opts = self._member_options(int(i), None)
                groups.setdefault(_options_key(opts), ([], opts))[0].append(int(i))
            for idx, opts in groups.values():
                self._reset_members(np.asarray(idx), opts)
        return self._obs.copy(), reward.astype(np.float32), dones, infos

    def close(self) -> None:
        pass

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            warnings.warn(f"The render mode is {self.render_mode}, but this method assumes it is `rgb_array` "
                          "to obtain images.", stacklevel=2)
            return [None] * self.num_envs
        return [m.render() for m in self._members]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Member attributes (:data:`MEMBER_ATTRIBUTES`, methods as bound callables, values of :meth:`set_attr`)."""
        return [getattr(self._members[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set ``np_random`` of members, or store any other (unknown) name per member; shared names raise."""
        for i in self._get_indices(indices):
            setattr(self._members[i], attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        """Call a member method (:data:`MEMBER_METHODS`) for each of ``indices``."""
        if method_name not in MEMBER_METHODS and not callable(getattr(self._members[0], method_name, None)):
            raise AttributeError(f"BatchedPDILCVecEnv supports env_method of {', '.join(MEMBER_METHODS)}, "
                                 f"not {method_name!r} (see pdilc_gym.agents.vec_env)")
        return [getattr(self._members[i], method_name)(*method_args, **method_kwargs)
                for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """True for the wrappers this class stands in for: SB3's ``Monitor`` (with ``monitor=True``),
        :class:`pdilc_gym.agents.wrappers.MixedContour` and :class:`pdilc_gym.agents.wrappers.EndOfRunTermination` (when on)."""
        emulated = ([Monitor] if self.monitor else []) + ([MixedContour] if self.mixed_contours else []) \
            + ([EndOfRunTermination] if self.end_of_run_termination else [])
        wrapped = any(issubclass(w, wrapper_class) for w in emulated)
        return [wrapped for _ in self._get_indices(indices)]

    # ------------------------------------------------------------------ helpers
    @property
    def render_mode(self) -> str | None:
        return self._render_mode

    @render_mode.setter
    def render_mode(self, value: str | None) -> None:  # VecEnv.__init__ assigns it (from get_attr)
        if value != self._render_mode:
            raise AttributeError("render_mode is fixed at construction")

    def _get_indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return [int(i) for i in indices]

    def _member_options(self, i: int, options: Mapping[str, Any] | None) -> dict[str, Any]:
        """Member ``i``'s reset options; draws the mixed contour from its generator (as MixedContour)."""
        gen = member_generator(self._generators, i)
        opts = dict(options or {})
        if self.mixed_contours is not None and "contour" not in opts:
            opts["contour"] = self.mixed_contours[int(gen.integers(len(self.mixed_contours)))]
        return opts

    def _reset_members(self, idx: np.ndarray, options: Mapping[str, Any]) -> None:
        obs, info = self._episodes.reset(idx, [self._generators[i] for i in idx], options)
        self._obs[idx] = obs
        self._ep_return[idx] = 0.0
        self._ep_length[idx] = 0
        for i, member_info in zip(idx, infos_for_members(info), strict=True):
            self.reset_infos[i] = member_info


def _options_key(options: Mapping[str, Any]) -> tuple:
    """A hashable key of reset options (members with equal keys are reset in one call)."""
    return tuple(sorted((k, v if isinstance(v, (str, int, float, type(None))) else id(v)) for k, v in options.items()))
