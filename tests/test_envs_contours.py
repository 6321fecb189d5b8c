"""Procedural contours in the environments: contour="random[:family]" with contour_split (issue 9, item 4)."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from test_envs import assert_same, random_actions, rollout
from test_envs_vector import _compare_runs, _sync

import pdilc_gym  # noqa: F401  (registers the ids)
from pdilc_gym.contours import PROCEDURAL_FAMILIES, procedural_contour, sample_contour, split_contours
from pdilc_gym.envs import BENCH_KWARGS
from pdilc_gym.envs.config import EnvConfig


def _geometry_key(contour) -> bytes:
    """The sampled reference's exact bytes (two contours with equal keys are the same geometry)."""
    return np.stack([contour.x_mm, contour.y_mm]).tobytes()


def _names(env, seeds):
    return [env.reset(seed=s)[1]["contour"] for s in seeds]


# ---------------------------------------------------------------------- draws
def test_each_reset_draws_a_contour_from_the_seed():
    env_a = gym.make("PDILCStage-v0", contour="random", max_trials=2)
    env_b = gym.make("PDILCStage-v0", contour="random", max_trials=2)
    seq_a = _names(env_a, [3, None, None, None])
    seq_b = _names(env_b, [3, None, None, None])
    assert seq_a == seq_b  # same seed: the same sequence
    assert len(set(seq_a)) == 4  # a new contour at every reset
    assert all(n.startswith("train/") for n in seq_a)
    other = _names(env_b, [4, None, None, None])
    assert not set(other) & set(seq_a)  # another seed, other contours
    # the drawn contour is what the documented call gives from the reset's generator
    env_a.reset(seed=3)
    expected = sample_contour(np.random.default_rng(3), "any", "train")
    ref = env_a.unwrapped.trajectory()["reference_mm"]
    np.testing.assert_array_equal(ref, np.stack([expected.x_mm, expected.y_mm]))


@pytest.mark.parametrize("family", PROCEDURAL_FAMILIES)
def test_family_draws_stay_in_the_family(family):
    env = gym.make("PDILCStage-v0", contour=f"random:{family}", max_trials=1)
    obs, info = env.reset(seed=11)
    assert info["contour"].startswith(f"train/{family}/")
    c = sample_contour(np.random.default_rng(11), family, "train")
    assert info["contour"] == c.name
    np.testing.assert_array_equal(env.unwrapped.trajectory()["reference_mm"], np.stack([c.x_mm, c.y_mm]))
    assert info["contour_rms_um"] > 0 and np.isfinite(info["contour_rms_um"])


def test_train_draws_never_equal_a_fixed_contour():
    env = gym.make("PDILCStage-v0", contour="random", max_trials=1)
    fixed = {_geometry_key(c) for split in ("validation", "test") for c in split_contours(split)}
    assert len(fixed) == 4 * (20 + 50)
    seen = set()
    for seed in range(40):
        env.reset(seed=seed)
        key = env.unwrapped.trajectory()["reference_mm"].tobytes()
        assert key not in fixed
        seen.add(key)
    assert len(seen) == 40


@pytest.mark.parametrize("split, size", [("test", 50), ("validation", 20)])
def test_fixed_splits_draw_members_of_the_list(split, size):
    env = gym.make("PDILCStage-v0", contour="random:smooth", contour_split=split, max_trials=1)
    names = _names(env, [0] + [None] * 29)
    assert names == _names(gym.make("PDILCStage-v0", contour="random:smooth", contour_split=split, max_trials=1),
                           [0] + [None] * 29)
    allowed = {c.name for c in split_contours(split, "smooth")}
    assert set(names) <= allowed and len(allowed) == size
    assert len(set(names)) > 10  # uniform over the list, not one member
    # the geometry is the fixed contour's
    env.reset(seed=5)
    name = env.unwrapped._episodes._contours[0].name
    np.testing.assert_array_equal(env.unwrapped.trajectory()["reference_mm"],
                                  np.stack([procedural_contour(name).x_mm, procedural_contour(name).y_mm]))


def test_fixed_procedural_name_and_reset_option():
    env = gym.make("PDILCStage-v0", contour="test/smooth/007", max_trials=1)
    assert [env.reset(seed=s)[1]["contour"] for s in (0, 1)] == ["test/smooth/007"] * 2
    _, info = env.reset(seed=0, options={"contour": "random:arcs"})  # one episode of a random contour
    assert info["contour"].startswith("train/arcs/")
    assert env.reset(seed=0)[1]["contour"] == "test/smooth/007"


def test_trial0_of_a_fixed_procedural_contour_equals_the_core():
    from pdilc_gym.ilc import ILCBatch
    from pdilc_gym.laws import LearningLaw
    from pdilc_gym.qfilters import QFilter
    from pdilc_gym.stage import Stage

    env = gym.make("PDILCStage-v0", contour="random:mixed", contour_split="test", max_trials=1)
    _, info = env.reset(seed=2)
    c = procedural_contour(info["contour"])
    core = ILCBatch(Stage(), LearningLaw("pdilc"), c, 1, QFilter(), 1)
    assert info["contour_rms_um"] == pytest.approx(float(core.reset().contour_rms_um[0]), rel=1e-12)


# ---------------------------------------------------------------------- configuration errors
@pytest.mark.parametrize("kwargs, exc, match", [
    (dict(contour="random:spiral"), ValueError, r"unknown procedural family.*random:smooth, random:polyline"),
    (dict(contour="random", contour_split="holdout"), ValueError, r"unknown contour_split 'holdout'; valid: train"),
    (dict(contour="sector", contour_split="test"), ValueError, r"contour_split='test' needs contour='random'"),
    (dict(contour="test/smooth/999"), ValueError, r"unknown procedural contour"),
])
def test_bad_contour_settings_are_refused_at_construction(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        gym.make("PDILCStage-v0", max_trials=1, **kwargs)


def test_bad_random_reset_option_is_refused_before_any_draw():
    env = gym.make("PDILCStage-v0", contour="random", max_trials=1)
    env.reset(seed=0)
    state = env.unwrapped.np_random.bit_generator.state
    with pytest.raises(ValueError, match="unknown procedural family"):
        env.reset(options={"contour": "random:spiral"})
    assert env.unwrapped.np_random.bit_generator.state == state


def test_config_field_and_kwargs():
    cfg = EnvConfig(contour="random:arcs", contour_split="test")
    assert cfg.random_family == "arcs" and cfg.to_kwargs()["contour_split"] == "test"
    assert EnvConfig().contour_split == "train" and EnvConfig().random_family is None


# ---------------------------------------------------------------------- vector env
def test_vector_env_with_random_contours_equals_n_single_envs():
    n, kw = 3, dict(contour="random", max_trials=2, q_filter="none", noise_std_um=0.2, plant_perturbation=0.1)
    vec = gym.make_vec("PDILCStage-v0", num_envs=n, vectorization_mode="vector_entry_point", **kw)
    ref = _sync("PDILCStage-v0", n, **kw)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, -0.7, size=(7, n) + vec.single_action_space.shape).astype(np.float32)
    actions[:3, 1] = 1.0  # member 1 diverges early: autoresets at different steps draw new contours
    assert _compare_runs(vec, ref, 5, actions) >= n
    mask = np.array([False, True, True])
    out = vec.reset(seed=21, options={"reset_mask": mask})
    assert_same(out, ref.reset(seed=21, options={"reset_mask": mask}))
    assert len(set(out[1]["contour"][1:])) == 2
    for a in actions[:3]:
        assert_same(vec.step(a), ref.step(a))


# ---------------------------------------------------------------------- the benchmark preset
def test_bench_preset_draws_train_contours_and_passes_the_checkers():
    from gymnasium.utils.env_checker import check_env

    assert BENCH_KWARGS["contour"] == "random" and BENCH_KWARGS["contour_split"] == "train"
    env = gym.make("PDILCBench-v0", max_trials=3)
    names = _names(env, [0, None, None])
    assert len(set(names)) == 3 and all(n.startswith("train/") for n in names)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    test_env = gym.make("PDILCBench-v0", contour_split="test", max_trials=3)
    assert test_env.reset(seed=0)[1]["contour"].startswith("test/")
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker", reason="SB3's checker needs the rl extra")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(env.unwrapped)


def test_bench_preset_is_deterministic_and_pickles():
    kw = dict(max_trials=3)
    env_a, env_b = gym.make("PDILCBench-v0", **kw), gym.make("PDILCBench-v0", **kw)
    acts = np.array(random_actions(env_a, 3, seed=1))
    acts[:, -1] = -0.9  # leads of 15 samples (below every core bound)
    for seed in (7, None):  # seeded, then continuing both generators
        assert_same(rollout(env_a, seed, acts), rollout(env_b, seed, acts))
    fresh = pickle.loads(pickle.dumps(env_a))
    assert_same(rollout(env_a, 9, acts), rollout(fresh, 9, acts))
    env_a.reset(seed=12)
    env_a.step(acts[0])
    clone = pickle.loads(pickle.dumps(env_a))  # mid-episode
    assert_same(env_a.step(acts[1]), clone.step(acts[1]))
    assert_same(env_a.reset(), clone.reset())  # the generators (and so the next contour) travelled too


# ---------------------------------------------------------------------- focus_axis_ratio (a train-draw option)
def _axis_ratios(env, resets: int, seed: int) -> np.ndarray:
    out = []
    for k in range(resets):
        _, info = env.reset(seed=seed + k)
        out.append(np.hypot(*info["axis_rms_um"]) / info["contour_rms_um"])
    return np.asarray(out)


def test_focus_thins_the_train_draws_below_the_ratio():
    kw = dict(contour="random", max_trials=1, q_filter="none")
    plain = _axis_ratios(gym.make("PDILCStage-v0", **kw), 40, seed=100)
    focus = float(np.median(plain))
    env = gym.make("PDILCStage-v0", focus_axis_ratio=focus, focus_keep=0.1, **kw)
    focused = _axis_ratios(env, 40, seed=100)
    # kept below the ratio with probability 0.1: about 1 in 11 draws, against 1 in 2 without the option
    assert np.mean(plain >= focus) == pytest.approx(0.5, abs=0.05)
    assert np.mean(focused >= focus) >= 0.8
    # the first draw of each reset is the plain env's: a draw at or above the ratio is always kept
    above = plain >= focus
    np.testing.assert_array_equal(focused[above], plain[above])
    # reproducible, and a batched vector env equals single envs seeded seed + i
    np.testing.assert_array_equal(_axis_ratios(gym.make("PDILCStage-v0", focus_axis_ratio=focus, focus_keep=0.1, **kw),
                                               40, seed=100), focused)
    vec = gym.make_vec("PDILCStage-v0", num_envs=3, vectorization_mode="vector_entry_point", focus_axis_ratio=focus,
                       focus_keep=0.1, **kw)
    ref = _sync("PDILCStage-v0", 3, focus_axis_ratio=focus, focus_keep=0.1, **kw)
    assert_same(vec.reset(seed=7), ref.reset(seed=7))
    a = np.full((3,) + vec.single_action_space.shape, -0.8, dtype=np.float32)
    assert_same(vec.step(a), ref.step(a))  # the budget of 1: every member autoresets at the next step
    assert_same(vec.step(a), ref.step(a))


@pytest.mark.parametrize("kw, match", [
    (dict(contour="random", focus_axis_ratio=-1.0), "focus_axis_ratio must be a finite number >= 0"),
    (dict(contour="random", focus_axis_ratio=float("nan")), "focus_axis_ratio must be a finite number >= 0"),
    (dict(contour="random", focus_axis_ratio=10.0, focus_keep=0.0), r"focus_keep must be a probability in \(0, 1\]"),
    (dict(contour="random", focus_axis_ratio=10.0, focus_keep=1.5), r"focus_keep must be a probability in \(0, 1\]"),
    (dict(contour="sector", focus_axis_ratio=10.0), "it needs contour='random'.*got contour='sector'"),
    (dict(contour="random", contour_split="test", focus_axis_ratio=10.0), "contour_split='train', got .*'test'"),
])
def test_focus_bad_values_are_refused_at_construction(kw, match):
    with pytest.raises(ValueError, match=match):
        gym.make("PDILCStage-v0", **kw)


def test_the_documented_shares_of_high_axis_ratio_draws():
    """README: 4.1 % of PDILCBench-v2's train draws have |axis RMS_0| / RMS_0 above 12, 17 % with
    focus_axis_ratio=12, focus_keep=0.2 (5,120 draws); EnvConfig: about 1.3 % above 20. The README said 4.5 % and
    19 %, the docstring 2 % (a docs audit); here 512 draws each, within about three binomial errors."""
    shares = {}
    for name, kw in (("plain", {}), ("focus", dict(focus_axis_ratio=12.0, focus_keep=0.2))):
        envs = gym.make_vec("PDILCBench-v2", num_envs=64, **kw)
        ratios = []
        for r in range(8):
            _, info = envs.reset(seed=10_000 + 64 * r)
            axis = np.stack(info["axis_rms_um"])
            ratios += list(np.hypot(axis[:, 0], axis[:, 1]) / np.asarray(info["contour_rms_um"]))
        shares[name] = np.asarray(ratios)
    assert 100 * np.mean(shares["plain"] > 12) == pytest.approx(4.1, abs=2.7)
    assert 100 * np.mean(shares["plain"] > 20) == pytest.approx(1.3, abs=1.5)
    assert 100 * np.mean(shares["focus"] > 12) == pytest.approx(17.2, abs=5.0)
