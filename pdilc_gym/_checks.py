"""The tests of "a real number" and "an integer" behind the argument checks (leaf module: numpy only).

A real number is an ``int``, ``float`` or numpy integer or floating scalar; not a ``bool`` (an ``int``
to Python, a mistake as a gain or a time) and not a string. The checks that need one call
:func:`real` before their range checks, which would otherwise fail inside numpy without naming the
argument.

>>> real("ts_s", 0.005)
0.005
>>> try:
...     real("ts_s", "0.005")
... except TypeError as exc:
...     print(exc)
ts_s must be a number, got str '0.005'
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["is_real", "is_int", "real", "float_from_text", "int_from_text"]


def is_real(value: Any) -> bool:
    """Whether ``value`` is a real number (see the module docstring)."""
    return not isinstance(value, (bool, np.bool_)) and isinstance(value, (int, float, np.integer, np.floating))


def is_int(value: Any) -> bool:
    """Whether ``value`` is an integer (an ``int`` or numpy integer; not a ``bool``)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def real(name: str, value: Any) -> Any:
    """``value`` itself if :func:`is_real`, else a ``TypeError`` naming ``name`` and what was given."""
    if not is_real(value):
        raise TypeError(f"{name} must be a number, got {type(value).__name__} {value!r}")
    return value


def float_from_text(text: str) -> float:
    """``float(text)`` of a number as written in a file or on a command line; ``ValueError`` for text that is not one,
    and for Python's own extension of the syntax, underscores between digits (``float("1_0")`` is 10: no CSV
    writer or user means it).

    >>> float_from_text("0.005"), float_from_text(" 1e3 ")
    (0.005, 1000.0)
    >>> try:
    ...     float_from_text("0.00_5")
    ... except ValueError as exc:
    ...     print(exc)
    could not convert string to float: '0.00_5'
    """
    if "_" in text:
        raise ValueError(f"could not convert string to float: {text!r}")
    return float(text)


def int_from_text(text: str) -> int:
    """``int(text)`` of an integer as written, underscores refused as in :func:`float_from_text`.

    >>> int_from_text("20")
    20
    """
    if "_" in text:
        raise ValueError(f"invalid literal for int() with base 10: {text!r}")
    return int(text)
