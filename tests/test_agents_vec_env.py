"""pdilc_gym.agents.vec_env.BatchedPDILCVecEnv: the same numbers as SB3's DummyVecEnv, PPO on it, the member API.

Short episodes (``max_trials`` 3-4) on the 1 s sector without a Q-filter (no Q operator to build),
sensor and plant randomness on; the whole module runs in well under a minute.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")

from stable_baselines3.common.logger import KVWriter
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv
from test_envs import NOISY, SHORT, assert_same

import pdilc_gym  # noqa: F401  (registers the ids)
from pdilc_gym.agents import train as T
from pdilc_gym.agents.vec_env import MEMBER_ATTRIBUTES, BatchedPDILCVecEnv
from pdilc_gym.contours import make_contour
from pdilc_gym.laws import paper_gains

#: Noisy, perturbed, short; ``divergence_factor=2`` and no Q-filter let full gains diverge at trial 3.
#: ``end_of_run="truncate"``: the budget's end as a truncation (``TimeLimit.truncated``), the harder path.
KW = dict(law="pdilc", contour=SHORT, max_trials=4, q_filter="none", divergence_factor=2.0, end_of_run="truncate",
          **NOISY)


PARABOLA = make_contour("parabola", duration_s=1.0)


def _actions(rng, steps, n, dim, diverge=1):
    """Random moderate gains; member ``diverge`` uses full gains (it diverges at its 3rd trial)."""
    a = rng.uniform(-1.0, -0.7, size=(steps, n, dim)).astype(np.float32)
    a[:, diverge] = 1.0
    return a


def _drop_time(infos):
    for info in infos:
        if "episode" in info:
            assert isinstance(info["episode"].pop("t"), float)
    return infos


def _compare_reset(vec, ref):
    o_v, o_r = vec.reset(), ref.reset()
    assert_same(o_v, o_r, "reset obs")
    assert_same(vec.reset_infos, ref.reset_infos, "reset_infos")


def _compare_steps(vec, ref, actions):
    """Step both with ``actions``; exact equality of obs, rewards, dones, infos; returns (dones, infos) per step."""
    out = []
    for a in actions:
        o_v, r_v, d_v, i_v = vec.step(a)
        o_r, r_r, d_r, i_r = ref.step(a)
        assert_same(o_v, o_r, "obs")
        assert_same(r_v, r_r, "rewards")
        assert_same(d_v, d_r, "dones")
        assert_same(_drop_time(i_v), _drop_time(i_r), "infos")
        assert_same(vec.reset_infos, ref.reset_infos, "reset_infos")
        out.append((d_v, i_v))
    return out


@pytest.mark.parametrize("monitor", [False, True], ids=["bare", "monitor"])
def test_equals_dummy_vec_env(monitor):
    """Two episodes and more with same-step autoresets (one member diverging early), then a reseeded
    run with per-member options: exactly DummyVecEnv over gym.make seeded seed + i."""
    n, seed = 3, 5
    wrap = Monitor if monitor else (lambda env: env)
    ref = DummyVecEnv([lambda i=i: wrap(gym.make("PDILCStage-v0", **KW)) for i in range(n)])
    ref.seed(seed)
    vec = BatchedPDILCVecEnv(n, seed=seed, monitor=monitor, **KW)
    assert vec.observation_space == ref.observation_space and vec.action_space == ref.action_space
    assert vec.env_is_wrapped(Monitor) == ref.env_is_wrapped(Monitor) == [monitor] * n
    _compare_reset(vec, ref)
    steps = _compare_steps(vec, ref, _actions(np.random.default_rng(0), 9, n, 6))
    dones = np.array([d for d, _ in steps])
    assert dones[:, 0].sum() == 2 and dones[:, 1].sum() == 3  # 2 runs of 4 trials; 3 divergences at trial 3
    ends = [(info["TimeLimit.truncated"], info["diverged"], "terminal_observation" in info, "episode" in info)
            for d, infos in steps for done, info in zip(d, infos) if done]
    assert (True, False, True, monitor) in ends and (False, True, True, monitor) in ends
    assert all(not info["TimeLimit.truncated"] and "terminal_observation" not in info
               for d, infos in steps for done, info in zip(d, infos) if not done)
    # reseeded, with per-member options (a contour, the nominal plant) used by this reset only
    for venv in (vec, ref):
        venv.seed(11)
        venv.set_options([{"plant": "nominal"}, {}, {"contour": PARABOLA}])
    _compare_reset(vec, ref)
    assert [info["contour"] for info in vec.reset_infos] == ["sector", "sector", "parabola"]
    _compare_steps(vec, ref, _actions(np.random.default_rng(1), 6, n, 6, diverge=0))


def test_equals_train_dummy_with_mixed_contours_and_end_of_run():
    """pdilc_gym.agents.train's batched VecEnv equals its dummy one: MixedContour draws, EndOfRunTermination, Monitor."""
    cfg = dict(contour="mixed", n_envs=3, max_trials=3, seed=3, env_kwargs=dict(q_filter="none", divergence_factor=2.0,
                                                                                  **NOISY))
    vec = T.make_vec(T.TrainConfig(env_id=T.ENV_ID, vec_env="batched", **cfg))
    ref = T.make_vec(T.TrainConfig(env_id=T.ENV_ID, vec_env="dummy", **cfg))
    assert isinstance(vec, BatchedPDILCVecEnv) and isinstance(ref, DummyVecEnv)
    for w in (Monitor, T.MixedContour):
        assert vec.env_is_wrapped(w) == ref.env_is_wrapped(w) == [True] * 3
    # the end of the run is the env's own termination (end_of_run="terminate"), no wrapper
    assert vec.env_is_wrapped(T.EndOfRunTermination) == ref.env_is_wrapped(T.EndOfRunTermination) == [False] * 3
    assert [c.end_of_run for c in vec.get_attr("config")] == ["terminate"] * 3
    _compare_reset(vec, ref)
    steps = _compare_steps(vec, ref, _actions(np.random.default_rng(2), 14, 3, 6))
    ends = [info for d, infos in steps for done, info in zip(d, infos) if done]
    assert {info["contour"] for info in ends} == {"sector", "parabola"}  # both drawn
    assert all(info["TimeLimit.truncated"] is False and 1 <= info["episode"]["l"] <= 3 for info in ends)
    assert vec.get_attr("config", indices=[0])[0] == ref.get_attr("config", indices=[0])[0]
    assert vec.get_attr("np_random_seed") == [3, 4, 5]  # the members' seeds (the batched env refused the name)


class _Capture(KVWriter):
    """An SB3 logger output format that keeps what is dumped."""

    def __init__(self) -> None:
        self.rows = []

    def write(self, key_values, key_excluded, step=0):
        self.rows.append(dict(key_values))

    def close(self):
        pass


def _ppo(vec_env):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    torch.set_num_threads(1)
    cfg = T.TrainConfig(env_id=T.ENV_ID, n_envs=2, max_trials=4, seed=0, vec_env=vec_env,
                        env_kwargs=dict(NOISY, q_filter="none"))
    venv = T.make_vec(cfg)
    hp = T.hyperparams("ppo", {"n_steps": 32, "batch_size": 32, "n_epochs": 2})
    model = PPO("MlpPolicy", venv, seed=cfg.seed, device="cpu", verbose=0, **hp)
    capture = _Capture()
    model.set_logger(Logger(folder=None, output_formats=[capture]))
    model.learn(256)
    venv.close()
    return model, capture.rows


def test_ppo_learns_on_it_like_on_dummy():
    """PPO with pdilc_gym.agents.train's settings: it runs, logs ep_rew_mean, and learns exactly what it learns on DummyVecEnv."""
    model, rows = _ppo("batched")
    assert model.num_timesteps == 256
    assert rows and all("rollout/ep_rew_mean" in r and r["rollout/ep_len_mean"] == 4 for r in rows)
    ref_model, ref_rows = _ppo("dummy")
    assert [r["rollout/ep_rew_mean"] for r in rows] == [r["rollout/ep_rew_mean"] for r in ref_rows]
    params, ref_params = model.policy.state_dict(), ref_model.policy.state_dict()
    assert all(np.array_equal(params[k].numpy(), ref_params[k].numpy()) for k in params)


def test_end_of_run_flag_equals_the_wrapper_and_the_env_option():
    """end_of_run_termination=True on a truncating env == DummyVecEnv of EndOfRunTermination == the env option."""
    n, seed = 2, 4
    kw = dict(KW, max_trials=3)
    actions = _actions(np.random.default_rng(3), 7, n, 6)
    vec = BatchedPDILCVecEnv(n, seed=seed, end_of_run_termination=True, **kw)
    ref = DummyVecEnv([lambda: Monitor(T.EndOfRunTermination(gym.make("PDILCStage-v0", **kw))) for _ in range(n)])
    ref.seed(seed)
    assert vec.env_is_wrapped(T.EndOfRunTermination) == ref.env_is_wrapped(T.EndOfRunTermination) == [True] * n
    _compare_reset(vec, ref)
    steps = _compare_steps(vec, ref, actions)
    opt = BatchedPDILCVecEnv(n, seed=seed, **dict(kw, end_of_run="terminate"))
    opt.reset()
    for a, (d, infos) in zip(actions, steps):
        _, _, d_o, i_o = opt.step(a)
        assert d_o.tolist() == d.tolist()
        assert [i["TimeLimit.truncated"] for i in i_o] == [i["TimeLimit.truncated"] for i in infos] == [False] * n


def test_member_api():
    venv = BatchedPDILCVecEnv(3, seed=0, max_trials=2, contour=SHORT, q_filter="none", render_mode="rgb_array")
    single = gym.make("PDILCStage-v0", max_trials=2, contour=SHORT, q_filter="none").unwrapped
    gains = paper_gains("sector", "pdilc")
    actions = venv.env_method("gains_to_action", gains)
    assert len(actions) == 3 and all(np.array_equal(a, single.gains_to_action(gains)) for a in actions)
    assert venv.env_method("action_to_gains", actions[0], indices=1) == [gains]
    assert venv.get_attr("gain_names", indices=0) == [single.gain_names]
    assert venv.get_attr("observation_names")[2] == single.observation_names
    assert venv.has_attr("np_random") and not venv.has_attr("no_such_thing")
    for name in MEMBER_ATTRIBUTES:
        assert len(venv.get_attr(name)) == 3
    spec = venv.get_attr("spec", indices=0)[0]  # a member's spec builds the member's env (DummyVecEnv's have one)
    made = gym.make(spec).unwrapped.config
    assert spec.id == "PDILCStage-v0" and spec.max_episode_steps == 2 and made.contour_label == venv.config.contour_label
    assert {**made.to_kwargs(), "contour": None} == {**venv.config.to_kwargs(), "contour": None}
    venv.reset()
    obs, _, _, _ = venv.step(np.stack(actions))
    assert [len(c) for c in venv.get_attr("learning_curve_um")] == [2, 2, 2]
    assert venv.env_method("trajectory", indices=[2])[0]["position_mm"].shape == (2, SHORT.n_samples)
    frames = venv.get_images()
    assert len(frames) == 3 and frames[0].dtype == np.uint8 and venv.render().ndim == 3
    # np_random is per member and settable: a reseeded member restarts like a single env
    venv.set_attr("np_random", np.random.default_rng(0), indices=[1])
    assert venv.get_attr("np_random", indices=1)[0] is not venv.get_attr("np_random", indices=0)[0]
    venv.set_attr("note", "x", indices=[0])  # unknown names are stored per member, as DummyVecEnv does
    assert venv.get_attr("note", indices=0) == ["x"]
    with pytest.raises(AttributeError, match="cannot be set"):
        venv.set_attr("config", None)
    with pytest.raises(AttributeError, match="supports env_method of gains_to_action"):
        venv.env_method("reset")
    with pytest.raises(AttributeError, match="no attribute 'bogus'"):
        venv.get_attr("bogus")
    with pytest.raises(ValueError, match="actions must have shape"):
        venv.step(np.zeros((2, 6), dtype=np.float32))


def test_batched_vec_env_pickles_and_continues_identically():
    """SB3's batched VecEnv: unpickling recursed in its member views' __getattr__ (as the Gymnasium vector env)."""
    import copy
    import pickle

    venv = BatchedPDILCVecEnv(3, seed=2, contour=SHORT, max_trials=3, **NOISY)
    venv.reset()
    actions = np.random.default_rng(1).uniform(-1, 1, (5, 3, *venv.action_space.shape)).astype(np.float32)
    venv.step(actions[0])
    copies = [pickle.loads(pickle.dumps(venv)), copy.deepcopy(venv)]
    def untimed(out):  # the Monitor's episode record holds its wall-clock time "t"
        for info in out[3]:
            info.get("episode", {}).pop("t", None)
        return out

    for a in actions[1:]:
        out = untimed(venv.step(a))
        for c in copies:
            for x, y in zip(out, untimed(c.step(a)), strict=True):
                assert_same(x, y)


def test_reset_options_are_checked_before_any_member_is_reseeded():
    """SB3's batched env read set_options' options with dict(): a str raised "dictionary update sequence element
    #0 has length 1", an int "'int' object is not iterable" (the Gymnasium vector env's twin was mended before)."""
    venv, fresh = BatchedPDILCVecEnv(2, max_trials=2, contour="random:arcs"), BatchedPDILCVecEnv(2, max_trials=2,
                                                                                                  contour="random:arcs")
    venv.seed(3)
    for options, error, message in (("contour", TypeError, r"reset options must be a dict \(keys: contour, plant\), got str"),
                                    ([1, 2], TypeError, "got int"),
                                    ({"foo": 1}, ValueError, r"unknown reset option\(s\) \['foo'\]; valid: contour, plant")):
        venv.set_options(options)
        with pytest.raises(error, match=message):
            venv.reset()
    venv.set_options(None)
    fresh.seed(3)
    np.testing.assert_array_equal(venv.reset(), fresh.reset())  # the pending seeds were kept, nothing drawn
