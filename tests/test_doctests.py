"""The doctests of the installed subpackages built from baselines/, agents/ and benchmarks/.

``pytest --doctest-modules`` collects the doctests of ``pdilc_gym/`` by path; the three other
folders install as ``pdilc_gym.baselines``, ``pdilc_gym.agents`` and ``pdilc_gym.benchmarks``, so
their doctests run here under those names (collecting them by path would import each module a
second time under its folder's name).
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import pdilc_gym

#: Subpackages whose modules import the rl extra at module level.
NEEDS_RL = ("pdilc_gym.agents", "pdilc_gym.benchmarks.ppo", "pdilc_gym.baselines.models")


def _modules() -> list[str]:
    names = []
    for sub in ("baselines", "agents", "benchmarks"):
        pkg = importlib.import_module(f"pdilc_gym.{sub}")
        names.append(pkg.__name__)
        names += [m.name for m in pkgutil.walk_packages(pkg.__path__, prefix=pkg.__name__ + ".")
                  if not m.name.endswith("__main__")]
    return sorted(names)


@pytest.mark.parametrize("name", _modules())
def test_module_doctests(name: str) -> None:
    try:
        module = importlib.import_module(name)
    except ImportError as exc:  # an optional extra
        if name.startswith(NEEDS_RL):
            pytest.skip(f"needs the rl extra: {exc}")
        raise
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} doctest examples failed in {name}"


def test_the_doctests_exist() -> None:
    """The scorer, the tuner and the benchmark carry doctests (so the loop above is not vacuous)."""
    attempted = 0
    for name in ("pdilc_gym.baselines.score.runner", "pdilc_gym.benchmarks.phases", "pdilc_gym.baselines.reproduce.phaselead"):
        attempted += doctest.testmod(importlib.import_module(name), verbose=False).attempted
    assert attempted >= 3
    assert pdilc_gym.__name__ == "pdilc_gym"
