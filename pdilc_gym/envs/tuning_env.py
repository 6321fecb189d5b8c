"""``PDILCGainTuning-v0``: one step per episode; the action fixes the gains of a whole ILC run."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pdilc_gym.envs.config import check_one_shot
from pdilc_gym.envs.episodes import info_for_member
from pdilc_gym.envs.stage_env import _PDILCEnvBase

__all__ = ["PDILCGainTuningEnv"]


class PDILCGainTuningEnv(_PDILCEnvBase):
    """
    ## Description

    One-shot gain tuning, for black-box tuners (Bayesian optimisation, CMA-ES, random search) and
    bandit-style agents: `reset` runs trial 0 (PID only); the single `step(action)` runs a whole
    ILC run of `max_trials` learning trials with the gains the action names, held fixed, and
    ends the episode. Same core, same configuration and the same action mapping as
    :class:`~pdilc_gym.envs.stage_env.PDILCStageEnv` (a one-shot episode equals a
    `PDILCStage-v0` episode that repeats one action).

    ## Action Space

    As `PDILCStage-v0`: `Box(-1, 1, (n,), float32)`, `gain = hi * (a + 1) / 2`;
    `env.unwrapped.gains_to_action` / `action_to_gains` map Table 1's gains exactly.

    ## Observation Space

    As `PDILCStage-v0` (same features, same table): after `reset` those of trial 0, after the
    step those of the run's last trial.

    ## Rewards

    `log(RMS_0 / RMS_final)` (`reward="log_improvement"`, default), or the sum of the per-trial
    `-log(RMS_j / RMS_0)` (`reward="neg_log_rms"`). A run that diverges (contour RMS above
    `divergence_factor` times trial 0's, or non-finite) stops there and gets
    `-(log(divergence_factor) + 1)` (resp. `-(max_trials log f + 1)`), below any run that ends no
    worse than trial 0.

    ## Starting State

    As `PDILCStage-v0`: zero feedforward, trial 0 run at reset; seeded plant draw and noise.

    ## Episode End

    1. Termination: always, after the one step.

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> import numpy as np
    >>> import pdilc_gym
    >>> from pdilc_gym.laws import paper_gains
    >>> env = gym.make("PDILCGainTuning-v0", contour="sector", max_trials=4)
    >>> obs, info = env.reset(seed=0)
    >>> action = env.unwrapped.gains_to_action(paper_gains("sector", "pdilc"))
    >>> obs, reward, terminated, truncated, info = env.step(action)
    >>> terminated, len(info["learning_curve_um"])
    (True, 5)
    >>> bool(np.isclose(reward, np.log(info["learning_curve_um"][0] / info["learning_curve_um"][-1])))
    True

    ```

    The keyword arguments are those of `PDILCStage-v0` (`max_trials` is the run length), but `end_of_run`: the one
    step always terminates (refused).
    `info` holds the final trial's info (as `PDILCStage-v0`) and the whole learning curve:
    `learning_curve_um` (contour RMS of trials 0..T), `axis_rms_curve_um` ([x, y] per trial),
    `max_contour_error_curve_um`.

    ## Vectorized environment

    `gym.make_vec("PDILCGainTuning-v0", num_envs=n)` builds :class:`PDILCGainTuningVectorEnv`:
    n runs in one batched core call (a population of gain sets per step); next-step autoreset,
    so every second step only resets.

    ## Version History

    * v0: initial version.
    """

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        super().__init__(render_mode=render_mode, **kwargs)
        check_one_shot(self.config)
        self._state = "new"

    @property
    def max_episode_steps(self) -> int:
        """Steps of an episode: always 1 (what ``spec.max_episode_steps`` reports)."""
        return 1

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None):
        obs, info = self._reset_episode(seed, options)
        info.update(self._episodes.curve_info(self._zero_idx))
        self._state = "ready"
        return obs[0], info_for_member(info, 0)

    def step(self, action):
        if self._state != "ready":
            raise RuntimeError("call reset() before step() (one step per episode)")
        obs, reward, info = self._episodes.one_shot(self._action(action)[None], self._zero_idx)
        self._state = "done"
        return obs[0], float(reward[0]), True, False, info_for_member(info, 0)
