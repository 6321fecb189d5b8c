"""ILC learning laws: TDILC (eq. 5), PDILC (eq. 6), CCILC (Barton and Alleyne 2008), one module each.

Every law maps the last trial's feedforward and measured errors to the next feedforward,
batched over a leading axis with per-member gains, :math:`u_{j+1} = Q\\,[\\,u_j + \\Delta u_j\\,]`:

* :mod:`~pdilc_gym.laws.tdilc`: eq. 5 on each axis with its own axis error;
* :mod:`~pdilc_gym.laws.pdilc`: x as TDILC, y in the master's position domain (D6);
* :mod:`~pdilc_gym.laws.ccilc`: TDILC plus learning from the estimated contour error.

The protocol they implement and the registry are in :mod:`pdilc_gym.laws.base`; a new law is one
module that subclasses :class:`LearningLaw` and calls :func:`register_law` (the norm-optimal
reference, which needs the stage model, is :mod:`pdilc_gym.normopt`).

Gain names (the action space of the environments): ``kp_x, ki_x, kd_x, kp_y, ki_y, kd_y`` and, for
CCILC, ``kp_c, kd_c``. Units: volts of feedforward per mm of error (per mm s for ``ki`` in the
time domain, per mm^2 in the position domain; V s/mm for ``kd`` in time, V/1 in position).

>>> LAWS
('pdilc', 'ccilc', 'tdilc')
>>> get_law("ccilc", coupling="circular") == LearningLaw("ccilc", coupling="circular")
True
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from pdilc_gym import paper
from pdilc_gym._checks import is_real
from pdilc_gym.laws.base import (
    AXIS_GAINS,
    DEFAULT_DX_FLOOR_MM,
    DEFAULT_LEAD_SAMPLES,
    ContourCoupling,
    LawProtocol,
    LearningLaw,
    LiftedLearning,
    PIDLearning,
    PIDTypeLaw,
    Shift,
    get_law,
    law_class,
    law_names,
    pid_learning_coefficients,
    pid_update,
    register_law,
    shifted,
    unregister_law,
)

# isort: off
# the built-in laws register on import; this order is the order of LAWS (and of error messages)
from pdilc_gym.laws.pdilc import PDILC
from pdilc_gym.laws.ccilc import CCILC, CCILC_GAINS
from pdilc_gym.laws.tdilc import TDILC
# isort: on

__all__ = [
    "LAWS", "AXIS_GAINS", "CCILC_GAINS", "gain_names", "PAPER_GAINS", "paper_gains", "DEFAULT_DX_FLOOR_MM",
    "DEFAULT_LEAD_SAMPLES", "pid_learning_coefficients", "shifted", "pid_update", "LawProtocol", "LearningLaw",
    "PIDTypeLaw", "gains_to_array", "register_law", "unregister_law", "get_law", "law_class", "law_names",
    "LiftedLearning", "PIDLearning", "ContourCoupling", "Shift", "PDILC", "CCILC", "TDILC",
]

#: The built-in laws (derived from the registry at import; :func:`law_names` is the live list,
#: including laws registered later).
LAWS = law_names()

#: Table 1 of the paper. For ``tdilc`` the PDILC row's P, I, D on both axes.
PAPER_GAINS: dict[str, dict[str, dict[str, float]]] = paper.TABLE1_GAINS


def gain_names(law) -> tuple[str, ...]:
    """The gain names of ``law`` in action order: a registered name, or a law object (its own: a law need not be
    registered to run).

    >>> gain_names("pdilc")[:3]
    ('kp_x', 'ki_x', 'kd_x')
    """
    return law_class(law).gain_names if isinstance(law, str) else tuple(law.gain_names)


def paper_gains(contour: str, law: str) -> dict[str, float]:
    """Table 1's gains for a paper contour (``"sector"`` or ``"parabola"``) and law.

    For other contours there is no paper setting; the sector's row is the documented stand-in
    used by the ``paper-*`` baselines (raises ``ValueError`` here so callers decide).

    >>> paper_gains("parabola", "ccilc")["kp_c"]
    1.0
    """
    law_class(law)
    if contour not in PAPER_GAINS:
        raise ValueError(f"the paper gives gains for 'sector' and 'parabola' only, not {contour!r}")
    if law not in PAPER_GAINS[contour]:
        raise ValueError(f"the paper gives no gains for law {law!r} (Table 1 has {', '.join(PAPER_GAINS[contour])})")
    return dict(PAPER_GAINS[contour][law])


def gains_to_array(gains: Mapping[str, float], law) -> np.ndarray:
    """A gain dict to the law's ordered array; unknown or missing names raise ``ValueError``. ``law``: as for
    :func:`gain_names`."""
    names = gain_names(law)
    unknown = set(gains) - set(names)
    missing = set(names) - set(gains)
    if unknown or missing:
        raise ValueError(
            f"gains for {getattr(law, 'name', law)} must name exactly {', '.join(names)}; "
            f"unknown: {sorted(unknown)}, missing: {sorted(missing)}"
        )
    bad = {n: gains[n] for n in names if not is_real(gains[n])}
    if bad:
        raise TypeError(f"gains must be numbers, one per name; got {', '.join(f'{n}={v!r}' for n, v in bad.items())}")
    arr = np.array([float(gains[n]) for n in names])
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"gains must be finite, got {dict(gains)}")
    return arr
