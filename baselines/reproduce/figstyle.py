"""Figure helpers shared by the reproduction report's plots: print size and resolution, plain tick
labels on log axes, atomic PNG output. Public, so that other reports can share the look."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 - after choosing the backend
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter  # noqa: E402
from mpl_toolkits.axes_grid1.inset_locator import mark_inset  # noqa: E402

from pdilc_gym._io import atomic_write  # noqa: E402

__all__ = ["DPI", "SMALL", "STYLE", "WIDTH_ONE", "WIDTH_TWO", "mark_inset", "plain", "plain_log_ticks", "plt",
           "save_fig"]

#: Resolution of every figure [dots per inch].
DPI = 200
#: Print widths [in]: one panel, and two panels side by side (the scorer's 5.4 and 7.6 in,
#: the latter trimmed so that the saved figure, its padding included, is at most 7.5 in wide).
WIDTH_ONE, WIDTH_TWO = 5.4, 7.3
#: The smallest font [pt] (tick labels, legends, insets, annotations), legible at print size.
SMALL = 7.5
#: Fonts [pt] of figures drawn at the size they print at: none below :data:`SMALL`.
STYLE = {"font.size": 8, "axes.titlesize": 8.5, "axes.labelsize": 8, "legend.fontsize": SMALL, "xtick.labelsize": SMALL,
         "ytick.labelsize": SMALL, "figure.titlesize": 9}


def plain(v, _pos=None) -> str:
    """A tick label as a plain number.

    >>> plain(1350.0), plain(0.2), plain(5)
    ('1350', '0.2', '5')
    """
    return f"{v:g}"


def plain_log_ticks(ax, axis: str = "y", subs=None) -> None:
    """Log-axis ticks labelled as plain numbers, no minor labels.

    ``subs`` None: 1, 2, 5 per decade when the axis spans at most three decades, else 1 per decade.
    """
    target = ax.yaxis if axis == "y" else ax.xaxis
    if subs is None:
        lo, hi = ax.get_ylim() if axis == "y" else ax.get_xlim()
        subs = (1.0, 2.0, 5.0) if lo > 0 and hi / lo <= 1e3 else (1.0,)
    target.set_major_locator(LogLocator(base=10, subs=subs))
    target.set_major_formatter(FuncFormatter(plain))
    target.set_minor_formatter(NullFormatter())


def save_fig(fig, path: Path) -> None:
    """Save a figure as PNG at :data:`DPI` atomically and close it."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight", pil_kwargs={"optimize": True})
    plt.close(fig)
    atomic_write(path, buf.getvalue())


