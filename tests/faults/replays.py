"""Open-loop cells of the fault matrix: a recorded flight (tests/golden) replayed through the app's real receive
path — the pymavlink codec (with signing when the cell turns it on), the binding to one autopilot, the
MavlinkBackend, the FlightSupervisor and the ControlCycle — with hostile traffic injected between its frames.

Injection starts once the app is bound to the recorded autopilot (its first heartbeat): a rival heard while
connecting is refused before anything flies (tests/vehicle/test_binding.py).

What the app must not use cannot change what it computes: such a cell passes when every setpoint of the replay
is bit for bit the recorded one (or, for a recording whose conversion changed on purpose, this code's clean replay
of it), the recorded failsafes (none) are the only ones, no CycleRecord names an
injected source, and the summary counts what was refused. A cell whose fault must stop the app (the vehicle's
clock going back: a reboot) instead checks the failsafe and that nothing is sent after it.

No socket: frames go in through :meth:`offboard.link.mavlink.MavlinkConnection.feed`, the bytes-to-messages
path a datagram takes, with the peer it came from.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from offboard.flight.replay import MavlinkReplay
from offboard.link.mavlink import MavlinkCodec
from offboard.link.signing import SigningClock, SigningKey
from offboard.link.urls import parse_url
from tests.golden.test_golden import CONVERSION_CHANGED, FREE_FLIGHT_TRIM, ROOT, config, load, marks, mavlink_differs

GOLDEN = ROOT / "tests" / "golden" / "data"
RECORDINGS = {"hover": "px4_hover_rates", "slide": "px4_slide_sensor"}
VEHICLE_PEER: Hashable = None  # the recorded vehicle's peer (a replay has no address)
OTHER_PEER: Hashable = ("192.168.1.77", 14550)  # another host on the network

Frame = tuple[bytes, Hashable]  # bytes as received, and the peer they came from
Injector = Callable[[int, Any, bytes, float], list[Frame]]  # (index, message, frame fed, local) -> frames after it


@dataclass
class ReplayResult:
    """The replay's setpoints against the recording's, failsafes, sources used, and the backend summary."""

    outs: list[Any]
    want_outs: list[dict[str, Any]]
    failsafes: list[str]
    want_failsafes: list[str]
    sources: set[tuple[int, int, str]]
    summary: dict[str, Any]
    injected: int
    messages: list[str] = field(default_factory=list)

    @property
    def mismatches(self) -> int:
        """Setpoints that differ from the recording (count or bits)."""
        if len(self.outs) != len(self.want_outs):
            return abs(len(self.outs) - len(self.want_outs)) or 1
        return sum(mavlink_differs(g, w) for g, w in zip(self.outs, self.want_outs, strict=True))


def _events(task: str) -> list[dict[str, Any]]:
    return load(GOLDEN / f"{RECORDINGS[task]}.jsonl.gz")


def last_setpoint_time(task: str) -> float:
    """Vehicle time [s] of the recording's last setpoint (its task flies until then)."""
    return max(ev["t"] for ev in _events(task) if ev["kind"] == "out")


def replay(tmp_path: Path, task: str, inject: Injector | None = None, key: SigningKey | None = None,
           monkeypatch: Any = None) -> ReplayResult:
    """Replay the ``task`` recording with ``inject``'s frames after each recorded one; with ``key``, the vehicle
    signs every recorded frame (re-encoded by a signing codec per source) and the app verifies with ``key``."""
    if monkeypatch is not None:
        monkeypatch.chdir(ROOT)  # the recorded argv names repository-relative files
    events = _events(task)
    r = MavlinkReplay(config(events[0], tmp_path))
    r.open_csv(tmp_path / "replay.csv")
    sources: set[tuple[int, int, str]] = set()
    record = r.sup.recorder.record

    def keep_sources(res: Any, *a: Any, **kw: Any) -> Any:
        sources.update(s for s in res.sources if s is not None)
        return record(res, *a, **kw)

    r.sup.recorder.record = keep_sources  # type: ignore[method-assign]
    conn = r.backend.conn
    assert conn is not None
    conn.url = parse_url("udpin://127.0.0.1:0")  # the recorded flights were UDP: one datagram per feed
    signers: dict[tuple[int, int], MavlinkCodec] = {}
    if key is not None:
        conn.codec.enable_signing(key, SigningClock(None))
    want_outs: list[dict[str, Any]] = []
    want_failsafes: list[str] = []
    injected = 0
    k = 0
    for ev in events[1:]:
        kind = ev["kind"]
        if kind == "mark":
            if len(r.failsafes) > len(want_failsafes):
                continue  # the app failed safe where the recording did not: its coroutines would leave, not go on
            r.mark(marks(ev))
        elif kind == "msg":
            frame = bytes.fromhex(ev["buf"])
            (msg,) = r.decode(frame)
            if key is not None:
                frame = _signer(signers, key, msg).encode(msg)
            r.clock.value = ev["local"]
            conn.feed(frame, VEHICLE_PEER)
            if inject is not None and r.backend.binding.bound is not None:  # rivals at connect: tests/vehicle
                for data, peer in inject(k, msg, frame, ev["local"]):
                    conn.feed(data, peer)
                    injected += 1
            k += 1
        elif kind == "out":
            want_outs.append(ev)
        elif kind == "failsafe":
            want_failsafes.append(ev["reason"])
    r.close()
    if inject is not None or key is not None:
        want_outs = _reference(tmp_path, task, want_outs)
    return ReplayResult(list(r.outs), want_outs, list(r.failsafes), want_failsafes, sources, r.backend.summary(),
                        injected, list(r.sup.stats.messages))


_CLEAN: dict[str, list[dict[str, Any]]] = {}


def _reference(tmp_path: Path, task: str, recorded: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The setpoints a cell is held to: the recording's, or for a recording whose conversion changed on purpose
    (tests/golden CONVERSION_CHANGED and FREE_FLIGHT_TRIM: bit for bit only in part) this code's clean replay of
    it, which the golden test holds to the recording where the change does not act. The cell's claim is unchanged:
    the faults do not change one bit of what the app computes."""
    if RECORDINGS[task] not in CONVERSION_CHANGED and RECORDINGS[task] not in FREE_FLIGHT_TRIM:
        return recorded
    if task not in _CLEAN:
        d = tmp_path / "clean"
        d.mkdir()
        clean = replay(d, task)
        _CLEAN[task] = [{"t": o.t, "type": o.type, "values": list(o.values), "sent": o.sent} for o in clean.outs]
    return _CLEAN[task]


def _signer(signers: dict[tuple[int, int], MavlinkCodec], key: SigningKey, msg: Any) -> MavlinkCodec:
    src = (msg.get_srcSystem(), msg.get_srcComponent())
    c = signers.get(src)
    if c is None:
        c = signers[src] = MavlinkCodec(*src)
        c.enable_signing(key, SigningClock(None))
    return c


# ------------------------------------------------------------------------------------------------ injectors
def every(n: int, make: Callable[[Any, bytes], list[Frame]]) -> Injector:
    """``make(msg, frame)``'s frames after every ``n``-th recorded message."""
    return lambda k, msg, frame, local: make(msg, frame) if k % n == 0 else []


class Forger:
    """Encoders of other systems and components (optionally signing with their own key)."""

    def __init__(self, key: SigningKey | None = None) -> None:
        self.key = key
        self._codecs: dict[tuple[int, int], MavlinkCodec] = {}

    def codec(self, sysid: int, compid: int) -> MavlinkCodec:
        c = self._codecs.get((sysid, compid))
        if c is None:
            c = self._codecs[(sysid, compid)] = MavlinkCodec(sysid, compid)
            if self.key is not None:
                c.enable_signing(self.key, SigningClock(None))
        return c

    def telemetry(self, sysid: int, compid: int, t_ms: int) -> list[bytes]:
        """A whole vehicle's worth of wrong telemetry, stamped ``t_ms`` (ahead of the real vehicle)."""
        c = self.codec(sysid, compid)
        m = c.mav
        return [c.encode(x) for x in (
            m.attitude_encode(t_ms, 0.4, -0.3, 2.0, 1.0, -1.0, 0.5),
            m.local_position_ned_encode(t_ms, 5.0, -4.0, 1.8, 2.0, 0.0, 1.0),
            m.extended_sys_state_encode(0, mavlink.MAV_LANDED_STATE_ON_GROUND),
            m.home_position_encode(0, 0, 0, 0.0, 0.0, -3.0, [1, 0, 0, 0], 0.0, 0.0, 0.0),
            m.actuator_output_status_encode(t_ms * 1000, 0xF, [0.0] * 32),
            m.servo_output_raw_encode(t_ms * 1000, 0, 1000, 1000, 1000, 1000, 0, 0, 0, 0),
        )]

    def heartbeat(self, sysid: int, compid: int, custom_mode: int, armed: bool = True) -> bytes:
        """An autopilot (PX4, quadrotor) heartbeat in ``custom_mode``."""
        c = self.codec(sysid, compid)
        base = 1 | (128 if armed else 0)
        return c.encode(c.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
                                               custom_mode, mavlink.MAV_STATE_ACTIVE))

    def sensor(self, sysid: int, compid: int, t_us: int) -> bytes:
        """A force/torque reading of 30 N down and 2 N m (FT_SENSOR) from (sysid, compid)."""
        c = self.codec(sysid, compid)
        data = [0.0, 0.0, 30.0, 2.0, 2.0, 0.0] + [0.0] * 52
        return c.encode(c.mav.debug_float_array_encode(t_us, b"FT_SENSOR", 1, data))

    def commands(self, sysid: int, compid: int) -> list[bytes]:
        """What a rogue ground station tells the app (1, 191): PARAM_SET IDA_MASS 5, a mode command, a
        SET_ATTITUDE_TARGET, a TIMESYNC request."""
        c = self.codec(sysid, compid)
        m = c.mav
        return [c.encode(x) for x in (
            m.param_set_encode(1, 191, b"IDA_MASS", 5.0, 9),
            m.param_set_encode(1, 0, b"IDA_KT", 0.5, 9),
            m.command_long_encode(1, 191, 176, 0, 1, 4, 3, 0, 0, 0, 0),
            m.set_attitude_target_encode(0, 1, 191, 128, [1, 0, 0, 0], 3.0, 3.0, 3.0, 1.0),
            m.timesync_encode(0, 12345),
        )]


def garbage(rng: random.Random) -> bytes:
    """Random bytes with MAVLink start markers sprinkled in (a datagram of noise)."""
    data = bytearray(rng.randrange(256) for _ in range(rng.randrange(1, 120)))
    for _ in range(3):
        data[rng.randrange(len(data))] = 0xFD
    return bytes(data)


def bad_crc(frame: bytes, rng: random.Random) -> bytes:
    """``frame`` with one payload byte changed (so its CRC no longer matches)."""
    b = bytearray(frame)
    i = 10 + rng.randrange(max(1, b[1]))
    b[i] ^= 0xFF
    return bytes(b)


def with_timestamp(frame: bytes, timestamp: int) -> bytes:
    """A signed ``frame`` with its 48-bit signing timestamp replaced (its signature no longer matches)."""
    b = bytearray(frame)
    b[-12:-6] = timestamp.to_bytes(6, "little")
    return bytes(b)


def signing_timestamp(frame: bytes) -> int:
    """The 48-bit signing timestamp of a signed frame."""
    return int.from_bytes(frame[-12:-6], "little")
