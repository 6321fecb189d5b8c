"""Procedural contours: stroke, determinism, disjoint splits, PDILC and kernel usability, golden shape."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest
from scipy.integrate import quad

from pdilc_gym import run_ilc
from pdilc_gym.contours import (
    PROCEDURAL_FAMILIES,
    ArcSegment,
    LineSegment,
    ParabolaSegment,
    make_contour,
    procedural_contour,
    sample_contour,
    split_contours,
)
from pdilc_gym.contours import procedural as P
from pdilc_gym.ilc import ILCBatch
from pdilc_gym.qfilters import QFilter
from pdilc_gym.stage import Stage

N_TRAIN = 60  # train draws per family in the tests


def sample_hash(c) -> str:
    """An independent geometry hash: the sampled reference's exact bytes."""
    return hashlib.sha256(np.stack([c.x_mm, c.y_mm]).tobytes()).hexdigest()


@pytest.fixture(scope="module")
def train():
    return {f: [sample_contour(np.random.default_rng(1000 + i), f) for i in range(N_TRAIN)] for f in PROCEDURAL_FAMILIES}


def _all(train):
    return [c for cs in train.values() for c in cs] + list(split_contours("test")) + list(split_contours("validation"))


def test_sizes_names_and_timing():
    test = split_contours("test")
    assert len(test) == 4 * 50 and len(split_contours("validation")) == 4 * 20
    assert [c.name for c in split_contours("test", "smooth")[:2]] == ["test/smooth/000", "test/smooth/001"]
    assert all(c.n_samples == 2800 and c.ts_s == 0.005 for c in test)
    assert procedural_contour("test/arcs/007") is split_contours("test", "arcs")[7]
    short = split_contours("test", "mixed", ts_s=0.01, duration_s=2.0)[0]
    assert short.n_samples == 200 and short.segments[0].start_mm == split_contours("test", "mixed")[0].start_mm


def test_inside_the_stroke_box(train):
    for c in _all(train):
        x0, x1, y0, y1 = c.bounds_mm()
        assert -25.0 <= x0 and x1 <= 25.0 and -25.0 <= y0 and y1 <= 25.0, c.name
        assert np.all(np.abs(c.x_mm) <= 25.0) and np.all(np.abs(c.y_mm) <= 25.0)


def test_pdilc_usable_with_bounded_slope(train):
    for c in _all(train):
        assert c.is_function_of_x, c.name
        for g in c.segments:
            lo, hi = g.x_range_mm
            assert hi - lo > 1.0
            slope = g.dydx(np.linspace(lo, hi, 2001))
            assert np.max(np.abs(slope)) <= 1.5 + 1e-9, (c.name, g)
        y = c.y_ref_of_x_mm(c.x_mm)
        np.testing.assert_allclose(y, c.y_mm, atol=1e-9)  # on the reference, y_ref(x) is the reference's y


def test_kernel_geometry_for_the_analytic_families(train):
    for f, cs in train.items():
        for c in cs[:10] + list(split_contours("test", f)[:10]):
            kinds = {g.kind for g in c.segments}
            if f == "smooth":
                assert kinds == {"spline"} and c.kernel_geometry() is not None  # a MONO row
            else:
                assert kinds <= {"line", "arc", "parabola"} and c.kernel_geometry() is not None, c.name
    assert all(len({g.kind for g in c.segments}) >= 2 for c in split_contours("test", "mixed"))
    assert all(len(c.segments) >= 2 for c in split_contours("test", "polyline"))


def test_deterministic_for_a_seed():
    for f in ("any",) + PROCEDURAL_FAMILIES:
        a = sample_contour(np.random.default_rng(7), f)
        b = sample_contour(np.random.default_rng(7), f)
        assert a.name == b.name and sample_hash(a) == sample_hash(b)
        assert sample_hash(sample_contour(np.random.default_rng(8), f)) != sample_hash(a)
    same = make_contour("random:smooth", seed=5)
    assert sample_hash(same) == sample_hash(sample_contour(np.random.default_rng(5), "smooth"))
    assert make_contour("random", seed=5, family="arcs").name == sample_contour(np.random.default_rng(5), "arcs").name
    assert make_contour("test/polyline/004").name == "test/polyline/004"


def test_splits_are_disjoint(train):
    test = {sample_hash(c) for c in split_contours("test")}
    val = {sample_hash(c) for c in split_contours("validation")}
    tr = {sample_hash(c) for cs in train.values() for c in cs}
    assert len(test) == 200 and len(val) == 80 and len(tr) == 4 * N_TRAIN
    assert not (test & val) and not (tr & test) and not (tr & val)


def test_train_cannot_draw_a_fixed_contour_even_from_its_reserved_seed():
    """A train draw from the very generator that made test/f/j (or validation/f/j) skips that geometry."""
    for split in ("test", "validation"):
        for fi, f in enumerate(PROCEDURAL_FAMILIES):
            for j in (0, 3):
                fixed = procedural_contour(f"{split}/{f}/{j:03d}")
                drawn = sample_contour(np.random.default_rng([P.SPLIT_KEYS[split], fi, j]), f, "train")
                assert sample_hash(drawn) != sample_hash(fixed)
                assert P.spec_hash(P.geometry_spec(np.random.default_rng([P.SPLIT_KEYS[split], fi, j]), f)) \
                    in P._reserved_hashes()


def test_fixed_splits_by_sampling():
    rng = np.random.default_rng(0)
    names = {sample_contour(rng, "arcs", "test").name for _ in range(40)}
    assert names <= {f"test/arcs/{j:03d}" for j in range(50)} and len(names) > 10
    assert sample_contour(np.random.default_rng(1), split="validation").name.startswith("validation/")


def _independent_length(g) -> float:
    if isinstance(g, LineSegment):
        return math.dist(g.p0_mm, g.p1_mm)
    if isinstance(g, ArcSegment):
        return g.radius_mm * abs(g.theta1_rad - g.theta0_rad)
    assert isinstance(g, ParabolaSegment)
    (xa, _), (xb, _) = g.start_mm, g.end_mm
    h = 1e-3
    slope = lambda x: (g.y_of_x(x + h) - g.y_of_x(x - h)) / (2 * h)  # exact for a quadratic  # noqa: E731
    return quad(lambda x: math.sqrt(1.0 + float(slope(x)) ** 2), min(xa, xb), max(xa, xb), epsabs=1e-13)[0]


def test_golden_shape_of_a_fixed_test_contour():
    c = procedural_contour("test/mixed/001")
    assert [g.kind for g in c.segments] == GOLDEN_KINDS
    assert c.length_mm == pytest.approx(sum(_independent_length(g) for g in c.segments), abs=1e-9)
    assert c.length_mm == pytest.approx(GOLDEN_LENGTH_MM, abs=1e-9)
    assert c.start_mm == pytest.approx(GOLDEN_START_MM, abs=1e-12)


#: test/mixed/001 as generated on 2026-12-15 (numpy PCG64 streams are stable across versions).
GOLDEN_KINDS = ["arc", "parabola", "line", "parabola", "line"]
GOLDEN_LENGTH_MM = 70.18427855569414
GOLDEN_START_MM = (10.76647965034045, 1.1438011138537973)


def test_pdilc_runs_on_the_compiled_path():
    c = procedural_contour("test/arcs/001")
    batch = ILCBatch(Stage(), "pdilc", c, 1, QFilter(), 1)
    assert batch.backend == "numba"
    curve = run_ilc(c, "pdilc", "paper", trials=2)
    assert np.all(np.isfinite(curve.contour_rms_um)) and curve.contour_rms_um[0] > 0


def test_errors():
    with pytest.raises(ValueError, match="unknown procedural family 'wavy'; valid: any, smooth"):
        sample_contour(np.random.default_rng(0), "wavy")
    with pytest.raises(ValueError, match="unknown split 'dev'"):
        sample_contour(np.random.default_rng(0), split="dev")
    with pytest.raises(TypeError, match="numpy.random.Generator"):
        sample_contour(3)
    with pytest.raises(ValueError, match="not a fixed list"):
        split_contours("train")
    with pytest.raises(ValueError, match="e.g. 'test/smooth/007'"):
        procedural_contour("test/smooth/050")
    with pytest.raises(TypeError, match="exactly one of seed"):
        make_contour("random")
    with pytest.raises(TypeError, match="seed must be an int"):
        make_contour("random", seed=-1)
    with pytest.raises(TypeError, match=r"unknown keyword argument\(s\) \['radius_mm'\]"):
        make_contour("random:arcs", seed=1, radius_mm=3)
    with pytest.raises(ValueError, match="unknown procedural family"):
        make_contour("random:wavy", seed=1)
