"""Stage model: ZOH, PID, closed loop, nonlinear path, user plants, perturbation."""

import control
import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from pdilc_gym.stage import PAPER_PLANT_X, PAPER_PLANT_Y, PIDGains, Stage, StageConfig, pid_polynomials

TS = 0.005
N = 800


def _zoh_expm(num, den, ts, n):
    """Independent ZOH: discrete Markov parameters from expm of the augmented matrix."""
    a, b, c, d = scipy.signal.tf2ss(num, den)
    k = a.shape[0]
    aug = np.zeros((k + 1, k + 1))
    aug[:k, :k] = a
    aug[:k, k:] = b
    e = scipy.linalg.expm(aug * ts)
    ad, bd = e[:k, :k], e[:k, k]
    h = np.zeros(n)
    x = bd.copy()
    for i in range(1, n):
        h[i] = (c @ x).item()
        x = ad @ x
    return h


@pytest.mark.parametrize("axis,plant", [(0, PAPER_PLANT_X), (1, PAPER_PLANT_Y)])
def test_zoh_matches_expm(axis, plant):
    stage = Stage()
    model = stage.axes[axis]
    imp = np.zeros(N)
    imp[0] = 1.0
    h = scipy.signal.lfilter(model.plant_b, model.plant_a, imp)
    np.testing.assert_allclose(h, _zoh_expm(*plant, TS, N), rtol=1e-9, atol=1e-13)
    # non-minimum phase: the first Markov parameter is negative (the step response starts the wrong way)
    assert h[0] == 0.0 and h[1] < 0


def test_pid_step_response_analytic():
    g = PIDGains(3.0, 0.8, 0.05)
    b, a = pid_polynomials(g, TS)
    k = np.arange(50)
    u = scipy.signal.lfilter(b, a, np.ones(50))
    expected = g.kp + g.ki * TS * (k + 1) + np.where(k == 0, g.kd / TS, 0.0)
    np.testing.assert_allclose(u, expected, rtol=1e-12)


def _control_closed_loops(plant, pid, ts):
    p = control.c2d(control.tf(*plant), ts, "zoh")
    b, a = pid_polynomials(pid, ts)
    c = control.tf(b, [1.0, -1.0, 0.0], ts)  # (b0 z^2 + b1 z + b2) / (z^2 - z)
    t_ff = control.feedback(p, c)
    t_ref = control.feedback(p * c, 1)
    return t_ref, t_ff


@pytest.mark.parametrize("axis", [0, 1])
def test_closed_loop_matches_forced_response(axis):
    stage = Stage()
    plant = (PAPER_PLANT_X, PAPER_PLANT_Y)[axis]
    t = np.arange(N) * TS
    rng = np.random.default_rng(3)
    ref_dev = 2.0 * (1 - np.cos(2 * np.pi * 0.4 * t)) + 0.3 * t
    u_ff = 0.2 * rng.normal(size=N)
    t_ref, t_ff = _control_closed_loops(plant, PIDGains(), TS)
    y_expected = control.forced_response(t_ref, T=t, U=ref_dev).outputs + control.forced_response(t_ff, T=t, U=u_ff).outputs
    ref = np.zeros((1, 2, N))
    uu = np.zeros((1, 2, N))
    ref[0, axis] = 5.0 + ref_dev  # absolute coordinates: starts at rest at 5 mm
    ref[0, 1 - axis] = -3.0
    uu[0, axis] = u_ff
    res = stage.simulate(ref, uu)
    np.testing.assert_allclose(res.position_mm[0, axis] - 5.0, y_expected, atol=1e-9)
    np.testing.assert_allclose(res.position_mm[0, 1 - axis], -3.0, atol=1e-12)  # other axis stays at rest


def _inputs(batch=2, n=N, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * TS
    ref = np.stack([10 * np.sin(0.7 * t) - 4.0, 6 * (1 - np.cos(0.5 * t)) + 2.0])[None].repeat(batch, 0)
    u = 0.3 * rng.normal(size=(batch, 2, n))
    return ref, u


def test_nonlinear_path_reduces_to_linear():
    ref, u = _inputs()
    lin = Stage().simulate(ref, u)
    nl = Stage(StageConfig(saturation_v=1e9)).simulate(ref, u)  # forces the compiled loop, inactive limit
    np.testing.assert_allclose(nl.position_mm, lin.position_mm, atol=1e-7)
    assert nl.voltage_v is not None


def test_quantisation_noise_and_saturation():
    ref, u = _inputs()
    res = Stage(StageConfig(encoder_resolution_um=0.5)).simulate(ref, u)
    steps = res.measured_mm / 0.5e-3
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    assert np.abs(res.measured_mm - res.position_mm).max() <= 0.25e-3 + 1e-9
    noisy = Stage(StageConfig(noise_std_um=2.0)).simulate(ref, u, rng=np.random.default_rng(1))
    assert np.std(noisy.measured_mm - noisy.position_mm) == pytest.approx(2e-3, rel=0.05)
    with pytest.raises(ValueError, match="Generator"):
        Stage(StageConfig(noise_std_um=2.0)).simulate(ref, u)
    sat = Stage(StageConfig(saturation_v=3.0)).simulate(ref, 10 * u)
    assert np.abs(sat.voltage_v).max() <= 3.0 + 1e-12
    assert np.abs(sat.voltage_v).max() == pytest.approx(3.0)


def test_start_at_rest_has_zero_error_at_first_sample():
    ref, u = _inputs()
    res = Stage().simulate(ref, np.zeros_like(u))
    np.testing.assert_allclose(res.position_mm[:, :, 0], ref[:, :, 0], atol=1e-12)


def test_user_plants_python_control():
    default = Stage()
    cont = Stage(StageConfig(plant_x=control.tf(*PAPER_PLANT_X), plant_y=control.ss(control.tf(*PAPER_PLANT_Y))))
    disc = Stage(StageConfig(plant_x=control.c2d(control.tf(*PAPER_PLANT_X), TS, "zoh")))
    for s in (cont, disc):
        np.testing.assert_allclose(s.axes[0].markov_ff(300), default.axes[0].markov_ff(300), rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(cont.axes[1].markov_ff(300), default.axes[1].markov_ff(300), rtol=1e-8, atol=1e-14)
    with pytest.raises(ValueError, match="dt=0.01"):
        Stage(StageConfig(plant_x=control.c2d(control.tf(*PAPER_PLANT_X), 0.01, "zoh")))
    with pytest.raises(TypeError, match="plant_x"):
        Stage(StageConfig(plant_x="not a plant"))


def test_unstable_closed_loop_refused_with_poles():
    with pytest.raises(ValueError, match=r"unstable: poles \["):
        Stage(StageConfig(pid_x=PIDGains(-30.0, 0.0, 0.0)))


def test_config_validation():
    with pytest.raises(ValueError, match="ts_s"):
        StageConfig(ts_s=0)
    with pytest.raises(ValueError, match="plant_perturbation"):
        StageConfig(plant_perturbation=1.5)
    with pytest.raises(ValueError, match="saturation_v"):
        StageConfig(saturation_v=-1)
    with pytest.raises(TypeError, match="unknown StageConfig"):
        StageConfig().replace(bogus=1)


def test_plant_perturbation_draws():
    stage = Stage(StageConfig(plant_perturbation=0.2))
    a = stage.draw_plant(np.random.default_rng(5))
    b = stage.draw_plant(np.random.default_rng(5))
    c = stage.draw_plant(np.random.default_rng(6))
    np.testing.assert_array_equal(a.axes[0].ff_b, b.axes[0].ff_b)
    assert not np.allclose(a.axes[0].ff_b, c.axes[0].ff_b)
    nominal_dc = stage.axes[0].dc_gain_mm_per_v
    for seed in range(20):
        dc = stage.draw_plant(np.random.default_rng(seed)).axes[0].dc_gain_mm_per_v
        assert 0.8 * nominal_dc - 1e-9 <= dc <= 1.2 * nominal_dc + 1e-9
    plain = Stage()
    assert plain.draw_plant(None) is plain.nominal  # spread 0: the nominal plant, no rng needed
    ref, u = _inputs(batch=2)
    res = stage.simulate(ref, u, plants=[a, c])
    single = stage.simulate(ref[:1], u[:1], plants=[a])
    np.testing.assert_allclose(res.position_mm[0], single.position_mm[0], atol=1e-12)


def test_non_finite_inputs_are_refused():
    ref, u = _inputs()
    stage = Stage()
    for bad in (np.nan, np.inf, -np.inf):
        uu = u.copy()
        uu[0, 1, 17] = bad
        with pytest.raises(ValueError, match="feedforward_v contains non-finite values"):
            stage.simulate(ref, uu)
        rr = ref.copy()
        rr[1, 0, 3] = bad
        with pytest.raises(ValueError, match="reference_mm contains non-finite values"):
            stage.simulate(rr, u)
    with np.errstate(all="raise"):  # the linear and the nonlinear paths raise no floating-point warning
        Stage().simulate(ref, u)
        Stage(StageConfig(encoder_resolution_um=0.5, saturation_v=5.0, noise_std_um=0.3)).simulate(
            ref, u, rng=np.random.default_rng(0))


# real poles (the paper's), complex poles, complex zeros of a third-order plant, one and two integrators,
# a first-order lag
_DRAW_PLANTS = [(PAPER_PLANT_X[0], PAPER_PLANT_X[1]), ([2.0], [1.0, 0.4, 25.0]), ([1.0, 3.0, 2.5], [1.0, 1.2, 30.0, 12.0]),
                ([3.0], [1.0, 2.0, 0.0]), ([5.0], [1.0, 0.0, 0.0]), ([4.0], [1.0, 7.0])]


def _scipy_perturbation(num, den, spread, rng):
    """The plant draw's perturbation with scipy's and numpy's own functions (tf2zpk, np.isclose, zpk2tf,
    np.polyval): the reference of the package's copy of their operations."""
    zeros, poles, gain = scipy.signal.tf2zpk(num, den)
    new_poles, done = poles.astype(complex).copy(), np.zeros(poles.size, dtype=bool)
    for i, p in enumerate(poles):
        if done[i]:
            continue
        new_poles[i] = p * (1.0 + rng.uniform(-spread, spread))
        done[i] = True
        if abs(p.imag) > 0:
            j = next(k for k in range(i + 1, poles.size) if not done[k] and np.isclose(poles[k], np.conj(p)))
            new_poles[j], done[j] = np.conj(new_poles[i]), True
    gain_factor = 1.0 + rng.uniform(-spread, spread)
    new_num, new_den = (np.real(np.atleast_1d(v)) for v in scipy.signal.zpk2tf(zeros, new_poles, 1.0))
    dc_old = np.polyval(num, 0.0) / np.polyval(den, 0.0) if np.polyval(den, 0.0) != 0 else None
    dc_new = np.polyval(new_num, 0.0) / np.polyval(new_den, 0.0) if np.polyval(new_den, 0.0) != 0 else None
    scale = gain * gain_factor if dc_old is None or dc_new is None or dc_new == 0 else dc_old * gain_factor / dc_new
    return new_num * scale, new_den


@pytest.mark.parametrize("num,den", _DRAW_PLANTS)
def test_plant_draw_takes_scipys_operations(num, den):
    """The plant draw's own perturbation and ZOH take scipy's operations: bit for bit
    :func:`_scipy_perturbation` (tf2zpk, zpk2tf, np.isclose, np.polyval) from the same generator, and
    ``scipy.signal.cont2discrete(..., method="zoh")``, on plants of every kind of pole and zero, +-30 %."""
    from pdilc_gym import _plant_forms

    num, den = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    ours, theirs = np.random.default_rng(11), np.random.default_rng(11)
    for _ in range(40):
        pn, pd = _plant_forms._perturb_continuous(num, den, 0.3, ours)
        ref_n, ref_d = _scipy_perturbation(num, den, 0.3, theirs)
        np.testing.assert_array_equal(pn, ref_n)
        np.testing.assert_array_equal(pd, ref_d)
        b, a = _plant_forms._zoh(pn, pd, TS)
        bd, ad, _ = scipy.signal.cont2discrete((pn, pd), TS, method="zoh")
        bd, ad = np.atleast_1d(np.squeeze(bd)), np.atleast_1d(np.squeeze(ad))
        bd = np.concatenate([np.zeros(ad.size - bd.size), bd])
        bd[0] = 0.0 if abs(bd[0]) < 1e-14 * max(1.0, np.abs(bd).max()) else bd[0]
        np.testing.assert_array_equal(b, bd / ad[0])
        np.testing.assert_array_equal(a, ad / ad[0])
    assert not (np.array_equal(pd, den) and np.array_equal(pn, num))  # perturbed (a double integrator: its gain)


def test_own_tf2ss_is_scipys_bit_for_bit():
    """``_plant_forms._tf2ss`` (the plant draw's and the nonlinear loop's) equals ``scipy.signal.tf2ss`` bit for
    bit: random polynomials of every order and leading coefficient, proper and strictly proper, leading
    zeros in either polynomial, and the cases it hands to scipy (a tiny leading numerator coefficient,
    a constant denominator)."""
    import warnings

    from pdilc_gym import _plant_forms

    rng = np.random.default_rng(5)
    cases = [(np.array([1e-15, 2.0, 3.0]), np.array([1.0, 2.0, 5.0])), (np.array([2.0]), np.array([4.0])),
             (np.array([0.0, 0.0, 1.0]), np.array([0.0, 2.0, 3.0, 1.0])), (np.array([-0.0, 3.0]), np.array([1.0, -0.0]))]
    for _ in range(300):
        k = int(rng.integers(2, 7))
        den = rng.normal(size=k) * 10.0 ** rng.uniform(-3, 3, size=k)
        num = rng.normal(size=int(rng.integers(1, k + 1))) * 10.0 ** rng.uniform(-3, 3)
        cases.append((num, den))
    for num, den in cases:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", scipy.signal.BadCoefficients)
            ours, theirs = _plant_forms._tf2ss(num, den), scipy.signal.tf2ss(num, den)
        for x, y in zip(ours, theirs, strict=True):
            assert x.shape == y.shape and x.dtype == y.dtype
            np.testing.assert_array_equal(x.view(np.uint64), y.view(np.uint64))  # the sign of zero too


def test_sensor_step_and_noise_are_bounded_by_the_stroke():
    """A noise std of 1e200 µm overflowed the trial: inf and NaN in the env's info, a scorer record 'ok' with
    null RMS. At most the stroke (50 mm) is accepted, and there every metric is finite."""
    import gymnasium as gym

    for name in ("noise_std_um", "encoder_resolution_um"):
        for bad in (5e4 * (1 + 1e-12), 1e200, 1e308):
            with pytest.raises(ValueError, match=rf"{name} must be from 0 to 50000 µm \(the stage's stroke, 50 mm\)"):
                StageConfig(**{name: bad})
            with pytest.raises(ValueError, match=name):
                gym.make("PDILCStage-v0", **{name: bad})
    env = gym.make("PDILCStage-v0", contour="sector", noise_std_um=5e4, encoder_resolution_um=5e4, max_trials=2)
    _, info = env.reset(seed=0)
    _, reward, *_, info = env.step(env.action_space.sample())
    assert np.isfinite(reward) and np.isfinite([info["contour_rms_um"], *info["axis_rms_um"], info["max_contour_error_um"]]).all()


def test_an_unstable_loop_at_a_long_sample_time_names_the_sample_time():
    """StageConfig(ts_s=1.0) alone makes the paper's PID loop unstable; the error named only the gains and the
    plant (a new-user trial)."""
    with pytest.raises(ValueError, match=r"axis x .* is unstable: .*choose other PID gains, another plant or a "
                                         r"shorter sample time \(ts_s = 1.0 s\)"):
        Stage(StageConfig(ts_s=1.0))
