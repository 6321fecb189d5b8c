"""Baseline policies (pdilc_gym.baselines.policies) and the tuned-gain data (pdilc_gym.baselines.tune)."""

import json

import gymnasium as gym
import numpy as np
import pytest

import pdilc_gym  # noqa: F401  (registers the envs)
from pdilc_gym.baselines import policies as P
from pdilc_gym.baselines import tune
from pdilc_gym.ilc import run_ilc
from pdilc_gym.laws import LAWS, gain_names, paper_gains

#: Tolerance against values STORED in the data files: they were computed on another CPU, and the LAPACK/BLAS
#: kernels (the plant discretisation, the Q operators) round differently across CPUs, by up to about 2e-8
#: relative over a 20-trial run (measured here against the files of 914b754). More is a change of the physics.
STORED_RTOL = 1e-7


def _env(contour="parabola", law="pdilc", max_trials=4, **kw):
    return gym.make("PDILCStage-v0", contour=contour, law=law, max_trials=max_trials, **kw)


def _rollout(policy, env, seed=0):
    obs, info = env.reset(seed=seed)
    rms, gains = [info["contour_rms_um"]], []
    done = False
    while not done:
        action, _ = policy.predict(obs, state=None, episode_start=None, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        rms.append(info["contour_rms_um"])
        gains.append(info["gains"])
        done = terminated or truncated
    return np.array(rms), gains


# ---------------------------------------------------------------------------- registry
def test_registry_and_supported_laws():
    assert P.BASELINES[:6] == ("pid-only", "paper-pdilc", "paper-ccilc", "paper-tdilc", "tuned-fixed", "schedule")
    assert P.supported_laws("paper-pdilc") == ("pdilc",)
    assert P.supported_laws("paper-ccilc") == ("ccilc",)
    assert P.supported_laws("paper-tdilc") == ("tdilc",)
    for name in ("pid-only", "tuned-fixed", "schedule"):
        assert P.supported_laws(name) == LAWS
    assert P.supported_laws("agent.zip") == LAWS


def test_unknown_policy_lists_valid_names():
    env = _env()
    with pytest.raises(ValueError, match="unknown policy 'nope'; valid: pid-only, paper-pdilc") as exc:
        P.make_policy("nope", env)
    for name in P.BASELINES:
        assert name in str(exc.value)
    with pytest.raises(ValueError, match="unknown policy"):
        P.supported_laws("nope")


def test_law_mismatch_is_unsupported():
    with pytest.raises(P.UnsupportedLawError, match="supports law"):
        P.make_policy("paper-ccilc", _env(law="pdilc"))


# ---------------------------------------------------------------------------- gains and actions
def test_pid_only_is_exactly_zero_gains_and_a_flat_curve():
    for law in LAWS:
        env = _env(law=law)
        pol = P.make_policy("pid-only", env)
        obs, _ = env.reset(seed=0)
        action, _ = pol.predict(obs)
        assert action.dtype == np.float32 and np.all(action == -1.0)
        assert env.unwrapped.action_to_gains(action) == {n: 0.0 for n in gain_names(law)}
        rms, gains = _rollout(pol, env)
        assert np.all(rms == rms[0]), law
        assert all(all(v == 0.0 for v in g.values()) for g in gains)


@pytest.mark.parametrize("name,law", [("paper-pdilc", "pdilc"), ("paper-ccilc", "ccilc"), ("paper-tdilc", "tdilc")])
@pytest.mark.parametrize("contour", ["sector", "parabola"])
def test_paper_policies_apply_table1_exactly(name, law, contour):
    env = _env(contour=contour, law=law, max_trials=1)
    pol = P.make_policy(name, env)
    obs, _ = env.reset(seed=0)
    action, _ = pol.predict(obs)
    assert env.unwrapped.action_to_gains(action) == paper_gains(contour, law)


def test_paper_gains_for_a_user_contour_are_the_sectors(tmp_path):
    env = _env(contour="line", law="ccilc", max_trials=1)
    pol = P.make_policy("paper-ccilc", env)
    obs, _ = env.reset(seed=0)
    assert env.unwrapped.action_to_gains(pol.predict(obs)[0]) == paper_gains("sector", "ccilc")


@pytest.mark.parametrize("contour", ["sector", "parabola"])
def test_paper_pdilc_through_the_env_reproduces_the_core(contour):
    env = _env(contour=contour, law="pdilc", max_trials=20)
    rms, _ = _rollout(P.make_policy("paper-pdilc", env), env, seed=3)
    core = run_ilc(contour, "pdilc", "paper", trials=20).contour_rms_um
    np.testing.assert_allclose(rms, core, rtol=1e-12, atol=0)


def test_schedule_follows_the_table_and_reads_the_trial_from_the_observation():
    env = _env(law="ccilc", max_trials=15)
    pol = P.make_policy("schedule", env)
    _, gains = _rollout(pol, env)
    assert len(gains) == 15
    for trial, g in enumerate(gains, start=1):
        phase = [p for first, p in P.SCHEDULE if trial >= first][-1]
        assert g["kp_x"] == pytest.approx(phase["kp"], abs=1e-6)
        assert g["kp_y"] == pytest.approx(phase["kp"], abs=1e-6)
        assert g["ki_x"] == pytest.approx(phase["ki"], abs=1e-6)
        assert g["kp_c"] == pytest.approx(phase["kp_c"], abs=1e-6)
    kps = [g["kp_x"] for g in gains]
    assert kps[0] > kps[6] > kps[-1]  # high early, lower later


def test_predict_has_the_sb3_signature():
    env = _env(law="tdilc", max_trials=3)
    pol = P.make_policy("schedule", env)
    obs, _ = env.reset(seed=0)
    a1, s1 = pol.predict(obs)
    a2, s2 = pol.predict(obs, None, None, True)
    a3, s3 = pol.predict(observation=obs, state="h", episode_start=np.array([True]), deterministic=False)
    assert s1 is None and s2 is None and s3 == "h"
    assert a1.shape == env.action_space.shape and env.action_space.contains(a1)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(a1, a3)
    batch = np.stack([obs, obs, obs])
    ab, _ = pol.predict(batch)
    assert ab.shape == (3,) + env.action_space.shape
    with pytest.raises(ValueError, match="observation must have shape"):
        pol.predict(np.zeros((1, 1, 3)))


def test_policies_do_not_read_env_state():
    # the same observation gives the same action whatever the env did meanwhile
    env = _env(law="pdilc", max_trials=10)
    pol = P.make_policy("schedule", env)
    obs, _ = env.reset(seed=0)
    first, _ = pol.predict(obs)
    for _ in range(8):
        env.step(first)
    again, _ = pol.predict(obs)
    np.testing.assert_array_equal(first, again)


# ---------------------------------------------------------------------------- tuned gains
def test_tuned_gains_file_is_complete_and_documented():
    doc = P.load_tuned_gains()
    assert doc["command"] == tune.COMMAND
    m = doc["method"]
    assert m["n_trials_per_combination"] >= 60 and isinstance(m["seed"], int)
    assert m["trials"] == 20 and "TPESampler" in m["sampler"]
    assert isinstance(doc["package_version"], str)
    for contour in ("sector", "parabola"):
        for law in LAWS:
            e = doc["results"][contour][law]
            assert set(e["gains"]) == set(gain_names(law))
            for name, value in e["gains"].items():
                lo, hi = tune.SEARCH_SPACE[name]
                assert lo <= value <= hi
            assert e["final_rms_um"] <= e["paper_final_rms_um"]  # the paper's gains were the first candidate


def test_tuned_fixed_applies_the_stored_gains_and_reproduces_the_objective():
    doc = P.load_tuned_gains()
    env = _env(contour="parabola", law="ccilc", max_trials=20)
    pol = P.make_policy("tuned-fixed", env)
    rms, gains = _rollout(pol, env)
    stored = doc["results"]["parabola"]["ccilc"]
    assert gains[0] == pytest.approx(stored["gains"], abs=1e-12)
    assert rms[-1] == pytest.approx(stored["final_rms_um"], rel=STORED_RTOL)


@pytest.mark.tune
def test_tune_objective_and_a_tiny_search(tmp_path):
    value, curve = tune.objective("parabola", "pdilc", paper_gains("parabola", "pdilc"), trials=3)
    np.testing.assert_allclose(curve, run_ilc("parabola", "pdilc", "paper", 3).contour_rms_um)
    out = tmp_path / "g.json"
    assert tune.main(["--out", str(out), "--n-trials", "2", "--contours", "parabola", "--laws", "tdilc"]) == 0
    doc = json.loads(out.read_text())
    assert doc["method"]["n_trials_per_combination"] == 2 and "parabola" in doc["results"]
    assert not list(tmp_path.glob("*.tmp"))


@pytest.mark.parametrize("argv, message", [
    (["--seed", "-1"], "error: --seed must be from 0 to 4294967295 (2**32 - 1), got -1"),
    (["--seed", str(2**32)], "error: --seed must be from 0 to 4294967295 (2**32 - 1), got 4294967296"),
    (["--n-trials", "0"], "error: --n-trials must be at least 1"),
])
def test_tune_refuses_bad_seed_and_trials_before_any_work(argv, message, tmp_path, monkeypatch, capsys):
    def boom(*a, **k):
        raise AssertionError("a search started before the arguments were checked")
    monkeypatch.setattr(tune, "search", boom)
    out = tmp_path / "g.json"
    assert tune.main(["--out", str(out), *argv]) == 2
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [message] and captured.out == ""
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_tune_out_must_be_a_file_path(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(tune, "search", lambda *a, **k: pytest.fail("a search started before --out was checked"))
    (tmp_path / "f").write_text("x")
    for out, message in ((tmp_path, f"error: --out {str(tmp_path)!r} is a directory; give the path of the JSON file "
                                    f"to write, e.g. {str(tmp_path / 'tuned.json')!r}"),
                         (tmp_path / "f" / "g.json", f"error: --out {str(tmp_path / 'f' / 'g.json')!r} is under the file "
                                                    f"{str(tmp_path / 'f')!r}, not in a directory")):
        assert tune.main(["--out", str(out), "--n-trials", "2"]) == 2
        assert capsys.readouterr().err.splitlines() == [message]
    deeper = tmp_path / "f" / "sub" / "g.json"  # two levels under the file: the folder check, naming the option
    assert tune.main(["--out", str(deeper), "--n-trials", "2"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"error: output directory {str(deeper.parent)!r} (--out (its folder)) is under the file {str(tmp_path / 'f')!r}"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]


# ---------------------------------------------------------------------------- trained models
def test_sb3_models_are_policies(tmp_path):
    sb3 = pytest.importorskip("stable_baselines3")
    env = _env(law="pdilc", max_trials=2)
    ppo = sb3.PPO("MlpPolicy", env, n_steps=8, batch_size=8, seed=0, device="cpu")
    ppo.save(tmp_path / "ppo_agent.zip")
    sac = sb3.SAC("MlpPolicy", env, buffer_size=10, learning_starts=1, seed=0, device="cpu")
    sac.save(tmp_path / "sac_agent.zip")
    assert P.detect_sb3_algo(tmp_path / "ppo_agent.zip") == "ppo"
    assert P.detect_sb3_algo(tmp_path / "sac_agent.zip") == "sac"
    for file in ("ppo_agent.zip", "sac_agent.zip"):
        name = str(tmp_path / file)
        assert P.is_model_path(name)
        pol = P.make_policy(name, env)
        obs, _ = env.reset(seed=0)
        action, _ = pol.predict(obs, deterministic=True)
        assert env.action_space.contains(np.asarray(action, dtype=np.float32))
    assert P.model_action_shape(str(tmp_path / "ppo_agent.zip")) == (6,)
    assert P.model_laws(str(tmp_path / "sac_agent.zip")) == ("pdilc", "tdilc")
    with pytest.raises(ValueError, match="acts in a space of shape"):
        P.make_policy(str(tmp_path / "ppo_agent.zip"), _env(law="ccilc"))
