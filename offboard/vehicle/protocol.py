"""The MAVLink vehicle protocol seen from the companion computer: modes, arming, commands, parameters, streams.
"""

from __future__ import annotations

import asyncio
import math
import struct
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from offboard.link.mavlink import MavlinkConnection
from offboard.telemetry.state import VehicleClock
from offboard.telemetry.waits import SILENCE_S, VehicleWaits
from offboard.vehicle.binding import AUTOPILOT_TYPES
from offboard.vehicle.personality import MAV_AUTOPILOT_PX4, Heartbeat, Personality, VehicleError

__all__ = ["VehicleLink"]


_VEHICLE_TYPES = AUTOPILOT_TYPES
MAV_RESULT_NAMES = {k: v.name.removeprefix("MAV_RESULT_") for k, v in mavlink.enums["MAV_RESULT"].items()
                    if not v.name.endswith("_ENUM_END")}
MAV_RESULT_NAMES.setdefault(6, "CANCELLED")  # in MAVLink's common.xml; pymavlink's bundled dialect may predate it
MAV_RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
MAV_CMD_REQUEST_MESSAGE = mavlink.MAV_CMD_REQUEST_MESSAGE
MAV_CMD_SET_MESSAGE_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
MAV_CMD_COMPONENT_ARM_DISARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
MAV_CMD_DO_SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
_INT_PARAM_TYPES = (1, 2, 3, 4, 5, 6)  # MAV_PARAM_TYPE_UINT8 .. INT32


class VehicleLink:
    """Commands, parameters and modes over one MAVLink connection, with timeouts on the vehicle clock.

    Parameters
    ----------
    conn : MavlinkConnection
        The open connection (its ``on_message`` must call :meth:`handle`).
    clock : VehicleClock
        The vehicle clock estimate (fed by the telemetry).
    target_system, target_component : int
        The autopilot's ids; target_system 0 = the first autopilot heard.
    send_hook : callable, optional
        Called with every frame sent (for the .tlog).
    local_clock : callable
        Local monotonic clock [s].
    """

    def __init__(
        self, conn: MavlinkConnection, clock: VehicleClock, target_system: int = 0, target_component: int = 1,
        send_hook: Callable[[bytes], None] | None = None, local_clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.conn = conn
        self.mav = conn.mav
        self.clock = clock
        self.target_system = target_system
        self.target_component = target_component
        self.peer: Any = None  # the bound vehicle's peer: every frame goes there once bound (None: to every peer)
        self.heartbeat: Heartbeat | None = None
        self.heartbeat_time = math.nan  # vehicle time of the last autopilot heartbeat
        self.autopilot_version: Any = None
        self.statustexts: list[str] = []
        self._send_hook = send_hook
        self._local = local_clock
        self.waits = VehicleWaits(lambda: clock, local_clock)
        self._acks: dict[int, asyncio.Future[int]] = {}
        self._ack_duplicates: dict[int, int] = {}  # PX4: the second copy of an ACK still to come, per command
        self._params: dict[str, asyncio.Future[float]] = {}
        self.on_heartbeat: Callable[[Heartbeat], None] | None = None

    # ------------------------------------------------------------------ time
    def now(self) -> float:
        """Vehicle time [s]: the stamp of the newest message (the local clock before the first stamped message).

        Not extrapolated between messages, so everything timed by it depends on the vehicle's messages alone."""
        t = self.waits.now()
        return self._local() if math.isnan(t) else t

    async def sleep(self, vehicle_seconds: float, silence: float = SILENCE_S) -> None:
        """Sleep ``vehicle_seconds`` of the vehicle clock (:meth:`VehicleWaits.sleep`)."""
        await self.waits.sleep(vehicle_seconds, silence)

    async def wait_for(self, predicate: Callable[[], bool], timeout: float, silence: float = SILENCE_S) -> bool:
        """Until ``predicate()`` or ``timeout`` [s] of vehicle time (:meth:`VehicleWaits.wait_for`)."""
        return await self.waits.wait_for(predicate, timeout, silence)

    async def wait_local(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Until ``predicate()`` or ``timeout`` [s] of local time: before the vehicle clock exists."""
        return await self.waits.wait_local(predicate, timeout)

    # ------------------------------------------------------------------ receive
    def handle(self, msg: Any) -> int:
        """Feed one received message (called by the app for every message); returns the number of waiters it
        woke (:meth:`offboard.telemetry.waits.VehicleWaits.heard`)."""
        t = msg.get_type()
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        if t == "HEARTBEAT":
            if msg.type in _VEHICLE_TYPES and msg.autopilot != 8 and (
                self.target_system in (0, src_sys)
            ) and (self.heartbeat is None or (src_sys, src_comp) == (self.heartbeat.sysid, self.heartbeat.compid)):
                if self.target_system == 0:
                    self.target_system = src_sys
                    self.target_component = src_comp
                hb = Heartbeat(src_sys, src_comp, msg.autopilot, msg.type, msg.base_mode, msg.custom_mode,
                               msg.system_status)
                self.heartbeat = hb
                self.heartbeat_time = self.now()
                if self.on_heartbeat is not None:
                    self.on_heartbeat(hb)
        elif t == "COMMAND_ACK":
            fut = self._acks.get(msg.command)
            if self._ack_duplicates.get(msg.command, 0) > 0:
                # PX4 sends each ACK twice: the copy must not answer the next command with the same id.
                self._ack_duplicates[msg.command] -= 1
            elif fut is not None and not fut.done() and msg.result != 5:  # IN_PROGRESS: keep waiting
                fut.set_result(int(msg.result))
                if self.heartbeat is not None and self.heartbeat.autopilot == MAV_AUTOPILOT_PX4:
                    self._ack_duplicates[msg.command] = 1
        elif t == "PARAM_VALUE":
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
            name = name.rstrip("\x00")
            fut2 = self._params.get(name)
            if fut2 is not None and not fut2.done():
                fut2.set_result(self._param_value(msg))
        elif t == "AUTOPILOT_VERSION":
            self.autopilot_version = msg
        elif t == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            self.statustexts.append(text.rstrip("\x00"))
            del self.statustexts[:-50]
        return self.waits.heard()

    def _param_value(self, msg: Any) -> float:
        """PARAM_VALUE's value: PX4 carries an integer parameter's bytes in the float (MAV_PROTOCOL_CAPABILITY_
        PARAM_ENCODE_BYTEWISE), ArduPilot its value cast to float."""
        v = float(msg.param_value)
        ptype = int(msg.param_type)
        hb = self.heartbeat
        if ptype in _INT_PARAM_TYPES and hb is not None and hb.autopilot == MAV_AUTOPILOT_PX4:
            raw = struct.pack("<f", v)
            return float(struct.unpack("<i" if ptype in (2, 4, 6) else "<I", raw)[0])
        return v

    # ------------------------------------------------------------------ send
    def send(self, msg: Any, peer: Any = None) -> None:
        """Send a message (and log the frame) to ``peer``, by default the bound vehicle's (:attr:`peer`): never to
        whoever spoke last on a ``udpin`` link."""
        frame = self.conn.send(msg, peer if peer is not None else self.peer)
        if self._send_hook is not None:
            self._send_hook(frame)

    async def command(
        self, command: int, params: tuple[float, ...], timeout: float = 1.0, retries: int = 3,
    ) -> int | None:
        """COMMAND_LONG, resent up to ``retries`` times; the MAV_RESULT of its ACK, None if never acknowledged."""
        p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
        if not all(math.isfinite(x) for x in p):
            raise VehicleError(f"refusing to send command {command} with non-finite parameters {p}")
        loop = asyncio.get_running_loop()
        for attempt in range(retries):
            fut: asyncio.Future[int] = loop.create_future()
            self._acks[command] = fut
            self.send(self.mav.command_long_encode(self.target_system, self.target_component, command, attempt, *p))
            try:
                result = await self.waits.answer(fut, timeout)
            finally:
                if self._acks.get(command) is fut:
                    del self._acks[command]
            if result is not None:
                return int(result)
        return None

    async def set_message_interval(self, msg_id: int, hz: float) -> bool:
        """Ask for ``msg_id`` at ``hz`` [Hz] (MAV_CMD_SET_MESSAGE_INTERVAL); True when ACCEPTED."""
        r = await self.command(MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1e6 / hz))
        return r == MAV_RESULT_ACCEPTED

    async def request_message(self, msg_id: int) -> int | None:
        """MAV_CMD_REQUEST_MESSAGE for ``msg_id``; the ACK result."""
        return await self.command(MAV_CMD_REQUEST_MESSAGE, (msg_id,))

    async def get_param(self, name: str, timeout: float = 1.0, retries: int = 3) -> float | None:
        """Read a parameter (PARAM_REQUEST_READ → PARAM_VALUE); None if it never answers."""
        loop = asyncio.get_running_loop()
        for _ in range(retries):
            fut: asyncio.Future[float] = loop.create_future()
            self._params[name] = fut
            self.send(self.mav.param_request_read_encode(self.target_system, self.target_component,
                                                         name.encode(), -1))
            try:
                value = await self.waits.answer(fut, timeout)
            finally:
                self._params.pop(name, None)
            if value is not None:
                return float(value)
        return None

    async def set_param(self, name: str, value: float, param_type: int, timeout: float = 1.0,
                        retries: int = 3) -> float | None:
        """PARAM_SET and wait for the echoed PARAM_VALUE; the value the vehicle now has (None: no answer)."""
        if not math.isfinite(value):
            raise VehicleError(f"refusing to set {name} to a non-finite value")
        loop = asyncio.get_running_loop()
        for _ in range(retries):
            fut: asyncio.Future[float] = loop.create_future()
            self._params[name] = fut
            self.send(self.mav.param_set_encode(self.target_system, self.target_component, name.encode(),
                                                float(value), param_type))
            try:
                echoed = await self.waits.answer(fut, timeout)
            finally:
                self._params.pop(name, None)
            if echoed is not None:
                return float(echoed)
        return None

    def mode_is(self, custom_mode: int) -> bool:
        """The last heartbeat shows ``custom_mode``."""
        return self.heartbeat is not None and self.heartbeat.custom_mode == custom_mode

    @property
    def armed(self) -> bool:
        return self.heartbeat is not None and self.heartbeat.armed

    async def set_mode(self, personality: Personality, custom_mode: int, timeout: float = 6.0,
                       resend: float = 1.0) -> bool:
        """DO_SET_MODE until the heartbeat shows ``custom_mode`` (resent every ``resend`` s); False once
        ``timeout`` [s] of vehicle time has passed or the vehicle went silent."""
        dl = self.waits.deadline(timeout)
        while not self.mode_is(custom_mode):
            if dl.expired:
                return False
            await self.command(MAV_CMD_DO_SET_MODE, personality.set_mode_params(custom_mode),
                               timeout=min(0.5, dl.remaining), retries=1)
            if await self.wait_for(lambda: self.mode_is(custom_mode), min(resend, dl.remaining)):
                return True
        return True

    async def arm(self, arm: bool = True, timeout: float = 30.0, retry: float = 1.0) -> tuple[bool, str]:
        """Arm (or disarm) and confirm from the heartbeat, retrying every ``retry`` s while refused (a real
        autopilot is armable only some seconds after its estimate is ready); (ok, explanation of the last refusal).
        ``timeout`` [s] is vehicle time; a vehicle that goes silent ends the attempts too."""
        dl = self.waits.deadline(timeout)
        last = "no answer"
        while self.armed != arm:
            if dl.expired:
                return False, last
            r = await self.command(MAV_CMD_COMPONENT_ARM_DISARM, (1.0 if arm else 0.0, 0.0), timeout=0.5, retries=1)
            if r is not None and r != MAV_RESULT_ACCEPTED:
                texts = "; ".join(self.statustexts[-3:])
                last = f"{MAV_RESULT_NAMES.get(r, r)}" + (f" ({texts})" if texts else "")
                await self.sleep(min(retry, dl.remaining))
                continue
            if r == MAV_RESULT_ACCEPTED:
                last = "accepted but the heartbeat does not show it"
            await self.wait_for(lambda: self.armed == arm, min(retry, dl.remaining))
        return True, ""
