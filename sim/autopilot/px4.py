"""PX4 personality (multicopter, as PX4 v1.13 / v1.15 SITL behave on the MAVLink API link).

* HEARTBEAT autopilot 12 (MAV_AUTOPILOT_PX4), type 2; custom_mode = main << 16 | sub << 24; boots in AUTO.LOITER.
* OFFBOARD (main 6) is entered only while setpoints stream: at least 2 setpoints with gaps ≤ 0.5 s (> 2 Hz) and
  the last one no older than COM_OF_LOSS_T; otherwise DO_SET_MODE gets TEMPORARILY_REJECTED and a STATUSTEXT.
  (Streaming ≥ 1 s before switching, as recommended, is always enough.)
* SET_ATTITUDE_TARGET (any mode keeps the offboard signal alive; it is flown only in OFFBOARD): body rates if
  roll and pitch rates are not ignored and ATTITUDE_IGNORE is set, attitude otherwise; ``thrust`` is the
  normalised collective 0..1 (thrust_body z, negated, when THRUST_BODY_SET is set with an attitude).
* SET_ACTUATOR_CONTROL_TARGET group 0 (roll, pitch, yaw −1..1, thrust 0..1 through the PX4 mixer) is obeyed with
  ``version="1.13"`` and silently dropped with ``"1.15"`` (removed from PX4 before v1.14).
* Offboard loss: no setpoint for COM_OF_LOSS_T [s] in OFFBOARD → COM_OBL_RC_ACT (0 Position, 1 Altitude,
  2 Manual: with no RC these fall back to Hold; 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm).
* Auto-disarm: COM_DISARM_PRFLT [s] after arming without taking off, COM_DISARM_LAND [s] after landing.
* Manual modes need RC, which the emulator never has: they are TEMPORARILY_REJECTED.
* PX4's uORB inputs (its Zenoh bridge, :mod:`sim.emulator.zenoh`; ``version="main"``): ``offboard_control_mode``
  is the offboard signal (it streams, > 2 Hz, for OFFBOARD to be entered; COM_OF_LOSS_T after the last one the
  failsafe acts) and says which setpoint is flown: ``thrust_and_torque`` (``vehicle_torque_setpoint`` and
  ``vehicle_thrust_setpoint``, normalised, body FRD, through PX4's control allocation from the ``CA_ROTOR*``
  parameters, :mod:`sim.autopilot.allocation`; mc_rate_control bypassed) or ``direct_actuator``
  (``actuator_motors`` to the motors as they are). The ``CA_ROTOR*`` parameters (main only) are derived from the
  vehicle file, so that the allocation is exact for the emulated airframe.
"""

from __future__ import annotations

import math

from offboard.link.mavlink import PX4_MODES
from offboard.physics.rotations import Quat, Vec3
from sim.autopilot.allocation import px4_mixer, rotor_params
from sim.autopilot.control import Mixer, PX4YawRate
from sim.autopilot.core import Autopilot, Estimate, Result, Setpoint, Severity
from sim.autopilot.params import INT32, REAL32, ParamSpec

__all__ = ["PX4"]

_MANUAL = ("MANUAL", "ALTCTL", "POSCTL", "STABILIZED", "ACRO")
_BEHAVIOUR = {
    "AUTO.LOITER": "hold",
    "AUTO.READY": "hold",
    "AUTO.LAND": "land",
    "AUTO.TAKEOFF": "takeoff",
    "AUTO.RTL": "rtl",
    "OFFBOARD": "offboard",
    "POSCTL": "hold",
    "ALTCTL": "hold",
}


class PX4(Autopilot):
    """Emulated PX4; ``version`` is ``"1.13"``, ``"1.15"`` or ``"main"`` (behaves as 1.15, reports 0.0.0)."""

    name = "px4"
    mav_autopilot = 12
    rate_gains_att = (6.5, 6.5, 2.8)
    rate_limits = (math.radians(220.0), math.radians(220.0), math.radians(200.0))

    def __init__(self, *args, version: str = "1.15",
                 yaw_rate: tuple[float, float, float, float, float] | None = None, **kwargs) -> None:
        """``yaw_rate``: the yaw axis as PX4's own rate controller with these MC_YAWRATE_P, _I, _K, MC_YR_INT_LIM
        and MC_YAW_TQ_CUTOFF [Hz] (:class:`~sim.autopilot.control.PX4YawRate`); None: the loop of ``rate_loop``
        on every axis."""
        if version not in ("1.13", "1.15", "main"):
            raise ValueError(f"PX4 version must be '1.13', '1.15' or 'main', got {version!r}")
        self.version = version
        super().__init__(*args, **kwargs)
        if yaw_rate is not None:
            self.rate_ctrl = PX4YawRate(self.rate_ctrl, self.mixer.unit_yaw, self.h, yaw_rate)
        self.offboard_flags: frozenset[str] = frozenset()  # what the last offboard_control_mode set (uORB inputs)
        self._torque_thrust: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # normalised r, p, y, T
        self._motors: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self._alloc_key: tuple[float, ...] | None = None
        self._alloc: Mixer | None = None

    # ------------------------------------------------------------------ identity
    @property
    def flight_sw_version(self) -> int:
        """AUTOPILOT_VERSION.flight_sw_version; ``"main"`` is PX4 built from a tree without git tags: 0.0.0."""
        if self.version == "main":
            return 0
        minor, patch = (13, 3) if self.version == "1.13" else (15, 0)
        return (1 << 24) | (minor << 16) | (patch << 8) | 255

    def param_specs(self) -> list[ParamSpec]:
        af = self.airframe
        return [
            ParamSpec("COM_OF_LOSS_T", REAL32, 1.0, 0.0, 60.0, "offboard loss timeout [s]"),
            ParamSpec("COM_OBL_RC_ACT", INT32, 0, 0, 7, "offboard loss action"),
            ParamSpec("COM_DISARM_PRFLT", REAL32, 10.0, -1.0, 20.0, "auto-disarm before takeoff [s]"),
            ParamSpec("COM_DISARM_LAND", REAL32, 2.0, -1.0, 20.0, "auto-disarm after landing [s]"),
            ParamSpec("COM_RC_IN_MODE", INT32, 4, 0, 4, "RC input mode (4: none)"),
            ParamSpec("COM_ARM_WO_GPS", INT32, 1, 0, 1, "allow arming without GPS"),
            ParamSpec("MPC_THR_HOVER", REAL32, 0.5, 0.1, 0.8, "hover thrust the position loops assume [-]"),
            ParamSpec("MPC_LAND_SPEED", REAL32, 0.7, 0.6, 10.0, "landing descent speed [m/s]"),
            ParamSpec("MPC_Z_VEL_MAX_UP", REAL32, 3.0, 0.5, 8.0, "max climb speed [m/s]"),
            ParamSpec("MPC_Z_VEL_MAX_DN", REAL32, 1.5, 0.5, 4.0, "max descent speed [m/s]"),
            ParamSpec("MPC_XY_VEL_MAX", REAL32, 12.0, 0.0, 20.0, "max horizontal speed [m/s]"),
            ParamSpec("MPC_TKO_SPEED", REAL32, 1.5, 1.0, 5.0, "takeoff climb speed [m/s]"),
            ParamSpec("MIS_TAKEOFF_ALT", REAL32, 2.5, 0.0, 100.0, "takeoff altitude above home [m]"),
            ParamSpec("MC_ROLL_P", REAL32, 6.5, 0.0, 12.0, "roll attitude gain [1/s]"),
            ParamSpec("MC_PITCH_P", REAL32, 6.5, 0.0, 12.0, "pitch attitude gain [1/s]"),
            ParamSpec("MC_YAW_P", REAL32, 2.8, 0.0, 5.0, "yaw attitude gain [1/s]"),
            ParamSpec("THR_MDL_FAC", REAL32, af.thrust_model_factor, 0.0, 1.0, "thrust model factor [-]"),
            ParamSpec("SIH_T_MAX", REAL32, af.max_thrust, 0.0, 100.0, "max thrust per rotor [N]"),
            ParamSpec("MAV_SYS_ID", INT32, 1, 1, 250, "MAVLink system id"),
            ParamSpec("SYS_AUTOSTART", INT32, 4001, 0, 9999999, "airframe"),
            *(self._ca_specs() if self.version == "main" else ()),
        ]

    def _ca_specs(self) -> list[ParamSpec]:
        """CA_ROTOR* from the vehicle file (see the module docstring); 1.13 and 1.15 list none (unchanged)."""
        specs = []
        for name, v in rotor_params(self.airframe).items():
            if name == "CA_ROTOR_COUNT":
                specs.append(ParamSpec(name, INT32, v, 0, 12, "number of rotors"))
            elif name.endswith(("_KM",)):
                specs.append(ParamSpec(name, REAL32, v, -1.0, 1.0, "rotor moment coefficient [m], +CCW"))
            elif name.endswith("_CT"):
                specs.append(ParamSpec(name, REAL32, v, 0.0, 100.0, "rotor thrust coefficient [N]"))
            else:
                specs.append(ParamSpec(name, REAL32, v, -100.0, 100.0, "rotor position [m], body FRD"))
        return specs

    def allocation(self) -> Mixer:
        """PX4's control allocation of normalised torque and thrust from the current CA_ROTOR* values."""
        names = [n for n in self.params.names if n.startswith("CA_ROTOR")]
        if not names:
            return self.mixer
        key = tuple(self.params[n] for n in names)
        if key != self._alloc_key:
            try:
                self._alloc = px4_mixer({n: self.params[n] for n in names}, self.airframe.thrust_model_factor)
            except ValueError as exc:  # a geometry the allocator cannot use: keep the last good one, say so
                self.say(Severity.CRITICAL, f"Control allocation: {exc}"[:50])
                if self._alloc is None:
                    self._alloc = self.mixer
            self._alloc_key = key
        assert self._alloc is not None
        return self._alloc

    def initial_mode(self) -> str:
        return "AUTO.LOITER"

    def hover_param(self) -> float:
        return self.params["MPC_THR_HOVER"]

    def mode_number(self, mode: str) -> int:
        main, sub = PX4_MODES[mode]
        return (main << 16) | (sub << 24)

    def heartbeat(self, now: float) -> tuple[int, int, int]:
        base = 1  # CUSTOM_MODE_ENABLED
        if self.armed:
            base |= 128
        if self.mode.startswith("AUTO") or self.mode == "OFFBOARD":
            base |= 4 | 8 | 16  # AUTO, GUIDED, STABILIZE
        elif self.mode in ("POSCTL", "ALTCTL"):
            base |= 16 | 64
        if now < self.boot.telemetry:
            status = 1  # MAV_STATE_BOOT
        elif self.failsafe_active:
            status = 5  # CRITICAL
        else:
            status = 4 if self.armed else 3
        return base, self.mode_number(self.mode), status

    def behaviour(self) -> str:
        return _BEHAVIOUR.get(self.mode, "hold")

    # ------------------------------------------------------------------ modes
    def set_mode_request(self, p1: float, p2: float, p3: float, now: float) -> tuple[int, str | None]:
        if not int(p1) & 1:
            self.counters.commands_refused += 1
            return Result.DENIED, "Mode change denied: custom mode flag not set"
        main, sub = int(p2), int(p3)
        name = next((n for n, ms in PX4_MODES.items() if ms == (main, sub)), None)
        if name is None and main == 4 and sub == 0:
            name = "AUTO.LOITER"
        if name is None:
            self.counters.commands_refused += 1
            return Result.DENIED, f"Mode change denied: unknown mode {main}/{sub}"
        return self.switch(name, now)

    def switch(self, name: str, now: float, est: Estimate | None = None) -> tuple[int, str | None]:
        if name == self.mode:
            return Result.ACCEPTED, None
        if name in _MANUAL and name not in ("POSCTL", "ALTCTL"):
            self.counters.commands_refused += 1
            return Result.TEMPORARILY_REJECTED, f"Switching to {name} is currently not available (no RC)"
        if name in ("POSCTL", "ALTCTL"):
            self.counters.commands_refused += 1
            return Result.TEMPORARILY_REJECTED, f"Switching to {name} is currently not available (no RC)"
        if name == "OFFBOARD" and not self._offboard_available(now):
            self.counters.commands_refused += 1
            return Result.TEMPORARILY_REJECTED, "Switching to Offboard is currently not available"
        if name in ("AUTO.LOITER", "AUTO.RTL", "AUTO.TAKEOFF", "AUTO.MISSION") and not self.position_valid(now):
            self.counters.commands_refused += 1
            return Result.TEMPORARILY_REJECTED, f"Switching to {name} is currently not available (no position)"
        if name == "AUTO.MISSION":
            self.counters.commands_refused += 1
            return Result.TEMPORARILY_REJECTED, "Mission rejected: no mission"
        if name == "AUTO.TAKEOFF":
            self.fs.takeoff_alt = -self.params["MIS_TAKEOFF_ALT"]
        self._enter(name, now)
        self.failsafe_active = False
        return Result.ACCEPTED, None

    def _offboard_available(self, now: float) -> bool:
        sp = self.setpoint
        if sp is None or self.stream_count < 2:
            return False
        if sp.kind == "actuator" and self.version != "1.13":
            return False
        return now - sp.t <= min(0.5, self.params["COM_OF_LOSS_T"])

    def mode_allows_arming(self, now: float) -> tuple[bool, str]:
        if self.mode == "OFFBOARD" and not self.offboard_signal_ok(now, self.params["COM_OF_LOSS_T"]):
            return False, "no offboard signal"
        if self.mode in ("AUTO.LAND", "AUTO.RTL"):
            return False, f"not armable in {self.mode}"
        return True, ""

    def is_armable(self, now: float) -> tuple[bool, str]:
        if now < self.boot.armable:
            return False, "system not ready (preflight checks)"
        return True, ""

    def takeoff(self, altitude_amsl: float, home_alt: float, now: float) -> tuple[int, str | None]:
        """MAV_CMD_NAV_TAKEOFF: AUTO.TAKEOFF to ``altitude_amsl`` (NaN: MIS_TAKEOFF_ALT above home)."""
        if not self.position_valid(now):
            return Result.TEMPORARILY_REJECTED, "Takeoff denied: no position"
        res, why = self.switch("AUTO.TAKEOFF", now)
        if res == Result.ACCEPTED and math.isfinite(altitude_amsl):
            self.fs.takeoff_alt = -(altitude_amsl - home_alt)
        return res, why

    def on_takeoff_done(self, now: float) -> None:
        self._enter("AUTO.LOITER", now)

    def land_speed(self) -> float:
        return self.params["MPC_LAND_SPEED"]

    # ------------------------------------------------------------------ setpoints
    def attitude_target(
        self, type_mask: int, q: Quat, rates: Vec3, thrust: float, thrust_body: Vec3, now: float
    ) -> str | None:
        attitude = not type_mask & 128
        body_rates = not type_mask & 1 and not type_mask & 2
        thrust_used = not type_mask & 64
        body_thrust = thrust_used and attitude and bool(type_mask & 32)
        # only the fields the mask uses must be finite (PX4 never reads the others)
        rates_used = [*(() if attitude else rates[:2]), *(() if type_mask & 4 else rates[2:])]
        used = [*(q if attitude else ()), *rates_used,
                *(thrust_body if body_thrust else ((thrust,) if thrust_used else ()))]
        if not all(math.isfinite(v) for v in used):
            self.counters.setpoints_rejected += 1
            return "SET_ATTITUDE_TARGET with NaN/Inf refused"
        if not attitude and not body_rates:
            self.counters.setpoints_rejected += 1
            return "SET_ATTITUDE_TARGET ignores both attitude and rates"
        if (any(abs(r) > self.max_setpoint_rate for r in rates_used)
                or (thrust_used and not body_thrust and not -1.0 <= thrust <= 1.0)):
            self.counters.setpoints_rejected += 1
            return "SET_ATTITUDE_TARGET out of range (|rate| > 2000 deg/s or |thrust| > 1)"
        if not thrust_used:  # THROTTLE_IGNORE: PX4's setpoint struct is zero-initialised: thrust 0
            T = 0.0
        elif body_thrust:
            T = max(0.0, min(1.0, -thrust_body[2]))
        else:
            T = max(0.0, thrust)
        self._note_stream(now)
        if attitude:
            n = math.sqrt(sum(v * v for v in q))
            if not 0.9 < n < 1.1:
                self.counters.setpoints_rejected += 1
                return "SET_ATTITUDE_TARGET quaternion is not unit length"
            qn = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
            yaw_rate = 0.0 if type_mask & 4 else rates[2]
            self.setpoint = Setpoint("attitude", now, (0.0, 0.0, yaw_rate), qn, T, rates_given=True,
                                     attitude_given=True)
        else:
            r = (rates[0], rates[1], 0.0 if type_mask & 4 else rates[2])
            self.setpoint = Setpoint("rates", now, r, thrust=T)
        self.counters.setpoints_accepted += 1
        return None

    def actuator_target(self, group: int, controls: list[float], now: float) -> str | None:
        if self.version != "1.13":
            self.counters.setpoints_unsupported += 1
            return None  # dropped silently, as PX4 >= 1.14 does
        if group != 0:
            self.counters.setpoints_rejected += 1
            return f"SET_ACTUATOR_CONTROL_TARGET group {group} not supported (use group 0)"
        c = [float(v) for v in controls[:4]]
        if not all(math.isfinite(v) for v in c):
            self.counters.setpoints_rejected += 1
            return "SET_ACTUATOR_CONTROL_TARGET with NaN/Inf refused"
        if any(abs(v) > 1.0 for v in c[:3]) or not 0.0 <= c[3] <= 1.0:
            self.counters.setpoints_rejected += 1
            return "SET_ACTUATOR_CONTROL_TARGET out of range (torques -1..1, thrust 0..1)"
        self._note_stream(now)
        self.setpoint = Setpoint("actuator", now, controls=(c[0], c[1], c[2], c[3]))
        self.counters.setpoints_accepted += 1
        return None

    # ------------------------------------------------------------------ uORB inputs (the Zenoh bridge)
    def offboard_control_mode(self, flags: frozenset[str], now: float) -> str | None:
        """``offboard_control_mode`` with the set ``flags`` (field names that are true): the offboard signal, and
        which setpoint OFFBOARD flies; returns a refusal reason or None."""
        if "thrust_and_torque" in flags:
            kind, controls = "torque", self._torque_thrust
        elif "direct_actuator" in flags:
            kind, controls = "motors", self._motors
        else:
            self.counters.setpoints_unsupported += 1
            return "offboard_control_mode: only thrust_and_torque or direct_actuator is emulated"
        self._note_stream(now)
        self.offboard_flags = flags
        self.setpoint = Setpoint(kind, now, controls=controls)
        return None

    def thrust_torque_setpoint(self, torque: Vec3 | None, thrust: Vec3 | None, now: float) -> str | None:
        """``vehicle_torque_setpoint`` / ``vehicle_thrust_setpoint`` xyz (normalised, body FRD; thrust z negative
        up); one of them may be None. Clipped to [-1, 1] as the allocator's input; the collective is −thrust z
        (a quadrotor has no x, y thrust). Refused if not finite."""
        vals = [*(torque or ()), *(thrust or ())]
        if not all(math.isfinite(v) for v in vals):
            self.counters.setpoints_rejected += 1
            return "thrust/torque setpoint with NaN/Inf refused"
        r, p, y, T = self._torque_thrust
        if torque is not None:
            r, p, y = (max(-1.0, min(1.0, v)) for v in torque)
        if thrust is not None:
            T = max(0.0, min(1.0, -thrust[2]))
        self._torque_thrust = (r, p, y, T)
        sp = self.setpoint
        if sp is not None and sp.kind == "torque":
            sp.controls = self._torque_thrust
        self.counters.setpoints_accepted += 1
        return None

    def actuator_motors(self, controls: list[float], now: float) -> str | None:
        """``actuator_motors.control`` [0..1] of the four motors (the rest unused); refused if not finite."""
        c = [float(v) for v in controls[:4]]
        if len(c) < 4 or not all(math.isfinite(v) for v in c):
            self.counters.setpoints_rejected += 1
            return "actuator_motors with NaN/Inf (or fewer than 4 motors) refused"
        self._motors = (c[0], c[1], c[2], c[3])
        sp = self.setpoint
        if sp is not None and sp.kind == "motors":
            sp.controls = self._motors
        self.counters.setpoints_accepted += 1
        return None

    # ------------------------------------------------------------------ failsafes
    def check_failsafe(self, now: float) -> None:
        if self.mode != "OFFBOARD":
            return
        sp = self.setpoint
        if sp is not None and now - sp.t <= self.params["COM_OF_LOSS_T"]:
            return
        action = int(self.params["COM_OBL_RC_ACT"])
        self.counters.failsafes += 1
        self.failsafe_time = now
        self.failsafe_active = True
        self.say(Severity.WARNING, "Failsafe activated: offboard control lost")
        if action in (6, 7):
            self._enter("AUTO.LOITER", now)
            if self.armed:
                self.disarm(now, "offboard loss: terminate" if action == 6 else "offboard loss: disarm")
            return
        target = {3: "AUTO.RTL", 4: "AUTO.LAND"}.get(action, "AUTO.LOITER")
        self._enter(target, now)

    def check_auto_disarm(self, now: float) -> None:
        if not self.armed or not self.landed:
            return
        fs = self.fs
        if not fs.has_flown:
            t = self.params["COM_DISARM_PRFLT"]
            if t > 0 and now - fs.armed_at > t:
                self.disarm(now, "auto-disarm: no takeoff")
        else:
            t = self.params["COM_DISARM_LAND"]
            if t > 0 and fs.landed_since is not None and now - fs.landed_since > t:
                self.disarm(now, "auto-disarm: landed")
