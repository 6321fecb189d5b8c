"""The benchmark command runs (tiny sizes) and its python-control reference gives the core's numbers.

No timing is asserted here: the speeds are in docs/PERFORMANCE.md (``python -m benchmarks.run``).
"""

import json

import numpy as np
import pytest

pytest.importorskip("control")

from benchmarks import run as bench  # noqa: E402
from benchmarks.reference import ReferenceTrial, check_against_core, dense_axis_matrix  # noqa: E402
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


def test_quick_benchmark_runs(tmp_path):
    assert bench.main(["--quick", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "benchmark.json").read_text())
    assert not report["errors"], report["errors"]
    assert report["reference_check"]["passed"], report["reference_check"]
    keys = {row["key"] for row in report["rows"]}
    expected = {"reference", "single_env", "core_1", "nonlinear_env", "nonlinear_core_1", "ppo",
                "sigma_pdilc", "sigma_tdilc", "sigma_ccilc"}
    expected |= {f"vector_env_{n}" for n in bench.SIZES["quick"]["vector_sizes"]}
    assert expected <= keys, expected - keys
    for row in report["rows"]:
        assert np.isfinite(row["value"]) and row["value"] > 0, row
        assert row["maxrss_mb"] > 0
        if row["key"] != "reference":
            assert np.isfinite(row["ratio"]), row
        if row["key"].startswith("sigma_"):
            assert row["max_abs_diff"] < 1e-6
    for key in ("machine", "command", "load_start", "load_end", "breakdowns"):
        assert key in report
    text = (tmp_path / "PERFORMANCE.md").read_text()
    assert "| figure |" in text and "Reference check" in text
    assert not list(tmp_path.glob(".*.tmp"))  # atomic writes leave no temporaries
