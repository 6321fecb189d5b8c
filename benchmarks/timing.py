"""Measurement machinery of the benchmarks: repeats and medians, clocks, memory, load, the machine,
and running one figure in its own subprocess (so that each reports its own peak resident memory).

Nothing here knows what is measured: a figure is a function ``spec -> {"rows": [...], ...}``
(:mod:`pdilc_gym.benchmarks.cases`) and this module times it, isolates it and describes the machine.

>>> s = stats([3.0, 1.0, 2.0])
>>> s["median"], s["min"], s["max"], s["n"]
(2.0, 1.0, 3.0, 3)
>>> r = rate(lambda count: Clock.fixed(0.01 * count), 1, repeats=3, seconds=0.05)
>>> round(r["median"]), r["count"]
(100, 5)
>>> calls = []
>>> def run_of(name, s_per_call):
...     def run(count):
...         calls.append(name)
...         return Clock.fixed(s_per_call * count)
...     return run
>>> a, b = interleaved_rates([(run_of("a", 0.01), 1), (run_of("b", 0.02), 4)], repeats=3, seconds=0.05)
>>> "".join(calls)  # the two warm-ups, then the repeats forwards and backwards
'ababbaab'
>>> round(a["median"]), round(b["median"]), b["count"], len(b["values"])
(100, 200, 3, 3)
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Clock", "stats", "rate", "interleaved_rates", "load", "maxrss_mb", "traced", "machine", "json_default", "run_child",
           "run_isolated", "run_python_code", "ROOT"]

ROOT = Path(__file__).resolve().parent.parent


def stats(values) -> dict[str, float]:
    """Median, min, max and count of ``values``."""
    arr = np.asarray(list(values), dtype=float)
    return dict(median=float(np.median(arr)), min=float(arr.min()), max=float(arr.max()), n=int(arr.size))


class Clock:
    """Wall and process CPU time of a region, accumulated (``with clock: ...``)."""

    def __init__(self) -> None:
        self.wall = 0.0
        self.cpu = 0.0

    @classmethod
    def fixed(cls, seconds: float) -> Clock:
        """A clock that reads ``seconds`` of wall and CPU time (for tests and doctests)."""
        clock = cls()
        clock.wall = clock.cpu = float(seconds)
        return clock

    def __enter__(self) -> Clock:
        self._w, self._c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc) -> None:
        self.wall += time.perf_counter() - self._w
        self.cpu += time.process_time() - self._c


def rate(run: Callable[[int], Clock], units_per_call: float, repeats: int, seconds: float) -> dict[str, Any]:
    """Median rate of ``run(count) -> Clock`` over ``repeats``.

    One warm-up call of ``run(1)`` sizes ``count`` so that a repeat takes about ``seconds``.
    Returns the stats of the wall-clock rate [units per second], ``count``, ``cpu_median``: the
    median rate by process CPU time (all threads), which a loaded machine inflates less, and
    ``values``: the repeats' rates in the order they ran.
    """
    return interleaved_rates([(run, units_per_call)], repeats, seconds)[0]


def interleaved_rates(runs: Sequence[tuple[Callable[[int], Clock], float]], repeats: int,
                      seconds: float, cycles: Sequence[int] | None = None) -> list[dict[str, Any]]:
    """:func:`rate` of several ``(run, units_per_call)`` measured together, one result each.

    Each run is sized by its own warm-up call; then the repeats alternate between the runs, forwards
    and backwards (A B B A A B ...), so that every repeat of one run sits next to a repeat of each
    other: a change of the shared machine's speed during the measurement moves them alike, and
    ``values[r]`` of two runs form a pair whose ratio compares them in one phase of the machine.
    ``cycles[j]``: run ``j``'s calls repeat a cycle of that many (a vector env's autoreset step every
    ``max_trials + 1``): its count is a whole number of cycles, so every repeat holds the same mix.
    """
    counts = []
    for j, (run, _) in enumerate(runs):
        t1 = max(run(1).wall, 1e-9)
        count = int(min(max(math.ceil(seconds / t1), 2), 5000))
        cycle = 1 if cycles is None else max(int(cycles[j]), 1)
        counts.append(-(-count // cycle) * cycle)
    clocks: list[list[Clock]] = [[] for _ in runs]
    order = list(range(len(runs)))
    for r in range(repeats):
        for j in (order if r % 2 == 0 else order[::-1]):
            clocks[j].append(runs[j][0](counts[j]))
    out = []
    for (_, units), count, cs in zip(runs, counts, clocks, strict=True):
        values = [units * count / c.wall for c in cs]
        res = stats(values)
        res["cpu_median"] = float(np.median([units * count / max(c.cpu, 1e-9) for c in cs]))
        res["count"] = count
        res["values"] = values
        out.append(res)
    return out


def load() -> list[float]:
    """The 1, 5 and 15 minute load averages, rounded."""
    return [round(x, 2) for x in os.getloadavg()]


def maxrss_mb() -> float:
    """Peak resident memory of this process [MB] (``ru_maxrss`` is in kB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


@contextlib.contextmanager
def traced(result: dict, key: str):
    """tracemalloc peak [MB] of the block into ``result[key]``."""
    was = tracemalloc.is_tracing()
    if not was:
        tracemalloc.start()
    tracemalloc.reset_peak()
    try:
        yield
    finally:
        result[key] = tracemalloc.get_traced_memory()[1] / 2**20
        if not was:
            tracemalloc.stop()


def _cpu_name() -> str:
    cpu = platform.processor() or ""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return cpu


def machine() -> dict[str, Any]:
    """CPU, memory, platform, library versions and thread settings of this machine."""
    import gymnasium
    import numba
    import scipy

    mem_gb = float("nan")
    with contextlib.suppress(OSError, ValueError, IndexError):
        mem_gb = int(Path("/proc/meminfo").read_text().split()[1]) / 2**20
    versions = {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
                "numba": numba.__version__, "gymnasium": gymnasium.__version__}
    for mod in ("control", "torch", "stable_baselines3", "pdilc_gym"):
        with contextlib.suppress(Exception):
            versions[mod] = __import__(mod).__version__
    blas = ""
    with contextlib.suppress(Exception):
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]["name"]
    thread_vars = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS",
                   "NUMBA_THREADING_LAYER")
    return dict(cpu=_cpu_name(), logical_cpus=os.cpu_count(), memory_gb=round(mem_gb, 1),
                platform=platform.platform(), versions=versions, blas=blas,
                numba_threads=numba.config.NUMBA_NUM_THREADS, numba_threading_layer=numba.config.THREADING_LAYER,
                thread_env={k: os.environ[k] for k in thread_vars if k in os.environ})


def json_default(obj):
    """``json.dumps`` fallback for numpy scalars."""
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.bool_):
        return bool(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def run_child(figure: Callable[[dict], dict], spec: dict) -> dict:
    """Run one figure here; add its seconds, peak memory and load; a failure is reported, not raised."""
    load_start = load()
    t = time.perf_counter()
    try:
        result = figure(spec)
        result["error"] = None
    except Exception as exc:  # a failing figure is reported, not fatal to the run
        import traceback

        result = dict(rows=[], error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
    result["seconds"] = time.perf_counter() - t
    result["maxrss_mb"] = maxrss_mb()
    result["load_start"], result["load_end"] = load_start, load()
    for row in result["rows"]:
        row.setdefault("maxrss_mb", result["maxrss_mb"])
    return result


def _child_env(extra: Mapping[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    env.update(extra or {})
    return env


def run_isolated(name: str, spec: dict, figures: Mapping[str, Callable[[dict], dict]], subprocess_mode: bool) -> dict:
    """Run figure ``name`` in a fresh ``python -m pdilc_gym.benchmarks.run --_child`` process (or here)."""
    if not subprocess_mode:
        return run_child(figures[name], spec)
    with tempfile.TemporaryDirectory() as tmp:
        result_path = Path(tmp) / "result.json"
        cmd = [sys.executable, "-m", "pdilc_gym.benchmarks.run", "--_child", name, "--_spec", json.dumps(spec),
               "--_result", str(result_path)]
        proc = subprocess.run(cmd, cwd=str(ROOT), env=_child_env(), capture_output=True, text=True)
        if proc.returncode != 0 or not result_path.exists():
            return dict(rows=[], error=f"subprocess failed ({proc.returncode}): {proc.stderr[-2000:]}",
                        maxrss_mb=float("nan"), seconds=float("nan"), load_start=None, load_end=None)
        return json.loads(result_path.read_text())


def run_python_code(code: str, args: list[str], env_extra: Mapping[str, str] | None = None) -> dict:
    """``python -c code *args`` in a fresh process; its stdout's last line parsed as JSON."""
    proc = subprocess.run([sys.executable, "-c", code, *args], cwd=str(ROOT), env=_child_env(env_extra),
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"python -c ... failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])
