"""The codec against real PX4 bytes (PX4 main 02e73e3b SITL SIH, on the ground): every recorded sample of the
known types decodes to what a grounded, disarmed quad implies and re-encodes byte for byte; garbage is refused."""

from __future__ import annotations

import itertools
import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.zenoh.cdr import (
    ATTACHMENT_SIZE,
    CDR_HEADER,
    LAYOUTS,
    PX4_TRAILING_PAD,
    SEND_TRAILING_PAD,
    Attachment,
    CdrError,
    Field,
    Layout,
    NonFiniteError,
    UnknownLayoutError,
    decode,
    decode_attachment,
    encode,
    encode_attachment,
    layout_for,
    padding_of,
    zeros,
)
from offboard.zenoh.keys import parse_data_key
from tests.zenoh.capture import capture, samples

RECORDED = ["vehicle_angular_velocity", "vehicle_odometry", "vehicle_torque_setpoint", "vehicle_control_mode",
            "vehicle_status"]  # fmt: skip


def _layout(name: str) -> Layout:
    key = samples(name)[0].key
    dk = parse_data_key(key)
    return layout_for(dk.type_name, dk.type_hash)


def _decoded(name: str) -> list[tuple[dict, Attachment]]:
    lay = _layout(name)
    return [(decode(lay, s.payload), decode_attachment(s.attachment)) for s in samples(name)]


def _by_name(type_name: str) -> Layout:
    (lay,) = [lay for lay in LAYOUTS.values() if lay.type_name == type_name]
    return lay


@pytest.mark.parametrize("name", RECORDED)
def test_every_recorded_sample_decodes_and_reencodes_byte_for_byte(name):
    lay = _layout(name)
    recorded = samples(name)
    assert len(recorded) == 40
    for s in recorded:
        assert len(s.payload) == lay.payload_size == 4 + lay.struct_size + PX4_TRAILING_PAD
        values = decode(lay, s.payload)
        assert encode(lay, values, padding=padding_of(lay, s.payload)) == s.payload
        # without the stack bytes PX4 leaves in the padding, only the padding differs
        plain = encode(lay, values)
        assert decode(lay, plain) == values
        assert len(plain) == len(s.payload)


@pytest.mark.parametrize("name", RECORDED)
def test_timestamps_increase_and_match_the_attachments_px4_time(name):
    decoded = _decoded(name)
    stamps = [v["timestamp"] for v, _ in decoded]
    seqs = [a.sequence for _, a in decoded]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # the first 40 of each topic: none lost
    for v, a in decoded:
        # PX4 stamps the attachment when it sends: at the message's timestamp or within one 250 Hz period later
        assert 0 <= a.px4_time_us - v["timestamp"] <= 4000
        assert a.gid == bytes.fromhex("aabbcc") + bytes(13)  # the guid of PX4's node token px4_aabbcc00…
    walls = [s.t for s in samples(name)]
    span_px4 = (stamps[-1] - stamps[0]) * 1e-6
    assert span_px4 == pytest.approx(walls[-1] - walls[0], rel=0.25, abs=0.05)  # SIH runs at about real time


def test_angular_velocity_on_the_ground_is_small_and_sampled_at_250_hz():
    decoded = _decoded("vehicle_angular_velocity")
    for v, _ in decoded:
        assert max(abs(w) for w in v["xyz"]) < 0.05  # rad/s, body FRD, sensor noise only
        assert max(abs(w) for w in v["xyz_derivative"]) < 5.0  # rad/s^2
        assert v["timestamp_sample"] <= v["timestamp"]
    steps = {b["timestamp"] - a["timestamp"] for (a, _), (b, _) in itertools.pairwise(decoded)}
    assert steps == {4000}


def test_odometry_on_the_ground_is_level_still_and_near_the_origin():
    for v, _ in _decoded("vehicle_odometry"):
        assert v["pose_frame"] == 1 and v["velocity_frame"] == 1  # NED
        assert math.sqrt(sum(c * c for c in v["q"])) == pytest.approx(1.0, abs=1e-6)
        w, x, y, _z = v["q"]
        assert abs(w) > 0.999 and abs(x) < 0.01 and abs(y) < 0.01  # level: roll and pitch < 1.2 deg
        assert max(abs(c) for c in v["velocity"]) < 0.05  # m/s, world NED
        assert max(abs(c) for c in v["position"]) < 0.05  # m
        assert max(abs(c) for c in v["angular_velocity"]) < 0.05  # rad/s, body FRD
        assert all(c > 0 for c in v["position_variance"] + v["orientation_variance"] + v["velocity_variance"])


def test_torque_setpoint_of_this_build_is_xyz_only_and_near_zero_disarmed():
    lay = _layout("vehicle_torque_setpoint")
    assert lay.names == ("timestamp", "timestamp_sample", "xyz")  # no allocation_policy in 02e73e3b
    assert lay.offsets == (0, 8, 16) and lay.body_size == 28 and lay.payload_size == 60
    for v, _ in _decoded("vehicle_torque_setpoint"):
        assert max(abs(c) for c in v["xyz"]) < 0.01  # normalised, body FRD


def test_control_mode_and_status_are_those_of_a_disarmed_quad_in_hold():
    for v, _ in _decoded("vehicle_control_mode"):
        assert v["flag_armed"] is False and v["flag_control_offboard_enabled"] is False
        assert v["flag_control_auto_enabled"] and v["flag_control_attitude_enabled"]
        assert v["flag_control_rates_enabled"] and v["flag_control_allocation_enabled"]
        assert not v["flag_control_manual_enabled"] and not v["flag_control_termination_enabled"]
    status = _decoded("vehicle_status")
    for v, _ in status:
        assert v["arming_state"] == 1  # disarmed
        assert v["nav_state"] == v["nav_state_user_intention"] == 4  # AUTO_LOITER (Hold)
        assert v["vehicle_type"] == 1 and v["system_type"] == 2  # rotary wing, MAV_TYPE_QUADROTOR
        assert v["system_id"] == 1 and v["component_id"] == 1
        assert v["armed_time"] == 0 and v["takeoff_time"] == 0 and not v["failsafe"]
        assert v["nav_state_timestamp"] <= v["timestamp"]
        assert v["valid_nav_states_mask"] >> 14 & 1 and v["can_set_nav_states_mask"] >> 14 & 1  # OFFBOARD
    passes = [v["pre_flight_checks_pass"] for v, _ in status]
    first = passes.index(True)
    assert first > 0 and not any(passes[:first]) and all(passes[first:])  # turns true once, after boot


def test_layout_sizes_of_the_inputs_px4_subscribes():
    ocm = _by_name("OffboardControlMode")
    assert ocm._struct.format == "<Q???????" and ocm.body_size == 15 and ocm.payload_size == 4 + 16 + 24
    for name in ("VehicleThrustSetpoint", "VehicleTorqueSetpoint"):
        assert _by_name(name)._struct.format == "<QQ3f"
    motors = _by_name("ActuatorMotors")
    assert dict(zip(motors.names, motors.offsets, strict=True)) == {
        "timestamp": 0,
        "timestamp_sample": 8,
        "reversible_flags": 16,
        "control": 20,
    }
    odo = _by_name("VehicleOdometry")
    offs = dict(zip(odo.names, odo.offsets, strict=True))
    names = ("position", "q", "velocity_frame", "velocity", "angular_velocity")
    assert [offs[n] for n in names] == [20, 32, 48, 52, 64]
    # every hash the capture's tokens give these types is in the table
    for tok in capture()["tokens"]:
        key = tok["key"]
        for name in ("OffboardControlMode_", "VehicleThrustSetpoint_", "ActuatorMotors_", "VehicleStatus_"):
            if f"dds_::{name}/" in key:
                assert key.split("/RIHS01_")[1][:64] in LAYOUTS


def test_offboard_control_mode_encodes_as_px4_reads_it():
    lay = _by_name("OffboardControlMode")
    values = zeros(lay) | {"timestamp": 123456, "thrust_and_torque": True}
    payload = encode(lay, values)
    assert payload[:4] == b"\x00\x01\x00\x00" and len(payload) == 44
    assert struct.unpack_from("<Q7?", payload, 4) == (123456, False, False, False, False, False, True, False)
    assert decode(lay, payload) == values


def test_thrust_and_torque_setpoints_encode_as_px4_reads_them():
    for name in ("VehicleThrustSetpoint", "VehicleTorqueSetpoint"):
        lay = _by_name(name)
        values = {"timestamp": 1, "timestamp_sample": 2, "xyz": (0.0, 0.0, -0.5)}
        payload = encode(lay, values)
        assert struct.unpack_from("<QQ3f", payload, 4) == (1, 2, 0.0, 0.0, -0.5)
        assert payload[4 + 28 :] == bytes(lay.payload_size - 32)


def test_nonfinite_values_are_refused_unless_the_caller_allows_them():
    lay = _by_name("ActuatorMotors")
    values = zeros(lay) | {"control": (math.nan,) * 4 + (0.0,) * 8}
    with pytest.raises(NonFiniteError, match="control") as err:
        encode(lay, values)
    assert err.value.fields == ("control",)
    payload = encode(lay, values, allow_nonfinite={"control"})  # NaN: stop the motors, as PX4 defines it
    with pytest.raises(NonFiniteError, match="allow_nonfinite"):
        decode(lay, payload)
    assert math.isnan(decode(lay, payload, allow_nonfinite=True)["control"][0])
    thrust = _by_name("VehicleThrustSetpoint")
    with pytest.raises(NonFiniteError):
        encode(thrust, {"timestamp": 0, "timestamp_sample": 0, "xyz": (0.0, 0.0, math.inf)})


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"xyz": (0.0, 0.0)}, "give 3 values, got 2"),
        ({"xyz": 1.0}, "give 3 values"),
        ({"timestamp": -1}, "out of its field's range"),
        ({"timestamp": 2**64}, "out of its field's range"),
        ({"timestamp": 1.5}, "not an integer"),
        ({"xyz": (0.0, 0.0, "x")}, "not a number"),
        ({"xyz": (0.0, 0.0, 1e39)}, "out of its field's range"),
        ({"allocation_policy": 1}, r"unknown \['allocation_policy'\]"),
    ],
)
def test_bad_values_are_refused_with_what_to_change(change, match):
    lay = _by_name("VehicleTorqueSetpoint")
    values = zeros(lay) | change
    with pytest.raises(CdrError, match=match):
        encode(lay, values)


def test_missing_field_and_bad_padding_are_refused():
    lay = _by_name("VehicleControlMode")
    values = zeros(lay)
    del values["flag_armed"]
    with pytest.raises(CdrError, match=r"missing \['flag_armed'\].*zeros\(layout\)"):
        encode(lay, values)
    with pytest.raises(CdrError, match="padding must be 25 bytes"):
        encode(lay, zeros(lay), padding=b"\x00")
    with pytest.raises(CdrError, match="not a bool"):
        encode(lay, zeros(lay) | {"flag_armed": 2})


def test_short_long_and_foreign_payloads_are_refused():
    lay = _layout("vehicle_odometry")
    real = samples("vehicle_odometry")[0].payload
    with pytest.raises(CdrError, match="shorter than its fields need"):
        decode(lay, real[:100])
    with pytest.raises(CdrError, match="shorter"):
        decode(lay, b"")
    with pytest.raises(CdrError, match="longer than PX4 sends"):
        decode(lay, real + b"\x00")
    with pytest.raises(CdrError, match="not CDR little-endian"):
        decode(lay, b"\x00\x00\x00\x00" + real[4:])  # big-endian CDR
    # the fields alone (a sender that sends no trailing bytes) decode to the same values
    assert decode(lay, real[: 4 + lay.body_size]) == decode(lay, real)


def test_unknown_type_hash_is_an_error_naming_type_hash_and_what_to_do():
    later = "ab" * 32
    with pytest.raises(UnknownLayoutError) as err:
        layout_for("VehicleTorqueSetpoint", later)
    msg = str(err.value)
    assert "VehicleTorqueSetpoint" in msg and f"RIHS01_{later}" in msg and "not known to this version" in msg
    assert "LAYOUTS" in msg and "MAVLink" in msg
    assert "RIHS01_d7b656099f58e335" in msg  # the hash it does know
    odo = _by_name("VehicleOdometry").type_hash
    with pytest.raises(UnknownLayoutError, match="is VehicleOdometry's here"):
        layout_for("VehicleStatus", odo)
    assert layout_for("VehicleOdometry", "RIHS01_" + odo.upper()).type_name == "VehicleOdometry"


def test_a_layout_is_a_table_entry_validated_at_construction():
    # the later VehicleTorqueSetpoint: uint8 allocation_policy after xyz
    later = Layout(
        "VehicleTorqueSetpoint",
        "0" * 64,
        (Field("timestamp", "uint64"), Field("timestamp_sample", "uint64"), Field("xyz", "float32", 3),
         Field("allocation_policy", "uint8")),
    )  # fmt: skip
    assert later.body_size == 29 and later.struct_size == 32 and later.payload_size == 60
    values = {"timestamp": 5, "timestamp_sample": 6, "xyz": (0.5, 0.0, 0.0), "allocation_policy": 1}
    assert decode(later, encode(later, values)) == values
    with pytest.raises(CdrError, match="64 lowercase hex"):
        Layout("X", "xyz", (Field("a", "uint8"),))
    with pytest.raises(CdrError, match="kind 'float16'"):
        Field("a", "float16")
    with pytest.raises(CdrError, match="repeat"):
        Layout("X", "0" * 64, (Field("a", "uint8"), Field("a", "uint8")))
    with pytest.raises(CdrError, match="has no field 'b'"):
        later.field_named("b")


def test_attachment_round_trips_and_refuses_other_forms():
    raw = samples("vehicle_angular_velocity")[0].attachment
    att = decode_attachment(raw)
    assert (att.sequence, att.px4_time_us) == (2, 100000)
    assert encode_attachment(att) == raw and len(raw) == ATTACHMENT_SIZE
    with pytest.raises(CdrError, match="no attachment"):
        decode_attachment(None)
    with pytest.raises(CdrError, match="32 bytes"):
        decode_attachment(raw[:32])
    with pytest.raises(CdrError, match="length byte is 15"):
        decode_attachment(raw[:16] + b"\x0f" + raw[17:])
    with pytest.raises(CdrError, match="16 bytes"):
        Attachment(1, 2, b"\x00")
    with pytest.raises(CdrError, match="int64"):
        Attachment(2**63, 0, bytes(16))


@given(st.binary(max_size=160), st.sampled_from(sorted(LAYOUTS)))
def test_decode_of_random_bytes_raises_only_the_codecs_error(data, type_hash):
    lay = LAYOUTS[type_hash]
    for payload in (data, b"\x00\x01\x00\x00" + data):
        try:
            values = decode(lay, payload)
        except CdrError:
            continue
        assert set(values) == set(lay.names)
        for f in lay.fields:
            if f.kind == "float32":
                assert all(math.isfinite(v) for v in (values[f.name] if f.count else [values[f.name]]))


@given(st.binary(max_size=40))
def test_decode_attachment_of_random_bytes_raises_only_the_codecs_error(data):
    try:
        att = decode_attachment(data)
    except CdrError:
        return
    assert len(att.gid) == 16


def test_what_the_app_sends_fits_this_px4_and_later_ones_length_check():
    # later PX4 drops len > 4 + o_size + 12; this build reads any length that holds the fields
    for lay in LAYOUTS.values():
        payload = encode(lay, zeros(lay), trailing=SEND_TRAILING_PAD)
        assert len(CDR_HEADER) + lay.body_size <= len(payload) == 4 + lay.struct_size + 12
        assert decode(lay, payload) == zeros(lay)
        assert encode(lay, zeros(lay), padding=padding_of(lay, payload), trailing=SEND_TRAILING_PAD) == payload
    odo = _by_name("VehicleOdometry")  # 114 bytes of fields in a 112-byte struct
    with pytest.raises(CdrError, match="at least 2"):
        encode(odo, zeros(odo), trailing=1)
    with pytest.raises(CdrError, match=r"0\.\.24"):
        encode(odo, zeros(odo), trailing=25)
    with pytest.raises(CdrError, match="padding needs a payload of 116"):
        padding_of(odo, b"\x00\x01\x00\x00" + bytes(200))
