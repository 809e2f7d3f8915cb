"""The emulator's telemetry frames packed straight from a message's field values: the same bytes as pymavlink's
``MAVLink_<name>_message(...).pack(mav)`` through :meth:`offboard.link.mavlink.MavlinkCodec.encode`, without the
message object, pymavlink's header object or its pure-Python CRC (pymavlink computes the X.25 CRC byte by byte in
Python unless the optional ``fastcrc`` package is installed).

* The payload is the generated class's own ``struct`` format (``unpacker``) over its fields in wire order
  (``ordered_fieldnames``; arrays other than ``char`` spread element by element), its trailing zero bytes trimmed
  as MAVLink 2 does (one byte kept).
* The CRC-16/MCRF4XX (X.25: polynomial 0x1021 reflected, initial 0xFFFF) of the header after the magic byte, the
  payload and the message's CRC extra byte, computed in C: :func:`binascii.crc_hqx` is the same CRC unreflected,
  so it is run on bit-reversed bytes and its result bit-reversed (:func:`x25_crc`).
* The codec's sequence number and its ``sent`` / ``bytes_sent`` counters advance as its ``encode`` advances them.

A signing codec (``mav.signing.sign_outgoing``) is handed the message object instead (:meth:`FrameEncoder.frame`
falls back to ``codec.encode``): signing frames stay pymavlink's. tests/sim/emulator/mavlink/test_frames.py
compares every telemetry message's frame with the codec's, byte for byte.
"""

from __future__ import annotations

import binascii
import inspect
import struct
from typing import Any

__all__ = ["FrameEncoder", "x25_crc"]

_REV8 = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))  # each byte's bits reversed
_HEADER = struct.Struct("<BBBBBBBHB")  # MAVLink 2: magic, len, incompat, compat, seq, sysid, compid, msgid (24 bit)
_CRC = struct.Struct("<H")


def x25_crc(data: bytes) -> int:
    """CRC-16/MCRF4XX of ``data`` (MAVLink's X.25 CRC, initial 0xFFFF, no final XOR), as pymavlink's ``x25crc``."""
    c = binascii.crc_hqx(data.translate(_REV8), 0xFFFF)
    return (_REV8[c & 0xFF] << 8) | _REV8[c >> 8]


class _Plan:
    """How one generated message class packs: its struct, the argument indices in wire order, its ids."""

    __slots__ = ("crc_extra", "defaults", "direct", "msgid", "n_fields", "order", "pack")

    def __init__(self, cls: Any) -> None:
        self.msgid = int(cls.id)
        self.crc_extra = bytes((int(cls.crc_extra),))
        self.pack = cls.unpacker.pack
        names = list(cls.fieldnames)  # the constructor's (and ``*_encode``'s) argument order
        self.n_fields = len(names)
        # the constructor's defaults of the trailing (extension) fields an encoder may leave out
        params = list(inspect.signature(cls.__init__).parameters.values())[1:]
        self.defaults = tuple(p.default for p in params)
        order: list[tuple[int, int]] = []  # (argument index, elements to spread; 0: the value itself)
        for k, name in enumerate(cls.ordered_fieldnames):  # ``array_lengths`` is in wire order, ``fieldtypes`` not
            i = names.index(name)
            n = int(cls.array_lengths[k]) if cls.fieldtypes[i] != "char" else 0
            order.append((i, n))
        self.order = tuple(order)
        # the common case: no array to spread and the wire order is the argument order
        self.direct = all(n == 0 for _, n in order) and [i for i, _ in order] == list(range(len(order)))

    def payload(self, args: tuple[Any, ...]) -> bytes:
        if len(args) < self.n_fields:
            args = (*args, *self.defaults[len(args):])
        if self.direct:
            return self.pack(*args)
        vals: list[Any] = []
        for i, n in self.order:
            v = args[i]
            if n:
                vals.extend(v[:n])  # its first n elements, as the generated pack indexes them (fewer: struct.error)
            else:
                vals.append(v)
        return self.pack(*vals)


class FrameEncoder:
    """Frames of the messages of one pymavlink dialect module, for the links' codecs (see the module docstring).

    Parameters
    ----------
    module : module
        The codec's pymavlink dialect (``codec.module``): where the message classes are looked up by name.
    """

    def __init__(self, module: Any) -> None:
        self.module = module
        self._plans: dict[str, _Plan] = {}

    def message(self, kind: str, args: tuple[Any, ...]) -> Any:
        """The pymavlink message object of ``kind`` (e.g. ``"attitude"``) with ``args``, as ``mav.attitude_encode``
        gives it."""
        return getattr(self.module, f"MAVLink_{kind}_message")(*args)

    def frame(self, codec: Any, kind: str, args: tuple[Any, ...]) -> bytes:
        """The frame ``codec.encode(self.message(kind, args))`` would give, and the codec's state advanced alike."""
        mav = codec.mav
        if mav.signing.sign_outgoing:
            return codec.encode(self.message(kind, args))
        plan = self._plans.get(kind)
        if plan is None:
            plan = self._plans[kind] = _Plan(getattr(self.module, f"MAVLink_{kind}_message"))
        payload = plan.payload(args)
        trimmed = payload.rstrip(b"\x00") or payload[:1]  # MAVLink 2 drops trailing zeros, keeping one byte
        msgid = plan.msgid
        head = _HEADER.pack(253, len(trimmed), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent, msgid & 0xFFFF,
                            msgid >> 16)
        body = head + trimmed
        frame = body + _CRC.pack(x25_crc(body[1:] + plan.crc_extra))
        mav.seq = (mav.seq + 1) % 256
        stats = codec.stats
        stats.sent += 1
        stats.bytes_sent += len(frame)
        return frame
