"""PDILC, the position-domain law (eq. 6, D6): x as TDILC, y learns in the master's position domain.

The master x learns as :mod:`~pdilc_gym.laws.tdilc`; the slave y learns from the position-domain
error ``e_y(k) = y_ref(x_j(k)) - y_j(k)`` with ``alpha_y(k) = kp + ki dx(k)/2 + kd/dx(k)``,
``beta_y(k) = ki dx(k)/2 - kd/dx(k)``, ``dx(k) = max(|x_j(k) - x_j(k-1)|, dx_floor_mm)`` (the
master's measured increment), all evaluated at ``k + lead``. The contour must give y as a
function of x.

The lifted analysis linearises about the reference: dx from the reference master increment and
the cross term ``-(dy/dx) e_x`` of the linearised position-domain error.

>>> from pdilc_gym.laws import LearningLaw
>>> LearningLaw("pdilc").uses_position_domain
True
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from pdilc_gym._kernels import LAW_PDILC
from pdilc_gym.laws.base import PIDTypeLaw, pid_learning_coefficients, register_law, shifted

__all__ = ["PDILC"]


@register_law
@dataclass(frozen=True)
class PDILC(PIDTypeLaw):
    """Position-domain ILC (gains ``kp_x .. kd_y``; y's ``ki`` per mm^2, ``kd`` dimensionless)."""

    name: str = "pdilc"
    uses_position_domain: ClassVar[bool] = True
    kernel_code: ClassVar[int] = LAW_PDILC

    def errors(self, contour, measured_mm):
        """``e_x = x_ref - x``; ``e_y = y_ref(x) - y`` against the measured master position (D6)."""
        err = super().errors(contour, measured_mm)
        err[:, 1] = contour.y_ref_of_x_mm(measured_mm[:, 0]) - measured_mm[:, 1]
        return err

    def _y_coefficients(self, g, measured_mm, lead, ts_s):
        x = measured_mm[:, 0]
        dx = np.abs(np.diff(x, axis=-1, prepend=x[:, :1]))
        dx = np.maximum(dx, self.dx_floor_mm)
        return pid_learning_coefficients(g[:, 3:4], g[:, 4:5], g[:, 5:6], shifted(dx, lead))

    def _lifted_y(self, contour, g, lead, ts_s):
        xd = contour.x_mm
        n = xd.size
        dx = np.maximum(np.abs(np.diff(xd, prepend=xd[:1])), self.dx_floor_mm)
        dx_lead = dx[np.clip(np.arange(n) + lead, 0, n - 1)]
        ay, by = pid_learning_coefficients(g[3], g[4], g[5], dx_lead)
        return ay, by, np.asarray(contour.dydx_ref(xd), dtype=float)

    def _frequency_step(self, axis, contour, ts_s):
        if axis == 0:
            return ts_s
        if contour is None:
            raise ValueError("frequency_check for pdilc needs the contour (for the master increment)")
        dx = np.abs(np.diff(contour.x_mm))
        return max(float(np.median(dx[dx > 0])) if np.any(dx > 0) else self.dx_floor_mm, self.dx_floor_mm)
