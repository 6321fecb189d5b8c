"""The project's argument parser: a bad argument is one ``error: ...`` line and exit status 2.

A leaf module shared by every command line (``python -m pdilc_gym``, the scorer, the tuner, the
reproduction report, training, evaluation and the benchmark), so that a user sees the problem and
the valid choices, not a usage block (``--help`` still prints the usage).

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
import sys
from typing import NoReturn

__all__ = ["ArgumentParser"]


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors print one ``error: ...`` line (no usage block), exit 2."""

    def error(self, message: str) -> NoReturn:
        print(f"error: {message}", file=sys.stderr)
        self.exit(2)
