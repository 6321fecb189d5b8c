"""Per-member views of a batched vector env: the single environment's public API for member ``i``.

Both batched vector envs (Gymnasium's :class:`~pdilc_gym.envs.vector_env.PDILCStageVectorEnv`, whose
``call``, ``get_attr`` and ``set_attr`` follow ``SyncVectorEnv``'s, and SB3's
:class:`pdilc_gym.agents.vec_env.BatchedPDILCVecEnv`, whose ``get_attr``, ``set_attr`` and ``env_method``
follow ``DummyVecEnv``'s) answer per-member questions through :class:`MemberView`:

* attributes (:data:`MEMBER_ATTRIBUTES`): ``config``, ``render_mode``, ``metadata``, ``spec`` (the single env's:
  what ``gym.make(spec)`` builds is the member's environment), ``max_episode_steps`` (the single env's budget),
  ``unwrapped`` (the member view itself, as a member env's ``unwrapped`` is that env), ``observation_space``,
  ``action_space`` (the single env's), ``gain_names``, ``action_names``, ``observation_names`` (shared by all
  members, read-only), ``np_random`` (the member's generator; settable), ``np_random_seed`` (its seed, as
  ``gym.Env``'s), ``learning_curve_um`` (the member's
  contour RMS per trial so far), ``contour`` (the member's current contour name);
* methods (:data:`MEMBER_METHODS`): ``gains_to_action(gains)``, ``action_to_gains(action)``, ``trajectory()``
  (the member's latest trial), ``render()`` (the member's frame);
* setting any other name stores a per-member value that reading it returns (as ``DummyVecEnv`` and
  ``SyncVectorEnv`` set it on the member env: it does not change the environment).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec
from gymnasium.utils import seeding

from pdilc_gym.envs.config import EnvConfig
from pdilc_gym.envs.stage_env import PDILCStageEnv

__all__ = ["MemberView", "MEMBER_ATTRIBUTES", "MEMBER_METHODS", "SINGLE_METADATA", "member_generator"]

#: Attributes a member view gives per member (``np_random`` is also settable with ``set_attr``).
MEMBER_ATTRIBUTES = ("config", "render_mode", "metadata", "spec", "max_episode_steps", "unwrapped", "observation_space",
                     "action_space", "gain_names", "action_names", "observation_names", "np_random", "np_random_seed",
                     "learning_curve_um", "contour")
#: Methods ``env_method`` calls per member.
MEMBER_METHODS = ("gains_to_action", "action_to_gains", "trajectory", "render")

#: ``gym.make_vec``'s keywords of a vector env's spec, not the single env's (``max_episode_steps``: Gymnasium's
#: ``make_vec(spec)`` passes the spec's field as a keyword, which the member's spec holds as its field).
_VECTOR_KWARGS = ("num_envs", "vectorization_mode", "vector_kwargs", "wrappers", "max_episode_steps")

#: The single env's metadata, which a member reports.
SINGLE_METADATA = PDILCStageEnv.metadata


def member_generator(generators: list, i: int) -> np.random.Generator:
    """``generators[i]``, member i's generator, made unseeded on first use (as ``gym.Env.np_random``)."""
    if generators[i] is None:
        generators[i] = seeding.np_random()[0]
    return generators[i]


class MemberView:
    """Member ``i``'s view of the single environment's public API (for ``get_attr``, ``call`` & co.).

    ``owner``: a batched vector env with ``config``, ``render_mode``, ``_episodes`` (its
    :class:`~pdilc_gym.envs.episodes.EpisodeBatch`), ``_generators`` (member i's
    generator, made unseeded on first use).
    """

    _read_only = frozenset(MEMBER_ATTRIBUTES) - {"np_random"} | frozenset(MEMBER_METHODS)

    def __init__(self, venv: Any, i: int) -> None:
        object.__setattr__(self, "_venv", venv)
        object.__setattr__(self, "_i", i)

    def __setattr__(self, name: str, value: Any) -> None:
        if name in self._read_only:
            raise AttributeError(f"{name!r} cannot be set on a member of {type(self._venv).__name__} "
                                 "(shared by all members or derived from the episode)")
        object.__setattr__(self, name, value)

    def __getattr__(self, name: str):  # only called for names not found normally
        if name.startswith("_"):  # (pickle and copy look up __setstate__ & co. before _venv is restored)
            raise AttributeError(name)
        raise AttributeError(
            f"{type(self._venv).__name__} members have no attribute {name!r}; supported attributes: "
            f"{', '.join(MEMBER_ATTRIBUTES)}; methods: {', '.join(MEMBER_METHODS)} (see pdilc_gym.envs.members)"
        )

    # ---------------------------------------------------------------- shared, read-only
    @property
    def config(self) -> EnvConfig:
        return self._venv.config

    @property
    def render_mode(self) -> str | None:
        return self._venv.render_mode

    @property
    def metadata(self) -> dict[str, Any]:
        return dict(SINGLE_METADATA)

    @property
    def spec(self) -> EnvSpec:
        """The single env's spec, as ``SyncVectorEnv``'s members have it (``get_attr("spec")[0].id``,
        ``.max_episode_steps``): the vector env's ``gym.make_vec`` spec without the vector keywords, or, for a
        vector env built directly, the registration of its env class with its configuration's keywords."""
        venv = self._venv
        made = getattr(venv, "spec", None)
        if isinstance(made, EnvSpec):
            kwargs = {k: v for k, v in made.kwargs.items() if k not in _VECTOR_KWARGS}
            return dataclasses.replace(made, kwargs=kwargs)
        registered = gym.spec("PDILCGainTuning-v0" if getattr(venv, "_one_shot", False) else "PDILCStage-v0")
        return dataclasses.replace(registered, kwargs=venv.config.to_kwargs(), max_episode_steps=self.max_episode_steps)

    @property
    def max_episode_steps(self) -> int:
        """The single env's budget: the Gymnasium vector env's own rule (1 for the one-shot env), else ``max_trials``."""
        return int(getattr(self._venv, "max_episode_steps", self._venv.config.max_trials))

    @property
    def unwrapped(self) -> MemberView:
        return self

    @property
    def observation_space(self) -> gym.Space:
        return self._venv._episodes.observation_space

    @property
    def action_space(self) -> gym.Space:
        return self._venv._episodes.action_space

    @property
    def gain_names(self) -> tuple[str, ...]:
        return self._venv.config.gain_names

    @property
    def action_names(self) -> tuple[str, ...]:
        return self._venv.config.action_names

    @property
    def observation_names(self) -> tuple[str, ...]:
        return self._venv._episodes.features.names

    # ---------------------------------------------------------------- per member
    @property
    def np_random(self) -> np.random.Generator:
        return member_generator(self._venv._generators, self._i)

    @np_random.setter
    def np_random(self, value: np.random.Generator) -> None:
        if not isinstance(value, np.random.Generator):
            raise TypeError(f"np_random must be a numpy.random.Generator, got {type(value).__name__}")
        self._venv._generators[self._i] = value
        self._venv.__dict__.setdefault("_generators_set", {})[self._i] = value  # its seed is unknown: -1

    @property
    def np_random_seed(self) -> int:
        """The member's seed, as ``gym.Env.np_random_seed``: its last seeded reset's (an unseeded generator's
        entropy), -1 once ``np_random`` was set."""
        gen = member_generator(self._venv._generators, self._i)
        if self._venv.__dict__.get("_generators_set", {}).get(self._i) is gen:
            return -1
        entropy = getattr(getattr(gen.bit_generator, "seed_seq", None), "entropy", None)
        return int(entropy) if isinstance(entropy, (int, np.integer)) else -1

    @property
    def learning_curve_um(self) -> list[float]:
        return list(self._venv._episodes.history[self._i])

    @property
    def contour(self) -> str:
        return self._venv._episodes.ilc.contours[self._i].name

    def gains_to_action(self, gains) -> np.ndarray:
        """Gains (dict by name, or a sequence in action order) to the float32 action (see the single env)."""
        return self._venv._episodes.actions.gains_to_action(gains)

    def action_to_gains(self, action) -> dict[str, float]:
        """The gains (dict by name) an action applies."""
        return self._venv._episodes.actions.action_to_gains(action)

    def trajectory(self) -> dict[str, np.ndarray]:
        """The member's latest trial: ``reference_mm`` and ``position_mm`` (true), each (2, N) [mm]."""
        ref, pos, _, _ = self._venv._episodes.render_data(self._i)
        return {"reference_mm": ref, "position_mm": pos}

    def render(self):
        """The member's ``rgb_array`` frame (None, with a warning, without a render mode)."""
        if self._venv.render_mode is None:
            gym.logger.warn("render() called without a render_mode; make the env with render_mode='rgb_array'")
            return None
        from pdilc_gym.envs.render import render_frame

        return render_frame(*self._venv._episodes.render_data(self._i))
