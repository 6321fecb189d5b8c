"""Q-filters (D7): exact operators, transposes, DC gains, validation."""


import numpy as np
import pytest
import scipy.linalg
import scipy.signal
import scipy.special

from pdilc_gym.qfilters import PAPER_EQ17, QFilter

TS = 0.005


def gust_reference(order, cutoff_hz, x, ts=TS):
    """Gustafsson's filtfilt written out as scipy does it (one least-squares solve per signal), on
    second-order sections and with the zero-input responses in the modal basis (Re/Im of p^k):
    scipy's ``filtfilt(b, a, method="gust")`` with its (b, a) form and unit-state basis loses
    digits at order >= 3 and low cutoffs (checked against 80-digit arithmetic below)."""
    fs = 1 / ts
    sos = scipy.signal.butter(order, cutoff_hz, fs=fs, output="sos")
    _, poles, _ = scipy.signal.butter(order, cutoff_hz, fs=fs, output="zpk")
    n = x.shape[-1]
    k = np.arange(n)
    cols = []
    for p in poles:
        if p.imag > 0:
            cols += [(p ** k).real, (p ** k).imag]
        elif p.imag == 0:
            cols.append(p.real ** k)
    obs = np.array(cols).T
    s = scipy.signal.sosfilt(sos, obs[::-1], axis=0)
    m_mat = np.hstack((s[::-1] - obs, obs[::-1] - s))
    w_mat = np.hstack((s[::-1], obs[::-1]))
    y_fb = scipy.signal.sosfilt(sos, scipy.signal.sosfilt(sos, x)[..., ::-1])[..., ::-1]
    y_bf = scipy.signal.sosfilt(sos, scipy.signal.sosfilt(sos, x[..., ::-1])[..., ::-1])
    ic = scipy.linalg.lstsq(m_mat, (y_bf - y_fb).reshape(-1, n).T)[0].T
    return y_fb + (ic @ w_mat.T).reshape(x.shape)


def gust_mpmath(order, cutoff_hz, x, ts=TS, dps=60):
    """filtfilt(method="gust") of the exact Butterworth in ``dps``-digit arithmetic (mpmath)."""
    mp = pytest.importorskip("mpmath")
    mp.mp.dps = dps
    fs2 = 2 / mp.mpf(ts)
    wc = fs2 * mp.tan(mp.pi * mp.mpf(cutoff_hz) * mp.mpf(ts))
    a = [mp.mpc(1)]
    for m in range(-order + 1, order, 2):  # scipy's buttap poles, bilinear transform
        s = -wc * mp.expj(mp.pi * m / (2 * order))
        z = (fs2 + s) / (fs2 - s)
        a = [(a[i] if i < len(a) else 0) - z * (a[i - 1] if i >= 1 else 0) for i in range(len(a) + 1)]
    a = [mp.re(c) for c in a]
    b = [mp.mpf(int(scipy.special.comb(order, i, exact=True))) for i in range(order + 1)]
    g = mp.fsum(a) / mp.fsum(b)
    b = [c * g for c in b]

    def lfilt(sig, zi=None):
        z = list(zi) if zi is not None else [mp.mpf(0)] * order
        out = []
        for v in sig:
            y = z[0] + b[0] * v
            for j in range(order - 1):
                z[j] = z[j + 1] + b[j + 1] * v - a[j + 1] * y
            z[order - 1] = b[order] * v - a[order] * y
            out.append(y)
        return out

    n = len(x)
    xm = [mp.mpf(float(v)) for v in x]
    obs = [lfilt([mp.mpf(0)] * n, [mp.mpf(int(i == j)) for i in range(order)]) for j in range(order)]
    s = [lfilt(c[::-1]) for c in obs]
    mcols = [[s[j][n - 1 - i] - obs[j][i] for i in range(n)] for j in range(order)]
    mcols += [[obs[j][n - 1 - i] - s[j][i] for i in range(n)] for j in range(order)]
    wcols = [[s[j][n - 1 - i] for i in range(n)] for j in range(order)]
    wcols += [[obs[j][n - 1 - i] for i in range(n)] for j in range(order)]
    y_fb = lfilt(lfilt(xm)[::-1])[::-1]
    y_bf = lfilt(lfilt(xm[::-1])[::-1])
    d = [y_bf[i] - y_fb[i] for i in range(n)]
    r = 2 * order
    gram, rhs = mp.matrix(r, r), mp.matrix(r, 1)
    for p in range(r):
        for q in range(p, r):
            gram[p, q] = gram[q, p] = mp.fsum(mcols[p][i] * mcols[q][i] for i in range(n))
        rhs[p] = mp.fsum(mcols[p][i] * d[i] for i in range(n))
    ic = mp.lu_solve(gram, rhs)
    return np.array([float(y_fb[i] + mp.fsum(wcols[j][i] * ic[j] for j in range(r))) for i in range(n)])


@pytest.mark.parametrize("order,cutoff,n", [(3, 0.3, 600), (8, 0.5, 600), (6, 0.2, 1000), (8, 0.1, 2800)])
def test_operator_and_reference_against_high_precision(order, cutoff, n):
    x = np.random.default_rng(0).normal(size=n)
    exact = gust_mpmath(order, cutoff, x, dps=60 if n < 2800 else 80)
    op = QFilter("butter", cutoff, order).operator(n, TS)
    scale = np.abs(x).max()
    assert np.abs(op.apply(x) - exact).max() <= 1e-9 * scale
    assert np.abs(gust_reference(order, cutoff, x) - exact).max() <= 1e-9 * scale
    b, a = scipy.signal.butter(order, cutoff, fs=1 / TS)
    scipy_err = np.abs(scipy.signal.filtfilt(b, a, x, method="gust") - exact).max() / scale
    if order >= 6:  # scipy's own (b, a) result is wrong here: the cause of issue 11's RuntimeError
        assert scipy_err > 1e-6


@pytest.mark.parametrize("cutoff,order", [(0.3, 3), (1.0, 2), (5.0, 4)])
def test_butter_equals_scipy_filtfilt_gust(cutoff, order):
    n = 600
    op = QFilter("butter", cutoff, order).operator(n, TS)
    x = np.random.default_rng(0).normal(size=(3, 2, n))
    b, a = scipy.signal.butter(order, cutoff, fs=1 / TS)
    expected = scipy.signal.filtfilt(b, a, x, axis=-1, method="gust")
    np.testing.assert_allclose(op.apply(x), expected, atol=1e-10)
    # scipy's own result is 5e-10 from the exact one at order 3, 0.3 Hz (80-digit check above)
    np.testing.assert_allclose(op.apply(x), gust_reference(order, cutoff, x), atol=3e-9)


GRID_CUTOFFS = np.geomspace(0.1, 5.0, 20)


@pytest.mark.parametrize("order", range(1, 9))
def test_every_order_and_cutoff_of_the_documented_range_is_sound(order):
    """Orders 1-8 x 20 cutoffs 0.1-5 Hz (log) at N = 2800, Ts = 5 ms: all accepted and within 5e-9
    relative of the sound Gustafsson reference. In the second-order-section form (where scipy's
    (b, a) result is wrong, up to 1e17) within 1e-9 of the reference; in the (b, a) form either
    scipy's filtfilt to 1e-9 (the earlier factors, kept where scipy is right to 3e-9) or the
    reference to 1e-9; orders 1 and 2 equal scipy everywhere."""
    n = 2800
    x = np.random.default_rng(order).normal(size=(3, n))
    scale = np.abs(x).max()
    with np.errstate(all="raise"):
        for cutoff in GRID_CUTOFFS:
            op = QFilter("butter", float(cutoff), order).operator(n, TS)
            y = op.apply(x)
            err_ref = np.abs(y - gust_reference(order, cutoff, x)).max() / scale
            assert err_ref <= 5e-9, (order, cutoff, op.form, err_ref)
            b, a = scipy.signal.butter(order, cutoff, fs=1 / TS)
            with np.errstate(all="ignore"):
                err_scipy = np.abs(y - scipy.signal.filtfilt(b, a, x, axis=-1, method="gust")).max() / scale
            if op.form == "sos":
                assert err_ref <= 1e-9, (order, cutoff, err_ref)
            else:
                assert min(err_ref, err_scipy) <= 1e-9, (order, cutoff, err_ref, err_scipy)
            if order <= 2:
                assert err_scipy <= 1e-9
            assert op.dc_gain() == pytest.approx(1.0, abs=1e-9)
            assert all(np.all(np.isfinite(np.asarray(arr))) for arr in op.kernel_args()[1:])


def test_form_choice_and_kernel_args_reproduce_apply():
    n = 2800
    x = np.random.default_rng(3).normal(size=n)
    for order, cutoff, form in [(3, 0.5, "ba"), (8, 0.3, "sos"), (5, 0.2, "sos"), (2, 0.1, "ba"),
                               (3, round(0.5 * 10 ** (-23 / 32), 12), "sos")]:
        op = QFilter("butter", cutoff, order).operator(n, TS)
        assert op.form == form
        mode, b, a, ut, v, sos = op.kernel_args()
        # what the compiled update kernel does with them: one pass each way plus ut.T @ (v @ x)
        if form == "sos":
            assert mode == 3 and sos.shape == (op.sos.shape[0], 6) and np.all(sos[:, 3] == 1.0)
            y = scipy.signal.sosfilt(sos, x)
            y = scipy.signal.sosfilt(sos, y[::-1])[::-1] + ut.T @ (v @ x)
        else:
            assert mode == 2 and b.size == a.size and a[0] == 1.0 and sos.shape == (0, 6)
            y = scipy.signal.lfilter(b, a, x)
            y = scipy.signal.lfilter(b, a, y[::-1])[::-1] + ut.T @ (v @ x)
        np.testing.assert_allclose(y, op.apply(x), rtol=0, atol=1e-12 * np.abs(x).max())
    assert QFilter("none").operator(n, TS).kernel_args()[0] == 0
    assert QFilter("paper-eq17").operator(n, TS).kernel_args()[0] == 1


@pytest.mark.parametrize("order,cutoff", [(8, 0.1), (8, 0.5), (3, 0.5), (5, 2.0)])
def test_frequency_response_is_the_analytic_butterworth(order, cutoff):
    op = QFilter("butter", cutoff, order).operator(2800, TS)
    f = np.array([0.0, 0.3 * cutoff, cutoff, 2 * cutoff, 10 * cutoff])
    w = np.tan(np.pi * f * TS) / np.tan(np.pi * cutoff * TS)  # bilinear transform, prewarped
    expected = 1 / (1 + w ** (2 * order))  # |H|^2 of the zero-phase pass
    np.testing.assert_allclose(op.frequency_response(f).real, expected, rtol=1e-9, atol=1e-14)


def test_unsound_settings_are_refused_with_the_valid_range():
    with pytest.raises(ValueError, match=r"q_order=8 with q_cutoff_hz=0.03 Hz is numerically unsound .* "
                                         r"valid at q_order=8: q_cutoff_hz from 0.0[67]\d* Hz"):
        QFilter("butter", 0.03, 8).validate(TS, n_samples=2800)
    with pytest.raises(ValueError, match="numerically unsound"):
        QFilter("butter", 0.1, 8).operator(600, TS)  # the same cutoff on a short trial
    QFilter("butter", 0.1, 8).validate(TS, n_samples=2800)  # fine on the built-in contours
    for bad in (9, 0, 2.5, True, "3"):
        with pytest.raises(ValueError, match="q_order must be an integer from 1 to 8"):
            QFilter("butter", 0.5, bad)
    for bad in (0.0, -1.0, float("nan"), float("inf"), "1"):
        with pytest.raises(ValueError, match="q_cutoff_hz must be a positive"):
            QFilter("butter", bad)
    with pytest.raises(ValueError, match="valid: 0 < q_cutoff_hz < 100 Hz"):
        QFilter("butter", 100.0).validate(TS)


def test_operator_cache_is_bounded_and_reused():
    """Operators are cached (bounded); the build time itself is measured in benchmarks/, not here."""
    from pdilc_gym.qfilters import _operator

    assert _operator.cache_info().maxsize == 64
    first = QFilter("butter", 0.7, 8).operator(2800, TS)
    assert QFilter("butter", 0.7, 8).operator(2800, TS) is first  # a hit, not a rebuild
    for cutoff in np.geomspace(0.1, 5.0, 70) * 1.0001:  # more fresh cutoffs than the cache holds
        QFilter("butter", float(cutoff), 3).operator(2800, TS)
    assert _operator.cache_info().currsize <= 64


@pytest.mark.parametrize("kind", ["none", "paper-eq17", "paper-eq17-dc", "butter"])
def test_transpose_matches_dense(kind):
    n = 300
    op = QFilter(kind, 0.5).operator(n, TS)
    dense = op.dense()
    x = np.random.default_rng(1).normal(size=(4, n))
    np.testing.assert_allclose(op.apply(x), x @ dense.T, atol=1e-10)
    np.testing.assert_allclose(op.apply_transpose(x), x @ dense, atol=1e-10)


def test_paper_eq17_is_high_pass_and_dc_variant_has_unity_gain():
    n = 4000
    hp = QFilter("paper-eq17").operator(n, TS)
    dc = QFilter("paper-eq17-dc").operator(n, TS)
    ones = np.ones(n)
    assert abs(hp.apply(ones)[-1]) < 1e-9  # Q(0) = 0 as printed
    assert dc.apply(ones)[-1] == pytest.approx(1.0, abs=1e-9)
    # the continuous filter: poles at about 634 rad/s (above Nyquist at Ts = 5 ms)
    poles = np.roots(PAPER_EQ17[1])
    assert np.all(np.abs(poles) > np.pi / TS)


def test_gust_edge_correction_is_low_rank_and_sigma_slightly_above_one():
    n = 800
    op = QFilter("butter", 0.3, 3).operator(n, TS)
    u_mat, v_mat = op._low_rank
    assert u_mat.shape[1] <= 6 and v_mat.shape == (u_mat.shape[1], n)
    s = np.linalg.norm(op.dense(), 2)
    assert 1.0 < s < 1.05  # Gustafsson's edges: sigma_max(Q) ~ 1.014, not 1


def test_validation_messages():
    with pytest.raises(ValueError, match="valid: none, paper-eq17, paper-eq17-dc, butter"):
        QFilter("bessel")
    with pytest.raises(ValueError, match="Nyquist"):
        QFilter("butter", 150.0).operator(100, TS)
    with pytest.raises(ValueError, match="q_order"):
        QFilter("butter", 0.3, 0)
    op = QFilter().operator(100, TS)
    with pytest.raises(ValueError, match="N=100"):
        op.apply(np.zeros(99))


@pytest.mark.parametrize("order, n", [(3, 2), (3, 5), (8, 15), (1, 1)])
def test_a_trial_too_short_for_the_edge_correction_is_refused_clearly(order, n):
    """Trials of fewer than 2 x order samples failed inside scipy with 'expected square matrix' (new-user trial)."""
    with pytest.raises(ValueError, match=rf"needs trials of at least {max(2 * order, 2)} samples"):
        QFilter("butter", cutoff_hz=2.0, order=order).validate(0.005, n_samples=n)


def test_the_shortest_trial_of_an_order_is_built():
    x = np.random.default_rng(0).normal(size=6)
    op = QFilter("butter", cutoff_hz=20.0, order=3).operator(6, 0.005)
    np.testing.assert_allclose(op.apply(x), scipy.signal.filtfilt(*scipy.signal.butter(3, 20.0, fs=200.0), x, method="gust"),
                               rtol=1e-9, atol=1e-12)


def test_a_cutoff_or_order_of_a_q_that_has_none_is_refused_where_the_filter_is_made():
    """QFilter itself refuses them (the env's refusal was a check beside the filter's own; run_ilc's QFilter("none",
    2.0) ran without its cutoff)."""
    with pytest.raises(ValueError, match="q_cutoff_hz sets the Butterworth Q; q_filter='none' has no cutoff or order"):
        QFilter("none", 2.0)
    with pytest.raises(ValueError, match="q_cutoff_hz and q_order set the Butterworth Q; q_filter='paper-eq17'"):
        QFilter("paper-eq17", 1.0, 4)
    assert QFilter("paper-eq17-dc").kind == "paper-eq17-dc"  # its defaults are no setting
