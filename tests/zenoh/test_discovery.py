"""Px4ZenohGraph from PX4's real liveliness tokens, and what check() says is missing, with the fix."""

from __future__ import annotations

import pytest

from offboard.zenoh.discovery import Px4ZenohGraph, known_hashes, silent_output_fix
from offboard.zenoh.keys import TopicToken, parse_token
from tests.zenoh.capture import token_keys

INPUTS = ("offboard_control_mode", "vehicle_thrust_setpoint", "vehicle_torque_setpoint", "actuator_motors")
OUTPUTS = ("vehicle_angular_velocity", "vehicle_odometry", "vehicle_control_mode", "vehicle_status")


def _graph(keys=None) -> Px4ZenohGraph:
    graph = Px4ZenohGraph()
    for key in token_keys() if keys is None else keys:
        graph.observe(key, alive=True)
    return graph


def test_the_recorded_tokens_give_one_px4_with_the_flights_inputs_and_outputs():
    graph = _graph()
    px4 = graph.px4
    assert px4 is not None and px4.zid == "ff2ea5443a10a352864a66c2462fb2af"
    assert len(px4.subscribes) == 26 and len(px4.publishes) == 24 and graph.ignored == 0  # 51 tokens: 1 node
    for name in INPUTS:
        tok = graph.subscribes(name)
        assert tok is not None and tok.role == "MS"
        assert graph.layout(tok).type_name == tok.type_name
    for name in OUTPUTS:
        tok = graph.publishes(name)
        assert tok is not None and tok.role == "MP"
    assert graph.publishes("vehicle_torque_setpoint") is not None  # PX4 also publishes its own torque setpoint
    assert graph.subscribes("vehicle_odometry") is None
    assert graph.check(INPUTS, OUTPUTS, endpoint="tcp/0.0.0.0:7447") == []


def test_no_px4_session_says_how_to_start_and_that_px4_must_restart_after_a_router_restart():
    (m,) = _graph([]).check(INPUTS, OUTPUTS, endpoint="tcp/0.0.0.0:7447")
    assert m.kind == "session"
    assert "`zenoh start`, or ZENOH_ENABLE=1" in m.fix
    assert "net.txt `client;tcp/<this host>:7447`" in m.fix
    assert "does not reconnect after a router restart: restart PX4" in m.fix
    (m,) = _graph([]).check(INPUTS, OUTPUTS, endpoint="tcp/192.168.8.2:7448")
    assert "`client;tcp/192.168.8.2:7448`" in m.fix
    # topic tokens without PX4's node token are not a session
    topics_only = [k for k in token_keys() if "/NN/" not in k]
    assert _graph(topics_only).check(INPUTS, OUTPUTS)[0].kind == "session"


def test_a_missing_output_says_zenoh_config_add_publisher():
    keys = [k for k in token_keys() if "%vehicle_angular_velocity/" not in k]
    (m,) = _graph(keys).check(INPUTS, OUTPUTS)
    assert m.kind == "output" and m.topic == "/fmu/out/vehicle_angular_velocity"
    assert "`zenoh config add publisher /fmu/out/vehicle_angular_velocity vehicle_angular_velocity`" in m.fix
    assert "restart zenoh" in m.fix


def test_a_missing_input_says_zenoh_config_add_subscriber():
    keys = [k for k in token_keys() if "%actuator_motors/" not in k]
    (m,) = _graph(keys).check(INPUTS, OUTPUTS)
    assert m.kind == "input" and m.topic == "/fmu/in/actuator_motors"
    assert "`zenoh config add subscriber /fmu/in/actuator_motors actuator_motors`" in m.fix


def test_an_unknown_type_hash_says_this_px4s_layout_is_not_known():
    torque = next(k for k in token_keys() if "%fmu%in%vehicle_torque_setpoint/" in k)
    later = torque.replace("d7b656099f58e33581992e4935818baf4ae9d7b0b2d28e03e9a67a21c8e1cb0e", "1" * 64)
    keys = [later if k == torque else k for k in token_keys()]
    (m,) = _graph(keys).check(INPUTS, OUTPUTS)
    assert m.kind == "layout" and m.topic == "/fmu/in/vehicle_torque_setpoint"
    assert "this PX4's message layout is not known to this version of the app" in m.fix
    assert "1" * 64 in m.problem


def test_deletes_remove_tokens_and_a_session_that_left_is_gone():
    graph = _graph()
    av = next(k for k in token_keys() if "%vehicle_angular_velocity/" in k)
    graph.observe(av, alive=False)
    assert [m.kind for m in graph.check(INPUTS, OUTPUTS)] == ["output"]
    for key in token_keys():
        graph.observe(key, alive=False)
    assert graph.sessions == {} and graph.px4 is None


def test_two_px4_sessions_at_once_are_reported():
    other = [k.replace("ff2ea5443a10a352864a66c2462fb2af", "0123") for k in token_keys()]
    graph = _graph(token_keys() + other)
    (m,) = graph.check(INPUTS, OUTPUTS)
    assert m.kind == "sessions" and "0123" in m.problem and graph.px4 is None


def test_foreign_and_malformed_tokens_are_ignored_and_counted():
    graph = _graph()
    ros = TopicToken(0, "abcd", "talker", "MP", "/chatter", "String", "2" * 64)
    graph.observe(ros.key)
    graph.observe("@ros2_lv/0/abcd/0/0/NN/%/%/talker")
    graph.observe("@ros2_lv/garbage")
    graph.observe("not/a/token")
    assert graph.ignored == 4 and graph.check(INPUTS, OUTPUTS) == []


def test_silent_output_fix_names_the_boot_start_pitfall_for_odometry():
    fix = silent_output_fix("vehicle_odometry")
    assert "/fmu/in/vehicle_mocap_odometry" in fix and "vehicle_visual_odometry" in fix and "sub.csv" in fix
    assert "vehicle_status" in silent_output_fix("vehicle_status")


def test_every_flight_topic_of_the_capture_has_a_known_layout():
    hashes = known_hashes()
    for key in token_keys():
        tok = parse_token(key)
        if isinstance(tok, TopicToken) and tok.name in INPUTS + OUTPUTS:
            assert tok.type_hash in hashes[tok.type_name], tok.topic


@pytest.mark.parametrize("endpoint", [None, "tcp/0.0.0.0:7447", "tcp/[::]:7447"])
def test_the_session_fix_names_this_host_when_listening_everywhere(endpoint):
    (m,) = _graph([]).check((), (), endpoint=endpoint)
    assert "client;tcp/<this host>:7447" in m.fix
