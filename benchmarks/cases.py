"""The measured cases ("figures") of the benchmark, each ``spec -> {"rows": [...], ...}``.

Every figure runs in its own process (:func:`pdilc_gym.benchmarks.timing.run_isolated`) and returns rows
of raw measurements: ``key``, ``figure``, ``size``, ``unit`` and ``stats`` (median, min, max of
the repeats, :func:`pdilc_gym.benchmarks.timing.rate`), plus memory peaks; ratios and targets are computed
afterwards from all rows together (:mod:`pdilc_gym.benchmarks.targets`). Only public APIs are used:
``gym.make``, ``gym.make_vec``, :class:`~pdilc_gym.ilc.ILCBatch`, :class:`~pdilc_gym.stage.Stage`,
:class:`~pdilc_gym.lifted.LiftedModel`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from pdilc_gym.benchmarks.phases import breakdown
from pdilc_gym.benchmarks.timing import Clock, interleaved_rates, rate, stats, traced
from pdilc_gym.envs.config import default_config

__all__ = ["ENV_ID", "LAWS", "NONLINEAR_KW", "fig_baseline", "fig_reference_check", "fig_reference", "fig_single_env",
           "fig_vector_env", "fig_vector_scaling", "fig_nonlinear", "fig_sigma", "fig_bench_single", "fig_bench_vec",
           "contour_of", "paper_action", "find_batch"]

ENV_ID = "PDILCStage-v0"
LAWS = ("pdilc", "tdilc", "ccilc")

#: Encoder step [µm] and actuator limit [V] of the nonlinear figures (the paper's encoder; the
#: limit is above the peak voltage of the paper contours, so it clips only on divergence).
NONLINEAR_KW = dict(encoder_resolution_um=0.5, saturation_v=10.0)

#: Trials of one fixed-gain run of the figures (the env's default ``max_trials``): the single env's breakdown,
#: the core rows and the python-control reference start a new run every this many trials.
EPISODE_TRIALS = int(default_config()["max_trials"])

#: Seconds the reference's runner waits after its clock stops: the BLAS worker threads its large calls
#: woke spin on the other CPU for about 0.1 s, and the run interleaved next must not share the machine
#: with them (measured: the single env's CPU time read 13 % above its wall time right after a reference
#: repeat, and equal to it after a wait of 0.1 s).
REFERENCE_SETTLE_S = 0.2


def contour_of(spec: dict):
    """The benchmark's contour: the paper's sector, ``spec["duration_s"]`` long."""
    from pdilc_gym.contours import make_contour

    return make_contour("sector", duration_s=spec["duration_s"])


def paper_action(env) -> np.ndarray:
    """Table 1's PDILC gains of the sector as an action of ``env``."""
    from pdilc_gym.laws import paper_gains

    return np.asarray(env.unwrapped.gains_to_action(paper_gains("sector", "pdilc")), dtype=np.float32)


def _paper_actions(contour, n: int) -> np.ndarray:
    """:func:`paper_action` of the env on ``contour`` for each of ``n`` vector-env members, (n, dim)."""
    import gymnasium as gym

    single = gym.make(ENV_ID, contour=contour)
    try:
        return np.tile(paper_action(single), (n, 1))
    finally:
        single.close()


def find_batch(obj, depth: int = 3):
    """The :class:`~pdilc_gym.ilc.ILCBatch` an env drives (searched through its attributes), or None."""
    from pdilc_gym.ilc import ILCBatch

    seen: set[int] = set()
    frontier = [getattr(obj, "unwrapped", obj)]
    for _ in range(depth):
        nxt = []
        for o in frontier:
            if isinstance(o, ILCBatch):
                return o
            if id(o) in seen or not hasattr(o, "__dict__"):
                continue
            seen.add(id(o))
            nxt += list(vars(o).values())
        frontier = nxt
    return None


def _backend_attr(env) -> str | None:
    batch = find_batch(env)
    value = getattr(batch, "backend", None) if batch is not None else None
    return None if value is None else str(getattr(value, "name", value))


# ---------------------------------------------------------------------------------------------
# runners: ``run(count) -> Clock``
# ---------------------------------------------------------------------------------------------
def _env_step_runner(env, action) -> Callable[[int], Clock]:
    """``count`` steps of a single env, resets outside the timed region."""
    state = {"done": True}

    def run(count: int) -> Clock:
        clock = Clock()
        for _ in range(count):
            if state["done"]:
                env.reset(seed=0)
            with clock:
                _, _, term, trunc, _ = env.step(action)
            state["done"] = term or trunc
        return clock

    return run


def _vec_step_runner(env, actions) -> Callable[[int], Clock]:
    """``count`` vector steps (autoreset steps included, each one trial per member)."""
    env.reset(seed=0)

    def run(count: int) -> Clock:
        with Clock() as clock:
            for _ in range(count):
                env.step(actions)
        return clock

    return run


def _steps_per_episode(env) -> int:
    """A vector env's steps per episode: ``max_trials`` trials, then the autoreset step (trial 0 for every member)."""
    return int(env.spec.max_episode_steps) + 1


def _core_runner(contour, n: int, **stage_kw) -> Callable[[int], Clock]:
    """``count`` steps of ``ILCBatch.step`` of batch ``n`` alone (reset every :data:`EPISODE_TRIALS` trials)."""
    from pdilc_gym.ilc import ILCBatch
    from pdilc_gym.laws import gains_to_array, paper_gains
    from pdilc_gym.stage import Stage, StageConfig

    gains = gains_to_array(paper_gains("sector", "pdilc"), "pdilc")
    batch = ILCBatch(Stage(StageConfig(**stage_kw)) if stage_kw else Stage(), "pdilc", contour, n)
    batch.reset()

    def run(count: int) -> Clock:
        with Clock() as clock:
            for _ in range(count):
                if batch.trial >= EPISODE_TRIALS:
                    batch.reset()
                batch.step(gains)
        return clock

    return run


def _single_breakdown(env, action, steps: int) -> dict:
    """:func:`pdilc_gym.benchmarks.phases.breakdown` of single-env steps, resets (every :data:`EPISODE_TRIALS`
    trials) outside."""
    env.reset(seed=0)
    state = {"n": 0}

    def between() -> None:
        state["n"] += 1
        if state["n"] % EPISODE_TRIALS == 0:
            env.reset(seed=0)

    return breakdown(lambda: env.step(action), steps, 1, between, backend_attr=_backend_attr(env))


# ---------------------------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------------------------
def fig_baseline(spec: dict) -> dict:
    """Resident memory after the imports alone (subtract from the figures' maxrss)."""
    import gymnasium  # noqa: F401
    import scipy.signal  # noqa: F401

    import pdilc_gym  # noqa: F401
    import pdilc_gym.envs.stage_env  # noqa: F401

    return dict(rows=[])


def fig_reference_check(spec: dict) -> dict:
    """The python-control reference trial against ``run_ilc`` (contour RMS per trial)."""
    from pdilc_gym.benchmarks.reference import check_against_core

    t = time.perf_counter()
    res = check_against_core(spec["reference_check_trials"], LAWS, duration_s=spec["reference_check_duration_s"])
    res["seconds"] = time.perf_counter() - t
    return dict(rows=[], reference_check=res)


def _reference_runner(spec: dict, mem: dict | None = None) -> tuple[Callable[[int], Clock], int]:
    """``run(count)`` of the python-control reference trial (PDILC on the sector, Table 1's gains, a reset
    every :data:`EPISODE_TRIALS` trials, inside the clock) and its samples per trial; ``mem`` gets its memory peaks."""
    from pdilc_gym.benchmarks.reference import ReferenceTrial

    mem = {} if mem is None else mem
    with traced(mem, "py_peak_build_mb"):
        ref = ReferenceTrial(contour_of(spec), "pdilc", gains="paper")
        ref.reset()
        ref.step()
    with traced(mem, "py_peak_step_mb"):
        ref.step()
    ref.reset()

    def run(count: int) -> Clock:
        with Clock() as clock:
            for _ in range(count):
                if ref.trial >= EPISODE_TRIALS:
                    ref.reset()
                ref.step()
        time.sleep(REFERENCE_SETTLE_S)  # outside the clock
        return clock

    return run, ref.n


def fig_reference(spec: dict) -> dict:
    """Trials per second of the python-control reference (the yardstick of every ratio)."""
    mem: dict = {}
    run, n = _reference_runner(spec, mem)
    stats = rate(run, 1, spec["repeats"], spec["reference_seconds_per_repeat"])
    return dict(rows=[dict(key="reference", figure="python-control reference trial (PDILC, sector)",
                           size=f"N={n}", unit="trials/s", stats=stats, **mem)])


def _single_case(spec: dict, key: str, figure: str, core_key: str, core_figure: str, bd_name: str,
                 paired_reference: bool = False, **env_kw) -> dict:
    import gymnasium as gym

    import pdilc_gym  # noqa: F401  (registers the ids)

    contour = contour_of(spec)
    mem: dict = {}
    t = time.perf_counter()
    with traced(mem, "py_peak_build_mb"):
        env = gym.make(ENV_ID, contour=contour, **env_kw)
        env.reset(seed=0)
        action = paper_action(env)
        env.step(action)
    build_s = time.perf_counter() - t
    with traced(mem, "py_peak_step_mb"):
        for _ in range(3):
            env.step(action)
    # the env and the bare core interleaved: the env's cost over the core is read in one phase of the machine;
    # with paired_reference the python-control reference too, so the env's ratio to it is read in that phase
    runs = [(_env_step_runner(env, action), 1), (_core_runner(contour, 1, **env_kw), 1)]
    if paired_reference:
        runs.append((_reference_runner(spec)[0], 1))
    cycles = [1, 1, EPISODE_TRIALS][: len(runs)]  # a reference repeat holds whole runs of it
    stats, core, *ref = interleaved_rates(runs, spec["repeats"], spec["seconds_per_repeat"], cycles=cycles)
    label = "".join(f"; {k}={v}" for k, v in env_kw.items())
    rows = [dict(key=key, figure=figure, size=f"N={contour.n_samples}{label}", unit="trials/s", stats=stats, **mem),
            dict(key=core_key, figure=core_figure, size=f"N={contour.n_samples}", unit="trials/s", stats=core)]
    if ref:
        rows.append(dict(key=f"{key}_reference", figure=f"python-control reference trial, interleaved with the {figure}",
                         size=f"N={contour.n_samples}", unit="trials/s", stats=ref[0]))
        rows[0]["reference_key"] = f"{key}_reference"
    bd = _single_breakdown(env, action, spec["breakdown_steps"])
    env.close()
    return dict(rows=rows, breakdown={bd_name: bd}, env_build_cold_s=build_s)


def fig_single_env(spec: dict) -> dict:
    """``gym.make`` steps per second, the bare core at batch 1 and the python-control reference, interleaved
    (the env's ratio target is read against that reference), and the single env's breakdown."""
    return _single_case(spec, "single_env", "single env step (gym.make)", "core_1",
                        "core ILCBatch.step, batch 1 (no env)", "single env (batch 1)", paired_reference=True)


def fig_nonlinear(spec: dict) -> dict:
    """The single env with encoder quantisation and saturation in the loop."""
    out = _single_case(spec, "nonlinear_env", "nonlinear path, single env step", "nonlinear_core_1",
                       "nonlinear path, core ILCBatch.step, batch 1", "nonlinear env (batch 1)", **NONLINEAR_KW)
    out.pop("env_build_cold_s")
    return out


def fig_vector_env(spec: dict) -> dict:
    """``gym.make_vec`` trials per second at ``spec["num_envs"]`` (nonlinear if ``spec["nonlinear"]``)."""
    import gymnasium as gym

    import pdilc_gym  # noqa: F401

    n = int(spec["num_envs"])
    env_kw = dict(NONLINEAR_KW) if spec.get("nonlinear") else {}
    contour = contour_of(spec)
    actions = _paper_actions(contour, n)
    mem: dict = {}
    with traced(mem, "py_peak_build_mb"):
        env = gym.make_vec(ENV_ID, num_envs=n, contour=contour, **env_kw)
        env.reset(seed=0)
        env.step(actions)
    with traced(mem, "py_peak_step_mb"):
        for _ in range(2):
            env.step(actions)
    stats, core = interleaved_rates([(_vec_step_runner(env, actions), n), (_core_runner(contour, n, **env_kw), n)],
                                    spec["repeats"], spec["seconds_per_repeat"],
                                    cycles=(_steps_per_episode(env), EPISODE_TRIALS))
    prefix, what = ("nonlinear_", "nonlinear path, ") if env_kw else ("", "")
    label = "".join(f"; {k}={v}" for k, v in env_kw.items())
    size = f"n={n}, N={contour.n_samples}{label}"
    stages = f"{n} stage{'s' if n > 1 else ''}"
    rows = [dict(key=f"{prefix}vector_env_{n}", figure=f"{what}vector env, {stages} (gym.make_vec)", size=size,
                 unit="trials/s", stats=stats, **mem, vectorization=type(env.unwrapped).__name__),
            dict(key=f"{prefix}core_vec_{n}", figure=f"{what}core ILCBatch.step, batch {n} (no env)", size=size,
                 unit="trials/s", stats=core)]
    out: dict[str, Any] = dict(rows=rows)
    if n == spec["batch"]:
        env.reset(seed=0)
        bd = breakdown(lambda: env.step(actions), spec["vector_breakdown_steps"], n, backend_attr=_backend_attr(env))
        out["breakdown"] = {f"{what}vector env (batch {n})": bd}
    env.close()
    return out


def fig_vector_scaling(spec: dict) -> dict:
    """The rate per trial of the vector env of ``spec["large_batch"]`` stages against ``spec["batch"]``, both in
    one process with their repeats interleaved (:func:`~pdilc_gym.benchmarks.timing.interleaved_rates`): a
    change of the shared machine's speed during the run then moves both sizes of a pair, where two figures
    measured minutes apart in their own processes can land in different phases of the machine. Each pair's
    ratio is taken; the target reads their median."""
    import gymnasium as gym

    import pdilc_gym  # noqa: F401

    small, large = int(spec["batch"]), int(spec["large_batch"])
    contour = contour_of(spec)
    envs = [gym.make_vec(ENV_ID, num_envs=n, contour=contour) for n in (small, large)]
    runs = [(_vec_step_runner(env, _paper_actions(contour, n)), n) for env, n in zip(envs, (small, large), strict=True)]
    for run, _ in runs:
        run(2)  # warm: the first steps and their caches
    a, b = interleaved_rates(runs, spec["repeats"], spec["seconds_per_repeat"],
                             cycles=[_steps_per_episode(env) for env in envs])
    for env in envs:
        env.close()
    ratios = [y / x for x, y in zip(a["values"], b["values"], strict=True)]
    return dict(rows=[], vector_scaling=dict(batch=small, large_batch=large, ratio=stats(ratios), small=a, large=b))


def _svds_top(op) -> float:
    """Largest singular value by ARPACK, with the settings of :meth:`LiftedModel.sigma_max`."""
    from scipy.sparse.linalg import svds

    n = op.shape[1]
    s = svds(op, k=1, which="LM", return_singular_vectors=False, tol=1e-10, maxiter=20000, v0=np.ones(n) / np.sqrt(n))
    return float(s[0])


def _sigma_law(spec: dict, stage, contour, law: str, dense_mem: dict | None) -> dict:
    from pdilc_gym.benchmarks.reference import ReferenceTrial, dense_axis_matrix
    from pdilc_gym.ilc import resolve_gains
    from pdilc_gym.lifted import LiftedModel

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
        if dense_mem is not None and ax == 0:
            with traced(dense_mem, "py_peak_dense_mb"):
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
    return dict(key=f"sigma_{law}", figure=f"sigma_max(M) per axis, {law}", size=f"N={contour.n_samples}",
                unit="s", stats=op_stats, reference_value=float(np.median(dense_times)),
                reference_label="dense numpy.linalg.norm(M, 2), per axis", sigma_x=sig[0], sigma_y=sig[1],
                max_abs_diff=max(diffs), model_build_s=build_s, all_d8_seconds=float(np.median(all_times)),
                **(dense_mem or {}))


def fig_sigma(spec: dict) -> dict:
    """sigma_max(M) per law by ARPACK on the structured operator, against the dense 2-norm."""
    from pdilc_gym.ilc import resolve_gains
    from pdilc_gym.lifted import LiftedModel
    from pdilc_gym.stage import Stage

    contour = contour_of(spec)
    stage = Stage()
    mem: dict = {}
    t = time.perf_counter()
    with traced(mem, "py_peak_build_mb"):
        model = LiftedModel(stage, contour, "pdilc", resolve_gains("paper", "sector", "pdilc"))
    first_build_s = time.perf_counter() - t
    with traced(mem, "py_peak_step_mb"):
        _svds_top(model.axis_operator(0))
    rows = [_sigma_law(spec, stage, contour, law, {} if law == LAWS[0] else None) for law in LAWS]
    rows[0].update(mem)
    return dict(rows=rows, lifted_first_build_s=first_build_s)


# ---------------------------------------------------------------------------------------------
# the benchmark setting (PDILCBench-v2) as the RL agents train on it
# ---------------------------------------------------------------------------------------------
def _random_actions(space, count: int, seed: int = 1) -> list[np.ndarray]:
    """``count`` uniform actions of ``space`` (gains, the whole Q-cutoff grid, leads 0-300)."""
    space.seed(seed)
    return [space.sample() for _ in range(count)]


def fig_bench_single(spec: dict) -> dict:
    """``gym.make("PDILCBench-v2")`` (random train contours, gains+filter with the wide gain ranges,
    perturbed plants, 0.5 µm encoder and noise; the trainer's default env) stepped with uniform random
    actions; resets outside the timed region."""
    import gymnasium as gym

    import pdilc_gym  # noqa: F401

    mem: dict = {}
    with traced(mem, "py_peak_build_mb"):
        env = gym.make("PDILCBench-v2")
        env.reset(seed=0)
        env.step(env.action_space.sample())
    actions = _random_actions(env.action_space, 997)
    state = {"done": False, "k": 0}

    def step() -> None:
        action = actions[state["k"] % len(actions)]
        state["k"] += 1
        _, _, term, trunc, _ = env.step(action)
        state["done"] = term or trunc

    def between() -> None:  # a reset where the last step ended its episode, outside the clocks
        if state["done"]:
            env.reset()
            state["done"] = False

    def run(count: int) -> Clock:
        clock = Clock()
        for _ in range(count):
            between()
            with clock:
                step()
        return clock

    stats = rate(run, 1, spec["repeats"], spec["seconds_per_repeat"])
    n = find_batch(env).n_samples
    between()  # (the breakdown's warm-up step comes without it)
    bd = breakdown(step, spec["breakdown_steps"], 1, between, backend_attr=_backend_attr(env))
    env.close()
    return dict(rows=[dict(key="bench_single", figure="benchmark setting: PDILCBench-v2 single env step, random actions",
                           size=f"N={n}; random train contours, gains+filter", unit="trials/s", stats=stats,
                           backend=_backend_attr(env), **mem)],
                breakdown={"benchmark setting, single env (batch 1)": bd})


def fig_bench_vec(spec: dict) -> dict:
    """:class:`pdilc_gym.agents.vec_env.BatchedPDILCVecEnv` of ``spec["num_envs"]`` members with the
    keywords of PDILCBench-v2, uniform random actions; SB3's same-step autoresets are timed."""
    from pdilc_gym.agents.vec_env import BatchedPDILCVecEnv
    from pdilc_gym.envs import BENCH_V2_KWARGS

    n = int(spec["num_envs"])
    mem: dict = {}
    with traced(mem, "py_peak_build_mb"):
        venv = BatchedPDILCVecEnv(n, seed=0, **BENCH_V2_KWARGS)
        venv.reset()
    actions = [np.stack(a) for a in zip(*[_random_actions(venv.action_space, 61, seed=1 + i) for i in range(n)],
                                        strict=True)]
    venv.step(actions[0])
    state = {"k": 0}

    def step() -> None:
        venv.step(actions[state["k"] % len(actions)])
        state["k"] += 1

    def run(count: int) -> Clock:
        with Clock() as clock:
            for _ in range(count):
                step()
        return clock

    # SB3 resets a member in the step that ends its episode, and the members end theirs together (every
    # max_trials steps, but for those that diverged): every repeat is a whole number of those cycles
    cycle = venv._episodes.config.max_trials
    stats = interleaved_rates([(run, n)], spec["repeats"], spec["seconds_per_repeat"], cycles=[cycle])[0]
    batch = find_batch(venv._episodes)
    row = dict(key=f"bench_vec_{n}", figure=f"benchmark setting: BatchedPDILCVecEnv, {n} stages, random actions",
               size=f"n={n}, N={batch.n_samples}; random train contours, gains+filter", unit="trials/s", stats=stats,
               backend=batch.backend, **mem)
    out: dict[str, Any] = dict(rows=[row])
    if n == spec["batch"]:
        steps = -(-spec["vector_breakdown_steps"] // cycle) * cycle  # whole cycles, each step kept
        bd = breakdown(step, steps, n, backend_attr=batch.backend, drop_slow=False)
        bd["reset_share"] = _reset_share(venv._episodes, step, steps)
        out["breakdown"] = {f"benchmark setting, BatchedPDILCVecEnv (batch {n})": bd}
    venv.close()
    return out


def _reset_share(episodes, step: Callable[[], Any], steps: int) -> float:
    """The share of ``steps`` calls of ``step()`` spent in ``episodes.reset`` (the members' new episodes: a
    random contour, a plant draw and trial 0 each), timed by a wrapper on that one bound method, in a pass
    of its own (the breakdown's passes are not disturbed by it)."""
    inner, spent = episodes.reset, [0.0]

    def timed(*args, **kwargs):
        t = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            spent[0] += time.perf_counter() - t

    episodes.reset = timed
    try:
        t = time.perf_counter()
        for _ in range(steps):
            step()
        total = time.perf_counter() - t
    finally:
        del episodes.reset  # the class's method again
    return spent[0] / total
