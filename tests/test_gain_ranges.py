"""The gain ranges of the action mapping: ``gain_ranges="standard"`` (every v0 id) and ``"wide"``
(``PDILCBench-v1``), the tuned baselines of each, and the refusal of a model trained with other ranges."""

import json

import gymnasium as gym
import numpy as np
import pytest

import pdilc_gym  # noqa: F401
from pdilc_gym.baselines import policies as P
from pdilc_gym.baselines import tune
from pdilc_gym.envs import BENCH_KWARGS, BENCH_V1_KWARGS, BENCH_V2_KWARGS
from pdilc_gym.envs.features import GAIN_RANGE_SETS, GAIN_RANGES, ActionMap
from pdilc_gym.ilc import run_ilc
from pdilc_gym.laws import gain_names
from pdilc_gym.qfilters import QFilter


def test_bench_v1_is_v0_with_the_wide_ranges_and_v0_is_unchanged():
    assert BENCH_V1_KWARGS == {**BENCH_KWARGS, "gain_ranges": "wide", "observe_scale": True}
    assert gym.spec("PDILCBench-v1").kwargs == BENCH_V1_KWARGS
    top = np.ones(8, dtype=np.float32)
    v0, v1 = gym.make("PDILCBench-v0").unwrapped, gym.make("PDILCBench-v1").unwrapped
    g0, g1 = v0.action_to_gains(top), v1.action_to_gains(top)
    assert (g0["kp_x"], g0["kp_y"]) == (3.2, 3.2) and (g1["kp_x"], g1["kp_y"]) == (6.4, 6.4)
    assert {k: g1[k] for k in ("ki_x", "kd_x", "ki_y", "kd_y", "q_cutoff_hz", "lead")} == {
        k: g0[k] for k in ("ki_x", "kd_x", "ki_y", "kd_y", "q_cutoff_hz", "lead")}
    assert v0.action_space == v1.action_space
    # v1 observes the run's absolute scale too: one more component, last, the log of trial 0's RMS in µm
    assert v1.observation_space.shape == (v0.observation_space.shape[0] + 1,)
    assert v1.observation_names == (*v0.observation_names, "log_rms0_um")
    obs0, _ = v0.reset(seed=3)
    obs1, info = v1.reset(seed=3)
    np.testing.assert_array_equal(obs1[:-1], obs0)
    assert obs1[-1] == np.float32(np.log(info["contour_rms_um"]))
    obs1, *_ , info = v1.step(top)
    assert obs1[-1] == np.float32(np.log(info["contour_rms_trial0_um"]))  # trial 0's, at every step
    assert GAIN_RANGE_SETS["standard"] is GAIN_RANGES and GAIN_RANGES["kp_x"] == 3.2  # the v0 mapping


def test_bench_v2_is_v1_with_trial0s_axis_rms_observed():
    assert BENCH_V2_KWARGS == {**BENCH_V1_KWARGS, "observe_axis_scale": True}
    assert gym.spec("PDILCBench-v2").kwargs == BENCH_V2_KWARGS
    v1, v2 = gym.make("PDILCBench-v1").unwrapped, gym.make("PDILCBench-v2").unwrapped
    assert v2.action_space == v1.action_space
    assert v2.observation_names == (*v1.observation_names, "log_axis_rms0_um_x", "log_axis_rms0_um_y")
    assert v2.observation_space.shape == (v1.observation_space.shape[0] + 2,)
    top = np.ones(8, dtype=np.float32)
    obs1, _ = v1.reset(seed=5)
    obs2, info = v2.reset(seed=5)  # the same contour, plant and noise: the same run
    np.testing.assert_array_equal(obs2[:-2], obs1)
    axis0 = np.asarray(info["axis_rms_um"])
    assert axis0.max() > 2 * info["contour_rms_um"]  # the larger axis error is 2-20 times the contour error
    np.testing.assert_array_equal(obs2[-2:], np.log(axis0).astype(np.float32))
    for _ in range(2):  # trial 0's values, at every step, while the run's own axis RMS moves
        obs1, *_ = v1.step(top)
        obs2, *_, info = v2.step(top)
        np.testing.assert_array_equal(obs2[:-2], obs1)
        np.testing.assert_array_equal(obs2[-2:], np.log(axis0).astype(np.float32))
        assert not np.allclose(info["axis_rms_um"], axis0)


def test_the_axis_scale_alone_and_its_bad_values():
    env = gym.make("PDILCStage-v0", contour="sector", max_trials=2, observe_axis_scale=True).unwrapped
    base = gym.make("PDILCStage-v0", contour="sector", max_trials=2).unwrapped
    assert env.observation_names == (*base.observation_names, "log_axis_rms0_um_x", "log_axis_rms0_um_y")
    obs, info = env.reset(seed=0)
    np.testing.assert_array_equal(obs[:-2], base.reset(seed=0)[0])
    np.testing.assert_array_equal(obs[-2:], np.log(info["axis_rms_um"]).astype(np.float32))
    for bad in ("yes", 1, None):
        with pytest.raises(ValueError, match=f"observe_axis_scale must be True or False, got {bad!r}"):
            gym.make("PDILCStage-v0", observe_axis_scale=bad)


def test_the_wide_mapping_is_affine_and_keeps_table1_dyadic():
    m = ActionMap("ccilc", "gains", gain_ranges="wide")
    table1 = dict(kp_x=0.2, ki_x=0.1, kd_x=0.0, kp_y=0.3, ki_y=0.1, kd_y=0.0, kp_c=1.0, kd_c=0.5)
    a = m.gains_to_action(table1)
    assert a.dtype == np.float32 and a.tolist() == [-15 / 16, -7 / 8, -1.0, -29 / 32, -7 / 8, -1.0, -1 / 2, -1 / 2]
    assert m.action_to_gains(a) == table1  # exact round trip
    # half way is half the range, on every gain
    mid = m.action_to_gains(np.zeros(8, dtype=np.float32))
    assert mid == {n: GAIN_RANGE_SETS["wide"][n] / 2 for n in gain_names("ccilc")}


def test_a_wide_action_drives_the_core_with_the_wide_gain():
    """The same action: twice the proportional learning gain in the wide ranges, the run run_ilc gives."""
    a = np.array([0.0, -1, -1, 0.0, -1, -1, 0.0, -0.5], dtype=np.float32)
    for ranges, kp in (("standard", 1.6), ("wide", 3.2)):
        env = gym.make("PDILCStage-v0", contour="sector", max_trials=3, action_set="gains+filter", gain_ranges=ranges)
        env.reset(seed=0)
        g = env.unwrapped.action_to_gains(a)
        assert g["kp_x"] == g["kp_y"] == kp
        rms = [env.step(a)[-1]["contour_rms_um"] for _ in range(3)]
        gains = {n: g[n] for n in gain_names("pdilc")}
        ref = run_ilc("sector", "pdilc", gains, 3, q_filter=QFilter("butter", g["q_cutoff_hz"]), lead=g["lead"])
        np.testing.assert_allclose(rms, ref.contour_rms_um[1:], rtol=1e-9)


def test_bad_gain_ranges_are_refused_naming_the_choices():
    with pytest.raises(ValueError, match="unknown gain_ranges 'huge'; valid: standard, wide"):
        gym.make("PDILCStage-v0", gain_ranges="huge")
    with pytest.raises(ValueError, match="valid: standard, wide"):
        ActionMap("pdilc", gain_ranges="huge")
    with pytest.raises(ValueError, match="valid: standard, wide"):
        tune.search_space("huge")
    with pytest.raises(SystemExit):
        tune._parser().parse_args(["--gain-ranges", "huge"])


# ---------------------------------------------------------------------------- the tuned baselines
def test_tuner_searches_the_wide_ranges_and_names_them_in_its_command(tmp_path):
    assert tune.search_space("wide")["kp_x"] == (0.0, 6.4) and tune.SEARCH_SPACE["kp_x"] == (0.0, 3.2)
    args = tune._parser().parse_args(["--space", "robust", "--gain-ranges", "wide"])
    assert tune._command(args, 150) == "python -m pdilc_gym.baselines.tune --space robust --gain-ranges wide"
    assert tune.default_out("robust", "wide") == P.tuned_path("robust", "wide")
    assert P.tuned_path("fixed", "wide").name == "tuned_gains_wide.json"
    # a snapped wide setting above the standard bound stays above it
    assert tune._snap({n: 5.0 if n.startswith("kp") else 0.0 for n in gain_names("pdilc")}, "pdilc", "wide")["kp_y"] \
        == pytest.approx(5.0, abs=1e-6)


@pytest.mark.parametrize("name,space", [("tuned-robust", "robust"), ("tuned-extended", "extended"),
                                        ("tuned-fixed", "fixed")])
def test_tuned_policies_read_the_data_of_the_envs_ranges(name, space):
    aset = "gains" if space == "fixed" else "gains+filter"
    for ranges in ("standard", "wide"):
        env = gym.make("PDILCStage-v0", contour="sector", action_set=aset, gain_ranges=ranges)
        pol = P.make_policy(name, env)
        entry = P.load_tuned(space, gain_ranges=ranges)[0]["results"]["sector"]["pdilc"]
        obs, _ = env.reset(seed=0)
        got = env.unwrapped.action_to_gains(pol.predict(obs)[0])
        assert {n: got[n] for n in gain_names("pdilc")} == pytest.approx(entry["gains"], abs=1e-9)
    wide = P.load_tuned(space, gain_ranges="wide")[0]["results"]["sector"]["pdilc"]["gains"]
    if space == "robust":  # the reason for the wide ranges: the best fixed kp_y lies beyond the standard bound
        assert wide["kp_y"] > GAIN_RANGES["kp_y"]


def test_a_wide_setting_cannot_run_in_the_standard_ranges(tmp_path):
    env = gym.make("PDILCStage-v0", contour="sector", action_set="gains+filter")
    doc = P.load_tuned("robust", gain_ranges="wide")[0]
    path = tmp_path / "wide_as_standard.json"
    path.write_text(json.dumps({k: v for k, v in doc.items() if k != "gain_ranges"}))  # mislabelled as standard
    with pytest.raises(P.UnsupportedActionSetError, match="Nothing is clamped"):
        P.make_policy("tuned-robust", env, tuned=[path])


# ---------------------------------------------------------------------------- models
@pytest.fixture()
def wide_model(tmp_path):
    sb3 = pytest.importorskip("stable_baselines3")
    env = gym.make("PDILCBench-v1", max_trials=2)
    model = sb3.PPO("MlpPolicy", env, n_steps=8, batch_size=8, device="cpu", policy_kwargs={"net_arch": [8]})
    folder = tmp_path / "ppo_wide"
    folder.mkdir()
    model.save(folder / "model.zip")
    (folder / "config.json").write_text(json.dumps({"env_id": "PDILCBench-v1", "algo": "ppo",
                                                    "env_spec_kwargs": env.unwrapped.config.to_kwargs()}))
    return folder / "model.zip"


def test_a_model_of_other_gain_ranges_is_refused_before_any_run(wide_model, tmp_path):
    from pdilc_gym.baselines import score as S
    from pdilc_gym.baselines.model_loading import SpaceMismatchError, check_model_env_options, model_gain_ranges

    assert model_gain_ranges(wide_model) == "wide"
    check_model_env_options(wide_model, {"gain_ranges": "wide", "observe_scale": True})
    with pytest.raises(SpaceMismatchError, match="gain_ranges='wide'.*--gain-ranges wide"):
        check_model_env_options(wide_model, {})
    with pytest.raises(SpaceMismatchError, match="observe_scale=True.*--env-kwarg observe_scale=true"):
        check_model_env_options(wide_model, {"gain_ranges": "wide"})
    with pytest.raises(SpaceMismatchError, match="--gain-ranges wide"):
        S.score([str(wide_model)], contours=["sector"], laws=["pdilc"], seeds=[0], trials=1,
                env_options={"action_set": "gains+filter"}, reference=False)
    with pytest.raises(SpaceMismatchError) as exc:  # every option that differs, at once
        check_model_env_options(wide_model, {}, advice="train")
    assert ("the model was trained with gain_ranges='wide', observe_scale=True (PDILCBench-v1), the env has "
            "gain_ranges='standard', observe_scale=False: its actions would mean other gains and its observations "
            "would differ. To use it, train it with --env PDILCBench-v1") in str(exc.value)
    with pytest.raises(SpaceMismatchError, match=r"score it with --gain-ranges wide --env-kwarg observe_scale=true \(the"):
        check_model_env_options(wide_model, {})
    with pytest.raises(SpaceMismatchError, match=r"To use it, drop --env-kwarg gain_ranges=\.\.\. \(agents.evaluate scores"):
        check_model_env_options(wide_model, {"gain_ranges": "standard", "observe_scale": True}, advice="evaluate")
    with pytest.raises(SpaceMismatchError,
                       match=r"observe_axis_scale=False \(PDILCBench-v1\), the env has observe_axis_scale=True"):
        check_model_env_options(wide_model, {"gain_ranges": "wide", "observe_scale": True, "observe_axis_scale": True})
    # a model without a record (plain SB3) is taken to have the options given: nothing records them, and
    # assuming the defaults refused a plain PDILCBench model under the very flags it needs
    from pdilc_gym.baselines.model_loading import check_model_env

    bare = tmp_path / "bare.zip"
    bare.write_bytes(wide_model.read_bytes())
    assert model_gain_ranges(bare) == "standard"  # what the scorer runs it with unless told
    for opts in ({"gain_ranges": "wide"}, {}, {"observe_scale": True}):
        check_model_env_options(bare, opts, advice="train")
    assert check_model_env(str(bare), ["pdilc"], {"gain_ranges": "wide", "observe_scale": True,
                                                  "action_set": "gains+filter"}) == ("pdilc",)
    # its spaces still decide: the observation size names the options it fits
    with pytest.raises(SpaceMismatchError, match=r"observes a space of shape \(28,\), .* in \(27,\).*its observation "
                                                 r"size fits observe_scale=True, observe_axis_scale=False "
                                                 r"\(--env-kwarg observe_scale=true; the options of PDILCBench-v1\)"):
        check_model_env(str(bare), ["pdilc"], {"gain_ranges": "wide", "action_set": "gains+filter"})
    # in the standard ranges the hint also names the preset's gain ranges, which the model cannot show (following
    # the observe flags alone scored a PDILCBench-v2 model in the wrong ranges without a word: new-user trial)
    with pytest.raises(SpaceMismatchError, match=r"the options of PDILCBench-v1; PDILCBench-v1 has "
                                                 r"gain_ranges='wide' \(--env-kwarg gain_ranges=wide\): a model without a "
                                                 r"training record cannot show its gain ranges, so give the ones it was "
                                                 r"trained with\)$"):
        check_model_env(str(bare), ["pdilc"], {"action_set": "gains+filter"})
    # presets of one gain range are named together, with the reason once, and only envs of the scored kind (not
    # the one-shot PDILCGainTuning-v0 for a multi-step policy): a 27-observation model in the wide v2 setting
    import stable_baselines3 as sb3

    plain = tmp_path / "plain_v0.zip"
    sb3.PPO("MlpPolicy", gym.make("PDILCBench-v0", max_trials=2), n_steps=8, batch_size=8, device="cpu").save(plain)
    with pytest.raises(SpaceMismatchError) as err:
        check_model_env(str(plain), ["pdilc"], {"gain_ranges": "wide", "action_set": "gains+filter", "observe_scale": True,
                                                "observe_axis_scale": True})
    text = str(err.value)
    assert "the options of PDILCStage-v0, PDILCBench-v0; PDILCStage-v0, PDILCBench-v0 have gain_ranges='standard'" in text
    assert text.count("cannot show its gain ranges") == 1 and "PDILCGainTuning-v0" not in text


def test_the_scorer_runs_a_wide_model_beside_the_wide_baselines(wide_model, tmp_path):
    from pdilc_gym.baselines import score as S

    doc = S.score([str(wide_model), "tuned-robust"], contours=["sector"], laws=["pdilc"], seeds=[0], trials=2,
                  env_options={"gain_ranges": "wide", "observe_scale": True}, reference=False)
    assert doc["config"]["env_options"] == {"gain_ranges": "wide", "observe_scale": True}
    (tuned,) = [r for r in doc["records"] if r["policy"] == "tuned-robust"]
    (model,) = [r for r in doc["records"] if r["policy"] != "tuned-robust"]
    assert tuned["status"] == model["status"] == "ok"
    assert tuned["env_spec_kwargs"]["gain_ranges"] == model["env_spec_kwargs"]["gain_ranges"] == "wide"
    wide = P.load_tuned("robust", gain_ranges="wide")[0]["results"]["sector"]["pdilc"]
    ref = run_ilc("sector", "pdilc", wide["gains"], 2, q_filter=QFilter("butter", wide["q_cutoff_hz"]),
                  lead=wide["lead"])
    assert tuned["contour_rms_um"] == pytest.approx(list(ref.contour_rms_um), rel=1e-9)
    assert len(model["contour_rms_um"]) == 3
    # the model's trial budget (2, its record's): another one would change its trial_fraction observation
    with pytest.raises(ValueError, match=r"trained for max_trials=2 .*score it with --trials 2"):
        S.score([str(wide_model)], contours=["sector"], laws=["pdilc"], seeds=[0], trials=3,
                env_options={"gain_ranges": "wide", "observe_scale": True}, reference=False)


def test_evaluate_runs_every_policy_with_the_models_options(wide_model, tmp_path):
    from types import SimpleNamespace

    from pdilc_gym.agents.evaluate import _use_models_env_options

    opts = {}
    _use_models_env_options([SimpleNamespace(path=str(wide_model))], opts)
    assert opts == {"gain_ranges": "wide", "observe_scale": True}
    bare = tmp_path / "bare.zip"
    bare.write_bytes(wide_model.read_bytes())  # no record: a standard model
    with pytest.raises(ValueError, match="different gain_ranges"):
        _use_models_env_options([SimpleNamespace(path=str(wide_model)), SimpleNamespace(path=str(bare))], {})
