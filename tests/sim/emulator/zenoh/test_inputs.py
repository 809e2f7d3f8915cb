"""PX4's Zenoh inputs in process (sim/emulator/zenoh/side.py ``ZenohSide.handle``, no session): the real payloads
decoded, the offboard signal and its loss, thrust and torque through the allocation, actuator_motors straight to
the motors, NaN/Inf and short payloads refused and counted, the stall fault."""

from __future__ import annotations

import math
import struct

import pytest

pytest.importorskip("zenoh", reason="the optional extra zenoh (eclipse-zenoh) is not installed")

from offboard.zenoh.cdr import encode, zeros
from sim.autopilot.core import Result
from sim.emulator.zenoh.messages import layout_of
from tests.sim.inproc import make, run

ENDPOINT = "tcp/127.0.0.1:1"  # never opened: in process nothing connects


def _payload(type_name: str, **values: object) -> bytes:
    lay = layout_of(type_name)
    return encode(lay, {**zeros(lay), **values}, allow_nonfinite=("control",))


def _streaming(emu, mode: dict, every=None):
    def send(e) -> None:
        e.zenoh.handle("offboard_control_mode", _payload("OffboardControlMode", **mode))
        if every is not None:
            every(e)
    return send


def test_thrust_and_torque_fly_through_the_allocation_and_the_signal_is_offboard_control_mode() -> None:
    emu = make("px4", px4_version="main", zenoh=ENDPOINT)
    tt = {"thrust_and_torque": True}
    run(emu, 0.6, _streaming(emu, tt), period=0.02)
    assert emu.ap.switch("OFFBOARD", emu.t)[0] == Result.ACCEPTED
    assert emu.ap.arm(True, False, emu.t)[0] == Result.ACCEPTED

    sent: list[float] = []

    def setpoints(e) -> None:
        sent.append(e.t)
        e.zenoh.handle("vehicle_thrust_setpoint", _payload("VehicleThrustSetpoint", xyz=(0.0, 0.0, -0.6)))
        e.zenoh.handle("vehicle_torque_setpoint", _payload("VehicleTorqueSetpoint", xyz=(0.0, 0.0, 0.0)))

    run(emu, 1.0, _streaming(emu, tt, setpoints), period=0.02)
    assert emu.ap.mode == "OFFBOARD" and emu.body.flat[2] < -0.2  # climbed (NED)
    assert emu.ap.motor_commands == pytest.approx([0.6] * 4, abs=1e-7)  # T = -thrust z (float32) on each motor
    assert emu.zenoh.last_inputs["vehicle_thrust_setpoint"]["timestamp"] == round(sent[-1] * 1e6)  # its time
    t_last = sent[-1]  # the last offboard_control_mode went with the last setpoints
    run(emu, 1.2)  # offboard_control_mode stops (the setpoints alone are no signal)
    assert emu.ap.mode != "OFFBOARD" and emu.ap.failsafe_time == pytest.approx(t_last + 1.0, abs=0.01)


def test_direct_actuator_sends_actuator_motors_to_the_motors_and_refuses_nan() -> None:
    emu = make("px4", px4_version="main", zenoh=ENDPOINT)
    direct = {"direct_actuator": True}
    run(emu, 0.6, _streaming(emu, direct), period=0.02)
    assert emu.ap.switch("OFFBOARD", emu.t)[0] == Result.ACCEPTED
    assert emu.ap.arm(True, False, emu.t)[0] == Result.ACCEPTED
    motors = (0.2, 0.3, 0.4, 0.5, *(math.nan,) * 8)  # PX4 leaves the unused channels NaN
    run(emu, 0.1, _streaming(emu, direct, lambda e: e.zenoh.handle(
        "actuator_motors", _payload("ActuatorMotors", control=motors))), period=0.02)
    assert emu.ap.motor_commands == pytest.approx([0.2, 0.3, 0.4, 0.5])
    refused = emu.zenoh.counters.zenoh_in_refused
    bad = (math.nan, 0.3, 0.4, 0.5, *(0.0,) * 8)
    emu.zenoh.handle("actuator_motors", _payload("ActuatorMotors", control=bad))
    run(emu, 0.02, _streaming(emu, direct), period=0.02)
    assert emu.zenoh.counters.zenoh_in_refused == refused + 1
    assert emu.ap.motor_commands == pytest.approx([0.2, 0.3, 0.4, 0.5])  # the NaN never reached them


def test_nan_short_and_stalled_inputs_never_reach_the_autopilot() -> None:
    emu = make("px4", px4_version="main", zenoh=ENDPOINT, zenoh_stall=1.0)
    side = emu.zenoh
    nan_torque = b"\x00\x01\x00\x00" + struct.pack("<QQ3f", 1, 1, 0.0, math.inf, 0.0) + bytes(28)
    side.handle("vehicle_torque_setpoint", nan_torque)
    side.handle("vehicle_thrust_setpoint", b"\x00\x01\x00\x00" + bytes(8))  # short: no decode
    assert side.counters.zenoh_in_refused == 2 and emu.ap.counters.setpoints_accepted == 0
    run(emu, 1.0)
    side.handle("offboard_control_mode", _payload("OffboardControlMode", thrust_and_torque=True))
    assert side.counters.zenoh_in_stalled == 1 and emu.ap.setpoint is None
    assert side.counters.zenoh_in == 3


def test_offboard_is_refused_without_an_offboard_control_mode_stream_faster_than_2_hz() -> None:
    emu = make("px4", px4_version="main", zenoh=ENDPOINT)
    thrust = _payload("VehicleThrustSetpoint", xyz=(0.0, 0.0, -0.3))
    run(emu, 0.6, lambda e: e.zenoh.handle("vehicle_thrust_setpoint", thrust), period=0.02)
    assert emu.ap.switch("OFFBOARD", emu.t)[0] == Result.TEMPORARILY_REJECTED  # setpoints alone: no signal
    ocm = _payload("OffboardControlMode", thrust_and_torque=True)
    emu.zenoh.handle("offboard_control_mode", ocm)
    assert emu.ap.switch("OFFBOARD", emu.t)[0] == Result.TEMPORARILY_REJECTED  # one is not a stream
    run(emu, 2.0, lambda e: e.zenoh.handle("offboard_control_mode", ocm), period=0.6)  # 1.7 Hz: gaps > 0.5 s
    assert emu.ap.switch("OFFBOARD", emu.t)[0] == Result.TEMPORARILY_REJECTED
    run(emu, 0.2, lambda e: e.zenoh.handle("offboard_control_mode", ocm), period=0.1)  # 10 Hz
    assert emu.ap.switch("OFFBOARD", emu.t)[0] == Result.ACCEPTED
