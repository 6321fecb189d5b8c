"""Registries of the named contours and the procedural families (a leaf module).

:mod:`pdilc_gym.contours.library` registers its factories here with :func:`register_contour` (the
registry is :data:`CONTOURS`, re-exported by :mod:`pdilc_gym.contours`), and
:mod:`pdilc_gym.contours.procedural` registers its families with :func:`register_family`. The
contour layer asks this module which contours the position-domain law (PDILC) can use, e.g. for
the message of a contour that it refuses (:func:`pdilc_hint`).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["CONTOURS", "FAMILIES", "FamilySpec", "contour_key", "random_family",
           "register_contour", "register_family", "default_contour",
           "pdilc_contours", "pdilc_hint"]

#: Registry of the built-in contour factories, name -> factory (called with keyword arguments).
CONTOURS: dict[str, Callable] = {}


@dataclass(frozen=True)
class FamilySpec:
    """What every contour of a procedural family is (checked by the family's tests).

    Attributes
    ----------
    name : str
        Family name (``make_contour("random:<name>")``).
    description : str
        One line.
    segment_kinds : tuple of str
        Segment kinds it uses (registry names of :data:`pdilc_gym.contours.segments.SEGMENT_TYPES`).
    function_of_x : bool
        y is a function of x on every segment (PDILC usable).
    closed : bool
        Ends where it starts.
    kernels : bool
        The compiled trial kernels have every segment kind.
    """

    name: str
    description: str
    segment_kinds: tuple
    function_of_x: bool
    closed: bool
    kernels: bool


#: Registry of the procedural families, name -> FamilySpec.
FAMILIES: dict[str, FamilySpec] = {}
_DEFAULTS: dict[str, object] = {}


def contour_key(name: str) -> str:
    """The key a contour name is looked up by (:func:`pdilc_gym.contours.make_contour`): stripped,
    lower case, ``_`` read as ``-``; every rule on names (the held-out splits included) reads this key.

    >>> contour_key(" TEST/Smooth/007 "), contour_key("figure_eight")
    ('test/smooth/007', 'figure-eight')
    """
    return name.strip().lower().replace("_", "-")


def random_family(contour) -> str | None:
    """The family a ``"random"`` / ``"random:<family>"`` contour names (``"any"`` for ``"random"``), else None.

    >>> random_family("random"), random_family("random:arcs"), random_family("sector")
    ('any', 'arcs', None)
    """
    if not isinstance(contour, str):
        return None
    key = contour.strip().lower()
    if key == "random":
        return "any"
    return key.partition(":")[2] if key.startswith("random:") else None


def register_contour(name: str):
    """Decorator: register a contour factory under ``name`` in :data:`CONTOURS`."""
    if not isinstance(name, str) or not name or name != name.strip().lower():
        raise ValueError(f"contour names are non-empty lower-case str, got {name!r}")
    if "_" in name:  # make_contour reads '_' as '-': the name could never be looked up
        raise ValueError(f"contour name {name!r} cannot be looked up (make_contour reads '_' as '-'): use "
                         f"{name.replace('_', '-')!r}")
    if random_family(name) is not None or name.count("/") == 2:
        raise ValueError(f"contour name {name!r} is read as a procedural contour ('random', 'random:<family>', "
                         "'<split>/<family>/<index>'): choose another")

    def deco(factory):
        params = inspect.signature(factory).parameters
        takes_all = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
        missing = [k for k in ("ts_s", "duration_s") if k not in params and not takes_all]
        if missing:  # the envs and run_ilc pass them: the error came at the first use, naming no option
            raise TypeError(f"the factory of contour {name!r} must take the keyword arguments ts_s and duration_s "
                            f"(the sample time and the duration the envs and run_ilc pass); it lacks {', '.join(missing)}")
        if CONTOURS.get(name, factory) is not factory:
            raise ValueError(f"contour name {name!r} is already registered")
        CONTOURS[name] = factory
        return factory

    return deco


def register_family(spec: FamilySpec) -> FamilySpec:
    """Register a procedural family's :class:`FamilySpec` in :data:`FAMILIES`."""
    if not isinstance(spec, FamilySpec):
        raise TypeError(f"register_family needs a FamilySpec, got {type(spec).__name__}")
    if FAMILIES.get(spec.name, spec) != spec:
        raise ValueError(f"family {spec.name!r} is already registered")
    FAMILIES[spec.name] = spec
    return spec


def default_contour(name: str):
    """The contour of factory ``name`` with its defaults, built once and cached."""
    if name not in _DEFAULTS:
        _DEFAULTS[name] = CONTOURS[name]()
    return _DEFAULTS[name]


def pdilc_contours() -> tuple[str, ...]:
    """Names of :data:`CONTOURS` whose default contour is a function of x on every segment."""
    return tuple(n for n in CONTOURS if default_contour(n).is_function_of_x)


def pdilc_hint() -> str:
    """One sentence naming the built-in contours and procedural families PDILC can use."""
    fams = [f"random:{n}" for n, f in FAMILIES.items() if f.function_of_x]
    text = f"the built-in contours PDILC can use: {', '.join(pdilc_contours())}"
    if fams:
        text += f"; procedural families: {', '.join(fams)}"
    return text
