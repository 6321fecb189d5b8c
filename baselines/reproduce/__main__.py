"""``python -m baselines.reproduce``."""

import sys

from baselines.reproduce.cli import main

sys.exit(main())
