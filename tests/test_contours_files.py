"""Timed trajectories (D10: from_samples, timed CSV files) and clear errors for bad contour files."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from pdilc_gym import run_ilc
from pdilc_gym.contours import (
    TimedContour,
    circle,
    from_csv,
    from_parametric,
    from_samples,
    from_waypoints,
    make_contour,
    sector,
)
from pdilc_gym.contours.files import MAX_AUTO_WAYPOINTS


def bump():
    return from_parametric(lambda u: (30 * u - 15, 8 * np.sin(np.pi * u)), name="bump")


def write_timed(path, c, header="t_s,x_mm,y_mm", times=None):
    t = c.t_s if times is None else times
    np.savetxt(path, np.column_stack([t, c.x_mm, c.y_mm]), delimiter=",", header=header, comments="", fmt="%.17g")
    return path


def brute_distance(px, py, vx, vy):
    ax, ay = vx[:-1], vy[:-1]
    dx, dy = np.diff(vx), np.diff(vy)
    t = np.clip(((px[:, None] - ax) * dx + (py[:, None] - ay) * dy) / (dx * dx + dy * dy), 0, 1)
    return np.hypot(px[:, None] - ax - t * dx, py[:, None] - ay - t * dy).min(axis=1)


# ---------------------------------------------------------------------------- timed trajectories
@pytest.fixture(scope="module")
def timed_trio(tmp_path_factory):
    ref = bump()
    path = write_timed(tmp_path_factory.mktemp("timed") / "bump.csv", ref)
    return ref, from_samples(ref.x_mm, ref.y_mm, name="bump"), from_csv(path)


def test_timed_csv_is_the_samples_as_they_are(timed_trio):
    ref, samples, csv = timed_trio
    assert isinstance(csv, TimedContour) and csv.is_timed and not ref.is_timed
    assert csv.name == "bump.csv" and csv.n_samples == 2800 and csv.ts_s == 0.005
    for c in (samples, csv):
        np.testing.assert_allclose(c.x_mm, ref.x_mm, rtol=0, atol=1e-12)
        np.testing.assert_allclose(c.y_mm, ref.y_mm, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(c.t_s, ref.t_s)
    assert csv.is_function_of_x and len(csv.segments) == 1
    np.testing.assert_allclose(csv.tangent_rad, ref.tangent_rad, atol=1e-5)
    np.testing.assert_allclose(csv.vx_mm_s[1:-1], ref.vx_mm_s[1:-1], atol=1e-4)


def test_timed_csv_reproduces_the_trial(timed_trio):
    ref, samples, csv = timed_trio
    a, b, c = (run_ilc(x, "tdilc", "paper", trials=3) for x in (ref, samples, csv))
    np.testing.assert_array_equal(c.contour_rms_um, b.contour_rms_um)
    np.testing.assert_array_equal(c.axis_rms_um, b.axis_rms_um)
    np.testing.assert_allclose(c.axis_rms_um, a.axis_rms_um, rtol=1e-12, atol=0)  # same reference, same trial
    # the contour error is the distance to the polyline through the samples: it differs from the
    # distance to the smooth curve by at most the curve's largest deviation from that polyline
    u = np.linspace(0, 1, 200_001)
    dev_mm = float(samples.contour_error_mm(30 * u - 15, 8 * np.sin(np.pi * u)).max())
    assert 1e-7 < dev_mm < 1e-5
    assert np.max(np.abs(c.contour_rms_um - a.contour_rms_um)) <= dev_mm * 1e3


def test_headerless_rows_with_kind_timed(tmp_path):
    ref = bump()
    p = tmp_path / "rows.txt"
    np.savetxt(p, np.column_stack([ref.x_mm, ref.y_mm]), fmt="%.17g")
    c = from_csv(p, kind="timed")
    np.testing.assert_array_equal(c.x_mm, ref.x_mm)


def test_dense_waypoint_trap_is_refused(tmp_path):
    ref = bump()
    p = tmp_path / "dense.csv"
    np.savetxt(p, np.column_stack([ref.x_mm, ref.y_mm]), delimiter=",", header="x_mm,y_mm", comments="", fmt="%.17g")
    with pytest.raises(ValueError) as err:
        from_csv(p)
    msg = str(err.value)
    assert str(p) in msg and "2800 rows without a time column, one per stage sample (N = 2800)" in msg
    assert "kind='timed'" in msg and "kind='waypoints'" in msg and "'t_s' column" in msg
    c = from_csv(p, kind="timed")
    np.testing.assert_array_equal(c.y_mm, ref.y_mm)
    q = tmp_path / "t.csv"
    np.savetxt(q, np.column_stack([ref.t_s, ref.x_mm, ref.y_mm]), delimiter=",", header="t,x,y", comments="")
    with pytest.raises(ValueError, match="name it 't_s'"):
        from_csv(q)
    many = tmp_path / "many.csv"
    np.savetxt(many, np.column_stack([ref.x_mm[::10], ref.y_mm[::10]]), delimiter=",")
    with pytest.raises(ValueError, match=f"more than {MAX_AUTO_WAYPOINTS} waypoints"):
        from_csv(many)
    w = from_csv(many, kind="waypoints")
    assert len(w.segments) == 279 and not w.is_timed  # today's meaning: rest-to-rest lines, re-timed


def test_time_column_checks(tmp_path):
    ref = sector(duration_s=2.0)
    p = tmp_path / "coarse.csv"
    write_timed(p, ref, times=ref.t_s * 2)  # uniform at 10 ms, not the stage's 5 ms: said so (it read "not uniform")
    with pytest.raises(ValueError, match=r"coarse.csv: the times are uniform at a step of 0.01 s, but the stage samples "
                                         r"at ts_s = 0.005 s \(one row per sample\)"):
        from_csv(p)
    uneven = np.array(ref.t_s)
    uneven[2:] += 0.002  # one uneven step
    write_timed(p, ref, times=uneven)
    with pytest.raises(ValueError, match=r"coarse.csv: line 4: the times are not uniform at the stage's ts_s = 0.005 s"):
        from_csv(p)
    write_timed(p, ref, times=ref.t_s * 2)
    r = from_csv(p, resample=True)
    assert r.n_samples == 2 * ref.n_samples - 1
    np.testing.assert_allclose(r.x_mm[::2], ref.x_mm, atol=1e-12)
    np.testing.assert_allclose(r.x_mm[1::2], 0.5 * (ref.x_mm[:-1] + ref.x_mm[1:]), atol=1e-12)
    back = np.array(ref.t_s)
    back[5] = back[3]
    write_timed(p, ref, times=back)
    with pytest.raises(ValueError, match=r"line 7: time t_s = 0.015 s does not increase"):
        from_csv(p, resample=True)
    write_timed(p, ref, times=ref.t_s + 1.0)  # times relative to the first row
    np.testing.assert_array_equal(from_csv(p).x_mm, ref.x_mm)
    with pytest.raises(ValueError, match="holds 400 samples but duration_s = 14.0 s"):
        from_csv(p, duration_s=14.0)


def test_timed_sector_for_pdilc_and_pieces():
    s = sector()
    t = from_samples(s.x_mm, s.y_mm, name="sector-samples")
    assert len(t.segments) == 3 and t.is_function_of_x
    assert [sl.start for sl in t.segment_slices] == [0, 784, 2015]
    np.testing.assert_allclose(t.y_ref_of_x_mm(s.x_mm), s.y_mm, atol=1e-12)
    a, b = run_ilc(s, "pdilc", "paper", trials=2), run_ilc(t, "pdilc", "paper", trials=2)
    np.testing.assert_allclose(b.contour_rms_um, a.contour_rms_um, rtol=1e-4)
    rng = np.random.default_rng(3)
    k = rng.integers(0, 2800, 300)
    px, py = s.x_mm[k] + rng.normal(0, 0.5, 300), s.y_mm[k] + rng.normal(0, 0.5, 300)
    np.testing.assert_allclose(t.contour_error_mm(px, py), brute_distance(px, py, s.x_mm, s.y_mm), atol=1e-12)


def test_timed_circle_is_refused_by_pdilc_with_the_usable_list():
    c = circle()
    t = from_samples(c.x_mm, c.y_mm, name="circle-samples")
    assert not t.is_function_of_x
    with pytest.raises(ValueError, match=r"circle-samples.*built-in contours PDILC can use: sector, parabola, line, "
                                         r"polygon, spline; procedural families: random:smooth"):
        run_ilc(t, "pdilc", "paper", trials=1)
    run_ilc(t, "tdilc", "paper", trials=1)  # the time-domain law takes it


def test_timed_contour_pickle_and_timing():
    ref = sector(duration_s=1.0)
    t = from_samples(ref.x_mm, ref.y_mm, name="s")
    u = pickle.loads(pickle.dumps(t))
    assert isinstance(u, TimedContour) and u.name == "s"
    np.testing.assert_array_equal(u.x_mm, t.x_mm)
    assert make_contour(t, ts_s=0.005) is t and t.with_timing(duration_s=1.0) is t
    with pytest.raises(ValueError, match="timed trajectory .* fix its timing"):
        make_contour(t, ts_s=0.01)
    x, y, vx, _ = t.evaluate([0.0, 0.0025, 10.0])
    np.testing.assert_allclose(x, [t.x_mm[0], 0.5 * (t.x_mm[0] + t.x_mm[1]), t.x_mm[-1]])
    with pytest.raises(ValueError, match="does not move"):
        from_samples(np.zeros(5), np.ones(5))
    with pytest.raises(ValueError, match="one length"):
        from_samples(np.zeros(5), np.ones(4))
    with pytest.raises(ValueError, match="stroke"):
        from_samples([0.0, 60.0], [0.0, 0.0])


# ---------------------------------------------------------------------------- file errors
def test_utf8_bom_is_read(tmp_path):
    p = tmp_path / "bom.csv"
    p.write_bytes(b"\xef\xbb\xbfx_mm,y_mm\r\n0,0\r\n10,5\r\n20,0\r\n")
    c = from_csv(p)
    ref = from_waypoints([(0, 0), (10, 5), (20, 0)])
    np.testing.assert_array_equal(c.x_mm, ref.x_mm)
    np.testing.assert_array_equal(c.y_mm, ref.y_mm)


@pytest.mark.parametrize("content, message", [
    ("x,y\n0,0\n1,1\n".encode("utf-16"), "the file is UTF-16 text; save it as UTF-8"),
    ("x,y\n0,0\n1,1\n".encode("utf-16-le"), "the file is UTF-16 text"),
    (bytes(range(256)) * 4, r"not a text file \(NUL byte at offset 0\)"),
    (b"\x00\x01\x02", r"not a text file \(NUL byte at offset 0\)"),  # was called UTF-16 (a new-user trial)
    (b"\x00\x00\x00\x00\x01\x02", r"not a text file \(NUL byte at offset 0\)"),
    ("x,y\n0,0\n1,1\n".encode("utf-16-be")[2:], "the file is UTF-16 text"),
    (b"x,y\n0,0\n1,\xe9\n", r"line 3: not UTF-8 text \(byte 0xe9 at offset 10\)"),
    (b"", "the file is empty"),
    (b"\n  \n", "the file is empty"),
    (b"# only a comment\n", "no data rows"),
    (b"x,y\n0,0\n1,abc\n", "line 3: column 2 is not a number: 'abc'"),
    (b"x,y\n0,0\n1,inf\n", "line 3: column 2 is not finite: 'inf'"),
    (b"x,y\n0,0\nNaN,1\n", "line 3: column 1 is not finite: 'NaN'"),
    (b"x,y\n0,0\n", r"1 point\(s\); kind='line' needs at least 2"),
    (b"x,y\n0,0\n1,1\n1,1\n", r"lines 3 and 4 give the same point \(1.0, 1.0\)"),
    (b"x,y\n0,0\n1\n", "line 3: expected at least 2 columns"),
    (b"a,b,c\n0,0,0\n1,1,1\n", "must name exactly one x column"),
    (b"t_s,time_s,x,y\n0,0,0,0\n", "more than one time column"),
    (b"x,y\n0,0\n100,0\n", "exceeds the 50 mm stroke"),
])
def test_bad_files_give_one_clear_error(tmp_path, content, message):
    p = tmp_path / "bad.csv"
    p.write_bytes(content)
    with pytest.raises(ValueError, match=message) as err:
        from_csv(p)
    assert str(err.value).startswith(str(p))


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.csv"):
        from_csv(tmp_path / "missing.csv")
    with pytest.raises(IsADirectoryError, match=f"{tmp_path}: is a directory"):
        from_csv(tmp_path)
    with pytest.raises(ValueError, match="kind must be one of"):
        from_csv(tmp_path / "x.csv", kind="bezier")
    with pytest.raises(TypeError, match="path must be"):
        from_csv(3)


@pytest.mark.parametrize("column", ["time", "t", "t_ms", "Time_us", "timestamp"])
def test_a_column_named_like_time_is_not_silently_dropped(tmp_path, column):
    """140 rows of a 7 s trajectory with a 'time' column were read as 140 waypoints, re-timed to 14 s
    with a stop at every row, the column ignored without a word (new-user trial)."""
    p = tmp_path / "timed.csv"
    t = np.arange(140) * 0.05
    p.write_text(f"{column},x_mm,y_mm\n" + "".join(f"{a!r},{10 * math.sin(a)!r},{5 * math.cos(a)!r}\n" for a in t.tolist()))
    with pytest.raises(ValueError, match=rf"column '{column.lower()}' is not read as time .*name it 't_s'"):
        from_csv(p)
    assert from_csv(p, kind="waypoints").n_samples == 2800  # the choice stays open, as the message says
    p.write_text(p.read_text().replace(column, "t_s", 1))
    assert from_csv(p, resample=True).n_samples == round(t[-1] / 0.005) + 1
    p.write_text(p.read_text().replace("t_s", "temperature", 1))  # not like time: waypoints as before
    assert not from_csv(p).is_timed


@pytest.mark.parametrize("text,message", [
    ("0,000000;0,000000\n0,050000;0,000125\n", r"the first line \['0', '000000;0', '000000'\] reads as numbers split by "
                                                r"the column separator, not a header: decimal commas\?"),
    ("t_s;x;y\n0,000;0,000000;0,000000\n0,005;0,05;0\n", r"line 2: column 2 is not a number: '0,000000' \(decimal commas\?"),
    ("t_s,x,y\n0,0,0\n0.005,0.00_5,0\n", r"line 3: column 2 is not a number: '0.00_5'"),  # float() read it as 0.005
])
def test_decimal_commas_and_underscores_are_named(text, message, tmp_path):
    """A decimal-comma file without a header was refused as a header naming no columns."""
    (tmp_path / "eu.csv").write_text(text)
    with pytest.raises(ValueError, match=message):
        from_csv(tmp_path / "eu.csv")
