"""MAVLink 2 over a :class:`~offboard.link.transport.Link`, with pymavlink's generated codec.

Framing, CRC and signing are pymavlink's (``pymavlink.dialects.v20.common`` by default, ``ardupilotmega`` on
request); nothing here builds frames by hand. With :meth:`MavlinkCodec.enable_signing` every frame sent is signed
by pymavlink, and every frame received is checked by :class:`offboard.link.signing.SigningVerifier` (signature
before timestamp; pymavlink's own receive check is never used, see that module): what it refuses is counted in
:attr:`MavlinkCodec.signing` and never reaches ``on_message``; an accepted signed message answers True to
:func:`is_signed`.

Typical use (app side or emulator side)::

    conn = await open_mavlink("udpin://0.0.0.0:14540", sysid=1, compid=191, on_message=handle)
    conn.send(conn.mav.heartbeat_encode(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, 0))
    def handle(msg, peer): ...          # msg: a pymavlink message (msg.get_type(), msg.get_srcSystem(), fields)

Receiving: each peer has its own parser (several UDP senders or TCP clients cannot corrupt each other's frames);
a UDP datagram is a unit, so a partial frame left at its end is discarded and counted. Bad CRCs, garbage bytes and
unknown message ids are counted in :class:`CodecStats` and never reach ``on_message``.

Decoding only what is used (:attr:`MavlinkCodec.decode_ids`, None by default: everything is decoded): in a UDP
datagram the codec reads each MAVLink 2 frame's header itself, and a frame whose message id is not in the set is
not decoded: its CRC is checked (with the message's CRC extra, as pymavlink would), then its signature when
signing is on (the same :class:`~offboard.link.signing.SigningVerifier`, signature before timestamp), and it is
handed over as a :class:`RawFrame` (ids, type name, the frame's bytes; no fields), counted in
``CodecStats.skipped``. Anything the header read does not recognise (no start marker, a truncated frame, unknown
flags or id) goes to pymavlink's parser as before, so garbage, bad CRCs and unknown ids are counted exactly as
without the set. A frame of a used id goes straight to pymavlink's generated ``decode`` (its byte-by-byte framing,
``parse_char``, is skipped: the header was read). Measured on the 2-core machine: ATTITUDE 12.2 µs through
``parse_buffer``, a skipped HIGHRES_IMU 3.6 µs (docs/cpu.md).

Sending: ``conn.mav.<name>_encode(...)`` builds a message and :meth:`MavlinkConnection.send` packs it with our
sysid / compid and the next sequence number (MAVLink 2 framing).

Known gap of pymavlink 2.4.50: its bundled common.xml lacks ``thrust_body`` (an extension of
SET_ATTITUDE_TARGET #82). :func:`attitude_target_thrust_body` reads it from the raw payload when the codec does
not decode it (so a newer sender's thrust_body is not lost), and returns the decoded field when it does.
"""

from __future__ import annotations

import importlib
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from offboard.link.signing import SigningClock, SigningKey, SigningVerifier
from offboard.link.transport import Link, Peer, open_link
from offboard.link.urls import LinkUrl, parse_url

__all__ = [
    "ARDUCOPTER_MODES",
    "PX4_MODES",
    "CodecStats",
    "MavlinkCodec",
    "MavlinkConnection",
    "RawFrame",
    "attitude_target_thrust_body",
    "dialect",
    "is_for",
    "is_signed",
    "open_mavlink",
    "px4_custom_mode",
    "px4_mode_name",
]

# PX4 custom modes: name -> (main mode, sub mode). custom_mode = main << 16 | sub << 24.
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "AUTO.READY": (4, 1),
    "AUTO.TAKEOFF": (4, 2),
    "AUTO.LOITER": (4, 3),  # "Hold"
    "AUTO.MISSION": (4, 4),
    "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6),
    "ACRO": (5, 0),
    "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
}
# ArduCopter flight modes: name -> custom_mode number.
ARDUCOPTER_MODES: dict[str, int] = {
    "STABILIZE": 0,
    "ACRO": 1,
    "ALT_HOLD": 2,
    "AUTO": 3,
    "GUIDED": 4,
    "LOITER": 5,
    "RTL": 6,
    "CIRCLE": 7,
    "LAND": 9,
    "POSHOLD": 16,
    "BRAKE": 17,
    "SMART_RTL": 21,
    "GUIDED_NOGPS": 20,
}


def px4_custom_mode(name: str) -> int:
    """HEARTBEAT ``custom_mode`` of a PX4 mode name (see :data:`PX4_MODES`); KeyError for an unknown name."""
    main, sub = PX4_MODES[name]
    return (main << 16) | (sub << 24)


def px4_mode_name(custom_mode: int) -> str:
    """PX4 mode name of a HEARTBEAT ``custom_mode``; ``"UNKNOWN(main,sub)"`` if not in the table."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    for name, ms in PX4_MODES.items():
        if ms == (main, sub):
            return name
    if main != 4:
        for name, ms in PX4_MODES.items():
            if ms[0] == main:
                return name
    return f"UNKNOWN({main},{sub})"


def dialect(name: str = "common") -> ModuleType:
    """The pymavlink MAVLink 2 dialect module ``pymavlink.dialects.v20.<name>``."""
    if name not in ("common", "ardupilotmega", "minimal", "standard", "development"):
        raise ValueError(f"unsupported MAVLink dialect {name!r}; use 'common' or 'ardupilotmega'")
    return importlib.import_module(f"pymavlink.dialects.v20.{name}")


@dataclass
class CodecStats:
    """Receive / send counters of a codec."""

    received: int = 0
    bad_crc: int = 0
    garbage: int = 0  # bytes before a start marker, truncated frames, bad lengths or flags
    unknown_id: int = 0
    refused: int = 0  # valid frames the signing verifier refused (unsigned, badly signed, replayed)
    skipped: int = 0  # valid frames handed over undecoded (RawFrame: id not in decode_ids); counted in received too
    sent: int = 0
    bytes_sent: int = 0


_V2 = 0xFD  # MAVLink 2 start marker
_V2_MIN = 12  # header (10) + CRC (2) of a MAVLink 2 frame without payload


class RawFrame:
    """A valid MAVLink 2 frame handed over without decoding (its id is not in :attr:`MavlinkCodec.decode_ids`).

    It answers what the receive path asks of every message before it looks at fields: ``get_type()`` (the
    pymavlink name, e.g. ``"HIGHRES_IMU"``), ``get_msgId()``, ``get_srcSystem()``, ``get_srcComponent()``,
    ``get_seq()`` and ``get_msgbuf()`` (the frame as received, signature included). It has no fields: code that
    reads one must have the id in ``decode_ids``.
    """

    __slots__ = ("_buf", "_msgid", "_name", "_offboard_signed")

    def __init__(self, buf: bytes, msgid: int, name: str, signed: bool = False) -> None:
        self._buf = buf
        self._msgid = msgid
        self._name = name
        self._offboard_signed = signed

    def get_type(self) -> str:
        return self._name

    def get_msgId(self) -> int:
        return self._msgid

    def get_srcSystem(self) -> int:
        return self._buf[5]

    def get_srcComponent(self) -> int:
        return self._buf[6]

    def get_seq(self) -> int:
        return self._buf[4]

    def get_msgbuf(self) -> bytes:
        return self._buf

    def __repr__(self) -> str:
        return f"RawFrame({self._name} #{self._msgid} from {self._buf[5]}/{self._buf[6]}, {len(self._buf)} bytes)"


class MavlinkCodec:
    """pymavlink's MAVLink 2 encoder / decoder with our own system and component id.

    Parameters
    ----------
    sysid, compid : int
        Our MAVLink system and component id (1..255 and 0..255).
    dialect_name : str
        ``"common"`` (default) or ``"ardupilotmega"``.

    Attributes
    ----------
    decode_ids : frozenset of int or None
        Message ids decoded in UDP datagrams; the other valid frames are handed over as :class:`RawFrame`
        (module docstring). None (the default): every message is decoded.
    """

    def __init__(self, sysid: int, compid: int, dialect_name: str = "common") -> None:
        if not 1 <= int(sysid) <= 255:
            raise ValueError(f"sysid must be in 1..255, got {sysid}")
        if not 0 <= int(compid) <= 255:
            raise ValueError(f"compid must be in 0..255, got {compid}")
        self.module = dialect(dialect_name)
        self.mav = self.module.MAVLink(None, srcSystem=int(sysid), srcComponent=int(compid))
        self.stats = CodecStats()
        self._parsers: dict[Peer, Any] = {}
        self.signing: SigningVerifier | None = None
        self._clock: SigningClock | None = None
        self.decode_ids: frozenset[int] | None = None
        self._map: dict[int, Any] = self.module.mavlink_map
        self._crc = self.module.x25crc

    def enable_signing(self, key: SigningKey, clock: SigningClock, unsigned_allowed: frozenset[int] = frozenset(),
                       link_id: int = 0) -> SigningVerifier:
        """Sign every frame sent with ``key`` (timestamps from ``clock``, ``link_id`` 0..255) and drop every
        received frame the verifier refuses (unsigned ones except ``unsigned_allowed`` message ids)."""
        if not 0 <= int(link_id) <= 255:
            raise ValueError(f"signing link_id must be in 0..255, got {link_id}")
        sg = self.mav.signing
        sg.secret_key = key.secret
        sg.link_id = int(link_id)
        sg.sign_outgoing = True
        sg.timestamp = clock.value
        self._clock = clock
        self.signing = SigningVerifier(key, clock, unsigned_allowed)
        return self.signing

    @property
    def sysid(self) -> int:
        return int(self.mav.srcSystem)

    @property
    def compid(self) -> int:
        return int(self.mav.srcComponent)

    def _parser(self, peer: Peer) -> Any:
        p = self._parsers.get(peer)
        if p is None:
            if len(self._parsers) > 64:
                self._parsers.clear()
            p = self.module.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
            p.robust_parsing = True
            self._parsers[peer] = p
        return p

    def decode(self, data: bytes, peer: Peer = None, datagram: bool = True) -> list[Any]:
        """Decode ``data`` from ``peer`` into valid, known messages; everything else is counted.

        Parameters
        ----------
        datagram : bool
            True for UDP: a partial frame at the end of ``data`` is discarded (and counted as garbage). With
            :attr:`decode_ids` set, frames of other ids come back as :class:`RawFrame` (not decoded).
        """
        if self.decode_ids is not None and datagram:
            return self._decode_datagram(data, peer)
        out: list[Any] = []
        self._decode(data, peer, datagram, out)
        return out

    def _decode_datagram(self, data: bytes, peer: Peer) -> list[Any]:
        """:meth:`decode` of one datagram with :attr:`decode_ids`: each whole MAVLink 2 frame's header is read
        here; a used id, or anything not understood, goes to pymavlink's parser."""
        out: list[Any] = []
        wanted = self.decode_ids
        assert wanted is not None
        n = len(data)
        i = 0
        while i < n:
            if data[i] != _V2 or n - i < _V2_MIN:
                break
            flags = data[i + 2]
            if flags & ~0x01:
                break
            end = i + _V2_MIN + data[i + 1] + (13 if flags & 0x01 else 0)
            if end > n:
                break
            msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            cls = self._map.get(msgid)
            if cls is None:
                break
            if msgid in wanted:
                self._decode_frame(data[i:end], peer, out)
            else:
                self._skip(data[i:end] if (i or end != n) else bytes(data), msgid, cls, flags, out)
            i = end
        if i < n:
            self._decode(data[i:], peer, True, out)
        return out

    def _decode_frame(self, frame: bytes, peer: Peer, out: list[Any]) -> None:
        """One whole frame of a used id, its header read already: pymavlink's ``decode`` (CRC, fields) without
        its byte-by-byte framing; its errors are counted as its robust parser counts them (BAD_DATA)."""
        try:
            m = self._parser(peer).decode(bytearray(frame))
        except self.module.MAVError as exc:
            if "CRC" in str(getattr(exc, "message", exc)):
                self.stats.bad_crc += 1
            else:
                self.stats.garbage += 1
            return
        except Exception:  # be safe on any decoder fault, as in _decode
            self.stats.garbage += 1
            return
        self._accept(m, out)

    def _accept(self, m: Any, out: list[Any]) -> None:
        """A decoded, known message: the signing check when on, then handed over."""
        if self.signing is not None:
            verdict = self.signing.check(m.get_msgbuf(), m.get_msgId())
            if verdict not in ("signed", "allowed"):
                self.stats.refused += 1
                return
            m._offboard_signed = verdict == "signed"
        self.stats.received += 1
        out.append(m)

    def _skip(self, frame: bytes, msgid: int, cls: Any, flags: int, out: list[Any]) -> None:
        """One whole frame of an id not decoded: CRC, then the signature when signing is on, then a RawFrame."""
        crc_end = len(frame) - (13 if flags & 0x01 else 0)
        c = self._crc(frame[1:crc_end - 2])
        c.accumulate(bytes((cls.crc_extra,)))
        if c.crc != (frame[crc_end - 2] | frame[crc_end - 1] << 8):
            self.stats.bad_crc += 1
            return
        signed = False
        if self.signing is not None:
            verdict = self.signing.check(frame, msgid)
            if verdict not in ("signed", "allowed"):
                self.stats.refused += 1
                return
            signed = verdict == "signed"
        self.stats.received += 1
        self.stats.skipped += 1
        out.append(RawFrame(frame, msgid, cls.msgname, signed))

    def _decode(self, data: bytes, peer: Peer, datagram: bool, out: list[Any]) -> None:
        """pymavlink's parser on ``data``; valid, known messages are appended to ``out``."""
        parser = self._parser(peer)
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # pymavlink raises only without robust_parsing; be safe on any decoder fault
            msgs = []
            self.stats.garbage += 1
            parser.buf = bytearray()
            parser.buf_index = 0
        for m in msgs:
            t = m.get_type()
            if t == "BAD_DATA":
                if "CRC" in str(getattr(m, "reason", "")):
                    self.stats.bad_crc += 1
                else:
                    self.stats.garbage += 1
            elif t.startswith("UNKNOWN_"):
                self.stats.unknown_id += 1
            else:
                self._accept(m, out)
        if datagram and parser.buf_len() > 0:
            self.stats.garbage += 1
            parser.buf = bytearray()
            parser.buf_index = 0
            parser.expected_length = self.module.HEADER_LEN_V1 + 2

    def encode(self, msg: Any) -> bytes:
        """Pack ``msg`` (from ``mav.<name>_encode``) as a MAVLink 2 frame with our ids and the next sequence."""
        clock = self._clock
        if clock is not None:
            self.mav.signing.timestamp = max(self.mav.signing.timestamp, clock.value)
        buf = msg.pack(self.mav)
        if clock is not None:
            self.mav.signing.timestamp = clock.tick(self.mav.signing.timestamp)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.stats.sent += 1
        self.stats.bytes_sent += len(buf)
        return bytes(buf)


def is_signed(msg: Any) -> bool:
    """True if ``msg`` came with a signature that our :class:`SigningVerifier` verified."""
    return bool(getattr(msg, "_offboard_signed", False))


def is_for(msg: Any, sysid: int, compid: int | None = None) -> bool:
    """True if ``msg`` has no target, or targets ``sysid`` (or broadcast 0) and ``compid`` (or 0)."""
    ts = getattr(msg, "target_system", None)
    if ts is None:
        return True
    if ts not in (0, sysid):
        return False
    tc = getattr(msg, "target_component", None)
    return compid is None or tc is None or tc in (0, compid)


_SET_ATT_BASE_LEN = 39  # payload length of SET_ATTITUDE_TARGET without extensions
_THRUST_BODY = struct.Struct("<3f")


def attitude_target_thrust_body(msg: Any) -> tuple[float, float, float]:
    """``thrust_body`` (x, y, z, normalised, body FRD) of a SET_ATTITUDE_TARGET, zeros if absent.

    Works with codecs that decode the field and with pymavlink 2.4.50, whose common.xml lacks it (then the
    extension bytes are read from the raw payload; MAVLink 2 trims trailing zero bytes, which are restored).
    """
    tb = getattr(msg, "thrust_body", None)
    if tb is not None:
        return (float(tb[0]), float(tb[1]), float(tb[2]))
    raw = msg.get_msgbuf()
    if not raw or raw[0] != 0xFD:
        return (0.0, 0.0, 0.0)
    plen = raw[1]
    payload = bytes(raw[10 : 10 + plen])
    ext = payload[_SET_ATT_BASE_LEN : _SET_ATT_BASE_LEN + 12]
    ext = ext + b"\x00" * (12 - len(ext))
    return tuple(float(v) for v in _THRUST_BODY.unpack(ext))  # type: ignore[return-value]


def finite(*values: float) -> bool:
    """True if every value is a finite float (NaN / Inf guard for setpoints and command parameters)."""
    try:
        return all(math.isfinite(float(v)) for v in values)
    except (TypeError, ValueError):
        return False


class MavlinkConnection:
    """A :class:`Link` with a :class:`MavlinkCodec`: decoded messages go to ``on_message(msg, peer)``."""

    def __init__(self, codec: MavlinkCodec, on_message: Callable[[Any, Peer], None]) -> None:
        self.codec = codec
        self.mav = codec.mav
        self.on_message = on_message
        self.link: Link | None = None
        self.url: LinkUrl | None = None
        self.on_frame: Callable[[Any, Peer], None] | None = None  # raw hook for forwarding, optional
        # called with the peer when a chunk held frames the signing verifier refused (optional)
        self.on_refused: Callable[[Peer], None] | None = None

    def _on_bytes(self, data: bytes, peer: Peer) -> None:
        datagram = self.url is not None and self.url.is_udp
        refused = self.codec.stats.refused
        for msg in self.codec.decode(data, peer, datagram=datagram):
            self.on_message(msg, peer)
        if self.on_refused is not None and self.codec.stats.refused != refused:
            self.on_refused(peer)

    def feed(self, data: bytes, peer: Peer) -> None:
        """Feed received bytes by hand (used by fault injection, which delays or reorders them)."""
        self._on_bytes(data, peer)

    def send(self, msg: Any, peer: Peer | None = None) -> bytes:
        """Encode and send ``msg`` to every peer (or one); returns the frame."""
        frame = self.codec.encode(msg)
        if self.link is not None:
            self.link.send(frame, peer)
        return frame

    def send_frame(self, frame: bytes, peer: Peer | None = None) -> None:
        """Send an already-encoded frame (e.g. one forwarded from another link)."""
        if self.link is not None:
            self.link.send(frame, peer)

    def drain(self) -> int:
        """Decode and hand over, now, everything already waiting in the link's OS buffer (see
        :meth:`offboard.link.transport.Link.drain`); returns the number of chunks read."""
        return self.link.drain() if self.link is not None else 0

    def hold(self) -> None:
        """Keep what arrives until :meth:`release` (:meth:`offboard.link.transport.Link.hold`)."""
        if self.link is not None:
            self.link.hold()

    def release(self) -> int:
        """Hand over, in order, what arrived while held; returns the number of chunks."""
        return self.link.release() if self.link is not None else 0

    @property
    def held(self) -> bool:
        return self.link is not None and self.link.held

    def close(self) -> None:
        if self.link is not None:
            self.link.close()


async def open_mavlink(
    url: LinkUrl | str,
    sysid: int,
    compid: int,
    on_message: Callable[[Any, Peer], None],
    *,
    dialect_name: str = "common",
    local_port: int = 0,
) -> MavlinkConnection:
    """Open ``url`` and attach a MAVLink 2 codec with our ``sysid`` / ``compid``.

    Raises
    ------
    ValueError
        Bad URL or ids.
    OSError
        The link cannot be opened.
    """
    u = parse_url(url) if isinstance(url, str) else url
    conn = MavlinkConnection(MavlinkCodec(sysid, compid, dialect_name), on_message)
    conn.url = u
    conn.link = await open_link(u, conn._on_bytes, local_port=local_port)
    return conn
