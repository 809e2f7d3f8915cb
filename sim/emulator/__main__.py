"""``python -m sim.emulator``: the same as ``python -m sim``."""

import sys

from sim.emulator.cli import main

sys.exit(main())
