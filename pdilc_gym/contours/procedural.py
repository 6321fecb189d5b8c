"""Procedural contours: a seeded generator with disjoint train / validation / test splits.

Every generated contour

* lies inside the stage's stroke, read as the box ``|x| <= 25 mm, |y| <= 25 mm`` around the
  origin (``paper.STROKE_MM`` = 50 mm per axis, centred on mid-stroke; the stage starts at rest on
  the contour's first point, D2), checked on each segment's exact bounding box;
* is a function of x on every segment with ``|dy/dx| <= MAX_SLOPE`` (1.5), so the position-domain
  law (PDILC, D6) can use it;
* is timed by the D3 rules: every segment rest-to-rest with the quintic, durations proportional to
  lengths, N = round(duration_s / ts_s) samples (2800 at 5 ms by default), the end at the last
  sample.

Families (:data:`PROCEDURAL_FAMILIES`):

``smooth``
    one cubic spline ``y = S(x)`` through 4-7 waypoints of increasing (or decreasing) x, one
    rest-to-rest move (spline segment; the compiled kernels run it as a ``MONO`` row: its
    distance polyline, monotone in x, and its cubic pieces).
``polyline``
    2-6 straight edges with corners (x may reverse at a corner, like the sector).
``arcs``
    2-4 circular arcs, each inside one half circle where the slope bound holds.
``mixed``
    3-5 segments of at least two kinds among lines, arcs and parabolas.

The compiled kernels run every family (:meth:`Contour.kernel_geometry` is not None).

Splits. ``split="test"`` and ``split="validation"`` are fixed lists per family
(:data:`SPLIT_SIZES`: 50 and 20), contour ``j`` of family ``f`` drawn from the reserved seed
``numpy.random.default_rng([SPLIT_KEYS[split], family index, j])``; they are named
``"test/smooth/007"`` and so on. ``split="train"`` draws from the caller's generator and refuses
(draws again) any geometry whose hash is one of the reserved lists', so no train draw can equal a
validation or test contour, whatever the generator's seed. Train contours are named
``"train/<family>/<first 10 hex digits of the geometry hash>"``.

Examples
--------
>>> c = sample_contour(np.random.default_rng(0), family="polyline")
>>> c.n_samples, c.is_function_of_x, c.kernel_geometry() is not None
(2800, True, True)
>>> split_contours("test", "arcs")[7].name
'test/arcs/007'
"""

from __future__ import annotations

import functools
import hashlib
import math
from collections.abc import Mapping

import numpy as np
from scipy.interpolate import CubicSpline

from pdilc_gym import paper
from pdilc_gym.contours._checks import as_float
from pdilc_gym.contours.catalog import FamilySpec, contour_key, random_family, register_family
from pdilc_gym.contours.contour import Contour
from pdilc_gym.contours.segments import (
    ArcSegment,
    LineSegment,
    ParabolaSegment,
    SplineSegment,
)
from pdilc_gym.contours.timing import DEFAULT_DURATION_S, DEFAULT_TS_S

__all__ = ["PROCEDURAL_FAMILIES", "SPLITS", "SPLIT_SIZES", "SPLIT_KEYS", "BOX_HALF_MM", "MAX_SLOPE", "sample_contour",
           "split_contours", "procedural_contour", "fixed_split_of", "check_training_contour", "trained_split_of",
           "geometry_spec", "spec_hash"]

#: The generator's families.
PROCEDURAL_FAMILIES = ("smooth", "polyline", "arcs", "mixed")
#: The splits.
SPLITS = ("train", "validation", "test")
#: Contours per family of the fixed splits.
SPLIT_SIZES = {"validation": 20, "test": 50}
#: Reserved first seed word of each fixed split.
SPLIT_KEYS = {"validation": 0x5EED_0A11, "test": 0x5EED_7E57}
#: Half width of the stroke box (mm): contours lie in ``|x|, |y| <= BOX_HALF_MM``.
BOX_HALF_MM = paper.STROKE_MM / 2.0
#: Bound on |dy/dx| on every segment of a generated contour.
MAX_SLOPE = 1.5
_MIN_ANGLE = math.atan(1.0 / MAX_SLOPE)  # |cot(theta)| <= MAX_SLOPE on [_MIN_ANGLE, pi - _MIN_ANGLE]
_MAX_TRIES = 10_000

for _name, _desc, _kinds, _kern in (
    ("smooth", "one cubic spline y = S(x), one rest-to-rest move", ("spline",), True),
    ("polyline", "2-6 straight edges with corners", ("line",), True),
    ("arcs", "2-4 circular arcs", ("arc",), True),
    ("mixed", "3-5 lines, arcs and parabolas", ("line", "arc", "parabola"), True),
):
    register_family(FamilySpec(_name, _desc, _kinds, function_of_x=True, closed=False, kernels=_kern))


# ---------------------------------------------------------------------------- geometry specs
# A spec is a tuple of (kind, params) with float params; it fixes the geometry exactly.
def _inside(bounds, margin=0.0) -> bool:
    x0, x1, y0, y1 = bounds
    h = BOX_HALF_MM - margin
    return -h <= x0 and x1 <= h and -h <= y0 and y1 <= h


def _line(rng, p):
    dx = rng.uniform(4.0, 20.0) * rng.choice((-1.0, 1.0))
    slope = rng.uniform(-MAX_SLOPE, MAX_SLOPE)
    q = (p[0] + dx, p[1] + slope * dx)
    return ("line", (p[0], p[1], q[0], q[1])), q


def _arc(rng, p):
    r = rng.uniform(5.0, 20.0)
    lo = _MIN_ANGLE + (math.pi if rng.random() < 0.5 else 0.0)
    hi = lo + math.pi - 2.0 * _MIN_ANGLE
    t0 = rng.uniform(lo, hi)
    t1 = rng.uniform(lo, hi)
    if abs(t1 - t0) < 0.35:
        return None, p
    c = (p[0] - r * math.cos(t0), p[1] - r * math.sin(t0))
    seg = ArcSegment(c, r, t0, t1)
    return ("arc", (c[0], c[1], r, t0, t1)), seg.end_mm


def _parabola(rng, p):
    dx = rng.uniform(5.0, 20.0) * rng.choice((-1.0, 1.0))
    a = rng.uniform(0.005, 0.06) * rng.choice((-1.0, 1.0))
    s0 = rng.uniform(-MAX_SLOPE, MAX_SLOPE)
    if abs(s0 + 2.0 * a * dx) > MAX_SLOPE:
        return None, p
    xs, ys = p
    b = s0 - 2.0 * a * xs
    c = ys - s0 * xs + a * xs * xs
    seg = ParabolaSegment(a, b, c, xs, xs + dx)
    return ("parabola", (a, b, c, xs, xs + dx)), seg.end_mm


_MAKERS = {"line": _line, "arc": _arc, "parabola": _parabola}


def _segment(kind, params):
    if kind == "line":
        return LineSegment(params[:2], params[2:])
    if kind == "arc":
        return ArcSegment(params[:2], *params[2:])
    if kind == "parabola":
        return ParabolaSegment(*params)
    n = len(params) // 2
    return SplineSegment(np.column_stack([params[:n], params[n:]]), param="x")


def _chain(rng, kinds):
    """A chain of segments of the given kinds from a random start, or None if one did not fit."""
    p = (rng.uniform(-15.0, 15.0), rng.uniform(-15.0, 15.0))
    spec = []
    for kind in kinds:
        for _ in range(50):
            item, q = _MAKERS[kind](rng, p)
            if item is not None and _inside(_segment(*item).bounds_mm()):
                spec.append(item)
                p = q
                break
        else:
            return None
    return tuple(spec)


def _smooth(rng):
    k = int(rng.integers(4, 8))
    gaps = rng.uniform(4.0, 10.0, k - 1)
    if gaps.sum() > 44.0:
        return None
    x = rng.uniform(-22.0, 22.0 - gaps.sum()) + np.concatenate([[0.0], np.cumsum(gaps)])
    y = rng.uniform(-15.0, 15.0) + np.concatenate([[0.0], np.cumsum(gaps * rng.uniform(-1.0, 1.0, k - 1))])
    spl = CubicSpline(x, y)  # what SplineSegment(param="x") builds (not-a-knot)
    xg = np.linspace(x[0], x[-1], 4001)
    if np.max(np.abs(spl(xg, 1))) > MAX_SLOPE - 0.02 or np.max(np.abs(spl(xg))) > BOX_HALF_MM - 0.5:
        return None
    if rng.random() < 0.5:
        x, y = x[::-1], y[::-1]
    return (("spline", tuple(x.tolist()) + tuple(y.tolist())),)


def _draw_once(rng, family):
    if family == "smooth":
        return _smooth(rng)
    if family == "polyline":
        return _chain(rng, ["line"] * int(rng.integers(2, 7)))
    if family == "arcs":
        return _chain(rng, ["arc"] * int(rng.integers(2, 5)))
    kinds = [("line", "arc", "parabola")[i] for i in rng.integers(0, 3, int(rng.integers(3, 6)))]
    if len(set(kinds)) < 2:
        return None
    return _chain(rng, kinds)


def geometry_spec(rng: np.random.Generator, family: str) -> tuple:
    """Draw one geometry spec of ``family`` from ``rng`` (rejection sampling, all randomness from rng).

    Returns
    -------
    tuple of (kind, params)
        ``kind`` one of ``"line"``, ``"arc"``, ``"parabola"``, ``"spline"``; ``params`` floats
        (line: x0, y0, x1, y1; arc: cx, cy, r, theta0, theta1; parabola: a, b, c, x0, x1;
        spline: waypoint x then y).
    """
    _check_family(family, allow_any=False)
    for _ in range(_MAX_TRIES):
        spec = _draw_once(rng, family)
        if spec is not None:
            return spec
    raise RuntimeError(f"no {family} contour found in {_MAX_TRIES} draws")  # pragma: no cover


def spec_hash(spec: tuple) -> str:
    """SHA-256 (hex) of a geometry spec: its kinds and the exact bytes of its floats."""
    h = hashlib.sha256()
    for kind, params in spec:
        h.update(kind.encode())
        h.update(np.asarray(params, dtype="<f8").tobytes())
    return h.hexdigest()


# ---------------------------------------------------------------------------- splits
def _check_family(family, allow_any=True):
    valid = (("any",) if allow_any else ()) + PROCEDURAL_FAMILIES
    if family not in valid:
        raise ValueError(f"unknown procedural family {family!r}; valid: {', '.join(valid)}")


def _check_split(split):
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; valid: {', '.join(SPLITS)}")


@functools.cache
def _fixed_specs(split: str, family: str) -> tuple:
    fi = PROCEDURAL_FAMILIES.index(family)
    return tuple(geometry_spec(np.random.default_rng([SPLIT_KEYS[split], fi, j]), family)
                 for j in range(SPLIT_SIZES[split]))


@functools.lru_cache(maxsize=1)
def _reserved_hashes() -> frozenset:
    return frozenset(spec_hash(s) for split in SPLIT_KEYS for f in PROCEDURAL_FAMILIES for s in _fixed_specs(split, f))


def _build(spec, name, ts_s, duration_s) -> Contour:
    return Contour(name, [_segment(k, p) for k, p in spec], duration_s=duration_s, ts_s=ts_s)


@functools.lru_cache(maxsize=512)
def _fixed(split, family, j, ts_s, duration_s) -> Contour:
    return _build(_fixed_specs(split, family)[j], f"{split}/{family}/{j:03d}", ts_s, duration_s)


def _timing(ts_s, duration_s):
    return as_float(ts_s, "ts_s", positive=True), as_float(duration_s, "duration_s", positive=True)


def fixed_split_of(name) -> str | None:
    """The fixed split (``"validation"`` or ``"test"``) whose contours a name of the form
    ``<split>/...`` would select, spelled in any way :func:`~pdilc_gym.contours.make_contour` reads
    (:func:`~pdilc_gym.contours.catalog.contour_key`), or a :class:`Contour` of such a name; else None (a
    paper contour, a file, ``"random..."``, or not a contour).

    >>> fixed_split_of("test/smooth/007"), fixed_split_of(" Validation/arcs/999"), fixed_split_of("random:arcs")
    ('test', 'validation', None)
    """
    if isinstance(name, Contour):
        name = name.name
    key = contour_key(name) if isinstance(name, str) else ""
    head = key.split("/", 1)[0] if "/" in key else None
    return head if head in SPLIT_SIZES else None


def check_training_contour(name) -> None:
    """Refuse a contour of a held-out split (:func:`fixed_split_of`) for training (``ValueError``)."""
    held_out = fixed_split_of(name)
    if held_out is not None:
        raise ValueError(f"training never sees the {held_out} split: contour {name!r} is one of its contours "
                         "(validation is the evaluation's, test the score's); train on 'random' or 'random:<family>' "
                         f"({', '.join(PROCEDURAL_FAMILIES)}: the train split) or a paper contour")


def trained_split_of(env_kwargs) -> str | None:
    """The held-out split (``"validation"`` or ``"test"``) a training run of these env keywords drew from: its
    ``contour`` is one of the split's contours (:func:`fixed_split_of`), or a ``"random..."`` contour drawn with
    ``contour_split`` other than ``"train"``; else None. What the scorer reads in a model's record (an rl-zoo
    model's ``env_kwargs``: the project's trainer refuses both, :func:`check_training_contour`).

    >>> trained_split_of({"contour": "random", "contour_split": "test"}), trained_split_of({"contour": "sector"})
    ('test', None)
    """
    kw = env_kwargs if isinstance(env_kwargs, Mapping) else {}
    contour = kw.get("contour", "random")
    split = fixed_split_of(contour)
    if split is None and random_family(contour) is not None and kw.get("contour_split", "train") in SPLIT_SIZES:
        split = str(kw["contour_split"])
    return split


def procedural_contour(name: str, ts_s=DEFAULT_TS_S, duration_s=DEFAULT_DURATION_S) -> Contour:
    """A contour of a fixed split by its name, e.g. ``"test/smooth/007"``.

    Raises
    ------
    ValueError
        If the name is not ``<validation|test>/<family>/<index>`` with an index in range.

    Examples
    --------
    >>> procedural_contour("validation/mixed/003").name
    'validation/mixed/003'
    """
    parts = name.split("/") if isinstance(name, str) else []
    ok = len(parts) == 3 and parts[0] in SPLIT_SIZES and parts[1] in PROCEDURAL_FAMILIES and parts[2].isdigit()
    if not ok or int(parts[2]) >= SPLIT_SIZES[parts[0]]:
        raise ValueError(
            f"unknown procedural contour {name!r}; valid: '<split>/<family>/<index>' with split validation "
            f"(index 0-{SPLIT_SIZES['validation'] - 1}) or test (index 0-{SPLIT_SIZES['test'] - 1}) and family "
            f"{', '.join(PROCEDURAL_FAMILIES)}, e.g. 'test/smooth/007'"
        )
    return _fixed(parts[0], parts[1], int(parts[2]), *_timing(ts_s, duration_s))


def split_contours(split: str, family: str = "any", ts_s=DEFAULT_TS_S,
                   duration_s=DEFAULT_DURATION_S) -> tuple[Contour, ...]:
    """The fixed list of a split: ``SPLIT_SIZES[split]`` contours per family, in order.

    Parameters
    ----------
    split : {"validation", "test"}
    family : {"any", "smooth", "polyline", "arcs", "mixed"}
        ``"any"``: every family's list, one after the other (200 test, 80 validation contours).
    ts_s, duration_s : float
        Timing (s).

    Raises
    ------
    ValueError
        For ``split="train"`` (not a fixed list: use :func:`sample_contour`), an unknown split or
        family.
    """
    if split == "train":
        raise ValueError("split='train' is not a fixed list; draw train contours with sample_contour(rng, ...)")
    _check_split(split)
    _check_family(family)
    fams = PROCEDURAL_FAMILIES if family == "any" else (family,)
    ts, dur = _timing(ts_s, duration_s)
    return tuple(_fixed(split, f, j, ts, dur) for f in fams for j in range(SPLIT_SIZES[split]))


def sample_contour(rng: np.random.Generator, family: str = "any", split: str = "train", ts_s=DEFAULT_TS_S,
                   duration_s=DEFAULT_DURATION_S) -> Contour:
    """Draw a procedural contour; all randomness comes from ``rng``.

    Parameters
    ----------
    rng : numpy.random.Generator
        E.g. an environment's ``np_random``.
    family : {"any", "smooth", "polyline", "arcs", "mixed"}
        ``"any"`` draws the family uniformly first.
    split : {"train", "validation", "test"}
        ``"train"``: a new geometry, never one of the fixed lists'. ``"validation"``/``"test"``: a
        uniformly drawn member of the fixed list (of the drawn family).
    ts_s, duration_s : float
        Timing (s).

    Returns
    -------
    Contour

    Examples
    --------
    >>> a = sample_contour(np.random.default_rng(3), "smooth")
    >>> b = sample_contour(np.random.default_rng(3), "smooth")
    >>> a.name == b.name and a.name.startswith("train/smooth/"), bool((a.x_mm == b.x_mm).all())
    (True, True)
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    _check_split(split)
    _check_family(family)
    ts, dur = _timing(ts_s, duration_s)
    if family == "any":
        family = PROCEDURAL_FAMILIES[int(rng.integers(len(PROCEDURAL_FAMILIES)))]
    if split != "train":
        return _fixed(split, family, int(rng.integers(SPLIT_SIZES[split])), ts, dur)
    reserved = _reserved_hashes()
    while True:
        spec = geometry_spec(rng, family)
        h = spec_hash(spec)
        if h not in reserved:
            return _build(spec, f"train/{family}/{h[:10]}", ts, dur)
