"""offboard.vehicle.binding and the MavlinkBackend's use of it: the app binds to one autopilot (peer, system,
component), refuses two at connect (exit 2, naming both), takes the FT sensor only from the configured
component, sends only to the bound peer on a udpin link, and lets only the allow-listed systems write its
parameters. Real UDP sockets on loopback (port 0), real pymavlink senders."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard.config.fly import LinkConfig
from offboard.flight.supervisor import refusals
from offboard.link.mavlink import MavlinkCodec, open_mavlink
from offboard.physics.params import ParameterError
from offboard.vehicle.backend import Capabilities
from offboard.vehicle.binding import Identity, VehicleBinding, peer_text
from offboard.vehicle.personality import VehicleError, personality_from_heartbeat
from tests.e2e.harness import app_for

A, B = ("127.0.0.1", 40001), ("127.0.0.1", 40002)


def _msg(codec: MavlinkCodec, m: Any) -> Any:
    (out,) = MavlinkCodec(1, 191).decode(codec.encode(m))
    return out


def _hb(sysid: int = 1, compid: int = 1, mav_type: int = mavlink.MAV_TYPE_QUADROTOR,
        autopilot: int = mavlink.MAV_AUTOPILOT_PX4) -> Any:
    c = MavlinkCodec(sysid, compid)
    return _msg(c, c.mav.heartbeat_encode(mav_type, autopilot, 0, 0, 4))


def _ft(sysid: int, compid: int) -> Any:
    c = MavlinkCodec(sysid, compid)
    return _msg(c, c.mav.debug_float_array_encode(0, b"FT_SENSOR", 1, [1.0] * 58))


# ------------------------------------------------------------------------------------------------ pure binding
def test_the_first_autopilot_heartbeat_binds_and_others_are_rivals():
    b = VehicleBinding()
    assert not b.heartbeat(_hb(255, 190, mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID), A)  # a GCS
    assert not b.heartbeat(_hb(1, 191, mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID), A)
    assert b.heartbeat(_hb(), A) and b.bound == Identity(A, 1, 1)
    assert not b.heartbeat(_hb(), B)  # same ids, another host: a rival
    assert not b.heartbeat(_hb(2, 1), A)  # another system through the same router: a rival
    assert [str(r) for r in b.rivals()] == ["system 1 component 1 at 127.0.0.1:40002",
                                            "system 2 component 1 at 127.0.0.1:40001"]
    assert b.is_vehicle(_hb(), A) and not b.is_vehicle(_hb(), B) and not b.is_vehicle(_hb(2, 1), A)


def test_the_link_file_names_the_vehicle():
    b = VehicleBinding(target_system=2, target_component=1, vehicle_address="127.0.0.1:40002")
    assert not b.heartbeat(_hb(1, 1), B) and not b.heartbeat(_hb(2, 1), A)
    assert b.heartbeat(_hb(2, 1), B) and b.bound == Identity(B, 2, 1)


def test_the_sensor_comes_only_from_the_configured_component_at_the_bound_peer():
    b = VehicleBinding(sensor_component=158)
    b.heartbeat(_hb(), A)
    assert b.is_sensor(_ft(1, 158), A)
    assert not b.is_sensor(_ft(1, 158), B)
    assert not b.is_sensor(_ft(1, 159), A) and not b.is_sensor(_ft(3, 158), A)
    b2 = VehicleBinding(sensor_system=7, sensor_component=42)
    b2.heartbeat(_hb(), A)
    assert b2.is_sensor(_ft(7, 42), A) and not b2.is_sensor(_ft(1, 158), A)


def test_refused_messages_are_counted_and_reported_once_per_source():
    b = VehicleBinding()
    b.heartbeat(_hb(), A)
    firsts = [b.refuse(_hb(2, 1)) for _ in range(3)] + [b.refuse(_ft(2, 1))]
    assert firsts == [True, False, False, False]
    assert b.summary()["refused"] == {"2/1": {"HEARTBEAT": 3, "DEBUG_FLOAT_ARRAY": 1}}
    assert peer_text(None) == "-" and peer_text(("tcp", "h", 5)) == "tcp h 5"


@pytest.mark.parametrize(("key", "value", "words"), [
    ("vehicle_address", "localhost", "HOST:PORT"), ("param_writers", [0], "1..255"), ("param_writers", 255, "list"),
    ("sensor_component", 300, "0..255"),
])
def test_bad_link_settings_are_refused(key, value, words):
    with pytest.raises(ParameterError, match=words):
        LinkConfig(**{key: value})


def test_a_backend_that_cannot_sign_refuses_a_signing_key(tmp_path):
    app = app_for(["--connect", "udpout://127.0.0.1:9", "--signing-key", str(tmp_path / "k")], tmp_path)

    class NoSigning:
        capabilities = Capabilities(name="mavsdk", position_name="p", signing=False, filters_sources=False)

    why = refusals(app.cfg, NoSigning())  # type: ignore[arg-type]
    assert any("--signing-key is not available with --backend mavsdk" in w for w in why)


# ------------------------------------------------------------------------------------------------ over UDP
class Autopilot:
    """A fake autopilot's socket: heartbeats (and anything else) from its own UDP port to the app's."""

    def __init__(self, sysid: int = 1, compid: int = 1) -> None:
        self.sysid, self.compid = sysid, compid
        self.received: list[Any] = []
        self.conn: Any = None

    async def open(self, port: int) -> Autopilot:
        self.conn = await open_mavlink(f"udpout://127.0.0.1:{port}", self.sysid, self.compid,
                                       lambda m, p: self.received.append(m))
        return self

    def heartbeat(self) -> None:
        self.conn.send(self.conn.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 4))

    def close(self) -> None:
        self.conn.close()


async def _open_app(tmp_path: Path, *extra: str) -> Any:
    app = app_for(["--connect", "udpin://127.0.0.1:0", *extra], tmp_path)
    await app.backend.open(app)
    return app, app.backend.conn.link.local_port


async def _until(pred: Any, timeout: float = 10.0) -> None:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while not pred():
        if loop.time() > end:
            raise TimeoutError
        await asyncio.sleep(0.01)


async def test_two_autopilots_before_engaging_are_refused_naming_both(tmp_path):
    app, port = await _open_app(tmp_path)
    first, second = await Autopilot().open(port), await Autopilot().open(port)  # both 1/1, two host ports
    try:
        connecting = asyncio.ensure_future(app.backend.connect())
        first.heartbeat()
        await connecting  # bound to the first
        second.heartbeat()  # heard while preparing
        await _until(lambda: app.backend.binding.rivals())
        sent = app.backend.conn.codec.stats.sent
        with pytest.raises(VehicleError) as err:
            await app.backend.enter_offboard(personality_from_heartbeat(12))
        assert app.backend.conn.codec.stats.sent == sent  # no mode command went out
        with pytest.raises(VehicleError):
            await app.backend.connect()  # and a connect that hears both refuses at once
    finally:
        first.close()
        second.close()
        app.backend.close()
    text = str(err.value)
    p1, p2 = first.conn.link.local_port, second.conn.link.local_port
    assert "two autopilots" in text and f"127.0.0.1:{p1}" in text and f"127.0.0.1:{p2}" in text


async def test_udpin_sends_to_the_bound_vehicle_never_to_the_last_speaker(tmp_path):
    app, port = await _open_app(tmp_path)
    vehicle, rogue = await Autopilot().open(port), await Autopilot(2, 1).open(port)
    try:
        connecting = asyncio.ensure_future(app.backend.connect())
        vehicle.heartbeat()
        await connecting
        rogue.heartbeat()  # speaks last, after the binding
        await _until(lambda: app.backend.binding.foreign)
        n_rogue = len(rogue.received)
        app.backend.link.send(app.backend.conn.mav.timesync_encode(0, 42))
        await _until(lambda: any(m.get_type() == "TIMESYNC" and m.ts1 == 42 for m in vehicle.received))
        await asyncio.sleep(0.05)
        assert len(rogue.received) == n_rogue  # nothing for the rogue
        assert app.backend.summary()["binding"]["refused"] == {"2/1": {"HEARTBEAT": 1}}
        assert any("ignoring system 2 component 1" in m for m in app.stats.messages)
    finally:
        vehicle.close()
        rogue.close()
        app.backend.close()


async def test_param_writes_only_from_the_allow_list(tmp_path):
    app, port = await _open_app(tmp_path)
    vehicle = await Autopilot().open(port)
    gcs, rogue = await Autopilot(255, 190).open(port), await Autopilot(7, 190).open(port)
    try:
        connecting = asyncio.ensure_future(app.backend.connect())
        vehicle.heartbeat()
        await connecting
        mass = app.params.table.value("IDA_MASS")
        rogue.conn.send(rogue.conn.mav.param_set_encode(1, 191, b"IDA_MASS", 0.8, 9))
        await _until(lambda: app.backend.param_sets_refused)
        assert app.params.table.value("IDA_MASS") == mass and not rogue.received  # dropped, no answer
        gcs.conn.send(gcs.conn.mav.param_set_encode(1, 191, b"IDA_MASS", 0.8, 9))
        await _until(lambda: any(m.get_type() == "PARAM_VALUE" for m in gcs.received))  # answered to its peer
        assert math.isclose(app.params.table.value("IDA_MASS"), 0.8, rel_tol=1e-6)
        assert app.backend.summary()["param_sets_refused"] == {"7/190": 1}
        assert any("PARAM_SET from system 7 component 190 ignored" in m for m in app.stats.messages)
    finally:
        for x in (vehicle, gcs, rogue):
            x.close()
        app.backend.close()
