"""Measurement noise drawn one trial ahead, on a helper thread (issue 13).

A noisy trial draws its members' noise blocks (``standard_normal(out=row)``, 2 x N values each, about a
tenth of a millisecond at N = 2800) before its kernel runs, serially on the calling thread at batch 1.
:class:`NoiseAhead` is a ``numpy.random.Generator`` that, when a block is taken, starts drawing the next
block of the same shape on a helper thread: numpy fills it without the GIL, so at batch 1 it overlaps the
trial's kernel and the env's Python, on the second CPU.

The numbers do not change: the helper draws the very next values of the same bit generator, in the order
the plain generator would draw them, and any other use (another method, another shape, the
``bit_generator`` or its state, a copy, a pickle) first waits for a draw in flight and puts the bit
generator back where the plain generator would be (``tests/test_noise_ahead.py`` compares the streams).
The episodes of :mod:`pdilc_gym.envs.episodes` use it for their noise generators (:func:`noise_ahead`).
"""
from __future__ import annotations

import os
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numpy as np

__all__ = ["NoiseAhead", "noise_ahead", "MIN_AHEAD_SAMPLES"]

#: Blocks of fewer values are drawn in place: the hand-over to the thread (about 30 µs) would cost more.
MIN_AHEAD_SAMPLES = 2048

_Generator = np.random.Generator
_bit_generator = _Generator.__dict__["bit_generator"].__get__  # the attribute itself (no settling)
_lock = threading.Lock()
_pool: tuple[int, ThreadPoolExecutor] | None = None  # (pid, one helper thread): a forked child makes its own


def _helper() -> ThreadPoolExecutor:
    global _pool
    with _lock:
        if _pool is None or _pool[0] != os.getpid():
            _pool = (os.getpid(), ThreadPoolExecutor(max_workers=1, thread_name_prefix="pdilc-noise"))
        return _pool[1]


def _quiesce() -> None:
    """Before a fork: let every draw in flight finish (a bit generator's lock held by the helper thread would
    stay held in the child)."""
    pool = _pool
    if pool is not None and pool[0] == os.getpid():
        pool[1].submit(int).result()  # one helper thread, first in first out: the draws before it are done


if hasattr(os, "register_at_fork"):
    os.register_at_fork(before=_quiesce)


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def noise_ahead(generator: np.random.Generator) -> np.random.Generator:
    """``generator``'s stream as a :class:`NoiseAhead` (sharing its bit generator: use only the result);
    the generator itself where the process may run on one CPU only (nothing to overlap with)."""
    return NoiseAhead(generator.bit_generator) if _cpus() > 1 else generator


class NoiseAhead(_Generator):
    """A ``numpy.random.Generator`` that draws its next ``standard_normal(out=block)`` ahead (module notes).

    Only that call, with a C-contiguous float64 ``out`` of at least :data:`MIN_AHEAD_SAMPLES` values and no
    other argument, is taken from the draw ahead (which must have the same shape); every other use gives
    exactly what a plain Generator on the same bit generator would.
    """

    def __init__(self, bit_generator) -> None:
        super().__init__(bit_generator)
        # the draw in flight: (shape, the bit generator's state before it, its future, the process)
        self._ahead: tuple[tuple, dict, Future, int] | None = None

    def standard_normal(self, size=None, dtype=np.float64, out=None):
        if (size is None and dtype is np.float64 and type(out) is np.ndarray and out.dtype == np.float64
                and out.flags.c_contiguous and out.flags.writeable and out.size >= MIN_AHEAD_SAMPLES):
            ahead, self._ahead = self._ahead, None
            block = _taken(ahead, out.shape)
            if block is None:
                _rewind(self, ahead)
                _Generator.standard_normal(self, out=out)
            else:
                np.copyto(out, block)
            self._ahead = (out.shape, _bit_generator(self).state, _helper().submit(_draw, self, out.shape), os.getpid())
            return out
        self._settle()
        return _Generator.standard_normal(self, size, dtype, out)

    def _settle(self) -> None:
        """Wait for a draw in flight and put the bit generator back where the plain generator would be."""
        ahead, self._ahead = self._ahead, None
        _rewind(self, ahead)

    @property
    def bit_generator(self):
        self._settle()
        return _bit_generator(self)

    def __reduce__(self):
        self._settle()
        return (NoiseAhead, (_bit_generator(self),))

    def __reduce_ex__(self, protocol):
        return self.__reduce__()


def _draw(gen: NoiseAhead, shape: tuple) -> np.ndarray:
    block = np.empty(shape)
    _Generator.standard_normal(gen, out=block)
    return block


def _taken(ahead: tuple | None, shape: tuple) -> np.ndarray | None:
    """The block drawn ahead if it is the one asked for (same shape, this process, drawn without error)."""
    if ahead is None or ahead[0] != shape or ahead[3] != os.getpid():
        return None
    try:
        return ahead[2].result()
    except Exception:  # (none is known) drawn again in place, from the state before it
        return None


def _rewind(gen: NoiseAhead, ahead: tuple | None) -> None:
    if ahead is None:
        return
    _, state, future, pid = ahead
    if pid == os.getpid():  # (in a forked child the draw never ran there: nothing to wait for)
        try:
            future.result()
        except Exception:  # the draw is discarded either way; its state is restored below
            pass
    _bit_generator(gen).state = state


def _settling(name: str) -> Any:
    base = getattr(_Generator, name)

    def method(self, *args, **kwargs):
        self._settle()
        return base(self, *args, **kwargs)

    method.__name__ = method.__qualname__ = name
    method.__doc__ = base.__doc__
    return method


for _name in dir(_Generator):  # every other public method settles first
    if not _name.startswith("_") and _name not in ("standard_normal", "bit_generator") and callable(getattr(_Generator, _name)):
        setattr(NoiseAhead, _name, _settling(_name))
del _name
