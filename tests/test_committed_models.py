"""The committed agents (``agents/models/*/``): each loads by the safe path in the env its record names, fits
it, and does on the paper's sector what docs/AGENTS.md reports (at most 2 µm after 20 trials, PDILC, nominal)."""

import json
import pathlib

import gymnasium as gym
import numpy as np
import pytest

import pdilc_gym  # noqa: F401  (registers the ids)
from pdilc_gym.baselines.model_loading import MODEL_ENV_OPTIONS, check_model_env_options, load_sb3_model, model_env_options

pytest.importorskip("stable_baselines3", reason="the committed models need the rl extra")

MODELS = sorted((pathlib.Path(__file__).resolve().parents[1] / "agents" / "models").glob("*/model.zip"))


def test_there_are_three_training_seeds():
    assert len(MODELS) == 3 and len({json.loads((m.parent / "config.json").read_text())["env_id"] for m in MODELS}) == 1


@pytest.mark.parametrize("model", MODELS, ids=[m.parent.name for m in MODELS])
def test_a_committed_model_loads_safely_and_learns_the_sector(model):
    record = json.loads((model.parent / "config.json").read_text())
    env_id = record["env_id"]
    preset = gym.spec(env_id).kwargs
    options = model_env_options(model)
    assert options == {k: preset.get(k, default) for k, default in MODEL_ENV_OPTIONS.items()}  # the preset's own
    check_model_env_options(model, options)
    env = gym.make(env_id, contour="sector", plant_perturbation=0.0, encoder_resolution_um=0.0, noise_std_um=0.0)
    agent = load_sb3_model(model, env)  # no unpickling (trust=False)
    obs, info = env.reset(seed=0)
    for _ in range(20):
        action, _ = agent.predict(obs, deterministic=True)
        assert env.action_space.contains(action)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert info["trial"] == 20 and not info["diverged"]
    assert info["contour_rms_um"] <= 2.0  # the paper-contour target, 1350.9 µm at trial 0
    assert np.isfinite(obs).all()


def test_the_scorer_scores_a_model_in_worker_processes(tmp_path):
    """A benchmark-user trial: ``--workers 2`` with a model hung for ever (the workers, forked after the parent had
    built the policy on torch's OpenMP pool, waited at their first parallel region; SIGTERM did not end it). It
    finishes, with the records of one process."""
    import subprocess
    import sys

    model = MODELS[0]
    common = [sys.executable, "-m", "pdilc_gym.baselines.score", "--policies", str(model), "--contours", "sector",
              "parabola", "--laws", "pdilc", "--seeds", "0", "--trials", "20", "--gain-ranges", "wide", "--env-kwarg",
              "observe_scale=true", "--env-kwarg", "observe_axis_scale=true", "--no-reference"]
    finals = []
    for workers in ("2", "1"):
        out = tmp_path / f"w{workers}"
        done = subprocess.run(common + ["--workers", workers, "--out", str(out)], capture_output=True, text=True,
                              timeout=240, env={**__import__("os").environ, "TQDM_DISABLE": "1"})
        assert done.returncode == 0, done.stderr[-2000:]
        records = json.loads((out / "scores.json").read_text())["records"]
        finals.append(sorted((r["contour"], r["final_rms_um"]) for r in records))
    assert finals[0] == finals[1] and len(finals[0]) == 2
