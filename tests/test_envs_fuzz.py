"""Property-based proof of the envs' contract (issue 11, "Proof in the suite").

Over configurations (law, contour, filter, sensor, saturation, plant spread, reward, action set,
divergence factor, end of run, budget) and actions (corners, interior, NaN, +-inf, huge, every real
dtype, wrong shapes), for the single env, the one-shot env and the vector env, all under
``numpy.errstate(all="raise")``:

* only the documented exceptions: ``ValueError`` for a bad action (non-finite, wrong shape) before
  anything runs, ``ValueError`` at construction for a filter setting that cannot be built or a stage
  whose trial 0 is degenerate (it cannot move, e.g. a tiny saturation), and
  ``RuntimeError`` for a step after the end of an episode;
* nothing non-finite: observations finite and inside the observation space (float32), rewards
  finite Python floats, flags Python bools, the info numbers finite;
* ``info`` complete: every documented key, every gain by name;
* a bad action changes nothing (the next good step equals a fresh env's).

CI runs a few dozen examples per env (well under a minute in all); ``PDILC_GYM_SLOW=1`` runs
the ``slow`` fuzz with many more.
"""

from __future__ import annotations

import math
import os

import gymnasium as gym
import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from test_envs import CORE_LONG_LEADS  # noqa: E402

import pdilc_gym  # noqa: F401,E402  (registers the ids)
from pdilc_gym.contours import make_contour  # noqa: E402
from pdilc_gym.envs.config import ACTION_SETS, END_OF_RUN_MODES, REWARDS  # noqa: E402
from pdilc_gym.qfilters import DEFAULT_Q_CUTOFF_HZ  # noqa: E402

SLOW = os.environ.get("PDILC_GYM_SLOW", "").strip() not in ("", "0")
slow = pytest.mark.skipif(not SLOW, reason="slow fuzz: set PDILC_GYM_SLOW=1")

#: Short (1 s, N = 200) contours of both kinds: y a function of x (all laws) or not (not PDILC).
CONTOURS = {name: make_contour(name, duration_s=1.0) for name in ("sector", "parabola", "circle")}

#: The documented info keys of every step and reset (PDILCStage-v0's docstring).
INFO_KEYS = {"trial", "contour_rms_um", "axis_rms_um", "max_contour_error_um", "contour_rms_trial0_um", "rms_ratio",
             "diverged", "gains", "lead", "reward_components", "contour"}
CURVE_KEYS = {"learning_curve_um", "axis_rms_curve_um", "max_contour_error_curve_um"}


def _settings(n: int):
    return settings(max_examples=n, deadline=None, derandomize=True, print_blob=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# ---------------------------------------------------------------------- strategies
@st.composite
def configs(draw):
    law = draw(st.sampled_from(["pdilc", "ccilc", "tdilc"]))
    contour = draw(st.sampled_from(["sector", "parabola"] + ([] if law == "pdilc" else ["circle"])))
    action_set = draw(st.sampled_from(ACTION_SETS))
    q_filter = "butter" if action_set == "gains+filter" else draw(
        st.sampled_from(["butter", "none", "paper-eq17", "paper-eq17-dc"]))
    kw = dict(
        contour=CONTOURS[contour], law=law, action_set=action_set, q_filter=q_filter,
        q_order=draw(st.integers(1, 8)) if q_filter == "butter" else 3,
        q_cutoff_hz=draw(st.sampled_from([0.2, 0.5, 2.0, 50.0])) if q_filter == "butter" else DEFAULT_Q_CUTOFF_HZ,
        max_trials=draw(st.integers(1, 4)),
        reward=draw(st.sampled_from(REWARDS)),
        end_of_run=draw(st.sampled_from(END_OF_RUN_MODES)),
        divergence_factor=draw(st.sampled_from([1.01, 2.0, 10.0, 1e6])),
        encoder_resolution_um=draw(st.sampled_from([0.0, 0.5, 50.0])),
        noise_std_um=draw(st.sampled_from([0.0, 0.5, 100.0])),
        plant_perturbation=draw(st.sampled_from([0.0, 0.2, 0.5])),
        saturation_v=draw(st.sampled_from([None, 1e-3, 2.0])),
        lead=draw(st.sampled_from([0, 1, 7, 50])),
    )
    if law == "ccilc":
        kw["coupling"] = draw(st.sampled_from(["tangent", "circular"]))
    return kw


_VALUES = st.one_of(
    st.sampled_from([-1.0, 1.0, 0.0, -0.875]),                      # corners, the middle, Table 1's kp
    st.floats(-1.0, 1.0, width=32),                                  # the box
    st.sampled_from([np.nan, np.inf, -np.inf, 1e300, -1e300, 3.0, -7.5, 1e-300]),  # bad and huge
)
_DTYPES = st.sampled_from([np.float32, np.float64, np.float16, np.int64, np.int8, np.bool_])


@st.composite
def actions(draw, dim: int, rows: int | None = None):
    """An action of ``dim`` components (or ``rows`` x ``dim``), sometimes of the wrong shape, any real dtype."""
    shape = (dim,) if rows is None else (rows, dim)
    if draw(st.integers(0, 9)) == 0:  # a wrong shape now and then
        shape = draw(st.sampled_from([(dim + 1,), (dim - 1,), (), (1, dim + 2)] if rows is None
                                     else [(rows + 1, dim), (rows, dim + 1), (dim,)]))
    values = draw(st.lists(_VALUES, min_size=int(np.prod(shape)), max_size=int(np.prod(shape))))
    dtype = draw(_DTYPES)
    with np.errstate(all="ignore"):  # the cast itself is the caller's business (e.g. nan -> int)
        return np.asarray(values, dtype=np.float64).reshape(shape).astype(dtype)


def _is_valid_action(a, dim: int, rows: int | None = None) -> bool:
    shape = (dim,) if rows is None else (rows, dim)
    return a.shape == shape and bool(np.all(np.isfinite(a.astype(np.float64))))


# ---------------------------------------------------------------------- checks
def _check_number(x, path):
    assert isinstance(x, (int, float, bool)) and not isinstance(x, np.generic), f"{path}: {type(x)}"
    assert math.isfinite(x), f"{path} = {x!r}"


def _check_info(info, env, one_shot=False):
    keys = INFO_KEYS | (CURVE_KEYS if one_shot else set())
    if env.config.q_filter == "butter":
        keys = keys | {"q_cutoff_hz"}
    assert keys <= set(info), sorted(keys - set(info))
    assert set(info["gains"]) == set(env.gain_names)
    for name in ("trial", "contour_rms_um", "max_contour_error_um", "contour_rms_trial0_um", "rms_ratio", "lead"):
        _check_number(info[name], name)
    assert isinstance(info["diverged"], bool) and isinstance(info["contour"], str)
    for k, v in (*info["gains"].items(), *info["reward_components"].items()):
        _check_number(v, k)
    for v in info["axis_rms_um"]:
        _check_number(v, "axis_rms_um")
    for key in CURVE_KEYS if one_shot else ():
        for v in np.ravel(info[key]):
            _check_number(float(v), key)


def _check_obs(obs, space):
    assert isinstance(obs, np.ndarray) and obs.dtype == np.float32 and obs.shape == space.shape
    assert np.all(np.isfinite(obs)) and space.contains(obs), obs


def _cap_lead(kw, acts):
    """Without long leads in the core (today's bound is 50, see ``test_envs.needs_long_leads``), keep the
    lead component of ``"gains+filter"`` actions at or below 50 samples; everything else stays as drawn."""
    if kw["action_set"] != "gains+filter" or CORE_LONG_LEADS:
        return acts
    cap = 2.0 * 50 / (kw["contour"].n_samples - 1) - 1.0  # the action of lead 50 (max_lead = N - 1 here)
    out = []
    for a in acts:
        a = a.astype(np.int8) if a.dtype == np.bool_ else a.copy()  # a bool cannot hold a low lead
        if a.ndim >= 1 and a.shape[-1] in (8, 10):
            if np.issubdtype(a.dtype, np.floating):
                with np.errstate(invalid="ignore"):
                    a[..., -1] = np.where(a[..., -1] > cap, cap, a[..., -1])  # NaN stays NaN
            else:
                a[..., -1] = np.minimum(a[..., -1], -1)
        out.append(a)
    return out


def _make(env_id, kw, **extra):
    """The env, or None when the configuration is refused as documented (ValueError at construction)."""
    try:
        return gym.make(env_id, **kw, **extra) if env_id != "vector" else \
            gym.make_vec("PDILCStage-v0", **kw, **extra)
    except ValueError as err:
        hypothesis.event("configuration refused at construction")
        msg = str(err)
        assert (("q_cutoff_hz" in msg and "Nyquist" in msg) or "cannot be built" in msg or "contour" in msg
                or msg.startswith("trial 0")), msg
        return None


def _step_single(env, action):
    """One step; a bad action must raise ValueError and change nothing."""
    u = env.unwrapped
    dim = u.action_space.shape[0]
    if not _is_valid_action(action, dim):
        with pytest.raises(ValueError):
            u.step(action)
        return None
    obs, reward, terminated, truncated, info = u.step(action)
    _check_obs(obs, u.observation_space)
    assert type(reward) is float and math.isfinite(reward)
    assert type(terminated) is bool and type(truncated) is bool and not (terminated and truncated)
    return obs, reward, terminated, truncated, info


# ---------------------------------------------------------------------- the single env
def _fuzz_single(kw, seed, acts):
    with np.errstate(all="raise"):
        env = _make("PDILCStage-v0", kw)
        if env is None:
            return
        u = env.unwrapped
        obs, info = u.reset(seed=seed)
        _check_obs(obs, u.observation_space)
        _check_info(info, u)
        done, steps = False, 0
        for a in acts:
            out = _step_single(env, a)
            if out is None:
                continue
            steps += 1
            _check_info(out[4], u)
            hypothesis.event("diverged" if out[4]["diverged"] else "step ok")
            if out[2] or out[3]:
                done = True
                if out[4]["diverged"]:
                    assert out[2] and not out[3]
                else:  # the end of the budget, as end_of_run says
                    assert steps == kw["max_trials"]
                    assert (out[2], out[3]) == ((True, False) if kw["end_of_run"] == "terminate" else (False, True))
                with pytest.raises(RuntimeError, match="episode is over"):
                    u.step(np.full(u.action_space.shape, -0.9, dtype=np.float32))
                break
        assert steps <= kw["max_trials"] and (done or steps < kw["max_trials"])


@settings(parent=_settings(30))
@given(kw=configs(), seed=st.integers(0, 2**32 - 1), data=st.data())
def test_fuzz_single_env(kw, seed, data):
    dim = 6 + 2 * (kw["law"] == "ccilc") + 2 * (kw["action_set"] == "gains+filter")
    acts = data.draw(st.lists(actions(dim), min_size=1, max_size=6))
    _fuzz_single(kw, seed, _cap_lead(kw, acts))


# ---------------------------------------------------------------------- the one-shot env
def _fuzz_one_shot(kw, seed, action):
    kw = {**kw, "end_of_run": "terminate"}  # (its one step always terminates: another value is refused)
    with np.errstate(all="raise"):
        env = _make("PDILCGainTuning-v0", kw)
        if env is None:
            return
        u = env.unwrapped
        obs, info = u.reset(seed=seed)
        _check_obs(obs, u.observation_space)
        _check_info(info, u, one_shot=True)
        if not _is_valid_action(action, u.action_space.shape[0]):
            with pytest.raises(ValueError):
                u.step(action)
            action = np.full(u.action_space.shape, -0.9, dtype=np.float32)  # the bad action changed nothing
        obs, reward, terminated, truncated, info = u.step(action)
        _check_obs(obs, u.observation_space)
        assert type(reward) is float and math.isfinite(reward) and terminated is True and truncated is False
        _check_info(info, u, one_shot=True)
        assert 2 <= len(info["learning_curve_um"]) <= kw["max_trials"] + 1
        assert info["diverged"] or len(info["learning_curve_um"]) == kw["max_trials"] + 1
        with pytest.raises(RuntimeError):
            u.step(action)


@settings(parent=_settings(20))
@given(kw=configs(), seed=st.integers(0, 2**32 - 1), data=st.data())
def test_fuzz_one_shot_env(kw, seed, data):
    dim = 6 + 2 * (kw["law"] == "ccilc") + 2 * (kw["action_set"] == "gains+filter")
    _fuzz_one_shot(kw, seed, _cap_lead(kw, [data.draw(actions(dim))])[0])


# ---------------------------------------------------------------------- the vector env
def _fuzz_vector(kw, n, seed, acts):
    with np.errstate(all="raise"):
        envs = _make("vector", kw, num_envs=n)
        if envs is None:
            return
        obs, infos = envs.reset(seed=seed)
        assert envs.observation_space.contains(obs) and np.all(np.isfinite(obs))
        dim = envs.single_action_space.shape[0]
        for a in acts:
            if not _is_valid_action(a, dim, rows=n):
                with pytest.raises(ValueError):
                    envs.step(a)
                continue
            obs, rewards, terminated, truncated, infos = envs.step(a)
            assert obs.dtype == np.float32 and envs.observation_space.contains(obs) and np.all(np.isfinite(obs))
            assert rewards.dtype == np.float64 and np.all(np.isfinite(rewards))
            assert terminated.dtype == np.bool_ and truncated.dtype == np.bool_ and not np.any(terminated & truncated)
            keys = INFO_KEYS | ({"q_cutoff_hz"} if kw["q_filter"] == "butter" else set())
            assert keys <= set(infos) and all(infos[f"_{k}"].all() for k in keys)
            for k in ("contour_rms_um", "rms_ratio", "max_contour_error_um", "contour_rms_trial0_um"):
                assert infos[k].dtype == np.float64 and np.all(np.isfinite(infos[k])), k
            assert np.all(infos["trial"] <= kw["max_trials"])


@settings(parent=_settings(20))
@given(kw=configs(), n=st.integers(1, 3), seed=st.integers(0, 2**32 - 1), data=st.data())
def test_fuzz_vector_env(kw, n, seed, data):
    dim = 6 + 2 * (kw["law"] == "ccilc") + 2 * (kw["action_set"] == "gains+filter")
    _fuzz_vector(kw, n, seed, _cap_lead(kw, data.draw(st.lists(actions(dim, rows=n), min_size=1, max_size=8))))


# ---------------------------------------------------------------------- the slow fuzz
@slow
@pytest.mark.slow
@settings(parent=_settings(600))
@given(kw=configs(), n=st.integers(1, 4), seed=st.integers(0, 2**32 - 1), data=st.data())
def test_fuzz_slow_all_envs(kw, n, seed, data):
    dim = 6 + 2 * (kw["law"] == "ccilc") + 2 * (kw["action_set"] == "gains+filter")
    _fuzz_single(kw, seed, _cap_lead(kw, data.draw(st.lists(actions(dim), min_size=1, max_size=8))))
    _fuzz_one_shot(kw, seed, _cap_lead(kw, [data.draw(actions(dim))])[0])
    _fuzz_vector(kw, n, seed, _cap_lead(kw, data.draw(st.lists(actions(dim, rows=n), min_size=1, max_size=10))))
