"""The MAVLink parameter protocol for the app's own component: PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET.

:class:`ParamServer` is the protocol part only (no socket, no clock): :meth:`ParamServer.handle` takes one
received pymavlink message and returns a :class:`ParamReply` with the messages to send and, for a PARAM_SET,
the outcome. The table behind it (names, values, validation, applying a new desired body) is
:class:`~offboard.flight.reconfigure.FlightParams`.

Behaviour (common.xml and the parameter microservice; PX4 ``mavlink_parameters.cpp`` and ArduPilot
``GCS_Param.cpp`` as references):

* Addressing: a request is ours when ``target_system`` is our system id and ``target_component`` is our
  component id or 0 (MAV_COMP_ID_ALL), as PX4 checks it. Anything else (another component, another system,
  ``target_system`` 0) is ignored and counted: a PARAM_SET meant for the autopilot never touches the app.
* PARAM_REQUEST_LIST: one PARAM_VALUE per parameter, in index order, each with ``param_count`` and its
  ``param_index``.
* PARAM_REQUEST_READ: ``param_index`` ≥ 0 selects by index (the id is then ignored); −1 selects by
  ``param_id`` (PX4 treats every negative index so, and so do we). An unknown id or an index out of range gets
  no PARAM_VALUE, only a STATUSTEXT (INFO) saying so, as PX4 does.
* PARAM_SET: validated by the table; the PARAM_VALUE echo carries the value now in force — the new one, or the
  unchanged old one when refused, and then a STATUSTEXT (WARNING, as ArduPilot's "Param write denied") says why.
  A ``param_type`` other than MAV_PARAM_TYPE_REAL32 (9), a NaN or an infinity is refused the same way (ArduPilot
  drops NaN / Inf silently; echoing the unchanged value tells the sender at once). An unknown id gets only the
  STATUSTEXT.
* Every PARAM_VALUE is REAL32 with the id NUL-padded to 16 bytes (an id of exactly 16 characters has no NUL, per
  the spec; ours are at most 9).
* STATUSTEXT: ``text`` holds 50 characters; a longer text is sent in MAVLink 2 chunks (same non-zero ``id``,
  ``chunk_seq`` 0, 1, …; the last chunk is shorter than 50 characters, or an empty chunk follows, so that the
  receiver sees the NUL that ends the sequence), at most :data:`MAX_TEXT` characters in all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

from offboard.flight.reconfigure import SetResult
from offboard.physics.params import DesiredPhysics

__all__ = [
    "MAV_PARAM_TYPE_REAL32",
    "MAV_SEVERITY_INFO",
    "MAV_SEVERITY_WARNING",
    "MAX_TEXT",
    "ParamReply",
    "ParamServer",
    "ParamTable",
    "param_id_text",
    "statustext_messages",
]

MAV_PARAM_TYPE_REAL32 = 9
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_INFO = 6
TEXT_CHUNK = 50  # STATUSTEXT.text is char[50]
MAX_TEXT = 250  # characters of one STATUSTEXT sequence (5 chunks); longer texts are cut with "..."
PARAM_ID_LEN = 16
_PARAM_MESSAGES = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET")


class ParamTable(Protocol):
    """What :class:`ParamServer` needs of a table (:class:`~offboard.flight.reconfigure.FlightParams` is one)."""

    names: tuple[str, ...]

    @property
    def count(self) -> int: ...

    @property
    def desired(self) -> DesiredPhysics: ...

    def value(self, name: str) -> float: ...

    def set(self, name: str, value: float) -> SetResult: ...


@dataclass
class ParamReply:
    """What to do after one parameter-protocol message.

    Attributes
    ----------
    kind : str
        "list", "read" or "set".
    messages : list
        pymavlink messages to send, in order (PARAM_VALUE, STATUSTEXT chunks).
    result : SetResult or None
        The outcome of a PARAM_SET (None for list / read, and for a set whose value could not even be decoded).
    text : str
        A line for the app's log ("" when there is nothing to say).
    """

    kind: str
    messages: list[Any] = field(default_factory=list)
    result: SetResult | None = None
    text: str = ""


def param_id_text(raw: Any) -> str:
    """A char[16] id as received (pymavlink gives str or bytes), cut at the first NUL."""
    if isinstance(raw, bytes | bytearray):
        raw = bytes(raw).decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0]


def statustext_messages(mav: Any, severity: int, text: str, seq_id: int) -> list[Any]:
    """STATUSTEXT message(s) for ``text``: one if it fits 50 characters, else MAVLink 2 chunks with id ``seq_id``.

    Parameters
    ----------
    mav : pymavlink MAVLink
        The encoder (``conn.mav``).
    severity : int
        MAV_SEVERITY (0 emergency … 7 debug).
    text : str
        ASCII is kept; other characters become "?". Cut to :data:`MAX_TEXT` characters.
    seq_id : int
        Non-zero id shared by the chunks (1..65535).
    """
    data = text.encode("ascii", errors="replace")
    if len(data) > MAX_TEXT:
        data = data[: MAX_TEXT - 3] + b"..."
    if len(data) <= TEXT_CHUNK:
        return [mav.statustext_encode(severity, data, 0, 0)]
    chunks = [data[i:i + TEXT_CHUNK] for i in range(0, len(data), TEXT_CHUNK)]
    if len(chunks[-1]) == TEXT_CHUNK:
        chunks.append(b"")  # the NUL that ends the sequence
    sid = (int(seq_id) - 1) % 65535 + 1
    return [mav.statustext_encode(severity, c, sid, k) for k, c in enumerate(chunks)]


class ParamServer:
    """Answers the parameter protocol for one component (see the module docstring).

    Parameters
    ----------
    table : ParamTable
        Names, values and validated sets.
    mav : pymavlink MAVLink
        The encoder of our connection (``conn.mav``); it stamps our system / component id.
    sysid, compid : int
        Our MAVLink system and component id (the app: the autopilot's system, component 191).
    """

    def __init__(self, table: ParamTable, mav: Any, sysid: int, compid: int) -> None:
        self.table = table
        self.mav = mav
        self.sysid = int(sysid)
        self.compid = int(compid)
        self.ignored = 0  # requests addressed to someone else
        self._text_id = 0

    @staticmethod
    def wants(msg: Any) -> bool:
        """True for the message types this server answers."""
        return msg.get_type() in _PARAM_MESSAGES

    def is_ours(self, msg: Any) -> bool:
        """``target_system`` is ours and ``target_component`` ours or 0 (MAV_COMP_ID_ALL)."""
        return getattr(msg, "target_system", None) == self.sysid and \
            getattr(msg, "target_component", None) in (self.compid, 0)

    # ------------------------------------------------------------------ replies
    def _value_msg(self, name: str) -> Any:
        v = self.table.value(name)
        wire = float(v) if math.isfinite(v) else 0.0  # no NaN on the wire (the table's values are validated)
        return self.mav.param_value_encode(name.encode("ascii"), wire, MAV_PARAM_TYPE_REAL32, self.table.count,
                                           self.table.names.index(name))

    def statustext(self, severity: int, text: str) -> list[Any]:
        """STATUSTEXT message(s) for ``text`` with the next chunk-sequence id (see :func:`statustext_messages`)."""
        self._text_id = self._text_id % 65535 + 1
        return statustext_messages(self.mav, severity, text, self._text_id)

    def handle(self, msg: Any) -> ParamReply | None:
        """Answer one received message; None when it is not a parameter request addressed to us."""
        t = msg.get_type()
        if t not in _PARAM_MESSAGES:
            return None
        if not self.is_ours(msg):
            self.ignored += 1
            return None
        if t == "PARAM_REQUEST_LIST":
            return ParamReply("list", [self._value_msg(n) for n in self.table.names])
        if t == "PARAM_REQUEST_READ":
            return self._read(msg)
        return self._set(msg)

    def _read(self, msg: Any) -> ParamReply:
        names = self.table.names
        index = int(msg.param_index)
        if index >= 0:
            if index >= len(names):
                why = f"unknown param index {index} (0..{len(names) - 1})"
                return ParamReply("read", self.statustext(MAV_SEVERITY_INFO, why), text=why)
            return ParamReply("read", [self._value_msg(names[index])])
        name = param_id_text(msg.param_id)
        if name not in names:
            why = f"unknown param: {name}"
            return ParamReply("read", self.statustext(MAV_SEVERITY_INFO, why), text=why)
        return ParamReply("read", [self._value_msg(name)])

    def _set(self, msg: Any) -> ParamReply:
        name = param_id_text(msg.param_id)
        if name not in self.table.names:
            why = f"unknown param: {name}"
            return ParamReply("set", self.statustext(MAV_SEVERITY_INFO, why), text=f"PARAM_SET refused: {why}")
        ptype = int(msg.param_type)
        if ptype != MAV_PARAM_TYPE_REAL32:
            res = SetResult(False, name, self.table.value(name), self.table.desired,
                            f"{name}: param_type {ptype} refused, use REAL32 ({MAV_PARAM_TYPE_REAL32})")
        else:
            res = self.table.set(name, float(msg.param_value))
        out = [self._value_msg(name)]
        if res.accepted:
            return ParamReply("set", out, res, f"PARAM_SET {name} = {res.value:.6g} accepted")
        out += self.statustext(MAV_SEVERITY_WARNING, res.reason)
        return ParamReply("set", out, res, f"PARAM_SET {name} = {float(msg.param_value):.6g} refused, kept "
                                           f"{res.value:.6g}: {res.reason}")
