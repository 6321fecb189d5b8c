"""Timed trajectories with noise on x: x reversals below reversal_tol_mm cut no piece, so the position-domain
law keeps y(x) (a piece of a few noisy samples gave it a wild tangent extension: 7 µm instead of 0.1 µm)."""

import pickle

import numpy as np
import pytest

from pdilc_gym import QFilter, run_ilc
from pdilc_gym.contours import from_csv, from_samples, make_contour
from pdilc_gym.contours.segments import PolylineSegment
from pdilc_gym.contours.segments._polyline import advancing_samples, monotone_pieces

# the packaged tuned-extended gains of the parabola (pdilc), with their lead and Q
GAINS = {"kp_x": 3.0569, "ki_x": 0.9823, "kd_x": 0.0047, "kp_y": 2.9655, "ki_y": 0.0502, "kd_y": 0.0063}


def _vectorized_pieces(x):
    """The rule with tol 0 written with numpy (the implementation before the tolerance)."""
    sign = np.sign(np.diff(x))
    nz = np.flatnonzero(sign)
    if nz.size == 0:
        return np.zeros(1, dtype=np.intp)
    filled = sign[nz][np.maximum(np.searchsorted(nz, np.arange(sign.size), side="right") - 1, 0)]
    return np.concatenate([[0], np.flatnonzero(filled[1:] != filled[:-1]) + 1]).astype(np.intp)


def test_pieces_without_tolerance_are_cut_at_every_reversal():
    rng = np.random.default_rng(0)
    for trial in range(2000):
        n = int(rng.integers(1, 30))
        x = rng.choice([0.0, 1.0, 2.0, 3.0], n) if trial % 2 else np.cumsum(rng.choice([-1.0, 0.0, 1.0, 2.0], n))
        np.testing.assert_array_equal(monotone_pieces(x), _vectorized_pieces(x))


def test_pieces_with_tolerance_are_cut_at_the_extremes_of_real_reversals():
    t = np.linspace(0.0, 3.0 * np.pi, 3001)
    x = 10.0 * np.sin(t)  # reverses at t = pi/2 (sample 500), 3 pi/2 (1500), 5 pi/2 (2500)
    assert monotone_pieces(x).tolist() == [0, 500, 1500, 2500]
    noisy = x + 3e-4 * np.random.default_rng(1).standard_normal(x.size)
    assert len(monotone_pieces(noisy)) > 10  # every noise reversal near the turns
    starts = monotone_pieces(noisy, tol_mm=1e-3)
    assert starts.size == 4 and np.all(np.abs(starts[1:] - [500, 1500, 2500]) <= 10)
    for a in starts[1:]:  # each cut at the piece's furthest x (the last sample at it)
        prev_a = starts[starts < a].max()
        seg = noisy[prev_a : a + 1]
        assert noisy[a] == (seg.max() if noisy[a] > 0 else seg.min())
    assert monotone_pieces(np.array([0.0, 1.0, 0.9999, 2.0, 1.0, 0.0]), tol_mm=1e-3).tolist() == [0, 3]
    assert monotone_pieces(np.array([0.0, -5e-4, 4e-4, -2.0]), tol_mm=1e-3).tolist() == [0]  # first move sets it


def test_advancing_samples_and_a_segment_monotone_within_tolerance():
    x = np.array([0.0, 1.0, 0.9995, 1.0, 2.0, 3.0])
    assert advancing_samples(x).tolist() == [0, 1, 4, 5]
    assert advancing_samples(-x).tolist() == [0, 1, 4, 5]
    pts = np.column_stack([x, 2.0 * x])
    assert not PolylineSegment(pts).is_function_of_x
    seg = PolylineSegment(pts, x_tol_mm=1e-3)
    assert seg.is_function_of_x and float(seg.y_of_x(2.5)) == 5.0 and float(seg.dydx(0.5)) == 2.0
    assert pickle.loads(pickle.dumps(seg)).is_function_of_x
    assert seg.distance_mm(2.5, 5.001) == pytest.approx(0.001 / np.sqrt(5.0), rel=1e-9)  # the distance: every vertex
    # y moving while x rests (within the tolerance) is not a function of x
    rest = np.array([[0.0, 0.0], [1.0, 0.0], [1.0004, 0.5], [0.9998, 1.0], [2.0, 1.0]])
    assert not PolylineSegment(rest, x_tol_mm=1e-3).is_function_of_x
    with pytest.raises(ValueError, match="x_tol_mm must be"):
        PolylineSegment(pts, x_tol_mm=-1.0)


@pytest.mark.parametrize("noise_um", [0.001, 0.1])
def test_pdilc_on_a_noisy_timed_parabola_learns_as_on_the_clean_one(noise_um):
    p = make_contour("parabola")
    q = QFilter("butter", cutoff_hz=2.4348)
    clean = from_samples(p.x_mm, p.y_mm)
    noisy = from_samples(p.x_mm + noise_um * 1e-3 * np.random.default_rng(0).standard_normal(p.n_samples), p.y_mm)
    assert len(clean.segments) == len(noisy.segments) == 1
    assert len(from_samples(noisy.x_mm, noisy.y_mm, reversal_tol_mm=0.0).segments) > 1  # the old cut
    final_clean = run_ilc(clean, "pdilc", GAINS, 20, q, lead=67).contour_rms_um[-1]
    final_noisy = run_ilc(noisy, "pdilc", GAINS, 20, q, lead=67).contour_rms_um[-1]
    assert final_clean == pytest.approx(0.104, abs=0.005)
    assert final_noisy == pytest.approx(final_clean, rel=0.2)  # was 7.1 µm at 1 nm of noise


def test_a_reversal_tolerance_round_trips_and_a_refusal_names_it(tmp_path):
    t = np.arange(2800) * 0.005
    x = 20.0 * np.sin(2 * np.pi * t / 14.0) + 2e-3 * np.random.default_rng(2).standard_normal(t.size)
    c = from_samples(x, np.sin(t), reversal_tol_mm=0.02)
    assert pickle.loads(pickle.dumps(c))._reversal_tol == 0.02 and len(c.segments) == 3
    with pytest.raises(ValueError, match=r"reversal_tol_mm=0\.001 mm.*pass a larger reversal_tol_mm"):
        from_samples(x, np.sin(t)).y_ref_of_x_mm(x)
    f = tmp_path / "noisy.csv"
    rows = zip(t.tolist(), x.tolist(), np.sin(t).tolist())
    f.write_text("t_s,x_mm,y_mm\n" + "".join(f"{a!r},{b!r},{c_!r}\n" for a, b, c_ in rows))
    assert len(from_csv(f, reversal_tol_mm=0.02).segments) == 3
    with pytest.raises(ValueError, match="reversal_tol_mm must be"):
        from_csv(f, reversal_tol_mm=-1)
    with pytest.raises(ValueError, match="reversal_tol_mm must be"):
        from_samples(x, x, reversal_tol_mm=-0.1)


def test_huge_samples_are_refused_by_the_stroke_first_without_overflow_warnings():
    """1e200 mm samples overflowed the segments' arithmetic (a RuntimeWarning) before the stroke check, whose
    message then printed a 200-digit extent."""
    import warnings

    x = np.linspace(0.0, 1e200, 50)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=r"exceeds the 50 mm stroke: x extent 1e\+200 mm, y extent 0\.0000 mm"):
            from_samples(x, np.zeros(50), name="huge")


@pytest.mark.parametrize("kind", ["line", "spline"])
def test_huge_waypoints_are_refused_by_the_stroke_first(kind):
    """Waypoints at 1e200 mm raised a bare OverflowError in the line segment (no file, no stroke named)."""
    import warnings

    from pdilc_gym.contours import from_waypoints

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for pts, extent in (([(0, 0), (5, 1), (1e200, 5)], r"1e\+200"), ([(-1e308, 0), (0, 2), (1e308, 5)], "inf")):
            with pytest.raises(ValueError, match=rf"'w' exceeds the 50 mm stroke: x extent {extent} mm"):
                from_waypoints(pts, kind=kind, name="w")


def test_a_refusal_locates_where_x_rests_while_y_moves_and_drops_the_reversal_hint_without_reversals():
    """x resting at 10 mm for samples 400-599 while y moved was refused naming only "segment 0", with a hint about x
    reversals that the trajectory does not have (a new-user trial)."""
    x = np.concatenate([np.linspace(0.0, 10.0, 400), np.full(200, 10.0), np.linspace(10.0, 20.0, 201)[1:]])
    y = np.concatenate([np.zeros(400), np.linspace(0.0, 2.0, 200), np.full(200, 2.0)])
    c = from_samples(x, y)
    with pytest.raises(ValueError, match=r"x rests at 10 mm from sample 400 to 599 while y moves from 0 to 2 mm: "
                                         r"y is not a function of x there$"):
        c.y_ref_of_x_mm(c.x_mm)
