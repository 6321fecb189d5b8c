"""The episode logic of the pdilc-gym environments, batched over B members.

:class:`EpisodeBatch` drives one :class:`pdilc_gym.ilc.ILCBatch` (the physics) and adds what an
environment needs on top: per-member trial counting, the action mapping, the observation
features, rewards, divergence and the infos. The single environment is an ``EpisodeBatch`` of 1,
the vector environment one of ``num_envs``, the one-shot tuning environment steps one
``max_trials`` times with a fixed action. None of them holds any physics of its own.

Randomness: every member's episode is seeded from a generator the caller passes at reset (the
env's ``np_random``). A ``"random"`` contour is drawn from it first
(:func:`pdilc_gym.contours.sample_contour`), then two child seeds, one for the plant draw and one for the
measurement noise, so an episode depends only on that generator's state, never on what other
members (or earlier episodes) did.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pdilc_gym._checks import is_int
from pdilc_gym.contours import PROCEDURAL_FAMILIES, Contour, make_contour, procedural_contour, sample_contour
from pdilc_gym.envs.config import FOCUS_MAX_DRAWS, EnvConfig, random_family
from pdilc_gym.envs.features import LEAD_MAX_SAMPLES, Q_CUTOFF_GRID_HZ, ActionMap, FeatureMaker, is_every_row
from pdilc_gym.envs.rules import REWARD_IS_LOG_IMPROVEMENT, RMS_FLOOR_UM, MemberState, StepRules, advance
from pdilc_gym.ilc import ILCBatch, TrialMetrics
from pdilc_gym.stage import PlantDraw, Stage

__all__ = ["EpisodeBatch", "RESET_OPTIONS", "check_q_operators", "episode_rngs", "info_for_member", "infos_for_members",
           "add_vector_info", "reset_options"]

#: Valid keys of ``reset(options=...)``.
RESET_OPTIONS = ("contour", "plant")

_EVERY = slice(None)  # the index of every member (EpisodeBatch._rows)
_SEED_HIGH = 2**63 - 1


def reset_options(options: Mapping[str, Any] | None, extra: tuple[str, ...] = ()) -> dict[str, Any]:
    """``reset(options=...)`` as a new dict (None: empty), checked first by every env's ``reset``, before it seeds:
    anything but a mapping (``TypeError``) or an unknown key (``ValueError``) is refused, naming the keys
    (:data:`RESET_OPTIONS`, then ``extra``: a vector env's ``reset_mask``).

    >>> reset_options(None), reset_options({"plant": "nominal"})
    ({}, {'plant': 'nominal'})
    >>> reset_options({"contuor": "sector"})
    Traceback (most recent call last):
    ...
    ValueError: unknown reset option(s) ['contuor']; valid: contour, plant
    """
    keys = RESET_OPTIONS + tuple(extra)
    if options is not None and not isinstance(options, Mapping):
        raise TypeError(f"reset options must be a dict (keys: {', '.join(keys)}), got {type(options).__name__}")
    opts = dict(options or {})
    unknown = sorted(str(k) for k in opts if k not in keys)
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; valid: {', '.join(keys)}")
    return opts


def episode_rngs(generator: np.random.Generator) -> tuple[np.random.Generator, np.random.Generator]:
    """An episode's plant and noise generators, seeded from the member's ``np_random`` (after a random
    contour's draw): the one seeding rule of an episode's stage, which the scorer's norm-optimal
    reference follows to run on the policies' plant and noise."""
    plant_seed, noise_seed = generator.integers(0, _SEED_HIGH, size=2)
    return np.random.default_rng(int(plant_seed)), np.random.default_rng(int(noise_seed))


class ActionNamesMixin:
    """Gain <-> action mapping and component names, for any env holding ``config`` and ``_episodes``.

    Shared by the single environments and the batched vector environments (one implementation).
    """

    config: EnvConfig
    _episodes: EpisodeBatch

    def gains_to_action(self, gains) -> np.ndarray:
        """Gains (dict by name, or a sequence in action order) to the float32 action that applies them.

        With ``action_set="gains+filter"`` the dict may also give ``q_cutoff_hz`` and ``lead``
        (default: the configured ones). Gains outside their range raise ``ValueError`` naming
        the gain and the range. For a vector env: one member's action.
        """
        return self._episodes.actions.gains_to_action(gains)

    def action_to_gains(self, action) -> dict[str, float]:
        """The gains (dict by name; with ``"gains+filter"`` also ``q_cutoff_hz`` and ``lead``) an action applies."""
        return self._episodes.actions.action_to_gains(action)

    @property
    def gain_names(self) -> tuple[str, ...]:
        """The law's gain names, in action order."""
        return self.config.gain_names

    @property
    def action_names(self) -> tuple[str, ...]:
        """Names of the action components."""
        return self.config.action_names

    @property
    def observation_names(self) -> tuple[str, ...]:
        """Names of the observation components (see the Observation Space table)."""
        return self._episodes.features.names


class EpisodeBatch:
    """B independent episodes on one batched ILC core.

    Parameters
    ----------
    config : EnvConfig
        The environment configuration.
    batch_size : int
        Number of members B.
    """

    def __init__(self, config: EnvConfig, batch_size: int = 1) -> None:
        if not (is_int(batch_size) and batch_size >= 1):  # (True is not a count)
            raise ValueError(f"num_envs must be a positive integer, got {batch_size!r}")
        self.config = config
        self.batch_size = b = int(batch_size)
        self.stage = Stage(config.stage_config)
        self._contour_cache: dict[str, Contour] = {}
        self.n_samples: int | None = None
        contour = self._contour(config.contour)
        self.n_samples = contour.n_samples
        self.actions = ActionMap(config.law, config.action_set, config.q_cutoff_hz, config.lead,
                                 max_lead=min(LEAD_MAX_SAMPLES, self.n_samples - 1), gain_ranges=config.gain_ranges)
        check_q_operators(config, self.n_samples, self.actions.with_filter)  # (in the env's words, before ILCBatch's)
        self.ilc = ILCBatch(self.stage, config.learning_law, contour, b, config.q_filter_spec, config.lead,
                            backend=config.core_backend, overwrite_last=True)  # only the latest trial is read
        # a degenerate stage (one that cannot move, or a contour with no error to learn) is refused
        # here, by trial 0 of the nominal plant, not at the first reset
        ILCBatch(self.stage, config.learning_law, contour, 1, config.q_filter_spec, config.lead,
                 backend=config.core_backend).reset(rng=np.random.default_rng(0))
        self.features = FeatureMaker(self.n_samples, self.stage.ts_s, config.action_names, config.observe_scale,
                                     config.observe_axis_scale)
        self.contour_specs: list[Any] = [config.contour] * b
        self._contours: list[Contour] = [contour] * b
        ng = len(config.gain_names)
        self.started = np.zeros(b, dtype=bool)
        self.done = np.zeros(b, dtype=bool)  # the member's episode ended (terminated or truncated)
        self._terminate_at_end = config.end_of_run == "terminate"
        self.trial = np.zeros(b, dtype=np.int64)
        self.rms0 = np.ones(b)
        self.axis0 = np.ones((b, 2))
        self.peak0 = np.ones(b)
        self.prev_rms = np.ones(b)
        self.ret = np.zeros(b)
        self.diverged = np.zeros(b, dtype=bool)
        self.last_action = np.zeros((b, self.actions.dim), dtype=np.float32)
        self.gains = np.zeros((b, ng))
        self.cutoff = np.full(b, config.q_cutoff_hz)
        self.lead = np.full(b, config.lead, dtype=np.int64)
        self.noise_rngs: list[np.random.Generator | None] = [None] * b
        self.history: list[list[float]] = [[] for _ in range(b)]  # contour RMS per trial [µm]
        self.axis_history: list[list[list[float]]] = [[] for _ in range(b)]  # [x, y] per trial [µm]
        self.peak_history: list[list[float]] = [[] for _ in range(b)]  # peak contour error per trial [µm]
        self._spare = np.random.default_rng(0)  # stands in for members not stepped (never drawn from)
        self._base_name = config.reward  # the law's term of the reward, in reward_components
        self._rules = StepRules(config.divergence_factor, REWARD_IS_LOG_IMPROVEMENT[config.reward],
                                config.diverged_return, config.max_trials, self._terminate_at_end)

    # ------------------------------------------------------------------ spaces
    @property
    def action_space(self):
        return self.actions.space

    @property
    def observation_space(self):
        return self.features.space

    # ------------------------------------------------------------------ contours
    def _contour(self, spec: Any, generator: np.random.Generator | None = None) -> Contour:
        """The contour of ``spec``; a ``"random..."`` one is drawn from ``generator`` (at construction,
        without one, the family's first validation contour stands in until the first reset)."""
        family = random_family(spec)
        if family is not None:
            if family != "any" and family not in PROCEDURAL_FAMILIES:
                raise ValueError(f"unknown procedural family in contour {spec!r}; valid: 'random' or "
                                 f"{', '.join(f'random:{f}' for f in PROCEDURAL_FAMILIES)}")
            if generator is None:
                name = f"validation/{PROCEDURAL_FAMILIES[0] if family == 'any' else family}/000"
                c = procedural_contour(name, ts_s=self.stage.ts_s)
            else:
                c = sample_contour(generator, family, self.config.contour_split, ts_s=self.stage.ts_s)
        elif isinstance(spec, str):
            c = self._contour_cache.get(spec)
            if c is None:
                c = make_contour(spec, ts_s=self.stage.ts_s)
                self._contour_cache[spec] = c
        elif isinstance(spec, Contour):
            c = spec
        else:
            raise TypeError(f"contour must be a contour name (str) or a Contour, got {type(spec).__name__}")
        if self.n_samples is not None and c.n_samples != self.n_samples:
            raise ValueError(
                f"contour {c.name!r} has {c.n_samples} samples but this environment's trials have "
                f"{self.n_samples} (the spaces never change; make it with the same duration and ts_s)"
            )
        return c

    # ------------------------------------------------------------------ reset
    def reset(self, idx: Sequence[int], generators: Sequence[np.random.Generator],
              options: Mapping[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start new episodes for members ``idx`` (trial 0, PID only).

        ``generators[k]`` is member ``idx[k]``'s ``np_random``. Returns the observations (k, D) and
        the batched info of those members.
        """
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        opts = reset_options(options)
        contour_opt = opts.get("contour")
        plant_opt = opts.get("plant")
        spec = self.config.contour if contour_opt is None else contour_opt
        if plant_opt is not None and not (isinstance(plant_opt, PlantDraw) or plant_opt == "nominal"):
            raise ValueError(f"options['plant'] must be 'nominal' or a PlantDraw, got {plant_opt!r}")
        gens = list(generators)
        m = self._start(idx, gens, spec, plant_opt)
        focus = self.config.focus_axis_ratio
        if focus > 0 and random_family(spec) is not None:
            # thin the draws of a low axis-to-contour ratio (config.focus_axis_ratio): redraw those not kept
            pending = np.arange(idx.size)
            for _ in range(FOCUS_MAX_DRAWS - 1):
                ratio = np.hypot(*m.axis_rms_um[idx[pending]].T) / m.contour_rms_um[idx[pending]]
                keep = np.array([gens[k].random() < self.config.focus_keep for k in pending], dtype=bool)
                pending = pending[(ratio < focus) & ~keep]
                if pending.size == 0:
                    break
                m = self._start(idx[pending], [gens[k] for k in pending], spec, plant_opt)
        for i in idx:
            self.contour_specs[i] = spec
        rms, axis, peak = m.contour_rms_um[idx], m.axis_rms_um[idx], m.max_contour_error_um[idx]
        self.started[idx] = True
        self.done[idx] = False
        self.trial[idx] = 0
        self.rms0[idx], self.axis0[idx], self.peak0[idx], self.prev_rms[idx] = rms, axis, peak, rms
        self.ret[idx] = 0.0
        self.diverged[idx] = False
        self.last_action[idx] = 0.0
        self.gains[idx] = 0.0
        self.cutoff[idx] = self.config.q_cutoff_hz
        self.lead[idx] = self.config.lead
        for k, i in enumerate(idx):
            self.history[i] = [float(rms[k])]
            self.axis_history[i] = [axis[k].tolist()]
            self.peak_history[i] = [float(peak[k])]
        obs = self._observe(m, idx, idx, rms, rms, axis, peak)
        zeros = np.zeros(idx.size)
        return obs, self._info(idx, idx, rms, axis, peak, zeros, zeros)

    def _start(self, idx: np.ndarray, generators: Sequence[np.random.Generator], spec: Any, plant_opt: Any) -> TrialMetrics:
        """Draw members ``idx``'s contour (a random one first, from the member's generator), plant and noise
        seeds, and run their trial 0; returns the batch's latest trial."""
        contours = list(self._contours)
        if random_family(spec) is None:
            contour = self._contour(spec)
            for i in idx:
                contours[i] = contour
        else:  # a new contour per member, drawn first from the member's generator
            for i, gen in zip(idx, generators):
                contours[i] = self._contour(spec, gen)
        if any(a is not b for a, b in zip(contours, self._contours)) or not self.started.any():
            self.ilc.set_contours(contours)  # validates (e.g. PDILC needs y as a function of x)
        self._contours = contours
        plants = list(self.ilc.plants)
        noise: list[np.random.Generator] = [self._spare] * self.batch_size
        for i, gen in zip(idx, generators):
            plant_rng, self.noise_rngs[i] = episode_rngs(gen)
            noise[i] = self.noise_rngs[i]
            if isinstance(plant_opt, PlantDraw):
                plants[i] = plant_opt
            elif plant_opt == "nominal" or self.config.plant_perturbation == 0:
                plants[i] = self.stage.nominal
            else:
                plants[i] = self.stage.draw_plant(plant_rng)
        members = None if self._covers_batch(idx) else idx
        return self.ilc.reset(plants=plants, rng=noise, members=members)

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray, idx: Sequence[int],
             plain_info: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One learning update and trial for members ``idx`` with their rows of ``actions`` (B, dim).

        Only those members are simulated (``ILCBatch.step(members=...)``): the others keep their
        feedforward, last trial and noise state. Returns obs (k, D), rewards, terminated, truncated
        (k,) and the batched info of the members ``idx``; with ``plain_info`` (one member: the single
        env) that member's info as plain Python values instead, :func:`info_for_member` of the batched
        info built directly (:meth:`_plain_info`).
        """
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        rows = self._rows(idx)  # a slice when idx is the whole batch in order (views, no gathers)
        if not self.started[rows].all():
            raise RuntimeError("call reset() before step()")
        if self.done[rows].any():
            raise RuntimeError("the episode is over (terminated or truncated): call reset() before step()")
        actions = np.asarray(actions)
        if actions.ndim == 1:
            actions = actions[None]
        if actions.shape != (self.batch_size, self.actions.dim):
            raise ValueError(f"actions must have shape ({self.batch_size}, {self.actions.dim}), got {actions.shape}")
        gains_k, cut_k, lead_k, eff_k = self.actions.to_params(actions[rows])
        full = rows is _EVERY
        if full:  # every member steps: its own rows are the whole arrays
            gains, cut, lead, noise = gains_k, cut_k, lead_k, list(self.noise_rngs)
        else:
            gains = np.zeros((self.batch_size, gains_k.shape[1]))
            gains[idx] = gains_k
            cut = lead = None
            if cut_k is not None:
                cut = np.full(self.batch_size, cut_k[0])
                cut[idx] = cut_k
                lead = np.full(self.batch_size, lead_k[0], dtype=np.int64)
                lead[idx] = lead_k
            noise = [self._spare] * self.batch_size
            for i in idx:
                noise[i] = self.noise_rngs[i]
        members = None if full or self._covers_batch(idx) else idx  # only these are simulated
        m = self.ilc.step(gains, rng=noise, q_cutoff_hz=cut, lead=lead, members=members)

        rms, axis, peak = m.scalar_metrics(rows)
        state = MemberState(self.trial, self.rms0, self.prev_rms, self.ret, self.done, self.diverged)  # updated in place
        out = advance(idx, rms, axis, peak, m.finite[rows], self._rules, state)
        self.last_action[rows] = eff_k
        self.gains[rows] = gains_k
        if cut_k is not None:
            self.cutoff[rows] = cut_k
            self.lead[rows] = lead_k
        for i, r, a, p in zip(idx.tolist(), rms.tolist(), axis.tolist(), peak.tolist(), strict=True):
            self.history[i].append(r)
            self.axis_history[i].append(a)
            self.peak_history[i].append(p)
        obs = self._observe(m, idx, rows, rms, out.prev_rms_um, axis, peak)
        if plain_info:
            info = self._plain_info(idx, rms, axis, peak, out.base, out.penalty, out.rms_ratio)
        else:
            info = self._info(rows, idx, rms, axis, peak, out.base, out.penalty, out.rms_ratio)
        return obs, out.reward, out.terminated, out.truncated, info

    # ------------------------------------------------------------------ one-shot run
    def one_shot(self, actions: np.ndarray, idx: Sequence[int]) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
        """Run members ``idx`` from their trial 0 through ``max_trials`` trials with fixed actions.

        A member stops at divergence (the others go on). Returns the final observations (k, D),
        the one-shot rewards (k,) and the batched info of the final trials with the learning
        curves (:meth:`curve_info`).

        Reward: ``log(RMS_0 / RMS_final)`` for ``reward="log_improvement"`` (the multi-step return),
        the sum of the per-trial rewards for ``"neg_log_rms"``; a diverged run gets the multi-step
        env's diverged return (``-(log f + 1)``, resp. ``-(max_trials log f + 1)``).
        """
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        if np.any(self.trial[idx] != 0):
            raise RuntimeError("the one-shot run starts from trial 0: call reset() first")
        obs_out = np.zeros((idx.size, self.features.space.shape[0]), dtype=np.float32)
        where = {int(i): k for k, i in enumerate(idx)}
        active = idx
        for _ in range(self.config.max_trials):
            obs, _, terminated, truncated, _ = self.step(actions, active)
            done = terminated | truncated
            for k in np.flatnonzero(done):
                obs_out[where[int(active[k])]] = obs[k]
            active = active[~done]
            if active.size == 0:
                break
        cfg = self.config
        div = self.diverged[idx].copy()
        rms = np.array([self.history[i][-1] for i in idx])
        axis = np.array([self.axis_history[i][-1] for i in idx])
        peak = np.array([self.peak_history[i][-1] for i in idx])
        if REWARD_IS_LOG_IMPROVEMENT[cfg.reward]:
            with np.errstate(invalid="ignore", divide="ignore"):
                final = np.maximum(np.nan_to_num(rms, nan=np.inf), RMS_FLOOR_UM)
                total = np.log(np.maximum(self.rms0[idx], RMS_FLOOR_UM) / final)
            reward = np.where(div, cfg.diverged_return, total)
        else:
            reward = self.ret[idx].copy()
        base = np.where(div, 0.0, reward)
        penalty = np.where(div, reward, 0.0)
        info = self._info(idx, idx, rms, axis, peak, base, penalty)
        info.update(self.curve_info(idx))
        return obs_out, reward, info

    def curve_info(self, idx: Sequence[int]) -> dict[str, Any]:
        """The learning curves so far of members ``idx`` (one list per member, trials 0..j)."""
        return {
            "learning_curve_um": [list(self.history[i]) for i in idx],
            "axis_rms_curve_um": [[list(v) for v in self.axis_history[i]] for i in idx],
            "max_contour_error_curve_um": [list(self.peak_history[i]) for i in idx],
        }

    # ------------------------------------------------------------------ helpers
    def _covers_batch(self, idx: np.ndarray) -> bool:
        """Whether the member indices ``idx`` name every member (then the whole batch runs)."""
        if idx.size < self.batch_size:
            return False
        if idx.size == 1:  # a batch of 1 and one (valid) index: np.unique would cost µs per step
            return True
        return np.unique(idx).size == self.batch_size

    def _rows(self, idx: np.ndarray):
        """``idx`` as an index of the member arrays: the slice of every member when it names them all in
        order (basic indexing: views instead of gathered copies), else ``idx`` itself."""
        return _EVERY if is_every_row(idx, self.batch_size) else idx

    def _observe(self, m: TrialMetrics, idx: np.ndarray, rows, rms, prev, axis, peak) -> np.ndarray:
        return self.features.compute(
            m, idx, self.trial[rows] / self.config.max_trials, rms, prev, axis, peak,
            self.rms0[rows], self.axis0[rows], self.peak0[rows], self.last_action[rows],
            compiled=self.ilc.backend == "numba",  # the same numbers, compiled where numba runs the trials
        )

    def _info(self, rows, idx, rms, axis, peak, base, penalty, ratio=None) -> dict[str, Any]:
        """Batched info of members ``idx`` (``rows``: the same as an index, :meth:`_rows`): 1-D arrays
        are one scalar per member, 2-D arrays one list per member, Python lists one object per member,
        dicts nest. ``ratio``: ``rms / rms0`` if the step's rules computed it."""
        rms0 = self.rms0[rows].copy()
        if ratio is None:
            with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
                ratio = rms / rms0
        info: dict[str, Any] = {
            "trial": self.trial[rows].copy(),
            "contour_rms_um": np.array(rms, dtype=float),
            "axis_rms_um": np.array(axis, dtype=float),
            "max_contour_error_um": np.array(peak, dtype=float),
            "contour_rms_trial0_um": rms0,
            "rms_ratio": ratio,
            "diverged": self.diverged[rows].copy(),
            "gains": dict(zip(self.config.gain_names, self.gains[rows].T.copy())),  # rows of one fresh array
        }
        if self.config.q_filter == "butter":
            info["q_cutoff_hz"] = self.cutoff[rows].copy()
        info["lead"] = self.lead[rows].copy()
        info["reward_components"] = {self._base_name: np.array(base, dtype=float),
                                     "divergence_penalty": np.array(penalty, dtype=float)}
        info["contour"] = [self._contours[i].name for i in idx.tolist()]
        return info

    def _plain_info(self, idx, rms, axis, peak, base, penalty, ratio) -> dict[str, Any]:
        """``info_for_member(self._info(...), 0)`` of the one member ``idx`` (a single env's step), built directly:
        plain Python values without the batched arrays (tests/test_envs.py holds the two equal, types and key
        order included)."""
        if idx.size != 1:
            raise ValueError(f"plain_info is one member's info; got {idx.size} members")
        i = int(idx[0])
        info: dict[str, Any] = {
            "trial": int(self.trial[i]), "contour_rms_um": float(rms[0]), "axis_rms_um": [float(v) for v in axis[0]],
            "max_contour_error_um": float(peak[0]), "contour_rms_trial0_um": float(self.rms0[i]),
            "rms_ratio": float(ratio[0]), "diverged": bool(self.diverged[i]),
            "gains": dict(zip(self.config.gain_names, self.gains[i].tolist())),
        }
        if self.config.q_filter == "butter":
            info["q_cutoff_hz"] = float(self.cutoff[i])
        info["lead"] = int(self.lead[i])
        info["reward_components"] = {self._base_name: float(base[0]), "divergence_penalty": float(penalty[0])}
        info["contour"] = self._contours[i].name
        return info

    def render_data(self, i: int) -> tuple[np.ndarray, np.ndarray, list[float], str]:
        """(reference (2, N), true position (2, N), contour RMS per trial, title) of member ``i``."""
        m = self.ilc.last
        ref = np.array(self.ilc.reference_mm[i])
        pos = ref.copy() if m is None else np.array(m.position_mm[i])
        title = f"{self.config.law.upper()} on {self._contours[i].name}, trial {int(self.trial[i])}"
        return ref, pos, list(self.history[i]), title


def check_q_operators(config: EnvConfig, n_samples: int, with_filter: bool) -> None:
    """Build the Q operators an env of ``config`` builds on trials of ``n_samples``: the configured filter and, with
    ``with_filter`` (the ``"gains+filter"`` actions), every cutoff of the action; a setting the filter cannot realise
    is refused (``ValueError``) at construction, not at a step (the operators are cached per process: later
    environments reuse them). The scorer calls it before any run."""
    q, ts = config.q_filter_spec, config.stage_config.ts_s
    for cutoff_hz in [None] + ([float(c) for c in Q_CUTOFF_GRID_HZ] if with_filter else []):
        try:
            q.at(cutoff_hz).operator(n_samples, ts)
        except (RuntimeError, ValueError, FloatingPointError) as err:
            where = "the configured cutoff" if cutoff_hz is None else "the action's cutoff"
            cutoff = config.q_cutoff_hz if cutoff_hz is None else cutoff_hz
            raise ValueError(
                f"q_filter={config.q_filter!r}, q_order={config.q_order} at {where} {cutoff:.4g} Hz: the Q filter cannot "
                f"be built for trials of {n_samples} samples ({err}); use a lower q_order"
            ) from err


# ---------------------------------------------------------------------- info conversion
def infos_for_members(info: dict[str, Any]) -> list[dict[str, Any]]:
    """Every member of a batched info as a plain-Python dict (fresh objects), in member order.

    Arrays first: each array is converted once (``tolist``: a 1-D array gives one scalar per member,
    a 2-D array one list per member), Python lists give one object per member (a list item is
    copied), dicts nest; then the members' dicts are put together from those columns.
    """
    columns: list[tuple[str, list]] = []
    n = None
    for key, value in info.items():
        if isinstance(value, dict):
            col: list = infos_for_members(value)
        elif isinstance(value, np.ndarray):
            col = value.tolist()
        else:
            col = [list(item) if isinstance(item, list) else item for item in value]
        if n is None:
            n = len(col)
        elif len(col) != n:
            raise ValueError(f"info key {key!r} has {len(col)} members, the others {n}")
        columns.append((key, col))
    if n is None:
        return []
    keys = [key for key, _ in columns]
    return [dict(zip(keys, row, strict=True)) for row in zip(*(col for _, col in columns), strict=True)]


def info_for_member(info: dict[str, Any], k: int) -> dict[str, Any]:
    """Member ``k`` of a batched info as plain Python values (fresh objects): :func:`infos_for_members`'s
    ``k``-th, converting only that member's entries (the single env's info at every step)."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        if type(value) is np.ndarray:  # the common case first; item(k) is value[k].tolist() for a 1-D array
            out[key] = value.item(k) if value.ndim == 1 else value[k].tolist()
        elif isinstance(value, dict):
            out[key] = info_for_member(value, k)
        elif isinstance(value, np.ndarray):
            out[key] = value[k].tolist()
        else:
            item = value[k]
            out[key] = list(item) if isinstance(item, list) else item
    return out


def add_vector_info(vector_info: dict[str, Any], info: dict[str, Any], idx: np.ndarray, num_envs: int) -> dict[str, Any]:
    """Add a batched info of members ``idx`` to a vector-env info dict, in Gymnasium's convention.

    The result equals what :meth:`gymnasium.vector.VectorEnv._add_info` builds from the
    members' single-env infos (:func:`info_for_member`): every key with a boolean mask ``_key``,
    scalars as int64/float64/bool arrays, lists and strings in object arrays, dicts nested.
    """
    for key, value in info.items():
        if isinstance(value, dict):
            array = add_vector_info(vector_info.get(key, {}), value, idx, num_envs)
        else:
            array = vector_info.get(key)
            if isinstance(value, np.ndarray) and value.ndim == 1:
                dtype = _VECTOR_DTYPE[value.dtype.kind]
                if array is None:
                    array = np.zeros(num_envs, dtype=dtype)
                array[idx] = value
            else:
                if array is None:
                    array = np.full(num_envs, fill_value=None, dtype=object)
                # one tolist for a 2-D array (a fresh list per member), a copy of each list item
                items = value.tolist() if isinstance(value, np.ndarray) else [
                    item.tolist() if isinstance(item, np.ndarray) else (list(item) if isinstance(item, list) else item)
                    for item in value]
                for i, item in zip(np.asarray(idx).tolist(), items, strict=True):
                    array[i] = item
        mask = vector_info.get(f"_{key}")
        if mask is None:
            mask = np.zeros(num_envs, dtype=np.bool_)
        mask[idx] = True
        vector_info[key], vector_info[f"_{key}"] = array, mask
    return vector_info


_VECTOR_DTYPE = {"i": np.int64, "u": np.int64, "f": np.float64, "b": np.bool_}
