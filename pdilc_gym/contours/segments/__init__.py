"""Segment types of a contour: one module per type, each registered in :data:`SEGMENT_TYPES`.

Adding a segment type is one new module here (a :class:`Segment` subclass with a ``kind`` and
the :func:`register_segment` decorator, optionally a :meth:`Segment.kernel_row` for the compiled
kernels), imported below, plus its tests.
"""

from pdilc_gym.contours.segments.arc import ArcSegment
from pdilc_gym.contours.segments.base import SEGMENT_TYPES, Segment, register_segment
from pdilc_gym.contours.segments.line import LineSegment
from pdilc_gym.contours.segments.parabola import ParabolaSegment
from pdilc_gym.contours.segments.parametric import SAG_TOL_MM, ParametricSegment
from pdilc_gym.contours.segments.polyline import PolylineSegment
from pdilc_gym.contours.segments.spline import SplineSegment

__all__ = ["Segment", "SEGMENT_TYPES", "register_segment", "LineSegment", "ArcSegment", "ParabolaSegment",
           "ParametricSegment", "SplineSegment", "PolylineSegment", "SAG_TOL_MM"]
