"""The robust suite draws one plant per contour (``episode_seed``), the same for every policy."""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from pdilc_gym.baselines.score import runner as R


def test_episode_seed_is_the_seed_sequence_of_seed_and_label_crc():
    label = "test/smooth/003"
    want = int(np.random.SeedSequence([4, zlib.crc32(label.encode())]).generate_state(1)[0])
    assert R.episode_seed(4, label) == want
    seeds = {R.episode_seed(0, f"test/arcs/{j:03d}") for j in range(50)}
    assert len(seeds) == 50  # 50 contours, 50 plant draws


def test_robust_jobs_reset_each_contour_with_its_own_seed_and_every_policy_alike():
    contours = ["sector", "test/arcs/001", "test/mixed/002"]
    jobs, na = R._jobs(["pid-only", "paper-pdilc"], contours, ["pdilc"], [0], 2, {"plant_perturbation": 0.2},
                       reference=True, seed_per_contour=True)
    assert not na
    by_contour: dict[str, set[int]] = {}
    for job in jobs:
        by_contour.setdefault(job["contour_label"], set()).add(job["reset_seed"])
    assert all(len(v) == 1 for v in by_contour.values())  # the same plant for every policy and the reference
    assert len({next(iter(v)) for v in by_contour.values()}) == len(contours)
    plain, _ = R._jobs(["pid-only"], contours, ["pdilc"], [0], 2, {}, reference=False)
    assert all("reset_seed" not in j for j in plain)


def test_a_robust_record_runs_on_the_drawn_plant():
    job = dict(policy="pid-only", contour="sector", contour_label="sector", law="pdilc", seed=0, trials=1,
               env_options={"plant_perturbation": 0.2}, capture_path=False)
    a = R.run_job({**job, "reset_seed": R.episode_seed(0, "sector")})
    b = R.run_job({**job, "reset_seed": R.episode_seed(0, "test/arcs/001")})
    c = R.run_job(job)
    assert a["status"] == b["status"] == c["status"] == "ok"
    assert a["reset_seed"] == R.episode_seed(0, "sector") and c["reset_seed"] == 0
    # trial 0 is the PID alone on the drawn plant: different draws, different errors
    assert len({a["contour_rms_um"][0], b["contour_rms_um"][0], c["contour_rms_um"][0]}) == 3


def test_the_reference_runs_on_the_policies_plant_and_noise(monkeypatch):
    """The norm-optimal reference drew its plant from default_rng(reset_seed) while the policies' env draws it
    from its np_random's episode seeds: on the robust suite its trial 0 was 296 µm against the policies' 244."""
    from pdilc_gym.contours import make_contour

    short = make_contour("sector", duration_s=2.0)  # small lifted matrices for the norm-optimal law
    monkeypatch.setattr(R, "resolve_contour", lambda spec: short)
    opts = {"plant_perturbation": 0.2, "noise_std_um": 0.5, "encoder_resolution_um": 0.5}
    job = dict(contour="sector", contour_label="sector", seed=0, trials=2, env_options=opts, capture_path=False,
               reset_seed=R.episode_seed(0, "test/arcs/000"))
    pid = R.run_job({**job, "policy": "pid-only", "law": "pdilc"})
    ref = R.run_job({**job, "policy": R.REFERENCE_NAME, "law": R.REFERENCE_NAME})
    assert pid["status"] == ref["status"] == "ok"
    assert ref["contour_rms_um"][0] == pytest.approx(pid["contour_rms_um"][0], rel=1e-12)  # trial 0: PID only
    other = R.run_job({**job, "policy": "pid-only", "law": "pdilc", "reset_seed": R.episode_seed(1, "x")})
    assert abs(other["contour_rms_um"][0] / pid["contour_rms_um"][0] - 1) > 1e-3  # another seed, another plant


def test_a_contour_spelt_as_make_contour_reads_it_is_scored_and_seeded_under_one_name(tmp_path):
    # make_contour strips, lowercases and reads "_" as "-"; the scorer refused these spellings, and would have
    # seeded a robust episode by the name as written (another plant for the same contour)
    assert R.resolve_contour(" Sector") == R.resolve_contour("SECTOR") == "sector"
    assert R.resolve_contour("figure_eight") == "figure-eight"
    spelt = R.resolve_contour("TEST/Arcs/007")
    assert spelt.name == R.contour_label("test/arcs/007") == "test/arcs/007"
    np.testing.assert_array_equal(spelt.y_mm, R.resolve_contour("test/arcs/007").y_mm)
    jobs, _ = R._jobs(["pid-only"], ["TEST/Arcs/007"], ["pdilc"], [0], 2, {"plant_perturbation": 0.2},
                      reference=False, seed_per_contour=True)
    assert {j["contour_label"] for j in jobs} == {"test/arcs/007"}
    assert {j["reset_seed"] for j in jobs} == {R.episode_seed(0, "test/arcs/007")}
    with pytest.raises(ValueError, match="unknown contour 'sectorr'; valid: "):
        R.resolve_contour("sectorr")
    csv = tmp_path / "shape.csv"
    csv.write_text("x,y\n0,0\n5,2\n10,3\n")
    assert R.resolve_contour(csv).name == "shape.csv"  # a pathlib.Path, read as a file (not as a name)
    assert R.contour_label("test/arcs/7") == "test/arcs/007"  # the index as make_contour reads it
    with pytest.raises(ValueError, match=r"unknown procedural contour 'test/arcs/050'; .* test \(index 0-49\)"):
        R.resolve_contour("test/arcs/050")  # the range named (it was "unknown contour")
