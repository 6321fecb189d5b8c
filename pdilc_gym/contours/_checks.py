"""Input checks shared by the contour modules (a leaf: imports nothing of ours).

Every check raises ``TypeError`` for a wrong type and ``ValueError`` for a wrong value, naming the
argument.
"""

from __future__ import annotations

import math

import numpy as np

from pdilc_gym._checks import is_real

__all__ = ["as_float_array", "as_float", "as_point", "as_points", "as_bool", "readonly"]


def as_float_array(value, name: str) -> np.ndarray:
    """Return ``value`` as a finite float ndarray, or raise TypeError / ValueError."""
    if isinstance(value, np.ndarray) and value.dtype.kind == "f":
        arr = value
    else:
        try:
            arr = np.asarray(value)
        except Exception as exc:  # pragma: no cover - exotic inputs
            raise TypeError(f"{name} must be a real numeric array, got {type(value).__name__}") from exc
        if arr.dtype.kind not in "iuf":
            raise TypeError(
                f"{name} must be a real numeric array (int or float), got dtype {arr.dtype} "
                f"from {type(value).__name__}"
            )
        arr = arr.astype(np.float64, copy=False)
    if not np.isfinite(arr).all():
        n_bad = int(arr.size - np.count_nonzero(np.isfinite(arr)))
        raise ValueError(f"{name} contains {n_bad} non-finite value(s) (NaN or inf)")
    return arr


def as_float(value, name: str, *, positive: bool = False, nonnegative: bool = False) -> float:
    """Return ``value`` as a finite Python float, or raise TypeError / ValueError."""
    if not is_real(value):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__} {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {out!r}")
    if positive and not out > 0.0:
        raise ValueError(f"{name} must be > 0, got {out!r}")
    if nonnegative and out < 0.0:
        raise ValueError(f"{name} must be >= 0, got {out!r}")
    return out


def as_point(value, name: str) -> tuple[float, float]:
    """Return ``value`` as a point ``(x_mm, y_mm)`` of two finite floats."""
    arr = as_float_array(value, name)
    if arr.shape != (2,):
        raise ValueError(f"{name} must be a point (x_mm, y_mm) of shape (2,), got shape {arr.shape}")
    return float(arr[0]), float(arr[1])


def as_points(value, name: str, min_points: int) -> np.ndarray:
    """Return ``value`` as a new finite float array of shape (M, 2), M >= ``min_points``."""
    arr = as_float_array(value, name)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (M, 2) (columns x_mm, y_mm), got shape {arr.shape}")
    if arr.shape[0] < min_points:
        raise ValueError(f"{name} needs at least {min_points} points, got {arr.shape[0]}")
    return np.array(arr, dtype=np.float64)


def readonly(arr: np.ndarray) -> np.ndarray:
    """Return a C-contiguous read-only view (or copy) of ``arr``."""
    arr = np.ascontiguousarray(arr)
    arr.setflags(write=False)
    return arr



def as_bool(value, name: str) -> bool:
    """Return ``value`` as a Python bool, or raise TypeError (no truthiness of other types)."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a bool, got {value!r}")
    return bool(value)

