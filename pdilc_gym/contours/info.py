"""Which contours each learning law accepts: a listing of the built-in contours and procedural families.

The position-domain law (PDILC, PAPER-NOTES D6) needs y as a function of x on every segment; the
time-domain (TDILC) and cross-coupled (CCILC) laws accept every contour. The compiled trial
kernels run contours made of lines, arcs, parabolas and splines ``y = S(x)``; others use the numpy
path (same numbers).

Examples
--------
>>> rows = {r.name: r for r in contour_info()}
>>> rows["sector"].pdilc_usable, rows["circle"].pdilc_usable, rows["circle"].closed
(True, False, True)
>>> rows["random:smooth"].kernels, rows["random:mixed"].segment_kinds
(True, ('line', 'arc', 'parabola'))
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from pdilc_gym.contours import (
    library,  # noqa: F401  (registers the named contours)
    procedural,  # noqa: F401  (registers the families)
)
from pdilc_gym.contours.catalog import (
    CONTOURS,
    FAMILIES,
    default_contour,
    pdilc_contours,
)

__all__ = ["ContourInfo", "contour_info", "contour_table", "pdilc_contours"]


@dataclass(frozen=True)
class ContourInfo:
    """One row of :func:`contour_info`.

    Attributes
    ----------
    name : str
        What :func:`pdilc_gym.contours.make_contour` takes (``"sector"``, ``"random:smooth"``).
    source : str
        ``"built-in"`` (a factory of :data:`pdilc_gym.contours.CONTOURS`, with its defaults) or
        ``"procedural"`` (a family of :mod:`pdilc_gym.contours.procedural`, every contour of it).
    pdilc_usable : bool
        y is a function of x on every segment: the position-domain law can use it.
    closed : bool
        Ends where it starts.
    segment_kinds : tuple of str
        Segment kinds (registry names), in order of first use.
    kernels : bool
        The compiled trial kernels run it (lines, arcs, parabolas only).
    description : str
        One line.
    """

    name: str
    source: str
    pdilc_usable: bool
    closed: bool
    segment_kinds: tuple
    kernels: bool
    description: str

    @property
    def laws(self) -> tuple[str, ...]:
        """The registered learning laws that accept it: every law outside the position domain (``tdilc`` and
        ``ccilc`` built in) always, those in it (``pdilc``) where ``pdilc_usable``."""
        from pdilc_gym.laws import law_class, law_names  # (the laws import the contours)

        return tuple(n for n in law_names() if self.pdilc_usable or not law_class(n).uses_position_domain)

    def as_dict(self) -> dict:
        """A JSON-ready dict (with ``laws``)."""
        d = asdict(self)
        d["segment_kinds"] = list(self.segment_kinds)
        d["laws"] = list(self.laws)
        return d


def _builtin(name: str) -> ContourInfo:
    c = default_contour(name)
    doc = (CONTOURS[name].__doc__ or "").strip().splitlines()
    kinds = tuple(dict.fromkeys(g.kind for g in c.segments))
    closed = math.dist(c.start_mm, c.end_mm) <= 1e-9
    return ContourInfo(name, "built-in", c.is_function_of_x, closed, kinds, c.kernel_geometry() is not None,
                       doc[0].rstrip(".") if doc else name)


def contour_info() -> tuple[ContourInfo, ...]:
    """The built-in contours (with their default parameters) and the procedural families.

    Returns
    -------
    tuple of ContourInfo
        Built-in contours in :data:`pdilc_gym.contours.CONTOURS` order, then the families.
    """
    rows = [_builtin(n) for n in CONTOURS]
    rows += [ContourInfo(f"random:{f.name}", "procedural", f.function_of_x, f.closed, f.segment_kinds, f.kernels,
                         f.description) for f in FAMILIES.values()]
    return tuple(rows)


def contour_table() -> str:
    """:func:`contour_info` as a plain-text table (for a command line).

    Examples
    --------
    >>> print(contour_table().splitlines()[0])
    contour          PDILC  closed  kernels  segments               laws
    """
    rows = contour_info()
    w = max(len("contour"), *(len(r.name) for r in rows)) + 1
    head = f"{'contour':<{w}} {'PDILC':<6} {'closed':<7} {'kernels':<8} {'segments':<22} laws"
    lines = [head]
    for r in rows:
        lines.append(f"{r.name:<{w}} {'yes' if r.pdilc_usable else 'no':<6} {'yes' if r.closed else 'no':<7} "
                     f"{'yes' if r.kernels else 'no':<8} {', '.join(r.segment_kinds):<22} {', '.join(r.laws)}")
    return "\n".join(lines)
