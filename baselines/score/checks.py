"""Checks of the scorer's arguments that need nothing of its runs (leaf module: policies and data files only).

:func:`pdilc_gym.baselines.score.runner.check_args` and ``check_policies`` call them before any run.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from pdilc_gym.baselines.policies import POLICIES, TunedFixedPolicy, load_tuned_gains

__all__ = ["check_distinct", "check_tuned_use"]


def check_distinct(what: str, items: Sequence[Any]) -> None:
    """Refuse a repeated item (``ValueError``): a repeated policy, contour, law or seed runs the same
    episodes again, and they would be counted (and tabled) twice.

    >>> check_distinct("seed", [0, 1, 0])
    Traceback (most recent call last):
    ...
    ValueError: seed 0 given more than once (a repeat runs and counts the same episodes again)
    """
    items = list(items)
    twice = sorted({str(x) for x in items if items.count(x) > 1})
    if twice:
        raise ValueError(f"{what} {', '.join(twice)} given more than once (a repeat runs and counts the same episodes again)")


def check_tuned_use(policies: Sequence[str], tuned: Sequence[str], ranges: str) -> None:
    """Every ``tuned`` file is read by a ``tuned-*`` policy of ``policies`` on the runs' gain ranges, and no two
    files stand for the same one (``ValueError``): a file nobody reads would be named in the report anyway."""
    readers = {cls.space: name for name, cls in POLICIES.items() if isinstance(cls, type) and issubclass(cls, TunedFixedPolicy)}
    seen: dict[str, str] = {}
    for path in tuned:
        doc = load_tuned_gains(path)
        space = str(doc.get("space", "fixed"))
        reader = readers.get(space)
        if reader is None:
            raise ValueError(f"--tuned {path}: search space {space!r} is read by no baseline (valid: "
                             f"{', '.join(f'{k} ({v})' for k, v in readers.items())})")
        if reader not in policies:
            raise ValueError(f"--tuned {path}: the data of {reader}, which is not among the policies scored; "
                             f"add {reader} to --policies or drop the file")
        if space in seen:
            raise ValueError(f"--tuned {seen[space]} and {path} are both data of {reader}: give one")
        seen[space] = str(path)
        file_ranges = str(doc.get("gain_ranges", "standard"))
        if file_ranges != ranges:
            raise ValueError(f"--tuned {path}: {reader} searched on the {file_ranges!r} gain ranges but the runs use "
                             f"{ranges!r}; add --gain-ranges {file_ranges} (or give a file tuned on {ranges!r})")
