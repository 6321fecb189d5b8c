"""The whole report text, section by section, from :class:`~pdilc_gym.baselines.reproduce.compute.Results`."""

from __future__ import annotations

from pdilc_gym.baselines.reproduce.render_differences import section_differences, section_sweep, section_trailer
from pdilc_gym.baselines.reproduce.render_paper import (
    section_frequency,
    section_header,
    section_qfilter,
    section_setup,
    section_table2,
)
from pdilc_gym.baselines.reproduce.render_phaselead import section_phaselead
from pdilc_gym.baselines.reproduce.render_results import section_contours, section_learning, section_versus, section_why_slow

__all__ = ["render"]


def render(res, figs: dict, cmd: str, commit: str, version: str, runtime_s: float) -> str:
    """REPRODUCTION.md as one string (sections 1-8 and the closing line)."""
    L = section_header(res, cmd, commit, version, runtime_s)
    L += section_setup(res) + section_qfilter(res) + section_table2(res) + section_frequency(res, figs)
    L += section_learning(res, figs) + section_why_slow(res) + section_versus(res) + section_contours(res, figs)
    L += section_differences(res) + section_sweep(res) + section_phaselead(res, figs) + section_trailer(res)
    return "\n".join(L)
