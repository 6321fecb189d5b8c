"""Segment registry and the compiled kernels' geometry rows (layout pinned column by column)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdilc_gym import _kernels
from pdilc_gym.contours import (
    SEGMENT_TYPES,
    ArcSegment,
    Contour,
    LineSegment,
    ParabolaSegment,
    ParametricSegment,
    PolylineSegment,
    Segment,
    SplineSegment,
    make_contour,
    register_segment,
    sector,
)


def test_registry_lists_every_segment_type():
    assert SEGMENT_TYPES == {"line": LineSegment, "arc": ArcSegment, "parabola": ParabolaSegment,
                             "parametric": ParametricSegment, "spline": SplineSegment,
                             "polyline": PolylineSegment}
    with pytest.raises(ValueError, match="already registered"):
        class Other(LineSegment):
            kind = "line"

        register_segment(Other)
    with pytest.raises(TypeError, match="Segment subclass"):
        register_segment(int)


def test_line_row():
    code, row = LineSegment((1.0, 2.0), (5.0, 4.0)).kernel_row()
    assert code == _kernels.LINE and row.shape == (_kernels.N_PARAMS,)
    want = np.zeros(_kernels.N_PARAMS)
    want[:6] = 1.0, 2.0, 4.0, 2.0, 1.0 / 20.0, 0.5
    want[18:] = 1.0, 5.0
    np.testing.assert_array_equal(row, want)
    _, vertical = LineSegment((0.0, 0.0), (0.0, 3.0)).kernel_row()
    assert vertical[5] == 0.0 and vertical[18] == 0.0 and vertical[19] == 0.0  # not a function of x


def test_arc_row():
    a = ArcSegment((1.0, -1.0), 2.0, math.pi / 4, 3 * math.pi / 4)
    code, row = a.kernel_row()
    assert code == _kernels.ARC
    c45 = math.cos(math.pi / 4)
    (x0, y0), (x1, y1) = a.start_mm, a.end_mm
    want = [1.0, -1.0, 2.0, 0.0, c45, c45, -c45, c45, 1.0, x0, y0, x1, y1, 1.0]
    np.testing.assert_allclose(row[:14], want, atol=1e-15)
    np.testing.assert_allclose(row[18:], [min(x0, x1), max(x0, x1)], atol=1e-15)
    _, full = ArcSegment((0.0, 0.0), 3.0, 0.0, 2 * math.pi).kernel_row()
    assert full[3] == 1.0 and full[18] == 0.0 and full[19] == 0.0


def test_parabola_row_and_degenerate_parabola():
    code, row = ParabolaSegment(0.5, 1.0, 2.0, -2.0, 3.0).kernel_row()
    assert code == _kernels.PARA
    np.testing.assert_allclose(row[:7], [0.5, 1.0, 2.0, -1.0, 1.5, -1.0, 4.0])
    np.testing.assert_allclose(row[18:], [-2.0, 3.0])
    assert ParabolaSegment(0.0, 1.0, 0.0, 0.0, 1.0).kernel_row() is None


def test_contour_table_is_the_stack_of_rows():
    c = sector()
    types, params, start, stop, sin_t, cos_t, kappa, ref, aux, aux_start = c.kernel_geometry()
    rows = [g.kernel_row() for g in c.segments]
    np.testing.assert_array_equal(types, [r[0] for r in rows])
    np.testing.assert_array_equal(params, np.stack([r[1] for r in rows]))
    assert types.dtype == np.int64 and start.dtype == np.int64 and stop.dtype == np.int64
    np.testing.assert_array_equal(start, [sl.start for sl in c.segment_slices])
    np.testing.assert_array_equal(sin_t, np.sin(c.tangent_rad))
    np.testing.assert_array_equal(ref, np.stack([c.x_mm, c.y_mm]))
    assert aux.size == 0 and aux_start.tolist() == [0, 0, 0]  # lines and arcs have no aux data
    spline = make_contour("spline")  # y = S(x): a MONO row, its polyline and pieces in aux
    types, params, *_, aux, aux_start = spline.kernel_geometry()
    seg = spline.segments[0]
    vx, vy = seg.polyline_mm()
    n_chunks = -(-(vx.size - 1) // 8)
    direction = 1.0 if vx[-1] > vx[0] else -1.0
    assert types.tolist() == [3] and params[0, :5].tolist() == [vx.size, direction, 4.0, 8.0, n_chunks]
    np.testing.assert_array_equal(aux[: 2 * vx.size], np.concatenate([vx, vy]))
    n_groups = -(-n_chunks // 8)
    assert aux.size == 2 * vx.size + 5 + 4 * 4 + 3 * 4 + 4 * n_chunks + 3 * (vx.size - 1) + 6 * n_chunks + 4 * n_groups
    assert aux_start.tolist() == [0]
    np.testing.assert_array_equal(params[0, 18:], seg.x_range_mm)
    # the chord bound of each chunk: its largest vertex offset from the chord, by brute force per chunk
    boxes = aux[2 * vx.size + 5 + 4 * 4 + 3 * 4:][: 4 * n_chunks].reshape(n_chunks, 4)
    chords = aux[-6 * n_chunks - 4 * n_groups : -4 * n_groups].reshape(n_chunks, 6)
    groups = aux[-4 * n_groups:].reshape(n_groups, 4)  # each group of 8 chunks: the union of their boxes
    for g in range(n_groups):
        b = boxes[8 * g : 8 * g + 8]
        np.testing.assert_array_equal(groups[g], [b[:, 0].min(), b[:, 1].max(), b[:, 2].min(), b[:, 3].max()])
    for c in range(n_chunks):  # each chunk's box holds its edges' vertices
        a, e = 8 * c, min(8 * c + 8, vx.size - 1)
        np.testing.assert_array_equal(boxes[c], [vx[a:e + 1].min(), vx[a:e + 1].max(), vy[a:e + 1].min(), vy[a:e + 1].max()])
    for c in range(n_chunks):
        a, b = 8 * c, min(8 * c + 8, vx.size - 1)
        ax_, ay_, dx, dy = vx[a], vy[a], vx[b] - vx[a], vy[b] - vy[a]
        np.testing.assert_array_equal(chords[c, :4], [ax_, ay_, dx, dy])
        t = np.clip(((vx[a:b + 1] - ax_) * dx + (vy[a:b + 1] - ay_) * dy) / (dx * dx + dy * dy), 0.0, 1.0)
        worst = np.hypot(vx[a:b + 1] - ax_ - t * dx, vy[a:b + 1] - ay_ - t * dy).max()
        assert worst <= chords[c, 5] <= worst * (1 + 1e-8) + 2e-9


def test_a_new_segment_type_needs_no_change_in_contour():
    """A segment of a new kind (here: a line run backwards) works in a Contour with no other change."""

    @register_segment
    class ReversedLine(LineSegment):
        kind = "test-reversed-line"

        def __init__(self, p0_mm, p1_mm):
            super().__init__(p1_mm, p0_mm)

        def _kernel_params(self):
            return None

    try:
        c = Contour("rev", [ReversedLine((10.0, 0.0), (0.0, 0.0))], duration_s=1.0, ts_s=0.01)
        assert c.start_mm == (0.0, 0.0) and c.end_mm == (10.0, 0.0)
        assert c.kernel_geometry() is None
        assert float(c.contour_error_mm(5.0, 2.0)) == 2.0
        assert isinstance(c.segments[0], Segment)
    finally:
        SEGMENT_TYPES.pop("test-reversed-line")


def test_spline_that_overflows_names_itself_and_its_kernel_data_is_fresh():
    """A spline is not probed like a user curve, yet a spline whose derivative overflows is refused with a
    message that names it (not a ``deriv`` argument the user never passed); its kernel data, computed once,
    is a fresh array at every call (a caller's edit cannot reach the segment)."""
    import warnings

    with warnings.catch_warnings(), pytest.raises(ValueError, match="SplineSegment's first derivative returned non-finite"):
        warnings.simplefilter("ignore")  # scipy's ill-conditioned solve of the huge waypoints
        SplineSegment([(0.0, 0.0), (1e300, 1.0), (2e300, 0.0)])
    s = SplineSegment([(-20, -8), (-10, -6), (0, 0), (10, 6), (20, 8)])
    a, b = s.kernel_data(), s.kernel_data()
    assert a is not b and a.flags.writeable
    a[:] = 0.0
    np.testing.assert_array_equal(s.kernel_data(), b)


def test_a_subclass_that_changes_a_built_in_segments_geometry_has_no_compiled_row():
    """A LineSegment subclass moved up 1 mm inherited the line's kernel row: the compiled backend ran the parent's
    line (904 µm where the numpy path gave 21 µm: a new-user trial). Now it has no row, and every backend runs its
    own geometry."""
    from pdilc_gym.contours import Contour
    from pdilc_gym.contours.segments import LineSegment
    from pdilc_gym.ilc import ILCBatch, run_ilc
    from pdilc_gym.stage import Stage

    class Up(LineSegment):
        def _xy(self, u):
            x, y = super()._xy(u)
            return x, y + 1.0

        def _distance2(self, px, py):
            return super()._distance2(px, np.asarray(py) - 1.0)

    class Same(LineSegment):  # a subclass that changes nothing keeps the row
        pass

    assert Up((0, 0), (20, 0)).kernel_row() is None
    assert Same((0, 0), (20, 0)).kernel_row()[0] == LineSegment((0, 0), (20, 0)).kernel_row()[0]
    c = Contour("up", [Up((0, 0), (20, 0))], duration_s=2.0)
    assert ILCBatch(Stage(), "tdilc", c, 1).backend == "numpy"
    auto = run_ilc(c, "tdilc", "paper", trials=2).contour_rms_um
    np.testing.assert_array_equal(auto, run_ilc(c, "tdilc", "paper", trials=2, backend="numpy").contour_rms_um)
    np.testing.assert_allclose(c.contour_error_mm(np.array([[5.0]]), np.array([[1.25]])), 0.25, atol=1e-12)
