"""Ratios against the references measured in the same run, and the targets of issue 13 (and issue 5's
sigma_max target).

All numbers of the report are computed here (:func:`finish_rows`, :func:`evaluate`); the report
(:mod:`pdilc_gym.benchmarks.report`) only formats them.

>>> rows = [dict(key="reference", unit="trials/s", stats=dict(median=20.0)),
...         dict(key="single_env", unit="trials/s", stats=dict(median=5000.0))]
>>> finish_rows(rows)
>>> rows[1]["ratio"]
250.0
>>> t = {r["key"]: r for r in evaluate(dict(rows=rows, breakdowns={}, spec=dict(batch=64, large_batch=256)))}
>>> t["single_env"]["met"], t["vector_env"]["met"]
(True, None)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

__all__ = ["TARGETS", "finish_rows", "evaluate", "kernel_floor", "NO_SLOWER_TOLERANCE"]

#: Targets of issue 13 on the 2-core machine (key -> the target as stated).
TARGETS: dict[str, str] = {
    "vector_env": "vector env, {batch} stages: >= 25,000 trials/s",
    "vector_env_large": "vector env, {large_batch} stages: no slower per trial than {batch}",
    "single_env": "single env step: >= 5,000 trials/s and >= 200x the python-control reference",
    "nonlinear_single": "nonlinear path (0.5 µm encoder, saturation), single env: >= 2,500 trials/s",
    "nonlinear_batched": "nonlinear path, vector env of {batch}: >= 2,500 trials/s",
    "overhead_single": "env overhead (outside the kernels) at batch 1: < 30 % of a step",
    "overhead_vector": "env overhead (outside the kernels) at batch {batch}: < 15 % of a step",
    "bench_single": "benchmark setting (PDILCBench-v2, random actions; encoder and noise), single env: "
                    ">= 2,500 trials/s (the nonlinear target)",
    "bench_vec": "benchmark setting, BatchedPDILCVecEnv of {batch}: >= 2,500 trials/s (the nonlinear target)",
    "ppo_vec": "SB3 PPO on the batched VecEnv: >= 80 % of PPO on a zero-cost VecEnv",
    "compile": "first use of the compiled kernels (fresh process, empty cache): < 30 s",
    "sigma": "sigma_max(M) per axis, slowest law (issue 5): <= 0.1 s, >= 50x the dense 2-norm, difference <= 1e-6",
}

#: "No slower" allows this relative shortfall (the run-to-run noise of the loaded machine).
NO_SLOWER_TOLERANCE = 0.05


def finish_rows(rows: list[dict]) -> None:
    """Add ``value``, ``ratio`` and ``ratio_label`` to every row (in place)."""
    by_key = {r["key"]: r for r in rows}
    ref = by_key.get("reference")
    ref_rate = ref["stats"]["median"] if ref else float("nan")
    for r in rows:
        r["value"] = r["stats"]["median"]
        if r["key"] == "reference":
            r["ratio"], r["ratio_label"] = 1.0, "reference"
        elif r["unit"] == "trials/s":
            paired = by_key.get(r.get("reference_key", ""))  # a reference interleaved with this row's repeats
            rate_ = paired["stats"]["median"] if paired else ref_rate
            r["reference_value"] = rate_
            r["reference_label"] = ("python-control reference trial, interleaved in this figure" if paired
                                    else "python-control reference trial")
            r["ratio"] = r["value"] / rate_ if rate_ > 0 else float("nan")
            r["ratio_label"] = "x reference"
        elif r["key"].startswith("sigma_"):
            r["ratio"] = r["reference_value"] / r["value"]
            r["ratio_label"] = "x faster than dense"
        elif r["key"] in ("ppo", "ppo_vec"):
            r["ratio"] = r["value"] / r["reference_value"]
            r["ratio_label"] = "of the zero-cost-env ceiling"
        elif r["key"] == "compile_cold" and "compile_warm" in by_key:
            r["reference_value"] = by_key["compile_warm"]["stats"]["median"]
            r["reference_label"] = "the same with a warm cache"
            r["ratio"] = r["value"] / r["reference_value"]
            r["ratio_label"] = "x the warm-cache time"


def _target(key: str, spec: dict, value=None, unit: str = "", ratio=None, ratio_label: str = "", met=None,
            note: str = "") -> dict[str, Any]:
    return dict(key=key, target=TARGETS[key].format(**spec), value=value, unit=unit, ratio=ratio,
                ratio_label=ratio_label, met=None if met is None else bool(met), note=note)


def kernel_floor(bd: dict | None, floor: float) -> str:
    """What the compiled kernels alone allow a rate target of ``floor`` trials/s, from a breakdown
    (:mod:`pdilc_gym.benchmarks.phases`) of the same path: '' without one.

    >>> kernel_floor(dict(kernel_us_per_trial=58.0, step_us_per_trial=103.0), 25_000)
    'the kernels alone take 58 µs per trial (17,241 trials/s with no env overhead at all): the target needs them below 40 µs'
    >>> kernel_floor(dict(kernel_us_per_trial=83.0, step_us_per_trial=335.0), 5_000)
    'the kernels take 83 of the 200 µs per trial the target allows: the other 252 µs must fit in 117'
    """
    if bd is None:
        return ""
    kernel_us, step_us, budget_us = bd["kernel_us_per_trial"], bd["step_us_per_trial"], 1e6 / floor
    if kernel_us >= budget_us:
        return (f"the kernels alone take {kernel_us:.0f} µs per trial ({1e6 / kernel_us:,.0f} trials/s with no env "
                f"overhead at all): the target needs them below {budget_us:.0f} µs")
    return (f"the kernels take {kernel_us:.0f} of the {budget_us:.0f} µs per trial the target allows: the other "
            f"{step_us - kernel_us:.0f} µs must fit in {budget_us - kernel_us:.0f}")


def _times(factor: float) -> str:
    """A factor > 1 as '2.5x', close to 1 with the digits that show it is above 1 ('1.02x'), large ones whole.

    >>> _times(2.46), _times(1.018), _times(1.0004), _times(123.4)
    ('2.5x', '1.02x', '1.0004x', '123x')
    """
    if factor >= 10:
        return f"{factor:,.0f}x"
    digits = 2
    while digits < 6 and float(f"{factor:.{digits}g}") <= 1.0:
        digits += 1
    return f"{factor:.{digits}g}x"


def _rate_target(key: str, spec: dict, row: dict | None, floor: float, min_ratio: float = 0.0,
                 bd: dict | None = None) -> dict:
    if row is None:
        return _target(key, spec, note="not measured in this run")
    met = row["value"] >= floor and row["ratio"] >= min_ratio
    need = max(floor / row["value"], min_ratio / row["ratio"] if min_ratio else 0.0)
    note = "" if met else "; ".join(filter(None, [f"needs {_times(need)} the measured rate", kernel_floor(bd, floor)]))
    label = "x python-control reference" + (" interleaved with it" if row.get("reference_key") else "")
    return _target(key, spec, row["value"], row["unit"], row["ratio"], label, met, note)


def _overhead_target(key: str, spec: dict, bd: dict | None, ceiling: float) -> dict:
    if bd is None:
        return _target(key, spec, note="not measured in this run")
    share, kernel_us = bd["env_overhead_share"], bd["kernel_us_per_trial"]
    outside_us = bd["step_us_per_trial"] - kernel_us
    note = f"step {bd['step_us_per_trial']:.1f} µs per trial, of which kernels {kernel_us:.1f} µs"
    if share >= ceiling:
        note += (f"; at these kernels the rest must shrink from {outside_us:.1f} to below "
                 f"{kernel_us * ceiling / (1.0 - ceiling):.1f} µs per trial")
    return _target(key, spec, 100.0 * share, "%", None, "", share < ceiling, f"{note}; backend {bd['backend']}")


def _t_vector(spec, rows, bds, report):
    return _rate_target("vector_env", spec, rows.get(f"vector_env_{spec['batch']}"), 25_000,
                        bd=bds.get(f"vector env (batch {spec['batch']})"))


def _t_vector_large(spec, rows, bds, report):
    scaling = report.get("vector_scaling")
    if scaling is None:
        return _target("vector_env_large", spec, note="not measured in this run (figure vector_scaling)")
    ratio, small, large = scaling["ratio"], scaling["small"], scaling["large"]
    return _target("vector_env_large", spec, large["median"], "trials/s", ratio["median"],
                   f"x the {spec['batch']}-stage rate per trial", ratio["median"] >= 1.0 - NO_SLOWER_TOLERANCE,
                   f"median of {ratio['n']} pairs interleaved in one process (range {ratio['min']:.3g}-{ratio['max']:.3g}); "
                   f"in those pairs {spec['batch']} stages {small['median']:,.0f} and {spec['large_batch']} stages "
                   f"{large['median']:,.0f} trials/s; 'no slower' allows {100 * NO_SLOWER_TOLERANCE:.0f} % for the "
                   "noise of the machine")


def _t_single(spec, rows, bds, report):
    row, ref = rows.get("single_env"), rows.get("reference")
    out = _rate_target("single_env", spec, row, 5_000, 200, bd=bds.get("single env (batch 1)"))
    if row is not None and row.get("reference_key") in rows and ref is not None and ref["value"] > 0:
        paired = rows[row["reference_key"]]["value"]
        out["note"] = "; ".join(filter(None, [
            f"the ratio is to the reference interleaved with the env ({paired:,.1f} trials/s); to the reference row, "
            f"measured in another process, it is {row['value'] / ref['value']:,.0f}x ({ref['value']:,.1f} trials/s)",
            out["note"]]))
    return out


def _t_nonlinear_single(spec, rows, bds, report):
    return _rate_target("nonlinear_single", spec, rows.get("nonlinear_env"), 2_500, bd=bds.get("nonlinear env (batch 1)"))


def _t_nonlinear_batched(spec, rows, bds, report):
    return _rate_target("nonlinear_batched", spec, rows.get(f"nonlinear_vector_env_{spec['batch']}"), 2_500,
                        bd=bds.get(f"nonlinear path, vector env (batch {spec['batch']})"))


def _t_bench_single(spec, rows, bds, report):
    return _rate_target("bench_single", spec, rows.get("bench_single"), 2_500,
                        bd=bds.get("benchmark setting, single env (batch 1)"))


def _t_bench_vec(spec, rows, bds, report):
    bd = bds.get(f"benchmark setting, BatchedPDILCVecEnv (batch {spec['batch']})")
    out = _rate_target("bench_vec", spec, rows.get(f"bench_vec_{spec['batch']}"), 2_500, bd=bd)
    if out["met"] is False and bd is not None and "reset_share" in bd:
        out["note"] += (f"; the members' resets (a new random contour, a plant draw and trial 0 each) take "
                        f"{100 * bd['reset_share']:.0f} % of a step, serial Python while the second kernel thread "
                        "idles: overlapping them with the kernels (one kernel call per thread for all its members) "
                        "would hide up to half of that")
    return out


def _t_overhead_single(spec, rows, bds, report):
    return _overhead_target("overhead_single", spec, bds.get("single env (batch 1)"), 0.30)


def _t_overhead_vector(spec, rows, bds, report):
    return _overhead_target("overhead_vector", spec, bds.get(f"vector env (batch {spec['batch']})"), 0.15)


def _t_ppo(spec, rows, bds, report):
    skipped = report.get("skipped", {}).get("ppo_vec", "")
    row = rows.get("ppo_vec")
    if row is None:
        return _target("ppo_vec", spec, note=skipped or "not measured in this run")
    note = f"zero-cost VecEnv: {row['reference_value']:,.0f} steps/s"
    if row["ratio"] < 0.80:  # 1/rate = 1/ceiling + env time per step: the env's share must shrink
        env_s, allowed_s = 1.0 / row["value"] - 1.0 / row["reference_value"], 0.25 / row["reference_value"]
        note += f"; the env's {1e6 * env_s:.0f} µs per PPO step must shrink to below {1e6 * allowed_s:.0f} µs"
        bd = bds.get(f"vector env (batch {spec['batch']})")
        if bd is not None:  # an env that costs only its kernels: 1 / rate = 1 / ceiling + kernel time per step
            cap = 1.0 / (1.0 + row["reference_value"] * 1e-6 * bd["kernel_us_per_trial"])
            note += (f"; the kernels alone ({bd['kernel_us_per_trial']:.0f} µs per trial, the linear vector env's) "
                     f"would cap it at {100 * cap:.0f} %")
    return _target("ppo_vec", spec, row["value"], row["unit"], row["ratio"], "of the zero-cost VecEnv",
                   row["ratio"] >= 0.80, note)


def _t_compile(spec, rows, bds, report):
    cold, warm = rows.get("compile_cold"), rows.get("compile_warm")
    if cold is None:
        note = "cold (empty cache) not measured in this run"
        if warm is not None:
            note += f"; warm cache: {warm['value']:.2f} s"
        return _target("compile", spec, note=note)
    note = f"warm cache: {warm['value']:.2f} s" if warm is not None else ""
    return _target("compile", spec, cold["value"], "s", cold.get("ratio"), "x the warm-cache time",
                   cold["value"] < 30.0, note)


def _t_sigma(spec, rows, bds, report):
    sig = [r for k, r in rows.items() if k.startswith("sigma_")]
    if not sig:
        return _target("sigma", spec, note="not measured in this run")
    slow = max(sig, key=lambda r: r["value"])
    least = min(sig, key=lambda r: r["ratio"])
    worst_diff = max(r["max_abs_diff"] for r in sig)
    met = slow["value"] <= 0.1 and least["ratio"] >= 50 and worst_diff <= 1e-6
    return _target("sigma", spec, slow["value"], "s", least["ratio"], "x the dense 2-norm's speed (the least of the laws)",
                   met, f"time of the slowest law, {slow['key'][6:]}; the least speed-up is {least['key'][6:]}'s; "
                   f"largest difference to dense {worst_diff:.1e}")


_EVALUATORS: tuple[Callable, ...] = (_t_vector, _t_vector_large, _t_single, _t_nonlinear_single,
                                     _t_nonlinear_batched, _t_bench_single, _t_bench_vec, _t_overhead_single,
                                     _t_overhead_vector, _t_ppo, _t_compile, _t_sigma)


def evaluate(report: dict) -> list[dict[str, Any]]:
    """One entry per target of issue 13: ``target``, ``value``, ``unit``, ``ratio``, ``met`` (None:
    not measured), ``note``. Needs ``report["rows"]`` finished by :func:`finish_rows`."""
    rows = {r["key"]: r for r in report["rows"]}
    bds = report.get("breakdowns", {})
    spec = report["spec"]
    out = []
    for fn in _EVALUATORS:  # (each may read more of the report)
        out.append(fn(spec, rows, bds, report))
    for t in out:
        if isinstance(t["value"], float) and not math.isfinite(t["value"]):
            t["met"] = None
        if report.get("mode") == "quick" and t["met"] is not None:  # tiny sizes: the numbers judge nothing
            t["met"] = None
            t["note"] = "; ".join(filter(None, ["not judged: a quick run's sizes are too small for its timings to "
                                                "mean anything", t["note"]]))
    return out
