"""Model zips are loaded without unpickling anything: a pickle that would write a file is not run,
the safe load in a fresh process acts bit for bit like the trained model, mismatched spaces are
refused before any episode, and the scorer uses the safe path by default."""

import base64
import io
import json
import pathlib
import pickle
import subprocess
import sys
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import pdilc_gym  # noqa: F401
from pdilc_gym.baselines import model_loading as L
from pdilc_gym.baselines import models as M
from pdilc_gym.baselines import score as S

pytestmark = pytest.mark.rl
sb3 = pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize  # noqa: E402

ENV_ID = "PDILCStage-v0"
ROOT = pathlib.Path(__file__).resolve().parents[1]


def _env(**kw):
    kw = {"contour": "parabola", "law": "pdilc", "max_trials": 2, **kw}
    return gym.make(ENV_ID, **kw)


class _WriteFile:
    """A pickle payload: unpickling it writes ``marker`` (a live payload, without os.system)."""

    def __init__(self, marker):
        self.marker = pathlib.Path(marker)

    def __reduce__(self):
        return (pathlib.Path.write_text, (self.marker, "pwned"))


def _payload(marker) -> dict:
    return {":serialized:": base64.b64encode(pickle.dumps(_WriteFile(marker))).decode()}


def _rewrite(src, dst, data=None, files=None):
    """A copy of the zip ``src`` with its ``data`` JSON changed by ``data(dict)`` and members replaced by ``files``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            blob = zin.read(item.filename)
            if item.filename == "data" and data is not None:
                doc = json.loads(blob)
                data(doc)
                blob = json.dumps(doc).encode()
            if files and item.filename in files:
                blob = files[item.filename]
            zout.writestr(item, blob)
    return dst


def _observations(env, n=6, seed=0):
    """Real observations of the env (reset + steps) and samples of its observation space."""
    obs, _ = env.reset(seed=seed)
    out = [obs]
    env.action_space.seed(seed)
    env.observation_space.seed(seed)
    for _ in range(2):
        obs, *_ = env.step(env.action_space.sample())
        out.append(obs)
    out += [env.observation_space.sample() for _ in range(n - len(out))]
    return np.stack(out).astype(np.float32)


@pytest.fixture(scope="module")
def ppo_zip(tmp_path_factory):
    """A tiny trained PPO model (8 steps) on the 6-action pdilc env, and its actions on fixed observations."""
    folder = tmp_path_factory.mktemp("ppo")
    env = _env()
    model = sb3.PPO("MlpPolicy", env, n_steps=8, batch_size=8, n_epochs=1, seed=0, device="cpu")
    model.learn(8)
    model.save(folder / "model.zip")
    obs = _observations(_env())
    return folder / "model.zip", obs, model.predict(obs, deterministic=True)[0]


# ---------------------------------------------------------------------------- crafted pickles
def test_a_payload_in_a_replaced_entry_is_never_run_but_live_under_trust(ppo_zip, tmp_path):
    path, obs, actions = ppo_zip
    marker = tmp_path / "pwned.txt"
    bad = _rewrite(path, tmp_path / "bad.zip", data=lambda d: d["observation_space"].update(_payload(marker)))
    model = L.load_sb3_model(bad, _env())  # the entry is replaced by the env's space: loads, runs nothing
    assert not marker.exists()
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], actions)
    with pytest.raises(Exception):  # noqa: B017 - SB3 breaks on the payload's return value, after running it
        L.load_sb3_model(bad, _env(), trust=True)
    assert marker.read_text() == "pwned"  # the payload is live: the trusted load ran it


def test_a_payload_as_policy_class_is_refused_and_not_run(ppo_zip, tmp_path):
    path, _, _ = ppo_zip
    marker = tmp_path / "pwned.txt"
    bad = _rewrite(path, tmp_path / "bad.zip", data=lambda d: d["policy_class"].update(_payload(marker)))
    with pytest.raises(M.UnsafeFileError, match="--trust-model") as exc:
        L.load_sb3_model(bad, _env())
    assert "policy class (not a plain class reference)" in str(exc.value)
    assert not marker.exists()


def test_a_payload_under_an_unknown_key_is_refused_and_not_run(ppo_zip, tmp_path):
    path, _, _ = ppo_zip
    marker = tmp_path / "pwned.txt"
    entry = {":type:": "<class 'function'>", **_payload(marker)}
    bad = _rewrite(path, tmp_path / "bad.zip", data=lambda d: d.update(my_callback=entry))
    with pytest.raises(M.UnsafeFileError, match="--trust-model") as exc:
        M.SB3Policy(str(bad), _env())
    assert "'my_callback'" in str(exc.value) and "only be rebuilt by unpickling" in str(exc.value)
    assert not marker.exists()
    L.load_sb3_model(bad, _env(), trust=True)  # SB3's full load accepts the file ...
    assert marker.read_text() == "pwned"  # ... and runs the payload


def test_another_policy_class_is_refused(ppo_zip, tmp_path):
    from stable_baselines3.common.policies import ActorCriticCnnPolicy

    path, _, _ = ppo_zip
    cnn = base64.b64encode(pickle.dumps(ActorCriticCnnPolicy)).decode()
    bad = _rewrite(path, tmp_path / "cnn.zip", data=lambda d: d["policy_class"].update({":serialized:": cnn}))
    assert L.pickled_global(json.loads(zipfile.ZipFile(bad).read("data"))["policy_class"]) == (
        "stable_baselines3.common.policies", "ActorCriticCnnPolicy")
    with pytest.raises(M.UnsafeFileError, match=r"ActorCriticCnnPolicy\) is not the PPO MlpPolicy"):
        L.load_sb3_model(bad, _env())


def test_check_safe_load_refuses_what_the_loader_would_and_takes_a_hint_of_the_command(ppo_zip, tmp_path):
    """check_safe_load: load_sb3_model's refusals without loading the weights; ``hint`` replaces the advice to pass
    --trust-model (the trainer's --trained-agent has none: a new-user trial)."""
    from stable_baselines3.common.policies import ActorCriticCnnPolicy

    path, _, _ = ppo_zip
    L.check_safe_load(path, "ppo", _env(), training=True)  # the package's own file: nothing to refuse
    cnn = base64.b64encode(pickle.dumps(ActorCriticCnnPolicy)).decode()
    bad = _rewrite(path, tmp_path / "cnn.zip", data=lambda d: d["policy_class"].update({":serialized:": cnn}))
    with pytest.raises(M.UnsafeFileError, match=r"is not the PPO MlpPolicy .*; pass --trust-model"):
        L.check_safe_load(bad, "ppo", _env())
    with pytest.raises(M.UnsafeFileError, match=r"is not the PPO MlpPolicy .*\); start from another model$") as exc:
        L.check_safe_load(bad, "ppo", _env(), hint="start from another model")
    assert "--trust-model" not in str(exc.value)


def test_a_file_the_safe_loader_refuses_is_refused_before_any_run(ppo_zip, tmp_path, monkeypatch, capsys):
    """The scorer and agents.evaluate load every model once before any run: the file was refused run by run
    (6 of 12 failed) after the baselines had run and SCORES.md was written."""
    from stable_baselines3.common.policies import ActorCriticCnnPolicy

    from pdilc_gym.agents import evaluate as E
    from pdilc_gym.baselines.score import runner

    path, _, _ = ppo_zip
    cnn = base64.b64encode(pickle.dumps(ActorCriticCnnPolicy)).decode()
    bad = _rewrite(path, tmp_path / "cnn.zip", data=lambda d: d["policy_class"].update({":serialized:": cnn}))
    calls = []
    monkeypatch.setattr(runner, "run_job", lambda job: calls.append(job) or {})
    out = tmp_path / "out"
    assert S.main(["--policies", "tuned-fixed", str(bad), "--contours", "sector", "parabola", "--laws", "pdilc",
                   "--seeds", "0", "--trials", "2", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "ActorCriticCnnPolicy) is not the PPO MlpPolicy" in err and "--trust-model" in err
    assert calls == [] and not out.exists()
    assert E.main([str(bad), "--suites", "paper", "--trials", "2", "--out", str(out), "--no-progress"]) == 2
    assert "is not the PPO MlpPolicy" in capsys.readouterr().err and not out.exists()


def test_a_payload_in_the_weights_is_refused_and_not_run(ppo_zip, tmp_path):
    path, _, _ = ppo_zip
    marker = tmp_path / "pwned.txt"
    buf = io.BytesIO()
    torch.save({"w": _WriteFile(marker)}, buf)
    bad = _rewrite(path, tmp_path / "bad.zip", files={"policy.pth": buf.getvalue()})
    with pytest.raises(M.UnsafeFileError, match="policy.pth is not plain weights.*--trust-model"):
        L.load_sb3_model(bad, _env())
    assert not marker.exists()


def test_odd_pytorch_variables_and_an_unsafe_torch_are_refused(ppo_zip, tmp_path, monkeypatch):
    path, _, _ = ppo_zip
    buf = io.BytesIO()
    torch.save({"policy": torch.zeros(1)}, buf)  # SB3 would set model.policy.data from it
    bad = _rewrite(path, tmp_path / "vars.zip", files={"pytorch_variables.pth": buf.getvalue()})
    with pytest.raises(M.UnsafeFileError, match=r"pytorch_variables.pth names \['policy'\] \(valid: ent_coef_tensor"):
        L.load_sb3_model(bad, _env())
    monkeypatch.setattr(torch, "__version__", "2.5.1+cpu")
    with pytest.raises(M.UnsafeFileError, match="CVE-2025-32434.*torch >= 2.6.*--trust-model"):
        L.load_sb3_model(path, _env())


def test_schedules_and_training_state_are_replaced_not_unpickled(ppo_zip, tmp_path, monkeypatch):
    import cloudpickle

    path, obs, actions = ppo_zip

    def refuse(*args, **kwargs):
        raise AssertionError("unpickled")

    monkeypatch.setattr(cloudpickle, "loads", refuse)  # what SB3 unpickles with
    model = L.load_sb3_model(path, _env())
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], actions)
    assert model.clip_range(1.0) == 0.2 and model.lr_schedule(0.5) == 3e-4  # the values the JSON shows
    with pytest.raises(AssertionError, match="unpickled"):  # the patch bites: SB3's own load unpickles
        L.load_sb3_model(path, _env(), trust=True)


# ---------------------------------------------------------------------------- fresh process, VecNormalize
_FRESH = """
import pickle, sys, cloudpickle, numpy as np, gymnasium as gym, pdilc_gym
def refuse(*a, **k):
    raise AssertionError("unpickled")
cloudpickle.loads = refuse  # what SB3 unpickles with (numba's cache needs pickle.loads)
from pdilc_gym.baselines.models import SB3Policy
for path in sys.argv[2:]:
    env = gym.make("PDILCStage-v0", contour="parabola", law="pdilc", max_trials=2)
    pol = SB3Policy(path, env)
    assert pol.vecnormalize is not None, path
    obs = np.load(sys.argv[1])
    np.save(path + ".actions.npy", np.stack([pol.predict(o)[0] for o in obs]))
"""


def _trained(algo, folder):
    venv = VecNormalize(DummyVecEnv([_env]), norm_obs=True, norm_reward=True, clip_obs=5.0)
    venv.seed(1)
    kw = {"ppo": dict(n_steps=8, batch_size=8, n_epochs=1),
          "sac": dict(learning_starts=2, batch_size=8, buffer_size=16),
          "td3": dict(learning_starts=2, batch_size=8, buffer_size=16)}[algo]
    model = getattr(sb3, algo.upper())("MlpPolicy", venv, seed=0, device="cpu", **kw)
    model.learn(8)  # a few updates: the weights and the statistics move away from their start
    folder.mkdir(parents=True)
    model.save(folder / "model.zip")
    venv.save(str(folder / "vecnormalize.pkl"))
    return model


def test_safe_load_in_a_fresh_process_acts_bit_for_bit_like_the_trained_model(tmp_path):
    obs = _observations(_env(), n=8, seed=5)
    np.save(tmp_path / "obs.npy", obs)
    expected, paths = {}, []
    for algo in ("ppo", "sac", "td3"):
        run = tmp_path / algo
        model = _trained(algo, run / "best") if algo == "td3" else _trained(algo, run)  # trainer layouts
        path = (run / "best" if algo == "td3" else run) / "model.zip"
        assert M.find_vecnormalize(path) == path.parent / "vecnormalize.pkl"
        stats = VecNormalize.load(str(path.parent / "vecnormalize.pkl"), DummyVecEnv([_env]))  # SB3's own reading
        stats.training = False
        assert not np.allclose(stats.obs_rms.mean, 0.0)  # the statistics moved: normalisation matters
        expected[str(path)] = np.stack([model.predict(stats.normalize_obs(o), deterministic=True)[0] for o in obs])
        paths.append(str(path))
    done = subprocess.run([sys.executable, "-c", _FRESH, str(tmp_path / "obs.npy"), *paths], capture_output=True,
                          text=True, cwd=ROOT, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    for path in paths:
        got = np.load(path + ".actions.npy")
        assert got.dtype == expected[path].dtype and got.shape == (len(obs), 6)
        np.testing.assert_array_equal(got, expected[path])  # bit-identical
        assert len({a.tobytes() for a in got}) > 1  # and the actions depend on the observation


def test_sb3_contrib_and_a2c_models_load_safely(tmp_path):
    contrib = pytest.importorskip("sb3_contrib")
    env = _env()
    obs = _observations(_env())
    built = {"a2c": sb3.A2C("MlpPolicy", env, seed=0, device="cpu"),
             "tqc": contrib.TQC("MlpPolicy", env, buffer_size=16, seed=0, device="cpu"),
             "trpo": contrib.TRPO("MlpPolicy", env, seed=0, device="cpu"),
             "ars": contrib.ARS("MlpPolicy", env, seed=0, device="cpu", zero_policy=False),
             "crossq": contrib.CrossQ("MlpPolicy", env, buffer_size=16, seed=0, device="cpu")}
    for algo, model in built.items():
        path = tmp_path / f"{algo}.zip"
        model.save(path)
        assert L.detect_sb3_algo(path) == algo
        safe = L.load_sb3_model(path, env)
        assert type(safe) is type(model)
        np.testing.assert_array_equal(safe.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


def test_pickled_policy_kwargs_come_from_the_config_beside_the_model(tmp_path):
    env = _env()
    model = sb3.SAC("MlpPolicy", env, buffer_size=16, seed=0, device="cpu",
                    policy_kwargs=dict(net_arch=[16, 16], activation_fn=torch.nn.Tanh))
    path = tmp_path / "sac.zip"
    model.save(path)
    assert ":serialized:" in json.loads(zipfile.ZipFile(path).read("data"))["policy_kwargs"]
    obs = _observations(_env())
    want = model.predict(obs, deterministic=True)[0]
    # no config: the JSON's readable items (the class named there goes through the allow-list)
    np.testing.assert_array_equal(L.load_sb3_model(path, env).predict(obs, deterministic=True)[0], want)
    side = tmp_path / "sac.json"
    side.write_text(json.dumps({"hyperparams": {"policy_kwargs": {"net_arch": [16, 16], "activation_fn": "tanh"}}}))
    safe = L.load_sb3_model(path, env)
    assert safe.policy_kwargs["activation_fn"] is torch.nn.Tanh
    np.testing.assert_array_equal(safe.predict(obs, deterministic=True)[0], want)
    side.write_text(json.dumps({"hyperparams": {"policy_kwargs": {"net_arch": [16, 16], "activation_fn": "os.system"}}}))
    with pytest.raises(M.UnsafeFileError, match=r"'os.system' is not an allowed class \(valid: .*tanh"):
        L.load_sb3_model(path, env)
    side.write_text(json.dumps({"hyperparams": {"policy_kwargs": {"net_arch": [8], "activation_fn": "tanh"}}}))
    with pytest.raises(ValueError, match="weights do not fit the policy rebuilt"):
        L.load_sb3_model(path, env)


def test_a_class_outside_the_allow_list_in_policy_kwargs_is_refused(tmp_path):
    env = _env()
    path = tmp_path / "ppo.zip"
    sb3.PPO("MlpPolicy", env, seed=0, device="cpu", policy_kwargs=dict(activation_fn=torch.nn.Hardtanh)).save(path)
    with pytest.raises(M.UnsafeFileError, match="Hardtanh.*not an allowed class.*--trust-model"):
        L.load_sb3_model(path, env)
    assert isinstance(L.load_sb3_model(path, env, trust=True), sb3.PPO)


# ---------------------------------------------------------------------------- mismatched spaces
class _OtherEnv(gym.Env):
    """An env with the action space of pdilc (6) and another observation space."""

    def __init__(self, obs_space):
        self.observation_space = obs_space
        self.action_space = spaces.Box(-1.0, 1.0, (6,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, True, False, {}


def test_a_gains_model_in_a_gains_filter_env_is_refused_before_any_episode(ppo_zip, tmp_path):
    path, _, _ = ppo_zip
    with pytest.raises(L.SpaceMismatchError) as exc:
        M.SB3Policy(str(path), _env(action_set="gains+filter"))
    msg = str(exc.value)
    assert "acts in a space of shape (6,)" in msg and "action_set 'gains+filter') in (8,)" in msg
    assert "fits law='pdilc' with action_set='gains' or law='tdilc' with action_set='gains'" in msg
    (path.parent / "config.json").write_text(json.dumps({"env_spec_kwargs": {"law": "pdilc", "action_set": "gains"}}))
    try:
        with pytest.raises(L.SpaceMismatchError, match=r"trained with law='pdilc', action_set='gains' \(config.json\)"):
            L.load_sb3_model(path, _env(action_set="gains+filter"))
    finally:
        (path.parent / "config.json").unlink()
    with pytest.raises(ValueError, match=r"nothing to score: .*with action_set='gains\+filter' the model's action "
                                         r"space fits no law \(it fits pdilc, tdilc with action_set='gains'\)"):
        S.score([str(path)], ["parabola"], ["pdilc"], seeds=[0], trials=1, reference=False,
                env_options={"action_set": "gains+filter"})


def test_a_gains_filter_model_in_a_gains_env_names_what_it_was_trained_for(tmp_path):
    path = tmp_path / "model.zip"
    sb3.PPO("MlpPolicy", _env(action_set="gains+filter"), seed=0, device="cpu").save(path)
    (tmp_path / "model.json").write_text(json.dumps({"config": {"law": "pdilc",
                                                                 "env_kwargs": {"action_set": "gains+filter"}}}))
    with pytest.raises(L.SpaceMismatchError, match=r"\(8,\).*\(6,\).*trained with law='pdilc', action_set='gains\+filter'"):
        M.SB3Policy(str(path), _env(law="tdilc"))


def test_an_observation_mismatch_is_refused_and_nothing_is_scored(tmp_path):
    short = tmp_path / "short.zip"
    sb3.PPO("MlpPolicy", _OtherEnv(spaces.Box(-1.0, 1.0, (24,), np.float32)), seed=0, device="cpu").save(short)
    with pytest.raises(L.SpaceMismatchError, match=r"observes a space of shape \(24,\), the environment \(law "
                                                    r"'pdilc', action_set 'gains'\) in \(25,\)"):
        M.SB3Policy(str(short), _env())
    with pytest.raises(L.SpaceMismatchError, match=r"observes a space of shape \(24,\)"):  # before any episode
        S.score([str(short)], ["parabola"], ["pdilc"], seeds=[0, 1], trials=1, reference=False)
    from pdilc_gym.baselines.score import main as score_main

    out = tmp_path / "out"
    assert score_main(["--policies", str(short), "--contours", "parabola", "--laws", "pdilc", "--seeds", "0",
                       "--out", str(out), "--no-progress"]) == 2  # the command line: exit 2, nothing written
    assert not out.exists()
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a Stable-Baselines3 model zip"):
        S.score([str(junk)], ["parabola"], ["pdilc"], seeds=[0], trials=1, reference=False)
    with pytest.raises(ValueError, match="the file is a PPO model, not SAC"):
        S.score([f"sac:{short}"], ["parabola"], ["pdilc"], seeds=[0], trials=1, reference=False)
    bounds = tmp_path / "bounds.zip"
    sb3.PPO("MlpPolicy", _OtherEnv(spaces.Box(-1.0, 1.0, (25,), np.float32)), seed=0, device="cpu").save(bounds)
    with pytest.raises(L.SpaceMismatchError, match=r"observation bound low\[0\] \('trial_fraction'\) = -1, .* 0 "):
        L.load_sb3_model(bounds, _env())


def test_evaluate_refuses_a_mismatched_model_before_any_run(ppo_zip, tmp_path, capsys):
    from pdilc_gym.agents import evaluate

    path, _, _ = ppo_zip
    out = tmp_path / "eval"
    code = evaluate.main([str(path), "--suites", "paper", "--seeds", "0", "--trials", "1",
                          "--env-kwarg", "action_set=gains+filter", "--out", str(out), "--no-progress"])
    assert code == 2 and not out.exists()  # the action set follows the model's action shape, never a flag
    assert "action_set=... is set by the suite or the model, not by hand" in capsys.readouterr().err
    with pytest.raises(L.SpaceMismatchError, match=r"acts in a space of shape \(6,\)"):
        L.check_model_env(str(path), ["pdilc"], {"action_set": "gains+filter"})
    assert L.check_model_env(str(path), ["pdilc", "ccilc", "tdilc"]) == ("pdilc", "tdilc")


# ---------------------------------------------------------------------------- the scorer
def test_the_scorer_loads_models_safely_by_default(ppo_zip, monkeypatch):
    import cloudpickle

    path, _, _ = ppo_zip
    real_load, calls = torch.load, []

    def spy(*args, **kwargs):
        calls.append(kwargs.get("weights_only"))
        return real_load(*args, **kwargs)

    def refuse(*args, **kwargs):
        raise AssertionError("unpickled")

    monkeypatch.setattr(torch, "load", spy)
    monkeypatch.setattr(cloudpickle, "loads", refuse)  # what SB3 unpickles with
    doc = S.score([str(path)], ["parabola"], ["pdilc"], seeds=[0], trials=1, reference=False)
    assert [r["status"] for r in doc["records"]] == ["ok"] and len(doc["records"][0]["contour_rms_um"]) == 2
    assert calls and all(w is True for w in calls)  # every weights file read with weights_only=True
    with pytest.raises(ValueError, match="the model cannot be loaded .*unpickled"):  # the patch bites, before any run
        S.score([str(path)], ["parabola"], ["pdilc"], seeds=[0], trials=1, reference=False, trust_model=True)


def test_the_scorer_cli_help_says_trust_model_covers_the_zip():
    from pdilc_gym.baselines.score.cli import build_parser

    text = " ".join(build_parser().format_help().split())
    assert "--trust-model" in text and "model .zip files (SB3's full load)" in text and "RUNS CODE" in text


# ---------------------------------------------------------------------------- rl-baselines3-zoo models
def _zoo_layout(tmp_path, env_id, env_kwargs="null", extra=""):
    """A committed PDILCBench-v2 model laid out as rl-zoo saves it, with the zoo's args.yml (as yaml.dump
    writes an OrderedDict) and no pdilc-gym training record."""
    run = tmp_path / "logs" / "ppo" / f"{env_id}_1"
    (run / env_id).mkdir(parents=True)
    model = run / f"{env_id}.zip"
    model.write_bytes((pathlib.Path(L.__file__).parents[1] / "agents/models/ppo_pdilc_bench_v2_s0/model.zip").read_bytes())
    (run / env_id / "args.yml").write_text(
        "!!python/object/apply:collections.OrderedDict\n- - - algo\n    - ppo\n  - - env\n"
        f"    - {env_id}\n  - - env_kwargs\n    - {env_kwargs}\n{extra}  - - seed\n    - 0\n")
    return model


def test_a_zoo_model_is_matched_by_its_zoo_record_read_safely(tmp_path):
    model = _zoo_layout(tmp_path, "PDILCBench-v2")
    assert L.find_model_config(model) == (None, None)  # no pdilc-gym record: the zoo's is read
    assert L.model_env_options(model) == {"gain_ranges": "wide", "observe_scale": True, "observe_axis_scale": True}
    assert L.model_env_kwargs(model)["law"] == "pdilc" and L.model_env_kwargs(model)["action_set"] == "gains+filter"
    L.check_model_env_options(model, {"gain_ranges": "wide", "observe_scale": True, "observe_axis_scale": True})
    with pytest.raises(L.SpaceMismatchError, match="score it with --gain-ranges wide --env-kwarg observe_scale=true"):
        L.check_model_env_options(model, {})
    # its law and action set come from the record: no CCILC runs of its 8 actions
    assert S.model_action_sets(str(model), {"gain_ranges": "wide"}) == {"pdilc": "gains+filter"}
    # the zoo's env_kwargs update the preset's
    assert L.model_env_kwargs(_zoo_layout(tmp_path / "b", "PDILCBench-v2", "\n      max_trials: 7"))["max_trials"] == 7
    assert L.zoo_env_kwargs(_zoo_layout(tmp_path / "c", "CartPole-v1")) == {}  # not one of ours: no record
    # an id without a preset law trained the env's default one (PDILC), or the law its env_kwargs name
    assert L.zoo_env_kwargs(_zoo_layout(tmp_path / "d", "PDILCStage-v0")) == {"law": "pdilc"}
    assert L.zoo_env_kwargs(_zoo_layout(tmp_path / "e", "PDILCStage-v0", "\n      law: tdilc"))["law"] == "tdilc"


def test_a_zoo_record_with_another_python_tag_is_refused_and_not_run(tmp_path):
    marker = tmp_path / "ran"
    payload = f"  - - hook\n    - !!python/object/apply:os.system ['touch {marker}']\n"
    model = _zoo_layout(tmp_path, "PDILCBench-v2", extra=payload)
    with pytest.raises(ValueError, match="the zoo's record of the model is not readable"):
        L.model_env_options(model)
    assert not marker.exists()


def test_a_damaged_or_incomplete_zip_is_named_so_without_advice_to_unpickle(ppo_zip, tmp_path):
    """A zip whose policy.pth failed its CRC was refused as 'not plain weights ... pass --trust-model' (which then
    failed as 'wasn't a zip-file'); one without policy.pth as weights that 'do not fit the policy' (a workflow trial)."""
    path, _, _ = ppo_zip
    blob = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("policy.pth")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 40  # inside policy.pth's bytes
    blob[start:start + 200] = bytes(200)
    damaged = tmp_path / "damaged.zip"
    damaged.write_bytes(bytes(blob))
    for trust in (False, True):
        with pytest.raises(ValueError, match=r"is damaged: its entry policy.pth fails the zip's CRC check") as exc:
            L.load_sb3_model(damaged, _env(), trust=trust)
        assert "--trust-model" not in str(exc.value)
    with zipfile.ZipFile(path) as zin, zipfile.ZipFile(tmp_path / "partial.zip", "w") as zout:
        for item in zin.infolist():
            if item.filename != "policy.pth":
                zout.writestr(item, zin.read(item.filename))
    with pytest.raises(ValueError, match=r"has no policy.pth: not a complete SB3 model file"):
        L.load_sb3_model(tmp_path / "partial.zip", _env())


def test_a_zoo_model_trained_on_a_held_out_split_is_not_scored_there(tmp_path):
    """A benchmark-user trial: an rl-zoo model whose args.yml trained on contour_split=test was scored on test contours
    without a word (the project's trainer refuses such runs). The scorer refuses its split and scores the rest."""
    from pdilc_gym.baselines.score import runner as R

    opts = {"gain_ranges": "wide", "observe_scale": True, "observe_axis_scale": True}
    test_model = _zoo_layout(tmp_path / "a", "PDILCBench-v2", "\n      contour_split: test")
    with pytest.raises(ValueError, match=r"the model trained on the test split \(its record's env_kwargs: contour='random', "
                                         r"contour_split='test'\): scored on test/mixed/001 and 1 more of its contours it "
                                         r"would not be held out"):
        R.check_policies([str(test_model)], ["sector", "TEST/mixed/001", "test/arcs/002"], ["pdilc"], [0], 20, opts)
    R.check_policies([str(test_model)], ["sector", "validation/mixed/001"], ["pdilc"], [0], 20, opts)
    one = _zoo_layout(tmp_path / "b", "PDILCBench-v2", "\n      contour: validation/arcs/003")
    with pytest.raises(ValueError, match="trained on the validation split"):
        R.check_policies([str(one)], ["validation/smooth/000"], ["pdilc"], [0], 20, opts)
    R.check_policies([str(_zoo_layout(tmp_path / "c", "PDILCBench-v2"))], ["test/mixed/001"], ["pdilc"], [0], 20, opts)
