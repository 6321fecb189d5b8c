"""Reinforcement-learning agents for ``PDILCStage-v0``: learn a gain schedule over ILC trials.

* :mod:`pdilc_gym.agents.train` (``python -m pdilc_gym.agents.train``, console command ``pdilc-train``): train a
  Stable-Baselines3 agent (:data:`ALGOS`, or an sb3-contrib one of :data:`CONTRIB_ALGOS`) on the
  benchmark setting ``PDILCBench-v2`` (``-v1``: without trial 0's axis RMS observed, ``-v0``: the standard gain
  ranges; or ``PDILCStage-v0`` on a paper
  contour), with checkpoints, resume, optional ``VecNormalize``, validation evaluations and the best model kept, the
  hyper-parameters read from rl-baselines3-zoo YAML files (:mod:`pdilc_gym.agents.hparams`,
  ``agents/hyperparams/<algo>.yml``); writes ``<out>/<name>/{model.zip,config.json}``.
* :mod:`pdilc_gym.agents.evaluate` (``python -m pdilc_gym.agents.evaluate MODEL.zip ...``): score trained models with
  the project's one scorer (:mod:`pdilc_gym.baselines.score`, numbers from ``info``, never from the reward)
  next to ``paper-*``, ``tuned-fixed``, ``schedule`` and ``pid-only``, and (``--report``) write
  ``docs/AGENTS.md`` with its figures (drawn by :mod:`pdilc_gym.agents.figures`).

Nothing heavy is imported here: ``import pdilc_gym.agents`` does not import torch.

>>> from pdilc_gym import agents
>>> sorted(agents.ALGOS)
['ppo', 'sac', 'td3']
"""

from __future__ import annotations

__all__ = ["ALGOS", "CONTRIB_ALGOS", "CONTOUR_CHOICES", "MIXED_CONTOURS"]

#: Stable-Baselines3 algorithms :mod:`pdilc_gym.agents.train` trains.
ALGOS = ("ppo", "sac", "td3")
#: sb3-contrib algorithms it trains when sb3-contrib is installed (those with an ``MlpPolicy`` for
#: continuous actions; :func:`pdilc_gym.agents.hparams.available_algos` lists the usable ones).
CONTRIB_ALGOS = ("tqc", "trpo", "crossq", "ars")
#: The contours of ``--contour mixed`` (drawn per episode).
MIXED_CONTOURS = ("sector", "parabola")
#: ``--contour`` choices.
CONTOUR_CHOICES = ("sector", "parabola", "mixed")
