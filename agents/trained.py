"""Trained models for :mod:`pdilc_gym.agents.evaluate`: find each model's training record, group the
training seeds of one agent, and check the model against the env it will be scored in.

Two layouts are read:

* a training run directory (:mod:`pdilc_gym.agents.train`): ``<run>/model.zip``, ``<run>/config.json``
  (the training configuration: ``config.algo``, ``config.seed``, env options, hyper-parameters,
  timings, curves, ``command``), optionally ``<run>/vecnormalize.pkl`` and ``<run>/best/model.zip``
  (whose record is ``<run>/config.json``);
* the older ``<name>.zip`` with ``<name>.json`` beside it.

The record is read defensively: a missing key leaves its cell empty (:func:`lookup`), a missing file
an empty record. The model's own spaces are read from the ``data`` entry of the ``.zip`` (plain
JSON, nothing is unpickled).

>>> lookup({"config": {"algo": "ppo"}, "seed": 3}, "algo", "config.algo")
'ppo'
>>> lookup({"config": {}}, "config.seed", "seed") is None
True
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pdilc_gym.baselines.model_loading import read_model_data
from pdilc_gym.baselines.models import law_action_shape
from pdilc_gym.laws import LAWS

__all__ = ["ModelRun", "Agent", "lookup", "read_record", "model_spaces", "resolve_run", "group_agents",
           "env_action_set", "check_model_env"]

#: Where a record may keep a value, most specific first (new trainer layout, then the old JSON).
_KEYS = {
    "algo": ("config.algo", "algo"),
    "env_kwargs": ("config.env_kwargs", "config.env_options", "env_kwargs", "env_options"),
    "seed": ("config.seed", "seed"),
    "law": ("config.law", "config.env_kwargs.law", "config.env_options.law", "env_kwargs.law", "env_options.law",
            "env_spec_kwargs.law", "law"),
    "action_set": ("config.action_set", "config.env_kwargs.action_set", "config.env_options.action_set",
                   "env_kwargs.action_set", "env_options.action_set", "env_spec_kwargs.action_set"),
    "env_id": ("env_id", "config.env_id", "config.env"),
    "setting": ("config.setting", "setting"),
    "max_trials": ("config.max_trials", "config.env_kwargs.max_trials", "env_spec_kwargs.max_trials"),
}


def lookup(doc: Mapping[str, Any] | None, *paths: str) -> Any:
    """The first of the dotted ``paths`` present (and not None) in ``doc``; None if none is."""
    for path in paths:
        node: Any = doc
        for key in path.split("."):
            if not isinstance(node, Mapping) or key not in node:
                node = None
                break
            node = node[key]
        if node is not None:
            return node
    return None


def read_record(model: Path) -> tuple[dict[str, Any], Path | None, str]:
    """The training record of a model file, its path and the layout (``run`` or ``file``)."""
    candidates = []
    if model.name == "model.zip":
        candidates.append((model.parent / "config.json", "run"))
        if model.parent.name == "best":
            candidates.append((model.parent.parent / "config.json", "run"))
    candidates.append((model.with_suffix(".json"), "file"))
    for path, layout in candidates:
        if path.is_file():
            try:
                with open(path, encoding="utf-8") as fh:
                    doc = json.load(fh)
            except (OSError, ValueError) as exc:
                raise ValueError(f"cannot read the training record {str(path)!r}: {exc}") from None
            return (doc if isinstance(doc, dict) else {}), path, layout
    return {}, None, "run" if model.name == "model.zip" else "file"


def model_spaces(path: str | os.PathLike) -> tuple[tuple[int, ...] | None, tuple[int, ...] | None]:
    """(observation shape, action shape) saved in an SB3 ``.zip`` (its JSON ``data``; None if unreadable)."""
    try:
        data = read_model_data(path)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{str(path)!r} is not a Stable-Baselines3 model .zip ({type(exc).__name__}: {exc})") from None

    def shape(key):
        try:
            return tuple(int(n) for n in data[key]["_shape"])
        except (KeyError, TypeError, ValueError):
            return None

    return shape("observation_space"), shape("action_space")


@dataclass
class ModelRun:
    """One trained model (one training seed) and what its record says."""

    path: str
    name: str
    record: dict[str, Any]
    record_path: str | None
    layout: str
    algo: str
    seed: int | None
    law: str
    setting: str
    variant: str
    obs_shape: tuple[int, ...] | None
    action_shape: tuple[int, ...] | None
    action_set: str | None = None

    def get(self, *paths: str) -> Any:
        """:func:`lookup` in the record."""
        return lookup(self.record, *paths)


@dataclass
class Agent:
    """The training seeds of one (algorithm, setting)."""

    label: str
    algo: str
    setting: str
    runs: list[ModelRun] = field(default_factory=list)

    @property
    def seeds(self) -> list[int | None]:
        return [r.seed for r in self.runs]


def _run_name(model: Path, record: Mapping[str, Any], layout: str) -> str:
    name = lookup(record, "name", "config.name", "config.run_name")
    if name:
        return str(name) + ("/best" if model.parent.name == "best" else "")
    if layout == "run":
        run = model.parent.parent if model.parent.name == "best" else model.parent
        return run.name + ("/best" if model.parent.name == "best" else "")
    return model.stem


def resolve_run(spec: str) -> ModelRun:
    """A model argument (a ``.zip`` path or a run directory holding ``model.zip``) as a :class:`ModelRun`.

    Raises ``ValueError`` (one line) for a missing file, a file that is not an SB3 model, or a record
    that cannot be read.
    """
    from pdilc_gym.baselines.models import detect_sb3_algo

    p = Path(spec)
    if p.is_dir():
        p = p / "model.zip"
    if p.suffix != ".zip":
        raise ValueError(f"{spec!r} is not a model .zip (give <run>/model.zip, a run directory, or <name>.zip)")
    if not p.is_file():
        raise ValueError(f"model file not found: {str(p)!r}")
    obs_shape, action_shape = model_spaces(p)
    record, record_path, layout = read_record(p)
    algo = lookup(record, *_KEYS["algo"]) or detect_sb3_algo(p)
    seed = lookup(record, *_KEYS["seed"])
    law = lookup(record, *_KEYS["law"]) or "pdilc"
    setting = lookup(record, *_KEYS["setting"]) or lookup(record, *_KEYS["env_id"]) or "PDILCStage-v0"
    return ModelRun(path=str(p), name=_run_name(p, record, layout), record=record,
                    record_path=None if record_path is None else str(record_path), layout=layout,
                    algo=str(algo).lower(), seed=None if seed is None else int(seed), law=str(law),
                    setting=str(setting), variant=_variant(record), obs_shape=obs_shape, action_shape=action_shape,
                    action_set=lookup(record, *_KEYS["action_set"]))


def _variant(record: Mapping[str, Any]) -> str:
    """The training env options (JSON): runs of one algorithm and env id that differ in them are other agents."""
    opts = lookup(record, *_KEYS["env_kwargs"])
    return json.dumps(opts if isinstance(opts, Mapping) else {}, sort_keys=True, default=str)


def group_agents(runs: Sequence[ModelRun]) -> list[Agent]:
    """Group runs into agents by (algorithm, setting, training env options), in the order first seen; runs
    sorted by seed.

    The label is the algorithm (upper case), with the setting when the runs hold more than one, and
    ``variant k`` when one algorithm and setting were trained with different env options.
    """
    groups: dict[tuple[str, str, str], Agent] = {}
    settings = {r.setting for r in runs}
    for r in runs:
        key = (r.algo, r.setting, r.variant)
        if key not in groups:
            label = r.algo.upper() + (f" ({r.setting})" if len(settings) > 1 else "")
            k = sum(1 for g in groups if g[:2] == key[:2])
            groups[key] = Agent(label=label + (f" variant {k + 1}" if k else ""), algo=r.algo, setting=r.setting)
        groups[key].runs.append(r)
    for a in groups.values():
        a.runs.sort(key=lambda r: (r.seed is None, r.seed if r.seed is not None else 0, r.name))
        names = [r.name for r in a.runs]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"agent {a.label}: the runs {sorted(dup)} are given twice")
    return list(groups.values())


def env_action_set(run: ModelRun) -> str:
    """The action set the model acts in, for its law: ``gains`` if its action shape is the law's gains,
    ``gains+filter`` if it has the filter components too (the record's ``action_set`` must agree);
    ``ValueError`` otherwise."""
    if run.law not in LAWS:
        raise ValueError(f"model {run.path!r}: unknown law {run.law!r} in {run.record_path}; valid: {', '.join(LAWS)}")
    sets = {law_action_shape(run.law, aset): aset for aset in ("gains", "gains+filter")}
    found = sets.get(tuple(run.action_shape or ()))
    if found is None:
        g, f = (law_action_shape(run.law, aset) for aset in ("gains", "gains+filter"))
        raise ValueError(f"model {run.path!r} acts in a space of shape {run.action_shape}; {run.law} takes "
                         f"{g} with action_set=gains or {f} with action_set=gains+filter")
    if run.action_set is not None and run.action_set != found:
        raise ValueError(f"model {run.path!r}: its record says action_set={run.action_set!r} but its action shape "
                         f"{run.action_shape} is that of {found!r}")
    return found


def check_model_env(run: ModelRun, env_options: Mapping[str, Any], trials: int, trust_model: bool = False) -> str:
    """Refuse a model whose spaces or gain ranges do not match the env it will be scored in; return its
    action set.

    The comparison is the safe loader's (:func:`pdilc_gym.baselines.model_loading.check_model_spaces`:
    shapes, dtypes and bounds read from the zip's JSON, nothing unpickled); a mismatch raises its
    ``SpaceMismatchError`` (a ``ValueError``); then the model is loaded once as a run will (a file the
    safe loader refuses raises its ``UnsafeFileError``, a ``ValueError``)."""
    from pdilc_gym.baselines.model_loading import check_model_env_options, check_model_spaces
    from pdilc_gym.baselines.models import check_model_loads, check_model_trials
    from pdilc_gym.baselines.score import make_env

    check_model_env_options(run.path, env_options, advice="evaluate")
    check_model_trials(run.path, run.get(*_KEYS["max_trials"]), trials, advice="evaluate")
    aset = env_action_set(run)
    env = make_env("sector", run.law, trials, {**dict(env_options), "action_set": aset})
    try:
        check_model_spaces(run.path, env, require=False)
        check_model_loads(run.path, env, trust_model)  # once, as a run will: the file itself is refused here
    finally:
        env.close()
    return aset
