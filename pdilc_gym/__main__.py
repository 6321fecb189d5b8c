"""``python -m pdilc_gym``: see :mod:`pdilc_gym.cli`."""

import os
import sys

from pdilc_gym.cli import main

try:
    code = main()
    sys.stdout.flush()
except BrokenPipeError:  # the reader (``| head``) closed the pipe: stop quietly, as the shell's tools do
    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # (Python's own flush at exit would fail too)
    code = 1
raise SystemExit(code)
