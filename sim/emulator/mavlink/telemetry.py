"""Outbound MAVLink of the emulator: every streamed or requested message built from the estimate and the
autopilot state (simulated-clock timestamps), and the truth link's TRUTH / EMUSTATS arrays.

:class:`Telemetry` is one part of the MAVLink side (:class:`sim.emulator.mavlink.side.MavlinkSide`); it reads
the :class:`~sim.emulator.core.Vehicle` it is given and sends on its :class:`~sim.emulator.mavlink.links.Links`."""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as apm_dialect

from offboard.physics.rotations import euler_from_quat
from sim.emulator.config import mavlink_clock_off
from sim.emulator.core import Vehicle
from sim.emulator.defs import NEEDS_POSITION, STATS_ORDER
from sim.emulator.mavlink.frames import FrameEncoder
from sim.emulator.mavlink.links import EmuLink, Links
from sim.scheduler import Scheduler

_NAN = float("nan")
_ZEROS52 = (0.0,) * 52
_LOCAL_POSITION = frozenset({"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ODOMETRY"})
# every message Telemetry.contents gives; built by sim.emulator.mavlink.frames, packed by the codec (pymavlink)
_FRAMED = frozenset({"HEARTBEAT", "TRUTH", "EMUSTATS", "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED",
                     "FT_SENSOR", "HIGHRES_IMU", "ODOMETRY", "GLOBAL_POSITION_INT", "SYS_STATUS",
                     "EXTENDED_SYS_STATE", "SERVO_OUTPUT_RAW", "ACTUATOR_OUTPUT_STATUS", "HOME_POSITION", "TIMESYNC",
                     "ESTIMATOR_STATUS"})


class Telemetry:
    """Message builders and state reports of one emulator.

    Parameters
    ----------
    vehicle : Vehicle
        Whose state the messages report.
    links : Links
        Where they go.
    scheduler : Scheduler
        Told when an API-link ATTITUDE reaches the socket (lockstep).
    stats : callable
        ``stats() -> {name: value}``: every counter of the emulator (the EMUSTATS array, in ``STATS_ORDER``).
    """

    def __init__(self, vehicle: Vehicle, links: Links, scheduler: Scheduler,
                 stats: Callable[[], dict[str, float]]) -> None:
        self.vehicle = vehicle
        self.links = links
        self.scheduler = scheduler
        self._stats = stats
        # ATTITUDE on the API link is lockstep's clock unless PX4's Zenoh angular velocity is
        self.lockstep = scheduler.lockstep and not mavlink_clock_off(vehicle.cfg)
        rw = vehicle.real_world
        self.jitter = rw.jitter if rw is not None else 0.0
        self._seed = vehicle.cfg.seed
        self._jitter_rngs: dict[str, random.Random] = {}  # one per message: its draws do not depend on the others
        self._offsets: dict[str, float] = {}
        self._encoders: dict[int, FrameEncoder] = {}  # by id() of the codec's pymavlink dialect module

    def interval(self, name: str, interval: float) -> float:
        """Simulated time [s] to the next ``name`` of a stream of period ``interval`` [s]: the period, moved by
        the realistic world's telemetry jitter (each message a seeded uniform 0..jitter after its slot; each message
        name has its own generator, so a stream's offsets do not depend on when the others were requested)."""
        if self.jitter <= 0.0 or name in ("HEARTBEAT", "TRUTH", "EMUSTATS"):
            return interval
        rng = self._jitter_rngs.get(name)
        if rng is None:
            rng = self._jitter_rngs[name] = random.Random(f"{self._seed}:{name}")
        new = rng.uniform(0.0, self.jitter)
        old = self._offsets.get(name, 0.0)
        self._offsets[name] = new
        return interval + new - old

    def _emit(self, link: EmuLink, name: str) -> None:
        codec = link.sensor_codec if name == "FT_SENSOR" and link.sensor_codec is not None else \
            link.conn.codec  # type: ignore[union-attr]
        if name in _FRAMED:  # the message class from its field values (sim.emulator.mavlink.frames), pymavlink packs
            c = self.contents(name)
            if c is None:
                return
            kind, args = c
            enc = self._encoders.get(id(codec.module))
            if enc is None:
                enc = self._encoders[id(codec.module)] = FrameEncoder(codec.module)
            frame = enc.frame(codec, kind, args)
        else:
            msg = self.build(link.conn.mav, name)  # type: ignore[union-attr]
            if msg is None:
                return
            frame = codec.encode(msg)
        if name == "ATTITUDE" and link.role == "api" and self.lockstep:
            tb = int(args[0])
            self.links.send_frame(link, frame, on_sent=lambda: self.scheduler.attitude_delivered(tb, self.vehicle.t))
        else:
            self.links.send_frame(link, frame)

    def build(self, m: Any, name: str) -> Any | None:
        """The message ``name`` now, built with the pymavlink ``MAVLink`` object ``m`` (None when the boot stage
        or the personality does not provide it)."""
        if name in _FRAMED:
            c = self.contents(name)
            return None if c is None else getattr(m, f"{c[0]}_encode")(*c[1])
        ap, t = self.vehicle.ap, self.vehicle.t
        if name in NEEDS_POSITION and not ap.position_valid(t):
            return None
        if name == "EKF_STATUS_REPORT" and ap.name == "ardupilot" and t >= ap.boot.telemetry:
            return self._ekf_status()
        return None

    def contents(self, name: str) -> tuple[str, tuple[Any, ...]] | None:
        """(kind, field values) of the message ``name`` now — ``kind`` names pymavlink's ``<kind>_encode`` (and
        ``MAVLink_<kind>_message``), the values are its arguments in order — or None when the boot stage or the
        personality does not provide it. Every message but ArduPilot's EKF_STATUS_REPORT (see :meth:`build`)."""
        ap, t = self.vehicle.ap, self.vehicle.t
        if name == "HEARTBEAT":
            base, custom, status = ap.heartbeat(t)
            return "heartbeat", (ap.mav_type, ap.mav_autopilot, base, custom, status, 3)
        if name in ("TRUTH", "EMUSTATS"):
            return self._truth_contents(name)
        if t < ap.boot.telemetry:
            return None
        if name in NEEDS_POSITION and not ap.position_valid(t):
            return None
        if name in _LOCAL_POSITION and t < ap.boot.local_position:
            return None
        if name in ("ODOMETRY", "ESTIMATOR_STATUS") and ap.name != "px4":
            return None
        tb = round(t * 1000.0) & 0xFFFFFFFF  # t = k dt accumulated in floats: int() would give k - 1 at times
        tu = int(t * 1e6)
        e = self.vehicle.est_reported
        if name == "ATTITUDE":
            r, p, y = euler_from_quat(e.quaternion)
            return "attitude", (tb, r, p, y, *e.rates)
        if name == "ATTITUDE_QUATERNION":
            return "attitude_quaternion", (tb, *e.quaternion, *e.rates, [0.0, 0.0, 0.0, 0.0])
        if name == "LOCAL_POSITION_NED":
            return "local_position_ned", (tb, *e.position, *e.velocity)
        if name == "FT_SENSOR":
            return "debug_float_array", (tu, b"FT_SENSOR", 1, [*self._ft_reading(), *_ZEROS52])
        if name == "HIGHRES_IMU":
            return "highres_imu", self._imu(tu)
        if name == "ODOMETRY":
            cov = [_NAN] + [0.0] * 20
            return "odometry", (tu, 1, 1, *e.position, list(e.quaternion), *e.velocity, *e.rates, cov, cov, 0, 6, 100)
        if name == "GLOBAL_POSITION_INT":
            lat, lon, alt = self._global(e.position)
            yaw = euler_from_quat(e.quaternion)[2]
            hdg = round(math.degrees(yaw) * 100.0) % 36000
            v = e.velocity
            return "global_position_int", (tb, lat, lon, int(alt * 1000), int(-e.position[2] * 1000), _i16(v[0] * 100),
                                           _i16(v[1] * 100), _i16(v[2] * 100), hdg)
        if name == "SYS_STATUS":
            sensors = 1 | 2 | 4 | 8 | 32 | 0x8000 | 0x10000000
            armable, _ = ap.is_armable(t)
            health = sensors if armable else sensors & ~0x10000000
            return "sys_status", (sensors, sensors, health, 150, 16200, -1, 100, 0, 0, 0, 0, 0, 0)
        if name == "EXTENDED_SYS_STATE":
            return "extended_sys_state", (0, ap.landed_state())
        if name == "SERVO_OUTPUT_RAW":
            pwm = [int(1000 + 1000 * c) if ap.armed else 1000 for c in ap.motor_commands] + [0] * 4
            return "servo_output_raw", (tu & 0xFFFFFFFF, 0, *pwm)
        if name == "ACTUATOR_OUTPUT_STATUS":
            return "actuator_output_status", (tu, 0xF, list(ap.motor_commands) + [0.0] * 28)
        if name == "HOME_POSITION":
            lat, lon, alt = self.vehicle.home
            return "home_position", (int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 0.0, 0.0, 0.0,
                                     [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, tu)
        if name == "TIMESYNC":
            return "timesync", (0, int(t * 1e9))
        if name == "ESTIMATOR_STATUS":
            return self._accuracy(tu)
        return None

    def _accuracy(self, tu: int) -> tuple[str, tuple[Any, ...]]:
        """PX4's ESTIMATOR_STATUS from the estimate model's accuracy and test ratios."""
        est = self.vehicle.estimator
        acc_h, acc_v, _ = est.accuracy()
        r_vel, r_h, r_v = est.test_ratios()
        flags = 895  # attitude, velocity h/v, position rel/abs h, abs v, pred h rel/abs (as recorded on SIH)
        return "estimator_status", (tu, flags, r_vel, r_h, r_v, 0.05, 0.0, _NAN, acc_h, acc_v)

    def _ekf_status(self) -> Any:
        """ArduPilot's EKF_STATUS_REPORT (#193, its own ardupilotmega message, framed by the link's codec) from the
        estimate model's test ratios."""
        r_vel, r_h, r_v = self.vehicle.estimator.test_ratios()
        flags = 0x1 | 0x2 | 0x4 | 0x8 | 0x10 | 0x20 | 0x100 | 0x200  # EKF_* healthy estimate flags
        return apm_dialect.MAVLink_ekf_status_report_message(flags, math.sqrt(r_vel), math.sqrt(r_h), math.sqrt(r_v),
                                                             0.05, 0.0, 0.0)

    def _global(self, pos: tuple[float, float, float]) -> tuple[int, int, float]:
        lat0, lon0, alt0 = self.vehicle.home
        R = 6378137.0
        lat = lat0 + math.degrees(pos[0] / R)
        lon = lon0 + math.degrees(pos[1] / (R * math.cos(math.radians(lat0))))
        return int(lat * 1e7), int(lon * 1e7), alt0 - pos[2]

    def _imu(self, tu: int) -> tuple[Any, ...]:
        """HIGHRES_IMU's field values: the specific force of the true motion, the reported rates."""
        s = self.vehicle.body.flat
        w, x, y, z = s[6], s[7], s[8], s[9]
        ax, ay, az = self.vehicle.accel_world
        az -= self.vehicle.airframe.gravity
        # R^T a: specific force in body FRD
        fx = (1 - 2 * (y * y + z * z)) * ax + 2 * (x * y + w * z) * ay + 2 * (x * z - w * y) * az
        fy = 2 * (x * y - w * z) * ax + (1 - 2 * (x * x + z * z)) * ay + 2 * (y * z + w * x) * az
        fz = 2 * (x * z + w * y) * ax + 2 * (y * z - w * x) * ay + (1 - 2 * (x * x + y * y)) * az
        e = self.vehicle.est_reported
        alt = self.vehicle.home[2] - e.position[2]
        p_hpa = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588
        return (tu, fx, fy, fz, *e.rates, 0.21, 0.0, 0.42, p_hpa, 0.0, alt, 25.0, 0x1FFF, 0)

    def _ft_reading(self, noisy: bool = True) -> tuple[float, float, float, float, float, float]:
        """F/T sensor: contact force at the tip plus ``[[tool_wrench]]`` loads (body FRD, on the tool); with
        ``noisy`` False the exact value (no draw from the sensor's noise, whose sequence stays that of the
        streams)."""
        s = self.vehicle.body.flat
        pos, vel, q, w = (s[0], s[1], s[2]), (s[3], s[4], s[5]), (s[6], s[7], s[8], s[9]), (s[10], s[11], s[12])
        f = (0.0, 0.0, 0.0)
        c = (0.0, 0.0, 0.0)
        if self.vehicle.contact is not None:
            f = self.vehicle.contact.reading(pos, vel, q, w).force_tip_body
        if self.vehicle.tool_load is not None:
            ft, c = self.vehicle.tool_load.at_tip(self.vehicle.t, pos, vel, q, w)
            f = (f[0] + ft[0], f[1] + ft[1], f[2] + ft[2])
        return self.vehicle.ft.measure(f, c) if noisy else (*f, *c)

    def truth(self) -> dict[str, Any]:
        """The true state and the autopilot's status now (in-process API)."""
        s = self.vehicle.body.flat
        ap = self.vehicle.ap
        return {
            "t": self.vehicle.t, "position": s[0:3], "velocity": s[3:6], "quaternion": s[6:10], "rates": s[10:13],
            "armed": ap.armed, "landed": ap.landed, "mode": ap.mode, "custom_mode": ap.mode_number(ap.mode),
            "last_setpoint_time": ap.setpoint.t if ap.setpoint is not None else None,
            "failsafe_time": ap.failsafe_time, "estimate_position": self.vehicle.est.position,
            "motor_commands": list(ap.motor_commands),
        }

    def stats_vector(self) -> list[float]:
        """The counters in :data:`~sim.emulator.defs.STATS_ORDER` (the EMUSTATS DEBUG_FLOAT_ARRAY)."""
        st = self._stats()
        return [float(st.get(k, 0)) for k in STATS_ORDER]

    def send_truth_now(self, link: EmuLink) -> None:
        """One TRUTH sample now, outside the stream (a truth client's hello during a boot hold): drawing no random
        number, so it changes nothing else of the run."""
        kind, args = self._truth_contents("TRUTH", noisy=False)
        self.links.send(link, getattr(link.conn.mav, f"{kind}_encode")(*args))  # type: ignore[union-attr]

    def _truth_contents(self, name: str, noisy: bool = True) -> tuple[str, tuple[Any, ...]]:
        tu = int(self.vehicle.t * 1e6)
        if name == "EMUSTATS":
            v = self.stats_vector()
            return "debug_float_array", (tu, b"EMUSTATS", 3, v + [0.0] * (58 - len(v)))
        s = self.vehicle.body.flat
        ap = self.vehicle.ap
        ft = self._ft_reading(noisy)
        data = [*s, float(ap.armed), float(ap.landed), float(ap.mode_number(ap.mode)),
                ap.setpoint.t if ap.setpoint is not None else _NAN,
                ap.failsafe_time if ap.failsafe_time is not None else _NAN, ft[0], ft[1], ft[2], self.vehicle.t]
        return "debug_float_array", (tu, b"TRUTH", 2, data + [0.0] * (58 - len(data)))


def _i16(v: float) -> int:
    return max(-32768, min(32767, round(v)))
