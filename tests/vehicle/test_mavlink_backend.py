"""offboard.vehicle.mavlink_backend's receive path over real UDP: the frames it does not decode (ids no part of
the app reads) still go into the .tlog, byte for byte, and into the binding's per-source counts."""

from __future__ import annotations

import asyncio

from pymavlink.dialects.v20 import common as mavlink

from offboard.link.mavlink import RawFrame
from offboard.vehicle.mavlink_backend import DECODED_IDS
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
