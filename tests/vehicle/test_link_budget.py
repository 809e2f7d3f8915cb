"""The link budget: MAVLink 2 frame sizes from pymavlink, the traffic each way, the serial capacity and margin, the
largest rate that fits, and offboard fly's refusal (exit 2, nothing sent)."""

from __future__ import annotations

import argparse

import pytest

from offboard.cli import fly
from offboard.config.fly import add_config_arguments, build_config
from offboard.physics.params import ParameterError
from offboard.vehicle.link_budget import (
    MARGIN,
    Stream,
    check_link_budget,
    flight_budget,
    frame_bytes,
    largest_rate,
    link_capacity,
)


def _cfg(*args: str):
    p = argparse.ArgumentParser()
    add_config_arguments(p)
    return build_config(p.parse_args(list(args)))


def test_frame_sizes_are_mavlink2_header_payload_crc_and_signature():
    assert frame_bytes(30) == 10 + 28 + 2  # ATTITUDE
    assert frame_bytes(82) == 10 + 39 + 2  # SET_ATTITUDE_TARGET
    assert frame_bytes(139) == 10 + 43 + 2  # SET_ACTUATOR_CONTROL_TARGET
    assert frame_bytes(242) == 10 + 60 + 2  # HOME_POSITION with its time_usec extension
    assert frame_bytes(193) == 10 + 26 + 2  # EKF_STATUS_REPORT (ardupilotmega)
    assert frame_bytes(30, signed=True) == frame_bytes(30) + 13
    with pytest.raises(ParameterError, match="message id 9999"):
        frame_bytes(9999)


def test_1khz_attitude_is_40_kb_s_and_its_setpoints_51_kb_s():
    assert Stream(30, 1000.0).bytes_per_s(False) == 40_000.0
    assert Stream(82, 1000.0).bytes_per_s(False) == 51_000.0
    b = flight_budget(_cfg("--connect", "serial:///dev/ttyAMA0:921600", "--rate", "1000"))
    assert b.capacity.bytes_per_s == 92_160.0  # 10 bits per byte
    assert 51_000.0 < b.outbound_bytes_per_s < 51_100.0  # setpoints + heartbeat + timesync
    assert 40_000.0 < b.inbound_bytes_per_s < 43_000.0
    assert b.fits  # 55 % of the link each way, under the 75 % usable
    with pytest.raises(ParameterError):
        Stream(30, float("nan"))


def test_a_slow_serial_link_is_refused_with_the_figures_and_the_rate_that_fits():
    cfg = _cfg("--connect", "serial:///dev/ttyUSB0:57600")
    with pytest.raises(ParameterError) as exc:
        check_link_budget(cfg)
    msg = str(exc.value)
    assert "--rate 250 needs" in msg and "serial 57600 baud carries 5.8 kB/s" in msg
    assert "at most 50 Hz fits with a 25 % margin" in msg and "--rate 50" in msg
    best = largest_rate(cfg)
    assert best == 50.0
    assert flight_budget(cfg, rate_hz=best).fits and not flight_budget(cfg, rate_hz=best + 10.0).fits
    usable = flight_budget(cfg).capacity.usable_bytes_per_s
    assert usable == pytest.approx(5760.0 * (1.0 - MARGIN))


def test_nothing_fits_a_9600_baud_link():
    cfg = _cfg("--connect", "serial:///dev/ttyUSB0:9600")
    assert largest_rate(cfg) is None
    with pytest.raises(ParameterError, match="not even --rate 20 fits"):
        check_link_budget(cfg)


def test_udp_has_no_limit_unless_the_wire_behind_the_router_is_named(tmp_path):
    cfg = _cfg("--connect", "udpin://0.0.0.0:14540", "--rate", "2000")
    b = check_link_budget(cfg)
    assert b.capacity.bytes_per_s is None and b.load is None and b.fits
    assert "no bandwidth limit assumed" in b.text()
    link = tmp_path / "router.toml"
    link.write_text('[link]\nurl = "udpin://0.0.0.0:14540"\nserial_baud = 57600\n')
    routed = _cfg("--link", str(link))
    assert routed.link.serial_baud == 57600
    with pytest.raises(ParameterError, match="serial wire of 57600 baud"):
        check_link_budget(routed)
    with pytest.raises(ParameterError, match="serial_baud = 115200 but the URL"):
        link_capacity("serial:///dev/ttyS0:57600", 115200)


def test_the_budget_follows_the_streams_the_flight_asks_for():
    base = flight_budget(_cfg("--connect", "serial:///dev/ttyAMA0:921600"))
    sensor = flight_budget(_cfg("--connect", "serial:///dev/ttyAMA0:921600", "--wrench", "sensor"))
    # the FT sensor at min(250, 100) Hz as a full DEBUG_FLOAT_ARRAY frame (252-byte payload)
    assert sensor.inbound_bytes_per_s - base.inbound_bytes_per_s == pytest.approx(100.0 * frame_bytes(350))
    observer = flight_budget(_cfg("--connect", "serial:///dev/ttyAMA0:921600", "--wrench", "observer"), "ardupilot")
    assert observer.inbound_bytes_per_s - base.inbound_bytes_per_s == pytest.approx(250.0 * frame_bytes(36))
    actuator = flight_budget(_cfg("--connect", "serial:///dev/ttyAMA0:921600", "--output", "actuator"))
    assert actuator.outbound_bytes_per_s - base.outbound_bytes_per_s == pytest.approx(250.0 * (55 - 51))
    d = base.as_dict()
    assert d["capacity_bytes_per_s"] == 92_160.0 and d["fits"] and d["margin"] == MARGIN
    assert [s["message"] for s in d["outbound"]] == ["SET_ATTITUDE_TARGET", "HEARTBEAT", "TIMESYNC"]


def test_offboard_fly_refuses_a_link_too_slow_before_sending_anything(capsys, tmp_path):
    code = fly.main(["--connect", "serial:///dev/ttyUSB0:57600", "--task", "hover", "--arm", "--log-dir",
                     str(tmp_path)])
    assert code == 2
    err = capsys.readouterr().err
    assert "nothing was sent" in err and "at most 50 Hz fits" in err
    assert not list(tmp_path.iterdir())  # no .tlog, no CSV: the link was never opened


def test_before_the_autopilot_is_known_only_what_fits_neither_is_refused():
    cfg = _cfg("--connect", "serial:///dev/ttyAMA0:921600", "--wrench", "observer", "--rate", "500")
    assert not flight_budget(cfg, "px4").fits and flight_budget(cfg, "ardupilot").fits
    assert check_link_budget(cfg).fits  # ArduPilot's SERVO_OUTPUT_RAW fits: not refused before connecting
    with pytest.raises(ParameterError, match="at most 340 Hz fits"):
        check_link_budget(cfg, "px4")  # PX4's ACTUATOR_OUTPUT_STATUS at 500 Hz does not
