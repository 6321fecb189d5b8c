"""Reinforcement-learning agents for ``PDILCStage-v0``: learn a gain schedule over ILC trials.

* :mod:`pdilc_gym.agents.train` (``python -m pdilc_gym.agents.train``, console command ``pdilc-train``): train a
  Stable-Baselines3 PPO or SAC agent for one law on one contour (or on both paper contours,
  ``--contour mixed``), evaluate it deterministically at the end against the paper's gains on the
  same seeds, save ``<out>/<name>.zip`` and ``<out>/<name>.json``.
* :mod:`pdilc_gym.agents.evaluate` (``python -m pdilc_gym.agents.evaluate RUN/model.zip ...``): score trained
  models with the project's one scorer on its suites (``generalization``, ``robust``, ``paper``; numbers from
  ``info``, never from the reward) next to ``tuned-robust``, ``tuned-extended``, ``tuned-fixed``, ``paper-pdilc``
  and ``pid-only``, group them into agents by training seed, and (``--report``, ``--readme``) write
  ``docs/AGENTS.md`` with its figures (:mod:`pdilc_gym.agents.figures`) and the README's results table.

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
