"""CCILC, cross-coupled ILC (Barton and Alleyne 2008): TDILC on both axes plus contour-error learning.

The estimated contour error ``eps = -Cx ex + Cy ey`` (Koren's tangent gains ``Cx = sin theta``,
``Cy = cos theta``, or Koren and Lo's circular gains) enters as ``ux += -Cx Lc eps``,
``uy += Cy Lc eps`` with ``Lc`` PD-type (``kp_c``, ``kd_c``), the coupling gains taken at
``k + lead``. The lifted analysis uses the tangent gains (the circular ones at zero error).

>>> from pdilc_gym.laws import LearningLaw
>>> LearningLaw("ccilc").gain_names[-2:]
('kp_c', 'kd_c')
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from pdilc_gym._kernels import LAW_CCILC_CIRCULAR, LAW_CCILC_TANGENT
from pdilc_gym.laws.base import (
    AXIS_GAINS,
    ContourCoupling,
    PIDLearning,
    PIDTypeLaw,
    pid_learning_coefficients,
    pid_update,
    register_law,
    shifted,
)

__all__ = ["CCILC", "CCILC_GAINS"]

#: CCILC's gains: the two axes' PID gains, then the contour gains.
CCILC_GAINS = AXIS_GAINS + ("kp_c", "kd_c")


@register_law
@dataclass(frozen=True)
class CCILC(PIDTypeLaw):
    """Cross-coupled ILC (gains ``kp_x .. kd_y, kp_c, kd_c``; ``coupling`` tangent or circular)."""

    name: str = "ccilc"
    gain_names: ClassVar[tuple[str, ...]] = CCILC_GAINS
    uses_coupling: ClassVar[bool] = True

    @property
    def kernel_code(self) -> int:
        return LAW_CCILC_TANGENT if self.coupling == "tangent" else LAW_CCILC_CIRCULAR

    def _extra_increment(self, du, g, errors, contour, lead, ts_s):
        kp_c, kd_c = g[:, 6:7], g[:, 7:8]
        ex, ey = errors[:, 0], errors[:, 1]
        cx, cy = contour.coupling_gains(ex, ey, kind=self.coupling)
        cx = np.broadcast_to(cx, ex.shape)
        cy = np.broadcast_to(cy, ey.shape)
        eps = -cx * ex + cy * ey
        ac, bc = pid_learning_coefficients(kp_c, 0.0, kd_c, ts_s)
        lc_eps = pid_update(eps, ac, bc, lead)
        du[:, 0] -= shifted(cx, lead) * lc_eps
        du[:, 1] += shifted(cy, lead) * lc_eps

    def _lifted_coupling(self, contour, g, lead, ts_s):
        n = contour.n_samples
        cx, cy = contour.coupling_gains(kind="tangent")
        cx = np.broadcast_to(cx, (n,)).astype(float)
        cy = np.broadcast_to(cy, (n,)).astype(float)
        ac, bc = pid_learning_coefficients(g[6], 0.0, g[7], ts_s)
        idx = np.clip(np.arange(n) + lead, 0, n - 1)
        return ContourCoupling(cx, cy, PIDLearning(n, ac, bc, lead), cx[idx], cy[idx])
