"""Which methods a subclass changes below a class that gives compiled data for it (leaf module).

A law's ``kernel_code`` (or its lifted operator) and a segment's kernel row describe the numbers of the class
that gives them; a subclass that redefines the methods those numbers come from no longer matches them. Used by
:mod:`pdilc_gym.laws.base` and :mod:`pdilc_gym.contours.segments.base`.

>>> class A:
...     code = 1
...     def f(self): ...
>>> class B(A):
...     def f(self): ...
>>> defined_below(B, ("code",), ("f",)), defined_below(A, ("code",), ("f",))
(['B.f'], [])
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["definer", "defined_below"]


def definer(cls: type, attrs: Sequence[str]) -> type | None:
    """The most derived class of ``cls``'s MRO that defines one of ``attrs`` (None if none does)."""
    return next((k for k in cls.__mro__ if any(a in vars(k) for a in attrs)), None)


def defined_below(cls: type, attrs: Sequence[str], methods: Sequence[str]) -> list[str]:
    """The ``methods`` (as ``"Class.method"``) that classes of ``cls``'s MRO more derived than :func:`definer`
    of ``attrs`` define."""
    top = definer(cls, attrs)
    below = cls.__mro__[: cls.__mro__.index(top)] if top is not None else ()
    return [f"{k.__name__}.{m}" for k in below for m in methods if m in vars(k)]
