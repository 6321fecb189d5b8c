"""The batched ILC run and the command line."""

import json
import subprocess
import sys

import numpy as np
import pytest

from pdilc_gym.cli import main as cli_main
from pdilc_gym.contours import make_contour
from pdilc_gym.ilc import ILCBatch, run_ilc
from pdilc_gym.laws import gains_to_array, paper_gains
from pdilc_gym.qfilters import QFilter
from pdilc_gym.stage import Stage, StageConfig


def test_batch_members_equal_single_runs_mixed_contours_gains_and_plants():
    cfg = StageConfig(plant_perturbation=0.1, encoder_resolution_um=0.5)
    stage = Stage(cfg)
    contours = [make_contour("sector"), make_contour("parabola"), make_contour("sector")]
    plants = [stage.draw_plant(np.random.default_rng(s)) for s in range(3)]
    gains = np.stack([gains_to_array(paper_gains(c.name, "pdilc"), "pdilc") * f for c, f in zip(contours, (1, 2, 3))])
    batch = ILCBatch(stage, "pdilc", contours, 3, QFilter(), lead=1)
    batch.reset(plants=plants)
    for _ in range(3):
        m = batch.step(gains)
    for i in range(3):
        single = ILCBatch(stage, "pdilc", contours[i], 1, QFilter(), lead=1)
        single.reset(plants=[plants[i]])
        for _ in range(3):
            s = single.step(gains[i : i + 1])
        np.testing.assert_allclose(s.contour_rms_um[0], m.contour_rms_um[i], rtol=1e-12)
        np.testing.assert_allclose(s.feedforward_v[0], m.feedforward_v[i], rtol=1e-12, atol=1e-15)


def test_reset_members_restarts_only_those():
    batch = ILCBatch(Stage(), "tdilc", "sector", 2)
    first = batch.reset()
    g = gains_to_array(paper_gains("sector", "tdilc"), "tdilc")
    batch.step(g)
    m = batch.step(g)
    merged = batch.reset(members=[1])
    assert merged.contour_rms_um[1] == pytest.approx(first.contour_rms_um[1], rel=1e-12)
    assert merged.contour_rms_um[0] == pytest.approx(m.contour_rms_um[0], rel=1e-12)
    np.testing.assert_array_equal(batch.feedforward_v[1], 0.0)


def test_pid_only_rms_and_zero_gains_keep_it():
    curve = run_ilc("sector", "pdilc", dict(kp_x=0, ki_x=0, kd_x=0, kp_y=0, ki_y=0, kd_y=0), trials=3)
    np.testing.assert_allclose(curve.contour_rms_um, curve.contour_rms_um[0], rtol=1e-12)
    # golden value: PID-only contour RMS on the sector, ideal sensor, nominal plant (regenerate
    # with `python -m pdilc_gym run --contour sector --trials 0 --no-sigma`)
    assert curve.contour_rms_um[0] == pytest.approx(1350.9, rel=2e-3)


def test_golden_paper_pdilc_sector_curve():
    curve = run_ilc("sector", "pdilc", "paper", trials=20)
    assert curve.contour_rms_um[0] == pytest.approx(1350.9, rel=2e-3)
    assert np.all(np.diff(curve.contour_rms_um) < 0)  # monotone decrease with the paper's gains
    assert curve.contour_rms_um[20] == pytest.approx(794.4, rel=5e-3)


def test_divergence_is_flagged_not_raised():
    gains = dict(kp_x=500.0, ki_x=0, kd_x=5.0, kp_y=500.0, ki_y=0, kd_y=5.0)
    curve = run_ilc("sector", "tdilc", gains, trials=40, q_filter=QFilter("none"))
    assert curve.diverged or curve.contour_rms_um[-1] > 100 * curve.contour_rms_um[0]
    assert np.all(np.isfinite(curve.contour_rms_um))


def test_bad_inputs_have_clear_errors():
    with pytest.raises(ValueError, match="valid: pdilc, ccilc, tdilc"):
        run_ilc("sector", "ilc")
    with pytest.raises(ValueError, match="must name exactly"):
        run_ilc("sector", "pdilc", dict(kp_x=1.0))
    with pytest.raises(ValueError, match="lead"):
        ILCBatch(Stage(), "pdilc", "sector", 1, lead=-1)
    batch = ILCBatch(Stage(), "pdilc", "sector", 1)
    with pytest.raises(RuntimeError, match="reset"):
        batch.step(np.zeros(6))
    # wrong types: a TypeError naming what is expected (they were AttributeErrors from deep inside)
    with pytest.raises(TypeError, match=r"q_filter must be a QFilter \(e.g. QFilter\('butter', cutoff_hz=2.0\)\) or None, "
                                        r"got str 'butter'"):
        run_ilc("sector", q_filter="butter")
    for bad in (None, 3.0):
        with pytest.raises(TypeError, match="must be a contour name"):
            run_ilc(bad)
    with pytest.raises(TypeError, match=r"or a sequence of them \(one per member\), got NoneType"):
        ILCBatch(Stage(), "pdilc", None, 1)
    with pytest.raises(TypeError, match=r"must be a contour name \(str\) or a Contour, got NoneType"):
        ILCBatch(Stage(), "pdilc", ["sector", None], 2)
    for names in (np.array(["sector", "parabola"]), (c for c in ("sector", "parabola"))):  # any iterable of them
        assert [c.name for c in ILCBatch(Stage(), "pdilc", names, 2).contours] == ["sector", "parabola"]
    from pdilc_gym.lifted import sigma_max

    with pytest.raises(TypeError, match="q_filter must be a QFilter"):
        sigma_max(Stage(), make_contour("sector"), "pdilc", paper_gains("sector", "pdilc"), q_filter="butter")


def test_wrong_kinds_of_argument_are_named_before_any_work():
    """A new user's slips (they failed deep inside: AttributeError on the law or the stage, numpy's seed
    error, a ufunc TypeError in StageConfig, a 0-d conversion of a gain; a stage_config beside a stage
    was silently ignored)."""
    g = paper_gains("sector", "pdilc")
    with pytest.raises(TypeError, match="law must be a law name or an object with the law protocol"):
        run_ilc("sector", None)
    with pytest.raises(TypeError, match=r"stage must be a pdilc_gym.stage.Stage \(or None\), got str"):
        run_ilc(stage="x")
    for seed in (-1, 1.5, True):
        with pytest.raises(ValueError, match="seed must be None or a non-negative integer"):
            run_ilc(seed=seed, trials=1)
    with pytest.raises(ValueError, match="give stage or stage_config, not both"):
        run_ilc(stage=Stage(), stage_config=StageConfig(noise_std_um=5.0), trials=1)
    with pytest.raises(TypeError, match=r"gains must be numbers, one per name; got kp_x=array"):
        run_ilc("sector", "pdilc", {**g, "kp_x": np.array([0.2, 0.3])})
    with pytest.raises(TypeError, match="got kp_y='0.3'"):
        gains_to_array({**g, "kp_y": "0.3"}, "pdilc")
    for kw, name in ((dict(ts_s="0.005"), "ts_s"), (dict(noise_std_um=None), "noise_std_um"),
                     (dict(saturation_v="10"), r"saturation_v \(or None: no limit\)")):
        with pytest.raises(TypeError, match=f"^{name} must be a number, got"):
            StageConfig(**kw)
    curve = run_ilc(trials=2, seed=np.int64(3), gains={**g, "kp_x": np.float32(0.25)})  # numpy numbers are numbers
    assert curve.trials_to_reduction(1) == 1 and curve.trials_to_reduction(0) == 0
    for pct in (-5, 101, float("nan"), "90"):
        with pytest.raises(ValueError, match="pct must be a number from 0 to 100"):
            curve.trials_to_reduction(pct)


def test_q_settings_that_cannot_work_are_refused_when_given():
    """A new-user trial: per-member cutoffs on a batch whose Q has none ran (and did nothing), a string cutoff
    was read as a number, and a Q that the trial length cannot realise was refused only at the first step,
    after trial 0 had run."""
    g = gains_to_array(paper_gains("sector", "pdilc"), "pdilc")
    plain = ILCBatch(Stage(), "pdilc", "sector", 2, QFilter("none"))
    plain.reset()
    with pytest.raises(ValueError, match="q_cutoff_hz sets a Butterworth Q's cutoff; this batch's Q filter is 'none'"):
        plain.step(g, q_cutoff_hz=[0.1, 0.1])
    butter = ILCBatch(Stage(), "pdilc", "sector", 2)
    butter.reset()
    with pytest.raises(TypeError, match="q_cutoff_hz must be numbers"):
        butter.step(g, q_cutoff_hz="1")
    assert plain.trial == butter.trial == 0  # nothing ran
    with pytest.raises(ValueError, match=r"q_cutoff_hz=1e-06 Hz is numerically unsound on a trial of 2800 samples.*"
                                         r"valid at q_order=3: q_cutoff_hz from"):
        ILCBatch(Stage(), "pdilc", "sector", 1, q_filter=QFilter(cutoff_hz=1e-6))
    with pytest.raises(ValueError, match="batch_size must be a positive integer, got True"):
        ILCBatch(Stage(), "pdilc", "sector", True)


def test_cli_run_json(capsys):
    assert cli_main(["run", "--contour", "sector", "--law", "pdilc", "--gains", "paper", "--trials", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["contour_rms_um"]) == 4
    assert out["contour_rms_um"][0] == pytest.approx(1350.9, rel=2e-3)
    assert set(out["sigma_max"]) >= {"x", "y", "block", "stacked"}
    assert out["sigma_max"]["block"] == max(out["sigma_max"]["x"], out["sigma_max"]["y"])
    curve = run_ilc("sector", "pdilc", "paper", trials=3)
    np.testing.assert_allclose(out["contour_rms_um"], curve.contour_rms_um, rtol=1e-12)


def test_cli_sigma_and_errors(capsys):
    assert cli_main(["sigma", "--contour", "parabola", "--law", "tdilc", "--gains",
                     "kp_x=0.3,ki_x=0.1,kd_x=0,kp_y=0.3,ki_y=0.1,kd_y=0"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"sigma_max", "contour", "law"} and "contour_rms_um" not in out
    assert cli_main(["run", "--gains", "kp_x=1"]) == 2
    assert "must name exactly" in capsys.readouterr().err
    assert cli_main(["run", "--contour", "nonexistent"]) == 2


def test_module_entry_point():
    res = subprocess.run([sys.executable, "-m", "pdilc_gym", "run", "--trials", "1", "--no-sigma"],
                         capture_output=True, text=True, timeout=120, check=True)
    assert len(json.loads(res.stdout)["contour_rms_um"]) == 2


@pytest.mark.parametrize("trials", [True, False, -1, 1.5, "3", None])
def test_run_ilc_refuses_trials_that_are_not_a_count(trials):
    """True ran one trial (a bool is an int in Python) while lead=True and seed=True were refused."""
    with pytest.raises(ValueError, match=r"trials must be a non-negative integer, got "):
        run_ilc("parabola", "tdilc", trials=trials)
