"""The robust suite draws one plant per contour (``episode_seed``), the same for every policy."""

from __future__ import annotations

import zlib

import numpy as np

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
