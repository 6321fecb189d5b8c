"""A model loaded safely to be trained on (``attach_env=True``: ``agents.train --trained-agent``) keeps the
schedules, action noise and ``train_freq`` it was saved with, rebuilt without unpickling; one the safe loader
cannot rebuild is refused for training (prediction still loads it)."""

import base64
import pickle

import gymnasium as gym
import numpy as np
import pytest

import pdilc_gym  # noqa: F401
from pdilc_gym.baselines import model_entries as E
from pdilc_gym.baselines import model_loading as L

pytestmark = pytest.mark.rl
sb3 = pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")
from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise  # noqa: E402
from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit  # noqa: E402
from stable_baselines3.common.utils import LinearSchedule  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402


def _env():
    return gym.make("PDILCStage-v0", contour="parabola", law="pdilc", max_trials=2)


def _venv(n=1):
    return DummyVecEnv([_env] * n)


@pytest.fixture
def no_unpickling(monkeypatch):
    import cloudpickle

    def refuse(*args, **kwargs):
        raise AssertionError("unpickled")

    monkeypatch.setattr(cloudpickle, "loads", refuse)  # what SB3 unpickles with


def _saved(tmp_path, algo, n_envs=1, **kw):
    model = getattr(sb3, algo.upper())("MlpPolicy", _venv(n_envs), seed=0, device="cpu", **kw)
    model.learn(8)
    path = tmp_path / f"{algo}.zip"
    model.save(path)
    return model, path


def test_linear_schedules_are_rebuilt_for_training(tmp_path, no_unpickling):
    orig, path = _saved(tmp_path, "ppo", n_steps=8, batch_size=8, n_epochs=1,
                        learning_rate=LinearSchedule(3e-4, 0.0, 1.0), clip_range=LinearSchedule(0.3, 0.1, 0.5))
    model = L.load_sb3_model(path, _venv(2), attach_env=True)
    for p in (1.0, 0.75, 0.5, 0.25, 0.0):
        assert model.lr_schedule(p) == orig.lr_schedule(p)
        assert model.clip_range(p) == orig.clip_range(p)
    assert model.clip_range(0.75) == pytest.approx(0.2) and model.lr_schedule(0.5) == pytest.approx(1.5e-4)
    before = torch.nn.utils.parameters_to_vector(model.policy.parameters()).detach().clone()
    model.learn(64)  # trains on: the first update at progress 0.75 (lr 2.25e-4), not at a stand-in 0
    assert not torch.equal(torch.nn.utils.parameters_to_vector(model.policy.parameters()), before)


def test_action_noise_and_train_freq_are_rebuilt_for_training(tmp_path, no_unpickling):
    base = dict(learning_starts=2, batch_size=8, buffer_size=32)
    (tmp_path / "a").mkdir()
    _, bare = _saved(tmp_path / "a", "td3", action_noise=NormalActionNoise(np.zeros(6), 0.2 * np.ones(6)),
                     train_freq=(4, "step"), **base)
    model = L.load_sb3_model(bare, _venv(), attach_env=True)
    assert isinstance(model.action_noise, NormalActionNoise) and repr(model.action_noise) == repr(
        NormalActionNoise(np.zeros(6), 0.2 * np.ones(6)))
    assert model.train_freq == TrainFreq(4, TrainFrequencyUnit.STEP)
    predict = L.load_sb3_model(bare, _venv())  # prediction keeps its placeholders
    assert predict.action_noise is None and predict.train_freq == TrainFreq(1, TrainFrequencyUnit.STEP)

    (tmp_path / "b").mkdir()  # trained on 2 envs: a VectorizedActionNoise, vectorised again for 3
    _, vec = _saved(tmp_path / "b", "td3", n_envs=2, action_noise=NormalActionNoise(np.zeros(6), 0.1 * np.ones(6)), **base)
    model = L.load_sb3_model(vec, _venv(3), attach_env=True)
    assert repr(model.action_noise) == repr(NormalActionNoise(np.zeros(6), 0.1 * np.ones(6)))
    model.learn(6)
    assert len(model.action_noise.noises) == 3

    (tmp_path / "c").mkdir()
    ou = OrnsteinUhlenbeckActionNoise(np.zeros(6), 0.3 * np.ones(6), theta=0.25, dt=0.02)
    _, ou_path = _saved(tmp_path / "c", "sac", action_noise=ou, train_freq=(2, "episode"), **base)
    model = L.load_sb3_model(ou_path, _venv(), attach_env=True)
    got = model.action_noise
    assert isinstance(got, OrnsteinUhlenbeckActionNoise) and (got._theta, got._dt) == (0.25, 0.02)
    np.testing.assert_array_equal(got._sigma, 0.3 * np.ones(6))
    assert model.train_freq == TrainFreq(2, TrainFrequencyUnit.EPISODE)


def test_entries_the_safe_loader_cannot_rebuild_are_refused_for_training_only(tmp_path, no_unpickling):
    base = dict(learning_starts=2, batch_size=8, buffer_size=32)
    _, closure = _saved(tmp_path, "sac", learning_rate=lambda p: 1e-3 * p, **base)  # rl-zoo's lin_<x> is one
    with pytest.raises(L.UnsafeFileError, match="its (learning_rate|lr_schedule) .* cannot be rebuilt"):
        L.load_sb3_model(closure, _venv(), attach_env=True)
    assert L.load_sb3_model(closure, _venv()).predict(np.zeros(25, dtype=np.float32))[0].shape == (6,)

    (tmp_path / "ou").mkdir()  # a vectorised OU noise: its repr hides theta and dt
    _, ou = _saved(tmp_path / "ou", "td3", n_envs=2, action_noise=OrnsteinUhlenbeckActionNoise(np.zeros(6), np.ones(6)),
                   **base)
    with pytest.raises(L.UnsafeFileError, match="its action_noise .*OrnsteinUhlenbeck.* cannot be rebuilt"):
        L.load_sb3_model(ou, _venv(2), attach_env=True)


class _Payload:
    def __reduce__(self):
        return (print, ("pwned",))


def _entry(obj):
    return {":serialized:": base64.b64encode(pickle.dumps(obj)).decode()}


def test_train_freq_is_read_from_exactly_sb3s_pickle():
    assert E.train_freq_from(_entry(TrainFreq(3, TrainFrequencyUnit.EPISODE))) == (3, "episode")
    assert E.train_freq_from(_entry(TrainFreq(1000, TrainFrequencyUnit.STEP))) == (1000, "step")
    for other in (_Payload(), (3, "step"), [TrainFreq(3, TrainFrequencyUnit.STEP)], 3):
        assert E.train_freq_from(_entry(other)) is E.UNKNOWN
    assert E.train_freq_from({":serialized:": "not base64!"}) is E.UNKNOWN


def test_schedules_shown_in_the_json():
    lin = E.schedule_from({"value_schedule": "FloatSchedule(LinearSchedule(start=1.0, end=0.5, end_fraction=0.5))"})
    assert (lin(1.0), lin(0.75), lin(0.4)) == (1.0, 0.75, 0.5)
    assert E.schedule_from({"value_schedule": "ConstantSchedule(val=0.0007)"})(0.3) == 0.0007
    assert E.schedule_from({"start": 2.0, "end": 0.0, "end_fraction": 1.0})(0.5) == 1.0
    for text in ("MySchedule(LinearSchedule(start=1.0, end=0.5, end_fraction=0.5))", "<function <lambda>>", None):
        assert E.schedule_from({"value_schedule": text}) is E.UNKNOWN


def test_ars_fine_tuning_searches_around_the_loaded_weights(tmp_path):
    pytest.importorskip("sb3_contrib")
    from sb3_contrib import ARS

    from pdilc_gym.agents.finetune import load_trained_agent

    model = ARS("LinearPolicy", _venv(), n_delta=2, seed=0, device="cpu")
    model.learn(8)
    path = tmp_path / "ars.zip"
    model.save(path)
    saved = torch.nn.utils.parameters_to_vector(model.policy.parameters()).detach()
    assert saved.abs().sum() > 0  # ARS starts from zeros: the learning moved them
    loaded, _, _ = load_trained_agent(path, "ars", 0, _venv(), None, {})
    torch.testing.assert_close(loaded.weights, saved, rtol=0, atol=0)
