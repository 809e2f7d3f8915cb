"""Emulator constants and link bookkeeping: ids, boot profiles, default stream rates, stream ids, homes; one
link's stream table and fault injectors; the emulator-level counters."""

from __future__ import annotations

import os
from dataclasses import dataclass

from offboard.link.mavlink import MavlinkCodec, MavlinkConnection, dialect
from offboard.link.urls import LinkUrl
from sim.autopilot.core import BootProfile
from sim.faults import FaultInjector

mav = dialect("common")
SYSID, COMPID = 1, 1
FT_COMPID = 158  # MAV_COMP_ID_PERIPHERAL: the force/torque sensor at the tool
EMU_CMD_CUT_LINK = 31010  # MAV_CMD_USER_1 on the truth link
# MAV_CMD_USER_2 on the API link: a lockstep client that leaves (``offboard fly --lockstep`` as it closes its link);
# simulated time free-runs at once instead of after --lockstep-timeout of wall time (the app's own constant:
# offboard.vehicle.mavlink_backend.LOCKSTEP_RELEASE_COMMAND)
EMU_CMD_LOCKSTEP_RELEASE = 31011

BOOT_PROFILES: dict[tuple[str, bool], BootProfile] = {
    ("px4", False): BootProfile(telemetry=0.2, position=0.3, armable=0.5),
    ("px4", True): BootProfile(telemetry=1.0, position=1.0, armable=5.0),
    ("ardupilot", False): BootProfile(telemetry=0.2, position=0.6, armable=1.0, mode_ignore=0.5, spool=0.5),
    ("ardupilot", True): BootProfile(telemetry=1.0, position=18.0, armable=22.0, mode_ignore=1.0, spool=2.5,
                                     local_position=37.0),
}

# Default stream rates [Hz] per link role: PX4 SITL's "onboard" set on the API link, lower ones for the GCS.
DEFAULT_RATES: dict[tuple[str, str], dict[str, float]] = {
    ("px4", "api"): {
        "HEARTBEAT": 1.0, "ATTITUDE": 100.0, "HIGHRES_IMU": 50.0, "ATTITUDE_QUATERNION": 50.0,
        "LOCAL_POSITION_NED": 30.0, "ODOMETRY": 30.0, "TIMESYNC": 10.0, "SYS_STATUS": 5.0,
        "EXTENDED_SYS_STATE": 5.0, "GLOBAL_POSITION_INT": 10.0, "SERVO_OUTPUT_RAW": 10.0,
        "ACTUATOR_OUTPUT_STATUS": 10.0, "HOME_POSITION": 0.5, "FT_SENSOR": 100.0, "ESTIMATOR_STATUS": 1.0,
    },
    ("px4", "gcs"): {
        "HEARTBEAT": 1.0, "ATTITUDE": 20.0, "ATTITUDE_QUATERNION": 10.0, "LOCAL_POSITION_NED": 5.0,
        "GLOBAL_POSITION_INT": 5.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "SERVO_OUTPUT_RAW": 1.0,
        "HOME_POSITION": 0.5,
    },
    ("ardupilot", "api"): {"HEARTBEAT": 1.0},
    ("ardupilot", "gcs"): {"HEARTBEAT": 1.0},
}
# REQUEST_DATA_STREAM groups (ArduPilot) -> messages
DATA_STREAM_GROUPS: dict[int, tuple[str, ...]] = {
    1: ("HIGHRES_IMU",),
    2: ("SYS_STATUS", "EXTENDED_SYS_STATE"),
    3: ("SERVO_OUTPUT_RAW",),
    6: ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"),
    10: ("ATTITUDE",),
    11: (),
    12: ("EKF_STATUS_REPORT",),
}
STREAM_IDS: dict[str, int] = {
    "HEARTBEAT": 0, "SYS_STATUS": 1, "ATTITUDE": 30, "ATTITUDE_QUATERNION": 31, "LOCAL_POSITION_NED": 32,
    "GLOBAL_POSITION_INT": 33, "SERVO_OUTPUT_RAW": 36, "HIGHRES_IMU": 105, "TIMESYNC": 111,
    "EXTENDED_SYS_STATE": 245, "HOME_POSITION": 242, "ODOMETRY": 331, "ACTUATOR_OUTPUT_STATUS": 375,
    "FT_SENSOR": 350, "ESTIMATOR_STATUS": 230, "EKF_STATUS_REPORT": 193,
}
ID_STREAMS = {v: k for k, v in STREAM_IDS.items()}
HOMES = {"px4": (47.397742, 8.545594, 488.0), "ardupilot": (-35.363262, 149.165237, 584.0)}
_NEEDS_POSITION = {"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ODOMETRY", "HOME_POSITION"}
_NAN = float("nan")
_DEBUG = bool(os.environ.get("EMULATOR_DEBUG"))


@dataclass
class Stream:
    interval: float
    next_t: float


class EmuLink:
    """One MAVLink link of the emulator: its connection, stream table and fault injectors."""

    def __init__(self, role: str, index: int, url: LinkUrl) -> None:
        self.role = role
        self.index = index
        self.url = url
        self.conn: MavlinkConnection | None = None
        self.streams: dict[str, Stream] = {}
        self.fault_out: FaultInjector | None = None
        self.fault_in: FaultInjector | None = None
        self.sensor_codec: MavlinkCodec | None = None  # the F/T sensor's own component id

    def set_rate(self, name: str, hz: float, now: float) -> None:
        if hz <= 0.0:
            self.streams.pop(name, None)
        else:
            old = self.streams.get(name)
            iv = 1.0 / hz
            self.streams[name] = Stream(iv, now + (0.0 if old is None else min(iv, max(0.0, old.next_t - now))))


@dataclass
class Counters:
    """Emulator-level counters (the codec's and the autopilot's are added by :meth:`Emulator.stats`)."""

    other_target: int = 0
    other_component: int = 0
    ignored_messages: int = 0
    bad_command_params: int = 0
    commands: int = 0
    commands_unsupported: int = 0
    forwarded: int = 0
    statustexts: int = 0
    params_refused: int = 0
    nonfinite_motor_commands: int = 0
