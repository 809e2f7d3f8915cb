"""``offboard fly``: fly the reshaped quadrotor over MAVLink (PX4 OFFBOARD / ArduPilot GUIDED_NOGPS).

Examples::

    offboard fly --connect udpin://0.0.0.0:14540 --task hover --arm              # PX4 SITL / the emulator
    offboard fly --connect serial:///dev/ttyAMA0:921600 --task hover --dry-run   # companion computer, no sending
    offboard fly --task slide --wrench sensor --arm --summary-json out/slide.json
    offboard fly --backend mavsdk --connect udpin://0.0.0.0:14540 --task hover --arm   # through MAVSDK-Python

The configuration (files + flags) is validated before anything is sent: an invalid one exits with code 2 and a
message that says what to change. Exit codes: 0 done (or Ctrl-C, handled cleanly), 1 link error, 2 refused
(configuration or vehicle precondition), 3 failsafe (stale/NaN telemetry, guard band, tilt), a task phase timed
out, or a task aborted to its hold at a bound of its own (the slide's speed, length, lost contact), 4 yielded to a
mode change by the pilot or a GCS.

``--backend mavsdk`` flies the same loop through MAVSDK-Python's telemetry and offboard plugins
(:mod:`offboard.vehicle.mavsdk_backend`); without MAVSDK installed, or with an option it cannot serve, it exits with
code 2
before connecting.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys
from collections.abc import Sequence
from typing import IO

from offboard.cli.args import HelpFormatter
from offboard.config.fly import FlyConfig, add_config_arguments, build_config
from offboard.flight.supervisor import FlightSupervisor, refusals
from offboard.physics.params import ParameterError
from offboard.vehicle.backend import VehicleBackend
from offboard.vehicle.mavlink_backend import MavlinkBackend

__all__ = ["main", "parser"]


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(allow_abbrev=False,
        prog="offboard fly", formatter_class=HelpFormatter,
        description="Fly the IDA-PBC reshaped quadrotor over MAVLink (PX4 OFFBOARD or ArduPilot GUIDED_NOGPS).",
        epilog="Exit codes: 0 done or Ctrl-C, 1 link error (no heartbeat), 2 refused, 3 failsafe, a timeout or an "
               "abort, 4 yielded to the pilot or a GCS.",
    )
    add_config_arguments(p)
    return p


def fly(app: FlightSupervisor) -> int:
    """Run ``app`` to its end on a new event loop, Ctrl-C and SIGTERM ending it cleanly; its exit code."""
    return asyncio.run(_run(app))


async def _run(app) -> int:  # type: ignore[no-untyped-def]
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):  # not the main thread / no signals here
            loop.add_signal_handler(sig, app.request_stop, f"interrupted ({signal.Signals(sig).name})")
    return await app.run()


def make_app(cfg: FlyConfig, out: IO[str] | None = None) -> FlightSupervisor:
    """The flight of ``cfg`` through the backend it names (``--backend``; MAVSDK must be installed for mavsdk).

    Raises ParameterError when a part of the configuration that needs no vehicle is invalid."""
    backend: VehicleBackend
    if cfg.options.backend == "mavsdk":
        from offboard.vehicle.mavsdk_backend import MavsdkBackend

        backend = MavsdkBackend(cfg)
    else:
        backend = MavlinkBackend(cfg)
    return FlightSupervisor(cfg, backend, out=out)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``offboard fly``; returns the exit code."""
    ns = parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        cfg = build_config(ns)
    except ParameterError as exc:
        print(f"offboard fly: invalid configuration, nothing was sent: {exc}", file=sys.stderr)
        return 2
    backend: VehicleBackend
    if cfg.options.backend == "mavsdk":
        from offboard.vehicle.mavsdk_backend import MAVSDK_INSTALL_HINT, MavsdkBackend, mavsdk_available

        if not mavsdk_available():
            print(f"offboard fly: --backend mavsdk needs MAVSDK-Python 4.x, which is not installed: "
                  f"{MAVSDK_INSTALL_HINT}; nothing was sent", file=sys.stderr)
            return 2
        backend = MavsdkBackend(cfg)
    else:
        backend = MavlinkBackend(cfg)
    why = refusals(cfg, backend)
    for w in why:
        print(f"offboard fly: refused, nothing was sent: {w}", file=sys.stderr)
    if why:
        return 2
    try:
        app = FlightSupervisor(cfg, backend)  # builds the controller, mixer, motor lead: their checks may refuse
    except ParameterError as exc:
        print(f"offboard fly: invalid configuration, nothing was sent: {exc}", file=sys.stderr)
        return 2
    return fly(app)


if __name__ == "__main__":
    sys.exit(main())
