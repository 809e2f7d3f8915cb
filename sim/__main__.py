"""``python -m sim``: the MAVLink PX4 / ArduPilot emulator (same as ``offboard emulate``)."""

import sys

from sim.emulator.cli import main

sys.exit(main())
