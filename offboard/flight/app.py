"""The asyncio supervisor of ``offboard fly``: link, vehicle protocol, one control cycle per ATTITUDE, safety.

Flow of :meth:`FlyApp.run`::

    open link, heartbeat 1 Hz ─► wait for the autopilot's heartbeat ─► PX4 or ArduPilot
    ─► request ATTITUDE at the loop rate, LOCAL_POSITION_NED, EXTENDED_SYS_STATE, HOME_POSITION, the FT sensor,
       with --wrench observer in rates mode the motor outputs at the loop rate (PX4 ACTUATOR_OUTPUT_STATUS,
       ArduPilot SERVO_OUTPUT_RAW)
    ─► parameters (hover thrust, ArduPilot GUID_OPTIONS bit 3), AUTOPILOT_VERSION (actuator output: PX4 ≤ 1.13)
    ─► wait for a local position (ArduPilot has none until its EKF has an origin)
    ─► pre-flight warnings (desired body faster than the rate loop)
    ─► stream setpoints, enter OFFBOARD / GUIDED_NOGPS (confirmed from the heartbeat, resent), arm if --arm
    ─► fly the task ─► leave: PX4 Hold; ArduPilot BRAKE then LAND (or --exit-mode), confirmed from the heartbeat

The control cycle runs inside the receive callback of each ATTITUDE (no scheduling between the sample and the
setpoint): state → task (z, η*) → IDA-PBC → setpoint conversion → NaN/Inf guard → send. Latency is measured from
the arrival of the datagram's ATTITUDE to the setpoint leaving.

Safety: a non-finite sample, stale telemetry (ATTITUDE: a deadline timer re-armed at every sample; the other
sources checked every cycle; limits max(50 ms, 3 periods) on the vehicle clock; while the link is silent the
vehicle clock is extrapolated, with a floor of 150 ms local time only for a vehicle emulated faster than real
time; the ATTITUDE silence is counted in the app's own running time and the socket's backlog is read before
it is declared, so a pause of the companion computer is not taken for a silent link:
:mod:`offboard.telemetry.deadline`),
no autopilot heartbeat for 3 s, the Euler guard band, a tilt
beyond 1.5 × --max-tilt, or a controller/conversion refusal stop the commanding at once and hand the vehicle
to the autopilot's hold. A mode change by the pilot or a GCS makes the app yield at once (no more setpoints, no
mode command). ``--dry-run`` runs everything without sending setpoints, mode changes or arming.

``--wrench observer``: two :class:`~offboard.physics.observer.WrenchObserver` run on the vehicle clock, one for
the force, updated at every new LOCAL_POSITION_NED (its velocity's own time), one for the torque, updated at every
ATTITUDE. The applied thrust and torque are, with ``--output actuator``, the commands sent (the previous cycle's,
held until this sample, through :meth:`ActuatorMixer.wrench`), otherwise the motor outputs the autopilot
reports
(:class:`~offboard.telemetry.motors.MotorModel`); both through the rotors' first-order lag
(:class:`~offboard.telemetry.motors.WrenchLag`).
Stale motor reports (older than max(50 ms, 3 periods)) reset the observers. The bias is calibrated for
``observer_calibration`` s from the first cycle the task holds its hover point (slide: the start of the approach,
free of contact) and the estimate feeds (38)/(8) only once calibrated and while valid; otherwise zeros. Contact
is detected from the estimate's normal force (the FT sensor, when there is one, is only logged beside it). In
the slide, the torque bandwidth decides whether the impact of the contact is absorbed (``--observer-bandwidth-torque``).

In-flight reconfiguration: the app answers the MAVLink parameter protocol for its own component (system id of
the link, component 191 by default; :mod:`offboard.vehicle.param_server`) with the desired body as parameters
(:mod:`offboard.flight.reconfigure`: IDA_MASS, IDA_N_*, IDA_KP_*, IDA_KT, IDA_KR_*, IDA_ATT_*). A request is handled in
its receive callback, i.e. between two control steps; an accepted PARAM_SET is in force from the next step on
(the controller's ``set_desired``; the position loops' feed-forward m k̄_T / m_d follows a new IDA_MASS / IDA_KT),
with no reset of the rate-loop replica, the position-loop integrals, the observers or any filter. IDA_ATT_R/P are
read-only in flight (the outer loops set them every cycle), IDA_ATT_Y is the task's heading target (hover, step,
land; refused in the slide). Each set is said, and listed in the summary's ``param_sets`` (name, asked and
echoed value, accepted, reason, vehicle time at receipt ``t`` (clock estimate), ``last_step_t`` and
``first_step_t``: the CSV rows just before and just after it); ``params_final`` holds the values at exit.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from offboard.config.fly import FlyConfig
from offboard.flight.cycle import pre_checks, rates_setpoint, record_figures, task_step
from offboard.flight.reconfigure import DesiredParamTable, FlightParams
from offboard.link.mavlink import MavlinkConnection, open_mavlink
from offboard.output.actuator import ActuatorMixer
from offboard.output.motor_lead import MotorLagCompensator, MotorLeadParams
from offboard.output.rates import PiRateSetpoint, RateSetpointModel, rate_loop_warnings
from offboard.output.thrust import SetpointError, ThrustModel
from offboard.physics.idapbc import ControllerInputError, IdaPbcController
from offboard.physics.observer import ObserverParams, WrenchEstimate, WrenchObserver
from offboard.physics.params import DesiredPhysics, ParameterError
from offboard.physics.rotations import rotation_matrix
from offboard.records.energy import EnergyError, port_energy_csv
from offboard.records.log import CSV_COLUMNS, RunStats, StepLog, TlogWriter, status_line
from offboard.tasks.base import TaskInput, TaskOutput
from offboard.tasks.factory import make_task, position_loop
from offboard.tasks.hover import HoverTask
from offboard.tasks.land import LandTask
from offboard.tasks.position_loop import PositionLoop
from offboard.tasks.slide import SlideTask
from offboard.tasks.step import StepTask
from offboard.telemetry.deadline import StalenessDeadline, pause_message, silence_message
from offboard.telemetry.motors import MotorModel, WrenchLag
from offboard.telemetry.state import (
    ATTITUDE,
    HEARTBEAT,
    POSITION,
    WRENCH,
    Attitude,
    LocalPosition,
    TelemetryState,
    ToolWrench,
    tool_wrench_to_cog,
    truth_position,
)
from offboard.vehicle.param_server import MAV_SEVERITY_WARNING, ParamServer, param_id_text
from offboard.vehicle.personality import MAV_PARAM_TYPE_INT32, Personality, VehicleError, personality_from_heartbeat
from offboard.vehicle.protocol import VehicleLink

__all__ = ["EXIT_CODES", "FlyApp", "Phase"]

MSG_ATTITUDE = 30
MSG_LOCAL_POSITION_NED = 32
MSG_EXTENDED_SYS_STATE = 245
MSG_HOME_POSITION = 242
MSG_DEBUG_FLOAT_ARRAY = 350
MSG_AUTOPILOT_VERSION = 148
MSG_SERVO_OUTPUT_RAW = 36
MSG_ACTUATOR_OUTPUT_STATUS = 375
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAV_LANDED_STATE_ON_GROUND = 1
ATTITUDE_IGNORE = 128
FT_SENSOR_NAME = "FT_SENSOR"
EMULATED_SILENCE_FLOOR = 0.15  # s of local time, only when the vehicle clock runs > 1.5x faster than ours
MAX_PARAM_LOG = 1000  # PARAM_SETs kept in the summary's param_sets (the newest)

EXIT_CODES = {"ok": 0, "refused": 2, "failsafe": 3, "yielded": 4, "interrupted": 0, "error": 1}


class Phase:
    """Phases of a run (strings, logged)."""

    CONNECTING = "connecting"
    PREPARING = "preparing"
    STREAMING = "streaming"
    ACTIVE = "active"
    LEAVING = "leaving"
    STOPPED = "stopped"


@dataclass
class _Cycle:
    """The last control step, for the status line and the summary."""

    out: TaskOutput | None = None
    hamiltonian: float = math.nan
    latency_ms: float = math.nan
    err: float = math.nan


class FlyApp:
    """One flight of the reshaped quadrotor (see the module docstring).

    Parameters
    ----------
    cfg : FlyConfig
        The validated configuration.
    out : text stream
        Where messages and the live status go (stderr by default).
    local_clock : callable
        Local monotonic clock [s].
    """

    def __init__(self, cfg: FlyConfig, out: IO[str] | None = None,
                 local_clock: Callable[[], float] = time.monotonic) -> None:
        self.cfg = cfg
        self.opts = cfg.options
        self.out = out or sys.stderr
        self._local = local_clock
        af = cfg.airframe
        self.vehicle_params = af.vehicle_params()
        self.controller = IdaPbcController(self.vehicle_params, cfg.desired)
        # In-flight reconfiguration (parameter protocol): see _on_param and offboard/reconfigure.py
        self.params = FlightParams(DesiredParamTable(self.vehicle_params, cfg.desired), self._apply_desired,
                                   self._live_attitude, self._heading, self._set_heading)
        self.param_server: ParamServer | None = None
        self._loops: list[PositionLoop] = []  # every position loop made, to follow a new m_d / k_T_bar
        self._param_pending: list[dict[str, Any]] = []  # accepted sets waiting for their first control step
        self._last_step_t = math.nan  # vehicle time [s] of the last control step (CSV row)
        self._apply_warnings: list[str] = []  # rate-loop warnings of the body just applied, for the GCS
        self._csv_marker = "param_set" in CSV_COLUMNS  # a last CSV column naming the sets in force from that row
        self.thrust_model = ThrustModel.from_airframe(af)
        self.mixer = ActuatorMixer(af) if self.opts.output == "actuator" else None
        self.lead = (MotorLagCompensator(MotorLeadParams(af.motor_time_constant, self.opts.motor_lead))
                     if self.mixer is not None and self.opts.motor_lead is not None else None)
        self.rate_model: PiRateSetpoint | None = None
        periods = {ATTITUDE: 1.0 / self.opts.rate_hz, POSITION: 1.0 / self.opts.position_hz, HEARTBEAT: 1.0}
        if self.opts.wrench == "sensor":
            periods[WRENCH] = 1.0 / self._sensor_hz
        self.state = TelemetryState(periods)
        # --wrench observer
        self.observer_f: WrenchObserver | None = None
        self.observer_t: WrenchObserver | None = None
        self.motor_model: MotorModel | None = None
        self._lag_f = self._lag_t = WrenchLag(0.0)
        self._applied: tuple[float, tuple[float, float, float]] | None = None  # commanded (ρ, τ̄) held now
        self._motor_t: float | None = None  # vehicle time [s] of the newest motor report
        self._motor_limit = 0.05
        self._obs_pos_t = math.nan
        self._est_f = self._est_t = WrenchEstimate((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), False)
        self._cal = "pending"  # pending -> running -> done | failed
        self._cal_t0 = math.nan
        self._obs_err_f: list[float] = []
        self._obs_err_t: list[float] = []
        if self.opts.wrench == "observer":
            kf = self.opts.observer_bandwidth
            kt = self.opts.observer_bandwidth_torque or kf
            op = ObserverParams(kf, kt, drag=af.drag)
            self.observer_f = WrenchObserver(self.vehicle_params, op)
            self.observer_t = WrenchObserver(self.vehicle_params, op)
            self.motor_model = MotorModel(af)
            self._lag_f = WrenchLag(af.motor_time_constant)
            self._lag_t = WrenchLag(af.motor_time_constant)
            self._motor_limit = max(0.05, 3.0 / self.opts.rate_hz)
        self.stats = RunStats()
        self.phase = Phase.CONNECTING
        self.personality: Personality | None = None
        self.link: VehicleLink | None = None
        self.conn: MavlinkConnection | None = None
        self.task: HoverTask | SlideTask | LandTask | StepTask | None = None
        self.task_started = False
        self.pre_task: HoverTask | None = None
        self.sending = False  # setpoints leave the app only while True
        self.landed: bool | None = None
        self.home_z: float | None = None
        self.expected_mode: int | None = None
        self.truth: tuple[float, float, float] | None = None
        self.truth_conn: MavlinkConnection | None = None
        self.exit_kind = "ok"
        self._done = asyncio.Event()
        self._stop_reason: str | None = None
        self._att_deadline = StalenessDeadline(self._attitude_silent, drain=self._drain_link,
                                               on_held_up=self.stats.app_held_up, on_pause=self._paused)
        self._last = _Cycle()
        self._pending_setpoint = False
        self._status_t = 0.0
        self._last_att_t = math.nan
        self._armed_in_task = False  # armed seen in a heartbeat while the task flies (see _on_disarmed)
        self._vehicle_disarmed = False
        self.tlog: TlogWriter | None = None
        self.csv: StepLog | None = None
        self._ts_sent: list[int] = []
        self.max_thrust = self.opts.max_thrust_fraction * self.thrust_model.total_max

    @property
    def _sensor_hz(self) -> float:
        return self.opts.sensor_hz if self.opts.sensor_hz is not None else min(self.opts.rate_hz, 100.0)

    # ------------------------------------------------------------------ messages
    def say(self, text: str) -> None:
        """A message for the user (and the summary)."""
        self.stats.messages.append(text)
        print(f"\roffboard: {text}", file=self.out, flush=True)

    def request_stop(self, reason: str = "interrupted (Ctrl-C)") -> None:
        """Ask the app to end the flight cleanly (Ctrl-C, end of task)."""
        if self._stop_reason is None:
            self._stop_reason = reason
            if reason.startswith("interrupted"):
                self.exit_kind = "interrupted"
        self._done.set()

    def _stop_sending(self) -> None:
        if self.sending:
            self.stats.extra["stopped_sending_wall"] = time.time()
        self.sending = False

    def _failsafe(self, reason: str) -> None:
        """Stop commanding at once; the supervisor then hands the vehicle to the autopilot's hold."""
        if not self.sending and self.phase not in (Phase.STREAMING, Phase.ACTIVE):
            return
        self._stop_sending()
        if self._stop_reason is None:
            self._stop_reason = f"failsafe: {reason}"
            self.exit_kind = "failsafe"
            self.say(f"FAILSAFE: {reason}; stopped commanding, handing back to the autopilot's hold")
        self._done.set()

    def _yield(self, mode_name: str) -> None:
        self._stop_sending()
        if self._stop_reason is None:
            self._stop_reason = f"yielded: mode changed to {mode_name} (pilot, GCS or autopilot failsafe)"
            self.exit_kind = "yielded"
            self.say(f"mode changed to {mode_name} by the pilot, a GCS or an autopilot failsafe: yielding at once, "
                     "no more setpoints")
        self.phase = Phase.STOPPED
        self._done.set()

    def _on_disarmed(self) -> None:
        """The vehicle was disarmed during the task (PX4/ArduPilot auto-disarm, the pilot, a GCS): stop at once.

        Setpoints to a disarmed vehicle are pointless and, were it re-armed by someone else, dangerous; no mode
        command is sent either (as for a mode change by the pilot). Exit code 4 (yielded), except at the end of
        ``--task land``, where the autopilot's disarm after touch-down is the normal end.
        """
        self._stop_sending()
        if self._stop_reason is None:
            if self.task is not None and self.task.name == "land":
                self._stop_reason = "task land: landed (the autopilot disarmed)"
            else:
                self._stop_reason = "yielded: the vehicle was disarmed (autopilot auto-disarm, pilot or GCS)"
                self.exit_kind = "yielded"
                self.say("the vehicle was disarmed by the autopilot, the pilot or a GCS during the task: "
                         "no more setpoints")
        self._vehicle_disarmed = True  # _leave sends no mode command
        self.phase = Phase.STOPPED
        self._done.set()

    # ------------------------------------------------------------------ receive path
    def _on_message(self, msg: Any, peer: Any) -> None:
        local = self._local()
        if self.tlog is not None:
            buf = msg.get_msgbuf()
            if buf:
                self.tlog.write(bytes(buf))
        t = msg.get_type()
        link = self.link
        if link is None:
            return
        if t == "ATTITUDE":
            if link.target_system and msg.get_srcSystem() != link.target_system:
                return
            self._on_attitude(msg, local)
        elif t == "LOCAL_POSITION_NED":
            s = LocalPosition(msg.time_boot_ms * 1e-3, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz))
            if not self.state.update_position(s, local):
                self._failsafe(self.state.fault or "bad position")
        elif t == "DEBUG_FLOAT_ARRAY":
            name = msg.name if isinstance(msg.name, str) else msg.name.decode(errors="replace")
            if name.rstrip("\x00") == FT_SENSOR_NAME:
                d = list(msg.data)
                s2 = ToolWrench(msg.time_usec * 1e-6, (d[0], d[1], d[2]), (d[3], d[4], d[5]))
                if not self.state.update_wrench(s2, local) and self.opts.wrench == "sensor":
                    self._failsafe(self.state.fault or "bad sensor reading")
        elif t == "ACTUATOR_OUTPUT_STATUS" and self.motor_model is not None and self.mixer is None:
            n = self.motor_model.rotors
            if (msg.active & ((1 << n) - 1)) == (1 << n) - 1:
                self._motor_report(msg.time_usec * 1e-6, self.motor_model.wrench(list(msg.actuator[:n])))
        elif t == "SERVO_OUTPUT_RAW" and self.motor_model is not None and self.mixer is None and \
                (self.personality is None or self.personality.name != "px4"):
            pwm = [msg.servo1_raw, msg.servo2_raw, msg.servo3_raw, msg.servo4_raw]
            self._motor_report(msg.time_usec * 1e-6, self.motor_model.wrench_from_pwm(pwm))
        elif t == "EXTENDED_SYS_STATE":
            self.landed = msg.landed_state == MAV_LANDED_STATE_ON_GROUND
        elif t == "HOME_POSITION":
            if math.isfinite(msg.z) and self.task is None:  # home is frozen once the task exists
                self.home_z = float(msg.z)
        elif t in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            self._on_param(msg)
        elif t == "TIMESYNC":
            if msg.tc1 == 0 and self.conn is not None:  # the vehicle asks: answer with our clock
                link.send(self.conn.mav.timesync_encode(time.monotonic_ns(), msg.ts1))
            elif msg.ts1 in self._ts_sent:
                rtt = (time.monotonic_ns() - msg.ts1) * 1e-6
                self.stats.extra.setdefault("timesync_rtt_ms", []).append(round(rtt, 3))
                del self.stats.extra["timesync_rtt_ms"][:-20]
        link.handle(msg)

    # ------------------------------------------------------------------ parameters (in-flight reconfiguration)
    def _on_param(self, msg: Any) -> None:
        """A parameter request: answered at once, between two control steps (this callback never runs inside one).

        An accepted PARAM_SET is in force from the next control step on (the controller's :meth:`set_desired` and
        the position loops' feed-forward, nothing reset); the summary's ``param_sets`` records each set with the
        vehicle times of the last step before it and the first step after it. Answered in ``--dry-run`` too.
        """
        srv, link = self.param_server, self.link
        if srv is None or link is None:
            return
        try:
            reply = srv.handle(msg)
        except Exception as exc:  # a malformed request must never stop the app
            self.say(f"warning: {msg.get_type()} refused: {exc!r}")
            return
        if reply is None:
            return
        for m in reply.messages:
            link.send(m)
        for text in self._apply_warnings:  # the accepted body is faster than the rate loop: tell the GCS too
            for m in srv.statustext(MAV_SEVERITY_WARNING, text):
                link.send(m)
        self._apply_warnings.clear()
        if reply.kind != "set":
            counts = self.stats.extra.setdefault("param_requests", {})
            counts[reply.kind] = counts.get(reply.kind, 0) + 1
            return
        self.say(reply.text)
        res = reply.result
        asked = float(msg.param_value)
        entry: dict[str, Any] = {
            "t": link.now(), "name": res.name if res else param_id_text(msg.param_id),
            "requested": asked if math.isfinite(asked) else repr(asked), "type": int(msg.param_type),
            "accepted": bool(res and res.accepted), "value": res.value if res else None,
            "reason": res.reason if res else reply.text,
            "last_step_t": None if math.isnan(self._last_step_t) else round(self._last_step_t, 6),
            "first_step_t": None,
        }
        sets = self.stats.extra.setdefault("param_sets", [])
        sets.append(entry)
        del sets[:-MAX_PARAM_LOG]  # a flood of PARAM_SETs must not grow the summary without bound
        if entry["accepted"]:
            self._param_pending.append(entry)

    def _apply_desired(self, desired: DesiredPhysics) -> None:
        """Put an accepted desired body in force for the next control step (raises ParameterError: refused).

        The position loops follow m_d and k̄_T: their feed-forward m k̄_T / m_d is the desired body's thrust-axis
        damping, which they cancel on the reference velocity and subtract from their own vertical damping, so the
        commanded vertical response stays the one configured. Their integrals, the rate-loop replica's integrator
        and the observers are untouched.
        """
        self._check_in_flight(desired)
        self.controller.set_desired(desired)
        m = self.cfg.airframe.mass
        for loop in self._loops:
            loop.ff = m * desired.damping_thrust / desired.mass
        if self.personality is not None:
            for wng in rate_loop_warnings(desired, self.cfg.airframe.rate_time_constants(self.personality.name)):
                self.say(f"warning: {wng.message}")
                self._apply_warnings.append(wng.message)

    def _check_in_flight(self, desired: DesiredPhysics) -> None:
        """Extra rules for a body changed while the app commands the vehicle (raises ParameterError: refused).

        On the ground a body the vehicle cannot realise is only warned about (the user reads it before arming);
        in flight a mistyped value must not take effect: refused are a rotational body faster than the autopilot's
        rate loop (``--output rates``), a desired mass outside 0.2–5 × the vehicle's, and a thrust-axis pole
        k̄_T / m_d faster than 1 / (2 T_m) of the rotors.
        """
        if self.phase not in (Phase.STREAMING, Phase.ACTIVE):
            return
        af = self.cfg.airframe
        if not 0.2 * af.mass <= desired.mass <= 5.0 * af.mass:
            raise ParameterError(f"in flight m_d must stay within 0.2..5 x the vehicle's {af.mass:g} kg, got "
                                 f"{desired.mass:g} kg (change it on the ground in the desired-physics file)")
        tm = af.motor_time_constant
        if tm > 0.0 and desired.damping_thrust / desired.mass > 0.5 / tm:
            raise ParameterError(f"in flight k_T_bar / m_d = {desired.damping_thrust / desired.mass:g} 1/s is "
                                 f"faster than the rotors (limit 1/(2 T_m) = {0.5 / tm:g} 1/s)")
        if self.opts.output == "rates" and self.personality is not None:
            w = rate_loop_warnings(desired, af.rate_time_constants(self.personality.name))
            if w:
                raise ParameterError(f"in flight: {w[0].message}")

    def _live_attitude(self) -> tuple[float, float, float] | None:
        """η* [rad] of the last control step (what IDA_ATT_R/P read)."""
        return self._last.out.attitude if self._last.out is not None else None

    def _flying_task(self) -> Any:
        return self.task if self.task_started else self.pre_task

    def _heading(self) -> float | None:
        """The heading target ψ* [rad] of the task flying now (what IDA_ATT_Y reads), None without one."""
        task = self._flying_task()
        if isinstance(task, StepTask):
            return task.base[2] if task.base is not None else task.hover.yaw
        if isinstance(task, HoverTask | LandTask | SlideTask):
            return task.yaw
        return None

    def _set_heading(self, yaw: float) -> str:
        """Turn the flying task to heading ``yaw`` [rad] (IDA_ATT_Y); "" when done, else why not."""
        task = self._flying_task()
        if task is None:
            return "IDA_ATT_Y: no task is flying yet; set it once the task runs"
        if isinstance(task, SlideTask):
            return "IDA_ATT_Y refused: the slide task keeps its heading (the tool slides along +x)"
        if isinstance(task, StepTask):
            task.hover.yaw = yaw
            if task.base is not None:
                task.base = (task.base[0], task.base[1], yaw)
            return ""
        if isinstance(task, HoverTask | LandTask):
            task.yaw = yaw
            return ""
        return f"IDA_ATT_Y refused: task {getattr(task, 'name', '?')} has no heading target"

    def _motor_report(self, t: float, wrench: tuple[float, tuple[float, float, float]]) -> None:
        """A motor-output report at vehicle time ``t`` [s]: the applied (ρ [N], τ̄ [N m] body FRD) it implies."""
        rho, tq = wrench
        if math.isfinite(t) and math.isfinite(rho) and all(math.isfinite(v) for v in tq):
            self._applied = wrench
            self._motor_t = t

    def _observe(self, now: float, pos: LocalPosition, euler: tuple[float, float, float],
                 rates: tuple[float, float, float]) -> None:
        """Feed both observers this cycle's sample (see the module docstring)."""
        assert self.observer_f is not None and self.observer_t is not None
        nan = math.nan
        held = self._applied
        if self.mixer is None and (self._motor_t is None or abs(now - self._motor_t) > self._motor_limit):
            held = None  # stale motor reports: the observers reset (invalid until they re-converge)
        if held is None:
            thrust, torque = nan, (nan, nan, nan)
            self._lag_f.reset()
            self._lag_t.reset()
        else:
            thrust, torque = held
        R = rotation_matrix(euler)
        bz = (R[0][2], R[1][2], R[2][2])
        if pos.t != self._obs_pos_t:
            self._obs_pos_t = pos.t
            th, tq = (thrust, torque) if held is None else self._lag_f.update(pos.t, thrust, torque)
            self._est_f = self.observer_f.update(pos.t, pos.velocity, rates, bz, th, tq)
        th, tq = (thrust, torque) if held is None else self._lag_t.update(now, thrust, torque)
        self._est_t = self.observer_t.update(now, pos.velocity, rates, bz, th, tq)

    def _calibration(self, now: float, out: TaskOutput) -> None:
        """Bias calibration: from the first cycle holding the hover point (slide: the approach) for the set time."""
        assert self.observer_f is not None and self.observer_t is not None
        if self._cal == "pending" and out.hover_reached and not out.in_contact:
            self.observer_f.start_bias_calibration()
            self.observer_t.start_bias_calibration()
            self._cal, self._cal_t0 = "running", now
            self.say(f"observer: bias calibration for {self.opts.observer_calibration:g} s (phase {out.phase})")
        elif self._cal == "running" and (now - self._cal_t0 >= self.opts.observer_calibration or out.in_contact):
            try:
                bf, _ = self.observer_f.finish_bias_calibration()
                _, bt = self.observer_t.finish_bias_calibration()
            except RuntimeError as exc:
                self._cal = "failed"
                self.say(f"warning: observer {exc}; the estimate will not be used (zeros fed to (38)/(8))")
                return
            self._cal = "done"
            self.stats.extra["observer_bias"] = {"force_world_n": list(bf), "torque_body_nm": list(bt),
                                                 "seconds": round(now - self._cal_t0, 3)}
            self.say(f"observer: bias f {tuple(round(v, 3) for v in bf)} N (world), "
                     f"tau {tuple(round(v, 4) for v in bt)} N m (body); estimate in use")

    def _on_heartbeat(self, hb: Any) -> None:
        if self.link is not None:
            self.state.stamp(HEARTBEAT, self.link.now())
        if self.phase == Phase.ACTIVE and self.task_started:
            if hb.armed:
                self._armed_in_task = True
            elif self._armed_in_task:
                self._on_disarmed()
                return
        if self.expected_mode is None or self.phase not in (Phase.ACTIVE, Phase.STREAMING):
            return
        if hb.custom_mode != self.expected_mode and self.phase == Phase.ACTIVE:
            assert self.personality is not None
            self._yield(self.personality.mode_name(hb.custom_mode))

    def _drain_link(self) -> int:
        return self.conn.drain() if self.conn is not None else 0

    def _paused(self, seconds: float) -> None:
        self.say(pause_message("ATTITUDE", seconds))

    def _attitude_silent(self, after_pause: bool) -> None:
        """No ATTITUDE for a staleness limit, the backlog read and the app's own pause allowed for
        (:mod:`offboard.telemetry.deadline`)."""
        if self.sending:
            self._failsafe(silence_message("ATTITUDE", self.state.limit(ATTITUDE), after_pause))

    # ------------------------------------------------------------------ the control cycle
    def _on_attitude(self, msg: Any, local: float) -> None:
        t_arrival = time.perf_counter()
        s = Attitude(msg.time_boot_ms * 1e-3, (msg.roll, msg.pitch, msg.yaw),
                     (msg.rollspeed, msg.pitchspeed, msg.yawspeed))
        if not self.state.update_attitude(s, local):
            self._failsafe(self.state.fault or "bad attitude")
            return
        if s.t == self._last_att_t:
            return  # duplicate
        self._last_att_t = s.t
        # The vehicle clock cannot be observed while the link is silent: the deadline extrapolates it at the
        # measured rate, but never fires sooner than the same span of local time. A vehicle emulated faster than
        # real time (clock rate > 1.5) shares the CPU and its clock stops when its process is descheduled, so
        # there the deadline gets a floor of EMULATED_SILENCE_FLOOR of local time; at 1x it is exactly the limit.
        lim = self.state.limit(ATTITUDE)
        rate = max(self.state.clock.rate, 1e-3)
        floor = EMULATED_SILENCE_FLOOR if rate > 1.5 else lim
        self._att_deadline.arm(max(lim / rate, lim, floor))
        if self.phase not in (Phase.STREAMING, Phase.ACTIVE, Phase.LEAVING) or self.rate_model is None:
            return
        if not self.sending and not self.opts.dry_run:
            return
        if self._pending_setpoint:
            self.stats.missed += 1
        self._pending_setpoint = True
        self.stats.cycle(s.t, local)
        try:
            self._control(s, t_arrival)
        except (ControllerInputError, SetpointError, ParameterError) as exc:
            self._failsafe(f"refused to compute a setpoint: {exc}")
        except Exception as exc:  # a bug must not leave the vehicle with a stale setpoint and no word
            self._failsafe(f"internal error in the control cycle: {exc!r}")

    def _control(self, att: Attitude, t_arrival: float) -> None:
        o = self.opts
        now = att.t
        reason = pre_checks(self.state, att, o.max_tilt, self.task_started, self.stats, "LOCAL_POSITION_NED")
        if reason is not None:
            self._failsafe(reason)
            return
        pos = self.state.position
        assert pos is not None
        euler, rates = att.euler, att.rates
        fe = te = (0.0, 0.0, 0.0)
        contact_force = None
        obs_used = False
        if self.observer_f is not None:
            self._observe(now, pos, euler, rates)
            obs_used = self._cal == "done" and self._est_f.valid and self._est_t.valid
            if obs_used:
                fe, te = self._est_f.force, self._est_t.torque
        ft: tuple[Any, Any] | None = None
        w = self.state.wrench
        if o.wrench == "sensor" and (w is None or self.state.is_stale(WRENCH, now)):
            self._failsafe(f"stale force/torque sensor ({self.state.age(WRENCH, now) * 1e3:.0f} ms old)")
            return
        if w is not None and not self.state.is_stale(WRENCH, now):
            R = rotation_matrix(euler)
            d = self.cfg.task.slide.tool_offset
            fw, tq = tool_wrench_to_cog(w.force, w.torque, d, R)
            ft = (fw, tq)
            if o.wrench != "observer":  # --wrench observer: the sensor, when there is one, is only logged
                contact_force = fw[2]
            if o.wrench == "sensor":
                fe, te = fw, tq
        if obs_used and contact_force is None:
            contact_force = fe[2]  # the estimate's normal force (world z, ceiling pushes down)

        inp = TaskInput(now, pos.position, pos.velocity, euler, contact_force, self.landed, rates)
        out = task_step(self.task, self.pre_task, self.task_started, inp)
        if out is not None and self.observer_f is not None and self.task_started and self._cal in ("pending",
                                                                                                 "running"):
            self._calibration(now, out)
        if out is None:
            # Pre-arm streaming on the ground: neutral setpoint (zero rates, zero thrust).
            if self.rate_model is not None:
                self.rate_model.reset()
            self._send_neutral(att, t_arrival)
            return
        eta = out.attitude
        self.controller.set_attitude(eta)  # η* changes every cycle (~1 µs, gains kept)
        u = self.controller.step(pos.position, pos.velocity, euler, rates, fe, te, out.z)
        if u.in_guard:
            self._failsafe(f"attitude pitch {math.degrees(euler[1]):.0f} deg in the Euler guard band (Remark 2)")
            return
        if self.mixer is not None:
            rho = min(max(u.thrust, 0.0), self.max_thrust)
            sat = rho != u.thrust
            if out.body_rates is not None:
                self._failsafe(f"task {out.phase} asks for body rates, which --output actuator cannot send")
                return
            if self.lead is not None:
                beyond = self.mixer.normalize(rho, u.torque).saturated  # the request itself beyond authority?
                lead = self.lead.step(now, u.torque)
                a = self.mixer.normalize(rho, lead.torque)
                self.lead.commit(a.torque, beyond)
                if lead.clamped:
                    self.stats.extra["motor_lead_clamped"] = self.stats.extra.get("motor_lead_clamped", 0) + 1
            else:
                a = self.mixer.normalize(rho, u.torque)
            sp = a.controls
            sat = sat or a.saturated
            msg = self.conn.mav.set_actuator_control_target_encode(  # type: ignore[union-attr]
                int(now * 1e6), 0, self.link.target_system, self.link.target_component,  # type: ignore[union-attr]
                [sp[0], sp[1], sp[2], sp[3], 0.0, 0.0, 0.0, 0.0])
            if self.observer_f is not None and all(math.isfinite(v) for v in sp):
                self._applied = self.mixer.wrench(sp)  # held from now until the next sample
        else:
            assert self.rate_model is not None
            rs = rates_setpoint(u, rates, now, out, self.thrust_model, self.rate_model, self.max_thrust)
            sp, sat = rs.values, rs.saturated
            msg = self.conn.mav.set_attitude_target_encode(  # type: ignore[union-attr]
                int(now * 1e3) & 0xFFFFFFFF, self.link.target_system,  # type: ignore[union-attr]
                self.link.target_component, ATTITUDE_IGNORE, [1.0, 0.0, 0.0, 0.0],  # type: ignore[union-attr]
                sp[0], sp[1], sp[2], sp[3])
        if not all(math.isfinite(v) for v in sp):
            self._failsafe(f"non-finite setpoint {sp} refused")
            return
        self._send_setpoint(msg, t_arrival)
        if sat:
            self.stats.saturated += 1
        # figures
        err = record_figures(self.stats, out, pos, euler, self.task, self.truth, self._last.out, now)
        if out.in_contact:
            self.stats.contact_time += 1.0 / o.rate_hz
            if obs_used and ft is not None:
                self._obs_err_f.append(math.dist(self._est_f.force, ft[0]))
                self._obs_err_t.append(math.dist(self._est_t.torque, ft[1]))
        if contact_force is not None:
            self.stats.max_contact_force = max(self.stats.max_contact_force, contact_force)
        self._last = _Cycle(out, u.hamiltonian, self._last.latency_ms, err)
        if self.csv is not None:
            p, v = pos.position, pos.velocity
            self.csv.write((
                now, out.phase, *p, *v, *euler, *rates, *out.target, *eta, *out.z, *fe, *te, u.thrust, *u.torque,
                *sp, int(sat), u.hamiltonian, u.kinetic, u.potential, u.power_z, u.power_ext, u.dissipation,
                self._last.latency_ms, int(out.in_contact), *self._obs_cells(obs_used),
                *(ft[0] if ft is not None else ("",) * 3), *(ft[1] if ft is not None else ("",) * 3),
                *((";".join(e["name"] for e in self._param_pending),) if self._csv_marker else ()),
            ))
        if self._param_pending:  # this step is the first one with the new law
            for e in self._param_pending:
                e["first_step_t"] = round(now, 6)
            self._param_pending.clear()
        self._last_step_t = now
        if out.done and self._stop_reason is None:
            self.request_stop(f"task {self.task.name if self.task else ''}: {out.reason}")
            if out.reason.startswith("abort"):
                self.say(f"task {out.reason}")
        self._status(now)

    def _obs_cells(self, used: bool) -> tuple[Any, ...]:
        """The observer's CSV cells (obs_fx … obs_used); empty without an observer."""
        if self.observer_f is None:
            return ("",) * 8
        f, t = self._est_f.force, self._est_t.torque
        return (*f, *t, int(self._est_f.valid and self._est_t.valid), int(used))

    def _send_neutral(self, att: Attitude, t_arrival: float) -> None:
        assert self.conn is not None and self.link is not None
        if self.mixer is not None:
            msg = self.conn.mav.set_actuator_control_target_encode(
                int(att.t * 1e6), 0, self.link.target_system, self.link.target_component, [0.0] * 8)
        else:
            msg = self.conn.mav.set_attitude_target_encode(
                int(att.t * 1e3) & 0xFFFFFFFF, self.link.target_system, self.link.target_component,
                ATTITUDE_IGNORE, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0)
        if self.sending:
            self.stats.neutral += 1
        if self.mixer is not None and self.observer_f is not None:
            self._applied = (0.0, (0.0, 0.0, 0.0))  # zero controls: motors at zero thrust
        self._send_setpoint(msg, t_arrival)

    def _send_setpoint(self, msg: Any, t_arrival: float) -> None:
        if self.sending and not self.opts.dry_run:
            assert self.link is not None
            self.link.send(msg)
            self.stats.sent += 1
        self._pending_setpoint = False
        lat = (time.perf_counter() - t_arrival) * 1e3
        self._last.latency_ms = lat
        self.stats.latencies_ms.append(lat)

    def _status(self, now: float) -> None:
        if not self.opts.status or now - self._status_t < 0.5:
            return
        self._status_t = now
        rate = self.stats.loop_rate_vehicle()
        mode = "-"
        if self.link is not None and self.link.heartbeat is not None and self.personality is not None:
            mode = self.personality.mode_name(self.link.heartbeat.custom_mode)
        phase = self._last.out.phase if self._last.out is not None else self.phase
        line = status_line(rate, self._last.latency_ms, mode, phase, self._last.hamiltonian, self._last.err)
        print(f"\r{line}", end="", file=self.out, flush=True)

    # ------------------------------------------------------------------ supervisor
    def _on_truth(self, msg: Any, peer: Any) -> None:
        """The emulator's ground truth (:func:`offboard.telemetry.state.truth_position`), for the summary only."""
        p = truth_position(msg)
        if p is not None:
            self.truth = p

    async def _heartbeats(self) -> None:
        assert self.conn is not None
        while True:
            msg = self.conn.mav.heartbeat_encode(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0,
                                                 MAV_STATE_ACTIVE)
            if self.link is not None:
                self.link.send(msg)
                self._ts_sent.append(time.monotonic_ns())
                del self._ts_sent[:-10]
                self.link.send(self.conn.mav.timesync_encode(0, self._ts_sent[-1]))
                await self.link.sleep(1.0)
            else:
                await asyncio.sleep(1.0)

    def _send_frame_hook(self, frame: bytes) -> None:
        if self.tlog is not None:
            self.tlog.write(frame)

    async def run(self) -> int:
        """Fly; returns the process exit code (0 ok / interrupted, 2 refused, 3 failsafe, 4 yielded, 1 error)."""
        o = self.opts
        stamp = time.strftime("%Y%m%d-%H%M%S")
        logdir = Path(o.log_dir)
        self.tlog = TlogWriter(logdir / f"flight-{stamp}.tlog")
        self.csv = StepLog(logdir / f"flight-{stamp}.csv")
        hb_task: asyncio.Task[None] | None = None
        try:
            self.conn = await open_mavlink(self.cfg.link.url, self.cfg.link.sysid, self.cfg.link.compid,
                                           self._on_message)
            if self.conn.link is not None:
                # 1 MiB: a burst of telemetry while the app is held up must not be dropped by the kernel (the
                # default ~200 kB holds ~200 small datagrams); the OS caps it (rmem_max).
                self.conn.link.set_receive_buffer(1 << 20)
            self.param_server = ParamServer(self.params, self.conn.mav, self.cfg.link.sysid, self.cfg.link.compid)
            self.link = VehicleLink(self.conn, self.state.clock, self.cfg.link.target_system,
                                    self.cfg.link.target_component, self._send_frame_hook, self._local)
            self.link.on_heartbeat = self._on_heartbeat
            if o.truth:
                self.truth_conn = await open_mavlink(o.truth, self.cfg.link.sysid, self.cfg.link.compid,
                                                     self._on_truth)
                hello = self.truth_conn.mav.heartbeat_encode(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0,
                                                             MAV_STATE_ACTIVE)
                self.truth_conn.send(hello)
            hb_task = asyncio.create_task(self._heartbeats())
            await self._fly()
        except VehicleError as exc:
            self.say(f"refused: {exc}")
            self._stop_reason = self._stop_reason or f"refused: {exc}"
            self.exit_kind = "refused" if self.exit_kind == "ok" else self.exit_kind
        except OSError as exc:
            self.say(f"link error: {exc}")
            self._stop_reason = f"error: {exc}"
            self.exit_kind = "error"
        finally:
            self.sending = False
            self._att_deadline.cancel()
            if hb_task is not None:
                hb_task.cancel()
            self.stats.exit_reason = self._stop_reason or "ended"
            if o.status:
                print("", file=self.out)
            self.say(f"exit: {self.stats.exit_reason}")
            self.stats.extra["tlog"] = str(self.tlog.path)
            self.stats.extra["csv"] = str(self.csv.path)
            self.stats.extra["autopilot"] = self.personality.name if self.personality else None
            self.stats.extra["clock_rate"] = self.state.clock.rate
            self.stats.extra["params_final"] = {n: self.params.value(n) for n in self.params.names}
            if self.param_server is not None:
                self.stats.extra["param_requests_for_others"] = self.param_server.ignored
            self.tlog.close()
            self.csv.close()
            if self.stats.contact_time > 0.0:
                try:  # issue 6: max over the 2 s windows fully in contact of ∫P_ext dt [J] (docs/observer.md)
                    self.stats.extra["port_energy"] = port_energy_csv(self.csv.path).as_dict()
                except (EnergyError, OSError) as exc:
                    self.say(f"warning: port energy not computed: {exc}")
            if self.truth_conn is not None:
                self.truth_conn.close()
            if self.observer_f is not None:
                ef, et = self._obs_err_f, self._obs_err_t
                self.stats.extra["observer"] = {
                    "bandwidth_rad_s": o.observer_bandwidth,
                    "bandwidth_torque_rad_s": o.observer_bandwidth_torque or o.observer_bandwidth,
                    "calibration": self._cal,
                    "contact_samples_vs_sensor": len(ef),
                    "force_error_n_rms": math.sqrt(sum(v * v for v in ef) / len(ef)) if ef else None,
                    "force_error_n_max": max(ef) if ef else None,
                    "torque_error_nm_rms": math.sqrt(sum(v * v for v in et) / len(et)) if et else None,
                    "torque_error_nm_max": max(et) if et else None,
                }
            if isinstance(self.task, SlideTask):
                self.stats.slide_length = self.task.slid
                self.stats.max_slide_speed = self.task.max_slide_speed_seen
            if self.conn is not None:
                cs = self.conn.codec.stats
                self.stats.extra["codec"] = {"received": cs.received, "bad_crc": cs.bad_crc, "garbage": cs.garbage,
                                             "unknown_id": cs.unknown_id, "sent": cs.sent}
                link_stats = getattr(self.conn.link, "stats", None)
                if link_stats is not None:
                    self.stats.extra["link"] = {k: v for k, v in vars(link_stats).items() if isinstance(v, int)}
                self.conn.close()
            if o.summary_json:
                self.stats.write_json(o.summary_json)
        return EXIT_CODES[self.exit_kind]

    async def _fly(self) -> None:
        o = self.opts
        link = self.link
        assert link is not None and self.conn is not None
        # 1. the autopilot
        self.phase = Phase.CONNECTING
        if not await self._wait_local(lambda: link.heartbeat is not None, 15.0):
            raise VehicleError(f"no autopilot heartbeat on {self.cfg.link.url} within 15 s")
        hb = link.heartbeat
        assert hb is not None
        self.personality = pers = personality_from_heartbeat(hb.autopilot, o.autopilot)
        tr = self.cfg.airframe.rate_time_constants(pers.name)
        k = o.rate_integral_factor
        self.rate_model = PiRateSetpoint(RateSetpointModel(self.cfg.airframe.inertia, tr),
                                         tuple(k * x for x in tr) if k > 0 else None, 1.0 / o.rate_hz,
                                         o.rate_integral_limit)
        self.say(f"connected to {pers.name} (system {hb.sysid}, component {hb.compid}) in "
                 f"{pers.mode_name(hb.custom_mode)}, {'armed' if hb.armed else 'disarmed'}")
        # 2. streams
        self.phase = Phase.PREPARING
        wanted = [(MSG_ATTITUDE, o.rate_hz), (MSG_LOCAL_POSITION_NED, o.position_hz), (MSG_EXTENDED_SYS_STATE, 5.0),
                  (MSG_HOME_POSITION, 1.0)]
        if o.wrench == "sensor" or self.cfg.task.kind == "slide":
            wanted.append((MSG_DEBUG_FLOAT_ARRAY, self._sensor_hz))
        if o.wrench == "observer" and o.output == "rates":
            motor_msg = MSG_ACTUATOR_OUTPUT_STATUS if pers.name == "px4" else MSG_SERVO_OUTPUT_RAW
            wanted.append((motor_msg, o.rate_hz))
        for msg_id, hz in wanted:
            if not await link.set_message_interval(msg_id, hz):
                self.say(f"warning: the vehicle did not accept message {msg_id} at {hz:g} Hz")
        # 3. output path and parameters
        if o.output == "actuator":
            await self._check_actuator_output(pers)
        if pers.name == "ardupilot":
            await self._check_guid_options()
        if o.thrust_source == "autopilot":
            hover = await link.get_param(pers.hover_param)
            if hover is None:
                raise VehicleError(f"{pers.hover_param} could not be read; use --thrust-source vehicle")
            af = self.cfg.airframe
            self.thrust_model = ThrustModel.from_hover(af.mass, af.gravity, hover, af.thrust_model_factor)
            self.max_thrust = o.max_thrust_fraction * self.thrust_model.total_max
            self.say(f"thrust model from {pers.hover_param} = {hover:.3f}: {self.thrust_model.max_thrust:.2f} N/rotor")
        for wng in rate_loop_warnings(self.params.desired, self.cfg.airframe.rate_time_constants(pers.name)):
            self.say(f"warning: {wng.message}")
        # 4. the estimate
        ok = await link.wait_for(lambda: self.state.position is not None and self.state.attitude is not None
                                 and not self.state.is_stale(POSITION, link.now()), 90.0)
        if not ok:
            raise VehicleError("no local position from the vehicle within 90 s (ArduPilot: no EKF origin yet? "
                               "PX4: no estimate?)")
        if o.wrench == "sensor" and not await link.wait_for(lambda: self.state.wrench is not None, 5.0):
            raise VehicleError("--wrench sensor: no DEBUG_FLOAT_ARRAY named FT_SENSOR from the vehicle")
        if o.wrench == "observer" and o.output == "rates" and \
                not await link.wait_for(lambda: self._motor_t is not None, 5.0):
            raise VehicleError("--wrench observer: the vehicle reports no motor outputs (PX4 ACTUATOR_OUTPUT_STATUS, "
                               "ArduPilot SERVO_OUTPUT_RAW); use --output actuator or --wrench sensor/none")
        await link.wait_for(lambda: self.landed is not None, 2.0)
        pos = self.state.position
        assert pos is not None
        on_ground = bool(self.landed) if self.landed is not None else not link.armed
        if self.home_z is None:
            self.home_z = pos.position[2] if on_ground else 0.0
        self.task = self._make_task(self.home_z)
        # 5. dry run: compute only
        if o.dry_run:
            self.say("dry run: computing setpoints without sending anything")
            self.phase = Phase.ACTIVE
            self.task_started = True
            self.expected_mode = None
            await self._wait_end(o_duration := (self.cfg.task.duration or 10.0))
            self._stop_reason = self._stop_reason or f"dry run ended after {o_duration:g} s"
            return
        if not link.armed and not o.arm:
            raise VehicleError("the vehicle is disarmed: pass --arm to let the app arm it")
        if self._stop_reason is not None:  # Ctrl-C while preparing: nothing was commanded yet
            return
        # 6. stream, enter the mode, arm
        self.phase = Phase.STREAMING
        self.sending = True
        if not on_ground:  # in the air: stream "hold here" until the mode is ours, then start the task fresh
            p0 = pos.position
            self.pre_task = HoverTask(self._position_loop(), self.home_z, self.cfg.task.altitude, p0,
                                      self.state.attitude.euler[2] if self.state.attitude else None)
        await link.sleep(1.2)
        if not self.sending or self._stop_reason is not None:
            self._stop_sending()
            return
        self.say(f"entering {pers.mode_name(pers.offboard_mode)}")
        entered = False
        try:
            if not await link.set_mode(pers, pers.offboard_mode):
                texts = "; ".join(link.statustexts[-3:])
                raise VehicleError(f"{pers.mode_name(pers.offboard_mode)} was not applied within 6 s" +
                                   (f" ({texts})" if texts else ""))
            entered = True
            self.expected_mode = pers.offboard_mode
            if not link.armed and self._stop_reason is None:
                self.say("arming")
                ok_arm, why = await link.arm(True)
                if not ok_arm:
                    raise VehicleError(f"arming refused: {why}")
            if self._stop_reason is None:
                self._armed_in_task = link.armed  # a disarm before the task's first heartbeat is seen too
                self.task_started = True
                self.phase = Phase.ACTIVE
                self.say(f"flying task {self.cfg.task.kind}")
                await self._wait_end(None)
        finally:
            if entered:
                await self._leave()

    async def _wait_local(self, pred: Callable[[], bool], timeout: float) -> bool:
        """Wait on the local clock (before the vehicle clock exists), woken by every message."""
        assert self.link is not None
        deadline = self._local() + timeout
        loop = asyncio.get_running_loop()
        while not pred():
            rem = deadline - self._local()
            if rem <= 0:
                return False
            fut: asyncio.Future[None] = loop.create_future()
            self.link._waiters.append(fut)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(fut, rem)
        return True

    async def _wait_end(self, dry_duration: float | None) -> None:
        """Until the task ends, a failsafe, Ctrl-C, a yield, or ``--duration`` after the hover point."""
        assert self.link is not None
        link = self.link
        dur = self.cfg.task.duration
        t_dry = link.now()
        while not self._done.is_set():
            waiter = asyncio.ensure_future(self._done.wait())
            await asyncio.wait({waiter}, timeout=0.25 / max(self.state.clock.rate, 1e-3))
            waiter.cancel()
            if dry_duration is not None and link.now() - t_dry >= dry_duration:
                break
            reached = self._reached_at()
            if dur is not None and reached is not None and link.now() - reached >= dur:
                self.request_stop(f"duration {dur:g} s reached")

    def _reached_at(self) -> float | None:
        t = self.task
        if isinstance(t, HoverTask):
            return t.reach.reached_at
        if isinstance(t, StepTask):
            return None
        if isinstance(t, SlideTask) and t.hover is not None:
            return t.hover.reach.reached_at if t.phase == "goto" else None
        return None

    async def _leave(self) -> None:
        """Hand the vehicle back: PX4 Hold; ArduPilot BRAKE then LAND (or --exit-mode); never LOITER."""
        link, pers = self.link, self.personality
        assert link is not None and pers is not None
        if self.exit_kind == "yielded" or self._vehicle_disarmed:
            return
        self.phase = Phase.LEAVING
        for name in pers.exit_modes(self.opts.exit_mode):
            value = pers.mode_value(name)
            self.expected_mode = value
            ok = await link.set_mode(pers, value, timeout=8.0)
            if ok:
                self.say(f"vehicle in {name}")
            else:
                self.say(f"warning: {name} not confirmed by the heartbeat within 8 s")
            self._stop_sending()  # the autopilot flies now
            if name == "BRAKE" and len(pers.exit_modes(self.opts.exit_mode)) > 1:
                await link.sleep(2.0)
        self.phase = Phase.STOPPED

    async def _check_actuator_output(self, pers: Personality) -> None:
        link = self.link
        assert link is not None
        if pers.name == "ardupilot":
            raise VehicleError("--output actuator: ArduPilot has no torque/actuator setpoint over MAVLink; "
                               "use --output rates")
        await link.request_message(MSG_AUTOPILOT_VERSION)
        await link.wait_for(lambda: link.autopilot_version is not None, 2.0)
        v = link.autopilot_version
        if v is None:
            raise VehicleError("--output actuator needs PX4 <= 1.13, but the vehicle did not report its version "
                               "(AUTOPILOT_VERSION); use --output rates")
        sw = int(v.flight_sw_version)
        major, minor = (sw >> 24) & 0xFF, (sw >> 16) & 0xFF
        if (major, minor) >= (1, 14):
            raise VehicleError(f"--output actuator: PX4 {major}.{minor} silently drops SET_ACTUATOR_CONTROL_TARGET "
                               "(removed before v1.14; torque setpoints exist there only over ROS 2); "
                               "use --output rates")
        self.say(f"PX4 {major}.{minor}: actuator output accepted")

    async def _check_guid_options(self) -> None:
        link = self.link
        assert link is not None
        v = await link.get_param("GUID_OPTIONS")
        if v is None:
            raise VehicleError("GUID_OPTIONS could not be read from ArduPilot")
        iv = int(v)
        if iv & 8:
            return
        want = iv | 8
        if not self.opts.set_guid_options:
            raise VehicleError(
                f"ArduPilot GUID_OPTIONS = {iv}: bit 3 is clear, so SET_ATTITUDE_TARGET.thrust would be a climb "
                f"rate, not a thrust. Set it first: PARAM_SET GUID_OPTIONS {want} (MAVProxy: 'param set "
                f"GUID_OPTIONS {want}'), or pass --set-guid-options to let the app do it")
        if self.opts.dry_run:
            self.say(f"dry run: would set GUID_OPTIONS to {want}")
            return
        got = await link.set_param("GUID_OPTIONS", want, MAV_PARAM_TYPE_INT32)
        if got is None or int(got) != want:
            raise VehicleError(f"setting GUID_OPTIONS to {want} was not confirmed (vehicle says {got})")
        self.say(f"GUID_OPTIONS set to {want} (thrust as thrust)")

    def _position_loop(self) -> PositionLoop:
        # the body in force (a PARAM_SET may have come before the task); registered so later sets reach it
        loop = position_loop(self.cfg.task, self.cfg.airframe, self.params.desired, self.max_thrust,
                             self.opts.max_tilt)
        self._loops.append(loop)
        return loop

    def _make_task(self, home_z: float) -> Any:
        return make_task(self.cfg.task, self.cfg.airframe, self._position_loop(), home_z)
