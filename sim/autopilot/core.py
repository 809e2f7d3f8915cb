"""Shared logic of the emulated autopilots: arming, modes, setpoints, failsafes, landed state, flight loops.

A personality (:mod:`sim.autopilot.px4`, :mod:`sim.autopilot.ardupilot`) subclasses :class:`Autopilot` and says
which modes exist, how a mode is entered, how SET_ATTITUDE_TARGET's thrust is read, what the heartbeat shows and
which failsafe applies. Everything takes the simulated time ``now`` [s] as an argument; nothing here touches a
socket or a clock.

Control path (every ``n_ctrl`` physics steps, default 500 Hz): the active *behaviour* of the mode produces either
normalised actuator controls directly (PX4 ≤ 1.13 SET_ACTUATOR_CONTROL_TARGET), or a body-rate setpoint and a
collective (offboard rates; attitude, position and velocity loops for hold / brake / land / loiter / takeoff);
the rate PID turns rates into torques, the :class:`~sim.autopilot.control.Mixer` into motor commands.
The estimate the loops see is the one the emulator reports on MAVLink (with its optional wander and noise).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

from offboard.config.airframe import Airframe
from offboard.physics.rotations import Quat, Vec3, euler_from_quat, quat_from_euler
from sim.autopilot.control import AttitudeController, Mixer, PositionController, PositionGains, RateController
from sim.autopilot.params import ParamSpec, ParamTable

__all__ = ["Autopilot", "BootProfile", "Estimate", "Result", "Setpoint"]


class Result:
    """MAV_RESULT values."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5


class Severity:
    """MAV_SEVERITY values."""

    EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO, DEBUG = range(8)


@dataclass(frozen=True)
class BootProfile:
    """Boot stages [s of simulated time after start].

    Parameters
    ----------
    telemetry : float
        Streams (other than HEARTBEAT) start.
    position : float
        Local position is valid (LOCAL_POSITION_NED, ODOMETRY, GLOBAL_POSITION_INT, HOME_POSITION); the
        EKF origin of ArduPilot.
    armable : float
        Pre-arm checks pass.
    mode_ignore : float
        Mode changes before this time are acknowledged but not applied (ArduPilot's first second).
    spool : float
        ArduPilot motor spool-up time [s] after the first positive thrust (0 for PX4).
    local_position : float
        LOCAL_POSITION_NED / GLOBAL_POSITION_INT / ODOMETRY start (ArduPilot SITL: 35–40 s, well after its EKF
        origin); 0 means "with ``position``".
    """

    telemetry: float
    position: float
    armable: float
    mode_ignore: float = 0.0
    spool: float = 0.0
    local_position: float = 0.0

    def __post_init__(self) -> None:
        for k in ("telemetry", "position", "armable", "mode_ignore", "spool", "local_position"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"boot stage {k} must be a finite time >= 0 [s], got {v!r}")


class Estimate(NamedTuple):
    """What the autopilot believes (world NED, body FRD): position [m], velocity [m/s], q (w,x,y,z), rates."""

    position: Vec3
    velocity: Vec3
    quaternion: Quat
    rates: Vec3


@dataclass
class Setpoint:
    """The last accepted offboard setpoint (received at simulated time ``t`` [s])."""

    kind: str  # "rates", "attitude", "actuator"; PX4's uORB inputs (Zenoh): "torque", "motors"
    t: float
    rates: Vec3 = (0.0, 0.0, 0.0)
    quaternion: Quat = (1.0, 0.0, 0.0, 0.0)
    thrust: float = 0.0  # normalised collective 0..1 (PX4), or as the personality defines
    controls: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # actuator, torque: r, p, y, T; motors: x_i
    rates_given: bool = True
    attitude_given: bool = False
    raw_thrust: bool = True  # ArduPilot: False when ``thrust`` holds a climb rate [m/s, up] (GUID_OPTIONS bit 3 off)


@dataclass
class Counters:
    """Refusals and ignored inputs (reported by the emulator's statistics)."""

    setpoints_accepted: int = 0
    setpoints_rejected: int = 0
    setpoints_ignored_mode: int = 0
    setpoints_unsupported: int = 0
    commands_refused: int = 0
    failsafes: int = 0


@dataclass
class FlightState:
    """Internal state of the active behaviour."""

    hold_pos: Vec3 | None = None
    hold_yaw: float = 0.0
    braking: bool = False
    takeoff_alt: float = 0.0  # target z [m] NED
    has_flown: bool = False
    landed_since: float | None = None
    armed_at: float = 0.0
    first_thrust_at: float | None = None
    extra: dict = field(default_factory=dict)


class Autopilot:
    """Base class of the personalities (see the module docstring).

    Parameters
    ----------
    airframe : Airframe
        The vehicle.
    boot : BootProfile
        Boot stage delays.
    dt : float
        Physics step [s].
    n_ctrl : int
        Control loops run every ``n_ctrl`` physics steps.
    """

    name = "base"
    mav_autopilot = 0
    mav_type = 2  # MAV_TYPE_QUADROTOR
    rate_gains_att: Vec3 = (6.5, 6.5, 2.8)
    rate_limits: Vec3 = (math.radians(220.0), math.radians(220.0), math.radians(200.0))
    max_setpoint_rate = math.radians(2000.0)  # rad/s: anything larger is refused as out of range

    def __init__(self, airframe: Airframe, boot: BootProfile, dt: float, n_ctrl: int,
                 rate_loop: tuple[Vec3, Vec3] | None = None) -> None:
        """``rate_loop``: (lag [s], dead time [s]) per axis of a realistic rate loop (:class:`RateController`);
        None: a loop without dead time whose 63 % rise times are the vehicle file's dead time + lag."""
        self.airframe = airframe
        self.boot = boot
        self.dt = dt
        self.n_ctrl = n_ctrl
        self.h = dt * n_ctrl
        self.mixer = Mixer(airframe)
        self.true_hover = self.mixer.hover_thrust(airframe.mass, airframe.gravity)
        self.params = ParamTable(self.param_specs())
        if rate_loop is None:  # the ideal loop: a first order whose 63 % rise is the file's dead time + lag
            tc, dead = airframe.rate_time_constants(self.name), airframe.rate_dead_times(self.name)
            rise = (tc[0] + dead[0], tc[1] + dead[1], tc[2] + dead[2])
            self.rate_ctrl = RateController(airframe, rise, dt, n_ctrl)
        else:
            self.rate_ctrl = RateController(airframe, rate_loop[0], dt, n_ctrl, dead_times=rate_loop[1])
        self.att_ctrl = AttitudeController(self.rate_gains_att, self.rate_limits)
        self.pos_ctrl = PositionController(airframe.mass, airframe.gravity, self.hover_param(), PositionGains())
        self.armed = False
        self.mode = self.initial_mode()
        self.setpoint: Setpoint | None = None
        self.stream_start: float | None = None
        self.stream_count = 0
        self.fs = FlightState()
        self.failsafe_active = False
        self.failsafe_time: float | None = None
        self.landed = True
        self.counters = Counters()
        self.texts: deque[tuple[int, str]] = deque(maxlen=64)
        self.motor_commands: list[float] = [0.0, 0.0, 0.0, 0.0]
        self.motor_thrust_rel: list[float] = [0.0, 0.0, 0.0, 0.0]
        self.last_rate_sp: Vec3 = (0.0, 0.0, 0.0)
        self.takeoff_done = False

    # ------------------------------------------------------------------ personality hooks
    def param_specs(self) -> list[ParamSpec]:
        raise NotImplementedError

    def initial_mode(self) -> str:
        raise NotImplementedError

    def hover_param(self) -> float:
        """The autopilot's own belief of the hover collective (a parameter)."""
        return self.true_hover

    def mode_number(self, mode: str) -> int:
        raise NotImplementedError

    def heartbeat(self, now: float) -> tuple[int, int, int]:
        """(base_mode, custom_mode, system_status) of the HEARTBEAT."""
        raise NotImplementedError

    def set_mode_request(self, p1: float, p2: float, p3: float, now: float) -> tuple[int, str | None]:
        raise NotImplementedError

    def behaviour(self) -> str:
        """Behaviour of the current mode: offboard, hold, brake, land, takeoff, descend, idle, guided."""
        raise NotImplementedError

    def check_failsafe(self, now: float) -> None:
        """Personality failsafes (offboard loss, guided timeout), called every control period."""

    # ------------------------------------------------------------------ helpers
    def say(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT (≤ 50 characters are sent)."""
        self.texts.append((severity, text[:50]))

    def is_armable(self, now: float) -> tuple[bool, str]:
        if now < self.boot.armable:
            return False, "system not ready (still booting)"
        return True, ""

    def position_valid(self, now: float) -> bool:
        return now >= self.boot.position

    def _enter(self, mode: str, now: float, est: Estimate | None = None) -> None:
        """Switch mode and reset the behaviour's state (hold position captured on the next control run)."""
        self.mode = mode
        self.fs.hold_pos = None
        self.fs.braking = self.behaviour() == "brake"
        self.pos_ctrl.reset()
        self.fs.extra.clear()

    # ------------------------------------------------------------------ arming
    def arm(self, arm: bool, force: bool, now: float) -> tuple[int, str | None]:
        """MAV_CMD_COMPONENT_ARM_DISARM; returns (MAV_RESULT, refusal text)."""
        if not arm:
            if not self.armed:
                return Result.ACCEPTED, None
            if not self.landed and not force:
                return self.refuse_disarm_in_air()
            self.disarm(now, "disarmed by command")
            return Result.ACCEPTED, None
        if self.armed:
            return Result.ACCEPTED, None
        ok, why = self.is_armable(now)
        if not ok and not force:
            return self.refuse_arm(why)
        ok, why = self.mode_allows_arming(now)
        if not ok and not force:
            return self.refuse_arm(why)
        self.armed = True
        self.fs = FlightState(armed_at=now, takeoff_alt=self.fs.takeoff_alt)
        self.rate_ctrl.reset()
        self.pos_ctrl.reset()
        self.failsafe_active = False
        self.takeoff_done = False
        self.say(Severity.INFO, self.armed_text())
        return Result.ACCEPTED, None

    def armed_text(self) -> str:
        return "Armed"

    def refuse_arm(self, why: str) -> tuple[int, str]:
        self.counters.commands_refused += 1
        return Result.TEMPORARILY_REJECTED, f"Arming denied: {why}"

    def refuse_disarm_in_air(self) -> tuple[int, str]:
        self.counters.commands_refused += 1
        return Result.DENIED, "Disarming denied: not landed"

    def mode_allows_arming(self, now: float) -> tuple[bool, str]:
        return True, ""

    def disarm(self, now: float, why: str) -> None:
        self.armed = False
        self.say(Severity.INFO, f"Disarmed ({why})")
        self.motor_commands = [0.0, 0.0, 0.0, 0.0]

    # ------------------------------------------------------------------ setpoints
    def _note_stream(self, now: float) -> None:
        if self.setpoint is None or now - self.setpoint.t > 0.5:
            self.stream_start = now
            self.stream_count = 0
        self.stream_count += 1

    def offboard_signal_ok(self, now: float, timeout: float) -> bool:
        return self.setpoint is not None and now - self.setpoint.t <= timeout

    def attitude_target(
        self, type_mask: int, q: Quat, rates: Vec3, thrust: float, thrust_body: Vec3, now: float
    ) -> str | None:
        """SET_ATTITUDE_TARGET (already addressed to us); returns a refusal reason or None."""
        raise NotImplementedError

    def actuator_target(self, group: int, controls: list[float], now: float) -> str | None:
        """SET_ACTUATOR_CONTROL_TARGET (already addressed to us); returns a refusal reason or None."""
        self.counters.setpoints_unsupported += 1
        return "SET_ACTUATOR_CONTROL_TARGET is not supported"

    # ------------------------------------------------------------------ the control loop
    def control(self, now: float, est: Estimate, on_ground: bool) -> list[float]:
        """Run the loops once (every ``n_ctrl`` physics steps); returns the four motor commands [0..1]."""
        self._update_landed(now, est, on_ground)
        self.check_failsafe(now)
        self.check_auto_disarm(now)
        if not self.armed:
            self.motor_commands = [0.0, 0.0, 0.0, 0.0]
            self.motor_thrust_rel = [0.0, 0.0, 0.0, 0.0]
            self.rate_ctrl.reset()
            return self.motor_commands
        beh = self.behaviour()
        sp = self.setpoint
        if beh == "offboard" and sp is not None and sp.kind == "motors":  # direct actuator: no allocation
            self.rate_ctrl.reset()
            x = [min(1.0, max(0.0, v)) for v in sp.controls]
            f = self.airframe.thrust_model_factor
            self.motor_commands = x
            self.motor_thrust_rel = [f * v * v + (1.0 - f) * v for v in x]
            return x
        controls = self._run_behaviour(beh, now, est)
        if controls is None:
            r = p = y = T = 0.0
        else:
            r, p, y, T = controls
        T *= self.spool_factor(now, T)
        mixer = self.allocation() if beh == "offboard" and sp is not None and sp.kind == "torque" else self.mixer
        x, u = mixer.mix(r, p, y, T)
        self.motor_commands = x
        self.motor_thrust_rel = u
        return x

    def spool_factor(self, now: float, collective: float) -> float:
        return 1.0

    def allocation(self) -> Mixer:
        """The mixer normalised torque and thrust setpoints go through (PX4: its control allocator)."""
        return self.mixer

    def _rates_to_controls(self, rate_sp: Vec3, collective: float, est: Estimate) -> tuple[float, float, float, float]:
        self.last_rate_sp = rate_sp
        integrate = not (self.landed and collective < 0.5 * self.true_hover)
        if not integrate:
            self.rate_ctrl.reset()
        tx, ty, tz = self.rate_ctrl.update(rate_sp, est.rates, integrate)
        m = self.mixer
        return (tx / m.unit_roll, ty / m.unit_pitch, tz / m.unit_yaw, collective)

    def _attitude(self, q_sp: Quat, collective: float, est: Estimate,
                  ff: Vec3 = (0.0, 0.0, 0.0)) -> tuple[float, float, float, float]:
        return self._rates_to_controls(self.att_ctrl.update(est.quaternion, q_sp, ff), collective, est)

    def _capture_hold(self, est: Estimate) -> Vec3:
        if self.fs.hold_pos is None:
            self.fs.hold_pos = est.position
            self.fs.hold_yaw = euler_from_quat(est.quaternion)[2]
        return self.fs.hold_pos

    def _position_hold(self, est: Estimate, pos_sp: Vec3, yaw: float,
                       vel_ff: Vec3 = (0.0, 0.0, 0.0)) -> tuple[float, float, float, float]:
        v_sp = self.pos_ctrl.velocity_setpoint(est.position, pos_sp)
        v_sp = (v_sp[0] + vel_ff[0], v_sp[1] + vel_ff[1], v_sp[2] + vel_ff[2])
        q_sp, coll = self.pos_ctrl.attitude_thrust(est.velocity, v_sp, yaw, self.h)
        return self._attitude(q_sp, coll, est)

    def _velocity(self, est: Estimate, v_sp: Vec3, yaw: float) -> tuple[float, float, float, float]:
        q_sp, coll = self.pos_ctrl.attitude_thrust(est.velocity, v_sp, yaw, self.h)
        return self._attitude(q_sp, coll, est)

    def _idle(self) -> tuple[float, float, float, float]:
        self.rate_ctrl.reset()
        self.pos_ctrl.reset()
        return (0.0, 0.0, 0.0, 0.0)

    def _level_climb(self, est: Estimate, climb_rate_up: float, yaw_rate: float = 0.0,
                     q_sp: Quat | None = None, rates_sp: Vec3 | None = None) -> tuple[float, float, float, float]:
        """Attitude (or rates) with a vertical-speed loop for the collective (ArduPilot angle modes)."""
        # vertical velocity loop only (NED: down positive)
        pc = self.pos_ctrl
        vz_sp = -climb_rate_up
        ez = vz_sp - est.velocity[2]
        pc.iz = max(-4.0, min(4.0, pc.iz + pc.gains.vel_z_i * ez * self.h))
        az = pc.gains.vel_z_p * ez + pc.iz
        _w, x, y, _z = est.quaternion
        tilt_cos = max(0.5, 1.0 - 2.0 * (x * x + y * y))
        coll = max(0.0, min(1.0, self.hover_param() * (self.airframe.gravity - az) / self.airframe.gravity / tilt_cos))
        if rates_sp is not None:
            return self._rates_to_controls(rates_sp, coll, est)
        if q_sp is None:
            yaw = self.fs.extra.get("yaw")
            if yaw is None:
                yaw = euler_from_quat(est.quaternion)[2]
            yaw += yaw_rate * self.h
            self.fs.extra["yaw"] = yaw
            q_sp = quat_from_euler((0.0, 0.0, yaw))
        return self._attitude(q_sp, coll, est)

    def _run_behaviour(self, beh: str, now: float, est: Estimate) -> tuple[float, float, float, float] | None:
        fs = self.fs
        if beh == "offboard":
            return self.offboard_controls(now, est)
        if beh in ("hold", "brake", "land", "descend", "takeoff", "rtl") and self.landed and not self._climbing(beh):
            return self._idle()
        if beh == "hold":
            hp = self._capture_hold(est)
            return self._position_hold(est, hp, fs.hold_yaw)
        if beh == "brake":
            hp = self._capture_hold(est)
            if fs.braking:
                v = est.velocity
                if math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2) < 0.2:
                    fs.braking = False
                    fs.hold_pos = est.position
                    return self._position_hold(est, est.position, fs.hold_yaw)
                return self._velocity(est, (0.0, 0.0, 0.0), fs.hold_yaw)
            return self._position_hold(est, hp, fs.hold_yaw)
        if beh == "land":
            hp = self._capture_hold(est)
            return self._position_hold(est, (hp[0], hp[1], est.position[2]), fs.hold_yaw,
                                       (0.0, 0.0, self.land_speed()))
        if beh == "descend":  # no-RC loiter: holds x, y, follows the low stick down
            hp = self._capture_hold(est)
            return self._position_hold(est, (hp[0], hp[1], est.position[2]), fs.hold_yaw,
                                       (0.0, 0.0, self.no_rc_descent_speed()))
        if beh == "takeoff":
            hp = self._capture_hold(est)
            target = (hp[0], hp[1], fs.takeoff_alt)
            if abs(est.position[2] - fs.takeoff_alt) < 0.2:
                self.on_takeoff_done(now)
            return self._position_hold(est, target, fs.hold_yaw)
        if beh == "rtl":
            hp = self._capture_hold(est)
            horiz = math.hypot(est.position[0], est.position[1])
            if horiz < 0.5:
                return self._position_hold(est, (0.0, 0.0, est.position[2]), fs.hold_yaw,
                                           (0.0, 0.0, self.land_speed()))
            return self._position_hold(est, (0.0, 0.0, min(hp[2], -2.0)), fs.hold_yaw)
        if beh == "level_idle":  # STABILIZE with no RC: level, zero throttle stick (motors at idle)
            return self._idle() if self.landed else self._attitude(quat_from_euler((0.0, 0.0, fs.hold_yaw)), 0.0, est)
        return self.personality_behaviour(beh, now, est)

    def _climbing(self, beh: str) -> bool:
        return beh == "takeoff"

    def on_takeoff_done(self, now: float) -> None:
        pass

    def personality_behaviour(self, beh: str, now: float, est: Estimate) -> tuple[float, float, float, float] | None:
        return self._idle()

    def offboard_controls(self, now: float, est: Estimate) -> tuple[float, float, float, float] | None:
        sp = self.setpoint
        if sp is None:
            return self._idle()
        if sp.kind in ("actuator", "torque"):
            self.rate_ctrl.reset()
            return sp.controls
        if sp.kind == "attitude":
            return self._attitude(sp.quaternion, sp.thrust, est, sp.rates if sp.rates_given else (0.0, 0.0, 0.0))
        return self._rates_to_controls(sp.rates, sp.thrust, est)

    def land_speed(self) -> float:
        return 0.7

    def no_rc_descent_speed(self) -> float:
        return 1.5

    # ------------------------------------------------------------------ landed state and auto-disarm
    def _update_landed(self, now: float, est: Estimate, on_ground: bool) -> None:
        v = est.velocity
        slow = abs(v[2]) < 0.3 and math.hypot(v[0], v[1]) < 0.5
        coll = sum(self.motor_thrust_rel) / 4.0
        landed = on_ground and slow and (not self.armed or coll < 1.05 * self.true_hover)
        if landed and not self.landed:
            self.fs.landed_since = now
        if not landed:
            self.fs.landed_since = None
            if self.armed:
                self.fs.has_flown = True
        self.landed = landed

    def check_auto_disarm(self, now: float) -> None:
        pass

    def landed_state(self) -> int:
        """MAV_LANDED_STATE: 1 on ground, 2 in air, 3 takeoff, 4 landing."""
        if self.landed:
            return 1
        beh = self.behaviour() if self.armed else ""
        if beh == "land":
            return 4
        if beh == "takeoff":
            return 3
        return 2
