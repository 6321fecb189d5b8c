"""contour_info: which contours each law accepts, checked against the contours themselves."""

from __future__ import annotations

import math

import pytest

from pdilc_gym import run_ilc
from pdilc_gym.contours import (
    CONTOURS,
    PROCEDURAL_FAMILIES,
    contour_info,
    contour_table,
    make_contour,
    split_contours,
)


def test_builtin_rows_match_the_contours():
    rows = {r.name: r for r in contour_info()}
    assert list(rows) == list(CONTOURS) + [f"random:{f}" for f in PROCEDURAL_FAMILIES]
    for name in CONTOURS:
        c, r = make_contour(name), rows[name]
        assert r.source == "built-in"
        assert r.pdilc_usable == c.is_function_of_x
        assert r.closed == (math.dist(c.start_mm, c.end_mm) < 1e-9)
        assert r.kernels == (c.kernel_geometry() is not None)
        assert set(r.segment_kinds) == {g.kind for g in c.segments}
        assert ("pdilc" in r.laws) == r.pdilc_usable and {"tdilc", "ccilc"} <= set(r.laws)
    assert [n for n in CONTOURS if rows[n].pdilc_usable] == ["sector", "parabola", "line", "polygon", "spline"]
    assert [n for n in CONTOURS if rows[n].closed] == ["sector", "circle", "figure-eight", "polygon"]
    assert [n for n in CONTOURS if not rows[n].kernels] == ["figure-eight"]
    assert rows["sector"].as_dict()["laws"] == ["pdilc", "ccilc", "tdilc"]  # the registry's order (LAWS)


def test_family_rows_hold_for_every_fixed_contour():
    rows = {r.name: r for r in contour_info()}
    for f in PROCEDURAL_FAMILIES:
        r = rows[f"random:{f}"]
        assert r.source == "procedural"
        for c in split_contours("validation", f):
            assert c.is_function_of_x == r.pdilc_usable
            assert (math.dist(c.start_mm, c.end_mm) < 1e-9) == r.closed
            assert {g.kind for g in c.segments} <= set(r.segment_kinds)
            assert (c.kernel_geometry() is not None) == r.kernels


@pytest.mark.parametrize("name", ["circle", "figure-eight"])
def test_pdilc_refuses_with_the_usable_list(name):
    with pytest.raises(ValueError) as err:
        run_ilc(name, "pdilc", "paper", trials=1)
    msg = str(err.value)
    assert f"contour {name!r} is not usable by the position-domain law" in msg
    assert "the built-in contours PDILC can use: sector, parabola, line, polygon, spline" in msg
    assert "procedural families: random:smooth, random:polyline, random:arcs, random:mixed" in msg


def test_table():
    lines = contour_table().splitlines()
    assert len(lines) == 1 + len(CONTOURS) + len(PROCEDURAL_FAMILIES)
    assert lines[2].split()[:4] == ["parabola", "yes", "no", "yes"]
    assert lines[3].split()[:4] == ["circle", "no", "yes", "yes"]
