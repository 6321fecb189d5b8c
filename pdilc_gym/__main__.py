"""``python -m pdilc_gym``: see :mod:`pdilc_gym.cli`."""

from pdilc_gym.cli import main

raise SystemExit(main())
