"""What PX4's Zenoh bridge carries, for the emulator: the topics it publishes and subscribes, their layouts
(the app's codec, :mod:`offboard.zenoh.cdr`, at the type hashes of PX4 main 02e73e3b), the node and topic
liveliness tokens (:mod:`offboard.zenoh.keys`), the outgoing samples' values built from the emulated vehicle,
and the payload + 33-byte attachment of one sample.

Values (SI, as the ``.msg`` files say): body rates in rad/s body FRD, positions in m world NED, velocities in
m/s world NED, quaternions (w, x, y, z) body → world; every ``timestamp`` / ``timestamp_sample`` is the vehicle's
simulated time in µs. Odometry and angular velocity come from the emulator's estimate (what PX4's EKF2 and its
rate filter would report), never the truth."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from offboard.zenoh.cdr import LAYOUTS, Attachment, Layout, encode, encode_attachment, zeros
from offboard.zenoh.keys import NodeToken, TopicToken
from sim.autopilot.core import Autopilot, Estimate

__all__ = ["ECHOES", "INPUTS", "NODE_NAME", "OUTPUTS", "PX4_GUID", "Output", "ZenohTopic", "encode_sample", "layout_of",
           "node_token", "output_values", "topic_token"]

DOMAIN = 0
PX4_GUID = bytes.fromhex("aabbcc00000000000000000000000000")  # PX4 SITL's px4_guid (the recorded node name and gid)
NODE_NAME = "px4_" + PX4_GUID.hex()


@dataclass(frozen=True)
class ZenohTopic:
    """One uORB topic on the bridge: its name (``vehicle_odometry``) and message type (``VehicleOdometry``)."""

    name: str
    type_name: str


@dataclass(frozen=True)
class Output(ZenohTopic):
    """A topic PX4 publishes, at ``rate`` [Hz] of vehicle time (as counted in the recorded 40 s)."""

    rate: float = 1.0


# Rates: the recorded counts over 40 s of PX4 main SITL (zenoh started 1.75 s after the recording): 9400
# vehicle_angular_velocity (245.8 Hz over 38.25 s: 250 Hz), 4677 vehicle_odometry (122 Hz: EKF2's 125 Hz), 75
# each of vehicle_control_mode and vehicle_status (2 Hz; PX4 also publishes them at once on a change).
OUTPUTS: tuple[Output, ...] = (
    Output("vehicle_angular_velocity", "VehicleAngularVelocity", 250.0),
    Output("vehicle_odometry", "VehicleOdometry", 125.0),
    Output("vehicle_control_mode", "VehicleControlMode", 2.0),
    Output("vehicle_status", "VehicleStatus", 2.0),
)
INPUTS: tuple[ZenohTopic, ...] = (
    ZenohTopic("offboard_control_mode", "OffboardControlMode"),
    ZenohTopic("vehicle_thrust_setpoint", "VehicleThrustSetpoint"),
    ZenohTopic("vehicle_torque_setpoint", "VehicleTorqueSetpoint"),
    ZenohTopic("actuator_motors", "ActuatorMotors"),
)
ON_CHANGE = ("vehicle_control_mode", "vehicle_status")
ECHOES: tuple[ZenohTopic, ...] = (ZenohTopic("vehicle_torque_setpoint", "VehicleTorqueSetpoint"),)
"""Inputs PX4 also publishes on ``/fmu/out``: its zenoh module publishes uORB ``vehicle_torque_setpoint`` instance 0,
which in thrust_and_torque is the companion's own input (``timestamp`` PX4's, ``timestamp_sample`` passed through);
emulated as that echo of each input taken (the real one also carries mc_rate_control's output in other modes)."""

# PX4 nav_state numbers (vehicle_status.msg) of the emulated modes
_NAV_STATE = {"AUTO.LOITER": 4, "AUTO.READY": 4, "AUTO.RTL": 5, "AUTO.LAND": 18, "AUTO.TAKEOFF": 17,
              "OFFBOARD": 14, "POSCTL": 2, "ALTCTL": 1, "MANUAL": 0, "STABILIZED": 15, "ACRO": 10,
              "AUTO.MISSION": 3}


def layout_of(type_name: str) -> Layout:
    """The layout of ``type_name`` in the app's table (the emulated PX4 main build's; one per type).

    Raises
    ------
    LookupError
        None or several: the emulator would not know which PX4 it emulates (the message says what to do).
    """
    found = [lay for lay in LAYOUTS.values() if lay.type_name == type_name]
    if len(found) != 1:
        raise LookupError(f"{len(found)} layouts of {type_name} in offboard.zenoh.cdr.LAYOUTS: the emulator emulates "
                          "one PX4 build (main 02e73e3b); give it exactly one layout of each message it uses")
    return found[0]


def node_token(zid: str) -> NodeToken:
    """PX4's node token on a session of id ``zid`` (hex)."""
    return NodeToken(DOMAIN, zid, NODE_NAME)


def topic_token(zid: str, topic: ZenohTopic, publishes: bool) -> TopicToken:
    """PX4's ``MP`` (``publishes``) or ``MS`` token of ``topic``: ``/fmu/out/<name>`` or ``/fmu/in/<name>``."""
    lay = layout_of(topic.type_name)
    return TopicToken(DOMAIN, zid, NODE_NAME, "MP" if publishes else "MS",
                      f"/fmu/{'out' if publishes else 'in'}/{topic.name}", topic.type_name, lay.type_hash)


def encode_sample(layout: Layout, values: dict[str, Any], sequence: int, t_us: int,
                  padding: bytes | None = None) -> tuple[bytes, bytes]:
    """PX4's payload (``4 + o_size + 24`` bytes) and 33-byte attachment of one sample of ``values``.

    ``padding``: the bytes of the alignment gaps and the tail (PX4 sends what was on its stack; zeros here)."""
    return (encode(layout, values, padding=padding),
            encode_attachment(Attachment(sequence, t_us, PX4_GUID)))


def _armed_flags(ap: Autopilot) -> dict[str, bool]:
    offboard = ap.mode == "OFFBOARD"
    flags = getattr(ap, "offboard_flags", frozenset())
    if offboard:
        direct = "direct_actuator" in flags and "thrust_and_torque" not in flags
        allocation = not direct
        return {"flag_control_offboard_enabled": True, "flag_control_allocation_enabled": allocation,
                "flag_control_attitude_enabled": False, "flag_control_rates_enabled": False}
    return {"flag_control_auto_enabled": True, "flag_control_position_enabled": True,
            "flag_control_velocity_enabled": True, "flag_control_altitude_enabled": True,
            "flag_control_climb_rate_enabled": True, "flag_control_attitude_enabled": True,
            "flag_control_rates_enabled": True, "flag_control_allocation_enabled": True,
            "flag_multicopter_position_control_enabled": True}


def output_values(name: str, layout: Layout, t_us: int, ap: Autopilot, est: Estimate,
                  rates_derivative: tuple[float, float, float]) -> dict[str, Any]:
    """The values of output ``name`` now (vehicle time ``t_us`` [µs]; estimate ``est``; ``rates_derivative``
    [rad/s²] body FRD for ``vehicle_angular_velocity``)."""
    v = zeros(layout)
    v["timestamp"] = t_us
    if name == "vehicle_angular_velocity":
        v.update(timestamp_sample=t_us, xyz=tuple(est.rates), xyz_derivative=rates_derivative)
    elif name == "vehicle_odometry":
        v.update(timestamp_sample=t_us, pose_frame=1, position=tuple(est.position), q=tuple(est.quaternion),
                 velocity_frame=1, velocity=tuple(est.velocity), angular_velocity=tuple(est.rates),
                 position_variance=(0.01, 0.01, 0.01), orientation_variance=(1e-4, 1e-4, 1e-4),
                 velocity_variance=(0.01, 0.01, 0.01), quality=0)
    elif name == "vehicle_control_mode":
        v.update(flag_armed=ap.armed, source_id=1, **_armed_flags(ap))
    elif name == "vehicle_status":
        v.update(arming_state=2 if ap.armed else 1, nav_state=_NAV_STATE.get(ap.mode, 4),
                 nav_state_user_intention=_NAV_STATE.get(ap.mode, 4), vehicle_type=1, system_type=2,
                 system_id=1, component_id=1, failsafe=bool(ap.failsafe_active), power_input_valid=True,
                 pre_flight_checks_pass=ap.is_armable(t_us * 1e-6)[0])
    else:
        raise KeyError(f"no values for output {name!r}; outputs: {[o.name for o in OUTPUTS]}")
    return v
