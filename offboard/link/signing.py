"""MAVLink 2 message signing done safely: the key file, the outgoing timestamp, and a receive check that verifies
the signature *before* it accepts a frame's timestamp.

Why our own check: pymavlink's ``MAVLink.check_signature`` (2.4.x, every version up to at least 2.4.50) stores a
stream's timestamp before it compares the signature. One forged frame with the vehicle's (link id, system,
component) and a far-future timestamp then makes every genuine frame "old", and the receiver locks itself out.
Here the parser never sees the key (pymavlink parses and strips the 13-byte signature block without checking it);
:class:`SigningVerifier` checks each decoded frame's raw bytes: SHA-256 signature first, then the timestamp of
its stream, and only a frame with a good signature moves the stream's (and our own) timestamp.

Rules (the MAVLink 2 signing specification, as ArduPilot ``GCS_Signing.cpp`` and PX4 ``mavlink_sign_control.cpp``
apply them): once a key is set every unsigned, badly signed or replayed frame is dropped silently (no ACK) and
counted, except the short unsigned allow-list of the autopilot (:data:`UNSIGNED_ALLOWED`); a stream is
(link id, system, component); a new stream is accepted when its timestamp is at most one minute behind ours; a
frame whose timestamp is not newer than its stream's last is a replay.

Key file (:func:`load_key`): one of

* 32 raw bytes (a binary file of exactly 32 bytes);
* 64 hexadecimal characters (one line);
* an ASCII passphrase (one line, printable ASCII, 1..200 characters), hashed with SHA-256 as MAVProxy's
  ``signing setup PASSPHRASE`` / ``signing key PASSPHRASE`` does, so MAVProxy with the same passphrase
  interoperates.

A key file readable or writable by group or others (mode not 0600 or stricter) is refused; non-ASCII text is
refused; the key is never logged (:class:`SigningKey` prints as its SHA-256 fingerprint's first 8 hex digits).

Timestamp (:class:`SigningClock`): units of 10 µs since 2015-01-01 00:00:00 UTC, never going back: it starts at
``max(wall clock, saved value + PERSIST_INTERVAL_S)`` and is saved every :data:`PERSIST_INTERVAL_S` seconds next
to the key file (``<key file>.timestamp``), so a companion computer without a real-time clock that boots at 1970
still signs with a newer timestamp than before its reboot.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import re
import stat
import struct
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

__all__ = [
    "ARDUPILOT_UNSIGNED",
    "PERSIST_INTERVAL_S",
    "PX4_UNSIGNED",
    "SIGNATURE_LEN",
    "SigningClock",
    "SigningError",
    "SigningKey",
    "SigningStats",
    "SigningVerifier",
    "load_key",
    "signing_timestamp_now",
]

SIGNATURE_LEN = 13  # link id (1) + timestamp (6) + signature (6)
MAVLINK_IFLAG_SIGNED = 0x01
EPOCH_2015 = 1420070400.0  # 2015-01-01 00:00:00 UTC [s since 1970]
PERSIST_INTERVAL_S = 5.0
NEW_STREAM_WINDOW = 6000 * 1000  # 60 s in 10 µs units: a new stream may be this much behind our timestamp
_TS = struct.Struct("<Q")

# Unsigned messages accepted once a key is set (message ids, common.xml / ardupilotmega.xml):
# ArduPilot GCS_Signing.cpp accept_unsigned_callback: RADIO_STATUS (109) and RADIO (166), and its USB channel;
# PX4 mavlink_sign_control.cpp unsigned_messages[]: RADIO_STATUS (109), ADSB_VEHICLE (246), COLLISION (247).
ARDUPILOT_UNSIGNED = frozenset({109, 166})
PX4_UNSIGNED = frozenset({109, 246, 247})
UNSIGNED_ALLOWED = {"ardupilot": ARDUPILOT_UNSIGNED, "px4": PX4_UNSIGNED}


class SigningError(ValueError):
    """A key file that cannot be used; the message says what to change (never the key)."""


@dataclass(frozen=True)
class SigningKey:
    """A 32-byte MAVLink signing key and where it came from. ``repr``/``str`` show only a fingerprint."""

    secret: bytes = field(repr=False)
    path: str = ""
    kind: str = "raw"  # "raw", "hex" or "passphrase"

    def __post_init__(self) -> None:
        if len(self.secret) != 32:
            raise SigningError(f"a signing key is 32 bytes, got {len(self.secret)}")

    @property
    def fingerprint(self) -> str:
        """First 8 hex digits of SHA-256(key): names the key in logs without revealing it."""
        return hashlib.sha256(self.secret).hexdigest()[:8]

    def __str__(self) -> str:
        return f"signing key {self.fingerprint} ({self.kind}, {self.path or 'in memory'})"

    @classmethod
    def from_passphrase(cls, passphrase: str, path: str = "") -> SigningKey:
        """MAVProxy's ``passphrase_to_key``: SHA-256 of the ASCII passphrase."""
        return cls(hashlib.sha256(_ascii_passphrase(passphrase)).digest(), path, "passphrase")


def _ascii_passphrase(text: str) -> bytes:
    if not text:
        raise SigningError("the signing passphrase is empty")
    if len(text) > 200:
        raise SigningError("the signing passphrase is longer than 200 characters")
    try:
        data = text.encode("ascii")
    except UnicodeEncodeError:
        raise SigningError("the signing passphrase must be ASCII (MAVProxy hashes its ASCII bytes); "
                           "write it with ASCII characters only") from None
    if not all(0x20 <= b < 0x7F for b in data):
        raise SigningError("the signing passphrase must be printable ASCII (no control characters)")
    return data


def load_key(path: str | Path, check_mode: bool = True) -> SigningKey:
    """Read a key file (see the module docstring for its three formats).

    Raises
    ------
    SigningError
        Missing or unreadable file, mode other than 0600 (or stricter), bad format, non-ASCII text.
    """
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise SigningError(f"signing key file {p}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise SigningError(f"signing key file {p} is not a regular file")
    if check_mode and st.st_mode & 0o077:
        raise SigningError(f"signing key file {p} is readable or writable by others (mode "
                           f"{stat.S_IMODE(st.st_mode):04o}); run: chmod 600 {p}")
    data = p.read_bytes()
    if len(data) == 32 and not _is_text_line(data):
        return SigningKey(data, str(p), "raw")
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError:
        raise SigningError(f"signing key file {p}: neither 32 raw bytes nor ASCII text (64 hex characters or "
                           "a passphrase); non-ASCII passphrases are refused") from None
    line = text.strip("\r\n")
    if "\n" in line or "\r" in line:
        raise SigningError(f"signing key file {p}: one line expected (64 hex characters or a passphrase)")
    if re.fullmatch(r"[0-9A-Fa-f]{64}", line):
        return SigningKey(bytes.fromhex(line), str(p), "hex")
    try:
        return SigningKey.from_passphrase(line, str(p))
    except SigningError as exc:
        raise SigningError(f"signing key file {p}: {exc}") from None


def _is_text_line(data: bytes) -> bool:
    return all(0x20 <= b < 0x7F or b in (0x0A, 0x0D) for b in data)


def signing_timestamp_now(wall: Callable[[], float] = time.time) -> int:
    """The signing timestamp of the wall clock: 10 µs units since 2015-01-01 UTC (0 before 2015)."""
    return max(0, int((wall() - EPOCH_2015) * 1e5))


class SigningClock:
    """Our outgoing signing timestamp, never going back (see the module docstring).

    Parameters
    ----------
    store : Path or None
        The file the timestamp is saved to (None: not persisted, for tests and the emulator's own runs).
    wall : callable
        Wall clock [s since 1970].
    interval : float
        Save period [s]; a restart begins at the saved value plus this interval.
    """

    def __init__(self, store: Path | None, wall: Callable[[], float] = time.time,
                 interval: float = PERSIST_INTERVAL_S) -> None:
        self.store = store
        self._wall = wall
        self.interval = float(interval)
        saved = self._read()
        start = signing_timestamp_now(wall)
        if saved is not None:
            start = max(start, saved + int(self.interval * 1e5))
        self.value = start
        self.restarted_from = saved
        self._saved_at = -1e300
        self.save()

    def _read(self) -> int | None:
        if self.store is None:
            return None
        try:
            text = self.store.read_text(encoding="ascii").strip()
        except (OSError, UnicodeDecodeError):
            return None
        return int(text) if text.isdigit() else None

    def tick(self, sent_value: int) -> int:
        """After sending with ``sent_value`` (pymavlink's incremented counter): the next timestamp to use,
        ``max(counter, wall clock)``; saved when :attr:`interval` has passed since the last save."""
        self.value = max(int(sent_value), signing_timestamp_now(self._wall))
        if self._wall() - self._saved_at >= self.interval:
            self.save()
        return self.value

    def observe(self, received: int) -> None:
        """A verified frame's timestamp: ours is never behind it (the specification's rule)."""
        if received > self.value:
            self.value = int(received)

    def save(self) -> None:
        """Write the timestamp to :attr:`store` (mode 0600, atomically); errors are ignored (counted as not saved)."""
        self._saved_at = self._wall()
        if self.store is None:
            return
        tmp = self.store.with_name(self.store.name + ".tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w", encoding="ascii") as fh:
                fh.write(f"{self.value}\n")
            os.replace(tmp, self.store)
        except OSError:
            pass


@dataclass
class SigningStats:
    """What the verifier refused (and accepted)."""

    signed_ok: int = 0
    unsigned: int = 0  # unsigned frames dropped
    unsigned_allowed: int = 0  # unsigned frames of the allow-list let through
    bad_signature: int = 0
    replayed: int = 0  # timestamp not newer than the stream's last
    stale_stream: int = 0  # a new stream more than a minute behind our timestamp

    @property
    def dropped(self) -> int:
        return self.unsigned + self.bad_signature + self.replayed + self.stale_stream


class SigningVerifier:
    """Checks received frames against one key: signature first, then the stream's timestamp.

    Parameters
    ----------
    key : SigningKey
    clock : SigningClock
        Our timestamp (new streams are judged against it; verified frames move it forward).
    unsigned_allowed : iterable of int
        Message ids accepted unsigned (:data:`ARDUPILOT_UNSIGNED`, :data:`PX4_UNSIGNED`; empty for the app).
    """

    def __init__(self, key: SigningKey, clock: SigningClock, unsigned_allowed: Iterable[int] = ()) -> None:
        self.key = key
        self.clock = clock
        self.unsigned_allowed = frozenset(unsigned_allowed)
        self.streams: dict[tuple[int, int, int], int] = {}
        self.stats = SigningStats()

    def check(self, frame: bytes | bytearray, msg_id: int) -> str:
        """The verdict on one whole decoded frame: "signed" (accept), "allowed" (accept: unsigned allow-list),
        or why it is dropped: "unsigned", "bad_signature", "replayed", "stale_stream"."""
        s = self.stats
        if len(frame) < 10 or frame[0] != 0xFD or not frame[2] & MAVLINK_IFLAG_SIGNED:
            if msg_id in self.unsigned_allowed:
                s.unsigned_allowed += 1
                return "allowed"
            s.unsigned += 1
            return "unsigned"
        if len(frame) < 12 + SIGNATURE_LEN:
            s.bad_signature += 1
            return "bad_signature"
        want = hashlib.sha256(self.key.secret + bytes(frame[:-6])).digest()[:6]
        if not hmac.compare_digest(want, bytes(frame[-6:])):
            s.bad_signature += 1
            return "bad_signature"
        link_id = frame[-13]
        ts = _TS.unpack(bytes(frame[-12:-6]) + b"\x00\x00")[0]
        stream = (link_id, frame[5], frame[6])
        last = self.streams.get(stream)
        if last is not None:
            if ts <= last:
                s.replayed += 1
                return "replayed"
        elif ts + NEW_STREAM_WINDOW < self.clock.value:
            s.stale_stream += 1
            return "stale_stream"
        self.streams[stream] = ts
        self.clock.observe(ts)
        s.signed_ok += 1
        return "signed"


def key_store_path(key_path: str | Path) -> Path:
    """Where the signing timestamp of a key file is saved: ``<key file>.timestamp``."""
    p = Path(key_path)
    return p.with_name(p.name + ".timestamp")
