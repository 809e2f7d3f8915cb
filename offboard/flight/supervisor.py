"""The flight supervisor of ``offboard fly``: one for every backend (:mod:`offboard.vehicle.backend`).

It owns the phases, each its own coroutine::

    connect  ─► the autopilot's heartbeat: PX4 or ArduPilot; the rate-loop replica for its rate loop
    prepare  ─► streams, output path checks and parameters, the estimate, home, the task; the control cycle
    engage   ─► stream setpoints (neutral on the ground, "hold here" in the air), enter the offboard mode, arm
    fly      ─► the task, until it ends, ``--duration`` after its hover point, Ctrl-C, a failsafe or a yield
    leave    ─► PX4 Hold; ArduPilot BRAKE then LAND (or ``--exit-mode``), confirmed by the heartbeat

and the safety around them: the control cycle (:class:`~offboard.flight.cycle.ControlCycle`) runs inside the
ATTITUDE sample's callback; a failsafe (stale or non-finite telemetry, no heartbeat for 3 s, the Euler guard
band, excessive tilt, a refused setpoint) stops commanding at once and leaves through the autopilot's hold; a
mode change by the pilot or a GCS, or a disarm during the task, makes the app yield (no more setpoints, no mode
command). The ATTITUDE silence is a deadline counted in the app's own running time with the socket's backlog
read first (:mod:`offboard.telemetry.deadline`). Where backends differ in safety they say so in their
capabilities (a backend that resends setpoints by itself is neutralised and left on every failsafe).

Exit codes: 0 done / Ctrl-C, 1 link error, 2 refused configuration, 3 failsafe, 4 yielded.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from offboard.config.fly import ZENOH_OUTPUTS, FlyConfig
from offboard.flight.assembly import CycleAssembly, yaw_step_limit
from offboard.flight.cycle import ControlCycle, Failsafe
from offboard.flight.inflight import InFlightParams
from offboard.flight.outcome import EXIT_CODES, RunEnd
from offboard.link.hints import DEFAULT_URL, no_heartbeat_hint
from offboard.output.adapters import ActuatorOutput, Setpoint
from offboard.output.px4_allocator import Px4Mix, Px4RotorGeometry, ca_param_names
from offboard.output.rates import rate_loop_warnings
from offboard.output.thrust import SetpointError, ThrustModel
from offboard.physics.idapbc import ControllerInputError, IdaPbcController
from offboard.physics.params import ParameterError
from offboard.records.log import RunStats
from offboard.records.record import CSV_SCHEMA_VERSION, CycleRecord
from offboard.records.result import result_line
from offboard.records.sinks import FlightRecorder
from offboard.tasks.factory import ground_refusal, make_task, position_loop
from offboard.tasks.hover import HoverTask
from offboard.telemetry.deadline import StalenessDeadline, pause_message, silence_message
from offboard.telemetry.state import (
    ATTITUDE,
    HEARTBEAT,
    POSITION,
    WRENCH,
    Attitude,
    LocalPosition,
    MotorReport,
    TelemetryState,
    ToolWrench,
)
from offboard.telemetry.truth import TruthListener
from offboard.telemetry.wrench import ObserverWrench
from offboard.vehicle.backend import ARRIVAL_STAMPED_LIMIT_S, VehicleBackend
from offboard.vehicle.check_rates import RateTap, StreamRates
from offboard.vehicle.link_budget import flight_streams
from offboard.vehicle.personality import Heartbeat, Personality, VehicleError, personality_from_heartbeat
from offboard.vehicle.px4_zenoh import ZENOH_STALE_S, Px4Zenoh

__all__ = ["EXIT_CODES", "FlightSupervisor", "Phase"]

EMULATED_SILENCE_FLOOR = 0.15  # s of local time, only when the vehicle clock runs > 1.5x faster than ours


@dataclass
class ArmWatch:
    """Disarm detection during the task: ``armed_in_task`` once armed was seen while the task flies (or at its
    start); ``disarmed`` once a disarm ended the task (the app then sends no mode command)."""

    armed_in_task: bool = False
    disarmed: bool = False


class Phase:
    """Phases of a run (strings, logged)."""

    CONNECTING = "connecting"
    PREPARING = "preparing"
    STREAMING = "streaming"
    ACTIVE = "active"
    LEAVING = "leaving"
    STOPPED = "stopped"


def refusals(cfg: FlyConfig, backend: VehicleBackend) -> list[str]:
    """What ``cfg`` asks that ``backend`` cannot do (empty: nothing); each says what to change."""
    caps, o, name = backend.capabilities, cfg.options, backend.capabilities.name
    out: list[str] = []
    if o.output == "actuator" and not caps.actuator_output:
        out.append(f"--output actuator is not available with --backend {name} (MAVSDK's actuator control is "
                   "SET_ACTUATOR_CONTROL_TARGET, dropped since PX4 1.14); use --output rates or --backend mavlink")
    if o.output in ZENOH_OUTPUTS and not caps.zenoh_outputs:
        out.append(f"--output {o.output} is not available with --backend {name} (the setpoints go to PX4 over its "
                   "Zenoh bridge, beside the app's own MAVLink link); use --backend mavlink")
    if o.wrench != "none" and not caps.wrench_inputs:
        out.append(f"--wrench {o.wrench} is not available with --backend {name} (the FT sensor's DEBUG_FLOAT_ARRAY "
                   "and the motor outputs are not read through MAVSDK); use --wrench none or --backend mavlink")
    if cfg.link.signing_key and not caps.signing:
        out.append(f"--signing-key is not available with --backend {name} (it can neither sign nor filter sources: "
                   "no MAVLink 2 signing, no binding to one autopilot); use --backend mavlink")
    if caps.tasks is not None and cfg.task.kind not in caps.tasks:
        out.append(f"--task {cfg.task.kind} is not available with --backend {name} "
                   f"({', '.join(sorted(caps.tasks))} are); use --backend mavlink")
    return out


class FlightSupervisor:
    """One flight of the reshaped quadrotor through ``backend`` (see the module docstring).

    Parameters
    ----------
    cfg : FlyConfig
        The validated configuration.
    backend : VehicleBackend
    out : text stream
        Where messages and the live status go (stderr by default). Local time is the backend's.
    watch_silence : bool
        Run the ATTITUDE deadline (a timer in local time). A replay of recorded traffic has no silence to watch.
    """

    def __init__(self, cfg: FlyConfig, backend: VehicleBackend, out: IO[str] | None = None,
                 watch_silence: bool = True) -> None:
        self.cfg = cfg
        self.opts = o = cfg.options
        self.backend = backend
        self.controller = IdaPbcController(cfg.airframe.vehicle_params(), cfg.desired)
        self.params = InFlightParams(self, cfg)
        self.parts = CycleAssembly(cfg)  # validates the mixer, motor lead and observer now
        periods = {ATTITUDE: 1.0 / o.rate_hz, POSITION: 1.0 / o.position_hz, HEARTBEAT: 1.0}
        if o.wrench == "sensor":
            periods[WRENCH] = 1.0 / self.sensor_hz
        floors = {POSITION: ARRIVAL_STAMPED_LIMIT_S} if backend.capabilities.stamps_position_on_arrival else {}
        self.state = TelemetryState(periods, floors)
        self.recorder = FlightRecorder(out or sys.stderr, o.status, o.rate_hz)
        self.phase = Phase.CONNECTING
        self.personality: Personality | None = None
        self.cycle: ControlCycle | None = None
        self.truth = TruthListener()
        self.sending = False  # setpoints leave the app only while True
        self.actuator_version_unknown = False  # PX4 reported 0.0.0 or nothing: --output actuator judged by its answer
        self.home_z: float | None = None
        self.expected_mode: int | None = None
        self.end = RunEnd()
        self._deadline = (StalenessDeadline(self._attitude_silent, drain=backend.drain,
                                            on_held_up=self.stats.app_held_up, on_pause=self._paused)
                          if watch_silence else None)
        self._pending_setpoint = False
        self._last_att_t = math.nan
        self._heartbeat_undated = False  # a heartbeat came before the vehicle clock existed
        self.arming = ArmWatch()
        self._exit_said = False  # "exit: ..." is said once: before the vehicle is handed back, or at the finish
        self.zenoh: Px4Zenoh | None = None  # --output torque|motors: PX4's Zenoh bridge (offboard.vehicle.px4_zenoh)
        self.stream_rates = StreamRates()  # achieved against requested rates in the first seconds (summary)

    @property
    def stats(self) -> RunStats:
        """The run's figures."""
        return self.recorder.stats

    @property
    def thrust_model(self) -> ThrustModel:
        return self.parts.thrust_model

    @property
    def max_thrust(self) -> float:
        return self.parts.max_thrust

    @property
    def exit_kind(self) -> str:
        return self.end.kind

    @property
    def stop_reason(self) -> str | None:
        return self.end.reason

    def make_cycle(self, pers: Personality) -> ControlCycle:
        """The control cycle for the autopilot ``pers`` (outputs, wrench source, limits of this flight)."""
        return self.parts.cycle(self.controller, pers, self.backend.capabilities.position_name)

    @property
    def sensor_hz(self) -> float:
        """Rate [Hz] of the FT sensor asked for (``--sensor-rate``, default min(loop rate, 100 Hz))."""
        o = self.opts
        return o.sensor_hz if o.sensor_hz is not None else min(o.rate_hz, 100.0)

    @property
    def task(self) -> Any:
        """The task (None before it is made)."""
        return self.cycle.task if self.cycle is not None else None

    @property
    def task_started(self) -> bool:
        return self.cycle is not None and self.cycle.task_started

    @property
    def last_record(self) -> CycleRecord | None:
        """The last control step's record."""
        return self.recorder.last

    # ------------------------------------------------------------------ messages and ending
    def say(self, text: str) -> None:
        """A message for the user (and the summary)."""
        self.recorder.say(text)

    def request_stop(self, reason: str = "interrupted (Ctrl-C)") -> None:
        """Ask the app to end the flight cleanly (Ctrl-C, end of task)."""
        self.end.set("interrupted" if reason.startswith("interrupted") else "ok", reason)

    def _stop_sending(self, thrust: float | None = None) -> None:
        """No more setpoints; a backend that resends by itself gets zero rates (and ``thrust``) to resend."""
        if self.sending:
            self.stats.extra["stopped_sending_wall"] = time.time()
            if self.backend.capabilities.resends_setpoints and not self.opts.dry_run:
                self.backend.neutralise(thrust)
        self.sending = False

    def _say_exit(self) -> None:
        """``exit: REASON``, once: the reason the run ends (then how the vehicle was left, then the result)."""
        if not self._exit_said:
            self._exit_said = True
            self.say(f"exit: {self.stop_reason or 'ended'}")

    def _end(self, kind: str, reason: str, message: str | None) -> None:
        if self.end.set(kind, reason) and message:
            self.say(message)

    def on_failsafe(self, reason: str) -> None:
        """Stop commanding at once; the supervisor then hands the vehicle to the autopilot's hold."""
        if not self.sending and self.phase not in (Phase.STREAMING, Phase.ACTIVE):
            return
        self._stop_sending()
        self._end("failsafe", f"failsafe: {reason}",
                  f"FAILSAFE: {reason}; stopped commanding, handing back to the autopilot's hold")

    def _yield(self, mode_name: str) -> None:
        self._stop_sending()
        self._end("yielded", f"yielded: mode changed to {mode_name} (pilot, GCS or autopilot failsafe)",
                  f"mode changed to {mode_name} by the pilot, a GCS or an autopilot failsafe: yielding at once, "
                  "no more setpoints")
        self.phase = Phase.STOPPED

    def _disarmed(self) -> None:
        """The vehicle was disarmed during the task (auto-disarm, the pilot, a GCS): stop at once, no mode command.

        Exit code 4 (yielded), except at the end of ``--task land``, where the autopilot's disarm after
        touch-down is the normal end."""
        self._stop_sending(0.0)
        if self.task is not None and self.task.name == "land":
            self._end("ok", "task land: landed (the autopilot disarmed)", None)
        else:
            self._end("yielded", "yielded: the vehicle was disarmed (autopilot auto-disarm, pilot or GCS)",
                      "the vehicle was disarmed by the autopilot, the pilot or a GCS during the task: "
                      "no more setpoints")
        self.arming.disarmed = True  # leave sends no mode command
        self.phase = Phase.STOPPED

    # ------------------------------------------------------------------ samples (SampleSink)
    def on_position(self, pos: LocalPosition, local: float) -> None:
        if not self.state.update_position(pos, local):
            self.on_failsafe(self.state.fault or "bad position")

    def on_wrench(self, w: ToolWrench, local: float) -> None:
        if not self.state.update_wrench(w, local) and self.opts.wrench == "sensor":
            self.on_failsafe(self.state.fault or "bad sensor reading")

    def on_motors(self, m: MotorReport) -> None:
        self.state.update_motors(m)

    def on_landed(self, landed: bool) -> None:
        self.state.landed = landed

    def on_home(self, z: float) -> None:
        if math.isfinite(z) and self.cycle is None:  # home is frozen once the task exists
            self.home_z = float(z)

    def on_heartbeat(self, hb: Heartbeat) -> None:
        t = self.backend.waits.now()
        if math.isnan(t):  # no vehicle clock yet (ArduPilot streams nothing until asked): dated at the first sample
            self._heartbeat_undated = True
        else:
            self.state.stamp(HEARTBEAT, t)
        if self.expected_mode is None or self.phase != Phase.ACTIVE:
            return
        if hb.custom_mode != self.expected_mode:
            assert self.personality is not None
            self._yield(self.personality.mode_name(hb.custom_mode))

    def on_armed(self, armed: bool) -> None:
        if self.phase == Phase.ACTIVE and self.task_started:
            if armed:
                self.arming.armed_in_task = True
            elif self.arming.armed_in_task:
                self._disarmed()

    def on_attitude(self, att: Attitude, local: float, arrival: float) -> None:
        """One ATTITUDE sample: the deadline is re-armed and, while setpoints stream, one control cycle runs."""
        if not self.state.update_attitude(att, local):
            self.on_failsafe(self.state.fault or "bad attitude")
            return
        if att.t <= self._last_att_t:
            return  # a duplicate, or overtaken on the link (older than the last one used): no cycle on old data
        if self.zenoh is not None and self.sending:
            fault = self.zenoh.fault(att.t, self.phase == Phase.ACTIVE)
            if fault is not None:
                self.on_failsafe(fault)
                return
        if self._heartbeat_undated and math.isinf(self.state.age(HEARTBEAT, att.t)):
            self.state.stamp(HEARTBEAT, att.t)
        self._heartbeat_undated = False
        self._last_att_t = att.t
        # The vehicle clock cannot be observed while the link is silent: the deadline extrapolates it at the
        # measured rate, but never fires sooner than the same span of local time. A vehicle emulated faster than
        # real time (clock rate > 1.5) shares the CPU and its clock stops when its process is descheduled, so
        # there the deadline gets a floor of EMULATED_SILENCE_FLOOR of local time; at 1x it is exactly the limit.
        lim = self.state.limit(ATTITUDE)
        rate = max(self.state.clock.rate, 1e-3)
        floor = max(EMULATED_SILENCE_FLOOR if rate > 1.5 else lim, self.opts.link_silence)
        if self._deadline is not None:
            self._deadline.arm(max(lim / rate, lim, floor))
        if self.phase not in (Phase.STREAMING, Phase.ACTIVE, Phase.LEAVING) or self.cycle is None:
            return
        if not self.sending and not self.opts.dry_run:
            return
        if self._pending_setpoint:
            self.stats.missed += 1
        self._pending_setpoint = True
        self.stats.cycle(att.t, local)
        try:
            self._control(self.cycle, att, arrival)
        except (ControllerInputError, SetpointError, ParameterError) as exc:
            self.on_failsafe(f"refused to compute a setpoint: {exc}")
        except Exception as exc:  # a bug must not leave the vehicle with a stale setpoint and no word
            self.on_failsafe(f"internal error in the control cycle: {exc!r}")

    def _paused(self, seconds: float) -> None:
        self.say(pause_message("ATTITUDE", seconds))

    def _attitude_silent(self, after_pause: bool) -> None:
        """No ATTITUDE for a staleness limit, the backlog read and the app's own pause allowed for."""
        if self.sending:
            self.on_failsafe(silence_message("ATTITUDE", self.state.limit(ATTITUDE), after_pause))

    # ------------------------------------------------------------------ the control cycle
    def _control(self, cycle: ControlCycle, att: Attitude, arrival: float) -> None:
        res = cycle.step(att, self.state)
        self.stats.max_tilt = cycle.max_tilt_seen
        notes = cycle.wrench.notes
        while notes:
            self.say(notes.pop(0))
        if isinstance(res, Failsafe):
            self.on_failsafe(res.reason)
            return
        if isinstance(res, Setpoint):  # neutral, on the ground before arming
            if self.sending:
                self.stats.neutral += 1
            self._send(res, arrival)
            return
        self._send(Setpoint(cycle.output.kind, res.t, res.setpoint, res.saturated), arrival, res)
        res.param_set = self.params.first_step(res.t)
        self.recorder.record(res, cycle.task, self.truth.position)
        if res.done and self.stop_reason is None:
            name = cycle.task.name if cycle.task else ""
            if res.reason.startswith("timeout"):  # a phase timed out (vehicle time): exit code 3, what was not met
                self._end("timeout", f"task {name}: {res.reason}", f"task {name}: {res.reason}")
            elif res.reason.startswith("abort"):  # the task held at a bound of its own: not done, exit code 3
                self._end("aborted", f"task {name}: {res.reason}", f"task {res.reason}")
            else:
                self.request_stop(f"task {name}: {res.reason}")
        if self.recorder.live:  # the status line (a terminal only): the mode's name is looked up for it alone
            self.recorder.status(res.t, self._mode_name(), self.phase)

    def _send(self, sp: Setpoint, arrival: float, rec: CycleRecord | None = None) -> None:
        if self.sending and not self.opts.dry_run:
            self.backend.send(sp)
            self.stats.sent += 1
        self._pending_setpoint = False
        lat = (time.perf_counter() - arrival) * 1e3
        if rec is not None:
            rec.latency_ms = lat
        self.stats.latencies_ms.append(lat)

    def _mode_name(self) -> str:
        hb = self.backend.heartbeat
        return self.personality.mode_name(hb.custom_mode) if hb is not None and self.personality else "-"

    # ------------------------------------------------------------------ run
    async def run(self) -> int:
        """Fly; returns the process exit code (0 ok / interrupted, 2 refused, 3 failsafe, 4 yielded, 1 error)."""
        o = self.opts
        why = refusals(self.cfg, self.backend)
        if why:
            for w in why[1:]:  # the first is the exit line's reason
                self.say(f"refused: {w}")
            self.end.set("refused", f"refused: {why[0]}")
            return self._finish(opened=False)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        suffix = "" if self.backend.capabilities.name == "mavlink" else f"-{self.backend.capabilities.name}"
        try:
            if o.output in ZENOH_OUTPUTS:  # the router first: a PX4 retrying every 5 s finds it as early as it can
                self.zenoh = Px4Zenoh(o.output, o.zenoh, o.zenoh_mode, max(ZENOH_STALE_S, self.state.limit(ATTITUDE)),
                                      o.link_silence)
                await self.zenoh.start()
            await self.backend.open(RateTap(self, self.stream_rates, lambda: self.backend.waits.now()))
            if o.truth:
                await self.truth.open(o.truth, self.cfg.link.sysid, self.cfg.link.compid)
            await self._connect()
            # the CSV once a vehicle answered (named as the .tlog, opened with the link): nothing heard, no CSV
            self.recorder.open_csv(Path(o.log_dir) / f"flight-{stamp}{suffix}.csv")
            await self._prepare()
            await self._engage_and_fly()
        except VehicleError as exc:  # said once, by the exit line
            self.end.refuse(f"refused: {exc}")
        except (OSError, ConnectionError) as exc:
            self.end.error(f"link error: {exc}")
        except Exception as exc:  # an error we did not foresee: a clean exit with its words, never a traceback
            if self.end.reason is not None:
                self.say(f"error: {exc!r}")
            self.end.error(f"error: {exc!r}", keep_reason=True)
        finally:
            self._stop_sending()  # a backend that resends by itself is neutralised on every path
            if self._deadline is not None:
                self._deadline.cancel()
            if self.zenoh is not None:
                await self.zenoh.close()
        return self._finish(opened=True)

    def _finish(self, opened: bool) -> int:
        o = self.opts
        self.stats.exit_reason = self.stop_reason or "ended"
        self.recorder.end_status(opened)
        self._say_exit()
        extra = self.stats.extra
        extra["backend"] = self.backend.capabilities.name
        extra["csv_schema"] = CSV_SCHEMA_VERSION
        extra["autopilot"] = self.personality.name if self.personality else None
        extra["clock_rate"] = self.state.clock.rate
        if self.state.reordered:
            extra["telemetry_reordered"] = dict(self.state.reordered)
        extra["stream_rates"] = self.stream_rates.summary()
        extra["autopilot_accuracy"] = getattr(self.backend, "accuracy", None)  # the estimator's own report, if sent
        extra["params_final"] = {n: self.params.table.value(n) for n in self.params.table.names}
        if self.cycle is not None:
            self.recorder.task_figures(self.cycle.task)
            w = self.cycle.wrench
            if isinstance(w, ObserverWrench):
                self.recorder.observer_figures(w, o.observer_bandwidth,
                                               o.observer_bandwidth_torque or o.observer_bandwidth)
            out = self.cycle.output
            if isinstance(out, ActuatorOutput) and out.lead_clamped:
                extra["motor_lead_clamped"] = out.lead_clamped
        extra.update(self.backend.summary())
        if self.zenoh is not None:
            extra["zenoh"] = self.zenoh.summary()
        if opened:
            self.backend.close()
            if self.personality is None:  # no autopilot heard: no .tlog of the app's own heartbeats left behind
                tlog = extra.get("tlog")
                if tlog:
                    Path(tlog).unlink(missing_ok=True)
                    extra["tlog"] = None
        self.recorder.close()
        self.truth.close()
        if o.summary_json:
            self.stats.write_json(o.summary_json)
        self.say(result_line(self.end.kind, self.end.code, self.stats.summary(), o.summary_json))
        return self.end.code

    # ------------------------------------------------------------------ phases
    async def _connect(self) -> None:
        """The autopilot: PX4 or ArduPilot, and the rate-loop replica for its rate loop."""
        self.phase = Phase.CONNECTING
        url = self.cfg.link.url
        self.say(f"waiting for the autopilot's heartbeat on {url}"
                 + (" (no --connect given: the default, PX4 SITL's offboard port)" if url == DEFAULT_URL else ""))
        try:
            hb = await self.backend.connect()
        except VehicleError as exc:
            if self.backend.heartbeat is not None:  # heard, but refused (two autopilots, another system)
                raise
            raise ConnectionError(f"{exc}. {no_heartbeat_hint(self.cfg.link.url)}") from None
        self.personality = pers = personality_from_heartbeat(hb.autopilot, self.opts.autopilot)
        self.say(f"connected to {pers.name} (system {hb.sysid}, component {hb.compid}) in "
                 f"{pers.mode_name(hb.custom_mode)}, {'armed' if hb.armed else 'disarmed'} "
                 f"(backend {self.backend.capabilities.name})")

    async def _prepare(self) -> None:
        """Streams, output path and parameters, warnings, the estimate, home, the task and the control cycle."""
        o, pers, backend = self.opts, self.personality, self.backend
        assert pers is not None
        self.phase = Phase.PREPARING
        streams = flight_streams(self.cfg)  # the link budget's list (offboard.vehicle.link_budget)
        for warning in await backend.request_streams(streams, pers):
            self.say(warning)
        self.stream_rates.expect(streams, backend.waits.now())
        if o.output == "actuator":
            await self._check_actuator_output(pers)
        if o.output in ZENOH_OUTPUTS:
            await self._open_px4_zenoh(pers)
        if pers.name == "ardupilot":
            await self._check_guid_options()
        if o.thrust_source == "autopilot":
            hover = await backend.get_param(pers.hover_param)
            if hover is None:
                raise VehicleError(f"{pers.hover_param} could not be read; use --thrust-source vehicle")
            self.parts.use_hover_thrust(hover)
            self.say(f"thrust model from {pers.hover_param} = {hover:.3f}: {self.thrust_model.max_thrust:.2f} N/rotor")
        for wng in rate_loop_warnings(self.params.table.desired, self.cfg.airframe.rate_rise_times(pers.name)):
            self.say(f"warning: {wng.message}")
        state = self.state
        ok = await backend.waits.wait_for(lambda: self.stop_reason is not None or (
            state.position is not None and state.attitude is not None
            and not state.is_stale(POSITION, backend.waits.now())), 90.0)
        if self.stop_reason is not None:  # Ctrl-C while preparing: nothing was commanded
            return
        if not ok:
            raise VehicleError("no local position from the vehicle within 90 s (ArduPilot: no EKF origin yet? "
                               "PX4: no estimate?)")
        if o.wrench == "sensor" and not await backend.waits.wait_for(lambda: state.wrench is not None, 5.0):
            raise VehicleError("--wrench sensor: no DEBUG_FLOAT_ARRAY named FT_SENSOR from the vehicle")
        if o.wrench == "observer" and o.output == "rates" and \
                not await backend.waits.wait_for(lambda: state.motors is not None, 5.0):
            raise VehicleError("--wrench observer: the vehicle reports no motor outputs (PX4 ACTUATOR_OUTPUT_STATUS, "
                               "ArduPilot SERVO_OUTPUT_RAW); use --output actuator or --wrench sensor/none")
        await backend.waits.wait_for(lambda: state.landed is not None, 2.0)
        pos = state.position
        assert pos is not None
        if self.home_z is None:
            self.home_z = pos.position[2] if self.on_ground else 0.0
        why = ground_refusal(self.cfg.task.kind, self.on_ground)
        if why is not None:
            raise VehicleError(why)
        self.cycle = self.make_cycle(pers)
        yaw_limit = yaw_step_limit(self.cfg)
        self.cycle.task = make_task(self.cfg.task, self.cfg.airframe, self.new_position_loop(), self.home_z, yaw_limit)
        if self.cfg.task.kind == "verify" and yaw_limit is not None and yaw_limit < self.cfg.task.verify.amplitude[2]:
            self.say(f"verify: yaw steps of {yaw_limit:.3f} rad, not {self.cfg.task.verify.amplitude[2]:g}: the "
                     "rotors' yaw authority at hover (a clipped step onset would read as another body)")

    @property
    def on_ground(self) -> bool:
        """The vehicle is on the ground: as the autopilot reports it, else by its armed state."""
        landed = self.state.landed
        return bool(landed) if landed is not None else not self.backend.armed

    async def _engage_and_fly(self) -> None:
        """Stream, enter the offboard mode, arm, fly the task; leave on every path once the mode was entered."""
        o, backend, cycle, pers = self.opts, self.backend, self.cycle, self.personality
        if cycle is None or pers is None:  # stopped while preparing
            return
        if o.dry_run:
            self.say("dry run: computing setpoints without sending anything")
            self.phase = Phase.ACTIVE
            cycle.start_task()
            dur = self.cfg.task.duration or 10.0
            await self._wait_end(dur)
            self.end.set("ok", f"dry run ended after {dur:g} s")
            return
        if not backend.armed and not o.arm:
            raise VehicleError("the vehicle is disarmed: pass --arm to let the app arm it")
        if self.stop_reason is not None:  # Ctrl-C while preparing: nothing was commanded yet
            return
        self.phase = Phase.STREAMING
        self.sending = True
        pos, att = self.state.position, self.state.attitude
        assert pos is not None
        if not self.on_ground:  # in the air: stream "hold here" until the mode is ours, then start the task fresh
            cycle.pre_task = HoverTask(self.new_position_loop(), self.home_z or 0.0, self.cfg.task.altitude,
                                       pos.position, att.euler[2] if att else None)
        await backend.waits.sleep(1.2)
        if not self.sending or self.stop_reason is not None:
            self._stop_sending()
            return
        self.say(f"entering {pers.mode_name(pers.offboard_mode)}")
        # a backend that resends setpoints by itself may be in the mode even when the confirmation fails: leave
        entered = backend.capabilities.resends_setpoints
        try:
            try:
                self.expected_mode = await backend.enter_offboard(pers)
            except VehicleError as exc:
                raise VehicleError(f"{exc}{self._actuator_hint()}") from None
            entered = True
            self.stats.extra["offboard_mode"] = pers.mode_name(self.expected_mode)
            if not backend.armed and self.stop_reason is None:
                self.say("arming")
                ok_arm, why = await backend.arm()
                if not ok_arm:
                    raise VehicleError(f"arming refused: {why}{self._actuator_hint()}")
            if self.stop_reason is None:
                self.arming.armed_in_task = backend.armed  # a disarm before the task's next heartbeat is seen too
                cycle.start_task()
                self.phase = Phase.ACTIVE
                self.say(f"flying task {self.cfg.task.kind}")
                self._stop_unused_streams()
                if self.zenoh is not None:
                    await self._check_bypassed(self.zenoh)
                await self._wait_end(None)
        finally:
            if entered:
                self._say_exit()
                await self._leave()

    def _stop_unused_streams(self) -> None:
        """As the task starts (never in a dry run, which sends nothing): the autopilot's streams on this link that
        nothing reads are stopped, by a backend that can (the MAVLink one:
        :meth:`~offboard.vehicle.mavlink_backend.MavlinkBackend.stop_unused_streams`; by then the streaming and
        arming have heard every default stream many times). The flight's telemetry is then the requested streams
        and what the receive path reads."""
        said = self.backend.stop_unused_streams()
        if said:
            self.say(said)

    async def _wait_end(self, dry_duration: float | None) -> None:
        """Until the task ends, a failsafe, Ctrl-C, a yield, or ``--duration`` after the hover point (vehicle
        time); ``dry_duration`` [s] ends a dry run."""
        backend = self.backend
        dur = self.cfg.task.duration
        dry = backend.waits.deadline(dry_duration) if dry_duration is not None else None
        done = self.end.done

        def duration_reached() -> bool:
            reached = self.task.reached_at if self.task is not None else None
            return dur is not None and reached is not None and backend.waits.now() - reached >= dur

        def over() -> bool:
            return done.is_set() or duration_reached() or (dry is not None and dry.expired)

        # Judged at every message (wait_for re-checks its predicate at each): the run ends at the first sample at
        # or past the limit, whatever the load, not at the end of whichever 0.25 s window it falls in.
        while not done.is_set():
            await backend.waits.wait_for(over, 0.25)
            if dry is not None and dry.expired:
                break
            if not done.is_set() and duration_reached():
                self.request_stop(f"duration {dur:g} s reached")

    async def _leave(self) -> None:
        """Hand the vehicle back: PX4 Hold; ArduPilot BRAKE then LAND (or --exit-mode); never LOITER."""
        pers, backend = self.personality, self.backend
        assert pers is not None
        if self.exit_kind == "yielded" or self.arming.disarmed:
            if self.arming.disarmed and backend.capabilities.resends_setpoints:
                await backend.stop_resend()  # a re-arm must not meet a live offboard stream
            return
        if backend.capabilities.resends_setpoints:
            self.sending = False  # the backend keeps the last setpoint alive until the mode changes
        self.phase = Phase.LEAVING
        names = pers.exit_modes(self.opts.exit_mode)
        for i, name in enumerate(names):
            value = pers.mode_value(name)
            self.expected_mode = value
            ok = await backend.set_mode(pers, value, 8.0, leaving=i == 0)
            self.say(f"vehicle in {name}" if ok else f"warning: {name} not confirmed by the heartbeat within 8 s")
            self._stop_sending()  # the autopilot flies now
            if name == "BRAKE" and i + 1 < len(names):
                await backend.waits.sleep(2.0)
        self.phase = Phase.STOPPED

    # ------------------------------------------------------------------ preparation checks
    def _actuator_hint(self) -> str:
        """What a refusal means when actuator setpoints went to a PX4 of unknown version ("" otherwise)."""
        if not (self.actuator_version_unknown and self.opts.output == "actuator"):
            return ""
        return ("; the vehicle did not take the SET_ACTUATOR_CONTROL_TARGET stream as an offboard signal: this PX4 "
                "is >= 1.14 (its version is unknown), which ignores that message; use --output rates")

    async def _check_actuator_output(self, pers: Personality) -> None:
        if pers.name == "ardupilot":
            raise VehicleError("--output actuator: ArduPilot has no torque/actuator setpoint over MAVLink; "
                               "use --output rates")
        sw = await self.backend.flight_sw_version()
        major, minor = ((sw >> 24) & 0xFF, (sw >> 16) & 0xFF) if sw is not None else (0, 0)
        if sw is None or (major, minor) == (0, 0):  # PX4 built from a tree without git tags says 0.0.0: unknown
            self.actuator_version_unknown = True
            said = "did not report its version" if sw is None else "reports firmware 0.0.0 (a build without git tags)"
            self.say(f"warning: PX4 {said}: its version is unknown, so whether it obeys SET_ACTUATOR_CONTROL_TARGET "
                     "(PX4 <= 1.13) is judged from its answer: PX4 >= 1.14 ignores the message and then refuses "
                     "OFFBOARD")
            return
        major, minor = (sw >> 24) & 0xFF, (sw >> 16) & 0xFF
        if (major, minor) >= (1, 14):
            raise VehicleError(f"--output actuator: PX4 {major}.{minor} silently drops SET_ACTUATOR_CONTROL_TARGET "
                               "(removed before v1.14; torque setpoints exist there only over ROS 2); "
                               "use --output rates")
        self.say(f"PX4 {major}.{minor}: actuator output accepted")

    async def _open_px4_zenoh(self, pers: Personality) -> None:
        """``--output torque|motors``: PX4's allocator from its CA_ROTOR* parameters, then its Zenoh bridge."""
        o, backend = self.opts, self.backend
        if pers.name != "px4":
            raise VehicleError(f"--output {o.output}: ArduPilot has no thrust/torque or motor input for a companion "
                               "(and no Zenoh bridge); use --output rates")
        params = {n: await backend.get_param(n) for n in ca_param_names()}
        try:
            geometry = Px4RotorGeometry.from_params(params)
            af = self.cfg.airframe
            self.parts.px4_mix = mix = Px4Mix(geometry, af.rotor_positions, af.rotor_spin)
        except ParameterError as exc:
            raise VehicleError(f"--output {o.output}: {exc}") from None
        self.say(f"PX4 allocator: CA_ROTOR0..3 -> the vehicle file's rotors {[i + 1 for i in mix.order]} "
                 f"(PX4 order {list(mix.order)})")
        z = self.zenoh
        assert z is not None  # started in run(), before the autopilot was known
        await z.open(backend.waits.wait_for, self.say, o.zenoh_timeout)
        backend.attach_output(o.output, z.send)

    async def _check_bypassed(self, z: Px4Zenoh) -> None:
        """Say whether PX4's vehicle_control_mode shows its rate controller bypassed (the allocator takes ours)."""
        ok = await self.backend.waits.wait_for(lambda: bool(z.bypassed()), 2.0)
        if ok:
            alloc = "on" if z.kind == "torque" else "off: the motors take the app allocation"
            self.say(f"PX4: offboard, rate and attitude controllers off, allocator {alloc} (vehicle_control_mode)")
        elif z.control_mode is not None:
            self.say("warning: PX4's vehicle_control_mode does not show its rate controller bypassed: "
                     f"{ {k: v for k, v in z.control_mode.items() if k.startswith('flag_control')} }")

    async def _check_guid_options(self) -> None:
        v = await self.backend.get_param("GUID_OPTIONS")
        if v is None:
            raise VehicleError("GUID_OPTIONS could not be read from ArduPilot")
        iv = int(v)
        if iv & 8:
            return
        want = iv | 8
        if not self.opts.set_guid_options:
            raise VehicleError(
                f"ArduPilot GUID_OPTIONS = {iv}: bit 3 is clear, so the thrust of the attitude setpoint would be a "
                f"climb rate, not a thrust. Set it first: PARAM_SET GUID_OPTIONS {want} (MAVProxy: 'param set "
                f"GUID_OPTIONS {want}'), or pass --set-guid-options to let the app do it")
        if self.opts.dry_run:
            self.say(f"dry run: would set GUID_OPTIONS to {want}")
            return
        got = await self.backend.set_param("GUID_OPTIONS", want, integer=True)
        if got is None or int(got) != want:
            raise VehicleError(f"setting GUID_OPTIONS to {want} was not confirmed (vehicle says {got})")
        self.say(f"GUID_OPTIONS set to {want} (thrust as thrust)")

    def new_position_loop(self) -> Any:
        """A position loop for a task, with the desired body in force; later PARAM_SETs reach it too."""
        # the body in force (a PARAM_SET may have come before the task); registered so later sets reach it
        return self.params.register(position_loop(self.cfg.task, self.cfg.airframe, self.params.table.desired,
                                                  self.max_thrust, self.opts.max_tilt))
