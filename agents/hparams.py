"""Hyper-parameters as data: rl-baselines3-zoo YAML files, read without ``eval``.

One file per algorithm, ``agents/hyperparams/<algo>.yml`` (packaged as
``pdilc_gym/agents/hyperparams/``), in rl-baselines3-zoo's format: the top-level key is the
environment id (``PDILCBench-v2``, ``-v1``, ``-v0``, ``PDILCStage-v0``), the entry holds zoo's keys (``n_envs``,
``n_timesteps``, ``policy``, ``normalize``) and the SB3 constructor arguments; ``policy_kwargs``
may be zoo's string form ``"dict(net_arch=[64, 64], log_std_init=-0.5)"``. The same file works
with ``python -m rl_zoo3.train --algo ppo --env PDILCBench-v2 --gym-packages pdilc_gym -conf FILE``.

Zoo evaluates its strings with ``eval``; here they are parsed with :mod:`ast`: only literals,
``dict(...)`` calls, lists/tuples/dicts of them and the names of :data:`ALLOWED_NAMES` (the
``torch.nn`` activation classes, e.g. ``nn.ReLU``) are accepted; anything else is an error.

>>> parse_zoo_string("dict(net_arch=[64, 64], log_std_init=-0.5)")
{'net_arch': [64, 64], 'log_std_init': -0.5}
>>> parse_zoo_string("dict(net_arch=dict(pi=[32], vf=[32]), activation_fn=nn.Tanh)")
{'net_arch': {'pi': [32], 'vf': [32]}, 'activation_fn': 'nn.Tanh'}
>>> parse_zoo_string("__import__('os').system('true')")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
ValueError: policy_kwargs: only literals, dict(...) and the names nn.ELU, ... are allowed, got "__import__('os')..."
>>> normalize_options(True), normalize_options("{'norm_obs': True, 'norm_reward': False}")
({'norm_obs': True, 'norm_reward': True}, {'norm_obs': True, 'norm_reward': False})

Activation names stay strings in :func:`load_hyperparams`' result (so the configuration and the
model's saved ``policy_kwargs`` stay JSON); :func:`sb3_kwargs` turns them into the ``torch.nn``
classes only for the constructor.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import inspect
import math
import types
import typing
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from pdilc_gym.agents import ALGOS, CONTRIB_ALGOS

__all__ = [
    "HYPERPARAMS_DIR",
    "ZOO_KEYS",
    "NOISE_TYPES",
    "ALLOWED_NAMES",
    "available_algos",
    "algo_class",
    "constructor_args",
    "constructor_kinds",
    "default_hyperparams_file",
    "parse_zoo_string",
    "normalize_options",
    "load_hyperparams",
    "check_hyperparams",
    "check_values",
    "merge_overrides",
    "sb3_kwargs",
]

#: The packaged YAML files, one per algorithm.
HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
#: rl-baselines3-zoo keys that are not constructor arguments (read by the trainer or refused).
ZOO_KEYS = ("n_envs", "n_timesteps", "policy", "normalize", "normalize_kwargs", "env_wrapper", "vec_env_wrapper",
            "frame_stack", "callback", "monitor_kwargs", "env_kwargs", "noise_type", "noise_std")
#: zoo's trainer-level keys this trainer understands (the others are refused with a message).
_SUPPORTED_ZOO_KEYS = ("n_envs", "n_timesteps", "policy", "normalize", "normalize_kwargs", "noise_type", "noise_std")
#: zoo's ``noise_type`` values (action noise of the off-policy algorithms).
NOISE_TYPES = ("normal", "ornstein-uhlenbeck")
#: Names a zoo string may use (activation functions), mapped to their ``torch.nn`` attribute.
ALLOWED_NAMES = {f"nn.{n}": n for n in ("ELU", "GELU", "LeakyReLU", "ReLU", "SELU", "SiLU", "Tanh")}
#: Constructor arguments that are not hyper-parameters (the trainer sets them).
_RESERVED = {"self", "policy", "env", "seed", "device", "verbose", "tensorboard_log", "_init_setup_model"}


def available_algos() -> tuple[str, ...]:
    """:data:`pdilc_gym.agents.ALGOS`, then the :data:`pdilc_gym.agents.CONTRIB_ALGOS` whose package
    (sb3-contrib) is installed."""
    contrib = importlib.util.find_spec("sb3_contrib") is not None
    return tuple(ALGOS) + (tuple(CONTRIB_ALGOS) if contrib else ())


def algo_class(algo: str):
    """The SB3 / sb3-contrib class of ``algo`` (``"ppo"`` -> ``stable_baselines3.PPO``, ``"crossq"`` -> ``CrossQ``)."""
    valid = available_algos()
    if algo not in valid:
        raise ValueError(f"unknown algo {algo!r}; valid: {', '.join(valid)}")
    module = importlib.import_module("stable_baselines3" if algo in ALGOS else "sb3_contrib")
    (cls,) = [getattr(module, n) for n in dir(module) if n.lower() == algo and inspect.isclass(getattr(module, n))]
    return cls


def constructor_args(algo: str) -> set[str]:
    """The hyper-parameters ``algo``'s constructor accepts (without policy, env, seed, device, ...)."""
    return set(inspect.signature(algo_class(algo).__init__).parameters) - _RESERVED


#: What a JSON / YAML value of each kind is called in an error message.
_KIND_WORDS = {"bool": "true or false", "int": "an integer", "float": "a finite number", "str": "a string", "null": "null",
               "pair": "[frequency, 'step' or 'episode']"}


def _kinds(annotation: Any) -> frozenset[str] | None:
    """The kinds of data value (:data:`_KIND_WORDS`) a constructor annotation admits; None: not checked here.

    ``float`` admits ``int`` too; a ``Callable`` (a schedule) admits none (data cannot hold one); a
    union admits its members' kinds, or is not checked when one member is not checked (a dict, a class).
    """
    if annotation is bool:
        return frozenset({"bool"})
    if annotation is int:
        return frozenset({"int"})
    if annotation is float:
        return frozenset({"int", "float"})
    if annotation is str:
        return frozenset({"str"})
    if annotation is type(None):
        return frozenset({"null"})
    origin = typing.get_origin(annotation)
    if annotation is Callable or origin is Callable:  # typing.Callable's origin is collections.abc.Callable too
        return frozenset()
    if origin is tuple and typing.get_args(annotation) == (int, str):  # train_freq's (frequency, unit)
        return frozenset({"pair"})
    if origin in (typing.Union, types.UnionType):
        members = [_kinds(a) for a in typing.get_args(annotation)]
        return None if any(m is None for m in members) else frozenset().union(*members)
    return None


def constructor_kinds(algo: str) -> dict[str, frozenset[str]]:
    """The kinds of value (``"bool"``, ``"int"``, ``"float"``, ``"str"``, ``"null"``, ``"pair"``) each
    hyper-parameter of ``algo``'s constructor admits, read from its type annotations (those that
    can be checked on data: numbers, flags, strings; not dicts or classes).

    >>> sorted(constructor_kinds("ppo")["n_steps"]), sorted(constructor_kinds("ppo")["learning_rate"])
    (['int'], ['float', 'int'])
    """
    params = inspect.signature(algo_class(algo).__init__).parameters
    out = {}
    for name in constructor_args(algo):
        kinds = _kinds(params[name].annotation)
        if kinds:
            out[name] = kinds
    return out


def _kind(value: Any) -> str:
    """The kind of a data value (see :func:`constructor_kinds`)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "int"
    if isinstance(value, float):
        return "float"
    if isinstance(value, str):
        return "str"
    if (isinstance(value, (list, tuple)) and len(value) == 2 and isinstance(value[0], int)
            and not isinstance(value[0], bool) and value[1] in ("step", "episode")):
        return "pair"
    return type(value).__name__


def _kind_error(ok: frozenset[str], value: Any) -> str | None:
    """None if ``value``'s kind is one of ``ok`` (and a number is finite), else what it must be (in words)."""
    kind = _kind(value)
    if kind in ok and not (kind == "float" and not math.isfinite(value)):
        return None
    return " or ".join(_KIND_WORDS[k] for k in ("bool", "int", "float", "str", "pair", "null") if k in ok
                       and not (k == "int" and "float" in ok))


def _check_types(algo: str, hp: Mapping[str, Any], where: str) -> None:
    """Each constructor argument of ``hp`` has a kind its annotation admits (and numbers are finite)."""
    kinds = constructor_kinds(algo)
    for name, value in hp.items():
        words = _kind_error(kinds[name], value) if name in kinds else None
        if words:
            raise ValueError(f"{where}: {name} must be {words}, got {value!r} "
                             f"({algo.upper()}'s default: {_default(algo, name)!r})")


def _default(algo: str, name: str) -> Any:
    return inspect.signature(algo_class(algo).__init__).parameters[name].default


def default_hyperparams_file(algo: str) -> Path:
    """The packaged ``hyperparams/<algo>.yml``."""
    return HYPERPARAMS_DIR / f"{algo}.yml"


# ---------------------------------------------------------------------------- zoo strings
def _literal(node: ast.AST, what: str) -> Any:
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float, str, bool, type(None))):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        v = _literal(node.operand, what)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return -v if isinstance(node.op, ast.USub) else v
    if isinstance(node, (ast.List, ast.Tuple)):
        return [_literal(e, what) for e in node.elts]
    if isinstance(node, ast.Dict) and all(k is not None for k in node.keys):
        return {_key(k, what): _literal(v, what) for k, v in zip(node.keys, node.values)}
    if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict"
            and not node.args and all(k.arg is not None for k in node.keywords)):
        return {k.arg: _literal(k.value, what) for k in node.keywords}
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
        name = f"{node.value.id}.{node.attr}"
        if name in ALLOWED_NAMES:
            return name
    raise ValueError(f"{what}: only literals, dict(...) and the names {', '.join(sorted(ALLOWED_NAMES))} "
                     f"are allowed, got {ast.unparse(node)!r}")


def _key(node: ast.AST, what: str) -> str:
    k = _literal(node, what)
    if not isinstance(k, str):
        raise ValueError(f"{what}: dictionary keys must be strings, got {k!r}")
    return k


def parse_zoo_string(text: str, what: str = "policy_kwargs") -> Any:
    """A zoo string (``"dict(net_arch=[64, 64])"``) as plain data, parsed with :mod:`ast` (never ``eval``)."""
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"{what}: cannot parse {text!r} ({exc.msg})") from None
    return _literal(tree.body, what)


def normalize_options(value: Any) -> dict[str, Any] | None:
    """Zoo's ``normalize`` (``False``, ``True`` or a string / mapping of ``VecNormalize`` options) as
    ``VecNormalize`` keyword arguments, or None (no normalization). ``True`` is zoo's default:
    observations and rewards."""
    if isinstance(value, str):
        value = parse_zoo_string(value, "normalize")
    if value is None or value is False:
        return None
    if value is True:
        return {"norm_obs": True, "norm_reward": True}
    if isinstance(value, Mapping):
        allowed = {"norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon"}
        bad = sorted(set(value) - allowed)
        if bad:
            raise ValueError(f"normalize: unknown VecNormalize option(s) {bad}; valid: {', '.join(sorted(allowed))}")
        return {"norm_obs": True, "norm_reward": True, **dict(value)}
    raise ValueError(f"normalize must be a bool or a dict of VecNormalize options, got {value!r}")


# ---------------------------------------------------------------------------- files
def load_hyperparams(algo: str, env_id: str, path: str | Path | None = None) -> dict[str, Any]:
    """The entry ``env_id`` of the zoo YAML file ``path`` (default the packaged one), checked.

    Returns a plain (JSON) dict: zoo's keys as given (``normalize`` as :func:`normalize_options`
    returns it, ``n_timesteps`` / ``n_envs`` as ints), ``policy_kwargs`` parsed, every other key a
    constructor argument of ``algo``. Unknown keys, a missing env entry, a policy other than
    ``MlpPolicy`` or a value of a kind the constructor's annotation does not admit (a string for
    ``learning_rate``, a float for ``n_steps``: :func:`constructor_kinds`) or out of its range (``n_steps=0``,
    ``gamma=1.5``: :func:`check_values`) raise ``ValueError`` naming the problem.
    """
    import yaml

    path = Path(path) if path is not None else default_hyperparams_file(algo)
    if not path.is_file():
        raise ValueError(f"hyper-parameter file not found: {str(path)!r}")
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(doc, Mapping) or env_id not in doc:
        keys = ", ".join(map(str, doc)) if isinstance(doc, Mapping) else "none"
        raise ValueError(f"{path} has no entry for {env_id!r} (entries: {keys})")
    entry = dict(doc[env_id] or {})
    return check_hyperparams(algo, entry, where=f"{path}[{env_id}]")


def check_hyperparams(algo: str, entry: Mapping[str, Any], where: str = "hyper-parameters") -> dict[str, Any]:
    """``entry`` (zoo keys and constructor arguments) checked and parsed (see :func:`load_hyperparams`)."""
    hp = dict(entry)
    unsupported = sorted(k for k in hp if k in ZOO_KEYS and k not in _SUPPORTED_ZOO_KEYS)
    if unsupported:
        raise ValueError(f"{where}: zoo key(s) {unsupported} are not supported by pdilc_gym.agents.train")
    valid = constructor_args(algo)
    unknown = sorted(set(hp) - valid - set(_SUPPORTED_ZOO_KEYS))
    if unknown:
        raise ValueError(f"{where}: unknown {algo.upper()} hyper-parameter(s) {unknown}; valid: "
                         f"{', '.join(sorted(valid | set(_SUPPORTED_ZOO_KEYS)))}")
    if hp.get("policy", "MlpPolicy") != "MlpPolicy":
        raise ValueError(f"{where}: policy must be 'MlpPolicy', got {hp['policy']!r}")
    hp["policy"] = "MlpPolicy"
    if isinstance(hp.get("policy_kwargs"), str):
        hp["policy_kwargs"] = parse_zoo_string(hp["policy_kwargs"])
    if "policy_kwargs" in hp and not isinstance(hp["policy_kwargs"], Mapping):
        raise ValueError(f"{where}: policy_kwargs must be a dict, got {hp['policy_kwargs']!r}")
    for k in ("n_envs", "n_timesteps"):
        if k in hp:
            v = hp[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 1 or v != int(v):
                raise ValueError(f"{where}: {k} must be a positive integer, got {v!r}")
            hp[k] = int(v)
    norm = normalize_options(hp.get("normalize", False))
    if "normalize_kwargs" in hp:
        norm = {**(norm or {}), **normalize_options(dict(hp.pop("normalize_kwargs")))}
    hp["normalize"] = norm if norm is not None else False
    _check_noise(algo, hp, where)
    for k, v in list(hp.items()):  # zoo writes some schedules as strings: "lin_3e-4"
        if isinstance(v, str) and v.startswith("lin_") and k in ("learning_rate", "clip_range"):
            raise ValueError(f"{where}: {k}={v!r}: linear schedules are not supported here; give a number")
    _check_types(algo, hp, where)
    check_values(algo, hp, where)
    return hp


def _check_noise(algo: str, hp: Mapping[str, Any], where: str) -> None:
    """zoo's ``noise_type`` / ``noise_std`` (off-policy action noise)."""
    if "noise_type" not in hp and "noise_std" not in hp:
        return
    if hp.get("noise_type") not in NOISE_TYPES:
        raise ValueError(f"{where}: noise_type must be one of {', '.join(NOISE_TYPES)}, got {hp.get('noise_type')!r}")
    std = hp.get("noise_std")
    if isinstance(std, bool) or not isinstance(std, (int, float)) or not std > 0:
        raise ValueError(f"{where}: noise_std must be a positive number, got {std!r}")
    if "action_noise" not in constructor_args(algo):
        raise ValueError(f"{where}: {algo.upper()} takes no action noise (noise_type/noise_std)")


# ---------------------------------------------------------------------------- value ranges
#: The valid numbers of each hyper-parameter (and of the ``policy_kwargs`` / ``normalize`` options of these names):
#: ``">= 1"``, ``"> 0"``, an interval ``"(0, 1]"``, alternatives joined by ``" or "``. Outside them SB3 asserts or
#: crashes (some only after a rollout: ``n_epochs=0``, ``policy_delay=0``) or the value means nothing (a negative
#: count, ``gamma > 1``). What SB3 only warns about (a rollout not a multiple of ``batch_size``) is not refused.
_RANGES = {
    **dict.fromkeys(("n_steps", "n_epochs", "batch_size", "buffer_size", "train_freq", "policy_delay",
                     "target_update_interval", "n_critic_updates", "cg_max_steps", "line_search_max_iter", "n_delta",
                     "n_top", "n_eval_episodes", "stats_window_size", "n_critics", "n_quantiles"), ">= 1"),
    **dict.fromkeys(("learning_starts", "top_quantiles_to_drop_per_net", "ent_coef", "vf_coef", "target_policy_noise",
                     "target_noise_clip"), ">= 0"),
    **dict.fromkeys(("learning_rate", "clip_range", "clip_range_vf", "max_grad_norm", "target_kl", "delta_std",
                     "clip_obs", "clip_reward", "epsilon"), "> 0"),
    "gamma": "[0, 1]", "tau": "(0, 1]", "gae_lambda": "[0, 1]", "line_search_shrinking_factor": "(0, 1)",
}  # (not gradient_steps: off_policy_algorithm.py takes 0, no update, and any negative, as many as the rollout's steps)
#: Policy arguments the algorithm passes itself (``use_sde``: a hyper-parameter of its own).
_POLICY_RESERVED = ("self", "observation_space", "action_space", "lr_schedule", "use_sde")


def _in_range(value: float, rule: str) -> bool:
    """Whether the number ``value`` satisfies ``rule`` (:data:`_RANGES`)."""
    for part in rule.split(" or "):
        if part[0] in "([":
            lo, hi = (float(x) for x in part[1:-1].split(","))
            ok = (value > lo if part[0] == "(" else value >= lo) and (value < hi if part[-1] == ")" else value <= hi)
        else:
            op, _, num = part.rpartition(" ")
            ok = {">=": value >= float(num), ">": value > float(num), "": value == float(num)}[op]
        if ok:
            return True
    return False


def _range_error(name: str, value: Any) -> str | None:
    """None if ``value`` (of ``name``) is not a number or is in its :data:`_RANGES`, else the range in words."""
    rule = _RANGES.get(name)
    if rule is None or isinstance(value, bool) or not isinstance(value, (int, float)) or _in_range(value, rule):
        return None
    return ("in " if rule[0] in "([" else "") + rule


def _number(text: str) -> float | None:
    """``float(text)`` as SB3 converts a string (None: not a finite number)."""
    try:
        v = float(text)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def check_values(algo: str, hp: Mapping[str, Any], where: str = "hyper-parameters", n_envs: int | None = None) -> None:
    """Refuse the values of ``hp`` (known keys of the right kinds: :func:`check_hyperparams` calls this) that SB3
    asserts on or crashes on, or that mean nothing, with a ``ValueError`` naming the key, the value and the valid
    range: numbers outside :data:`_RANGES`, an ``ent_coef`` / ``target_entropy`` string SB3 cannot read, PPO's
    ``batch_size=1`` with ``normalize_advantage``, ``policy_kwargs`` (the ``MlpPolicy``'s options, their kinds,
    ``net_arch``, ``activation_fn``) and the ``normalize`` options. With ``n_envs`` (the run's: ``--n-envs`` or the
    file's) the rollout's rules too: ``n_steps * n_envs > 1`` (PPO, TRPO with ``normalize_advantage``) and
    ``train_freq`` in episodes with one env only.

    >>> check_values("ppo", {"n_steps": 0})
    Traceback (most recent call last):
    ...
    ValueError: hyper-parameters: n_steps must be >= 1, got 0 (PPO's default: 2048)
    >>> check_values("sac", {"ent_coef": "auto_0.1", "gradient_steps": -1, "train_freq": [1, "episode"]}, n_envs=1)
    """
    params = inspect.signature(algo_class(algo).__init__).parameters
    for name, value in hp.items():
        if name == "ent_coef" and isinstance(value, str):  # sac.py _setup_model: "auto", "auto_<init>" or float(value)
            auto = value.startswith("auto")
            num = _number((value.split("_")[1] if "_" in value else "1") if auto else value)
            if num is None or not (num > 0 if auto else num >= 0):
                raise ValueError(f"{where}: ent_coef must be a number >= 0, 'auto' or 'auto_<initial value > 0>', "
                                 f"got {value!r}")
            continue
        if name == "target_entropy" and isinstance(value, str) and value != "auto" and _number(value) is None:
            raise ValueError(f"{where}: target_entropy must be a number or 'auto', got {value!r}")  # sac.py: float()
        rng = _range_error(name, value[0] if name == "train_freq" and isinstance(value, (list, tuple)) else value)
        if rng:
            default = f" ({algo.upper()}'s default: {params[name].default!r})" if name in params else ""
            raise ValueError(f"{where}: {name} must be {rng}, got {value!r}{default}")
    if algo == "ppo" and hp.get("normalize_advantage", True) and hp.get("batch_size") == 1:  # ppo.py: batch_size > 1
        raise ValueError(f"{where}: batch_size must be >= 2 when normalize_advantage is true (PPO normalizes each "
                         "mini-batch's advantages), got 1")
    _check_policy_kwargs(algo, hp, where)
    norm = hp.get("normalize")
    for name, value in (norm.items() if isinstance(norm, Mapping) else ()):  # VecNormalize's options
        flag = name in ("norm_obs", "norm_reward")
        words = _kind_error(frozenset({"bool"} if flag else {"int", "float"}), value) or _range_error(name, value)
        if words:
            raise ValueError(f"{where}: normalize.{name} must be {words}, got {value!r}")
    if n_envs is not None:
        _check_rollout(algo, hp, int(n_envs), where)


def _check_policy_kwargs(algo: str, hp: Mapping[str, Any], where: str) -> None:
    """``policy_kwargs``: options of the ``MlpPolicy``, of the kinds its annotations admit, in :data:`_RANGES`."""
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

    pk = hp.get("policy_kwargs") or {}
    cls = algo_class(algo)
    params = {k: p for k, p in inspect.signature(cls.policy_aliases["MlpPolicy"].__init__).parameters.items()
              if k not in _POLICY_RESERVED}
    unknown = sorted(set(pk) - set(params))
    if unknown:
        raise ValueError(f"{where}: unknown policy_kwargs option(s) {unknown} of {algo.upper()}'s MlpPolicy; "
                         f"valid: {', '.join(sorted(params))}")
    for name, value in pk.items():
        kinds = _kinds(params[name].annotation)
        words = (_kind_error(kinds, value) if kinds else None) or _range_error(name, value)
        if words:
            raise ValueError(f"{where}: policy_kwargs.{name} must be {words}, got {value!r}")
    act = pk.get("activation_fn", "nn.Tanh")
    if not (isinstance(act, str) and act in ALLOWED_NAMES):  # sb3_kwargs looks the name up in torch.nn
        raise ValueError(f"{where}: policy_kwargs.activation_fn must be one of {', '.join(sorted(ALLOWED_NAMES))}, "
                         f"got {act!r}")
    on_policy = issubclass(cls, OnPolicyAlgorithm)
    if on_policy and pk.get("squash_output") and not hp.get("use_sde"):  # policies.py ActorCriticPolicy asserts
        raise ValueError(f"{where}: policy_kwargs.squash_output=true needs use_sde=true, "
                         f"got use_sde={hp.get('use_sde', False)!r}")
    if pk.get("net_arch") is not None:  # ARS's policy: a list only
        keys = ("pi", "vf") if on_policy else ("pi", "qf") if issubclass(cls, OffPolicyAlgorithm) else ()
        _check_net_arch(pk["net_arch"], keys, on_policy, where)


def _check_net_arch(arch: Any, keys: tuple[str, ...], on_policy: bool, where: str) -> None:
    """SB3's ``net_arch``: a list of layer sizes, or (``keys``) a dict of them per network: on-policy ``pi`` / ``vf``
    (either; torch_layers.py ``MlpExtractor``), off-policy both ``pi`` and ``qf`` (``get_actor_critic_arch``)."""
    value = arch[0] if on_policy and isinstance(arch, list) and arch and isinstance(arch[0], dict) else arch  # SB3 < 1.8's form

    def layers(x: Any) -> bool:
        return isinstance(x, list) and all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in x)

    if layers(value) or (isinstance(value, dict) and keys and set(value) <= set(keys)
                         and (on_policy or set(value) == set(keys)) and all(map(layers, value.values()))):
        return
    words = "a list of layer sizes (integers >= 1)"
    if keys:
        words += f" or a dict of such lists with keys {(' and/or ' if on_policy else ' and ').join(keys)}"
    raise ValueError(f"{where}: policy_kwargs.net_arch must be {words}, got {arch!r}")


def _check_rollout(algo: str, hp: Mapping[str, Any], n_envs: int, where: str) -> None:
    """The rules that depend on the run's ``n_envs``."""
    args = constructor_args(algo)
    if {"n_steps", "normalize_advantage"} <= args and hp.get("normalize_advantage", True):  # ppo.py, trpo.py assert
        steps = hp.get("n_steps", _default(algo, "n_steps"))
        if steps * n_envs <= 1:
            raise ValueError(f"{where}: n_steps * n_envs must be > 1 when normalize_advantage is true ({algo.upper()} "
                             f"normalizes the rollout's advantages), got n_steps={steps} with n_envs={n_envs}")
    freq = hp.get("train_freq")
    if isinstance(freq, (list, tuple)) and freq[1] == "episode" and n_envs > 1:  # off_policy_algorithm.py asserts
        raise ValueError(f"{where}: train_freq={list(freq)!r} (in episodes) needs n_envs=1, got n_envs={n_envs}; "
                         "with several envs give train_freq in steps")


def merge_overrides(hp: Mapping[str, Any], overrides: Mapping[str, Any], algo: str) -> dict[str, Any]:
    """``hp`` with ``--hp`` ``overrides`` (``policy_kwargs`` merged key by key), checked again."""
    out = {**hp}
    over = dict(overrides)
    if isinstance(over.get("policy_kwargs"), str):
        over["policy_kwargs"] = parse_zoo_string(over["policy_kwargs"])
    if isinstance(over.get("policy_kwargs"), Mapping):
        out["policy_kwargs"] = {**dict(out.get("policy_kwargs") or {}), **over.pop("policy_kwargs")}
    out.update(over)
    return check_hyperparams(algo, out, where="--hp")


def sb3_kwargs(hp: Mapping[str, Any], n_actions: int) -> dict[str, Any]:
    """The constructor keyword arguments of ``hp`` (zoo keys dropped; activation names -> ``torch.nn``
    classes; zoo's ``noise_type`` / ``noise_std`` -> an ``action_noise`` of ``n_actions`` components)."""
    kw = {k: v for k, v in hp.items() if k not in ZOO_KEYS}
    if "noise_type" in hp:
        import numpy as np
        from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

        cls = NormalActionNoise if hp["noise_type"] == "normal" else OrnsteinUhlenbeckActionNoise
        kw["action_noise"] = cls(np.zeros(n_actions), float(hp["noise_std"]) * np.ones(n_actions))
    pk = dict(kw.get("policy_kwargs") or {})
    if isinstance(pk.get("activation_fn"), str):
        from torch import nn

        pk["activation_fn"] = getattr(nn, ALLOWED_NAMES[pk["activation_fn"]])
    if "policy_kwargs" in kw:
        kw["policy_kwargs"] = pk
    if isinstance(kw.get("train_freq"), list):  # JSON / YAML's [1, "episode"]: SB3 takes a tuple (as zoo does)
        kw["train_freq"] = tuple(kw["train_freq"])
    return kw


def hyperparams(algo: str, overrides: Mapping[str, Any] | None = None, env_id: str = "PDILCStage-v0",
                path: str | None = None) -> dict[str, Any]:
    """The SB3 constructor arguments of the YAML entry ``env_id`` for ``algo`` with ``overrides``
    (zoo's own keys ``n_envs``, ``normalize``, ``noise_*``, ... left out); unknown names raise ``ValueError``.

    >>> hyperparams("ppo", {"n_steps": 32})["n_steps"], "n_envs" in hyperparams("ppo")
    (32, False)
    """
    hp = load_hyperparams(algo, env_id, path)
    hp = merge_overrides(hp, overrides, algo) if overrides else hp
    return {k: v for k, v in hp.items() if k not in ZOO_KEYS}


def whole_rollouts_note(model, remaining: int) -> str | None:
    """What an on-policy ``model`` (PPO, TRPO) trains of ``remaining`` steps when they are not whole
    rollouts of ``n_envs x n_steps`` (it collects whole rollouts only, so it trains more), or that ARS
    (whole iterations of whole episodes) may train more; None otherwise."""
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

    if remaining > 0 and type(model).__name__ == "ARS":  # sb3-contrib's: whole iterations, of whole episodes
        episodes = 2 * int(model.n_delta)
        return (f"ARS trains whole iterations of 2 x n_delta = {episodes} episodes (each to its end): {remaining:,} "
                "steps requested, at least one iteration trained, so it may train more")
    if not isinstance(model, OnPolicyAlgorithm) or remaining <= 0:
        return None
    rollout = int(model.n_envs) * int(model.n_steps)
    trained = -(-int(remaining) // rollout) * rollout
    if trained == remaining:
        return None
    return (f"{type(model).__name__} trains whole rollouts of n_envs x n_steps = {model.n_envs} x {model.n_steps} "
            f"= {rollout:,} steps: {remaining:,} steps requested, {trained:,} trained")
