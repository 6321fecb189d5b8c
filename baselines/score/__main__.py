"""``python -m pdilc_gym.baselines.score``: see :mod:`pdilc_gym.baselines.score.cli`."""

import sys

from pdilc_gym.baselines.score.cli import main

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
