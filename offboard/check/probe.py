"""What ``offboard check`` listens to: the samples of the flight's streams and every message of the bound autopilot.

:class:`Probe` is the :class:`~offboard.vehicle.backend.SampleSink` the MAVLink backend feeds (attitude, position,
landed … as in a flight) and the backend's ``on_vehicle_message`` hook (every message of the bound autopilot, before
it is handled). From them, over the measuring window of vehicle time: the samples of attitude and position for the
estimate's spread, per message id the frames and bytes received, the MAVLink sequence gaps (frames lost), the
TIMESYNC round trips of the app's own requests (local time), and the autopilot's accuracy report (PX4
ESTIMATOR_STATUS, ArduPilot EKF_STATUS_REPORT). Nothing here sends anything.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from offboard.config.fly import FlyConfig
from offboard.flight.reconfigure import DesiredParamTable, FlightParams
from offboard.physics.params import DesiredPhysics, ParameterError
from offboard.telemetry.state import ATTITUDE, HEARTBEAT, POSITION, Attitude, LocalPosition, TelemetryState
from offboard.vehicle.check_rates import StreamRates
from offboard.vehicle.personality import Heartbeat

__all__ = ["MessageTally", "Probe", "Spread"]

TIMESYNC_RTT_MAX_S = 10.0  # a TIMESYNC answer older than this is not one of ours


@dataclass
class MessageTally:
    """Frames of one message id received in the window: count, bytes (as received), first and last arrival [s]."""

    name: str
    n: int = 0
    bytes: int = 0


@dataclass
class Spread:
    """Standard deviations of the estimate over the window (world NED [m], ZYX Euler [rad], body FRD [rad/s])."""

    samples_position: int
    samples_attitude: int
    position_m: tuple[float, float, float] | None
    euler_rad: tuple[float, float, float] | None
    rates_rad_s: tuple[float, float, float] | None
    refused: int = 0  # samples refused as non-finite (or from a clock that went back)


def _std3(rows: list[tuple[float, float, float]], unwrap_last: bool = False) -> tuple[float, float, float] | None:
    if len(rows) < 3:
        return None
    a = np.asarray(rows, dtype=float)
    if unwrap_last:
        a[:, 2] = np.unwrap(a[:, 2])
    s = a.std(axis=0)
    return (float(s[0]), float(s[1]), float(s[2]))


@dataclass
class _Sequence:
    """MAVLink sequence numbers of one sender: frames received and the ones skipped."""

    last: int | None = None
    received: int = 0
    lost: int = 0


class Probe:
    """The check's sample sink and message tap (see the module docstring).

    Parameters
    ----------
    cfg : FlyConfig
        The flight the check is for (its rates set the staleness limits, its desired body the parameter table).
    say : callable
        Where the backend's messages go (the report's log).
    local_clock : callable
        Local monotonic clock [ns] of the TIMESYNC round trips (the backend stamps its requests with
        ``time.monotonic_ns``).
    """

    def __init__(self, cfg: FlyConfig, say: Callable[[str], None],
                 local_clock: Callable[[], int] = time.monotonic_ns) -> None:
        o = cfg.options
        self.state = TelemetryState({ATTITUDE: 1.0 / o.rate_hz, POSITION: 1.0 / o.position_hz, HEARTBEAT: 1.0}, {})
        self.params = _ReadOnlyParams(cfg.airframe.vehicle_params(), cfg.desired)
        self._say = say
        self._ns = local_clock
        self.window: tuple[float, float] | None = None  # vehicle time [s] of the measuring window
        self.attitudes: list[Attitude] = []
        self.refused: list[str] = []  # samples the telemetry state refused (non-finite, a clock that went back)
        self.positions: list[LocalPosition] = []
        self.messages: dict[int, MessageTally] = {}
        self.sequence = _Sequence()
        self.rtt_s: list[float] = []
        self.accuracy: dict[str, Any] | None = None
        self.landed: bool | None = None
        self.armed: bool | None = None
        self.heartbeat: Heartbeat | None = None
        self.now: Callable[[], float] = lambda: math.nan  # the vehicle clock, set once the backend is open
        self.rates: StreamRates | None = None  # streams keyed by message name, counted from the tap

    def measure(self, start: float, end: float) -> None:
        """Count from vehicle time ``start`` to ``end`` [s]."""
        self.window = (start, end)

    def _inside(self, t: float) -> bool:
        w = self.window
        return w is not None and math.isfinite(t) and w[0] <= t <= w[1]

    # ------------------------------------------------------------------ the message tap
    def on_vehicle_message(self, msg: Any) -> None:
        """Every message of the bound autopilot (MavlinkBackend.on_vehicle_message)."""
        t = msg.get_type()
        if t == "TIMESYNC" and msg.tc1 != 0:
            rtt = (self._ns() - int(msg.ts1)) * 1e-9
            if 0.0 <= rtt <= TIMESYNC_RTT_MAX_S:
                self.rtt_s.append(rtt)
        elif t == "ESTIMATOR_STATUS":
            self.accuracy = {"message": t, "flags": int(msg.flags), "vel_ratio": float(msg.vel_ratio),
                             "pos_horiz_ratio": float(msg.pos_horiz_ratio), "pos_vert_ratio": float(msg.pos_vert_ratio),
                             "pos_horiz_accuracy_m": float(msg.pos_horiz_accuracy),
                             "pos_vert_accuracy_m": float(msg.pos_vert_accuracy)}
        elif t == "EKF_STATUS_REPORT":
            self.accuracy = {"message": t, "flags": int(msg.flags), "velocity_variance": float(msg.velocity_variance),
                             "pos_horiz_variance": float(msg.pos_horiz_variance),
                             "pos_vert_variance": float(msg.pos_vert_variance),
                             "compass_variance": float(msg.compass_variance)}
        rates = self.rates
        if rates is not None and t in rates.tallies:
            rates.sample(t, self.now())
        if not self._inside(self.now()):
            return
        tally = self.messages.get(msg.get_msgId())
        if tally is None:
            tally = self.messages[msg.get_msgId()] = MessageTally(t)
        tally.n += 1
        buf = msg.get_msgbuf()
        tally.bytes += len(buf) if buf else 0
        seq = self.sequence
        s = int(msg.get_seq())
        if seq.last is not None:
            gap = (s - seq.last - 1) % 256
            if gap < 128:  # a larger jump is a duplicate or a reordering, not a loss
                seq.lost += gap
        seq.last = s
        seq.received += 1

    # ------------------------------------------------------------------ the sample sink
    def on_attitude(self, att: Attitude, local: float, arrival: float) -> None:
        if not self.state.update_attitude(att, local):
            self.refused.append(self.state.fault or "bad ATTITUDE")  # non-finite: never a figure of the spread
        elif self._inside(att.t):
            self.attitudes.append(att)

    def on_position(self, pos: LocalPosition, local: float) -> None:
        if not self.state.update_position(pos, local):
            self.refused.append(self.state.fault or "bad LOCAL_POSITION_NED")
        elif self._inside(pos.t):
            self.positions.append(pos)

    def on_wrench(self, w: Any, local: float) -> None:
        self.state.update_wrench(w, local)

    def on_motors(self, m: Any) -> None:
        self.state.update_motors(m)

    def on_landed(self, landed: bool) -> None:
        self.landed = landed

    def on_home(self, z: float) -> None:
        return None

    def on_heartbeat(self, hb: Heartbeat) -> None:
        self.heartbeat = hb

    def on_armed(self, armed: bool) -> None:
        self.armed = armed

    def on_failsafe(self, reason: str) -> None:
        self._say(f"telemetry: {reason}")

    def say(self, text: str) -> None:
        self._say(text)

    # ------------------------------------------------------------------ figures
    def spread(self) -> Spread:
        """The estimate's spread over the window (finite samples only: the state refuses the others)."""
        return Spread(len(self.positions), len(self.attitudes),
                      _std3([p.position for p in self.positions]),
                      _std3([a.euler for a in self.attitudes], unwrap_last=True),
                      _std3([a.rates for a in self.attitudes]), len(self.refused))

    def message_rates(self) -> dict[int, tuple[str, float, float]]:
        """Per message id over the window: (name, frames per second [Hz], bytes per second [B/s])."""
        if self.window is None:
            return {}
        span = self.window[1] - self.window[0]
        return {k: (v.name, v.n / span, v.bytes / span) for k, v in self.messages.items()}


class _ReadOnlyParams:
    """The flight's parameter table for the backend's parameter server: reads answered, every PARAM_SET refused
    (``offboard check`` changes nothing)."""

    def __init__(self, vehicle: Any, desired: DesiredPhysics) -> None:
        self.table = FlightParams(DesiredParamTable(vehicle, desired), self._refuse)
        self.apply_warnings: list[str] = []
        self.sets: list[dict[str, Any]] = []

    @staticmethod
    def _refuse(_desired: DesiredPhysics) -> None:
        raise ParameterError("offboard check changes nothing: set the desired physics in flight (offboard fly)")

    def logged(self, entry: dict[str, Any]) -> None:
        self.sets.append(entry)

