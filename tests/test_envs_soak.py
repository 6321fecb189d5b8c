"""Soak check (issue 11): many episodes in one process; memory and step time stay flat.

``PDILC_GYM_SLOW=1`` runs the full soak of 10,000 episodes (``-s`` prints the numbers); CI runs a
reduced one of 300. Each episode: a seeded reset of ``PDILCStage-v0`` on a 1 s contour (sector or
parabola by turns) with sensor noise, quantisation and plant spread, then 3 trials with random
actions (every fourth episode near full gains, which diverge without a Q filter).
Measured: the resident set size after the first 10 % of the episodes and at the end, and the mean
step time over the first and the last 10 %.
"""

from __future__ import annotations

import os
import time

import gymnasium as gym
import numpy as np
import pytest

import pdilc_gym  # noqa: F401  (registers the ids)
from pdilc_gym.contours import make_contour

SLOW = os.environ.get("PDILC_GYM_SLOW", "").strip() not in ("", "0")
CONTOURS = [make_contour(name, duration_s=1.0) for name in ("sector", "parabola")]


def _rss_mb() -> float:
    """Resident set size of this process [MB] (Linux /proc; 0 where unavailable)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:  # pragma: no cover - not Linux
        pass
    return 0.0


def soak(episodes: int, seed: int = 0) -> dict[str, float]:
    """Run ``episodes`` episodes in this process; returns RSS [MB] and mean step times [ms], start and end."""
    env = gym.make("PDILCStage-v0", contour=CONTOURS[0], law="ccilc", max_trials=3, noise_std_um=0.3,
                   encoder_resolution_um=0.5, plant_perturbation=0.2, q_filter="none", divergence_factor=2.0)
    rng = np.random.default_rng(seed)
    tenth = max(1, episodes // 10)
    step_ms = np.zeros(episodes)
    rss_start = 0.0
    diverged = 0
    for ep in range(episodes):
        env.reset(seed=int(rng.integers(2**31)), options={"contour": CONTOURS[ep % 2]})
        t, n = 0.0, 0
        for _ in range(3):
            a = rng.uniform(*((0.8, 1.0) if ep % 4 == 0 else (-1.0, -0.6)), size=env.action_space.shape).astype(np.float32)
            t0 = time.perf_counter()
            _, reward, terminated, truncated, info = env.step(a)
            t += time.perf_counter() - t0
            n += 1
            assert np.isfinite(reward)
            if terminated or truncated:
                diverged += info["diverged"]
                break
        step_ms[ep] = 1e3 * t / n
        if ep == tenth - 1:
            rss_start = _rss_mb()
    return {"episodes": episodes, "diverged": diverged, "rss_start_mb": rss_start, "rss_end_mb": _rss_mb(),
            "step_ms_start": float(step_ms[:tenth].mean()), "step_ms_end": float(step_ms[-tenth:].mean())}


def _check(res: dict[str, float], timing: bool = True) -> None:
    print(f"\nsoak: {res['episodes']} episodes ({res['diverged']} diverged); RSS {res['rss_start_mb']:.1f} MB after "
          f"10 % -> {res['rss_end_mb']:.1f} MB at the end; mean step {res['step_ms_start']:.3f} ms (first 10 %) -> "
          f"{res['step_ms_end']:.3f} ms (last 10 %)")
    assert res["diverged"] > 0  # the wild actions did reach the divergence path
    assert res["rss_end_mb"] - res["rss_start_mb"] < 30.0, res  # no leak (the caches are bounded)
    if timing:  # only in the dedicated (slow) run: under a parallel test suite the machine's load decides
        assert res["step_ms_end"] < 1.5 * res["step_ms_start"] + 0.2, res  # no slowdown


def test_soak_reduced():
    _check(soak(300), timing=False)


@pytest.mark.slow
@pytest.mark.skipif(not SLOW, reason="full soak: set PDILC_GYM_SLOW=1")
def test_soak_10000_episodes():
    _check(soak(10_000))
