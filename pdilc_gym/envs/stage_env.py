"""``PDILCStage-v0``: tune the learning gains of the stage's ILC, trial by trial."""

from __future__ import annotations

from typing import Any, Mapping

import gymnasium as gym
import numpy as np

from pdilc_gym.envs.config import EnvConfig
from pdilc_gym.envs.episodes import ActionNamesMixin, EpisodeBatch, info_for_member

__all__ = ["PDILCStageEnv"]


RENDER_MODES = ("rgb_array",)


class _PDILCEnvBase(ActionNamesMixin, gym.Env):
    """What the single environments share: configuration, spaces, mapping, rendering, names."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 4}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        self.config = EnvConfig.from_kwargs(**kwargs)
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None or one of {RENDER_MODES}, got {render_mode!r}")
        self.render_mode = render_mode
        self._episodes = EpisodeBatch(self.config, 1)
        self.action_space = self._episodes.action_space
        self.observation_space = self._episodes.observation_space
        self._zero_idx = np.zeros(1, dtype=np.int64)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; make the env with render_mode='rgb_array'")
            return None
        from pdilc_gym.envs.render import render_frame

        return render_frame(*self._episodes.render_data(0))

    # ------------------------------------------------------------------ curves
    @property
    def learning_curve_um(self) -> list[float]:
        """Contour RMS [µm] of trials 0..j of the current episode (a copy)."""
        return list(self._episodes.history[0])

    def trajectory(self) -> dict[str, np.ndarray]:
        """The latest trial, copies: ``reference_mm`` and ``position_mm`` (true), each (2, N) [mm]."""
        ref, pos, _, _ = self._episodes.render_data(0)
        return {"reference_mm": ref, "position_mm": pos}


class PDILCStageEnv(_PDILCEnvBase):
    """
    ## Description

    An agent tunes the iterative learning control (ILC) of a simulated two-axis precision stage
    (the plants and PID of the paper, x master, y slave) trial by trial, against the contour
    error. One episode is one ILC run on one contour, starting from zero feedforward: trial 0
    runs the PID alone, and every step applies the learning update
    ``u_{j+1} = Q[u_j + L(gains) e_j]`` with the gains the action names, using the last trial's
    errors, then runs the next trial. The physics is :class:`pdilc_gym.ilc.ILCBatch` with a batch
    of 1 (the vector environment uses the same core with a batch of ``num_envs``).

    ## Action Space

    `Box(-1, 1, (n,), float32)`, one component per gain, affine on `[0, hi]`:
    `gain = hi * (a + 1) / 2` (float64, rounded to 12 decimals). Table 1's gains sit at dyadic
    actions, so `env.unwrapped.gains_to_action(gains)` and `action_to_gains(action)` invert each
    other exactly for them. Actions outside `[-1, 1]` are clipped.

    | Num | Gain    | Range `[0, hi]` | Table 1 (sector / parabola) | Action of Table 1 |
    |-----|---------|-----------------|-----------------------------|-------------------|
    | 0   | `kp_x`  | [0, 3.2]        | 0.2 / 0.3                   | -7/8 / -13/16     |
    | 1   | `ki_x`  | [0, 1.6]        | 0.1                         | -7/8              |
    | 2   | `kd_x`  | [0, 0.05]       | 0                           | -1                |
    | 3   | `kp_y`  | [0, 3.2]        | 0.2 / 0.3                   | -7/8 / -13/16     |
    | 4   | `ki_y`  | [0, 1.6]        | 0.1                         | -7/8              |
    | 5   | `kd_y`  | [0, 0.05]       | 0                           | -1                |
    | 6   | `kp_c`  | [0, 4] (CCILC)  | 1                           | -1/2              |
    | 7   | `kd_c`  | [0, 2] (CCILC)  | 0.5                         | -1/2              |

    With `action_set="gains+filter"` two components follow the gains:
    `q_cutoff_hz`, one of 16 log-spaced Butterworth cutoffs, the Renard R10 numbers 0.1, 0.125,
    0.16, 0.2, 0.25, 0.315, 0.4, 0.5, 0.63, 0.8, 1, 1.25, 1.6, 2, 2.5, 3.15 Hz
    (`k = round((a + 1) / 2 * 15)`; the default 0.5 Hz is `k = 7`), and `lead`, 0 to 8 samples
    (`round((a + 1) / 2 * 8)`). Each new cutoff's Q operator takes seconds to build once (N =
    2800), then it is cached.

    Units (see :mod:`pdilc_gym.laws`): V of feedforward per mm of error; `ki` per mm s in the
    time domain; for PDILC's y axis the position-domain law divides by the master's increment.

    ## Observation Space

    `Box(float32)` of scale-free features; every log is `clip(log(max(r, 1e-9)), -25, 25)`
    (non-finite ratios give +25). `j` is the trial, `RMS_j` the contour RMS of trial `j`.

    | Num      | Observation                   | Min | Max | Meaning                                                     |
    |----------|-------------------------------|-----|-----|-------------------------------------------------------------|
    | 0        | `trial_fraction`              | 0   | 1   | `j / max_trials`                                            |
    | 1        | `log_rms_ratio`               | -25 | 25  | `log(RMS_j / RMS_0)`                                        |
    | 2        | `log_improvement`             | -25 | 25  | `log(RMS_{j-1} / RMS_j)`, 0 at reset                        |
    | 3, 4     | `log_axis_rms_ratio_x`, `_y`  | -25 | 25  | `log(axis RMS_j / axis RMS_0)` per axis                     |
    | 5        | `log_peak_ratio`              | -25 | 25  | `log(peak contour error_j / peak_0)`                        |
    | 6 - 10   | `band_energy_*`               | 0   | 1   | share of the learning error's energy (both axes, rfft) in   |
    |          |                               |     |     | [0, 0.1), [0.1, 0.3), [0.3, 1), [1, 3), [3, Nyquist] Hz     |
    | 11 - 18  | `log_profile_rms_ratio_0..7`  | -25 | 25  | `log(contour-error RMS in chunk i of 8 equal chunks / RMS_0)` |
    | 19 -     | `action_<name>`               | -1  | 1   | the last (effective) action: the gains in use; 0 at reset   |

    Sizes: 25 (PDILC, TDILC), 27 (CCILC), 2 more with `action_set="gains+filter"`.
    `env.unwrapped.observation_names` lists them.

    ## Rewards

    `reward="log_improvement"` (default): `r_j = log(RMS_{j-1} / RMS_j)`, so an episode's return
    is `log(RMS_0 / RMS_final)`. `reward="neg_log_rms"`: `r_j = -log(RMS_j / RMS_0)` (dense).

    Divergence penalty: on the step that diverges (episode end below) the reward is set so that
    the episode's return is exactly `-(log(divergence_factor) + 1)` for `log_improvement` and
    `-(max_trials * log(divergence_factor) + 1)` for `neg_log_rms`, i.e.
    `r_T = -(log f + 1) - sum_{j<T} r_j`. Any episode that ends no worse than trial 0 has a
    higher return (>= 0 for `log_improvement`; >= `-(max_trials - 1) log f` for `neg_log_rms`).
    `info["reward_components"]` holds the two parts (the law's term and `divergence_penalty`).

    ## Starting State

    Zero feedforward; the stage at rest on the contour's start point. `reset` runs trial 0 (PID
    only) and returns its observation. With `plant_perturbation > 0` the plant is drawn anew at
    each reset; measurement noise is drawn every trial. Both come from two child generators
    seeded from `np_random` at reset, so a seeded reset reproduces the episode exactly.
    `reset(options={"contour": name_or_Contour, "plant": "nominal" | PlantDraw})` picks the
    contour (same number of samples) or the plant for that episode only; the spaces never change.

    ## Episode End

    1. Termination: the run diverges: contour RMS above `divergence_factor` (default 10) times
       trial 0's, or any non-finite value (the core flags feedforward above 1e6 V).
    2. Truncation: `max_trials` learning trials are done (exactly `max_trials` steps; no other
       limit cuts the episode, the registration sets no `max_episode_steps`).

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> import pdilc_gym
    >>> env = gym.make("PDILCStage-v0", contour="parabola", law="ccilc", max_trials=5)
    >>> env
    <OrderEnforcing<PassiveEnvChecker<PDILCStageEnv<PDILCStage-v0>>>>
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, round(info["contour_rms_um"], 2)
    ((27,), 1439.7)
    >>> from pdilc_gym.laws import paper_gains
    >>> action = env.unwrapped.gains_to_action(paper_gains("parabola", "ccilc"))
    >>> env.unwrapped.action_to_gains(action) == paper_gains("parabola", "ccilc")
    True
    >>> obs, reward, terminated, truncated, info = env.step(action)
    >>> round(info["contour_rms_um"], 2), round(reward, 4), info["trial"]
    (1270.03, 0.1254, 1)

    ```

    | Parameter               | Type            | Default             | Description                                               |
    |-------------------------|-----------------|---------------------|-----------------------------------------------------------|
    | `contour`               | str or Contour  | `"sector"`          | reference: a name of `pdilc_gym.contours.CONTOURS` or a Contour |
    | `law`                   | str             | `"pdilc"`           | `"pdilc"`, `"ccilc"` or `"tdilc"`                         |
    | `max_trials`            | int             | `20`                | learning trials per episode (the trial budget)            |
    | `q_filter`              | str             | `"butter"`          | `"butter"`, `"none"`, `"paper-eq17"`, `"paper-eq17-dc"`   |
    | `q_cutoff_hz`           | float           | `0.5`               | Butterworth cutoff [Hz] (`qfilters.DEFAULT_Q_CUTOFF_HZ`)  |
    | `q_order`               | int             | `3`                 | Butterworth order                                         |
    | `lead`                  | int             | `1`                 | learning lead [samples]                                   |
    | `encoder_resolution_um` | float           | `0.0`               | encoder step [µm], 0 = ideal                              |
    | `noise_std_um`          | float           | `0.0`               | measurement noise std [µm]                                |
    | `saturation_v`          | float or None   | `None`              | actuator limit [V]                                        |
    | `plant_perturbation`    | float           | `0.0`               | relative plant spread drawn at each reset, 0 = nominal    |
    | `reward`                | str             | `"log_improvement"` | or `"neg_log_rms"`                                        |
    | `action_set`            | str             | `"gains"`           | or `"gains+filter"` (adds Q cutoff and lead)              |
    | `divergence_factor`     | float           | `10.0`              | divergence threshold, multiple of trial 0's RMS           |
    | `coupling`              | str             | `"tangent"`         | CCILC coupling gains, or `"circular"`                     |
    | `render_mode`           | str or None     | `None`              | `"rgb_array"`                                             |

    Unknown keywords raise `TypeError` naming the valid ones. `info` (every call, fresh objects,
    physical units): `trial`, `contour_rms_um`, `axis_rms_um` ([x, y]), `max_contour_error_um`,
    `contour_rms_trial0_um`, `rms_ratio`, `diverged`, `gains` (dict by name; zeros at reset, no
    update applied yet), `q_cutoff_hz` (Butterworth only), `lead`, `reward_components`, `contour`.

    ## Vectorized environment

    `gym.make_vec("PDILCStage-v0", num_envs=n)` builds :class:`PDILCStageVectorEnv`, which runs
    the n stages in one batched core call (next-step autoreset, per-member trial budgets); it
    gives the same numbers as n single environments seeded `seed + i`. The `"sync"` and
    `"async"` modes wrap this class.

    ```python
    >>> envs = gym.make_vec("PDILCStage-v0", num_envs=3, max_trials=2)
    >>> envs
    PDILCStageVectorEnv(PDILCStage-v0, num_envs=3)
    >>> obs, infos = envs.reset(seed=1)
    >>> obs.shape, infos["contour_rms_um"].shape
    ((3, 25), (3,))

    ```

    ## Version History

    * v0: initial version.
    """

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        super().__init__(render_mode=render_mode, **kwargs)
        self._started = False

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None):
        super().reset(seed=seed)
        obs, info = self._episodes.reset(self._zero_idx, [self.np_random], options)
        self._started = True
        return obs[0], info_for_member(info, 0)

    def step(self, action):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        obs, reward, terminated, truncated, info = self._episodes.step(np.asarray(action)[None], self._zero_idx)
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info_for_member(info, 0)
