"""pdilc-gym: tune position-domain iterative learning control on a simulated 2-axis stage.

Importing the package registers the Gymnasium environments (idempotently):

* ``PDILCStage-v0``: one step per ILC trial; the agent chooses the learning gains;
* ``PDILCGainTuning-v0``: one step per episode; the action fixes the gains of a whole run;
* ``PDILCBench-v2`` (and the earlier presets ``-v1``, ``-v0``, kept for their models and scores): the
  benchmark setting, ``PDILCStage-v0`` with a new procedural train contour and plant at every reset
  (:mod:`pdilc_gym.envs`).

Every id also works without the import, e.g. ``gym.make("pdilc_gym:PDILCStage-v0")``.

The physics core (numpy/scipy only in the per-trial path): :mod:`pdilc_gym.stage` (plants, PID,
batched trial simulator), :mod:`pdilc_gym.contours` (references and exact contour error),
:mod:`pdilc_gym.laws` (TDILC, PDILC, CCILC), :mod:`pdilc_gym.qfilters` (Q-filters),
:mod:`pdilc_gym.normopt` (norm-optimal reference), :mod:`pdilc_gym.ilc` (the batched ILC run) and
:mod:`pdilc_gym.lifted` (lifted convergence analysis).
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version

try:
    __version__ = _version("pdilc-gym")
except PackageNotFoundError:  # pragma: no cover - running from a source tree without install
    __version__ = "0.1.0"

from pdilc_gym.ilc import ILCBatch, run_ilc
from pdilc_gym.qfilters import QFilter
from pdilc_gym.stage import PIDGains, Stage, StageConfig

__all__ = ["__version__", "ILCBatch", "run_ilc", "QFilter", "PIDGains", "Stage", "StageConfig", "register_envs"]


def register_envs() -> None:
    """Register the environment ids with Gymnasium (safe to call more than once)."""
    from pdilc_gym.envs import register_envs as _register

    _register()


register_envs()
