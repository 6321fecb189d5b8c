"""The scorer's command line and output set: checked before any work, exit codes, all-or-nothing writes."""

import errno
import json
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

import pdilc_gym  # noqa: F401
from pdilc_gym import _io
from pdilc_gym.baselines import policies as P
from pdilc_gym.baselines import score as S
from pdilc_gym.baselines.score import report, runner
from pdilc_gym.baselines.score.cli import main as score_main

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--policies", "pid-only", "--contours", "parabola", "--laws", "tdilc", "--seeds", "0", "--trials", "1",
        "--no-reference", "--no-progress"]


class _Broken(P.BaselinePolicy):
    name = "broken"

    def gains(self, trial):
        raise RuntimeError("deliberately broken policy")


def _no_runs(monkeypatch):
    calls = []
    monkeypatch.setattr(runner, "run_job", lambda job: calls.append(job) or {})
    return calls


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


# ---------------------------------------------------------------------------- output location first
@pytest.mark.parametrize("case", ["file", "under-file", "unwritable"])
def test_bad_output_location_is_refused_before_any_run(case, tmp_path, monkeypatch, capsys):
    calls = _no_runs(monkeypatch)
    (tmp_path / "f.txt").write_text("x")
    out = {"file": tmp_path / "f.txt", "under-file": tmp_path / "f.txt" / "sub",
           "unwritable": Path("/sys/pdilc-score-out")}[case]
    if case == "unwritable" and os.access("/sys", os.W_OK) and not os.path.ismount("/sys"):
        pytest.skip("/sys is writable here")
    assert S.main(TINY + ["--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: output directory"), err
    assert {"file": "is a file", "under-file": "under the file", "unwritable": "not writable"}[case] in err[0]
    assert calls == []  # nothing scored
    assert (tmp_path / "f.txt").read_text() == "x" and sorted(p.name for p in tmp_path.iterdir()) == ["f.txt"]


@pytest.mark.parametrize("where", [".", ".."])
def test_the_current_folder_or_its_parent_as_out_is_refused_before_any_run(where, tmp_path, monkeypatch, capsys):
    """Swapping the set in renames the folder: '.' or '..' crashed after the scoring, the results lost."""
    calls = _no_runs(monkeypatch)
    (tmp_path / "here").mkdir()
    (tmp_path / "here" / "mine.txt").write_text("keep")
    monkeypatch.chdir(tmp_path / "here")
    assert S.main(TINY + ["--out", where]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is the current folder or holds it" in err[0] and "give a subfolder" in err[0], err
    assert calls == [] and sorted(p.name for p in (tmp_path / "here").iterdir()) == ["mine.txt"]


def test_a_link_to_a_folder_gets_the_new_set_and_stays_a_link(tmp_path):
    (tmp_path / "real" / "empty").mkdir(parents=True)
    (tmp_path / "real" / "mine.txt").write_text("keep")
    (tmp_path / "link").symlink_to("real")
    for text in ("first", "second"):
        with _io.atomic_output_dir(tmp_path / "link", replaces=lambda rel: rel == "SCORES.md") as stage:
            (stage / "SCORES.md").write_text(text)
        assert (tmp_path / "link").is_symlink() and (tmp_path / "real" / "SCORES.md").read_text() == text
        # the user's file and empty folder are kept; nothing is left beside the link
        assert sorted(p.name for p in (tmp_path / "real").iterdir()) == ["SCORES.md", "empty", "mine.txt"]
        assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]
    stale = tmp_path / ".link.new-999999999-x"  # what a former version left: a link of a dead process
    stale.symlink_to("real")
    with _io.atomic_output_dir(tmp_path / "link") as stage:
        (stage / "SCORES.md").write_text("third")
    assert not stale.is_symlink() and (tmp_path / "real").is_dir()


def test_check_output_dir_accepts_new_and_existing_folders(tmp_path):
    assert _io.check_output_dir(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert _io.check_output_dir(tmp_path) == tmp_path
    assert not (tmp_path / "a").exists() and _hidden(tmp_path) == []  # the write probe leaves nothing


# ---------------------------------------------------------------------------- parser and exit codes
@pytest.mark.parametrize("seed", ["-1", "3-1", "0,-2", "0-30000000", "0-99999999999999999", "0-9999,10000", "1_0"])
def test_negative_or_empty_seeds_are_refused_by_the_parser(seed, tmp_path, monkeypatch, capsys):
    """... and more than MAX_SEEDS: 0-30000000 grew to 3 GB before any run, 0-99999999999999999 a MemoryError."""
    calls = _no_runs(monkeypatch)
    with pytest.raises(SystemExit) as exc:
        S.main(["--seeds", seed, "--out", str(tmp_path / "o"), "--no-progress"])
    assert exc.value.code == 2
    assert "seed" in capsys.readouterr().err
    assert calls == [] and not (tmp_path / "o").exists()


@pytest.mark.parametrize("args,message", [
    (["--workers", "100000"], "--workers must be an integer from 1 to"),  # a fork pool started them all: it hung
    (["--seeds", "0", "0-1"], "seed 0 given more than once"),
    (["--contours", "sector", "sector"], "contour sector given more than once"),
    (["--policies", "pid-only", "pid-only"], "policy pid-only given more than once"),
    (["--laws", "pdilc", "pdilc"], "law pdilc given more than once"),
    (["--trials", "100001"], "--trials must be an integer from 1 to 100000, got 100001"),
    (["--env-kwarg", "foo=1"], "unknown env option(s) 'foo' (--env-kwarg); valid: action_set, coupling, divergence_factor"),
    # the options of contour='random' draws: the error named contour='sector', which the user never gave
    (["--env-kwarg", "contour_split=validation"], "--env-kwarg contour_split=... shapes the envs' contour='random' "
                                                  "draws, which no score makes: every scored contour is a fixed one"),
    (["--env-kwarg", "focus_keep=0.5"], "--env-kwarg focus_keep=... shapes the envs' contour='random' draws"),
])
def test_repeats_and_too_many_trials_are_refused_before_any_run(args, message, tmp_path, monkeypatch, capsys):
    """A repeated seed, contour, policy or law ran the same episodes again and counted them twice."""
    calls = _no_runs(monkeypatch)
    base = {"--seeds": ["0"], "--contours": ["sector"], "--policies": ["pid-only"], "--laws": ["pdilc"]}
    base.update({args[0]: args[1:]})
    argv = [tok for k, v in base.items() for tok in (k, *v)]
    assert S.main(argv + ["--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert calls == [] and not (tmp_path / "o").exists()


@pytest.mark.parametrize("args,message", [
    (["--noise-std-um", "0_5"], "--noise-std-um: '0_5' is not a number"),  # float() read it as 5 and scored it
    (["--q-cutoff-hz", "inf"], "--q-cutoff-hz: must be a finite number, got 'inf'"),
    (["--divergence-factor", "1_0"], "--divergence-factor: '1_0' is not a number"),
    (["--trials", "2_0"], "--trials: invalid int value: '2_0'"),  # int() read it as 20
])
def test_numbers_are_read_as_written_by_the_parser(args, message, tmp_path, monkeypatch, capsys):
    calls = _no_runs(monkeypatch)
    with pytest.raises(SystemExit) as exc:
        S.main(["--policies", "pid-only", "--contours", "sector", *args, "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert calls == [] and not (tmp_path / "o").exists()


@pytest.mark.parametrize("flag, kwarg", [(["--lead", "10"], "lead=5"), (["--noise-std-um", "2"], "noise_std_um=0.5"),
                                         (["--gain-ranges", "standard"], "gain_ranges=wide")])
def test_an_option_given_by_its_flag_and_by_env_kwarg_is_refused(flag, kwarg, tmp_path, monkeypatch, capsys):
    """The --env-kwarg value won, whatever the order, and SCORES.md named it alone (a new-user trial)."""
    calls = _no_runs(monkeypatch)
    for argv in ([*flag, "--env-kwarg", kwarg], ["--env-kwarg", kwarg, *flag]):
        assert S.main(TINY + argv + ["--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert f"{kwarg.split('=')[0]} given twice: with {flag[0]} and with --env-kwarg" in err
    assert calls == [] and not (tmp_path / "o").exists()


def test_coupling_is_ccilcs_option_only(tmp_path, monkeypatch, capsys):
    """--env-kwarg coupling=... goes to the CCILC runs (the PDILC env refuses it) and needs one."""
    calls = _no_runs(monkeypatch)
    argv = ["--policies", "pid-only", "--contours", "sector", "--seeds", "0", "--trials", "1", "--no-reference",
            "--no-progress", "--env-kwarg", 'coupling="circular"', "--out", str(tmp_path / "o")]
    assert S.main([*argv, "--laws", "pdilc"]) == 2 and calls == []
    assert "coupling=... sets CCILC's coupling gains; --laws pdilc runs no CCILC" in capsys.readouterr().err
    assert runner.law_env_options("pdilc", {"coupling": "circular", "lead": 3}) == {"lead": 3}
    assert runner.law_env_options("ccilc", {"coupling": "circular"}) == {"coupling": "circular"}
    env = runner.make_env("sector", "pdilc", 1, {"coupling": "circular"})  # a PDILC run of a mixed scoring
    assert env.unwrapped.config.coupling == "tangent"
    env.close()


def test_two_different_contours_of_one_name_are_refused_as_such(tmp_path):
    for folder, y in (("a", 2), ("b", 1)):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "shape.csv").write_text(f"x,y\n0,0\n5,{y}\n10,3\n")
    with pytest.raises(ValueError, match="two different contours are named 'shape.csv': the records and reports key "
                                         "contours by name, so rename one"):
        S.check_args(["pid-only"], [str(tmp_path / "a/shape.csv"), str(tmp_path / "b/shape.csv")], ["pdilc"], [0], 1, 1)
    with pytest.raises(ValueError, match="contour figure-eight given more than once"):  # an alias is the same one
        S.check_args(["pid-only"], ["figure_eight", "figure-eight"], ["pdilc"], [0], 1, 1)


def test_score_refuses_negative_seeds():
    with pytest.raises(ValueError, match="non-negative"):
        S.score(["pid-only"], ["parabola"], ["tdilc"], seeds=[-3], trials=1, reference=False)


def test_a_failed_run_gives_exit_code_1_and_one_line(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(P.POLICIES, "broken", _Broken)
    out = tmp_path / "o"
    code = S.main(["--policies", "pid-only", "broken", "--contours", "parabola", "--laws", "tdilc", "--seeds", "0",
                   "--trials", "1", "--no-reference", "--no-progress", "--out", str(out)])
    assert code == 1
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert errors == [f"error: 1 of 2 runs failed (listed under Failures in {out / 'SCORES.md'})"]
    doc = json.loads((out / "scores.json").read_text())  # the outputs are still written
    assert [r["status"] for r in doc["records"]] == ["ok", "failed"]


def test_a_contour_without_finished_runs_gets_a_note_not_a_failed_figure(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(P.POLICIES, "broken", _Broken)
    out = tmp_path / "o"
    code = S.main(["--policies", "broken", "--contours", "parabola", "--laws", "tdilc", "--seeds", "0",
                   "--trials", "1", "--no-reference", "--no-progress", "--out", str(out)])
    assert code == 1
    err = capsys.readouterr().err
    assert "warning:" not in err and "number sections" not in err
    assert "note: no RMS plot for parabola: no finished runs to plot (every run of it failed; " in err
    assert not (out / "figures" / "scores_rms_parabola.png").exists() and (out / "SCORES.md").is_file()
    doc = json.loads((out / "scores.json").read_text())
    with pytest.raises(ValueError, match="no finished runs of contour 'parabola' to plot"):
        S.plot_rms(doc, "parabola")


def test_success_gives_exit_code_0(tmp_path, capsys):
    assert S.main(TINY + ["--out", str(tmp_path / "o")]) == 0
    assert "error" not in capsys.readouterr().err


# ---------------------------------------------------------------------------- one output set
def _old_set(out: Path) -> None:
    (out / "figures").mkdir(parents=True)
    for name in ("scores.json", "scores.csv", "SCORES.md", "figures/scores_rms_old.png"):
        (out / name).write_text("old")
    (out / "NOTES.md").write_text("not a scoring file")


def _doc():
    return S.score(["pid-only"], ["parabola"], ["tdilc"], seeds=[0], trials=1, reference=False)


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_an_interrupt_between_two_files_leaves_the_old_set_and_no_temporaries(exc, tmp_path, monkeypatch):
    out = tmp_path / "out"
    _old_set(out)
    doc = _doc()

    def boom(*a, **k):  # scores.json, scores.csv and the figures are written by now; SCORES.md is not
        raise exc("interrupted")

    monkeypatch.setattr(report, "render_markdown", boom)
    with pytest.raises(exc):
        S.write_outputs(doc, out)
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == [
        "NOTES.md", "SCORES.md", "figures", "figures/scores_rms_old.png", "scores.csv", "scores.json"]
    assert all((out / n).read_text() == "old" for n in ("scores.json", "scores.csv", "SCORES.md"))
    assert _hidden(tmp_path) == []


def test_a_new_set_replaces_the_old_one_as_a_whole_and_keeps_other_files(tmp_path):
    out = tmp_path / "out"
    _old_set(out)
    written = S.write_outputs(_doc(), out)
    files = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    assert files == ["NOTES.md", "SCORES.md", "figures/scores_path_parabola.png", "figures/scores_rms_parabola.png",
                     "scores.csv", "scores.json"]  # the old run's figure is gone with its set
    assert sorted(written) == sorted(out / f for f in files if f != "NOTES.md")
    assert (out / "NOTES.md").read_text() == "not a scoring file"
    assert json.loads((out / "scores.json").read_text())["records"][0]["policy"] == "pid-only"
    assert _hidden(tmp_path) == []


def test_a_set_without_data_files_removes_the_earlier_runs_and_says_so(tmp_path, capsys):
    """``--no-data`` over an earlier run's set: its scores.json and scores.csv go with the rest of it (they stayed
    beside a SCORES.md of other runs: a new-user trial), with a note; other files stay."""
    out = tmp_path / "out"
    _old_set(out)
    S.write_outputs(_doc(), out, data=False)
    files = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    assert files == ["NOTES.md", "SCORES.md", "figures/scores_path_parabola.png", "figures/scores_rms_parabola.png"]
    assert "note: removed scores.json and scores.csv of an earlier run" in capsys.readouterr().err
    S.write_outputs(_doc(), out, data=False)  # nothing to remove: no note
    assert "removed" not in capsys.readouterr().err and _hidden(tmp_path) == []


def test_stale_staging_folders_of_dead_processes_are_removed(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    (tmp_path / f".out.new-{pid}-abc").mkdir()
    (tmp_path / f".out.new-{pid}-abc" / "scores.json").write_text("half")
    (tmp_path / f".other.new-{pid}-abc").mkdir()  # another target's: not ours to remove
    with _io.atomic_output_dir(tmp_path / "out") as stage:
        (stage / "a").write_text("new")
    assert _hidden(tmp_path) == [f".other.new-{pid}-abc"]


def _as_mount_point(monkeypatch, folder):
    """``folder`` behaves as a mount point: the kernel refuses to rename it (EBUSY), as a Docker volume's."""
    real = os.path.realpath(folder)
    monkeypatch.setattr(_io.os.path, "ismount", lambda p: os.path.realpath(p) == real)
    rename = os.rename

    def busy(a, b, *args, **kwargs):
        if real in (os.path.realpath(a), os.path.realpath(b)):
            raise OSError(errno.EBUSY, "Device or resource busy", str(a))
        return rename(a, b, *args, **kwargs)

    monkeypatch.setattr(_io.os, "rename", busy)
    monkeypatch.setattr(_io, "_exchange", lambda a, b: False)


def test_a_mount_point_gets_the_new_set_in_place_and_keeps_other_files(tmp_path, monkeypatch, capsys):
    """--out on a mount point crashed after every run (EBUSY: the folder cannot be renamed) and the results
    were lost (a new-user trial): the set is staged inside it and each file replaced."""
    out = tmp_path / "volume"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    S.write_outputs(_doc(), out)
    first = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    _as_mount_point(monkeypatch, out)
    (out / "figures" / "scores_rms_old.png").write_bytes(b"an earlier run's")  # the run's kind of file: replaced
    S.write_outputs(_doc(), out)
    files = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    assert files == first and "mine.txt" in files and (out / "mine.txt").read_text() == "keep"
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]  # no staging folder left inside
    assert json.loads((out / "scores.json").read_text())["records"]
    with _io.atomic_output_dir(out) as stage:  # replaces=None: the whole old set goes, the folder stays
        (stage / "only.txt").write_text("new")
    assert out.is_dir() and sorted(p.name for p in out.iterdir()) == ["only.txt"]


def test_a_mount_point_is_checked_for_writing_inside_it(tmp_path, monkeypatch):
    out = tmp_path / "volume"
    out.mkdir()
    _as_mount_point(monkeypatch, out)
    mkdtemp = tempfile.mkdtemp

    def read_only(*args, dir=None, **kwargs):
        if os.path.realpath(dir) == os.path.realpath(out):
            raise OSError(errno.EROFS, "Read-only file system")
        return mkdtemp(*args, dir=dir, **kwargs)

    monkeypatch.setattr(_io.tempfile, "mkdtemp", read_only)
    with pytest.raises(_io.OutputLocationError, match=r"is not writable \(Read-only file system in '.*volume'\)"):
        _io.check_output_dir(out, swapped=True)


def test_a_full_disk_fails_the_scorer_with_one_line_and_keeps_the_old_set(tmp_path, monkeypatch, capsys):
    """A full disk gave a traceback (scores.json) or exit 0 with the old figures gone (a figure's write): now
    exit 1, one line naming --out, and the previous set untouched."""
    out = tmp_path / "out"
    args = ["--policies", "paper-pdilc", "--contours", "parabola", "--laws", "pdilc", "--seeds", "0", "--trials", "1",
            "--no-reference", "--no-progress", "--out", str(out)]
    assert score_main(args) == 0
    before = {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    capsys.readouterr()
    write = _io.atomic_write_files
    for victim in ("scores.json", ".png"):

        def full(files, victim=victim):
            if any(str(p).endswith(victim) for p in files):
                raise OSError(errno.ENOSPC, "No space left on device", str(next(iter(files))))
            return write(files)

        monkeypatch.setattr(_io, "atomic_write_files", full)
        assert score_main(args) == 1
        err = capsys.readouterr().err
        assert f"error: writing the scoring files to '{out}' (--out) failed: No space left on device" in err
        assert "Traceback" not in err and "it holds what it held before this run" in err
        assert {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
        monkeypatch.undo()


# ---------------------------------------------------------------------------- a killed run
# The child restores Python's SIGINT handler: a child of a background job inherits SIGINT ignored
# (POSIX shells), and Python keeps an ignored SIGINT ignored, so Ctrl-C would not reach it there.
_SLOW_WRITER = """
import signal, sys, time
signal.signal(signal.SIGINT, signal.default_int_handler)
from pdilc_gym.baselines.score import output
from pdilc_gym.baselines.score.cli import main
orig = output.atomic_write_text
def slow(path, text):
    orig(path, text)
    if path.name == "scores.json":
        print("STAGED", flush=True)
        time.sleep(60)
output.atomic_write_text = slow
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_a_killed_run_leaves_the_old_set_and_no_hidden_files(sig, tmp_path):
    out = tmp_path / "out"
    _old_set(out)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-c", _SLOW_WRITER] + TINY + ["--out", str(out)], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "STAGED"  # killed between scores.json and the next file
        assert len(_hidden(tmp_path)) == 1  # the staging folder exists now
        proc.send_signal(sig)
        proc.wait(timeout=60)
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode != 0
    if sig != signal.SIGKILL:  # one line, not a traceback
        assert proc.returncode == 130 and "Traceback" not in err and f"interrupted: {out} holds what it held" in err
    assert (out / "scores.json").read_text() == "old" and (out / "SCORES.md").read_text() == "old"
    if sig == signal.SIGKILL:  # nothing can clean up after kill -9: the next run for the same output does
        assert len(_hidden(tmp_path)) == 1
        assert S.main(TINY + ["--out", str(out)]) == 0
        assert (out / "scores.json").read_text() != "old"
    assert _hidden(tmp_path) == []


def test_a_model_without_a_record_that_fits_several_laws_needs_laws(tmp_path, monkeypatch, capsys):
    """A plain SB3 zip (no training record) whose spaces fit PDILC and TDILC is refused without --laws,
    before any run, naming the laws it fits; with --laws it runs on that law only."""
    sb3 = pytest.importorskip("stable_baselines3")
    import gymnasium as gym

    path = tmp_path / "plain.zip"
    sb3.PPO("MlpPolicy", gym.make("PDILCStage-v0", max_trials=2), n_steps=8, batch_size=8, device="cpu").save(path)
    calls = _no_runs(monkeypatch)
    argv = ["--policies", str(path), "--contours", "parabola", "--seeds", "0", "--trials", "1", "--no-reference",
            "--no-progress", "--out", str(tmp_path / "out")]
    assert S.main(argv) == 2 and calls == []
    err = capsys.readouterr().err
    assert "no training record names the law" in err and "fit pdilc, tdilc:" in err and "--laws pdilc" in err
    assert not (tmp_path / "out").exists()
    from pdilc_gym.baselines.score import cli

    laws = []
    monkeypatch.setattr(cli, "score", lambda policies, contours, laws_, *a, **k: laws.append(laws_) or 1 / 0)
    with pytest.raises(ZeroDivisionError):  # past every check: scoring starts, on the law given
        S.main([*argv, "--laws", "tdilc"])
    assert laws == [["tdilc"]]


def test_contours_whose_figure_names_coincide_are_refused_before_any_run(tmp_path, monkeypatch, capsys):
    """'a b.csv' and 'a_b.csv' wrote one figure file for both, and SCORES.md showed it under both names."""
    calls = _no_runs(monkeypatch)
    lines = "t_s,x,y\n" + "".join(f"{i * 0.005:.3f},{i * 0.01:.4f},{i * 0.005:.4f}\n" for i in range(400))
    for name in ("a b.csv", "a_b.csv"):
        (tmp_path / name).write_text(lines)
    argv = ["--policies", "pid-only", "--contours", str(tmp_path / "a b.csv"), str(tmp_path / "a_b.csv"), "--laws",
            "tdilc", "--seeds", "0", "--trials", "1", "--no-reference", "--no-progress", "--out", str(tmp_path / "o")]
    assert S.main(argv) == 2
    err = capsys.readouterr().err
    assert "contours 'a b.csv' and 'a_b.csv' give the same figure file name ('a_b.csv'): rename one" in err
    assert calls == [] and not (tmp_path / "o").exists()


def test_one_model_file_written_three_ways_is_one_policy_given_more_than_once(tmp_path):
    """A benchmark-user trial: --policies M ./M ppo:M ran and reported the same model three times."""
    model = tmp_path / "m.zip"
    model.write_bytes(b"PK")  # (refused as a repeat before the file is read)
    for spelt in ([str(model), str(tmp_path / "." / "m.zip")], [str(model), f"ppo:{model}"]):
        with pytest.raises(ValueError, match=rf"policy {model} given more than once"):
            S.check_args(spelt, ["sector"], ["pdilc"], [0], 1, 1)
