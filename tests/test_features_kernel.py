"""The compiled observation features (pdilc_gym._kernels_features) equal the numpy path bit for bit."""

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import scipy.fft

import pdilc_gym  # noqa: F401  (registers the ids)
from pdilc_gym import _kernels_features as kf
from pdilc_gym._kernels_features import _pairwise, _segment_sums
from pdilc_gym.envs.features import RATIO_FLOOR, FeatureMaker

LENGTHS = (1, 2, 7, 8, 9, 15, 16, 17, 127, 128, 129, 130, 255, 256, 257, 1000, 2800, 2801, 5602, 20000)


def _spread(rng, shape):
    """Positive values over many decades: summation order shows in the last bits."""
    return rng.normal(size=shape) ** 2 * 10.0 ** rng.uniform(-9, 3, size=shape)


@pytest.mark.parametrize("n", LENGTHS)
def test_pairwise_is_numpys_sum(n):
    rng = np.random.default_rng(n)
    for _ in range(5):
        x = _spread(rng, n)
        assert _pairwise(x, 0, n) == np.add.reduce(x)
        lo = int(rng.integers(0, n))
        assert _pairwise(x, lo, n - lo) == np.add.reduce(x[lo:])
    zeros = -np.zeros(n)  # the sign of a zero sum: np.add.reduce is +0.0 plus the pairwise sum (from -0.0)
    assert np.signbit(_pairwise(zeros, 0, n)) and not np.signbit(0.0 + _pairwise(zeros, 0, n))
    assert not np.signbit(np.add.reduce(zeros))


@pytest.mark.parametrize("n", LENGTHS[3:])
def test_segment_sums_are_numpys_reduceat(n):
    rng = np.random.default_rng(100 + n)
    for cuts in (1, 2, 5, 8):
        x = _spread(rng, n)
        inner = np.sort(rng.choice(np.arange(1, n), size=min(cuts, n) - 1, replace=False))
        starts = np.concatenate([[0], inner]).astype(np.int64)
        out = np.empty(starts.size)
        _segment_sums(x, starts, out)
        np.testing.assert_array_equal(out, np.add.reduceat(x, starts))


def _metrics(rng, batch, n):
    return SimpleNamespace(contour_error_mm=_spread(rng, (batch, n)) ** 0.5 * 1e-3,
                           learning_error_mm=rng.normal(size=(batch, 2, n)) * 10.0 ** rng.uniform(-6, -1, (batch, 1, 1)))


def _inputs(rng, k, n_actions):
    rms0 = 10.0 ** rng.uniform(-1, 3, k)
    rms = rms0 * 10.0 ** rng.uniform(-3, 1.5, k)
    return dict(trial_fraction=rng.integers(0, 21, k) / 20, rms=rms, prev_rms=rms * 10.0 ** rng.uniform(-1, 1, k),
                axis=10.0 ** rng.uniform(-1, 3, (k, 2)), peak=rms * 3, rms0=rms0, axis0=10.0 ** rng.uniform(-1, 3, (k, 2)),
                peak0=rms0 * 3, last_action=rng.uniform(-1, 1, (k, n_actions)).astype(np.float32))


def _both(fm, metrics, idx, inputs):
    args = (metrics, idx, inputs["trial_fraction"], inputs["rms"], inputs["prev_rms"], inputs["axis"], inputs["peak"],
            inputs["rms0"], inputs["axis0"], inputs["peak0"], inputs["last_action"])
    ref, fast = fm.compute(*args), fm.compute(*args, compiled=True)
    assert fast.dtype == np.float32 and fast.shape == ref.shape
    np.testing.assert_array_equal(fast.view(np.uint32), ref.view(np.uint32))  # bit for bit, the sign of zero too
    return ref


@pytest.mark.parametrize("n", [16, 100, 999, 2800, 2801])
@pytest.mark.parametrize("scales", [(False, False), (True, False), (True, True)])
def test_compiled_features_equal_numpy(n, scales):
    rng = np.random.default_rng(n)
    fm = FeatureMaker(n, 0.005, ("kp_x", "ki_x", "lead"), observe_scale=scales[0], observe_axis_scale=scales[1])
    batch = 9
    metrics = _metrics(rng, batch, n)
    for idx in (np.arange(batch), np.array([0]), np.array([7, 2, 5]), np.array([8])):  # every row, a few, unordered
        for _ in range(3):
            _both(fm, metrics, idx, _inputs(rng, idx.size, 3))


def test_ratios_and_band_energies_are_numpys_float64_numbers():
    """Before the float32 cast: the log arguments and the band energies are numpy's, bit for bit (the float32
    observation alone would hide a difference below its precision)."""
    rng = np.random.default_rng(8)
    n, batch = 2800, 6
    fm = FeatureMaker(n, 0.005, ("kp_x",), observe_scale=True, observe_axis_scale=True)
    metrics = _metrics(rng, batch, n)
    idx = np.array([4, 1, 5], dtype=np.int64)
    x = _inputs(rng, idx.size, 1)
    parts = scipy.fft.rfft(metrics.learning_error_mm[idx], axis=-1).view(np.float64)
    logs, energy = np.empty((idx.size, 16)), np.empty((idx.size, 5))
    kf.ratios(idx, metrics.contour_error_mm, parts, fm._chunk_starts, fm._chunk_counts, fm._float_band_starts,
              x["rms"], x["prev_rms"], x["axis"], x["peak"], x["rms0"], x["axis0"], x["peak0"], True, True, RATIO_FLOOR,
              logs, energy)
    sq = parts * parts
    np.testing.assert_array_equal(energy, np.add.reduceat(sq[:, 0] + sq[:, 1], fm._float_band_starts, axis=1))
    ce = metrics.contour_error_mm[idx]
    profile = 1e3 * np.sqrt(np.add.reduceat(ce * ce, fm._chunk_starts, axis=1) / fm._chunk_counts)
    expected = np.column_stack([x["rms"] / x["rms0"], x["prev_rms"] / x["rms"], x["axis"] / x["axis0"],
                                x["peak"] / x["peak0"], profile / x["rms0"][:, None], x["rms0"], x["axis0"]])
    np.testing.assert_array_equal(logs, np.maximum(expected, RATIO_FLOOR))


def test_compiled_features_equal_numpy_at_the_edges():
    """Diverged and degenerate members: NaN, inf and zero RMS, a zero or non-finite learning error."""
    rng = np.random.default_rng(3)
    n, k = 400, 8
    fm = FeatureMaker(n, 0.005, ("kp_x", "kd_y"), observe_scale=True, observe_axis_scale=True)
    metrics = _metrics(rng, k, n)
    metrics.learning_error_mm[1] = 0.0  # no energy: 0 / 0 shares
    metrics.learning_error_mm[2, 0, 5] = np.inf
    metrics.learning_error_mm[3, 1, 9] = np.nan
    metrics.contour_error_mm[4, 17] = np.nan
    metrics.contour_error_mm[5] = 0.0  # every profile chunk at the floor
    metrics.contour_error_mm[6, 3] = 1e200  # squares overflow
    inputs = _inputs(rng, k, 2)
    inputs["rms"][[0, 1]] = [np.nan, 0.0]  # a diverged trial; a zero RMS (prev / rms = inf)
    inputs["prev_rms"][1] = 0.0  # 0 / 0
    inputs["axis"][2] = [np.inf, 0.0]
    inputs["peak"][3] = np.nan
    inputs["rms0"][7] = 1e-300  # ratios overflow to inf
    inputs["last_action"][0] = [-0.0, 1.0]
    obs = _both(fm, metrics, np.arange(k), inputs)
    assert np.isfinite(obs).all()
    assert obs[0, 1] == 25.0 and obs[1, 6:11].tolist() == [0.0] * 5  # NaN reads as the worst value


def test_a_band_without_bins_has_no_energy():
    """Short trials (here 100 samples at 5 ms: bins 2 Hz apart) leave bands without rfft bins: their share is 0,
    the shares still sum to 1 (reduceat alone would repeat the next bin's energy in each empty band)."""
    rng = np.random.default_rng(1)
    n = 100
    fm = FeatureMaker(n, 0.005, ("kp_x",))
    assert fm._empty_bands.tolist() == [1, 2]  # 0.1-0.3 and 0.3-1 Hz
    obs = _both(fm, _metrics(rng, 3, n), np.arange(3), _inputs(rng, 3, 1))
    shares = obs[:, 6:11].astype(float)
    assert (shares[:, [1, 2]] == 0).all() and (shares[:, [0, 3, 4]] > 0).all()
    np.testing.assert_allclose(shares.sum(axis=1), 1.0, rtol=1e-6)
    assert FeatureMaker(2800, 0.005, ("kp_x",))._empty_bands.size == 0


def test_every_env_observation_is_the_same_on_both_paths(monkeypatch):
    """The single env, the vector env through autoresets (a reset of some members: a fancy index) and the
    one-shot env build their observations on the compiled path; each equals the numpy path's bits."""
    calls = []
    compute = FeatureMaker.compute

    def checked(self, *args, compiled=False):
        ref = compute(self, *args)
        if compiled:
            calls.append(args[1].size)
            np.testing.assert_array_equal(compute(self, *args, compiled=True).view(np.uint32), ref.view(np.uint32))
        return ref

    monkeypatch.setattr(FeatureMaker, "compute", checked)
    env = gym.make("PDILCBench-v2", max_trials=3)
    env.reset(seed=1)
    env.action_space.seed(1)
    for _ in range(7):
        if any(env.step(env.action_space.sample())[2:4]):
            env.reset()
    venv = gym.make_vec("PDILCBench-v2", num_envs=4, max_trials=2)
    venv.reset(seed=2)
    venv.action_space.seed(2)
    for _ in range(6):
        venv.step(venv.action_space.sample())
    gym.make("PDILCGainTuning-v0").reset(seed=0)
    assert 1 in calls and 4 in calls and any(0 < k < 4 for k in calls), calls


def test_compiled_features_refuse_inputs_of_the_wrong_shape():
    rng = np.random.default_rng(0)
    fm = FeatureMaker(200, 0.005, ("kp_x",))
    x = _inputs(rng, 2, 1)
    args = [_metrics(rng, 3, 200), np.array([0, 2]), x["trial_fraction"], x["rms"], x["prev_rms"], x["axis"], x["peak"],
            x["rms0"], x["axis0"], x["peak0"], x["last_action"]]
    fm.compute(*args, compiled=True)
    for pos, bad in ((0, _metrics(rng, 3, 300)), (3, x["rms"][:1]), (5, x["axis"][:, :1]), (10, x["last_action"][:1])):
        with pytest.raises(ValueError, match="features of 2 members"):
            fm.compute(*args[:pos], bad, *args[pos + 1:], compiled=True)


def test_env_observations_use_the_compiled_path_and_match():
    """An env on the compiled backend builds its observations with the compiled features; the numpy
    features of the same trial are the same bits."""
    env = gym.make("PDILCBench-v2")
    obs, _ = env.reset(seed=2)
    episodes = env.unwrapped._episodes
    assert episodes.ilc.backend == "numba"
    for _ in range(3):
        obs, *_ = env.step(env.action_space.sample())
    m, idx = episodes.ilc.last, np.arange(1)
    rms, axis, peak = m.scalar_metrics()
    args = (m, idx, episodes.trial / episodes.config.max_trials, rms, np.array([episodes.history[0][-2]]), axis, peak,
            episodes.rms0, episodes.axis0, episodes.peak0, episodes.last_action)
    np.testing.assert_array_equal(episodes.features.compute(*args), obs[None])
    np.testing.assert_array_equal(episodes.features.compute(*args, compiled=True), obs[None])


def _numpy_to_params(m, actions):
    """ActionMap.to_params written out in numpy (its code before the compiled pass)."""
    from pdilc_gym.envs.features import Q_CUTOFF_GRID_HZ, _cutoff_action

    a = np.asarray(actions)
    single = a.dtype == np.float32
    a = np.asarray(a, dtype=np.float64)
    a = np.minimum(np.maximum(a, -1.0), 1.0)
    if not single:
        with np.errstate(under="ignore"):
            a = a.astype(np.float32).astype(np.float64)
    ng = len(m.gain_names)
    gains = np.round(m.hi * (a[:, :ng] + 1.0) / 2.0, 12)
    eff = a.astype(np.float32)
    if not m.with_filter:
        return gains, None, None, eff
    k = np.rint((a[:, ng] + 1.0) / 2.0 * (Q_CUTOFF_GRID_HZ.size - 1)).astype(int)
    lead = np.rint((a[:, ng + 1] + 1.0) / 2.0 * m.max_lead).astype(np.int64)
    eff[:, ng] = _cutoff_action(k)
    eff[:, ng + 1] = m._lead_action(lead)
    return gains, Q_CUTOFF_GRID_HZ[k], lead, eff


@pytest.mark.parametrize("law, action_set", [("pdilc", "gains"), ("pdilc", "gains+filter"), ("ccilc", "gains+filter")])
def test_compiled_action_mapping_equals_numpy(law, action_set):
    from pdilc_gym.envs.features import Q_CUTOFF_GRID_HZ, ActionMap

    m = ActionMap(law, action_set, max_lead=300)
    rng = np.random.default_rng(11)
    grid_half = 2.0 * (np.arange(Q_CUTOFF_GRID_HZ.size - 1) + 0.5) / (Q_CUTOFF_GRID_HZ.size - 1) - 1.0  # rint ties
    lead_half = 2.0 * (np.arange(300) + 0.5) / 300 - 1.0
    for dtype in (np.float32, np.float64, np.int64, np.bool_):
        for _ in range(20):
            a = rng.uniform(-1.3, 1.3, (int(rng.integers(1, 65)), m.dim))
            huge, tiny = {np.float64: (1e300, 1e-320), np.float32: (3e38, 1e-45)}.get(dtype, (1.0, 0.0))  # in range
            a[rng.random(a.shape) < 0.05] = rng.choice([huge, -huge, tiny, -0.0, 1.0, -1.0])
            if m.with_filter:
                a[::3, -2] = rng.choice(grid_half, a[::3].shape[0])
                a[1::3, -1] = rng.choice(lead_half, a[1::3].shape[0])
            a = a.astype(dtype) if dtype is not np.bool_ else a > 0
            if dtype is np.int64:
                a[0, 0] = 2**62
            got, want = m.to_params(a), _numpy_to_params(m, a)
            for g, w in zip(got, want, strict=True):
                if w is None:
                    assert g is None
                else:
                    np.testing.assert_array_equal(g, w, strict=True)


def test_non_finite_actions_are_refused_before_the_step():
    env = gym.make("PDILCStage-v0", action_set="gains+filter", max_trials=3)
    env.reset(seed=0)
    for bad in (np.nan, np.inf, -np.inf):
        for j in (0, 5, 7):
            a = np.zeros(8, dtype=np.float32)
            a[j] = bad
            with pytest.raises(ValueError, match="actions must be finite"):
                env.step(a)
    assert env.unwrapped._episodes.trial[0] == 0  # nothing ran
    assert env.step(np.zeros(8, dtype=np.float32))[4]["trial"] == 1
