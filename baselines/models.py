"""Trained Stable-Baselines3 models as policies, with the rl-zoo ``vecnormalize.pkl`` beside them.

A model file (``*.zip``, optionally ``algo:path.zip``) is scored with its ``predict``. When a
``vecnormalize.pkl`` lies beside it (rl-zoo's layout ``<algo>/<env>_<n>/<env>.zip`` with
``<algo>/<env>_<n>/<env>/vecnormalize.pkl``, or in the model's own folder), its observation
statistics are applied as SB3's ``VecNormalize`` does in evaluation mode:
``clip((obs - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)`` (rewards are not used by a policy).

Reading the statistics runs no code from the file: :func:`load_vecnormalize_stats` unpickles with
an allow-list that builds numpy arrays and dtypes and turns every other class into a plain record
(SB3's ``VecNormalize`` and ``RunningMeanStd``, gymnasium spaces), never calling anything else. A
file that needs any other callable is refused (:class:`UnsafeFileError`) with a message naming
``trust_model`` (the scorer's ``--trust-model``), which loads it with plain :mod:`pickle` and so
runs whatever code it holds. A file that cannot be read at all is refused too: scoring a model
without the normalisation it was trained with gives different numbers.

The model ``.zip`` itself is loaded by :func:`~pdilc_gym.baselines.model_loading.load_sb3_model`:
by default without unpickling anything (the policy rebuilt from the environment's spaces and the
saved configuration, the weights read with ``torch.load(..., weights_only=True)``), after checking
the model's observation and action spaces against the environment's (:class:`SpaceMismatchError`
before any episode); ``trust_model`` is SB3's plain ``load`` (runs code from the file).
"""

from __future__ import annotations

import collections
import io
import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np

try:  # numpy >= 2
    from numpy._core import multiarray as _multiarray
except ImportError:  # pragma: no cover - numpy 1.x
    from numpy.core import multiarray as _multiarray

from pdilc_gym.baselines.model_loading import (
    MODEL_ALGOS,
    SB3_ALGOS,
    SpaceMismatchError,
    UnsafeFileError,
    detect_sb3_algo,
    load_sb3_model,
    read_model_data,
)
from pdilc_gym.baselines.settings import env_settings
from pdilc_gym.envs.config import FILTER_ACTION_NAMES
from pdilc_gym.laws import LAWS, gain_names

__all__ = ["SB3_ALGOS", "MODEL_ALGOS", "SB3Policy", "is_model_path", "detect_sb3_algo", "model_action_shape", "law_action_shape",
           "model_laws", "find_vecnormalize", "load_vecnormalize_stats", "VecNormalizeStats", "UnsafeFileError",
           "SpaceMismatchError", "load_sb3_model", "split_model_name"]


def is_model_path(name: str) -> bool:
    """True when ``name`` names a model file (``*.zip``, optionally ``algo:`` prefixed)."""
    algo, _, rest = name.partition(":")
    path = rest if algo.lower() in MODEL_ALGOS and rest else name
    return path.endswith(".zip") or os.path.isfile(path)


def _split_model_name(name: str) -> tuple[str | None, str]:
    algo, _, rest = name.partition(":")
    if algo.lower() in MODEL_ALGOS and rest:
        return algo.lower(), rest
    return None, name


def model_action_shape(path: str) -> tuple[int, ...] | None:
    """The action-space shape saved in an SB3 ``.zip`` (read from its ``data`` without unpickling)."""
    _, file = _split_model_name(path)
    try:
        return tuple(int(n) for n in read_model_data(file)["action_space"]["_shape"])
    except (OSError, KeyError, TypeError, ValueError):
        return None


def law_action_shape(law: str, action_set: str = "gains") -> tuple[int]:
    """The action shape of ``law``'s env with ``action_set``: its gains, then the filter components
    (:data:`pdilc_gym.envs.config.FILTER_ACTION_NAMES`) for ``"gains+filter"``."""
    return (len(gain_names(law)) + (len(FILTER_ACTION_NAMES) if action_set == "gains+filter" else 0),)


def model_laws(path: str, action_set: str = "gains") -> tuple[str, ...]:
    """The laws whose action space has the shape of the model's (every law if it cannot be read)."""
    shape = model_action_shape(path)
    if shape is None:
        return LAWS
    return tuple(law for law in LAWS if shape == law_action_shape(law, action_set))


def split_model_name(name: str) -> tuple[str | None, str]:
    """``algo:path.zip`` to ``(algo, path)``; a plain path to ``(None, path)``."""
    return _split_model_name(name)


# ---------------------------------------------------------------------------- VecNormalize
class _Record:
    """What the allow-list unpickler builds for an allowed class: its pickled state, nothing else."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.__dict__["_args"] = args

    def __setstate__(self, state: Any) -> None:
        if isinstance(state, tuple) and len(state) == 2 and isinstance(state[1], dict):
            state = dict(state[0] or {}, **state[1])  # (dict state, slot state)
        if isinstance(state, dict):
            self.__dict__.update(state)
        else:
            self.__dict__["_state"] = state


#: Classes whose instances are rebuilt as :class:`_Record` (their data only).
_RECORD_CLASSES = {
    ("stable_baselines3.common.vec_env.vec_normalize", "VecNormalize"),
    ("stable_baselines3.common.running_mean_std", "RunningMeanStd"),
    ("gymnasium.spaces.box", "Box"), ("gymnasium.spaces.dict", "Dict"), ("gymnasium.spaces.discrete", "Discrete"),
    ("gymnasium.spaces.multi_discrete", "MultiDiscrete"), ("gymnasium.spaces.multi_binary", "MultiBinary"),
    ("numpy.random._generator", "Generator"), ("numpy.random._pcg64", "PCG64"),
    ("numpy.random._pickle", "__generator_ctor"), ("numpy.random._pickle", "__bit_generator_ctor"),
    ("numpy.random._pickle", "__randomstate_ctor"),
}
#: Data constructors allowed as themselves (numpy arrays, dtypes and scalars; plain containers).
_ALLOWED = {
    **{(m, "_reconstruct"): _multiarray._reconstruct for m in ("numpy.core.multiarray", "numpy._core.multiarray")},
    **{(m, "scalar"): _multiarray.scalar for m in ("numpy.core.multiarray", "numpy._core.multiarray")},
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("builtins", "set"): set, ("builtins", "frozenset"): frozenset, ("builtins", "slice"): slice,
    ("collections", "OrderedDict"): collections.OrderedDict,
}


def _reconstructor(cls, base, state):
    if not (isinstance(cls, type) and issubclass(cls, _Record)):
        raise UnsafeFileError(f"copyreg._reconstructor of {cls!r}")
    return cls()


class _AllowListUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if (module, name) in _RECORD_CLASSES or module.startswith("numpy.random."):  # spaces' seeded generators
            return type(name, (_Record,), {"__module__": module})
        if (module, name) == ("copyreg", "_reconstructor"):
            return _reconstructor
        fn = _ALLOWED.get((module, name))
        if fn is None:
            raise UnsafeFileError(f"it needs {module}.{name}")
        return fn


class VecNormalizeStats:
    """Observation statistics of an SB3 ``VecNormalize`` (evaluation mode: applied, not updated).

    >>> s = VecNormalizeStats(mean=np.array([1.0, 2.0]), var=np.array([4.0, 1.0]), epsilon=0.0, clip_obs=10.0)
    >>> s.normalize(np.array([3.0, 2.0])).tolist()
    [1.0, 0.0]
    """

    def __init__(self, mean, var, epsilon: float = 1e-8, clip_obs: float = 10.0, norm_obs: bool = True,
                 path: str | None = None) -> None:
        self.mean = np.asarray(mean, dtype=np.float64)
        self.var = np.asarray(var, dtype=np.float64)
        self.epsilon = float(epsilon)
        self.clip_obs = float(clip_obs)
        self.norm_obs = bool(norm_obs)
        self.path = path
        if self.mean.shape != self.var.shape or not (np.all(np.isfinite(self.mean)) and np.all(self.var >= 0)):
            raise ValueError(f"{path or 'VecNormalize statistics'}: mean and var must be finite arrays of one shape")

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """SB3's ``VecNormalize.normalize_obs`` (float32, like the observation space)."""
        obs = np.asarray(obs)
        if not self.norm_obs:
            return obs
        if obs.shape[-1:] != self.mean.shape[-1:]:
            raise ValueError(f"{self.path}: statistics of shape {self.mean.shape} for observations of shape {obs.shape}")
        out = np.clip((obs - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip_obs, self.clip_obs)
        return out.astype(np.float32)


def find_vecnormalize(model_path: str | os.PathLike) -> Path | None:
    """The ``vecnormalize.pkl`` of a model file: rl-zoo's ``<dir>/<stem>/vecnormalize.pkl``, else ``<dir>/vecnormalize.pkl``."""
    p = Path(model_path)
    for cand in (p.parent / p.stem / "vecnormalize.pkl", p.parent / "vecnormalize.pkl"):
        if cand.is_file():
            return cand
    return None


def load_vecnormalize_stats(path: str | os.PathLike, trust: bool = False) -> VecNormalizeStats:
    """Read a ``vecnormalize.pkl`` without running code from it (``trust``: plain :mod:`pickle`).

    Raises
    ------
    UnsafeFileError
        The file needs something beyond the allow-list (the message names ``--trust-model``).
    ValueError
        The file cannot be read, or holds no usable observation statistics.
    """
    data = Path(path).read_bytes()
    try:
        obj = pickle.loads(data) if trust else _AllowListUnpickler(io.BytesIO(data)).load()
    except UnsafeFileError as exc:
        raise UnsafeFileError(
            f"{path}: the VecNormalize statistics cannot be read without running code from the file ({exc}); "
            "pass --trust-model (trust_model=True) to load it with full unpickling if you trust the file"
        ) from None
    except Exception as exc:  # noqa: BLE001 - any unreadable file is refused, with its reason
        raise ValueError(f"{path}: cannot read the VecNormalize statistics: {type(exc).__name__}: {exc}") from None
    state = getattr(obj, "__dict__", {})
    rms = state.get("obs_rms")
    mean, var = getattr(rms, "mean", None), getattr(rms, "var", None)
    if not isinstance(mean, np.ndarray) or not isinstance(var, np.ndarray):
        raise ValueError(f"{path}: no observation statistics (obs_rms.mean/var arrays) found; a Dict-observation "
                         "VecNormalize is not supported")
    return VecNormalizeStats(mean, var, state.get("epsilon", 1e-8), state.get("clip_obs", 10.0),
                             state.get("norm_obs", True), str(path))


class SB3Policy:
    """A trained Stable-Baselines3 model as a policy (its ``predict`` is the model's).

    Parameters
    ----------
    path : str
        The model ``.zip`` (``algo:path.zip`` forces the algorithm).
    env : gymnasium.Env
        The environment it is scored on (law and contour come from it); the model's observation
        and action spaces must be the environment's (checked before anything is loaded).
    trust_model : bool
        Load the model and a ``vecnormalize.pkl`` beside it with full unpickling (runs code from
        them); by default neither is unpickled (:func:`load_sb3_model`, :func:`load_vecnormalize_stats`).

    Attributes
    ----------
    vecnormalize : VecNormalizeStats or None
        The observation statistics applied before the model's ``predict``.

    Raises
    ------
    SpaceMismatchError
        The model's observation or action space is not the environment's.
    UnsafeFileError
        The model or its statistics cannot be read without running code (names ``--trust-model``).
    """

    laws = LAWS
    description = "trained Stable-Baselines3 model"

    def __init__(self, path: str, env, trust_model: bool = False) -> None:
        algo, file = _split_model_name(path)
        if not os.path.isfile(file):
            raise FileNotFoundError(f"model file not found: {file!r}")
        self.settings = env_settings(env)
        self.algo = algo or detect_sb3_algo(file)
        stats = find_vecnormalize(file)
        self.vecnormalize = load_vecnormalize_stats(stats, trust=trust_model) if stats is not None else None
        obs_shape = tuple(env.observation_space.shape)
        if self.vecnormalize is not None and self.vecnormalize.norm_obs and self.vecnormalize.mean.shape != obs_shape:
            raise SpaceMismatchError(f"{stats}: statistics of shape {self.vecnormalize.mean.shape} for the environment's "
                                     f"observations of shape {obs_shape}")
        self.model = load_sb3_model(file, env, algo=self.algo, trust=trust_model)
        self.name = path

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """The model's ``predict`` on the (normalised, when a ``vecnormalize.pkl`` was found) observation."""
        if self.vecnormalize is not None:
            observation = self.vecnormalize.normalize(observation)
        return self.model.predict(observation, state=state, episode_start=episode_start, deterministic=deterministic)


def check_model_loads(path: str, env, trust_model: bool = False) -> None:
    """Load the model once as a run will (:class:`SB3Policy`), so that a file the safe loader refuses (an
    unknown policy class, a payload it will not unpickle) is refused before any run, not run by run
    after the other policies have run. Raises what :class:`SB3Policy` raises (``ValueError`` subclasses);
    any other failure of the load (SB3's full load under ``trust_model``) as a ``ValueError`` naming it."""
    try:
        SB3Policy(path, env, trust_model=trust_model)
    except ValueError:
        raise
    except ModuleNotFoundError as exc:
        from pdilc_gym._ray import extra_hint, missing_rl_module

        if missing_rl_module(exc):
            raise ValueError(f"{path}: loading a model needs the rl extra ({exc.name} is not installed): "
                             f"{extra_hint('rl')}") from None
        raise ValueError(f"{path}: the model cannot be loaded ({type(exc).__name__}: {exc})") from exc
    except Exception as exc:  # noqa: BLE001 - what a (trusted) load of a foreign file can raise is open
        raise ValueError(f"{path}: the model cannot be loaded ({type(exc).__name__}: {exc})") from exc


def check_model_trials(path: str, trained: Any, trials: int, advice: str = "score") -> None:
    """Refuse to run a model with another trial budget than its record's ``trained`` (None: no record says):
    its ``trial_fraction`` observation is the trial / max_trials, so another budget shows it other
    observations. ``advice``: the command that gives the remedy (``"score"`` or ``"evaluate"``)."""
    if trained is not None and int(trained) != int(trials):
        raise ValueError(f"{path}: the model was trained for max_trials={int(trained)} (its observation's "
                         f"trial_fraction is the trial / {int(trained)}); --trials {trials} would show it other "
                         f"observations: {advice} it with --trials {int(trained)}")
