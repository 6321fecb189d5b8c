"""Figure helpers shared by the reproduction report's plots: print resolution, plain tick labels
on log axes, atomic PNG output. Public, so that other reports can share the look."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 - after choosing the backend
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter  # noqa: E402
from mpl_toolkits.axes_grid1.inset_locator import mark_inset  # noqa: E402

from pdilc_gym._io import atomic_write  # noqa: E402

__all__ = ["DPI", "STYLE", "mark_inset", "plain", "plain_log_ticks", "plt", "save_fig"]

#: Resolution of every figure [dots per inch].
DPI = 200
STYLE = {"font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9, "legend.fontsize": 8, "xtick.labelsize": 8,
         "ytick.labelsize": 8}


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


