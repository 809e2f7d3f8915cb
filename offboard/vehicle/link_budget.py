"""The link budget of a flight: the bytes per second its MAVLink traffic needs each way, against what the link
carries.

A serial link carries ``baud / 10`` bytes per second (8 data bits, a start and a stop bit) each way; UDP and TCP
are taken to have no limit (said so in the budget's text: behind a router such as mavlink-router the wire to the
flight controller may still be a serial port, named by ``[link] serial_baud``). The traffic is counted from the
real MAVLink 2 frame sizes of pymavlink's generated message definitions: header 10 + payload + CRC 2 (+ 13 with
signing), the payload at its full length with every extension field (MAVLink 2 trims trailing zero bytes, so a
real frame is at most this long: the budget is an upper bound).

Counted from the vehicle: the streams the flight requests (:func:`flight_streams`, the same list the supervisor asks
for), the autopilot's HEARTBEAT (1 Hz) and its answers to the app's TIMESYNC (1 Hz). To the vehicle: the setpoint
stream at the loop rate (SET_ATTITUDE_TARGET, or SET_ACTUATOR_CONTROL_TARGET with ``--output actuator``; none for an
output that does not go over MAVLink), the app's HEARTBEAT and TIMESYNC (1 Hz each). The autopilot's own default
streams (PX4's "onboard" set, say) come on top: ``offboard check`` measures them. A configuration fits when each
direction needs at most ``1 - MARGIN`` of the capacity; :func:`check_link_budget` refuses one that does not
(:class:`ParameterError`, exit code 2 of ``offboard fly``, before anything is sent) and names the largest loop rate
that would fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as _apm

from offboard.config.fly import FlyConfig
from offboard.link.urls import parse_url
from offboard.physics.params import ParameterError

__all__ = [
    "MARGIN",
    "SERIAL_BITS_PER_BYTE",
    "LinkBudget",
    "LinkCapacity",
    "Stream",
    "check_link_budget",
    "flight_budget",
    "flight_streams",
    "frame_bytes",
    "largest_rate",
    "link_capacity",
    "stream_message_id",
]

MARGIN = 0.25
"""Fraction of a limited link's capacity kept free in each direction: for the autopilot's own default streams, the
parameter and command traffic, STATUSTEXTs, and a UART whose bytes are not packed back to back."""
SERIAL_BITS_PER_BYTE = 10  # 8N1: a start bit, 8 data bits, a stop bit
HEADER_BYTES = 10  # MAVLink 2: magic, len, incompat, compat, seq, sysid, compid, msgid (3)
CRC_BYTES = 2
SIGNATURE_BYTES = 13  # link id 1, timestamp 6, signature 6
HEARTBEAT_HZ = 1.0  # the app's heartbeat and the autopilot's (offboard.vehicle.mavlink_backend)
TIMESYNC_HZ = 1.0  # the app's TIMESYNC requests, each answered once by the vehicle
MIN_RATE_HZ = 20.0  # the slowest loop rate a flight accepts (FlyOptions.rate_hz)

_MSG = _apm  # ardupilotmega includes common: every message either autopilot sends
MSG_ID = {
    "attitude": _MSG.MAVLINK_MSG_ID_ATTITUDE,
    "position": _MSG.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    "landed": _MSG.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    "home": _MSG.MAVLINK_MSG_ID_HOME_POSITION,
    "ft_sensor": _MSG.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY,
}
MOTORS_MSG_ID = {"px4": _MSG.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, "ardupilot": _MSG.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW}
SETPOINT_MSG_ID = {"rates": _MSG.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
                   "actuator": _MSG.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET}


def frame_bytes(msg_id: int, signed: bool = False) -> int:
    """Bytes of one MAVLink 2 frame of message ``msg_id`` at its full payload (with extensions), signed or not.

    Raises
    ------
    ParameterError
        When pymavlink's definitions (common and ardupilotmega) do not know ``msg_id``.
    """
    cls = _MSG.mavlink_map.get(int(msg_id))
    if cls is None:
        raise ParameterError(f"message id {msg_id} is not in pymavlink's common or ardupilotmega definitions: "
                             "its frame size is unknown")
    return HEADER_BYTES + int(cls.unpacker.size) + CRC_BYTES + (SIGNATURE_BYTES if signed else 0)


def message_name(msg_id: int) -> str:
    """pymavlink's name of ``msg_id`` (``MSG<id>`` when unknown)."""
    cls = _MSG.mavlink_map.get(int(msg_id))
    return str(cls.msgname) if cls is not None else f"MSG{msg_id}"


def stream_message_id(kind: str, autopilot: str | None) -> int:
    """The message id of a supervisor stream (:data:`offboard.vehicle.backend.STREAMS`); ``autopilot`` None for
    the motors stream: the longer of the two autopilots' messages (PX4 ACTUATOR_OUTPUT_STATUS)."""
    if kind == "motors":
        if autopilot in MOTORS_MSG_ID:
            return MOTORS_MSG_ID[autopilot]
        return max(MOTORS_MSG_ID.values(), key=frame_bytes)
    return MSG_ID[kind]


@dataclass(frozen=True)
class Stream:
    """One periodic message on the link.

    Parameters
    ----------
    msg_id : int
        MAVLink message id.
    hz : float
        Rate [Hz], >= 0.
    what : str
        What it is for ("attitude", "setpoint", "heartbeat", …).
    """

    msg_id: int
    hz: float
    what: str = ""

    def __post_init__(self) -> None:
        if not (isinstance(self.hz, int | float) and math.isfinite(self.hz) and self.hz >= 0.0):
            raise ParameterError(f"stream {self.what or self.msg_id} rate must be a finite number >= 0 Hz, "
                                 f"got {self.hz!r}")

    @property
    def name(self) -> str:
        return message_name(self.msg_id)

    def bytes_per_s(self, signed: bool) -> float:
        """Bytes per second [B/s] of this stream at full frame size."""
        return self.hz * frame_bytes(self.msg_id, signed)


@dataclass(frozen=True)
class LinkCapacity:
    """What a link carries each way.

    Parameters
    ----------
    kind : str
        "serial", "udp" or "tcp".
    baud : int
        Serial bit rate [bit/s] (a serial URL's own, or ``[link] serial_baud`` behind a router); 0: no limit.
    url : str
        The URL, for the text.
    """

    kind: str
    baud: int = 0
    url: str = ""

    def __post_init__(self) -> None:
        if self.kind not in ("serial", "udp", "tcp"):
            raise ParameterError(f"link kind must be serial, udp or tcp, got {self.kind!r}")
        if not isinstance(self.baud, int) or self.baud < 0:
            raise ParameterError(f"link baud must be an integer >= 0 bit/s, got {self.baud!r}")

    @property
    def bytes_per_s(self) -> float | None:
        """Bytes per second [B/s] each way; None: no limit assumed (UDP/TCP without a serial wire named)."""
        return self.baud / SERIAL_BITS_PER_BYTE if self.baud > 0 else None

    @property
    def usable_bytes_per_s(self) -> float | None:
        """Bytes per second [B/s] a flight may use each way (:data:`MARGIN` kept free); None: no limit."""
        cap = self.bytes_per_s
        return None if cap is None else cap * (1.0 - MARGIN)

    def describe(self) -> str:
        if self.kind == "serial" and self.url.startswith("serial"):
            return f"serial {self.baud} baud"
        if self.baud > 0:
            return f"{self.kind.upper()} to a serial wire of {self.baud} baud ([link] serial_baud)"
        return f"{self.kind.upper()} (no bandwidth limit assumed; behind a router set [link] serial_baud)"


def link_capacity(url: str, serial_baud: int = 0) -> LinkCapacity:
    """The capacity of the link ``url``: a serial URL's baud; UDP/TCP unlimited unless ``serial_baud`` [bit/s]
    names the serial wire behind a router.

    Raises
    ------
    ParameterError
        A bad URL, or a serial URL whose baud differs from ``serial_baud``.
    """
    try:
        u = parse_url(url)
    except ValueError as exc:
        raise ParameterError(f"link url: {exc}") from None
    if u.scheme == "serial":
        if serial_baud and serial_baud != u.baud:
            raise ParameterError(f"[link] serial_baud = {serial_baud} but the URL {url} says {u.baud} baud: "
                                 "drop serial_baud (a serial URL carries its own) or make them equal")
        return LinkCapacity("serial", u.baud, url)
    return LinkCapacity("udp" if u.is_udp else "tcp", int(serial_baud), url)


@dataclass(frozen=True)
class LinkBudget:
    """The traffic of a flight each way against its link.

    Parameters
    ----------
    capacity : LinkCapacity
    inbound, outbound : tuple of Stream
        From the vehicle to the app, and from the app to the vehicle.
    signed : bool
        MAVLink 2 signing on (13 bytes more per frame).
    rate_hz : float
        The loop rate [Hz] the budget was made for.
    """

    capacity: LinkCapacity
    inbound: tuple[Stream, ...]
    outbound: tuple[Stream, ...]
    signed: bool = False
    rate_hz: float = 0.0

    @property
    def inbound_bytes_per_s(self) -> float:
        """From the vehicle [B/s]."""
        return sum(s.bytes_per_s(self.signed) for s in self.inbound)

    @property
    def outbound_bytes_per_s(self) -> float:
        """To the vehicle [B/s]."""
        return sum(s.bytes_per_s(self.signed) for s in self.outbound)

    @property
    def worst_bytes_per_s(self) -> float:
        return max(self.inbound_bytes_per_s, self.outbound_bytes_per_s)

    @property
    def load(self) -> float | None:
        """The busier direction's share of the capacity (0..; None: no limit)."""
        cap = self.capacity.bytes_per_s
        return None if cap is None else self.worst_bytes_per_s / cap

    @property
    def fits(self) -> bool:
        """Each direction needs at most ``1 - MARGIN`` of the capacity (always True without a limit)."""
        usable = self.capacity.usable_bytes_per_s
        return usable is None or self.worst_bytes_per_s <= usable

    def text(self) -> str:
        """One line: the need each way and what the link carries."""
        need = (f"{self.inbound_bytes_per_s / 1e3:.1f} kB/s from the vehicle, {self.outbound_bytes_per_s / 1e3:.1f} "
                f"kB/s to it")
        cap = self.capacity.bytes_per_s
        if cap is None:
            return f"{need}; {self.capacity.describe()}"
        return (f"{need}; {self.capacity.describe()} carries {cap / 1e3:.1f} kB/s each way: "
                f"{100.0 * (self.load or 0.0):.0f} % of it, {100.0 * (1.0 - MARGIN):.0f} % usable")

    def as_dict(self) -> dict[str, Any]:
        """The figures (B/s, Hz) for a JSON report."""
        cap = self.capacity.bytes_per_s
        return {
            "link": self.capacity.describe(), "capacity_bytes_per_s": cap, "margin": MARGIN,
            "rate_hz": self.rate_hz, "signed": self.signed,
            "inbound_bytes_per_s": round(self.inbound_bytes_per_s, 1),
            "outbound_bytes_per_s": round(self.outbound_bytes_per_s, 1),
            "load": None if self.load is None else round(self.load, 4), "fits": self.fits,
            "inbound": [{"message": s.name, "id": s.msg_id, "hz": s.hz, "what": s.what,
                         "frame_bytes": frame_bytes(s.msg_id, self.signed)} for s in self.inbound],
            "outbound": [{"message": s.name, "id": s.msg_id, "hz": s.hz, "what": s.what,
                          "frame_bytes": frame_bytes(s.msg_id, self.signed)} for s in self.outbound],
        }


def flight_streams(cfg: FlyConfig, rate_hz: float | None = None) -> list[tuple[str, float]]:
    """The telemetry streams a flight of ``cfg`` asks the vehicle for: (kind of
    :data:`offboard.vehicle.backend.STREAMS`, rate [Hz]); ``rate_hz`` overrides the loop rate (the budget's search).

    ATTITUDE at the loop rate, LOCAL_POSITION_NED at ``position_hz``, EXTENDED_SYS_STATE 5 Hz, HOME_POSITION 1 Hz;
    the FT sensor with ``--wrench sensor`` or the slide (``--sensor-rate``, default min(loop rate, 100 Hz), never
    above the loop rate); the motor outputs at the loop rate with the observer in rates mode."""
    o = cfg.options
    rate = o.rate_hz if rate_hz is None else rate_hz
    streams = [("attitude", rate), ("position", o.position_hz), ("landed", 5.0), ("home", 1.0)]
    if o.wrench == "sensor" or cfg.task.kind == "slide":
        streams.append(("ft_sensor", min(o.sensor_hz, rate) if o.sensor_hz is not None else min(rate, 100.0)))
    if o.wrench == "observer" and o.output == "rates":
        streams.append(("motors", rate))
    return streams


def flight_budget(cfg: FlyConfig, autopilot: str | None = None, rate_hz: float | None = None,
                  extra_inbound: tuple[Stream, ...] = ()) -> LinkBudget:
    """The link budget of a flight of ``cfg`` (``autopilot`` "px4"/"ardupilot", None: not known yet, the larger
    figure); ``rate_hz`` overrides the loop rate; ``extra_inbound``: streams measured on top (``offboard check``)."""
    o = cfg.options
    rate = o.rate_hz if rate_hz is None else rate_hz
    inbound = [Stream(stream_message_id(k, autopilot), hz, k) for k, hz in flight_streams(cfg, rate)]
    inbound += [Stream(_MSG.MAVLINK_MSG_ID_HEARTBEAT, HEARTBEAT_HZ, "heartbeat"),
                Stream(_MSG.MAVLINK_MSG_ID_TIMESYNC, TIMESYNC_HZ, "timesync answers"), *extra_inbound]
    # an output that is not a MAVLink message (PX4 over its Zenoh bridge) puts no setpoint on this link
    setpoints = (Stream(SETPOINT_MSG_ID[o.output], rate, "setpoint"),) if o.output in SETPOINT_MSG_ID else ()
    outbound = (*setpoints, Stream(_MSG.MAVLINK_MSG_ID_HEARTBEAT, HEARTBEAT_HZ, "heartbeat"),
                Stream(_MSG.MAVLINK_MSG_ID_TIMESYNC, TIMESYNC_HZ, "timesync requests"))
    cap = link_capacity(cfg.link.url, getattr(cfg.link, "serial_baud", 0))
    return LinkBudget(cap, tuple(inbound), outbound, bool(cfg.link.signing_key), rate)


def largest_rate(cfg: FlyConfig, autopilot: str | None = None, extra_inbound: tuple[Stream, ...] = ()) -> float | None:
    """The largest loop rate [Hz, a multiple of 10 from 20 Hz up to the configured one] whose budget fits; None when
    not even 20 Hz fits. The traffic grows with the rate, so the search is a bisection."""
    def fits(r: float) -> bool:
        return flight_budget(cfg, autopilot, r, extra_inbound).fits

    if not fits(MIN_RATE_HZ):
        return None
    top = cfg.options.rate_hz
    if fits(top):
        return top
    lo, hi = 2, max(2, int(top // 10))  # in tens of Hz: lo fits, hi does not (or hi = lo)
    if lo == hi:
        return MIN_RATE_HZ
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if fits(10.0 * mid):
            lo = mid
        else:
            hi = mid
    return 10.0 * lo


def refusal(budget: LinkBudget, best: float | None) -> str:
    """Why a budget that does not fit is refused, with the rate that would fit."""
    cap = budget.capacity.bytes_per_s
    assert cap is not None
    ways = (f"{budget.worst_bytes_per_s / 1e3:.1f} kB/s each way" if
            abs(budget.inbound_bytes_per_s - budget.outbound_bytes_per_s) < 50.0 else
            f"{budget.inbound_bytes_per_s / 1e3:.1f} kB/s from the vehicle and {budget.outbound_bytes_per_s / 1e3:.1f} "
            "kB/s to it")
    head = (f"--rate {budget.rate_hz:g} needs {ways}; {budget.capacity.describe()} carries {cap / 1e3:.1f} kB/s: ")
    pct = f"{100.0 * MARGIN:.0f} %"
    if best is None:
        return head + (f"not even --rate {MIN_RATE_HZ:g} fits with a {pct} margin: lower --rate, position_hz and "
                       "--sensor-rate, or use a faster link")
    return head + f"at most {best:g} Hz fits with a {pct} margin: pass --rate {best:g} or use a faster link"


def check_link_budget(cfg: FlyConfig, autopilot: str | None = None) -> LinkBudget:
    """The budget of ``cfg``; :class:`ParameterError` (naming the figures and the rate that fits) when it does not
    fit its link. With ``autopilot`` None (not connected yet) a flight is refused only when it fits for neither
    autopilot: the figures are then ArduPilot's, the smaller (its motor outputs are SERVO_OUTPUT_RAW, 49 bytes,
    against PX4's ACTUATOR_OUTPUT_STATUS, 152)."""
    candidates = [autopilot] if autopilot is not None else ["ardupilot", "px4"]
    budgets = [flight_budget(cfg, ap) for ap in candidates]
    for budget in budgets:
        if budget.fits:
            return budget
    raise ParameterError(refusal(budgets[0], largest_rate(cfg, candidates[0])))
