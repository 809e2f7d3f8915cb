"""``--backend mavlink`` (the default): the vehicle over the app's own link with pymavlink's codec.

The app is its own MAVLink component (onboard computer, compid 191 by default): it sends a heartbeat and a
TIMESYNC request every second of vehicle time, answers the vehicle's TIMESYNC requests, and answers the parameter
protocol for its own component (in-flight reconfiguration, :mod:`offboard.vehicle.param_server`). Every frame,
sent and received, goes into the flight's .tlog.

Receive path (one callback per message, no polling): ATTITUDE (from the bound autopilot's system), LOCAL_POSITION_NED,
the FT sensor (DEBUG_FLOAT_ARRAY ``FT_SENSOR``), the motor outputs (PX4 ACTUATOR_OUTPUT_STATUS, ArduPilot
SERVO_OUTPUT_RAW, through the vehicle's motor model), EXTENDED_SYS_STATE, HOME_POSITION and HEARTBEAT become
samples for the supervisor (:class:`~offboard.vehicle.backend.SampleSink`). Setpoints: SET_ATTITUDE_TARGET
type_mask 128 (body rates, thrust) or SET_ACTUATOR_CONTROL_TARGET (normalised controls), stamped with the sample's
vehicle time.

Streams nothing reads: at the start of a flight (:meth:`MavlinkBackend.stop_unused_streams`) the autopilot is asked
to stop, on this link only, every message it has been streaming to the app that the flight does not read (PX4's
"onboard" set: HIGHRES_IMU, ATTITUDE_QUATERNION, ODOMETRY, GLOBAL_POSITION_INT …), and as the link closes to send
them again at the rates they had. Each one not sent is a datagram the app does not decode-peek, count and append
to the .tlog (docs/cpu.md).
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from offboard.config.fly import FlyConfig
from offboard.link.mavlink import MavlinkCodec, MavlinkConnection, is_signed, open_mavlink
from offboard.link.signing import SigningClock, SigningError, SigningVerifier, key_store_path, load_key
from offboard.output.adapters import Setpoint
from offboard.records.log import TlogWriter
from offboard.telemetry.motors import MotorModel
from offboard.telemetry.state import Attitude, LocalPosition, MotorReport, ToolWrench
from offboard.telemetry.waits import VehicleWaits
from offboard.vehicle.backend import Capabilities, SampleSink
from offboard.vehicle.binding import VehicleBinding, peer_text
from offboard.vehicle.link_budget import message_name
from offboard.vehicle.param_server import MAV_SEVERITY_WARNING, ParamServer, param_id_text
from offboard.vehicle.personality import (
    MAV_PARAM_TYPE_INT32,
    MAV_PARAM_TYPE_REAL32,
    Heartbeat,
    Personality,
    VehicleError,
)
from offboard.vehicle.protocol import VehicleLink

__all__ = ["LOCKSTEP_RELEASE_COMMAND", "MAVLINK_CAPABILITIES", "NOOP_TYPE_MASK", "MavlinkBackend", "setpoint_stamp"]

ATTITUDE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE  # 128: body rates and thrust only
# Every field ignored (rates, throttle, attitude): the no-op setpoint of --lockstep (FlyOptions.lockstep)
NOOP_TYPE_MASK = (mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                  | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                  | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
                  | mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE | ATTITUDE_IGNORE)
# MAV_CMD_USER_2 to the vehicle as a --lockstep app closes its link: "this client leaves", so that a lockstep
# emulator free-runs at once instead of waiting its lockstep timeout of wall time for an answer that will not come
# (the emulator's EMU_CMD_LOCKSTEP_RELEASE; docs/lockstep.md). Sent only with --lockstep, never to a real vehicle.
LOCKSTEP_RELEASE_COMMAND = 31011
_STREAM_IDS = {
    "attitude": mavlink.MAVLINK_MSG_ID_ATTITUDE,
    "position": mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    "landed": mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    "home": mavlink.MAVLINK_MSG_ID_HOME_POSITION,
    "ft_sensor": mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY,
}

# Every message id the receive path reads a field of (this module, the binding, VehicleLink.handle, the parameter
# server): the codec decodes these and hands the others over undecoded (offboard.link.mavlink.RawFrame), counted,
# into the .tlog and the binding's counts as before (docs/cpu.md). The motor outputs only with the motor model.
DECODED_IDS = frozenset({
    mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION, mavlink.MAVLINK_MSG_ID_TIMESYNC, mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY,
    mavlink.MAVLINK_MSG_ID_COMMAND_ACK, mavlink.MAVLINK_MSG_ID_PARAM_VALUE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    mavlink.MAVLINK_MSG_ID_STATUSTEXT, mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ, mavlink.MAVLINK_MSG_ID_PARAM_SET,
})
MOTOR_IDS = frozenset({mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW})
# Read later from the flight's .tlog: the motor outputs (``offboard plot``'s autopilot panel); never stopped
RECORDED_IDS = MOTOR_IDS

MAVLINK_CAPABILITIES = Capabilities(name="mavlink", position_name="LOCAL_POSITION_NED", signing=True)
CONNECT_TIMEOUT_S = 15.0  # local time for the first autopilot heartbeat
# SET_MESSAGE_INTERVAL's interval [µs] that stops a stream: exactly -1 (ArduPilot reads any other negative value as
# "as fast as possible"; PX4 stops on any negative one). A stream is given back at the interval measured before the
# stop, not with 0: PX4 passes 0 ("default rate") on as a negative rate, which its configure_stream makes
# "unlimited" (every update of the stream's topic), not the rate the stream had.
STOP_INTERVAL_US = -1.0
STREAM_MIN_FRAMES = 2  # frames of one id heard from the bound autopilot that make it a stream (not a one-off reply)




def setpoint_stamp(kind: str, t: float) -> int:
    """The stamp a setpoint answering the sample of vehicle time ``t`` [s] carries: SET_ACTUATOR_CONTROL_TARGET
    time_usec [µs], SET_ATTITUDE_TARGET time_boot_ms [ms] (the sample's own, so a lockstep emulator can match it)."""
    return round(t * 1e6) if kind == "actuator" else round(t * 1e3) & 0xFFFFFFFF


class MavlinkBackend:
    """The vehicle over MAVLink (see the module docstring).

    Parameters
    ----------
    cfg : FlyConfig
        Link (URL, ids, target), the tlog folder, the motor model (``--wrench observer`` in rates mode).
    local_clock : callable
        Local monotonic clock [s].
    """

    capabilities = MAVLINK_CAPABILITIES
    dialect_name = "common"  # pymavlink dialect of the link (``offboard check``: ardupilotmega, for EKF_STATUS_REPORT)

    def __init__(self, cfg: FlyConfig, local_clock: Callable[[], float] = time.monotonic) -> None:
        self.cfg = cfg
        # called with every message of the bound autopilot before it is handled (``offboard check``'s measurements)
        self.on_vehicle_message: Callable[[Any], None] | None = None
        self._local = local_clock
        o = cfg.options
        self.motor_model = MotorModel(cfg.airframe) if o.wrench == "observer" and o.output == "rates" else None
        self.conn: MavlinkConnection | None = None
        self.link: VehicleLink | None = None
        self.tlog: TlogWriter | None = None
        self.param_server: ParamServer | None = None
        self._sink: SampleSink | None = None
        self._hb_task: asyncio.Task[None] | None = None
        self._ts_sent: list[int] = []
        self._param_requests: dict[str, int] = {}
        self._timesync_rtt: list[float] = []
        self._px4 = False
        self._setpoints = 0  # setpoints sent (a --lockstep no-op answers an ATTITUDE that got none)
        self._other_outputs: dict[str, Callable[[Setpoint], None]] = {}  # kind -> a sender on another link
        self.noop_setpoints = 0
        self._settling = False
        lk = cfg.link
        self.binding = VehicleBinding(lk.target_system, lk.target_component, lk.vehicle_address, lk.sensor_system,
                                      lk.sensor_component)
        self.param_sets_refused: dict[str, int] = {}
        self.accuracy: dict[str, float] | None = None  # last ESTIMATOR_STATUS (PX4): the estimator's accuracy
        # per message id heard from the bound autopilot until stop_unused_streams (None after it): [frames, vehicle
        # time of the first, of the last] (vehicle time of the newest stamped message at their arrival)
        self._heard_ids: dict[int, list[float]] | None = {}
        self.streams_stopped: dict[int, str] = {}  # id -> name of the streams stop_unused_streams asked to stop
        self._restore_us: dict[int, float] = {}  # id -> interval [µs] measured before the stop, given back at close
        self._restored = False

    # ------------------------------------------------------------------ open / connect
    async def open(self, sink: SampleSink) -> None:
        self._sink = sink
        link = self.cfg.link
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.tlog = TlogWriter(Path(self.cfg.options.log_dir) / f"flight-{stamp}.tlog", local_clock=self._local)
        self.conn = conn = await open_mavlink(link.url, link.sysid, link.compid, self._on_message,
                                              dialect_name=self.dialect_name)
        if link.signing_key:
            try:
                key = load_key(link.signing_key)
            except SigningError as exc:
                conn.close()
                raise VehicleError(str(exc)) from None
            clock = SigningClock(key_store_path(link.signing_key))
            conn.codec.enable_signing(key, clock)
            sink.say(f"MAVLink 2 signing on: {key}; timestamp {clock.value} (10 us since 2015)"
                     + (f", restarted from the saved {clock.restarted_from}" if clock.restarted_from else ""))
        conn.codec.decode_ids = self.decoded_ids()
        if conn.link is not None:
            # 1 MiB: a burst of telemetry while the app is held up must not be dropped by the kernel (the
            # default ~200 kB holds ~200 small datagrams); the OS caps it (rmem_max).
            conn.link.set_receive_buffer(1 << 20)
        self.param_server = ParamServer(sink.params.table, conn.mav, link.sysid, link.compid)
        self.link = VehicleLink(conn, sink.state.clock, link.target_system, link.target_component, self._frame_sent,
                                self._local)
        self.link.on_heartbeat = self._on_heartbeat
        self._hb_task = asyncio.create_task(self._heartbeats())

    def open_offline(self, sink: SampleSink) -> None:
        """Bind ``sink`` with no socket and no .tlog (replays of recorded traffic): messages come through
        :meth:`feed`; what would be sent is encoded and dropped."""
        self._sink = sink
        link = self.cfg.link
        self.conn = conn = MavlinkConnection(MavlinkCodec(link.sysid, link.compid), self._on_message)
        conn.codec.decode_ids = self.decoded_ids()
        self.param_server = ParamServer(sink.params.table, conn.mav, link.sysid, link.compid)
        self.link = VehicleLink(conn, sink.state.clock, link.target_system, link.target_component, None,
                                self._local)
        self.link.on_heartbeat = self._on_heartbeat

    def decoded_ids(self) -> frozenset[int] | None:
        """The message ids the codec decodes (:data:`DECODED_IDS`, the motor outputs with the motor model); None
        (all) when ``on_vehicle_message`` is set, which may read any message."""
        if self.on_vehicle_message is not None:
            return None
        return DECODED_IDS | MOTOR_IDS if self.motor_model is not None else DECODED_IDS

    def feed(self, msg: Any) -> None:
        """One received message, as if it had arrived on the link now."""
        self._on_message(msg, None)

    async def connect(self) -> Heartbeat:
        """The first matching autopilot heartbeat binds the app to its (peer, system, component). Until the app
        engages (:meth:`enter_offboard`, after the preparation's seconds of vehicle time: several heartbeat periods,
        in which every autopilot on the link speaks at 1 Hz) a second candidate autopilot is an error
        (:meth:`refuse_rivals`: VehicleError naming both, exit code 2); one that appears later is counted and
        ignored. Without signing this cannot tell a rogue that speaks first from the vehicle."""
        link = self._vlink
        if not await link.wait_local(lambda: link.heartbeat is not None, CONNECT_TIMEOUT_S):
            extra = " (with signing on, an unsigned or differently keyed vehicle is not heard)" if self.signing else ""
            raise VehicleError(f"no autopilot heartbeat on {self.cfg.link.url} within {CONNECT_TIMEOUT_S:g} s"
                               + extra)
        self.refuse_rivals()
        assert link.heartbeat is not None
        return link.heartbeat

    def refuse_rivals(self) -> None:
        """Raise VehicleError naming the bound autopilot and every other candidate heard (none: return)."""
        bind = self.binding
        rivals = bind.rivals()
        if rivals:
            raise VehicleError(f"two autopilots on {self.cfg.link.url}: {bind.bound} and "
                               f"{'; '.join(str(r) for r in rivals)}; name one in the link file (target_system, "
                               "target_component, vehicle_address)")

    @property
    def signing(self) -> SigningVerifier | None:
        """The signing check of the link (None: signing off)."""
        return self.conn.codec.signing if self.conn is not None else None

    @property
    def _vlink(self) -> VehicleLink:
        if self.link is None:
            raise VehicleError("the link is not open")
        return self.link

    @property
    def heartbeat(self) -> Heartbeat | None:
        return self.link.heartbeat if self.link is not None else None

    @property
    def armed(self) -> bool:
        return self.link is not None and self.link.armed

    # ------------------------------------------------------------------ time
    @property
    def waits(self) -> VehicleWaits:
        """Waits on the vehicle clock (the link's)."""
        return self._vlink.waits

    # ------------------------------------------------------------------ receive
    def _frame_sent(self, frame: bytes) -> None:
        if self.tlog is not None:
            self.tlog.write(frame)

    def _on_heartbeat(self, hb: Heartbeat) -> None:
        self._px4 = hb.autopilot == 12
        sink = self._sink
        if sink is not None:
            sink.on_armed(hb.armed)
            sink.on_heartbeat(hb)

    def _on_message(self, msg: Any, peer: Any) -> None:
        local = self._local()
        if self.tlog is not None:
            buf = msg.get_msgbuf()
            if buf:
                self.tlog.write(bytes(buf), local)
        link, sink = self.link, self._sink
        if link is None or sink is None:
            return
        t = msg.get_type()
        bind = self.binding
        if t == "HEARTBEAT" and bind.heartbeat(msg, peer) and link.peer is None and bind.bound is not None:
            link.peer = bind.bound.peer
            link.target_system, link.target_component = bind.bound.sysid, bind.bound.compid
        if bind.is_vehicle(msg, peer):
            heard = self._heard_ids
            if heard is not None:
                self._count_heard(heard, msg.get_msgId(), link.waits.now())
            if self.on_vehicle_message is not None:
                self.on_vehicle_message(msg)
            self._from_vehicle(msg, t, local, link, sink)
        elif bind.is_sensor(msg, peer):
            d = list(msg.data)
            sink.on_wrench(ToolWrench(msg.time_usec * 1e-6, (d[0], d[1], d[2]), (d[3], d[4], d[5]),
                                      (msg.get_srcSystem(), msg.get_srcComponent(), t)), local)
        elif t in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            self._on_param(msg, peer)
        elif bind.refuse(msg):
            rival = " (another autopilot)" if any(
                (r.sysid, r.compid) == (msg.get_srcSystem(), msg.get_srcComponent()) for r in bind.rivals()) else ""
            sink.say(f"ignoring system {msg.get_srcSystem()} component {msg.get_srcComponent()} at "
                     f"{peer_text(peer)}{rival}: not the bound autopilot ({bind.bound}); counted in the summary")

    def _from_vehicle(self, msg: Any, t: str, local: float, link: VehicleLink, sink: SampleSink) -> None:
        """A message of the bound autopilot: telemetry becomes samples (its handler in :data:`_HANDLERS`, found by
        type name in one dict look-up); then the protocol part sees it."""
        handler = _HANDLERS.get(t)
        if handler is not None:
            handler(self, msg, t, local, sink)
        if link.handle(msg):
            self._settle()

    def _on_attitude_msg(self, msg: Any, t: str, local: float, sink: SampleSink) -> None:
        arrival = time.perf_counter()
        sent = self._setpoints
        sink.on_attitude(Attitude(msg.time_boot_ms * 1e-3, (msg.roll, msg.pitch, msg.yaw),
                                  (msg.rollspeed, msg.pitchspeed, msg.yawspeed),
                                  (msg.get_srcSystem(), msg.get_srcComponent(), t)), local, arrival)
        if self._setpoints == sent and self.cfg.options.lockstep:
            self._noop(int(msg.time_boot_ms))

    def _on_position_msg(self, msg: Any, t: str, local: float, sink: SampleSink) -> None:
        sink.on_position(LocalPosition(msg.time_boot_ms * 1e-3, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz),
                                       (msg.get_srcSystem(), msg.get_srcComponent(), t)), local)

    def _on_actuator_output_msg(self, msg: Any, t: str, local: float, sink: SampleSink) -> None:
        if self.motor_model is None:
            return
        n = self.motor_model.rotors
        if (msg.active & ((1 << n) - 1)) == (1 << n) - 1:
            self._motors(msg.time_usec * 1e-6, self.motor_model.wrench(list(msg.actuator[:n])),
                         (msg.get_srcSystem(), msg.get_srcComponent(), t))

    def _on_servo_output_msg(self, msg: Any, t: str, local: float, sink: SampleSink) -> None:
        if self.motor_model is None or self._px4:
            return
        pwm = [msg.servo1_raw, msg.servo2_raw, msg.servo3_raw, msg.servo4_raw]
        self._motors(msg.time_usec * 1e-6, self.motor_model.wrench_from_pwm(pwm),
                     (msg.get_srcSystem(), msg.get_srcComponent(), t))

    def _on_extended_sys_state_msg(self, msg: Any, t: str, local: float, sink: SampleSink) -> None:
        sink.on_landed(msg.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND)

    def _on_estimator_status_msg(self, msg: Any, t: str, local: float, sink: SampleSink) -> None:
        self.accuracy = {"message": "ESTIMATOR_STATUS", "pos_horiz_accuracy_m": float(msg.pos_horiz_accuracy),
                         "pos_vert_accuracy_m": float(msg.pos_vert_accuracy), "vel_ratio": float(msg.vel_ratio),
                         "pos_horiz_ratio": float(msg.pos_horiz_ratio), "pos_vert_ratio": float(msg.pos_vert_ratio)}

    def _on_home_position_msg(self, msg: Any, t: str, local: float, sink: SampleSink) -> None:
        sink.on_home(float(msg.z))

    def _on_timesync_msg(self, msg: Any, t: str, local: float, sink: SampleSink) -> None:
        self._on_timesync(msg)

    def _settle(self) -> None:
        """A message woke the supervisor (or a task): hold the link's next messages for two event-loop
        iterations, so the woken code runs — and sends its commands — before the next message is handed over.

        What the app sends is then a function of the sequence of messages received alone, not of how the OS
        happened to batch them (a lockstep flight repeats bit for bit, docs/lockstep.md). The waiters resume one
        iteration after the message (:meth:`~offboard.telemetry.waits.VehicleWaits.heard`); the release comes one
        later, then the backlog is handed over in order."""
        conn = self.conn
        if conn is None or conn.link is None or self._settling:
            return
        self._settling = True
        conn.hold()
        loop = asyncio.get_running_loop()
        loop.call_soon(loop.call_soon, self._unsettle)

    def _unsettle(self) -> None:
        self._settling = False
        if self.conn is not None:
            self.conn.release()

    def _noop(self, time_boot_ms: int) -> None:
        """The --lockstep answer to an ATTITUDE that got no setpoint (see ``NOOP_TYPE_MASK``)."""
        link, conn = self._vlink, self.conn
        assert conn is not None
        link.send(conn.mav.set_attitude_target_encode(time_boot_ms & 0xFFFFFFFF, link.target_system,
                                                      link.target_component, NOOP_TYPE_MASK, [1.0, 0.0, 0.0, 0.0],
                                                      0.0, 0.0, 0.0, 0.0))
        self.noop_setpoints += 1

    def _motors(self, t: float, wrench: tuple[float, tuple[float, float, float]], src: Any) -> None:
        assert self._sink is not None
        self._sink.on_motors(MotorReport(t, wrench[0], wrench[1], src))

    def _on_timesync(self, msg: Any) -> None:
        if msg.tc1 == 0 and self.conn is not None:  # the vehicle asks: answer with our clock
            self._vlink.send(self.conn.mav.timesync_encode(time.monotonic_ns(), msg.ts1))
        elif msg.ts1 in self._ts_sent:
            self._timesync_rtt.append(round((time.monotonic_ns() - msg.ts1) * 1e-6, 3))
            del self._timesync_rtt[:-20]

    def _param_set_refusal(self, msg: Any) -> str | None:
        """Why a PARAM_SET addressed to us is not accepted from its sender (None: it may write)."""
        src = msg.get_srcSystem()
        if src not in self.cfg.link.param_writers:
            return f"system {src} is not in the link's param_writers {list(self.cfg.link.param_writers)}"
        if self.signing is not None and not is_signed(msg):
            return "unsigned (signing is on)"
        return None

    def _on_param(self, msg: Any, peer: Any = None) -> None:
        """A parameter request: answered at once, between two control steps (this callback never runs inside one).

        Reads are answered to anyone; a PARAM_SET only from a system of the link's ``param_writers`` (with signing
        on, signed ones only): any other is dropped with no answer, counted, and reported once per sender.
        Answered in ``--dry-run`` too; each answered PARAM_SET is handed to ``on_param_set``. Replies go to the
        peer the request came from."""
        srv, link, sink = self.param_server, self._vlink, self._sink
        if srv is None or sink is None:
            return
        if msg.get_type() == "PARAM_SET" and srv.is_ours(msg):
            why = self._param_set_refusal(msg)
            if why is not None:
                key = (msg.get_srcSystem(), msg.get_srcComponent())
                self.param_sets_refused[f"{key[0]}/{key[1]}"] = self.param_sets_refused.get(f"{key[0]}/{key[1]}", 0) + 1
                if self.param_sets_refused[f"{key[0]}/{key[1]}"] == 1:
                    sink.say(f"PARAM_SET from system {key[0]} component {key[1]} ignored: {why}")
                return
        try:
            reply = srv.handle(msg)
        except Exception as exc:  # a malformed request must never stop the app
            sink.say(f"warning: {msg.get_type()} refused: {exc!r}")
            return
        if reply is None:
            return
        for m in reply.messages:
            link.send(m, peer)
        warnings = sink.params.apply_warnings
        for text in warnings:  # the accepted body is faster than the rate loop: tell the GCS too
            for m in srv.statustext(MAV_SEVERITY_WARNING, text):
                link.send(m, peer)
        warnings.clear()
        if reply.kind != "set":
            self._param_requests[reply.kind] = self._param_requests.get(reply.kind, 0) + 1
            return
        sink.say(reply.text)
        res = reply.result
        asked = float(msg.param_value)
        sink.params.logged({
                "t": link.now(), "name": res.name if res else param_id_text(msg.param_id),
                "requested": asked if math.isfinite(asked) else repr(asked), "type": int(msg.param_type),
                "accepted": bool(res and res.accepted), "value": res.value if res else None,
                "reason": res.reason if res else reply.text,
        })

    async def _heartbeats(self) -> None:
        conn, link = self.conn, self._vlink
        assert conn is not None
        while True:
            link.send(conn.mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                                                0, 0, mavlink.MAV_STATE_ACTIVE))
            self._ts_sent.append(time.monotonic_ns())
            del self._ts_sent[:-10]
            link.send(conn.mav.timesync_encode(0, self._ts_sent[-1]))
            if math.isnan(link.waits.now()):
                # No vehicle clock yet, so local time counts: end this wait as the clock appears and count the next
                # on the vehicle clock alone. A wait begun on local time and finished on the vehicle's put the
                # heartbeat's phase on the wall clock: lockstep flights through an order-kept jittered link (a
                # fault cell) then differed from run to run, the emulator's TIMESYNC answer drawing its delay
                # between different ATTITUDEs.
                await link.wait_for(lambda: not math.isnan(link.waits.now()), 1.0, silence=1.0)
            else:
                await link.sleep(1.0, silence=1.0)  # keeps announcing us at 1 Hz while the vehicle is silent

    def drain(self) -> int:
        """Read what waits on the link now; -1 while settling (:meth:`_settle`: it is kept, in order, for the
        release, so the caller asks again a moment later)."""
        if self.conn is None:
            return 0
        n = self.conn.drain()
        return -1 if self._settling else n

    def statustexts(self) -> list[str]:
        return list(self.link.statustexts) if self.link is not None else []

    # ------------------------------------------------------------------ commands
    async def request_streams(self, streams: list[tuple[str, float]], personality: Personality) -> list[str]:
        warnings = []
        for kind, hz in streams:
            if kind == "motors":
                msg_id = (mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS if personality.name == "px4"
                          else mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW)
            else:
                msg_id = _STREAM_IDS[kind]
            if not await self._vlink.set_message_interval(msg_id, hz):
                warnings.append(f"warning: the vehicle did not accept message {msg_id} at {hz:g} Hz")
        return warnings

    @staticmethod
    def _count_heard(heard: dict[int, list[float]], mid: int, t: float) -> None:
        """One frame of ``mid`` at vehicle time ``t`` [s] (not counted before the vehicle clock exists)."""
        if t != t:  # nan: no stamped message yet
            return
        h = heard.get(mid)
        if h is None:
            heard[mid] = [1.0, t, t]
        else:
            h[0] += 1.0
            h[2] = t

    def stop_unused_streams(self) -> str | None:
        """Ask the bound autopilot to stop the streams it sends on this link that the flight does not read; the
        message that says which (None: none stopped).

        A stream is an id heard :data:`STREAM_MIN_FRAMES` times or more from the bound autopilot (its peer, system
        and component: :class:`~offboard.vehicle.binding.VehicleBinding`) since the link opened, that the receive
        path does not read (:meth:`decoded_ids`) and that no tool reads from the .tlog later (:data:`RECORDED_IDS`);
        HEARTBEAT never, and none when ``on_vehicle_message`` reads every message. Each gets one
        SET_MESSAGE_INTERVAL with interval -1 to the bound autopilot (:data:`STOP_INTERVAL_US`), its answer not
        awaited: a lost command or a refusal (PX4 refuses HEARTBEAT and ids it has no stream for) leaves that stream
        coming, skipped undecoded as before, so nothing waits on vehicle time and what the flight does stays a
        function of what it receives.
        PX4 and ArduPilot keep a stream's rate per MAVLink instance, so only this link loses them (a router in
        front of the autopilot shares that instance: ``[link] stop_unused_streams = false``); :meth:`close` asks
        for each again at the interval measured before the stop (its frames' span of vehicle time over their count
        less one), and a reboot restores them too. Called once; ids are not counted after it."""
        heard, self._heard_ids = self._heard_ids, None
        link, conn = self.link, self.conn
        if heard is None or link is None or conn is None or not self.cfg.link.stop_unused_streams:
            return None
        read = self.decoded_ids()
        if read is None:
            return None
        keep = read | RECORDED_IDS | {mavlink.MAVLINK_MSG_ID_HEARTBEAT}
        ids = sorted(mid for mid, h in heard.items()
                     if h[0] >= STREAM_MIN_FRAMES and h[2] > h[1] and mid not in keep)
        for mid in ids:
            n, first, last = heard[mid]
            self._set_interval(mid, STOP_INTERVAL_US)
            self.streams_stopped[mid] = message_name(mid)
            self._restore_us[mid] = float(round(1e6 * (last - first) / (n - 1.0)))
        if not ids:
            return None
        return (f"asked the autopilot to stop {len(ids)} streams on this link that the flight does not read: "
                f"{', '.join(self.streams_stopped[m] for m in ids)} (back at their measured rates as the link "
                "closes)")

    def _set_interval(self, msg_id: int, interval_us: float) -> None:
        """One SET_MESSAGE_INTERVAL for ``msg_id`` to the bound autopilot, its answer not awaited."""
        link, conn = self._vlink, self.conn
        assert conn is not None
        link.send(conn.mav.command_long_encode(link.target_system, link.target_component,
                                               mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, float(msg_id), interval_us,
                                               0.0, 0.0, 0.0, 0.0, 0.0))

    async def get_param(self, name: str) -> float | None:
        return await self._vlink.get_param(name)

    async def set_param(self, name: str, value: float, integer: bool) -> float | None:
        return await self._vlink.set_param(name, value, MAV_PARAM_TYPE_INT32 if integer else MAV_PARAM_TYPE_REAL32)

    async def flight_sw_version(self) -> int | None:
        link = self._vlink
        await link.request_message(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        await link.wait_for(lambda: link.autopilot_version is not None, 2.0)
        v = link.autopilot_version
        return int(v.flight_sw_version) if v is not None else None

    async def enter_offboard(self, personality: Personality) -> int:
        self.refuse_rivals()  # the last moment before the vehicle obeys: a rival heard while preparing is refused
        link = self._vlink
        mode = personality.offboard_mode
        if not await link.set_mode(personality, mode):
            texts = "; ".join(link.statustexts[-3:])
            raise VehicleError(f"{personality.mode_name(mode)} was not applied within 6 s" +
                               (f" ({texts})" if texts else ""))
        return mode

    async def set_mode(self, personality: Personality, custom_mode: int, timeout: float, leaving: bool) -> bool:
        return await self._vlink.set_mode(personality, custom_mode, timeout=timeout)

    async def arm(self) -> tuple[bool, str]:
        return await self._vlink.arm(True)

    def attach_output(self, kind: str, send: Callable[[Setpoint], None]) -> None:
        """Setpoints of ``kind`` go out through ``send`` (another link to the same autopilot: PX4's Zenoh bridge for
        ``--output torque|motors``); they count as this backend's setpoints (a --lockstep ATTITUDE answered)."""
        self._other_outputs[kind] = send

    def send(self, sp: Setpoint) -> None:
        link, conn = self._vlink, self.conn
        assert conn is not None
        v = sp.values
        other = self._other_outputs.get(sp.kind)
        if other is not None:
            other(sp)
            self._setpoints += 1
            return
        # pymavlink's generated encoder and pack (the project's codec rule: no hand-made framing or CRC)
        if sp.kind == "actuator":
            msg = conn.mav.set_actuator_control_target_encode(
                setpoint_stamp(sp.kind, sp.t), 0, link.target_system, link.target_component,
                [v[0], v[1], v[2], v[3], 0.0, 0.0, 0.0, 0.0])
        elif sp.kind == "rates":
            msg = conn.mav.set_attitude_target_encode(
                setpoint_stamp(sp.kind, sp.t), link.target_system, link.target_component, ATTITUDE_IGNORE,
                [1.0, 0.0, 0.0, 0.0], v[0], v[1], v[2], v[3])
        else:
            raise VehicleError(f"--backend mavlink cannot send a {sp.kind} setpoint")
        link.send(msg)
        self._setpoints += 1

    def neutralise(self, thrust: float | None) -> None:
        return None  # nothing is resent: a silent app trips the autopilot's offboard-loss failsafe

    async def stop_resend(self) -> None:
        return None

    # ------------------------------------------------------------------ end
    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {"tlog": str(self.tlog.path) if self.tlog is not None else None}
        if self._timesync_rtt:
            out["timesync_rtt_ms"] = list(self._timesync_rtt)
        if self._param_requests:
            out["param_requests"] = dict(self._param_requests)
        if self.cfg.options.lockstep:
            out["noop_setpoints"] = self.noop_setpoints
        if self.param_server is not None:
            out["param_requests_for_others"] = self.param_server.ignored
        if self.param_sets_refused:
            out["param_sets_refused"] = dict(self.param_sets_refused)
        out["binding"] = self.binding.summary()
        if self.streams_stopped:
            out["streams_stopped"] = {name: mid for mid, name in self.streams_stopped.items()}
            out["streams_restore_hz"] = {self.streams_stopped[m]: round(1e6 / us, 3)
                                         for m, us in self._restore_us.items()}
        sg = self.signing
        if sg is not None:
            out["signing"] = {**vars(sg.stats), "dropped": sg.stats.dropped, "key": sg.key.fingerprint,
                              "timestamp": sg.clock.value}
            sg.clock.save()
        if self.conn is not None:
            cs = self.conn.codec.stats
            out["codec"] = {"received": cs.received, "bad_crc": cs.bad_crc, "garbage": cs.garbage,
                            "unknown_id": cs.unknown_id, "skipped": cs.skipped, "sent": cs.sent}
            link_stats = getattr(self.conn.link, "stats", None)
            if link_stats is not None:
                out["link"] = {k: v for k, v in vars(link_stats).items() if isinstance(v, int)}
        return out

    def close(self) -> None:
        if self._hb_task is not None:
            self._hb_task.cancel()
            self._hb_task = None
        if self._restore_us and not self._restored and self.conn is not None and self.link is not None:
            for mid, interval_us in self._restore_us.items():  # the rates the streams had before the stop
                self._set_interval(mid, interval_us)
            self._restored = True
        if self.cfg.options.lockstep and self.conn is not None and self.link is not None:
            link = self.link
            link.send(self.conn.mav.command_long_encode(link.target_system, link.target_component,
                                                        LOCKSTEP_RELEASE_COMMAND, 0, 0, 0, 0, 0, 0, 0, 0))
        if self.tlog is not None:
            self.tlog.close()
        if self.conn is not None:
            self.conn.close()


# The bound autopilot's telemetry that becomes samples, by message type name: MavlinkBackend._from_vehicle
_HANDLERS: dict[str, Callable[[MavlinkBackend, Any, str, float, SampleSink], None]] = {
    "ATTITUDE": MavlinkBackend._on_attitude_msg,
    "LOCAL_POSITION_NED": MavlinkBackend._on_position_msg,
    "ACTUATOR_OUTPUT_STATUS": MavlinkBackend._on_actuator_output_msg,
    "SERVO_OUTPUT_RAW": MavlinkBackend._on_servo_output_msg,
    "EXTENDED_SYS_STATE": MavlinkBackend._on_extended_sys_state_msg,
    "ESTIMATOR_STATUS": MavlinkBackend._on_estimator_status_msg,
    "HOME_POSITION": MavlinkBackend._on_home_position_msg,
    "TIMESYNC": MavlinkBackend._on_timesync_msg,
}
