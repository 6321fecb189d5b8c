"""TDILC, the time-domain PID-type law (eq. 5) on each axis with its own axis error.

.. math:: \\Delta u_j(k) = \\alpha\\, e_j(k+\\lambda) + \\beta\\, e_j(k+\\lambda-1),
          \\quad \\alpha = k_p + k_i T_s / 2 + k_d / T_s,\\ \\beta = k_i T_s / 2 - k_d / T_s,

with lead :math:`\\lambda`, :math:`\\Delta k = 1` sample (D5), indices clamped to [0, N-1] and
``e = r - measured`` (the individual-axis reference).

>>> from pdilc_gym.laws import LearningLaw
>>> LearningLaw("tdilc").gain_names
('kp_x', 'ki_x', 'kd_x', 'kp_y', 'ki_y', 'kd_y')
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from pdilc_gym._kernels import LAW_TDILC
from pdilc_gym.laws.base import PIDTypeLaw, register_law

__all__ = ["TDILC"]


@register_law
@dataclass(frozen=True)
class TDILC(PIDTypeLaw):
    """Time-domain PID-type ILC on both axes (gains ``kp_x .. kd_y``)."""

    name: str = "tdilc"
    kernel_code: ClassVar[int] = LAW_TDILC
