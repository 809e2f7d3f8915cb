"""idapbc-offboard: reshape a quadrotor's physics with IDA-PBC, flown over MAVLink from a companion computer.

The library code in this package never imports :mod:`sim` (only the CLI dispatches to it), so a companion
computer runs none of the simulator.
"""

__version__ = "0.1.0"
