"""A refused reset or step changes nothing and names the problem (new-user trial of the Gymnasium contract)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import pdilc_gym  # noqa: F401  (registers the ids)


def _obs_after_reset(env, **kw):
    return env.reset(**kw)[0]


@pytest.mark.parametrize("env_id", ["PDILCStage-v0", "PDILCGainTuning-v0"])
def test_a_refused_seeded_reset_leaves_the_generator_as_it_was(env_id):
    kw = dict(contour="random:arcs", max_trials=2)
    env, fresh = gym.make(env_id, **kw), gym.make(env_id, **kw)
    env.reset(seed=2)
    for options, error in (({"foo": 1}, ValueError), ("contour", TypeError), ({"contour": "sectorr"}, ValueError)):
        with pytest.raises(error):
            env.reset(seed=1, options=options)
    # the next unseeded reset continues seed 2's generator, as if the refused resets had not been called
    fresh.reset(seed=2)
    np.testing.assert_array_equal(_obs_after_reset(env), _obs_after_reset(fresh))
    assert env.unwrapped.np_random_seed == fresh.unwrapped.np_random_seed == 2


def test_the_vector_env_checks_options_and_seeds_before_it_reseeds():
    kw = dict(num_envs=2, contour="random:arcs", max_trials=2)
    envs, fresh = gym.make_vec("PDILCStage-v0", **kw), gym.make_vec("PDILCStage-v0", **kw)
    envs.reset(seed=2)
    with pytest.raises(TypeError, match=r"reset options must be a dict \(keys: contour, plant, reset_mask\), got str"):
        envs.reset(seed=1, options="contour")  # it raised dict()'s "dictionary update sequence element #0 ..."
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['foo'\]; valid: contour, plant, reset_mask"):
        envs.reset(seed=1, options={"foo": 1})
    with pytest.raises(ValueError, match="unknown contour 'sectorr'"):
        envs.reset(seed=1, options={"contour": "sectorr"})
    for seed in (1.5, "1", [0, "a"]):  # 1.5 raised "'float' object is not iterable"
        with pytest.raises(TypeError, match=r"seed must be None, an int or a list of num_envs=2 ints or None"):
            envs.reset(seed=seed)
    with pytest.raises(ValueError, match="length must match num_envs=2"):
        envs.reset(seed=[0])
    fresh.reset(seed=2)
    np.testing.assert_array_equal(_obs_after_reset(envs), _obs_after_reset(fresh))
    assert envs.np_random_seed == fresh.np_random_seed == 2
    np.testing.assert_array_equal(_obs_after_reset(envs, seed=[5, None]), _obs_after_reset(fresh, seed=[5, None]))


def test_the_one_shot_env_names_its_action_shape():
    env = gym.make("PDILCGainTuning-v0", max_trials=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(6,\) \(kp_x, .*\), got \(5,\)"):
        env.step(np.zeros(5))  # it said "actions must have shape (1, 6), got (1, 5)"
    with pytest.raises(ValueError, match=r"got \(1, 6\)"):
        env.step(np.zeros((1, 6)))
    assert env.step(np.zeros(6))[2] is True  # the refused steps did not use up the episode's one step


def test_num_envs_must_be_a_count():
    with pytest.raises(ValueError, match="num_envs must be a positive integer, got True"):
        gym.make_vec("PDILCStage-v0", num_envs=True)


def test_members_answer_max_episode_steps_unwrapped_and_a_round_tripped_spec_as_sync_members_do():
    kw = dict(num_envs=2, max_trials=3)
    batched = gym.make_vec("PDILCStage-v0", **kw)
    sync = gym.make_vec("PDILCStage-v0", vectorization_mode="sync", **kw)
    assert batched.get_attr("max_episode_steps") == sync.get_attr("max_episode_steps") == (3, 3)
    assert gym.make_vec("PDILCGainTuning-v0", num_envs=2).get_attr("max_episode_steps") == (1, 1)
    member = batched.get_attr("unwrapped")[0]
    assert member.unwrapped is member and member.gain_names == sync.get_attr("unwrapped")[0].gain_names
    # gym.make_vec(spec) passes the spec's max_episode_steps as a keyword: the member's spec held it, and
    # gym.make(member spec) failed with an unexpected keyword
    spec = gym.make_vec(batched.spec).get_attr("spec")[0]
    assert "max_episode_steps" not in spec.kwargs and spec.max_episode_steps == 3
    env = gym.make(spec)
    assert env.unwrapped.config == batched.unwrapped.config and env.spec.max_episode_steps == 3
