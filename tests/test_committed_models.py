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
