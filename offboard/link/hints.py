"""What to check when nothing answers on a link: the words of the app's "no heartbeat" link error."""

from __future__ import annotations

from offboard.link.urls import parse_url

__all__ = ["DEFAULT_URL", "no_heartbeat_hint"]

DEFAULT_URL = "udpin://0.0.0.0:14540"
"""The link of a flight without ``--connect`` or a link file: PX4 SITL's offboard port, listening."""


def no_heartbeat_hint(url: str) -> str:
    """What to check when no autopilot heartbeat came on ``url``: the vehicle (or the emulator) running, the port,
    and the direction of the URL (udpin listens, udpout sends first); the default URL is named as such."""
    try:
        u = parse_url(url)
    except ValueError:
        return f"Check the URL {url!r}."
    if u.scheme == "serial":
        where = (f"the flight controller is powered and wired to {u.host}, its MAVLink port is on at {u.baud} "
                 "bit/s (PX4 MAV_x_CONFIG, ArduPilot SERIALx_PROTOCOL = 2)")
    elif u.scheme == "udpin":
        where = (f"the autopilot or the emulator runs and sends to port {u.port} of this machine (PX4 SITL sends to "
                 f"14540; the emulator: python -m sim --api udpout://HOST:{u.port}); udpin:// listens, so a vehicle "
                 "that itself listens (an emulator started with --api udpin://...) needs --connect udpout://HOST:PORT")
    elif u.scheme == "udpout":
        where = (f"the autopilot or the emulator runs and listens on {u.host}:{u.port} (the emulator: python -m sim "
                 f"--api udpin://{u.host}:{u.port}); udpout:// sends first, so a vehicle that sends by itself (PX4 "
                 "SITL, python -m sim --api udpout://...) needs --connect udpin://0.0.0.0:PORT")
    elif u.scheme == "tcpout":
        where = f"the autopilot or the emulator runs and accepts TCP connections on {u.host}:{u.port}"
    else:
        where = f"the autopilot or the emulator runs and connects to port {u.port} of this machine over TCP"
    default = (f" No --connect was given: {DEFAULT_URL} is the default." if url == DEFAULT_URL else "")
    return f"Check that {where}.{default}"
