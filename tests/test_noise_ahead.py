"""pdilc_gym._noise_ahead: the noise drawn one trial ahead gives the plain generator's stream, whatever the use."""
import copy
import multiprocessing
import pickle
import time

import gymnasium as gym
import numpy as np
import pytest

import pdilc_gym  # noqa: F401
import pdilc_gym._noise_ahead as na
import pdilc_gym.envs.episodes as episodes
from pdilc_gym._noise_ahead import MIN_AHEAD_SAMPLES, NoiseAhead, noise_ahead
from pdilc_gym.envs import BENCH_V2_KWARGS

N = 1500  # a block of 2 x 1500 values: drawn ahead (above MIN_AHEAD_SAMPLES)


def _pair(seed: int = 11):
    return np.random.default_rng(seed), NoiseAhead(np.random.PCG64(seed))


def _block(g, shape=(2, N)):
    out = np.empty(shape)
    g.standard_normal(out=out)
    return out


def test_blocks_are_the_plain_stream_and_drawn_ahead():
    assert 2 * N >= MIN_AHEAD_SAMPLES
    plain, ahead = _pair()
    for _ in range(6):
        np.testing.assert_array_equal(_block(ahead), _block(plain))
        assert ahead._ahead is not None and ahead._ahead[0] == (2, N)  # the next block is on its way
    small = (2, MIN_AHEAD_SAMPLES // 4)  # drawn in place: no draw ahead of it
    np.testing.assert_array_equal(_block(ahead, small), _block(plain, small))
    assert ahead._ahead is None


@pytest.mark.parametrize("use", [
    lambda g: g.normal(0.0, 2.0, size=7),
    lambda g: g.random(3),
    lambda g: g.integers(0, 1000, size=4),
    lambda g: g.standard_normal(5),
    lambda g: g.standard_normal(size=(2, N)),  # the same shape, but not into an out array
    lambda g: _block(g, (3, N)),  # another shape
    lambda g: _block(g, (2, N)).T.copy(),  # the block again (taken from the draw ahead)
    lambda g: np.array(list(g.bit_generator.state["state"].values())),  # reading the state
    lambda g: g.uniform(size=2),
    lambda g: g.permutation(9),
], ids=["normal", "random", "integers", "standard_normal-size", "standard_normal-no-out", "other-shape", "block",
        "state", "uniform", "permutation"])
def test_any_use_between_blocks_gives_the_plain_stream(use):
    plain, ahead = _pair(5)
    for _ in range(3):
        np.testing.assert_array_equal(_block(ahead), _block(plain))  # a draw ahead is in flight here
        np.testing.assert_array_equal(np.asarray(use(ahead)), np.asarray(use(plain)))
    np.testing.assert_array_equal(_block(ahead), _block(plain))


def test_a_non_contiguous_or_float32_out_is_drawn_in_place():
    plain, ahead = _pair(3)
    _block(ahead), _block(plain)
    for g in (ahead, plain):  # numpy's own refusal, and the stream is where it was
        with pytest.raises(ValueError, match="contiguous"):
            g.standard_normal(out=np.empty((2, 2 * N))[:, ::2])
    f32, ref32 = np.empty((2, N), np.float32), np.empty((2, N), np.float32)
    ahead.standard_normal(dtype=np.float32, out=f32), plain.standard_normal(dtype=np.float32, out=ref32)
    np.testing.assert_array_equal(f32, ref32)
    np.testing.assert_array_equal(_block(ahead), _block(plain))


@pytest.mark.parametrize("dup", [lambda g: pickle.loads(pickle.dumps(g)), copy.deepcopy, copy.copy],
                         ids=["pickle", "deepcopy", "copy"])
def test_copies_continue_the_plain_stream(dup):
    plain, ahead = _pair(8)
    _block(ahead), _block(plain)  # a draw ahead in flight when copied
    twin = dup(ahead)
    assert type(twin) is NoiseAhead
    expected = [_block(plain) for _ in range(2)]
    for g in (ahead, twin) if dup is not copy.copy else (twin,):  # (a shallow copy shares the bit generator)
        for want in expected:
            np.testing.assert_array_equal(_block(g), want)


def test_a_failed_draw_ahead_is_drawn_again_in_place(monkeypatch):
    plain, ahead = _pair(2)

    def broken(gen, shape):
        na._Generator.standard_normal(gen, out=np.empty(shape))  # consumes the stream, then fails
        raise MemoryError("no memory for the block")

    monkeypatch.setattr(na, "_draw", broken)
    _block(plain)
    _block(ahead)
    monkeypatch.undo()
    np.testing.assert_array_equal(_block(ahead), _block(plain))


def _child_block(ahead, conn):
    conn.send(_block(ahead))
    conn.close()


def test_a_forked_child_draws_the_plain_stream(monkeypatch):
    draw = na._draw

    def slow(gen, shape):  # the bit generator's lock held for a while, as numpy holds it while it fills
        with na._bit_generator(gen).lock:
            time.sleep(0.5)
        return draw(gen, shape)

    monkeypatch.setattr(na, "_draw", slow)
    plain, ahead = _pair(4)
    _block(ahead), _block(plain)  # a draw ahead in flight at the fork (the parent lets it finish first)
    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_child_block, args=(ahead, send))
    child.start()
    assert recv.poll(20), "the forked child did not draw (a lock held across the fork?)"
    got = recv.recv()
    child.join(60)
    assert child.exitcode == 0
    want = _block(plain)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(_block(ahead), want)  # the parent's stream is untouched by the child


def test_one_cpu_keeps_the_plain_generator(monkeypatch):
    g = np.random.default_rng(0)
    monkeypatch.setattr(na, "_cpus", lambda: 1)
    assert noise_ahead(g) is g
    monkeypatch.setattr(na, "_cpus", lambda: 2)
    wrapped = noise_ahead(g)
    assert isinstance(wrapped, NoiseAhead) and wrapped.bit_generator is g.bit_generator


def _run_env(make, steps):
    env = make()
    episodes_ = env._episodes if hasattr(env, "_episodes") else env.unwrapped._episodes
    out = [env.reset(seed=21)[0]] if isinstance(env, gym.Env) else [env.reset()]
    rng = np.random.default_rng(9)
    n = getattr(env, "num_envs", 1)
    for _ in range(steps):
        act = rng.uniform(-1, 1, (n,) + env.action_space.shape[-1:]).astype(np.float32)
        if isinstance(env, gym.Env):
            obs, rew, term, trunc, _ = env.step(act[0])
            out += [obs, np.float64(rew)]
            if term or trunc:
                out.append(env.reset()[0])
        else:
            obs, rew, _, _ = env.step(act)
            out += [obs, rew]
    kinds = {type(g) for g in episodes_.noise_rngs}
    env.close()
    return out, kinds


def _single():
    return gym.make("PDILCBench-v2", max_trials=4)


def _batched():
    vec_env = pytest.importorskip("pdilc_gym.agents.vec_env", exc_type=ImportError)  # needs SB3
    return vec_env.BatchedPDILCVecEnv(24, seed=3, **{**BENCH_V2_KWARGS, "max_trials": 3})


@pytest.mark.parametrize("make", [_single, _batched], ids=["single", "batched-24"])
def test_envs_give_the_same_numbers_with_and_without_it(make, monkeypatch):
    """The episodes' noise generators drawn ahead or not: the same observations and rewards (batch 24: the
    members' noise drawn in the kernel tasks on threads)."""
    monkeypatch.setattr(na, "_cpus", lambda: 2)  # (on a one-CPU machine too)
    with_it, kinds = _run_env(make, 9)
    assert kinds == {NoiseAhead}
    monkeypatch.setattr(episodes, "noise_ahead", lambda g: g)
    without, kinds = _run_env(make, 9)
    assert kinds == {np.random.Generator}
    assert len(with_it) == len(without)
    for a, b in zip(with_it, without):
        np.testing.assert_array_equal(a, b)
