"""Constants, labels and text formatting shared by the reproduction report's modules."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pdilc_gym import paper
from pdilc_gym.qfilters import DEFAULT_Q_CUTOFF_HZ, DEFAULT_Q_ORDER, QFilter

#: Table 2 of the paper, sigma_max(M).
PAPER_TABLE2 = paper.TABLE2_SIGMA_MAX
#: The paper's experimental contour-RMS reductions with PID & PDILC [%] (sections 4.3.1, 4.3.2).
PAPER_REDUCTION_PCT = paper.REDUCTION_PCT
#: The paper's open-loop bandwidths of the x and y plants [Hz] (section 4.1).
PAPER_BANDWIDTH_HZ = paper.BANDWIDTH_HZ
#: PAPER-NOTES D7: |1 - alpha G| exceeds 1 from roughly this band upwards [Hz].
D7_ESTIMATE_HZ = (0.5, 0.7)

CONTOURS = ("sector", "parabola")
LAWS = ("tdilc", "pdilc", "ccilc")
TABLE2_LAWS = ("pdilc", "ccilc")
LABEL = {"pid": "PID only", "tdilc": "PID+TDILC", "pdilc": "PID+PDILC", "ccilc": "PID+CCILC",
         "norm-optimal": "norm-optimal"}
COLOR = {"pid": "0.45", "tdilc": "tab:green", "pdilc": "tab:blue", "ccilc": "tab:red", "norm-optimal": "tab:purple"}
REDUCTION_LEVELS = (90, 95, 97, 99)
CHECKPOINTS = (0, 10, 20, 50)
SWEEP_CUTOFFS_HZ = (0.2, 0.3, 0.5, 0.7, 1.0)
EXTENDED_TRIALS = 1000
LEAD = 1
TAIL_S = 0.5  # the trial's end examined in section 6 [s]
EDGE_ORDERS = (1, 2, 3)  # Butterworth orders compared at the trial's end (section 6)
COUPLING_ABLATION = ((1.0, 0.5), (1.0, 0.0), (0.0, 0.5), (0.0, 0.0))  # CCILC (kp_c, kd_c): Table 1 first
FREQ_GRID = 40001  # 0.0025 Hz resolution from 0 to the 100 Hz Nyquist rate
LOWFREQ_HZ = (0.01, 0.03, 0.07, 0.1, 0.2, 0.3, 0.5)
DEFAULT_Q = QFilter("butter", DEFAULT_Q_CUTOFF_HZ, DEFAULT_Q_ORDER)
REPO = Path(__file__).resolve().parent.parent.parent


def um(v: float) -> str:
    """An error in µm with 3-4 significant digits (``n/a`` when not finite).

    >>> um(1350.94), um(5.138), um(0.02749), um(float("nan"))
    ('1350.9', '5.14', '0.0275', 'n/a')
    """
    if not np.isfinite(v):
        return "n/a"
    if v >= 100:
        return f"{v:.1f}"
    if v >= 1:
        return f"{v:.2f}"
    return f"{v:.3g}"


def pct(v: float) -> str:
    """A percentage with one decimal."""
    return "n/a" if not np.isfinite(v) else f"{v:.1f}"


def s4(v: float, digits: int = 4) -> str:
    """A dimensionless number with ``digits`` decimals."""
    return "n/a" if not np.isfinite(v) else f"{v:.{digits}f}"


def hz(v) -> str:
    """A first-exceedance frequency [Hz], or the sentence for 'never'."""
    return "never (<= 1 everywhere)" if v is None else f"{v:.3f}"


def trials_to(curve, level: float) -> str:
    """Trials a learning curve needs for a ``level`` % reduction, as text."""
    t = curve.trials_to_reduction(level)
    return f"not within {len(curve.contour_rms_um) - 1}" if t is None else str(t)


def rms_at(curve, trial: int) -> float:
    """Contour RMS [µm] of a learning curve at ``trial`` (NaN beyond its end)."""
    r = curve.contour_rms_um
    return float(r[trial]) if trial < len(r) else float("nan")


def table(header: list[str], rows: list[list[str]]) -> list[str]:
    """A Markdown table as lines (``|`` in cells escaped).

    >>> table(["a", "b"], [["1", "x|y"]])
    ['| a | b |', '|---|---|', '| 1 | x\\\\|y |']
    """
    def cell(c) -> str:
        return str(c).replace("|", "\\|")

    out = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(cell(c) for c in row) + " |" for row in rows]
    return out


def causal(q: QFilter) -> bool:
    """True for the causal Q variants (everything but the zero-phase Butterworth)."""
    return q.kind != "butter"


def q_edges(q: QFilter) -> str:
    """How a Q-filter treats the trial's ends, in words."""
    if q.kind == "butter":
        return "zero-phase (forward-backward), Gustafsson edges"
    if q.kind == "none":
        return "none (identity)"
    return "causal, zero initial conditions"


def q_name(q: QFilter) -> str:
    """A short reader's name of a Q-filter.

    >>> q_name(QFilter("butter", 0.7, 3)), q_name(QFilter("paper-eq17"))
    ('butter 3, 0.7 Hz', 'eq. 17 as printed')
    """
    if q.kind == "butter":
        d = " (default)" if math.isclose(q.cutoff_hz, DEFAULT_Q_CUTOFF_HZ) else ""
        return f"butter {q.order}, {q.cutoff_hz:g} Hz{d}"
    return {"none": "none", "paper-eq17": "eq. 17 as printed", "paper-eq17-dc": "eq. 17 + unity DC"}[q.kind]
