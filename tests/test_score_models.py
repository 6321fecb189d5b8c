"""Model files in the scorer: rl-zoo layout with vecnormalize.pkl, read without running code, unique labels."""

import pickle

import gymnasium as gym
import numpy as np
import pytest

import pdilc_gym  # noqa: F401
from pdilc_gym.baselines import models as M
from pdilc_gym.baselines import policies as P
from pdilc_gym.baselines import score as S

sb3 = pytest.importorskip("stable_baselines3")
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize  # noqa: E402

ENV_ID = "PDILCStage-v0"


def _env(**kw):
    return gym.make(ENV_ID, contour="parabola", law="tdilc", max_trials=2, **kw)


def _zoo_model(root, run: int, with_stats: bool = True, steps: int = 6):
    """rl-zoo's layout: <root>/ppo/<env>_<run>/<env>.zip and <root>/ppo/<env>_<run>/<env>/vecnormalize.pkl."""
    folder = root / "ppo" / f"{ENV_ID}_{run}"
    (folder / ENV_ID).mkdir(parents=True)
    venv = VecNormalize(DummyVecEnv([_env]), norm_obs=True, norm_reward=True, clip_obs=5.0)
    venv.seed(run)
    venv.reset()
    for _ in range(steps):  # move the running statistics away from mean 0, var 1
        venv.step(np.array([venv.action_space.sample()]))
    model = sb3.PPO("MlpPolicy", venv, n_steps=8, batch_size=8, seed=run, device="cpu")
    model.save(folder / f"{ENV_ID}.zip")
    if with_stats:
        venv.save(str(folder / ENV_ID / "vecnormalize.pkl"))
    return folder / f"{ENV_ID}.zip", venv


def test_zoo_vecnormalize_is_found_read_without_unpickling_and_applied(tmp_path):
    path, venv = _zoo_model(tmp_path, 1)
    assert M.find_vecnormalize(path) == path.parent / ENV_ID / "vecnormalize.pkl"
    stats = M.load_vecnormalize_stats(M.find_vecnormalize(path))
    np.testing.assert_array_equal(stats.mean, venv.obs_rms.mean)
    np.testing.assert_array_equal(stats.var, venv.obs_rms.var)
    assert stats.clip_obs == 5.0 and stats.epsilon == venv.epsilon
    assert not np.allclose(stats.mean, 0.0)  # the test means something: the statistics moved

    env = _env()
    pol = P.make_policy(str(path), env)
    assert pol.vecnormalize is not None
    venv.training = False
    obs, _ = env.reset(seed=3)
    for _ in range(2):
        np.testing.assert_allclose(pol.vecnormalize.normalize(obs), venv.normalize_obs(obs), rtol=1e-6, atol=1e-6)
        action, _ = pol.predict(obs)
        expected, _ = pol.model.predict(venv.normalize_obs(obs).astype(np.float32), deterministic=True)
        np.testing.assert_allclose(action, expected, rtol=1e-6, atol=1e-6)
        raw, _ = pol.model.predict(obs, deterministic=True)
        assert not np.allclose(raw, action)  # and the normalisation changes the actions
        obs, *_ = env.step(action)


def test_a_model_without_statistics_is_scored_as_before(tmp_path):
    path, _ = _zoo_model(tmp_path, 2, with_stats=False)
    pol = P.make_policy(str(path), _env())
    assert pol.vecnormalize is None


class _Payload:
    def __init__(self, target):
        self.target = target

    def __reduce__(self):
        return (exec, (f"open({self.target!r}, 'w').write('pwned')",))


def test_a_pickle_that_would_run_code_is_refused_and_not_run(tmp_path):
    path, _ = _zoo_model(tmp_path, 3)
    target = tmp_path / "pwned.txt"
    (path.parent / ENV_ID / "vecnormalize.pkl").write_bytes(pickle.dumps({"obs_rms": _Payload(str(target))}))
    with pytest.raises(M.UnsafeFileError, match="--trust-model") as exc:
        P.make_policy(str(path), _env())
    assert "builtins.exec" in str(exc.value)
    assert not target.exists()  # the default path did not run it
    with pytest.raises(M.UnsafeFileError, match="--trust-model"):  # the scorer's load before any run refuses it
        S.score([str(path)], ["parabola"], ["tdilc"], seeds=[0], trials=1, reference=False)
    assert not target.exists()


def test_trust_model_reads_a_file_with_plain_pickle(tmp_path):
    path, venv = _zoo_model(tmp_path, 4)
    stats = M.load_vecnormalize_stats(M.find_vecnormalize(path), trust=True)
    np.testing.assert_array_equal(stats.mean, venv.obs_rms.mean)


def test_an_unreadable_statistics_file_is_refused_not_ignored(tmp_path):
    path, _ = _zoo_model(tmp_path, 5)
    (path.parent / ENV_ID / "vecnormalize.pkl").write_bytes(b"not a pickle")
    with pytest.raises(ValueError, match="cannot read the VecNormalize statistics"):
        P.make_policy(str(path), _env())


def test_zoo_models_get_unique_labels_in_rows_and_legends(tmp_path):
    a, _ = _zoo_model(tmp_path, 1)
    b, _ = _zoo_model(tmp_path, 2, with_stats=False)
    labels = S.policy_labels([str(a), str(b), "pid-only"])
    assert labels == {str(a): f"{ENV_ID}_1/{ENV_ID}.zip", str(b): f"{ENV_ID}_2/{ENV_ID}.zip", "pid-only": "pid-only"}
    doc = S.score([str(a), str(b)], ["parabola"], ["tdilc"], seeds=[0], trials=1, reference=False)
    assert [r["status"] for r in doc["records"]] == ["ok", "ok"]
    md = S.render_markdown(doc, {}, [])
    rows = [line for line in md.splitlines() if line.startswith(f"| {ENV_ID}_")]
    assert sorted(r.split(" | ")[0] for r in rows) == [f"| {ENV_ID}_1/{ENV_ID}.zip", f"| {ENV_ID}_2/{ENV_ID}.zip"]


def test_the_rms_legend_has_one_entry_per_model(tmp_path, monkeypatch):
    a, _ = _zoo_model(tmp_path, 1)
    b, _ = _zoo_model(tmp_path, 2, with_stats=False)
    doc = S.score([str(a), str(b)], ["parabola"], ["tdilc"], seeds=[0], trials=1, reference=False)
    seen = {}
    from pdilc_gym.baselines.score import plots

    real = plots.figure

    def spy(*args, **kwargs):
        fig = real(*args, **kwargs)
        seen["fig"] = fig
        return fig

    monkeypatch.setattr(plots, "figure", spy)
    plots.plot_rms(doc, "parabola")
    texts = [t.get_text() for leg in seen["fig"].legends for t in leg.get_texts()]
    assert sorted(texts) == [f"{ENV_ID}_1/{ENV_ID}.zip", f"{ENV_ID}_2/{ENV_ID}.zip"]
