"""rmw_zenoh keys against PX4's real liveliness tokens and data keys (tests/data/px4-zenoh)."""

from __future__ import annotations

import pytest

from offboard.zenoh.keys import (
    NodeToken,
    TokenError,
    TopicToken,
    data_key,
    output_wildcard,
    parse_data_key,
    parse_token,
)
from tests.zenoh.capture import capture, token_keys

ZID = "ff2ea5443a10a352864a66c2462fb2af"
NODE = "px4_aabbcc00000000000000000000000000"


def test_every_recorded_token_parses_and_builds_back_to_the_same_key():
    keys = token_keys()
    assert len(keys) == 51
    parsed = [parse_token(k) for k in keys]
    for key, tok in zip(keys, parsed, strict=True):
        assert tok.key == key
    nodes = [t for t in parsed if isinstance(t, NodeToken)]
    assert nodes == [NodeToken(0, ZID, NODE)] and nodes[0].is_px4
    topics = [t for t in parsed if isinstance(t, TopicToken)]
    assert {t.zid for t in topics} == {ZID} and {t.node for t in topics} == {NODE}
    assert {t.eid for t in topics} == {11} and {t.qos for t in topics} == {"::,7:,:,:,,"}
    torque_in = next(t for t in topics if t.topic == "/fmu/in/vehicle_torque_setpoint")
    assert torque_in.role == "MS" and torque_in.type_name == "VehicleTorqueSetpoint"
    assert torque_in.type_hash.startswith("d7b656099f58")
    assert torque_in.name == "vehicle_torque_setpoint"


def test_data_keys_built_from_the_tokens_are_the_keys_samples_arrived_on():
    published = {t.data_key for t in map(parse_token, token_keys()) if isinstance(t, TopicToken) and t.role == "MP"}
    arrived = set(capture()["counts"])
    assert arrived <= published
    for key in arrived:
        dk = parse_data_key(key)
        assert dk.key == key and dk.domain == 0 and dk.topic.startswith("/fmu/out/")
        assert data_key(dk.domain, dk.topic, dk.type_name, dk.type_hash) == key


def test_a_px4_like_token_built_here_has_px4s_shape():
    h = "e87463f252f320d2f197d1feadd643b8645e5ef53a2b158dccfdf11372e00f9f"
    tok = TopicToken(0, ZID, NODE, "MS", "/fmu/in/offboard_control_mode", "OffboardControlMode", h)
    assert tok.key in token_keys()
    assert tok.data_key == f"0/fmu/in/offboard_control_mode/px4_msgs::msg::dds_::OffboardControlMode_/RIHS01_{h}"
    assert NodeToken(0, ZID, NODE).key == token_keys()[0]


def test_output_wildcard():
    assert output_wildcard("vehicle_odometry") == "*/fmu/out/vehicle_odometry/*/*"
    assert output_wildcard("vehicle_odometry", 3) == "3/fmu/out/vehicle_odometry/*/*"
    with pytest.raises(TokenError, match="uORB topic name"):
        output_wildcard("a/b")


@pytest.mark.parametrize(
    ("key", "match"),
    [
        ("0/fmu/out/x", "not a liveliness token"),
        ("@ros2_lv/0/zz/0/0/NN/%/%/px4_a", "zid 'zz' is not hex"),
        ("@ros2_lv/x/ab/0/0/NN/%/%/px4_a", "domain 'x' is not a number"),
        ("@ros2_lv/999/ab/0/0/NN/%/%/px4_a", "domain 999"),
        ("@ros2_lv/0/ab/0/0/NN/%/%", "has 8 parts"),
        ("@ros2_lv/0/ab/0/3/SS/%/%/px4_a/%srv/T_/RIHS01_" + "0" * 64 + "/q", "entity kind 'SS'"),
        ("@ros2_lv/0/ab/0/11/MP/%/%/px4_a/%fmu%out%x/px4_msgs::msg::dds_::X_/RIHS01_00/q", "not 64 lowercase hex"),
        ("@ros2_lv/0/ab/0/11/MP/%/%/px4_a/%fmu%out%x/std_msgs::X/RIHS01_" + "0" * 64 + "/q", "is not of the form"),
        ("@ros2_lv/0/ab/0/11/MP/%/%/px4_a/%fmu%out%x/px4_msgs::msg::dds_::X_/RIHS01_" + "0" * 64, "has 12 parts"),
        ("@ros2_lv/0/ab/0/11/MP/%/%/px4_a/fmu/out/px4_msgs::msg::dds_::X_/RIHS01_" + "0" * 64 + "/q", "has 14 parts"),
    ],
)
def test_malformed_tokens_are_refused_naming_the_part(key, match):
    with pytest.raises(TokenError, match=match):
        parse_token(key)


@pytest.mark.parametrize(
    ("key", "match"),
    [
        ("0/x", "too few parts"),
        ("a/fmu/out/x/px4_msgs::msg::dds_::X_/RIHS01_" + "0" * 64, "domain 'a'"),
        ("0/fmu/out/x/px4_msgs::msg::dds_::X/RIHS01_" + "0" * 64, "is not of the form"),
        ("0/fmu/out/x/px4_msgs::msg::dds_::X_/RIHS02_" + "0" * 64, "is not RIHS01_"),
    ],
)
def test_malformed_data_keys_are_refused(key, match):
    with pytest.raises(TokenError, match=match):
        parse_data_key(key)


def test_topic_token_validates_at_construction():
    with pytest.raises(TokenError, match="role 'XX'"):
        TopicToken(0, ZID, NODE, "XX", "/fmu/in/x", "X", "0" * 64)  # type: ignore[arg-type]
    with pytest.raises(TokenError, match="absolute ROS topic"):
        TopicToken(0, ZID, NODE, "MS", "fmu/in/x", "X", "0" * 64)
