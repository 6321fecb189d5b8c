"""What a policy may know about its environment: configuration only, no state (a leaf of ``baselines``)."""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

__all__ = ["EnvSettings", "env_settings"]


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
    action_names : tuple of str
        The action's components (the gains, and with ``"gains+filter"`` ``q_cutoff_hz``, ``lead``).
    action_to_gains : callable or None
        The env's documented inverse mapping (action to a dict by name).
    gain_ranges : str
        The env's gain ranges (:data:`pdilc_gym.envs.features.GAIN_RANGE_SETS`), ``"standard"`` if it has none.
    """

    def __init__(self, law: str, contour: str, max_trials: int, action_set: str,
                 gains_to_action: Callable[[Mapping[str, float]], np.ndarray], action_shape: tuple,
                 trial_fraction_index: int | None, action_names: tuple[str, ...] = (),
                 action_to_gains: Callable[[np.ndarray], dict] | None = None, gain_ranges: str = "standard") -> None:
        self.law = law
        self.contour = contour
        self.max_trials = int(max_trials)
        self.action_set = action_set
        self.gains_to_action = gains_to_action
        self.action_shape = tuple(action_shape)
        self.trial_fraction_index = trial_fraction_index
        self.action_names = tuple(action_names)
        self.action_to_gains = action_to_gains
        self.gain_ranges = str(gain_ranges)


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
                       action_shape=env.action_space.shape, trial_fraction_index=tf_index,
                       action_names=tuple(getattr(base, "action_names", ()) or ()),
                       action_to_gains=getattr(base, "action_to_gains", None),
                       gain_ranges=get("gain_ranges", "standard"))


