"""ArduPilot Copter personality (as ArduCopter 4.x SITL behaves; see ``docs/autopilot-facts.md``).

* HEARTBEAT autopilot 3 (MAV_AUTOPILOT_ARDUPILOTMEGA), type 2, custom_mode = the Copter mode number; boots in
  STABILIZE. Only HEARTBEAT is streamed until SET_MESSAGE_INTERVAL / REQUEST_DATA_STREAM asks (the emulator's
  job); no ODOMETRY.
* A mode change in the first ``boot.mode_ignore`` seconds is ACCEPTED but not applied (resend until the
  heartbeat shows it). GUIDED, LOITER, POSHOLD, BRAKE, RTL need the EKF origin (``boot.position``).
* SET_ATTITUDE_TARGET is obeyed only in GUIDED (4) / GUIDED_NOGPS (20): rates all three or none,
  THROTTLE_IGNORE and a non-unit quaternion make guided re-initialise (hold); ``thrust`` is a climb-rate demand
  (0.5 hold, 1 → WPNAV_SPEED_UP, 0 → WPNAV_SPEED_DN) unless GUID_OPTIONS bit 3 (value 8): raw collective −1..1.
* GUID_TIMEOUT [s] without a new setpoint: level, zero rates, hold altitude, stay in the mode.
* BRAKE stops and holds where it stopped. LOITER / POSHOLD / ALT_HOLD with no RC read a zero throttle stick and
  descend at PILOT_SPEED_DN (PILOT_SPEED_UP if 0) until landed, as the real one does; STABILIZE cuts the throttle.
* Motors spool up over ``boot.spool`` after the first positive thrust; DISARM_DELAY [s] landed at idle disarms.
* MOT_THST_HOVER is 8 % above the true hover collective, as measured on SITL (0.39 said, 0.361 real).
"""

from __future__ import annotations

import math

from offboard.link.mavlink import ARDUCOPTER_MODES
from offboard.physics.rotations import Quat, Vec3
from sim.autopilot.core import Autopilot, Estimate, Result, Setpoint
from sim.autopilot.params import INT32, REAL32, ParamSpec

__all__ = ["ArduCopter"]

_NAMES = {v: k for k, v in ARDUCOPTER_MODES.items()}
_SUPPORTED = {"STABILIZE", "ALT_HOLD", "GUIDED", "LOITER", "RTL", "LAND", "POSHOLD", "BRAKE", "GUIDED_NOGPS"}
_NEEDS_POSITION = {"GUIDED", "LOITER", "POSHOLD", "BRAKE", "RTL", "AUTO"}
_ARMABLE = {"STABILIZE", "ALT_HOLD", "GUIDED", "LOITER", "POSHOLD", "GUIDED_NOGPS"}
_BEHAVIOUR = {
    "STABILIZE": "level_idle",
    "ALT_HOLD": "descend",
    "LOITER": "descend",
    "POSHOLD": "descend",
    "GUIDED": "guided",
    "GUIDED_NOGPS": "guided",
    "RTL": "rtl",
    "LAND": "land",
    "BRAKE": "brake",
}


class ArduCopter(Autopilot):
    """Emulated ArduCopter."""

    name = "ardupilot"
    mav_autopilot = 3
    rate_gains_att = (4.5, 4.5, 4.5)
    rate_limits = (math.radians(360.0), math.radians(360.0), math.radians(200.0))
    version = "4.6.0"
    flight_sw_version = (4 << 24) | (6 << 16) | (0 << 8) | 255

    def param_specs(self) -> list[ParamSpec]:
        hover = round(min(0.6875, self.true_hover * 1.08), 3)
        return [
            ParamSpec("GUID_TIMEOUT", REAL32, 3.0, 0.1, 5.0, "guided setpoint timeout [s]"),
            ParamSpec("GUID_OPTIONS", INT32, 0, 0, 65535, "guided options (bit 3: thrust instead of climb rate)"),
            ParamSpec("MOT_THST_HOVER", REAL32, hover, 0.125, 0.6875, "hover collective the loops assume [-]"),
            ParamSpec("WPNAV_SPEED_UP", REAL32, 250.0, 10.0, 1000.0, "climb speed [cm/s]"),
            ParamSpec("WPNAV_SPEED_DN", REAL32, 150.0, 10.0, 500.0, "descent speed [cm/s]"),
            ParamSpec("PILOT_SPEED_UP", REAL32, 250.0, 50.0, 500.0, "pilot climb speed [cm/s]"),
            ParamSpec("PILOT_SPEED_DN", REAL32, 0.0, 0.0, 500.0, "pilot descent speed [cm/s] (0: PILOT_SPEED_UP)"),
            ParamSpec("LAND_SPEED", REAL32, 50.0, 30.0, 200.0, "final landing speed [cm/s]"),
            ParamSpec("DISARM_DELAY", INT32, 10, 0, 127, "auto-disarm delay when landed [s]"),
            ParamSpec("ARMING_CHECK", INT32, 1, 0, 1048575, "pre-arm checks"),
            ParamSpec("FS_GCS_ENABLE", INT32, 0, 0, 7, "GCS failsafe"),
            ParamSpec("ANGLE_MAX", REAL32, 3000.0, 1000.0, 8000.0, "max lean angle [cdeg]"),
            ParamSpec("MOT_SPOOL_TIME", REAL32, 0.5, 0.05, 2.0, "spool-up time [s]"),
            ParamSpec("FRAME_CLASS", INT32, 1, 0, 20, "frame class (1 quad)"),
            ParamSpec("FRAME_TYPE", INT32, 1, 0, 20, "frame type (1 X)"),
            ParamSpec("SYSID_THISMAV", INT32, 1, 1, 255, "MAVLink system id"),
        ]

    def initial_mode(self) -> str:
        return "STABILIZE"

    def hover_param(self) -> float:
        return self.params["MOT_THST_HOVER"]

    def mode_number(self, mode: str) -> int:
        return ARDUCOPTER_MODES[mode]

    def heartbeat(self, now: float) -> tuple[int, int, int]:
        base = 1 | 16  # CUSTOM_MODE_ENABLED | STABILIZE_ENABLED
        if self.armed:
            base |= 128
        if self.mode in ("GUIDED", "GUIDED_NOGPS", "RTL", "AUTO", "LOITER", "BRAKE", "LAND", "POSHOLD"):
            base |= 8
        if self.mode in ("STABILIZE", "ALT_HOLD", "LOITER", "POSHOLD"):
            base |= 64
        if now < self.boot.telemetry:
            status = 1
        elif self.failsafe_active:
            status = 5
        else:
            status = 4 if self.armed else 3
        return base, self.mode_number(self.mode), status

    def behaviour(self) -> str:
        return _BEHAVIOUR.get(self.mode, "hold")

    # ------------------------------------------------------------------ modes
    def set_mode_request(self, p1: float, p2: float, p3: float, now: float) -> tuple[int, str | None]:
        if not int(p1) & 1:
            self.counters.commands_refused += 1
            return Result.FAILED, "Mode change failed: custom mode flag not set"
        return self.switch_number(int(p2), now)

    def switch_number(self, number: int, now: float) -> tuple[int, str | None]:
        name = _NAMES.get(number)
        if name is None or name not in _SUPPORTED:
            self.counters.commands_refused += 1
            return Result.FAILED, f"Flight mode change failed: mode {number} not available"
        if now < self.boot.mode_ignore:
            return Result.ACCEPTED, None  # acknowledged, not applied: the real one's first second
        if name in _NEEDS_POSITION and not self.position_valid(now):
            self.counters.commands_refused += 1
            return Result.FAILED, f"Flight mode change failed: {name} requires position"
        if name == self.mode:
            return Result.ACCEPTED, None
        self._enter(name, now)
        self.failsafe_active = False
        self.fs.extra.pop("timeout_logged", None)
        if name in ("GUIDED", "GUIDED_NOGPS"):
            self.setpoint = None  # guided init: hold / level until a setpoint arrives
        return Result.ACCEPTED, None

    def mode_allows_arming(self, now: float) -> tuple[bool, str]:
        if self.mode not in _ARMABLE:
            return False, "Mode not armable"
        if self.mode in _NEEDS_POSITION and not self.position_valid(now):
            return False, "Need Position Estimate"
        return True, ""

    def is_armable(self, now: float) -> tuple[bool, str]:
        if self.params["ARMING_CHECK"] != 0 and now < self.boot.armable:
            return False, "EKF3 still initialising" if now >= self.boot.position else "AHRS: waiting for home"
        return True, ""

    def refuse_arm(self, why: str) -> tuple[int, str]:
        self.counters.commands_refused += 1
        return Result.FAILED, (f"Arm: {why}" if why == "Mode not armable" else f"PreArm: {why}")

    def refuse_disarm_in_air(self) -> tuple[int, str]:
        self.counters.commands_refused += 1
        return Result.FAILED, "Disarm: not landed"

    def armed_text(self) -> str:
        return "Arming motors"

    def takeoff(self, altitude_rel: float, home_alt: float, now: float) -> tuple[int, str | None]:
        """MAV_CMD_NAV_TAKEOFF (param 7 = altitude above home [m]) in GUIDED, armed."""
        if self.mode != "GUIDED" or not self.armed or not math.isfinite(altitude_rel) or altitude_rel <= 0:
            self.counters.commands_refused += 1
            return Result.FAILED, "Takeoff: needs GUIDED, armed and an altitude > 0"
        self.fs.takeoff_alt = -altitude_rel
        self.fs.hold_pos = None
        self.fs.extra["takeoff"] = True
        self.setpoint = None
        return Result.ACCEPTED, None

    def land_speed(self) -> float:
        return self.params["LAND_SPEED"] / 100.0

    def no_rc_descent_speed(self) -> float:
        dn = self.params["PILOT_SPEED_DN"]
        return (dn if dn > 0 else self.params["PILOT_SPEED_UP"]) / 100.0

    def spool_factor(self, now: float, collective: float) -> float:
        fs = self.fs
        if fs.first_thrust_at is None:
            if collective <= 0.0:
                return 0.0
            fs.first_thrust_at = now
        if self.boot.spool <= 0.0:
            return 1.0
        return max(0.0, min(1.0, (now - fs.first_thrust_at) / self.boot.spool))

    # ------------------------------------------------------------------ setpoints
    def _guided_init(self, why: str) -> str:
        self.setpoint = None
        self.fs.hold_pos = None
        self.counters.setpoints_rejected += 1
        return why

    def attitude_target(
        self, type_mask: int, q: Quat, rates: Vec3, thrust: float, thrust_body: Vec3, now: float
    ) -> str | None:
        if self.mode not in ("GUIDED", "GUIDED_NOGPS"):
            self.counters.setpoints_ignored_mode += 1
            return None  # silently ignored outside guided, as the real one
        if not all(math.isfinite(v) for v in (*q, *rates, thrust)):
            return self._guided_init("SET_ATTITUDE_TARGET with NaN/Inf refused: guided re-initialised")
        if type_mask & 64:
            return self._guided_init("SET_ATTITUDE_TARGET: THROTTLE_IGNORE not accepted: guided re-initialised")
        attitude_ignore = bool(type_mask & 128)
        ignored = [bool(type_mask & b) for b in (1, 2, 4)]
        if any(ignored) and not all(ignored):
            return self._guided_init("SET_ATTITUDE_TARGET: give all three rates or none: guided re-initialised")
        rates_given = not any(ignored)
        if attitude_ignore and not rates_given:
            return self._guided_init("SET_ATTITUDE_TARGET: neither attitude nor rates: guided re-initialised")
        if rates_given and any(abs(r) > self.max_setpoint_rate for r in rates):
            return self._guided_init("SET_ATTITUDE_TARGET rates out of range: guided re-initialised")
        qn: Quat = (1.0, 0.0, 0.0, 0.0)
        if not attitude_ignore:
            n = math.sqrt(sum(v * v for v in q))
            if abs(n - 1.0) > 1e-3:
                return self._guided_init("SET_ATTITUDE_TARGET quaternion not unit: guided re-initialised")
            qn = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
        if int(self.params["GUID_OPTIONS"]) & 8:
            value = max(-1.0, min(1.0, thrust))
            kind_thrust = True
        else:
            t = max(0.0, min(1.0, thrust))
            if t == 0.5:
                value = 0.0
            elif t > 0.5:
                value = (t - 0.5) * 2.0 * self.params["WPNAV_SPEED_UP"] / 100.0
            else:
                value = -(0.5 - t) * 2.0 * self.params["WPNAV_SPEED_DN"] / 100.0
            kind_thrust = False
        self._note_stream(now)
        self.setpoint = Setpoint("rates" if attitude_ignore else "attitude", now,
                                 tuple(rates) if rates_given else (0.0, 0.0, 0.0), qn, value,
                                 rates_given=rates_given, attitude_given=not attitude_ignore, raw_thrust=kind_thrust)
        self.fs.extra.pop("timeout_logged", None)
        self.fs.extra.pop("takeoff", None)  # GUIDED switches to angle control on the first attitude target
        self.counters.setpoints_accepted += 1
        return None

    # ------------------------------------------------------------------ behaviours
    def personality_behaviour(self, beh: str, now: float, est: Estimate) -> tuple[float, float, float, float] | None:
        if beh != "guided":
            return self._idle()
        fs = self.fs
        sp = self.setpoint
        if fs.extra.get("takeoff"):
            if self.landed and fs.takeoff_alt >= -0.05:
                return self._idle()
            hp = self._capture_hold(est)
            return self._position_hold(est, (hp[0], hp[1], fs.takeoff_alt), fs.hold_yaw)
        if sp is None:
            if self.landed:
                return self._idle()
            if self.mode == "GUIDED":
                hp = self._capture_hold(est)
                return self._position_hold(est, hp, fs.hold_yaw)
            return self._level_climb(est, 0.0)
        timeout = self.params["GUID_TIMEOUT"]
        raw_thrust = sp.raw_thrust
        if now - sp.t > timeout:
            if not fs.extra.get("timeout_logged"):
                fs.extra["timeout_logged"] = True
                self.failsafe_time = now
                self.counters.failsafes += 1
            if self.landed:
                return self._idle()
            return self._level_climb(est, 0.0)
        if self.landed and not raw_thrust and sp.thrust <= 0.0:
            return self._idle()
        if self.landed and raw_thrust and sp.thrust <= 0.05:
            return self._idle()
        if raw_thrust:
            coll = max(0.0, sp.thrust)
            if sp.kind == "rates":
                return self._rates_to_controls(sp.rates, coll, est)
            return self._attitude(sp.quaternion, coll, est, sp.rates)
        if sp.kind == "rates":
            return self._level_climb(est, sp.thrust, rates_sp=sp.rates)
        return self._level_climb(est, sp.thrust, q_sp=sp.quaternion)

    def check_auto_disarm(self, now: float) -> None:
        if not self.armed or not self.landed:
            return
        delay = self.params["DISARM_DELAY"]
        if delay <= 0:
            return
        idle = sum(self.motor_thrust_rel) < 0.05
        if idle:
            since = self.fs.extra.setdefault("idle_since", now)
            if now - since > delay:
                self.disarm(now, "auto-disarm: landed")
        else:
            self.fs.extra.pop("idle_since", None)
        if self.mode == "LAND" and self.fs.has_flown:
            self.disarm(now, "landed")

    def check_failsafe(self, now: float) -> None:
        return None

