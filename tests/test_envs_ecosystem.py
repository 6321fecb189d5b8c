"""The envs with the RL ecosystem's clients (issue 12 items 1, 3, 5; issue 11 "stepping past the end").

torchrl's keyword retry, the trial budget where Gymnasium and sb3-contrib wrappers look for it,
the end-of-run option, stepping past the end, the vector env's public base class and autoreset
mode, and the benchmark preset.
"""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest
from test_envs import SHORT

import pdilc_gym  # noqa: F401  (registers the ids)
from pdilc_gym.envs import BENCH_KWARGS, ENV_IDS
from pdilc_gym.envs.config import EnvConfig
from pdilc_gym.laws import paper_gains

#: torchrl's ``GymEnv`` (``torchrl/envs/libs/gym.py``, ``ACCEPTED_TYPE_ERRORS`` and ``_build_env``)
#: retries ``make`` without ``frameskip`` only when the TypeError's text contains this.
TORCHRL_FRAMESKIP_PATTERN = "unexpected keyword argument 'frameskip'"

FAST = dict(contour=SHORT, q_filter="none")


def _fast(env_id):
    """Short trials, and no Q filter where the action set allows it."""
    return dict(contour=SHORT) if env_id.startswith("PDILCBench") else FAST


def _torchrl_style_make(env_id, frame_skip=4, **kwargs):
    """What torchrl's ``GymEnv._build_env`` does: try ``frameskip``, retry without it on its TypeError."""
    try:
        env = gym.make(env_id, frameskip=frame_skip, **kwargs)
        wrapper_frame_skip = 1
    except TypeError as err:
        if TORCHRL_FRAMESKIP_PATTERN not in str(err):
            raise
        env = gym.make(env_id, **kwargs)
        wrapper_frame_skip = frame_skip
    return env, wrapper_frame_skip


# ---------------------------------------------------------------------- 12.1: unknown keywords
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_torchrl_style_frameskip_retry(env_id):
    with pytest.raises(TypeError) as info:
        gym.make(env_id, frameskip=1)
    message = str(info.value)
    assert TORCHRL_FRAMESKIP_PATTERN in message
    cls = type(gym.make(env_id, max_trials=1, **_fast(env_id)).unwrapped).__name__
    assert re.search(rf"{cls}\.__init__\(\) got an unexpected keyword argument 'frameskip'; valid: action_set, ", message)
    env, skip = _torchrl_style_make(env_id, max_trials=2, **_fast(env_id))
    assert skip == 4 and env.reset(seed=0)[0].shape == env.observation_space.shape


def test_unknown_keywords_name_all_and_the_valid_ones():
    with pytest.raises(TypeError, match=r"PDILCStageVectorEnv.__init__\(\) got an unexpected keyword argument "
                                        r"'frameskip' \(also unknown: 'noise'\); valid: action_set, contour"):
        gym.make_vec("PDILCStage-v0", num_envs=2, frameskip=1, noise=2)
    with pytest.raises(TypeError, match=r"EnvConfig.__init__\(\) got an unexpected keyword argument 'x'"):
        EnvConfig.from_kwargs(x=1)
    with pytest.raises(ValueError, match="unknown end_of_run 'stop'; valid: terminate, truncate"):
        gym.make("PDILCStage-v0", end_of_run="stop")


# ---------------------------------------------------------------------- 12.3: the trial budget
@pytest.mark.parametrize("max_trials", [3, 25])
def test_spec_reports_the_budget_of_each_instance(max_trials):
    assert gym.spec("PDILCStage-v0").max_episode_steps is None  # the registry: no TimeLimit added
    env = gym.make("PDILCStage-v0", max_trials=max_trials, **FAST)
    assert env.spec.max_episode_steps == env.unwrapped.spec.max_episode_steps == max_trials
    assert env.unwrapped.max_episode_steps == max_trials
    assert env.spec.kwargs["max_trials"] == max_trials and env.spec.id == "PDILCStage-v0"
    assert gym.make("PDILCGainTuning-v0", max_trials=max_trials, **FAST).spec.max_episode_steps == 1
    vec = gym.make_vec("PDILCStage-v0", num_envs=2, max_trials=max_trials, **FAST)
    assert vec.spec.max_episode_steps == max_trials
    # the spec re-makes an equal env (gym.make(spec) path)
    again = gym.make(env.spec)
    assert again.unwrapped.config.replace(contour="sector") == env.unwrapped.config.replace(contour="sector")
    assert again.unwrapped.config.contour.name == "sector" and again.spec.max_episode_steps == max_trials


@pytest.mark.parametrize("end_of_run", ["terminate", "truncate"])
def test_time_aware_observation_runs_an_episode(end_of_run):
    from gymnasium.wrappers import TimeAwareObservation

    env = TimeAwareObservation(gym.make("PDILCStage-v0", max_trials=4, end_of_run=end_of_run, **FAST),
                               normalize_time=True)
    assert env.max_timesteps == 4
    obs, _ = env.reset(seed=0)
    a = env.unwrapped.gains_to_action(paper_gains("sector", "pdilc"))
    times, done = [obs[-1]], False
    while not done:
        obs, _, terminated, truncated, info = env.step(a)
        assert env.observation_space.contains(obs)
        times.append(obs[-1])
        done = terminated or truncated
    assert np.allclose(times, [0, 0.25, 0.5, 0.75, 1.0]) and info["trial"] == 4
    assert (terminated, truncated) == ((True, False) if end_of_run == "terminate" else (False, True))
    # the env's own trial_fraction agrees with the wrapper's clock
    assert obs[0] == pytest.approx(obs[-1])


def test_sb3_contrib_time_feature_wrapper_reads_the_budget():
    time_feature = pytest.importorskip("sb3_contrib.common.wrappers.time_feature")
    env = time_feature.TimeFeatureWrapper(gym.make("PDILCStage-v0", max_trials=5, **FAST))
    assert env._max_steps == 5  # not the wrapper's fallback of 1000
    obs, _ = env.reset(seed=1)
    feats = [obs[-1]]
    a = np.full(env.action_space.shape, -0.875, dtype=np.float32)
    for _ in range(5):
        obs, _, terminated, truncated, _ = env.step(a)
        assert env.observation_space.contains(obs)
        feats.append(obs[-1])
    assert np.allclose(feats, [1.0, 0.8, 0.6, 0.4, 0.2, 0.0]) and terminated and not truncated
    from stable_baselines3.common.env_checker import check_env

    check_env(env)


def test_gymnasium_time_limit_by_make_agrees_with_the_budget():
    """A user who asks gym.make for a TimeLimit of the budget gets the same episode (both flags at the end)."""
    env = gym.make("PDILCStage-v0", max_trials=3, max_episode_steps=3, **FAST)
    assert env.spec.max_episode_steps == 3
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape, dtype=np.float32)
    flags = [env.step(a)[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (True, True)]


# ---------------------------------------------------------------------- issue 11: stepping past the end
@pytest.mark.parametrize("end_of_run", ["terminate", "truncate"])
def test_step_after_the_end_raises_until_reset(end_of_run):
    env = gym.make("PDILCStage-v0", max_trials=2, end_of_run=end_of_run, **FAST)
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape, dtype=np.float32)
    env.step(a)
    *_, info = env.step(a)
    for _ in range(2):
        with pytest.raises(RuntimeError, match=r"the episode is over \(terminated or truncated\): call reset\(\)"):
            env.step(a)
    assert len(env.unwrapped.learning_curve_um) == 3  # no trial ran past the budget
    assert env.unwrapped.learning_curve_um[-1] == info["contour_rms_um"]
    env.reset(seed=0)
    assert env.step(a)[4]["trial"] == 1


def test_step_after_divergence_raises():
    env = gym.make("PDILCStage-v0", law="ccilc", q_filter="none", max_trials=20)
    env.reset(seed=0)
    wild = np.ones(env.action_space.shape, dtype=np.float32)
    for _ in range(20):
        _, _, terminated, truncated, info = env.step(wild)
        if terminated:
            break
    assert terminated and info["diverged"] and not truncated
    ret_curve = list(env.unwrapped.learning_curve_um)
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step(np.full(env.action_space.shape, -1.0, dtype=np.float32))  # no "un-diverging"
    assert env.unwrapped.learning_curve_um == ret_curve


# ---------------------------------------------------------------------- 12.5: the vector env
@pytest.mark.parametrize("env_id, cls_name", [("PDILCStage-v0", "PDILCStageVectorEnv"),
                                              ("PDILCGainTuning-v0", "PDILCGainTuningVectorEnv"),
                                              ("PDILCBench-v0", "PDILCStageVectorEnv")])
def test_vector_env_is_a_public_vector_env_with_its_autoreset_mode(env_id, cls_name):
    envs = gym.make_vec(env_id, num_envs=2, max_trials=1, **_fast(env_id))  # the default mode: vector_entry_point
    assert type(envs).__name__ == cls_name
    assert isinstance(envs, gym.vector.VectorEnv)
    assert gym.vector.VectorEnv in type(envs).__bases__  # a direct base (skrl looks there)
    assert all(not b.__name__.startswith("_") for b in type(envs).__mro__ if b.__module__.startswith("pdilc_gym"))
    assert envs.metadata["autoreset_mode"] is gym.vector.AutoresetMode.NEXT_STEP
    assert "vectorization_mode=\"sync\"" in type(envs).__doc__ and "wrappers=" in type(envs).__doc__
    obs, _ = envs.reset(seed=0)
    assert envs.observation_space.contains(obs)


def test_make_vec_wrappers_need_the_sync_mode():
    from gymnasium.wrappers import TimeAwareObservation

    with pytest.raises(gym.error.Error, match="vector_entry_point"):
        gym.make_vec("PDILCStage-v0", num_envs=2, wrappers=[TimeAwareObservation], max_trials=2, **FAST)
    envs = gym.make_vec("PDILCStage-v0", num_envs=2, vectorization_mode="sync", wrappers=[TimeAwareObservation],
                        max_trials=2, **FAST)
    assert envs.metadata["autoreset_mode"] is gym.vector.AutoresetMode.NEXT_STEP
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (2, 26)
    for _ in range(2):
        obs, _, terminated, truncated, _ = envs.step(np.zeros((2, 6), dtype=np.float32))
    assert terminated.all() and not truncated.any() and np.all(obs[:, -1] == 2)


def test_vector_env_never_steps_a_finished_member():
    """Next-step autoreset: the step after the end resets; the core never runs a trial past the budget."""
    envs = gym.make_vec("PDILCStage-v0", num_envs=2, max_trials=2, **FAST)
    envs.reset(seed=0)
    a = np.zeros((2, 6), dtype=np.float32)
    trials = [envs.step(a)[4]["trial"].tolist() for _ in range(5)]
    assert trials == [[1, 1], [2, 2], [0, 0], [1, 1], [2, 2]]


# ---------------------------------------------------------------------- the benchmark preset
def test_bench_preset():
    spec = gym.spec("PDILCBench-v0")
    assert spec.kwargs == BENCH_KWARGS and spec.max_episode_steps is None
    env = gym.make("PDILCBench-v0")
    cfg = env.unwrapped.config
    assert (cfg.action_set, cfg.plant_perturbation, cfg.encoder_resolution_um, cfg.noise_std_um, cfg.law,
            cfg.max_trials) == ("gains+filter", 0.2, 0.5, 0.5, "pdilc", 20)
    assert cfg.end_of_run == "terminate" and env.spec.max_episode_steps == 20
    assert env.unwrapped.action_names[-2:] == ("q_cutoff_hz", "lead") and env.action_space.shape == (8,)
    assert gym.make("PDILCBench-v0", max_trials=5).spec.max_episode_steps == 5  # overridable
    # the paper's setting is one action of the preset: gains, Q 0.5 Hz, lead 1
    obs, info = env.reset(seed=0)
    a = env.unwrapped.gains_to_action({**paper_gains("sector", "pdilc"), "q_cutoff_hz": 0.5, "lead": 1})
    obs, reward, terminated, truncated, info = env.step(a)
    assert info["q_cutoff_hz"] == 0.5 and info["lead"] == 1 and np.isfinite(reward) and not (terminated or truncated)
