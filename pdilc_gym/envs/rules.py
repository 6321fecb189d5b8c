"""The episode rules of a step, compiled: divergence, reward, episode end (the one place of each).

:meth:`pdilc_gym.envs.episodes.EpisodeBatch.step` calls :func:`advance` once per step for the members it
stepped, whatever the batch size: two compiled passes over those members bracket the one numpy call
the rules need (``numpy.log``, numpy's log rather than the C library's, as the observation features do:
the rewards are the same numbers as numpy's expressions of the rules, bit for bit).

For member ``i`` at its trial ``j`` (contour RMS ``rms``, the previous trial's ``prev``, trial 0's ``rms0``):

* diverged: :func:`pdilc_gym.divergence.diverged` of ``rms`` against ``rms0``, with the core's finite flag
  and every metric of the trial finite;
* reward ``log_improvement``: ``log(max(prev, floor) / max(rms, floor))``; ``neg_log_rms``:
  ``-log(max(rms, floor) / max(rms0, floor))``; on the step that diverges the reward is instead the
  penalty that makes the episode's return :attr:`pdilc_gym.envs.config.EnvConfig.diverged_return`
  (its components: the law's term 0 and the penalty);
* the episode ends when it diverges (terminated) or at ``max_trials`` (terminated with
  ``end_of_run="terminate"``, else truncated).

The member state arrays (trial, return, previous RMS, done, diverged) are updated in place.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from pdilc_gym.divergence import diverged

__all__ = ["RMS_FLOOR_UM", "REWARDS", "REWARD_IS_LOG_IMPROVEMENT", "StepRules", "MemberState", "StepOutcome", "advance"]

#: Floor of RMS values inside the rewards' logs [µm] (degenerate, motionless references).
RMS_FLOOR_UM = 1e-12

#: The rewards (``EnvConfig.reward``), each with the compiled passes' flag: ``log(prev / rms)`` (True) or
#: ``-log(rms / rms0)`` (False). The one table of the rewards: a name without a rule here is not a reward.
REWARD_IS_LOG_IMPROVEMENT = {"log_improvement": True, "neg_log_rms": False}
#: Valid ``reward`` values (see the env docstring, "Rewards").
REWARDS = tuple(REWARD_IS_LOG_IMPROVEMENT)


class StepRules(NamedTuple):
    """An env configuration's constants of the rules."""

    divergence_factor: float
    log_improvement: bool  #: ``reward="log_improvement"`` (else ``"neg_log_rms"``)
    diverged_return: float  #: :attr:`EnvConfig.diverged_return`
    max_trials: int
    terminate_at_end: bool  #: ``end_of_run="terminate"``


class MemberState(NamedTuple):
    """The batch's per-member episode state (B,), updated in place."""

    trial: np.ndarray  #: int64, the trial just run after the step
    rms0_um: np.ndarray
    prev_rms_um: np.ndarray  #: the latest trial's contour RMS
    ret: np.ndarray  #: the return so far
    done: np.ndarray  #: bool
    diverged: np.ndarray  #: bool


class StepOutcome(NamedTuple):
    """The stepped members' results, (k,) in the order of ``idx``."""

    reward: np.ndarray
    base: np.ndarray  #: the law's term of the reward (0 on the diverging step)
    penalty: np.ndarray  #: the divergence penalty (0 on the other steps)
    terminated: np.ndarray
    truncated: np.ndarray
    prev_rms_um: np.ndarray  #: the previous trial's contour RMS (before this step)
    rms_ratio: np.ndarray  #: rms / rms0 (IEEE division: NaN or inf where the RMS is)


@numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy", inline="always")
def _max(a, b):  # pragma: no cover - compiled
    # numpy.maximum: NaN propagates
    return a if (a >= b or a != a) else b


@numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
def _first_pass(idx, rms, axis, peak, core_finite, factor, log_improvement, floor, trial, rms0, prev_rms, div,
                log_arg, prev_out):  # pragma: no cover - compiled
    for k in range(idx.size):
        i = idx[k]
        trial[i] += 1
        finite = (core_finite[k] and math.isfinite(rms[k]) and math.isfinite(axis[k, 0]) and math.isfinite(axis[k, 1])
                  and math.isfinite(peak[k]))
        d = diverged(rms[k], rms0[i], finite, factor)
        prev = prev_rms[i]
        prev_out[k] = prev
        safe = prev if d else _max(rms[k], floor)
        log_arg[k] = _max(prev, floor) / safe if log_improvement else safe / _max(rms0[i], floor)
        div[k] = d


@numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
def _second_pass(idx, logs, div, rms, log_improvement, diverged_return, max_trials, terminate_at_end, trial, rms0,
                 prev_rms, ret, done, diverged_out, reward, base, penalty, terminated, truncated,
                 ratio):  # pragma: no cover - compiled
    for k in range(idx.size):
        i = idx[k]
        d = div[k]
        b = logs[k] if log_improvement else -logs[k]
        p = diverged_return - ret[i] if d else 0.0
        b = 0.0 if d else b
        r = b + p
        ret[i] = ret[i] + r
        end = trial[i] >= max_trials and not d
        term = (d or end) if terminate_at_end else d
        trunc = end and not term
        done[i] = term or trunc
        prev_rms[i] = rms[k]
        diverged_out[i] = d
        reward[k] = r
        base[k] = b
        penalty[k] = p
        terminated[k] = term
        truncated[k] = trunc
        ratio[k] = rms[k] / rms0[i]


def advance(idx: np.ndarray, rms_um: np.ndarray, axis_rms_um: np.ndarray, peak_um: np.ndarray, core_finite: np.ndarray,
            rules: StepRules, state: MemberState) -> StepOutcome:
    """Apply the rules to the members ``idx`` (int64 (k,)) after their trial: its metrics (k,), (k, 2), (k,)
    and the core's finite flags (k,). Updates ``state`` at rows ``idx``; returns the members' outcome."""
    idx, rms_um, axis_rms_um, peak_um, core_finite = (  # C-contiguous: one compiled signature
        np.ascontiguousarray(idx, dtype=np.int64), np.ascontiguousarray(rms_um, dtype=float),
        np.ascontiguousarray(axis_rms_um, dtype=float), np.ascontiguousarray(peak_um, dtype=float),
        np.ascontiguousarray(core_finite, dtype=np.bool_))
    k = idx.size
    div = np.empty(k, dtype=np.bool_)
    log_arg = np.empty(k)
    prev = np.empty(k)
    _first_pass(idx, rms_um, axis_rms_um, peak_um, core_finite, float(rules.divergence_factor), rules.log_improvement,
                RMS_FLOOR_UM, state.trial, state.rms0_um, state.prev_rms_um, div, log_arg, prev)
    np.log(log_arg, out=log_arg)
    out = StepOutcome(np.empty(k), np.empty(k), np.empty(k), np.empty(k, dtype=np.bool_), np.empty(k, dtype=np.bool_),
                      prev, np.empty(k))
    _second_pass(idx, log_arg, div, rms_um, rules.log_improvement, float(rules.diverged_return), int(rules.max_trials),
                 rules.terminate_at_end, state.trial, state.rms0_um, state.prev_rms_um, state.ret, state.done,
                 state.diverged, out.reward, out.base, out.penalty, out.terminated, out.truncated, out.rms_ratio)
    return out
