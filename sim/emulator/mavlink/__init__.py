"""The emulator's MAVLink side: :mod:`~sim.emulator.mavlink.links` (the links and sending),
:mod:`~sim.emulator.mavlink.protocol` (what clients send), :mod:`~sim.emulator.mavlink.telemetry` (what the
vehicle streams) and :mod:`~sim.emulator.mavlink.side` (the three put together over one vehicle)."""
