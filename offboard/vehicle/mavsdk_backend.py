"""``--backend mavsdk``: the vehicle through MAVSDK-Python 4.x, an adapter for the flight supervisor.

For users who already run MAVSDK on the companion computer. The flight (phases, failsafes, the control cycle, the
logs) is :class:`~offboard.flight.supervisor.FlightSupervisor`'s; this module only talks to MAVSDK
(:class:`~offboard.vehicle.backend.VehicleBackend`). Its callbacks run on MAVSDK's own thread and are posted to the
event loop (``call_soon_threadsafe``); every blocking MAVSDK call runs in the loop's executor.

* **Link**: MAVSDK's connection (``add_any_connection_with_handle``, MAVSDK's URL syntax is ours), the app's ids from
  the link file; MAVSDK sends its own heartbeats. The HEARTBEAT (exact custom_mode) comes through ``mavlink_direct``.
* **Telemetry**: ATTITUDE arrives as ``attitude_euler`` (degrees, ``timestamp_us`` = time_boot_ms) then
  ``attitude_angular_velocity_body`` (rad/s, no stamp), queued in that order (``TelemetryImpl::process_attitude``);
  the sample is handed over at the second, paired with the first. ``position_velocity_ned`` has no stamp: it is
  dated with the vehicle clock at arrival, so its staleness limit is at least
  :data:`~offboard.vehicle.backend.ARRIVAL_STAMPED_LIMIT_S` (its age includes the delivery lag).
* **Setpoints**: ``offboard.set_attitude_rate`` in **deg/s** (MAVSDK converts back to rad/s, SET_ATTITUDE_TARGET
  type_mask 128), thrust 0..1. MAVSDK resends the last one every 50 ms of wall time (``OffboardImpl``), so a silent
  app does not trip the offboard-loss failsafe (``resends_setpoints``: the supervisor neutralises and leaves).
* **Modes**: ``offboard.start()`` (PX4 OFFBOARD, ArduPilot GUIDED) confirmed by the heartbeat. Leaving PX4 Hold:
  ``offboard.stop()`` (ends the resend, commands Hold); every other mode by our own DO_SET_MODE through
  ``mavlink_direct.send_command`` on MAVSDK's link, resent every second. MAVSDK's Hold is never used on ArduPilot
  (older MAVSDK maps it to LOITER, which with no RC follows a low throttle stick down).
* **No .tlog** (MAVSDK exposes no raw traffic), no actuator output, FT sensor, motor outputs or parameter server.
* **Latency** is measured from MAVSDK's euler callback (after its decoding) to ``set_attitude_rate``'s return.
  MAVSDK drops what arrives while its callback thread is held up ("a subscriber is not keeping up"): measured
  against the emulator at 2x, a 100 ms stall lost 44 ms of ATTITUDE, 250 ms lost 344 ms (stale-ATTITUDE
  failsafe). The summary's ``attitude_gap_ms_max`` and ``attitude_gaps_over_1_5_periods`` show such gaps.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from offboard.config.fly import FlyConfig
from offboard.output.adapters import Setpoint
from offboard.output.thrust import SetpointError
from offboard.telemetry.state import HEARTBEAT, POSITION, Attitude, LocalPosition
from offboard.telemetry.waits import VehicleWaits
from offboard.vehicle.backend import Capabilities, SampleSink
from offboard.vehicle.personality import Heartbeat, Personality, VehicleError
from offboard.vehicle.protocol import MAV_CMD_DO_SET_MODE

__all__ = ["MAVSDK_CAPABILITIES", "MAVSDK_INSTALL_HINT", "MavsdkBackend", "attitude_rate_deg", "euler_rad",
           "mavsdk_available"]

MAVSDK_INSTALL_HINT = "pip install 'idapbc-offboard[mavsdk]'"
# how MAVSDK differs from a backend that owns the link (offboard/vehicle/backend.py: Capabilities' defaults)
MAVSDK_CAPABILITIES = Capabilities(
    name="mavsdk", position_name="position_velocity_ned", resends_setpoints=True, stamps_position_on_arrival=True,
    own_thread=True, raw_traffic=False, actuator_output=False, wrench_inputs=False, parameter_server=False,
    signing=False, zenoh_outputs=False, filters_sources=False, tasks=frozenset({"hover", "land", "step", "verify"}))
MAV_COMP_ID_AUTOPILOT1 = 1
# custom_mode values MAVSDK's offboard.start() can give on ArduPilot (its FlightMode::Offboard is GUIDED in MAVSDK
# 4.1); GUIDED_NOGPS accepted too, should a MAVSDK map to it.
_ARDUPILOT_OFFBOARD = (4, 20)
_INTEGER_PARAMS = frozenset({"GUID_OPTIONS"})
TLOG_NOTE = ("no .tlog: MAVSDK owns the connection and exposes no raw traffic on it (only with a raw:// "
             "connection fed by the caller)")


def mavsdk_available() -> bool:
    """True when MAVSDK-Python 4.x (the native ``libcmavsdk`` binding) can be imported."""
    try:
        import mavsdk.plugins.offboard
        import mavsdk.plugins.telemetry  # noqa: F401
    except Exception:  # ImportError, or the shared library failing to load
        return False
    return True


def euler_rad(roll_deg: float, pitch_deg: float, yaw_deg: float) -> tuple[float, float, float]:
    """MAVSDK's EulerAngle [deg] as ZYX Euler angles (φ, θ, ψ) [rad]."""
    return (math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg))


def attitude_rate_deg(rates_body_frd: tuple[float, float, float], thrust: float) -> tuple[float, float, float, float]:
    """A body-rate setpoint (p, q, r) [rad/s] body FRD and normalised thrust as MAVSDK's AttitudeRate fields
    (roll, pitch, yaw [deg/s], thrust [0, 1]).

    Raises :class:`SetpointError` on a non-finite value or a thrust outside [0, 1] (nothing must be sent then).
    """
    vals = (*rates_body_frd, thrust)
    if len(vals) != 4 or not all(math.isfinite(float(v)) for v in vals):
        raise SetpointError(f"non-finite setpoint {vals} refused")
    if not 0.0 <= thrust <= 1.0:
        raise SetpointError(f"thrust {thrust} outside [0, 1] refused")
    p, q, r = (math.degrees(float(v)) for v in rates_body_frd)
    return (p, q, r, float(thrust))


def _heartbeat_from_json(sysid: int, compid: int, fields_json: str) -> Heartbeat | None:
    """A :class:`Heartbeat` from mavlink_direct's JSON fields (None if it does not parse)."""
    try:
        f = json.loads(fields_json)
        return Heartbeat(sysid, compid, int(f["autopilot"]), int(f["type"]), int(f["base_mode"]),
                         int(f["custom_mode"]), int(f.get("system_status", 0)))
    except (ValueError, KeyError, TypeError):
        return None


def _finite(*groups: Any) -> bool:
    return all(math.isfinite(float(x)) for g in groups for x in g)


class DeliveryGaps:
    """Gaps between the ATTITUDE samples MAVSDK delivered: the largest in local time (with its vehicle-time gap),
    the largest between MAVSDK's own callbacks, and the samples that never arrived (vehicle-time gaps beyond
    ``skip_after`` [s] while setpoints stream)."""

    def __init__(self, skip_after: float) -> None:
        self.skip_after = float(skip_after)
        self.last = (math.nan, math.nan, math.nan)  # (local [s], perf_counter [s], vehicle [s]) of the last sample
        self.largest = (0.0, 0.0)
        self.callbacks = 0.0
        self.skipped = 0

    def seen(self, local: float, perf: float, t: float, streaming: bool) -> None:
        """A sample delivered at ``local`` (callback ``perf``), stamped ``t``."""
        l0, p0, t0 = self.last
        if math.isfinite(l0):
            gap = local - l0
            if gap > self.largest[0]:
                self.largest = (gap, t - t0)
            self.callbacks = max(self.callbacks, perf - p0)
            if t - t0 > self.skip_after and streaming:
                self.skipped += 1
        self.last = (local, perf, t)

    def summary(self) -> dict[str, Any]:
        return {"attitude_gap_ms_max": {"local": round(self.largest[0] * 1e3, 2),
                                        "vehicle": round(self.largest[1] * 1e3, 2),
                                        "mavsdk_callbacks": round(self.callbacks * 1e3, 2)},
                "attitude_gaps_over_1_5_periods": self.skipped}


class MavsdkBackend:
    """The vehicle through MAVSDK-Python (see the module docstring).

    Parameters
    ----------
    cfg : FlyConfig
        Link (URL, the app's ids, the target system), the loop rate (for the gap count).
    local_clock : callable
        Local monotonic clock [s].
    """

    capabilities = MAVSDK_CAPABILITIES

    def __init__(self, cfg: FlyConfig, local_clock: Callable[[], float] = time.monotonic) -> None:
        self.cfg = cfg
        self._local = local_clock
        self._sink: SampleSink | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self.waits = VehicleWaits(lambda: self._sink.state.clock if self._sink is not None else None, local_clock)
        self._heartbeat: Heartbeat | None = None
        self._armed: bool | None = None  # the telemetry plugin's armed flag (None: not reported yet)
        self._statustexts: list[str] = []
        self._sysid = cfg.link.target_system  # 0: the first autopilot heard
        self._euler: tuple[float, tuple[float, float, float], float] | None = None  # (t [s], rad, perf_counter)
        self._last_att_t = math.nan
        self._hb_local = math.nan  # local time [s] of the newest autopilot heartbeat
        self._gaps = DeliveryGaps(1.5 / cfg.options.rate_hz)
        self._last_thrust = 0.0  # normalised thrust of the last setpoint handed to MAVSDK
        self._sent = 0
        self._mavsdk: Any = None
        self._system: Any = None
        self.mavsdk_log: Path | None = None  # where MAVSDK's own log lines go (None: not captured)
        self._telemetry: Any = None
        self._offboard: Any = None
        self._action: Any = None
        self._param: Any = None
        self._direct: Any = None
        self._AttitudeRate: Any = None
        self._MavlinkMessage: Any = None

    # ------------------------------------------------------------------ open / connect
    def open_offline(self, sink: SampleSink, offboard: Any, attitude_rate: Callable[..., Any] = tuple,
                     target_system: int = 1) -> None:
        """Bind ``sink`` with no MAVSDK (replays of recorded callbacks): setpoints go to ``offboard``'s
        ``set_attitude_rate(attitude_rate(roll_deg_s, pitch_deg_s, yaw_deg_s, thrust))``."""
        self._sink = sink
        self._offboard = offboard
        self._AttitudeRate = attitude_rate
        self._sysid = target_system

    @property
    def target_system(self) -> int:
        """The autopilot's system id the backend listens to (0: the first one heard)."""
        return self._sysid

    @target_system.setter
    def target_system(self, sysid: int) -> None:
        self._sysid = int(sysid)

    async def open(self, sink: SampleSink) -> None:
        from mavsdk.mavsdk import Configuration, Mavsdk
        from mavsdk.plugins.mavlink_direct import MavlinkMessage
        from mavsdk.plugins.offboard import AttitudeRate

        self._sink = sink
        self._loop = asyncio.get_running_loop()
        self._AttitudeRate, self._MavlinkMessage = AttitudeRate, MavlinkMessage
        link = self.cfg.link
        self._capture_mavsdk_log()
        self._mavsdk = Mavsdk(Configuration.create_manual(link.sysid, link.compid, True))
        try:
            await self._call(self._mavsdk.add_any_connection_with_handle, link.url)
        except Exception as exc:  # MAVSDK's ConnectionError: bad URL, port in use, no serial device
            raise OSError(f"MAVSDK could not open {link.url}: {exc}") from None

    def _capture_mavsdk_log(self) -> None:
        """MAVSDK's own log lines (colour-coded debug output of libcmavsdk) go into ``<log_dir>/mavsdk-<time>.log``
        instead of interleaving with the app's output; ``--mavsdk-log-console`` prints them as well."""
        try:
            from mavsdk import log_subscribe
        except ImportError:  # an older MAVSDK without the log API: its lines stay on the console
            return
        o = self.cfg.options
        path = Path(o.log_dir) / f"mavsdk-{time.strftime('%Y%m%d-%H%M%S')}.log"
        console = o.mavsdk_log_console
        self.mavsdk_log = path
        lock = threading.Lock()

        def on_log(level: Any, message: str, file: str | None, line: int) -> bool:
            with lock:
                path.parent.mkdir(parents=True, exist_ok=True)
                with path.open("a", encoding="utf-8") as fh:
                    fh.write(f"{time.time():.3f} [{getattr(level, 'name', level)}] {message}"
                             f"{f' ({file}:{line})' if file else ''}\n")
            return not console  # True: MAVSDK does not print it itself

        log_subscribe(on_log)

    async def connect(self) -> Heartbeat:
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.mavlink_direct import MavlinkDirect
        from mavsdk.plugins.offboard import Offboard
        from mavsdk.plugins.param import Param
        from mavsdk.plugins.telemetry import Telemetry

        link = self.cfg.link
        self._system = await self._call(self._mavsdk.first_autopilot, 15.0)
        if self._system is None:
            raise VehicleError(f"no autopilot heartbeat on {link.url} within 15 s")
        sysid = self._system.get_system_id()
        if self._sysid and sysid != self._sysid:
            raise VehicleError(f"the first autopilot is system {sysid}, the link file asks for {self._sysid}")
        self._sysid = sysid
        self._telemetry = tel = Telemetry(self._system)
        self._offboard = Offboard(self._system)
        self._action = Action(self._system)
        self._param = Param(self._system)
        self._direct = MavlinkDirect(self._system)
        tel.subscribe_attitude_euler(self._cb_euler)
        tel.subscribe_attitude_angular_velocity_body(self._cb_rates)
        tel.subscribe_position_velocity_ned(self._cb_position)
        tel.subscribe_armed(self._cb_armed)
        tel.subscribe_landed_state(self._cb_landed)
        tel.subscribe_home(self._cb_home)
        tel.subscribe_status_text(self._cb_statustext)
        self._direct.subscribe_message("HEARTBEAT", self._cb_heartbeat)
        if not await self.waits.wait_for(lambda: self._heartbeat is not None, 5.0):
            raise VehicleError("MAVSDK saw the autopilot but no HEARTBEAT reached the app within 5 s")
        assert self._heartbeat is not None
        return self._heartbeat

    @property
    def heartbeat(self) -> Heartbeat | None:
        return self._heartbeat

    @property
    def armed(self) -> bool:
        if self._armed is not None:
            return self._armed
        return self._heartbeat is not None and self._heartbeat.armed

    # ------------------------------------------------------------------ time (vehicle clock; wakes on every event)
    def _wake(self) -> None:
        self.waits.heard()

    async def _call(self, fn: Callable[..., Any], *args: Any) -> Any:
        """A blocking MAVSDK call, off the event loop."""
        return await asyncio.get_running_loop().run_in_executor(None, fn, *args)

    # ------------------------------------------------------------------ MAVSDK callbacks (its thread → our loop)
    def _post(self, fn: Callable[..., None], *args: Any) -> None:
        loop = self._loop
        if loop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
                loop.call_soon_threadsafe(fn, *args)

    def _cb_euler(self, e: Any, _ud: Any) -> None:
        self._post(self._on_euler, e.timestamp_us * 1e-6, (e.roll_deg, e.pitch_deg, e.yaw_deg), time.perf_counter())

    def _cb_rates(self, w: Any, _ud: Any) -> None:
        self._post(self._on_rates, (w.roll_rad_s, w.pitch_rad_s, w.yaw_rad_s))

    def _cb_position(self, pv: Any, _ud: Any) -> None:
        p, v = pv.position, pv.velocity
        self._post(self._on_position, (p.north_m, p.east_m, p.down_m), (v.north_m_s, v.east_m_s, v.down_m_s))

    def _cb_heartbeat(self, m: Any, _ud: Any) -> None:
        self._post(self._on_heartbeat, m.system_id, m.component_id, m.fields_json)

    def _cb_armed(self, armed: bool, _ud: Any) -> None:
        self._post(self._on_armed, bool(armed))

    def _cb_landed(self, state: Any, _ud: Any) -> None:
        self._post(self._on_landed, int(state))

    def _cb_home(self, h: Any, _ud: Any) -> None:
        self._post(self._on_home, float(h.local_down_m))

    def _cb_statustext(self, s: Any, _ud: Any) -> None:
        self._post(self._on_statustext, str(s.text))

    # ------------------------------------------------------------------ receive path (on our loop)
    def _on_euler(self, t: float, deg: tuple[float, float, float], perf: float) -> None:
        self._euler = (t, euler_rad(*deg), perf)

    def _on_rates(self, rates: tuple[float, float, float]) -> None:
        e, sink = self._euler, self._sink
        if e is None or sink is None:
            return
        t, euler, perf = e
        if t == self._last_att_t:
            return  # the pair was used already (or a duplicate)
        local = self._local()
        state = sink.state
        if _finite((t,), euler, rates):  # a non-finite sample is refused by the sink (failsafe)
            self._gaps.seen(local, perf, t, getattr(sink, "phase", None) in ("streaming", "active"))
            self._last_att_t = t
            if math.isinf(state.age(HEARTBEAT, t)) and math.isfinite(self._hb_local):
                # heartbeats seen before the first ATTITUDE (ArduPilot streams nothing until asked): date the last
                # one (the clock has no sample yet, so its rate is 1 before and after this sample)
                state.stamp(HEARTBEAT, t - (local - self._hb_local) * state.clock.rate)
        sink.on_attitude(Attitude(t, euler, rates, (self._sysid, MAV_COMP_ID_AUTOPILOT1, "ATTITUDE")), local, perf)
        self._wake()

    def _on_position(self, p: tuple[float, float, float], v: tuple[float, float, float]) -> None:
        sink = self._sink
        if sink is None:
            return
        state = sink.state
        t = state.clock.now(self._local())  # no timestamp from MAVSDK: the vehicle clock at arrival (extrapolated)
        if not math.isfinite(t):
            return  # no clock yet (no ATTITUDE seen)
        if not _finite(p, v):
            state.fault = f"non-finite LOCAL_POSITION_NED (position {p}, velocity {v})"
            state.fault_count += 1
            sink.on_failsafe(state.fault)
        else:
            # stored here, not through sink.on_position: a sample dated by the clock must not feed the clock
            state.position = LocalPosition(t, p, v, (self._sysid, MAV_COMP_ID_AUTOPILOT1, "LOCAL_POSITION_NED"))
            state.stamp(POSITION, t)
        self._wake()

    def _on_heartbeat(self, sysid: int, compid: int, fields_json: str) -> None:
        if compid != MAV_COMP_ID_AUTOPILOT1 or (self._sysid and sysid != self._sysid):
            return
        hb = _heartbeat_from_json(sysid, compid, fields_json)
        if hb is None:
            return
        self._heartbeat = hb
        self._hb_local = self._local()
        if self._sink is not None:
            self._sink.on_heartbeat(hb)  # stamped with now(): ignored (nan) before the clock exists, see _on_rates
        self._wake()

    def _on_armed(self, armed: bool) -> None:
        self._armed = armed
        if self._sink is not None:
            self._sink.on_armed(armed)
        self._wake()

    def _on_landed(self, state: int) -> None:
        if state in (1, 2, 3, 4) and self._sink is not None:  # ON_GROUND, IN_AIR, TAKING_OFF, LANDING (0 unknown)
            self._sink.on_landed(state == 1)
            self._wake()

    def _on_home(self, down: float) -> None:
        if self._sink is not None:
            self._sink.on_home(down)
            self._wake()

    def _on_statustext(self, text: str) -> None:
        self._statustexts.append(text)
        del self._statustexts[:-10]
        self._wake()

    def statustexts(self) -> list[str]:
        return list(self._statustexts)

    def _texts(self) -> str:
        return f" ({'; '.join(self._statustexts[-3:])})" if self._statustexts else ""

    def drain(self) -> int:
        return 0  # MAVSDK owns the socket: there is no backlog to read

    # ------------------------------------------------------------------ commands
    async def request_streams(self, streams: list[tuple[str, float]], personality: Personality) -> list[str]:
        tel = self._telemetry
        setters = {"attitude": ("attitude", tel.set_rate_attitude_euler),
                   "position": ("position_velocity_ned", tel.set_rate_position_velocity_ned),
                   "landed": ("landed_state", tel.set_rate_landed_state)}
        warnings = []
        for kind, hz in streams:
            if kind not in setters:  # home: MAVSDK streams it; the others are refused by the capabilities
                continue
            what, fn = setters[kind]
            try:
                await self._call(fn, hz)
            except Exception as exc:  # TelemetryError: the vehicle refused the rate
                warnings.append(f"warning: the vehicle did not accept {what} at {hz:g} Hz ({exc})")
        return warnings

    async def _get(self, name: str, integer: bool) -> float:
        fn = self._param.get_param_int if integer else self._param.get_param_float
        return float(await self._call(fn, name))

    async def get_param(self, name: str) -> float | None:
        integer = name in _INTEGER_PARAMS
        try:
            return await self._get(name, integer)
        except Exception as exc:
            if getattr(getattr(exc, "result", None), "name", "") in ("WRONG_TYPE", "TYPE_MISMATCH"):
                with contextlib.suppress(Exception):
                    return await self._get(name, not integer)
            if self._sink is not None:
                self._sink.say(f"warning: MAVSDK could not read {name} ({exc})")
            return None

    async def set_param(self, name: str, value: float, integer: bool) -> float | None:
        try:
            if integer:
                await self._call(self._param.set_param_int, name, int(value))
            else:
                await self._call(self._param.set_param_float, name, float(value))
            return await self._get(name, integer)
        except Exception as exc:
            if self._sink is not None:
                self._sink.say(f"warning: MAVSDK could not set {name} to {value:g} ({exc})")
            return None

    async def flight_sw_version(self) -> int | None:
        return None  # only --output actuator asks, and it is refused for this backend

    def _mode_is(self, value: int) -> bool:
        return self._heartbeat is not None and self._heartbeat.custom_mode == value

    async def enter_offboard(self, personality: Personality) -> int:
        try:
            await self._call(self._offboard.start)  # MAVSDK refuses it before a first setpoint
        except Exception as exc:
            raise VehicleError(f"offboard.start() refused: {exc}" + self._texts()) from None
        want = (personality.offboard_mode,) if personality.name == "px4" else _ARDUPILOT_OFFBOARD
        shown = await self.waits.wait_for(lambda: self._heartbeat is not None and self._heartbeat.custom_mode in want,
                                          6.0)
        if not shown:
            raise VehicleError("the offboard mode was not shown by the heartbeat within 6 s" + self._texts())
        assert self._heartbeat is not None
        return self._heartbeat.custom_mode

    async def set_mode(self, personality: Personality, custom_mode: int, timeout: float, leaving: bool) -> bool:
        if leaving and personality.name == "px4" and custom_mode == personality.mode_value("AUTO.LOITER"):
            try:
                await self._call(self._offboard.stop)  # stops MAVSDK's resend, commands Hold
            except Exception as exc:
                if self._sink is not None:
                    self._sink.say(f"warning: offboard.stop() failed ({exc}); commanding Hold directly")
                await self._command_mode(personality, custom_mode)
            return await self.waits.wait_for(lambda: self._mode_is(custom_mode), timeout)
        # DO_SET_MODE, resent every second (ArduPilot ignores its first second); local time before the clock exists
        dl = self.waits.deadline(timeout)
        while not dl.expired:
            await self._command_mode(personality, custom_mode)
            if await self.waits.wait_for(lambda: self._mode_is(custom_mode), min(1.0, dl.remaining)):
                return True
        return self._mode_is(custom_mode)

    async def _command_mode(self, personality: Personality, value: int) -> int | None:
        """One COMMAND_LONG DO_SET_MODE through mavlink_direct; the MAV_RESULT of its ack (None: no ack)."""
        p1, p2, p3 = personality.set_mode_params(value)
        fields = {"target_system": self._sysid, "target_component": MAV_COMP_ID_AUTOPILOT1,
                  "command": MAV_CMD_DO_SET_MODE, "confirmation": 0, "param1": p1, "param2": p2, "param3": p3,
                  "param4": 0.0, "param5": 0.0, "param6": 0.0, "param7": 0.0}
        link = self.cfg.link
        try:
            msg = self._MavlinkMessage("COMMAND_LONG", link.sysid, link.compid, self._sysid, MAV_COMP_ID_AUTOPILOT1,
                                       json.dumps(fields))
            ack = await self._call(self._direct.send_command, msg)
            return int(json.loads(ack.fields_json)["result"])
        except Exception:  # no final ack (MavlinkDirectError), or an ack that does not parse
            return None

    async def arm(self) -> tuple[bool, str]:
        try:
            await self._call(self._action.arm)
        except Exception as exc:
            return False, f"{exc}" + self._texts()
        return True, ""

    def attach_output(self, kind: str, send: Any) -> None:
        raise VehicleError(f"--backend mavsdk cannot send {kind} setpoints over another link; use --backend mavlink")

    def send(self, sp: Setpoint) -> None:
        if sp.kind != "rates":
            raise VehicleError(f"--backend mavsdk cannot send a {sp.kind} setpoint")
        v = sp.values
        fields = attitude_rate_deg((v[0], v[1], v[2]), v[3])  # raises SetpointError on NaN/Inf: nothing leaves
        self._offboard.set_attitude_rate(self._AttitudeRate(*fields))
        self._sent += 1
        self._last_thrust = fields[3]

    def neutralise(self, thrust: float | None) -> None:
        """Replace the setpoint MAVSDK keeps resending at 20 Hz by zero body rates and ``thrust`` (None: the last
        one sent), so that until the mode has changed the vehicle is not flown on a stale command."""
        if self._offboard is None or self._AttitudeRate is None or self._sent == 0:
            return
        th = self._last_thrust if thrust is None else thrust
        with contextlib.suppress(Exception):  # best effort: the mode change follows in any case
            self._offboard.set_attitude_rate(self._AttitudeRate(0.0, 0.0, 0.0, th))

    async def stop_resend(self) -> None:
        if self._offboard is not None:
            with contextlib.suppress(Exception):
                await self._call(self._offboard.stop)

    def stop_unused_streams(self) -> str | None:
        """Nothing: MAVSDK requests and owns the streams of its connection."""
        return None

    # ------------------------------------------------------------------ end
    def summary(self) -> dict[str, Any]:
        return {
            "tlog": None, "tlog_note": TLOG_NOTE, "mavsdk_log": str(self.mavsdk_log) if self.mavsdk_log else None,
            **self._gaps.summary(),
            "missed_cycles_note": ("one setpoint is handed to MAVSDK inside every cycle, so no cycle is missed in the "
                                   "main backend's sense; samples MAVSDK never delivered count in "
                                   "attitude_gaps_over_1_5_periods"),
            "latency_measured_from": "MAVSDK's attitude_euler callback to set_attitude_rate's return",
        }

    def close(self) -> None:
        for plugin in (self._telemetry, self._offboard, self._action, self._param, self._direct):
            if plugin is not None:
                with contextlib.suppress(Exception):
                    plugin.destroy()
        if self._mavsdk is not None:
            with contextlib.suppress(Exception):
                self._mavsdk.destroy()
        self._telemetry = self._offboard = self._action = self._param = self._direct = None
        self._system = self._mavsdk = None
