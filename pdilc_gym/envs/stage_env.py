"""``PDILCStage-v0``: tune the learning gains of the stage's ILC, trial by trial."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec

from pdilc_gym.envs.config import EnvConfig
from pdilc_gym.envs.episodes import ActionNamesMixin, EpisodeBatch, info_for_member, reset_options

__all__ = ["PDILCStageEnv"]


RENDER_MODES = ("rgb_array",)


class _PDILCEnvBase(ActionNamesMixin, gym.Env):
    """What the single environments share: configuration, spaces, mapping, rendering, names."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 4}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        self._spec: EnvSpec | None = None
        self.config = EnvConfig.from_kwargs(f"{type(self).__name__}.__init__", **kwargs)
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None or one of {RENDER_MODES}, got {render_mode!r}")
        self.render_mode = render_mode
        self._episodes = EpisodeBatch(self.config, 1)
        self.action_space = self._episodes.action_space
        self.observation_space = self._episodes.observation_space
        self._zero_idx = np.zeros(1, dtype=np.int64)

    def _reset_episode(self, seed: int | None, options: Mapping[str, Any] | None) -> tuple[np.ndarray, dict[str, Any]]:
        """``gym.Env.reset(seed)``, then the new episode's trial 0 (obs (1, D), batched info). A refused reset
        changes nothing: the options are checked before the seed, and the generator is put back if the episode
        cannot start (e.g. an option's contour that the env cannot run)."""
        reset_options(options)
        saved = self._np_random, self._np_random_seed
        super().reset(seed=seed)
        try:
            return self._episodes.reset(self._zero_idx, [self.np_random], options)
        except Exception:
            self._np_random, self._np_random_seed = saved
            raise

    def _action(self, action) -> np.ndarray:
        """``action`` as an array of the action space's shape (``ValueError`` naming the components otherwise)."""
        action = np.asarray(action)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape} "
                             f"({', '.join(self.action_names)}), got {action.shape}")
        return action

    # ------------------------------------------------------------------ the trial budget
    @property
    def max_episode_steps(self) -> int:
        """Steps of a full episode (the budget): ``max_trials`` here, 1 for the one-shot env."""
        return self.config.max_trials

    @property
    def spec(self) -> EnvSpec | None:
        """The :class:`~gymnasium.envs.registration.EnvSpec` set by ``gym.make``, with
        ``max_episode_steps`` set to this instance's budget (:attr:`max_episode_steps`).

        The registry cannot hold it (``gym.make`` would wrap a ``TimeLimit`` of the registered
        value around an env made with another ``max_trials``), so the instance reports it:
        wrappers that read ``env.spec.max_episode_steps`` (``TimeAwareObservation``,
        sb3-contrib's ``TimeFeatureWrapper``) see the real budget.
        """
        return getattr(self, "_spec", None)

    @spec.setter
    def spec(self, value: EnvSpec | None) -> None:
        if value is not None and value.max_episode_steps != self.max_episode_steps:
            value = dataclasses.replace(value, max_episode_steps=self.max_episode_steps)
        self._spec = value

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; make the env with render_mode='rgb_array'")
            return None
        from pdilc_gym.envs.render import render_frame

        return render_frame(*self._episodes.render_data(0))

    # ------------------------------------------------------------------ curves
    @property
    def contour(self) -> str:
        """The current episode's contour name (a drawn one's with ``contour="random..."``), as a vector env
        member's ``get_attr("contour")``."""
        return self._episodes.ilc.contours[0].name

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
    other exactly for them. Actions outside `[-1, 1]` are clipped (any real dtype); non-finite
    actions or a wrong shape raise `ValueError` before anything runs.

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

    With `action_set="gains+filter"` two components follow the gains (phase-lead ILC, beyond
    the paper; see the Version History):

    | Num  | Component     | Range                    | Mapping                                                  |
    |------|---------------|--------------------------|----------------------------------------------------------|
    | n-2  | `q_cutoff_hz` | 0.0955 to 5 Hz, log      | `0.5 * 10**(k / 32)`, `k = round((a + 1) / 2 * 55) - 23` |
    | n-1  | `lead`        | 0 to 300 samples (1.5 s) | `round((a + 1) / 2 * 300)` (N - 1 for trials below 301)  |

    The cutoff is log-scaled and snapped to a grid of 1/32 of a decade (56 values, 7.5 % apart)
    that holds the default 0.5 Hz, so at most 56 Q operators are ever built (a few ms each, once
    per process; all of them at construction, so an order/cutoff pair the filter cannot realise
    is refused there, not mid-episode). `gains_to_action` maps a cutoff between grid points to
    the nearest one.
    Grid cutoffs and every lead round-trip exactly; `a = -1` and `a = 1` give the range ends.
    `action_set="gains"` with the default lead 1 and Q 0.5 Hz is the paper-faithful setting.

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
    |          |                               |     |     | (0 for a band without an rfft bin: trials under 5 s)        |
    | 11 - 18  | `log_profile_rms_ratio_0..7`  | -25 | 25  | `log(contour-error RMS in chunk i of 8 equal chunks / RMS_0)` |
    | 19 -     | `action_<name>`               | -1  | 1   | the last (effective) action: the gains in use; 0 at reset   |

    | then     | `log_rms0_um` (`observe_scale=True`, `PDILCBench-v1`, `-v2`) | -25 | 25 | `log(RMS_0 / 1 µm)`: the run's absolute scale |
    | last 2   | `log_axis_rms0_um_x`, `_y` (`observe_axis_scale=True`, `PDILCBench-v2`) | -25 | 25 | `log(axis RMS_0 / 1 µm)` per axis: the size of the first update |

    Sizes: 25 (PDILC, TDILC), 27 (CCILC), 2 more with `action_set="gains+filter"`, 1 more with
    `observe_scale=True`, 2 more with `observe_axis_scale=True`.
    `env.unwrapped.observation_names` lists them.

    ## Rewards

    `reward="log_improvement"` (default): `r_j = log(RMS_{j-1} / RMS_j)`, so an episode's return
    is `log(RMS_0 / RMS_final)`. `reward="neg_log_rms"`: `r_j = -log(RMS_j / RMS_0)` (dense).

    Divergence penalty: on the step that diverges (episode end below) the reward is set so that
    the episode's return is exactly `-(log(divergence_factor) + 1)` for `log_improvement` and
    `-(max_trials * log(divergence_factor) + 1)` for `neg_log_rms`, minus the option
    `divergence_penalty` (default 0), i.e. `r_T = -(log f + 1) - p - sum_{j<T} r_j`
    (`EnvConfig.diverged_return`). Any episode that ends no worse than trial 0 has a
    higher return (>= 0 for `log_improvement`; >= `-(max_trials - 1) log f` for `neg_log_rms`).
    `info["reward_components"]` holds the two parts: the reward's own term (`log_improvement` or
    `neg_log_rms`, 0 on the step that diverges) and `divergence_penalty`, the whole correction of that
    step, `r_T` above, not only the option `p` (e.g. -3.30 = `-(log 10 + 1)` when the first step diverges, `p = 0`).

    ## Starting State

    Zero feedforward; the stage at rest on the contour's start point. `reset` runs trial 0 (PID
    only) and returns its observation. With `plant_perturbation > 0` the plant is drawn anew at
    each reset; measurement noise is drawn every trial. Both come from two child generators
    seeded from `np_random` at reset, so a seeded reset reproduces the episode exactly.
    `reset(options={"contour": name_or_Contour, "plant": "nominal" | PlantDraw})` picks the
    contour (same number of samples) or the plant for that episode only; the spaces never change.

    Procedural contours (`pdilc_gym.contours.procedural`; `python -m pdilc_gym contours` lists
    which contours each law accepts): with `contour="random"` (any family; also `"random:any"`) or
    `"random:<family>"` (`smooth`, `polyline`, `arcs`, `mixed`; contour names are case-insensitive) every reset draws a new contour
    from `np_random`, before the plant and noise seeds, with
    `pdilc_gym.contours.sample_contour(np_random, family, contour_split)`. `contour_split="train"`
    draws a new geometry, never one of the fixed validation or test lists';
    `"validation"` (20 per family) and `"test"` (50 per family) draw a member of the fixed list
    uniformly from `np_random` (so a seed reproduces the sequence; with replacement: to score
    every test contour once, pass `reset(options={"contour": "test/arcs/007"})` or build the env
    per contour of `split_contours("test")`). `info["contour"]` names the episode's contour
    (`"train/<family>/<hash>"`, `"test/<family>/<index>"`), so results group by family. Every
    family is a function of x, so PDILC uses them all; all have N = 2800 samples. In the vector
    env member i draws from its own generator, so it equals a single env seeded `seed + i`. Every
    family runs on the compiled kernels (the `smooth` splines as a monotone-x polyline with their
    cubic pieces), the same arithmetic whatever a member drew.

    ## Episode End

    1. Termination: the run diverges: contour RMS above `divergence_factor` (default 10) times
       trial 0's, or any non-finite value (the core flags feedforward above 1e6 V).
    2. The trial budget: after exactly `max_trials` steps. With `end_of_run="terminate"`
       (default) that is a termination: the objective is the RMS after a fixed budget of
       trials, the observation holds `trial_fraction`, and nothing follows the last trial, so
       no trainer should bootstrap a value past it. `end_of_run="truncate"` reports it as a
       truncation instead (the budget as a time limit).

    The budget is where wrappers look for it: `env.spec.max_episode_steps == max_trials`
    (also `env.unwrapped.max_episode_steps`), so `gymnasium.wrappers.TimeAwareObservation`
    and sb3-contrib's `TimeFeatureWrapper` work. The registry's `max_episode_steps` is None on
    purpose: `gym.make` would add a `TimeLimit` of the registered value, wrong for any other
    `max_trials`. Calling `step` after the episode ended raises `RuntimeError` until `reset`.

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
    | `contour`               | str or Contour  | `"sector"`          | reference: a name of `pdilc_gym.contours.CONTOURS`, a fixed |
    |                         |                 |                     | procedural name (`"test/smooth/007"`), `"random"` or        |
    |                         |                 |                     | `"random:<family>"` (a new contour at each reset), a Contour |
    | `contour_split`         | str             | `"train"`           | split of `"random"` contours: `"train"`, `"validation"`,    |
    |                         |                 |                     | `"test"` (the last two need a `"random"` contour)          |
    | `law`                   | str             | `"pdilc"`           | `"pdilc"`, `"ccilc"` or `"tdilc"`                         |
    | `max_trials`            | int             | `20`                | learning trials per episode (the trial budget)            |
    | `q_filter`              | str             | `"butter"`          | `"butter"`, `"none"`, `"paper-eq17"`, `"paper-eq17-dc"`   |
    | `q_cutoff_hz`           | float           | `0.5`               | Butterworth cutoff [Hz] (`qfilters.DEFAULT_Q_CUTOFF_HZ`)  |
    | `q_order`               | int             | `3`                 | Butterworth order                                         |
    | `lead`                  | int             | `1`                 | learning lead [samples], 0 to 300 (`MAX_LEAD_SAMPLES`)    |
    | `encoder_resolution_um` | float           | `0.0`               | encoder step [µm], 0 = ideal                              |
    | `noise_std_um`          | float           | `0.0`               | measurement noise std [µm]                                |
    | `saturation_v`          | float or None   | `None`              | actuator limit [V]                                        |
    | `plant_perturbation`    | float           | `0.0`               | relative plant spread drawn at each reset, 0 = nominal    |
    | `reward`                | str             | `"log_improvement"` | or `"neg_log_rms"`                                        |
    | `action_set`            | str             | `"gains"`           | or `"gains+filter"` (adds Q cutoff and lead)              |
    | `divergence_factor`     | float           | `10.0`              | divergence threshold, multiple of trial 0's RMS           |
    | `divergence_penalty`    | float           | `0.0`               | extra return a diverged episode loses (>= 0)              |
    | `gain_ranges`           | str             | `"standard"`        | learning-gain action ranges, or `"wide"` (kp to 6.4)      |
    | `observe_scale`         | bool            | `False`             | append `log_rms0_um` (trial 0's RMS) to the observation   |
    | `observe_axis_scale`    | bool            | `False`             | append `log_axis_rms0_um_x`, `_y` (trial 0's axis RMS)    |
    | `coupling`              | str             | `"tangent"`         | CCILC coupling gains, or `"circular"`                     |
    | `end_of_run`            | str             | `"terminate"`       | the budget's end: `"terminate"` or `"truncate"`           |
    | `focus_axis_ratio`      | float           | `0.0`               | train draws: keep one whose trial 0 has                   |
    |                         |                 |                     | (norm of axis RMS_0) / RMS_0 below this only with prob.   |
    |                         |                 |                     | `focus_keep`, else draw again (0 = off; train split only) |
    | `focus_keep`            | float           | `0.25`              | that probability, in (0, 1]                               |
    | `render_mode`           | str or None     | `None`              | `"rgb_array"`                                             |

    Unknown keywords raise `TypeError` in Python's wording, `PDILCStageEnv.__init__() got an
    unexpected keyword argument 'frameskip'`, then the valid names (clients such as torchrl
    retry without keywords refused that way). `info` (every call, fresh objects,
    physical units; plain Python values): `trial`, `contour_rms_um`, `axis_rms_um` ([x, y], a list; a
    vector env holds it, as Gymnasium's vector envs hold any list, in an object array of lists: use
    `np.stack(info["axis_rms_um"])` for an (n, 2) array), `max_contour_error_um`,
    `contour_rms_trial0_um`, `rms_ratio`, `diverged`, `gains` (dict by name; zeros at reset, no
    update applied yet), `q_cutoff_hz` (Butterworth only), `lead`, `reward_components`, `contour`.

    ## Vectorized environment

    `gym.make_vec("PDILCStage-v0", num_envs=n)` builds :class:`PDILCStageVectorEnv`, which runs
    the n stages in one batched core call (next-step autoreset, per-member trial budgets); it
    gives the same numbers as n single environments seeded `seed + i`. The `"sync"` and
    `"async"` modes step n single environments instead; use them for `wrappers=` or
    `vector_kwargs=`, which the default mode refuses.

    `PDILCBench-v2` is the benchmark preset RL users should start from: this environment with
    `action_set="gains+filter"`, `gain_ranges="wide"` (kp to 6.4), `observe_scale=True`, `observe_axis_scale=True`,
    `plant_perturbation=0.2`, `encoder_resolution_um=0.5`, `noise_std_um=0.5`, `law="pdilc"`, `max_trials=20`,
    `contour="random"`, `contour_split="train"` (any keyword may still be overridden; evaluate
    with `contour_split="test"`). `PDILCBench-v1` is the same without `observe_axis_scale`, `PDILCBench-v0`
    also with the standard gain ranges (kp to 3.2) and without `observe_scale`, kept for the models and scores
    made with them.

    ```python
    >>> envs = gym.make_vec("PDILCStage-v0", num_envs=3, max_trials=2)
    >>> envs
    PDILCStageVectorEnv(PDILCStage-v0, num_envs=3)
    >>> obs, infos = envs.reset(seed=1)
    >>> obs.shape, infos["contour_rms_um"].shape
    ((3, 25), (3,))

    ```

    ## Version History

    * v0: initial version. Revised before the first release (the `action_set="gains"` task and
      its spaces are unchanged; the spaces of both action sets keep their shapes and bounds):
      `action_set="gains+filter"` spans the lead 0 to 300 samples (was 0 to 8) and a log-scaled
      cutoff from 0.0955 to 5 Hz on a 1/32-decade grid (was 16 values up to 3.15 Hz), so
      policies trained on the former `gains+filter` mapping must be retrained; the end of the
      trial budget is a termination by default (was a truncation; `end_of_run="truncate"`
      restores it); `spec.max_episode_steps` reports `max_trials`; `step` after the end
      raises; `contour="random"` / `"random:<family>"` with `contour_split` (procedural
      contours drawn at each reset) and fixed procedural names such as `"test/smooth/007"`;
      `PDILCBench-v0` draws a train contour at every reset (`contour="random"`,
      `contour_split="train"`; was the sector), so its scores are not comparable with earlier
      ones on the sector.
    """

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        super().__init__(render_mode=render_mode, **kwargs)
        self._started = False

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None):
        obs, info = self._reset_episode(seed, options)
        self._started = True
        return obs[0], info_for_member(info, 0)

    def step(self, action):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        action = self._action(action)
        obs, reward, terminated, truncated, info = self._episodes.step(action[None], self._zero_idx, plain_info=True)
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info
