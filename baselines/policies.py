"""Baseline policies for ``PDILCStage-v0``: fixed and scheduled learning gains, and trained SB3 models.

Every policy acts only through the environment's action space (``Box(-1, 1)`` float32, the gains
of :class:`pdilc_gym.envs.features.ActionMap`) and exposes Stable-Baselines3's one policy
interface,

``predict(observation, state=None, episode_start=None, deterministic=True) -> (action, state)``,

so the scorer (:mod:`baselines.score`) treats baselines and trained agents alike. A policy is built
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
                                  :mod:`baselines.tune`, stored in ``baselines/data/tuned_gains.json``
schedule      pdilc ccilc tdilc   :data:`SCHEDULE`: high gains early, lower later (hand-written)
============  ==================  =====================================================================

Contours without a row of their own (anything but ``sector`` and ``parabola``, e.g. a user's CSV
contour) use the **sector's** row, for the paper gains (as :func:`pdilc_gym.ilc.resolve_gains`)
and for the tuned gains alike.

A path to a Stable-Baselines3 ``.zip`` (PPO, SAC, TD3 or A2C, detected from the file; force one
with ``ppo:path.zip``) is a policy too. Its law and contour are those of the environment it is
scored on; its action space must match that environment's (:func:`model_laws`: a 6-component
model applies to ``pdilc`` and ``tdilc``, an 8-component one to ``ccilc``; the scorer lists the
other laws as n/a).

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
import os
import zipfile
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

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
    "detect_sb3_algo",
    "model_action_shape",
    "model_laws",
]

#: Where :mod:`baselines.tune` writes, and ``tuned-fixed`` reads, the tuned gains.
TUNED_GAINS_PATH = Path(__file__).resolve().parent / "data" / "tuned_gains.json"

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


# ---------------------------------------------------------------------------- env configuration
class EnvSettings:
    """What a policy may know about its environment: configuration only, no state.

    Attributes
    ----------
    law : str
    contour : str
        The contour's name.
    max_trials : int
    action_set : str
    gains_to_action : callable
        The env's documented mapping from a gain dict to an action.
    action_shape : tuple
    trial_fraction_index : int or None
        Index of ``trial_fraction`` in the observation (None if the env has no such component).
    """

    def __init__(self, law: str, contour: str, max_trials: int, action_set: str,
                 gains_to_action: Callable[[Mapping[str, float]], np.ndarray], action_shape: tuple,
                 trial_fraction_index: int | None) -> None:
        self.law = law
        self.contour = contour
        self.max_trials = int(max_trials)
        self.action_set = action_set
        self.gains_to_action = gains_to_action
        self.action_shape = tuple(action_shape)
        self.trial_fraction_index = trial_fraction_index


def env_settings(env) -> EnvSettings:
    """Read the configuration of a ``PDILCStage-v0`` environment (wrapped or not)."""
    base = getattr(env, "unwrapped", env)
    cfg = getattr(base, "config", None)
    kwargs = dict(getattr(getattr(base, "spec", None), "kwargs", None) or {})

    def get(name, default):
        if cfg is not None and hasattr(cfg, name):
            return getattr(cfg, name)
        return kwargs.get(name, default)

    law = get("law", "pdilc")
    contour = get("contour", "sector")
    contour_name = contour if isinstance(contour, str) else getattr(contour, "name", str(contour))
    names = getattr(base, "observation_names", None)
    if names is None:
        names = getattr(getattr(base, "_features", None), "names", None)
    if names is not None:
        names = list(names)
        tf_index = names.index("trial_fraction") if "trial_fraction" in names else None
    else:
        tf_index = 0
    return EnvSettings(law=law, contour=contour_name, max_trials=get("max_trials", 20),
                       action_set=get("action_set", "gains"), gains_to_action=base.gains_to_action,
                       action_shape=env.action_space.shape, trial_fraction_index=tf_index)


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


def load_tuned_gains(path: str | os.PathLike | None = None) -> dict:
    """The JSON document written by :mod:`baselines.tune` (default :data:`TUNED_GAINS_PATH`)."""
    p = Path(path) if path is not None else TUNED_GAINS_PATH
    if not p.is_file():
        raise FileNotFoundError(
            f"tuned gains not found at {p}; regenerate them with "
            f"`python -m baselines.tune --out baselines/data/tuned_gains.json`"
        )
    with open(p) as fh:
        return json.load(fh)


class TunedFixedPolicy(FixedGainPolicy):
    name = "tuned-fixed"
    description = "best fixed gains of the documented optuna search (baselines/data/tuned_gains.json)"

    def fixed_gains(self) -> dict[str, float]:
        doc = load_tuned_gains()
        contour = _row_contour(self.settings.contour)
        try:
            entry = doc["results"][contour][self.settings.law]
        except KeyError:
            raise KeyError(f"{TUNED_GAINS_PATH} has no entry for contour {contour!r} and law "
                           f"{self.settings.law!r}; rerun `python -m baselines.tune`") from None
        return {n: float(entry["gains"][n]) for n in gain_names(self.settings.law)}


class SchedulePolicy(BaselinePolicy):
    name = "schedule"
    description = "hand-written schedule: kp 3.0 (trials 1-5), 1.5 (6-12), 0.8 (13+)"

    def gains(self, trial: int) -> dict[str, float]:
        phase = SCHEDULE[0][1]
        for first, g in SCHEDULE:
            if trial >= first:
                phase = g
        return _axis_gains(self.settings.law, phase["kp"], phase["ki"], phase["kd"], phase["kp_c"], phase["kd_c"])


# ---------------------------------------------------------------------------- trained models
#: SB3 algorithms a model file may hold.
SB3_ALGOS = ("ppo", "sac", "td3", "a2c")


def is_model_path(name: str) -> bool:
    """True when ``name`` names a model file (``*.zip``, optionally ``algo:`` prefixed)."""
    algo, _, rest = name.partition(":")
    path = rest if algo.lower() in SB3_ALGOS and rest else name
    return path.endswith(".zip") or os.path.isfile(path)


def _split_model_name(name: str) -> tuple[str | None, str]:
    algo, _, rest = name.partition(":")
    if algo.lower() in SB3_ALGOS and rest:
        return algo.lower(), rest
    return None, name


def detect_sb3_algo(path: str | os.PathLike) -> str:
    """The algorithm of an SB3 ``.zip``, from the saved ``data`` (policy class and hyper-parameters)."""
    with zipfile.ZipFile(path) as zf:
        data = json.loads(zf.read("data").decode())
    module = str(data.get("policy_class", {}).get("__module__", "")) if isinstance(data.get("policy_class"), dict) else ""
    for algo in ("sac", "td3"):
        if f".{algo}." in module:
            return algo
    if "policy_delay" in data or "target_policy_noise" in data:
        return "td3"
    if "target_entropy" in data or "ent_coef_optimizer" in data:
        return "sac"
    if "clip_range" in data or "n_epochs" in data:
        return "ppo"
    return "a2c"


def model_action_shape(path: str) -> tuple[int, ...] | None:
    """The action-space shape saved in an SB3 ``.zip`` (read from its ``data`` without unpickling)."""
    _, file = _split_model_name(path)
    try:
        with zipfile.ZipFile(file) as zf:
            data = json.loads(zf.read("data").decode())
        return tuple(int(n) for n in data["action_space"]["_shape"])
    except (OSError, KeyError, TypeError, ValueError, zipfile.BadZipFile):
        return None


def model_laws(path: str, action_set: str = "gains") -> tuple[str, ...]:
    """The laws whose action space has the shape of the model's (every law if it cannot be read)."""
    shape = model_action_shape(path)
    if shape is None:
        return LAWS
    extra = 2 if action_set == "gains+filter" else 0
    return tuple(law for law in LAWS if shape == (len(gain_names(law)) + extra,))


class SB3Policy:
    """A trained Stable-Baselines3 model as a policy (its ``predict`` is the model's).

    Parameters
    ----------
    path : str
        The model ``.zip`` (``algo:path.zip`` forces the algorithm).
    env : gymnasium.Env
        The environment it is scored on (law and contour come from it); the action spaces must
        have the same shape.
    """

    laws = LAWS
    description = "trained Stable-Baselines3 model"

    def __init__(self, path: str, env) -> None:
        algo, file = _split_model_name(path)
        if not os.path.isfile(file):
            raise FileNotFoundError(f"model file not found: {file!r}")
        import stable_baselines3 as sb3

        algo = algo or detect_sb3_algo(file)
        cls = getattr(sb3, algo.upper())
        self.model = cls.load(file, device="cpu")
        self.name = path
        self.algo = algo
        self.settings = env_settings(env)
        shape = tuple(self.model.action_space.shape)
        if shape != self.settings.action_shape:
            raise ValueError(
                f"model {file!r} acts in a space of shape {shape}, the environment (law "
                f"{self.settings.law!r}, action_set {self.settings.action_set!r}) in {self.settings.action_shape}"
            )

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.model.predict(observation, state=state, episode_start=episode_start, deterministic=deterministic)


# ---------------------------------------------------------------------------- registry
#: The baseline classes by name, in report order.
POLICIES: dict[str, type[BaselinePolicy]] = {
    cls.name: cls for cls in (PIDOnlyPolicy, PaperPDILC, PaperCCILC, PaperTDILC, TunedFixedPolicy, SchedulePolicy)
}

#: The names of the built-in baselines (the scorer's default ``--policies``).
BASELINES: tuple[str, ...] = tuple(POLICIES)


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


def make_policy(name: str, env) -> BaselinePolicy | SB3Policy:
    """Build the policy ``name`` (a baseline or a model path) for ``env``.

    Raises
    ------
    ValueError
        Unknown name (the message lists the valid ones).
    UnsupportedLawError
        The baseline does not apply to the env's law.
    """
    if name in POLICIES:
        return POLICIES[name](env)
    if is_model_path(name):
        return SB3Policy(name, env)
    raise ValueError(_unknown(name))
