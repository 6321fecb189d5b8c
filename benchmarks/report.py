"""PERFORMANCE.md rendered from a finished report (numbers from :mod:`pdilc_gym.benchmarks.targets`).

Nothing is computed here beyond formatting: every value comes from the report dictionary that
:func:`pdilc_gym.benchmarks.run.run_all` assembles, section by section.

>>> fmt(25123.4), fmt(0.0123, "s"), fmt(0.0005, "s"), fmt(float("nan"))
('25,123', '0.0123 s', '0.5 ms', 'n/a')
"""

from __future__ import annotations

import math

__all__ = ["fmt", "rows_table", "targets_table", "breakdown_lines", "render_markdown", "METHOD_NOTES"]


def fmt(v, unit: str = "") -> str:
    """A number for the tables: thousands separators, 3 significant digits, ms below 1 s."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    if unit == "s":
        return f"{v:.3g} s" if v >= 1e-3 else f"{v * 1e3:.3g} ms"
    if abs(v) >= 100:
        return f"{v:,.0f}"
    return f"{v:.3g}"


def _ratio_text(r: dict) -> str:
    ratio = r.get("ratio")
    if r["key"] in ("ppo", "ppo_vec") and ratio is not None:
        return f"{100 * ratio:.0f} % of ceiling"
    if r["key"] == "reference":
        return "1"
    text = f"{fmt(ratio)}x" if ratio is not None else "-"
    if r["key"].startswith("sigma_"):
        text += f"; sigma x {r['sigma_x']:.10f}, y {r['sigma_y']:.10f}; max abs diff {r['max_abs_diff']:.1e}"
    return text


def _memory_text(r: dict) -> str:
    mem = "-"
    if "py_peak_build_mb" in r:
        step = r.get("py_peak_step_mb")
        mem = f"{r['py_peak_build_mb']:.1f} / " + ("-" if step is None else f"{step:.1f}")
    if "py_peak_dense_mb" in r:
        mem += f"; dense {r['py_peak_dense_mb']:.0f}"
    return mem


def rows_table(rows: list[dict]) -> list[str]:
    """All measured rows: median, range, CPU-time rate, reference, ratio, memory."""
    lines = ["| figure | size | median | range (min-max) | by CPU time | reference | ratio | "
             "py peak MB (build / step) | maxrss MB |", "|---|---|---:|---:|---:|---:|---|---:|---:|"]
    for r in rows:
        s, unit = r["stats"], r["unit"]
        med = fmt(s["median"], unit) + ("" if unit == "s" else f" {unit}")
        rng = f"{fmt(s['min'], unit)} - {fmt(s['max'], unit)}"
        cpu = f"{fmt(s['cpu_median'])} {unit}" if "cpu_median" in s else "-"
        ref = "-"
        if r["key"] != "reference" and r.get("reference_value") is not None:
            ref = f"{fmt(r['reference_value'], unit)} ({r.get('reference_label', '')})"
        lines.append(f"| {r['figure']} | {r['size']} | {med} | {rng} | {cpu} | {ref} | {_ratio_text(r)} "
                     f"| {_memory_text(r)} | {r.get('maxrss_mb', float('nan')):.0f} |")
    return lines


def targets_table(targets: list[dict]) -> list[str]:
    """One line per target (issue 13, and issue 5's sigma_max): measured value, ratio, met or missed, note."""
    lines = ["| target | measured | ratio (same run) | met | note |", "|---|---:|---|---|---|"]
    for t in targets:
        if t["value"] is None:
            measured = "-"
        elif t["unit"] == "%":
            measured = f"{t['value']:.0f} %"
        else:
            measured = fmt(t["value"], t["unit"]) + ("" if t["unit"] == "s" else f" {t['unit']}")
        if t["ratio"] is None:
            ratio = "-"
        elif t["key"] == "ppo_vec":
            ratio = f"{100 * t['ratio']:.0f} % {t['ratio_label']}"
        else:
            ratio = f"{fmt(t['ratio'])} {t['ratio_label']}"
        if t["met"] is None:
            met = "not measured" if t["value"] is None or not math.isfinite(t["value"]) else "not judged"
        else:
            met = "met" if t["met"] else "**missed**"
        lines.append(f"| {t['target']} | {measured} | {ratio} | {met} | {t['note'] or '-'} |")
    return lines


def _kept_text(bd: dict) -> str:
    if bd.get("drop_slow", True):
        return "preempted steps dropped"
    return "every step kept: a step in which many members reset is long by design"


def breakdown_lines(breakdowns: dict) -> list[str]:
    """Per breakdown: what ran, the step and kernel times, and one row per layer that ran."""
    lines = []
    for name, bd in breakdowns.items():
        kernels = ", ".join(f"{k.rsplit('.', 1)[-1]} {v:.1f}" for k, v in bd["kernels_us_per_trial"].items())
        lines += ["", f"**{name}**, backend: {bd['backend']}. Step {bd['step_us_per_trial']:.1f} µs per trial "
                  f"({bd['steps_kept']} of {bd['steps']} steps of {bd['trials_per_step']} trial"
                  f"{'s' if bd['trials_per_step'] > 1 else ''}; {_kept_text(bd)}), of which compiled kernels "
                  f"{bd['kernel_us_per_trial']:.1f} µs ({100 * bd['kernel_share']:.0f} %: "
                  f"{kernels or 'none'}), so the env overhead is {100 * bd['env_overhead_share']:.0f} %. "
                  f"Under the profiler the step took {bd['profiled_step_us_per_trial']:.1f} µs per trial "
                  f"({bd['profiled_steps_kept']} steps kept); "
                  f"{100 * bd['coverage']:.1f} % of it (less the harness's own {100 * bd['harness_share']:.1f} %) "
                  "is attributed below; the rest is the profiler's own switching and per-call costs."
                  + (f" The resets of members whose episode ended (SB3's autoreset in the step: a new random contour, "
                     f"a plant draw and trial 0 each, serial Python) took {100 * bd['reset_share']:.0f} % of the step "
                     "(a pass of their own, `EpisodeBatch.reset` timed)." if "reset_share" in bd else ""), "",
                  "| layer | µs per trial | share of the step | share under the profiler | top functions |",
                  "|---|---:|---:|---:|---|"]
        for r in bd["rows"]:
            lines.append(f"| {r['layer']} | {r['us_per_trial']:.3g} | {100 * r['share']:.3g} % | "
                         f"{100 * r['profiled_share']:.3g} % | {', '.join(f'`{n}`' for n in r['top']) or '-'} |")
    return lines


def _header(report: dict) -> list[str]:
    m, v = report["machine"], report["machine"]["versions"]
    return [
        "# Performance", "", "Generated by `python -m pdilc_gym.benchmarks.run` (issues 5 and 13); do not edit by hand.", "",
        f"Command: `{report['command']}` ({report['mode']} sizes, {report['repeats']} repeats per figure), "
        f"{report['started']}, {report['seconds']:.0f} s in total.", "",
        *(["**A quick run** (`--quick`: tiny sizes and repeats, for the test suite): its timings, ratios and memory "
           "figures mean nothing (its rows do not even share one trial length), and no target is judged.", ""]
          if report["mode"] == "quick" else []),
        f"Machine: {m['cpu']}, {m['logical_cpus']} logical CPUs, {m['memory_gb']} GB RAM, {m['platform']}. "
        f"Python {v.get('python')}, numpy {v.get('numpy')} ({m.get('blas') or 'BLAS ?'}), scipy {v.get('scipy')}, "
        f"numba {v.get('numba')} ({m['numba_threads']} threads: the most a batch's kernel calls are spread over, "
        f"`pdilc_gym._kernel_api.run_tasks`), "
        f"python-control {v.get('control', '?')}, gymnasium {v.get('gymnasium')}, torch {v.get('torch', '?')}, "
        f"stable-baselines3 {v.get('stable_baselines3', '?')}. Thread variables: {m['thread_env'] or 'none set'}.", "",
        f"Load average (1, 5, 15 min, `os.getloadavg()`) on {m['logical_cpus']} CPUs: {report['load_start']} at the "
        f"start, {report['load_end']} at the end; per figure in `benchmark.json`. The machine is shared: a load "
        "above the CPU count means the figures ran slower than on an idle machine.", "",
    ]


def _reference_check(check: dict) -> list[str]:
    if not check:
        return []
    diffs = ", ".join(f"{k} {d:.1e}" for k, d in check.get("laws", {}).items())
    return [f"Reference check: the python-control trial gives the same contour RMS per trial as "
            f"`pdilc_gym.ilc.run_ilc` on the {check.get('contour')} for trials 0-{check.get('trials')}: "
            f"largest relative difference {diffs} (tolerance {check.get('rtol')}): "
            f"**{'passed' if check.get('passed') else 'FAILED'}**.", ""]


def _setup_costs(report: dict) -> list[str]:
    extra = []
    if report.get("env_build_cold_s") is not None:
        where = ("in the single-env figure's own process" if report.get("subprocess")
                 else "in this process, after the figures before it (not a fresh process)")
        extra.append(f"first `gym.make` and steps {where} (Q-operator set-up included, and numba's compilation "
                     f"when its cache is cold): {report['env_build_cold_s']:.2f} s")
    if report.get("lifted_first_build_s") is not None:
        where = "in a fresh process" if report.get("subprocess") else "in this process (not a fresh one)"
        extra.append(f"first `LiftedModel` {where}: {report['lifted_first_build_s']:.2f} s")
    sig = [r for r in report["rows"] if r["key"].startswith("sigma_")]
    if sig:
        extra.append("all D8 figures (`LiftedModel.sigma_max()`: x, y, stacked, coupled, spectral radius): "
                     + ", ".join(f"{r['key'][6:]} {r['all_d8_seconds']:.2f} s" for r in sig))
    for case, parts in (report.get("compile") or {}).items():
        extra.append(f"first use, {case} numba cache: " + ", ".join(f"{k} {v:.2f} s" for k, v in parts.items()))
    return ["", "Set-up costs (not in the table): " + "; ".join(extra) + "."] if extra else []


def render_markdown(report: dict) -> str:
    """The whole PERFORMANCE.md of a finished report."""
    lines = _header(report) + _reference_check(report.get("reference_check") or {})
    lines += ["## Targets (issue 13; sigma_max from issue 5)", "",
              f"Measured in this run on {report['machine']['logical_cpus']} CPUs at "
              f"load {report['load_start']} (start) to {report['load_end']} (end); ratios against references "
              "measured in the same run.", ""]
    lines += targets_table(report["targets"])
    lines += ["", "## All figures", ""] + rows_table(report["rows"])
    if report.get("errors"):
        lines += ["", "Figures that failed: " + "; ".join(f"{k}: {e}" for k, e in report["errors"].items())]
    if report.get("skipped"):
        lines += ["", "Figures skipped: " + "; ".join(f"{k}: {e}" for k, e in report["skipped"].items())]
    lines += _setup_costs(report)
    if report.get("breakdowns"):
        lines += ["", "## Where the time goes", "", BREAKDOWN_NOTE]
        lines += breakdown_lines(report["breakdowns"])
    spec = report["spec"]
    notes = [n.format(**spec["ppo"], batch=spec["batch"], large_batch=spec["large_batch"],
                      seconds_per_repeat=spec["seconds_per_repeat"], trials=spec["episode_trials"],
                      cycle=spec["episode_trials"] + 1) for n in METHOD_NOTES]
    notes.append(MEMORY_NOTE_SUBPROCESS.format(report.get("baseline_maxrss_mb") or float("nan"))
                 if report.get("subprocess") else MEMORY_NOTE_INPROCESS)
    lines += ["", "## Method", ""] + [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"


BREAKDOWN_NOTE = (
    "Two passes over the same env steps (`benchmarks/phases.py`). The kernel pass times every call of a "
    "compiled numba kernel (a timer on numba's `Dispatcher.__call__`; a batch of kernel calls spread over "
    "threads is timed once, as the wall time of its threaded region; nothing else instrumented; the compiled "
    "passes of the observation features and of the step rules, `pdilc_gym._kernels_features` and "
    "`pdilc_gym.envs.rules`, are env work, not kernels): its step "
    "time and kernel share are the ones the overhead targets use; the env overhead is everything outside "
    "the kernels. The profile pass (`cProfile`) splits the time outside the kernels by the module of the "
    "function it is spent in; numpy, builtins and the standard library are charged to their first caller "
    "in this project or Gymnasium. 'µs per trial' and 'share of the step' put the kernel pass's time outside "
    "the kernels into the layers in the profile's proportions; 'share under the profiler' is the raw "
    "profile (the profiler's overhead inflates the Python layers). Only layers that ran have a row; the "
    "attributed part of the profiled time (less the measurement harness's own frames) is stated: about 98 %, "
    "the rest being the profiler's own switching and per-call costs, which it cannot see. Steps longer than "
    "3x the median are dropped from either pass (preempted), and so are profiled steps whose profile missed "
    "more than 3x the median part of their wall time (preempted while the profiler was switching).")

METHOD_NOTES = (
    "Every speed is the median over the repeats of wall-clock throughput; each repeat runs enough "
    "steps for about {seconds_per_repeat:g} s (sized from one warm-up step). The range is the slowest and fastest "
    "repeat. 'By CPU time' is the same work divided by the process CPU time (all threads): on a "
    "shared machine it shows the cost of the code itself. Ratios and targets use the wall-clock median. "
    "An env row and its core row (no env) are measured in one process with their repeats interleaved "
    "(env, core, core, env, ...; `benchmarks/timing.py` `interleaved_rates`), so that the two are read in "
    "one phase of the machine.",
    "Single env: `gym.make('PDILCStage-v0')` with the sector contour and Table 1's PDILC gains as a "
    "constant action; one step = learning update, Q-filter, trial simulation, exact contour error, "
    "observation, reward. Resets (every {trials} trials) are outside the timed region.",
    "Vector env: `gym.make_vec('PDILCStage-v0', num_envs=n)` (the registered batched vector entry "
    "point); trials per second = n x steps per second; the autoreset steps are timed and counted "
    "(each runs trial 0 for every member, one in {cycle} steps), and every repeat is a whole number of those "
    "{cycle}-step cycles (the core rows' of {trials}), so each holds the same share of them. 'No slower per trial' "
    "compares {batch} and {large_batch} stages in one process of their own (`fig_vector_scaling`), their repeats "
    "interleaved ({batch}, {large_batch}, {large_batch}, {batch}, ...), and reads the median of the pairs' ratios: "
    "the rows of the two sizes in the table come from separate measurements (in a full run, separate processes "
    "minutes apart), which a change of the shared machine's speed can set apart by more than the code does.",
    "Core rows: `pdilc_gym.ilc.ILCBatch.step` alone, without the env layer.",
    "Benchmark setting: `gym.make('PDILCBench-v2')` (random train contours, perturbed plants, encoder and noise, "
    "`gains+filter` with the wide gain ranges; the trainer's default env) and `pdilc_gym.agents.vec_env."
    "BatchedPDILCVecEnv` with its keywords, stepped with uniform random actions. The single env's resets are "
    "outside the timed region. The batched env resets a member in the step that ends its episode (SB3's "
    "autoreset), and its members end theirs together every {trials} steps (the env's `max_trials`) but for those that "
    "diverged (about 60 of 64 in one step): every repeat, and the breakdown's steps, are whole {trials}-step cycles, "
    "and the breakdown keeps every step (the preemption rule would drop the reset steps).",
    "Reference: `benchmarks/reference.py`, python-control closed loops (`c2d`, `feedback`, "
    "`append`), one `forced_response` per axis and trial (reference and feedforward as two inputs), "
    "the learning law written out, `scipy.signal.filtfilt(method='gust')` for Q, the core's exact "
    "contour error. Checked against `run_ilc` before the run (the line above the targets, when the run "
    "includes the check). The single env's ratio (its 200x target) is to a second reference measured in the "
    "single env's own figure, its repeats interleaved with the env's and the core's (each a whole run of {trials} "
    "trials): the table's 'interleaved with' row; every other ratio is to the reference row, measured in a "
    "process of its own.",
    "Nonlinear: the same envs with `encoder_resolution_um=0.5, saturation_v=10.0` (the compiled "
    "per-sample loop). Its ratio is against the linear python-control reference (python-control has "
    "no cheaper way to put quantisation in the loop).",
    "sigma_max: `scipy.sparse.linalg.svds(k=1, tol=1e-10)` on `LiftedModel.axis_operator(i)` (the "
    "settings of `LiftedModel.sigma_max`); the row's median is the slower of the two axes. The dense "
    "comparison is `numpy.linalg.norm(M_i, 2)` of the dense per-axis matrix built independently "
    "(`pdilc_gym.benchmarks.reference.dense_axis_matrix`); building it is not timed.",
    "PPO: `PPO('MlpPolicy', env, n_steps={n_steps}, batch_size={batch_size}, n_epochs={n_epochs}, "
    "device='cpu')`, `learn({total})` timed (a fresh model per repeat, after a warm-up model in full "
    "runs); `torch.set_num_threads(1)`. The ceiling is the same PPO on an env with the same spaces "
    "that costs nothing (`benchmarks/ppo.py`); the batched row uses `pdilc_gym.agents.vec_env.BatchedPDILCVecEnv` "
    "against a zero-cost SB3 `VecEnv` with as many members.",
    "Compile time: `pdilc_gym.benchmarks.compile_time` in a fresh process (`python -c`, its clock started before "
    "the package is imported: `compile_time.CHILD_CODE`) with `NUMBA_CACHE_DIR` pointing at a new, empty "
    "directory (imports plus the first reset and step of the linear single, nonlinear single and vector envs, "
    "which compiles every kernel), then once more with that cache.",
)

MEMORY_NOTE_SUBPROCESS = (
    "Memory: each figure runs in its own subprocess; 'maxrss' is that process's "
    "`getrusage(RUSAGE_SELF).ru_maxrss`, imports included (imports alone: {:.0f} MB; the single env's figure "
    "also holds its python-control reference). 'py peak' is the "
    "`tracemalloc` peak of Python and numpy allocations in an untimed pass: 'build' = construction and the "
    "first steps, cold (Q-operator set-up included); 'step' = a few more steps, warm.")
MEMORY_NOTE_INPROCESS = (
    "Memory: all figures ran in one process (`--isolation inprocess`), so 'maxrss' is cumulative; 'py peak' "
    "is the `tracemalloc` peak of an untimed pass ('build' = construction and first steps; 'step' = a few "
    "more steps).")
