"""Ctrl-C or SIGTERM stops every long command with one line and exit status 130, its outputs whole:
the scorer (tests/test_score_cli.py, in a child process), the reproduction report, the tuner and
agents.evaluate (here), training (tests/test_agents_train.py)."""

import os
import signal
import threading
import time

import pytest

from pdilc_gym._argparse import INTERRUPTED, interrupted, sigterm_as_interrupt


def test_sigterm_raises_keyboard_interrupt_inside_the_block_only():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt, match="signal 15"):
        with sigterm_as_interrupt():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # the handler runs at once (the sleep is interrupted)
    assert signal.getsignal(signal.SIGTERM) is before
    errors = []

    def elsewhere():  # a thread cannot set signal handlers: the block runs as it is
        try:
            with sigterm_as_interrupt():
                pass
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    t = threading.Thread(target=elsewhere)
    t.start()
    t.join()
    assert errors == [] and signal.getsignal(signal.SIGTERM) is before


def test_interrupted_is_one_line_and_130(capsys):
    assert interrupted("nothing written") == INTERRUPTED == 130
    assert capsys.readouterr().err == "interrupted: nothing written\n"


def _interrupt(*args, **kwargs):
    raise KeyboardInterrupt


def test_reproduce_stops_with_one_line_and_the_old_report(monkeypatch, tmp_path, capsys):
    from pdilc_gym.baselines.reproduce import cli

    out = tmp_path / "out"
    out.mkdir()
    (out / "REPRODUCTION.md").write_text("old")
    monkeypatch.setattr(cli, "compute", _interrupt)
    assert cli.main(["--quick", "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert err == f"interrupted: {out} holds the report it held before this run (nothing of it was written)\n"
    assert (out / "REPRODUCTION.md").read_text() == "old" and sorted(p.name for p in out.iterdir()) == ["REPRODUCTION.md"]


def test_tune_stops_with_one_line_and_no_file(monkeypatch, tmp_path, capsys):
    from pdilc_gym.baselines import tune

    out = tmp_path / "t.json"
    monkeypatch.setattr(tune, "search", _interrupt)
    assert tune.main(["--space", "fixed", "--contours", "sector", "--laws", "pdilc", "--n-trials", "2",
                      "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert err.startswith(f"interrupted: {out} was not written") and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_evaluate_stops_with_one_line(monkeypatch, tmp_path, capsys):
    from pdilc_gym.agents import evaluate

    plan = {"runs": [], "suites": ["generalization"], "law": "pdilc", "seeds": [0], "env_options": {}, "robust_seeds": [0],
            "agents": []}
    monkeypatch.setattr(evaluate, "_check", lambda args: plan)
    monkeypatch.setattr(evaluate, "score_suites", _interrupt)
    assert evaluate.main(["model.zip", "--out", str(tmp_path / "eval"), "--no-progress"]) == 130
    err = capsys.readouterr().err
    assert err.startswith("interrupted: the files under") and err.count("\n") == 1
    assert not (tmp_path / "eval").exists()


def test_benchmark_stops_with_one_line_and_keeps_the_pair(monkeypatch, tmp_path, capsys):
    """Ctrl-C in the benchmark gave a KeyboardInterrupt traceback (a new-user trial); a failed write, a traceback."""
    from pdilc_gym.benchmarks import run

    (tmp_path / "PERFORMANCE.md").write_text("before")
    monkeypatch.setattr(run, "run_all", _interrupt)
    assert run.main(["--quick", "--only", "sigma", "--out", str(tmp_path)]) == 130
    err = capsys.readouterr().err
    assert err == (f"interrupted: {tmp_path} holds what it held before this run (PERFORMANCE.md and benchmark.json "
                   "are written at the end only)\n")
    assert (tmp_path / "PERFORMANCE.md").read_text() == "before" and not (tmp_path / "benchmark.json").exists()
    monkeypatch.setattr(run, "run_all", lambda *a: {"rows": [], "targets": []})
    monkeypatch.setattr(run, "render_markdown", lambda report: "new")

    def full(files):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(run, "atomic_write_files", full)
    assert run.main(["--quick", "--only", "sigma", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"error: writing to '{tmp_path}' (--out) failed: No space left on device; ") and "Traceback" not in err
    assert (tmp_path / "PERFORMANCE.md").read_text() == "before"


def test_an_interrupted_tuner_trial_leaves_no_optuna_traceback():
    """Optuna logs a trial stopped by Ctrl-C as two warnings, the first with the interrupt's traceback: the tuner's
    study drops them (its one ``interrupted:`` line says what happened) and keeps the warning of another failure.
    (Read through a handler of this test's own: Optuna's default one writes to the stderr of its first use.)"""
    import io
    import logging

    pytest.importorskip("optuna")
    from pdilc_gym.baselines import tune

    buf = io.StringIO()
    handler = logging.StreamHandler(buf)
    logging.getLogger("optuna").addHandler(handler)  # the study filters the handlers it finds

    def stop(trial):
        raise KeyboardInterrupt

    def broken(trial):
        raise RuntimeError("deliberately broken objective")

    try:
        with pytest.raises(KeyboardInterrupt):
            tune._study(0).optimize(stop, n_trials=3)
        text = buf.getvalue()
        assert "Traceback" not in text and "failed" not in text and "KeyboardInterrupt" not in text
        with pytest.raises(RuntimeError):
            tune._study(0).optimize(broken, n_trials=1)
        text = buf.getvalue()
        assert "Trial 0 failed with parameters" in text and "deliberately broken objective" in text
        assert "Trial 0 failed with value None" in text
    finally:
        logging.getLogger("optuna").removeHandler(handler)
