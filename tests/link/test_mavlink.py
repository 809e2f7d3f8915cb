"""The codec: round trips, per-peer parsing, bad CRC / garbage / unknown ids counted, thrust_body extension."""

from __future__ import annotations

import asyncio
import struct

import pytest
from pymavlink.dialects.v20 import common as mavc
from pymavlink.generator.mavcrc import x25crc

from offboard.link.mavlink import (
    MavlinkCodec,
    attitude_target_thrust_body,
    finite,
    is_for,
    open_mavlink,
    px4_custom_mode,
    px4_mode_name,
)


def _heartbeat(codec: MavlinkCodec) -> bytes:
    return codec.encode(codec.mav.heartbeat_encode(mavc.MAV_TYPE_QUADROTOR, mavc.MAV_AUTOPILOT_PX4, 0, 0, 3))


def test_round_trip_ids_and_sequence() -> None:
    tx, rx = MavlinkCodec(1, 1), MavlinkCodec(255, 190)
    frames = [_heartbeat(tx) for _ in range(3)]
    assert frames[0][0] == 0xFD  # MAVLink 2
    msgs = rx.decode(b"".join(frames))
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"] * 3
    assert [m.get_seq() for m in msgs] == [0, 1, 2]
    assert msgs[0].get_srcSystem() == 1 and msgs[0].get_srcComponent() == 1
    assert rx.stats.received == 3 and tx.stats.sent == 3


def test_bad_crc_garbage_and_unknown_ids_are_counted_not_delivered() -> None:
    tx, rx = MavlinkCodec(1, 1), MavlinkCodec(2, 1)
    good = _heartbeat(tx)
    bad = bytearray(_heartbeat(tx))
    bad[-1] ^= 0xFF
    assert rx.decode(bytes(bad)) == []
    assert rx.stats.bad_crc == 1
    assert rx.decode(b"\x00\x01garbage-bytes\x02") == []
    assert rx.stats.garbage >= 1
    # a frame with an id this dialect does not know (MAVLink 2 id 60000, CRC made the same way)
    payload = b"\x01\x02"
    hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 7, 9, 9, 60000 & 0xFFFF, 60000 >> 16)
    crc = x25crc(hdr[1:] + payload)
    crc.accumulate(bytes([0]))
    unknown = hdr + payload + struct.pack("<H", crc.crc)
    assert rx.decode(unknown) == []
    assert rx.stats.unknown_id == 1
    # a truncated frame at the end of a datagram is dropped and the next datagram decodes
    assert rx.decode(good[:7]) == []
    assert [m.get_type() for m in rx.decode(good)] == ["HEARTBEAT"]


def test_stream_mode_keeps_partial_frames() -> None:
    tx, rx = MavlinkCodec(1, 1), MavlinkCodec(2, 1)
    f = _heartbeat(tx)
    assert rx.decode(f[:5], "p", datagram=False) == []
    assert [m.get_type() for m in rx.decode(f[5:], "p", datagram=False)] == ["HEARTBEAT"]


def test_peers_have_their_own_parsers() -> None:
    tx, rx = MavlinkCodec(1, 1), MavlinkCodec(2, 1)
    f1, f2 = _heartbeat(tx), _heartbeat(tx)
    assert rx.decode(f1[:6], "a", datagram=False) == []
    assert len(rx.decode(f2, "b", datagram=False)) == 1
    assert len(rx.decode(f1[6:], "a", datagram=False)) == 1


def _set_attitude_target_with_thrust_body(tb: tuple[float, float, float]) -> bytes:
    """A #82 frame as a newer common.xml sender emits it (thrust_body extension), CRC by pymavlink's x25crc."""
    codec = MavlinkCodec(255, 190)
    base = codec.encode(codec.mav.set_attitude_target_encode(5, 1, 1, 128 | 32, [1, 0, 0, 0], 0.1, 0.2, 0.3, 0.5))
    plen = base[1]
    payload = base[10 : 10 + plen] + b"\x00" * (39 - plen) + struct.pack("<3f", *tb)
    while payload and payload[-1] == 0:
        payload = payload[:-1]
    hdr = bytes([0xFD, len(payload)]) + base[2:10]
    crc = x25crc(hdr[1:] + payload)
    crc.accumulate(bytes([mavc.MAVLink_set_attitude_target_message.crc_extra]))
    return hdr + payload + struct.pack("<H", crc.crc)


def test_thrust_body_extension_is_read_from_the_payload() -> None:
    rx = MavlinkCodec(1, 1)
    (m,) = rx.decode(_set_attitude_target_with_thrust_body((0.0, 0.0, -0.6)))
    assert m.get_type() == "SET_ATTITUDE_TARGET"
    assert m.thrust == pytest.approx(0.5)
    assert attitude_target_thrust_body(m) == pytest.approx((0.0, 0.0, -0.6))
    # and a sender without the extension gives zeros
    tx = MavlinkCodec(255, 190)
    (m2,) = rx.decode(tx.encode(tx.mav.set_attitude_target_encode(5, 1, 1, 128, [1, 0, 0, 0], 0, 0, 0, 0.5)))
    assert attitude_target_thrust_body(m2) == (0.0, 0.0, 0.0)


def test_targets_modes_and_finite() -> None:
    tx = MavlinkCodec(255, 190)
    (m,) = MavlinkCodec(1, 1).decode(tx.encode(tx.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)))
    assert is_for(m, 1, 1) and not is_for(m, 2) and not is_for(m, 1, 5)
    assert px4_custom_mode("OFFBOARD") == 393216
    assert px4_custom_mode("POSCTL") == 196608
    assert px4_custom_mode("AUTO.LOITER") == 50593792
    assert px4_mode_name(50593792) == "AUTO.LOITER" and px4_mode_name(393216) == "OFFBOARD"
    assert finite(1.0, 2) and not finite(float("nan")) and not finite(float("inf"), 0.0)


def test_bad_ids_refused() -> None:
    with pytest.raises(ValueError):
        MavlinkCodec(0, 1)
    with pytest.raises(ValueError):
        MavlinkCodec(1, 256)


async def test_open_mavlink_over_udp() -> None:
    got: list = []
    ev = asyncio.Event()

    def on_msg(msg, peer) -> None:
        got.append((msg, peer))
        ev.set()

    server = await open_mavlink("udpin://127.0.0.1:0", 1, 1, on_msg)
    client = await open_mavlink(f"udpout://127.0.0.1:{server.link.local_port}", 255, 190, lambda m, p: None)
    try:
        client.send(client.mav.heartbeat_encode(6, 8, 0, 0, 4))
        await asyncio.wait_for(ev.wait(), 5)
        msg, peer = got[0]
        assert msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == 255
        assert peer == ("127.0.0.1", client.link.local_port)
    finally:
        client.close()
        server.close()
