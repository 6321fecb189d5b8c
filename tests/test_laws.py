"""Learning laws on cases with known answers (D5, D6) and the CCILC sign."""

import numpy as np
import pytest

from pdilc_gym.contours import make_contour
from pdilc_gym.ilc import ILCBatch, run_ilc
from pdilc_gym.laws import LearningLaw, gain_names, paper_gains, pid_learning_coefficients, shifted
from pdilc_gym.qfilters import QFilter
from pdilc_gym.stage import Stage

TS = 0.005


def test_paper_presets_table1():
    assert paper_gains("sector", "pdilc") == dict(kp_x=0.2, ki_x=0.1, kd_x=0.0, kp_y=0.2, ki_y=0.1, kd_y=0.0)
    assert paper_gains("parabola", "ccilc")["kp_x"] == 0.3
    assert paper_gains("sector", "ccilc")["kd_c"] == 0.5
    assert gain_names("ccilc")[-2:] == ("kp_c", "kd_c")
    with pytest.raises(ValueError, match="valid: pdilc, ccilc, tdilc"):
        gain_names("ilc")


def test_alpha_beta_eq5():
    a, b = pid_learning_coefficients(0.2, 0.1, 0.01, TS)
    assert a == pytest.approx(0.2 + 0.1 * TS / 2 + 0.01 / TS)
    assert b == pytest.approx(0.1 * TS / 2 - 0.01 / TS)


def test_tdilc_impulse_response_with_lead_and_clamping():
    contour = make_contour("parabola")
    n = contour.n_samples
    law = LearningLaw("tdilc")
    err = np.zeros((1, 2, n))
    err[0, 0, 10] = 1.0
    err[0, 1, n - 1] = 1.0
    g = np.array([[0.2, 0.1, 0.01, 0.3, 0.0, 0.0]])
    du = law.increment(g, err, np.zeros((1, 2, n)), contour, lead=1, ts_s=TS)
    a, b = pid_learning_coefficients(0.2, 0.1, 0.01, TS)
    expected = np.zeros(n)
    expected[9] = a  # e(k + 1) at k = 9
    expected[10] = b  # e(k) at k = 10
    np.testing.assert_allclose(du[0, 0], expected, atol=1e-15)
    # y: e only at the last sample; clamping k + 1 -> N - 1 makes the last two samples learn it
    assert du[0, 1, n - 2] == pytest.approx(0.3)
    assert du[0, 1, n - 1] == pytest.approx(0.3)
    assert np.count_nonzero(du[0, 1]) == 2


def test_shifted_per_member_leads():
    x = np.arange(10.0)[None].repeat(2, 0)
    out = shifted(x, np.array([0, 3]))
    np.testing.assert_array_equal(out[0], x[0])
    np.testing.assert_array_equal(out[1], [3, 4, 5, 6, 7, 8, 9, 9, 9, 9])


def test_pdilc_position_domain_error_on_parabola_is_analytic():
    contour = make_contour("parabola")
    n = contour.n_samples
    rng = np.random.default_rng(0)
    meas = np.stack([contour.x_mm + rng.normal(0, 0.3, n), contour.y_mm + rng.normal(0, 0.3, n)])[None]
    err = LearningLaw("pdilc").errors(contour, meas)
    x = meas[0, 0]
    # y_ref(x) = 0.04 x^2 on [-20, 20], extended by the end tangents (slope -+1.6) outside (D6)
    y_ref = np.where(x < -20, 16 - 1.6 * (x + 20), np.where(x > 20, 16 + 1.6 * (x - 20), 0.04 * x**2))
    assert np.any(np.abs(x) > 20) and np.any(np.abs(x) < 20)
    np.testing.assert_allclose(err[0, 1], y_ref - meas[0, 1], atol=1e-9)
    np.testing.assert_allclose(err[0, 0], contour.x_mm - meas[0, 0], atol=1e-12)
    tdilc = LearningLaw("tdilc").errors(contour, meas)
    np.testing.assert_allclose(tdilc[0, 1], contour.y_mm - meas[0, 1], atol=1e-12)


def test_pdilc_alpha_uses_measured_master_increment_with_floor():
    contour = make_contour("parabola")
    n = contour.n_samples
    law = LearningLaw("pdilc", dx_floor_mm=1e-3)
    meas = np.zeros((1, 2, n))
    meas[0, 0] = np.linspace(0, 28.0, n)  # dx = 0.01 mm per sample
    meas[0, 0, 100:] = meas[0, 0, 100]  # master at rest from sample 100
    err = np.zeros((1, 2, n))
    err[0, 1] = 1.0  # constant position-domain error: the kd terms cancel, leaving kp + ki dx
    g = np.array([[0, 0, 0, 0.5, 2.0, 0.01]])
    du = law.increment(g, err, meas, contour, lead=1, ts_s=TS)
    dx = 28.0 / (n - 1)
    assert du[0, 1, 50] == pytest.approx(0.5 + 2.0 * dx)  # alpha + beta = kp + ki dx
    assert du[0, 1, 200] == pytest.approx(0.5 + 2.0 * 1e-3)  # at rest: dx floored
    err[0, 1, 51] = 2.0  # a step in e between samples 51 and 52: kd / dx term
    du = law.increment(g, err, meas, contour, lead=1, ts_s=TS)
    a, b = pid_learning_coefficients(0.5, 2.0, 0.01, dx)
    assert du[0, 1, 50] == pytest.approx(a * 2.0 + b * 1.0)


def _eps_rms(metrics, contour):
    ex, ey = metrics.axis_error_mm[0]
    return float(np.sqrt(np.mean(contour.tangent_error_estimate_mm(ex, ey) ** 2)))


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_ccilc_contour_term_alone_reduces_estimated_contour_error(sign):
    contour = make_contour("line", angle_deg=30.0)
    stage = Stage()
    batch = ILCBatch(stage, "ccilc", contour, 1, QFilter("butter", 0.3))
    first = batch.reset()
    e0 = _eps_rms(first, contour)
    m = first
    for _ in range(5):
        m = batch.step(np.array([[0, 0, 0, 0, 0, 0, sign * 1.0, 0.0]]))
    e5 = _eps_rms(m, contour)
    if sign > 0:
        assert e5 < 0.8 * e0  # the contour term with positive gain learns the contour error away
    else:
        assert e5 > 1.1 * e0  # and with the sign flipped it makes it worse


def test_learning_reduces_contour_error_with_paper_gains():
    for law in ("pdilc", "ccilc", "tdilc"):
        curve = run_ilc("sector", law, "paper", trials=10)
        assert curve.contour_rms_um[-1] < 0.9 * curve.contour_rms_um[0]
        assert not curve.diverged
