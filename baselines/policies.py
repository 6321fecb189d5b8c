"""Baseline policies for ``PDILCStage-v0``: fixed and scheduled learning gains, and trained SB3 models.

Every policy acts only through the environment's action space (``Box(-1, 1)`` float32, the gains
of :class:`pdilc_gym.envs.features.ActionMap`) and exposes Stable-Baselines3's one policy
interface,

``predict(observation, state=None, episode_start=None, deterministic=True) -> (action, state)``,

so the scorer (:mod:`pdilc_gym.baselines.score`) treats baselines and trained agents alike. A policy is built
for one environment by :func:`make_policy`; it may read the environment's *configuration* (law,
contour name, trial budget, action set) and its documented ``gains_to_action`` mapping, never its
internal state. A policy that needs to know which trial comes next (``schedule``) reads it from the
observation's ``trial_fraction`` component (the trial index divided by ``max_trials``), so it
works with a batch of observations too.

Baselines
---------
============  ==================  =====================================================================
name          laws                gains (``kp_*``, ``ki_*``, ``kd_*`` on both axes; ``kp_c``, ``kd_c``)
============  ==================  =====================================================================
pid-only      pdilc ccilc tdilc   all zero: the feedforward stays zero, every trial repeats trial 0
                                  (no learning; the PID alone)
paper-pdilc   pdilc               Table 1, PDILC row for the contour
paper-ccilc   ccilc               Table 1, CCILC row (individual-axis + cross-coupled P, D)
paper-tdilc   tdilc               Table 1's PDILC P, I, D used as individual-axis time-domain learning
tuned-fixed   pdilc ccilc tdilc   the best fixed gains per (contour, law) of the documented search in
                                  :mod:`pdilc_gym.baselines.tune`, stored in ``baselines/data/tuned_gains.json``
schedule      pdilc ccilc tdilc   :data:`SCHEDULE`: high gains early, lower later (hand-written)
============  ==================  =====================================================================

Beyond the default set (:data:`BASELINES`), two baselines act on the learning lead and the Q cutoff
too, so they need an env made with ``action_set="gains+filter"``:

==============  ==================  ===================================================================
tuned-extended  pdilc ccilc tdilc   gains, lead (0-300 samples) and Butterworth cutoff (0.1-5 Hz) of the
                                    search ``python -m pdilc_gym.baselines.tune --space extended``, stored in
                                    ``baselines/data/tuned_extended.json`` (nominal stage)
tuned-robust    pdilc ccilc tdilc   the same space, best mean final RMS over 5 perturbed stages
                                    (``--space robust``, ``baselines/data/tuned_robust.json``)
==============  ==================  ===================================================================

Their lead and cutoff go through the env's ``gains_to_action`` like the gains; an env whose action
space cannot represent them (a lead or a cutoff outside its ranges or grid) makes the policy
fail with a message saying so: nothing is clamped or rounded silently.

The tuned baselines read the packaged data files; :func:`make_policy`'s ``tuned`` argument (the
scorer's ``--tuned FILE``) replaces them with other outputs of :mod:`pdilc_gym.baselines.tune`, each file
standing in for the one of its search space.

Contours without a row of their own (anything but ``sector`` and ``parabola``, e.g. a user's CSV
contour) use the **sector's** row, for the paper gains (as :func:`pdilc_gym.ilc.resolve_gains`)
and for the tuned gains alike.

A path to a Stable-Baselines3 ``.zip`` (PPO, SAC, TD3 or A2C, detected from the file; force one
with ``ppo:path.zip``) is a policy too. A ``vecnormalize.pkl`` beside it (rl-zoo's layout
``<algo>/<env>_<n>/<env>.zip`` with ``<algo>/<env>_<n>/<env>/vecnormalize.pkl``, or in the model's
folder) is applied to the observations as SB3's ``VecNormalize`` does in evaluation mode. The
statistics are read with an allow-list unpickler that builds only numpy arrays and plain records
(no code from the file runs); a file that needs anything else is refused with a message naming
``trust_model`` (the scorer's ``--trust-model``: full unpickling, which runs code from the file).
Its law and contour are those of the environment it is scored on; its action space must match
that environment's (:func:`model_laws`: a 6-component model applies to ``pdilc`` and ``tdilc``,
an 8-component one to ``ccilc``; the scorer lists the other laws as n/a).

>>> import gymnasium as gym, pdilc_gym
>>> env = gym.make("PDILCStage-v0", contour="sector", law="pdilc")
>>> policy = make_policy("paper-pdilc", env)
>>> obs, info = env.reset(seed=0)
>>> action, state = policy.predict(obs, deterministic=True)
>>> env.unwrapped.action_to_gains(action)["kp_x"]
0.2
>>> supported_laws("paper-ccilc")
('ccilc',)
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pdilc_gym.baselines.models import (
    SB3_ALGOS,
    SB3Policy,
    UnsafeFileError,
    VecNormalizeStats,
    detect_sb3_algo,
    find_vecnormalize,
    is_model_path,
    load_vecnormalize_stats,
    model_action_shape,
    model_laws,
)
from pdilc_gym.baselines.settings import EnvSettings, env_settings
from pdilc_gym.laws import LAWS, PAPER_GAINS, gain_names

__all__ = [
    "BASELINES",
    "POLICIES",
    "SCHEDULE",
    "TUNED_GAINS_PATH",
    "BaselinePolicy",
    "FixedGainPolicy",
    "PIDOnlyPolicy",
    "PaperPolicy",
    "TunedFixedPolicy",
    "TunedExtendedPolicy",
    "TunedRobustPolicy",
    "BUILTIN",
    "TUNED_PATHS",
    "load_tuned",
    "find_vecnormalize",
    "load_vecnormalize_stats",
    "VecNormalizeStats",
    "UnsafeFileError",
    "UnsupportedActionSetError",
    "SB3_ALGOS",
    "SchedulePolicy",
    "SB3Policy",
    "UnsupportedLawError",
    "EnvSettings",
    "env_settings",
    "make_policy",
    "supported_laws",
    "is_model_path",
    "register_policy",
    "load_tuned_gains",
    "tune_command",
    "tuned_path",
    "detect_sb3_algo",
    "model_action_shape",
    "model_laws",
]

#: Where :mod:`pdilc_gym.baselines.tune` writes, and ``tuned-fixed`` reads, the tuned gains.
TUNED_GAINS_PATH = Path(__file__).resolve().parent / "data" / "tuned_gains.json"
#: The packaged data file of each search space of :mod:`pdilc_gym.baselines.tune` (standard gain ranges).
TUNED_PATHS = {"fixed": TUNED_GAINS_PATH, "extended": TUNED_GAINS_PATH.with_name("tuned_extended.json"),
               "robust": TUNED_GAINS_PATH.with_name("tuned_robust.json")}


def tuned_path(space: str, gain_ranges: str = "standard") -> Path:
    """The packaged data file of a search space for the env's gain ranges: :data:`TUNED_PATHS` for
    ``"standard"``, ``<stem>_<gain_ranges>.json`` beside it otherwise (``tuned_robust_wide.json``).

    >>> tuned_path("robust", "wide").name
    'tuned_robust_wide.json'
    """
    from pdilc_gym.envs.features import gain_range_set

    if space not in TUNED_PATHS:
        raise ValueError(f"unknown tuned space {space!r}; valid: {', '.join(TUNED_PATHS)}")
    gain_range_set(gain_ranges)  # an unknown name raises
    base = TUNED_PATHS[space]
    return base if gain_ranges == "standard" else base.with_name(f"{base.stem}_{gain_ranges}.json")

#: The hand-written gain schedule of the ``schedule`` baseline: ``(first trial, gains)`` phases,
#: each in force from its first trial until the next phase (trial 1 is the first learning trial,
#: i.e. the first ``step``). Per axis (x and y alike) ``kp, ki, kd``; for CCILC also ``kp_c, kd_c``.
#: High gains while the error is large, then lower ones so the noise and the non-converging
#: high-frequency content are amplified less once most of the error is gone.
SCHEDULE: tuple[tuple[int, dict[str, float]], ...] = (
    (1, dict(kp=3.0, ki=0.2, kd=0.0, kp_c=2.0, kd_c=1.0)),
    (6, dict(kp=1.5, ki=0.1, kd=0.0, kp_c=1.0, kd_c=0.5)),
    (13, dict(kp=0.8, ki=0.05, kd=0.0, kp_c=0.5, kd_c=0.25)),
)


class UnsupportedLawError(ValueError):
    """The policy does not apply to the environment's law (the scorer lists such pairs as n/a)."""


# ---------------------------------------------------------------------------- base classes
class BaselinePolicy:
    """A policy for one environment with the SB3 ``predict`` signature.

    Subclasses set :attr:`name`, :attr:`laws` and implement :meth:`gains`.

    Parameters
    ----------
    env : gymnasium.Env
        The environment the policy acts on (its configuration is read once, here).
    """

    #: Registry name.
    name: str = ""
    #: Laws the policy applies to.
    laws: tuple[str, ...] = LAWS
    #: One line for reports.
    description: str = ""
    #: The env's ``action_set`` the policy needs (None: any); the scorer makes its envs with it unless
    #: the user sets ``action_set`` explicitly.
    action_set: str | None = None

    def __init__(self, env) -> None:
        self.settings = env_settings(env)
        if self.settings.law not in self.laws:
            raise UnsupportedLawError(
                f"policy {self.name!r} supports law(s) {', '.join(self.laws)}, not {self.settings.law!r}"
            )
        self._actions: dict[int, np.ndarray] = {}

    # ------------------------------------------------------------------ gains
    def gains(self, trial: int) -> dict[str, float]:
        """The gains (every gain of the env's law, by name) of the update that produces ``trial``.

        ``trial`` counts from 1 (the first ``step`` after ``reset``) to ``max_trials``.
        """
        raise NotImplementedError

    def action(self, trial: int) -> np.ndarray:
        """The action (float32) for ``trial``, through the env's ``gains_to_action``."""
        a = self._actions.get(trial)
        if a is None:
            a = np.asarray(self.settings.gains_to_action(self.gains(trial)), dtype=np.float32)
            self._actions[trial] = a
        return a.copy()

    # ------------------------------------------------------------------ SB3 interface
    def next_trial(self, observation: np.ndarray) -> np.ndarray:
        """Index of the trial the next action produces, from the observation's ``trial_fraction``."""
        obs = np.asarray(observation, dtype=np.float64)
        idx = self.settings.trial_fraction_index
        if idx is None:
            return np.ones(obs.shape[:-1], dtype=int)
        done = np.rint(obs[..., idx] * self.settings.max_trials).astype(int)
        return np.clip(done + 1, 1, None)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3's ``predict``: one observation (D,) to one action, or a batch (n, D) to (n, A).

        ``state`` is returned unchanged (these policies are not recurrent) and ``episode_start``
        and ``deterministic`` are accepted for compatibility (all baselines are deterministic).
        """
        obs = np.asarray(observation)
        if obs.ndim not in (1, 2):
            raise ValueError(f"observation must have shape (D,) or (n, D), got {obs.shape}")
        trials = np.atleast_1d(self.next_trial(obs))
        actions = np.stack([self.action(int(t)) for t in trials])
        return (actions if obs.ndim == 2 else actions[0]), state

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, law={self.settings.law!r}, contour={self.settings.contour!r})"


class FixedGainPolicy(BaselinePolicy):
    """The same gains in every trial; subclasses implement :meth:`fixed_gains`."""

    def fixed_gains(self) -> dict[str, float]:
        raise NotImplementedError

    def gains(self, trial: int) -> dict[str, float]:
        return dict(self.fixed_gains())


def _axis_gains(law: str, kp: float, ki: float, kd: float, kp_c: float = 0.0, kd_c: float = 0.0) -> dict[str, float]:
    g = dict(kp_x=kp, ki_x=ki, kd_x=kd, kp_y=kp, ki_y=ki, kd_y=kd)
    if law == "ccilc":
        g.update(kp_c=kp_c, kd_c=kd_c)
    return {k: float(v) for k, v in g.items()}


def _row_contour(contour: str) -> str:
    """The contour whose Table 1 / tuned row applies: itself for the paper's, else the sector."""
    return contour if contour in PAPER_GAINS else "sector"


# ---------------------------------------------------------------------------- the baselines
class PIDOnlyPolicy(FixedGainPolicy):
    name = "pid-only"
    description = "all learning gains zero (PID feedback alone, no learning)"

    def fixed_gains(self) -> dict[str, float]:
        return {n: 0.0 for n in gain_names(self.settings.law)}


class PaperPolicy(FixedGainPolicy):
    """Table 1's gains for the env's contour (the sector's row for other contours)."""

    law: str = "pdilc"

    def fixed_gains(self) -> dict[str, float]:
        return dict(PAPER_GAINS[_row_contour(self.settings.contour)][self.law])


class PaperPDILC(PaperPolicy):
    name = "paper-pdilc"
    law = "pdilc"
    laws = ("pdilc",)
    description = "Table 1 PDILC gains (position-domain slave)"


class PaperCCILC(PaperPolicy):
    name = "paper-ccilc"
    law = "ccilc"
    laws = ("ccilc",)
    description = "Table 1 CCILC gains (individual-axis + cross-coupled)"


class PaperTDILC(PaperPolicy):
    name = "paper-tdilc"
    law = "tdilc"
    laws = ("tdilc",)
    description = "Table 1 PDILC P, I, D as individual-axis time-domain ILC"


def tune_command(space: str | None = "fixed", gain_ranges: str = "standard") -> str:
    """The command that regenerates the packaged data of a search space (:func:`tuned_path`).

    >>> tune_command("robust", "wide")
    'python -m pdilc_gym.baselines.tune --space robust --gain-ranges wide'
    """
    return ("python -m pdilc_gym.baselines.tune" + ("" if space in (None, "fixed") else f" --space {space}")
            + ("" if gain_ranges == "standard" else f" --gain-ranges {gain_ranges}"))


def load_tuned_gains(path: str | os.PathLike | None = None) -> dict:
    """The JSON document written by :mod:`pdilc_gym.baselines.tune` (default :data:`TUNED_GAINS_PATH`)."""
    p = Path(path) if path is not None else TUNED_GAINS_PATH
    if not p.is_file():
        from pdilc_gym.envs.features import GAIN_RANGE_SETS

        space, ranges = next(((k, r) for k in TUNED_PATHS for r in GAIN_RANGE_SETS if tuned_path(k, r) == p),
                             (None, "standard"))
        raise FileNotFoundError(f"tuned data not found at {p}; regenerate it with `{tune_command(space, ranges)}`")
    with open(p, encoding="utf-8") as fh:
        return json.load(fh)


def load_tuned(space: str = "fixed", files: Sequence[str | os.PathLike] = (),
               gain_ranges: str = "standard") -> tuple[dict, Path]:
    """The data document of a search space of :mod:`pdilc_gym.baselines.tune`, and its path.

    The first of ``files`` whose ``space`` (``fixed`` for ``tuned_gains.json`` files, which have
    none) is ``space`` and whose ``gain_ranges`` (``standard`` when absent) is ``gain_ranges``;
    else the packaged file :func:`tuned_path` ``(space, gain_ranges)``.
    A file of ``space`` on other gain ranges is refused (``ValueError``) rather than passed over for the
    packaged file: its setting would not be the one scored.
    """
    path = tuned_path(space, gain_ranges)  # checks both names
    other = None
    for f in files:
        doc = load_tuned_gains(f)
        if doc.get("space", "fixed") == space:
            if doc.get("gain_ranges", "standard") == gain_ranges:
                return doc, Path(f)
            other = other or (f, doc.get("gain_ranges", "standard"))
    if other is not None:
        raise ValueError(f"tuned data {other[0]} holds the {space!r} search on the {other[1]!r} gain ranges, but the env "
                         f"maps actions onto the {gain_ranges!r} ones; score it with gain_ranges={other[1]!r} "
                         f"(--gain-ranges {other[1]}) or give a file tuned on the {gain_ranges!r} ranges")
    return load_tuned_gains(path), path


class TunedFixedPolicy(FixedGainPolicy):
    name = "tuned-fixed"
    description = "best fixed gains of the documented optuna search (baselines/data/tuned_gains.json)"
    #: The search space of :mod:`pdilc_gym.baselines.tune` whose data the policy reads.
    space = "fixed"

    def __init__(self, env, tuned: Sequence[str | os.PathLike] = ()) -> None:
        super().__init__(env)
        self.tuned_files = tuple(tuned)
        self._entry_cache: tuple[dict, Path] | None = None
        self._tuned = load_tuned(self.space, self.tuned_files, self.settings.gain_ranges)  # other ranges: refused now

    def entry(self) -> tuple[dict, Path]:
        """The data entry of the env's (contour, law), and the file it came from."""
        if self._entry_cache is None:
            doc, path = self._tuned
            contour = _row_contour(self.settings.contour)
            try:
                entry = doc["results"][contour][self.settings.law]
            except KeyError:
                raise KeyError(f"{path} has no entry for contour {contour!r} and law {self.settings.law!r}; "
                               f"rerun `python -m pdilc_gym.baselines.tune`") from None
            self._entry_cache = (entry, path)
        return self._entry_cache

    def fixed_gains(self) -> dict[str, float]:
        entry, _ = self.entry()
        return {n: float(entry["gains"][n]) for n in gain_names(self.settings.law)}


class UnsupportedActionSetError(ValueError):
    """The env's action space cannot express what the policy sets (e.g. the lead with ``action_set="gains"``)."""


class TunedExtendedPolicy(TunedFixedPolicy):
    """Tuned gains, lead and Q cutoff (:mod:`pdilc_gym.baselines.tune` ``--space extended``), as one fixed action."""

    name = "tuned-extended"
    description = ("best fixed gains, lead and Q cutoff of the documented optuna search, nominal stage "
                   "(baselines/data/tuned_extended.json); needs action_set='gains+filter'")
    space = "extended"
    action_set = "gains+filter"

    def __init__(self, env, tuned: Sequence[str | os.PathLike] = ()) -> None:
        super().__init__(env, tuned)
        if not {"lead", "q_cutoff_hz"} <= set(self.settings.action_names):
            raise UnsupportedActionSetError(
                f"policy {self.name!r} sets the learning lead and the Q cutoff, which the env's action space "
                f"({self.settings.action_set!r}: {', '.join(self.settings.action_names) or 'unknown'}) does not "
                "have; make the env with action_set='gains+filter'"
            )
        self.action(1)  # refuse an unrepresentable setting now, not in the middle of an episode

    def fixed_gains(self) -> dict[str, float]:
        entry, _ = self.entry()
        return dict(super().fixed_gains(), lead=int(entry["lead"]), q_cutoff_hz=float(entry["q_cutoff_hz"]))

    def action(self, trial: int) -> np.ndarray:
        """The action through the env's ``gains_to_action``; refused if it does not give back the setting."""
        entry, path = self.entry()
        lead, cut = int(entry["lead"]), float(entry["q_cutoff_hz"])
        what = (f"policy {self.name!r}: the tuned setting (lead {lead} samples, Q cutoff {cut:g} Hz, from {path}) "
                "cannot be represented by this env's action space")
        try:
            a = super().action(trial)
        except ValueError as exc:
            raise UnsupportedActionSetError(f"{what}: {exc}. Nothing is clamped; the gains+filter action set "
                                            "must span lead 0-300 samples and a continuous cutoff") from exc
        if self.settings.action_to_gains is not None:
            back = self.settings.action_to_gains(a)
            if int(back["lead"]) != lead or not math.isclose(float(back["q_cutoff_hz"]), cut, rel_tol=1e-3):
                raise UnsupportedActionSetError(f"{what}: the action maps back to lead {back['lead']}, cutoff "
                                                f"{back['q_cutoff_hz']:g} Hz. Nothing is clamped")
        return a


class TunedRobustPolicy(TunedExtendedPolicy):
    """Tuned gains, lead and Q cutoff for the mean over perturbed stages (``--space robust``)."""

    name = "tuned-robust"
    description = ("best fixed gains, lead and Q cutoff for the mean final RMS over 5 perturbed stages "
                   "(baselines/data/tuned_robust.json); needs action_set='gains+filter'")
    space = "robust"


class SchedulePolicy(BaselinePolicy):
    name = "schedule"
    description = "hand-written schedule: kp 3.0 (trials 1-5), 1.5 (6-12), 0.8 (13+)"

    def gains(self, trial: int) -> dict[str, float]:
        phase = SCHEDULE[0][1]
        for first, g in SCHEDULE:
            if trial >= first:
                phase = g
        return _axis_gains(self.settings.law, phase["kp"], phase["ki"], phase["kd"], phase["kp_c"], phase["kd_c"])


# ---------------------------------------------------------------------------- registry
#: The baseline classes by name, in report order.
POLICIES: dict[str, type[BaselinePolicy]] = {
    cls.name: cls for cls in (PIDOnlyPolicy, PaperPDILC, PaperCCILC, PaperTDILC, TunedFixedPolicy, SchedulePolicy,
                              TunedExtendedPolicy, TunedRobustPolicy)
}

#: The names of the default baselines (the scorer's default ``--policies``): the paper's action space, then the
#: tuned settings of the extended space (scored in envs made with ``action_set="gains+filter"``).
BASELINES: tuple[str, ...] = ("pid-only", "paper-pdilc", "paper-ccilc", "paper-tdilc", "tuned-fixed", "schedule",
                              "tuned-extended", "tuned-robust")
#: Every built-in baseline (:data:`BASELINES` and those that need ``action_set="gains+filter"``).
BUILTIN: tuple[str, ...] = tuple(POLICIES)


def register_policy(cls: type[BaselinePolicy], name: str | None = None) -> None:
    """Add a policy class to :data:`POLICIES` (tests and extensions)."""
    POLICIES[name or cls.name] = cls


def supported_laws(name: str) -> tuple[str, ...]:
    """The laws a policy name applies to (every law for a model file)."""
    if name in POLICIES:
        return tuple(POLICIES[name].laws)
    if is_model_path(name):
        return LAWS
    raise ValueError(_unknown(name))


def _unknown(name: str) -> str:
    return f"unknown policy {name!r}; valid: {', '.join(POLICIES)}, or a path to an SB3 model .zip"


def make_policy(name: str, env, tuned: Sequence[str | os.PathLike] = (),
                trust_model: bool = False) -> BaselinePolicy | SB3Policy:
    """Build the policy ``name`` (a baseline or a model path) for ``env``.

    ``tuned``: data files of :mod:`pdilc_gym.baselines.tune` replacing the packaged ones (``tuned-*`` only);
    ``trust_model``: load a model's ``.zip`` and ``vecnormalize.pkl`` with full unpickling (runs code from them);
    by default neither is unpickled (:mod:`pdilc_gym.baselines.model_loading`).

    Raises
    ------
    ValueError
        Unknown name (the message lists the valid ones).
    UnsupportedLawError
        The baseline does not apply to the env's law.
    UnsupportedActionSetError
        The env's action space cannot express the baseline's setting (``tuned-extended`` / ``-robust``).
    UnsafeFileError
        A model's ``vecnormalize.pkl`` cannot be read without running code from it.
    """
    if name in POLICIES:
        cls = POLICIES[name]
        return cls(env, tuned=tuple(tuned)) if issubclass(cls, TunedFixedPolicy) else cls(env)
    if is_model_path(name):
        return SB3Policy(name, env, trust_model=trust_model)
    raise ValueError(_unknown(name))

