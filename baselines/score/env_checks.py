"""Checks of the scorer's settings against what its runs' envs build (before any run): the Q filters of the
trial lengths, and a tuned file's settings in the action ranges. Called by :mod:`pdilc_gym.baselines.score.cli`
and ``runner.check_policies``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from pdilc_gym._checks import is_real
from pdilc_gym.baselines.policies import POLICIES

__all__ = ["check_q_filters", "check_tuned_entries", "check_tuned_values"]


def check_q_filters(env_options: Mapping[str, Any], contours: Sequence[Any], policies: Sequence[str]) -> None:
    """The Q operators the runs' envs build (:func:`pdilc_gym.envs.episodes.check_q_operators`: the configured filter
    and, with a ``gains+filter`` action set, every cutoff of the action) for each trial length of ``contours``, so
    that one the filter cannot realise is refused before any run (``q_cutoff_hz=1e-9`` failed every run)."""
    from pdilc_gym.baselines.score.runner import resolve_contour
    from pdilc_gym.contours import make_contour
    from pdilc_gym.envs.config import EnvConfig
    from pdilc_gym.envs.episodes import check_q_operators

    cfg = EnvConfig.from_kwargs(**{k: v for k, v in env_options.items() if k != "coupling"})
    grid = env_options.get("action_set") == "gains+filter" or (
        "action_set" not in env_options and any(getattr(POLICIES.get(n), "action_set", None) == "gains+filter"
                                                for n in policies))
    for n in sorted({(make_contour(c) if isinstance(c, str) else c).n_samples for c in map(resolve_contour, contours)}):
        check_q_operators(cfg, n, grid)


def check_tuned_values(entry: Any, law: str, cls: type, ranges: str, where: str) -> None:
    """A tuned entry's setting as the env's action map reads it (the one check of the ranges): numbers, finite, in the
    action's ranges; refused here, not by each run (NaN, -5 or 1e300 failed every run; a string "0.2" was read)."""
    from pdilc_gym.envs.features import ActionMap

    gains = entry.get("gains") if isinstance(entry, Mapping) else None
    setting = dict(gains) if isinstance(gains, Mapping) else {}
    if cls.action_set == "gains+filter":
        setting.update(lead=entry.get("lead"), q_cutoff_hz=entry.get("q_cutoff_hz"))
    bad = [k for k, v in setting.items() if not is_real(v)]
    if not isinstance(gains, Mapping) or bad:
        what = ", ".join(f"{k}={setting[k]!r}" for k in bad) + (" must be a number" if len(bad) == 1 else " must be numbers")
        raise ValueError(f"{where}: {what if bad else 'gains must be a JSON object of the gains'}")
    try:
        ActionMap(law, cls.action_set or "gains", gain_ranges=ranges).gains_to_action(setting)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None


def check_tuned_entries(name: str, contour_labels: Sequence[str], laws: Sequence[str], tuned: Sequence[str],
                        ranges: str) -> None:
    """The tuned policy ``name``'s data (``--tuned`` files or the packaged one) has an entry for each (contour row,
    law) it will run, and each entry's setting is in the action ranges (:func:`check_tuned_values`)."""
    from pdilc_gym.baselines.policies import _row_contour, load_tuned, supported_laws, tune_command

    cls = POLICIES[name]
    doc, where = load_tuned(cls.space, tuned, ranges)
    for label in contour_labels:
        row = _row_contour(label)
        for law in (law for law in laws if law in supported_laws(name)):
            if law not in doc["results"].get(row, {}):
                raise ValueError(f"{where} has no entry for contour {row!r} and law {law!r} ({name}); "
                                 f"regenerate it with {tune_command(cls.space, ranges)}")
            check_tuned_values(doc["results"][row][law], law, cls, ranges, f"{where} [{row}][{law}]")
