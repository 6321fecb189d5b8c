"""``render_mode="rgb_array"``: a picture of the reference, the measured contour and the learning curve.

Drawn with matplotlib's Agg canvas directly (no pyplot, no global state, no display needed).

>>> import numpy as np
>>> from pdilc_gym.envs.render import render_frame
>>> t = np.linspace(0, 1, 200)
>>> ref = np.stack([t, t**2])
>>> frame = render_frame(ref, ref + 1e-3, [10.0, 5.0, 2.0], "demo")
>>> frame.shape, frame.dtype
((360, 720, 3), dtype('uint8'))
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["render_frame", "FRAME_SIZE_PX"]

#: Size of a rendered frame (width, height) [pixels].
FRAME_SIZE_PX = (720, 360)


def render_frame(reference_mm: np.ndarray, position_mm: np.ndarray, rms_history_um: Sequence[float], title: str = "",
                 size_px: tuple[int, int] = FRAME_SIZE_PX) -> np.ndarray:
    """An (H, W, 3) uint8 picture.

    Left: the reference (grey) and the stage's true path (blue) with the contour error magnified by a
    stated factor (micrometre errors are invisible at millimetre scale). Right: the contour RMS
    per trial so far [µm], log scale.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    width, height = size_px
    dpi = 100
    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax_path, ax_rms = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.1, 1.0]})
    ref = np.asarray(reference_mm, dtype=float)
    pos = np.asarray(position_mm, dtype=float)
    err = pos - ref
    span = float(np.ptp(ref, axis=1).max()) or 1.0
    peak = float(np.nanmax(np.abs(err))) if np.isfinite(err).any() else 0.0
    gain = _nice_gain(0.08 * span / peak) if peak > 0 and np.isfinite(peak) else 1.0
    shown = ref + gain * np.nan_to_num(err, nan=0.0, posinf=0.0, neginf=0.0)
    ax_path.plot(ref[0], ref[1], color="0.6", lw=2.0, label="reference")
    ax_path.plot(shown[0], shown[1], color="tab:blue", lw=1.0, label=f"stage path (error x{gain:g})")
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.set_xlabel("x [mm]")
    ax_path.set_ylabel("y [mm]")
    ax_path.legend(loc="best", fontsize=7)
    ax_path.set_title(title, fontsize=9)
    hist = np.asarray(list(rms_history_um), dtype=float)
    trials = np.arange(hist.size)
    good = np.isfinite(hist) & (hist > 0)
    if good.any():
        ax_rms.semilogy(trials[good], hist[good], "o-", color="tab:red", ms=3)
    ax_rms.set_xlabel("trial")
    ax_rms.set_ylabel("contour RMS [µm]")
    ax_rms.set_xlim(-0.5, max(1, hist.size - 1) + 0.5)
    ax_rms.grid(True, which="both", alpha=0.3)
    if hist.size:
        last = hist[-1]
        ax_rms.set_title(f"trial {hist.size - 1}: {last:.4g} µm", fontsize=9)
    fig.tight_layout()
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba())
    return np.array(rgba[..., :3], dtype=np.uint8)


def _nice_gain(x: float) -> float:
    """The largest 1-2-5 number not above ``x`` (at least 1)."""
    if not np.isfinite(x) or x <= 1:
        return 1.0
    exp = np.floor(np.log10(x))
    for m in (5.0, 2.0, 1.0):
        if m * 10**exp <= x:
            return float(m * 10**exp)
    return float(10**exp)
