"""Gymnasium wrappers of the training (a leaf module: it imports no other module of ``agents``).

* :class:`MixedContour`: draw each episode's contour from a list, with the env's own generator.
* :class:`EndOfRunTermination`: the end of the trial budget as a termination. Kept for
  compatibility: ``PDILCStage-v0`` does this itself with ``end_of_run="terminate"`` (its default),
  so the wrapper only changes an env made with ``end_of_run="truncate"``.

>>> import gymnasium as gym
>>> import numpy as np
>>> import pdilc_gym
>>> from pdilc_gym.agents.wrappers import EndOfRunTermination
>>> env = EndOfRunTermination(gym.make("PDILCStage-v0", max_trials=1, end_of_run="truncate"))
>>> _ = env.reset(seed=0)
>>> env.step(np.zeros(6, dtype=np.float32))[2:4]
(True, False)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
from gymnasium.utils import seeding

from pdilc_gym.agents import MIXED_CONTOURS

__all__ = ["MixedContour", "EndOfRunTermination"]


class MixedContour(gym.Wrapper):
    """Draw the episode's contour from ``contours`` at every reset, with the env's own ``np_random``.

    ``reset(seed=s)`` first reseeds the environment's generator with ``s`` (as ``gym.Env.reset``
    would), so a seeded reset always draws the same contour and runs the same episode; unseeded
    resets go on drawing from it. ``options={"contour": ...}`` given by the caller wins. The
    contours must have the same number of samples (the spaces never change).
    """

    def __init__(self, env: gym.Env, contours: Sequence[str] = MIXED_CONTOURS) -> None:
        super().__init__(env)
        if len(contours) < 1:
            raise ValueError("MixedContour needs at least one contour")
        self.contours = tuple(contours)

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None):
        opts = dict(options or {})
        if "contour" not in opts:
            base = self.env.unwrapped
            if seed is not None:
                base.np_random, _ = seeding.np_random(int(seed))
            opts["contour"] = self.contours[int(base.np_random.integers(len(self.contours)))]
            seed = None  # already seeded: the env goes on from the same generator
        return self.env.reset(seed=seed, options=opts)


class EndOfRunTermination(gym.Wrapper):
    """Report the end of the ILC run (``truncated`` after ``max_trials``) as ``terminated``.

    The same as the env option ``end_of_run="terminate"``, the default of ``PDILCStage-v0``
    (prefer the option: every trainer sees it without this wrapper). The horizon is part of the
    task (the observation's ``trial_fraction`` encodes it), so there is no value to bootstrap
    after the last trial.
    """

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, bool(terminated or truncated), False, info
