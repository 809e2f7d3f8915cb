"""Inbound protocol details of the emulator, in process: AUTOPILOT_VERSION capabilities per personality."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sim.emulator_protocol import autopilot_capabilities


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
