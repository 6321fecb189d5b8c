"""Ray plumbing of the scorer and the tuner (``--ray``): run pure jobs as Ray tasks, results in job order.

Ray is the optional ``ray`` extra (``pip install -e '.[ray]'``). :func:`map_jobs` starts a local
Ray, or joins the cluster named by ``address`` (else by the usual ``RAY_ADDRESS`` environment
variable), unless Ray is already initialised in this process. The jobs are pure functions of their
job dicts, so the results equal those of a local run.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["RAY_MISSING", "RayMissingError", "available", "require", "map_jobs", "extra_hint", "RL_PACKAGES",
           "missing_rl_module"]

#: The rl extra's top-level packages.
RL_PACKAGES = ("stable_baselines3", "sb3_contrib", "torch")


def extra_hint(extra: str) -> str:
    """How to install the optional dependencies ``extra`` (an installed package, or a clone of the repository)."""
    return f"pip install 'pdilc-gym[{extra}]' (in a clone of the repository: pip install -e '.[{extra}]')"


def missing_rl_module(exc: ModuleNotFoundError) -> str | None:
    """The missing module's name when it is one of the rl extra's packages (:data:`RL_PACKAGES`), else None."""
    name = exc.name or ""
    return name if name.split(".")[0] in RL_PACKAGES else None


#: The error line of ``--ray`` without the extra (the CLIs print it after ``error:``, exit code 2).
RAY_MISSING = f"--ray needs the ray extra: {extra_hint('ray')}"


class RayMissingError(ImportError):
    """Ray was asked for but is not installed."""


def available() -> bool:
    """Whether the ``ray`` package is importable (without importing it)."""
    return importlib.util.find_spec("ray") is not None


def require() -> None:
    """Raise :class:`RayMissingError` (message :data:`RAY_MISSING`) when Ray is not installed."""
    if not available():
        raise RayMissingError(RAY_MISSING)


def _init(address: str | None) -> None:
    import ray

    if ray.is_initialized():
        return
    # the workers import this package as the driver does (a source checkout on PYTHONPATH included)
    env = {k: os.environ[k] for k in ("PYTHONPATH",) if k in os.environ}
    runtime_env = {"env_vars": env} if env else None
    if address is None and not os.environ.get("RAY_ADDRESS"):  # start a local Ray
        ray.init(runtime_env=runtime_env, include_dashboard=False, log_to_driver=False)
    else:  # join the cluster
        ray.init(address=address, runtime_env=runtime_env, log_to_driver=False)


def _call(fn: Callable[[Any], Any], job: Any) -> Any:
    return fn(job)


def map_jobs(fn: Callable[[Any], Any], jobs: Sequence[Any], address: str | None = None,
             on_result: Callable[[int, Any], None] | None = None,
             on_error: Callable[[int, BaseException], Any] | None = None) -> list[Any]:
    """``[fn(job) for job in jobs]`` with every call a Ray task; the results in job order.

    ``fn`` must be a module-level function (the workers import it). ``address``: the cluster to
    join (default: ``RAY_ADDRESS`` if set, else a local Ray is started). ``on_result(i, value)`` is
    called as each job finishes (in completion order, e.g. for a progress bar); ``on_error(i, exc)``,
    when given, turns a failed task (a raised error, a dead worker) into its result, else the error
    is raised.
    """
    require()
    import ray

    _init(address)
    task = ray.remote(_call)
    fn_ref = ray.put(fn)
    refs = [task.remote(fn_ref, job) for job in jobs]
    index = {ref: i for i, ref in enumerate(refs)}
    results: list[Any] = [None] * len(refs)
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for ref in done:
            i = index[ref]
            try:
                results[i] = ray.get(ref)
            except Exception as exc:  # noqa: BLE001 - a task error or a lost worker
                if on_error is None:
                    raise
                results[i] = on_error(i, exc)
            if on_result is not None:
                on_result(i, results[i])
    return results
