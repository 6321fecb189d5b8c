"""Contours from CSV files: timed trajectories (D10) and waypoints (re-timed by the D3 rules).

A file is read as one of two things, chosen by ``kind`` (:func:`from_csv`):

``"timed"``
    A timed trajectory, used as it is (:func:`pdilc_gym.contours.from_samples`): with a time
    column (header ``t_s`` or ``time_s``, seconds) the times must be uniform at the stage's
    ``ts_s`` (relative to the first row; ``resample=True`` interpolates other increasing times
    linearly onto the ``ts_s`` grid instead); without one, every row is one stage sample.
``"waypoints"`` (or ``"line"``) and ``"spline"``
    Waypoints joined by rest-to-rest lines, or one spline through them, re-timed on ``duration_s``
    (:func:`pdilc_gym.contours.from_waypoints`); a time column is ignored.

``kind=None`` (the default) decides by the documented rule :data:`AUTO_RULE`: a file with a time
column is timed; a file without one is waypoints when it has at most :data:`MAX_AUTO_WAYPOINTS`
rows and no column named like time (``t``, ``time``, ``t_ms``, ...: refused, since its times would be
ignored), and is refused otherwise; in particular a file with exactly N rows (one per stage sample)
could be either and is refused with :data:`AMBIGUOUS_MESSAGE`, which says how to choose.

Bad files raise one error naming the file (and the line where there is one): ``FileNotFoundError``,
``IsADirectoryError``, or ``ValueError`` for an empty file, UTF-16 or binary content, invalid UTF-8,
a header without x/y columns, non-numeric or non-finite cells, too few rows, non-uniform times.
A UTF-8 byte-order mark (what spreadsheet programs write) is accepted.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re

import numpy as np

from pdilc_gym._checks import float_from_text
from pdilc_gym.contours._checks import as_float
from pdilc_gym.contours.builders import from_waypoints
from pdilc_gym.contours.contour import Contour
from pdilc_gym.contours.timed import REVERSAL_TOL_MM, from_samples
from pdilc_gym.contours.timing import DEFAULT_DURATION_S, DEFAULT_TS_S

__all__ = ["from_csv", "from_csv_command_line", "CSV_KINDS", "TIME_COLUMNS", "X_COLUMNS", "Y_COLUMNS", "MAX_AUTO_WAYPOINTS",
           "AUTO_RULE", "AMBIGUOUS_MESSAGE"]

#: Values of ``kind``.
CSV_KINDS = (None, "timed", "waypoints", "line", "spline")
#: Header names (case-insensitive) of the time (s), x (mm) and y (mm) columns.
TIME_COLUMNS = ("t_s", "time_s")
X_COLUMNS = ("x", "x_mm")
Y_COLUMNS = ("y", "y_mm")
#: With ``kind=None``, a file without a time column is read as waypoints up to this many rows.
MAX_AUTO_WAYPOINTS = 200
#: The rule of ``kind=None``.
AUTO_RULE = ("time column -> timed; no time column, no other column named like time ('t', 'time', 't_ms', ...) "
             "and at most MAX_AUTO_WAYPOINTS rows (and not N) -> waypoints; otherwise refused")
#: The message for a file that could be either (``{path}``, ``{rows}``, ``{n}``, ``{ts}``, ``{hint}``).
AMBIGUOUS_MESSAGE = (
    "{path}: {rows} rows without a time column{what}: it could be a timed trajectory or dense waypoints. "
    "Choose: kind='timed' (or a 't_s' column) takes the rows as stage samples at ts_s = {ts} s, as they are; "
    "kind='waypoints' joins them by rest-to-rest lines, re-timed over duration_s (D3){hint}"
)
_TIME_TOL = 1e-3  # allowed deviation of a time stamp from the ts_s grid, in samples


def _read_text(path) -> tuple[str, str]:
    """The file's text (UTF-8, an optional byte-order mark removed), or one clear error."""
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    p = os.fspath(path)
    if os.path.isdir(p):
        raise IsADirectoryError(f"{p}: is a directory, not a contour CSV file")
    if not os.path.exists(p):
        raise FileNotFoundError(f"contour CSV file not found: {p!r}")
    try:
        with open(p, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise type(exc)(f"{p}: cannot read the contour CSV file: {exc.strerror or exc}") from exc
    if not data.strip():
        raise ValueError(f"{p}: the file is empty: no data rows (expected CSV rows of x, y in mm)")
    if data[:2] in (b"\xff\xfe", b"\xfe\xff") or _utf16_without_bom(data):
        raise ValueError(f"{p}: the file is UTF-16 text; save it as UTF-8 (or plain ASCII) CSV")
    nul = data.find(b"\x00")
    if nul >= 0:
        raise ValueError(f"{p}: not a text file (NUL byte at offset {nul}); expected a CSV of x, y in mm")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ValueError(f"{p}: line {line}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
                         "save the file as UTF-8 CSV") from None
    return p, text


def _utf16_without_bom(data: bytes) -> bool:
    """UTF-16 text of ASCII characters (a CSV of numbers): a NUL byte in every other place, none between."""
    half = len(data) // 2
    if half < 2:
        return False
    even, odd = data[0::2].count(0), data[1::2].count(0)
    return max(even, odd) >= 0.8 * half and min(even, odd) <= 0.1 * half


def _parse_float(text, lineno, col, path):
    try:
        v = float_from_text(text)
    except ValueError:
        comma = " (decimal commas? write decimals with '.')" if re.fullmatch(r"\s*[-+]?\d+,\d+\s*", text) else ""
        raise ValueError(f"{path}: line {lineno}: column {col} is not a number: {text!r}{comma}") from None
    if not math.isfinite(v):
        raise ValueError(f"{path}: line {lineno}: column {col} is not finite: {text!r}")
    return v


def _table(text, path, delimiter):
    """``(header or None, [(lineno, fields), ...])`` of the non-blank, non-comment lines."""
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise ValueError(f"{path}: no data rows (expected columns x, y in mm)")
    if delimiter is None:
        delimiter = next((d for d in (",", ";", "\t") if d in lines[0][1]), None)

    def split(ln):
        if delimiter is None:
            return ln.split()
        return [f.strip() for f in next(csv.reader(io.StringIO(ln), delimiter=delimiter))]

    rows = [(i, split(ln)) for i, ln in lines]
    try:
        [float(h) for h in rows[0][1]]
    except ValueError:
        return [h.strip().strip('"').lower() for h in rows[0][1]], rows[1:]
    return None, rows


def _columns(header, path):
    """Column indexes ``(ix, iy, it or None)``."""
    if header is None:
        return 0, 1, None
    cx = [i for i, h in enumerate(header) if h in X_COLUMNS]
    cy = [i for i, h in enumerate(header) if h in Y_COLUMNS]
    ct = [i for i, h in enumerate(header) if h in TIME_COLUMNS]
    if len(ct) > 1:
        raise ValueError(f"{path}: header {header!r} names more than one time column ({', '.join(TIME_COLUMNS)})")
    it = ct[0] if ct else None
    if len(cx) == 1 and len(cy) == 1:
        return cx[0], cy[0], it
    if len(header) == 2 and not cx and not cy:
        return 0, 1, None
    if any(re.fullmatch(r"[-+]?\d+([.,;]\d+)*", h) for h in header):  # '0,000000;0,000000': decimal commas
        raise ValueError(f"{path}: the first line {header!r} reads as numbers split by the column separator, not a "
                         "header: decimal commas? write decimals with '.' (e.g. 0.05;0.000125 or 0.05,0.000125)")
    raise ValueError(
        f"{path}: header {header!r} must name exactly one x column ('x' or 'x_mm') and one y column "
        "('y' or 'y_mm'), or have exactly two columns"
    )


def _numbers(rows, cols, path) -> np.ndarray:
    need = max(c for c in cols if c is not None) + 1
    out = np.empty((len(rows), len(cols)))
    for r, (lineno, fields) in enumerate(rows):
        if len(fields) < need:
            names = "x, y" + (", t_s" if cols[-1] is not None and len(cols) == 3 else "")
            raise ValueError(f"{path}: line {lineno}: expected at least {need} columns ({names}), got "
                             f"{len(fields)}: {','.join(fields)!r}")
        for j, c in enumerate(cols):
            out[r, j] = _parse_float(fields[c], lineno, c + 1, path)
    return out


def _uniform_times(t, xy, ts, path, lines, resample):
    """The samples on the ``ts`` grid: as they are when uniform, else resampled or refused."""
    step = np.diff(t)
    if np.any(step <= 0.0):
        k = int(np.argmax(step <= 0.0))
        raise ValueError(f"{path}: line {lines[k + 1]}: time t_s = {float(t[k + 1])!r} s does not increase "
                         f"(previous {float(t[k])!r} s)")
    rel = (t - t[0]) / ts
    dev = np.abs(rel - np.arange(t.size))
    if dev.max() <= _TIME_TOL:
        return xy
    if not resample:
        uniform = np.abs(step - step[0]).max() <= _TIME_TOL * ts
        if uniform:  # a steady step, but not the stage's: the message below read as if the times were uneven
            raise ValueError(
                f"{path}: the times are uniform at a step of {float(step[0]):.6g} s, but the stage samples at ts_s = {ts} s "
                "(one row per sample). Write one row per ts_s, pass resample=True to interpolate linearly onto the "
                "ts_s grid, or build the stage with that ts_s")
        k = int(np.argmax(dev > _TIME_TOL))
        raise ValueError(
            f"{path}: line {lines[k]}: the times are not uniform at the stage's ts_s = {ts} s (t_s = {float(t[k])!r} s is "
            f"{dev[k]:.3g} samples off the grid; median step {float(np.median(step)):.6g} s). Write one row per "
            "sample at ts_s, or pass resample=True to interpolate linearly onto the ts_s grid"
        )
    grid = t[0] + ts * np.arange(int(math.floor((t[-1] - t[0]) / ts * (1 + 1e-12))) + 1)
    return np.column_stack([np.interp(grid, t, xy[:, 0]), np.interp(grid, t, xy[:, 1])])


def _waypoint_lines(pts, lines, path):
    same = np.flatnonzero(np.all(pts[1:] == pts[:-1], axis=1))  # (no difference: 1e308 - (-1e308) overflows)
    if same.size:
        k = int(same[0])
        raise ValueError(f"{path}: lines {lines[k]} and {lines[k + 1]} give the same point "
                         f"{tuple(pts[k].tolist())}; remove one (waypoints must differ)")


def _time_like(header) -> list[str]:
    """Header names that look like time but are not a time column (:data:`TIME_COLUMNS`): 't', 'time',
    'timestamp', 't_ms', 'time_us', ..."""
    return [h for h in header or () if h not in TIME_COLUMNS
            and (h in ("t", "time", "timestamp") or h.startswith(("t_", "time_")))]


def _decide(kind, has_time, rows, n, ts, path, header):
    """``"timed"`` or the waypoint kind for ``kind=None`` (:data:`AUTO_RULE`), or refuse."""
    if kind is not None:
        return kind
    if has_time:
        return "timed"
    like = _time_like(header)
    if rows != n and rows <= MAX_AUTO_WAYPOINTS and not like:
        return "line"
    hint = ""
    if like:
        hint = (f"; the column {like[0]!r} is not read as time (only {' or '.join(map(repr, TIME_COLUMNS))}, in "
                "seconds): name it 't_s' for a timed trajectory")
    if rows == n:
        what = f", one per stage sample (N = {n})"
    elif rows > MAX_AUTO_WAYPOINTS:
        what = f" (more than {MAX_AUTO_WAYPOINTS} waypoints)"
    else:  # few enough for waypoints, but a column named like time
        what = f" but a column {like[0]!r}"
    raise ValueError(AMBIGUOUS_MESSAGE.format(path=path, rows=rows, what=what, ts=ts, hint=hint))


def from_csv(path, kind=None, closed=False, delimiter=None, duration_s=None, ts_s=DEFAULT_TS_S, name=None,
             resample=False, reversal_tol_mm=REVERSAL_TOL_MM) -> Contour:
    """A contour from a CSV file: a timed trajectory or waypoints (see the module docstring).

    Blank lines and lines starting with ``#`` are skipped.  An optional header line (any non-numeric
    first row) names the columns ``x``/``x_mm``, ``y``/``y_mm`` and optionally ``t_s``/``time_s``
    (case-insensitive; other columns are ignored); without a header the first two columns are x and
    y.  The delimiter is detected (comma, semicolon, tab or whitespace) unless given.

    Parameters
    ----------
    path : str or os.PathLike
    kind : {None, "timed", "waypoints", "line", "spline"}
        ``None``: decide by :data:`AUTO_RULE`. ``"waypoints"`` is ``"line"``.
    closed : bool
        Waypoints only: return to the first waypoint.
    delimiter : str, optional
    duration_s : float, optional
        Waypoints: the nominal duration (default 14 s). Timed: if given, must match the samples.
    ts_s : float
        The stage's sample time (s).
    name : str, optional
        Default: the file's name, extension included (``"parabola.csv"``: a file is never taken for
        the paper's contour of that name, e.g. by ``gains="paper"`` or the scorer's Table 1 rows).
    resample : bool
        Timed with a time column: interpolate non-uniform increasing times linearly onto the
        ``ts_s`` grid (from the first time to the last whole sample) instead of refusing them.
    reversal_tol_mm : float
        Timed: x reversals up to this size (mm) do not cut the trajectory into a new piece
        (:func:`pdilc_gym.contours.from_samples`; default 1 µm).

    Returns
    -------
    Contour
        A :class:`pdilc_gym.contours.TimedContour` for a timed trajectory.

    Raises
    ------
    FileNotFoundError, IsADirectoryError
        No such file, or a directory.
    ValueError
        Empty, UTF-16, binary or non-UTF-8 files; missing/ambiguous columns; non-numeric or
        non-finite cells; too few rows; repeated waypoints; non-uniform or decreasing times; a file
        that ``kind=None`` cannot classify; each naming the file (and the line).
    """
    if kind not in CSV_KINDS:
        raise ValueError(f"kind must be one of {', '.join(map(repr, CSV_KINDS))}, got {kind!r}")
    if not isinstance(resample, (bool, np.bool_)):
        raise TypeError(f"resample must be a bool, got {resample!r}")
    ts_s = as_float(ts_s, "ts_s", positive=True)
    reversal_tol_mm = as_float(reversal_tol_mm, "reversal_tol_mm", nonnegative=True)
    if duration_s is not None:
        duration_s = as_float(duration_s, "duration_s", positive=True)
    p, text = _read_text(path)
    header, rows = _table(text, p, delimiter)
    ix, iy, it = _columns(header, p)
    n = round((DEFAULT_DURATION_S if duration_s is None else duration_s) / ts_s)
    kind = _decide(kind, it is not None, len(rows), n, ts_s, p, header)
    timed = kind == "timed"
    data = _numbers(rows, (ix, iy, it) if timed and it is not None else (ix, iy), p)
    lines = [ln for ln, _ in rows]
    if name is None:
        name = os.path.basename(p) or "csv"  # the file name, extension included: never a built-in contour's name
    need = 3 if kind == "spline" else 2
    if data.shape[0] < need:
        raise ValueError(f"{p}: {data.shape[0]} point(s); kind={kind!r} needs at least {need}")
    try:
        if not timed:
            _waypoint_lines(data, lines, p)
            return from_waypoints(data, kind="spline" if kind == "spline" else "line", closed=closed,
                                  duration_s=DEFAULT_DURATION_S if duration_s is None else duration_s,
                                  ts_s=ts_s, name=name)
        xy = data[:, :2] if it is None else _uniform_times(data[:, 2], data[:, :2], ts_s, p, lines, resample)
        if duration_s is not None and xy.shape[0] != n:
            raise ValueError(f"the file holds {xy.shape[0]} samples but duration_s = {duration_s} s at ts_s = "
                             f"{ts_s} s asks for {n}; leave duration_s out for a timed file")
        if closed:
            raise ValueError("closed=True applies to waypoints only; a timed trajectory is used as it is")
        return from_samples(xy[:, 0], xy[:, 1], ts_s=ts_s, name=name, reversal_tol_mm=reversal_tol_mm)
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(msg if msg.startswith(p) else f"{p}: {msg}") from None


#: Added to a CSV file's refusal on a command line, where ``kind=`` and ``resample=`` cannot be given.
COMMAND_LINE_HINT = (" (on the command line: a 't_s' column makes the file a timed trajectory, its times on the "
                     "ts_s grid; a file of at most {n} rows without one (nor a column named like time) is read as "
                     "waypoints; kind= and resample= are options of pdilc_gym.contours.from_csv in Python)")


def from_csv_command_line(path, **kwargs):
    """:func:`from_csv` for the command lines (``run``, ``sigma``, the scorer): a refusal whose remedy is a
    keyword the command line does not have (``kind=``, ``resample=``) also says what the file can do."""
    try:
        return from_csv(path, **kwargs)
    except ValueError as exc:
        if "kind=" not in str(exc) and "resample=" not in str(exc):
            raise
        raise ValueError(f"{exc}{COMMAND_LINE_HINT.format(n=MAX_AUTO_WAYPOINTS)}") from None
