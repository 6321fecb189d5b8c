"""Command line of the reproduction report: ``python -m pdilc_gym.baselines.reproduce --out DIR [--quick]``."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import pdilc_gym
from pdilc_gym._argparse import ArgumentParser, int_arg, interrupted, sigterm_as_interrupt
from pdilc_gym._io import OutputLocationError, atomic_output_dir, atomic_write, check_output_dir
from pdilc_gym.baselines.reproduce._common import REPO
from pdilc_gym.baselines.reproduce.compute import compute
from pdilc_gym.baselines.reproduce.plots import make_figures
from pdilc_gym.baselines.reproduce.render import render
from pdilc_gym.baselines.score.checks import check_trials
from pdilc_gym.baselines.tune import git_commit, git_dirty

__all__ = ["build_parser", "git_label", "main"]


def git_label() -> str:
    """Short commit of the tree, with a note when the package or baseline sources differ from it."""
    head = git_commit(REPO)
    if not head:
        return "unknown"
    return head[:7] + (" (with uncommitted changes)" if git_dirty(REPO) else "")


def build_parser() -> argparse.ArgumentParser:
    """The report's argument parser."""
    p = ArgumentParser(prog="python -m pdilc_gym.baselines.reproduce",
                                description="Paper reproduction report: Ling et al. (2018), PID + PDILC versus PID + "
                                            "CCILC, and phase-lead learning beyond the paper.")
    p.add_argument("--out", required=True, help="output directory (REPRODUCTION.md and figures/)")
    p.add_argument("--trials", type=int_arg, default=None, help="learning trials per curve (default 100, 10 with --quick)")
    p.add_argument("--quick", action="store_true",
                   help="10 trials, no norm-optimal, no extended runs, only the default Q in Table 2, a coarse "
                        "phase-lead grid (for tests)")
    return p


def _ours(rel: str) -> bool:
    """The files of a previous report in the output folder (the rest of the folder is kept)."""
    return rel == "REPRODUCTION.md" or (rel.startswith("figures/reproduction_") and rel.endswith(".png"))


def main(argv: list[str] | None = None) -> int:
    """Compute, plot and write ``OUT/REPRODUCTION.md`` and ``OUT/figures/reproduction_*.png``.

    The output folder is checked before any work; the report and its figures are written as one set
    (built beside ``OUT`` and swapped in), so an interrupted run leaves the previous report whole.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    trials = args.trials if args.trials is not None else (10 if args.quick else 100)
    try:
        check_trials(trials)  # 1 to MAX_TRIALS, as the scorer and the run command
        out = check_output_dir(Path(args.out), swapped=True)
    except (ValueError, OutputLocationError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        with sigterm_as_interrupt():
            res = compute(trials, args.quick)
            with atomic_output_dir(out, replaces=_ours) as stage:
                figdir = stage / "figures"
                figdir.mkdir(parents=True, exist_ok=True)
                figs = make_figures(res, figdir)
                text = render(res, figs, "python -m pdilc_gym.baselines.reproduce " + " ".join(argv), git_label(),
                              pdilc_gym.__version__, time.perf_counter() - t0)
                atomic_write(stage / "REPRODUCTION.md", text.encode("utf-8"))
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: the report and its figures are the previous set
        return interrupted(f"{out} holds the report it held before this run (nothing of it was written)")
    print(f"wrote {out / 'REPRODUCTION.md'} and {len(figs)} figures in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0
