"""Reference contours for the 2-axis stage (x master, y slave).

A :class:`Contour` is a chain of geometric :class:`Segment` objects (lines, circular arcs,
parabolas, splines, arbitrary parametric curves), each traversed rest-to-rest with the quintic
time scaling ``u(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5``, and sampled at ``ts_s``.  It offers what
the learning laws and the scoring need:

* the sampled reference (``t_s``, ``x_mm``, ``y_mm``, ``vx_mm_s``, ``vy_mm_s``, ...);
* the exact contour error, the shortest distance from measured points to the whole reference
  curve (PAPER-NOTES D4), :meth:`Contour.contour_error_mm`;
* the position-domain slave reference ``y_ref(x)`` (D6), :meth:`Contour.y_ref_of_x_mm`;
* Koren's tangent-line and Koren and Lo's circular contour-error estimates with their
  cross-coupling gains, for the CCILC law.

Layout (one module per concern; adding a segment type is one module of
:mod:`pdilc_gym.contours.segments` plus its tests):

* ``_checks`` input checks (leaf); ``timing`` the quintic rest-to-rest layout (D1, D3);
* ``segments`` the segment types (line, arc, parabola, parametric, spline, polyline) and their registry;
* ``contour`` :class:`Contour`; ``estimates`` the CCILC contour-error estimates (Koren, Koren-Lo);
* ``library`` the named contours (:data:`CONTOURS`, :func:`make_contour`); ``builders`` waypoint
  and parametric contours; ``files`` CSV input; ``catalog`` the registries;
* ``timed`` timed trajectories given sample by sample (D10, :func:`from_samples`);
* ``procedural`` the seeded generator with train / validation / test splits;
* ``info`` which contours each law accepts (:func:`contour_info`, :func:`contour_table`).

All positions are in mm, times in s, angles in rad (``_deg`` where degrees are asked for),
curvatures in 1/mm.

Time axis (PAPER-NOTES D3)
--------------------------
``n_samples = round(duration_s / ts_s)`` (14 s / 0.005 s gives N = 2800) and the sample times are
``t_k = k ts_s`` for ``k = 0 ... N-1``.  The motion is scaled so that the contour's end is reached
at the *last sample*: the segment time boundaries are laid out on a total motion time of
``(N - 1) ts_s`` (13.995 s for the defaults), not on ``duration_s``.  ``Contour.duration_s`` is the
nominal trial length ``N ts_s`` (14 s); ``Contour.motion_duration_s`` is ``(N-1) ts_s``, the sum of
``Contour.durations_s``.  Sample ``k`` belongs to the segment whose interval ``[start, end)`` holds
``t_k`` (a boundary that falls on a sample, to within 1e-9 sample, gives that sample to the later
segment); the last sample belongs to the last segment.

Examples
--------
>>> c = sector()
>>> c.n_samples, c.ts_s, c.duration_s, round(c.motion_duration_s, 3)
(2800, 0.005, 14.0, 13.995)
>>> float(c.x_mm[0]), float(c.y_mm[0]), float(c.x_mm[-1]), float(c.y_mm[-1])
(0.0, 0.0, 0.0, 0.0)
>>> err = c.contour_error_mm(c.x_mm + 0.01, c.y_mm)
>>> bool(err.max() <= 0.01 + 1e-12)
True
"""


from pdilc_gym.contours import catalog
from pdilc_gym.contours.builders import from_parametric, from_waypoints
from pdilc_gym.contours.contour import STROKE_MM, Contour
from pdilc_gym.contours.files import from_csv
from pdilc_gym.contours.info import (
    ContourInfo,
    contour_info,
    contour_table,
    pdilc_contours,
)
from pdilc_gym.contours.library import (
    CONTOURS,
    circle,
    figure_eight,
    line,
    make_contour,
    parabola,
    polygon,
    sector,
    spline,
)
from pdilc_gym.contours.procedural import (
    PROCEDURAL_FAMILIES,
    SPLITS,
    procedural_contour,
    sample_contour,
    split_contours,
)
from pdilc_gym.contours.segments import (
    SAG_TOL_MM,
    SEGMENT_TYPES,
    ArcSegment,
    LineSegment,
    ParabolaSegment,
    ParametricSegment,
    PolylineSegment,
    Segment,
    SplineSegment,
    register_segment,
)
from pdilc_gym.contours.timed import TimedContour, from_samples
from pdilc_gym.contours.timing import (
    DEFAULT_DURATION_S,
    DEFAULT_TS_S,
    quintic_time_scaling,
)

__all__ = [
    "DEFAULT_TS_S",
    "DEFAULT_DURATION_S",
    "STROKE_MM",
    "SAG_TOL_MM",
    "quintic_time_scaling",
    "Segment",
    "SEGMENT_TYPES",
    "register_segment",
    "LineSegment",
    "ArcSegment",
    "ParabolaSegment",
    "ParametricSegment",
    "SplineSegment",
    "PolylineSegment",
    "Contour",
    "TimedContour",
    "from_samples",
    "sector",
    "parabola",
    "circle",
    "line",
    "figure_eight",
    "polygon",
    "spline",
    "from_waypoints",
    "from_parametric",
    "from_csv",
    "CONTOURS",
    "make_contour",
    "catalog",
    "PROCEDURAL_FAMILIES",
    "SPLITS",
    "sample_contour",
    "split_contours",
    "procedural_contour",
    "ContourInfo",
    "contour_info",
    "contour_table",
    "pdilc_contours",
]
