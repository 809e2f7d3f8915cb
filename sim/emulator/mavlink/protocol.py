"""Inbound MAVLink of the emulator: addressing and forwarding, commands (arm, modes, message intervals and
requests, takeoff, land, RTL) with COMMAND_ACK, setpoints, data-stream requests, the parameter and mission
protocols, TIMESYNC and PING, and the truth link's link-cut command.

:class:`Protocol` is one part of the MAVLink side (:class:`sim.emulator.mavlink.side.MavlinkSide`); it acts on
the :class:`~sim.emulator.core.Vehicle` (its autopilot ``ap``, clock ``t``, ``counters``, event queue), answers
on the :class:`~sim.emulator.mavlink.links.Links` and tells the :class:`~sim.emulator.runner.Runner` what lockstep
needs to know (a client heard, an answer that ends a wait)."""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from typing import Any, ClassVar

from offboard.link.mavlink import attitude_target_thrust_body
from offboard.link.transport import Peer
from sim.autopilot.core import Result, Severity
from sim.autopilot.params import from_wire, to_wire
from sim.emulator.config import mavlink_clock_off
from sim.emulator.core import Vehicle
from sim.emulator.defs import (
    COMPID,
    DATA_STREAM_GROUPS,
    DEBUG,
    DEFAULT_RATES,
    EMU_CMD_CUT_LINK,
    EMU_CMD_LOCKSTEP_RELEASE,
    ID_STREAMS,
    SYSID,
)
from sim.emulator.mavlink.links import EmuLink, Links
from sim.emulator.mavlink.telemetry import Telemetry
from sim.emulator.runner import Runner

# MAV_PROTOCOL_CAPABILITY bits (common.xml)
CAP_MISSION_FLOAT = 1
CAP_PARAM_FLOAT = 2
CAP_MISSION_INT = 4
CAP_COMMAND_INT = 8
CAP_PARAM_ENCODE_BYTEWISE = 16
CAP_SET_ATTITUDE_TARGET = 64
CAP_SET_POSITION_TARGET_LOCAL_NED = 128
CAP_SET_POSITION_TARGET_GLOBAL_INT = 256
CAP_MAVLINK2 = 8192
CAP_MISSION_RALLY = 32768
CAP_PARAM_ENCODE_C_CAST = 131072


def autopilot_capabilities(autopilot: str) -> int:
    """AUTOPILOT_VERSION.capabilities of the personality: the bits both real ones set, and the parameter
    encoding each really uses (PX4 bytewise, ArduPilot C cast, as :func:`sim.autopilot.params.to_wire`)."""
    caps = (CAP_MISSION_FLOAT | CAP_PARAM_FLOAT | CAP_MISSION_INT | CAP_COMMAND_INT | CAP_SET_ATTITUDE_TARGET
            | CAP_SET_POSITION_TARGET_LOCAL_NED | CAP_MAVLINK2 | CAP_MISSION_RALLY)
    if autopilot == "px4":
        return caps | CAP_PARAM_ENCODE_BYTEWISE
    return caps | CAP_SET_POSITION_TARGET_GLOBAL_INT | CAP_PARAM_ENCODE_C_CAST


def setpoint_stamp(msg: Any) -> int | None:
    """The ATTITUDE time_boot_ms [ms] a setpoint answers, or None (not a setpoint, or a stamp in µs that is no
    whole millisecond to 1 µs: SET_ACTUATOR_CONTROL_TARGET.time_usec = int(time_boot_ms * 1e-3 * 1e6))."""
    mtype = msg.get_type()
    if mtype == "SET_ATTITUDE_TARGET":
        return int(msg.time_boot_ms) & 0xFFFFFFFF
    if mtype == "SET_ACTUATOR_CONTROL_TARGET":
        us = int(msg.time_usec)
        tb = (us + 1) // 1000
        return tb & 0xFFFFFFFF if abs(us - tb * 1000) <= 1 else None
    return None


NOOP_TYPE_MASK = 1 | 2 | 4 | 64 | 128  # SET_ATTITUDE_TARGET: body rates, throttle and attitude all ignored


def is_noop_setpoint(msg: Any) -> bool:
    """A SET_ATTITUDE_TARGET with every field ignored: the app's ``--lockstep`` answer to an ATTITUDE it sends no
    setpoint for. Under lockstep it only answers the wait (``lockstep_noops``); without lockstep it goes to the
    autopilot like any setpoint (PX4 takes nothing from it; ArduPilot re-initialises GUIDED)."""
    return msg.get_type() == "SET_ATTITUDE_TARGET" and (int(msg.type_mask) & NOOP_TYPE_MASK) == NOOP_TYPE_MASK


class Protocol:
    """What the clients send, handled for one emulator.

    Parameters
    ----------
    vehicle : Vehicle
        Whose autopilot, clock and event queue the handlers use.
    links : Links
        Where answers, forwarded messages and texts go.
    telemetry : Telemetry
        Builds requested messages.
    runner : Runner
        The run loop (lockstep: the client heard, input held, a wait ended).
    """

    def __init__(self, vehicle: Vehicle, links: Links, telemetry: Telemetry, runner: Runner) -> None:
        self.vehicle = vehicle
        self.links = links
        self.telemetry = telemetry
        self.runner = runner
        self.scheduler = runner.scheduler

    def _on_message(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        t_sent = self.vehicle.t  # simulated time the message left the client
        sched = self.scheduler
        if sched.lockstep and link.role == "api":
            clock = not mavlink_clock_off(self.vehicle.cfg)
            if clock:
                self.runner.client_heard(link.conn)  # type: ignore[arg-type]
            if msg.get_type() == "COMMAND_LONG" and msg.command == EMU_CMD_LOCKSTEP_RELEASE:
                sched.release(self.vehicle.t, self.runner.wall_time())  # the client leaves: free-run now, no ACK
                self.runner.wake()
                return
            # PX4's Zenoh angular velocity as lockstep's clock: no MAVLink setpoint answers a wait
            tb = setpoint_stamp(msg) if clock else None
            if tb is not None:
                was_blocked = sched.blocked
                ts = sched.answer(tb, self.vehicle.t, self.runner.wall_time())
                if ts is not None:
                    t_sent = ts
                    if was_blocked and not sched.blocked:
                        # what the client sends after its answer acts at the next wait (docs/lockstep.md)
                        self.runner.hold_input(link.conn)  # type: ignore[arg-type]
                        self.runner.wake()
                if is_noop_setpoint(msg):  # a lockstep answer only: not a setpoint for the autopilot
                    sched.stats.lockstep_noops += 1
                    return
        fi = link.fault_in
        if fi is None or (not fi.spec.active and not fi.extra_cuts):
            if t_sent <= self.vehicle.t:
                self._dispatch(link, msg, peer)
            else:
                self.vehicle.schedule(t_sent, lambda lk=link, ms=msg, p=peer: self._dispatch(lk, ms, p))
            return
        for rt in fi.process(t_sent):
            if rt <= self.vehicle.t:
                self._dispatch(link, msg, peer)
            else:
                self.vehicle.schedule(rt, lambda lk=link, ms=msg, p=peer: self._dispatch(lk, ms, p))

    def _dispatch(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        try:
            self._handle_message(link, msg, peer)
        except Exception as exc:  # bad input must never crash the emulator
            self.vehicle.counters.ignored_messages += 1
            print(f"emulator: refused {msg.get_type()} from {peer}: {exc!r}", file=sys.stderr)

    def _handle_message(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        mtype = msg.get_type()
        if link.role == "truth":
            if mtype == "COMMAND_LONG" and msg.command == EMU_CMD_CUT_LINK:
                self._truth_command(link, msg, peer)
            elif mtype == "HEARTBEAT" and self.runner.boot_holding:
                # a truth client's hello while simulated time waits for the API client (--lockstep-at-boot):
                # the truth as it stands, at once, so a test need not wait for the clock to start
                self.telemetry.send_truth_now(link)
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src == (SYSID, COMPID):
            return  # our own frames looped back
        link.routes.add(src)
        ts = getattr(msg, "target_system", None)
        tc = getattr(msg, "target_component", None)
        if not (ts == SYSID and tc == COMPID):
            # routing as ArduPilot's / PX4's: all but what is addressed to the autopilot itself goes on to the
            # other links (other systems, companion components of this one, broadcasts)
            self._forward(link, msg)
        if ts is not None and ts not in (0, SYSID):
            self.vehicle.counters.other_target += 1
            return
        if tc is not None and tc not in (0, COMPID) and not self._unrouted_for_us(link, tc):
            self.vehicle.counters.other_component += 1
            return
        handler = self._HANDLERS.get(mtype)
        if handler is None:
            if mtype not in ("HEARTBEAT", "SYSTEM_TIME", "RADIO_STATUS", "STATUSTEXT", "COMMAND_ACK"):
                self.vehicle.counters.ignored_messages += 1
            return
        handler(self, link, msg, peer)

    def _unrouted_for_us(self, link: EmuLink, component: int) -> bool:
        """Whether a message for ``component`` of this system is the autopilot's to handle although not addressed
        to it. PX4's handlers never take one (each checks its own component id or 0: ``mavlink_parameters.cpp``);
        ArduPilot's router handles locally what it could forward to no link (``MAVLink_routing::check_and_forward``:
        no learned route to that component), so a request for a companion no one has heard is answered by the
        autopilot, and one for a companion on another link is that companion's alone."""
        if self.vehicle.ap.name != "ardupilot":
            return False
        return not any((SYSID, component) in other.routes for other in self.links.links if other is not link)

    def _forward(self, link: EmuLink, msg: Any) -> None:
        frame = bytes(msg.get_msgbuf())
        for other in self.links.links:
            if other is not link:
                self.links.send_frame(other, frame)
                self.vehicle.counters.forwarded += 1

    def _truth_command(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        idx, dur = msg.param1, msg.param2
        target = next((lk for lk in self.links.links if lk.index == int(idx)), None) if math.isfinite(idx) else None
        ok = target is not None and math.isfinite(dur) and dur > 0
        if ok:
            for fi in (target.fault_out, target.fault_in):  # type: ignore[union-attr]
                if fi is not None:
                    fi.cut(self.vehicle.t, self.vehicle.t + dur)
        self.links.send(link, link.conn.mav.command_ack_encode(  # type: ignore[union-attr]
            msg.command, Result.ACCEPTED if ok else Result.DENIED, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()),
            peer)

    # --- handlers
    def _h_attitude_target(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        tb = attitude_target_thrust_body(msg)
        why = self.vehicle.ap.attitude_target(
            int(msg.type_mask), tuple(msg.q), (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate),
            msg.thrust, tb, self.vehicle.t)
        if why:
            self.links.text(Severity.WARNING, why, link, key=f"sp:{why[:20]}")
        self.vehicle.recompute_next()

    def _h_actuator_target(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        why = self.vehicle.ap.actuator_target(int(msg.group_mlx), list(msg.controls), self.vehicle.t)
        if why:
            self.links.text(Severity.WARNING, why, link, key=f"act:{why[:20]}")

    def _h_command_long(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        self._command(link, peer, msg, int(msg.command), params)

    def _h_command_int(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7, msg.z]
        self._command(link, peer, msg, int(msg.command), params)

    def _ack(self, link: EmuLink, peer: Peer, msg: Any, command: int, result: int) -> None:
        m = link.conn.mav  # type: ignore[union-attr]
        ack = m.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self.links.send(link, ack, peer)
        if self.vehicle.ap.name == "px4":  # PX4 sends each COMMAND_ACK twice
            self.links.send(link, m.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(),
                                                  msg.get_srcComponent()), peer)

    def _command(self, link: EmuLink, peer: Peer, msg: Any, cmd: int, p: list[float]) -> None:
        self.vehicle.counters.commands += 1
        result, text = self._do_command(link, peer, msg, cmd, p)
        if DEBUG:
            print(f"emulator: t={self.vehicle.t:.3f} command {cmd} {p} -> {result} {text}", file=sys.stderr)
        self._ack(link, peer, msg, cmd, result)
        if text:
            sev = Severity.CRITICAL if result not in (Result.ACCEPTED, Result.IN_PROGRESS) else Severity.INFO
            self.links.text(sev, text, link, key=f"cmd:{cmd}:{text[:20]}")
        self.links.drain_texts()
        self.vehicle.recompute_next()

    def _do_command(self, link: EmuLink, peer: Peer, msg: Any, cmd: int, p: list[float]) -> tuple[int, str | None]:
        ap, t = self.vehicle.ap, self.vehicle.t
        # parameters that must be finite; NaN in the others means "unused / default" (MAVLink), read as 0
        needs = {400: 1, 176: 2, 511: 2, 512: 1, 520: 1, 22: 0, 21: 0, 20: 0, 410: 0}
        if cmd in needs and not all(math.isfinite(v) for v in p[: needs[cmd]]):
            self.vehicle.counters.bad_command_params += 1
            return Result.DENIED, f"Command {cmd} refused: NaN/Inf parameter"
        if any(math.isinf(v) for v in p):
            self.vehicle.counters.bad_command_params += 1
            return Result.DENIED, f"Command {cmd} refused: infinite parameter"
        p = [v if math.isfinite(v) or i == 6 else 0.0 for i, v in enumerate(p)]
        if cmd == 400:  # COMPONENT_ARM_DISARM
            if p[0] not in (0.0, 1.0):
                self.vehicle.counters.bad_command_params += 1
                return Result.DENIED, "Arm command refused: param1 must be 0 or 1"
            return ap.arm(p[0] == 1.0, int(p[1]) == 21196, t)
        if cmd == 176:  # DO_SET_MODE
            return ap.set_mode_request(p[0], p[1], p[2], t)
        if cmd == 511:  # SET_MESSAGE_INTERVAL
            return self._set_interval(link, int(p[0]), p[1])
        if cmd in (512, 520, 410):  # REQUEST_MESSAGE, REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION
            mid = int(p[0]) if cmd == 512 else (148 if cmd == 520 else 242)
            return self._request_message(link, peer, mid)
        if cmd == 22:  # NAV_TAKEOFF
            if not hasattr(ap, "takeoff"):
                return Result.UNSUPPORTED, None
            return ap.takeoff(p[6], self.vehicle.home[2], t)  # type: ignore[attr-defined]
        if cmd == 21:  # NAV_LAND
            return (ap.switch("AUTO.LAND", t) if ap.name == "px4"  # type: ignore[attr-defined]
                    else ap.switch_number(9, t))  # type: ignore[attr-defined]
        if cmd == 20:  # NAV_RETURN_TO_LAUNCH
            return (ap.switch("AUTO.RTL", t) if ap.name == "px4"  # type: ignore[attr-defined]
                    else ap.switch_number(6, t))  # type: ignore[attr-defined]
        self.vehicle.counters.commands_unsupported += 1
        return Result.UNSUPPORTED, None

    @property
    def max_stream_hz(self) -> float:
        """Fastest a stream can run [Hz]: once per control loop."""
        return self.vehicle.cfg.physics_hz / self.vehicle.n_ctrl

    def _set_interval(self, link: EmuLink, mid: int, interval_us: float) -> tuple[int, str | None]:
        """MAV_CMD_SET_MESSAGE_INTERVAL as each autopilot reads its interval [µs] (param 2).

        PX4 (``MavlinkReceiver::set_message_interval``): HEARTBEAT refused; below -1e-5 stops the stream, above
        1e-5 is that interval; in between (0) is its "default rate", the personality's default (measured on PX4
        main's SITL: ATTITUDE back at 98 Hz after -1 then 0, docs/autopilot-facts.md; older sources make it an
        unlimited stream: not modelled). ArduPilot
        (``GCS_MAVLINK::set_message_interval``, the value read as a whole int32 of µs): exactly -1 stops it, 0 is
        the default interval (the rate its REQUEST_DATA_STREAM group was given on this link, 0 when it was not:
        stopped; HEARTBEAT 1 s), any other value below 1000 µs (other negatives included) is 1 ms, above 60 s is
        60 s, else the whole milliseconds in it. Every rate is capped at once per control loop (and by
        ``--grant-max``)."""
        name = ID_STREAMS.get(mid)
        odometry_missing = name == "ODOMETRY" and self.vehicle.ap.name != "px4"
        if name is None or odometry_missing or (name == "FT_SENSOR" and link.role != "api"):
            self.vehicle.counters.commands_unsupported += 1
            return Result.UNSUPPORTED, None
        ardupilot = self.vehicle.ap.name == "ardupilot"
        if not ardupilot and name == "HEARTBEAT":
            return Result.FAILED, None
        cap = self.vehicle.cfg.grant_max.get(link.role, {}).get(name)  # --grant-max: a vehicle that caps it
        if ardupilot:
            us = int(interval_us)  # the autopilot's (int32_t) cast: toward zero
            if us == -1:
                hz = 0.0
            elif us == 0:
                hz = 1.0 if name == "HEARTBEAT" else self._group_hz(link, name)
            else:
                ms = 1 if us < 1000 else (60000 if us > 60_000_000 else us // 1000)
                hz = 1000.0 / ms
        elif interval_us < -1e-5:
            hz = 0.0
        elif interval_us <= 1e-5:
            hz = DEFAULT_RATES[("px4", link.role)].get(name, DEFAULT_RATES[("px4", "api")].get(name, 1.0))
        else:
            hz = 1e6 / interval_us
        if cap == 0.0 and hz > 0.0:
            return Result.DENIED, None
        if hz > 0.0:
            hz = min(hz, self.max_stream_hz, cap if cap is not None else math.inf)
        link.set_rate(name, hz, self.vehicle.t)
        return Result.ACCEPTED, None

    @staticmethod
    def _group_hz(link: EmuLink, name: str) -> float:
        """ArduPilot's default rate [Hz] of ``name`` on ``link``: its REQUEST_DATA_STREAM group's (0: none given)."""
        for group, names in DATA_STREAM_GROUPS.items():
            if name in names:
                return link.group_hz.get(group, 0.0)
        return 0.0

    def _request_message(self, link: EmuLink, peer: Peer, mid: int) -> tuple[int, str | None]:
        m = link.conn.mav  # type: ignore[union-attr]
        if mid == 148:
            ap = self.vehicle.ap
            av = m.autopilot_version_encode(
                autopilot_capabilities(ap.name), ap.flight_sw_version, 0, 0, 0, b"\x00" * 8, b"\x00" * 8, b"\x00" * 8,  # type: ignore[attr-defined]
                0x26AC if ap.name == "px4" else 0x1209, 0x10 if ap.name == "px4" else 0x5740, 0x4242, [0] * 18)
            links = self.links  # after the COMMAND_ACK, as the real ones
            self.vehicle.schedule(self.vehicle.t, lambda: links.send(link, av, peer))
            return Result.ACCEPTED, None
        name = ID_STREAMS.get(mid)
        if name is None:
            self.vehicle.counters.commands_unsupported += 1
            return Result.UNSUPPORTED, None
        msg = self.telemetry.build(m, name)
        if msg is None:
            return Result.TEMPORARILY_REJECTED if mid == 242 else Result.FAILED, None
        self.vehicle.schedule(self.vehicle.t, lambda: self.links.send(link, msg, peer))
        return Result.ACCEPTED, None

    def _h_set_mode(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        cm = int(msg.custom_mode)
        ap = self.vehicle.ap
        if ap.name == "px4":
            res, text = ap.set_mode_request(msg.base_mode | 1, (cm >> 16) & 0xFF, (cm >> 24) & 0xFF, self.vehicle.t)
        else:
            res, text = ap.set_mode_request(msg.base_mode | 1, cm, 0, self.vehicle.t)
            self._ack(link, peer, msg, 11, res)  # ArduPilot acknowledges SET_MODE as command 11
        if text:
            self.links.text(Severity.CRITICAL, text, link)

    def _h_request_data_stream(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        if self.vehicle.ap.name != "ardupilot":
            self.vehicle.counters.ignored_messages += 1
            return
        sid = int(msg.req_stream_id)
        hz = min(float(msg.req_message_rate), self.max_stream_hz) if msg.start_stop else 0.0
        groups = list(DATA_STREAM_GROUPS) if sid == 0 else [sid]
        for g in groups:
            if g in DATA_STREAM_GROUPS:
                link.group_hz[g] = hz
            for name in DATA_STREAM_GROUPS.get(g, ()):
                link.set_rate(name, hz, self.vehicle.t)
        self.vehicle.recompute_next()

    def _param_value(self, link: EmuLink, peer: Peer | None, name: str) -> None:
        pt = self.vehicle.ap.params
        spec = pt.specs[name]
        value = to_wire(pt[name], spec.ptype, bytewise=self.vehicle.ap.name == "px4")
        self.links.send(link, link.conn.mav.param_value_encode(  # type: ignore[union-attr]
            name.encode(), value, spec.ptype, len(pt), pt.index(name)), peer)

    def _h_param_request_list(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        for name in self.vehicle.ap.params.names:
            self._param_value(link, peer, name)

    def _h_param_request_read(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        pt = self.vehicle.ap.params
        idx = int(msg.param_index)
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        if idx >= 0:
            if idx >= len(pt):
                self.vehicle.counters.params_refused += 1
                return
            name = pt.names[idx]
        if name not in pt:
            self.vehicle.counters.params_refused += 1
            self.links.text(Severity.WARNING, f"Parameter {name[:16]} not found", link)
            return
        self._param_value(link, peer, name)

    def _h_param_set(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        pt = self.vehicle.ap.params
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        if name not in pt:
            self.vehicle.counters.params_refused += 1
            self.links.text(Severity.WARNING, f"Parameter {name[:16]} not found", link)
            return
        value = from_wire(msg.param_value, int(msg.param_type), bytewise=self.vehicle.ap.name == "px4")
        why = pt.set(name, value)
        if why:
            self.vehicle.counters.params_refused += 1
            self.links.text(Severity.WARNING, f"Param refused: {why}"[:50], link)
        if name in ("MPC_THR_HOVER", "MOT_THST_HOVER"):
            self.vehicle.ap.pos_ctrl.hover_thrust = self.vehicle.ap.hover_param()
        self._param_value(link, None, name)  # echo the (new or unchanged) value to every peer of the link

    def _h_mission_request_list(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        mt = int(getattr(msg, "mission_type", 0))
        self.links.send(link, link.conn.mav.mission_count_encode(  # type: ignore[union-attr]
            msg.get_srcSystem(), msg.get_srcComponent(), 0, mt), peer)

    def _h_timesync(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        if msg.tc1 == 0:
            self.links.send(link, link.conn.mav.timesync_encode(int(self.vehicle.t * 1e9), msg.ts1), peer)  # type: ignore[union-attr]

    def _h_ping(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        if msg.target_system == 0 and msg.target_component == 0:
            self.links.send(link, link.conn.mav.ping_encode(  # type: ignore[union-attr]
                msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()), peer)

    _HANDLERS: ClassVar[dict[str, Callable[..., None]]] = {
        "SET_ATTITUDE_TARGET": _h_attitude_target,
        "SET_ACTUATOR_CONTROL_TARGET": _h_actuator_target,
        "COMMAND_LONG": _h_command_long,
        "COMMAND_INT": _h_command_int,
        "SET_MODE": _h_set_mode,
        "REQUEST_DATA_STREAM": _h_request_data_stream,
        "PARAM_REQUEST_LIST": _h_param_request_list,
        "PARAM_REQUEST_READ": _h_param_request_read,
        "PARAM_SET": _h_param_set,
        "MISSION_REQUEST_LIST": _h_mission_request_list,
        "TIMESYNC": _h_timesync,
        "PING": _h_ping,
    }


