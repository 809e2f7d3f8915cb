"""The codec: round trips, per-peer parsing, bad CRC / garbage / unknown ids counted, thrust_body extension, and
``decode_ids`` (unused ids handed over undecoded, counted exactly as when everything is decoded)."""

from __future__ import annotations

import asyncio
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavc
from pymavlink.generator.mavcrc import x25crc

from offboard.link.mavlink import (
    MavlinkCodec,
    RawFrame,
    attitude_target_thrust_body,
    finite,
    is_for,
    is_signed,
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


# ------------------------------------------------------------------ decode_ids: only what is used is decoded
def _frames(tx: MavlinkCodec) -> tuple[bytes, bytes]:
    att = tx.encode(tx.mav.attitude_encode(1000, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03))
    imu = tx.encode(tx.mav.highres_imu_encode(5, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.3, 0.4, 1013.0, 0.1,
                                              10.0, 25.0, 0x1FFF))
    return att, imu


def test_unused_ids_are_handed_over_undecoded_with_their_bytes() -> None:
    tx = MavlinkCodec(7, 1)
    att, imu = _frames(tx)
    rx = MavlinkCodec(1, 191)
    rx.decode_ids = frozenset({mavc.MAVLINK_MSG_ID_ATTITUDE})
    a, raw, a2 = rx.decode(att + imu + att)  # several frames in one datagram
    assert isinstance(raw, RawFrame) and not isinstance(a, RawFrame) and not isinstance(a2, RawFrame)
    assert a.get_type() == "ATTITUDE" and a.roll == pytest.approx(0.1) and a.get_msgbuf() == att
    assert (raw.get_type(), raw.get_msgId(), raw.get_srcSystem(), raw.get_srcComponent(), raw.get_seq()) == (
        "HIGHRES_IMU", mavc.MAVLINK_MSG_ID_HIGHRES_IMU, 7, 1, 1)
    assert raw.get_msgbuf() == imu and not is_signed(raw) and is_for(raw, 1, 191)
    assert not hasattr(raw, "xacc")  # no fields: what reads one must be in decode_ids
    assert (rx.stats.received, rx.stats.skipped) == (3, 1)


def _corruptions(frames: list[bytes]) -> list[bytes]:
    """Datagrams of good and damaged frames: a flipped CRC, a flipped payload byte, garbage before, between and
    after frames, a truncated frame, unknown incompat flags, an unknown id, an empty datagram."""
    out: list[bytes] = [b""]
    for f in frames:
        for k in (-1, -2, 10, 3):
            b = bytearray(f)
            b[k] ^= 0x5A
            out.append(bytes(b))
        out += [b"\x00garbage" + f, f + b"\x13\x37", f[:-3], f + f[:9], f[:5] + f, b"\xfd\x02" + f]
        flags = bytearray(f)
        flags[2] |= 0x04
        out.append(bytes(flags))
        unknown = bytearray(f)
        unknown[7:10] = (60000).to_bytes(3, "little")
        out.append(bytes(unknown))
    return out


def test_what_is_not_decoded_is_counted_exactly_as_when_everything_is() -> None:
    tx = MavlinkCodec(7, 1)
    att, imu = _frames(tx)
    full, peek = MavlinkCodec(1, 191), MavlinkCodec(1, 191)
    peek.decode_ids = frozenset({mavc.MAVLINK_MSG_ID_ATTITUDE})
    for data in _corruptions([att, imu]):
        a, b = full.decode(data), peek.decode(data)
        assert [m.get_type() for m in a] == [m.get_type() for m in b], data.hex()
        assert [bytes(m.get_msgbuf()) for m in a] == [bytes(m.get_msgbuf()) for m in b]
    fs, ps = vars(full.stats), vars(peek.stats)
    assert ps.pop("skipped") > 0 and fs.pop("skipped") == 0
    assert fs == ps and fs["bad_crc"] > 0 and fs["garbage"] > 0 and fs["unknown_id"] > 0


def test_stream_links_decode_everything() -> None:
    tx = MavlinkCodec(7, 1)
    _, imu = _frames(tx)
    rx = MavlinkCodec(1, 191)
    rx.decode_ids = frozenset({mavc.MAVLINK_MSG_ID_ATTITUDE})
    (m,) = rx.decode(imu, "tcp", datagram=False)  # TCP / serial: pymavlink frames the byte stream
    assert m.get_type() == "HIGHRES_IMU" and not isinstance(m, RawFrame)


# ------------------------------------------------------------------ the used ids' decode in a datagram
def _attrs(m) -> dict:
    d = dict(vars(m))
    h = d.pop("_header")
    d["_header"] = vars(h)
    return d


@given(values=st.lists(st.floats(width=32, allow_nan=True), min_size=6, max_size=6), stamp=st.integers(0, 2**32 - 1),
       zeros=st.integers(0, 7), seq=st.integers(0, 255), sysid=st.integers(1, 255), compid=st.integers(0, 255),
       mode=st.integers(0, 2**32 - 1))
def test_used_ids_decode_as_pymavlink_decodes(values, stamp, zeros, seq, sysid, compid, mode):
    """ATTITUDE, LOCAL_POSITION_NED and HEARTBEAT (fields reordered on the wire) in one datagram through the codec's
    header read: the same objects as pymavlink's ``decode`` of each frame, attribute by attribute (NaN payloads
    compared by their bits), trailing zero bytes trimmed on the wire included."""
    v = [0.0 if i >= 6 - zeros else x for i, x in enumerate(values)]
    tx = mavc.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    tx.seq = seq
    frames = [tx.attitude_encode(stamp, *v).pack(tx),
              tx.local_position_ned_encode(stamp if zeros < 7 else 0, *v).pack(tx),
              tx.heartbeat_encode(2, 12, 0 if zeros else 81, mode, 4, 3).pack(tx)]
    codec = MavlinkCodec(1, 191)
    codec.decode_ids = frozenset({mavc.MAVLINK_MSG_ID_ATTITUDE, mavc.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                                  mavc.MAVLINK_MSG_ID_HEARTBEAT})
    got = codec.decode(b"".join(bytes(f) for f in frames), ("127.0.0.1", 5), datagram=True)
    ref = mavc.MAVLink(None)
    want = [ref.decode(bytearray(f)) for f in frames]
    assert [m.get_type() for m in got] == ["ATTITUDE", "LOCAL_POSITION_NED", "HEARTBEAT"]
    for g, w in zip(got, want, strict=True):
        a, b = _attrs(g), _attrs(w)
        assert list(a) == list(b)
        for k in a:
            x, y = a[k], b[k]
            if isinstance(x, float):
                assert struct.pack("<d", x) == struct.pack("<d", y), k
            else:
                assert x == y, k
        assert g.get_msgbuf() == w.get_msgbuf() and g.get_srcSystem() == sysid and g.get_srcComponent() == compid
    assert codec.stats.received == 3


def test_a_used_id_with_a_bad_crc_is_counted_as_pymavlink_counts_it():
    tx = mavc.MAVLink(None, srcSystem=1, srcComponent=1)
    f = bytearray(tx.attitude_encode(5, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(tx))
    f[-1] ^= 0xFF
    codec = MavlinkCodec(1, 191)
    codec.decode_ids = frozenset({mavc.MAVLINK_MSG_ID_ATTITUDE})
    assert codec.decode(bytes(f), ("127.0.0.1", 5), datagram=True) == []
    assert (codec.stats.bad_crc, codec.stats.received) == (1, 0)
