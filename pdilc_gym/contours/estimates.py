"""Contour-error estimates and cross-coupling gains for the CCILC law (a leaf module).

Koren's tangent-line estimate and Koren and Lo's circular estimate, evaluated from a contour's
sampled tangent direction ``theta`` (rad) and signed curvature ``kappa`` (1/mm) and the axis errors
``e = reference - measured`` (mm). These are approximations for the learning law, not for scoring
(PAPER-NOTES D4); :meth:`pdilc_gym.contours.Contour.tangent_error_estimate_mm` and friends call
them with the contour's own arrays.

Sign convention: ``eps = -Cx ex + Cy ey``; ``eps > 0`` when the reference lies to the left of the
measured point relative to the direction of motion (the measured point is to the right of the
path).
"""

from __future__ import annotations

import numpy as np

__all__ = ["coupling_gains", "tangent_error_estimate_mm", "circular_error_estimate_mm", "COUPLING_KINDS"]

#: Valid values of ``kind`` in :func:`coupling_gains`.
COUPLING_KINDS = ("tangent", "circular")


def coupling_gains(tangent_rad, curvature_per_mm, ex_mm=None, ey_mm=None, kind="tangent"):
    """Cross-coupling gains ``(Cx, Cy)`` with ``eps = -Cx ex + Cy ey``.

    ``kind="tangent"`` (Koren): ``Cx = sin(theta)``, ``Cy = cos(theta)``; the errors are not
    needed.  ``kind="circular"`` (Koren and Lo): ``Cx = sin(theta) - kappa ex / 2``,
    ``Cy = cos(theta) + kappa ey / 2`` (``kappa`` signed).

    Parameters
    ----------
    tangent_rad, curvature_per_mm : ndarray, shape (N,)
        Tangent direction (rad) and signed curvature (1/mm) of the reference at each sample.
    ex_mm, ey_mm : ndarray, shape (..., N), optional
        Axis errors, reference minus measured (mm); required for ``kind="circular"``.
    kind : {"tangent", "circular"}

    Returns
    -------
    Cx, Cy : ndarray
        Shape (N,) for ``"tangent"``, the broadcast shape of the errors for ``"circular"``
        (dimensionless).

    Examples
    --------
    >>> cx, cy = coupling_gains(np.array([0.0]), np.array([0.1]), np.array([0.2]), np.array([0.4]), "circular")
    >>> round(float(cx[0]), 12), round(float(cy[0]), 12)
    (-0.01, 1.02)
    """
    if kind == "tangent":
        return np.sin(tangent_rad), np.cos(tangent_rad)
    if kind == "circular":
        if ex_mm is None or ey_mm is None:
            raise ValueError("kind='circular' needs ex_mm and ey_mm (the gains depend on the errors)")
        return np.sin(tangent_rad) - 0.5 * curvature_per_mm * ex_mm, np.cos(tangent_rad) + 0.5 * curvature_per_mm * ey_mm
    raise ValueError(f"kind must be 'tangent' or 'circular', got {kind!r}")


def tangent_error_estimate_mm(tangent_rad, ex_mm, ey_mm):
    """Koren's signed tangent-line estimate ``eps = -sin(theta) ex + cos(theta) ey`` (mm).

    ``|eps|`` is exact for a straight segment.

    Examples
    --------
    >>> float(tangent_error_estimate_mm(np.array([0.0]), np.array([0.0]), np.array([0.1]))[0])
    0.1
    """
    return -np.sin(tangent_rad) * ex_mm + np.cos(tangent_rad) * ey_mm


def circular_error_estimate_mm(tangent_rad, curvature_per_mm, ex_mm, ey_mm):
    """Koren and Lo's circular estimate ``eps = -Cx ex + Cy ey`` with the circular gains (mm).

    Equals the tangent estimate plus ``kappa (ex^2 + ey^2) / 2``; the same on lines (``kappa = 0``).

    Examples
    --------
    >>> e = circular_error_estimate_mm(np.array([0.0]), np.array([0.05]), np.array([0.0]), np.array([0.2]))
    >>> round(float(e[0]), 12)   # 0.2 + 0.05 * 0.04 / 2
    0.201
    """
    cx, cy = coupling_gains(tangent_rad, curvature_per_mm, ex_mm, ey_mm, kind="circular")
    return -cx * ex_mm + cy * ey_mm
