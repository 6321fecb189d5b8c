"""Q-filters (D7): exact operators, transposes, DC gains, validation."""

import numpy as np
import pytest
import scipy.signal

from pdilc_gym.qfilters import PAPER_EQ17, QFilter

TS = 0.005


@pytest.mark.parametrize("cutoff,order", [(0.3, 3), (1.0, 2), (5.0, 4)])
def test_butter_equals_scipy_filtfilt_gust(cutoff, order):
    n = 600
    op = QFilter("butter", cutoff, order).operator(n, TS)
    x = np.random.default_rng(0).normal(size=(3, 2, n))
    b, a = scipy.signal.butter(order, cutoff, fs=1 / TS)
    expected = scipy.signal.filtfilt(b, a, x, axis=-1, method="gust")
    np.testing.assert_allclose(op.apply(x), expected, atol=1e-10)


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
    assert u_mat.shape[1] <= 6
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
