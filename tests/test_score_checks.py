"""What the scorer refuses before any run: a model under a law it was not trained for, unreadable or
incomplete ``--tuned`` files, a run where nothing applies (the command line: exit 2, nothing written)."""

import json

import gymnasium as gym
import pytest

import pdilc_gym  # noqa: F401
from pdilc_gym.baselines import score as S
from pdilc_gym.baselines.score import main as score_main
from pdilc_gym.baselines.score.runner import model_action_sets

sb3 = pytest.importorskip("stable_baselines3")


@pytest.fixture(scope="module")
def pdilc_filter_model(tmp_path_factory):
    """An 8-action PDILC gains+filter model with the trainer's record beside it (8 actions also fit CCILC's gains)."""
    folder = tmp_path_factory.mktemp("model")
    env = gym.make("PDILCStage-v0", contour="sector", law="pdilc", max_trials=2, action_set="gains+filter")
    sb3.PPO("MlpPolicy", env, n_steps=8, batch_size=8, seed=0, device="cpu",
            policy_kwargs={"net_arch": [8]}).save(folder / "model.zip")
    (folder / "config.json").write_text(json.dumps({"env_spec_kwargs": env.unwrapped.config.to_kwargs()}))
    return folder


def test_a_recorded_model_runs_on_its_own_law_and_action_set_only(pdilc_filter_model, tmp_path):
    path = str(pdilc_filter_model / "model.zip")
    assert model_action_sets(path, {}) == {"pdilc": "gains+filter"}
    doc = S.score([path], ["sector"], ["pdilc", "ccilc", "tdilc"], seeds=[0], trials=2, reference=False)
    assert {(r["law"], r["env_spec_kwargs"]["action_set"]) for r in doc["records"]} == {("pdilc", "gains+filter")}
    reasons = {n["law"]: n["reason"] for n in doc["not_applicable"]}
    assert reasons["ccilc"] == reasons["tdilc"] == ("the model was trained for pdilc with action_set='gains+filter' "
                                                    "(its training record)")
    # without the record the same file is matched by its shape: 8 actions run as CCILC's gains too
    bare = tmp_path / "bare.zip"
    bare.write_bytes((pdilc_filter_model / "model.zip").read_bytes())
    assert model_action_sets(str(bare), {}) == {"ccilc": "gains", "pdilc": "gains+filter", "tdilc": "gains+filter"}


def test_a_recorded_model_in_another_action_set_is_nothing_to_score(pdilc_filter_model, tmp_path):
    path = str(pdilc_filter_model / "model.zip")
    with pytest.raises(ValueError, match=r"nothing to score: .*trained for pdilc with action_set='gains\+filter' "
                                         r"\(its training record\); this run asks for action_set='gains'"):
        S.score([path], ["sector"], ["pdilc"], seeds=[0], trials=2, reference=False,
                env_options={"action_set": "gains"})


def test_tuned_files_are_checked_before_any_run(tmp_path, capsys):
    out = tmp_path / "out"
    text = tmp_path / "notes.json"
    text.write_text("# not JSON")
    base = ["--policies", "tuned-fixed", "--contours", "sector", "--laws", "pdilc", "--seeds", "0", "--out", str(out),
            "--no-progress", "--no-reference"]
    assert score_main(base + ["--tuned", str(text)]) == 2
    assert "not a data file of pdilc_gym.baselines.tune (JSONDecodeError" in capsys.readouterr().err
    partial = tmp_path / "partial.json"
    partial.write_text(json.dumps({"results": {"sector": {"ccilc": {"gains": {}}}}}))
    assert score_main(base + ["--tuned", str(partial)]) == 2
    err = capsys.readouterr().err
    assert f"{partial} has no entry for contour 'sector' and law 'pdilc' (tuned-fixed)" in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


@pytest.mark.parametrize("policy,key,value,message", [
    ("tuned-fixed", "kp_x", float("nan"), "gain kp_x=nan is outside its action range [0, 3.2]"),
    ("tuned-fixed", "kp_x", -5, "gain kp_x=-5.0 is outside its action range [0, 3.2]"),
    ("tuned-fixed", "ki_y", 1e300, "gain ki_y=1e+300 is outside its action range [0, 1.6]"),
    ("tuned-fixed", "kp_x", "0.2", "kp_x='0.2' must be a number"),
    ("tuned-extended", "lead", 301, "lead"),
    ("tuned-extended", "q_cutoff_hz", 50.0, "q_cutoff_hz=50.0 is outside the action's range"),
])
def test_a_tuned_setting_outside_the_action_ranges_is_refused_before_any_run(policy, key, value, message, tmp_path,
                                                                               capsys):
    """Only the file's structure was checked: NaN, -5 or 1e300 failed every run after the work began."""
    from pdilc_gym.baselines.policies import POLICIES, load_tuned

    doc, _ = load_tuned(POLICIES[policy].space)
    entry = doc["results"]["sector"]["pdilc"]
    (entry["gains"] if key in entry["gains"] else entry)[key] = value
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    out = tmp_path / "out"
    assert score_main(["--policies", policy, "--tuned", str(path), "--contours", "sector", "--laws", "pdilc", "--seeds",
                       "0", "--trials", "2", "--out", str(out), "--no-progress", "--no-reference"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path} [sector][pdilc]: ") and message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("option", [["--env-kwarg", "q_cutoff_hz=1e-9"], ["--q-cutoff-hz", "1e-9"]])
def test_a_q_filter_the_envs_cannot_build_is_refused_before_any_run(option, tmp_path, capsys):
    out = tmp_path / "out"
    assert score_main(["--policies", "paper-pdilc", "--contours", "sector", "--laws", "pdilc", "--seeds", "0", "--trials",
                       "1", "--out", str(out), "--no-progress", "--no-reference", *option]) == 2
    err = capsys.readouterr().err
    assert "at the configured cutoff 1e-09 Hz: the Q filter cannot be built for trials of 2800 samples" in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


@pytest.mark.parametrize("space,ranges,args,message", [
    ("robust", "wide", ["--policies", "tuned-robust"],
     "tuned-robust searched on the 'wide' gain ranges but the runs use 'standard'; add --gain-ranges wide"),
    ("fixed", "standard", ["--policies", "tuned-fixed", "--gain-ranges", "wide"],
     "tuned-fixed searched on the 'standard' gain ranges but the runs use 'wide'"),
    ("robust", "standard", ["--policies", "tuned-fixed"],
     "the data of tuned-robust, which is not among the policies scored; add tuned-robust to --policies"),
    ("nonsense", "standard", ["--policies", "tuned-fixed"], "search space 'nonsense' is read by no baseline (valid: "),
])
def test_a_tuned_file_the_runs_would_not_read_is_refused(tmp_path, capsys, space, ranges, args, message):
    """The scores must come from the file the report names: a file that no policy would read (another
    policy's, or one tuned on other gain ranges, which fell back to the packaged file) is refused."""
    out = tmp_path / "out"
    path = tmp_path / "t.json"
    doc = {"results": {"sector": {"pdilc": {"gains": {}, "lead": 1, "q_cutoff_hz": 0.5}}}, "gain_ranges": ranges}
    path.write_text(json.dumps(doc if space == "fixed" else doc | {"space": space}))
    assert score_main(args + ["--contours", "sector", "--laws", "pdilc", "--seeds", "0", "--out", str(out),
                              "--no-progress", "--no-reference", "--tuned", str(path)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and not out.exists()


def test_two_tuned_files_of_one_policy_are_refused(tmp_path, capsys):
    paths = []
    for k in range(2):
        paths.append(tmp_path / f"t{k}.json")
        paths[-1].write_text(json.dumps({"results": {"sector": {"pdilc": {"gains": {}}}}}))
    assert score_main(["--policies", "tuned-fixed", "--contours", "sector", "--laws", "pdilc", "--seeds", "0",
                       "--out", str(tmp_path / "out"), "--no-progress", "--tuned", *map(str, paths)]) == 2
    assert f"--tuned {paths[0]} and {paths[1]} are both data of tuned-fixed: give one" in capsys.readouterr().err


def test_nothing_to_score_is_an_error_with_the_reasons(tmp_path, capsys):
    out = tmp_path / "out"
    assert score_main(["--policies", "paper-ccilc", "--laws", "pdilc", "--contours", "sector", "--seeds", "0",
                       "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "nothing to score: paper-ccilc (pdilc): paper-ccilc applies to ccilc only" in err and not out.exists()
