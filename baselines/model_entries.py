"""The training entries of an SB3 model file, rebuilt from what its ``data`` JSON shows, without unpickling.

SB3 saves every entry that is not plain JSON as a cloudpickle, next to the readable fields of the object
(``str()`` of those that are not JSON). :func:`pdilc_gym.baselines.model_loading.load_sb3_model` hands SB3 a
replacement for each such entry. For prediction a placeholder does (schedules, action noise and
``train_freq`` are read in training only); a model loaded to be trained on (``attach_env=True``:
``agents.train --trained-agent``) needs the entries themselves, or its training would silently change (a
learning-rate schedule become 0, TD3 lose its exploration noise). This module rebuilds the ones SB3 ships:

* schedules: ``ConstantSchedule(val=...)`` and ``LinearSchedule(start=..., end=..., end_fraction=...)``, bare
  or in ``FloatSchedule(...)`` (rl-zoo's ``lin_<x>`` is a closure: not rebuilt);
* action noise: ``NormalActionNoise`` (alone or the base of a ``VectorizedActionNoise``: SB3 vectorises it
  again for the run's ``n_envs``) and a bare ``OrnsteinUhlenbeckActionNoise`` (its theta and dt are fields);
* ``train_freq``: the ``TrainFreq(n, TrainFrequencyUnit(unit))`` pickle, parsed (:mod:`pickletools`, nothing
  executed) when its opcodes are exactly that;
* the buffer classes: SB3's own (``None`` lets SB3 pick the one of the spaces).

Each function returns :data:`UNKNOWN` for what it cannot rebuild; the loader then refuses a model to be trained.

>>> import base64, pickle
>>> schedule_from({"value_schedule": "LinearSchedule(start=0.0003, end=0.0, end_fraction=1.0)"})(0.5)
0.00015
>>> schedule_from({"value_schedule": "MySchedule()"}) is UNKNOWN
True
"""

from __future__ import annotations

import base64
import math
import pickletools
import re
from typing import Any

import numpy as np

from pdilc_gym._checks import is_real

__all__ = ["UNKNOWN", "is_number", "parse_array", "pickled_global", "schedule_from", "action_noise_from", "train_freq_from",
           "buffer_class_from"]

#: What a function returns for an entry it cannot rebuild.
UNKNOWN = object()

_NUM = r"([-+0-9.eE]+|inf|-inf)"
_CONSTANT = re.compile(rf"ConstantSchedule\(val={_NUM}\)")
_LINEAR = re.compile(rf"LinearSchedule\(start={_NUM}, end={_NUM}, end_fraction={_NUM}\)")
_NOISE = re.compile(r"(NormalActionNoise|OrnsteinUhlenbeckActionNoise)\(mu=(\[[^\]]*\]), sigma=(\[[^\]]*\])\)")
#: SB3's buffer classes (``None`` in their place lets SB3 choose the one of the spaces, as it did).
_SB3_BUFFERS = {("stable_baselines3.common.buffers", n) for n in
                ("ReplayBuffer", "DictReplayBuffer", "RolloutBuffer", "DictRolloutBuffer")}


def parse_array(text: Any, shape: tuple[int, ...]) -> np.ndarray | None:
    """``str(ndarray)`` back to an array (None when summarised with ``...`` or not of ``shape``)."""
    if not isinstance(text, str) or "..." in text:
        return None
    try:
        vals = np.array([float(t) for t in text.replace("[", " ").replace("]", " ").split()])
    except ValueError:
        return None
    n = int(np.prod(shape)) if shape else 1
    if vals.size == 1 and n > 1:
        vals = np.full(n, vals[0])
    return vals.reshape(shape) if vals.size == n else None


def is_number(value: Any) -> bool:
    """A finite real number (:func:`pdilc_gym._checks.is_real`, and finite), as a JSON field holds one."""
    return is_real(value) and math.isfinite(value)


def _strip_float_schedule(text: str) -> str:
    while text.startswith("FloatSchedule(") and text.endswith(")"):
        text = text[len("FloatSchedule("):-1]
    return text


def schedule_from(entry: Any):
    """The schedule a saved entry shows: SB3's constant or linear schedule (a callable of the progress
    remaining), else :data:`UNKNOWN`."""
    from stable_baselines3.common.utils import ConstantSchedule, FloatSchedule, LinearSchedule

    if not isinstance(entry, dict):
        return UNKNOWN
    if all(is_number(entry.get(k)) for k in ("start", "end", "end_fraction")):  # a bare LinearSchedule's fields
        return LinearSchedule(float(entry["start"]), float(entry["end"]), float(entry["end_fraction"]))
    if is_number(entry.get("val")):  # a bare ConstantSchedule's field
        return ConstantSchedule(float(entry["val"]))
    text = entry.get("value_schedule")
    if is_number(text):
        return FloatSchedule(float(text))
    text = _strip_float_schedule(str(text or ""))
    m = _CONSTANT.fullmatch(text)
    if m:
        return FloatSchedule(ConstantSchedule(float(m.group(1))))
    m = _LINEAR.fullmatch(text)
    if m:
        return FloatSchedule(LinearSchedule(*(float(g) for g in m.groups())))
    return UNKNOWN


def action_noise_from(entry: Any, n_actions: int):
    """The action noise a saved entry shows (SB3's normal noise, or a bare Ornstein-Uhlenbeck one), else
    :data:`UNKNOWN`."""
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    if not isinstance(entry, dict):
        return UNKNOWN
    kind = str(entry.get(":type:", ""))
    shape = (int(n_actions),)
    if kind.endswith(".VectorizedActionNoise'>"):
        m = _NOISE.fullmatch(str(entry.get("_base_noise", "")))
        if m is None or m.group(1) != "NormalActionNoise":  # the OU base's repr hides its theta and dt
            return UNKNOWN
        mu, sigma = parse_array(m.group(2), shape), parse_array(m.group(3), shape)
        return UNKNOWN if mu is None or sigma is None else NormalActionNoise(mu, sigma)
    if "float32" not in str(entry.get("_dtype", "float32")):
        return UNKNOWN
    mu, sigma = parse_array(entry.get("_mu"), shape), parse_array(entry.get("_sigma"), shape)
    if mu is None or sigma is None:
        return UNKNOWN
    if kind.endswith(".NormalActionNoise'>"):
        return NormalActionNoise(mu, sigma)
    if kind.endswith(".OrnsteinUhlenbeckActionNoise'>") and is_number(entry.get("_theta")) and is_number(entry.get("_dt")):
        initial = entry.get("initial_noise")
        initial = None if initial is None else parse_array(initial, shape)
        if entry.get("initial_noise") is not None and initial is None:
            return UNKNOWN
        return OrnsteinUhlenbeckActionNoise(mu, sigma, theta=float(entry["_theta"]), dt=float(entry["_dt"]),
                                            initial_noise=initial)
    return UNKNOWN


def _ops(entry: Any) -> list[tuple[str, Any]] | None:
    """The pickle's opcodes (name, argument), without the framing and memo ones; None if it does not parse."""
    try:
        raw = base64.b64decode(str(entry[":serialized:"]).encode(), validate=True)
        ops = [(op.name, arg) for op, arg, _ in pickletools.genops(raw)]
    except Exception:  # noqa: BLE001 - a pickle that does not parse is nothing rebuilt
        return None
    return [(n, a) for n, a in ops if n not in ("PROTO", "FRAME", "MEMOIZE", "BINPUT", "LONG_BINPUT", "PUT")]


def pickled_global(entry: Any) -> tuple[str, str] | None:
    """``(module, name)`` when a ``:serialized:`` entry is a plain reference to one class, else None.

    The pickle is parsed (:func:`pickletools.genops`), never executed.

    >>> import pickle, base64, collections
    >>> pickled_global({":serialized:": base64.b64encode(pickle.dumps(collections.OrderedDict)).decode()})
    ('collections', 'OrderedDict')
    >>> pickled_global({":serialized:": base64.b64encode(pickle.dumps([1])).decode()}) is None
    True
    """
    ops = _ops(entry) if isinstance(entry, dict) else None
    if ops is None:
        return None
    names = [name for name, _ in ops]
    if names == ["GLOBAL", "STOP"]:  # protocol 0-3: "module name"
        module, _, qual = str(ops[0][1]).partition(" ")
        return module, qual
    unicode = ("SHORT_BINUNICODE", "BINUNICODE", "BINUNICODE8", "UNICODE")
    if len(names) == 4 and names[0] in unicode and names[1] in unicode and names[2:] == ["STACK_GLOBAL", "STOP"]:
        return str(ops[0][1]), str(ops[1][1])
    return None


def train_freq_from(entry: Any):
    """``(n, "step" | "episode")`` of a ``TrainFreq`` pickle whose opcodes are exactly SB3's (parsed, not run),
    else :data:`UNKNOWN`."""
    ops = _ops(entry) if isinstance(entry, dict) else None
    module = "stable_baselines3.common.type_aliases"
    text = ("SHORT_BINUNICODE", "BINUNICODE", "UNICODE")
    if ops is None or len(ops) != 13:
        return UNKNOWN
    names = [n for n, _ in ops]
    ok = (names[0] in text and ops[0][1] == module and names[1] in text and ops[1][1] == "TrainFreq"
          and names[2] == "STACK_GLOBAL" and names[3] in ("BININT1", "BININT2", "BININT") and ops[3][1] > 0
          and (names[4] in ("BINGET", "LONG_BINGET", "GET") and ops[4][1] == 0 or names[4] in text and ops[4][1] == module)
          and names[5] in text and ops[5][1] == "TrainFrequencyUnit" and names[6] == "STACK_GLOBAL"
          and names[7] in text and ops[7][1] in ("step", "episode")
          and names[8:] == ["TUPLE1", "REDUCE", "TUPLE2", "NEWOBJ", "STOP"])
    return (int(ops[3][1]), str(ops[7][1])) if ok else UNKNOWN


def buffer_class_from(entry: Any):
    """None (SB3 picks its buffer of the spaces) when the saved class is one of SB3's own buffers, else
    :data:`UNKNOWN`."""
    return None if pickled_global(entry) in _SB3_BUFFERS else UNKNOWN
