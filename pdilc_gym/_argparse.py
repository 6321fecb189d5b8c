"""The project's argument parser: a bad argument is one ``error: ...`` line and exit status 2.

A leaf module shared by every command line (``python -m pdilc_gym``, the scorer, the tuner, the
reproduction report, training, evaluation and the benchmark), so that a user sees the problem and
the valid choices, not a usage block (``--help`` still prints the usage).

The usage names the command the way the user typed it: a parser whose ``prog`` is the project's
``python -m pdilc_gym...`` form takes the console script's name (``pdilc-train``) when the process
was started by one of the project's console scripts (``sys.argv[0]``, see :func:`typed_prog`).

>>> p = ArgumentParser(prog="demo")
>>> _ = p.add_argument("--n", type=int)
>>> try:
...     p.parse_args(["--n", "x"])
... except SystemExit as exc:
...     print(exc.code)
2
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import math
import os
import re
import signal
import sys
import threading
from collections.abc import Iterator
from typing import NoReturn

__all__ = ["ArgumentParser", "plain_text", "console_scripts", "typed_prog", "INTERRUPTED", "sigterm_as_interrupt", "interrupted",
           "int_arg", "float_arg", "finite_float_arg"]

#: Exit status of a command stopped by Ctrl-C or SIGTERM (128 + SIGINT, as the shell and rl-zoo report it).
INTERRUPTED = 130

#: The ``prog`` form of the project's commands (``python -m pdilc_gym``, ``python -m pdilc_gym.agents.train``, ...).
_MODULE_PROG = "python -m pdilc_gym"


@functools.lru_cache(maxsize=1)
def console_scripts() -> dict[str, str]:
    """The installed distribution's console scripts: name -> the module of its entry point
    (``{"pdilc-train": "pdilc_gym.agents.train", ...}``; empty when the distribution is not installed)."""
    from importlib import metadata

    try:
        eps = metadata.distribution("pdilc-gym").entry_points
    except metadata.PackageNotFoundError:
        return {}
    return {e.name: e.value.partition(":")[0].strip() for e in eps if e.group == "console_scripts"}


def typed_prog(prog: str | None, argv0: str | None = None) -> str | None:
    """``prog``, or the console script's name when ``argv0`` (default ``sys.argv[0]``) is the project's
    console script of that command: ``prog`` is ``python -m M`` and the script's entry point lives in
    ``M`` or in ``M.cli`` (``python -m pdilc_gym`` runs ``pdilc_gym.cli``). Other parsers built in the
    same process keep their ``prog``.

    >>> typed_prog("python -m pdilc_gym.agents.train", "/usr/bin/python3")
    'python -m pdilc_gym.agents.train'
    >>> typed_prog("demo", "/venv/bin/pdilc-train")
    'demo'
    """
    if prog is None or not (prog == _MODULE_PROG or prog.startswith(_MODULE_PROG + ".")):
        return prog
    argv0 = (sys.argv[0] if sys.argv else "") if argv0 is None else argv0
    name = os.path.basename(argv0 or "")
    module = prog[len("python -m "):]
    return name if console_scripts().get(name) in (module, f"{module}.cli") else prog


def int_arg(text: str) -> int:
    """``int(text)`` for ``type=``, with Python's underscores (``1_0`` for 10) refused as in
    :func:`float_arg`; the error reads as argparse's own for ``type=int``.

    >>> int_arg("20")
    20
    >>> try:
    ...     int_arg("2_0")
    ... except argparse.ArgumentTypeError as exc:
    ...     print(exc)
    invalid int value: '2_0'
    """
    from pdilc_gym._checks import int_from_text

    try:
        return int_from_text(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None


def float_arg(text: str) -> float:
    """An argument's number as written (:func:`pdilc_gym._checks.float_from_text`: Python's underscores,
    ``1_0`` for 10, are refused), for ``type=``; ``inf`` and ``nan`` pass, for the option's own check.

    >>> float_arg("2.5"), float_arg("inf")
    (2.5, inf)
    """
    from pdilc_gym._checks import float_from_text

    try:
        return float_from_text(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None


def finite_float_arg(text: str) -> float:
    """:func:`float_arg` of a finite number, for ``type=`` (every command's numeric options but those
    whose own check names what ``inf`` means there).

    >>> finite_float_arg("1e-3")
    0.001
    >>> try:
    ...     finite_float_arg("1_0")
    ... except argparse.ArgumentTypeError as exc:
    ...     print(exc)
    '1_0' is not a number
    """
    value = float_arg(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors print one ``error: ...`` line (no usage block), exit 2;
    its ``prog`` is the name the user typed (:func:`typed_prog`)."""

    def __init__(self, *args, prog: str | None = None, **kwargs):
        for key in ("description", "epilog"):  # a module docstring's first paragraph, as a terminal shows it
            if isinstance(kwargs.get(key), str):
                kwargs[key] = plain_text(kwargs[key])
        super().__init__(*args, prog=typed_prog(prog), **kwargs)

    def error(self, message: str) -> NoReturn:
        print(f"error: {message}", file=sys.stderr)
        self.exit(2)


def plain_text(text: str) -> str:
    """reStructuredText's inline markup as plain text (``--help`` prints it as written): literals, roles.

    >>> plain_text("score ``tuned-*`` policies with :func:`pdilc_gym.ilc.run_ilc` (see ``docs/AGENTS.md``)")
    'score tuned-* policies with pdilc_gym.ilc.run_ilc (see docs/AGENTS.md)'
    """
    text = re.sub(r":[a-z]+:`~?([^`]+)`", r"\1", text)
    return text.replace("``", "")


def _raise_interrupt(signum, frame):  # pragma: no cover - exercised by the subprocess tests
    raise KeyboardInterrupt(f"signal {signum}")


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises ``KeyboardInterrupt`` inside the block, as Ctrl-C does (main thread only: elsewhere
    signals cannot be set), so a command's one handler covers both."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def interrupted(what: str) -> int:
    """Print the one line of an interrupted command (``interrupted: <what>``) and return :data:`INTERRUPTED`."""
    print(f"interrupted: {what}", file=sys.stderr)
    return INTERRUPTED
