"""Lifted analysis: structured sigma_max against dense SVD, and M against the simulated trial map."""

import numpy as np
import pytest

from pdilc_gym.contours import make_contour
from pdilc_gym.ilc import ILCBatch
from pdilc_gym.laws import paper_gains
from pdilc_gym.lifted import LiftedModel, frequency_check, toeplitz_lower
from pdilc_gym.qfilters import QFilter
from pdilc_gym.stage import Stage

STAGE = Stage()
SMALL = {name: make_contour(name, duration_s=1.5) for name in ("sector", "parabola")}  # N = 300


def _gains(contour, law):
    return paper_gains(contour, law)


@pytest.mark.parametrize("law", ["pdilc", "ccilc", "tdilc"])
@pytest.mark.parametrize("contour", ["sector", "parabola"])
@pytest.mark.parametrize("q", [QFilter("butter", 0.5), QFilter("none"), QFilter("paper-eq17-dc")])
def test_structured_sigma_matches_dense_svd(law, contour, q):
    c = SMALL[contour]
    n = c.n_samples
    model = LiftedModel(STAGE, c, law, _gains(contour, law), q, lead=1)
    dense = model.dense_coupled()
    sm = model.sigma_max()
    mx, my = dense[:n, :n], dense[n:, n:]
    assert sm.x == pytest.approx(np.linalg.norm(mx, 2), rel=1e-8)
    assert sm.y == pytest.approx(np.linalg.norm(my, 2), rel=1e-8)
    assert sm.block == max(sm.x, sm.y)
    assert sm.stacked == pytest.approx(np.linalg.norm(np.vstack([mx, my]), 2), rel=1e-8)
    assert sm.coupled == pytest.approx(np.linalg.norm(dense, 2), rel=1e-8)
    assert sm.spectral_radius <= sm.coupled * (1 + 1e-9)
    if q.kind == "butter":
        # without a low-pass Q, M is nearly triangular Toeplitz: its eigenvalues (all ~ 1 - alpha h_1)
        # are ill-conditioned, so only the filtered case is compared digit for digit
        assert sm.spectral_radius == pytest.approx(np.abs(np.linalg.eigvals(dense)).max(), rel=1e-6)


def test_dense_blocks_match_textbook_formula_for_tdilc():
    """M_x = Q (I - alpha S_1 G - beta S_0 G) from dense Toeplitz and shift matrices (eq. 12)."""
    c = SMALL["sector"]
    n = c.n_samples
    q = QFilter("butter", 0.5)
    model = LiftedModel(STAGE, c, "tdilc", dict(kp_x=0.4, ki_x=0.2, kd_x=0.01, kp_y=0.3, ki_y=0.0, kd_y=0.0), q, lead=2)
    g = toeplitz_lower(STAGE.axes[0].markov_ff(n))
    shift = lambda lead: np.eye(n)[np.clip(np.arange(n) + lead, 0, n - 1)]  # noqa: E731
    alpha = 0.4 + 0.2 * 0.005 / 2 + 0.01 / 0.005
    beta = 0.2 * 0.005 / 2 - 0.01 / 0.005
    expected = q.operator(n, 0.005).dense() @ (np.eye(n) - alpha * shift(2) @ g - beta * shift(1) @ g)
    np.testing.assert_allclose(model.dense_coupled()[:n, :n], expected, atol=1e-12)


@pytest.mark.parametrize("law", ["tdilc", "ccilc"])
def test_lifted_M_equals_simulated_trial_map(law):
    """For the linear laws one simulated learning step maps u -> M u + const exactly."""
    c = SMALL["parabola"]
    n = c.n_samples
    q = QFilter("butter", 0.5)
    gains = _gains("parabola", law)
    model = LiftedModel(STAGE, c, law, gains, q, lead=1)
    batch = ILCBatch(STAGE, law, c, 2, q, lead=1)
    batch.reset()
    rng = np.random.default_rng(0)
    u0 = np.zeros((2, 2, n))
    u0[1] = rng.normal(0, 0.05, size=(2, n))
    batch.run_feedforward(u0)
    nxt = batch.step(gains).feedforward_v
    diff = (nxt[1] - nxt[0]).ravel()
    predicted = model.coupled_operator().matvec(u0[1].ravel())
    np.testing.assert_allclose(diff, predicted, atol=1e-10)


def test_lifted_pdilc_is_the_linearisation_of_the_simulation():
    """PDILC's y error y_ref(x_j) - y_j couples to the master: M has the cross term -L_y (dy/dx) G_x.

    The analysis linearises about the reference (dy/dx at x_d: exact at the converged trial);
    here it is linearised about the PID-only trial, so the slope is taken at that trial's x.
    """
    c = SMALL["parabola"]
    n = c.n_samples
    q = QFilter("butter", 0.5)
    gains = dict(kp_x=0.3, ki_x=0.0, kd_x=0.0, kp_y=0.3, ki_y=0.0, kd_y=0.0)
    model = LiftedModel(STAGE, c, "pdilc", gains, q, lead=1)
    batch = ILCBatch(STAGE, "pdilc", c, 2, q, lead=1)
    base = batch.reset()
    model.learning.slope = np.asarray(c.dydx_ref(base.measured_mm[0, 0]))
    delta = np.zeros((2, 2, n))
    delta[1] = 1e-4 * np.random.default_rng(1).normal(size=(2, n))
    batch.run_feedforward(delta)
    nxt = batch.step(gains).feedforward_v
    diff = (nxt[1] - nxt[0]).ravel()
    predicted = model.coupled_operator().matvec(delta[1].ravel())
    assert np.linalg.norm(diff - predicted) < 1e-6 * np.linalg.norm(diff)
    # without the cross term the prediction is visibly worse
    model.learning.slope = np.zeros(n)
    assert np.linalg.norm(diff - model.coupled_operator().matvec(delta[1].ravel())) > 1e-2 * np.linalg.norm(diff)


def test_sigma_full_size_against_dense_once():
    c = make_contour("sector")
    model = LiftedModel(STAGE, c, "pdilc", _gains("sector", "pdilc"), QFilter(), lead=1)
    op = model.axis_operator(0)
    n = c.n_samples
    dense = op.matmat(np.eye(n))
    sm = model.sigma_max()
    assert sm.x == pytest.approx(np.linalg.norm(dense, 2), abs=1e-6)
    assert 0.95 < sm.x < 1.0  # the paper's gains converge monotonically per axis with the default Q


def test_frequency_check_paper_gains():
    c = make_contour("sector")
    no_q = frequency_check(STAGE, "pdilc", _gains("sector", "pdilc"), QFilter("none"), 1, c)
    # PAPER-NOTES D7 estimates |1 - alpha G| > 1 from roughly 0.5-0.7 Hz upwards
    assert 0.4 < no_q.first_exceed_hz("y") < 0.8
    assert 0.5 < no_q.first_exceed_hz("x") < 0.8
    with_q = frequency_check(STAGE, "pdilc", _gains("sector", "pdilc"), QFilter(), 1, c)
    assert with_q.first_exceed_hz("x") is None and with_q.first_exceed_hz("y") is None
