"""Reinforcement-learning agents for ``PDILCStage-v0``: learn a gain schedule over ILC trials.

* :mod:`pdilc_gym.agents.train` (``python -m pdilc_gym.agents.train``, console command ``pdilc-train``): train a
  Stable-Baselines3 PPO or SAC agent for one law on one contour (or on both paper contours,
  ``--contour mixed``), evaluate it deterministically at the end against the paper's gains on the
  same seeds, save ``<out>/<name>.zip`` and ``<out>/<name>.json``.
* :mod:`pdilc_gym.agents.evaluate` (``python -m pdilc_gym.agents.evaluate MODEL.zip ...``): score trained models with
  the project's one scorer (:mod:`pdilc_gym.baselines.score`, numbers from ``info``, never from the reward)
  next to ``paper-*``, ``tuned-fixed``, ``schedule`` and ``pid-only``, and (``--report``) write
  ``docs/AGENTS.md`` with its figures (drawn by :mod:`pdilc_gym.agents.figures`).

Nothing heavy is imported here: ``import agents`` does not import torch.

>>> import agents
>>> sorted(agents.ALGOS)
['ppo', 'sac']
"""

from __future__ import annotations

__all__ = ["ALGOS", "CONTOUR_CHOICES", "MIXED_CONTOURS"]

#: Algorithms :mod:`pdilc_gym.agents.train` trains.
ALGOS = ("ppo", "sac")
#: The contours of ``--contour mixed`` (drawn per episode).
MIXED_CONTOURS = ("sector", "parabola")
#: ``--contour`` choices.
CONTOUR_CHOICES = ("sector", "parabola", "mixed")
