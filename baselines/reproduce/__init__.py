"""Paper reproduction report (issue 2): Ling et al. (2018), PID + PDILC versus PID + CCILC, and
phase-lead learning beyond the paper.

Runs the paper's setting on the simulated stage and writes ``DIR/REPRODUCTION.md`` and
``DIR/figures/reproduction_*.png``, putting every number we reproduce beside the paper's
(``PAPER-NOTES.md``, decisions D1-D11):

1. the setup as used (plants, PID, Ts, N, contours, Table 1 gains, lead, Q-filter);
2. Table 2, sigma_max(M) of the lifted learning matrix, for several Q-filters;
3. the frequency-domain learning condition |Q (1 - z^lambda L G)| <= 1;
4. learning curves (contour RMS versus trial) and trials to the paper's reductions;
5. PDILC versus CCILC in simulation;
6. contour plots like the paper's Figs. 6 and 8;
7. what differs from the paper and why, with a Q-cutoff sweep;
8. beyond the paper: phase-lead learning over (lead, Q cutoff).

Layout: :mod:`~pdilc_gym.baselines.reproduce.compute` (every number, one :class:`Results`; section 8 in
:mod:`~pdilc_gym.baselines.reproduce.phaselead`), ``render_*`` (text, one function per section),
:mod:`~pdilc_gym.baselines.reproduce.plots` and :mod:`~pdilc_gym.baselines.reproduce.plots_phaselead` (figures, helpers
in :mod:`~pdilc_gym.baselines.reproduce.figstyle`), :mod:`~pdilc_gym.baselines.reproduce.cli`.

Usage::

    python -m pdilc_gym.baselines.reproduce --out docs              # the committed copy (docs/REPRODUCTION.md)
    python -m pdilc_gym.baselines.reproduce --out /tmp/r --quick    # 10 trials, no norm-optimal, coarse grids

Every file is written atomically (a temporary file in the same directory, then ``os.replace``).
Progress goes to stderr (tqdm).
"""

from pdilc_gym.baselines.reproduce._common import PAPER_REDUCTION_PCT, PAPER_TABLE2
from pdilc_gym.baselines.reproduce.cli import build_parser, main
from pdilc_gym.baselines.reproduce.compute import Results, compute
from pdilc_gym.baselines.reproduce.numerics import top_sv as _top_sv  # noqa: F401 - kept for callers of the old module
from pdilc_gym.baselines.reproduce.render import render

__all__ = ["PAPER_REDUCTION_PCT", "PAPER_TABLE2", "Results", "build_parser", "compute", "main", "render"]
