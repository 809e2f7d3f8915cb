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
