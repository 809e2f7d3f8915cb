"""``offboard fly --backend mavsdk``: the same flight through MAVSDK-Python 4.x (telemetry, offboard, action, param).

For users who already run MAVSDK on the companion computer. The control law, the outer loops, the rate and thrust
conversion, the logs and the summary are the app's (:mod:`offboard.tasks`, :mod:`offboard.physics`,
:mod:`offboard.setpoints`, :mod:`offboard.records.log`); only the vehicle side differs:

* **Link**: MAVSDK's own connection (``add_any_connection`` with the ``--connect`` URL; MAVSDK's URL syntax is
  ours), the app's ids from the link file. MAVSDK sends its own heartbeats.
* **Telemetry** through the telemetry plugin: ATTITUDE arrives as two callbacks of MAVSDK, ``attitude_euler``
  (degrees, with ``timestamp_us`` = ATTITUDE.time_boot_ms) and then ``attitude_angular_velocity_body`` (rad/s, no
  timestamp), queued in that order for every ATTITUDE (MAVSDK ``TelemetryImpl::process_attitude``); the control
  cycle runs at the second, paired with the first. ``position_velocity_ned`` (LOCAL_POSITION_NED) carries no
  timestamp: it is stamped with the vehicle clock at arrival (extrapolated from the ATTITUDE stamps). Rates are
  requested with ``set_rate_attitude_euler`` (the loop rate) and ``set_rate_position_velocity_ned``. The HEARTBEAT
  (the exact custom_mode, for confirming modes and yielding) comes through MAVSDK's ``mavlink_direct`` plugin.
* **Setpoints**: ``offboard.set_attitude_rate(AttitudeRate(roll_deg_s, pitch_deg_s, yaw_deg_s, thrust))`` —
  **degrees per second** (MAVSDK converts them back to rad/s in SET_ATTITUDE_TARGET type_mask 128), thrust 0..1.
  MAVSDK sends each setpoint at once and resends the last one every 50 ms of wall time while no newer one comes
  (``OffboardImpl``: 20 Hz ``call_every``, rescheduled by each new setpoint). A stopped app therefore does *not*
  trip the autopilot's offboard-loss failsafe: every failsafe of this backend leaves the mode itself.
* **Modes**: ``offboard.start()`` (MAVSDK's Offboard: PX4 OFFBOARD, ArduPilot GUIDED), after 1.2 s of vehicle time
  of neutral setpoints, confirmed from the heartbeat; ``action.arm()`` only with ``--arm``. Leaving: PX4
  ``offboard.stop()`` (stops MAVSDK's resend and commands Hold); ArduPilot BRAKE then LAND (or ``--exit-mode``)
  by our own COMMAND_LONG DO_SET_MODE through ``mavlink_direct.send_command`` — on MAVSDK's link, so it works on a
  serial port too (no second connection) — confirmed from the heartbeat and resent. MAVSDK's Hold is never used on
  ArduPilot (older MAVSDK maps it to LOITER, which with no RC follows a low throttle stick down). MAVSDK stops its
  resend by itself once the heartbeat no longer shows its Offboard mode (more than 3 s after ``start``), and
  ArduPilot ignores SET_ATTITUDE_TARGET outside GUIDED / GUIDED_NOGPS.
* **Safety** as the main backend: no NaN/Inf setpoint is passed to MAVSDK; stale ATTITUDE (a deadline on the
  vehicle clock), stale position (stamped at arrival, see above), no heartbeat for 3 s, the Euler guard band or a
  tilt beyond 1.5 × --max-tilt stop the commanding and leave; a mode change by the pilot or a GCS makes the app
  yield (no more setpoints, and MAVSDK's resend ends by itself, see above).
* **Not supported** (refused before anything is sent, exit code 2): ``--output actuator`` (MAVSDK's actuator
  control is SET_ACTUATOR_CONTROL_TARGET, gone since PX4 1.14), ``--wrench sensor|observer`` and ``--task slide``
  (the FT sensor's DEBUG_FLOAT_ARRAY and the motor outputs are not part of this backend), ``--task identify``.
* **Logs**: the CSV and the summary as the main backend. **No .tlog**: MAVSDK owns the connection and exposes no
  raw traffic on it (raw bytes only with a ``raw://`` connection fed by the caller); the summary says so.
* **Latency** is measured from MAVSDK's euler callback (on its callback thread, after MAVSDK has decoded the
  ATTITUDE) to the return of ``set_attitude_rate`` (the message queued for sending); the time MAVSDK takes from
  the datagram to the callback is not visible from Python. The summary adds ``attitude_gap_ms_max`` (the largest
  gap between two ATTITUDE deliveries: in the loop, in vehicle time, and between MAVSDK's own callbacks) and
  ``attitude_gaps_over_1_5_periods`` (samples that never arrived), since a delivery stall of MAVSDK's threads
  longer than the staleness limit ends the flight in the failsafe exactly as a link stall would. MAVSDK does not
  queue what arrives while its callback thread is held up (it logs "Dropping subscription callbacks …: a
  subscriber is not keeping up"): measured against the emulator at 2x, a 100 ms stall of
  that thread lost 44 ms of ATTITUDE samples, 250 ms lost 344 ms (stale-ATTITUDE failsafe, Hold). The main
  backend reads the socket itself (1 MiB receive buffer) and loses nothing to a stall of the app.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from offboard.config.fly import FlyConfig
from offboard.flight.cycle import pre_checks, rates_setpoint, record_figures, task_step
from offboard.link.mavlink import MavlinkConnection, open_mavlink
from offboard.output.rates import PiRateSetpoint, RateSetpointModel, rate_loop_warnings
from offboard.output.thrust import SetpointError, ThrustModel
from offboard.physics.idapbc import ControllerInputError, IdaPbcController
from offboard.physics.params import ParameterError
from offboard.records.log import RunStats, StepLog, status_line
from offboard.tasks.base import TaskInput, TaskOutput
from offboard.tasks.factory import make_task, position_loop
from offboard.tasks.hover import HoverTask
from offboard.tasks.land import LandTask
from offboard.tasks.position_loop import PositionLoop
from offboard.tasks.step import StepTask
from offboard.telemetry.deadline import StalenessDeadline, pause_message, silence_message
from offboard.telemetry.state import (
    ATTITUDE,
    HEARTBEAT,
    POSITION,
    Attitude,
    LocalPosition,
    TelemetryState,
    truth_position,
)
from offboard.vehicle.personality import Heartbeat, Personality, VehicleError, personality_from_heartbeat
from offboard.vehicle.protocol import MAV_CMD_DO_SET_MODE

__all__ = [
    "MAVSDK_INSTALL_HINT",
    "MavsdkFlyApp",
    "attitude_rate_deg",
    "euler_rad",
    "mavsdk_available",
    "refusals",
]

MAVSDK_INSTALL_HINT = "pip install 'idapbc-offboard[mavsdk]'"
EXIT_CODES = {"ok": 0, "refused": 2, "failsafe": 3, "yielded": 4, "interrupted": 0, "error": 1}
MAV_COMP_ID_AUTOPILOT1 = 1
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
EMULATED_SILENCE_FLOOR = 0.15  # s of local time, only when the vehicle clock runs > 1.5x faster than ours
# custom_mode values MAVSDK's offboard.start() can give (its FlightMode::Offboard): PX4 OFFBOARD, ArduPilot GUIDED
# (MAVSDK 4.1); GUIDED_NOGPS accepted too, should a MAVSDK map to it.
_ARDUPILOT_OFFBOARD = (4, 20)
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


def refusals(cfg: FlyConfig) -> list[str]:
    """What this configuration asks that the MAVSDK backend cannot do (empty: nothing); each says what to change."""
    o = cfg.options
    out: list[str] = []
    if o.output != "rates":
        out.append("--output actuator is not available with --backend mavsdk (MAVSDK's actuator control is "
                   "SET_ACTUATOR_CONTROL_TARGET, dropped since PX4 1.14); use --output rates or --backend mavlink")
    if o.wrench != "none":
        out.append(f"--wrench {o.wrench} is not available with --backend mavsdk (the FT sensor's DEBUG_FLOAT_ARRAY "
                   "and the motor outputs are not read through MAVSDK); use --wrench none or --backend mavlink")
    if cfg.task.kind not in ("hover", "land", "step"):
        out.append(f"--task {cfg.task.kind} is not available with --backend mavsdk (hover, land and step are); "
                   "use --backend mavlink")
    return out


def euler_rad(roll_deg: float, pitch_deg: float, yaw_deg: float) -> tuple[float, float, float]:
    """MAVSDK's EulerAngle [deg] as ZYX Euler angles (φ, θ, ψ) [rad]."""
    return (math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg))


def attitude_rate_deg(rates_body_frd: tuple[float, float, float], thrust: float) -> tuple[float, float, float, float]:
    """A body-rate setpoint (p, q, r) [rad/s] body FRD and normalised thrust as MAVSDK's AttitudeRate fields.

    Returns
    -------
    (roll_deg_s, pitch_deg_s, yaw_deg_s, thrust_value)
        Rates in deg/s (MAVSDK's unit), thrust unchanged in [0, 1].

    Raises
    ------
    SetpointError
        A non-finite value, or a thrust outside [0, 1] (nothing must be sent then).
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


class MavsdkFlyApp:
    """One flight through MAVSDK (see the module docstring); the contract of :class:`offboard.flight.app.FlyApp`.

    Parameters
    ----------
    cfg : FlyConfig
        The validated configuration (``options.backend == "mavsdk"``).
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
        self.thrust_model = ThrustModel.from_airframe(af)
        self.max_thrust = self.opts.max_thrust_fraction * self.thrust_model.total_max
        self.rate_model: PiRateSetpoint | None = None
        self.state = TelemetryState({ATTITUDE: 1.0 / self.opts.rate_hz, POSITION: 1.0 / self.opts.position_hz,
                                     HEARTBEAT: 1.0})
        self.stats = RunStats()
        self.phase = "connecting"
        self.personality: Personality | None = None
        self.heartbeat: Heartbeat | None = None
        self.armed: bool | None = None
        self.landed: bool | None = None
        self.home_z: float | None = None
        self.task: HoverTask | LandTask | StepTask | None = None
        self.task_started = False
        self.pre_task: HoverTask | None = None
        self.sending = False
        self.expected_mode: int | None = None
        self.truth: tuple[float, float, float] | None = None
        self.truth_conn: MavlinkConnection | None = None
        self.exit_kind = "ok"
        self.csv: StepLog | None = None
        self.statustexts: list[str] = []
        self._stop_reason: str | None = None
        self._done = asyncio.Event()
        self._waiters: list[asyncio.Future[None]] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._euler: tuple[float, tuple[float, float, float], float] | None = None  # (t [s], rad, perf_counter)
        self._last_att_t = math.nan
        self._hb_local = math.nan  # local time [s] of the newest autopilot heartbeat
        self._last_att_local = self._last_att_perf = math.nan
        self._skipped = 0  # ATTITUDE samples that never reached the app (vehicle-time gaps > 1.5 periods)
        self._cb_gap = 0.0  # largest gap [s] between two attitude_euler callbacks on MAVSDK's thread
        self._gap = (0.0, 0.0)  # largest local gap [s] between two ATTITUDE deliveries, and its vehicle-time gap
        self._att_deadline = StalenessDeadline(self._attitude_silent, on_held_up=self.stats.app_held_up,
                                               on_pause=self._paused)
        self._status_t = 0.0
        self._last_out: TaskOutput | None = None
        self._last_latency = math.nan
        self._last_h = math.nan
        self._last_err = math.nan
        self._sysid = cfg.link.target_system
        # MAVSDK objects (created in run())
        self._mavsdk: Any = None
        self._system: Any = None
        self._telemetry: Any = None
        self._offboard: Any = None
        self._action: Any = None
        self._param: Any = None
        self._direct: Any = None
        self._AttitudeRate: Any = None
        self._last_thrust = 0.0  # normalised thrust of the last setpoint handed to MAVSDK
        self._disarmed_in_task = False
        self._MavlinkMessage: Any = None

    # ------------------------------------------------------------------ messages and ending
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
        self._wake()

    def _neutralise(self, thrust: float | None = None) -> None:
        """Replace the setpoint MAVSDK keeps resending at 20 Hz by zero body rates and ``thrust`` (default: the
        last one sent), so that until the mode has changed the vehicle is not flown on a stale command."""
        if self._offboard is None or self._AttitudeRate is None or self.opts.dry_run or self.stats.sent == 0:
            return
        th = self._last_thrust if thrust is None else thrust
        with contextlib.suppress(Exception):  # best effort: the mode change follows in any case
            self._offboard.set_attitude_rate(self._AttitudeRate(0.0, 0.0, 0.0, th))

    def _failsafe(self, reason: str) -> None:
        """Stop commanding at once; the supervisor then leaves the offboard mode (MAVSDK would resend otherwise)."""
        if not self.sending and self.phase not in ("streaming", "active"):
            return
        if self.sending:
            self._neutralise()
        self.sending = False
        if self._stop_reason is None:
            self._stop_reason = f"failsafe: {reason}"
            self.exit_kind = "failsafe"
            self.say(f"FAILSAFE: {reason}; stopped commanding, handing back to the autopilot's hold")
        self._done.set()
        self._wake()

    def _on_armed(self, armed: bool) -> None:
        """The armed flag; a disarm during the task (auto-disarm, pilot, GCS) stops the app at once (exit 4)."""
        was, self.armed = self.armed, armed
        if was and not armed and self.phase == "active" and self.task_started:
            if self.sending:
                self._neutralise(0.0)
            self.sending = False
            if self._stop_reason is None:
                self._stop_reason = "yielded: the vehicle was disarmed (autopilot auto-disarm, pilot or GCS)"
                self.exit_kind = "yielded"
                self.say("the vehicle was disarmed by the autopilot, the pilot or a GCS during the task: "
                         "no more setpoints")
            self._disarmed_in_task = True
            self.phase = "stopped"
            self._done.set()
            self._wake()

    def _yield(self, mode_name: str) -> None:
        if self.sending:
            self._neutralise()
        self.sending = False
        if self._stop_reason is None:
            self._stop_reason = f"yielded: mode changed to {mode_name} (pilot, GCS or autopilot failsafe)"
            self.exit_kind = "yielded"
            self.say(f"mode changed to {mode_name} by the pilot, a GCS or an autopilot failsafe: yielding at once, "
                     "no more setpoints")
        self.phase = "stopped"
        self._done.set()
        self._wake()

    # ------------------------------------------------------------------ waiting on the vehicle clock
    def _wake(self) -> None:
        waiters, self._waiters = self._waiters, []
        for f in waiters:
            if not f.done():
                f.set_result(None)

    def now(self) -> float:
        """Vehicle time [s] now (extrapolated from the ATTITUDE stamps; nan before the first)."""
        return self.state.clock.now(self._local())

    async def wait_for(self, pred: Callable[[], bool], timeout: float) -> bool:
        """Wait until ``pred()`` (checked at every telemetry event) or ``timeout`` [s] of vehicle time.

        Before the vehicle clock exists the timeout is local time."""
        loop = asyncio.get_running_loop()
        t0 = self.now()
        l0 = self._local()
        while not pred():
            now = self.now()
            if math.isfinite(now) and not math.isfinite(t0):  # the clock started meanwhile: count what has passed
                t0 = now - (self._local() - l0) * self.state.clock.rate
            if math.isfinite(t0) and math.isfinite(now):
                rem = (t0 + timeout - now) / max(self.state.clock.rate, 1e-3)
            else:
                rem = l0 + timeout - self._local()
            if rem <= 0:
                return False
            fut: asyncio.Future[None] = loop.create_future()
            self._waiters.append(fut)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(fut, min(rem, 0.25))
        return True

    async def sleep(self, seconds: float) -> None:
        """Sleep ``seconds`` of vehicle time."""
        t_end = self.now() + seconds
        await self.wait_for(lambda: self.now() >= t_end, seconds + 1.0)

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
        e = self._euler
        if e is None:
            return
        t, euler, perf = e
        if t == self._last_att_t:
            return  # the pair was used already (or a duplicate)
        local = self._local()
        s = Attitude(t, euler, rates)
        if not self.state.update_attitude(s, local):
            self._failsafe(self.state.fault or "bad attitude")
            return
        if math.isfinite(self._last_att_local):
            gap = local - self._last_att_local
            if gap > self._gap[0]:
                self._gap = (gap, t - self._last_att_t)
            self._cb_gap = max(self._cb_gap, perf - self._last_att_perf)
            if t - self._last_att_t > 1.5 / self.opts.rate_hz and self.phase in ("streaming", "active"):
                self._skipped += 1
        self._last_att_local, self._last_att_perf = local, perf
        self._last_att_t = t
        if math.isinf(self.state.age(HEARTBEAT, t)) and math.isfinite(self._hb_local):
            # heartbeats seen before the first ATTITUDE (ArduPilot streams nothing until asked): date the last one
            self.state.stamp(HEARTBEAT, t - (local - self._hb_local) * self.state.clock.rate)
        lim = self.state.limit(ATTITUDE)
        rate = max(self.state.clock.rate, 1e-3)
        floor = EMULATED_SILENCE_FLOOR if rate > 1.5 else lim
        self._att_deadline.arm(max(lim / rate, lim, floor))
        self._wake()
        if self.phase not in ("streaming", "active") or self.rate_model is None:
            return
        if not self.sending and not self.opts.dry_run:
            return
        self.stats.cycle(t, local)
        try:
            self._control(s, perf)
        except (ControllerInputError, SetpointError, ParameterError) as exc:
            self._failsafe(f"refused to compute a setpoint: {exc}")
        except Exception as exc:  # a bug must not leave MAVSDK resending a stale setpoint with no word
            self._failsafe(f"internal error in the control cycle: {exc!r}")

    def _on_position(self, p: tuple[float, float, float], v: tuple[float, float, float]) -> None:
        t = self.now()  # no timestamp from MAVSDK: the vehicle clock at arrival
        if not math.isfinite(t):
            return  # no clock yet (no ATTITUDE seen)
        if not all(math.isfinite(x) for x in (*p, *v)):
            self.state.fault = f"non-finite LOCAL_POSITION_NED (position {p}, velocity {v})"
            self.state.fault_count += 1
            self._failsafe(self.state.fault)
            return
        self.state.position = LocalPosition(t, p, v)
        self.state.stamp(POSITION, t)
        self._wake()

    def _on_heartbeat(self, sysid: int, compid: int, fields_json: str) -> None:
        if compid != MAV_COMP_ID_AUTOPILOT1 or (self._sysid and sysid != self._sysid):
            return
        hb = _heartbeat_from_json(sysid, compid, fields_json)
        if hb is None:
            return
        self.heartbeat = hb
        self._hb_local = self._local()
        self.state.stamp(HEARTBEAT, self.now())  # ignored (nan) before the vehicle clock exists: see _on_rates
        self._wake()
        if self.expected_mode is not None and self.phase == "active" and hb.custom_mode != self.expected_mode:
            assert self.personality is not None
            self._yield(self.personality.mode_name(hb.custom_mode))

    def _on_landed(self, state: int) -> None:
        if state in (1, 2, 3, 4):  # ON_GROUND, IN_AIR, TAKING_OFF, LANDING (0 = unknown)
            self.landed = state == 1
            self._wake()

    def _on_home(self, down: float) -> None:
        if math.isfinite(down) and self.task is None:  # home is frozen once the task exists
            self.home_z = down

    def _on_statustext(self, text: str) -> None:
        self.statustexts.append(text)
        del self.statustexts[:-10]

    def _paused(self, seconds: float) -> None:
        self.say(pause_message("ATTITUDE", seconds))

    def _attitude_silent(self, after_pause: bool) -> None:
        """No ATTITUDE for a staleness limit, the app's own pause allowed for (:mod:`offboard.telemetry.deadline`;
        MAVSDK
        owns the socket, so there is no backlog to read)."""
        if self.sending:
            self._failsafe(silence_message("ATTITUDE", self.state.limit(ATTITUDE), after_pause))

    def _on_truth(self, msg: Any, peer: Any) -> None:
        """The emulator's ground truth (:func:`offboard.telemetry.state.truth_position`), for the summary only."""
        p = truth_position(msg)
        if p is not None:
            self.truth = p

    # ------------------------------------------------------------------ the control cycle
    def _control(self, att: Attitude, perf: float) -> None:
        now = att.t
        reason = pre_checks(self.state, att, self.opts.max_tilt, self.task_started, self.stats,
                            "position_velocity_ned")
        if reason is not None:
            self._failsafe(reason)
            return
        pos = self.state.position
        assert pos is not None and self.rate_model is not None
        euler, rates = att.euler, att.rates
        out = task_step(self.task, self.pre_task, self.task_started,
                        TaskInput(now, pos.position, pos.velocity, euler, None, self.landed, rates))
        if out is None:  # pre-arm streaming on the ground: neutral setpoint (zero rates, zero thrust)
            self.rate_model.reset()
            if self.sending:
                self.stats.neutral += 1
            self._send((0.0, 0.0, 0.0), 0.0, perf)
            return
        eta = out.attitude
        self.controller.set_attitude(eta)
        zero = (0.0, 0.0, 0.0)
        u = self.controller.step(pos.position, pos.velocity, euler, rates, zero, zero, out.z)
        if u.in_guard:
            self._failsafe(f"attitude pitch {math.degrees(euler[1]):.0f} deg in the Euler guard band (Remark 2)")
            return
        rs = rates_setpoint(u, rates, now, out, self.thrust_model, self.rate_model, self.max_thrust)
        if not rs.finite:
            self._failsafe(f"non-finite setpoint {rs.values} refused")
            return
        self._send(rs.rates, rs.thrust, perf)
        if rs.saturated:
            self.stats.saturated += 1
        err = record_figures(self.stats, out, pos, euler, self.task, self.truth, self._last_out, now)
        self._last_out, self._last_h, self._last_err = out, u.hamiltonian, err
        if self.csv is not None:
            p, v = pos.position, pos.velocity
            self.csv.write((
                now, out.phase, *p, *v, *euler, *rates, *out.target, *eta, *out.z, *zero, *zero, u.thrust, *u.torque,
                *rs.values, int(rs.saturated), u.hamiltonian, u.kinetic, u.potential, u.power_z, u.power_ext,
                u.dissipation, self._last_latency, int(out.in_contact), *("",) * 14,
            ))
        if out.done and self._stop_reason is None:
            self.request_stop(f"task {self.task.name if self.task else ''}: {out.reason}")
        self._status(now)

    def _send(self, rates: tuple[float, float, float], thrust: float, perf: float) -> None:
        """Hand one setpoint to MAVSDK (deg/s), only while sending; latency from the euler callback [ms]."""
        fields = attitude_rate_deg(rates, thrust)  # raises SetpointError on NaN/Inf: nothing leaves
        if self.sending and not self.opts.dry_run:
            self._offboard.set_attitude_rate(self._AttitudeRate(*fields))
            self.stats.sent += 1
            self._last_thrust = fields[3]
        lat = (time.perf_counter() - perf) * 1e3
        self._last_latency = lat
        self.stats.latencies_ms.append(lat)

    def _status(self, now: float) -> None:
        if not self.opts.status or now - self._status_t < 0.5:
            return
        self._status_t = now
        rate = self.stats.loop_rate_vehicle()
        mode = "-"
        if self.heartbeat is not None and self.personality is not None:
            mode = self.personality.mode_name(self.heartbeat.custom_mode)
        phase = self._last_out.phase if self._last_out is not None else self.phase
        print(f"\r{status_line(rate, self._last_latency, mode, phase, self._last_h, self._last_err)}", end="",
              file=self.out, flush=True)

    # ------------------------------------------------------------------ supervisor
    async def run(self) -> int:
        """Fly; returns the process exit code (0 ok / interrupted, 2 refused, 3 failsafe, 4 yielded, 1 error)."""
        o = self.opts
        self._loop = asyncio.get_running_loop()
        for why in refusals(self.cfg):
            self.say(f"refused: {why}")
        if refusals(self.cfg):
            self._stop_reason = f"refused: {refusals(self.cfg)[0]}"
            self.exit_kind = "refused"
            return self._finish(opened=False)
        if not mavsdk_available():
            self._stop_reason = f"refused: MAVSDK-Python is not installed ({MAVSDK_INSTALL_HINT})"
            self.exit_kind = "refused"
            self.say(self._stop_reason)
            return self._finish(opened=False)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.csv = StepLog(Path(o.log_dir) / f"flight-{stamp}-mavsdk.csv")
        try:
            if o.truth:
                self.truth_conn = await open_mavlink(o.truth, self.cfg.link.sysid, self.cfg.link.compid,
                                                     self._on_truth)
                self.truth_conn.send(self.truth_conn.mav.heartbeat_encode(
                    MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE))
            await self._connect()
            await self._fly()
        except VehicleError as exc:
            self.say(f"refused: {exc}")
            self._stop_reason = self._stop_reason or f"refused: {exc}"
            self.exit_kind = "refused" if self.exit_kind == "ok" else self.exit_kind
        except (OSError, ConnectionError) as exc:
            self.say(f"link error: {exc}")
            self._stop_reason = f"error: {exc}"
            self.exit_kind = "error"
        except Exception as exc:  # a MAVSDK error we did not foresee: a clean exit with its words, never a crash
            self.say(f"error: {exc!r}")
            self._stop_reason = self._stop_reason or f"error: {exc!r}"
            self.exit_kind = "error"
        finally:
            self.sending = False
            self._att_deadline.cancel()
        return self._finish(opened=True)

    def _finish(self, opened: bool) -> int:
        o = self.opts
        self.stats.exit_reason = self._stop_reason or "ended"
        if o.status and opened:
            print("", file=self.out)
        self.say(f"exit: {self.stats.exit_reason}")
        self.stats.extra["backend"] = "mavsdk"
        self.stats.extra["tlog"] = None
        self.stats.extra["tlog_note"] = TLOG_NOTE
        self.stats.extra["csv"] = str(self.csv.path) if self.csv is not None else None
        self.stats.extra["autopilot"] = self.personality.name if self.personality else None
        self.stats.extra["clock_rate"] = self.state.clock.rate
        self.stats.extra["attitude_gap_ms_max"] = {"local": round(self._gap[0] * 1e3, 2),
                                                   "vehicle": round(self._gap[1] * 1e3, 2),
                                                   "mavsdk_callbacks": round(self._cb_gap * 1e3, 2)}
        self.stats.extra["attitude_gaps_over_1_5_periods"] = self._skipped
        self.stats.extra["missed_cycles_note"] = ("one setpoint is handed to MAVSDK inside every cycle, so no cycle "
                                                 "is missed in the main backend's sense; samples MAVSDK never "
                                                 "delivered count in attitude_gaps_over_1_5_periods")
        self.stats.extra["latency_measured_from"] = "MAVSDK's attitude_euler callback to set_attitude_rate's return"
        if self.csv is not None:
            self.csv.close()
        if self.truth_conn is not None:
            self.truth_conn.close()
        self._close_mavsdk()
        if o.summary_json:
            self.stats.write_json(o.summary_json)
        return EXIT_CODES[self.exit_kind]

    def _close_mavsdk(self) -> None:
        for plugin in (self._telemetry, self._offboard, self._action, self._param, self._direct):
            if plugin is not None:
                with contextlib.suppress(Exception):
                    plugin.destroy()
        if self._mavsdk is not None:
            with contextlib.suppress(Exception):
                self._mavsdk.destroy()
        self._telemetry = self._offboard = self._action = self._param = self._direct = None
        self._system = self._mavsdk = None

    async def _connect(self) -> None:
        """MAVSDK instance, connection, the first autopilot, the plugins and the subscriptions."""
        from mavsdk.mavsdk import Configuration, Mavsdk
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage
        from mavsdk.plugins.offboard import AttitudeRate, Offboard
        from mavsdk.plugins.param import Param
        from mavsdk.plugins.telemetry import Telemetry

        self._AttitudeRate, self._MavlinkMessage = AttitudeRate, MavlinkMessage
        link = self.cfg.link
        conf = Configuration.create_manual(link.sysid, link.compid, True)
        self._mavsdk = Mavsdk(conf)
        try:
            await self._call(self._mavsdk.add_any_connection_with_handle, link.url)
        except Exception as exc:  # MAVSDK's ConnectionError: bad URL, port in use, no serial device
            raise OSError(f"MAVSDK could not open {link.url}: {exc}") from None
        self._system = await self._call(self._mavsdk.first_autopilot, 15.0)
        if self._system is None:
            raise VehicleError(f"no autopilot heartbeat on {link.url} within 15 s")
        sysid = self._system.get_system_id()
        if self._sysid and sysid != self._sysid:
            raise VehicleError(f"the first autopilot is system {sysid}, the link file asks for {self._sysid}")
        self._sysid = sysid
        self._telemetry = Telemetry(self._system)
        self._offboard = Offboard(self._system)
        self._action = Action(self._system)
        self._param = Param(self._system)
        self._direct = MavlinkDirect(self._system)
        tel = self._telemetry
        tel.subscribe_attitude_euler(self._cb_euler)
        tel.subscribe_attitude_angular_velocity_body(self._cb_rates)
        tel.subscribe_position_velocity_ned(self._cb_position)
        tel.subscribe_armed(self._cb_armed)
        tel.subscribe_landed_state(self._cb_landed)
        tel.subscribe_home(self._cb_home)
        tel.subscribe_status_text(self._cb_statustext)
        self._direct.subscribe_message("HEARTBEAT", self._cb_heartbeat)

    async def _fly(self) -> None:
        o = self.opts
        if not await self.wait_for(lambda: self.heartbeat is not None, 5.0):
            raise VehicleError("MAVSDK saw the autopilot but no HEARTBEAT reached the app within 5 s")
        hb = self.heartbeat
        assert hb is not None
        self.personality = pers = personality_from_heartbeat(hb.autopilot, o.autopilot)
        tr = self.cfg.airframe.rate_time_constants(pers.name)
        k = o.rate_integral_factor
        self.rate_model = PiRateSetpoint(RateSetpointModel(self.cfg.airframe.inertia, tr),
                                         tuple(k * x for x in tr) if k > 0 else None, 1.0 / o.rate_hz,
                                         o.rate_integral_limit)
        self.say(f"MAVSDK connected to {pers.name} (system {hb.sysid}) in {pers.mode_name(hb.custom_mode)}, "
                 f"{'armed' if hb.armed else 'disarmed'}")
        self.phase = "preparing"
        tel = self._telemetry
        for what, fn, hz in (("attitude", tel.set_rate_attitude_euler, o.rate_hz),
                             ("position_velocity_ned", tel.set_rate_position_velocity_ned, o.position_hz),
                             ("landed_state", tel.set_rate_landed_state, 5.0)):
            try:
                await self._call(fn, hz)
            except Exception as exc:  # TelemetryError: the vehicle refused the rate
                self.say(f"warning: the vehicle did not accept {what} at {hz:g} Hz ({exc})")
        if pers.name == "ardupilot":
            await self._check_guid_options()
        if o.thrust_source == "autopilot":
            try:
                hover = float(await self._call(self._param.get_param_float, pers.hover_param))
            except Exception as exc:
                raise VehicleError(f"{pers.hover_param} could not be read ({exc}); use --thrust-source vehicle") \
                    from None
            af = self.cfg.airframe
            self.thrust_model = ThrustModel.from_hover(af.mass, af.gravity, hover, af.thrust_model_factor)
            self.max_thrust = o.max_thrust_fraction * self.thrust_model.total_max
            self.say(f"thrust model from {pers.hover_param} = {hover:.3f}: {self.thrust_model.max_thrust:.2f} N/rotor")
        for wng in rate_loop_warnings(self.cfg.desired, tr):
            self.say(f"warning: {wng.message}")
        ok = await self.wait_for(lambda: self._stop_reason is not None or (
            self.state.position is not None and self.state.attitude is not None
            and not self.state.is_stale(POSITION, self.now())), 90.0)
        if self._stop_reason is not None:  # Ctrl-C while preparing: nothing was commanded
            return
        if not ok:
            raise VehicleError("no local position from the vehicle within 90 s (ArduPilot: no EKF origin yet? "
                               "PX4: no estimate?)")
        await self.wait_for(lambda: self.landed is not None and self.armed is not None, 2.0)
        pos = self.state.position
        assert pos is not None
        armed = bool(self.armed) if self.armed is not None else hb.armed
        on_ground = bool(self.landed) if self.landed is not None else not armed
        if self.home_z is None:
            self.home_z = pos.position[2] if on_ground else 0.0
        self.task = self._make_task(self.home_z)
        if o.dry_run:
            self.say("dry run: computing setpoints without sending anything")
            self.phase = "active"
            self.task_started = True
            dur = self.cfg.task.duration or 10.0
            await self.wait_for(self._done.is_set, dur)
            self._stop_reason = self._stop_reason or f"dry run ended after {dur:g} s"
            return
        if not armed and not o.arm:
            raise VehicleError("the vehicle is disarmed: pass --arm to let the app arm it")
        if self._stop_reason is not None:
            return
        # stream first (MAVSDK refuses start() without a setpoint; PX4 wants the stream before OFFBOARD)
        self.phase = "streaming"
        self.sending = True
        if not on_ground:
            self.pre_task = HoverTask(self._position_loop(), self.home_z, self.cfg.task.altitude, pos.position,
                                      self.state.attitude.euler[2] if self.state.attitude else None)
        await self.sleep(1.2)
        if not self.sending or self._stop_reason is not None:
            self.sending = False
            return
        entered = False
        try:
            self.say("entering MAVSDK's offboard mode (offboard.start)")
            try:
                await self._call(self._offboard.start)
            except Exception as exc:
                raise VehicleError(f"offboard.start() refused: {exc}" + self._texts()) from None
            entered = True  # MAVSDK resends from now on: leave on every path
            want = (pers.offboard_mode,) if pers.name == "px4" else _ARDUPILOT_OFFBOARD
            if not await self.wait_for(lambda: self.heartbeat is not None and self.heartbeat.custom_mode in want,
                                       6.0):
                raise VehicleError("the offboard mode was not shown by the heartbeat within 6 s" + self._texts())
            assert self.heartbeat is not None
            self.expected_mode = self.heartbeat.custom_mode
            self.stats.extra["offboard_mode"] = pers.mode_name(self.expected_mode)
            if not self.armed and self._stop_reason is None:
                self.say("arming")
                try:
                    await self._call(self._action.arm)
                except Exception as exc:
                    raise VehicleError(f"arming refused: {exc}" + self._texts()) from None
            if self._stop_reason is None:
                self.task_started = True
                self.phase = "active"
                self.say(f"flying task {self.cfg.task.kind} in {pers.mode_name(self.expected_mode)}")
                await self._wait_end()
        finally:
            if entered:
                await self._leave()

    def _texts(self) -> str:
        return f" ({'; '.join(self.statustexts[-3:])})" if self.statustexts else ""

    async def _wait_end(self) -> None:
        """Until the task ends, a failsafe, Ctrl-C, a yield, or ``--duration`` after the hover point."""
        dur = self.cfg.task.duration
        while not self._done.is_set():
            await self.wait_for(self._done.is_set, 0.25)
            reached = self._reached_at()
            if dur is not None and reached is not None and self.now() - reached >= dur:
                self.request_stop(f"duration {dur:g} s reached")

    def _reached_at(self) -> float | None:
        t = self.task
        if isinstance(t, HoverTask):
            return t.reach.reached_at
        return None

    async def _leave(self) -> None:
        """PX4: offboard.stop() (Hold), then any further exit mode; ArduPilot: our DO_SET_MODE BRAKE then LAND."""
        pers = self.personality
        assert pers is not None
        self.sending = False
        if self.exit_kind == "yielded":
            if self._disarmed_in_task and self._offboard is not None:
                # disarmed: stop MAVSDK's 20 Hz resend (a re-arm must not meet a live offboard stream)
                with contextlib.suppress(Exception):
                    await self._call(self._offboard.stop)
            return
        self.phase = "leaving"
        names = pers.exit_modes(self.opts.exit_mode)
        for i, name in enumerate(names):
            value = pers.mode_value(name)
            self.expected_mode = value
            if pers.name == "px4" and i == 0 and name == "AUTO.LOITER":
                try:
                    await self._call(self._offboard.stop)  # stops MAVSDK's resend, commands Hold
                except Exception as exc:
                    self.say(f"warning: offboard.stop() failed ({exc}); commanding Hold directly")
                    await self._command_mode(pers, value)
                ok = await self.wait_for(lambda v=value: self._mode_is(v), 8.0)
            else:
                ok = await self._set_mode(pers, value)
            self.say(f"vehicle in {name}" if ok else f"warning: {name} not confirmed by the heartbeat within 8 s")
            if name == "BRAKE" and i + 1 < len(names):
                await self.sleep(2.0)
        self.phase = "stopped"

    def _mode_is(self, value: int) -> bool:
        return self.heartbeat is not None and self.heartbeat.custom_mode == value

    async def _command_mode(self, pers: Personality, value: int) -> int | None:
        """One COMMAND_LONG DO_SET_MODE through mavlink_direct; the MAV_RESULT of its ack (None: no ack)."""
        p1, p2, p3 = pers.set_mode_params(value)
        fields = {"target_system": self._sysid, "target_component": MAV_COMP_ID_AUTOPILOT1,
                  "command": MAV_CMD_DO_SET_MODE, "confirmation": 0, "param1": p1, "param2": p2, "param3": p3,
                  "param4": 0.0, "param5": 0.0, "param6": 0.0, "param7": 0.0}
        msg = self._MavlinkMessage("COMMAND_LONG", self.cfg.link.sysid, self.cfg.link.compid, self._sysid,
                                   MAV_COMP_ID_AUTOPILOT1, json.dumps(fields))
        try:
            ack = await self._call(self._direct.send_command, msg)
            return int(json.loads(ack.fields_json)["result"])
        except Exception:  # no final ack (MavlinkDirectError), or an ack that does not parse
            return None

    async def _set_mode(self, pers: Personality, value: int, timeout: float = 8.0) -> bool:
        """DO_SET_MODE, confirmed from the heartbeat, resent every second (ArduPilot ignores its first second)."""
        t_end = self.now() + timeout
        while self.now() < t_end:
            await self._command_mode(pers, value)
            if await self.wait_for(lambda: self._mode_is(value), 1.0):
                return True
        return self._mode_is(value)

    async def _check_guid_options(self) -> None:
        try:
            iv = int(await self._call(self._param.get_param_int, "GUID_OPTIONS"))
        except Exception as exc:
            raise VehicleError(f"GUID_OPTIONS could not be read from ArduPilot ({exc})") from None
        if iv & 8:
            return
        want = iv | 8
        if not self.opts.set_guid_options:
            raise VehicleError(
                f"ArduPilot GUID_OPTIONS = {iv}: bit 3 is clear, so the thrust of set_attitude_rate would be a "
                f"climb rate, not a thrust. Set it first: PARAM_SET GUID_OPTIONS {want} (MAVProxy: 'param set "
                f"GUID_OPTIONS {want}'), or pass --set-guid-options to let the app do it")
        if self.opts.dry_run:
            self.say(f"dry run: would set GUID_OPTIONS to {want}")
            return
        try:
            await self._call(self._param.set_param_int, "GUID_OPTIONS", want)
            got = int(await self._call(self._param.get_param_int, "GUID_OPTIONS"))
        except Exception as exc:
            raise VehicleError(f"setting GUID_OPTIONS to {want} failed ({exc})") from None
        if got != want:
            raise VehicleError(f"setting GUID_OPTIONS to {want} was not confirmed (vehicle says {got})")
        self.say(f"GUID_OPTIONS set to {want} (thrust as thrust)")

    def _position_loop(self) -> PositionLoop:
        return position_loop(self.cfg.task, self.cfg.airframe, self.cfg.desired, self.max_thrust, self.opts.max_tilt)

    def _make_task(self, home_z: float) -> Any:
        return make_task(self.cfg.task, self.cfg.airframe, self._position_loop(), home_z)
