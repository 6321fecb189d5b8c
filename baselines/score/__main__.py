"""``python -m baselines.score``: see :mod:`baselines.score.cli`."""

import sys

from baselines.score.cli import main

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
