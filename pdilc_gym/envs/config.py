"""Configuration of the pdilc-gym environments: one frozen dataclass, strict about unknown keys.

Every keyword argument of ``gym.make("PDILCStage-v0", ...)`` (and of ``PDILCGainTuning-v0`` and
``gym.make_vec``) except ``render_mode`` is a field of :class:`EnvConfig`. The stage's own
parameters (sensor, noise, saturation, plant spread) take their defaults from
:class:`pdilc_gym.stage.StageConfig`, so each physical default lives in one place.

>>> from pdilc_gym.envs.config import EnvConfig, default_config
>>> default_config()["max_trials"]
20
>>> EnvConfig(law="ccilc").gain_names[-2:]
('kp_c', 'kd_c')
>>> EnvConfig.from_kwargs(max_trial=5)  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
TypeError: EnvConfig.__init__() got an unexpected keyword argument 'max_trial'; valid: action_set, contour, ...

Unknown keywords raise ``TypeError`` in Python's own wording (``... got an unexpected keyword
argument 'name'``), so clients that probe optional keywords and retry without them (torchrl's
``GymEnv`` passes ``frameskip``) recognise it; the valid names follow.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pdilc_gym._checks import is_int, is_real
from pdilc_gym.contours import PROCEDURAL_FAMILIES, SPLITS, Contour
from pdilc_gym.contours.catalog import FAMILIES, pdilc_hint, random_family
from pdilc_gym.divergence import DIVERGENCE_FACTOR
from pdilc_gym.envs.features import GAIN_RANGE_SETS, LEAD_MAX_SAMPLES
from pdilc_gym.envs.rules import REWARD_IS_LOG_IMPROVEMENT, REWARDS
from pdilc_gym.laws import DEFAULT_LEAD_SAMPLES, LearningLaw, gain_names, law_class, law_names
from pdilc_gym.laws.base import check_coupling
from pdilc_gym.qfilters import DEFAULT_Q_CUTOFF_HZ, DEFAULT_Q_ORDER, Q_FILTER_KINDS, QFilter
from pdilc_gym.stage import StageConfig

__all__ = ["EnvConfig", "default_config", "random_family", "REWARDS", "ACTION_SETS", "END_OF_RUN_MODES", "MAX_LEAD_SAMPLES",
           "FOCUS_MAX_DRAWS", "TRAIN_DRAW_OPTIONS", "check_one_shot"]

#: Valid ``action_set`` values.
ACTION_SETS = ("gains", "gains+filter")
#: Valid ``end_of_run`` values: how the last trial of the budget ends the episode.
END_OF_RUN_MODES = ("terminate", "truncate")
#: Largest learning lead [samples] (1.5 s at the stage's 5 ms): the action's bound,
#: :data:`pdilc_gym.envs.features.LEAD_MAX_SAMPLES`. The core checks its own bound as well.
MAX_LEAD_SAMPLES = LEAD_MAX_SAMPLES

#: Most draws of one member's contour and plant in one reset with ``focus_axis_ratio`` (the last is kept).
FOCUS_MAX_DRAWS = 32
#: The options that only reshape the train split's draws: an env on another split or contour leaves them out.
TRAIN_DRAW_OPTIONS = ("focus_axis_ratio", "focus_keep")

_STAGE = StageConfig()


#: The action components that ``action_set="gains+filter"`` adds after the law's gains.
FILTER_ACTION_NAMES = ("q_cutoff_hz", "lead")

@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines an environment instance (frozen).

    Parameters
    ----------
    contour : str or Contour
        Reference contour: a name of :data:`pdilc_gym.contours.CONTOURS`, a fixed procedural
        contour such as ``"test/smooth/007"``, ``"random"`` or ``"random:<family>"`` (a new
        procedural contour at every reset, drawn from the env's ``np_random``, see
        ``contour_split``), or a Contour object sampled at the stage's ``ts_s``. Default
        ``"sector"``.
    contour_split : str
        The split a ``"random"`` contour is drawn from (:data:`pdilc_gym.contours.SPLITS`):
        ``"train"`` (default) draws a new geometry at every reset, never one of the fixed lists';
        ``"validation"`` and ``"test"`` draw a member of the fixed list uniformly (from the
        env's generator, so a seed reproduces the sequence). Other values than ``"train"`` need
        a ``"random"`` contour.
    law : str
        Learning law: ``"pdilc"`` (default), ``"ccilc"`` or ``"tdilc"``.
    max_trials : int
        Learning trials per episode after trial 0 (the one trial budget; the episode ends after
        exactly this many steps, see ``end_of_run``). Default 20.
    q_filter : str
        Q-filter kind: ``"butter"`` (default, zero-phase Butterworth), ``"none"``,
        ``"paper-eq17"``, ``"paper-eq17-dc"``.
    q_cutoff_hz : float
        Butterworth cutoff [Hz] (``q_filter="butter"``); default
        :data:`~pdilc_gym.qfilters.DEFAULT_Q_CUTOFF_HZ`. With ``action_set="gains+filter"`` the
        agent chooses the cutoff and this value is only the one reported before the first step.
    q_order : int
        Butterworth order, 1 to 8. Default 3.
    lead : int
        Learning lead lambda [samples], 0 to :data:`MAX_LEAD_SAMPLES`. Default 1 (the plant's
        relative degree). With ``action_set="gains+filter"`` the agent chooses the lead.
    encoder_resolution_um : float
        Encoder quantisation step [µm]; 0 is an ideal sensor (default).
    noise_std_um : float
        Measurement noise standard deviation [µm]; default 0.
    saturation_v : float or None
        Actuator limit [V]; None (default) is no limit.
    plant_perturbation : float
        Relative plant spread drawn at each reset (:meth:`pdilc_gym.stage.Stage.draw_plant`);
        0 (default) is the nominal plant.
    reward : str
        ``"log_improvement"`` (default) or ``"neg_log_rms"``.
    action_set : str
        ``"gains"`` (default) or ``"gains+filter"`` (adds the Q cutoff and the lead; needs
        ``q_filter="butter"``).
    divergence_factor : float
        The episode terminates as diverged when the contour RMS exceeds this multiple of trial
        0's (or anything is non-finite). Default 10; must be > 1.
    divergence_penalty : float
        Extra return a diverged episode loses beyond the default rule (:attr:`diverged_return`):
        0 (default) keeps a diverged run just below every run that ends no worse than trial 0; a
        larger value makes the cliff costlier than any gain from playing near it (a training
        setting; the scorer's numbers never depend on rewards). Must be >= 0.
    coupling : str
        CCILC coupling gains, ``"tangent"`` (default, Koren) or ``"circular"`` (Koren and Lo).
    gain_ranges : str
        The action ranges of the learning gains, a name of
        :data:`pdilc_gym.envs.features.GAIN_RANGE_SETS`: ``"standard"`` (default; kp to 3.2) or
        ``"wide"`` (kp to 6.4, the ``PDILCBench-v1`` preset). Only the action -> gain mapping changes.
    observe_scale : bool
        Append ``log_rms0_um`` (the log of trial 0's contour RMS in µm) to the observation: the
        absolute scale of the run, which the scale-free features leave out, while the first trials'
        transient is about the same size in µm on every contour and the divergence rule is relative
        to trial 0. Default False; ``PDILCBench-v1`` and ``-v2`` set it.
    observe_axis_scale : bool
        Append ``log_axis_rms0_um_x`` and ``_y`` (the logs of trial 0's axis RMS in µm) to the
        observation, after ``log_rms0_um`` if that is on. The first learning update is driven by
        the axis errors, 2.2 to 20 times the contour error at trial 0 (the larger axis; median 4.2 on
        the test split), so with ``log_rms0_um`` they give the size of the first trials' transient
        relative to trial 0's contour RMS: on the test split ``log(|axis RMS_0| / RMS_0)`` follows the
        peak RMS ratio of the ``PDILCBench-v1`` agent (correlation 0.80) more closely than
        ``log_rms0_um`` alone (-0.63). (Measured on the test split after the v1 agents diverged on two of its
        contours: the design looked at the test split, docs/DECISIONS.md D11.) Default False; ``PDILCBench-v2`` sets it.
    focus_axis_ratio : float
        A training-distribution option (0, the default, is off): a ``"random"`` train contour whose
        trial 0 has ``|axis RMS_0| / RMS_0`` (the norm of the two axes' RMS over the contour RMS)
        below this value is kept only with probability ``focus_keep``; otherwise the contour and
        the plant are drawn again from the env's ``np_random`` (at most :data:`FOCUS_MAX_DRAWS`
        draws per reset, then the last is kept). The first learning update is driven by the axis
        errors, so a high ratio is a contour whose first trials run towards the divergence rule;
        they are about 1.3 % of the train draws at ratio 20 (4 % at 12). Needs ``contour="random..."`` and
        ``contour_split="train"``: validation and test draws are never reshaped. Must be >= 0.
    focus_keep : float
        The probability of keeping a draw below ``focus_axis_ratio``, in (0, 1]; default 0.25.
    end_of_run : str
        How the step that completes the trial budget ends the episode: ``"terminate"``
        (default) sets ``terminated=True``: the task is a fixed budget of ``max_trials`` trials
        scored at the last one, the observation carries ``trial_fraction``, and nothing follows
        the last trial, so there is no value to bootstrap. ``"truncate"`` sets
        ``truncated=True`` instead, for users who treat the budget as a time limit of an
        otherwise endless run (value functions then bootstrap past it).
    """

    contour: Any = "sector"                                       # name or Contour
    contour_split: str = "train"                                  # SPLITS, for contour="random..."
    law: str = "pdilc"                                            # pdilc | ccilc | tdilc
    max_trials: int = 20                                          # [trials] after trial 0
    q_filter: str = "butter"                                      # Q_FILTER_KINDS
    q_cutoff_hz: float = DEFAULT_Q_CUTOFF_HZ                      # [Hz]
    q_order: int = DEFAULT_Q_ORDER                                # [-] Butterworth order
    lead: int = DEFAULT_LEAD_SAMPLES                              # [samples]
    encoder_resolution_um: float = _STAGE.encoder_resolution_um   # [µm], 0 = ideal
    noise_std_um: float = _STAGE.noise_std_um                     # [µm]
    saturation_v: float | None = _STAGE.saturation_v              # [V], None = no limit
    plant_perturbation: float = _STAGE.plant_perturbation         # [-] relative spread
    reward: str = "log_improvement"                               # REWARDS
    action_set: str = "gains"                                     # ACTION_SETS
    divergence_factor: float = DIVERGENCE_FACTOR                  # [-] x trial 0's RMS
    divergence_penalty: float = 0.0                               # [-] extra return lost by a diverged run
    coupling: str = "tangent"                                     # CCILC coupling gains
    end_of_run: str = "terminate"                                 # END_OF_RUN_MODES
    focus_axis_ratio: float = 0.0                                 # [-] thin train draws below this ratio; 0 = off
    focus_keep: float = 0.25                                      # [-] probability of keeping such a draw
    gain_ranges: str = "standard"                                 # GAIN_RANGE_SETS
    observe_scale: bool = False                                   # append log_rms0_um
    observe_axis_scale: bool = False                              # append log_axis_rms0_um_x, _y

    def _check_choices(self) -> None:
        """Each option with a fixed set of values names the valid ones."""
        for name, valid in (("law", law_names()), ("q_filter", Q_FILTER_KINDS), ("reward", REWARDS),
                            ("action_set", ACTION_SETS), ("coupling", ("tangent", "circular")),
                            ("end_of_run", END_OF_RUN_MODES), ("gain_ranges", tuple(GAIN_RANGE_SETS))):
            value = getattr(self, name)
            if not isinstance(value, str) or value not in valid:
                raise ValueError(f"unknown {name} {value!r}; valid: {', '.join(valid)}")
        for name in ("observe_scale", "observe_axis_scale"):
            value = getattr(self, name)
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {value!r}")
            object.__setattr__(self, name, bool(value))

    def __post_init__(self) -> None:
        if not isinstance(self.contour, (str, Contour)):
            raise TypeError(f"contour must be a contour name (str) or a Contour, got {type(self.contour).__name__}")
        self._check_choices()
        self._check_random_contour()
        if not (is_int(self.max_trials) and self.max_trials >= 1):
            raise ValueError(f"max_trials must be a positive integer, got {self.max_trials!r}")
        object.__setattr__(self, "max_trials", int(self.max_trials))
        if not (is_int(self.q_order)):
            raise ValueError(f"q_order must be an integer from 1 to 8, got {self.q_order!r}")
        object.__setattr__(self, "q_order", int(self.q_order))
        if not (is_int(self.lead) and 0 <= self.lead <= MAX_LEAD_SAMPLES):
            raise ValueError(f"lead must be an integer number of samples from 0 to {MAX_LEAD_SAMPLES}, got {self.lead!r}")
        object.__setattr__(self, "lead", int(self.lead))
        for name in ("q_cutoff_hz", "encoder_resolution_um", "noise_std_um", "plant_perturbation", "divergence_factor",
                     "divergence_penalty", "focus_axis_ratio", "focus_keep"):
            value = getattr(self, name)
            if not is_real(value):
                raise TypeError(f"{name} must be a number, got {type(value).__name__}")
            object.__setattr__(self, name, float(value))
        if self.saturation_v is not None:
            if not is_real(self.saturation_v):
                raise TypeError(f"saturation_v must be None or a number of volts, got {type(self.saturation_v).__name__}")
            object.__setattr__(self, "saturation_v", float(self.saturation_v))
        if self.action_set == "gains+filter" and self.q_filter != "butter":
            raise ValueError(
                f"action_set='gains+filter' chooses a Butterworth cutoff, so it needs q_filter='butter', "
                f"got q_filter={self.q_filter!r}"
            )
        check_coupling(self.law, self.coupling)
        if not (math.isfinite(self.divergence_factor) and self.divergence_factor > 1):
            raise ValueError(f"divergence_factor must be a finite number > 1, got {self.divergence_factor!r}")
        if not (math.isfinite(self.divergence_penalty) and self.divergence_penalty >= 0):
            raise ValueError(f"divergence_penalty must be a finite number >= 0, got {self.divergence_penalty!r}")
        self._check_focus()
        # the stage, the filter and the law validate their own parameters
        self.stage_config  # noqa: B018
        self.q_filter_spec.validate(_STAGE.ts_s)

    def _check_random_contour(self) -> None:
        if self.contour_split not in SPLITS:
            raise ValueError(f"unknown contour_split {self.contour_split!r}; valid: {', '.join(SPLITS)}")
        family = self.random_family
        if family is None:
            if self.contour_split != "train":
                raise ValueError(f"contour_split={self.contour_split!r} needs contour='random' or 'random:<family>', "
                                 f"got contour={self.contour_label!r}")
            return
        valid = ("any",) + PROCEDURAL_FAMILIES
        if family not in valid:
            raise ValueError(f"unknown procedural family in contour={self.contour!r}; valid: 'random' or "
                             f"{', '.join(f'random:{f}' for f in PROCEDURAL_FAMILIES)}")
        if law_class(self.law).uses_position_domain and not all(FAMILIES[f].function_of_x for f in self.random_families):
            raise ValueError(f"law {self.law} cannot use contour={self.contour!r}: y is not a function of x on every "
                             f"contour of it; {pdilc_hint()}")

    def _check_focus(self) -> None:
        if not (math.isfinite(self.focus_axis_ratio) and self.focus_axis_ratio >= 0):
            raise ValueError(f"focus_axis_ratio must be a finite number >= 0 (0 = off), got {self.focus_axis_ratio!r}")
        if not (0 < self.focus_keep <= 1):
            raise ValueError(f"focus_keep must be a probability in (0, 1], got {self.focus_keep!r}")
        if self.focus_axis_ratio > 0 and (self.random_family is None or self.contour_split != "train"):
            raise ValueError(
                f"focus_axis_ratio reshapes the train draws: it needs contour='random' or 'random:<family>' and "
                f"contour_split='train', got contour={self.contour_label!r}, contour_split={self.contour_split!r}")

    # ------------------------------------------------------------------ construction
    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """The valid keyword arguments, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_kwargs(cls, owner: str | None = None, /, **kwargs: Any) -> EnvConfig:
        """Defaults merged with ``kwargs``; unknown names raise ``TypeError`` listing the valid ones.

        The message is Python's own for an unexpected keyword of ``<owner>()`` (``owner``
        defaults to ``"EnvConfig.__init__"``; the environments pass ``"<their class>.__init__"``),
        then the other unknown names, if any, and the valid names.
        """
        valid = cls.field_names()
        unknown = [k for k in kwargs if k not in valid]
        if unknown:
            also = f" (also unknown: {', '.join(map(repr, unknown[1:]))})" if len(unknown) > 1 else ""
            raise TypeError(f"{owner or cls.__name__ + '.__init__'}() got an unexpected keyword argument {unknown[0]!r}"
                            f"{also}; valid: {', '.join(sorted(valid))}")
        return cls(**kwargs)

    def replace(self, **changes: Any) -> EnvConfig:
        """A copy with some fields changed (unknown names raise ``TypeError``)."""
        return EnvConfig.from_kwargs("EnvConfig.replace", **{**self.to_kwargs(), **changes})

    def to_kwargs(self) -> dict[str, Any]:
        """The fields as a dict (the ``gym.make`` keyword arguments)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    # ------------------------------------------------------------------ derived values
    @property
    def stage_config(self) -> StageConfig:
        """The :class:`~pdilc_gym.stage.StageConfig` of the simulated stage (paper plants and PID)."""
        return _STAGE.replace(
            encoder_resolution_um=self.encoder_resolution_um, noise_std_um=self.noise_std_um,
            saturation_v=self.saturation_v, plant_perturbation=self.plant_perturbation,
        )

    @property
    def q_filter_spec(self) -> QFilter:
        """The :class:`~pdilc_gym.qfilters.QFilter` of the learning update."""
        return QFilter(self.q_filter, self.q_cutoff_hz, self.q_order)

    @property
    def learning_law(self) -> LearningLaw:
        """The :class:`~pdilc_gym.laws.LearningLaw`."""
        return LearningLaw(self.law, coupling=self.coupling)

    @property
    def gain_names(self) -> tuple[str, ...]:
        """The law's gain names in action order."""
        return gain_names(self.law)

    @property
    def action_names(self) -> tuple[str, ...]:
        """Names of the action components (the gains, then ``q_cutoff_hz`` and ``lead``)."""
        extra = FILTER_ACTION_NAMES if self.action_set == "gains+filter" else ()
        return self.gain_names + extra

    @property
    def random_family(self) -> str | None:
        """For ``contour="random"`` ``"any"``, for ``"random:<family>"`` the family, else None."""
        return random_family(self.contour)

    @property
    def random_families(self) -> tuple[str, ...]:
        """The procedural families a ``"random..."`` contour draws from (empty for any other contour)."""
        family = self.random_family
        if family is None:
            return ()
        return PROCEDURAL_FAMILIES if family == "any" else (family,)

    @property
    def core_backend(self) -> str:
        """The core's backend: ``"numpy"`` when a random draw may give a contour the compiled
        kernels cannot run (a family whose ``FamilySpec.kernels`` is False; none of the built-in
        families since the splines have a kernel row), so that every member runs the same
        arithmetic whatever the others drew (the vector env then equals n single envs bit for
        bit); ``"auto"`` otherwise."""
        if all(FAMILIES[f].kernels for f in self.random_families):
            return "auto"
        return "numpy"

    @property
    def contour_label(self) -> str:
        """The contour's name (for infos and plots)."""
        return self.contour if isinstance(self.contour, str) else self.contour.name

    @property
    def episode_steps(self) -> int:
        """Steps of a full episode of ``PDILCStage-v0``: ``max_trials`` (what ``spec.max_episode_steps`` reports)."""
        return self.max_trials

    @property
    def log_divergence_factor(self) -> float:
        """ln(divergence_factor)."""
        return math.log(self.divergence_factor)

    @property
    def diverged_return(self) -> float:
        """The return of a diverged episode (the one rule of the divergence penalty): ``-(log f + 1)`` for
        ``log_improvement``, ``-(max_trials log f + 1)`` for ``neg_log_rms``, minus ``divergence_penalty``.
        Every episode that ends no worse than trial 0 returns more."""
        trials = 1 if REWARD_IS_LOG_IMPROVEMENT[self.reward] else self.max_trials
        return -(trials * self.log_divergence_factor + 1.0) - self.divergence_penalty


def default_config() -> dict[str, Any]:
    """The default keyword arguments of the environments, as a fresh dict."""
    return EnvConfig().to_kwargs()


def check_one_shot(cfg: EnvConfig) -> None:
    """Refuse options the one-shot env (``PDILCGainTuning-v0``) has no use for: its episode is one step, the
    whole run, which always terminates (``end_of_run="truncate"`` was accepted and changed nothing)."""
    if cfg.end_of_run != "terminate":
        raise ValueError(f"end_of_run={cfg.end_of_run!r}: the one-shot env's single step is the whole run and always "
                         "terminates; end_of_run is PDILCStage-v0's option")
