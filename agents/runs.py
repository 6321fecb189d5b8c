"""The files of a training run, written atomically (it imports only ``pdilc_gym._io`` and ``agents.jsonfmt``).

A run directory ``<out>/<name>/`` holds

* ``model.zip``, ``vecnormalize.pkl`` (only when the run normalizes), ``config.json``: the final model;
* ``best/{model.zip,vecnormalize.pkl,config.json}``: the model with the best validation score;
* ``checkpoints/<steps>/{model.zip,vecnormalize.pkl,replay_buffer.pkl,config.json}``: every
  ``checkpoint_freq`` steps (the replay buffer of an off-policy algorithm is kept in the latest
  checkpoint only: resuming needs no other, and each is tens of MB).

A bundle (``best/``, a checkpoint) is built in a hidden folder and swapped in as a whole
(:func:`pdilc_gym._io.atomic_output_dir`); the files at the run's root are each written to a
temporary file and renamed, the ``config.json`` last. ``model.json`` is a copy of ``config.json``
under the name ``MODEL.json`` beside ``MODEL.zip`` that :mod:`pdilc_gym.agents.evaluate` and the
scorer read today.

>>> import tempfile, pathlib
>>> run = pathlib.Path(tempfile.mkdtemp())
>>> for step in (100, 20, 300):
...     (run / "checkpoints" / str(step)).mkdir(parents=True)
...     _ = (run / "checkpoints" / str(step) / "model.zip").write_bytes(b"")
>>> latest_checkpoint(run).name, checkpoint_steps(run)
('300', [20, 100, 300])
"""

from __future__ import annotations

import hashlib
import importlib.util
import io
import json
import pickle
import platform
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pdilc_gym._io import OutputLocationError, atomic_output_dir, atomic_write_bytes, atomic_write_text, check_output_dir
from pdilc_gym.agents.jsonfmt import dumps

__all__ = [
    "MODEL_FILE",
    "TrainingInterrupted",
    "VECNORM_FILE",
    "REPLAY_FILE",
    "CONFIG_FILE",
    "save_bundle",
    "write_bundle_files",
    "write_best_record",
    "checkpoint_steps",
    "latest_checkpoint",
    "read_config",
    "drop_old_replay_buffers",
    "params_sha256",
    "versions",
    "restore_log",
    "sources_dirty",
    "remove_run",
    "repo_relative",
]

MODEL_FILE = "model.zip"
VECNORM_FILE = "vecnormalize.pkl"
REPLAY_FILE = "replay_buffer.pkl"
CONFIG_FILE = "config.json"
_EVALUATE_JSON = "model.json"  # MODEL.json beside MODEL.zip (what agents.evaluate reads today)


def _model_bytes(model) -> bytes:
    buf = io.BytesIO()
    model.save(buf)
    return buf.getvalue()


def _replay_bytes(model) -> bytes:
    buf = io.BytesIO()
    model.save_replay_buffer(buf)
    return buf.getvalue()


def write_bundle_files(folder: str | Path, model, vecnorm, doc: Mapping[str, Any], replay_buffer: bool = False) -> None:
    """Write ``model.zip``, ``vecnormalize.pkl`` (if ``vecnorm``), ``replay_buffer.pkl`` (if asked
    and the model has one) and ``config.json`` (+ ``model.json``) into ``folder``, each atomically,
    the configuration last."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(folder / MODEL_FILE, _model_bytes(model))
    if vecnorm is not None:
        atomic_write_bytes(folder / VECNORM_FILE, pickle.dumps(vecnorm))  # what VecNormalize.save writes
    if replay_buffer and getattr(model, "replay_buffer", None) is not None:
        atomic_write_bytes(folder / REPLAY_FILE, _replay_bytes(model))
    text = dumps(dict(doc))
    atomic_write_text(folder / _EVALUATE_JSON, text)
    atomic_write_text(folder / CONFIG_FILE, text)


def write_best_record(run_dir: str | Path, doc: Mapping[str, Any]) -> Path | None:
    """At the end of a run: ``best/config.json`` (and ``model.json``) become the run's final record
    plus ``"snapshot": {"model": "best", "timesteps": <its step>}``, so a best model copied out of the
    run (``agents/models/``) carries the whole training (steps, wall time, curves, every command) and
    says which step its weights are from. None if the run has no best model."""
    best = doc.get("best")
    folder = Path(run_dir) / "best"
    if not best or not (folder / MODEL_FILE).is_file():
        return None
    text = dumps({**dict(doc), "snapshot": {"model": "best", "timesteps": int(best["timesteps"])}})
    atomic_write_text(folder / _EVALUATE_JSON, text)
    atomic_write_text(folder / CONFIG_FILE, text)
    return folder / CONFIG_FILE


def save_bundle(folder: str | Path, model, vecnorm, doc: Mapping[str, Any], replay_buffer: bool = False) -> Path:
    """:func:`write_bundle_files` into a fresh hidden folder swapped in as ``folder`` as a whole."""
    with atomic_output_dir(folder) as tmp:
        write_bundle_files(tmp, model, vecnorm, doc, replay_buffer=replay_buffer)
    return Path(folder)


def checkpoint_steps(run_dir: str | Path) -> list[int]:
    """The steps of the complete checkpoints (those with a ``model.zip``) of ``run_dir``, ascending."""
    root = Path(run_dir) / "checkpoints"
    if not root.is_dir():
        return []
    return sorted(int(p.name) for p in root.iterdir() if p.name.isdigit() and (p / MODEL_FILE).is_file())


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    """The folder of the latest checkpoint of ``run_dir``, or None."""
    steps = checkpoint_steps(run_dir)
    return Path(run_dir) / "checkpoints" / str(steps[-1]) if steps else None


def read_config(folder: str | Path) -> dict[str, Any]:
    """The ``config.json`` of a bundle folder."""
    with open(Path(folder) / CONFIG_FILE, encoding="utf-8") as fh:
        return json.load(fh)


def drop_old_replay_buffers(run_dir: str | Path) -> None:
    """Remove the replay buffers of every checkpoint but the latest."""
    steps = checkpoint_steps(run_dir)
    for s in steps[:-1]:
        p = Path(run_dir) / "checkpoints" / str(s) / REPLAY_FILE
        if p.is_file():
            p.unlink()


def params_sha256(model) -> str:
    """SHA-256 of the policy's parameters (names, shapes and bytes, in order): equal weights, equal hash."""
    h = hashlib.sha256()
    for name, p in model.policy.state_dict().items():
        a = p.detach().cpu().numpy()
        h.update(name.encode() + str(a.shape).encode() + str(a.dtype).encode() + a.tobytes())
    return h.hexdigest()


def versions() -> dict[str, str]:
    """The versions of Python and the packages a model depends on."""
    import gymnasium as gym
    import numpy as np
    import stable_baselines3
    import torch

    import pdilc_gym

    v = {"python": platform.python_version(), "numpy": np.__version__, "gymnasium": gym.__version__,
         "stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
         "pdilc_gym": pdilc_gym.__version__}
    try:
        import sb3_contrib

        v["sb3_contrib"] = sb3_contrib.__version__
    except ImportError:  # pragma: no cover
        pass
    return v


def sources_dirty() -> bool | None:
    """True when the package, baseline or agent sources differ from the commit (None if git cannot tell)."""
    import subprocess

    root = Path(__file__).resolve().parents[1]
    try:
        out = subprocess.run(["git", "status", "--porcelain", "--", "pdilc_gym", "baselines", "agents"], cwd=root,
                             capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return bool(out.stdout.strip()) if out.returncode == 0 else None


def restore_log(prev: Mapping[str, Any], log: dict[str, Any]) -> None:
    """Put a checkpoint's curves, episodes, checkpoints, best score, validation contours and
    training time (``prev``, its ``config.json``) into the run ``log`` of a resumed run."""
    tr = prev["training"]
    log["curve"], log["eval_curve"] = list(tr["curve"]), list(tr["eval_curve"])
    log["episodes"] = int(tr["episodes"])
    log["checkpoints"] = list(prev.get("checkpoints", []))
    log["best"] = {k: v for k, v in prev["best"].items() if k != "path"} if prev.get("best") else None
    log["eval_contours"] = list(prev["validation"].get("contours") or [])
    log["wall_offset_s"] = float(tr["wall_s"])
    log["tensorboard_dir"] = tr.get("tensorboard_dir")


def resume_options(cfg, env_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """What ``--resume`` must find unchanged in the checkpoint's configuration (``cfg``: a resolved ``TrainConfig``;
    ``env_kwargs``: its recorded env options), the seed too (``--name`` let another into the record)."""
    return {"algo": cfg.algo, "env_id": cfg.env, "contour": cfg.contour, "law": cfg.law, "max_trials": cfg.max_trials,
            "n_envs": cfg.n_envs, "seed": cfg.seed, "env_kwargs": dict(env_kwargs)}


def own_tensorboard(model, tensorboard, run_name: str, recorded: str | None) -> str | None:
    """Point ``model``'s logger at the run's own TensorBoard folder and return it (None without ``--tensorboard``):
    a resumed run's recorded folder when it lies in ``tensorboard``, else SB3's next ``<run_name>_<N>`` there. (SB3
    resumed into the highest ``_N`` of the name, which another run into the same folder may have taken.)"""
    if not tensorboard:
        return None
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.utils import get_latest_run_id

    root = Path(tensorboard)
    if recorded and Path(recorded).is_dir() and Path(recorded).resolve().parent == root.resolve():
        folder = str(recorded)
    else:
        folder = str(root / f"{run_name}_{get_latest_run_id(str(root), run_name) + 1}")
    model.set_logger(configure(folder, ["tensorboard"]))
    return folder


def repo_relative(path) -> str:
    """``path`` relative to the repository when it lies inside it (records that read the same on every clone)."""
    root = Path(__file__).resolve().parents[1]  # the repository (agents/ is at its top)
    try:
        return str(Path(path).resolve().relative_to(root))
    except ValueError:
        return str(path)


def remove_run(run_dir: str | Path) -> None:
    """Remove a previous run's files (``--overwrite``)."""
    shutil.rmtree(run_dir, ignore_errors=True)


def check_run_dir(cfg, resume_options: Mapping[str, Any] | None) -> None:
    """A training configuration's output (``cfg``: :class:`pdilc_gym.agents.train.TrainConfig`): the locations are
    writable; an existing run needs ``resume`` or ``overwrite``; ``resume`` a checkpoint whose configuration has
    ``resume_options`` (the algorithm, env and its options, ``n_envs``) and fewer steps than ``cfg.timesteps``."""
    try:
        check_output_dir(cfg.out)
        if cfg.tensorboard:
            check_output_dir(cfg.tensorboard, "--tensorboard")
    except OutputLocationError as exc:
        raise ValueError(str(exc)) from None
    if cfg.tensorboard and importlib.util.find_spec("tensorboard") is None:
        raise ValueError("--tensorboard needs the tensorboard package (pip install -e '.[rl]'), which is not installed")
    d = cfg.run_dir
    if cfg.resume:
        ckpt = latest_checkpoint(d)
        if ckpt is None:
            raise ValueError(f"--resume: no checkpoint under {str(d / 'checkpoints')!r} (--resume continues each run "
                             "of --seeds from its own checkpoint: give the seeds that have one, and train the others "
                             "without --resume)")
        from pdilc_gym.baselines.model_loading import check_model_zip

        check_model_zip((ckpt / MODEL_FILE).read_bytes(), ckpt / MODEL_FILE)
        was = read_config(ckpt).get("config", {})
        diff = [f"{k}={was.get(k)!r} (now {v!r})" for k, v in (resume_options or {}).items() if was.get(k) != v]
        if diff:
            raise ValueError(f"--resume: {cfg.run_name} was trained with {', '.join(diff)}; give the run's own options")
        step = checkpoint_steps(d)[-1]
        if step >= int(cfg.timesteps):
            raise ValueError(f"--resume: the latest checkpoint of {cfg.run_name} is at {step} steps already; "
                             f"give --timesteps above {step} (the run's total)")
    elif d.exists() and any(d.iterdir()) and not cfg.overwrite:
        raise ValueError(f"run directory {str(d)!r} exists; use --resume to continue it or --overwrite to start over")


class EnvOptionsError(ValueError):
    """Env options that pass the configuration's checks but that the envs refuse when built (a contour the law
    cannot use, a Q filter that cannot be built): the run ends before any work, as a bad argument."""


def built_env(make):
    """``make()`` (the run's VecEnv), its ``ValueError`` or ``TypeError`` as :class:`EnvOptionsError`."""
    try:
        return make()
    except (ValueError, TypeError) as exc:
        raise EnvOptionsError(f"the env cannot be built with these options: {exc}") from None


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C during training, after the model and its record were saved (``training.interrupted``)."""

    def __init__(self, model_path, doc: dict[str, Any]) -> None:
        last = (doc.get("checkpoints") or [None])[-1]
        super().__init__(f"interrupted at {doc['training']['timesteps_done']} steps: saved {model_path} and its "
                         "record; " + (f"--resume continues from the last checkpoint ({last} steps)" if last is not None
                                       else "no checkpoint to --resume from (--checkpoint-freq)"))
        self.doc = doc
