"""The emulator's definitions: MAVLink ids, boot profiles, default stream rates, stream ids, homes, the order of
the EMUSTATS counters, and the emulator-level counters. Imports nothing of the emulator itself."""

from __future__ import annotations

import os
from dataclasses import dataclass

from sim.autopilot.core import BootProfile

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
NEEDS_POSITION = frozenset({"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ODOMETRY", "HOME_POSITION"})
DEBUG = bool(os.environ.get("EMULATOR_DEBUG"))  # EMULATOR_DEBUG=1: every command and its result on stderr

# The counters of the EMUSTATS DEBUG_FLOAT_ARRAY (truth link), in this order (58 floats at most; new ones go last)
STATS_ORDER: tuple[str, ...] = (
    "received", "bad_crc", "garbage", "unknown_id", "other_target", "other_component", "ignored_messages",
    "bad_command_params", "commands", "commands_unsupported", "forwarded", "statustexts", "params_refused",
    "setpoints_accepted", "setpoints_rejected", "setpoints_ignored_mode", "setpoints_unsupported",
    "commands_refused", "failsafes", "fault_out_lost", "fault_out_cut", "fault_out_duplicated",
    "fault_out_reordered", "fault_in_lost", "fault_in_cut", "fault_in_duplicated", "fault_in_reordered",
    "nonfinite_motor_commands", "lockstep_waits", "lockstep_timeouts", "lockstep_engagements",
    "signing_signed_ok", "signing_unsigned", "signing_unsigned_allowed", "signing_bad_signature",
    "signing_replayed", "signing_stale_stream", "fault_out_delayed", "fault_in_delayed",
    "lockstep_noops", "lockstep_boot_timeouts", "lockstep_releases",
    "zenoh_out", "zenoh_in", "zenoh_in_refused", "zenoh_in_stalled", "zenoh_publish_failed", "zenoh_session_attempts",
)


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
