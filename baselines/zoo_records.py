"""The records rl-baselines3-zoo writes beside a model (leaf module): the env id and ``env_kwargs`` of
``<log>/<algo>/<env>_<n>/<env>/args.yml``, read without running anything in the file.

Used by :mod:`pdilc_gym.baselines.model_loading` for a model without a pdilc-gym training record.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

__all__ = ["zoo_env_kwargs", "zoo_args"]


def zoo_env_kwargs(path: str | os.PathLike) -> dict[str, Any]:
    """The env keywords of an rl-baselines3-zoo model ``<log>/<algo>/<env>_<n>/<env>.zip``: the zoo's
    ``<env>/args.yml`` beside it names the env id and ``env_kwargs``; a registered pdilc-gym id gives its
    preset keywords, updated by those, and the env's default ``law`` where neither names one. ``{}`` when
    there is no such file, the id is not one of :data:`pdilc_gym.envs.ENV_IDS` or PyYAML is missing.

    The file is read with a safe YAML loader that knows the one Python tag the zoo writes
    (``collections.OrderedDict``, built as a plain dict): nothing in it is run.
    """
    args = zoo_args(path)
    import gymnasium as gym

    from pdilc_gym.envs import ENV_IDS, register_envs
    from pdilc_gym.envs.config import default_config

    env_id = args.get("env")
    if env_id not in ENV_IDS:
        return {}
    register_envs()
    extra = args.get("env_kwargs")
    trained = {**gym.spec(env_id).kwargs, **(extra if isinstance(extra, dict) else {})}
    # an id without a preset law (PDILCStage-v0) trained the env's default law: the record names it too
    return {"law": default_config()["law"], **trained}


def zoo_args(path: str | os.PathLike) -> dict[str, Any]:
    """The zoo's ``args.yml`` of a model (:func:`zoo_env_kwargs`), ``{}`` without one or without PyYAML."""
    p = Path(path)
    args_file = p.parent / p.stem / "args.yml"
    if not args_file.is_file():
        return {}
    try:
        import yaml
    except ImportError:  # pragma: no cover - the rl extra has it
        return {}

    class _ZooLoader(yaml.SafeLoader):
        pass

    def _ordered(loader, node):
        return {loader.construct_object(k, deep=True): loader.construct_object(v, deep=True)
                for k, v in (pair.value for pair in node.value[0].value)}

    _ZooLoader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", _ordered)
    try:
        args = yaml.load(args_file.read_text(encoding="utf-8"), Loader=_ZooLoader)  # noqa: S506 (a safe loader)
    except (OSError, UnicodeDecodeError, yaml.YAMLError, AttributeError, IndexError, TypeError) as exc:
        raise ValueError(f"{args_file}: the zoo's record of the model is not readable: {exc}") from None
    return args if isinstance(args, dict) else {}
