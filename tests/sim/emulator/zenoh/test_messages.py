"""The emulated PX4's Zenoh samples and tokens against the real ones (tests/data/px4-zenoh: 40 s of PX4 main
02e73e3b SITL): values decoded from the recorded bytes, encoded again by the emulator's encoder with the recorded
padding, are the recorded bytes; the emulator's own samples have the real size, padding length, attachment shape
and fields; its tokens are the recorded ones but for the session id."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest

from offboard.zenoh.cdr import ATTACHMENT_SIZE, decode, decode_attachment, padding_of
from offboard.zenoh.keys import parse_data_key
from sim.autopilot.core import Estimate
from sim.emulator.config import EmulatorConfig
from sim.emulator.emulator import Emulator
from sim.emulator.zenoh.messages import (
    INPUTS,
    NODE_NAME,
    OUTPUTS,
    PX4_GUID,
    encode_sample,
    layout_of,
    node_token,
    output_values,
    topic_token,
)

CAPTURE = Path(__file__).resolve().parents[4] / "tests" / "data" / "px4-zenoh" / "px4-zenoh-capture.json.gz"


@pytest.fixture(scope="module")
def capture() -> dict:
    return json.loads(gzip.decompress(CAPTURE.read_bytes()))


def _samples(capture: dict, name: str) -> tuple[str, list[dict]]:
    key = next(k for k in capture["samples"] if parse_data_key(k).topic == f"/fmu/out/{name}")
    return key, capture["samples"][key]


@pytest.mark.parametrize("name", [o.name for o in OUTPUTS])
def test_reencoding_the_recorded_values_gives_the_recorded_bytes(capture: dict, name: str) -> None:
    key, samples = _samples(capture, name)
    lay = layout_of(parse_data_key(key).type_name)
    assert parse_data_key(key).type_hash == lay.type_hash  # the emulator's key is the real one
    assert len(samples) == 40
    for s in samples:
        payload, attachment = bytes.fromhex(s["payload_hex"]), bytes.fromhex(s["attachment_hex"])
        values = decode(lay, payload)  # the recorded samples hold no NaN
        att = decode_attachment(attachment)
        assert att.gid == PX4_GUID
        out, out_att = encode_sample(lay, values, att.sequence, att.px4_time_us, padding=padding_of(lay, payload))
        assert out == payload
        assert out_att == attachment


@pytest.mark.parametrize("name", [o.name for o in OUTPUTS])
def test_the_emulators_samples_have_the_real_size_padding_and_attachment(capture: dict, name: str) -> None:
    key, samples = _samples(capture, name)
    real = bytes.fromhex(samples[0]["payload_hex"])
    lay = layout_of(parse_data_key(key).type_name)
    emu = Emulator(EmulatorConfig(px4_version="main", gcs=None, ideal=True))
    est = Estimate((1.0, -2.0, -3.0), (0.1, 0.2, -0.3), (0.9, 0.1, -0.3, 0.3), (0.5, -0.25, 0.125))
    values = output_values(name, lay, 1_234_567, emu.ap, est, (1.0, 2.0, 3.0))
    payload, attachment = encode_sample(lay, values, 7, 1_234_567)
    assert len(payload) == len(real) == lay.payload_size  # 4 + o_size + 24
    assert payload[:4] == real[:4] == b"\x00\x01\x00\x00"
    assert padding_of(lay, payload) == bytes(lay.padding_size)  # zeros where PX4 leaves its stack's bytes
    assert len(attachment) == ATTACHMENT_SIZE == len(bytes.fromhex(samples[0]["attachment_hex"]))
    att = decode_attachment(attachment)
    assert (att.sequence, att.px4_time_us, att.gid) == (7, 1_234_567, PX4_GUID)
    back = decode(lay, payload)
    assert back["timestamp"] == 1_234_567
    if name == "vehicle_angular_velocity":
        assert back["timestamp_sample"] == 1_234_567
        assert back["xyz"] == pytest.approx(est.rates) and back["xyz_derivative"] == pytest.approx((1.0, 2.0, 3.0))
    elif name == "vehicle_odometry":  # NED, FRD, from the estimate
        assert back["pose_frame"] == 1 and back["velocity_frame"] == 1
        assert back["position"] == pytest.approx(est.position) and back["q"] == pytest.approx(est.quaternion)
        assert back["velocity"] == pytest.approx(est.velocity)
        assert back["angular_velocity"] == pytest.approx(est.rates)
    elif name == "vehicle_control_mode":  # disarmed in Hold: the position loops and the allocator
        assert not back["flag_armed"] and not back["flag_control_offboard_enabled"]
        assert back["flag_control_rates_enabled"] and back["flag_control_allocation_enabled"]
    else:
        assert back["arming_state"] == 1 and back["nav_state"] == 4  # standby, AUTO_LOITER (Hold)


def test_vehicle_control_mode_in_offboard_thrust_and_torque_is_the_real_ones() -> None:
    emu = Emulator(EmulatorConfig(px4_version="main", gcs=None, ideal=True))
    ap = emu.ap
    assert ap.offboard_control_mode(frozenset({"thrust_and_torque"}), 0.0) is None  # type: ignore[attr-defined]
    ap.mode, ap.armed = "OFFBOARD", True
    lay = layout_of("VehicleControlMode")
    v = output_values("vehicle_control_mode", lay, 1, ap, emu.vehicle.est, (0.0, 0.0, 0.0))
    assert (v["flag_control_offboard_enabled"], v["flag_control_attitude_enabled"], v["flag_control_rates_enabled"],
            v["flag_control_allocation_enabled"], v["flag_armed"]) == (True, False, False, True, True)
    ap.offboard_control_mode(frozenset({"direct_actuator"}), 0.01)  # type: ignore[attr-defined]
    v = output_values("vehicle_control_mode", lay, 1, ap, emu.vehicle.est, (0.0, 0.0, 0.0))
    assert not v["flag_control_allocation_enabled"] and v["flag_control_offboard_enabled"]


def test_the_tokens_are_the_recorded_ones_but_for_the_session_id(capture: dict) -> None:
    recorded = [t["key"] for t in capture["tokens"]]
    zid = recorded[0].split("/")[2]
    assert node_token(zid).key == recorded[0] and NODE_NAME in recorded[0]
    for topic in OUTPUTS:
        assert topic_token(zid, topic, publishes=True).key in recorded
    for topic in INPUTS:
        assert topic_token(zid, topic, publishes=False).key in recorded
    other = node_token("0123456789abcdef0123456789abcdef").key
    assert other != recorded[0] and other.split("/")[3:] == recorded[0].split("/")[3:]
