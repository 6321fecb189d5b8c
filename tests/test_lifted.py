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


@pytest.mark.parametrize("law", ["pdilc", "ccilc", "tdilc"])
@pytest.mark.parametrize("q", [QFilter("none"), QFilter("paper-eq17"), QFilter("paper-eq17-dc")])
def test_causal_q_spectral_radius_is_exact_from_the_diagonal_blocks(law, q):
    """With a causal Q every N x N block of the dense M is lower triangular, so its eigenvalues are those of
    the N 2 x 2 matrices of diagonal entries: the value the library returns (it was ARPACK's, NaN on the
    sector without a low-pass Q)."""
    c = SMALL["sector"]
    n = c.n_samples
    model = LiftedModel(STAGE, c, law, _gains("sector", law), q, lead=1)
    dense = model.dense_coupled()
    for rows, cols in ((slice(0, n), slice(0, n)), (slice(0, n), slice(n, None)), (slice(n, None), slice(0, n)),
                       (slice(n, None), slice(n, None))):
        assert np.abs(np.triu(dense[rows, cols], 1)).max() <= 1e-12 * np.abs(dense).max()
    k = np.arange(n)
    blocks = np.stack([np.stack([dense[k, k], dense[k, n + k]], -1), np.stack([dense[n + k, k], dense[n + k, n + k]], -1)], 1)
    rho, method = model.spectral_radius_and_method()
    assert method == "exact (block-triangular)"
    assert rho == pytest.approx(np.abs(np.linalg.eigvals(blocks)).max(), rel=1e-12)


def test_spectral_radius_that_does_not_converge_raises_and_sigma_max_reports_none(monkeypatch):
    import scipy.sparse.linalg as sla

    def no_convergence(*args, **kwargs):
        raise sla.ArpackNoConvergence("no convergence", np.zeros(0), np.zeros((0, 0)))

    monkeypatch.setattr(sla, "eigs", no_convergence)
    c = make_contour("sector", duration_s=3.5)  # 2N = 1400: ARPACK's size
    model = LiftedModel(STAGE, c, "tdilc", _gains("sector", "tdilc"), QFilter("butter", 0.5), lead=1)
    with pytest.raises(RuntimeError, match=r"did not converge in ARPACK's 3000 iterations.*sigma_max .* is available"):
        model.spectral_radius()
    sm = model.sigma_max()
    assert sm.spectral_radius is None and np.isfinite(sm.coupled) and sm.as_dict()["spectral_radius"] is None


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
    for n_freq in (0, 1, 2.5, True):  # 0 gave an empty grid on which every check passed (a new-user trial)
        with pytest.raises(ValueError, match="n_freq must be an integer of at least 2"):
            frequency_check(STAGE, "pdilc", _gains("sector", "pdilc"), QFilter("none"), 1, c, n_freq=n_freq)


@pytest.mark.parametrize("lead", [0, 40, 100])
@pytest.mark.parametrize("law", ["pdilc", "ccilc", "tdilc"])
def test_sigma_with_lead_matches_dense_svd_and_textbook_blocks(law, lead):
    """Lead is first-class in the analysis: sigma_max at leads 0..100 against dense SVD at N = 300."""
    c = SMALL["sector"]
    n = c.n_samples
    q = QFilter("butter", 2.0)
    gains = dict(_gains("sector", law), kp_x=3.0, kp_y=3.0)
    model = LiftedModel(STAGE, c, law, gains, q, lead=lead)
    dense = model.dense_coupled()
    sm = model.sigma_max()
    assert sm.lead == lead
    assert sm.x == pytest.approx(np.linalg.norm(dense[:n, :n], 2), rel=1e-8)
    assert sm.y == pytest.approx(np.linalg.norm(dense[n:, n:], 2), rel=1e-8)
    assert sm.coupled == pytest.approx(np.linalg.norm(dense, 2), rel=1e-8)
    # the x block from textbook matrices: Q (I - alpha S_lead G - beta S_(lead-1) G), S clamped shifts
    g = toeplitz_lower(STAGE.axes[0].markov_ff(n))
    shift = lambda k: np.eye(n)[np.clip(np.arange(n) + k, 0, n - 1)]  # noqa: E731
    kp, ki, kd = gains["kp_x"], gains["ki_x"], gains["kd_x"]
    alpha, beta = kp + ki * 0.005 / 2 + kd / 0.005, ki * 0.005 / 2 - kd / 0.005
    qd = q.operator(n, 0.005).dense()
    mx = qd @ (np.eye(n) - alpha * shift(lead) @ g - beta * shift(lead - 1) @ g)
    if law != "ccilc":  # CCILC's contour term also acts on the x block
        np.testing.assert_allclose(dense[:n, :n], mx, atol=1e-12)


def test_lead_is_checked_in_the_analysis():
    c = SMALL["sector"]
    LiftedModel(STAGE, c, "tdilc", _gains("sector", "tdilc"), lead=c.n_samples - 1)
    with pytest.raises(ValueError, match="N - 1 = 299"):
        LiftedModel(STAGE, c, "tdilc", _gains("sector", "tdilc"), lead=c.n_samples)
    with pytest.raises(ValueError, match="lead"):
        frequency_check(STAGE, "tdilc", _gains("sector", "tdilc"), lead=-1)


@pytest.mark.parametrize("lead", [0, 1, 100])
def test_frequency_check_with_lead_against_freqz(lead):
    """|Q (1 - L G)| with L(z) = alpha z^lead + beta z^(lead-1), from scipy.signal.freqz independently."""
    import scipy.signal

    gains = dict(kp_x=3.0, ki_x=0.4, kd_x=0.01, kp_y=2.0, ki_y=0.0, kd_y=0.0)
    q = QFilter("butter", 2.0)
    fc = frequency_check(STAGE, "tdilc", gains, q, lead, n_freq=2001)
    w = 2 * np.pi * fc.freq_hz * 0.005
    qb, qa = q.operator(64, 0.005).filter_ba
    qmag = np.abs(scipy.signal.freqz(qb, qa, worN=w)[1]) ** 2  # zero-phase: |Q|^2
    for axis, (kp, ki, kd), mag in ((0, (3.0, 0.4, 0.01), fc.magnitude_x), (1, (2.0, 0.0, 0.0), fc.magnitude_y)):
        model = STAGE.axes[axis]
        gz = scipy.signal.freqz(model.ff_b, model.cl_a, worN=w)[1]
        alpha, beta = kp + ki * 0.005 / 2 + kd / 0.005, ki * 0.005 / 2 - kd / 0.005
        lz = np.exp(1j * w * lead) * (alpha + beta * np.exp(-1j * w))
        np.testing.assert_allclose(mag, qmag * np.abs(1 - lz * gz), rtol=1e-9, atol=1e-12)


def test_norm_optimal_law_has_the_analytic_sigma():
    """Without Q, M = I - (G^T G + w I)^-1 G^T G = w (G^T G + w I)^-1: sigma_max = w / (sigma_min(G)^2 + w)."""
    import scipy.signal

    from pdilc_gym.normopt import NormOptimalLaw

    c = make_contour("sector", duration_s=0.75)  # N = 150
    n = c.n_samples
    weight = 1e-3
    model = LiftedModel(STAGE, c, NormOptimalLaw(STAGE, n, weight=weight), {}, QFilter("none"), lead=1)
    sm = model.sigma_max()
    for axis, got in ((0, sm.x), (1, sm.y)):
        ax = STAGE.axes[axis]
        peak = np.abs(scipy.signal.freqz(ax.ff_b, ax.cl_a, worN=np.linspace(0, np.pi, 4097))[1]).max()
        w = weight * peak**2
        smin = np.linalg.svd(toeplitz_lower(ax.markov_ff(n)), compute_uv=False).min()
        assert got == pytest.approx(w / (smin**2 + w), rel=1e-6)
        # h[0] = 0 (relative degree 1): the first sample is unreachable, sigma_min(G) = 0, sigma_max(M) = 1
        assert smin < 1e-12 and got == pytest.approx(1.0, abs=1e-9)
        dense = model.dense_coupled()[axis * n:(axis + 1) * n, axis * n:(axis + 1) * n]
        sv_g = np.linalg.svd(toeplitz_lower(ax.markov_ff(n)), compute_uv=False)
        # the whole spectrum: sigma_i(M) = w / (sigma_i(G)^2 + w), most of them well below 1
        expected = np.sort(w / (sv_g**2 + w))
        np.testing.assert_allclose(np.sort(np.linalg.svd(dense, compute_uv=False)), expected, rtol=1e-6, atol=1e-9)
        assert expected[0] < 0.01
    assert sm.coupled == pytest.approx(sm.block, rel=1e-8)  # no cross terms


def test_every_operator_runs_on_propack_with_its_start_vector(monkeypatch):
    """PROPACK takes a start vector of the operator's row count: the stacked operator's (2N x N) got one of N,
    was refused, and fell back to ARPACK without a word. Now no call falls back; the dense test above checks
    the values."""
    from pdilc_gym import lifted

    calls = []
    real = lifted.svds

    def spy(op, **kw):
        calls.append((op.shape, kw["solver"], kw["v0"].shape))
        return real(op, **kw)

    monkeypatch.setattr(lifted, "svds", spy)
    c = SMALL["sector"]
    LiftedModel(STAGE, c, "pdilc", _gains("sector", "pdilc"), QFilter("butter", 0.5)).sigma_max()
    n = c.n_samples
    assert [(shape, solver) for shape, solver, _ in calls] == [((n, n), "propack"), ((n, n), "propack"),
                                                               ((2 * n, n), "propack"), ((2 * n, 2 * n), "propack")]
    assert all(v0 == (shape[0],) for shape, _, v0 in calls)


def test_gains_that_overflow_the_operator_are_refused_before_the_solvers():
    with pytest.raises(ValueError, match=r"the lifted operator M overflows for these gains"):
        LiftedModel(STAGE, SMALL["sector"], "tdilc", dict(kp_x=1e300, ki_x=0, kd_x=0, kp_y=3, ki_y=0, kd_y=0)).sigma_max()


def test_a_contour_name_is_taken_as_run_ilc_takes_it():
    """LiftedModel took a Contour only (an AttributeError for a name, which run_ilc takes: a new-user trial)."""
    c = SMALL["sector"]
    g = _gains("sector", "ccilc")
    by_name = LiftedModel(STAGE, "sector", "ccilc", g)
    assert by_name.contour.name == "sector" and by_name.n == make_contour("sector", ts_s=STAGE.ts_s).n_samples
    assert by_name.contour.n_samples != c.n_samples  # (SMALL's contours are short ones)
    with pytest.raises(TypeError, match="contour must be a Contour or a contour name, got int"):
        LiftedModel(STAGE, 3, "ccilc", g)
