"""Where the time of an env step goes: the compiled kernels against everything around them.

Two passes over the same steps, both timing only what really runs:

1. **Kernel pass** (:func:`kernel_timer`): every call of a numba dispatcher (any ``@numba.njit``
   function called from Python, whichever module holds or imports it) is timed by patching
   ``numba.core.dispatcher.Dispatcher.__call__`` for the duration, except the env's own compiled
   passes (:data:`ENV_COMPILED_MODULES`: the observation features, the step rules and the divergence
   rule), which are env work like the numpy code they stand in for. A batch whose kernel calls
   :func:`pdilc_gym._kernel_api.run_tasks` spreads over threads is timed as one region instead,
   from the hand-off to the last thread's end (the wall time the step spends in kernels; the calls
   on the other threads are not added on top), charged to the kernels of its calls. Nothing else
   is instrumented, so this pass gives the step time and the kernel share that the targets use;
   everything outside the kernels is the env overhead.
2. **Profile pass** (:mod:`cProfile`, kernel timer still on): the time outside the kernels, split
   by the *module* of the function it is spent in. Time in third-party code (numpy's Python
   functions, builtins, the standard library) is charged to the first caller that is project or
   Gymnasium code, so every row is a layer of this project: compiled kernels, core, env episode
   logic, observation features, info dicts, Gymnasium. Rows are made only for layers that ran; the
   shares are of the wall time of the profiled steps, measured outside the profiler, so their sum
   over the wall time less the harness's own frames (the *coverage*) shows that nothing was lost
   (about 98 %: the profiler does not see its own switching and per-call costs). The profiler's own cost inflates
   the Python layers relative to the kernels; the kernel pass is the uninflated figure.

Grouping is by module name prefix (:data:`LAYERS`), so the breakdown survives a reorganisation of
the core's private functions; only "info dicts" looks at function names (those containing
``info``) inside the env modules.

>>> from pdilc_gym.contours import make_contour
>>> bd = breakdown(lambda: make_contour("sector", duration_s=1.0), steps=5, trials_per_step=1)
>>> max(bd["rows"], key=lambda r: r["share"])["layer"]  # building a contour is core work
'core (pdilc_gym outside envs: ILCBatch, stage, laws, Q, contours)'
>>> bool(abs(sum(r["share"] for r in bd["rows"]) - 1.0) < 1e-9)
True
"""

from __future__ import annotations

import contextlib
import cProfile
import os
import pstats
import sys
import time
import types
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["KernelTimes", "kernel_timer", "breakdown", "LAYERS", "KERNELS", "ENV_COMPILED_MODULES", "layer_of"]

#: Label of the time spent inside compiled (numba) kernels.
KERNELS = "compiled kernels (numba)"
#: Modules of compiled functions that are env work, not trial kernels: not timed as kernels, charged to
#: their layer (:data:`LAYERS`) like any Python (the observation features, the step rules and the
#: divergence rule they call).
ENV_COMPILED_MODULES = ("pdilc_gym._kernels_features", "pdilc_gym.envs.rules", "pdilc_gym.divergence")
_FEATURES = "observation features (pdilc_gym.envs.features, its compiled pass pdilc_gym._kernels_features)"
#: (module prefix, layer label), first match wins; ``None`` = the measurement harness (dropped).
LAYERS: tuple[tuple[str, str | None], ...] = (
    ("pdilc_gym.benchmarks", None),
    ("pdilc_gym.envs.features", _FEATURES),
    ("pdilc_gym._kernels_features", _FEATURES),
    ("pdilc_gym.envs", "env episode logic (pdilc_gym.envs: actions, rewards, resets)"),
    ("pdilc_gym.agents", "env episode logic (pdilc_gym.envs: actions, rewards, resets)"),
    ("pdilc_gym", "core (pdilc_gym outside envs: ILCBatch, stage, laws, Q, contours)"),
    ("gymnasium", "gymnasium env class and wrappers"),
)
INFOS = "info dicts (env functions named *info*)"


def layer_of(module: str, func: str) -> str | None | bool:
    """The layer of function ``func`` of ``module``; ``False`` for third-party code (charged upwards).

    >>> layer_of("pdilc_gym.ilc", "step")
    'core (pdilc_gym outside envs: ILCBatch, stage, laws, Q, contours)'
    >>> layer_of("pdilc_gym.envs.episodes", "_info")
    'info dicts (env functions named *info*)'
    >>> layer_of("numpy._core.fromnumeric", "mean")
    False
    """
    if module == __name__ and func in (_timed_kernel_call.__name__, _timed_threaded_region.__name__):
        return KERNELS
    for prefix, label in LAYERS:
        if module == prefix or module.startswith(prefix + "."):
            if label is not None and prefix in ("pdilc_gym.envs", "pdilc_gym.agents") and "info" in func.lower():
                return INFOS
            return label
    return False


# ---------------------------------------------------------------------------------------------
# kernel timer
# ---------------------------------------------------------------------------------------------
@dataclass
class KernelTimes:
    """Wall time [s] and calls per compiled kernel (``module.name``), accumulated while active."""

    seconds: dict[str, float] = field(default_factory=dict)
    calls: dict[str, int] = field(default_factory=dict)
    codes: set = field(default_factory=set)
    depth: int = 0
    threaded_regions: int = 0  #: batches of kernel calls spread over threads (each timed as one region)

    @property
    def total_s(self) -> float:
        return float(sum(self.seconds.values()))

    def add(self, name: str, code, dt: float) -> None:
        self.seconds[name] = self.seconds.get(name, 0.0) + dt
        self.calls[name] = self.calls.get(name, 0) + 1
        if code is not None:
            self.codes.add((code.co_filename, code.co_name))

    @contextlib.contextmanager
    def paused(self):
        """Kernel calls inside the block are not counted."""
        self.depth += 1
        try:
            yield
        finally:
            self.depth -= 1


_ACTIVE: list[KernelTimes] = []
_BASE_CALL: list[Callable] = []


def _timed_kernel_call(self, *args, **kwargs):
    """``Dispatcher.__call__`` with a wall-clock timer (outermost calls only)."""
    acc = _ACTIVE[-1] if _ACTIVE else None
    fn = getattr(self, "py_func", None)
    if acc is None or acc.depth or getattr(fn, "__module__", None) in ENV_COMPILED_MODULES:
        return _BASE_CALL[-1](self, *args, **kwargs)
    acc.depth += 1
    t = time.perf_counter()
    try:
        return _BASE_CALL[-1](self, *args, **kwargs)
    finally:
        dt = time.perf_counter() - t
        acc.depth -= 1
        acc.add(f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__name__', '?')}", getattr(fn, "__code__", None), dt)


_BASE_THREADED: list[Callable] = []


def _timed_threaded_region(pieces, threads):
    """``pdilc_gym._kernel_api._run_threaded`` with a wall-clock timer: the region counts once, split
    over its kernels by their members; the dispatcher calls inside it (any thread) are not timed again."""
    acc = _ACTIVE[-1] if _ACTIVE else None
    if acc is None or acc.depth:
        return _BASE_THREADED[-1](pieces, threads)
    acc.depth += 1
    t = time.perf_counter()
    try:
        return _BASE_THREADED[-1](pieces, threads)
    finally:
        dt = time.perf_counter() - t
        acc.depth -= 1
        acc.threaded_regions += 1
        members: dict[str, int] = {}
        for fn, idx, _ in pieces:
            k = getattr(fn, "kernel", None)
            fn = getattr(k, "py_func", fn)
            name = f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__name__', '?')}"
            members[name] = members.get(name, 0) + int(idx.size)
            acc.codes.add((fn.__code__.co_filename, fn.__code__.co_name))
        total = sum(members.values()) or 1
        for name, count in members.items():
            acc.add(name, None, dt * count / total)
        # the region's frames (its own and its nested functions': the threads' loop) are kernel time in
        # the profile pass
        code = _BASE_THREADED[-1].__code__
        for c in (code, *(k for k in code.co_consts if isinstance(k, types.CodeType))):
            acc.codes.add((c.co_filename, c.co_name))


@contextlib.contextmanager
def kernel_timer() -> Iterator[KernelTimes]:
    """Time every numba dispatcher call made from Python inside the block.

    Patches ``numba.core.dispatcher.Dispatcher.__call__`` (the base class of every ``@njit``
    function) and ``pdilc_gym._kernel_api._run_threaded`` (kernel calls spread over threads: one
    region) and restores them on exit; compiled-to-compiled calls are not affected.
    """
    from numba.core.dispatcher import Dispatcher

    from pdilc_gym import _kernel_api

    acc = KernelTimes()
    own = "__call__" in Dispatcher.__dict__
    saved = Dispatcher.__dict__.get("__call__")
    if not _BASE_CALL:
        _BASE_CALL.append(Dispatcher.__call__)
        Dispatcher.__call__ = _timed_kernel_call
        _BASE_THREADED.append(_kernel_api._run_threaded)
        _kernel_api._run_threaded = _timed_threaded_region
    _ACTIVE.append(acc)
    try:
        yield acc
    finally:
        _ACTIVE.pop()
        if not _ACTIVE and _BASE_CALL:
            if own:
                Dispatcher.__call__ = saved
            else:
                del Dispatcher.__call__
            _BASE_CALL.clear()
            _kernel_api._run_threaded = _BASE_THREADED.pop()


# ---------------------------------------------------------------------------------------------
# profile attribution
# ---------------------------------------------------------------------------------------------
def _module_names() -> dict[str, str]:
    out = {}
    for name, mod in list(sys.modules.items()):
        path = getattr(mod, "__file__", None)
        if path:
            out[os.path.realpath(path)] = name
    return out


class _Attribution:
    """Charge each profiled function's own time to its first project (or Gymnasium) ancestor.

    numba's dispatcher reports a kernel call to the profiler as a call of the kernel's Python
    function (``kernel_codes``: its ``(filename, name)``), so those entries are the kernels.
    """

    def __init__(self, raw: dict, kernel_codes: set) -> None:
        self.raw = raw
        self.kernel_codes = kernel_codes
        self.modules = _module_names()
        self._memo: dict[tuple, dict] = {}

    def owner_layer(self, key: tuple) -> str | None | bool:
        filename, _, func = key
        if (filename, func) in self.kernel_codes:
            return KERNELS
        if filename == "~":
            return False
        module = self.modules.get(os.path.realpath(filename), "")
        return layer_of(module, func) if module else False

    def label(self, key: tuple) -> str:
        module = self.modules.get(os.path.realpath(key[0]), os.path.basename(key[0]))
        return f"{module}.{key[2]}"

    def owners(self, key: tuple, visiting: frozenset = frozenset()) -> dict:
        """``{owner key or None: weight}`` summing to 1 (None: harness or no owner found)."""
        if key in self._memo:
            return self._memo[key]
        layer = self.owner_layer(key)
        if layer is not False:
            return {key if layer is not None else None: 1.0}
        callers = self.raw.get(key, (0, 0, 0, 0, {}))[4]
        weights = {c: (v[3] or v[1]) for c, v in callers.items() if c not in visiting}
        total = sum(weights.values())
        if not total:
            return {None: 1.0}
        out: dict = {}
        for c, w in weights.items():
            for owner, share in self.owners(c, visiting | {key}).items():
                out[owner] = out.get(owner, 0.0) + share * w / total
        if not visiting:
            self._memo[key] = out
        return out

    def per_layer(self) -> tuple[dict[str, float], dict[str, dict[str, float]], float]:
        """Own time [s] per layer, per layer per owner function, and the harness's time [s] (dropped:
        the measurement's own frames and the function it calls, whose callers are not profiled)."""
        layers: dict[str, float] = {}
        funcs: dict[str, dict[str, float]] = {}
        harness = 0.0
        for key, (_, _, tt, _, _) in self.raw.items():
            if tt <= 0:
                continue
            for owner, share in self.owners(key).items():
                if owner is None:
                    harness += tt * share
                    continue
                layer = self.owner_layer(owner)
                layers[layer] = layers.get(layer, 0.0) + tt * share
                name = self.label(owner)
                if name.endswith((_timed_kernel_call.__name__, _timed_threaded_region.__name__)):
                    continue  # the timer's own frame: its time counts, its name is not a kernel
                funcs.setdefault(layer, {})[name] = funcs.get(layer, {}).get(name, 0.0) + tt * share
        return layers, funcs, harness


def _rows(layers: dict[str, float], funcs: dict[str, dict[str, float]], kernel_s: float, other_s: float,
          profiled_s: float, scale: float) -> list[dict[str, Any]]:
    """One row per layer that ran: the kernel row from the kernel pass, the others the kernel pass's
    time outside the kernels split in the proportions of the profile."""
    outside = sum(v for k, v in layers.items() if k != KERNELS)
    rows = []
    for layer, secs in layers.items():
        if layer == KERNELS:
            value = kernel_s
        else:
            value = other_s * secs / outside if outside > 0 else 0.0
        if value * scale <= 0:
            continue
        top = sorted(funcs.get(layer, {}).items(), key=lambda kv: -kv[1])[:3]
        rows.append(dict(layer=layer, us_per_trial=value * scale, share=value / (kernel_s + other_s),
                         profiled_share=secs / profiled_s, top=[n for n, s in top if s > 0]))
    if kernel_s > 0 and KERNELS not in layers:
        rows.append(dict(layer=KERNELS, us_per_trial=kernel_s * scale, share=kernel_s / (kernel_s + other_s),
                         profiled_share=0.0, top=[]))
    return sorted(rows, key=lambda r: -r["us_per_trial"])


# ---------------------------------------------------------------------------------------------
# the two passes
# ---------------------------------------------------------------------------------------------
def _short(values: np.ndarray, drop_slow: bool) -> np.ndarray:
    """The steps kept: at most 3x the median of ``values`` (a longer one was preempted), or every one."""
    return values <= 3.0 * np.median(values) if drop_slow else np.ones(values.shape, dtype=bool)


def _kernel_pass(step: Callable[[], Any], steps: int, between: Callable[[], None] | None,
                 drop_slow: bool = True) -> dict[str, Any]:
    walls, kern = np.empty(steps), np.empty(steps)
    per_kernel: list[dict[str, float]] = []
    with kernel_timer() as acc:
        for i in range(steps):
            if between is not None:
                with acc.paused():
                    between()
            before = dict(acc.seconds)
            t = time.perf_counter()
            step()
            walls[i] = time.perf_counter() - t
            per_kernel.append({k: v - before.get(k, 0.0) for k, v in acc.seconds.items()})
            kern[i] = sum(per_kernel[-1].values())
    keep = _short(walls, drop_slow)  # drop steps hit by a preemption of the loaded machine
    kernels: dict[str, float] = {}
    for i in np.flatnonzero(keep):
        for k, v in per_kernel[i].items():
            kernels[k] = kernels.get(k, 0.0) + v
    return dict(walls=walls[keep], kern=kern[keep], kernels=kernels, timer=acc)


def _profile_pass(step: Callable[[], Any], steps: int, between: Callable[[], None] | None, drop_slow: bool = True):
    """One profile per step; the steps hit by a preemption are dropped: those longer than 3x the median
    (as in the kernel pass) and those whose profile missed more than 3x the median part of their wall
    time (preempted while the profiler was switching, where it sees nothing).

    Returns the merged ``pstats`` table, the wall time of the kept steps and how many were kept.
    """
    profiles, walls = [], np.empty(steps)
    with kernel_timer() as acc:
        for i in range(steps):
            if between is not None:
                with acc.paused():
                    between()
            prof = cProfile.Profile()
            t = time.perf_counter()
            prof.enable()
            step()
            prof.disable()
            walls[i] = time.perf_counter() - t
            profiles.append(prof)
    tables = [pstats.Stats(p) for p in profiles]
    unseen = np.array([max(w - t.total_tt, 0.0) for w, t in zip(walls, tables)]) / walls
    short = _short(walls, drop_slow)
    seen = short & _short(unseen, drop_slow)
    keep = np.flatnonzero(seen if seen.any() else short)
    merged = tables[keep[0]]
    for i in keep[1:]:
        merged.add(tables[i])
    return merged.stats, float(walls[keep].sum()), len(keep), acc


def _backend(kernels: KernelTimes, backend_attr: str | None) -> str:
    if kernels.calls:
        names = ", ".join(sorted(n.rsplit(".", 1)[-1] for n in kernels.calls))
        label = f"compiled (numba kernels called: {names})"
        if kernels.threaded_regions:
            label += f"; {kernels.threaded_regions} batches of kernel calls spread over threads (timed as regions)"
    else:
        label = "numpy (no compiled kernel ran)"
    return f"{label}; ILCBatch.backend = {backend_attr!r}" if backend_attr else label


def breakdown(step: Callable[[], Any], steps: int, trials_per_step: int, between: Callable[[], None] | None = None,
              backend_attr: str | None = None, drop_slow: bool = True) -> dict[str, Any]:
    """Per-layer time of ``steps`` calls of ``step()`` [µs per trial], from the two passes.

    ``between()`` runs before each step, outside every timer (e.g. a reset). ``drop_slow=False`` keeps
    every step, for a step whose cost varies by design (SB3's same-step autoreset: the members of a
    batched env end their episodes together, and that step costs many times the others, which the
    preemption rule would drop); ``steps`` should then be a whole number of those cycles. Returns:

    ``backend``
        what ran, from the kernels actually called (and ``backend_attr`` if given);
    ``step_us_per_trial``, ``kernel_us_per_trial``, ``kernel_share``, ``env_overhead_share``
        from the kernel pass (steps longer than 3x the median, i.e. preempted, dropped);
        ``env_overhead_share = 1 - kernel_share`` is everything outside the compiled kernels;
    ``kernels_us_per_trial``
        per kernel (kernel pass);
    ``rows``
        per layer that ran: ``layer``, ``us_per_trial``, ``share`` (of the step; the kernel row
        from the kernel pass, the other layers splitting the rest in the profile's proportions),
        ``profiled_share`` (share of the profiled wall time less the harness's; they sum to the coverage)
        and the ``top`` three functions;
    ``coverage``
        the part of the profiled wall time, less the harness's, attributed to a layer; the rest is
        time the profiler does not see (its switching and its per-call costs: about 2 % on a quiet
        machine, a few more on a loaded one);
    ``harness_share``
        the part of the profiled wall time in the measurement's own frames (the step function it
        calls, the kernel timer's bookkeeping), dropped from the rows;
    ``profiled_step_us_per_trial``, ``profiled_steps_kept``
        the step under the profiler (its overhead inflates the Python layers), over the steps
        kept (one profile per step; preempted steps dropped as in the kernel pass).
    """
    if steps < 1 or trials_per_step < 1:
        raise ValueError(f"steps and trials_per_step must be >= 1, got {steps} and {trials_per_step}")
    step()  # warm: first calls (compilation, caches) are not what a step costs
    a = _kernel_pass(step, steps, between, drop_slow)
    n_kept = len(a["walls"])
    kernel_s = float(a["kern"].sum()) / n_kept
    step_s = float(a["walls"].sum()) / n_kept
    raw, wall_b, n_b, acc_b = _profile_pass(step, steps, between, drop_slow)
    layers, funcs, harness_s = _Attribution(raw, a["timer"].codes | acc_b.codes).per_layer()
    scale = 1e6 / trials_per_step
    rows = _rows({k: v / n_b for k, v in layers.items()}, funcs, kernel_s, max(step_s - kernel_s, 0.0),
                 (wall_b - harness_s) / n_b, scale)
    return dict(backend=_backend(a["timer"], backend_attr), steps=steps, steps_kept=n_kept, drop_slow=drop_slow,
                trials_per_step=trials_per_step, step_us_per_trial=step_s * scale,
                kernel_us_per_trial=kernel_s * scale, kernel_share=kernel_s / step_s,
                env_overhead_share=1.0 - kernel_s / step_s,
                kernels_us_per_trial={k: v / n_kept * scale for k, v in a["kernels"].items()},
                rows=rows, coverage=sum(layers.values()) / (wall_b - harness_s), harness_share=harness_s / wall_b,
                profiled_step_us_per_trial=wall_b / n_b * scale, profiled_steps_kept=n_b)
