"""Tests of pdilc_gym.contours: geometry, timing (PAPER-NOTES D3), contour error (D4),
position-domain reference (D6), contour-error estimates, factories and input errors."""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from pdilc_gym.contours import (
    CONTOURS,
    ArcSegment,
    Contour,
    LineSegment,
    ParabolaSegment,
    ParametricSegment,
    SplineSegment,
    circle,
    figure_eight,
    from_csv,
    from_parametric,
    from_waypoints,
    line,
    make_contour,
    parabola,
    polygon,
    quintic_time_scaling,
    sector,
    spline,
)

_trapezoid = getattr(np, "trapezoid", None) or np.trapz  # numpy >= 2 / < 2

R2 = 20.0 / math.sqrt(2.0)  # 14.142...
T_MOTION = 2799 * 0.005  # 13.995 s
SECTOR_LEN = 40.0 + 10.0 * math.pi  # two 20 mm radii + a 90 deg arc of radius 20


def quintic(tau):
    tau = np.asarray(tau, float)
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


def quintic_d(tau):
    tau = np.asarray(tau, float)
    return 30 * tau**2 - 60 * tau**3 + 30 * tau**4


# ------------------------------------------------------------------------------------------
# brute-force oracle: distance to a dense polyline, computed without the module's code
# ------------------------------------------------------------------------------------------
def oracle_distance(px, py, vx, vy, chunk=16):
    """Min distance from points to the polyline through (vx, vy), brute force in numpy."""
    px = np.asarray(px, float).ravel()
    py = np.asarray(py, float).ravel()
    ax, ay = vx[:-1], vy[:-1]
    dx, dy = np.diff(vx), np.diff(vy)
    l2 = dx * dx + dy * dy
    keep = l2 > 0
    ax, ay, dx, dy, l2 = ax[keep], ay[keep], dx[keep], dy[keep], l2[keep]
    out = np.empty(px.size)
    for i in range(0, px.size, chunk):
        qx = px[i:i + chunk, None] - ax
        qy = py[i:i + chunk, None] - ay
        t = np.clip((qx * dx + qy * dy) / l2, 0.0, 1.0)
        out[i:i + chunk] = np.sqrt(((qx - t * dx) ** 2 + (qy - t * dy) ** 2).min(axis=1))
    return out


N_ORACLE = 100_000  # vertices of the oracle polylines: sag kappa h^2 / 8 < 2e-8 mm for all contours


def sector_polyline(n=N_ORACLE):
    n1 = n // 4
    s = np.linspace(0, 1, n1)
    a = np.linspace(math.pi / 4, 3 * math.pi / 4, n // 2)
    x = np.concatenate([s * R2, 20 * np.cos(a), R2 * (-1 + s)])
    y = np.concatenate([s * R2, 20 * np.sin(a), R2 * (1 - s)])
    return x, y


def oracle_polylines():
    """Independent dense descriptions (about N_ORACLE vertices) of every built-in contour."""
    out = {"sector": sector_polyline()}
    xs = np.linspace(-20, 20, N_ORACLE)
    out["parabola"] = (xs, 0.04 * xs**2)
    a = np.linspace(0, 2 * math.pi, N_ORACLE)
    out["circle"] = (15 * np.cos(a), 15 * np.sin(a))
    s = np.linspace(0, 1, N_ORACLE)
    out["line"] = (30 * math.cos(math.pi / 6) * s, 30 * math.sin(math.pi / 6) * s)
    out["figure-eight"] = (20 * np.sin(a), 10 * np.sin(2 * a))
    ang = np.radians(90 + 72 * np.arange(6))
    vx, vy = 20 * np.cos(ang), 20 * np.sin(ang)
    t = np.linspace(0, 1, N_ORACLE // 5)
    out["polygon"] = (
        np.concatenate([vx[i] + t * (vx[i + 1] - vx[i]) for i in range(5)]),
        np.concatenate([vy[i] + t * (vy[i + 1] - vy[i]) for i in range(5)]),
    )
    spl = CubicSpline([-20, -10, 0, 10, 20], [-8, -6, 0, 6, 8])
    out["spline"] = (xs, spl(xs))
    return out


ORACLE = oracle_polylines()


def test_oracle_self_check():
    # the oracle's own error: the sag of its polylines, about kappa h^2 / 8 < 2e-8 mm
    x, y = ORACLE["circle"]
    d = oracle_distance([0.0, 10.0, 20.0], [0.0, 0.0, 0.0], x, y)
    np.testing.assert_allclose(d, [15.0, 5.0, 5.0], atol=1e-8)


# ------------------------------------------------------------------------------------------
# sector: timing and geometry (D3)
# ------------------------------------------------------------------------------------------
def test_sector_sampling_and_durations():
    c = sector()
    assert c.n_samples == 2800
    assert c.t_s.shape == (2800,)
    assert c.t_s[0] == 0.0
    assert c.t_s[-1] == pytest.approx(13.995, abs=1e-12)
    assert c.duration_s == pytest.approx(14.0)
    assert c.motion_duration_s == pytest.approx(T_MOTION)
    np.testing.assert_allclose(np.diff(c.t_s), 0.005, atol=1e-12)
    # durations proportional to lengths 20, 10 pi, 20 on 13.995 s
    expected = np.array([20.0, 10 * math.pi, 20.0]) / SECTOR_LEN * T_MOTION
    np.testing.assert_allclose(c.durations_s, expected, rtol=1e-12)
    np.testing.assert_allclose(c.durations_s, [3.919293834, 6.156412332, 3.919293834], atol=1e-8)
    assert c.durations_s.sum() == pytest.approx(T_MOTION, abs=1e-12)
    assert c.length_mm == pytest.approx(SECTOR_LEN, rel=1e-12)


def test_sector_segment_index_boundaries():
    c = sector()
    t1 = 20.0 / SECTOR_LEN * T_MOTION  # 3.91929 s = sample 783.86
    t2 = (20.0 + 10 * math.pi) / SECTOR_LEN * T_MOTION  # 10.07571 s = sample 2015.14
    k1, k2 = math.ceil(t1 / 0.005), math.ceil(t2 / 0.005)
    assert (k1, k2) == (784, 2016)
    idx = c.segment_index
    assert idx.dtype.kind == "i"
    assert np.all(idx[:k1] == 0) and np.all(idx[k1:k2] == 1) and np.all(idx[k2:] == 2)
    assert c.segment_slices == (slice(0, 784), slice(784, 2016), slice(2016, 2800))
    np.testing.assert_allclose(c.segment_times_s, [0.0, t1, t2, T_MOTION], rtol=1e-12)


def test_sector_points_corners_and_rest():
    c = sector()
    assert c.start_mm == (0.0, 0.0)
    assert (c.x_mm[0], c.y_mm[0]) == (0.0, 0.0)
    assert abs(c.x_mm[-1]) < 1e-12 and abs(c.y_mm[-1]) < 1e-12  # end reached at the last sample
    b = c.segment_times_s
    # corners exactly at the boundary times, and at rest there
    x, y, vx, vy = c.evaluate(b)
    np.testing.assert_allclose(x, [0.0, R2, -R2, 0.0], atol=1e-12)
    np.testing.assert_allclose(y, [0.0, R2, R2, 0.0], atol=1e-12)
    np.testing.assert_allclose(np.hypot(vx, vy), 0.0, atol=1e-12)
    # rest-to-rest from the left too: just before each corner the speed is ~30 L (dt/T)^2 / T
    x, y, vx, vy = c.evaluate(b[1:3] - 1e-9)
    np.testing.assert_allclose(np.hypot(vx, vy), 0.0, atol=1e-12)
    # the samples around the corner are within the quintic's tiny motion of the corner
    for k, corner in ((783, (R2, R2)), (784, (R2, R2)), (2015, (-R2, R2)), (2016, (-R2, R2))):
        assert math.hypot(c.x_mm[k] - corner[0], c.y_mm[k] - corner[1]) < 1e-5
    assert c.vx_mm_s[0] == 0.0 and c.vy_mm_s[0] == 0.0
    assert abs(c.vx_mm_s[-1]) < 1e-12 and abs(c.vy_mm_s[-1]) < 1e-12
    # on the 45 deg radius x = y, the quintic along the line
    k = np.arange(0, 784)
    tau = k * 0.005 / b[1]
    np.testing.assert_allclose(c.x_mm[k], R2 * quintic(tau), atol=1e-12)
    np.testing.assert_allclose(c.y_mm[k], c.x_mm[k], atol=1e-12)
    # on the arc the radius is 20 and the angle is the quintic from 45 to 135 deg
    k = np.arange(784, 2016)
    tau = (k * 0.005 - b[1]) / (b[2] - b[1])
    ang = math.pi / 4 + math.pi / 2 * quintic(tau)
    np.testing.assert_allclose(c.x_mm[k], 20 * np.cos(ang), atol=1e-12)
    np.testing.assert_allclose(c.y_mm[k], 20 * np.sin(ang), atol=1e-12)
    # evaluate() at the sample times reproduces the arrays
    xe, ye, vxe, vye = c.evaluate(c.t_s)
    np.testing.assert_allclose(xe, c.x_mm, atol=1e-9)
    np.testing.assert_allclose(vye, c.vy_mm_s, atol=1e-9)


def test_sector_velocity_is_derivative_of_position():
    c = sector()
    vx_fd = np.gradient(c.x_mm, c.t_s)
    vy_fd = np.gradient(c.y_mm, c.t_s)
    # central differences, second-order error ~ ts^2 |x'''| / 6 ; corners excluded
    m = np.ones(c.n_samples, bool)
    for k in (0, 783, 784, 2015, 2016, 2799):
        m[max(k - 1, 0):k + 2] = False
    np.testing.assert_allclose(c.vx_mm_s[m], vx_fd[m], atol=2e-4)
    np.testing.assert_allclose(c.vy_mm_s[m], vy_fd[m], atol=2e-4)
    # peak speed of a rest-to-rest quintic: 1.875 L / T
    assert np.hypot(c.vx_mm_s, c.vy_mm_s)[:784].max() == pytest.approx(1.875 * 20 / c.durations_s[0], rel=1e-4)


def test_sector_tangent_and_curvature():
    c = sector()
    s0, s1, s2 = c.segment_slices
    np.testing.assert_allclose(c.tangent_rad[s0], math.pi / 4, atol=1e-12)
    np.testing.assert_allclose(c.tangent_rad[s2], -math.pi / 4, atol=1e-12)
    ang = np.arctan2(c.y_mm[s1], c.x_mm[s1])
    np.testing.assert_allclose(np.cos(c.tangent_rad[s1] - (ang + math.pi / 2)), 1.0, atol=1e-12)
    np.testing.assert_allclose(c.curvature_per_mm[s0], 0.0, atol=1e-15)
    np.testing.assert_allclose(c.curvature_per_mm[s1], 1 / 20, rtol=1e-12)
    np.testing.assert_allclose(c.curvature_per_mm[s2], 0.0, atol=1e-15)
    # tangent well defined at the rest samples
    assert c.tangent_rad[0] == pytest.approx(math.pi / 4)
    assert c.tangent_rad[-1] == pytest.approx(-math.pi / 4)
    assert c.is_function_of_x
    assert all(s.is_function_of_x for s in c.segments)


def test_parabola_sampling():
    c = parabola()
    assert c.n_samples == 2800
    tau = c.t_s / T_MOTION
    np.testing.assert_allclose(c.x_mm, -20 + 40 * quintic(tau), atol=1e-12)
    np.testing.assert_allclose(c.y_mm, 0.04 * c.x_mm**2, rtol=1e-15, atol=1e-14)  # y = 0.04 x^2 (to rounding)
    np.testing.assert_allclose(c.vx_mm_s, 40 * quintic_d(tau) / T_MOTION, atol=1e-12)
    np.testing.assert_allclose(c.vy_mm_s, 0.08 * c.x_mm * c.vx_mm_s, atol=1e-12)
    assert (c.x_mm[0], c.y_mm[0]) == (-20.0, 16.0)
    assert (c.x_mm[-1], c.y_mm[-1]) == (20.0, 16.0)
    assert c.vx_mm_s[0] == 0.0 and c.vx_mm_s[-1] == 0.0
    assert np.all(c.segment_index == 0)
    assert c.length_mm == pytest.approx(53.3482, abs=1e-4)
    # arc length by quadrature
    xs = np.linspace(-20, 20, 400_001)
    assert c.length_mm == pytest.approx(_trapezoid(np.sqrt(1 + (0.08 * xs) ** 2), xs), rel=1e-10)


def test_quintic_helper():
    s, ds, d2s = quintic_time_scaling(np.linspace(0, 1, 11))
    np.testing.assert_allclose(s, quintic(np.linspace(0, 1, 11)), atol=1e-15)
    np.testing.assert_allclose(ds, quintic_d(np.linspace(0, 1, 11)), atol=1e-13)
    assert d2s[0] == 0 and abs(d2s[-1]) < 1e-12


# ------------------------------------------------------------------------------------------
# contour error against the oracle (D4)
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(CONTOURS))
def test_contour_error_matches_oracle(name):
    c = make_contour(name)
    vx, vy = ORACLE[name]
    rng = np.random.default_rng(zlib.crc32(name.encode()))  # deterministic per contour
    k = rng.integers(0, c.n_samples, 100)
    near = np.column_stack([c.x_mm[k] + rng.normal(0, 0.3, 100), c.y_mm[k] + rng.normal(0, 0.3, 100)])
    tiny = np.column_stack([c.x_mm[k[:40]] + rng.normal(0, 1e-3, 40), c.y_mm[k[:40]] + rng.normal(0, 1e-3, 40)])
    far = rng.uniform(-40, 40, (60, 2))
    special = np.array([
        [0, 0], [0, 1], [0, 5], [0, -3], [0.3, 0.1], [-0.2, 0.05], [0, 30], [0, 12.5], [0, 12.6],
        [R2, R2], [R2 + 0.5, R2 + 0.2], [R2 - 0.3, R2 + 0.4], [-R2 - 0.5, R2 + 0.1], [-R2 + 0.2, R2 - 0.6],
        [0, 20.5], [0, 19.5], [15, 0], [-15, 0], [20, 16], [-20.5, 16.5], [0, 0.01],
    ])
    pts = np.vstack([near, tiny, far, special])
    got = c.contour_error_mm(pts[:, 0], pts[:, 1])
    want = oracle_distance(pts[:, 0], pts[:, 1], vx, vy)
    assert np.all(got >= 0.0)
    # oracle sag < 2e-8 mm; parametric segments: polyline sag < 1e-6 mm
    np.testing.assert_allclose(got, want, atol=2e-6, rtol=0)
    if name in ("sector", "parabola", "circle", "line", "polygon"):
        np.testing.assert_allclose(got, want, atol=5e-8, rtol=0)


def test_contour_error_sector_analytic():
    c = sector()
    # on the bisector inside the sector, below the arc: distance to the radii = y sin 45
    y = np.array([1.0, 5.0, 10.0])
    np.testing.assert_allclose(c.contour_error_mm(0.0 * y, y), y * math.sin(math.pi / 4), rtol=1e-14)
    # above the arc inside its angular range: |r - R|
    ang = np.radians([50, 90, 130])
    r = np.array([25.0, 21.0, 30.0])
    np.testing.assert_allclose(c.contour_error_mm(r * np.cos(ang), r * np.sin(ang)), r - 20, rtol=1e-13)
    # below the apex: the distance to the apex
    assert c.contour_error_mm(0.0, -2.0) == pytest.approx(2.0, rel=1e-15)
    # beyond the first corner, 3 mm from it along 30 deg: outside the arc's angular range (43 deg)
    # and beyond the end of the 45 deg radius, so the corner itself is the nearest point
    p = np.array([R2, R2]) + 3 * np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])
    assert math.degrees(math.atan2(p[1], p[0])) < 45 and (p[0] + p[1]) / math.sqrt(2) > 20
    assert c.contour_error_mm(p[0], p[1]) == pytest.approx(3.0, rel=1e-12)
    # the measured reference itself is on the curve
    assert c.contour_error_mm(c.x_mm, c.y_mm).max() < 1e-12


def test_contour_error_arc_and_circle_analytic():
    rng = np.random.default_rng(1)
    c = circle(radius_mm=15, center_mm=(2.0, -1.0))
    r = rng.uniform(0, 40, 500)
    a = rng.uniform(-math.pi, math.pi, 500)
    got = c.contour_error_mm(2 + r * np.cos(a), -1 + r * np.sin(a))
    np.testing.assert_allclose(got, np.abs(r - 15), atol=1e-12)
    arc = ArcSegment((0, 0), 10.0, math.radians(30), math.radians(200))
    a_in = np.radians(rng.uniform(30, 200, 200))
    np.testing.assert_allclose(arc.distance_mm(r[:200] * np.cos(a_in), r[:200] * np.sin(a_in)),
                               np.abs(r[:200] - 10), atol=1e-12)
    # outside the angular range: distance to the nearer end
    a_out = np.radians(rng.uniform(201, 389, 200))
    px, py = r[:200] * np.cos(a_out), r[:200] * np.sin(a_out)
    e0, e1 = arc.start_mm, arc.end_mm
    want = np.minimum(np.hypot(px - e0[0], py - e0[1]), np.hypot(px - e1[0], py - e1[1]))
    np.testing.assert_allclose(arc.distance_mm(px, py), want, atol=1e-12)
    # clockwise arc = same set of points
    arc_cw = ArcSegment((0, 0), 10.0, math.radians(200), math.radians(30))
    pts = rng.uniform(-20, 20, (2, 300))
    np.testing.assert_allclose(arc_cw.distance_mm(*pts), arc.distance_mm(*pts), atol=1e-12)
    # centre: every point of the arc at R
    assert arc.distance_mm(0.0, 0.0) == pytest.approx(10.0)


def test_contour_error_parabola_analytic():
    c = parabola()
    seg = c.segments[0]
    # below the vertex and above it within the vertex radius of curvature 1/(2a) = 12.5 mm
    for q in (-5.0, -0.1, 0.0, 0.1, 3.0, 12.0, 12.5):
        assert seg.distance_mm(0.0, q) == pytest.approx(abs(q), abs=1e-12)
    # beyond 12.5 mm two symmetric nearest points, X^2 = (2 a q - 1) / (2 a^2)
    for q in (13.0, 15.0, 18.0):
        X2 = (2 * 0.04 * q - 1) / (2 * 0.04**2)
        want = math.sqrt(X2 + (0.04 * X2 - q) ** 2)
        assert seg.distance_mm(0.0, q) == pytest.approx(want, rel=1e-12)
        assert want < q
    # normal offsets from curve points: distance = offset (small, below the radius of curvature)
    rng = np.random.default_rng(2)
    x = rng.uniform(-19, 19, 400)
    d = rng.uniform(-1, 1, 400)
    nx, ny = -0.08 * x, np.ones_like(x)
    n = np.hypot(nx, ny)
    px, py = x + d * nx / n, 0.04 * x**2 + d * ny / n
    np.testing.assert_allclose(c.contour_error_mm(px, py), np.abs(d), atol=1e-12)
    # beyond the ends: distance to the end points
    assert seg.distance_mm(25.0, 16.0) == pytest.approx(5.0, rel=1e-12)
    # a general (shifted, reversed, b != 0) parabola against an oracle
    p2 = ParabolaSegment(-0.03, 0.4, 2.0, 15.0, -12.0)
    xs = np.linspace(-12, 15, N_ORACLE)
    pts = rng.uniform(-30, 30, (2, 150))
    np.testing.assert_allclose(p2.distance_mm(*pts), oracle_distance(*pts, xs, -0.03 * xs**2 + 0.4 * xs + 2.0),
                               atol=5e-8)
    # a = 0 is a line
    p3 = ParabolaSegment(0.0, 0.5, 1.0, 0.0, 10.0)
    l3 = LineSegment((0, 1), (10, 6))
    np.testing.assert_allclose(p3.distance_mm(*pts), l3.distance_mm(*pts), atol=1e-12)


def test_contour_error_shapes_and_batch():
    c = sector()
    rng = np.random.default_rng(3)
    x = c.x_mm + rng.normal(0, 0.1, (5, c.n_samples))
    y = c.y_mm + rng.normal(0, 0.1, (5, c.n_samples))
    e = c.contour_error_mm(x, y)
    assert e.shape == (5, 2800)
    np.testing.assert_allclose(e[2], c.contour_error_mm(x[2], y[2]), atol=0)
    # broadcasting (B, N) with (N,)
    e2 = c.contour_error_mm(x, c.y_mm)
    assert e2.shape == (5, 2800)
    # a big batch goes through the chunked path: same values
    xb = np.tile(x, (10, 1))
    yb = np.tile(y, (10, 1))
    eb = c.contour_error_mm(xb, yb)
    np.testing.assert_array_equal(eb[:5], e)
    # scalars
    assert np.ndim(c.contour_error_mm(0.0, -1.0)) == 0
    rms = c.contour_error_rms_mm(x, y)
    assert rms.shape == (5,)
    np.testing.assert_allclose(rms, np.sqrt(np.mean(e**2, axis=1)))


def test_contour_error_bad_input():
    c = sector()
    with pytest.raises(ValueError, match="non-finite"):
        c.contour_error_mm(np.array([0.0, np.nan]), np.zeros(2))
    with pytest.raises(ValueError, match="non-finite"):
        c.contour_error_mm(np.zeros(2), np.array([np.inf, 0.0]))
    with pytest.raises(TypeError, match="x_mm"):
        c.contour_error_mm(["a", "b"], [0.0, 0.0])
    with pytest.raises(ValueError):
        c.contour_error_mm(np.zeros(3), np.zeros(4))


# ------------------------------------------------------------------------------------------
# position-domain reference (D6)
# ------------------------------------------------------------------------------------------
def test_y_ref_of_x_parabola_inside_and_tangent_extension():
    c = parabola()
    rng = np.random.default_rng(4)
    x = c.x_mm + rng.normal(0, 0.5, (3, c.n_samples))
    x[0, :5] = [-25.0, -20.5, -20.0, -19.5, 0.0]
    x[1, -3:] = [20.0, 20.2, 31.0]
    y = c.y_ref_of_x_mm(x)
    assert y.shape == x.shape
    inside = np.abs(x) <= 20
    np.testing.assert_allclose(y[inside], 0.04 * x[inside] ** 2, atol=1e-12)
    # tangent lines at the ends: y = 16 + 1.6 (x - 20) and y = 16 - 1.6 (x + 20)
    right, left = x > 20, x < -20
    assert right.any() and left.any()
    np.testing.assert_allclose(y[right], 16 + 1.6 * (x[right] - 20), atol=1e-12)
    np.testing.assert_allclose(y[left], 16 - 1.6 * (x[left] + 20), atol=1e-12)
    assert y[0, 0] == pytest.approx(16 - 1.6 * (-25 + 20))  # 24.0
    assert y[1, -1] == pytest.approx(16 + 1.6 * 11)  # 33.6
    s = c.dydx_ref(x)
    np.testing.assert_allclose(s[inside], 0.08 * x[inside], atol=1e-12)
    np.testing.assert_allclose(s[right], 1.6)
    np.testing.assert_allclose(s[left], -1.6)
    # the extension is below the parabola (first order, continuous value and slope)
    assert np.all(y[right] < 0.04 * x[right] ** 2)


def test_y_ref_of_x_sector_per_segment():
    c = sector()
    rng = np.random.default_rng(5)
    x = c.x_mm + rng.normal(0, 0.05, c.n_samples)
    y = c.y_ref_of_x_mm(x)
    s0, s1, s2 = c.segment_slices
    np.testing.assert_allclose(y[s0], x[s0], atol=1e-12)  # y = x on the 45 deg radius (extended)
    np.testing.assert_allclose(y[s2], -x[s2], atol=1e-12)  # y = -x on the 135 deg radius
    xa = x[s1]
    inn = np.abs(xa) <= R2
    np.testing.assert_allclose(y[s1][inn], np.sqrt(400 - xa[inn] ** 2), atol=1e-12)
    out = xa > R2  # beyond the arc's start: tangent at 45 deg has slope -1
    assert out.any()
    np.testing.assert_allclose(y[s1][out], R2 - (xa[out] - R2), atol=1e-12)
    np.testing.assert_allclose(c.y_ref_of_x_mm(c.x_mm), c.y_mm, atol=1e-12)
    assert np.max(np.abs(c.dydx_ref(c.x_mm))) <= 1 + 1e-12  # |dy/dx| <= 1 on the sector (D3)


def test_y_ref_of_x_rejects_non_functions():
    with pytest.raises(ValueError, match=r"segment 0.*ArcSegment"):
        circle().y_ref_of_x_mm(np.zeros(2800))
    with pytest.raises(ValueError, match="not a function of x"):
        line(angle_deg=90).y_ref_of_x_mm(np.zeros(2800))
    sq = polygon([(0, 0), (10, 0), (10, 10), (0, 10)])
    assert not sq.is_function_of_x
    with pytest.raises(ValueError, match=r"segment 1: LineSegment.*segment 3: LineSegment"):
        sq.y_ref_of_x_mm(np.zeros(2800))
    with pytest.raises(ValueError, match="segment 0"):
        figure_eight().dydx_ref(np.zeros(2800))
    with pytest.raises(ValueError, match="not a function of x"):
        LineSegment((1, 0), (1, 5)).y_of_x(1.0)
    # an arc ending at 180 deg has a vertical tangent there: rejected
    assert not ArcSegment((0, 0), 5, math.pi / 2, math.pi).is_function_of_x
    assert ArcSegment((0, 0), 5, math.pi / 2, math.pi * 0.99).is_function_of_x
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 2800\)"):
        parabola().y_ref_of_x_mm(np.zeros(10))


def test_segment_y_of_x_arc_and_lines():
    arc = ArcSegment((1, 2), 10, math.radians(200), math.radians(330))  # lower arc, CCW
    assert arc.is_function_of_x
    x = np.linspace(*arc.x_range_mm, 7)
    np.testing.assert_allclose(arc.y_of_x(x), 2 - np.sqrt(100 - (x - 1) ** 2), atol=1e-12)
    u = np.linspace(0, 1, 9)
    px, py = arc.point(u)
    np.testing.assert_allclose(arc.y_of_x(px), py, atol=1e-12)
    dx, dy = arc.deriv(u)
    np.testing.assert_allclose(arc.dydx(px), dy / dx, atol=1e-10)
    ln = LineSegment((0, 1), (4, 3))
    assert ln.y_of_x(10.0) == pytest.approx(6.0)
    assert ln.dydx(-3.0) == pytest.approx(0.5)


# ------------------------------------------------------------------------------------------
# contour-error estimates
# ------------------------------------------------------------------------------------------
def test_koren_tangent_estimate_on_a_line():
    c = line(length_mm=30, angle_deg=30)
    th = math.radians(30)
    t = np.array([math.cos(th), math.sin(th)])
    n = np.array([-math.sin(th), math.cos(th)])  # left normal
    rng = np.random.default_rng(6)
    d = rng.uniform(-1e-2, 1e-2, c.n_samples)  # signed normal offsets
    lag = rng.uniform(-0.5, 0.5, c.n_samples)  # tangential lag
    mx = c.x_mm - d * n[0] + lag * t[0]  # measured = reference - d n + lag t
    my = c.y_mm - d * n[1] + lag * t[1]
    ex, ey = c.x_mm - mx, c.y_mm - my
    eps = c.tangent_error_estimate_mm(ex, ey)
    np.testing.assert_allclose(eps, d, atol=1e-14)  # exact on a line, eps > 0: reference to the left
    along = np.hypot(c.x_mm, c.y_mm) + lag  # measured position along the line
    inner = (along > 0) & (along < 30)  # beside the line (not beyond its ends): contour error = |d|
    assert inner.sum() > 2000
    np.testing.assert_allclose(c.contour_error_mm(mx, my)[inner], np.abs(d[inner]), atol=1e-14)
    np.testing.assert_allclose(c.circular_error_estimate_mm(ex, ey), eps, atol=1e-15)  # kappa = 0
    cx, cy = c.coupling_gains(kind="tangent")
    np.testing.assert_allclose(cx, math.sin(th))
    np.testing.assert_allclose(cy, math.cos(th))


def test_circular_estimate_beats_tangent_on_arc():
    c = circle(radius_mm=15)  # CCW: centre to the left, kappa = +1/15
    R = 15.0
    ang = np.arctan2(c.y_mm, c.x_mm)
    rng = np.random.default_rng(7)
    d = rng.uniform(0.01, 0.05, c.n_samples) * rng.choice([-1, 1], c.n_samples)  # radial offsets
    lag = rng.uniform(0.02, 0.1, c.n_samples)  # measured point lags by this angle (rad)
    mx = (R + d) * np.cos(ang - lag)
    my = (R + d) * np.sin(ang - lag)
    ex, ey = c.x_mm - mx, c.y_mm - my
    exact = c.contour_error_mm(mx, my)
    np.testing.assert_allclose(exact, np.abs(d), atol=1e-12)
    eps_t = c.tangent_error_estimate_mm(ex, ey)
    eps_c = c.circular_error_estimate_mm(ex, ey)
    # outside a CCW circle the reference is to the left: positive; sign follows d
    assert np.all(np.sign(eps_c) == np.sign(d))
    err_t = np.abs(eps_t - d)
    err_c = np.abs(eps_c - d)
    # tangent estimate: eps_t = (R + d) cos(lag) - R, off by (R + d)(1 - cos lag) ~ R lag^2 / 2
    # (up to 0.075 mm here); the circular estimate by far less
    np.testing.assert_allclose(err_t, (R + d) * (1 - np.cos(lag)), atol=1e-12)
    assert err_t.max() > 0.05
    assert np.all(err_c < err_t)
    assert err_c.max() < 0.1 * err_t.max()
    cx, cy = c.coupling_gains(ex, ey, kind="circular")
    np.testing.assert_allclose(cx, np.sin(c.tangent_rad) - ex / (2 * R), atol=1e-12)
    np.testing.assert_allclose(cy, np.cos(c.tangent_rad) + ey / (2 * R), atol=1e-12)
    np.testing.assert_allclose(eps_c, eps_t + (ex**2 + ey**2) / (2 * R), atol=1e-14)
    with pytest.raises(ValueError, match="needs ex_mm and ey_mm"):
        c.coupling_gains(kind="circular")
    with pytest.raises(ValueError, match="'tangent' or 'circular'"):
        c.coupling_gains(ex, ey, kind="parabolic")


def test_estimate_sign_small_normal_offset_on_arc():
    # first order: for small offsets normal to the arc both estimates equal the signed distance
    c = sector()
    s1 = c.segment_slices[1]
    th = c.tangent_rad
    h = 1e-4
    mx = c.x_mm + h * np.sin(th)  # measured to the right of the path (outwards on the CCW arc)
    my = c.y_mm - h * np.cos(th)
    ex, ey = c.x_mm - mx, c.y_mm - my
    eps = c.tangent_error_estimate_mm(ex, ey)
    np.testing.assert_allclose(eps, h, rtol=1e-9)
    np.testing.assert_allclose(c.contour_error_mm(mx, my)[s1], h, rtol=1e-6)


# ------------------------------------------------------------------------------------------
# curvature
# ------------------------------------------------------------------------------------------
def test_curvature_values():
    assert np.allclose(circle(radius_mm=12).curvature_per_mm, 1 / 12)
    assert np.allclose(circle(radius_mm=12, ccw=False).curvature_per_mm, -1 / 12)
    assert np.allclose(line().curvature_per_mm, 0.0)
    c = parabola()
    x = c.x_mm
    np.testing.assert_allclose(c.curvature_per_mm, 0.08 / (1 + (0.08 * x) ** 2) ** 1.5, rtol=1e-12)
    assert c.curvature_per_mm.max() == pytest.approx(0.08, rel=1e-5)  # x = 0 is between samples
    # parabola run backwards (x from 20 to -20) turns clockwise: negative curvature
    cb = parabola(x0_mm=20, x1_mm=-20)
    np.testing.assert_allclose(cb.curvature_per_mm, -0.08 / (1 + (0.08 * cb.x_mm) ** 2) ** 1.5, rtol=1e-12)
    # figure eight: finite-difference parametric curvature vs analytic derivatives
    fe = figure_eight()
    u = np.linspace(0.01, 0.99, 50)
    w = 2 * np.pi
    xd, yd = 20 * w * np.cos(w * u), 20 * w * np.cos(2 * w * u)
    xdd, ydd = -20 * w * w * np.sin(w * u), -40 * w * w * np.sin(2 * w * u)
    np.testing.assert_allclose(fe.segments[0].curvature_per_mm(u), (xd * ydd - yd * xdd) / np.hypot(xd, yd) ** 3,
                               rtol=1e-10)


# ------------------------------------------------------------------------------------------
# parametric and spline segments
# ------------------------------------------------------------------------------------------
def test_parametric_segment_matches_arc():
    f = lambda u: (3 + 12 * np.cos(0.5 + 2 * u), -1 + 12 * np.sin(0.5 + 2 * u))  # noqa: E731
    p = ParametricSegment(f)
    a = ArcSegment((3, -1), 12, 0.5, 2.5)
    assert p.sag_mm <= 1e-6
    assert p.length_mm == pytest.approx(a.length_mm, rel=1e-10)
    rng = np.random.default_rng(8)
    pts = rng.uniform(-25, 25, (2, 2000))
    pts[:, :20] = [[3.0] * 20, [-1.0] * 20]  # many points at the centre of curvature (fallback path)
    np.testing.assert_allclose(p.distance_mm(*pts), a.distance_mm(*pts), atol=1.1e-6)
    u = np.linspace(0, 1, 21)  # finite-difference derivatives, one-sided at the ends
    np.testing.assert_allclose(np.column_stack(p.deriv(u)), np.column_stack(a.deriv(u)), rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(np.column_stack(p.deriv2(u)), np.column_stack(a.deriv2(u)), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(p.curvature_per_mm(u), 1 / 12, rtol=1e-5)
    x0, x1 = p.x_range_mm
    assert not p.is_function_of_x or x1 > x0


def test_parametric_scalar_function_and_y_of_x():
    def f(u):  # not vectorised on purpose
        return float(u) * 10 - 5, math.sin(float(u) * 3)

    p = ParametricSegment(f)
    assert p.is_function_of_x
    x = np.array([-5.0, -2.5, 0.0, 4.9, 5.0, 7.0])
    xc = np.clip(x, -5, 5)
    want = np.sin((xc + 5) / 10 * 3) + np.where(x > 5, 0.3 * np.cos(3.0) * (x - 5), 0.0)
    np.testing.assert_allclose(p.y_of_x(x), want, atol=1e-9)
    with pytest.raises(TypeError, match="callable"):
        ParametricSegment(42)
    with pytest.raises(ValueError, match="non-finite"):
        ParametricSegment(lambda u: (u, np.full_like(u, np.nan)))
    with pytest.raises(ValueError, match="not regular"):
        ParametricSegment(lambda u: (np.cos(np.pi * u) ** 3, 0 * u + 1 - 0 * u))


def test_spline_contours():
    c = spline()
    seg = c.segments[0]
    assert isinstance(seg, SplineSegment) and seg.param == "x" and c.is_function_of_x
    wp = np.array([(-20, -8), (-10, -6), (0, 0), (10, 6), (20, 8)], float)
    np.testing.assert_allclose(seg.y_of_x(wp[:, 0]), wp[:, 1], atol=1e-12)
    spl = CubicSpline(wp[:, 0], wp[:, 1])
    xs = np.linspace(-20, 20, 101)
    np.testing.assert_allclose(seg.y_of_x(xs), spl(xs), atol=1e-12)
    np.testing.assert_allclose(c.y_mm, spl(c.x_mm), atol=1e-12)
    np.testing.assert_allclose(c.y_ref_of_x_mm(c.x_mm), c.y_mm, atol=1e-12)
    # closed chord-length spline through a ring of points
    ang = np.radians(np.arange(0, 360, 45))
    cs = from_waypoints(np.column_stack([10 * np.cos(ang), 10 * np.sin(ang)]), kind="spline", closed=True)
    assert cs.segments[0].param == "chord" and not cs.is_function_of_x
    assert cs.start_mm == pytest.approx((10.0, 0.0)) and cs.end_mm == pytest.approx((10.0, 0.0))
    assert np.abs(np.hypot(cs.x_mm, cs.y_mm) - 10).max() < 0.05  # close to the circle
    assert cs.contour_error_mm(10.0 * np.cos(ang), 10.0 * np.sin(ang)).max() < 1e-6  # through the waypoints


# ------------------------------------------------------------------------------------------
# factories, registry, errors
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(CONTOURS))
def test_registry_contours_are_valid(name):
    c = make_contour(name)
    assert isinstance(c, Contour)
    assert c.n_samples == 2800 and c.ts_s == 0.005
    x0, x1, y0, y1 = c.bounds_mm()
    assert x1 - x0 <= 50 and y1 - y0 <= 50
    assert (c.x_mm[0], c.y_mm[0]) == pytest.approx(c.start_mm, abs=1e-12)
    assert (c.x_mm[-1], c.y_mm[-1]) == pytest.approx(c.end_mm, abs=1e-9)
    assert c.vx_mm_s[0] == pytest.approx(0, abs=1e-12) and c.vy_mm_s[-1] == pytest.approx(0, abs=1e-9)
    for arr in (c.t_s, c.x_mm, c.y_mm, c.vx_mm_s, c.vy_mm_s, c.segment_index, c.tangent_rad, c.curvature_per_mm):
        assert arr.shape == (2800,)
        assert not arr.flags.writeable
        assert np.all(np.isfinite(arr))
    assert c.contour_error_mm(c.x_mm, c.y_mm).max() < 1e-6
    assert np.all(np.diff(c.segment_index) >= 0)
    assert c.durations_s.sum() == pytest.approx(13.995)


def test_expected_function_of_x_flags():
    flags = {name: make_contour(name).is_function_of_x for name in CONTOURS}
    assert flags == {"sector": True, "parabola": True, "circle": False, "line": True,
                     "figure-eight": False, "polygon": True, "spline": True}


def test_contour_is_immutable():
    c = sector()
    with pytest.raises(AttributeError):
        c.name = "x"
    with pytest.raises(ValueError):
        c.x_mm[0] = 1.0
    assert isinstance(c.segments, tuple)


@pytest.mark.parametrize("name", ["sector", "figure-eight", "spline", "polygon"])
def test_pickle_and_deepcopy(name):
    import copy
    import pickle

    c = make_contour(name)
    for c2 in (pickle.loads(pickle.dumps(c)), copy.deepcopy(c)):
        assert c2.name == c.name and c2.n_samples == c.n_samples
        np.testing.assert_array_equal(c2.x_mm, c.x_mm)
        np.testing.assert_array_equal(c2.segment_index, c.segment_index)
        pts = (c.x_mm[::50] + 0.3, c.y_mm[::50] - 0.2)
        np.testing.assert_array_equal(c2.contour_error_mm(*pts), c.contour_error_mm(*pts))


def test_timing_options():
    c = sector(duration_s=7.0, ts_s=0.01)
    assert c.n_samples == 700 and c.t_s[-1] == pytest.approx(6.99)
    c2 = c.with_timing(ts_s=0.005)
    assert c2.n_samples == 1400
    c3 = make_contour(sector(), duration_s=10.0)
    assert c3.n_samples == 2000 and c3.durations_s.sum() == pytest.approx(9.995)
    # explicit relative durations
    segs = sector().segments
    c4 = Contour("s", segs, durations_s=[1.0, 2.0, 1.0], ts_s=0.005)
    assert c4.n_samples == 800
    np.testing.assert_allclose(c4.durations_s, np.array([1, 2, 1]) * 3.995 / 4)
    with pytest.raises(ValueError, match="one value per segment"):
        Contour("s", segs, durations_s=[1.0, 2.0])
    c5 = Contour("s", segs, durations_s=[1.0, 2.0, 1.0], duration_s=14.0)  # weights when both are given
    np.testing.assert_allclose(c5.durations_s, np.array([1, 2, 1]) * 13.995 / 4)
    with pytest.raises(ValueError, match="ts_s must be > 0"):
        sector(ts_s=0.0)
    with pytest.raises(TypeError, match="duration_s must be a real number"):
        sector(duration_s="14")
    with pytest.raises(ValueError, match="not continuous"):
        Contour("gap", [LineSegment((0, 0), (1, 0)), LineSegment((2, 0), (3, 0))])


def test_stroke_violation():
    with pytest.raises(ValueError, match=r"x extent 56\.5685 mm, y extent 40\.0000 mm"):
        sector(radius_mm=40)
    with pytest.raises(ValueError, match="50 mm stroke"):
        circle(radius_mm=30)
    with pytest.raises(ValueError, match="stroke"):
        parabola(a_per_mm=0.2)  # y extent 80 mm
    c = circle(radius_mm=25)  # exactly 50 mm: allowed
    with pytest.raises(ValueError, match="stroke"):
        c.validate_stroke(40.0)


def test_make_contour_errors():
    c = sector()
    assert make_contour(c) is c
    assert make_contour("figure_eight").name == "figure-eight"
    with pytest.raises(ValueError, match="valid names: sector, parabola, circle, line, figure-eight, polygon, spline"):
        make_contour("hexagon")
    with pytest.raises(TypeError, match=r"unknown keyword argument\(s\) \['radius'\].*radius_mm"):
        make_contour("sector", radius=10)
    with pytest.raises(TypeError, match="only duration_s and ts_s"):
        make_contour(c, radius_mm=3)
    with pytest.raises(TypeError):
        make_contour(3)
    with pytest.raises(ValueError, match="kind must be 'line' or 'spline'"):
        from_waypoints([(0, 0), (1, 1)], kind="bezier")
    with pytest.raises(ValueError, match="at least 2 points"):
        from_waypoints([(0, 0)])
    with pytest.raises(ValueError, match="coincide"):
        from_waypoints([(0, 0), (0, 0), (1, 1)])
    with pytest.raises(ValueError, match=r"shape \(M, 2\)"):
        from_waypoints([(0, 0, 0), (1, 1, 1)])
    with pytest.raises(ValueError, match="non-finite"):
        from_waypoints([(0, 0), (np.nan, 1)])
    with pytest.raises(ValueError, match="radius_mm must be > 0"):
        ArcSegment((0, 0), -1, 0, 1)
    with pytest.raises(ValueError, match="distinct"):
        LineSegment((1, 1), (1, 1))


def test_from_parametric_contour():
    c = from_parametric(lambda u: (20 * u - 10, 5 * np.sin(np.pi * u)))
    assert c.is_function_of_x
    x = np.linspace(-10, 10, 2800)
    np.testing.assert_allclose(c.y_ref_of_x_mm(x), 5 * np.sin(np.pi * (x + 10) / 20), atol=1e-9)


# ------------------------------------------------------------------------------------------
# CSV
# ------------------------------------------------------------------------------------------
def test_csv_round_trip(tmp_path):
    pts = np.array([(0.0, 20.0), (-19.02113, 6.18034), (-11.75571, -16.18034), (11.75571, -16.18034),
                    (19.02113, 6.18034)])
    p = tmp_path / "pent.csv"
    np.savetxt(p, pts, delimiter=",", header="x_mm,y_mm", comments="")
    c = from_csv(p, closed=True)
    ref = from_waypoints(pts, closed=True)
    assert c.name == "pent.csv"
    np.testing.assert_array_equal(c.x_mm, ref.x_mm)
    np.testing.assert_array_equal(c.y_mm, ref.y_mm)
    assert len(c.segments) == 5
    # no header, whitespace, extra column, spline
    q = tmp_path / "s.txt"
    q.write_text("# comment\n-20 -8 1\n-10 -6 1\n\n0 0 1\n10 6 1\n20 8 1\n")
    s = from_csv(str(q), kind="spline")
    np.testing.assert_allclose(s.x_mm, spline().x_mm, atol=1e-12)
    np.testing.assert_allclose(s.y_mm, spline().y_mm, atol=1e-12)
    # header in another column order
    r = tmp_path / "r.csv"
    r.write_text("id,y,x\n0,0,0\n1,5,10\n2,0,20\n")  # other columns are ignored
    cr = from_csv(r)
    assert cr.end_mm == (20.0, 0.0) and cr.segments[0].end_mm == (10.0, 5.0)
    r.write_text("t,y,x\n0,0,0\n1,5,10\n2,0,20\n")  # one named like time is not: kind= decides
    with pytest.raises(ValueError, match="column 't' is not read as time"):
        from_csv(r)
    assert from_csv(r, kind="waypoints").end_mm == (20.0, 0.0)


def test_csv_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        from_csv(tmp_path / "missing.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b,c\n0,0,0\n1,1,1\n")
    with pytest.raises(ValueError, match="header"):
        from_csv(bad)
    bad.write_text("x,y\n0,0\n1,abc\n")
    with pytest.raises(ValueError, match=r"line 3: column 2 is not a number"):
        from_csv(bad)
    bad.write_text("x,y\n0,0\nnan,1\n2,2\n")
    with pytest.raises(ValueError, match=r"line 3: column 1 is not finite"):
        from_csv(bad)
    bad.write_text("x,y\n0,0\n")
    with pytest.raises(ValueError, match="needs at least 2"):
        from_csv(bad)
    bad.write_text("0\n1\n2\n")
    with pytest.raises(ValueError, match="expected at least 2 columns"):
        from_csv(bad)
    bad.write_text("")
    with pytest.raises(ValueError, match="no data rows"):
        from_csv(bad)
    bad.write_text("x,y\n0,0\n1,1\n")
    with pytest.raises(ValueError, match="needs at least 3"):
        from_csv(bad, kind="spline")
    bad.write_text("x,y\n0,0\n100,0\n")
    with pytest.raises(ValueError, match="stroke"):
        from_csv(bad)
    with pytest.raises(TypeError, match="path"):
        from_csv(42)


def test_a_csv_path_as_a_contour_name_points_at_from_csv(tmp_path):
    """A file name where a contour name goes (make_contour, the envs' ``contour=``) is refused naming the
    loader, not read as a procedural name; a bad procedural name is quoted as the user wrote it."""
    import gymnasium as gym

    path = str(tmp_path / "my_way_points.csv")
    for call in (lambda: make_contour(path), lambda: gym.make("PDILCStage-v0", contour=path)):
        with pytest.raises(ValueError, match=r"is a file name.*from_csv\('.*my_way_points\.csv'\)"):
            call()
    with pytest.raises(ValueError, match=r"unknown procedural contour 'Test/Smooth_X/999'"):
        make_contour("Test/Smooth_X/999")
    assert make_contour("TEST/Smooth/007").name == "test/smooth/007"


@pytest.mark.parametrize("name, kwargs", [("line", dict(length_mm=1e200)), ("sector", dict(radius_mm=1e308)),
                                          ("parabola", dict(x0_mm=-1e308, x1_mm=1e308)), ("circle", dict(radius_mm=1e308))])
def test_huge_dimensions_of_a_named_contour_are_the_stroke_error(name, kwargs):
    """1e200 mm overflowed the segments' arithmetic (a bare OverflowError; the circle's a non-finite duration)."""
    from pdilc_gym.contours import make_contour

    with pytest.raises(ValueError, match=rf"contour '{name}' with .* exceeds the 50 mm stroke"):
        make_contour(name, **kwargs)
