"""Checks of the scorer's arguments that need nothing of its runs (leaf module: policies and data files only).

:func:`pdilc_gym.baselines.score.runner.check_args` and ``check_policies`` call them before any run.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pdilc_gym.baselines.policies import POLICIES, TunedFixedPolicy, load_tuned_gains
from pdilc_gym.cli import MAX_TRIALS  # the run CLI's cap, the scorer's too

__all__ = ["check_distinct", "check_figure_names", "check_held_out", "check_seeds", "check_trials", "check_tuned_use",
           "MAX_TRIALS"]


def check_distinct(what: str, items: Sequence[Any]) -> None:
    """Refuse a repeated item (``ValueError``): a repeated policy, contour, law or seed runs the same
    episodes again, and they would be counted (and tabled) twice.

    >>> check_distinct("seed", [0, 1, 0])
    Traceback (most recent call last):
    ...
    ValueError: seed 0 given more than once (a repeat runs and counts the same episodes again)
    """
    twice = sorted(str(x) for x, n in Counter(items).items() if n > 1)
    if twice:
        raise ValueError(f"{what} {', '.join(twice)} given more than once (a repeat runs and counts the same episodes again)")


def check_seeds(seeds: Sequence[Any], what: str = "seeds") -> None:
    """One or more non-negative integers, none repeated (``ValueError``)."""
    if not len(seeds) or any(isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0 for s in seeds):
        raise ValueError(f"{what} must be one or more non-negative integers, got {list(seeds)!r}")
    check_distinct(what.rstrip("s").replace("_", " "), seeds)


def check_trials(trials: Any, what: str = "--trials") -> None:
    """An integer from 1 to :data:`MAX_TRIALS` (``ValueError``)."""
    if isinstance(trials, bool) or not (isinstance(trials, (int, np.integer)) and 1 <= trials <= MAX_TRIALS):
        raise ValueError(f"{what} must be an integer from 1 to {MAX_TRIALS}, got {trials!r}")


def check_tuned_use(policies: Sequence[str], tuned: Sequence[str], ranges: str, policies_flag: str = "--policies",
                    ranges_from: str | None = None) -> None:
    """Every ``tuned`` file is a data file of the tuner, read by a ``tuned-*`` policy of ``policies`` on the runs'
    gain ranges, and no two files stand for the same one (``ValueError``): a file nobody reads would be named in
    the report anyway.

    ``policies_flag``: the option that lists the policies (the scorer's ``--policies``, ``agents.evaluate``'s
    ``--baselines``); ``ranges_from``: where the runs' gain ranges come from when no flag sets them (then the
    remedy is another file, not ``--gain-ranges``)."""
    readers = {cls.space: name for name, cls in POLICIES.items() if isinstance(cls, type) and issubclass(cls, TunedFixedPolicy)}
    seen: dict[str, str] = {}
    for path in tuned:
        try:
            doc = load_tuned_gains(path)
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise ValueError(f"--tuned {path}: not a data file of pdilc_gym.baselines.tune ({type(exc).__name__}: "
                             f"{str(exc).splitlines()[0]})") from None
        if not (isinstance(doc, dict) and isinstance(doc.get("results"), dict)):
            raise ValueError(f"--tuned {path}: not a data file of pdilc_gym.baselines.tune (no 'results' table)")
        space = str(doc.get("space", "fixed"))
        reader = readers.get(space)
        if reader is None:
            raise ValueError(f"--tuned {path}: search space {space!r} is read by no baseline (valid: "
                             f"{', '.join(f'{k} ({v})' for k, v in readers.items())})")
        if reader not in policies:
            raise ValueError(f"--tuned {path}: the data of {reader}, which is not among the policies scored; "
                             f"add {reader} to {policies_flag} or drop the file")
        if space in seen:
            raise ValueError(f"--tuned {seen[space]} and {path} are both data of {reader}: give one")
        seen[space] = str(path)
        file_ranges = str(doc.get("gain_ranges", "standard"))
        if file_ranges != ranges:
            fix = (f"give a file tuned on {ranges!r}" if ranges_from else
                   f"add --gain-ranges {file_ranges} (or give a file tuned on {ranges!r})")
            raise ValueError(f"--tuned {path}: {reader} searched on the {file_ranges!r} gain ranges but the runs use "
                             f"{ranges!r}{f' ({ranges_from})' if ranges_from else ''}; {fix}")


def check_figure_names(contour_labels: Sequence[str]) -> None:
    """Refuse two contours whose figure file names coincide (``ValueError``): 'a b.csv' and 'a_b.csv' wrote one
    file for both, and SCORES.md showed it under both names.

    >>> check_figure_names(["a b.csv", "a_b.csv"])
    Traceback (most recent call last):
    ...
    ValueError: contours 'a b.csv' and 'a_b.csv' give the same figure file name ('a_b.csv'): rename one
    """
    from pdilc_gym.baselines.score.report import slug

    by_slug: dict[str, str] = {}
    for name in contour_labels:
        other = by_slug.setdefault(slug(name), name)
        if other != name:
            raise ValueError(f"contours {other!r} and {name!r} give the same figure file name ({slug(name)!r}): rename one")


def check_held_out(file, trained_kwargs: Mapping[str, Any], labels: Sequence[str]) -> None:
    """Refuse scoring a model on contours (``labels``) of the held-out split its record's env keywords
    (``trained_kwargs``) trained on (an rl-zoo model's ``env_kwargs``; the project's trainer refuses such runs,
    :func:`pdilc_gym.contours.procedural.trained_split_of`): its scores there would not be held out."""
    from pdilc_gym.contours.procedural import fixed_split_of, trained_split_of

    split = trained_split_of(trained_kwargs)
    seen = [label for label in labels if fixed_split_of(label) == split] if split is not None else []
    if seen:
        more = f" and {len(seen) - 1} more of its contours" if len(seen) > 1 else ""
        raise ValueError(f"{file}: the model trained on the {split} split (its record's env_kwargs: contour="
                         f"{trained_kwargs.get('contour', 'random')!r}, contour_split="
                         f"{trained_kwargs.get('contour_split', 'train')!r}): scored on {seen[0]}{more} it would not be "
                         "held out; score it on the other split or the paper contours")
