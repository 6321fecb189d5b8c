"""Scoring suites (python -m pdilc_gym.baselines.score --suite paper | generalization | robust)."""

import json

import numpy as np
import pytest

import pdilc_gym  # noqa: F401
from pdilc_gym import contours as C
from pdilc_gym.baselines import score as S
from pdilc_gym.baselines.score import runner, suites

TINY = ["--policies", "pid-only", "paper-tdilc", "--laws", "tdilc", "--seeds", "0", "1", "--trials", "3",
        "--no-reference", "--no-progress"]


def _short_named(monkeypatch):
    resolve = runner.resolve_contour
    monkeypatch.setattr(runner, "resolve_contour", lambda spec: C.make_contour(spec, duration_s=2.0)
                        if isinstance(spec, str) and spec in C.CONTOURS else resolve(spec))


def test_suite_summary_statistics_against_the_records(tmp_path, monkeypatch):
    _short_named(monkeypatch)
    out = tmp_path / "paper"
    assert S.main(TINY + ["--suite", "paper", "--out", str(out)]) == 0
    doc = json.loads((out / "scores.json").read_text())
    assert doc["config"]["suite"] == "paper" and doc["config"]["contours"] == ["sector", "parabola"]
    S.validate_scores(doc)
    rows = {(s["policy"], s["law"]): s for s in doc["suite_summary"]}
    for (policy, law), s in rows.items():
        recs = [r for r in doc["records"] if r["policy"] == policy and r["law"] == law]
        finals = np.array([r["final_rms_um"] for r in recs])
        assert s["n_runs"] == len(recs) == 4 and s["n_contours"] == 2 and s["n_diverged"] == 0
        assert s["final_rms_um_mean"] == pytest.approx(finals.mean(), rel=1e-12)
        assert s["final_rms_um_median"] == pytest.approx(np.median(finals), rel=1e-12)
        assert s["final_rms_um_worst"] == pytest.approx(finals.max(), rel=1e-12)
        for p in ("90", "99", "99.9"):
            hits = []
            for r in recs:
                c = r["contour_rms_um"]
                j = next((j for j, v in enumerate(c) if v <= c[0] * (1 - float(p) / 100)), None)
                if j is not None:
                    hits.append(j)
            assert s["trials_to_reached"][p] == len(hits)
            assert s["trials_to_mean"][p] == (pytest.approx(np.mean(hits)) if hits else None)
    assert rows[("pid-only", "tdilc")]["trials_to_reached"]["90"] == 0  # no learning, no reduction
    md = (out / "SCORES.md").read_text()
    assert "## Suite `paper`" in md and "| trials to 90 % | trials to 99 % | trials to 99.9 % |" in md


def test_without_suite_the_report_is_todays(tmp_path, monkeypatch):
    _short_named(monkeypatch)
    assert S.main(TINY + ["--contours", "parabola", "--out", str(tmp_path / "o")]) == 0
    doc = json.loads((tmp_path / "o" / "scores.json").read_text())
    assert "suite_summary" not in doc and doc["config"]["suite"] is None
    assert "## Suite" not in (tmp_path / "o" / "SCORES.md").read_text()


def test_robust_suite_sets_the_stage_options(tmp_path, monkeypatch):
    _short_named(monkeypatch)
    out = tmp_path / "robust"
    assert S.main(TINY + ["--suite", "robust", "--out", str(out)]) == 0
    doc = json.loads((out / "scores.json").read_text())
    assert doc["config"]["env_options"] == {"plant_perturbation": 0.2, "encoder_resolution_um": 0.5,
                                            "noise_std_um": 0.5}
    kw = doc["records"][0]["env_spec_kwargs"]
    assert kw["plant_perturbation"] == 0.2 and kw["encoder_resolution_um"] == 0.5 and kw["noise_std_um"] == 0.5
    # perturbed plants: the seeds differ (they did not on the nominal stage)
    pid = [r["final_rms_um"] for r in doc["records"] if r["policy"] == "pid-only" and r["contour"] == "sector"]
    assert pid[0] != pid[1]


def test_suite_and_contours_are_exclusive(tmp_path, capsys):
    assert S.main(TINY + ["--suite", "paper", "--contours", "sector", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip() == "error: --suite paper sets the contours; drop --contours"


def test_generalization_runs_the_test_split_through_the_adapter(tmp_path, monkeypatch):
    test_split = [C.make_contour("line", duration_s=2.0, name="test/line/000"),
                  C.make_contour("parabola", duration_s=2.0, name="test/smooth/001")]
    monkeypatch.setattr(C, "split_contours", lambda split: list(test_split) if split == "test" else [], raising=False)
    out = tmp_path / "gen"
    assert S.main(TINY + ["--suite", "generalization", "--out", str(out)]) == 0
    doc = json.loads((out / "scores.json").read_text())
    assert doc["config"]["contours"] == ["test/line/000", "test/smooth/001"]
    assert {r["contour"] for r in doc["records"]} == {"test/line/000", "test/smooth/001"}
    assert all(s["n_contours"] == 2 and s["n_runs"] == 4 for s in doc["suite_summary"])
    assert runner.contour_label("test/smooth/001") == "test/smooth/001"  # a split spec resolves by name
    assert suites.suite_contours("robust")[0][2:] == test_split


def test_a_suite_run_on_a_changed_stage_says_so(tmp_path, monkeypatch):
    """The report named the suite's stage ('nominal stage', 'plant_perturbation=0.2') whatever the command line's
    stage options had made of it (a new-user trial)."""
    _short_named(monkeypatch)
    out = tmp_path / "noisy"
    assert S.main(TINY + ["--suite", "paper", "--noise-std-um", "0.5", "--out", str(out)]) == 0
    md = (out / "SCORES.md").read_text()
    assert ("The paper's contours (sector, parabola), on a stage this run changed from the suite's: "
            "`noise_std_um=0.5` (not the `paper` suite's numbers)") in md
    assert "nominal stage" not in md.split("## Suite `paper`", 1)[1].split("\n\n", 2)[1]
    assert S.suite_changes("robust", {"plant_perturbation": 0.2, "noise_std_um": 0.5, "divergence_factor": 10.0}) == {}
    assert S.suite_changes("robust", {"plant_perturbation": 0.1}) == {"plant_perturbation": 0.1}
    assert S.suite_changes("generalization", {"divergence_factor": 1000}) == {"divergence_factor": 1000}


def test_the_suite_summary_ranks_the_policies_whose_every_run_finished_first():
    """suite_summary sorted by the survivors' mean: a policy with 3 of 4 runs diverged ranked first."""
    def rec(policy, final, diverged):
        curve = [100.0, 2000.0] if diverged else [100.0, 50.0, final]
        return dict(policy=policy, kind="baseline", contour="sector", law="pdilc", seed=0, status="ok",
                    diverged=diverged, contour_rms_um=curve, final_rms_um=None if diverged else final,
                    reduction_pct=None if diverged else 100 * (1 - final / 100), trials_to=None)

    recs = [rec("wild", 0.5, False)] + [rec("wild", None, True)] * 3 + [rec("steady", 10.0, False)] * 4
    assert [s["policy"] for s in suites.suite_summary(recs)] == ["steady", "wild"]
    (steady,) = [s for s in S.summarise(recs) if s["policy"] == "steady"]
    (wild,) = [s for s in S.summarise(recs) if s["policy"] == "wild"]
    assert steady["mean_curve_um"] == [100.0, 50.0, 10.0]
    assert wild["mean_curve_um"] == [100.0, (50.0 + 3 * 2000.0) / 4, (0.5 + 3 * 2000.0) / 4]  # the diverged held


def test_a_diverged_run_ranks_above_every_finished_one_in_the_median_and_the_worst():
    """The suite's median and worst left out diverged runs, so its worst (387 µm) was not the worst (two runs
    diverged past 950 µm) and diverging on the hardest contours lowered both (a new-user trial): a diverged run now
    ranks above every finished one; the mean stays the finished runs'. Checked against a brute-force ranking."""
    from pdilc_gym.baselines.score import suite_summary
    from pdilc_gym.baselines.score.report import render_summary

    finals = [5.0, 1.0, 4.0, 2.0, 3.0]
    recs = [{"policy": "p", "law": "pdilc", "kind": "baseline", "status": "ok", "diverged": False, "contour": f"c{i}",
             "contour_rms_um": [100.0, v]} for i, v in enumerate(finals)]
    recs += [{"policy": "p", "law": "pdilc", "kind": "baseline", "status": "ok", "diverged": True, "contour": "d",
              "contour_rms_um": [100.0, 5000.0]}]
    (s,) = suite_summary(recs)
    ranked = sorted(finals) + [float("inf")]  # brute force: the diverged run last
    assert s["final_rms_um_median"] == pytest.approx((ranked[2] + ranked[3]) / 2) == 3.5  # was 3.0 without it
    assert s["final_rms_um_worst"] is None and s["final_rms_um_mean"] == pytest.approx(3.0) and s["n_diverged"] == 1
    table = "\n".join(render_summary("t", "w", [s], {}))
    assert "| p | pdilc | 6 | 3.00 | 3.50 | diverged | 1/6 |" in table
    (s,) = suite_summary(recs[:2] + recs[-1:] * 2)  # two of four diverged: the median falls on one
    assert s["final_rms_um_median"] is None and "| diverged | diverged | 2/4 |" in "\n".join(render_summary("t", "w", [s], {}))
    (s,) = suite_summary(recs[:5])  # none diverged: the numbers as before
    assert s["final_rms_um_median"] == 3.0 and s["final_rms_um_worst"] == 5.0
