"""The extended tuned baselines: data files of ``pdilc_gym.baselines.tune --space extended|robust`` and their policies."""

import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import pdilc_gym  # noqa: F401
from pdilc_gym.baselines import policies as P
from pdilc_gym.baselines import tune
from pdilc_gym.envs.features import Q_CUTOFF_GRID_HZ
from pdilc_gym.ilc import run_ilc
from pdilc_gym.laws import LAWS, gain_names
from pdilc_gym.qfilters import QFilter
from pdilc_gym.stage import StageConfig

#: Tolerance against values STORED in the data files: they were computed on another CPU, and the LAPACK/BLAS
#: kernels (the plant discretisation, the Q operators) round differently across CPUs, by up to about 2e-8
#: relative over a 20-trial run (measured here against the files of 914b754). More is a change of the physics.
STORED_RTOL = 1e-7


def _env(contour="parabola", law="tdilc", max_trials=20, **kw):
    return gym.make("PDILCStage-v0", contour=contour, law=law, max_trials=max_trials, **kw)


def _rollout(policy, env, seed=0):
    obs, info = env.reset(seed=seed)
    rms, applied = [info["contour_rms_um"]], []
    done = False
    while not done:
        action, _ = policy.predict(obs)
        applied.append(env.unwrapped.action_to_gains(action))
        obs, _, terminated, truncated, info = env.step(action)
        rms.append(info["contour_rms_um"])
        done = terminated or truncated
    return np.array(rms), applied


# ---------------------------------------------------------------------------- the data files
@pytest.mark.parametrize("ranges", ["standard", "wide"])
@pytest.mark.parametrize("space", ["extended", "robust"])
def test_data_file_is_complete_documented_and_inside_the_search_space(space, ranges):
    doc, path = P.load_tuned(space, gain_ranges=ranges)
    assert path == P.tuned_path(space, ranges) == tune.default_out(space, ranges)
    if ranges == "standard":
        assert path == P.TUNED_PATHS[space] == tune.DEFAULT_OUT[space] and "gain_ranges" not in doc
    else:
        assert path.name == f"tuned_{space}_wide.json" and doc["gain_ranges"] == "wide"
    flag = "" if ranges == "standard" else f" --gain-ranges {ranges}"
    assert doc["space"] == space and doc["command"] == f"python -m pdilc_gym.baselines.tune --space {space}{flag}"
    space_of = tune.search_space(ranges)
    m = doc["method"]
    assert m["search_space"]["kp_y"] == list(space_of["kp_y"]) == [0.0, 3.2 if ranges == "standard" else 6.4]
    assert m["n_trials_per_combination"] == tune.SPACES[space] == 150 and m["seed"] == 0 and m["trials"] == 20
    assert m["search_space"]["lead"] == [0, 300] and m["search_space"]["q_cutoff_hz"] == [float(Q_CUTOFF_GRID_HZ[0]), 5.0]
    assert doc["elapsed_s"] > 0 and isinstance(doc["git_commit"], str)
    if space == "robust":
        assert m["robust_stage"] == {"plant_perturbation": 0.2, "encoder_resolution_um": 0.5, "noise_std_um": 0.5}
        assert m["robust_draws"] == 5
    fixed = P.load_tuned("fixed", gain_ranges=ranges)[0]["results"]
    extended = P.load_tuned("extended", gain_ranges=ranges)[0]["results"]
    for contour in ("sector", "parabola"):
        for law in LAWS:
            e = doc["results"][contour][law]
            assert set(e["gains"]) == set(gain_names(law))
            assert all(space_of[n][0] <= v <= space_of[n][1] for n, v in e["gains"].items())
            assert isinstance(e["lead"], int) and 0 <= e["lead"] <= 300
            assert e["q_cutoff_hz"] in Q_CUTOFF_GRID_HZ.tolist()  # every tuned setting is an env action
            assert math.isfinite(e["objective"])
            if space == "extended":
                # the tuned-fixed setting was the first candidate: never worse than it
                assert e["objective"] == e["final_rms_um"] <= fixed[contour][law]["final_rms_um"]
            else:
                assert e["objective"] == pytest.approx(e["robust_mean_final_rms_um"], rel=1e-12)
                # the tuned-extended setting was a candidate: never worse than it on the robust objective
                assert e["objective"] <= extended[contour][law]["robust_mean_final_rms_um"] * (1 + 1e-12)
                assert e["robust_mean_final_rms_um"] == pytest.approx(np.mean(e["robust_final_rms_um"]), rel=1e-12)


def test_extended_setting_reproduces_its_objective_on_the_core():
    e = P.load_tuned("extended")[0]["results"]["sector"]["pdilc"]
    curve = run_ilc("sector", "pdilc", e["gains"], 20, q_filter=QFilter("butter", e["q_cutoff_hz"]), lead=e["lead"])
    assert curve.contour_rms_um[-1] == pytest.approx(e["final_rms_um"], rel=STORED_RTOL)
    np.testing.assert_allclose(curve.contour_rms_um, e["contour_rms_um"], rtol=STORED_RTOL)
    # the lead matters: the same gains and cutoff at the paper's lead 1 are far worse
    lead1 = run_ilc("sector", "pdilc", e["gains"], 20, q_filter=QFilter("butter", e["q_cutoff_hz"]), lead=1)
    assert lead1.contour_rms_um[-1] > 10 * e["final_rms_um"]


def test_robust_setting_reproduces_its_mean_over_the_draws():
    e = P.load_tuned("robust")[0]["results"]["parabola"]["tdilc"]
    cfg = StageConfig(**tune.ROBUST_STAGE)
    finals = [run_ilc("parabola", "tdilc", e["gains"], 20, q_filter=QFilter("butter", e["q_cutoff_hz"]),
                      lead=e["lead"], stage_config=cfg, seed=s).contour_rms_um[-1] for s in range(5)]
    np.testing.assert_allclose(finals, e["robust_final_rms_um"], rtol=STORED_RTOL)
    assert np.mean(finals) == pytest.approx(e["objective"], rel=STORED_RTOL)


def test_divergence_scores_inf_by_the_one_rule():
    g = {n: 0.0 for n in gain_names("tdilc")} | {"kp_x": 3.0, "kp_y": 3.0}
    value, curve = tune.objective_extended("sector", "tdilc", g, 200, 2.0)  # too much lead: the cliff
    assert value == math.inf and curve[-1] > 10 * curve[0]
    value, curve = tune.objective_extended("sector", "tdilc", g, 150, 2.0)  # growing, not yet 10 x trial 0
    assert value == pytest.approx(1864.6, rel=1e-3) and curve[0] < value < 10 * curve[0]
    good, _ = tune.objective_extended("sector", "tdilc", g, 100, 2.0)
    assert good == pytest.approx(1.0437, rel=1e-3)  # issue 9's table: sector, TDILC, Q 2 Hz, lead 100


@pytest.mark.tune
def test_tune_extended_tiny_search_and_its_command(tmp_path):
    out = tmp_path / "ext.json"
    assert tune.main(["--space", "extended", "--n-trials", "3", "--contours", "parabola", "--laws", "tdilc",
                      "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["command"] == (f"python -m pdilc_gym.baselines.tune --space extended --out {out} --n-trials 3 "
                              "--contours parabola --laws tdilc")
    e = doc["results"]["parabola"]["tdilc"]
    assert set(e) >= {"gains", "lead", "q_cutoff_hz", "final_rms_um", "robust_mean_final_rms_um"}
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_tune_default_output_is_the_package_data_whatever_the_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert tune.DEFAULT_OUT["fixed"] == P.TUNED_GAINS_PATH
    assert tune._parser().parse_args([]).out is None  # resolved to DEFAULT_OUT, not to the cwd
    assert tune.DEFAULT_OUT["extended"].parent == Path(P.__file__).resolve().parent / "data"


# ---------------------------------------------------------------------------- the policies
def _tuned_file(tmp_path, space, lead, cutoff, law="tdilc"):
    gains = {n: 0.0 for n in gain_names(law)} | {"kp_x": 1.5, "kp_y": 1.5}
    doc = {"space": space, "results": {"parabola": {law: {"gains": gains, "lead": lead, "q_cutoff_hz": cutoff}}}}
    path = tmp_path / f"{space}.json"
    path.write_text(json.dumps(doc))
    return path, gains


@pytest.mark.parametrize("name,space", [("tuned-extended", "extended"), ("tuned-robust", "robust")])
def test_tuned_extended_acts_through_the_action_space_and_reproduces_run_ilc(name, space, tmp_path):
    cut = float(Q_CUTOFF_GRID_HZ[33])  # 1.0268 Hz, on the env's grid
    path, gains = _tuned_file(tmp_path, space, lead=6, cutoff=cut)
    env = _env(action_set="gains+filter")
    pol = P.make_policy(name, env, tuned=[path])
    rms, applied = _rollout(pol, env)
    assert applied[0] == pytest.approx(dict(gains, lead=6, q_cutoff_hz=cut), abs=1e-12)
    ref = run_ilc("parabola", "tdilc", gains, 20, q_filter=QFilter("butter", cut), lead=6)
    np.testing.assert_allclose(rms, ref.contour_rms_um, rtol=1e-9)


def test_tuned_extended_needs_the_gains_filter_action_set():
    with pytest.raises(P.UnsupportedActionSetError, match="action_set='gains\\+filter'"):
        P.make_policy("tuned-extended", _env())


def test_an_unrepresentable_tuned_setting_fails_clearly_instead_of_clamping(tmp_path):
    env = _env(action_set="gains+filter")
    for lead, cutoff in ((91, 1.0), (6, 1.874)):
        path, _ = _tuned_file(tmp_path, "extended", lead, cutoff)
        try:
            pol = P.make_policy("tuned-extended", env, tuned=[path])
        except P.UnsupportedActionSetError as exc:
            msg = str(exc)
            assert f"lead {lead} samples" in msg and f"{cutoff:g} Hz" in msg and "Nothing is clamped" in msg
        else:  # an env that spans lead 0-300 and a continuous cutoff: the action must give the setting back
            back = env.unwrapped.action_to_gains(pol.action(1))
            assert back["lead"] == lead and back["q_cutoff_hz"] == pytest.approx(cutoff, rel=1e-3)


def test_tuned_file_of_the_other_space_is_not_used(tmp_path):
    path, _ = _tuned_file(tmp_path, "robust", lead=6, cutoff=1.0)
    doc, used = P.load_tuned("extended", [path])
    assert used == P.TUNED_PATHS["extended"] and "sector" in doc["results"]
    assert P.load_tuned("robust", [path])[1] == path


def test_tuned_file_on_other_gain_ranges_is_refused_not_passed_over(tmp_path):
    """A file of the policy's space tuned on other gain ranges used to be skipped for the packaged file."""
    path, _ = _tuned_file(tmp_path, "robust", lead=6, cutoff=1.0)
    doc = json.loads(path.read_text())
    path.write_text(json.dumps(doc | {"gain_ranges": "wide"}))
    with pytest.raises(ValueError, match=r"holds the 'robust' search on the 'wide' gain ranges, but the env maps "
                                         r"actions onto the 'standard' ones; score it with gain_ranges='wide'"):
        P.load_tuned("robust", [path])
    assert P.load_tuned("robust", [path], gain_ranges="wide")[1] == path
    assert P.load_tuned("extended", [path])[1] == P.TUNED_PATHS["extended"]  # another space's file: not this one
    with pytest.raises(ValueError, match="on the 'wide' gain ranges"):  # when the policy is made, not at its first action
        P.make_policy("tuned-robust", _env(action_set="gains+filter"), tuned=[path])


def test_tuned_fixed_reads_a_given_file(tmp_path):
    law = "tdilc"
    gains = {n: 0.0 for n in gain_names(law)} | {"kp_x": 0.4, "kp_y": 0.8}
    path = tmp_path / "fixed.json"
    path.write_text(json.dumps({"results": {"parabola": {law: {"gains": gains}}}}))
    env = _env(law=law, max_trials=1)
    pol = P.make_policy("tuned-fixed", env, tuned=[str(path)])
    assert env.unwrapped.action_to_gains(pol.action(1)) == pytest.approx(gains, abs=1e-12)


def test_default_baselines_include_the_extended_bars():
    assert P.BASELINES == ("pid-only", "paper-pdilc", "paper-ccilc", "paper-tdilc", "tuned-fixed", "schedule",
                           "tuned-extended", "tuned-robust")
    assert set(P.BUILTIN) == set(P.BASELINES)
    assert P.POLICIES["tuned-extended"].action_set == P.POLICIES["tuned-robust"].action_set == "gains+filter"
    assert P.POLICIES["tuned-fixed"].action_set is None
