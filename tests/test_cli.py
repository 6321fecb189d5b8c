"""Command line (python -m pdilc_gym run|sigma): every bad argument is one ``error:`` line and exit 2,
checked before any work; good runs print JSON."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from pdilc_gym import cli
from pdilc_gym.ilc import ILCBatch
from pdilc_gym.laws import paper_gains
from pdilc_gym.stage import Stage


def _main(argv, capsys):
    try:
        code = cli.main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if a bad argument lets a trial or the lifted analysis start."""
    def boom(*a, **k):
        raise AssertionError("work started before the arguments were checked")
    monkeypatch.setattr(cli, "run_ilc", boom)
    monkeypatch.setattr(cli, "LiftedModel", boom)


@pytest.fixture
def csv_files(tmp_path):
    (tmp_path / "huge.csv").write_text("x,y\n0,0\n1e9,1e9\n")
    (tmp_path / "e308.csv").write_text("x,y\n0,0\n1e+308,5\n")  # an OverflowError traceback in the segments
    (tmp_path / "span.csv").write_text("x,y\n-1e308,0\n1e308,5\n")  # an extent beyond the float range
    (tmp_path / "nan.csv").write_text("x,y\n0,0\nnan,1\n")
    (tmp_path / "garbage.csv").write_bytes(b"garbage\n\x00\x01\x02")
    (tmp_path / "utf16.csv").write_bytes("x,y\n0,0\n1,1\n".encode("utf-16"))
    (tmp_path / "folder").mkdir()
    return tmp_path


BAD = [
    (["run", "--trials", "-1"], r"--trials: must be >= 0, got -1"),
    (["run", "--trials", "1e3"], r"--trials: '1e3' is not an integer"),
    (["run", "--trials", "1000000"], r"--trials must be from 0 to 100000"),
    (["run", "--lead", "-1"], r"--lead: must be >= 0, got -1"),
    (["sigma", "--lead", "-3"], r"--lead: must be >= 0"),
    (["run", "--lead", "2800"], r"--lead must be from 0 to N - 1 = 2799 samples for contour 'sector', got 2800"),
    (["sigma", "--lead", "99999"], r"--lead must be from 0 to N - 1 = 2799"),
    (["run", "--q-cutoff-hz", "0"], r"q_cutoff_hz must be a positive frequency in Hz, got 0.0"),
    (["run", "--q-cutoff-hz", "-2"], r"q_cutoff_hz must be a positive"),
    (["run", "--q-cutoff-hz", "150"], r"below the Nyquist rate 100.0 Hz \(valid: 0 < q_cutoff_hz < 100 Hz"),
    (["run", "--q-cutoff-hz", "100"], r"below the Nyquist rate"),
    (["run", "--q-cutoff-hz", "nan"], r"--q-cutoff-hz: must be a finite number, got 'nan'"),
    (["run", "--q-cutoff-hz", "inf"], r"--q-cutoff-hz: must be a finite number"),
    (["run", "--q-order", "9"], r"q_order must be an integer from 1 to 8, got 9"),
    # cutoff and order of a Q that has none were dropped without a word
    (["run", "--q-filter", "paper-eq17", "--q-cutoff-hz", "2"],
     r"--q-cutoff-hz sets the Butterworth Q; --q-filter paper-eq17 has no cutoff or order"),
    (["sigma", "--q-filter", "none", "--q-order", "4", "--q-cutoff-hz", "1"], r"--q-cutoff-hz and --q-order set the"),
    (["run", "--q-order", "x"], r"--q-order: invalid int value: 'x'"),
    (["run", "--q-order", "8", "--q-cutoff-hz", "0.01"], r"numerically unsound .* valid at q_order=8: q_cutoff_hz from"),
    (["run", "--contour", "bogus"], r"unknown contour 'bogus'; valid names: sector, parabola, circle"),
    (["run", "--law", "bogus"], r"--law: invalid choice: 'bogus' \(choose from 'pdilc', 'ccilc', 'tdilc'\)"),
    (["run", "--q-filter", "bessel"], r"--q-filter: invalid choice: 'bessel' \(choose from 'none'"),
    (["run", "--contour", "circle", "--law", "pdilc"],
     r"law pdilc cannot use contour 'circle'.*built in: sector, parabola, line, polygon, spline\); ccilc and tdilc"),
    (["sigma", "--contour", "figure-eight"], r"law pdilc cannot use contour 'figure-eight'"),
    (["run", "--seed", "-1"], r"--seed: must be >= 0, got -1"),
    (["run", "--noise-std-um", "nan"], r"--noise-std-um: must be a finite number"),
    (["run", "--noise-std-um", "-1"], r"noise_std_um must be from 0 to 50000 µm \(the stage's stroke"),
    # beyond the stroke: the trial overflowed into inf, a half-written JSON and a traceback
    (["run", "--noise-std-um", "1e200", "--no-sigma"], r"noise_std_um must be from 0 to 50000 µm"),
    (["run", "--encoder-resolution-um", "1e9"], r"encoder_resolution_um must be from 0 to 50000 µm"),
    (["run", "--gains", "kp_x=1,ki_x=0,kd_x=0,kp_y=1,ki_y=0,kd_y=0,kp_x=2", "--law", "tdilc"],
     r"--gains names 'kp_x' twice; give each gain once"),
    (["run", "--encoder-resolution-um", "inf"], r"--encoder-resolution-um: must be a finite number"),
    (["run", "--saturation-v", "-1"], r"saturation_v must be None or a positive number of volts"),
    (["run", "--saturation-v", "nan"], r"--saturation-v: must be a finite number"),
    (["run", "--plant-perturbation", "2"], r"plant_perturbation must be a relative spread in \[0, 1\)"),
    (["run", "--gains", "kp_x=nan,ki_x=0,kd_x=0,kp_y=1,ki_y=0,kd_y=0", "--law", "tdilc"],
     r"--gains value for 'kp_x' must be finite"),
    (["run", "--gains", "kp_x=1", "--law", "tdilc"], r"kp_x|gain"),
    (["run", "--gains", "kp_x:1"], r"is not name=value; valid names for pdilc"),
    (["run", "--gains", "kp_x=1_0,ki_x=0,kd_x=0,kp_y=1,ki_y=0,kd_y=0", "--law", "tdilc"],
     r"--gains value for 'kp_x' is not a number: '1_0'"),  # float() read it as 10
    (["run", "--seed", "1_0"], r"--seed: '1_0' is not an integer"),  # int() read it as 10
    (["run", "--q-order", "1_0"], r"--q-order: invalid int value: '1_0'"),
    (["run", "--noise-std-um", "0_5"], r"--noise-std-um: '0_5' is not a number"),  # float() read it as 5
    (["run", "--divergence-factor", "1_0"], r"--divergence-factor: must be a finite number > 1 or 'none', got '1_0'"),
    (["run", "--divergence-factor", "1"], r"--divergence-factor: must be a finite number > 1 or 'none', got '1'"),
    (["run", "--divergence-factor", "nan"], r"--divergence-factor: must be a finite number > 1 or 'none'"),
    (["run", "--divergence-factor", "x"], r"--divergence-factor: must be a finite number > 1 or 'none', got 'x'"),
    (["sigma", "--divergence-factor", "10"], r"unrecognized arguments: --divergence-factor 10"),
    (["sigma", "--trials", "3"], r"unrecognized arguments: --trials 3"),  # run-only options: sigma refuses them
    (["sigma", "--no-sigma"], r"unrecognized arguments: --no-sigma"),
    # the nonlinear stage's options do not change the linear analysis: they were accepted and left out
    (["sigma", "--noise-std-um", "1"], r"sigma analyses the linear, noise-free loop: --noise-std-um would not change"),
    (["sigma", "--encoder-resolution-um", "1", "--saturation-v", "1e-300"],
     r"--encoder-resolution-um, --saturation-v would not change it"),
    (["run", "--bogus-option", "1"], r"unrecognized arguments: --bogus-option 1"),
    ([], r"the following arguments are required: command"),
]


@pytest.mark.parametrize("argv,message", BAD, ids=[" ".join(a) or "no-command" for a, _ in BAD])
def test_bad_argument_is_one_error_line_and_exit_2(argv, message, capsys, no_work):
    code, out, err = _main(argv, capsys)
    assert code == 2
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert re.search(message, lines[0]), lines[0]
    assert "Traceback" not in err


@pytest.mark.parametrize("name,message", [
    ("huge.csv", r"exceeds the 50 mm stroke"),
    ("e308.csv", r"e308.csv: contour 'e308.csv' exceeds the 50 mm stroke: x extent 1e\+308 mm"),
    ("span.csv", r"span.csv: contour 'span.csv' exceeds the 50 mm stroke: x extent inf mm"),
    ("nan.csv", r"nan.csv: line 3: column 1 is not finite"),
    ("garbage.csv", r"garbage.csv"),
    ("utf16.csv", r"utf16.csv: the file is UTF-16 text; save it as UTF-8"),  # the CSV reader names the encoding
    ("missing.csv", r"not found: .*missing.csv"),
    ("folder", r"is a directory; give a contour name"),
])
def test_bad_contour_files(name, message, csv_files, capsys, no_work):
    code, out, err = _main(["run", "--contour", str(csv_files / name)], capsys)
    assert code == 2 and out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and re.search(message, lines[0]), err


def test_lead_up_to_the_core_limit(capsys):
    code, out, err = _main(["run", "--lead", "40", "--trials", "2", "--no-sigma"], capsys)
    assert code == 0 and err == ""
    res = json.loads(out)
    assert res["lead"] == 40 and len(res["contour_rms_um"]) == 3 and all(np.isfinite(res["contour_rms_um"]))
    # 300 samples (1.5 s): works where the core allows it, else one error line naming the core's limit
    try:
        ILCBatch(Stage(), "pdilc", "sector", 1, None, 300)
        core_ok = True
    except ValueError:
        core_ok = False
    code, out, err = _main(["sigma", "--lead", "300"], capsys)
    if core_ok:
        assert code == 0 and json.loads(out)["lead"] == 300
    else:
        assert code == 2 and err.startswith("error: lead must be") and len(err.splitlines()) == 1


def test_good_run_prints_json_with_the_settings(capsys):
    code, out, err = _main(["run", "--contour", "sector", "--law", "pdilc", "--trials", "3", "--q-order", "8",
                            "--q-cutoff-hz", "0.3", "--lead", "2"], capsys)
    assert code == 0 and err == ""
    res = json.loads(out)
    assert res["q_filter"] == "butter(8, 0.3 Hz, zero-phase, gust)" and res["lead"] == 2
    assert len(res["contour_rms_um"]) == 4 and res["contour_rms_um"][3] < res["contour_rms_um"][0]
    assert set(res["sigma_max"]) >= {"x", "y", "block"}


def test_paper_gains_on_a_contour_without_a_table_row_say_they_are_the_sectors(capsys):
    code, out, err = _main(["run", "--contour", "line", "--trials", "1", "--no-sigma"], capsys)
    assert code == 0
    assert err.strip() == ("note: Table 1 has no row for 'line'; --gains paper uses the sector's "
                           "(kp_x=0.2, ki_x=0.1, kd_x=0, kp_y=0.2, ki_y=0.1, kd_y=0)")
    assert json.loads(out)["gains"] == paper_gains("sector", "pdilc")
    code, out, err = _main(["run", "--contour", "parabola", "--trials", "1", "--no-sigma"], capsys)
    assert code == 0 and err == ""  # a Table 1 contour: its own row, no note


#: TDILC gains whose run grows past 10 x trial 0's contour RMS at trial 9 (and past 2000 x by trial 20).
GROWING = ["run", "--law", "tdilc", "--gains", "kp_x=6,ki_x=3,kd_x=3,kp_y=6,ki_y=3,kd_y=3", "--trials", "20",
           "--no-sigma"]


def test_run_applies_the_projects_divergence_rule(capsys):
    from pdilc_gym.divergence import DIVERGENCE_FACTOR, is_diverged

    code, out, err = _main(GROWING, capsys)
    assert code == 0 and err == ""
    res = json.loads(out)
    rms = np.array(res["contour_rms_um"])
    assert res["diverged"] is True and res["divergence_factor"] == DIVERGENCE_FACTOR == 10
    flags = is_diverged(rms, rms[0]).tolist()  # the envs' rule: the run stops at its first flagged trial
    assert flags[-1] and not any(flags[:-1]) and len(rms) < 21
    code, out, err = _main([*GROWING, "--divergence-factor", "none"], capsys)  # only a numerical blow-up stops it
    res = json.loads(out)
    assert code == 0 and res["diverged"] is False and res["divergence_factor"] is None
    assert len(res["contour_rms_um"]) == 21 and res["contour_rms_um"][-1] > 1000 * res["contour_rms_um"][0]
    code, out, err = _main([*GROWING, "--divergence-factor", "1e6"], capsys)
    assert code == 0 and json.loads(out)["diverged"] is False


def test_csv_contour_and_help_texts(tmp_path, capsys):
    path = tmp_path / "path.txt"  # any existing file is read as CSV
    path.write_text("x,y\n0,0\n5,2\n10,3\n")
    code, out, err = _main(["run", "--contour", str(path), "--trials", "1", "--no-sigma"], capsys)
    assert code == 0, err
    assert json.loads(out)["contour"] == "path.txt"
    with pytest.raises(SystemExit):
        cli.main(["run", "--help"])
    text = capsys.readouterr().out
    for option in ("--lead", "--q-cutoff-hz", "--q-order", "--seed", "--trials", "--divergence-factor"):
        assert option in text
    assert not re.search(r"\bD\d+\b|#\d+|issue", text)  # no decision codes or issue numbers


def test_module_entry_point_exit_code_and_no_traceback():
    proc = subprocess.run([sys.executable, "-m", "pdilc_gym", "run", "--q-cutoff-hz", "150"],
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.startswith("error: q_cutoff_hz=150.0 Hz must be below the Nyquist rate")
    assert len(proc.stderr.splitlines()) == 1


# ---------------------------------------------------------------------- contours
def test_contours_command_prints_the_table_and_json(capsys):
    from pdilc_gym.contours import contour_info, contour_table

    code, out, err = _main(["contours"], capsys)
    assert code == 0 and err == "" and out == contour_table() + "\n"
    rows = {line.split()[0]: line.split() for line in out.splitlines()[1:]}
    assert rows["circle"][1] == "no" and rows["circle"][-2:] == ["ccilc,", "tdilc"]  # PDILC cannot use it
    assert rows["sector"][-3:] == ["pdilc,", "ccilc,", "tdilc"]
    assert {"random:smooth", "random:polyline", "random:arcs", "random:mixed"} <= set(rows)
    code, out, err = _main(["contours", "--json"], capsys)
    data = json.loads(out)
    assert code == 0 and [d["name"] for d in data] == [r.name for r in contour_info()]
    by_name = {d["name"]: d for d in data}
    assert by_name["figure-eight"]["laws"] == ["ccilc", "tdilc"] and not by_name["figure-eight"]["pdilc_usable"]
    assert by_name["random:mixed"]["source"] == "procedural" and by_name["random:mixed"]["kernels"]


def test_pdilc_on_a_closed_contour_names_what_it_can_use(capsys, no_work):
    code, out, err = _main(["run", "--contour", "circle", "--trials", "2"], capsys)
    assert code == 2 and out == "" and len(err.splitlines()) == 1
    assert "built in: sector, parabola, line, polygon, spline" in err
    assert "random:smooth, random:polyline, random:arcs, random:mixed" in err
    assert "python -m pdilc_gym contours" in err


def test_an_error_inside_the_run_is_one_error_line(monkeypatch, capsys):
    def fails(*a, **k):
        raise ValueError("the core refused it")
    monkeypatch.setattr(cli, "run_ilc", fails)
    code, out, err = _main(["run", "--trials", "1", "--no-sigma"], capsys)
    assert (code, out, err) == (2, "", "error: the core refused it\n")
    monkeypatch.setattr(cli, "LiftedModel", fails)
    code, out, err = _main(["sigma"], capsys)
    assert (code, out, err) == (2, "", "error: the core refused it\n")


def test_procedural_contours_on_the_command_line(capsys):
    from pdilc_gym.contours import sample_contour
    from pdilc_gym.ilc import run_ilc

    code, out, err = _main(["run", "--contour", "random:arcs", "--seed", "3", "--trials", "1", "--no-sigma"], capsys)
    assert code == 0, err
    res = json.loads(out)
    c = sample_contour(np.random.default_rng(3), "arcs")
    assert res["contour"] == c.name
    ref = run_ilc(c, "pdilc", res["gains"], 1, seed=3)
    assert res["contour_rms_um"] == ref.contour_rms_um.tolist()
    code, out, err = _main(["run", "--contour", "test/smooth/007", "--trials", "0", "--no-sigma"], capsys)
    assert code == 0 and json.loads(out)["contour"] == "test/smooth/007"
    code, out, err = _main(["run", "--contour", "random:spiral"], capsys)
    assert code == 2 and err.startswith("error: unknown procedural family 'spiral'") and len(err.splitlines()) == 1


def test_a_reader_that_closes_the_pipe_gets_no_traceback():
    """``python -m pdilc_gym ... | head``: the reader closing the pipe was a BrokenPipeError traceback."""
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "pdilc_gym", "contours", "--json"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    proc.stdout.close()  # before anything is written: every write meets a closed pipe
    err = proc.stderr.read()
    proc.stderr.close()
    assert proc.wait(timeout=60) == 1 and "Traceback" not in err and "BrokenPipeError" not in err, err


def test_a_csv_file_named_like_a_paper_contour_is_not_taken_for_it(tmp_path, capsys):
    """`--contour c/parabola.csv --gains paper` reported the contour as 'parabola' and used Table 1's parabola
    row for a user's file (new-user trial); the file is 'parabola.csv', with the sector's row and the note."""
    from pdilc_gym.cli import main
    from pdilc_gym.laws import paper_gains

    f = tmp_path / "parabola.csv"
    f.write_text("x,y\n0,0\n5,2\n10,3\n")
    assert main(["run", "--contour", str(f), "--law", "pdilc", "--gains", "paper", "--trials", "1", "--no-sigma"]) == 0
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert doc["contour"] == "parabola.csv"
    assert "Table 1 has no row for 'parabola.csv'" in err
    assert doc["gains"] == paper_gains("sector", "pdilc") != paper_gains("parabola", "pdilc")


@pytest.mark.parametrize("command", ["run", "sigma"])
def test_gains_whose_analysis_overflows_are_one_error_line_before_the_run(command, monkeypatch, capsys):
    """Finite but huge gains overflow the lifted operator: LAPACK's and ARPACK's tracebacks came after the run; now
    one error line and exit 2, before any trial."""
    monkeypatch.setattr(cli, "run_ilc", lambda *a, **k: (_ for _ in ()).throw(AssertionError("the run started")))
    code, out, err = _main([command, "--gains", "kp_x=1e300,ki_x=0,kd_x=0,kp_y=3,ki_y=0,kd_y=0"], capsys)
    assert code == 2 and out == "" and len(err.splitlines()) == 1 and "Traceback" not in err
    assert "the lifted operator M overflows for these gains" in err
    assert ("--no-sigma runs the trials without it" in err) == (command == "run")


def test_sigma_of_a_perturbed_plant_is_the_runs_plant_draw(capsys):
    """``sigma`` and ``run`` with --plant-perturbation analyse the plant the run draws from --seed (they analysed
    the nominal plant whatever the seed) and say which plant it is."""
    def sigma(*argv):
        code, out, _ = _main(list(argv), capsys)
        assert code == 0
        doc = json.loads(out)
        return doc["sigma_max"], doc["sigma_plant"]

    nominal, plant = sigma("sigma")
    assert plant == "the nominal plant"
    s1, plant1 = sigma("sigma", "--plant-perturbation", "0.3", "--seed", "1")
    s2, _ = sigma("sigma", "--plant-perturbation", "0.3", "--seed", "2")
    assert plant1 == "the plant drawn with seed 1" and len({nominal["x"], s1["x"], s2["x"]}) == 3
    run1, _ = sigma("run", "--trials", "1", "--plant-perturbation", "0.3", "--seed", "1")
    assert run1 == s1
    from pdilc_gym.contours import make_contour
    from pdilc_gym.ilc import resolve_gains
    from pdilc_gym.lifted import LiftedModel
    from pdilc_gym.stage import Stage, StageConfig

    stage = Stage(StageConfig(plant_perturbation=0.3))
    draw = stage.draw_plant(np.random.default_rng(1))  # run_ilc's plant: the first draw of its seeded generator
    ref = LiftedModel(stage, make_contour("sector"), "pdilc", resolve_gains("paper", "sector", "pdilc"), plant=draw)
    assert ref.sigma_max().x == pytest.approx(s1["x"], rel=1e-9)


def test_run_ilc_draws_a_random_contour_from_its_seed_as_the_command_line(capsys):
    """``run_ilc(contour="random...", seed=s)`` (a TypeError asked for a seed it had) equals ``run --contour
    random... --seed s``; without a seed it says so."""
    from pdilc_gym.ilc import run_ilc

    code, out, _ = _main(["run", "--contour", "random:arcs", "--law", "ccilc", "--seed", "3", "--trials", "2",
                          "--no-sigma"], capsys)
    assert code == 0
    curve = run_ilc("random:arcs", "ccilc", trials=2, seed=3)
    assert json.loads(out)["contour_rms_um"] == curve.contour_rms_um.tolist()
    assert run_ilc("random:arcs", "ccilc", trials=1, seed=4).contour_rms_um[0] != curve.contour_rms_um[0]
    with pytest.raises(ValueError, match="contour 'random' is drawn from seed: give seed=<int>"):
        run_ilc("random", trials=1, seed=None)


def test_a_spectral_radius_that_was_not_computed_says_why(monkeypatch, capsys):
    from pdilc_gym import lifted

    def no_convergence(self):
        raise RuntimeError("ARPACK did not converge")

    monkeypatch.setattr(lifted.LiftedModel, "spectral_radius", no_convergence)
    code, out, _ = _main(["sigma"], capsys)
    sm = json.loads(out)["sigma_max"]
    assert code == 0 and sm["spectral_radius"] is None
    assert sm["spectral_radius_note"].startswith("not computed: ARPACK did not converge")
    monkeypatch.undo()
    code, out, _ = _main(["sigma"], capsys)
    assert "spectral_radius_note" not in json.loads(out)["sigma_max"]


def test_the_lifted_analysis_of_a_long_trajectory_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    """A 20,000-sample file ran the default sigma_max for minutes and took GBs (6.5 GB at 11,200 samples)."""
    n = cli.MAX_SIGMA_SAMPLES + 1
    x = 10 * np.sin(np.linspace(0, 1.5, n))  # monotone x (PDILC can use it), a timed trajectory at 5 ms
    rows = "".join(f"{0.005 * i:.3f},{x[i]:.6f},{0.5 * x[i]:.6f}\n" for i in range(n))
    (tmp_path / "long.csv").write_text("t_s,x,y\n" + rows)
    for argv, hint in ((["run"], "--no-sigma runs the trials without it"),
                       (["sigma"], "pdilc_gym.lifted.LiftedModel analyses it in Python")):
        with monkeypatch.context() as m:
            m.setattr(cli, "run_ilc", lambda *a, **k: (_ for _ in ()).throw(AssertionError("work started")))
            m.setattr(cli, "LiftedModel", lambda *a, **k: (_ for _ in ()).throw(AssertionError("work started")))
            code, out, err = _main(argv + ["--contour", str(tmp_path / "long.csv")], capsys)
        assert code == 2 and out == "" and len(err.splitlines()) == 1
        assert f"has {n} samples; the lifted analysis takes at most {n - 1} on the command line" in err and hint in err
    code, out, err = _main(["run", "--contour", str(tmp_path / "long.csv"), "--trials", "1", "--no-sigma"], capsys)
    assert code == 0 and len(json.loads(out)["contour_rms_um"]) == 2


def test_sigma_does_not_offer_the_options_it_refuses(capsys):
    """sigma --help listed --encoder-resolution-um, --noise-std-um and --saturation-v, which it always refuses (a
    new-user trial): hidden there (still refused with the reason), offered by run; --contour's help names random:any."""
    helps = {}
    for command in ("sigma", "run"):
        with pytest.raises(SystemExit):
            cli.main([command, "--help"])
        helps[command] = " ".join(capsys.readouterr().out.split())
    for option in ("--encoder-resolution-um", "--noise-std-um", "--saturation-v"):
        assert option not in helps["sigma"] and option in helps["run"]
    assert "--plant-perturbation" in helps["sigma"] and "random:<family> (any, smooth," in helps["run"]
