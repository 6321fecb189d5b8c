"""``python -m pdilc_gym.baselines.reproduce``."""

import sys

from pdilc_gym.baselines.reproduce.cli import main

sys.exit(main())
