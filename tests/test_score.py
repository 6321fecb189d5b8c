"""The scoring command (pdilc_gym.baselines.score): schema, seeding, reproduction, failure isolation, CLI errors."""

import copy
import csv
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import pdilc_gym  # noqa: F401
from pdilc_gym.baselines import policies as P
from pdilc_gym.baselines import score as S
from pdilc_gym.baselines.score import cli, runner
from pdilc_gym.ilc import run_ilc
from pdilc_gym.laws import gain_names


class _SeedRecorder(gym.Wrapper):
    resets: list = []

    def reset(self, **kwargs):
        _SeedRecorder.resets.append(kwargs.get("seed", "missing"))
        return super().reset(**kwargs)


class _Broken(P.BaselinePolicy):
    name = "broken"
    description = "raises on the second step"

    def gains(self, trial):
        if trial >= 2:
            raise RuntimeError("deliberately broken policy")
        return {n: 0.0 for n in gain_names(self.settings.law)}


class _BrokenInit(P.BaselinePolicy):
    name = "broken-init"

    def __init__(self, env):
        raise ValueError("cannot build this policy")


class _MaxGains(P.FixedGainPolicy):
    name = "max-gains"

    def fixed_gains(self):
        from pdilc_gym.envs.features import GAIN_RANGES

        return {n: GAIN_RANGES[n] for n in gain_names(self.settings.law)}


def _short_contours(monkeypatch):
    """Named contours shortened to 2 s (N = 400), so the norm-optimal reference's lifted matrices are small."""
    from pdilc_gym.contours import CONTOURS, make_contour

    resolve = runner.resolve_contour
    monkeypatch.setattr(runner, "resolve_contour",
                        lambda spec: make_contour(spec, duration_s=2.0) if spec in CONTOURS else resolve(spec))


@pytest.fixture(scope="module")
def default_like(tmp_path_factory):
    """One small run through main(): three policies, reference on, two seeds, 3 trials, a 2 s parabola."""
    out = tmp_path_factory.mktemp("score")
    argv = ["--policies", "pid-only", "paper-pdilc", "paper-ccilc", "--contours", "parabola", "--laws", "pdilc",
            "ccilc", "--seeds", "0", "1", "--trials", "3", "--out", str(out), "--no-progress"]
    with pytest.MonkeyPatch.context() as mp:
        _short_contours(mp)
        assert S.main(argv) == 0
    return out, json.loads((out / "scores.json").read_text())


# ---------------------------------------------------------------------------- outputs and schema
def test_outputs_exist_and_follow_the_schema(default_like):
    out, doc = default_like
    S.validate_scores(doc)
    for name in ("scores.json", "scores.csv", "SCORES.md", "figures/scores_rms_parabola.png",
                 "figures/scores_path_parabola.png"):
        assert (out / name).is_file(), name
    assert not list(out.rglob("*.tmp"))
    assert doc["schema"] == S.SCHEMA_ID
    assert doc["package_version"] == pdilc_gym.__version__
    assert doc["config"]["seeds"] == [0, 1] and doc["config"]["trials"] == 3
    assert "git_commit" in doc
    runs = [r for r in doc["records"] if r["kind"] != "reference"]
    # pid-only on both laws, paper-pdilc on pdilc, paper-ccilc on ccilc: 4 pairs x 2 seeds
    assert len(runs) == 8
    for r in runs:
        assert r["status"] == "ok" and len(r["contour_rms_um"]) == 4 and r["trials_run"] == 3
        assert r["env_spec_kwargs"]["max_trials"] == 3 and r["env_spec_kwargs"]["law"] == r["law"]
        assert set(r["trials_to"]) == {"90", "95", "99"}
        assert r["reduction_pct"] == pytest.approx(100 * (1 - r["contour_rms_um"][-1] / r["contour_rms_um"][0]))
    ref = [r for r in doc["records"] if r["kind"] == "reference"]
    assert len(ref) == 2 and all(r["status"] == "ok" for r in ref)
    assert all(r["law"] == S.REFERENCE_NAME and r["final_rms_um"] < 0.1 * r["contour_rms_um"][0] for r in ref)
    na = {(n["policy"], n["law"]) for n in doc["not_applicable"]}
    assert na == {("paper-pdilc", "ccilc"), ("paper-ccilc", "pdilc")}
    with open(out / "scores.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(doc["records"]) and "rms_trial_3" in rows[0]


def test_markdown_table(default_like):
    out, doc = default_like
    md = (out / "SCORES.md").read_text()
    assert md.startswith("# Scores")
    assert "python -m pdilc_gym.baselines.score --policies pid-only" in md
    assert "| policy | law | final RMS [µm] |" in md
    assert S.REFERENCE_LABEL in md
    assert "figures/scores_rms_parabola.png" in md
    assert "## n/a" in md and "paper-pdilc × ccilc" in md
    s = next(x for x in doc["summary"] if x["policy"] == "paper-pdilc")
    finals = [r["final_rms_um"] for r in doc["records"] if r["policy"] == "paper-pdilc"]
    assert s["final_rms_um_mean"] == pytest.approx(np.mean(finals))
    assert f"{s['final_rms_um_mean']:.1f}" in md


def test_schema_validator_catches_problems(default_like):
    _, doc = default_like
    bad = copy.deepcopy(doc)
    del bad["records"][0]["seed"]
    bad["records"][1]["diverged"] = "no"
    bad["config"]["seeds"] = []
    errors = S.validate(bad, S.SCORES_SCHEMA)
    assert any("missing key 'seed'" in e for e in errors)
    assert any("records[1].diverged" in e for e in errors)
    assert any("config.seeds" in e for e in errors)
    with pytest.raises(ValueError, match="does not follow the schema"):
        S.validate_scores(bad)
    nan = copy.deepcopy(doc)
    nan["records"][0]["final_rms_um"] = float("nan")
    assert S.validate(nan, S.SCORES_SCHEMA)  # NaN is not a JSON number


# ---------------------------------------------------------------------------- seeds and physics
def test_seeds_are_passed_to_every_reset(monkeypatch):
    make = runner.make_env
    monkeypatch.setattr(runner, "make_env", lambda *a, **k: _SeedRecorder(make(*a, **k)))
    _SeedRecorder.resets = []
    doc = S.score(["pid-only", "schedule"], ["parabola"], ["tdilc", "pdilc"], seeds=[5, 11, 2], trials=2,
                  reference=False)
    assert len(_SeedRecorder.resets) == len(doc["records"]) == 2 * 2 * 3
    assert sorted(_SeedRecorder.resets) == sorted([5, 11, 2] * 4)
    assert [r["seed"] for r in doc["records"]] == [5, 11, 2] * 4


def test_paper_pdilc_scored_equals_the_core_learning_curve():
    doc = S.score(["paper-pdilc"], ["sector", "parabola"], ["pdilc"], seeds=[0], trials=20, reference=False)
    for r in doc["records"]:
        core = run_ilc(r["contour"], "pdilc", "paper", trials=20)
        np.testing.assert_allclose(r["contour_rms_um"], core.contour_rms_um, rtol=1e-12)
        assert r["reduction_pct"] == pytest.approx(core.reduction_pct())
        assert r["trials_to"] == {str(p): core.trials_to_reduction(p) for p in (90, 95, 99)}


def test_pid_only_scores_a_flat_curve():
    doc = S.score(["pid-only"], ["sector"], ["ccilc"], seeds=[0], trials=4, reference=False)
    (r,) = doc["records"]
    assert len(set(r["contour_rms_um"])) == 1 and r["reduction_pct"] == 0.0


def test_scores_come_from_info_not_the_reward():
    env_opts = {"reward": "neg_log_rms"}  # a different reward must not change any score
    a = S.score(["schedule"], ["parabola"], ["pdilc"], seeds=[0], trials=3, reference=False)
    b = S.score(["schedule"], ["parabola"], ["pdilc"], seeds=[0], trials=3, env_options=env_opts, reference=False)
    assert a["records"][0]["contour_rms_um"] == b["records"][0]["contour_rms_um"]


# ---------------------------------------------------------------------------- failures and divergence
def test_a_broken_policy_does_not_lose_the_others(monkeypatch, tmp_path):
    monkeypatch.setitem(P.POLICIES, "broken", _Broken)
    monkeypatch.setitem(P.POLICIES, "broken-init", _BrokenInit)
    doc = S.score(["broken", "paper-tdilc", "broken-init"], ["parabola"], ["tdilc"], seeds=[0, 1], trials=3,
                  reference=False)
    by = {}
    for r in doc["records"]:
        by.setdefault(r["policy"], []).append(r)
    assert all(r["status"] == "ok" and r["final_rms_um"] is not None for r in by["paper-tdilc"])
    assert all(r["status"] == "failed" and "deliberately broken" in r["error"] for r in by["broken"])
    assert all(r["status"] == "failed" and "cannot build" in r["error"] for r in by["broken-init"])
    assert by["broken"][0]["contour_rms_um"][:1]  # what ran before the failure is kept
    S.write_outputs(doc, tmp_path)
    md = (tmp_path / "SCORES.md").read_text()
    assert "## Failures" in md and "deliberately broken policy" in md and "| broken | tdilc | failed |" in md
    written = json.loads((tmp_path / "scores.json").read_text())
    S.validate_scores(written)
    assert sum(r["status"] == "ok" for r in written["records"]) == 2


def test_divergence_is_flagged_with_null_scores(monkeypatch, tmp_path):
    monkeypatch.setitem(P.POLICIES, "max-gains", _MaxGains)
    doc = S.score(["max-gains"], ["sector"], ["ccilc"], seeds=[0], trials=12, env_options={"q_filter": "none"},
                  reference=False)
    (r,) = doc["records"]
    assert r["status"] == "ok" and r["diverged"] and r["trials_run"] < 12
    assert r["final_rms_um"] is None and r["reduction_pct"] is None
    S.write_outputs(doc, tmp_path)
    text = (tmp_path / "scores.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert "| max-gains | ccilc | diverged |" in (tmp_path / "SCORES.md").read_text()


def test_workers_run_in_parallel_processes():
    doc = S.score(["pid-only", "paper-pdilc"], ["parabola"], ["pdilc"], seeds=[0, 1], trials=2, workers=2,
                  reference=False)
    assert [(r["policy"], r["seed"]) for r in doc["records"]] == [("pid-only", 0), ("pid-only", 1),
                                                                   ("paper-pdilc", 0), ("paper-pdilc", 1)]
    assert all(r["status"] == "ok" for r in doc["records"])


# ---------------------------------------------------------------------------- contours and CLI
def test_a_user_contour_from_a_csv_file(tmp_path):
    path = tmp_path / "bump.csv"
    path.write_text("x,y\n0,0\n10,5\n20,0\n")
    doc = S.score(["pid-only", "paper-pdilc"], [str(path)], ["pdilc"], seeds=[0], trials=2, reference=False)
    assert {r["contour"] for r in doc["records"]} == {"bump.csv"}
    assert all(r["status"] == "ok" for r in doc["records"])


def test_bad_names_give_clear_errors(capsys, tmp_path):
    assert S.main(["--policies", "nope", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "unknown policy 'nope'" in err and "pid-only" in err and "schedule" in err
    assert S.main(["--contours", "hexagon", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "unknown contour 'hexagon'" in err and "sector, parabola" in err
    assert S.main(["--contours", str(tmp_path / "nofile.csv"), "--out", str(tmp_path)]) == 2
    assert "contour CSV file not found: " in capsys.readouterr().err  # was "unknown contour"
    rows = tmp_path / "rows.csv"  # one row per sample, no time column: refused, with what the command line can do
    rows.write_text("x,y\n" + "".join(f"{40 * i / 2799:.6f},{5 * (i / 2799) ** 2:.6f}\n" for i in range(2800)))
    assert S.main(["--contours", str(rows), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "Choose: kind='timed'" in err and "on the command line: a 't_s' column makes the file a timed trajectory" in err
    rows.unlink()  # (the test's folder must hold nothing the scorer wrote)
    assert S.main(["--policies", "missing.zip", "--out", str(tmp_path)]) == 2
    assert "model file not found" in capsys.readouterr().err
    assert S.main(["--noise-std-um", "-1", "--out", str(tmp_path)]) == 2
    assert "noise_std_um" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        S.main(["--laws", "pid"])
    assert "invalid choice" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # nothing written on a usage error


def test_docs_output_writes_only_the_report(monkeypatch, tmp_path):
    monkeypatch.setattr(cli, "REPO_ROOT", tmp_path)
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "OTHER.md").write_text("keep me")
    argv = ["--policies", "pid-only", "--contours", "parabola", "--laws", "tdilc", "--seeds", "0", "--trials", "1",
            "--no-reference", "--no-progress", "--out", str(tmp_path / "docs")]
    assert S.main(argv) == 0
    files = sorted(p.relative_to(tmp_path / "docs").as_posix() for p in (tmp_path / "docs").rglob("*") if p.is_file())
    assert files == ["OTHER.md", "SCORES.md", "figures/scores_path_parabola.png", "figures/scores_rms_parabola.png"]
    assert (tmp_path / "docs" / "OTHER.md").read_text() == "keep me"


def test_seed_parsing():
    assert S._seeds(["0-2", "7,9"]) == [0, 1, 2, 7, 9]


def test_curve_metrics():
    m = S.curve_metrics([10.0, 0.5, 20.0], diverged=True)
    assert m["final_rms_um"] is None and m["reduction_pct"] is None and m["trials_to"]["90"] == 1
    m = S.curve_metrics([10.0, 0.5, 200.0], diverged=True)
    assert m["trials_to"]["95"] == 1


# ---------------------------------------------------------------------------- report text
def _md(doc, data_files=("scores.json", "scores.csv")):
    return S.render_markdown(doc, {}, list(data_files))


def test_report_text_follows_what_was_scored_and_written():
    from pdilc_gym.baselines.score.config import MAX_DETAILED_CONTOURS, SAME_EPISODE_NOTE

    one = S.score(["pid-only"], ["parabola"], ["tdilc"], seeds=[0], trials=1, reference=False)
    md = _md(one)
    assert "lifted-model update" not in md and S.REFERENCE_LABEL not in md  # --no-reference: no reference paragraph
    row = next(line for line in md.splitlines() if line.startswith("| pid-only | tdilc |"))
    assert "±" not in row  # one seed: no sample standard deviation
    assert f"env options: defaults; {SAME_EPISODE_NOTE}." in md  # nominal, noise-free: the seeds are alike
    assert "Best in the action space (the lowest mean final RMS of the policies with no divergence or failure)" in md
    many = copy.deepcopy(one)
    many["config"]["contours"] = [f"c{i}" for i in range(MAX_DETAILED_CONTOURS + 1)]
    assert "every run's numbers are in scores.json and scores.csv." in _md(many)
    no_data = _md(many, data_files=())
    assert "[`scores.json`]" not in no_data and "this run wrote no data files (`--no-data`)" in no_data
    assert "* Data: none written (`--no-data`" in no_data  # docs/SCORES.md did not say why it had no data files
    # more contours than detailed and no suite: the summary over every contour (the report had no result at all)
    assert f"## All {MAX_DETAILED_CONTOURS + 1} contours" in no_data and "| pid-only | tdilc | 1 |" in no_data
    two = S.score(["pid-only"], ["parabola"], ["tdilc"], seeds=[0, 1], trials=1, env_options={"noise_std_um": 0.5},
                  reference=False)
    md = _md(two)
    row = next(line for line in md.splitlines() if line.startswith("| pid-only | tdilc |"))
    assert row.count("±") == 2 and SAME_EPISODE_NOTE not in md  # two seeds with noise: a spread, distinct episodes


def test_report_says_which_policies_set_their_own_lead():
    """``--lead``/``--q-cutoff-hz`` are the env's defaults; a policy whose action chooses them ignores them,
    and the report says so next to the env options."""
    one = S.score(["pid-only"], ["parabola"], ["tdilc"], seeds=[0], trials=1, reference=False)
    doc = copy.deepcopy(one)
    doc["config"]["env_options"] = {"lead": 50}
    assert "does not act on" not in _md(doc)
    doc["config"]["policies"] = ["paper-tdilc", "tuned-extended"]
    assert ("env options: `lead=50` (`lead` does not act on tuned-extended: their actions choose the lead and the "
            "Q cutoff at every trial)") in _md(doc)
    from pdilc_gym.baselines.score.report import _env_options_text

    model = str(Path(__file__).resolve().parents[1] / "agents" / "models" / "ppo_pdilc_bench_v2_s0" / "model.zip")
    text = _env_options_text({"policies": [model, "paper-pdilc", "gone/model.zip"], "env_options": {"q_cutoff_hz": 2.0}})
    assert text == (f"`q_cutoff_hz=2.0` (`q_cutoff_hz` does not act on {model}: their actions choose the lead and the Q "
                    "cutoff at every trial)")


def test_the_scorer_and_the_agents_report_share_the_same_episode_rule():
    from pdilc_gym.agents import report as agents_report
    from pdilc_gym.baselines.score.config import ROBUST_OPTIONS, SAME_EPISODE_NOTE, nominal_noise_free

    for opts in ({}, {"saturation_v": 5.0}, {"noise_std_um": 0.5}, {"encoder_resolution_um": 0.5}, ROBUST_OPTIONS):
        s = {"env_options": opts, "contours": ["sector"], "seeds": [0, 1], "elapsed_s": 1.0, "notes": [], "rows": []}
        text = "\n".join(agents_report._section_suite("paper", s, {}))
        assert (f"* {SAME_EPISODE_NOTE}" in text) == nominal_noise_free(opts) == (not set(opts) - {"saturation_v"})


def test_the_rms_figure_draws_the_mean_of_every_seed_apart_from_the_survivors():
    """After a seed diverged the mean line went on over the survivors, as if the policy had converged, and nothing
    explained the crosses or the band (a figures review)."""
    from pdilc_gym.baselines.score.plots import _draw_policy, figure

    ax = figure((4, 3)).subplots()
    rs = [dict(diverged=False, contour_rms_um=[10.0, 5.0, 2.0, 1.0]), dict(diverged=True, contour_rms_um=[10.0, 300.0])]
    seen = _draw_policy(ax, rs, "C0", "p", 0.0)
    assert seen == {"partial", "band", "diverged"}
    solid, dashed, cross = ax.lines
    assert list(solid.get_xdata()) == [0, 1] and list(solid.get_ydata()) == [10.0, 152.5]  # both seeds ran trial 1
    assert solid.get_linestyle() == "-" and dashed.get_linestyle() == "--" and list(dashed.get_xdata()) == [1, 2, 3]
    assert cross.get_marker() == "x" and list(cross.get_ydata()) == [300.0]
    assert _draw_policy(figure((4, 3)).subplots(), rs[:1], "C0", "p", 0.0) == set()
