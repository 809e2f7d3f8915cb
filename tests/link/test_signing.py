"""offboard.link.signing: key files, the persisted timestamp, and the receive check that verifies the signature
before it accepts the timestamp (against pymavlink's own check, which a forged frame locks out)."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard.link.mavlink import MavlinkCodec, RawFrame, is_signed
from offboard.link.signing import (
    ARDUPILOT_UNSIGNED,
    PERSIST_INTERVAL_S,
    PX4_UNSIGNED,
    SigningClock,
    SigningError,
    SigningKey,
    key_store_path,
    load_key,
    signing_timestamp_now,
)

PASS = "correct horse battery staple"


def _key_file(tmp_path: Path, data: bytes, mode: int = 0o600) -> Path:
    p = tmp_path / "key"
    p.write_bytes(data)
    os.chmod(p, mode)
    return p


def _pair(key: SigningKey, allowed: frozenset[int] = frozenset()) -> tuple[MavlinkCodec, MavlinkCodec]:
    vehicle, app = MavlinkCodec(1, 1), MavlinkCodec(1, 191)
    vehicle.enable_signing(key, SigningClock(None))
    app.enable_signing(key, SigningClock(None), allowed)
    return vehicle, app


def _attitude(c: MavlinkCodec, t_ms: int = 1000) -> bytes:
    return c.encode(c.mav.attitude_encode(t_ms, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0))


# ------------------------------------------------------------------------------------------------ key files
def test_the_three_key_formats(tmp_path):
    raw = bytes(range(32))
    assert load_key(_key_file(tmp_path, raw)).secret == raw
    assert load_key(_key_file(tmp_path, raw.hex().encode() + b"\n")).secret == raw
    k = load_key(_key_file(tmp_path, PASS.encode() + b"\n"))
    assert k.kind == "passphrase" and k.secret == hashlib.sha256(PASS.encode("ascii")).digest()  # MAVProxy's


def test_mavproxy_passphrase_to_key_is_ours():
    mod = pytest.importorskip("MAVProxy.modules.mavproxy_signing")
    assert mod.SigningModule.passphrase_to_key(None, PASS) == SigningKey.from_passphrase(PASS).secret


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o660])
def test_a_key_file_others_can_read_is_refused(tmp_path, mode):
    with pytest.raises(SigningError, match="chmod 600"):
        load_key(_key_file(tmp_path, PASS.encode(), mode))


@pytest.mark.parametrize(("data", "words"), [
    ("pässwort".encode(), "ASCII"), (b"", "empty"), (b"a\nb\n", "one line"), (b"x" * 201, "200"),
    (b"tab\there", "printable"),
])
def test_bad_key_files_are_refused(tmp_path, data, words):
    with pytest.raises(SigningError, match=words):
        load_key(_key_file(tmp_path, data))


def test_the_key_is_never_printed(tmp_path):
    k = load_key(_key_file(tmp_path, PASS.encode()))
    for text in (str(k), repr(k)):
        assert PASS not in text and k.secret.hex() not in text and k.fingerprint in str(k)


def test_a_missing_key_file_says_which(tmp_path):
    with pytest.raises(SigningError, match="nokey"):
        load_key(tmp_path / "nokey")


# ------------------------------------------------------------------------------------------------ timestamp
def test_the_timestamp_restarts_after_the_saved_one_even_with_the_clock_at_1970(tmp_path):
    store = key_store_path(tmp_path / "key")
    wall = [1.8e9]  # 2027
    a = SigningClock(store, lambda: wall[0])
    assert a.value == signing_timestamp_now(lambda: wall[0])
    wall[0] += 7.0
    a.tick(a.value + 3)  # 7 s later: saved (every PERSIST_INTERVAL_S)
    saved = int(store.read_text())
    assert saved == a.value and oct(store.stat().st_mode & 0o777) == "0o600"
    b = SigningClock(store, lambda: 0.0)  # reboot without a real-time clock: the wall clock says 1970
    assert b.restarted_from == saved
    assert b.value == saved + int(PERSIST_INTERVAL_S * 1e5)  # never back: the saved value plus the interval


def test_the_timestamp_never_goes_back():
    wall = [1.8e9]
    c = SigningClock(None, lambda: wall[0])
    v = c.value
    wall[0] -= 100.0  # the wall clock stepped back
    assert c.tick(v + 1) == v + 1
    c.observe(v + 10**6)  # a verified frame from the future: ours follows
    assert c.value == v + 10**6


# ------------------------------------------------------------------------------------------------ receive check
def test_signed_frames_pass_and_unsigned_ones_do_not():
    key = SigningKey.from_passphrase(PASS)
    vehicle, app = _pair(key)
    (m,) = app.decode(_attitude(vehicle))
    assert is_signed(m)
    plain = MavlinkCodec(1, 1)
    assert app.decode(_attitude(plain)) == []
    assert app.signing.stats.unsigned == 1


def test_badly_signed_and_replayed_frames_are_dropped():
    key = SigningKey.from_passphrase(PASS)
    vehicle, app = _pair(key)
    frame = _attitude(vehicle)
    assert len(app.decode(frame)) == 1
    assert app.decode(frame) == []  # the same frame again: replayed
    other, _ = _pair(SigningKey.from_passphrase("another key"))
    assert app.decode(_attitude(other)) == []
    st = app.signing.stats
    assert (st.signed_ok, st.replayed, st.bad_signature) == (1, 1, 1)


def test_a_forged_future_timestamp_does_not_lock_the_app_out():
    """One forged frame with the vehicle's (link, system, component) and a far-future timestamp, then genuine
    frames: pymavlink's own check (timestamp stored before the signature is compared) refuses every genuine frame
    after it; ours refuses only the forged one."""
    key = SigningKey.from_passphrase(PASS)
    vehicle, app = _pair(key)
    genuine = [_attitude(vehicle, 1000 + i) for i in range(5)]
    forged = bytearray(genuine[0])
    forged[-12:-6] = (int.from_bytes(forged[-12:-6], "little") + 10**11).to_bytes(6, "little")
    ours = [len(app.decode(f)) for f in (genuine[0], bytes(forged), *genuine[1:])]
    assert ours == [1, 0, 1, 1, 1, 1]
    assert app.signing.stats.bad_signature == 1
    naive = mavlink.MAVLink(None, 1, 191)  # pymavlink checking by itself, as mavutil's setup_signing does
    naive.signing.secret_key = key.secret
    naive.signing.sign_outgoing = True
    naive.robust_parsing = True
    theirs = [sum(m.get_type() == "ATTITUDE" for m in naive.parse_buffer(f) or [])
              for f in (genuine[0], bytes(forged), *genuine[1:])]
    assert theirs == [1, 0, 0, 0, 0, 0]  # locked out: why we check the signature first


def test_a_new_stream_more_than_a_minute_old_is_refused():
    key = SigningKey.from_passphrase(PASS)
    old = MavlinkCodec(1, 1)
    old.enable_signing(key, SigningClock(None, lambda: 1.8e9 - 120.0))
    app = MavlinkCodec(1, 191)
    app.enable_signing(key, SigningClock(None, lambda: 1.8e9))
    assert app.decode(_attitude(old)) == []
    assert app.signing.stats.stale_stream == 1


@pytest.mark.parametrize(("allowed", "msg_id"), [(ARDUPILOT_UNSIGNED, 109), (ARDUPILOT_UNSIGNED, 166),
                                                 (PX4_UNSIGNED, 246), (PX4_UNSIGNED, 247)])
def test_the_autopilots_unsigned_allow_lists(allowed, msg_id):
    assert msg_id in allowed
    _, app = _pair(SigningKey.from_passphrase(PASS), allowed)
    plain = MavlinkCodec(3, 68)
    radio = plain.encode(plain.mav.radio_status_encode(200, 190, 90, 10, 5, 0, 0))
    assert len(app.decode(radio)) == (1 if 109 in allowed else 0)
    assert app.decode(_attitude(plain)) == []


def test_what_we_send_is_signed_with_a_rising_timestamp():
    key = SigningKey.from_passphrase(PASS)
    vehicle, _ = _pair(key)
    a, b = _attitude(vehicle), _attitude(vehicle)
    assert a[2] & 1 and b[2] & 1
    assert int.from_bytes(b[-12:-6], "little") > int.from_bytes(a[-12:-6], "little")


def test_frames_not_decoded_are_verified_first():
    """With ``decode_ids`` a frame of an unused id is not decoded, but its signature is checked as any other's:
    unsigned, badly signed and replayed ones are refused and counted; a good one is handed over, signed."""
    key = SigningKey.from_passphrase(PASS)
    vehicle, app = _pair(key)
    app.decode_ids = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT})
    frame = _attitude(vehicle)
    (m,) = app.decode(frame)
    assert isinstance(m, RawFrame) and is_signed(m) and app.stats.skipped == 1
    assert app.decode(frame) == []  # replayed
    assert app.decode(_attitude(MavlinkCodec(1, 1))) == []  # unsigned
    other, _ = _pair(SigningKey.from_passphrase("another key"))
    assert app.decode(_attitude(other)) == []  # badly signed
    st = app.signing.stats
    assert (st.signed_ok, st.replayed, st.unsigned, st.bad_signature) == (1, 1, 1, 1)
    assert (app.stats.refused, app.stats.skipped) == (3, 1)
