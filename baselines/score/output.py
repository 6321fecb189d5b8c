"""Write a scoring run's files as one set: ``scores.json``, ``scores.csv``, ``SCORES.md``, ``figures/scores_*.png``.

The set is built in a hidden folder beside the output directory and swapped in as a whole
(:func:`pdilc_gym._io.atomic_output_dir`): a reader sees the previous run's files or the new
run's, never a mix (a run without its data files removes an earlier run's), and an interrupted or failed
write leaves no temporary files behind. Files
of the output directory that are not a scoring run's (e.g. the other reports in ``docs/``) are
kept.
"""

from __future__ import annotations

import functools
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pdilc_gym._io import atomic_output_dir, atomic_write_bytes, atomic_write_text, check_output_dir
from pdilc_gym.baselines.score import plots, report
from pdilc_gym.baselines.score.config import MAX_DETAILED_CONTOURS
from pdilc_gym.baselines.score.schema import validate_scores

__all__ = ["write_outputs", "run_output_files"]

_FIGURE = re.compile(r"^figures/scores_(?:rms|path)_[^/]+\.png$")


def run_output_files(data: bool = True) -> Callable[[str], bool]:
    """The predicate "this relative path is a scoring run's output" (``data``: with the JSON and CSV).

    >>> is_run = run_output_files(data=False)
    >>> is_run("SCORES.md"), is_run("figures/scores_rms_sector.png"), is_run("scores.json"), is_run("REPRODUCTION.md")
    (True, True, False, False)
    """
    names = {"SCORES.md"} | ({"scores.json", "scores.csv"} if data else set())
    return lambda rel: rel in names or bool(_FIGURE.match(rel))


def write_outputs(doc: dict[str, Any], out: str | os.PathLike, data: bool = True) -> list[Path]:
    """Write ``SCORES.md``, the figures and (``data``) ``scores.json`` / ``scores.csv`` to ``out``.

    The files are written as one set (see the module docstring); a figure that cannot be drawn is
    reported on stderr and left out, the rest are still written (a file that cannot be written, e.g. on
    a full disk, raises ``OSError`` and the old set stays); a contour without finished runs gets no
    RMS figure (a note on stderr says so). Returns the paths written.
    """
    out = check_output_dir(out, swapped=True)
    validate_scores({k: v for k, v in doc.items() if not k.startswith("_")})
    stale = [] if data else [n for n in ("scores.json", "scores.csv") if (out / n).is_file()]
    # an earlier run's data files go with the rest of its set: kept, they would describe other runs than SCORES.md
    with atomic_output_dir(out, replaces=run_output_files(True)) as stage:
        names = _write_files(doc, stage, data)
    if stale:
        print(f"note: removed {' and '.join(stale)} of an earlier run from {out} (this run writes none: --no-data)",
              file=sys.stderr)
    return [out / n for n in names]


def _write_files(doc: dict[str, Any], stage: Path, data: bool) -> list[str]:
    written: list[str] = []
    if data:
        atomic_write_text(stage / "scores.json", report.dumps_scores(doc))
        atomic_write_text(stage / "scores.csv", report.to_csv(doc))
        written += ["scores.json", "scores.csv"]
    figures: dict[str, dict[str, str]] = {}
    paths = doc.get("_paths", {})
    best = report.best_policies(doc["summary"])
    labels = report.policy_labels(list(doc["config"]["policies"]))
    detailed = doc["config"]["contours"] if len(doc["config"]["contours"]) <= MAX_DETAILED_CONTOURS else []
    for contour in detailed:
        slug = report.slug(contour)
        name = f"figures/scores_rms_{slug}.png"
        if not plots.rms_records(doc, contour):
            print(f"note: no RMS plot for {contour}: no finished runs to plot (every run of it failed; "
                  "SCORES.md lists the failures)", file=sys.stderr)
        elif _figure(stage / name, functools.partial(plots.plot_rms, doc, contour), f"RMS plot for {contour}"):
            figures.setdefault(contour, {})["rms"] = name
            written.append(name)
        b = best.get(contour)
        p = paths.get((contour, b["policy"], b["law"])) if b else None
        if p is not None:
            name = f"figures/scores_path_{slug}.png"
            label = f"{labels.get(b['policy'], b['policy'])} ({b['law']}), seed {doc['config']['seeds'][0]}"
            draw = functools.partial(plots.plot_path, p, contour, label, doc["config"]["trials"])
            if _figure(stage / name, draw, f"path plot for {contour}"):
                figures.setdefault(contour, {})["path"] = name
                written.append(name)
    md = report.render_markdown(doc, figures, ["scores.json", "scores.csv"] if data else [])
    atomic_write_text(stage / "SCORES.md", md)
    written.append("SCORES.md")
    return written


def _figure(path: Path, draw: Callable[[], bytes], what: str) -> bool:
    try:
        png = draw()
    except Exception as exc:  # noqa: BLE001 - a figure that cannot be drawn must not lose the tables
        print(f"warning: {what} failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return False
    atomic_write_bytes(path, png)  # a write that fails (a full disk) fails the output: the old set is kept
    return True
