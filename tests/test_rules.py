"""The compiled step rules (pdilc_gym.envs.rules) and divergence rule (pdilc_gym.divergence) against the
rules written out in numpy: the same numbers bit for bit, on members in any order, NaN and overflow."""

import numpy as np
import pytest

from pdilc_gym.divergence import diverged, is_diverged
from pdilc_gym.envs.rules import RMS_FLOOR_UM, MemberState, StepRules, advance


def _numpy_divergence(rms, rms0, finite, factor):
    with np.errstate(invalid="ignore", over="ignore"):
        return ~np.asarray(finite, dtype=bool) | ~(np.asarray(rms, dtype=float) <= factor * np.asarray(rms0, dtype=float))


def _numpy_rules(idx, rms, axis, peak, core_finite, rules, trial, rms0, prev_rms, ret):
    """The rules as numpy expressions (the env's code before they were compiled)."""
    trial = trial[idx] + 1
    rms0, prev = rms0[idx], prev_rms[idx].copy()
    finite = core_finite & np.isfinite(rms) & np.isfinite(axis).all(axis=1) & np.isfinite(peak)
    div = _numpy_divergence(rms, rms0, finite, rules.divergence_factor)
    safe = np.where(div, prev, np.maximum(rms, RMS_FLOOR_UM))
    if rules.log_improvement:
        base = np.log(np.maximum(prev, RMS_FLOOR_UM) / safe)
    else:
        base = -np.log(safe / np.maximum(rms0, RMS_FLOOR_UM))
    ret = ret[idx]
    penalty = np.where(div, rules.diverged_return - ret, 0.0)
    base = np.where(div, 0.0, base)
    reward = base + penalty
    end = (trial >= rules.max_trials) & ~div
    terminated = div | end if rules.terminate_at_end else div
    truncated = end & ~terminated
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        ratio = rms / rms0
    return dict(reward=reward, base=base, penalty=penalty, terminated=terminated, truncated=truncated, prev=prev,
                ratio=ratio, trial=trial, ret=ret + reward, done=terminated | truncated, div=div)


@pytest.mark.parametrize("log_improvement", [True, False])
@pytest.mark.parametrize("terminate_at_end", [True, False])
def test_advance_equals_the_numpy_rules(log_improvement, terminate_at_end):
    rng = np.random.default_rng(7)
    b, max_trials = 40, 5
    rules = StepRules(10.0, log_improvement, -(np.log(10.0) + 1.0) - 0.5, max_trials, terminate_at_end)
    branches = set()
    for _ in range(30):
        idx = rng.permutation(b)[: rng.integers(1, b + 1)].astype(np.int64)  # any members, any order
        k = idx.size
        rms0 = rng.uniform(0.5, 100.0, b)
        rms0[rng.random(b) < 0.05] = 0.0  # a motionless reference: the floors
        prev = rng.uniform(0.01, 200.0, b)  # a trial's RMS: finite, > 0
        rms = rms0[idx] * rng.choice([0.3, 1.0, 9.99, 10.0, 10.01, 1e3], k) * rng.uniform(0.5, 1.5, k)
        rms[rng.random(k) < 0.1] = np.nan
        rms[rng.random(k) < 0.05] = np.inf
        rms[rng.random(k) < 0.05] = 1e308  # factor * rms0 overflows nowhere, rms / rms0 may
        rms[rng.random(k) < 0.05] = 0.0
        axis = rng.uniform(0.0, 50.0, (k, 2))
        axis[rng.random((k, 2)) < 0.05] = np.nan
        peak = rng.uniform(0.0, 200.0, k)
        peak[rng.random(k) < 0.05] = np.inf
        core_finite = rng.random(k) > 0.1
        trial = rng.integers(0, max_trials, b).astype(np.int64)
        ret = rng.normal(0.0, 2.0, b)
        want = _numpy_rules(idx, rms, axis, peak, core_finite, rules, trial, rms0, prev, ret)
        state = MemberState(trial.copy(), rms0.copy(), prev.copy(), ret.copy(), np.zeros(b, bool), np.zeros(b, bool))
        with np.errstate(all="raise"):  # the compiled rules warn nowhere (numpy's log gets no argument <= 0)
            got = advance(idx, rms, axis, peak, core_finite, rules, state)
        for name in ("reward", "base", "penalty", "terminated", "truncated", "ratio"):
            value = getattr(got, {"ratio": "rms_ratio"}.get(name, name))
            np.testing.assert_array_equal(value, want[name], err_msg=name, strict=True)
        np.testing.assert_array_equal(got.prev_rms_um, want["prev"])
        assert np.array_equal(np.signbit(got.reward), np.signbit(want["reward"]))  # -0.0 + 0.0 is +0.0 in both
        np.testing.assert_array_equal(state.trial[idx], want["trial"])
        np.testing.assert_array_equal(state.ret[idx], want["ret"])
        np.testing.assert_array_equal(state.done[idx], want["done"])
        np.testing.assert_array_equal(state.diverged[idx], want["div"])
        np.testing.assert_array_equal(state.prev_rms_um[idx], rms)
        others = np.setdiff1d(np.arange(b), idx)  # members not stepped keep their state
        np.testing.assert_array_equal(state.trial[others], trial[others])
        np.testing.assert_array_equal(state.ret[others], ret[others])
        np.testing.assert_array_equal(state.prev_rms_um[others], prev[others])
        assert not state.done[others].any()
        branches.update(want["div"].tolist())
    assert branches == {True, False}  # both branches ran


def test_advance_diverged_step_brings_the_return_to_the_diverged_return():
    rules = StepRules(10.0, True, -3.25, 20, True)
    state = MemberState(np.array([3]), np.array([2.0]), np.array([1.5]), np.array([0.8]), np.zeros(1, bool),
                        np.zeros(1, bool))
    out = advance(np.array([0]), np.array([25.0]), np.ones((1, 2)), np.ones(1), np.array([True]), rules, state)
    assert out.terminated[0] and not out.truncated[0] and out.base[0] == 0.0
    assert out.penalty[0] == -3.25 - 0.8 and state.ret[0] == 0.8 + (-3.25 - 0.8)
    assert state.trial[0] == 4 and state.diverged[0] and state.done[0] and state.prev_rms_um[0] == 25.0


def test_is_diverged_equals_the_numpy_rule_and_broadcasts():
    rng = np.random.default_rng(3)
    rms = rng.choice([0.5, 9.99, 10.0, 10.01, np.nan, np.inf, -np.inf, 1e308], (4, 6))
    rms0 = rng.choice([1.0, 0.0, 1e300, np.nan], 6)
    finite = rng.random((4, 1)) > 0.3
    for factor in (10, 10.0, 1.5, np.float32(4.0)):
        got = is_diverged(rms, rms0, finite, factor)
        assert got.dtype == bool and got.shape == (4, 6)
        np.testing.assert_array_equal(got, _numpy_divergence(rms, rms0, finite, float(factor)))
    assert is_diverged(11.0, 1.0).shape == () and bool(is_diverged(11.0, 1.0))
    assert diverged(10.0, 1.0, True, 10.0) is False and diverged(np.nan, 1.0, True, 10.0) is True
    assert diverged(1.0, 1.0, False, 10.0) is True
    np.testing.assert_array_equal(is_diverged(np.ones(3) * 1e9, 1.0, factor=None), [False] * 3)
    np.testing.assert_array_equal(is_diverged(np.ones(2), 1.0, [True, False], factor=None), [False, True])
    with pytest.raises(ValueError, match="factor must be a finite number > 1"):
        is_diverged(1.0, 1.0, factor=1.0)
