"""The hints of a refused model (:mod:`pdilc_gym.baselines.model_loading`): what the model was trained for, and
the options and presets its spaces fit."""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

from pdilc_gym.laws import LAWS, gain_names

__all__ = ["env_label", "fits", "training_hint", "observe_hint", "preset_option", "presets_setting"]


def env_label(env) -> str:
    cfg = getattr(getattr(env, "unwrapped", None), "config", None)
    if cfg is not None and hasattr(cfg, "law"):
        return f"the environment (law {cfg.law!r}, action_set {getattr(cfg, 'action_set', 'gains')!r})"
    return "the environment"


def fits(n_actions: int) -> str:
    fits = [f"law={law!r} with action_set={aset!r}" for aset, extra in (("gains", 0), ("gains+filter", 2))
            for law in LAWS if len(gain_names(law)) + extra == n_actions]
    return f"a model with {n_actions} action components fits {' or '.join(fits) if fits else 'no PDILC setting'}"


def training_hint(path: str | os.PathLike, n_actions: int | None) -> str:
    """What the model was trained for: from its training configuration, else from its action size."""
    from pdilc_gym.baselines.model_loading import find_model_config

    try:
        doc, where = find_model_config(path)
    except ValueError:
        doc, where = None, None
    if doc:
        cfg = doc.get("config") if isinstance(doc.get("config"), dict) else {}
        places = [doc.get("env_spec_kwargs"), cfg.get("env_kwargs"), cfg, doc.get("env_kwargs"), doc]
        found = {}
        for key in ("law", "action_set"):
            for place in places:
                if isinstance(place, dict) and isinstance(place.get(key), str):
                    found[key] = place[key]
                    break
        if found:
            said = "the model was trained with " + ", ".join(f"{k}={v!r}" for k, v in found.items()) + f" ({where.name})"
            if "action_set" in found or n_actions is None:
                return said
            return f"{said}; {fits(n_actions)}"
    return fits(n_actions) if n_actions is not None else ""


def observe_hint(model_shape, env_shape, env) -> str:
    """The observe options whose scale features (``observe_scale`` adds 1, ``observe_axis_scale`` 2) make up the
    difference of two observation sizes, as the flags that set them ('' when none does). When a preset fits,
    its other model options (the gain ranges: the spaces cannot show them) are named as its flags too."""
    cfg = getattr(env, "config", None)
    if cfg is None or len(model_shape or ()) != 1 or len(env_shape or ()) != 1:
        return ""
    have = {"observe_scale": bool(cfg.observe_scale), "observe_axis_scale": bool(cfg.observe_axis_scale)}
    for want in ({"observe_scale": a, "observe_axis_scale": b} for a in (False, True) for b in (False, True)):
        if want != have and model_shape[0] - env_shape[0] == sum((want[k] - have[k]) * w for k, w in zip(have, (1, 2))):
            flags = " ".join(f"--env-kwarg {k}={str(v).lower()}" for k, v in want.items() if v != have[k])
            presets = [p for p in presets_setting(want) if _entry_class(p) == type(env).__name__]  # envs of its kind
            other: dict[str, list[str]] = {}  # gain ranges -> the presets that set them, where not the env's
            for p in presets:
                r = preset_option(p, "gain_ranges")
                if r != cfg.gain_ranges:
                    other.setdefault(r, []).append(p)
            more = "".join(f"; {', '.join(ps)} {'has' if len(ps) == 1 else 'have'} gain_ranges={r!r} "
                           f"(--env-kwarg gain_ranges={r})" for r, ps in other.items())
            if other:
                more += ": a model without a training record cannot show its gain ranges, so give the ones it was trained with"
            return (f"its observation size fits {', '.join(f'{k}={v}' for k, v in want.items())} ({flags}"
                    + (f"; the options of {', '.join(presets)}" if presets else "") + f"{more})")
    return ""


def _entry_class(env_id: str) -> str:
    """The class name of a registered id's entry point (``PDILCStageEnv``, the one-shot ``PDILCGainTuningEnv``)."""
    import gymnasium as gym

    entry = gym.spec(env_id).entry_point
    return entry.rsplit(":", 1)[-1] if isinstance(entry, str) else getattr(entry, "__name__", "")


def preset_option(env_id: str, key: str) -> Any:
    """A registered env id's value of the model option ``key`` (its preset keyword, else the default)."""
    import gymnasium as gym

    from pdilc_gym.baselines.model_loading import MODEL_ENV_OPTIONS

    return gym.spec(env_id).kwargs.get(key, MODEL_ENV_OPTIONS.get(key))


def presets_setting(settings: Mapping[str, Any]) -> list[str]:
    """The registered env ids whose preset keywords (an option they leave out: its default) set every key of
    ``settings`` to its value (e.g. ``{"gain_ranges": "wide"}``)."""
    from pdilc_gym.envs import ENV_IDS, register_envs

    register_envs()
    return [i for i in ENV_IDS if all(preset_option(i, k) == v for k, v in settings.items())]
