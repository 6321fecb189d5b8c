"""Contours from files: CSV waypoints (re-timed by the D3 rules)."""

from __future__ import annotations

import csv
import io
import math
import os

import numpy as np

from pdilc_gym.contours.builders import from_waypoints
from pdilc_gym.contours.timing import DEFAULT_DURATION_S, DEFAULT_TS_S

__all__ = ["from_csv"]


def _parse_float(text, lineno, col, path):
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{path}: line {lineno}: column {col} is not a number: {text!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{path}: line {lineno}: column {col} is not finite: {text!r}")
    return v


def from_csv(path, kind="line", closed=False, delimiter=None, duration_s=DEFAULT_DURATION_S,
             ts_s=DEFAULT_TS_S, name=None):
    """A contour from a CSV file of waypoints (columns x, y in mm), see :func:`from_waypoints`.

    Blank lines and lines starting with ``#`` are skipped.  An optional header line (any non-numeric
    first row) may name the columns ``x``/``x_mm`` and ``y``/``y_mm`` (case-insensitive); otherwise
    the first two columns are x and y.  The delimiter is detected (comma, semicolon, tab or
    whitespace) unless given.

    Parameters
    ----------
    path : str or os.PathLike
    kind : {"line", "spline"}
    closed : bool
    delimiter : str, optional
    duration_s, ts_s : float
    name : str, optional
        Default: the file's stem.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        For missing/ambiguous columns, non-numeric or non-finite values (with the line number), or
        too few points.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    path_s = os.fspath(path)
    if not os.path.isfile(path_s):
        raise FileNotFoundError(f"contour CSV file not found: {path_s!r}")
    with open(path_s, newline="") as fh:
        text = fh.read()
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise ValueError(f"{path_s}: no data rows (expected columns x, y in mm)")
    if delimiter is None:
        first = lines[0][1]
        delimiter = next((d for d in (",", ";", "\t") if d in first), None)

    def split(ln):
        if delimiter is None:
            return ln.split()
        return [f.strip() for f in next(csv.reader(io.StringIO(ln), delimiter=delimiter))]

    header = split(lines[0][1])
    try:
        [float(h) for h in header]
        has_header = False
    except ValueError:
        has_header = True
    ix, iy = 0, 1
    if has_header:
        names = [h.strip().strip('"').lower() for h in header]
        cx = [i for i, h in enumerate(names) if h in ("x", "x_mm")]
        cy = [i for i, h in enumerate(names) if h in ("y", "y_mm")]
        if len(cx) == 1 and len(cy) == 1:
            ix, iy = cx[0], cy[0]
        elif len(names) == 2 and not cx and not cy:
            ix, iy = 0, 1
        else:
            raise ValueError(
                f"{path_s}: header {header!r} must name exactly one x column ('x' or 'x_mm') and one y column "
                "('y' or 'y_mm'), or have exactly two columns"
            )
        rows = lines[1:]
    else:
        rows = lines
    pts = []
    for lineno, ln in rows:
        fields = split(ln)
        if len(fields) <= max(ix, iy):
            raise ValueError(f"{path_s}: line {lineno}: expected at least {max(ix, iy) + 1} columns (x, y), "
                             f"got {len(fields)}: {ln!r}")
        pts.append((_parse_float(fields[ix], lineno, ix + 1, path_s), _parse_float(fields[iy], lineno, iy + 1, path_s)))
    need = 2 if kind == "line" else 3
    if kind in ("line", "spline") and len(pts) < need:
        raise ValueError(f"{path_s}: {len(pts)} point(s); kind={kind!r} needs at least {need}")
    if name is None:
        name = os.path.splitext(os.path.basename(path_s))[0] or "csv"
    return from_waypoints(np.array(pts, dtype=float).reshape(-1, 2), kind=kind, closed=closed,
                          duration_s=duration_s, ts_s=ts_s, name=name)
