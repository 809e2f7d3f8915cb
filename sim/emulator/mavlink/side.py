"""The MAVLink side of the emulator: the API, GCS and truth links opened, their streams emitted when due, what
they receive handled (:class:`~sim.emulator.mavlink.protocol.Protocol`), and their counters.

It drives the :class:`~sim.emulator.core.Vehicle` as a :class:`~sim.emulator.core.LinkSide`, answers the
:class:`~sim.emulator.runner.Runner`'s boot-hold questions about the API link (a
:class:`~sim.emulator.runner.BootGate`), and says on the terminal what the vehicle does
(:class:`~sim.emulator.mavlink.events.EventLog`: the clients heard, arming, modes, failsafes, take-off and landing)."""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from typing import Any

from offboard.link.mavlink import MavlinkCodec, open_mavlink
from offboard.link.signing import UNSIGNED_ALLOWED, SigningClock, SigningKey
from offboard.link.urls import parse_url
from sim.emulator.core import Vehicle
from sim.emulator.defs import COMPID, DEFAULT_RATES, FT_COMPID, SYSID
from sim.emulator.mavlink.events import EventLog
from sim.emulator.mavlink.links import EmuLink, Links
from sim.emulator.mavlink.protocol import Protocol
from sim.emulator.mavlink.telemetry import Telemetry
from sim.emulator.runner import Runner
from sim.faults import FaultInjector, FaultSpec

__all__ = ["MavlinkSide"]


class MavlinkSide:
    """The MAVLink links of one vehicle (see the module docstring).

    Parameters
    ----------
    vehicle : Vehicle
    runner : Runner
        The run loop (lockstep and the boot hold).
    stats : callable
        ``stats() -> {name: value}``: every counter of the emulator, for the truth link's EMUSTATS.
    signing_key : SigningKey, optional
        MAVLink 2 signing of the API and GCS links.
    """

    def __init__(self, vehicle: Vehicle, runner: Runner, stats: Callable[[], dict[str, float]],
                 signing_key: SigningKey | None = None) -> None:
        self.vehicle = vehicle
        self.runner = runner
        self.signing_key = signing_key
        self.links = Links(vehicle)
        self.telemetry = Telemetry(vehicle, self.links, runner.scheduler, stats)
        self.protocol = Protocol(vehicle, self.links, self.telemetry, runner)
        self.events = EventLog(vehicle)

    # ------------------------------------------------------------------ setup
    async def start(self, info: dict[str, Any]) -> None:
        """Open the links; adds each one's URL and bound local port to the ready information ``info``."""
        cfg = self.vehicle.cfg
        roles = [("api", cfg.api), ("gcs", cfg.gcs)]
        for index, (role, url) in enumerate(roles):
            if url is None:
                continue
            link = EmuLink(role, index, parse_url(url))
            await self._open(link)
            link.sensor_codec = MavlinkCodec(SYSID, FT_COMPID)
            if self.signing_key is not None:  # signed telemetry; unsigned input dropped but the autopilot's allow-list
                link.conn.codec.enable_signing(self.signing_key, SigningClock(None),  # type: ignore[union-attr]
                                               UNSIGNED_ALLOWED[cfg.autopilot], link_id=link.index)
                link.sensor_codec.enable_signing(self.signing_key, SigningClock(None), link_id=link.index)
                if role == "api":
                    link.conn.on_refused = lambda peer: self.runner.client_refused()  # type: ignore[union-attr]
            self.links.links.append(link)
            info[role] = str(link.url)
            info[f"{role}_local_port"] = link.conn.link.local_port  # type: ignore[union-attr]
        if cfg.truth:
            tl = EmuLink("truth", 99, parse_url(cfg.truth))
            await self._open(tl)
            tl.set_rate("TRUTH", cfg.truth_rate, 0.0)
            tl.set_rate("EMUSTATS", 2.0, 0.0)
            self.links.truth_link = tl
            info["truth"] = str(tl.url)
            info["truth_local_port"] = tl.conn.link.local_port  # type: ignore[union-attr]

    async def _open(self, link: EmuLink) -> None:
        conn = await open_mavlink(link.url, SYSID, COMPID, lambda m, p, lk=link: self._on_message(lk, m, p))
        # Every known message id decoded, each whole frame of a datagram straight to pymavlink's decode (the codec's
        # header read, offboard.link.mavlink.MavlinkCodec.decode_ids): the same messages and counts as its
        # byte-by-byte parser, without it (a lockstep client's setpoint: 15 k parse_char calls in a 20 s hover)
        conn.codec.decode_ids = frozenset(conn.codec.module.mavlink_map)
        link.conn = conn
        cfg = self.vehicle.cfg
        if link.role in ("api", "gcs"):
            rates = dict(DEFAULT_RATES[(cfg.autopilot, link.role)])
            rates.update(cfg.rates.get(link.role, {}))
            rates.pop("FT_SENSOR", None)
            if link.role == "api":  # the tool's sensor streams on the API link with either personality
                rates["FT_SENSOR"] = cfg.rates.get("api", {}).get("FT_SENSOR", cfg.ft_rate)
            for name, hz in rates.items():
                link.set_rate(name, hz, 0.0)
            spec = cfg.faults.get(link.role) or self.vehicle.world.faults.get(link.role) or FaultSpec()
            link.fault_out = FaultInjector(spec, random.Random(cfg.seed * 7919 + 17 + link.index))
            link.fault_in = FaultInjector(spec, random.Random(cfg.seed * 7919 + 101 + link.index))

    def _on_message(self, link: EmuLink, msg: Any, peer: Any) -> None:
        if link.role != "truth":
            self.events.heard(link.role, msg, peer)
        self.protocol._on_message(link, msg, peer)

    def close(self) -> None:
        self.links.close()

    # ------------------------------------------------------------------ the vehicle's link side
    def emit_due(self, t: float) -> float:
        """Every stream due at ``t`` [s] on every link, then the autopilot's texts; returns :meth:`next_due`."""
        telemetry = self.telemetry
        jitter = telemetry.jitter
        nxt = math.inf
        for link in self.links.all():
            for name, st in list(link.streams.items()):
                if st.next_t <= t:
                    st.next_t += telemetry.interval(name, st.interval)
                    # A slot already past by less than the telemetry jitter (a stream faster than its jitter:
                    # ATTITUDE at 1 kHz, 2 ms) goes out at the next step, after this one: messages bunch, as a
                    # real autopilot's queue does, instead of vanishing (29 % were dropped: 708 of 1000 Hz).
                    # Further behind (the stream was just asked for, or simulated time jumped): from now on.
                    if st.next_t <= t - st.interval - jitter:
                        st.next_t = t + st.interval
                    telemetry._emit(link, name)
                if st.next_t < nxt:
                    nxt = st.next_t
        self.events.poll()
        self.links.drain_texts()
        return nxt

    def next_due(self) -> float:
        nxt = float("inf")
        for link in self.links.all():
            for st in link.streams.values():
                if st.next_t < nxt:
                    nxt = st.next_t
        return nxt

    # ------------------------------------------------------------------ the runner's boot gate
    def _api(self) -> EmuLink | None:
        return next((lk for lk in self.links.links if lk.role == "api"), None)

    def client_streaming(self, heard: bool) -> bool:
        api = self._api()
        return api is None or (heard and "ATTITUDE" in api.streams)

    def speaks_first(self) -> bool:
        api = self._api()
        return api is not None and api.url.scheme == "udpout"

    def drain(self) -> None:
        self.links.drain()

    # ------------------------------------------------------------------ counters
    def stats(self) -> dict[str, float]:
        """The links' counters: codec (summed over links), signing, faults."""
        out: dict[str, float] = {}
        for link in self.links.all():
            cs = link.conn.codec.stats  # type: ignore[union-attr]
            for k in ("received", "bad_crc", "garbage", "unknown_id"):
                out[k] = out.get(k, 0) + getattr(cs, k)
            sg = link.conn.codec.signing  # type: ignore[union-attr]
            if sg is not None:  # MAVLink 2 signing: what was dropped (offboard.link.signing)
                for k, v in vars(sg.stats).items():
                    out[f"signing_{k}"] = out.get(f"signing_{k}", 0) + v
            for fi, d in ((link.fault_out, "out"), (link.fault_in, "in")):
                if fi is not None:
                    for k, v in fi.stats.__dict__.items():
                        out[f"fault_{d}_{k}"] = out.get(f"fault_{d}_{k}", 0) + v
        return out
