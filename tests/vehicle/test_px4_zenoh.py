"""The app's Zenoh side to PX4 (offboard/vehicle/px4_zenoh.py): its health rules on the vehicle clock, from PX4's
recorded tokens and samples (the flights themselves are tests/e2e/test_torque.py)."""

from __future__ import annotations

import dataclasses

import pytest

from offboard.vehicle.px4_zenoh import INPUTS, Px4Zenoh, _gid_of
from offboard.zenoh import cdr
from offboard.zenoh.keys import parse_data_key
from offboard.zenoh.session import Px4Sample
from tests.zenoh.capture import samples, token_keys

LIMIT = 0.25


def bound() -> Px4Zenoh:
    """A torque-path side that has seen PX4's recorded tokens and bound to its node (as open() does)."""
    z = Px4Zenoh("torque", "tcp/127.0.0.1:7447", "router", LIMIT)
    for key in token_keys():
        z.graph.observe(key, True)
    px4 = z.graph.px4
    assert px4 is not None and px4.node is not None
    z._node = px4.node.name
    z._px4_gid = _gid_of(z._node)
    return z


def sample(name: str, k: int, px4_time: float | None = None, **values) -> Px4Sample:
    """Recorded sample ``k`` of ``name`` with ``values`` replaced (and its attachment's PX4 time [s], if given)."""
    rec = samples(name)[k]
    dk = parse_data_key(rec.key)
    lay = cdr.layout_for(dk.type_name, dk.type_hash)
    v = cdr.decode(lay, rec.payload)
    v.update(values)
    att = cdr.decode_attachment(rec.attachment)
    if px4_time is not None and att is not None:
        att = dataclasses.replace(att, px4_time_us=round(px4_time * 1e6))
    return Px4Sample(rec.key, dk.topic, lay, v, att, 0, 0)


def test_the_recorded_px4_is_complete_for_both_outputs_and_its_gid_is_its_node_name():
    z = bound()
    for kind, need in INPUTS.items():
        assert not z.graph.check(need, ("vehicle_angular_velocity",)), kind
    s = sample("vehicle_angular_velocity", 0)
    assert s.attachment is not None and s.attachment.gid == z._px4_gid


def test_a_local_silence_floor_keeps_a_delivery_stall_of_a_fast_clock_from_being_a_fault(monkeypatch):
    """With ``silence_floor`` (``--link-silence``, an emulator in lockstep), the vehicle clock running ahead of
    Zenoh's delivery is not a fault until the flow has also been silent that long in local time."""
    z = bound()
    z.silence_floor = 0.5
    now = [100.0]
    monkeypatch.setattr("offboard.vehicle.px4_zenoh.time.monotonic", lambda: now[0])
    z._on_rates(sample("vehicle_angular_velocity", 0))
    t = z.last_rate_t
    assert t is not None
    now[0] += 0.05  # 0.3 s of vehicle time in 50 ms of local time (a clock 6x faster than real time)
    assert z.fault(t + 0.3, True) is None
    now[0] += 0.45  # silent 0.5 s of local time too
    assert "no vehicle_angular_velocity from PX4 over Zenoh for 2.000 s" in z.fault(t + 2.0, True)


def test_a_stale_flow_and_a_withdrawn_node_token_are_faults():
    z = bound()
    s = sample("vehicle_angular_velocity", 0)
    z._on_rates(s)
    t = z.last_rate_t
    assert t is not None and z.fault(t + LIMIT, True) is None
    assert "no vehicle_angular_velocity from PX4 over Zenoh for 0.260 s" in z.fault(t + LIMIT + 0.01, True)
    node = next(k for k in token_keys() if "/NN/" in k)
    z.graph.observe(node, False)
    assert "PX4's Zenoh session is gone" in z.fault(t, True)


def test_samples_of_another_node_are_ignored():
    z = bound()
    z._px4_gid = bytes(16)  # the recorded samples now come from someone else
    z._on_rates(sample("vehicle_angular_velocity", 0))
    assert z.last_rate_t is None and z.ignored == 1


def test_the_echo_of_the_apps_setpoints_is_the_round_trip_only_in_offboard():
    z = bound()
    t0 = 100.0
    z._on_rates(sample("vehicle_angular_velocity", 0, timestamp_sample=round((t0 + 1.0) * 1e6)))
    z._sent_stamps.append(round(t0 * 1e6))
    z._last_sent_t = t0
    z._on_echo(sample("vehicle_torque_setpoint", 0, px4_time=t0 + 0.003, timestamp_sample=round(t0 * 1e6)))
    assert z.echoes == 1 and z.last_echo_t == t0 and z.to_px4_max == pytest.approx(0.003)
    z._on_echo(sample("vehicle_torque_setpoint", 1, timestamp_sample=123))  # PX4's own torque: not an echo
    assert z.echoes == 1
    z._last_sent_t = t0 + LIMIT + 0.01  # setpoints sent since, none echoed
    # PX4 echoed that old setpoint only just now: echoes still flow, of old setpoints (a queueing link)
    z._on_echo(sample("vehicle_torque_setpoint", 0, px4_time=t0 + 0.28, timestamp_sample=round(t0 * 1e6)))
    assert "PX4 is taking the app's torque setpoints 0.260 s late" in z.fault(t0 + 0.3, True)
    assert z.echo_age_max == pytest.approx(LIMIT + 0.01)
    z._echo_heard = t0 + 0.3 - 1.0  # and now none heard for a second of PX4 time: they stopped
    assert "PX4 has taken none of the app's torque setpoints for 0.260 s" in z.fault(t0 + 0.3, True)
    assert z.fault(t0 + 0.3, False) is None  # outside OFFBOARD PX4 runs its own torque setpoint


def test_a_missing_echo_is_a_fault_only_while_px4s_rates_arrive_past_it():
    """Echoes missing while the rates are nearly as late (the app's Zenoh delivery held back, both flows alike) is
    not the router dropping the app's setpoints; once rates stamped more than the limit past the last echo have
    arrived, it is."""
    z = bound()
    t0, now = 100.0, 100.3
    z._sent_stamps.append(round(t0 * 1e6))
    z._on_echo(sample("vehicle_torque_setpoint", 0, px4_time=t0 + 0.003, timestamp_sample=round(t0 * 1e6)))
    z._last_sent_t = now  # sent since, none echoed
    z._on_rates(sample("vehicle_angular_velocity", 0, timestamp_sample=round((t0 + 0.1) * 1e6)))
    assert z.fault(now, True) is None  # the rates 0.2 s old (within the limit), the last 0.1 s past the echo
    z._on_rates(sample("vehicle_angular_velocity", 0, timestamp_sample=round((t0 + LIMIT - 0.01) * 1e6)))
    assert z.fault(now, True) is None  # rates past the echo, but not by the limit yet
    z._on_rates(sample("vehicle_angular_velocity", 0, timestamp_sample=round((t0 + LIMIT + 0.004) * 1e6)))
    assert "PX4 has taken none of the app's torque setpoints for 0.300 s" in z.fault(now, True)


def test_the_echo_gap_says_whether_px4_echoes_every_setpoint():
    z = bound()
    for k in range(3):
        t_us = round((100.0 + 0.004 * k * k) * 1e6)  # stamps 0, 4 and 16 ms after the first
        z._sent_stamps.append(t_us)
        z._on_echo(sample("vehicle_torque_setpoint", 0, timestamp_sample=t_us))
    assert z.echoes == 3 and z.echo_gap_max == pytest.approx(0.012)
    assert z.summary()["echo_gap_max_ms"] == pytest.approx(12.0)


def test_the_control_mode_tells_the_bypass_of_each_path():
    z = bound()
    assert z.bypassed() is None
    base = {"flag_control_offboard_enabled": True, "flag_control_rates_enabled": False,
            "flag_control_attitude_enabled": False}
    z.control_mode = {**base, "flag_control_allocation_enabled": True}
    assert z.bypassed() is True
    z.control_mode = {**base, "flag_control_rates_enabled": True, "flag_control_allocation_enabled": True}
    assert z.bypassed() is False
    m = Px4Zenoh("motors", "tcp/127.0.0.1:7447", "router", LIMIT)
    m.control_mode = {**base, "flag_control_allocation_enabled": False}
    assert m.bypassed() is True
