"""Inbound protocol details of the emulator, in process: AUTOPILOT_VERSION capabilities per personality."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sim.emulator.mavlink.protocol import autopilot_capabilities


def _bits(prefix: str = "MAV_PROTOCOL_CAPABILITY_") -> dict[str, int]:
    return {k[len(prefix):]: getattr(mavlink, k) for k in dir(mavlink) if k.startswith(prefix)}


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_common_capabilities(autopilot: str) -> None:
    caps, b = autopilot_capabilities(autopilot), _bits()
    for name in ("MAVLINK2", "MISSION_INT", "COMMAND_INT", "SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED",
                 "PARAM_FLOAT", "MISSION_FLOAT"):
        assert caps & b[name], name
    for name in ("FTP", "TERRAIN", "COMPASS_CALIBRATION", "FLIGHT_TERMINATION"):  # not emulated
        assert not caps & b[name], name
    assert caps < b["ENUM_END"]


def test_parameter_encoding_bit_matches_the_personality() -> None:
    b = _bits()
    px4, ap = autopilot_capabilities("px4"), autopilot_capabilities("ardupilot")
    assert px4 & b["PARAM_ENCODE_BYTEWISE"] and not px4 & b["PARAM_ENCODE_C_CAST"]
    assert ap & b["PARAM_ENCODE_C_CAST"] and not ap & b["PARAM_ENCODE_BYTEWISE"]
    assert ap & b["SET_POSITION_TARGET_GLOBAL_INT"]


def test_request_data_stream_rate_is_capped_like_set_message_interval() -> None:
    from offboard.link.urls import parse_url
    from sim.emulator.defs import DATA_STREAM_GROUPS
    from sim.emulator.mavlink.links import EmuLink
    from tests.sim.inproc import make

    emu = make("ardupilot")
    link = EmuLink("api", 0, parse_url("udpout://127.0.0.1:14540"))
    msg = mavlink.MAVLink_request_data_stream_message(1, 1, 10, 65535, 1)  # EXTRA1 at 65535 Hz
    emu.protocol._h_request_data_stream(link, msg, None)
    names = DATA_STREAM_GROUPS[10]
    assert names and all(link.streams[n].interval == pytest.approx(1.0 / emu.max_stream_hz) for n in names)
    assert emu.max_stream_hz == pytest.approx(500.0)  # once per control loop (1000 Hz physics, 500 Hz loops)
    emu.protocol._set_interval(link, 30, 1.0)  # SET_MESSAGE_INTERVAL 1 us: the same cap
    assert link.streams["ATTITUDE"].interval == pytest.approx(1.0 / emu.max_stream_hz)
    emu.protocol._h_request_data_stream(link, mavlink.MAVLink_request_data_stream_message(1, 1, 10, 20, 1), None)
    assert all(link.streams[n].interval == pytest.approx(0.05) for n in names)  # below the cap: as asked


def test_non_finite_motor_commands_become_zero_thrust_and_are_counted() -> None:
    from tests.sim.inproc import make, run

    emu = make("px4")
    run(emu, 0.1)
    real = emu.ap.control
    seen: list[list[float]] = []

    def bad(*a):
        real(*a)
        return [0.6, math.nan, 0.6, math.inf]

    emu.ap.control = bad  # type: ignore[method-assign]
    orig_step = emu.rotors.step
    emu.rotors.step = lambda dt, c: (seen.append(list(c)), orig_step(dt, c))[1]  # type: ignore[method-assign]
    run(emu, 0.1)  # must not raise (QuadRotors.step refuses non-finite commands)
    assert seen and all(c == [0.0, 0.0, 0.0, 0.0] for c in seen)
    n = emu.stats()["nonfinite_motor_commands"]
    assert n == round(0.1 * emu.cfg.physics_hz / emu.n_ctrl)
    assert emu.stats_vector()[emu.STATS_ORDER.index("nonfinite_motor_commands")] == n


def _api_link():
    from offboard.link.urls import parse_url
    from sim.emulator.mavlink.links import EmuLink

    return EmuLink("api", 0, parse_url("udpout://127.0.0.1:14540"))


def test_set_message_interval_reads_its_interval_as_px4_does() -> None:
    """PX4: any negative interval stops the stream, 0 gives its default rate back, HEARTBEAT is refused."""
    from sim.autopilot.core import Result
    from tests.sim.inproc import make

    emu = make("px4")
    link, p = _api_link(), emu.protocol
    imu = mavlink.MAVLINK_MSG_ID_HIGHRES_IMU
    assert p._set_interval(link, imu, 4000.0) == (Result.ACCEPTED, None)
    assert link.streams["HIGHRES_IMU"].interval == pytest.approx(0.004)
    assert p._set_interval(link, imu, -1.0)[0] == Result.ACCEPTED and "HIGHRES_IMU" not in link.streams
    p._set_interval(link, imu, 0.0)
    assert link.streams["HIGHRES_IMU"].interval == pytest.approx(1.0 / 50.0)  # PX4's "onboard" default, 50 Hz
    p._set_interval(link, imu, -2.0)
    assert "HIGHRES_IMU" not in link.streams
    assert p._set_interval(link, mavlink.MAVLINK_MSG_ID_HEARTBEAT, 500000.0)[0] == Result.FAILED


def test_set_message_interval_reads_its_interval_as_ardupilot_does() -> None:
    """ArduPilot: only -1 stops; another negative value is its fastest rate; 0 is the rate the message's
    REQUEST_DATA_STREAM group was given on the link (none given: stopped); whole milliseconds, at most 60 s."""
    from tests.sim.inproc import make

    emu = make("ardupilot")
    link, p = _api_link(), emu.protocol
    gpi = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    p._set_interval(link, gpi, 0.0)  # no group rate given: the default is off
    assert "GLOBAL_POSITION_INT" not in link.streams
    p._h_request_data_stream(link, mavlink.MAVLink_request_data_stream_message(1, 1, 6, 10, 1), None)
    assert link.streams["GLOBAL_POSITION_INT"].interval == pytest.approx(0.1)
    p._set_interval(link, gpi, -1.0)
    assert "GLOBAL_POSITION_INT" not in link.streams
    p._set_interval(link, gpi, 0.0)  # back at its group's 10 Hz
    assert link.streams["GLOBAL_POSITION_INT"].interval == pytest.approx(0.1)
    p._set_interval(link, gpi, -2.0)  # not a stop: as fast as it goes (once per control loop here)
    assert link.streams["GLOBAL_POSITION_INT"].interval == pytest.approx(1.0 / emu.max_stream_hz)
    p._set_interval(link, gpi, 3333.0)  # 3 ms
    assert link.streams["GLOBAL_POSITION_INT"].interval == pytest.approx(0.003)
    p._set_interval(link, gpi, 90e6)  # 60 s at most
    assert link.streams["GLOBAL_POSITION_INT"].interval == pytest.approx(60.0)
    p._set_interval(link, mavlink.MAVLINK_MSG_ID_HEARTBEAT, 0.0)
    assert link.streams["HEARTBEAT"].interval == pytest.approx(1.0)
