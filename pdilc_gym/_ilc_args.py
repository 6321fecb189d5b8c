"""Argument checks and member grouping of :class:`pdilc_gym.ilc.ILCBatch` (internal)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pdilc_gym._checks import is_int
from pdilc_gym.contours import Contour
from pdilc_gym.laws import LawProtocol, LearningLaw
from pdilc_gym.stage import Stage, StageConfig


def _as_law(law):
    if isinstance(law, str):
        return LearningLaw(law)
    if not isinstance(law, LawProtocol):
        missing = [a for a in ("name", "gain_names", "errors", "increment") if not hasattr(law, a)]
        raise TypeError(f"law must be a law name or an object with the law protocol (LawProtocol); "
                        f"{law!r} lacks {missing}")
    return law


def _check_contour(law, contour: Contour) -> None:
    check = getattr(law, "check_contour", None)
    if check is not None:
        check(contour)


def _member_index(members, batch_size: int) -> np.ndarray:
    idx = np.asarray(members)
    if idx.ndim != 1 or idx.size == 0 or idx.dtype.kind not in "iu":
        raise ValueError(f"members must be a non-empty 1-D sequence of member indices, got {members!r}")
    idx = idx.astype(np.int64)
    if idx.min() < 0 or idx.max() >= batch_size:
        raise ValueError(f"members must be in [0, {batch_size - 1}], got {idx.tolist()}")
    uniq = np.unique(idx)
    if uniq.size != idx.size:
        raise ValueError(f"members must not repeat, got {idx.tolist()}")
    return uniq


def _rngs(rng, idx, full, batch_size):
    """The noise generators of members ``idx`` (one Generator for the batch is passed through)."""
    if rng is None or full or isinstance(rng, np.random.Generator):
        return rng
    rngs = list(rng)
    if len(rngs) != batch_size:
        raise ValueError(f"got {len(rngs)} noise generators for a batch of {batch_size}")
    return [rngs[i] for i in idx]


def _check_lead_range(lead: np.ndarray, n: int) -> None:
    if lead.size and (lead.min() < 0 or lead.max() > n - 1):
        bad = lead[(lead < 0) | (lead > n - 1)]
        raise ValueError(f"lead must be an integer number of samples from 0 to N - 1 = {n - 1} (the trial length), "
                         f"got {bad[0] if bad.size == 1 else bad.tolist()[:5]}")


def _groups(contours: Sequence[Contour]) -> list[tuple[Contour, np.ndarray]]:
    groups: dict[int, list[int]] = {}
    first: dict[int, Contour] = {}
    for i, c in enumerate(contours):
        groups.setdefault(id(c), []).append(i)
        first.setdefault(id(c), c)
    return [(first[k], np.asarray(v)) for k, v in groups.items()]


def _run_stage(stage: Stage | None, stage_config: StageConfig | None, seed) -> Stage:
    """:func:`pdilc_gym.ilc.run_ilc`'s stage (``stage``, or one of ``stage_config``), after checking it and the
    seed before any work."""
    if seed is not None and not (is_int(seed) and seed >= 0):
        raise ValueError(f"seed must be None or a non-negative integer, got {seed!r}")
    if stage is not None and stage_config is not None:
        raise ValueError("give stage or stage_config, not both (a Stage holds its own config: Stage(stage_config))")
    if stage is not None and not isinstance(stage, Stage):
        raise TypeError(f"stage must be a pdilc_gym.stage.Stage (or None), got {type(stage).__name__}")
    return stage if stage is not None else Stage(stage_config)
