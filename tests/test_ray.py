"""``--ray`` of the scorer and the tuner (pdilc_gym._ray): Ray tasks give the records and searches of a
local run, in job order; the CLIs refuse ``--ray`` without the extra. One local Ray (2 CPUs) per module."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from pdilc_gym import _ray
from pdilc_gym.baselines import tune
from pdilc_gym.baselines.score import cli as score_cli
from pdilc_gym.baselines.score import runner

pytestmark = pytest.mark.ray

#: 2 policies x 2 contours x 1 law x 1 seed, 3 trials.
JOBS = dict(policies=["pid-only", "paper-pdilc"], contours=["sector", "parabola"], laws=["pdilc"], seeds=[0], trials=3)
CLI = ["--policies", "pid-only", "paper-pdilc", "--contours", "sector", "parabola", "--laws", "pdilc", "--seeds", "0",
       "--trials", "3", "--no-reference", "--no-progress"]
MISSING = "error: --ray needs the ray extra: pip install 'pdilc-gym[ray]' (in a clone of the repository: pip install -e '.[ray]')"


@pytest.fixture(scope="module")
def local_ray():
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()


def _comparable(records):
    """The records without their wall times (the only field that differs between two runs)."""
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in records]


def test_map_jobs_keeps_job_order_and_reports_failures(local_ray):
    seen = []
    out = _ray.map_jobs(math.sqrt, [9.0, -1.0, 4.0, 0.0], on_result=lambda i, v: seen.append(i),
                        on_error=lambda i, exc: f"failed {i}: {exc}")
    assert out[0] == 3.0 and out[2:] == [2.0, 0.0] and out[1].startswith("failed 1: ") and "domain" in out[1]
    assert sorted(seen) == [0, 1, 2, 3]
    with pytest.raises(ValueError, match="math domain error"):
        _ray.map_jobs(math.sqrt, [1.0, -1.0])


def test_scorer_on_ray_equals_the_local_run(local_ray):
    local = runner.score(**JOBS, reference=False)
    remote = runner.score(**JOBS, reference=False, ray=True)
    assert [(r["policy"], r["contour"]) for r in remote["records"]] == [
        ("pid-only", "sector"), ("paper-pdilc", "sector"), ("pid-only", "parabola"), ("paper-pdilc", "parabola")]
    assert all(r["status"] == "ok" for r in remote["records"])
    assert _comparable(remote["records"]) == _comparable(local["records"])
    assert remote["summary"] == local["summary"] and remote["config"]["ray"] and not local["config"]["ray"]
    assert local["_paths"].keys() == remote["_paths"].keys()
    for key, path in local["_paths"].items():
        for name, arr in path.items():
            np.testing.assert_array_equal(remote["_paths"][key][name], arr)


def test_score_cli_joins_the_cluster_of_ray_address(local_ray, tmp_path):
    """The CLI in a fresh process joins the running instance (``--ray-address``); same scores.json records."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.run([sys.executable, "-m", "pdilc_gym.baselines.score", *CLI, "--ray", "--ray-address",
                           local_ray, "--out", str(tmp_path / "ray")], env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert score_cli.main([*CLI, "--out", str(tmp_path / "local")]) == 0
    remote, local = (json.loads((tmp_path / d / "scores.json").read_text()) for d in ("ray", "local"))
    assert len(remote["records"]) == 4 and remote["config"]["ray"] is True
    assert _comparable(remote["records"]) == _comparable(local["records"])


def test_tuner_searches_on_ray_equal_the_local_ones(local_ray, tmp_path):
    jobs = [{"space": "fixed", "contour": c, "law": law, "n_trials": 3, "seed": 1, "fixed": None, "extended": None}
            for c, law in (("parabola", "tdilc"), ("sector", "pdilc"))]
    local = [tune.search(j)[0] for j in jobs]
    remote = [entry for entry, _ in _ray.map_jobs(tune.search, jobs)]
    assert remote == local and [e["contour_rms_um"][0] for e in local] != [local[0]["contour_rms_um"][0]] * 2
    args = ["--n-trials", "2", "--contours", "parabola", "--laws", "tdilc", "pdilc"]
    assert tune.main([*args, "--ray", "--out", str(tmp_path / "ray.json")]) == 0
    assert tune.main([*args, "--out", str(tmp_path / "local.json")]) == 0
    remote_doc, local_doc = (json.loads((tmp_path / f).read_text()) for f in ("ray.json", "local.json"))
    assert list(remote_doc["results"]["parabola"]) == ["tdilc", "pdilc"]
    assert remote_doc["results"] == local_doc["results"]


def test_missing_extra_is_one_error_line_before_any_work(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(_ray, "available", lambda: False)
    assert score_cli.main([*CLI, "--ray", "--out", str(tmp_path / "s")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [MISSING]
    assert tune.main(["--ray", "--n-trials", "2", "--out", str(tmp_path / "t.json")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [MISSING]
    with pytest.raises(_ray.RayMissingError, match=r"pip install -e '\.\[ray\]'"):
        runner.score(**JOBS, reference=False, ray=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, message", [
    (["--ray-address", "auto"], "error: --ray-address needs --ray"),
    (["--ray", "--workers", "2"], "error: --ray and --workers are alternatives"),
])
def test_score_cli_refuses_ray_option_mixups(argv, message, tmp_path, capsys):
    assert score_cli.main([*CLI, *argv, "--out", str(tmp_path / "s")]) == 2
    assert capsys.readouterr().err.startswith(message)
    assert not (tmp_path / "s").exists()
