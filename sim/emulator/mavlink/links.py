"""The MAVLink side's links: one link's stream table and fault injectors (:class:`EmuLink`), and the set of links
with what sends on them (:class:`Links`: frames through the outgoing faults, STATUSTEXT rate-limited)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from offboard.link.mavlink import MavlinkCodec, MavlinkConnection
from offboard.link.transport import Peer
from offboard.link.urls import LinkUrl
from sim.emulator.core import Vehicle
from sim.faults import FaultInjector

__all__ = ["EmuLink", "Links", "Stream"]


@dataclass
class Stream:
    interval: float
    next_t: float


class EmuLink:
    """One MAVLink link of the emulator: its connection, stream table and fault injectors."""

    def __init__(self, role: str, index: int, url: LinkUrl) -> None:
        self.role = role
        self.index = index
        self.url = url
        self.conn: MavlinkConnection | None = None
        self.streams: dict[str, Stream] = {}
        self.fault_out: FaultInjector | None = None
        self.fault_in: FaultInjector | None = None
        self.sensor_codec: MavlinkCodec | None = None  # the F/T sensor's own component id
        self.routes: set[tuple[int, int]] = set()
        """(system, component) ids heard as senders on this link: ArduPilot's learned routes."""
        self.group_hz: dict[int, float] = {}
        """ArduPilot's stream-group rates [Hz] on this link (REQUEST_DATA_STREAM; absent: 0, the group is off): the
        default rate SET_MESSAGE_INTERVAL's interval 0 restores for a message of that group."""

    def set_rate(self, name: str, hz: float, now: float) -> None:
        if hz <= 0.0:
            self.streams.pop(name, None)
        else:
            old = self.streams.get(name)
            iv = 1.0 / hz
            self.streams[name] = Stream(iv, now + (0.0 if old is None else min(iv, max(0.0, old.next_t - now))))



class Links:
    """The vehicle links (``links``: API, GCS) and the truth link (``truth_link``) of one vehicle, and sending.

    Parameters
    ----------
    vehicle : Vehicle
        Whose clock stamps the outgoing faults and whose event queue delays a frame.
    """

    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle
        self.links: list[EmuLink] = []
        self.truth_link: EmuLink | None = None
        self._text_last: dict[str, float] = {}

    def all(self) -> list[EmuLink]:
        """The vehicle links and the truth link."""
        return [*self.links, self.truth_link] if self.truth_link is not None else self.links

    def send(self, link: EmuLink, msg: Any, peer: Peer | None = None) -> None:
        """Encode ``msg`` with the link's codec and send it (:meth:`send_frame`)."""
        conn = link.conn
        if conn is None:
            return
        frame = conn.codec.encode(msg)
        self.send_frame(link, frame, peer)

    def send_frame(self, link: EmuLink, frame: bytes, peer: Peer | None = None,
                   on_sent: Callable[[], None] | None = None) -> None:
        """Send ``frame`` through the link's outgoing faults; ``on_sent()`` when a copy reaches the socket."""
        conn = link.conn
        if conn is None:
            return
        fi = link.fault_out
        if fi is None or (not fi.spec.active and not fi.extra_cuts):
            conn.send_frame(frame, peer)
            if on_sent is not None:
                on_sent()
            return
        t = self.vehicle.t
        for rt in fi.process(t):
            if rt <= t:
                conn.send_frame(frame, peer)
                if on_sent is not None:
                    on_sent()
            else:
                self.vehicle.schedule(rt, lambda c=conn, f=frame, p=peer, cb=on_sent: (c.send_frame(f, p),
                                                                                     cb and cb()))

    def text(self, severity: int, text: str, link: EmuLink | None = None, key: str | None = None) -> None:
        """STATUSTEXT on ``link`` (or the vehicle links), rate-limited to 1/s per ``key``."""
        k = key or text
        t = self.vehicle.t
        last = self._text_last.get(k)
        if last is not None and t - last < 1.0:
            return
        self._text_last[k] = t
        self.vehicle.counters.statustexts += 1
        targets = [link] if link is not None else self.links
        for lk in targets:
            self.send(lk, lk.conn.mav.statustext_encode(severity, text[:50].encode()))  # type: ignore[union-attr]

    def drain_texts(self) -> None:
        """The autopilot's queued texts, as STATUSTEXT on the vehicle links."""
        texts = self.vehicle.ap.texts
        while texts:
            sev, txt = texts.popleft()
            self.text(sev, txt, key=f"ap:{txt}")

    def drain(self) -> None:
        """Hand every datagram already waiting on a link to its protocol before stepping (oldest first).

        asyncio's datagram transport reads one datagram per event-loop iteration. While the emulator catches up
        after a stall it runs chunk after chunk, one iteration each, and the client's setpoints queue up in the
        socket: it then applies ever older ones (measured under load: 180 ms of simulated time with the setpoint
        from before a disturbance). A real autopilot handles every message waiting at each cycle.
        """
        for link in self.all():
            if link.conn is not None:
                link.conn.drain()

    def close(self) -> None:
        for link in self.all():
            if link.conn is not None:
                link.conn.close()
