"""Vector environments: equality with n single environments, make_vec modes, SB3 training."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from test_envs import NOISY, SHORT, assert_same

import pdilc_gym  # noqa: F401  (registers the ids)
import pdilc_gym.envs
from pdilc_gym.contours import make_contour
from pdilc_gym.laws import paper_gains


def _sync(env_id, n, **kwargs):
    return gym.vector.SyncVectorEnv([lambda: gym.make(env_id, **kwargs) for _ in range(n)])


def _compare_runs(vec, ref, seed, actions, reset_options=None):
    assert_same(vec.reset(seed=seed, options=reset_options), ref.reset(seed=seed, options=reset_options))
    ends = 0
    for a in actions:
        out_v, out_r = vec.step(a), ref.step(a)
        assert_same(out_v, out_r, "step")
        ends += int(np.sum(out_v[2] | out_v[3]))
    return ends


@pytest.mark.parametrize("kwargs, other_contour", [
    (dict(law="ccilc", max_trials=3, q_filter="none", **NOISY), "parabola"),
    (dict(law="pdilc", contour=SHORT, max_trials=2, action_set="gains+filter", **NOISY),
     make_contour("parabola", duration_s=1.0)),
], ids=["ccilc-noisy-divergent", "pdilc-filter-actions"])
def test_vector_env_equals_n_single_envs(kwargs, other_contour):
    n = 3
    vec = gym.make_vec("PDILCStage-v0", num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    ref = _sync("PDILCStage-v0", n, **kwargs)
    assert vec.single_observation_space == ref.single_observation_space
    assert vec.single_action_space == ref.single_action_space
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, -0.7, size=(12, n) + vec.single_action_space.shape).astype(np.float32)
    if kwargs.get("q_filter") == "none":
        actions[:5, 1] = 1.0  # member 1 diverges early: episodes of different lengths, mixed autoresets
    else:
        actions[:, :, -2] = rng.uniform(-1, 1, size=(12, n))  # per-member cutoffs
        actions[:, :, -1] = rng.uniform(-1, -0.5, size=(12, n))  # per-member leads 0 to 50 (today's core bound)
    ends = _compare_runs(vec, ref, 5, actions)
    assert ends >= n  # crossed at least one autoreset for every member
    # a second run, reseeded, with reset options and a partial reset
    _compare_runs(vec, ref, [9, None, 11], actions[:4], reset_options={"contour": other_contour, "plant": "nominal"})
    mask = np.array([True, False, True])
    assert_same(vec.reset(seed=21, options={"reset_mask": mask}), ref.reset(seed=21, options={"reset_mask": mask}))
    for a in actions[4:7]:
        assert_same(vec.step(a), ref.step(a))


def test_gain_tuning_vector_env_equals_n_single_envs():
    n, kw = 3, dict(law="pdilc", max_trials=3, **NOISY)
    vec = gym.make_vec("PDILCGainTuning-v0", num_envs=n, vectorization_mode="vector_entry_point", **kw)
    ref = _sync("PDILCGainTuning-v0", n, **kw)
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1.0, -0.7, size=(4, n, 6)).astype(np.float32)
    assert _compare_runs(vec, ref, 2, actions) == 2 * n  # every other step ends all episodes
    obs, rewards, terminated, truncated, infos = vec.step(actions[0])
    assert terminated.all() and len(infos["learning_curve_um"][0]) == 4


@pytest.mark.parametrize("env_id", ["PDILCStage-v0", "PDILCGainTuning-v0"])
@pytest.mark.parametrize("mode", ["vector_entry_point", "sync", "async"])
def test_make_vec_modes(env_id, mode):
    n = 2
    envs = gym.make_vec(env_id, num_envs=n, vectorization_mode=mode, max_trials=2)
    try:
        obs, infos = envs.reset(seed=0)
        assert obs.shape == (n, 25) and envs.observation_space.contains(obs)
        assert infos["contour_rms_um"].dtype == np.float64 and infos["_contour_rms_um"].all()
        a = np.stack([gym.make(env_id).unwrapped.gains_to_action(paper_gains("sector", "pdilc"))] * n)
        for _ in range(3):
            obs, rewards, terminated, truncated, infos = envs.step(a)
            assert rewards.dtype == np.float64 and terminated.dtype == np.bool_
        assert infos["trial"].shape == (n,)
    finally:
        envs.close()


def test_vector_env_default_is_the_batched_class_and_renders():
    envs = gym.make_vec("PDILCStage-v0", num_envs=2, max_trials=2, render_mode="rgb_array")
    assert type(envs).__name__ == "PDILCStageVectorEnv"
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    envs.reset(seed=0)
    frames = envs.render()
    assert len(frames) == 2 and frames[0].dtype == np.uint8 and frames[0].shape[2] == 3


@pytest.mark.rl
def test_sb3_ppo_trains_on_subproc_vec_env():
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = make_vec_env("pdilc_gym:PDILCStage-v0", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv,
                        env_kwargs=dict(max_trials=4, contour=SHORT))
    try:
        model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=2, seed=0, device="cpu", verbose=0)
        model.learn(256)
        obs = venv.reset()
        action, _ = model.predict(obs, deterministic=True)
        assert action.shape == (2, 6)
        assert venv.env_method("action_to_gains", action[0], indices=0)[0].keys() == set(paper_gains("sector", "pdilc"))
    finally:
        venv.close()


def test_one_shot_vector_members_not_stepped_keep_their_last_trial():
    """A member that stops early (divergence) is not simulated again while the others go on, so its
    last trial (what render() draws) equals the single one-shot env's."""
    kw = dict(contour="sector", law="tdilc", max_trials=12, action_set="gains+filter", divergence_factor=1.5)
    envs = gym.make_vec("PDILCGainTuning-v0", num_envs=2, **kw)
    single = gym.make("PDILCGainTuning-v0", **kw).unwrapped
    envs.reset(seed=[3, 4])
    single.reset(seed=3)
    wild = np.ones(envs.single_action_space.shape, dtype=np.float32)  # top gains, lead 300, 5 Hz: diverges
    calm = np.full(envs.single_action_space.shape, -0.9, dtype=np.float32)
    calm[-2:] = -1.0  # 0.0955 Hz, lead 0: learns slowly, never diverges
    _, _, _, _, info = envs.step(np.stack([wild, calm]))
    _, _, _, _, info1 = single.step(wild)
    assert info1["diverged"] and bool(info["diverged"][0]) and not bool(info["diverged"][1])
    assert len(info1["learning_curve_um"]) < kw["max_trials"] + 1  # member 0 stopped while member 1 ran on
    ref_v, pos_v, curve_v, _ = envs.unwrapped._episodes.render_data(0)
    ref_s, pos_s, curve_s, _ = single._episodes.render_data(0)
    np.testing.assert_array_equal(pos_v, pos_s)
    assert curve_v == curve_s


def test_the_vector_env_exposes_its_autoreset_mode_like_gymnasiums_own():
    from gymnasium.vector import AutoresetMode

    env = gym.make_vec("PDILCStage-v0", num_envs=2, max_trials=2)
    sync = gym.vector.SyncVectorEnv([lambda: gym.make("PDILCStage-v0", max_trials=2)])
    try:
        assert env.unwrapped.autoreset_mode is AutoresetMode.NEXT_STEP == sync.autoreset_mode
        assert env.unwrapped.autoreset_mode is env.unwrapped.metadata["autoreset_mode"]
    finally:
        env.close()
        sync.close()


def test_member_info_and_metrics_match_the_batch_forms():
    """info_for_member(info, k) is infos_for_members(info)[k] (plain Python, fresh objects) after a step
    of a subset of the members, and TrialMetrics.scalar_metrics(rows) equals the three properties
    indexed by rows."""
    from pdilc_gym.envs.config import EnvConfig
    from pdilc_gym.envs.episodes import EpisodeBatch, info_for_member, infos_for_members

    batch = EpisodeBatch(EnvConfig(contour=SHORT, max_trials=4, action_set="gains+filter", **NOISY), 4)
    batch.reset(np.arange(4), [np.random.default_rng(i) for i in range(4)])
    actions = np.random.default_rng(9).uniform(-1, 1, (4, batch.actions.dim)).astype(np.float32)
    obs, reward, terminated, truncated, info = batch.step(actions, np.array([1, 3]))
    assert obs.shape[0] == reward.size == 2 and info["trial"].tolist() == [1, 1]
    members = infos_for_members(info)
    for k in range(2):
        one = info_for_member(info, k)
        assert one == members[k]
        assert type(one["contour_rms_um"]) is float and type(one["trial"]) is int and type(one["diverged"]) is bool
        assert type(one["axis_rms_um"]) is list and type(one["gains"]["kp_x"]) is float
        one["axis_rms_um"].append(0.0)
        assert len(info_for_member(info, k)["axis_rms_um"]) == 2  # a fresh list each time
    m = batch.ilc.last
    for rows in (slice(None), np.array([3, 1])):
        rms, axis, peak = m.scalar_metrics(rows)
        np.testing.assert_array_equal(rms, m.contour_rms_um[rows])
        np.testing.assert_array_equal(axis, m.axis_rms_um[rows])
        np.testing.assert_array_equal(peak, m.max_contour_error_um[rows])
    assert np.all(rms > 0) and np.all(peak >= rms)


@pytest.mark.parametrize("env_id, kwargs", [("PDILCStage-v0", {"max_trials": 5}), ("PDILCBench-v2", {}),
                                            ("PDILCGainTuning-v0", {"max_trials": 3})])
def test_make_vec_of_an_env_spec_round_trips(env_id, kwargs):
    """gym.make_vec passes a spec's max_episode_steps to the vector entry point: env.spec (which reports the
    budget) failed with an unexpected keyword (new-user trial)."""
    env = gym.make(env_id, **kwargs)
    vec = gym.make_vec(env.spec, num_envs=3)
    assert vec.num_envs == 3 and vec.spec.max_episode_steps == env.spec.max_episode_steps
    assert vec.unwrapped.config == env.unwrapped.config
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (3,) + env.observation_space.shape
    assert gym.make_vec(vec.spec).num_envs == 3  # the spec's num_envs (Gymnasium's rule)
    with pytest.raises(ValueError, match=r"max_episode_steps=7: the episodes end at .*set the budget with max_trials="):
        gym.make_vec(env_id, num_envs=2, max_episode_steps=7, **kwargs)


def test_call_get_attr_and_set_attr_answer_as_sync_vector_envs_do():
    """skrl's wrapper renders a vector env with ``call("render")``; the batched env answers the member API as
    ``SyncVectorEnv`` over single envs does (the names of pdilc_gym.envs.members)."""
    kw = dict(num_envs=2, max_trials=2, render_mode="rgb_array", contour="parabola")
    batched = gym.make_vec("PDILCStage-v0", **kw)
    sync = gym.make_vec("PDILCStage-v0", vectorization_mode="sync", **kw)
    for envs in (batched, sync):
        envs.reset(seed=3)
        envs.step(np.full((2, 6), -0.875, dtype=np.float32))
    assert batched.np_random_seed == 3  # VectorEnv.reset's record of the seed
    for name in ("gain_names", "action_names", "observation_names", "render_mode", "learning_curve_um", "spec", "contour",
                 "np_random_seed"):  # np_random_seed: the batched env refused it (a new-user trial)
        assert batched.get_attr(name) == sync.get_attr(name), name  # spec: it raised (users read .id from it)
    # contour: the single env had none, so sync's get_attr("contour") raised (a new-user trial)
    drawn = [gym.make_vec("PDILCBench-v2", num_envs=2, vectorization_mode=m) for m in ("vector_entry_point", "sync")]
    for envs in drawn:
        envs.reset(seed=5)
    names = [envs.get_attr("contour") for envs in drawn]
    assert names[0] == names[1] and all(n.startswith("train/") for n in names[0]) and names[0][0] != names[0][1]
    bench = [gym.make_vec(i, num_envs=2, vectorization_mode=m).get_attr("spec")[0]
             for i in ("PDILCBench-v2", "PDILCGainTuning-v0") for m in ("vector_entry_point", "sync")]
    assert bench[0] == bench[1] and bench[2] == bench[3] and bench[2].max_episode_steps == 1
    gains = {"kp_x": 0.2, "ki_x": 0.1, "kd_x": 0.0, "kp_y": 0.2, "ki_y": 0.1, "kd_y": 0.0}
    for a, b in zip(batched.call("gains_to_action", gains), sync.call("gains_to_action", gains), strict=True):
        np.testing.assert_array_equal(a, b)
    frames = batched.call("render")
    assert len(frames) == 2 and all(np.array_equal(a, b) for a, b in zip(frames, sync.call("render"), strict=True))
    assert batched.get_attr("np_random_seed") == (3, 4)
    for envs in (batched, sync):  # a generator set by hand has no known seed: -1, as gym.Env's
        envs.set_attr("np_random", [np.random.default_rng(1), np.random.default_rng(2)])
        assert envs.get_attr("np_random_seed") == (-1, -1)
        envs.reset(seed=[7, None])
        assert envs.get_attr("np_random_seed")[0] == 7 and envs.get_attr("np_random_seed")[1] == -1
    for envs in (batched, sync):
        envs.set_attr("tag", ["a", "b"])
        envs.set_attr("note", 7)
        assert envs.get_attr("tag") == ("a", "b") and envs.get_attr("note") == (7, 7)
        with pytest.raises(ValueError, match="length equal to the number of environments"):
            envs.set_attr("tag", [1, 2, 3])
    with pytest.raises(AttributeError, match="cannot be set on a member of PDILCStageVectorEnv"):
        batched.set_attr("gain_names", [("x",), ("y",)])
    with pytest.raises(AttributeError, match="no attribute 'bogus'; supported attributes"):
        batched.get_attr("bogus")


def test_skrl_renders_the_batched_vector_env():
    pytest.importorskip("skrl")
    pytest.importorskip("torch")
    from skrl.envs.wrappers.torch import wrap_env

    env = wrap_env(gym.make_vec("PDILCStage-v0", num_envs=2, max_trials=2, render_mode="rgb_array"), verbose=False)
    env.reset()
    env.render()  # what skrl's trainer calls every step unless headless (it raised AttributeError: no 'call')


@pytest.mark.parametrize("env_id", sorted(pdilc_gym.envs.ENV_IDS))
def test_vector_envs_pickle_and_deepcopy_mid_episode_and_continue_identically(env_id):
    """Unpickling (and deep-copying) a vector env recursed without end in its member views' __getattr__ (a
    new-user trial); the copies continue as the original, noise and autoreset included."""
    import copy
    import pickle

    kw = dict(contour=SHORT, max_trials=3) if env_id == "PDILCStage-v0" else {}
    envs = gym.make_vec(env_id, num_envs=3, **kw)
    envs.reset(seed=4)
    actions = np.random.default_rng(0).uniform(-1, 1, (5, *envs.action_space.shape)).astype(np.float32)
    envs.step(actions[0])
    copies = [pickle.loads(pickle.dumps(envs)), copy.deepcopy(envs)]
    for a in actions[1:]:  # past the 3-trial budget: the autoreset step too
        out = envs.step(a)
        for c in copies:
            for x, y in zip(out, c.step(a), strict=True):
                assert_same(x, y)
