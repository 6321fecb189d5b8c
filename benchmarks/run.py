"""One command for all benchmarks of issues 5 and 13: ``python -m pdilc_gym.benchmarks.run --out DIR``.

Measures, in one run, each figure a median of repeated runs and each speed also as a ratio
against a reference measured in the same run:

* ``reference``: the straightforward python-control trial of :mod:`pdilc_gym.benchmarks.reference`
  (checked first to give the same contour RMS per trial as :func:`pdilc_gym.ilc.run_ilc`);
* ``single_env``: ``gym.make("PDILCStage-v0")`` steps per second, the bare core (``ILCBatch.step``,
  batch 1), and where the time of a step goes (:mod:`pdilc_gym.benchmarks.phases`);
* ``vector_env``: ``gym.make_vec("PDILCStage-v0", num_envs=n)`` trials per second in total for
  each n of the sizes (autoreset steps included), the core, and the breakdown at the target batch;
* ``vector_scaling``: the vector env at the target batch and at the large one (64 and 256) in one process, their
  repeats interleaved: the ratio per trial that "no slower" reads (``--only vector_env`` runs it too);
* ``nonlinear``, ``nonlinear_vector``: the single and vector envs with encoder quantisation
  (0.5 µm) and actuator saturation in the loop;
* ``bench_single``, ``bench_vec``: the benchmark setting the RL agents train on, ``PDILCBench-v2``
  (random train contours, ``action_set="gains+filter"``, perturbed plants, 0.5 µm encoder and
  noise) with uniform random actions over the whole Q-cutoff grid and leads: the single env, and
  :class:`pdilc_gym.agents.vec_env.BatchedPDILCVecEnv` at each n of ``bench_vec_sizes`` (8 and 64);
* ``sigma``: sigma_max(M) per law (ARPACK on the structured per-axis operator) against
  ``numpy.linalg.norm(M, 2)`` of the dense per-axis matrix;
* ``ppo``, ``ppo_vec``: stable-baselines3 PPO training steps per second on the single env and on
  the batched SB3 VecEnv, against PPO on zero-cost envs with the same spaces (:mod:`pdilc_gym.benchmarks.ppo`);
* ``compile``: first use of the compiled kernels in a fresh process with an empty numba cache,
  and with a warm one (:mod:`pdilc_gym.benchmarks.compile_time`).

Each figure runs in its own subprocess (:mod:`pdilc_gym.benchmarks.timing`), so each reports its own peak
resident memory. Ratios and the targets of issue 13 are computed in :mod:`pdilc_gym.benchmarks.targets`, the
text rendered by :mod:`pdilc_gym.benchmarks.report`. Writes ``DIR/benchmark.json`` and ``DIR/PERFORMANCE.md``
(atomically) and prints the tables.

``--quick`` runs tiny sizes (N = 200, few steps) for the test suite; its timings mean nothing.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pdilc_gym._argparse import INTERRUPTED, ArgumentParser, int_arg, interrupted, sigterm_as_interrupt
from pdilc_gym._io import OutputLocationError, atomic_write_files, check_output_dir
from pdilc_gym.benchmarks import cases, compile_time, ppo
from pdilc_gym.benchmarks.report import render_markdown, rows_table, targets_table
from pdilc_gym.benchmarks.targets import TARGETS, evaluate, finish_rows
from pdilc_gym.benchmarks.timing import json_default, load, machine, run_child, run_isolated

__all__ = ["main", "run_all", "SIZES", "TARGETS", "FIGURES", "render_markdown"]

#: Problem sizes of a full and a quick run. ``batch`` is the vector size of the targets (64) and of
#: the vector breakdown, ``large_batch`` the one that must be no slower per trial (256).
SIZES: dict[str, dict[str, Any]] = {
    "full": dict(duration_s=14.0, vector_sizes=(1, 8, 64, 256), batch=64, large_batch=256, reference_check_trials=5,
                 reference_check_duration_s=None, repeats=5, isolation="subprocess", ppo_warmup=True,
                 seconds_per_repeat=0.5, reference_seconds_per_repeat=1.0, sigma_repeats=5, dense_repeats=1,
                 ppo=dict(n_steps=256, batch_size=64, n_epochs=1, total=1024),
                 ppo_vec=dict(n_envs=64, n_steps=16, batch_size=256, n_epochs=1, total=4096), ppo_repeats=3,
                 breakdown_steps=100, vector_breakdown_steps=42, compile_cold=True, bench_vec_sizes=(8, 64)),
    "quick": dict(duration_s=1.0, vector_sizes=(1, 4, 8), batch=4, large_batch=8, reference_check_trials=2,
                  reference_check_duration_s=1.0, repeats=2, isolation="inprocess", ppo_warmup=False,
                  seconds_per_repeat=0.02, reference_seconds_per_repeat=0.02, sigma_repeats=2, dense_repeats=1,
                  ppo=dict(n_steps=16, batch_size=8, n_epochs=1, total=16),
                  ppo_vec=dict(n_envs=4, n_steps=4, batch_size=8, n_epochs=1, total=16), ppo_repeats=1,
                  breakdown_steps=5, vector_breakdown_steps=3, compile_cold=False, bench_vec_sizes=(4,)),
}

FIGURES: dict[str, Callable[[dict], dict]] = {
    "baseline": cases.fig_baseline,
    "reference_check": cases.fig_reference_check,
    "reference": cases.fig_reference,
    "single_env": cases.fig_single_env,
    "vector_env": cases.fig_vector_env,
    "vector_scaling": cases.fig_vector_scaling,
    "nonlinear": cases.fig_nonlinear,
    "nonlinear_vector": cases.fig_vector_env,
    "bench_single": cases.fig_bench_single,
    "bench_vec": cases.fig_bench_vec,
    "sigma": cases.fig_sigma,
    "ppo": ppo.fig_ppo,
    "ppo_vec": ppo.fig_ppo_vec,
    "compile": compile_time.fig_compile,
}

#: What one figure's result may carry up into the report besides rows and breakdowns.
_CARRIED = ("reference_check", "env_build_cold_s", "lifted_first_build_s", "compile", "vector_scaling")


def _jobs(spec: dict, only: list[str] | None) -> list[tuple[str, str, dict]]:
    """(label, figure name, spec) of every figure to run, in order."""
    jobs = [("baseline", "baseline", spec), ("reference_check", "reference_check", spec),
            ("reference", "reference", spec), ("single_env", "single_env", spec)]
    jobs += [(f"vector_env[{n}]", "vector_env", {**spec, "num_envs": n}) for n in spec["vector_sizes"]]
    jobs += [("vector_scaling", "vector_scaling", spec)]
    jobs += [("nonlinear", "nonlinear", spec),
             (f"nonlinear_vector[{spec['batch']}]", "nonlinear_vector",
              {**spec, "num_envs": spec["batch"], "nonlinear": True}),
             ("bench_single", "bench_single", spec)]
    jobs += [(f"bench_vec[{n}]", "bench_vec", {**spec, "num_envs": n}) for n in spec["bench_vec_sizes"]]
    jobs += [("sigma", "sigma", spec), ("ppo", "ppo", spec), ("ppo_vec", "ppo_vec", spec), ("compile", "compile", spec)]
    if only:
        # (the target "no slower per trial" of the vector env reads the interleaved figure)
        jobs = [j for j in jobs if j[1] in only or j[1] == "reference" or (j[1] == "vector_scaling" and "vector_env" in only)]
    return jobs


def _collect(report: dict, label: str, res: dict, progress: Callable[[str], None]) -> None:
    report["figures"][label] = {k: v for k, v in res.items() if k not in ("rows", "breakdown")}
    if res.get("error"):
        report["errors"][label] = res["error"]
        progress(f"    failed: {res['error']}")
    if res.get("skipped"):
        report["skipped"][label] = res["skipped"]
        progress(f"    skipped: {res['skipped']}")
    report["rows"] += res.get("rows", [])
    report["breakdowns"].update(res.get("breakdown", {}))
    for key in _CARRIED:
        if key in res:
            report[key] = res[key]
    progress(f"    {res.get('seconds', float('nan')):.1f} s, maxrss {res.get('maxrss_mb', float('nan')):.0f} MB, "
             f"load {res.get('load_end')}")


def run_all(mode: str, repeats: int | None, only: list[str] | None, subprocess_mode: bool,
            progress: Callable[[str], None]) -> dict:
    """Run the figures and return the finished report (rows with ratios, targets, machine)."""
    spec = dict(SIZES[mode], episode_trials=cases.EPISODE_TRIALS)  # (the method notes' cycle lengths)
    if repeats is not None:
        spec["repeats"] = spec["sigma_repeats"] = int(repeats)
    report: dict[str, Any] = dict(mode=mode, repeats=spec["repeats"], spec=spec, subprocess=subprocess_mode,
                                  started=datetime.datetime.now().isoformat(timespec="seconds"), load_start=load(),
                                  rows=[], figures={}, breakdowns={}, errors={}, skipped={})
    t0 = time.perf_counter()
    for label, name, fspec in _jobs(spec, only):
        progress(f"  {label} ...")
        _collect(report, label, run_isolated(name, fspec, FIGURES, subprocess_mode), progress)
    report["baseline_maxrss_mb"] = report["figures"].get("baseline", {}).get("maxrss_mb")
    report["seconds"] = time.perf_counter() - t0
    report["load_end"] = load()
    finish_rows(report["rows"])
    report["targets"] = evaluate(report)
    report["machine"] = machine()
    return report


def _parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(prog="python -m pdilc_gym.benchmarks.run", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/benchmark", help="output directory (default results/benchmark)")
    parser.add_argument("--quick", action="store_true", help="tiny sizes (for the test suite; timings meaningless)")
    parser.add_argument("--repeats", type=int_arg, default=None, help="repeats per figure (default 5; quick 2)")
    parser.add_argument("--only", default=None, help=f"comma-separated figures among {', '.join(FIGURES)} "
                                                     "(vector_env brings vector_scaling, which its target reads)")
    parser.add_argument("--isolation", choices=("subprocess", "inprocess"), default=None,
                        help="run each figure in its own subprocess (default; own maxrss) or all in this "
                             "process (default with --quick; maxrss is then cumulative)")
    parser.add_argument("--_child", help=argparse.SUPPRESS)
    parser.add_argument("--_spec", help=argparse.SUPPRESS)
    parser.add_argument("--_result", help=argparse.SUPPRESS)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args._child:
        try:
            result = run_child(FIGURES[args._child], json.loads(args._spec))
        except KeyboardInterrupt:  # Ctrl-C reaches the figure's process too: the parent says it once
            return INTERRUPTED
        Path(args._result).write_text(json.dumps(result, default=json_default))
        return 0
    if args.repeats is not None and args.repeats < 1:
        parser.error("--repeats must be >= 1")
    only = [s.strip() for s in args.only.split(",")] if args.only is not None else None
    if only is not None:
        if not all(only):
            parser.error(f"--only needs comma-separated figure names, got {args.only!r}; valid: {', '.join(FIGURES)}")
        unknown = sorted(set(only) - set(FIGURES))
        if unknown:
            parser.error(f"unknown figure(s) {unknown}; valid: {', '.join(FIGURES)}")
    try:  # before any figure runs: a full run takes minutes
        check_output_dir(args.out)
    except OutputLocationError as exc:
        parser.error(str(exc))
    mode = "quick" if args.quick else "full"
    command = "python -m pdilc_gym.benchmarks.run " + " ".join(argv if argv is not None else sys.argv[1:])
    out = Path(args.out)
    kept = f"{out} holds what it held before this run (PERFORMANCE.md and benchmark.json are written at the end only)"
    try:
        with sigterm_as_interrupt():
            print(f"benchmarks ({mode}), load {load()}", flush=True)
            isolation = args.isolation or SIZES[mode]["isolation"]
            report = run_all(mode, args.repeats, only, isolation == "subprocess", lambda s: print(s, flush=True))
            report["command"] = command.strip()
            md = render_markdown(report)
            try:  # the pair is replaced together: a failure while writing either leaves both of the last run
                atomic_write_files({out / "benchmark.json": json.dumps(report, indent=1, default=json_default) + "\n",
                                    out / "PERFORMANCE.md": md})
            except OSError as exc:  # (a full disk)
                print(f"error: writing to {str(out)!r} (--out) failed: {exc.strerror or exc}; {kept}", file=sys.stderr)
                return 1
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM
        return interrupted(kept)
    print()
    print("\n".join(targets_table(report["targets"])))
    print()
    print("\n".join(rows_table(report["rows"])))
    print(f"\nwrote {out / 'benchmark.json'} and {out / 'PERFORMANCE.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
