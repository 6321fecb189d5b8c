"""One command for all benchmarks of issue 5: ``python -m benchmarks.run --out DIR``.

Measures, in one run, each figure a median of repeated runs and each speed also as a ratio
against a reference measured in the same run:

* ``reference``: the straightforward python-control trial of :mod:`benchmarks.reference`
  (checked first to give the same contour RMS per trial as :func:`pdilc_gym.ilc.run_ilc`);
* ``single_env``: ``gym.make("PDILCStage-v0")`` steps per second (one step = update, Q-filter,
  trial, exact contour error, observation), and the bare core (``ILCBatch.step``, batch 1);
* ``vector_env``: ``gym.make_vec("PDILCStage-v0", num_envs=n)`` trials per second in total for
  n = 1, 8, 64, 256 (autoreset steps included: each runs one trial 0 per member), and the core;
* ``nonlinear``: the env with encoder quantisation (0.5 µm) and actuator saturation in the loop;
* ``sigma``: sigma_max(M) per law for N = 2800 (ARPACK on the structured per-axis operator)
  against ``numpy.linalg.norm(M, 2)`` of the dense per-axis N x N matrix, and their difference;
* ``ppo``: stable-baselines3 PPO training steps per second on the env, against PPO on a
  zero-cost env with the same spaces (the ceiling SB3 itself allows).

Each figure runs in its own subprocess, so each reports its own peak resident memory
(``ru_maxrss``); the Python-allocation peak (``tracemalloc``) is measured in a separate, untimed
pass of the same figure (cold: construction included; and warm: steps only). Writes
``DIR/benchmark.json`` and ``DIR/PERFORMANCE.md`` (atomically) and prints the table.

``--quick`` runs tiny sizes (N = 200, few steps) for the test suite; its timings mean nothing.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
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
from pathlib import Path
from typing import Any, Callable

import numpy as np

from pdilc_gym._io import atomic_write

__all__ = ["main", "SIZES", "TARGETS"]

ROOT = Path(__file__).resolve().parent.parent
ENV_ID = "PDILCStage-v0"
LAWS = ("pdilc", "tdilc", "ccilc")

#: Problem sizes of a full and a quick run.
SIZES: dict[str, dict[str, Any]] = {
    "full": dict(duration_s=14.0, vector_sizes=(1, 8, 64, 256), reference_check_trials=5,
                 reference_check_duration_s=None, repeats=5, isolation="subprocess", ppo_warmup=True,
                 seconds_per_repeat=0.5, reference_seconds_per_repeat=1.0, sigma_repeats=5, dense_repeats=1,
                 ppo=dict(n_steps=256, batch_size=64, n_epochs=1, total=1024), ppo_repeats=3,
                 breakdown_steps=100, vector_breakdown=64),
    "quick": dict(duration_s=1.0, vector_sizes=(1, 4), reference_check_trials=2,
                  reference_check_duration_s=1.0, repeats=2, isolation="inprocess", ppo_warmup=False,
                  seconds_per_repeat=0.02, reference_seconds_per_repeat=0.02, sigma_repeats=2, dense_repeats=1,
                  ppo=dict(n_steps=16, batch_size=8, n_epochs=1, total=16), ppo_repeats=1,
                  breakdown_steps=5, vector_breakdown=4),
}

#: Targets of issue 5 on the 2-core machine (key -> (description, check on the row)).
TARGETS: dict[str, str] = {
    "single_env": ">= 2,000/s and >= 100x ref.",
    "vector_env_64": ">= 20,000/s total",
    "nonlinear_env": ">= 1,000/s",
    "sigma": "<= 0.1 s, >= 50x dense, diff <= 1e-6",
}

#: Encoder step [µm] and actuator limit [V] of the nonlinear figure (the paper's encoder; the
#: limit is above the peak voltage of the paper contours, so it clips only on divergence).
NONLINEAR_KW = dict(encoder_resolution_um=0.5, saturation_v=10.0)


# ---------------------------------------------------------------------------------------------
# measurement helpers
# ---------------------------------------------------------------------------------------------
def _stats(values: list[float]) -> dict[str, float]:
    arr = np.asarray(values, dtype=float)
    return dict(median=float(np.median(arr)), min=float(arr.min()), max=float(arr.max()), n=int(arr.size))


class _Clock:
    """Wall and process CPU time of a region, accumulated (``with clock: ...``)."""

    def __init__(self) -> None:
        self.wall = 0.0
        self.cpu = 0.0

    def __enter__(self):
        self._w, self._c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall += time.perf_counter() - self._w
        self.cpu += time.process_time() - self._c


def _rate(run: Callable[[int], _Clock], units_per_call: float, repeats: int, seconds: float) -> dict[str, Any]:
    """Median rate of ``run(count) -> _Clock`` over ``repeats``.

    One warm-up call of ``run(1)`` sizes ``count`` so that a repeat takes about ``seconds``.
    Returns the stats of the wall-clock rate [units per second], ``count``, and ``cpu_median``:
    the median rate by process CPU time (all threads), which a loaded machine inflates less.
    """
    t1 = max(run(1).wall, 1e-9)
    count = int(min(max(math.ceil(seconds / t1), 2), 5000))
    clocks = [run(count) for _ in range(repeats)]
    out = _stats([units_per_call * count / c.wall for c in clocks])
    out["cpu_median"] = float(np.median([units_per_call * count / max(c.cpu, 1e-9) for c in clocks]))
    out["count"] = count
    return out


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


@contextlib.contextmanager
def _traced(result: dict, key: str):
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


def _contour(spec: dict):
    from pdilc_gym.contours import make_contour

    return make_contour("sector", duration_s=spec["duration_s"])


def _paper_action(env) -> np.ndarray:
    from pdilc_gym.laws import paper_gains

    return np.asarray(env.unwrapped.gains_to_action(paper_gains("sector", "pdilc")), dtype=np.float32)


def _env_step_runner(env, action) -> Callable[[int], float]:
    """``run(count)``: ``count`` steps of a single env, resets outside the timed region."""
    state = {"done": True}

    def run(count: int) -> _Clock:
        clock = _Clock()
        for _ in range(count):
            if state["done"]:
                env.reset(seed=0)
            with clock:
                _, _, term, trunc, _ = env.step(action)
            state["done"] = term or trunc
        return clock

    return run


def _vec_step_runner(env, actions) -> Callable[[int], float]:
    """``run(count)``: ``count`` vector steps (autoreset steps included, each one trial per member)."""
    env.reset(seed=0)

    def run(count: int) -> _Clock:
        with _Clock() as clock:
            for _ in range(count):
                env.step(actions)
        return clock

    return run


def _core_runner(batch, gains) -> Callable[[int], float]:
    batch.reset()

    def run(count: int) -> _Clock:
        with _Clock() as clock:
            for _ in range(count):
                if batch.trial >= 20:
                    batch.reset()
                batch.step(gains)
        return clock

    return run


# -------------------------------------------------------------------------- phase breakdown
#: (label, dotted class path, method) of the phases timed in the breakdown pass.
_PHASES = (
    ("law.increment (update)", "pdilc_gym.laws:LearningLaw", "increment"),
    ("Q-filter apply", "pdilc_gym.qfilters:QOperator", "apply"),
    ("stage.simulate (trial)", "pdilc_gym.stage:Stage", "simulate"),
    ("contour error (exact)", "pdilc_gym.contours:Contour", "contour_error_mm"),
    ("law.errors (learning errors)", "pdilc_gym.laws:LearningLaw", "errors"),
    ("observation features", "pdilc_gym.envs.features:FeatureMaker", "compute"),
    ("ILCBatch.step (core total)", "pdilc_gym.ilc:ILCBatch", "step"),
    ("ILCBatch.reset (autoreset)", "pdilc_gym.ilc:ILCBatch", "reset"),
    ("EpisodeBatch.step", "pdilc_gym.envs.episodes:EpisodeBatch", "step"),
    ("EpisodeBatch.reset", "pdilc_gym.envs.episodes:EpisodeBatch", "reset"),
)


@contextlib.contextmanager
def _phase_timers():
    """Wrap the phase methods with wall-clock accumulators (this process only).

    Yields ``(acc, ctl)``: ``acc[label]`` seconds; accumulation only while ``ctl["on"]``.
    """
    import importlib

    acc: dict[str, float] = {}
    ctl = {"on": True}
    saved = []
    for label, path, meth in _PHASES:
        mod, cls_name = path.split(":")
        try:
            cls = getattr(importlib.import_module(mod), cls_name)
        except (ImportError, AttributeError):
            continue
        orig = cls.__dict__[meth]
        acc[label] = 0.0

        def wrapper(*args, __orig=orig, __label=label, **kwargs):
            t = time.thread_time()
            try:
                return __orig(*args, **kwargs)
            finally:
                if ctl["on"]:
                    acc[__label] += time.thread_time() - t

        setattr(cls, meth, wrapper)
        saved.append((cls, meth, orig))
    try:
        yield acc, ctl
    finally:
        for cls, meth, orig in saved:
            setattr(cls, meth, orig)


def _breakdown(env, actions, steps: int, trials_per_step: int, vector: bool) -> dict[str, Any]:
    """Per-phase CPU time of the calling thread [µs per trial] over ``steps`` env steps (timers on).

    A single env is reset outside the measurement (as in the table); a vector env autoresets
    inside ``step``, and those trial-0 runs are attributed to ``ILCBatch.reset``.
    """
    env.reset(seed=0)
    env.step(actions)
    done = False
    total = 0.0
    with _phase_timers() as (acc, ctl):
        for _ in range(steps):
            if done:
                ctl["on"] = False
                env.reset(seed=0)
                ctl["on"] = True
            t = time.thread_time()
            _, _, term, trunc, _ = env.step(actions)
            total += time.thread_time() - t
            done = (not vector) and (term or trunc)
    scale = 1e6 / (steps * trials_per_step)
    phases = {k: v * scale for k, v in acc.items()}
    core = phases.pop("ILCBatch.step (core total)", float("nan")) + phases.pop("ILCBatch.reset (autoreset)", 0.0)
    episode = phases.pop("EpisodeBatch.step", float("nan")) + phases.pop("EpisodeBatch.reset", 0.0)
    features = phases.get("observation features", 0.0)
    leaves_core = sum(v for k, v in phases.items() if k != "observation features")
    phases["core: other (ILCBatch bookkeeping, metrics, copies)"] = core - leaves_core
    phases["env: episode logic (rewards, infos, bookkeeping)"] = episode - core - features
    phases["env: gymnasium env class and wrappers"] = total * scale - episode
    return dict(total_us_per_trial=total * scale, phases_us_per_trial=phases, steps=steps)


# ---------------------------------------------------------------------------------------------
# figures (each runs in its own subprocess)
# ---------------------------------------------------------------------------------------------
def fig_baseline(spec: dict) -> dict:
    """Resident memory after the imports alone (subtract from the figures' maxrss)."""
    import gymnasium  # noqa: F401
    import scipy.signal  # noqa: F401

    import pdilc_gym  # noqa: F401
    import pdilc_gym.envs.stage_env  # noqa: F401

    return dict(rows=[])


def fig_reference_check(spec: dict) -> dict:
    from benchmarks.reference import check_against_core

    t = time.perf_counter()
    res = check_against_core(spec["reference_check_trials"], LAWS, duration_s=spec["reference_check_duration_s"])
    res["seconds"] = time.perf_counter() - t
    return dict(rows=[], reference_check=res)


def fig_reference(spec: dict) -> dict:
    from benchmarks.reference import ReferenceTrial

    mem: dict = {}
    with _traced(mem, "py_peak_build_mb"):
        ref = ReferenceTrial(_contour(spec), "pdilc", gains="paper")
        ref.reset()
        ref.step()
    with _traced(mem, "py_peak_step_mb"):
        ref.step()
    ref.reset()

    def run(count: int) -> _Clock:
        with _Clock() as clock:
            for _ in range(count):
                if ref.trial >= 20:
                    ref.reset()
                ref.step()
        return clock

    rate = _rate(run, 1, spec["repeats"], spec["reference_seconds_per_repeat"])
    return dict(rows=[dict(key="reference", figure="python-control reference trial (PDILC, sector)",
                           size=f"N={ref.n}", unit="trials/s", stats=rate, **mem)])


def fig_single_env(spec: dict) -> dict:
    import gymnasium as gym

    import pdilc_gym  # noqa: F401  (registers the ids)
    from pdilc_gym.ilc import ILCBatch
    from pdilc_gym.laws import gains_to_array, paper_gains
    from pdilc_gym.stage import Stage

    contour = _contour(spec)
    mem: dict = {}
    t = time.perf_counter()
    with _traced(mem, "py_peak_build_mb"):
        env = gym.make(ENV_ID, contour=contour)
        env.reset(seed=0)
        action = _paper_action(env)
        env.step(action)
    build_s = time.perf_counter() - t
    with _traced(mem, "py_peak_step_mb"):
        for _ in range(3):
            env.step(action)
    rate = _rate(_env_step_runner(env, action), 1, spec["repeats"], spec["seconds_per_repeat"])
    rows = [dict(key="single_env", figure="single env step (gym.make)", size=f"N={contour.n_samples}",
                 unit="trials/s", stats=rate, **mem)]
    gains = gains_to_array(paper_gains("sector", "pdilc"), "pdilc")
    batch = ILCBatch(Stage(), "pdilc", contour, 1)
    core = _rate(_core_runner(batch, gains), 1, spec["repeats"], spec["seconds_per_repeat"])
    rows.append(dict(key="core_1", figure="core ILCBatch.step, batch 1 (no env)", size=f"N={contour.n_samples}",
                     unit="trials/s", stats=core))
    bd = _breakdown(env, action, spec["breakdown_steps"], 1, vector=False)
    return dict(rows=rows, breakdown={"single env (batch 1)": bd}, env_build_cold_s=build_s)


def fig_vector_env(spec: dict) -> dict:
    import gymnasium as gym

    import pdilc_gym  # noqa: F401
    from pdilc_gym.ilc import ILCBatch
    from pdilc_gym.laws import gains_to_array, paper_gains
    from pdilc_gym.stage import Stage

    n = int(spec["num_envs"])
    contour = _contour(spec)
    single = gym.make(ENV_ID, contour=contour)
    action = _paper_action(single)
    single.close()
    actions = np.tile(action, (n, 1))
    mem: dict = {}
    with _traced(mem, "py_peak_build_mb"):
        env = gym.make_vec(ENV_ID, num_envs=n, contour=contour)
        env.reset(seed=0)
        env.step(actions)
    with _traced(mem, "py_peak_step_mb"):
        for _ in range(2):
            env.step(actions)
    rate = _rate(_vec_step_runner(env, actions), n, spec["repeats"], spec["seconds_per_repeat"])
    rows = [dict(key=f"vector_env_{n}", figure=f"vector env, {n} stage{'s' if n > 1 else ''} (gym.make_vec)",
                 size=f"n={n}, N={contour.n_samples}", unit="trials/s", stats=rate, **mem,
                 vectorization=type(env.unwrapped if hasattr(env, "unwrapped") else env).__name__)]
    gains = gains_to_array(paper_gains("sector", "pdilc"), "pdilc")
    batch = ILCBatch(Stage(), "pdilc", contour, n)
    core = _rate(_core_runner(batch, gains), n, spec["repeats"], spec["seconds_per_repeat"])
    rows.append(dict(key=f"core_vec_{n}", figure=f"core ILCBatch.step, batch {n} (no env)",
                     size=f"n={n}, N={contour.n_samples}", unit="trials/s", stats=core))
    out = dict(rows=rows)
    if n == spec["vector_breakdown"]:
        steps = max(spec["breakdown_steps"] // 10, 3)
        out["breakdown"] = {f"vector env (batch {n})": _breakdown(env, actions, steps, n, vector=True)}
    env.close()
    return out


def fig_nonlinear(spec: dict) -> dict:
    import gymnasium as gym

    import pdilc_gym  # noqa: F401
    from pdilc_gym.ilc import ILCBatch
    from pdilc_gym.laws import gains_to_array, paper_gains
    from pdilc_gym.stage import Stage, StageConfig

    contour = _contour(spec)
    mem: dict = {}
    with _traced(mem, "py_peak_build_mb"):
        env = gym.make(ENV_ID, contour=contour, **NONLINEAR_KW)
        env.reset(seed=0)
        action = _paper_action(env)
        env.step(action)  # compiles (or loads) the numba kernel
    with _traced(mem, "py_peak_step_mb"):
        for _ in range(3):
            env.step(action)
    rate = _rate(_env_step_runner(env, action), 1, spec["repeats"], spec["seconds_per_repeat"])
    label = ", ".join(f"{k}={v}" for k, v in NONLINEAR_KW.items())
    rows = [dict(key="nonlinear_env", figure="nonlinear path, single env step", size=f"N={contour.n_samples}; {label}",
                 unit="trials/s", stats=rate, **mem)]
    gains = gains_to_array(paper_gains("sector", "pdilc"), "pdilc")
    batch = ILCBatch(Stage(StageConfig(**NONLINEAR_KW)), "pdilc", contour, 1)
    core = _rate(_core_runner(batch, gains), 1, spec["repeats"], spec["seconds_per_repeat"])
    rows.append(dict(key="nonlinear_core_1", figure="nonlinear path, core ILCBatch.step, batch 1",
                     size=f"N={contour.n_samples}", unit="trials/s", stats=core))
    bd = _breakdown(env, action, spec["breakdown_steps"], 1, vector=False)
    return dict(rows=rows, breakdown={"nonlinear env (batch 1)": bd})


def _svds_top(op) -> float:
    """Largest singular value by ARPACK, with the settings of :meth:`LiftedModel.sigma_max`."""
    from scipy.sparse.linalg import svds

    n = op.shape[1]
    s = svds(op, k=1, which="LM", return_singular_vectors=False, tol=1e-10, maxiter=20000,
             v0=np.ones(n) / np.sqrt(n))
    return float(s[0])


def fig_sigma(spec: dict) -> dict:
    from benchmarks.reference import ReferenceTrial, dense_axis_matrix
    from pdilc_gym.ilc import resolve_gains
    from pdilc_gym.lifted import LiftedModel
    from pdilc_gym.stage import Stage

    contour = _contour(spec)
    stage = Stage()
    rows = []
    mem: dict = {}
    t = time.perf_counter()
    with _traced(mem, "py_peak_build_mb"):
        model = LiftedModel(stage, contour, "pdilc", resolve_gains("paper", "sector", "pdilc"))
    first_build_s = time.perf_counter() - t
    with _traced(mem, "py_peak_step_mb"):
        _svds_top(model.axis_operator(0))
    dense_mem: dict = {}
    for law in LAWS:
        gains = resolve_gains("paper", "sector", law)
        t = time.perf_counter()
        model = LiftedModel(stage, contour, law, gains)
        build_s = time.perf_counter() - t
        ref = ReferenceTrial(contour, law, gains=gains)
        op_times, dense_times, diffs, sig = [], [], [], []
        for ax in range(2):
            op = model.axis_operator(ax)
            times = []
            for _ in range(spec["sigma_repeats"]):
                t = time.perf_counter()
                s_op = _svds_top(op)
                times.append(time.perf_counter() - t)
            op_times.append(float(np.median(times)))
            if law == LAWS[0] and ax == 0:
                with _traced(dense_mem, "py_peak_dense_mb"):
                    dense = dense_axis_matrix(ref, ax)
                    np.linalg.norm(dense, 2)
            else:
                dense = dense_axis_matrix(ref, ax)
            times = []
            for _ in range(spec["dense_repeats"]):
                t = time.perf_counter()
                s_dense = float(np.linalg.norm(dense, 2))
                times.append(time.perf_counter() - t)
            dense_times.append(float(np.median(times)))
            del dense
            diffs.append(abs(s_op - s_dense))
            sig.append(s_op)
        all_times = []
        for _ in range(max(1, min(3, spec["sigma_repeats"]))):
            t = time.perf_counter()
            model.sigma_max()
            all_times.append(time.perf_counter() - t)
        op_stats = dict(median=max(op_times), min=min(op_times), max=max(op_times), n=spec["sigma_repeats"])
        rows.append(dict(key=f"sigma_{law}", figure=f"sigma_max(M) per axis, {law}", size=f"N={contour.n_samples}",
                         unit="s", stats=op_stats, reference_value=float(np.median(dense_times)),
                         reference_label="dense numpy.linalg.norm(M, 2), per axis",
                         sigma_x=sig[0], sigma_y=sig[1], max_abs_diff=max(diffs), model_build_s=build_s,
                         all_d8_seconds=float(np.median(all_times)), **(dense_mem if law == LAWS[0] else {}),
                         **(mem if law == LAWS[0] else {})))
    return dict(rows=rows, lifted_first_build_s=first_build_s)


class _NullEnv:
    """A zero-cost env with given spaces (the SB3 ceiling for the PPO figure)."""

    def __new__(cls, observation_space, action_space, horizon: int):
        import gymnasium as gym

        class NullEnv(gym.Env):
            def __init__(self):
                self.observation_space = observation_space
                self.action_space = action_space
                self._obs = np.zeros(observation_space.shape, dtype=observation_space.dtype)
                self._t = 0

            def reset(self, *, seed=None, options=None):
                super().reset(seed=seed)
                self._t = 0
                return self._obs, {}

            def step(self, action):
                self._t += 1
                return self._obs, 0.0, False, self._t >= horizon, {}

        return NullEnv()


def fig_ppo(spec: dict) -> dict:
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO

    import pdilc_gym  # noqa: F401

    torch.set_num_threads(1)
    p = spec["ppo"]
    contour = _contour(spec)

    def timed(make_env) -> tuple[dict, dict]:
        mem: dict = {}
        if spec["ppo_warmup"]:
            with _traced(mem, "py_peak_build_mb"):
                model = PPO("MlpPolicy", make_env(), n_steps=p["n_steps"], batch_size=p["batch_size"],
                            n_epochs=p["n_epochs"], device="cpu", seed=0, verbose=0)
                model.learn(p["n_steps"])  # warm-up: one rollout and one update
        rates = []
        for _ in range(spec["ppo_repeats"]):
            model = PPO("MlpPolicy", make_env(), n_steps=p["n_steps"], batch_size=p["batch_size"],
                        n_epochs=p["n_epochs"], device="cpu", seed=0, verbose=0)
            t = time.perf_counter()
            model.learn(p["total"])
            rates.append(p["total"] / (time.perf_counter() - t))
        return _stats(rates), mem

    stats, mem = timed(lambda: gym.make(ENV_ID, contour=contour))
    probe = gym.make(ENV_ID, contour=contour)
    null_stats, _ = timed(lambda: _NullEnv(probe.observation_space, probe.action_space, 20))
    size = f"n_steps={p['n_steps']}, batch={p['batch_size']}, epochs={p['n_epochs']}, learn({p['total']}); torch threads=1"
    return dict(rows=[dict(key="ppo", figure="SB3 PPO training on the env", size=size, unit="steps/s", stats=stats,
                           reference_value=null_stats["median"], reference_label="SB3 PPO on a zero-cost env",
                           **mem)])


FIGURES: dict[str, Callable[[dict], dict]] = {
    "baseline": fig_baseline,
    "reference_check": fig_reference_check,
    "reference": fig_reference,
    "single_env": fig_single_env,
    "vector_env": fig_vector_env,
    "nonlinear": fig_nonlinear,
    "sigma": fig_sigma,
    "ppo": fig_ppo,
}


def _child(name: str, spec: dict) -> dict:
    load_start = _load()
    t = time.perf_counter()
    try:
        result = FIGURES[name](spec)
        result["error"] = None
    except Exception as exc:  # a failing figure is reported, not fatal to the run
        import traceback

        result = dict(rows=[], error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
    result["seconds"] = time.perf_counter() - t
    result["maxrss_mb"] = _maxrss_mb()
    result["load_start"], result["load_end"] = load_start, _load()
    for row in result["rows"]:
        row.setdefault("maxrss_mb", result["maxrss_mb"])
    return result


def _run_figure(name: str, spec: dict, subprocess_mode: bool) -> dict:
    if not subprocess_mode:
        return _child(name, spec)
    with tempfile.TemporaryDirectory() as tmp:
        result_path = Path(tmp) / "result.json"
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        cmd = [sys.executable, "-m", "benchmarks.run", "--_child", name, "--_spec", json.dumps(spec),
               "--_result", str(result_path)]
        proc = subprocess.run(cmd, cwd=str(ROOT), env=env, capture_output=True, text=True)
        if proc.returncode != 0 or not result_path.exists():
            return dict(rows=[], error=f"subprocess failed ({proc.returncode}): {proc.stderr[-2000:]}",
                        maxrss_mb=float("nan"), seconds=float("nan"), load_start=None, load_end=None)
        return json.loads(result_path.read_text())


# ---------------------------------------------------------------------------------------------
# assembling, targets, output
# ---------------------------------------------------------------------------------------------
def _machine() -> dict:
    import gymnasium
    import numba
    import scipy

    cpu = platform.processor() or ""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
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
        cfg = np.show_config(mode="dicts")
        blas = cfg["Build Dependencies"]["blas"]["name"]
    return dict(cpu=cpu, logical_cpus=os.cpu_count(), memory_gb=round(mem_gb, 1), platform=platform.platform(),
                versions=versions, blas=blas, numba_threads=numba.config.NUMBA_NUM_THREADS,
                numba_threading_layer=numba.config.THREADING_LAYER,
                thread_env={k: os.environ[k] for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                                       "NUMBA_NUM_THREADS", "NUMBA_THREADING_LAYER") if k in os.environ})


def _finish(rows: list[dict]) -> None:
    """Ratios against the references of the same run, and the targets."""
    by_key = {r["key"]: r for r in rows}
    ref = by_key.get("reference")
    ref_rate = ref["stats"]["median"] if ref else float("nan")
    for r in rows:
        r["value"] = r["stats"]["median"]
        if r["key"] == "reference":
            r["ratio"], r["ratio_label"] = 1.0, "reference"
        elif r["unit"] == "trials/s":
            r["reference_value"] = ref_rate
            r["reference_label"] = "python-control reference trial"
            r["ratio"] = r["value"] / ref_rate if ref_rate > 0 else float("nan")
            r["ratio_label"] = "x reference"
        elif r["key"].startswith("sigma_"):
            r["ratio"] = r["reference_value"] / r["value"]
            r["ratio_label"] = "x faster than dense"
        elif r["key"] == "ppo":
            r["ratio"] = r["value"] / r["reference_value"]
            r["ratio_label"] = "of the zero-cost-env ceiling"
        r["target"], r["met"] = None, None
        key = r["key"]
        if key == "single_env":
            r["target"] = TARGETS["single_env"]
            r["met"] = bool(r["value"] >= 2000 and r["ratio"] >= 100)
        elif key == "vector_env_64":
            r["target"] = TARGETS["vector_env_64"]
            r["met"] = bool(r["value"] >= 20000)
        elif key == "nonlinear_env":
            r["target"] = TARGETS["nonlinear_env"]
            r["met"] = bool(r["value"] >= 1000)
        elif key.startswith("sigma_"):
            r["target"] = TARGETS["sigma"]
            r["met"] = bool(r["value"] <= 0.1 and r["ratio"] >= 50 and r["max_abs_diff"] <= 1e-6)


def _fmt(v: float | None, unit: str = "") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    if unit == "s":
        return f"{v:.3g} s" if v >= 1e-3 else f"{v * 1e3:.3g} ms"
    if abs(v) >= 100:
        return f"{v:,.0f}"
    return f"{v:.3g}"


def _table(rows: list[dict]) -> list[str]:
    head = ("| figure | size | median | range (min-max) | by CPU time | reference | ratio | target | met | "
            "py peak MB (build / step) | maxrss MB |")
    lines = [head, "|---|---|---:|---:|---:|---:|---|---|---|---:|---:|"]
    for r in rows:
        s = r["stats"]
        unit = r["unit"]
        med = _fmt(s["median"], unit) + ("" if unit == "s" else f" {unit}")
        rng = f"{_fmt(s['min'], unit)} - {_fmt(s['max'], unit)}"
        cpu = f"{_fmt(s['cpu_median'])} {unit}" if "cpu_median" in s else "-"
        ref_v = r.get("reference_value")
        ref = "-" if r["key"] == "reference" else f"{_fmt(ref_v, unit)} ({r.get('reference_label', '')})"
        ratio = r.get("ratio")
        if r["key"] == "ppo" and ratio is not None:
            ratio_s = f"{100 * ratio:.0f} % of ceiling"
        elif r["key"] == "reference":
            ratio_s = "1"
        else:
            ratio_s = f"{_fmt(ratio)}x"
        if r["key"].startswith("sigma_"):
            ratio_s += f"; sigma x {r['sigma_x']:.10f}, y {r['sigma_y']:.10f}; max abs diff {r['max_abs_diff']:.1e}"
        met = "-" if r.get("met") is None else ("yes" if r["met"] else "**no**")
        mem = "-"
        if "py_peak_build_mb" in r:
            mem = f"{r['py_peak_build_mb']:.1f} / {r.get('py_peak_step_mb', float('nan')):.1f}"
        if "py_peak_dense_mb" in r:
            mem += f"; dense {r['py_peak_dense_mb']:.0f}"
        lines.append(f"| {r['figure']} | {r['size']} | {med} | {rng} | {cpu} | {ref} | {ratio_s} | {r.get('target') or '-'} "
                     f"| {met} | {mem} | {r['maxrss_mb']:.0f} |")
    return lines


def _breakdown_lines(breakdowns: dict) -> list[str]:
    lines = []
    for name, bd in breakdowns.items():
        lines += ["", f"**{name}**: {bd['total_us_per_trial']:.1f} µs of main-thread CPU time per trial "
                  f"({bd['steps']} steps; nested phases are excluded from the 'other' rows)", "",
                  "| phase | µs per trial | share |", "|---|---:|---:|"]
        total = bd["total_us_per_trial"]
        for k, v in sorted(bd["phases_us_per_trial"].items(), key=lambda kv: -kv[1]):
            lines.append(f"| {k} | {v:.1f} | {100 * v / total:.0f} % |")
    return lines


def render_markdown(report: dict) -> str:
    m = report["machine"]
    v = m["versions"]
    check = report.get("reference_check") or {}
    lines = [
        "# Performance",
        "",
        "Generated by the benchmark command of issue 5; do not edit by hand.",
        "",
        f"Command: `{report['command']}` ({report['mode']} sizes, {report['repeats']} repeats per figure), "
        f"{report['started']}, {report['seconds']:.0f} s in total.",
        "",
        f"Machine: {m['cpu']}, {m['logical_cpus']} logical CPUs, {m['memory_gb']} GB RAM, {m['platform']}. "
        f"Python {v.get('python')}, numpy {v.get('numpy')} ({m.get('blas') or 'BLAS ?'}), scipy {v.get('scipy')}, "
        f"numba {v.get('numba')} ({m['numba_threads']} threads, layer '{m['numba_threading_layer']}'), "
        f"python-control {v.get('control', '?')}, gymnasium {v.get('gymnasium')}, torch {v.get('torch', '?')}, "
        f"stable-baselines3 {v.get('stable_baselines3', '?')}. Thread variables: {m['thread_env'] or 'none set'}.",
        "",
        f"Load average (1, 5, 15 min) at the start {report['load_start']} and at the end {report['load_end']}; "
        "per figure in `benchmark.json`. The machine is shared; figures measured under load are slower.",
        "",
    ]
    if check:
        diffs = ", ".join(f"{k} {d:.1e}" for k, d in check.get("laws", {}).items())
        lines += [f"Reference check: the python-control trial gives the same contour RMS per trial as "
                  f"`pdilc_gym.ilc.run_ilc` on the {check.get('contour')} for trials 0-{check.get('trials')}: "
                  f"largest relative difference {diffs} (tolerance {check.get('rtol')}): "
                  f"**{'passed' if check.get('passed') else 'FAILED'}**.", ""]
    lines += _table(report["rows"])
    lines += ["", "Targets of issue 5:", ""]
    for r in report["rows"]:
        if r.get("met") is None:
            continue
        lines.append(f"- {r['figure']}: target {r['target']}; measured {_fmt(r['value'], r['unit'])}"
                     f"{'' if r['unit'] == 's' else ' ' + r['unit']}, {_fmt(r['ratio'])}x "
                     f"{'(speed-up over dense)' if r['key'].startswith('sigma_') else 'the reference'}: "
                     f"**{'met' if r['met'] else 'missed'}**")
    if report.get("errors"):
        lines += ["", "Figures that failed: " + "; ".join(f"{k}: {e}" for k, e in report["errors"].items())]
    extra = []
    if report.get("env_build_cold_s") is not None:
        extra.append(f"first `gym.make` in a fresh process (Q-operator set-up included): "
                     f"{report['env_build_cold_s']:.2f} s")
    if report.get("lifted_first_build_s") is not None:
        extra.append(f"first `LiftedModel` in a fresh process: {report['lifted_first_build_s']:.2f} s")
    sig = [r for r in report["rows"] if r["key"].startswith("sigma_")]
    if sig:
        extra.append("all D8 figures (`LiftedModel.sigma_max()`: x, y, stacked, coupled, spectral radius): "
                     + ", ".join(f"{r['key'][6:]} {r['all_d8_seconds']:.2f} s" for r in sig))
    if extra:
        lines += ["", "Set-up costs (not in the table): " + "; ".join(extra) + "."]
    if report.get("breakdowns"):
        lines += ["", "## Where the time goes", ""]
        lines += ["CPU time of the main thread per phase (`time.thread_time`, so the machine's load and "
                  "helper threads do not distort it), measured in a separate pass with timers around the core "
                  "and env methods. Work done in numba worker threads is not counted."]
        lines += _breakdown_lines(report["breakdowns"])
    notes = [n.format(**report["spec"]["ppo"]) for n in METHOD_NOTES]
    if report.get("subprocess"):
        notes.append(f"Memory: each figure runs in its own subprocess; 'maxrss' is that process's "
                     f"`getrusage(RUSAGE_SELF).ru_maxrss`, imports included (imports alone: "
                     f"{report.get('baseline_maxrss_mb') or float('nan'):.0f} MB). 'py peak' is the `tracemalloc` "
                     "peak of Python and numpy allocations in an untimed pass: 'build' = construction and the first "
                     "steps, cold (Q-operator set-up included); 'step' = a few more steps, warm.")
    else:
        notes.append("Memory: all figures ran in one process (`--isolation inprocess`), so 'maxrss' is "
                     "cumulative; 'py peak' is the `tracemalloc` peak of an untimed pass ('build' = construction "
                     "and first steps; 'step' = a few more steps).")
    lines += ["", "## Method", ""] + [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"


METHOD_NOTES = (
    "Every speed is the median over the repeats of wall-clock throughput; each repeat runs enough "
    "steps for about 0.5 s (sized from one warm-up step). The range is the slowest and fastest "
    "repeat. 'By CPU time' is the same work divided by the process CPU time (all threads): on a "
    "shared machine it shows the cost of the code itself; where it is below the wall rate, "
    "helper threads burned CPU (OpenMP workers of numba's default threading layer and OpenBLAS "
    "threads spin-wait after each parallel call). Ratios and targets use the wall-clock median.",
    "Single env: `gym.make('PDILCStage-v0')` with the sector contour and Table 1's PDILC gains as a "
    "constant action; one step = learning update, Q-filter, trial simulation, exact contour error, "
    "observation, reward. Resets (every 20 trials) are outside the timed region.",
    "Vector env: `gym.make_vec('PDILCStage-v0', num_envs=n)` (the registered batched vector entry "
    "point); trials per second = n x steps per second; the autoreset steps are timed and counted "
    "(each runs trial 0 for every member, one in 21 steps).",
    "Core rows: `pdilc_gym.ilc.ILCBatch.step` alone, without the env layer.",
    "Reference: `benchmarks/reference.py`, python-control closed loops (`c2d`, `feedback`, "
    "`append`), one `forced_response` per axis and trial (reference and feedforward as two inputs), "
    "the learning law written out, `scipy.signal.filtfilt(method='gust')` for Q, the core's exact "
    "contour error. Checked against `run_ilc` before the run (line above the table).",
    "Nonlinear: the same env with `encoder_resolution_um=0.5, saturation_v=10.0` (the compiled "
    "per-sample loop of `pdilc_gym/_kernels.py`). Its ratio is against the linear python-control "
    "reference (python-control has no cheaper way to put quantisation in the loop).",
    "sigma_max: `scipy.sparse.linalg.svds(k=1, tol=1e-10)` on `LiftedModel.axis_operator(i)` (the "
    "settings of `LiftedModel.sigma_max`); the row's median is the slower of the two axes. The dense "
    "comparison is `numpy.linalg.norm(M_i, 2)` of the dense 2800 x 2800 per-axis matrix built "
    "independently (`benchmarks.reference.dense_axis_matrix`: python-control Markov parameters, "
    "filtfilt-gust Q on the identity, the learning operator as two diagonals); building it is not "
    "timed. Per-axis is the fair comparison: the dense 5600 x 5600 coupled SVD takes minutes.",
    "PPO: `PPO('MlpPolicy', env, n_steps={n_steps}, batch_size={batch_size}, n_epochs={n_epochs}, "
    "device='cpu')`, `learn({total})` timed (a fresh model per repeat, after a warm-up model in full "
    "runs); `torch.set_num_threads(1)`. The ceiling is the same PPO on an env with the same spaces "
    "that costs nothing.",
)


def _json_default(obj):
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.bool_):
        return bool(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def run_all(mode: str, repeats: int | None, only: list[str] | None, subprocess_mode: bool,
            progress: Callable[[str], None]) -> dict:
    spec = dict(SIZES[mode])
    if repeats is not None:
        spec["repeats"] = spec["sigma_repeats"] = int(repeats)
    jobs: list[tuple[str, dict]] = [("baseline", spec), ("reference_check", spec), ("reference", spec),
                                    ("single_env", spec)]
    jobs += [("vector_env", {**spec, "num_envs": n}) for n in spec["vector_sizes"]]
    jobs += [("nonlinear", spec), ("sigma", spec), ("ppo", spec)]
    if only:
        jobs = [j for j in jobs if j[0] in only or j[0] == "reference"]
    report: dict[str, Any] = dict(mode=mode, repeats=spec["repeats"], spec=spec, started=datetime.datetime.now().isoformat(timespec="seconds"),
                                  load_start=_load(), rows=[], figures={}, breakdowns={}, errors={},
                                  subprocess=subprocess_mode)
    t0 = time.perf_counter()
    for name, fspec in jobs:
        label = name + (f"[{fspec['num_envs']}]" if name == "vector_env" else "")
        progress(f"  {label} ...")
        res = _run_figure(name, fspec, subprocess_mode)
        report["figures"][label] = {k: v for k, v in res.items() if k not in ("rows", "breakdown")}
        if res.get("error"):
            report["errors"][label] = res["error"]
            progress(f"    failed: {res['error']}")
        report["rows"] += res.get("rows", [])
        report["breakdowns"].update(res.get("breakdown", {}))
        for key in ("reference_check", "env_build_cold_s", "lifted_first_build_s"):
            if key in res:
                report[key] = res[key]
        progress(f"    {res.get('seconds', float('nan')):.1f} s, maxrss {res.get('maxrss_mb', float('nan')):.0f} MB, "
                 f"load {res.get('load_end')}")
    report["baseline_maxrss_mb"] = report["figures"].get("baseline", {}).get("maxrss_mb")
    report["seconds"] = time.perf_counter() - t0
    report["load_end"] = _load()
    _finish(report["rows"])
    report["machine"] = _machine()
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.run", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/benchmark", help="output directory (default results/benchmark)")
    parser.add_argument("--quick", action="store_true", help="tiny sizes (for the test suite; timings meaningless)")
    parser.add_argument("--repeats", type=int, default=None, help="repeats per figure (default 5; quick 2)")
    parser.add_argument("--only", default=None, help=f"comma-separated figures among {', '.join(FIGURES)}")
    parser.add_argument("--isolation", choices=("subprocess", "inprocess"), default=None,
                        help="run each figure in its own subprocess (default; own maxrss) or all in this "
                             "process (default with --quick; maxrss is then cumulative)")
    parser.add_argument("--_child", help=argparse.SUPPRESS)
    parser.add_argument("--_spec", help=argparse.SUPPRESS)
    parser.add_argument("--_result", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args._child:
        result = _child(args._child, json.loads(args._spec))
        Path(args._result).write_text(json.dumps(result, default=_json_default))
        return 0
    if args.repeats is not None and args.repeats < 1:
        parser.error("--repeats must be >= 1")
    only = [s.strip() for s in args.only.split(",")] if args.only else None
    if only:
        unknown = sorted(set(only) - set(FIGURES))
        if unknown:
            parser.error(f"unknown figure(s) {unknown}; valid: {', '.join(FIGURES)}")
    mode = "quick" if args.quick else "full"
    command = "python -m benchmarks.run " + " ".join(argv if argv is not None else sys.argv[1:])
    print(f"benchmarks ({mode}), load {_load()}", flush=True)
    isolation = args.isolation or SIZES[mode]["isolation"]
    report = run_all(mode, args.repeats, only, isolation == "subprocess", lambda s: print(s, flush=True))
    report["command"] = command.strip()
    out = Path(args.out)
    md = render_markdown(report)
    atomic_write(out / "benchmark.json", json.dumps(report, indent=1, default=_json_default) + "\n")
    atomic_write(out / "PERFORMANCE.md", md)
    print()
    print("\n".join(_table(report["rows"])))
    print(f"\nwrote {out / 'benchmark.json'} and {out / 'PERFORMANCE.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
