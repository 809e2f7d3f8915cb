"""Which peer on the link is *the* vehicle: the app binds to one autopilot and trusts only it.

A companion computer's link is shared with ground stations, routers, other components of the vehicle and, on
multi-vehicle networks, other vehicles; two autopilots on one host even share system 1, component 1. So the
app binds to one **identity**: the (peer address, system, component) of the first autopilot heartbeat that
matches the link file (``target_system`` 0 = any system; ``target_component``; ``vehicle_address`` "" = any
peer). From then on:

* vehicle telemetry, time and mode (ATTITUDE, LOCAL_POSITION_NED, EXTENDED_SYS_STATE, HOME_POSITION, the motor
  outputs, HEARTBEAT, COMMAND_ACK, PARAM_VALUE, AUTOPILOT_VERSION, STATUSTEXT, TIMESYNC) come only from it;
* the force/torque sensor (DEBUG_FLOAT_ARRAY "FT_SENSOR") only from the bound peer with the (system, component)
  the link file names (``sensor_system`` 0 = the bound vehicle's system; ``sensor_component``, default 158
  MAV_COMP_ID_PERIPHERAL, where the emulator sends it from);
* everything else is counted per (system, component, message) in :attr:`VehicleBinding.foreign`, reported once
  per source, never used.

A second candidate autopilot heard while connecting is an error (the app cannot know which one it flies):
:meth:`VehicleBinding.rivals` names them. The pure part only: no socket, no clock.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["AUTOPILOT_TYPES", "Identity", "VehicleBinding", "is_autopilot_heartbeat", "peer_text"]

# vehicle types that are autopilots (not a GCS, an onboard computer, a gimbal …)
AUTOPILOT_TYPES = frozenset({
    mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_TYPE_COAXIAL, mavlink.MAV_TYPE_HELICOPTER,
    mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_TYPE_SUBMARINE,
    mavlink.MAV_TYPE_HEXAROTOR, mavlink.MAV_TYPE_OCTOROTOR, mavlink.MAV_TYPE_TRICOPTER,
    mavlink.MAV_TYPE_VTOL_DUOROTOR, mavlink.MAV_TYPE_VTOL_QUADROTOR,
    mavlink.MAV_TYPE_VTOL_TILTROTOR, mavlink.MAV_TYPE_VTOL_RESERVED2, mavlink.MAV_TYPE_DODECAROTOR,
})
MAV_AUTOPILOT_INVALID = 8
FT_SENSOR_NAME = "FT_SENSOR"


def is_autopilot_heartbeat(msg: Any) -> bool:
    """A HEARTBEAT of an autopilot: a vehicle type, and an autopilot other than MAV_AUTOPILOT_INVALID."""
    return msg.get_type() == "HEARTBEAT" and msg.type in AUTOPILOT_TYPES and msg.autopilot != MAV_AUTOPILOT_INVALID


def peer_text(peer: Hashable) -> str:
    """A peer for messages: ``host:port`` (UDP), ``tcp host:port``, ``serial /dev/…``, or "-" (a replay)."""
    if peer is None:
        return "-"
    if isinstance(peer, tuple) and len(peer) == 2:
        return f"{peer[0]}:{peer[1]}"
    if isinstance(peer, tuple):
        return " ".join(str(p) for p in peer)
    return str(peer)


def _address_of(peer: Hashable) -> str:
    """``host:port`` of a UDP or TCP peer ("" for serial and replays)."""
    if isinstance(peer, tuple) and len(peer) == 2:
        return f"{peer[0]}:{peer[1]}"
    if isinstance(peer, tuple) and len(peer) == 3 and peer[0] == "tcp":
        return f"{peer[1]}:{peer[2]}"
    return ""


@dataclass(frozen=True)
class Identity:
    """One MAVLink component at one peer: (peer, system, component)."""

    peer: Hashable
    sysid: int
    compid: int

    def __str__(self) -> str:
        return f"system {self.sysid} component {self.compid} at {peer_text(self.peer)}"


@dataclass
class VehicleBinding:
    """The bound autopilot, the candidates heard, and the count of everything refused (module docstring).

    Parameters
    ----------
    target_system : int
        0: any system; else only this one can be bound.
    target_component : int
        The autopilot's component (used when ``target_system`` is given; with 0 any component).
    vehicle_address : str
        ``host:port`` the vehicle must send from ("" = any).
    sensor_system, sensor_component : int
        Where the FT sensor's readings must come from (``sensor_system`` 0: the bound vehicle's system).
    """

    target_system: int = 0
    target_component: int = 1
    vehicle_address: str = ""
    sensor_system: int = 0
    sensor_component: int = 158
    bound: Identity | None = None
    candidates: dict[Identity, int] = field(default_factory=dict)  # autopilot heartbeats heard: identity -> count
    foreign: dict[tuple[int, int, str], int] = field(default_factory=dict)
    before_binding: int = 0  # messages before the first autopilot heartbeat (not used)
    _reported: set[tuple[int, int]] = field(default_factory=set)

    def matches(self, msg: Any, peer: Hashable) -> bool:
        """``msg`` is an autopilot heartbeat the link file allows binding to."""
        if not is_autopilot_heartbeat(msg):
            return False
        if self.target_system and (msg.get_srcSystem(), msg.get_srcComponent()) != (
                self.target_system, self.target_component):
            return False
        return not self.vehicle_address or _address_of(peer) == self.vehicle_address

    def heartbeat(self, msg: Any, peer: Hashable) -> bool:
        """Note an autopilot heartbeat (any HEARTBEAT may be given); binds to the first candidate. True if it is
        the bound vehicle's."""
        if not self.matches(msg, peer):
            return False
        ident = Identity(peer, msg.get_srcSystem(), msg.get_srcComponent())
        self.candidates[ident] = self.candidates.get(ident, 0) + 1
        if self.bound is None:
            self.bound = ident
        return ident == self.bound

    def is_vehicle(self, msg: Any, peer: Hashable) -> bool:
        """``msg`` comes from the bound autopilot (same peer, system and component)."""
        b = self.bound
        return b is not None and peer == b.peer and msg.get_srcSystem() == b.sysid and \
            msg.get_srcComponent() == b.compid

    def is_sensor(self, msg: Any, peer: Hashable) -> bool:
        """``msg`` is the configured FT sensor's reading: DEBUG_FLOAT_ARRAY "FT_SENSOR" from the bound peer with
        the configured (system, component)."""
        b = self.bound
        if b is None or peer != b.peer or msg.get_type() != "DEBUG_FLOAT_ARRAY":
            return False
        sysid = self.sensor_system or b.sysid
        if (msg.get_srcSystem(), msg.get_srcComponent()) != (sysid, self.sensor_component):
            return False
        name = msg.name if isinstance(msg.name, str) else msg.name.decode(errors="replace")
        return name.rstrip("\x00") == FT_SENSOR_NAME

    def refuse(self, msg: Any) -> bool:
        """Count ``msg`` as refused; True the first time its (system, component) is refused (report it once)."""
        if self.bound is None:
            self.before_binding += 1
            return False
        key = (msg.get_srcSystem(), msg.get_srcComponent(), msg.get_type())
        self.foreign[key] = self.foreign.get(key, 0) + 1
        src = key[:2]
        if src in self._reported:
            return False
        self._reported.add(src)
        return True

    @property
    def bound_heartbeats(self) -> int:
        """Heartbeats heard from the bound autopilot."""
        return self.candidates.get(self.bound, 0) if self.bound is not None else 0

    def rivals(self) -> list[Identity]:
        """The other candidate autopilots heard (an error while connecting)."""
        return [c for c in self.candidates if c != self.bound]

    def summary(self) -> dict[str, Any]:
        """The summary's entry: the bound identity, rivals heard, and the refused messages by source and type."""
        by_source: dict[str, dict[str, int]] = {}
        for (s, c, t), n in sorted(self.foreign.items()):
            by_source.setdefault(f"{s}/{c}", {})[t] = n
        return {"bound": str(self.bound) if self.bound else None,
                "other_autopilots": [str(r) for r in self.rivals()],
                "refused": by_source, "refused_total": sum(self.foreign.values()),
                "before_binding": self.before_binding}
