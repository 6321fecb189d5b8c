"""The benchmark command runs (tiny sizes) and its python-control reference gives the core's numbers.

No timing is asserted here: the speeds are in docs/PERFORMANCE.md (``python -m pdilc_gym.benchmarks.run``).
What is asserted: the reference agrees with ``run_ilc``; the quick run writes a well-formed
report with every target of issue 13; the per-layer breakdown covers the whole step (shares and
the attributed part of the profile sum to 100 % +- 5 %) with no row for a layer that did not run;
the target rules (met / missed) on synthetic numbers.
"""

import json
import os
import time

import numba
import numpy as np
import pytest

pytest.importorskip("control")

from pdilc_gym.benchmarks import phases, targets  # noqa: E402
from pdilc_gym.benchmarks import run as bench
from pdilc_gym.benchmarks.ppo import HAVE_SB3  # noqa: E402
from pdilc_gym.benchmarks.reference import ReferenceTrial, check_against_core, dense_axis_matrix  # noqa: E402
from pdilc_gym.contours import make_contour  # noqa: E402
from pdilc_gym.ilc import resolve_gains  # noqa: E402
from pdilc_gym.lifted import LiftedModel  # noqa: E402
from pdilc_gym.stage import Stage  # noqa: E402


def test_reference_trial_matches_run_ilc_full_length():
    res = check_against_core(trials=2, laws=("pdilc", "ccilc"))
    assert res["n_samples"] == 2800
    assert res["passed"], res


@pytest.mark.parametrize("law", ["pdilc", "tdilc", "ccilc"])
def test_dense_axis_matrix_matches_lifted_dense(law):
    contour = make_contour("sector", duration_s=0.5)
    gains = resolve_gains("paper", "sector", law)
    dense = LiftedModel(Stage(), contour, law, gains).dense_coupled()
    ref = ReferenceTrial(contour, law, gains=gains)
    n = contour.n_samples
    for axis in range(2):
        block = dense[axis * n:(axis + 1) * n, axis * n:(axis + 1) * n]
        np.testing.assert_allclose(dense_axis_matrix(ref, axis), block, rtol=0, atol=1e-12)


# ------------------------------------------------------------------------------ breakdown
_LABELS = {label for _, label in phases.LAYERS if label} | {phases.KERNELS, phases.INFOS}


def _check_breakdown(bd):
    rows = bd["rows"]
    assert rows, bd
    assert all(r["us_per_trial"] > 0 and r["share"] > 0 for r in rows), rows  # no zero rows
    assert len({r["layer"] for r in rows}) == len(rows)
    assert {r["layer"] for r in rows} <= _LABELS  # third-party time is charged to a project layer
    assert sum(r["share"] for r in rows) == pytest.approx(1.0, abs=0.05)
    assert bd["coverage"] == pytest.approx(1.0, abs=0.05)  # the profile lost nothing
    assert 0.0 <= bd["harness_share"] < 0.05  # the step function and the kernel timer's bookkeeping only
    assert sum(r["us_per_trial"] for r in rows) == pytest.approx(bd["step_us_per_trial"], rel=0.05)
    assert bd["env_overhead_share"] == pytest.approx(1.0 - bd["kernel_share"])
    kernel_rows = [r for r in rows if r["layer"] == phases.KERNELS]
    if bd["kernels_us_per_trial"]:
        assert bd["backend"].startswith("compiled")
        assert kernel_rows[0]["us_per_trial"] == pytest.approx(bd["kernel_us_per_trial"])
        assert sum(bd["kernels_us_per_trial"].values()) == pytest.approx(bd["kernel_us_per_trial"])
    else:
        assert bd["backend"].startswith("numpy") and not kernel_rows


def _unpreempted_breakdown(step, steps, trials_per_step, tries=3):
    """phases.breakdown, measured again (up to ``tries`` times) while a preemption of this shared machine
    during the profiler's switching made the profile lose part of the wall time: the property under test
    is that an undisturbed profile loses nothing, not that the machine is never busy."""
    for _ in range(tries):
        bd = phases.breakdown(step, steps=steps, trials_per_step=trials_per_step)
        if abs(bd["coverage"] - 1.0) <= 0.05 and abs(sum(r["share"] for r in bd["rows"]) - 1.0) <= 0.05:
            break
    return bd


@numba.njit(cache=False)
def _busy(n):  # pragma: no cover - compiled
    s = 0.0
    for i in range(n):
        s += np.sqrt(i + 1.0)
    return s


def test_breakdown_separates_kernels_from_project_code_and_restores_numba():
    from numba.core.dispatcher import Dispatcher

    _busy(10)
    calls = []

    def step():
        calls.append(_busy(200_000))
        make_contour("sector", duration_s=0.5)

    bd = _unpreempted_breakdown(step, steps=4, trials_per_step=2)
    _check_breakdown(bd)
    assert {r["layer"] for r in bd["rows"]} == {phases.KERNELS, phases.layer_of("pdilc_gym.contours", "f")}
    assert list(bd["kernels_us_per_trial"]) == [f"{__name__}._busy"]
    assert "_busy" in bd["backend"]
    assert len(calls) % (1 + 4 + 4) == 0  # per breakdown: warm-up, kernel pass, profile pass
    assert "__call__" not in Dispatcher.__dict__  # the timer is gone
    assert phases.breakdown(lambda: make_contour("sector", duration_s=0.5), 2, 1)["backend"].startswith("numpy")


def test_breakdown_times_kernel_calls_spread_over_threads_once(monkeypatch):
    from pdilc_gym import _kernel_api as kapi
    from pdilc_gym.ilc import ILCBatch
    from pdilc_gym.laws import gains_to_array, paper_gains
    from pdilc_gym.stage import Stage

    original = kapi._run_threaded
    monkeypatch.setattr(kapi, "kernel_threads", lambda: 2)
    batch = ILCBatch(Stage(), "pdilc", make_contour("sector", duration_s=2.0), 2 * kapi.MIN_MEMBERS_PER_THREAD,
                     backend="numba")
    batch.reset()
    g = gains_to_array(paper_gains("sector", "pdilc"), "pdilc")
    bd = _unpreempted_breakdown(lambda: batch.step(g), steps=3, trials_per_step=batch.batch_size)
    _check_breakdown(bd)
    assert "spread over threads" in bd["backend"] and "_step_linear" in bd["backend"]
    assert list(bd["kernels_us_per_trial"]) == ["pdilc_gym._kernels._step_linear"]
    assert 0 < bd["kernel_us_per_trial"] <= bd["step_us_per_trial"]  # the threads' time is not added up
    assert kapi._run_threaded is original  # the region timer is gone


def test_breakdown_counts_the_compiled_features_as_env_work():
    """The observation features' compiled pass is charged to the features layer, never to the kernels."""
    import gymnasium as gym

    import pdilc_gym  # noqa: F401  (registers the ids)
    from pdilc_gym.benchmarks.cases import paper_action

    env = gym.make("PDILCStage-v0", contour=make_contour("sector", duration_s=1.0), max_trials=100)
    env.reset(seed=0)
    action = paper_action(env)
    bd = _unpreempted_breakdown(lambda: env.step(action), steps=4, trials_per_step=1)
    _check_breakdown(bd)
    assert list(bd["kernels_us_per_trial"]) == ["pdilc_gym._kernels._step_linear"]
    assert "ratios" not in bd["backend"] and "assemble" not in bd["backend"]
    layer = phases.layer_of("pdilc_gym._kernels_features", "ratios")
    assert layer == phases.layer_of("pdilc_gym.envs.features", "f") != phases.KERNELS
    assert any(r["layer"] == layer for r in bd["rows"])


def test_breakdown_drops_a_step_preempted_while_the_profiler_switches(monkeypatch):
    """A step whose profiler spent a third of its wall time switching on (time the profile cannot see; a
    preemption there looks the same) is dropped, so the coverage stays ~100 % (it would be ~89 % with it)."""
    import cProfile

    base, switches = cProfile.Profile, []

    class SlowToStart(base):
        def enable(self, *args, **kwargs):
            switches.append(None)
            if len(switches) == 2:  # the second profiled step
                time.sleep(0.005)
            return super().enable(*args, **kwargs)

    monkeypatch.setattr(cProfile, "Profile", SlowToStart)

    def step():
        t = time.perf_counter()
        while time.perf_counter() - t < 0.010:
            make_contour("sector", duration_s=0.2)

    for _ in range(3):  # a real preemption of this shared machine can drop a second step
        bd = phases.breakdown(step, steps=4, trials_per_step=1)
        if bd["profiled_steps_kept"] == 3:
            break
        switches.clear()
    assert bd["profiled_steps_kept"] == 3
    assert bd["coverage"] == pytest.approx(1.0, abs=0.05)


def test_breakdown_keeps_long_steps_by_design_when_asked():
    """A step that is long by design every 4th call (a batch whose members reset together) is dropped as
    preempted by default, and kept with ``drop_slow=False``: the step time is then the mean of all."""
    calls = []

    def step():
        t0 = time.perf_counter()
        time.sleep(0.040 if len(calls) % 4 == 3 else 0.004)  # the warm-up call is the 1st
        calls.append(time.perf_counter() - t0)

    dropped = phases.breakdown(step, steps=8, trials_per_step=1)
    calls.clear()
    kept = phases.breakdown(step, steps=8, trials_per_step=1, drop_slow=False)
    assert dropped["steps_kept"] <= 6 and dropped["step_us_per_trial"] < 10_000
    assert kept["steps_kept"] == kept["profiled_steps_kept"] == 8 and kept["drop_slow"] is False
    # the mean of the kernel pass's 8 steps (calls 2 to 9: 6 of 4 ms and 2 of 40 ms, about 13 ms), as the
    # sleeps really took (a loaded machine oversleeps)
    assert kept["step_us_per_trial"] == pytest.approx(1e6 * np.mean(calls[1:9]), rel=0.05)
    assert kept["step_us_per_trial"] > 2 * dropped["step_us_per_trial"]


def test_breakdown_rejects_bad_sizes():
    with pytest.raises(ValueError, match="steps and trials_per_step"):
        phases.breakdown(lambda: None, 0, 1)


# ------------------------------------------------------------------------------ targets
def _report(scaling=None, **values):
    rows = [dict(key="reference", unit="trials/s", stats=dict(median=20.0))]
    rows += [dict(key=k, unit="trials/s", stats=dict(median=v)) for k, v in values.items()]
    targets.finish_rows(rows)
    report = dict(rows=rows, breakdowns={}, spec=dict(batch=64, large_batch=256))
    if scaling is not None:  # the interleaved pairs (64, 256) [trials/s]
        ratios = [b / a for a, b in scaling]
        report["vector_scaling"] = dict(ratio=dict(median=float(np.median(ratios)), min=min(ratios), max=max(ratios),
                                                   n=len(ratios)),
                                        small=dict(median=float(np.median([a for a, _ in scaling]))),
                                        large=dict(median=float(np.median([b for _, b in scaling]))))
    return report


def _met(report):
    return {t["key"]: t["met"] for t in targets.evaluate(report)}


def test_target_rules():
    met = _met(_report(single_env=5000.0, vector_env_64=25000.0, nonlinear_env=2500.0, nonlinear_vector_env_64=2499.0,
                       scaling=[(25000.0, 24000.0), (20000.0, 14000.0), (22000.0, 21500.0)]))  # median 0.96
    assert met["single_env"] and met["vector_env"] and met["vector_env_large"] and met["nonlinear_single"]
    assert met["nonlinear_batched"] is False
    assert met["bench_single"] is None and met["bench_vec"] is None  # not measured
    met = _met(_report(bench_single=2500.0, bench_vec_64=2499.0))
    assert met["bench_single"] and met["bench_vec"] is False
    assert met["overhead_single"] is None and met["ppo_vec"] is None and met["compile"] is None  # not measured
    met = _met(_report(single_env=3900.0, vector_env_64=30000.0, scaling=[(30000.0, 28000.0)]))  # 195x, 0.93 per trial
    assert met["single_env"] is False and met["vector_env_large"] is False
    # 256 vs 64 is read from the interleaved pairs only, never from two figures measured apart
    assert _met(_report(vector_env_64=30000.0, vector_env_256=10000.0))["vector_env_large"] is None
    assert _met(_report(vector_env_64=30000.0, vector_env_256=10000.0, scaling=[(9e3, 9e3)]))["vector_env_large"]
    report = _report()
    report["rows"] += [dict(key="ppo_vec", unit="steps/s", stats=dict(median=80.0), reference_value=100.0),
                       dict(key="compile_cold", unit="s", stats=dict(median=29.0)),
                       dict(key="compile_warm", unit="s", stats=dict(median=1.0))]
    targets.finish_rows(report["rows"])
    report["breakdowns"] = {"single env (batch 1)": dict(env_overhead_share=0.29, step_us_per_trial=100.0,
                                                         kernel_us_per_trial=71.0, backend="compiled"),
                            "vector env (batch 64)": dict(env_overhead_share=0.16, step_us_per_trial=40.0,
                                                          kernel_us_per_trial=33.6, backend="compiled")}
    report["rows"] += [dict(key="sigma_pdilc", unit="s", stats=dict(median=0.05), reference_value=4.0,
                            max_abs_diff=1e-11),
                       dict(key="sigma_ccilc", unit="s", stats=dict(median=0.09), reference_value=9.0,
                            max_abs_diff=2e-6)]
    targets.finish_rows(report["rows"])
    met = _met(report)
    assert met["ppo_vec"] and met["compile"] and met["overhead_single"]
    assert met["sigma"] is False  # ccilc: 0.09 s and 100x are fine, the difference 2e-6 is not
    assert met["overhead_vector"] is False
    assert {t["key"] for t in targets.evaluate(report)} == set(targets.TARGETS)


def test_single_env_ratio_reads_the_reference_interleaved_with_it():
    """A row naming a paired reference (``reference_key``) takes its ratio from that one, not from the
    reference row measured in another process; the single env's note gives both."""
    report = _report(single_env=5000.0)  # 250x the reference row's 20 trials/s
    report["rows"][1]["reference_key"] = "single_env_reference"
    report["rows"].append(dict(key="single_env_reference", unit="trials/s", stats=dict(median=30.0)))
    targets.finish_rows(report["rows"])
    single = next(t for t in targets.evaluate(report) if t["key"] == "single_env")
    assert single["ratio"] == pytest.approx(5000.0 / 30.0) and single["met"] is False  # 167x < 200x
    assert "interleaved with it" in single["ratio_label"]
    assert "(30.0 trials/s)" in single["note"] and "it is 250x (20.0 trials/s)" in single["note"]
    assert "needs 1.2x the measured rate" in single["note"]


# ------------------------------------------------------------------------------ the command
def test_quick_benchmark_runs(tmp_path):
    assert bench.main(["--quick", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "benchmark.json").read_text())
    assert not report["errors"], report["errors"]
    assert report["reference_check"]["passed"], report["reference_check"]
    keys = {row["key"] for row in report["rows"]}
    quick = bench.SIZES["quick"]
    expected = {"reference", "single_env", "core_1", "nonlinear_env", "nonlinear_core_1", "sigma_pdilc",
                "sigma_tdilc", "sigma_ccilc", f"nonlinear_vector_env_{quick['batch']}", "compile_warm", "bench_single"}
    expected |= {f"bench_vec_{n}" for n in quick["bench_vec_sizes"]}
    expected |= {f"vector_env_{n}" for n in quick["vector_sizes"]}
    if HAVE_SB3:
        expected |= {"ppo", "ppo_vec"}
    else:
        assert set(report["skipped"]) == {"ppo", "ppo_vec"}
    assert expected <= keys, expected - keys
    for row in report["rows"]:
        assert np.isfinite(row["value"]) and row["value"] > 0, row
        assert row["maxrss_mb"] > 0
        if row["key"] not in ("reference", "compile_warm"):
            assert np.isfinite(row["ratio"]), row
        if row["key"].startswith("sigma_"):
            assert row["max_abs_diff"] < 1e-6
    for key in ("machine", "command", "load_start", "load_end", "breakdowns", "targets"):
        assert key in report
    assert {t["key"] for t in report["targets"]} == set(targets.TARGETS)
    by_key = {row["key"]: row for row in report["rows"]}
    for env_key, core_key in (("single_env", "core_1"), (f"vector_env_{quick['batch']}", f"core_vec_{quick['batch']}")):
        # an env row and its core row: one repeat each in every pair of the interleaved measurement
        assert len(by_key[env_key]["stats"]["values"]) == len(by_key[core_key]["stats"]["values"]) == quick["repeats"]
    # the single env's ratio is to the python-control reference interleaved with it, a repeat per pair
    paired = by_key["single_env_reference"]
    assert by_key["single_env"]["reference_key"] == "single_env_reference"
    assert by_key["single_env"]["ratio"] == pytest.approx(by_key["single_env"]["value"] / paired["value"])
    assert len(paired["stats"]["values"]) == quick["repeats"] and paired["stats"]["count"] % 20 == 0
    assert by_key[f"vector_env_{quick['batch']}"]["stats"]["count"] % 21 == 0  # whole autoreset cycles
    assert by_key[f"core_vec_{quick['batch']}"]["stats"]["count"] % 20 == 0
    scaling = report["vector_scaling"]  # the two sizes interleaved in one process, a ratio per pair
    assert (scaling["batch"], scaling["large_batch"]) == (quick["batch"], quick["large_batch"])
    assert scaling["ratio"]["n"] == quick["repeats"] and 0 < scaling["ratio"]["min"] <= scaling["ratio"]["max"]
    large = next(t for t in report["targets"] if t["key"] == "vector_env_large")
    assert large["ratio"] == scaling["ratio"]["median"] and "interleaved in one process" in large["note"]
    batch = quick["batch"]
    bench_vec = f"benchmark setting, BatchedPDILCVecEnv (batch {batch})"
    assert set(report["breakdowns"]) == {"single env (batch 1)", f"vector env (batch {batch})",
                                         "nonlinear env (batch 1)", f"nonlinear path, vector env (batch {batch})",
                                         "benchmark setting, single env (batch 1)", bench_vec}
    # SB3's members reset together every 20 steps: whole cycles, every step kept, the resets' share stated
    bd = report["breakdowns"][bench_vec]
    assert bd["steps"] % 20 == 0 and bd["steps_kept"] == bd["steps"] and 0 < bd["reset_share"] < 1
    assert by_key[f"bench_vec_{batch}"]["stats"]["count"] % 20 == 0
    for bd in report["breakdowns"].values():
        _check_breakdown(bd)
    text = (tmp_path / "PERFORMANCE.md").read_text()
    assert "| figure |" in text and "Reference check" in text and "## Where the time goes" in text
    assert "| target | measured |" in text
    for t in report["targets"]:
        assert t["target"] in text
    assert " 0.0 | 0.0 % |" not in text
    assert not list(tmp_path.glob(".*.tmp"))  # atomic writes leave no temporaries


def test_missed_rate_targets_say_what_the_kernels_allow():
    """A missed rate target with a breakdown of its path states the kernels' floor; the PPO target the cap
    an env costing only its kernels would give (1 / rate = 1 / ceiling + kernel time)."""
    report = _report(vector_env_64=10_000.0, single_env=3_000.0)
    report["rows"] += [dict(key="ppo_vec", unit="steps/s", stats=dict(median=4_000.0), reference_value=35_000.0)]
    targets.finish_rows(report["rows"])
    report["breakdowns"] = {"single env (batch 1)": dict(env_overhead_share=0.7, step_us_per_trial=330.0,
                                                         kernel_us_per_trial=80.0, backend="compiled"),
                            "vector env (batch 64)": dict(env_overhead_share=0.4, step_us_per_trial=100.0,
                                                          kernel_us_per_trial=58.0, backend="compiled")}
    notes = {t["key"]: t["note"] for t in targets.evaluate(report)}
    assert "needs 2.5x the measured rate" in notes["vector_env"]
    assert "kernels alone take 58 µs per trial (17,241 trials/s" in notes["vector_env"]
    assert "needs them below 40 µs" in notes["vector_env"]
    assert "kernels take 80 of the 200 µs per trial the target allows: the other 250 µs must fit in 120" \
        in notes["single_env"]
    assert "would cap it at 33 %" in notes["ppo_vec"]  # 1 / (1 + 35000 * 58e-6) = 0.33
    assert "kernels" not in notes["nonlinear_single"]  # not measured: no note of a floor


def test_bad_output_and_only_are_refused_before_any_figure_runs(tmp_path, capsys):
    afile = tmp_path / "taken.csv"
    afile.write_text("x")
    for argv in (["--out", str(afile)], ["--out", str(afile / "sub")], ["--only", "", "--out", str(tmp_path / "o")],
                 ["--only", "vector_env,", "--out", str(tmp_path / "o")]):
        t = time.perf_counter()
        with pytest.raises(SystemExit) as exc:
            bench.main(["--quick", *argv])
        assert exc.value.code == 2 and time.perf_counter() - t < 5.0  # no figure ran
        err = capsys.readouterr().err
        assert "error:" in err and ("is a file" in err or "under the file" in err or "--only" in err), err
    assert afile.read_text() == "x" and not (tmp_path / "o").exists()


def test_report_pair_is_replaced_together_or_not_at_all(tmp_path, monkeypatch):
    """benchmark.json and PERFORMANCE.md are written by ``atomic_write_files``: a failure while the second
    one is written leaves both files of the last run and no temporaries; a success replaces both."""
    from pdilc_gym import _io

    old = {tmp_path / "benchmark.json": "{\"run\": 1}\n", tmp_path / "PERFORMANCE.md": "# run 1\n"}
    for path, text in old.items():
        path.write_text(text)
    real_fsync, calls = os.fsync, []

    def failing_fsync(fd):
        calls.append(fd)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        real_fsync(fd)

    monkeypatch.setattr(_io.os, "fsync", failing_fsync)
    with pytest.raises(OSError, match="No space"):
        _io.atomic_write_files({tmp_path / "benchmark.json": "{\"run\": 2}\n", tmp_path / "PERFORMANCE.md": "# run 2\n"})
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == {p.name: t for p, t in old.items()}
    monkeypatch.setattr(_io.os, "fsync", real_fsync)
    _io.atomic_write_files({tmp_path / "benchmark.json": "{\"run\": 2}\n", tmp_path / "PERFORMANCE.md": "# run 2\n"})
    assert sorted(p.read_text() for p in tmp_path.iterdir()) == ["# run 2\n", "{\"run\": 2}\n"]


def test_quick_runs_judge_no_target_and_missing_memory_reads_as_a_dash():
    from pdilc_gym.benchmarks.report import _memory_text

    report = _report(single_env=9000.0)
    assert _met(report)["single_env"] is True
    report["mode"] = "quick"
    quick = {t["key"]: t for t in targets.evaluate(report)}
    assert quick["single_env"]["met"] is None and "not judged" in quick["single_env"]["note"]
    assert _memory_text(dict(py_peak_build_mb=17.0)) == "17.0 / -"
    assert _memory_text(dict(py_peak_build_mb=17.0, py_peak_step_mb=0.5)) == "17.0 / 0.5"


def test_compile_time_child_times_the_imports():
    """The first-use child starts its clock before the package is imported (``python -m`` would import it
    first and leave the imports out of the figure)."""
    from pdilc_gym.benchmarks.compile_time import CHILD_CODE
    from pdilc_gym.benchmarks.timing import run_python_code

    parts = run_python_code(CHILD_CODE, ["--duration-s", "0.5"])
    assert parts["import_s"] > 0.05  # numpy, scipy, gymnasium and the package: far above the 1e-5 s of no import
    assert parts["total_s"] == pytest.approx(sum(v for k, v in parts.items() if k != "total_s"))


def test_interleaved_repeats_are_whole_cycles():
    """A vector env's repeat holds whole autoreset cycles (max_trials + 1 steps), so that every repeat of two
    sizes holds the same share of the costlier autoreset steps (a repeat of 8 steps held one or none)."""
    from pdilc_gym.benchmarks.timing import Clock, interleaved_rates

    sizes: list[int] = []

    def run(count):
        sizes.append(count)
        return Clock.fixed(0.01 * count)

    a, b = interleaved_rates([(run, 1), (run, 1)], repeats=2, seconds=0.05, cycles=(21, 1))
    assert (a["count"], b["count"]) == (21, 5) and sizes == [1, 1, 21, 5, 5, 21]


@pytest.mark.parametrize("value, message", [("1_0", "'1_0' is not a number"), ("inf", "must be a finite number"),
                                            ("0", "--duration-s must be positive")])
def test_compile_time_refuses_a_bad_duration_in_one_line(value, message, capsys):
    from pdilc_gym.benchmarks.compile_time import main

    with pytest.raises(SystemExit) as exc:
        main(["--duration-s", value])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and message in err and len(err.strip().splitlines()) == 1
