"""Markers for the optional extras: a test marked ``rl``, ``tune`` or ``ray`` is skipped (with the
install command in the reason) when its extra is not installed, so the suite is green with and
without them. ``slow`` tests run only with ``PDILC_GYM_SLOW=1``."""

from __future__ import annotations

import importlib.util

import pytest

#: Marker -> the modules its tests import.
EXTRAS = {"rl": ("stable_baselines3", "torch"), "tune": ("optuna",), "ray": ("ray",)}


def pytest_collection_modifyitems(config, items):
    missing = {name: [m for m in mods if importlib.util.find_spec(m) is None] for name, mods in EXTRAS.items()}
    for item in items:
        for name, absent in missing.items():
            if absent and item.get_closest_marker(name):
                item.add_marker(pytest.mark.skip(
                    reason=f"needs the '{name}' extra (pip install -e '.[{name}]'): {', '.join(absent)} not installed"))
