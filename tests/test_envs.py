"""The Gymnasium environments: API checkers, determinism, pickling, mapping, episode logic, reproduction."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import pickle
import re
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import pdilc_gym
from pdilc_gym.contours import make_contour
from pdilc_gym.envs import ENV_IDS, register_envs
from pdilc_gym.envs.config import EnvConfig, default_config
from pdilc_gym.envs.features import GAIN_RANGES, Q_CUTOFF_GRID_HZ
from pdilc_gym.envs.stage_env import PDILCStageEnv
from pdilc_gym.ilc import run_ilc
from pdilc_gym.laws import LAWS, PAPER_GAINS, paper_gains
from pdilc_gym.qfilters import DEFAULT_Q_CUTOFF_HZ

REPO = Path(__file__).resolve().parents[1]

#: A short sector (1 s, N = 200) for tests that build many Q operators (one per cutoff).
SHORT = make_contour("sector", duration_s=1.0)
#: Sensor and plant randomness on.
NOISY = dict(noise_std_um=0.2, encoder_resolution_um=0.5, plant_perturbation=0.1)


def _core_allows_long_leads() -> bool:
    """True when the core accepts the action's largest lead (the core bound is being lifted to N - 1)."""
    from pdilc_gym.envs.features import LEAD_MAX_SAMPLES
    from pdilc_gym.ilc import ILCBatch
    from pdilc_gym.stage import Stage

    try:
        ILCBatch(Stage(), "pdilc", "sector", 1, None, LEAD_MAX_SAMPLES)
    except ValueError:
        return False
    return True


CORE_LONG_LEADS = _core_allows_long_leads()
#: For tests whose actions choose leads above the core's current bound (0 to 50 before the core lift).
needs_long_leads = pytest.mark.xfail(
    not CORE_LONG_LEADS, raises=ValueError, strict=False,
    reason="the core refuses leads above 50 samples until its bound is lifted to N - 1 (issue 9)",
)


def assert_same(a, b, path="info"):
    """Recursive exact equality of env outputs (dicts, lists, arrays with dtype, scalars with type)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), f"{path}: keys {list(a)} != {list(b)}"
        for k in a:
            assert_same(a[k], b[k], f"{path}[{k!r}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, f"{path}: {a!r} vs {b!r}"
        if a.dtype == object:
            for k, (x, y) in enumerate(zip(a, b)):
                assert_same(x, y, f"{path}[{k}]")
        else:
            np.testing.assert_array_equal(a, b, err_msg=path)
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), f"{path}: {a!r} vs {b!r}"
        for k, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{path}[{k}]")
    else:
        assert type(a) is type(b), f"{path}: {type(a)} vs {type(b)}"
        assert a == b or (a != a and b != b), f"{path}: {a!r} != {b!r}"


def rollout(env, seed, actions, reset_options=None):
    """(obs, reward, terminated, truncated, info) of a reset and the steps with ``actions`` until done."""
    out = [env.reset(seed=seed, options=reset_options)]
    for a in actions:
        step = env.step(a)
        out.append(step)
        if step[2] or step[3]:
            break
    return out


def random_actions(env, n, seed=0):
    rng = np.random.default_rng(seed)
    shape = env.action_space.shape
    # the lower part of the ranges (the paper's region), plus a few wild ones
    acts = rng.uniform(-1.0, -0.6, size=(n,) + shape).astype(np.float32)
    acts[1::4] = rng.uniform(-1.0, 1.0, size=acts[1::4].shape)
    return list(acts)


# ---------------------------------------------------------------------- registration and config
def test_registration_is_idempotent_and_has_no_time_limit():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        register_envs()
        pdilc_gym.register_envs()
    for env_id in ENV_IDS:
        spec = gym.spec(env_id)
        assert spec.max_episode_steps is None
        assert isinstance(spec.entry_point, str) and isinstance(spec.vector_entry_point, str)
    env = gym.make("PDILCStage-v0", max_trials=25)
    wrappers = []
    e = env
    while isinstance(e, gym.Wrapper):
        wrappers.append(type(e).__name__)
        e = e.env
    assert "TimeLimit" not in wrappers
    env.reset(seed=0)
    a = np.full(env.action_space.shape, -1.0, dtype=np.float32)  # zero gains: nothing changes
    for j in range(1, 26):
        _, reward, terminated, truncated, info = env.step(a)
        assert not truncated and terminated == (j == 25) and info["trial"] == j and not info["diverged"]
    assert reward == 0.0
    # end_of_run="truncate": the same episode, the budget's end reported as a truncation
    env = gym.make("PDILCStage-v0", max_trials=3, end_of_run="truncate")
    env.reset(seed=0)
    ends = [env.step(a)[2:4] for _ in range(3)]
    assert ends == [(False, False), (False, False), (False, True)]


def test_make_with_module_prefix_in_fresh_interpreter():
    code = (
        "import gymnasium as gym, sys\n"
        "env = gym.make('pdilc_gym:PDILCStage-v0', max_trials=2, q_filter='none')\n"
        "obs, info = env.reset(seed=0)\n"
        "assert 'pdilc_gym' in sys.modules and obs.shape == (25,)\n"
        "env2 = gym.make('pdilc_gym:PDILCGainTuning-v0')\n"
        "print('ok')\n"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_unknown_keyword_raises_type_error_naming_valid_ones(env_id):
    cls = type(gym.make(env_id, max_trials=1).unwrapped).__name__
    with pytest.raises(TypeError, match=rf"{cls}.__init__\(\) got an unexpected keyword argument 'max_trial'; "
                                        r"valid: action_set, contour"):
        gym.make(env_id, max_trial=3)
    with pytest.raises(TypeError, match="valid: action_set"):
        gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", foo=1)


@pytest.mark.parametrize("kwargs, match", [
    (dict(law="ilc"), "unknown law"),
    (dict(q_filter="cheby"), "unknown q_filter"),
    (dict(reward="rms"), "unknown reward"),
    (dict(action_set="filter"), "unknown action_set"),
    (dict(action_set="gains+filter", q_filter="none"), "needs q_filter='butter'"),
    # a cutoff or order of a Q that has none was accepted and had no effect (a new-user trial)
    (dict(q_filter="none", q_cutoff_hz=2.0), "q_cutoff_hz sets the Butterworth Q; q_filter='none' has no cutoff"),
    (dict(q_filter="paper-eq17", q_order=4, q_cutoff_hz=1.0), "q_cutoff_hz and q_order set the Butterworth Q"),
    (dict(law="tdilc", coupling="circular"), "coupling='circular' sets CCILC's coupling gains; law='tdilc' has none"),
    (dict(max_trials=0), "max_trials"),
    (dict(max_trials=2.0), "max_trials"),
    (dict(divergence_factor=1.0), "divergence_factor"),
    (dict(lead=-1), "lead"),
    (dict(contour="hexagon"), "unknown contour"),
    (dict(law="pdilc", contour="circle"), "function of x|y as a function"),
    (dict(plant_perturbation=1.5), "plant_perturbation"),
])
def test_bad_values_raise_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("PDILCStage-v0", **kwargs)


@pytest.mark.parametrize("value", ["10", "abc", True])
def test_saturation_must_be_a_number(value):
    with pytest.raises(TypeError, match=f"saturation_v must be None or a number of volts, got {type(value).__name__}"):
        gym.make("PDILCStage-v0", saturation_v=value)


def test_config_is_frozen_with_defaults_from_the_stage():
    cfg = EnvConfig()
    assert default_config() == cfg.to_kwargs()
    assert cfg.stage_config == pdilc_gym.StageConfig()
    assert cfg.q_filter_spec == pdilc_gym.QFilter()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.law = "ccilc"
    assert cfg.replace(law="ccilc").action_names[-1] == "kd_c"
    assert EnvConfig(action_set="gains+filter").action_names[-2:] == ("q_cutoff_hz", "lead")


# ---------------------------------------------------------------------- checkers
def _check_both(env):
    """Gymnasium's checker, then SB3's (the test is reported skipped after the first without the rl extra)."""
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker", reason="SB3's checker needs the rl extra")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(env.unwrapped)


BASIC_IDS = [i for i in ENV_IDS if i != "PDILCBench-v0"]
#: Every id, the benchmark preset (long leads in its action) marked.
ALL_IDS = BASIC_IDS + [pytest.param("PDILCBench-v0", marks=needs_long_leads)]


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("env_id", ALL_IDS)
def test_env_checkers_pass(env_id, law):
    _check_both(gym.make(env_id, law=law, max_trials=3))


@needs_long_leads
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_env_checkers_pass_with_filter_actions_noise_and_rendering(env_id):
    _check_both(gym.make(env_id, contour=SHORT, action_set="gains+filter", max_trials=3, reward="neg_log_rms",
                         render_mode="rgb_array", **NOISY))


# ---------------------------------------------------------------------- determinism and pickling
@pytest.mark.parametrize("env_id", ALL_IDS)
@pytest.mark.parametrize("extra", [{}, NOISY], ids=["ideal", "noisy"])
def test_same_seed_episodes_are_identical(env_id, extra):
    kw = dict(law="ccilc", max_trials=4, **extra)
    env_a, env_b = gym.make(env_id, **kw), gym.make(env_id, **kw)
    acts = random_actions(env_a, 4, seed=1)
    for seed in (7, None):  # a seeded episode, then an unseeded one continuing both generators
        ra, rb = rollout(env_a, seed, acts), rollout(env_b, seed, acts)
        assert len(ra) == len(rb)
        for x, y in zip(ra, rb):
            assert_same(x, y)


def test_seeded_episode_does_not_depend_on_history():
    kw = dict(max_trials=3, **NOISY)
    env_a, env_b = gym.make("PDILCStage-v0", **kw), gym.make("PDILCStage-v0", **kw)
    acts = random_actions(env_a, 3, seed=2)
    rollout(env_b, 123, acts[::-1])  # a different episode first
    rollout(env_b, None, acts)
    for x, y in zip(rollout(env_a, 5, acts), rollout(env_b, 5, acts)):
        assert_same(x, y)
    other = rollout(env_a, 6, acts)  # another seed draws another plant and noise
    assert other[0][1]["contour_rms_um"] != rollout(env_b, 5, acts)[0][1]["contour_rms_um"]


@pytest.mark.parametrize("env_id, kwargs", [
    ("PDILCStage-v0", dict(max_trials=4, **NOISY)),
    ("PDILCStage-v0", dict(law="tdilc", contour="figure-eight", max_trials=3)),  # a contour of local functions
    pytest.param("PDILCStage-v0", dict(contour=SHORT, law="ccilc", action_set="gains+filter", max_trials=3),
                 marks=needs_long_leads),
    ("PDILCGainTuning-v0", dict(max_trials=3, **NOISY)),
])
def test_pickle_round_trip_continues_identically(env_id, kwargs):
    env = gym.make(env_id, **kwargs)
    acts = random_actions(env, 4, seed=3)
    fresh = pickle.loads(pickle.dumps(env))  # before reset
    assert_same(rollout(env, 11, acts), rollout(fresh, 11, acts))
    env.reset(seed=12)
    if env_id == "PDILCStage-v0":
        env.step(acts[0])
    clone = pickle.loads(pickle.dumps(env))  # mid-episode
    for a in acts[1:3] if env_id == "PDILCStage-v0" else acts[1:2]:
        assert_same(env.step(a), clone.step(a))
    assert_same(env.reset(), clone.reset())  # the generators travelled too


def test_deepcopy_works():
    env = gym.make("PDILCStage-v0", max_trials=2)
    env.reset(seed=0)
    other = copy.deepcopy(env)
    a = np.zeros(env.action_space.shape, dtype=np.float32)
    assert_same(env.step(a), other.step(a))


# ---------------------------------------------------------------------- action mapping
@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("contour", sorted(PAPER_GAINS))
@pytest.mark.parametrize("action_set", ["gains", "gains+filter"])
def test_paper_gains_round_trip_exactly(law, contour, action_set):
    env = gym.make("PDILCStage-v0", law=law, action_set=action_set, max_trials=1).unwrapped
    paper = paper_gains(contour, law)
    action = env.gains_to_action(paper)
    assert action.dtype == np.float32 and env.action_space.contains(action)
    back = env.action_to_gains(action)
    if action_set == "gains+filter":
        assert (back.pop("q_cutoff_hz"), back.pop("lead")) == (DEFAULT_Q_CUTOFF_HZ, 1)
    assert back == paper
    assert all(type(v) is float for v in back.values())
    dyadic = {0.0: -1.0, 0.1: -0.875, 0.2: -0.875, 0.3: -0.8125, 0.5: -0.5, 1.0: -0.5}
    assert action[: len(paper)].tolist() == [dyadic[paper[n]] for n in env.gain_names]


def test_actions_of_a_dtype_that_is_not_real_are_refused():
    """A complex action lost its imaginary part with only numpy's ComplexWarning; strings failed deep inside."""
    env = gym.make("PDILCStage-v0")
    env.reset(seed=0)
    for bad in (np.zeros(6, complex), np.array(["0"] * 6), np.array([None] * 6)):
        with pytest.raises(ValueError, match=f"actions must be real numbers, got dtype {bad.dtype}"):
            env.step(bad)
    for ok in (np.zeros(6, np.int64), np.zeros(6, np.float16), [0.0] * 6):  # any real dtype
        env.step(ok)


def test_action_mapping_inverts_on_the_float32_grid_and_is_affine():
    env = gym.make("PDILCStage-v0", law="ccilc", action_set="gains+filter", max_trials=1).unwrapped
    grid = (np.arange(0, 129) / 64.0 - 1.0).astype(np.float32)  # dyadic actions
    for a in grid[::8]:
        action = np.full(10, a, dtype=np.float32)
        gains = env.action_to_gains(action)
        for name in env.gain_names:
            assert gains[name] == round(GAIN_RANGES[name] * (float(a) + 1) / 2, 12)
        assert np.array_equal(env.gains_to_action(gains)[:8], action[:8])
    rng = np.random.default_rng(0)
    for action in rng.uniform(-1, 1, size=(50, 10)).astype(np.float32):
        g = env.action_to_gains(action)
        again = env.gains_to_action(g)
        np.testing.assert_allclose(again[:8], action[:8], atol=1e-6)
        assert env.action_to_gains(again) == g  # the snapped filter components are fixed points
    ends = env.action_to_gains(np.ones(10, dtype=np.float32))
    assert ends["q_cutoff_hz"] == 5.0 and ends["lead"] == 300 and ends["kp_c"] == 4.0
    low = env.action_to_gains(-np.ones(10, dtype=np.float32))
    assert low["q_cutoff_hz"] == Q_CUTOFF_GRID_HZ[0] and low["lead"] == 0 and all(low[n] == 0.0 for n in env.gain_names)
    assert 0.095 < Q_CUTOFF_GRID_HZ[0] <= 0.1
    # actions beyond the box are clipped
    assert env.action_to_gains(np.full(10, 3.0, dtype=np.float32)) == ends


def test_gains_out_of_range_and_bad_names_raise():
    env = gym.make("PDILCStage-v0", max_trials=1).unwrapped
    good = paper_gains("sector", "pdilc")
    with pytest.raises(ValueError, match=r"gain kp_x=3.3 is outside its action range \[0, 3.2\]"):
        env.gains_to_action({**good, "kp_x": 3.3})
    with pytest.raises(ValueError, match=r"kd_y=-0.01 .*\[0, 0.05\]"):
        env.gains_to_action({**good, "kd_y": -0.01})
    with pytest.raises(ValueError, match="missing: \\['ki_y'\\]"):
        env.gains_to_action({k: v for k, v in good.items() if k != "ki_y"})
    with pytest.raises(ValueError, match="unknown: \\['kp_c'\\]"):
        env.gains_to_action({**good, "kp_c": 1.0})
    filt = gym.make("PDILCStage-v0", action_set="gains+filter", max_trials=1).unwrapped
    with pytest.raises(ValueError, match=r"q_cutoff_hz=5.5 is outside the action's range \[0.0955\d*, 5\] Hz"):
        filt.gains_to_action({**good, "q_cutoff_hz": 5.5})
    with pytest.raises(ValueError, match=r"q_cutoff_hz=0.09 is outside"):
        filt.gains_to_action({**good, "q_cutoff_hz": 0.09})
    with pytest.raises(ValueError, match="lead=301 .* from 0 to 300 samples"):
        filt.gains_to_action({**good, "lead": 301})
    with pytest.raises(ValueError, match="lead=2.5"):
        filt.gains_to_action({**good, "lead": 2.5})
    # a cutoff between grid points maps to the nearest one on the log scale
    back = filt.action_to_gains(filt.gains_to_action({**good, "q_cutoff_hz": 0.8, "lead": 3}))
    nearest = Q_CUTOFF_GRID_HZ[np.argmin(np.abs(np.log(Q_CUTOFF_GRID_HZ / 0.8)))]
    assert back["q_cutoff_hz"] == nearest and abs(math.log(nearest / 0.8)) < math.log(10) / 64 and back["lead"] == 3
    # a short trial (N = 200) caps the lead at N - 1
    short = gym.make("PDILCStage-v0", contour=SHORT, action_set="gains+filter", max_trials=1).unwrapped
    assert short.action_to_gains(np.ones(8, dtype=np.float32))["lead"] == 199


def test_filter_actions_round_trip_on_the_grid_and_every_lead():
    """Issue 9: lead 0..300 and the log-grid cutoff invert exactly through the action map."""
    from pdilc_gym.envs.features import ActionMap

    m = ActionMap("pdilc", "gains+filter")
    gains = paper_gains("sector", "pdilc")
    grid = np.log10(Q_CUTOFF_GRID_HZ / 0.5) * 32
    np.testing.assert_allclose(grid, np.arange(-23, 33), atol=1e-9)  # 1/32 of a decade, anchored at 0.5 Hz
    for k, cutoff in enumerate(Q_CUTOFF_GRID_HZ):
        lead = (37 * k) % 301
        g = {**gains, "q_cutoff_hz": float(cutoff), "lead": lead}
        assert m.action_to_gains(m.gains_to_action(g)) == g
    for lead in range(301):
        g = {**gains, "q_cutoff_hz": 0.5, "lead": lead}
        a = m.gains_to_action(g)
        assert a.dtype == np.float32 and -1.0 <= a[-1] <= 1.0
        assert m.action_to_gains(a) == g
    # monotone, log-linear in the action: equal action steps give equal cutoff ratios
    a = np.zeros((56, 8), dtype=np.float32)
    a[:, 6] = np.linspace(-1, 1, 56)
    _, cut, lead, _ = m.to_params(a)
    np.testing.assert_array_equal(cut, Q_CUTOFF_GRID_HZ)
    np.testing.assert_allclose(np.diff(np.log10(cut)), 1 / 32, rtol=1e-9)
    assert lead.tolist() == [150] * 56  # a = 0: the middle of 0..300
    missing = {k: v for k, v in gains.items() if k != "kp_x"}
    with pytest.raises(ValueError, match=r"gains must name kp_x, ki_x, kd_x, kp_y, ki_y, kd_y \(and optionally "
                                         r"q_cutoff_hz, lead\); unknown: \[\], missing: \['kp_x'\]"):
        m.gains_to_action(missing)  # (it named the optional two among the required)
    with pytest.raises(ValueError, match=r"gains must name kp_x, ki_x, kd_x, kp_y, ki_y, kd_y; unknown: \['lead'\]"):
        ActionMap("pdilc").gains_to_action({**gains, "lead": 3})


# ---------------------------------------------------------------------- reproduction of the core
@pytest.mark.parametrize("contour", ["sector", "parabola"])
def test_trial0_equals_the_cores_pid_only_run(contour):
    env = gym.make("PDILCStage-v0", contour=contour)
    _, info = env.reset(seed=0)
    core = run_ilc(contour, "pdilc", "paper", trials=0)
    assert info["contour_rms_um"] == core.contour_rms_um[0]
    assert info["axis_rms_um"] == core.axis_rms_um[0].tolist()
    assert info["max_contour_error_um"] == core.max_contour_error_um[0]


@pytest.mark.parametrize("law", ["pdilc", "ccilc", "tdilc"])
@pytest.mark.parametrize("contour", ["sector", "parabola"])
def test_paper_gains_reproduce_the_cores_learning_curve(law, contour):
    trials = 6
    core = run_ilc(contour, law, "paper", trials=trials)
    env = gym.make("PDILCStage-v0", contour=contour, law=law, max_trials=trials)
    action = env.unwrapped.gains_to_action(paper_gains(contour, law))
    _, info = env.reset(seed=0)
    rms, axis, peak, ret = [info["contour_rms_um"]], [info["axis_rms_um"]], [info["max_contour_error_um"]], 0.0
    for _ in range(trials):
        _, reward, terminated, truncated, info = env.step(action)
        rms.append(info["contour_rms_um"])
        axis.append(info["axis_rms_um"])
        peak.append(info["max_contour_error_um"])
        ret += reward
    assert terminated and not truncated and not info["diverged"]  # the end of the budget (end_of_run="terminate")
    assert info["gains"] == paper_gains(contour, law)
    np.testing.assert_array_equal(rms, core.contour_rms_um)
    np.testing.assert_array_equal(axis, core.axis_rms_um)
    np.testing.assert_array_equal(peak, core.max_contour_error_um)
    assert env.unwrapped.learning_curve_um == core.contour_rms_um.tolist()
    assert math.isclose(ret, math.log(core.contour_rms_um[0] / core.contour_rms_um[-1]), rel_tol=1e-12)
    # the same run as a one-shot episode
    tune = gym.make("PDILCGainTuning-v0", contour=contour, law=law, max_trials=trials)
    tune.reset(seed=0)
    _, reward, terminated, truncated, tinfo = tune.step(action)
    assert terminated and not truncated
    assert tinfo["learning_curve_um"] == core.contour_rms_um.tolist()
    assert tinfo["axis_rms_curve_um"] == core.axis_rms_um.tolist()
    assert reward == math.log(core.contour_rms_um[0] / core.contour_rms_um[-1])


# ---------------------------------------------------------------------- episode logic
def test_divergence_terminates_with_the_documented_return():
    env = gym.make("PDILCStage-v0", law="ccilc", q_filter="none", max_trials=20)
    _, info0 = env.reset(seed=0)
    wild = np.ones(env.action_space.shape, dtype=np.float32)
    ret, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(wild)
        ret += reward
        steps += 1
        assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
        if terminated or truncated:
            break
    assert terminated and not truncated and steps < 20 and info["diverged"]
    assert info["contour_rms_um"] > 10 * info0["contour_rms_um"] or not math.isfinite(info["contour_rms_um"])
    assert math.isclose(ret, -(math.log(10.0) + 1.0), rel_tol=0, abs_tol=1e-12)
    comps = info["reward_components"]
    assert comps["log_improvement"] == 0.0 and comps["divergence_penalty"] == reward
    # an episode that ends no worse than trial 0 (here: zero gains, nothing changes) returns >= 0
    env.reset(seed=0)
    ret0 = sum(env.step(-np.ones(env.action_space.shape, dtype=np.float32))[1] for _ in range(20))
    assert ret < 0 <= ret0


def test_divergence_penalty_of_neg_log_rms():
    f, n = 4.0, 20
    env = gym.make("PDILCStage-v0", law="ccilc", q_filter="none", reward="neg_log_rms", divergence_factor=f, max_trials=n)
    env.reset(seed=0)
    ret, terminated = 0.0, False
    while not terminated:
        _, reward, terminated, truncated, info = env.step(np.ones(env.action_space.shape, dtype=np.float32))
        ret += reward
        assert not truncated
    assert math.isclose(ret, -(n * math.log(f) + 1.0), abs_tol=1e-12)
    assert ret < -(n - 1) * math.log(f)  # below any episode that ends no worse than trial 0


@pytest.mark.parametrize("reward", ["log_improvement", "neg_log_rms"])
def test_divergence_penalty_option_lowers_the_diverged_return_by_itself(reward):
    """divergence_penalty p: the same diverging episode returns exactly p less (the same steps, the same
    per-trial RMS), EnvConfig.diverged_return; bad values are refused at make."""
    def diverge(**kw):
        env = gym.make("PDILCStage-v0", law="ccilc", q_filter="none", reward=reward, divergence_factor=4.0, **kw)
        env.reset(seed=0)
        rets, rms = [], []
        while True:
            _, r, term, trunc, info = env.step(np.ones(env.action_space.shape, dtype=np.float32))
            rets.append(r)
            rms.append(info["contour_rms_um"])
            if term or trunc:
                return sum(rets), rms, info, env.unwrapped.config

    ret0, rms0, _, cfg0 = diverge()
    ret, rms, info, cfg = diverge(divergence_penalty=25.0)
    assert rms == rms0 and info["diverged"]
    assert math.isclose(ret, ret0 - 25.0, abs_tol=1e-12) and math.isclose(ret, cfg.diverged_return, abs_tol=1e-12)
    assert math.isclose(cfg0.diverged_return, -((1 if reward == "log_improvement" else 20) * math.log(4.0) + 1.0))
    assert info["reward_components"]["divergence_penalty"] < -25.0
    with pytest.raises(ValueError, match="divergence_penalty must be a finite number >= 0"):
        gym.make("PDILCStage-v0", divergence_penalty=-1.0)
    with pytest.raises(ValueError, match="divergence_penalty must be a finite number >= 0"):
        gym.make("PDILCStage-v0", divergence_penalty=float("inf"))


def test_neg_log_rms_reward_is_dense():
    env = gym.make("PDILCStage-v0", reward="neg_log_rms", max_trials=3)
    _, info0 = env.reset(seed=0)
    a = env.unwrapped.gains_to_action(paper_gains("sector", "pdilc"))
    for _ in range(3):
        _, reward, _, _, info = env.step(a)
        assert math.isclose(reward, -math.log(info["contour_rms_um"] / info0["contour_rms_um"]), rel_tol=1e-12)
        assert info["reward_components"] == {"neg_log_rms": reward, "divergence_penalty": 0.0}


def test_observation_and_info_contents():
    env = gym.make("PDILCStage-v0", law="ccilc", max_trials=4)
    names = env.unwrapped.observation_names
    assert len(names) == env.observation_space.shape[0] == 27
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32
    o = dict(zip(names, obs.tolist()))
    assert o["trial_fraction"] == 0 and o["log_rms_ratio"] == 0 and o["log_improvement"] == 0
    assert all(o[f"action_{n}"] == 0 for n in env.unwrapped.gain_names)
    bands = [v for k, v in o.items() if k.startswith("band_energy")]
    assert len(bands) == 5 and math.isclose(sum(bands), 1.0, rel_tol=1e-5)
    assert info["gains"] == dict.fromkeys(env.unwrapped.gain_names, 0.0) and info["trial"] == 0
    a = env.unwrapped.gains_to_action(paper_gains("sector", "ccilc"))
    obs, reward, terminated, truncated, info = env.step(a)
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    o = dict(zip(names, obs.tolist()))
    assert o["trial_fraction"] == 0.25
    assert math.isclose(o["log_rms_ratio"], math.log(info["rms_ratio"]), rel_tol=1e-6)
    assert math.isclose(o["log_improvement"], reward, rel_tol=1e-6)
    assert [o[f"action_{n}"] for n in env.unwrapped.gain_names] == a.tolist()
    expected = {"trial", "contour_rms_um", "axis_rms_um", "max_contour_error_um", "contour_rms_trial0_um",
                "rms_ratio", "diverged", "gains", "q_cutoff_hz", "lead", "reward_components", "contour"}
    assert set(info) == expected
    assert isinstance(info["axis_rms_um"], list) and len(info["axis_rms_um"]) == 2
    json.dumps(info, allow_nan=False)  # plain Python values
    traj = env.unwrapped.trajectory()
    assert traj["reference_mm"].shape == traj["position_mm"].shape == (2, 2800)
    # fresh objects: mutating an info does not reach the env or the next info
    info["gains"]["kp_x"] = 99.0
    info["axis_rms_um"].append(0.0)
    _, _, _, _, info2 = env.step(a)
    assert info2["gains"]["kp_x"] == 0.2 and len(info2["axis_rms_um"]) == 2


def test_reset_options_pick_contour_and_plant_for_one_episode():
    env = gym.make("PDILCStage-v0", law="ccilc", max_trials=2, plant_perturbation=0.2)
    space = env.observation_space
    _, info = env.reset(seed=0, options={"contour": "parabola", "plant": "nominal"})
    assert info["contour"] == "parabola"
    assert info["contour_rms_um"] == run_ilc("parabola", "ccilc", "paper", trials=0).contour_rms_um[0]
    _, info = env.reset(seed=0)
    assert info["contour"] == "sector" and env.observation_space == space
    assert info["contour_rms_um"] != run_ilc("sector", "ccilc", "paper", trials=0).contour_rms_um[0]  # a drawn plant
    _, info = env.reset(seed=0, options={"contour": make_contour("circle")})  # CCILC takes any contour
    assert info["contour"] == "circle"
    with pytest.raises(ValueError, match="samples"):
        env.reset(options={"contour": SHORT})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"trials": 3})
    with pytest.raises(TypeError, match=r"reset options must be a dict \(keys: contour, plant\), got list"):
        env.reset(options=["contour"])
    with pytest.raises(ValueError, match="'nominal' or a PlantDraw"):
        env.reset(options={"plant": "perturbed"})


def test_step_before_reset_raises():
    for env_id in ENV_IDS:
        env = gym.make(env_id).unwrapped
        with pytest.raises(RuntimeError, match="reset"):
            env.step(env.action_space.sample())


@pytest.mark.parametrize("k, lead", [(30, 4), (0, 40), (55, 0)])
def test_gains_filter_actions_apply_cutoff_and_lead(k, lead):
    from pdilc_gym.qfilters import QFilter

    cutoff = float(Q_CUTOFF_GRID_HZ[k])
    env = gym.make("PDILCStage-v0", contour=SHORT, action_set="gains+filter", max_trials=2)
    env.reset(seed=0)
    g = {**paper_gains("sector", "pdilc"), "q_cutoff_hz": cutoff, "lead": lead}
    _, _, _, _, info = env.step(env.unwrapped.gains_to_action(g))
    assert info["q_cutoff_hz"] == cutoff and info["lead"] == lead
    core = run_ilc(SHORT, "pdilc", "paper", trials=1, q_filter=QFilter("butter", cutoff), lead=lead)
    assert info["contour_rms_um"] == core.contour_rms_um[1]


@needs_long_leads
def test_gains_filter_long_lead_matches_the_core():
    """A lead above today's core bound (phase-lead ILC, issue 9): the env equals the core's run."""
    from pdilc_gym.qfilters import QFilter

    env = gym.make("PDILCStage-v0", action_set="gains+filter", max_trials=2)
    env.reset(seed=0)
    g = {**paper_gains("sector", "pdilc"), "q_cutoff_hz": float(Q_CUTOFF_GRID_HZ[42]), "lead": 100}  # 1.93 Hz
    _, _, _, _, info = env.step(env.unwrapped.gains_to_action(g))
    core = run_ilc("sector", "pdilc", "paper", trials=1, q_filter=QFilter("butter", g["q_cutoff_hz"]), lead=100)
    assert info["lead"] == 100 and info["contour_rms_um"] == core.contour_rms_um[1]


# ---------------------------------------------------------------------- one-shot env
def test_gain_tuning_env_returns_the_whole_learning_curve():
    env = gym.make("PDILCGainTuning-v0", law="ccilc", max_trials=5, **NOISY)
    obs, info = env.reset(seed=4)
    assert info["learning_curve_um"] == [info["contour_rms_um"]]
    a = env.unwrapped.gains_to_action(paper_gains("sector", "ccilc"))
    obs, reward, terminated, truncated, info = env.step(a)
    curve = info["learning_curve_um"]
    assert terminated and not truncated and len(curve) == 6 and info["trial"] == 5
    assert reward == math.log(curve[0] / curve[-1]) and reward > 0
    assert len(info["axis_rms_curve_um"]) == 6 and len(info["max_contour_error_curve_um"]) == 6
    assert info["reward_components"]["log_improvement"] == reward
    with pytest.raises(RuntimeError):
        env.step(a)
    # equals the multi-step env repeating the action
    stage = gym.make("PDILCStage-v0", law="ccilc", max_trials=5, **NOISY)
    stage.reset(seed=4)
    for _ in range(5):
        sobs, *_ = stage.step(a)
    assert stage.unwrapped.learning_curve_um == curve
    np.testing.assert_array_equal(sobs, obs)
    # a diverging run stops early with the penalty
    wild = gym.make("PDILCGainTuning-v0", law="ccilc", q_filter="none", max_trials=20)
    wild.reset(seed=0)
    _, reward, _, _, info = wild.step(np.ones(wild.action_space.shape, dtype=np.float32))
    assert info["diverged"] and len(info["learning_curve_um"]) < 21 and reward == -(math.log(10.0) + 1.0)


# ---------------------------------------------------------------------- rendering and speed
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_render_rgb_array(env_id):
    env = gym.make(env_id, render_mode="rgb_array", max_trials=2)
    env.reset(seed=0)
    env.step(env.unwrapped.gains_to_action(paper_gains("sector", "pdilc")))
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0


def test_an_env_step_is_one_trial_kernel_call():
    """The env wraps one trial per step: one call of the compiled trial kernel, nothing simulated twice.
    (How long the rest takes is measured in benchmarks/, not here.)"""
    from pdilc_gym.benchmarks.phases import kernel_timer

    env = gym.make("PDILCStage-v0", max_trials=10**6)
    env.reset(seed=0)
    a = env.unwrapped.gains_to_action(paper_gains("sector", "pdilc"))
    env.step(a)
    if env.unwrapped._episodes.ilc.backend != "numba":
        pytest.skip("the numpy backend calls no compiled kernel")
    with kernel_timer() as acc:
        for _ in range(3):
            env.step(a)
    assert acc.calls == {"pdilc_gym._kernels._step_linear": 3}


def test_core_takes_one_noise_generator_per_member():
    """The core change the vector env relies on: member i of a batch draws from ``rng[i]``."""
    from pdilc_gym.ilc import ILCBatch
    from pdilc_gym.stage import Stage, StageConfig

    stage = Stage(StageConfig(noise_std_um=0.3, encoder_resolution_um=0.5))
    batch = ILCBatch(stage, "pdilc", "sector", 3)
    m3 = batch.reset(rng=[np.random.default_rng(s) for s in (4, 5, 6)])
    single = ILCBatch(stage, "pdilc", "sector", 1)
    m1 = single.reset(rng=np.random.default_rng(5))  # one Generator still works
    np.testing.assert_array_equal(m3.measured_mm[1], m1.measured_mm[0])
    with pytest.raises(ValueError, match="2 noise generators for a batch of 3"):
        batch.reset(rng=[np.random.default_rng(0)] * 2)


@pytest.mark.parametrize("make", [lambda kw: gym.make("PDILCGainTuning-v0", **kw),
                                  lambda kw: gym.make_vec("PDILCGainTuning-v0", num_envs=2, **kw)])
def test_the_one_shot_env_refuses_end_of_run(make):
    """Its one step always terminates: end_of_run='truncate' was accepted and changed nothing (a new-user trial)."""
    with pytest.raises(ValueError, match="the one-shot env's single step is the whole run and always terminates"):
        make({"end_of_run": "truncate"})
    make({"end_of_run": "terminate"}).close()


def test_run_ilc_refuses_a_coupling_its_law_has_not():
    from pdilc_gym.ilc import run_ilc

    with pytest.raises(ValueError, match="coupling='circular' sets CCILC's coupling gains; law='pdilc' has none"):
        run_ilc("sector", "pdilc", trials=1, coupling="circular")
    assert run_ilc("sector", "ccilc", trials=1, coupling="circular").contour_rms_um.size == 2


def _same_plain(a, b):
    """Equal, with the same types and key order at every level."""
    assert type(a) is type(b), (a, b)
    if isinstance(a, dict):
        assert list(a) == list(b)
        for k in a:
            _same_plain(a[k], b[k])
    elif isinstance(a, list):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _same_plain(x, y)
    else:
        assert a == b or (a != a and b != b), (a, b)


@pytest.mark.parametrize("kwargs", [
    dict(contour="parabola", max_trials=3),
    dict(contour="sector", law="ccilc", max_trials=3, reward="neg_log_rms"),
    dict(contour="parabola", action_set="gains+filter", max_trials=3, end_of_run="truncate"),
    dict(contour="sector", q_filter="none", max_trials=2, noise_std_um=0.5, encoder_resolution_um=0.5),
    dict(contour="sector", q_filter="none", gain_ranges="wide", divergence_factor=1.01, max_trials=3),  # diverges
])
def test_the_single_envs_plain_info_is_the_batched_infos_member(kwargs):
    """The single env builds its step info directly (EpisodeBatch._plain_info): it is info_for_member of the
    batched info of the same step, values, types and key order; diverging steps too."""
    from pdilc_gym.envs.episodes import info_for_member

    single, batched = gym.make("PDILCStage-v0", **kwargs).unwrapped, gym.make("PDILCStage-v0", **kwargs).unwrapped
    rng = np.random.default_rng(0)
    for episode in range(3):
        single.reset(seed=episode)
        batched.reset(seed=episode)
        idx = np.zeros(1, dtype=np.int64)
        for _ in range(kwargs["max_trials"]):
            action = rng.uniform(-1, 1 if episode else -0.5, single.action_space.shape).astype(np.float32)
            if kwargs.get("divergence_factor") == 1.01:
                action[:] = 1.0  # every gain at its top: the first step diverges
            _, reward, terminated, truncated, info = single.step(action)
            _, rewards, *_, batch_info = batched._episodes.step(action[None], idx)
            assert reward == float(rewards[0])
            _same_plain(info, info_for_member(batch_info, 0))
            assert info["diverged"] == (kwargs.get("divergence_factor") == 1.01)
            if terminated or truncated:
                break


def test_the_documented_keyword_defaults_are_the_configs():
    """The keyword table of PDILCStageEnv's docstring is a copy of EnvConfig's defaults: each row's default
    is the field's (``divergence_factor`` was a literal 10.0 beside DIVERGENCE_FACTOR, a second place of the rule)."""
    import ast
    import dataclasses

    from pdilc_gym.divergence import DIVERGENCE_FACTOR
    from pdilc_gym.envs.config import EnvConfig
    from pdilc_gym.laws import DEFAULT_LEAD_SAMPLES
    from pdilc_gym.qfilters import DEFAULT_Q_ORDER

    fields = {f.name: f.default for f in dataclasses.fields(EnvConfig) if f.default is not dataclasses.MISSING}
    rows = re.findall(r"^\s*\| `(\w+)`\s*\|[^|]*\| `([^`]*)`\s*\|", PDILCStageEnv.__doc__, flags=re.M)
    documented = {name: ast.literal_eval(value) for name, value in rows if name in fields}
    assert len(documented) >= 15, rows
    for name, value in documented.items():
        assert value == fields[name] and type(value) is type(fields[name]), name
    cfg = EnvConfig()
    assert (cfg.divergence_factor, cfg.lead, cfg.q_order) == (DIVERGENCE_FACTOR, DEFAULT_LEAD_SAMPLES, DEFAULT_Q_ORDER)
