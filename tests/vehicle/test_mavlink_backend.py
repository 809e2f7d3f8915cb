"""offboard.vehicle.mavlink_backend's receive path over real UDP: the frames it does not decode (ids no part of
the app reads) still go into the .tlog, byte for byte, and into the binding's per-source counts."""

from __future__ import annotations

import asyncio
from collections import Counter
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from offboard.link.mavlink import RawFrame
from offboard.vehicle.mavlink_backend import DECODED_IDS
from tests.e2e.harness import app_for, start_vehicle
from tests.vehicle.test_binding import Autopilot, _open_app, _until


def _imu(ap: Autopilot) -> bytes:
    c = ap.conn
    frame = c.codec.encode(c.mav.highres_imu_encode(5, 0.1, 0.2, -9.8, 0.0, 0.0, 0.0, 0.2, 0.3, 0.4, 1013.0, 0.1,
                                                    10.0, 25.0, 0x1FFF))
    c.send_frame(frame)
    return frame


async def test_frames_not_decoded_reach_the_tlog_and_the_counts(tmp_path):
    app, port = await _open_app(tmp_path)
    backend = app.backend
    assert mavlink.MAVLINK_MSG_ID_HIGHRES_IMU not in DECODED_IDS
    assert backend.conn.codec.decode_ids == DECODED_IDS  # no observer: no motor outputs
    vehicle, rogue = await Autopilot().open(port), await Autopilot(2, 1).open(port)
    seen: list[object] = []
    on_message = backend.conn.on_message
    backend.conn.on_message = lambda m, p: (seen.append(m), on_message(m, p))
    try:
        connecting = asyncio.ensure_future(backend.connect())
        vehicle.heartbeat()
        await connecting
        mine, theirs = _imu(vehicle), _imu(rogue)
        await _until(lambda: backend.conn.codec.stats.skipped == 2)
        raws = [m for m in seen if isinstance(m, RawFrame)]
        assert [(m.get_srcSystem(), m.get_type()) for m in raws] == [(1, "HIGHRES_IMU"), (2, "HIGHRES_IMU")]
        assert backend.summary()["binding"]["refused"] == {"2/1": {"HIGHRES_IMU": 1}}
        assert backend.summary()["codec"]["skipped"] == 2
    finally:
        vehicle.close()
        rogue.close()
        backend.close()
    data = backend.tlog.path.read_bytes()
    assert mine in data and theirs in data  # as received, after their 8-byte stamps


def _stream(ap: Autopilot, msg: object, n: int = 2) -> None:
    for _ in range(n):
        ap.conn.send(msg)


def _interval_commands(ap: Autopilot) -> list[tuple[int, int, int, float]]:
    """(target system, target component, message id, interval [µs]) of each SET_MESSAGE_INTERVAL ``ap`` received."""
    return [(m.target_system, m.target_component, int(m.param1), m.param2) for m in ap.received
            if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL]


async def test_streams_nothing_reads_are_stopped_on_the_bound_autopilot_and_restored_as_the_link_closes(tmp_path):
    """Only ids heard at least twice from the bound autopilot that the receive path does not read are stopped
    (interval exactly -1, its answer not awaited); a rival's streams, a one-off frame, HEARTBEAT and the read ids
    (ATTITUDE) are not; close() asks for each again at the interval measured on the vehicle clock before the stop
    (here 20 ms: HIGHRES_IMU after each of three ATTITUDEs 20 ms apart), not at 0 (PX4: unlimited)."""
    app, port = await _open_app(tmp_path)
    backend = app.backend
    vehicle, rogue = await Autopilot().open(port), await Autopilot(2, 1).open(port)
    try:
        connecting = asyncio.ensure_future(backend.connect())
        vehicle.heartbeat()
        await connecting
        vm, rm = vehicle.conn.mav, rogue.conn.mav
        for k in range(3):
            _stream(vehicle, vm.attitude_encode(10 + 20 * k, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), n=1)
            await _until(lambda k=k: backend.conn.codec.stats.received >= 2 + 3 * k)
            _imu(vehicle)
            _imu(rogue)
        _stream(vehicle, vm.altitude_encode(5, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0), n=1)  # once: not a stream
        _stream(rogue, rm.altitude_encode(5, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0))
        vehicle.heartbeat()
        await _until(lambda: backend.conn.codec.stats.received >= 14)
        said = backend.stop_unused_streams()
        assert said is not None and "HIGHRES_IMU" in said and "ALTITUDE" not in said
        await _until(lambda: _interval_commands(vehicle))
        assert _interval_commands(vehicle) == [(1, 1, mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, -1.0)]
        summary = backend.summary()
        assert summary["streams_stopped"] == {"HIGHRES_IMU": mavlink.MAVLINK_MSG_ID_HIGHRES_IMU}
        assert summary["streams_restore_hz"] == {"HIGHRES_IMU": 50.0}
        assert backend.stop_unused_streams() is None  # once per flight: nothing counted after it
        backend.close()
        backend.close()  # closing twice restores once
        await _until(lambda: len(_interval_commands(vehicle)) >= 2)
        await asyncio.sleep(0.05)
        assert _interval_commands(vehicle)[1:] == [(1, 1, mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, 20000.0)]
        assert not _interval_commands(rogue)
    finally:
        vehicle.close()
        rogue.close()
        backend.close()


async def test_a_shared_link_keeps_every_stream(tmp_path):
    """``[link] stop_unused_streams = false`` (a router's link that others read too): nothing is asked."""
    link = tmp_path / "link.toml"
    link.write_text("[link]\nstop_unused_streams = false\n")
    app, port = await _open_app(tmp_path, "--link", str(link))
    backend = app.backend
    vehicle = await Autopilot().open(port)
    try:
        connecting = asyncio.ensure_future(backend.connect())
        vehicle.heartbeat()
        await connecting
        for _ in range(2):
            _imu(vehicle)
        await _until(lambda: backend.conn.codec.stats.skipped == 2)
        assert backend.stop_unused_streams() is None
        backend.close()
        vehicle.heartbeat()
        await asyncio.sleep(0.05)
        assert not _interval_commands(vehicle)
        assert "streams_stopped" not in backend.summary()
    finally:
        vehicle.close()
        backend.close()


def _around_stop(path: Path, stop_id: int) -> tuple[Counter[str], Counter[str]]:
    """The autopilot's (component 1) frames by type before and after the app's SET_MESSAGE_INTERVAL that stops
    ``stop_id``, read from the flight's .tlog with pymavlink's reader."""
    log = mavutil.mavlink_connection(str(path), dialect="common", robust_parsing=True)
    before: Counter[str] = Counter()
    after: Counter[str] = Counter()
    side = before
    while True:
        m = log.recv_msg()
        if m is None:
            break
        kind = m.get_type()
        if (kind == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and int(m.param1) == stop_id
                and m.param2 == -1.0):
            side = after
        elif m.get_srcComponent() == 1:
            side[kind] += 1
    log.close()
    return before, after


@pytest.mark.e2e
async def test_a_flight_against_the_emulator_stops_the_streams_it_does_not_read(tmp_path):
    """A lockstep hover against the emulator (PX4's default API streams): the unread ones are stopped as the task
    starts and stop coming; what the flight reads or the plot reads from the .tlog keeps coming."""
    async with start_vehicle() as emu:
        app = app_for(["--connect", emu.api_url, "--task", "hover", "--arm", "--duration", "1"], tmp_path)
        code = await app.run()
    assert code == 0, app.stats.exit_reason
    s = app.stats.summary()
    stopped = set(s["streams_stopped"])
    assert {"HIGHRES_IMU", "ATTITUDE_QUATERNION", "ODOMETRY", "GLOBAL_POSITION_INT"} <= stopped
    kept = {"ATTITUDE", "LOCAL_POSITION_NED", "EXTENDED_SYS_STATE", "HOME_POSITION", "HEARTBEAT", "TIMESYNC",
            "SERVO_OUTPUT_RAW", "ACTUATOR_OUTPUT_STATUS", "ESTIMATOR_STATUS"}
    assert not stopped & kept
    assert s["streams_restore_hz"]["HIGHRES_IMU"] == pytest.approx(50.0, rel=0.05)  # its rate before the stop
    assert any("asked the autopilot to stop" in m for m in app.stats.messages)
    before, after = _around_stop(Path(s["tlog"]), mavlink.MAVLINK_MSG_ID_HIGHRES_IMU)
    assert before["HIGHRES_IMU"] > 50  # 50 Hz until the task starts
    for name in stopped:
        assert after[name] <= 2, (name, after[name])  # at most what the emulator had sent already
    assert after["ATTITUDE"] > 200 and after["LOCAL_POSITION_NED"] > 20 and after["SERVO_OUTPUT_RAW"] > 3
