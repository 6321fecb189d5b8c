"""Load Stable-Baselines3 model files without unpickling anything (the default), or with SB3's own ``load``.

An SB3 ``.zip`` holds a ``data`` JSON and the weights (``*.pth``). Every ``data`` entry that is not
plain JSON is a cloudpickle (``{":serialized:": ...}``), and SB3's ``load`` unpickles them: loading a
model runs any code inside the file. :func:`load_sb3_model` (used by the scorer's model policies,
:class:`~pdilc_gym.baselines.models.SB3Policy`, so by ``baselines.score --policies X.zip`` and
``agents.evaluate X.zip``) never does. It reads the ``data`` JSON, finds the algorithm
(:func:`detect_sb3_algo`: ``ppo``, ``sac``, ``td3``, ``a2c`` and, with ``sb3_contrib``, ``tqc``,
``trpo``, ``ars``, ``crossq``) and hands SB3 a safe replacement for EVERY serialized entry through
``custom_objects``, so SB3 never unpickles one:

* ``policy_class``: the algorithm's ``MlpPolicy`` class. The pickled entry is only *parsed*
  (:mod:`pickletools` opcodes, nothing executed) and must be a plain reference to that class; any
  other policy (a CNN or custom one) is refused.
* ``observation_space`` / ``action_space``: the environment's, after a check against the readable
  parts of the JSON (shape, dtype, and ``low``/``high`` where stored in full): a model whose spaces
  do not match is refused (:class:`SpaceMismatchError`) before anything runs, naming both shapes or
  bounds and, from the model's training configuration or its action size, what it was trained for.
* schedules (``lr_schedule``, ``clip_range``, ...): the constant or linear schedule the JSON shows
  (:func:`pdilc_gym.baselines.model_entries.schedule_from`); for prediction, where they are not used,
  a constant stands in for any other.
* training state (``_last_obs``, the episode buffers, the buffer classes, ``train_freq``,
  ``action_noise``, ``target_entropy``, ...): placeholders that SB3 rebuilds or that only training
  uses. A model loaded to be trained on (``attach_env=True``, ``agents.train --trained-agent``) gets
  its action noise, ``train_freq`` and buffer classes rebuilt from the file's readable parts
  (:mod:`pdilc_gym.baselines.model_entries`), and is refused when one of them or a schedule cannot
  be rebuilt: a stand-in would change its training without a word.
* ``policy_kwargs``: as saved when it is plain JSON; otherwise from the training configuration
  beside the model (``<stem>.json`` or ``config.json`` in the model's folder, key
  ``hyperparams.policy_kwargs``, plain JSON), else from the readable first-level items of the JSON
  entry. ``activation_fn`` (``"tanh"``, ``"nn.ReLU"``, ``"<class 'torch.nn...Tanh'>"``) and
  ``optimizer_class`` are mapped through allow-lists (:data:`ACTIVATIONS`, :data:`OPTIMIZERS`).
* anything else: refused.

The weights are read with ``torch.load(..., weights_only=True)``: here first, for every ``.pth``
of the file (so the safety does not hang on SB3's choice), and by SB3 2.9's ``load_from_zip_file``
itself, from the same bytes in memory. A model that cannot be loaded this way is refused with
:class:`UnsafeFileError`, whose message names ``--trust-model``: ``trust=True`` (the scorer's and
``agents.evaluate``'s ``--trust-model``) is SB3's plain ``load``, which RUNS CODE FROM THE FILE, for
files you made or trust.

>>> sorted(ACTIVATIONS)[:3]
['elu', 'gelu', 'identity']
"""

from __future__ import annotations

import io
import json
import os
import re
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pdilc_gym.baselines import model_entries as E
from pdilc_gym.baselines import model_hints as H
from pdilc_gym.baselines.model_entries import parse_array as _parse_array
from pdilc_gym.baselines.model_entries import pickled_global
from pdilc_gym.baselines.zoo_records import zoo_args, zoo_env_kwargs

__all__ = ["SB3_ALGOS", "CONTRIB_ALGOS", "MODEL_ALGOS", "ACTIVATIONS", "OPTIMIZERS", "UnsafeFileError",
           "SpaceMismatchError", "detect_sb3_algo", "algo_class", "read_model_data", "check_model_zip", "pickled_global",
           "find_model_config", "check_model_spaces", "check_model_env", "load_sb3_model", "check_safe_load",
           "model_gain_ranges", "check_model_env_options", "model_env_kwargs", "zoo_env_kwargs", "model_env_id",
           "model_env_options", "MODEL_ENV_OPTIONS"]

#: SB3 algorithms a model file may hold.
SB3_ALGOS = ("ppo", "sac", "td3", "a2c")
#: sb3-contrib algorithms a model file may hold (when ``sb3_contrib`` is installed).
CONTRIB_ALGOS = ("tqc", "trpo", "ars", "crossq")
#: Every algorithm :func:`load_sb3_model` knows.
MODEL_ALGOS = SB3_ALGOS + CONTRIB_ALGOS

_TRUST_HINT = ("pass --trust-model (trust_model=True) to load it with SB3's full load, which RUNS CODE FROM THE "
               "FILE, if you trust the file")

#: ``activation_fn`` names (lower case, no underscores) and the ``torch.nn`` class they stand for.
ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leakyrelu": "LeakyReLU", "gelu": "GELU",
               "silu": "SiLU", "selu": "SELU", "sigmoid": "Sigmoid", "softplus": "Softplus", "identity": "Identity"}
#: ``optimizer_class`` names and the ``torch.optim`` class they stand for.
OPTIMIZERS = {"adam": "Adam", "adamw": "AdamW", "rmsprop": "RMSprop", "sgd": "SGD"}
_CLASS_KEYS = {"activation_fn": ("torch.nn", ACTIVATIONS), "optimizer_class": ("torch.optim", OPTIMIZERS)}

#: Serialized entries that are schedules (used in training only): replaced by constants.
_SCHEDULES = {"lr_schedule": "learning_rate", "learning_rate": "learning_rate", "clip_range": None,
              "clip_range_vf": None, "delta_std_schedule": None, "delta_std": None}
#: Serialized entries of training state: placeholders SB3 rebuilds (None) or that only training reads.
_STATE = ("_last_obs", "_last_original_obs", "_last_episode_starts", "ep_info_buffer", "ep_success_buffer",
          "action_noise", "replay_buffer_class", "rollout_buffer_class", "weights", "train_freq", "target_entropy")


class UnsafeFileError(ValueError):
    """A file that cannot be read without running code from it."""


class SpaceMismatchError(ValueError):
    """A model whose observation or action space is not the environment's."""


# ---------------------------------------------------------------------------- reading the file
def read_model_data(path: str | os.PathLike | bytes) -> dict[str, Any]:
    """The ``data`` JSON of an SB3 ``.zip`` (a path or its bytes), parsed as JSON only; ``ValueError`` for
    a file that is not a zip or holds no readable ``data`` JSON."""
    src = io.BytesIO(path) if isinstance(path, bytes) else path
    try:
        with zipfile.ZipFile(src) as zf:
            data = json.loads(zf.read("data").decode())
    except (KeyError, UnicodeDecodeError, json.JSONDecodeError, zipfile.BadZipFile) as exc:
        name = "the model" if isinstance(path, bytes) else repr(str(path))
        raise ValueError(f"{name} is not an SB3 model file (no readable 'data' JSON): {exc}") from None
    if not isinstance(data, dict):
        raise ValueError("the model's 'data' JSON is not an object")
    return data


def check_model_zip(blob: bytes, path) -> None:
    """Refuse a damaged or incomplete SB3 ``.zip`` (``ValueError``) before anything reads its weights: an entry whose
    CRC fails, or no ``policy.pth``. (The weights check read a damaged entry as "not plain weights" and suggested
    unpickling it.)"""
    try:
        with zipfile.ZipFile(io.BytesIO(blob)) as zf:
            bad, names = zf.testzip(), set(zf.namelist())
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:  # (a damaged central entry raises as it reads)
        raise ValueError(f"model {str(path)!r} is damaged ({type(exc).__name__}: {exc}); copy the file again") from None
    if bad is not None:
        raise ValueError(f"model {str(path)!r} is damaged: its entry {bad} fails the zip's CRC check (an incomplete "
                         "or altered copy); copy the file again")
    if "policy.pth" not in names:
        raise ValueError(f"model {str(path)!r} has no policy.pth: not a complete SB3 model file "
                         f"(it holds {', '.join(sorted(names)) or 'nothing'})")


def _serialized(entry: Any) -> bool:
    return isinstance(entry, dict) and ":serialized:" in entry


def detect_sb3_algo(path: str | os.PathLike | Mapping[str, Any]) -> str:
    """The algorithm of an SB3 ``.zip`` (or of its ``data``), from the policy class and the hyper-parameters."""
    data = path if isinstance(path, Mapping) else read_model_data(path)
    pc = data.get("policy_class")
    module = str(pc.get("__module__", "")) if isinstance(pc, dict) else ""
    for algo in ("sac", "td3", "tqc", "crossq", "ars"):
        if f".{algo}." in module:
            return algo
    if "policy_delay" in data or "target_policy_noise" in data:
        return "td3"
    if "target_entropy" in data or "ent_coef_optimizer" in data:
        return "sac"
    if "cg_max_steps" in data or "n_critic_updates" in data:
        return "trpo"
    if "clip_range" in data or "n_epochs" in data:
        return "ppo"
    return "a2c"


def algo_class(algo: str) -> type:
    """The algorithm class of ``algo`` (:data:`MODEL_ALGOS`)."""
    name = str(algo).lower()
    if name in SB3_ALGOS:
        import stable_baselines3

        return getattr(stable_baselines3, name.upper())
    if name in CONTRIB_ALGOS:
        try:
            import sb3_contrib
        except ImportError:
            raise ValueError(f"the model is a {name.upper()} model: that needs sb3-contrib "
                             "(pip install sb3-contrib, or the rl extra)") from None
        return getattr(sb3_contrib, {"crossq": "CrossQ"}.get(name, name.upper()))
    raise ValueError(f"unknown algorithm {algo!r}; valid: {', '.join(MODEL_ALGOS)}")


def _allowed_policies(cls: type) -> dict[tuple[str, str], type]:
    aliases = getattr(cls, "policy_aliases", {})
    names = ("MlpPolicy", "LinearPolicy") if cls.__name__ == "ARS" else ("MlpPolicy",)
    return {(p.__module__, p.__qualname__): p for n, p in aliases.items() if n in names}


def find_model_config(path: str | os.PathLike) -> tuple[dict[str, Any] | None, Path | None]:
    """The training configuration beside a model: ``<stem>.json``, else ``config.json`` in its folder.

    Returns ``(None, None)`` when there is none; plain JSON only (an unreadable file is an error).
    """
    p = Path(path)
    for cand in (p.with_suffix(".json"), p.parent / "config.json"):
        if cand.is_file():
            try:
                doc = json.loads(cand.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise ValueError(f"{cand}: the model's training configuration is not readable JSON: {exc}") from None
            return (doc if isinstance(doc, dict) else None), cand
    return None, None


# ---------------------------------------------------------------------------- spaces
def _json_space(entry: Any) -> dict[str, Any] | None:
    """What the JSON shows of a saved space: type, shape, dtype, low, high (None if no shape)."""
    if not isinstance(entry, dict) or not isinstance(entry.get("_shape"), list):
        return None
    shape = tuple(int(n) for n in entry["_shape"])
    return {"type": str(entry.get(":type:", "")).split("'")[1] if "'" in str(entry.get(":type:", "")) else "",
            "shape": shape, "dtype": str(entry.get("dtype", "")) or None,
            "low": _parse_array(entry.get("low", entry.get("low_repr")), shape),
            "high": _parse_array(entry.get("high", entry.get("high_repr")), shape)}


def _space(space) -> dict[str, Any]:
    kind = f"{type(space).__module__}.{type(space).__qualname__}"
    low, high = getattr(space, "low", None), getattr(space, "high", None)
    return {"type": kind, "shape": tuple(space.shape or ()), "dtype": str(getattr(space, "dtype", None)),
            "low": None if low is None else np.asarray(low, dtype=np.float64),
            "high": None if high is None else np.asarray(high, dtype=np.float64)}


def _mismatch(which: str, model: dict[str, Any], env: dict[str, Any], names=()) -> str | None:
    """How the model's space differs from the env's (None when it does not)."""
    if model["type"] and env["type"] and model["type"].rsplit(".", 1)[-1] != env["type"].rsplit(".", 1)[-1]:
        return (f"has a {which} space of type {model['type'].rsplit('.', 1)[-1]}, {{env}} one of type "
                f"{env['type'].rsplit('.', 1)[-1]}")
    if model["shape"] != env["shape"]:
        verb = "acts in" if which == "action" else "observes"
        return f"{verb} a space of shape {model['shape']}, {{env}} in {env['shape']}"
    if model["dtype"] and env["dtype"] and model["dtype"] != env["dtype"]:
        return f"has {which} dtype {model['dtype']}, {{env}} {env['dtype']}"
    for bound in ("low", "high"):
        m, e = model[bound], env[bound]
        if m is None or e is None:
            continue
        close = np.isclose(m, e, rtol=1e-6, atol=1e-12, equal_nan=True)
        if not np.all(close):
            i = tuple(int(k) for k in np.argwhere(~close)[0])
            idx = i[0] if len(i) == 1 else i
            name = f" ({names[i[0]]!r})" if names and len(i) == 1 and i[0] < len(names) else ""
            return (f"has {which} bound {bound}[{idx}]{name} = {m[i]:g}, {{env}} {e[i]:g} "
                    f"({int(np.sum(~close))} of {m.size} bounds differ)")
    return None


def _check(path, which: str, model: dict[str, Any] | None, env_space, env, n_actions, require: bool = True) -> None:
    if model is None:
        if not require:
            return
        raise UnsafeFileError(f"model {str(path)!r}: its {which} space cannot be read from the file's JSON, so it "
                              f"cannot be checked against the environment; {_TRUST_HINT}")
    base = getattr(env, "unwrapped", None)
    names = tuple(getattr(base, "observation_names" if which == "observation" else "action_names", ()) or ())
    why = _mismatch(which, model, _space(env_space), names)
    if why is not None:
        hint = H.training_hint(path, n_actions)
        if which == "observation":
            hint = "; ".join(filter(None, [hint, H.observe_hint(model["shape"], _space(env_space)["shape"], base)]))
        raise SpaceMismatchError(f"model {str(path)!r} {why.format(env=H.env_label(env))}"
                                 + (f"; {hint}" if hint else ""))


def _spaces_of(env_or_spaces) -> tuple[Any, Any, Any]:
    if isinstance(env_or_spaces, (tuple, list)) and len(env_or_spaces) == 2:
        return env_or_spaces[0], env_or_spaces[1], None
    try:
        return env_or_spaces.observation_space, env_or_spaces.action_space, env_or_spaces
    except AttributeError:
        raise TypeError("env_or_spaces must be an environment or an (observation_space, action_space) pair, "
                        f"not {type(env_or_spaces).__name__}") from None


def check_model_spaces(path: str | os.PathLike, env_or_spaces, data: Mapping[str, Any] | None = None,
                       require: bool = True) -> None:
    """Refuse a model whose saved spaces (read from the JSON, nothing unpickled) are not the env's.

    The action space is checked first, then the observation space: type, shape, dtype, and the
    bounds where the file stores them in full. ``require=False`` skips a space the JSON does not
    describe (a trusted load checks the loaded spaces instead).

    Raises
    ------
    SpaceMismatchError
        Which space, the model's shape (or bound) and the environment's, and what the model was
        trained for (its training configuration, else the settings its action size fits).
    UnsafeFileError
        A space the JSON does not describe (only a full, trusted load could check it).
    """
    obs_space, act_space, env = _spaces_of(env_or_spaces)
    data = read_model_data(path) if data is None else data
    act = _json_space(data.get("action_space"))
    n_actions = int(np.prod(act["shape"])) if act is not None else None
    _check(path, "action", act, act_space, env, n_actions, require)
    _check(path, "observation", _json_space(data.get("observation_space")), obs_space, env, n_actions, require)


def model_env_kwargs(path: str | os.PathLike) -> dict[str, Any]:
    """The env keywords a model was trained with: ``env_spec_kwargs`` of its training record
    (:func:`find_model_config`; ``law``, ``action_set``, ``gain_ranges``, ...); for an rl-baselines3-zoo
    model without one, its env id's preset keywords and its ``env_kwargs`` (:func:`zoo_env_kwargs`);
    ``{}`` without either."""
    doc, _ = find_model_config(path)
    if doc is None:
        return zoo_env_kwargs(path)
    kwargs = doc.get("env_spec_kwargs") or {}
    return dict(kwargs) if isinstance(kwargs, Mapping) else {}


#: The env options that change what a model's actions or observations mean, with their defaults:
#: a model runs only in an env with its own values (read from its training record).
MODEL_ENV_OPTIONS: dict[str, Any] = {"gain_ranges": "standard", "observe_scale": False, "observe_axis_scale": False}


def model_env_options(path: str | os.PathLike) -> dict[str, Any]:
    """The :data:`MODEL_ENV_OPTIONS` a model was trained with: its training record's, else the defaults
    (a model without a record, or from before an option existed). The spaces cannot tell (every gain
    range maps ``[-1, 1]``), the record can."""
    return _options_of(model_env_kwargs(path))


def _options_of(kw: Mapping[str, Any]) -> dict[str, Any]:
    return {k: default if kw.get(k) is None else kw[k] for k, default in MODEL_ENV_OPTIONS.items()}


def model_gain_ranges(path: str | os.PathLike) -> str:
    """The gain ranges a model was trained with (:func:`model_env_options`)."""
    return str(model_env_options(path)["gain_ranges"])


def model_env_id(path: str | os.PathLike) -> str | None:
    """The env id a model was trained in: its training record's ``env_id``, else the rl-zoo record's ``env``."""
    doc, _ = find_model_config(path)
    env_id = doc.get("env_id") if doc is not None else zoo_args(path).get("env")
    return env_id if isinstance(env_id, str) else None


def check_model_env_options(path: str | os.PathLike, env_options: Mapping[str, Any] | None = None,
                            advice: str = "score") -> None:
    """Refuse a model trained with other gain ranges or observation options (:data:`MODEL_ENV_OPTIONS`)
    than the env's: its actions would mean other gains, or its observations other features. A model without
    a record (plain SB3) is taken to have the options given (its spaces are still checked).
    ``SpaceMismatchError`` names every option that differs at once, with the remedy for ``advice``:
    ``"score"`` (the scorer's flags), ``"train"`` (the trainer's ``--env`` preset or ``--env-kwarg``) or
    ``"evaluate"`` (``agents.evaluate``: drop the ``--env-kwarg`` that differs)."""
    env_options = dict(env_options or {})
    kw = model_env_kwargs(path)
    if not kw:  # no training record (a plain SB3 model): nothing says otherwise
        return
    record = _options_of(kw)
    diff = {key: (trained, env_options.get(key, MODEL_ENV_OPTIONS[key])) for key, trained in record.items()
            if trained != env_options.get(key, MODEL_ENV_OPTIONS[key])}
    if not diff:
        return
    from pdilc_gym.envs import ENV_IDS

    env_id = model_env_id(path)
    # the env it was trained in, else the presets that set every recorded option
    presets = [env_id] if env_id in ENV_IDS else H.presets_setting(record)
    preset = f" ({', '.join(presets)})" if presets else ""
    what = " and ".join(w for w, keys in (("its actions would mean other gains", {"gain_ranges"}),
                                          ("its observations would differ", set(diff) - {"gain_ranges"})) if keys & set(diff))
    flag = {k: f"--env-kwarg {k}={str(t).lower() if isinstance(t, bool) else t}" for k, (t, _) in diff.items()}
    if advice == "train":
        how = f"train it with --env {presets[-1]}" if presets else "train it with " + " ".join(flag.values())
    elif advice == "evaluate":
        how = (f"drop --env-kwarg {', '.join(f'{k}=...' for k in diff)} (agents.evaluate scores a model in the options "
               "of its training record)")
    else:
        how = "score it with " + " ".join(f"--gain-ranges {t}" if k == "gain_ranges" else flag[k] for k, (t, _) in diff.items())
        how += " (the scorer; agents.evaluate takes them from the training record)"
    raise SpaceMismatchError(
        f"{path}: the model was trained with {', '.join(f'{k}={t!r}' for k, (t, _) in diff.items())}{preset}, the env has "
        f"{', '.join(f'{k}={e!r}' for k, (_, e) in diff.items())}: {what}. To use it, {how}")


def check_model_env(path: str, laws, env_options: Mapping[str, Any] | None = None,
                    env_id: str = "PDILCStage-v0", trust: bool = False, advice: str = "score") -> tuple[str, ...]:
    """The laws of ``laws`` whose environment (``gym.make(env_id, law=law, **env_options)``) fits the model.

    ``path`` may be ``algo:path.zip``; ``trust``: a space the JSON does not describe is not an error
    (the trusted load checks it); ``advice``: the remedy a mismatch names (:func:`check_model_env_options`).

    Raises
    ------
    SpaceMismatchError
        The model fits none of them (the message of the first law's mismatch).
    """
    import gymnasium as gym

    file = path.partition(":")[2] if path.partition(":")[0].lower() in MODEL_ALGOS and not os.path.isfile(path) else path
    data = read_model_data(file)
    check_model_env_options(file, env_options, advice)
    ok, first = [], None
    for law in laws:
        env = gym.make(env_id, law=law, **dict(env_options or {}))
        try:
            check_model_spaces(file, env, data, require=not trust)
            ok.append(law)
        except SpaceMismatchError as exc:
            first = first or exc
        finally:
            env.close()
    if not ok and first is not None:
        raise first
    return tuple(ok)


# ---------------------------------------------------------------------------- replacements
def _named_class(key: str, value: Any):
    """An allow-listed class for ``activation_fn`` / ``optimizer_class`` given by name (None if not allowed)."""
    if isinstance(value, type):
        value = value.__name__
    if not isinstance(value, str):
        return None
    module, table = _CLASS_KEYS[key]
    name = value.strip().strip("<>").replace("class ", "").strip("'\"").rsplit(".", 1)[-1]
    attr = table.get(name.lower().replace("_", ""))
    if attr is None:
        return None
    import torch

    return getattr(torch.nn if module == "torch.nn" else torch.optim, attr)


def _policy_kwargs_from(source: Mapping[str, Any], readable: bool, where: str) -> dict[str, Any]:
    """Policy keyword arguments with class names mapped; ``readable``: the JSON's first-level items,
    where every string stands for an object (refused unless it is an allowed class)."""
    out = {}
    for key, value in source.items():
        if str(key).startswith(":"):
            continue
        if key in _CLASS_KEYS:
            cls = _named_class(key, value)
            if cls is None:
                valid = ", ".join(sorted(_CLASS_KEYS[key][1]))
                raise UnsafeFileError(f"{where}: policy_kwargs[{key!r}] = {value!r} is not an allowed class "
                                      f"(valid: {valid}); {_TRUST_HINT}")
            out[key] = cls
        elif readable and isinstance(value, str):
            raise UnsafeFileError(f"{where}: policy_kwargs[{key!r}] is an object ({value[:80]}) that only "
                                  f"unpickling can rebuild; {_TRUST_HINT}")
        else:
            out[key] = value
    return out


def _policy_kwargs(entry: Any, path, config: Mapping[str, Any] | None, config_path) -> dict[str, Any]:
    if not _serialized(entry):
        return _policy_kwargs_from(dict(entry or {}), False, str(path))
    hp = (config or {}).get("hyperparams")
    side = hp.get("policy_kwargs") if isinstance(hp, dict) else None
    if isinstance(side, dict):
        return _policy_kwargs_from(side, False, str(config_path))
    if isinstance(side, str):
        raise UnsafeFileError(f"{config_path}: hyperparams.policy_kwargs is a string ({side[:80]!r}), not a JSON "
                              f"object; {_TRUST_HINT}")
    return _policy_kwargs_from(entry, True, f"model {str(path)!r} (no hyperparams.policy_kwargs beside it)")


def _constant(value: float):
    try:
        from stable_baselines3.common.utils import ConstantSchedule

        return ConstantSchedule(float(value))
    except ImportError:  # pragma: no cover - SB3 < 2.4
        from stable_baselines3.common.utils import get_schedule_fn

        return get_schedule_fn(float(value))


def _schedule_value(entry: Any, data: Mapping[str, Any], fallback_key: str | None) -> float:
    """The constant a saved schedule shows (``ConstantSchedule(val=...)``), else a plain fallback, else 0."""
    for text in (entry.get("value_schedule"), entry.get("val")) if isinstance(entry, dict) else ():
        if isinstance(text, (int, float)) and not isinstance(text, bool):
            return float(text)
        m = re.search(r"ConstantSchedule\(val=([^)]+)\)", str(text or ""))
        if m:
            try:
                return float(m.group(1))
            except ValueError:
                pass
    fb = data.get(fallback_key) if fallback_key else None
    return float(fb) if E.is_number(fb) else 0.0


def _state_placeholder(key: str, act_space, config: Mapping[str, Any] | None):
    if key == "target_entropy":  # SAC/TQC's "auto" value (used in training only)
        return float(-np.prod(act_space.shape))
    if key == "train_freq":
        hp = (config or {}).get("hyperparams") or {}
        tf = hp.get("train_freq", 1) if isinstance(hp, dict) else 1
        if isinstance(tf, list) and len(tf) == 2 and isinstance(tf[0], int) and tf[1] in ("step", "episode"):
            return tuple(tf)
        return (tf, "step") if isinstance(tf, int) and not isinstance(tf, bool) and tf > 0 else (1, "step")
    return None


def _schedule(path, key: str, entry: Any, data: Mapping[str, Any], training: bool):
    """The saved schedule ``key`` rebuilt, or the plain value SB3 builds it from; for prediction any constant."""
    rebuilt = E.schedule_from(entry)
    if rebuilt is not E.UNKNOWN:
        return rebuilt
    plain = data.get(_SCHEDULES[key]) if _SCHEDULES[key] else None
    if E.is_number(plain):
        return _constant(plain)
    if training:
        raise UnsafeFileError(f"model {str(path)!r}: its {key} ({entry.get('value_schedule') or entry.get(':type:')}) is "
                              "not a constant or linear schedule of SB3's, so it cannot be rebuilt without unpickling, "
                              "and training the model on with a stand-in would change its training; start from a model "
                              "with a constant or linear schedule")
    return _constant(_schedule_value(entry, data, _SCHEDULES[key]))


def _training_state(path, key: str, entry: Any, act_space, config: Mapping[str, Any] | None):
    """The saved action noise, ``train_freq`` or buffer class rebuilt for training (other state: its placeholder)."""
    if key == "action_noise":
        rebuilt = E.action_noise_from(entry, int(np.prod(act_space.shape)))
    elif key == "train_freq":
        rebuilt = E.train_freq_from(entry)
        hp = (config or {}).get("hyperparams")
        if rebuilt is E.UNKNOWN and isinstance(hp, dict) and "train_freq" in hp:
            rebuilt = _state_placeholder(key, act_space, config)
    elif key in ("replay_buffer_class", "rollout_buffer_class"):
        rebuilt = E.buffer_class_from(entry)
    else:
        return _state_placeholder(key, act_space, config)
    if rebuilt is E.UNKNOWN:
        what = entry.get("_base_noise") or entry.get(":type:", "a pickle")
        raise UnsafeFileError(f"model {str(path)!r}: its {key} ({what}) cannot be rebuilt without unpickling, and "
                              "training the model on without it would change its training (the safe loader rebuilds "
                              "SB3's normal and Ornstein-Uhlenbeck noise, train_freq and SB3's buffers)")
    return rebuilt


def _custom_objects(path, data: Mapping[str, Any], cls: type, obs_space, act_space,
                    training: bool = False) -> dict[str, Any]:
    """A safe replacement for every serialized entry of ``data`` (refusing one it does not know); ``training``:
    the model is to be trained on, so the entries training reads are rebuilt or the file refused."""
    config, config_path = find_model_config(path)
    custom: dict[str, Any] = {"observation_space": obs_space, "action_space": act_space}
    allowed = _allowed_policies(cls)
    ref = pickled_global(data.get("policy_class")) if _serialized(data.get("policy_class")) else None
    if ref not in allowed:
        what = (f"{ref[0]}.{ref[1]}" if ref else "not a plain class reference") + (
            ": sb3-contrib's RecurrentPPO, which the safe loader does not rebuild" if ref and "recurrent" in ref[0] else "")
        raise UnsafeFileError(f"model {str(path)!r}: its policy class ({what}) is not the {cls.__name__} MlpPolicy "
                              f"({', '.join(f'{m}.{n}' for m, n in allowed)}); {_TRUST_HINT}")
    custom["policy_class"] = allowed[ref]
    custom["policy_kwargs"] = _policy_kwargs(data.get("policy_kwargs"), path, config, config_path)
    for key, entry in data.items():
        if key in custom or not _serialized(entry):
            continue
        if key in _SCHEDULES:
            custom[key] = _schedule(path, key, entry, data, training)
        elif key in _STATE:
            custom[key] = (_training_state(path, key, entry, act_space, config) if training
                           else _state_placeholder(key, act_space, config))
        else:
            raise UnsafeFileError(f"model {str(path)!r}: the entry {key!r} ({entry.get(':type:', 'a pickle')}) can "
                                  f"only be rebuilt by unpickling it; {_TRUST_HINT}")
    return custom


#: Names ``pytorch_variables.pth`` may hold (SB3 sets ``model.<name>.data`` from each).
_TORCH_VARIABLES = {"log_ent_coef", "ent_coef_tensor"}
#: The first torch whose ``weights_only=True`` loader is safe (CVE-2025-32434 affects 2.5.1 and older).
_SAFE_TORCH = (2, 6)


def _torch_version(version: str) -> tuple[int, int]:
    """``"2.13.0+cpu"`` to ``(2, 13)``.

    >>> _torch_version("2.5.1+cu121"), _torch_version("2.13.0")
    ((2, 5), (2, 13))
    """
    m = re.match(r"(\d+)(?:\.(\d+))?", version)
    return (int(m.group(1)), int(m.group(2) or 0)) if m else (0, 0)


def _check_weights(blob: bytes, path) -> None:
    """Read every ``.pth`` of the file with ``torch.load(weights_only=True)`` (tensors and plain data only)."""
    import torch

    if _torch_version(torch.__version__) < _SAFE_TORCH:
        raise UnsafeFileError(f"torch {torch.__version__}'s weights_only loader can run code (CVE-2025-32434): "
                              f"install torch >= {'.'.join(map(str, _SAFE_TORCH))} to load model files safely, or "
                              f"{_TRUST_HINT}")
    with zipfile.ZipFile(io.BytesIO(blob)) as zf:
        for name in zf.namelist():
            if os.path.splitext(name)[1] != ".pth":
                continue
            try:
                with zf.open(name) as fh:
                    obj = torch.load(io.BytesIO(fh.read()), map_location="cpu", weights_only=True)
            except Exception as exc:  # noqa: BLE001 - any weights file that is not plain data is refused
                raise UnsafeFileError(f"model {str(path)!r}: {name} is not plain weights (torch.load with "
                                      f"weights_only=True refused it: {type(exc).__name__}: "
                                      f"{str(exc).splitlines()[0] if str(exc) else ''}); {_TRUST_HINT}") from None
            odd = sorted(set(obj or {}) - _TORCH_VARIABLES) if name == "pytorch_variables.pth" else []
            if odd or (name == "pytorch_variables.pth" and not isinstance(obj, (dict, type(None)))):
                raise UnsafeFileError(f"model {str(path)!r}: pytorch_variables.pth names {odd or type(obj).__name__} "
                                      f"(valid: {', '.join(sorted(_TORCH_VARIABLES))}); {_TRUST_HINT}")


# ---------------------------------------------------------------------------- loading
def load_sb3_model(path: str | os.PathLike, env_or_spaces, algo: str | None = None, trust: bool = False,
                   device: str = "cpu", attach_env: bool = False):
    """An SB3 model from its ``.zip``, by default without unpickling anything (see the module docstring).

    Parameters
    ----------
    path : str or path-like
        The model file.
    env_or_spaces : gymnasium.Env, VecEnv or (observation_space, action_space)
        Where the model will act: its spaces replace the saved ones, after the check.
    algo : str, optional
        The algorithm (:data:`MODEL_ALGOS`); default: :func:`detect_sb3_algo`.
    trust : bool
        SB3's plain ``load`` (unpickles the file: RUNS CODE FROM IT); the spaces are still checked.
    device : str
        Torch device.
    attach_env : bool
        Load the model with ``env_or_spaces`` (an env or VecEnv) as its env, to train it further
        (SB3's ``load(env=...)``: its ``n_envs`` becomes the env's), with the entries training reads
        rebuilt (refused when one cannot be: see the module docstring).

    Raises
    ------
    SpaceMismatchError
        The model's observation or action space is not the environment's (before loading anything).
    UnsafeFileError
        The file cannot be loaded without unpickling (the message names ``--trust-model``).
    ValueError
        Not a model file, an unknown algorithm, or weights that do not fit the rebuilt policy.
    """
    blob = Path(path).read_bytes()
    data = read_model_data(blob)
    check_model_zip(blob, path)
    algo = (algo or detect_sb3_algo(data)).lower()
    cls = algo_class(algo)
    obs_space, act_space, _env = _spaces_of(env_or_spaces)
    if attach_env and _env is None:
        raise ValueError("attach_env=True needs an env or VecEnv, not a (observation_space, action_space) pair")
    env_kw = {"env": _env} if attach_env else {}
    check_model_spaces(path, env_or_spaces, data, require=not trust)
    if trust:
        model = cls.load(path, device=device, **env_kw)
        n_actions = int(np.prod(model.action_space.shape or ()))
        _check(path, "action", _space(model.action_space), act_space, _env, n_actions)
        _check(path, "observation", _space(model.observation_space), obs_space, _env, n_actions)
        return model
    custom = _custom_objects(path, data, cls, obs_space, act_space, training=attach_env)
    _check_weights(blob, path)
    try:
        return cls.load(io.BytesIO(blob), device=device, custom_objects=custom, **env_kw)
    except (RuntimeError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"model {str(path)!r} ({algo}): the saved weights do not fit the policy rebuilt from the "
                         f"environment's spaces and policy_kwargs={custom['policy_kwargs']!r}: "
                         f"{type(exc).__name__}: {str(exc)[:300]}") from None


def check_safe_load(path: str | os.PathLike, algo: str, env_or_spaces, training: bool = False,
                    hint: str | None = None) -> None:
    """Refuse (:class:`UnsafeFileError`) a model file the safe loader cannot rebuild without unpickling (its
    policy class, a schedule, a training state), before any work; the checks of :func:`load_sb3_model` without
    loading the weights. ``hint`` replaces the advice to pass ``--trust-model`` (a command that has none)."""
    obs_space, act_space, _ = _spaces_of(env_or_spaces)
    try:
        _custom_objects(path, read_model_data(path), algo_class(algo), obs_space, act_space, training=training)
    except UnsafeFileError as exc:
        if hint is None:
            raise
        raise UnsafeFileError(str(exc).replace(_TRUST_HINT, hint)) from None
