"""The README's "Use it with" clients, one fast test each (issue 12, the README section).

Each test runs the essence of the README's entry for a few steps and checks the conventions that
entry states: the episode ends at the trial budget, the client sees the env's own numbers, the
budget is where the client looks for it. A test is skipped, with the install command as the
reason, where its client is not installed (a fresh ``.[rl,tune,test]`` machine has SB3 and
sb3-contrib; rl_zoo3, skrl, torchrl and RLlib are extras). The scorer's and the tuner's ``--ray``
are tested in ``tests/test_ray.py``.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import pathlib
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from test_envs import SHORT

import pdilc_gym  # noqa: F401  (registers the ids)
from pdilc_gym.envs import BENCH_KWARGS

ROOT = pathlib.Path(__file__).resolve().parents[1]
ZOO_HYPERPARAMS = ROOT / "agents" / "hyperparams" / "ppo.yml"
BUDGET = BENCH_KWARGS["max_trials"]  # 20, the preset's trial budget
FAST = dict(contour=SHORT, q_filter="none")


def _need(module: str, install: str):
    return pytest.importorskip(module, reason=f"needs {module}: {install}")


def _episode_lengths(infos_or_buffer) -> list[int]:
    return [int(ep["l"]) for ep in infos_or_buffer]


# ---------------------------------------------------------------------- Stable-Baselines3
def test_sb3_ppo_learns_on_the_bench_preset_with_episodes_of_the_budget():
    sb3 = _need("stable_baselines3", "pip install -e '.[rl]'")
    model = sb3.PPO("MlpPolicy", gym.make("PDILCBench-v0"), n_steps=64, batch_size=32, n_epochs=1, seed=0)
    model.learn(64)
    assert model.num_timesteps == 64
    assert _episode_lengths(model.ep_info_buffer) == [BUDGET] * (64 // BUDGET)  # Monitor: 3 full runs of 20 trials


def test_sb3_batched_vec_env_ends_runs_by_termination():
    sb3 = _need("stable_baselines3", "pip install -e '.[rl]'")
    from pdilc_gym.agents.vec_env import BatchedPDILCVecEnv

    venv = BatchedPDILCVecEnv(4, seed=0, **dict(BENCH_KWARGS, contour=SHORT, max_trials=3))
    model = sb3.PPO("MlpPolicy", venv, n_steps=3, batch_size=12, n_epochs=1, seed=0).learn(12)
    assert model.num_timesteps == 12 and _episode_lengths(model.ep_info_buffer) == [3] * 4
    venv.reset()
    for _ in range(3):
        _, _, dones, infos = venv.step(np.zeros((4, *venv.action_space.shape), dtype=np.float32))
    assert dones.all() and not any(info["TimeLimit.truncated"] for info in infos)  # SB3 does not bootstrap


# ---------------------------------------------------------------------- sb3-contrib
def test_sb3_contrib_time_feature_reads_the_budget_and_tqc_learns():
    contrib = _need("sb3_contrib", "pip install -e '.[rl]'")
    from sb3_contrib.common.wrappers import TimeFeatureWrapper

    env = TimeFeatureWrapper(gym.make("PDILCStage-v0", max_trials=4, **FAST))
    obs, _ = env.reset(seed=0)
    features = [obs[-1]]
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    for _ in range(4):
        obs, _, terminated, truncated, _ = env.step(action)
        features.append(obs[-1])
    np.testing.assert_allclose(features, [1.0, 0.75, 0.5, 0.25, 0.0], atol=1e-7)  # 1 - t / max_trials, not / 1000
    assert terminated and not truncated
    model = contrib.TQC("MlpPolicy", env, learning_starts=8, batch_size=8, seed=0).learn(12)
    assert model.num_timesteps == 12 and _episode_lengths(model.ep_info_buffer) == [4, 4, 4]


# ---------------------------------------------------------------------- rl-baselines3-zoo
# In a subprocess, as a user runs it: ``import rl_zoo3`` replaces gymnasium's TimeLimit for the whole
# process (rl_zoo3.gym_patches), which would change other tests' episodes.
def _need_zoo() -> None:
    if importlib.util.find_spec("rl_zoo3") is None:
        pytest.skip("needs rl_zoo3: pip install -e '.[zoo]'")


def _run(args: list[str], cwd: pathlib.Path) -> subprocess.CompletedProcess:
    done = subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return done


def test_rl_zoo3_train_cli_with_gym_packages(tmp_path):
    _need_zoo()
    conf = tmp_path / "ppo.yml"
    conf.write_text("PDILCStage-v0:\n  n_envs: 2\n  n_timesteps: 12\n  policy: 'MlpPolicy'\n  n_steps: 6\n"
                    "  batch_size: 12\n  n_epochs: 1\n  gamma: 1.0\n", encoding="utf-8")
    _run(["-m", "rl_zoo3.train", "--algo", "ppo", "--env", "PDILCStage-v0", "--gym-packages", "pdilc_gym", "-conf", str(conf),
          "-f", "logs", "--seed", "0", "--eval-freq", "-1", "--verbose", "0",
          "--env-kwargs", "max_trials:3", "q_filter:'none'"], cwd=tmp_path)
    run = tmp_path / "logs" / "ppo" / "PDILCStage-v0_1"
    assert (run / "PDILCStage-v0.zip").is_file()
    for member in (0, 1):  # rl-zoo's Monitor files: 6 steps per env are two runs of max_trials = 3 trials
        rows = list(csv.DictReader((run / f"{member}.monitor.csv").read_text().splitlines()[1:]))
        assert [int(r["l"]) for r in rows] == [3, 3]
    saved = (run / "PDILCStage-v0" / "config.yml").read_text()
    assert "gamma" in saved and "1.0" in saved


_READ_HYPERPARAMS = """
import argparse, json, sys
import pdilc_gym  # noqa: F401  (what --gym-packages pdilc_gym does)
from rl_zoo3.exp_manager import ExperimentManager
manager = ExperimentManager(argparse.Namespace(), "ppo", "PDILCBench-v0", sys.argv[2], config=sys.argv[1], verbose=0)
hyperparams, _ = manager.read_hyperparameters()
kwargs = manager._preprocess_hyperparams(hyperparams)[0]  # what rl-zoo passes to PPO(...)
print(json.dumps({"n_envs": manager.n_envs, "n_timesteps": manager.n_timesteps, "policy": kwargs["policy"],
                  "policy_kwargs": type(kwargs.get("policy_kwargs", {})).__name__}))
"""


def test_rl_zoo3_reads_the_project_hyperparameters(tmp_path):
    _need_zoo()
    if not ZOO_HYPERPARAMS.is_file():
        pytest.skip(f"{ZOO_HYPERPARAMS.relative_to(ROOT)} is not in this tree")
    out = _run(["-c", _READ_HYPERPARAMS, str(ZOO_HYPERPARAMS), str(tmp_path)], cwd=tmp_path).stdout
    read = json.loads(out.strip().splitlines()[-1])
    assert read["policy"] == "MlpPolicy" and read["policy_kwargs"] == "dict"
    assert read["n_envs"] >= 1 and read["n_timesteps"] > 0


# ---------------------------------------------------------------------- skrl
def test_skrl_wrap_env_single_and_vector_give_the_env_numbers():
    torch = _need("torch", "pip install -e '.[skrl]'")
    _need("skrl", "pip install -e '.[skrl]'")
    from skrl import config
    from skrl.envs.wrappers.torch import wrap_env

    kwargs = dict(max_trials=2, **FAST)
    env = wrap_env(gym.make("PDILCStage-v0", **kwargs), verbose=False)
    obs, _ = env.reset()
    assert env.num_envs == 1 and obs.shape == (1, env.observation_space.shape[0]) and obs.dtype == torch.float32
    same_step = dict(vectorization_mode="sync", vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP})
    for vec_kwargs in (same_step, {}):  # the README's "sync" mode, and the batched default
        envs = wrap_env(gym.make_vec("PDILCStage-v0", num_envs=3, **vec_kwargs, **kwargs), verbose=False)
        reference = gym.make_vec("PDILCStage-v0", num_envs=3, **kwargs)
        envs.reset()
        reference.reset(seed=config.torch.key)  # the seed skrl's wrapper passes to its first reset
        action = np.full((3, *envs.action_space.shape), 0.2, dtype=np.float32)
        for trial in (1, 2):
            obs, reward, terminated, truncated, info = envs.step(torch.as_tensor(action))
            _, ref_reward, ref_terminated, _, ref_info = reference.step(action)
            np.testing.assert_allclose(reward.squeeze(-1).numpy(), ref_reward, rtol=1e-6)
            if vec_kwargs and trial == 2:  # same-step autoreset: info is the new run's, the last trial's is final_info
                assert info["trial"].tolist() == [0, 0, 0] and info["_final_info"].all()
                info = info["final_info"]
            assert info["trial"].tolist() == ref_info["trial"].tolist() == [trial] * 3
            np.testing.assert_allclose(info["contour_rms_um"], ref_info["contour_rms_um"], rtol=1e-12)
        assert obs.shape == (3, envs.observation_space.shape[0]) and reward.shape == (3, 1)
        assert terminated.all() and not truncated.any() and ref_terminated.all()  # the budget's end, a termination


# ---------------------------------------------------------------------- torchrl
def test_torchrl_gym_env_specs_and_a_rollout_to_the_budget():
    torch = _need("torch", "pip install -c constraints.txt -e '.[torchrl]'")
    _need("torchrl", "pip install -c constraints.txt -e '.[torchrl]'")
    from torchrl.envs import GymEnv, GymWrapper
    from torchrl.envs.utils import check_env_specs

    env = GymEnv("PDILCStage-v0", max_trials=3, **FAST)  # torchrl's frameskip retry (issue 12 item 1)
    check_env_specs(env)
    env.set_seed(0)
    rollout = env.rollout(5)  # stops at the end of the 3-trial budget
    assert rollout.batch_size == (3,)
    assert rollout["next", "terminated"].squeeze(-1).tolist() == [False, False, True]
    assert not rollout["next", "truncated"].any()
    direct, _ = gym.make("PDILCStage-v0", max_trials=3, **FAST).reset(seed=0)
    np.testing.assert_allclose(rollout["observation"][0].numpy(), direct)
    assert rollout["observation"].dtype == rollout["action"].dtype == torch.float32
    disabled = dict(vectorization_mode="sync", vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.DISABLED})
    envs = GymWrapper(gym.make_vec("PDILCStage-v0", num_envs=2, max_trials=3, **disabled, **FAST))
    check_env_specs(envs)
    assert envs.rollout(3).batch_size == (2, 3)


# ---------------------------------------------------------------------- RLlib
def test_rllib_ppo_samples_whole_runs():
    _need("ray.rllib.algorithms.ppo", "a separate venv: pip install -c constraints.txt 'ray[rllib]' torch==2.13.0 -e .")
    import ray
    from ray.rllib.algorithms.ppo import PPOConfig

    config = (PPOConfig().environment("PDILCStage-v0", env_config=dict(max_trials=4, q_filter="none"))
              .env_runners(num_env_runners=0).training(train_batch_size_per_learner=40, minibatch_size=20, num_epochs=1))
    algo = config.build_algo()
    try:
        runners = algo.train()["env_runners"]
    finally:
        algo.stop()
        ray.shutdown()
    assert runners["episode_len_mean"] == 4 and runners["num_env_steps_sampled_lifetime"] >= 40
