"""PX4's uORB messages on its Zenoh bridge: layouts as data, the CDR codec and the 33-byte rmw_zenoh attachment.

PX4's ``zenoh`` module serialises a uORB message with CycloneDDS's ``dds_stream_write`` and the message's own
ops: a 4-byte encapsulation header ``00 01 00 00`` (CDR, little endian), then the fields in ``.msg`` order, each
aligned to its own size from the start of the body (8-byte fields 8-aligned). The buffer it sends is
``4 + o_size + 24`` bytes, where ``o_size`` is the uORB C struct's size (the fields' sizes summed, rounded up to
8); the bytes past the last field, and the alignment gaps, are whatever was on PX4's stack (recorded from PX4 main
02e73e3b, tests/data/px4-zenoh/). PX4 of that build does no length check on what it receives; later ones drop a
payload longer than ``4 + o_size + 12``. Send every field, with ``trailing=SEND_TRAILING_PAD`` (12): both take it.

A layout is keyed by the RIHS01 type hash that PX4 puts in its key expressions. The hash changes with the message
definition (a later ``VehicleTorqueSetpoint`` adds ``uint8 allocation_policy`` after ``xyz``), so the hash tells
which layout a given PX4 expects; one this code does not know is an :class:`UnknownLayoutError`, never a guess.
Adding a layout is one entry in :data:`LAYOUTS`: the fields in ``.msg`` order (``uint32 MESSAGE_VERSION`` and
other constants are not fields), checked against a payload recorded from that PX4.

Values are plain Python: ``int`` for integer fields (``uint64`` timestamps in µs of PX4's clock), ``bool`` for
``bool``, ``float`` for ``float32`` (SI units as the ``.msg`` says: body FRD rates in rad/s, world NED positions in
m, quaternions (w, x, y, z)), tuples for arrays.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

__all__ = [
    "ATTACHMENT_SIZE",
    "CDR_HEADER",
    "LAYOUTS",
    "PX4_TRAILING_PAD",
    "SEND_TRAILING_PAD",
    "Attachment",
    "CdrError",
    "Field",
    "Layout",
    "NonFiniteError",
    "UnknownLayoutError",
    "decode",
    "decode_attachment",
    "encode",
    "encode_attachment",
    "layout_for",
    "padding_of",
    "zeros",
]

CDR_HEADER = b"\x00\x01\x00\x00"  # encapsulation CDR_LE, options 0
PX4_TRAILING_PAD = 24  # bytes PX4 (main 02e73e3b) sends past o_size (measured on every recorded topic)
# What to send to PX4: later PX4 drops a payload longer than 4 + o_size + 12 (uorb_subscriber.hpp's
# CDR_SAFETY_MARGIN); 02e73e3b reads any length. 12 covers every field of the layouts here (body <= o_size + 2).
SEND_TRAILING_PAD = 12
ATTACHMENT_SIZE = 33  # int64 sequence, int64 PX4 time [µs], uint8 16, 16-byte id


class CdrError(ValueError):
    """A payload or value set that this codec refuses; the message says what is wrong and what to do."""


class UnknownLayoutError(CdrError):
    """A PX4 message type whose RIHS01 type hash has no layout in :data:`LAYOUTS`."""


class NonFiniteError(CdrError):
    """A float field is NaN or infinite and the caller did not allow it for that field."""

    def __init__(self, message: str, fields: tuple[str, ...]) -> None:
        super().__init__(message)
        self.fields = fields


# kind -> (struct code, size in bytes)
_KINDS: dict[str, tuple[str, int]] = {
    "bool": ("?", 1),
    "uint8": ("B", 1),
    "int8": ("b", 1),
    "uint16": ("H", 2),
    "int16": ("h", 2),
    "uint32": ("I", 4),
    "int32": ("i", 4),
    "uint64": ("Q", 8),
    "int64": ("q", 8),
    "float32": ("f", 4),
    "float64": ("d", 8),
}
_INT_KINDS = {"uint8", "int8", "uint16", "int16", "uint32", "int32", "uint64", "int64"}
_FLOAT_KINDS = {"float32", "float64"}
_HEX = set("0123456789abcdef")


@dataclass(frozen=True)
class Field:
    """One field of a uORB message, as the ``.msg`` declares it.

    Parameters
    ----------
    name : str
        The ``.msg`` field name.
    kind : str
        The ``.msg`` type: ``bool``, ``uint8`` … ``int64``, ``float32``, ``float64``.
    count : int
        Array length (``float32[3] xyz`` → 3); 0 for a scalar.
    """

    name: str
    kind: str
    count: int = 0

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise CdrError(f"field name {self.name!r} is not an identifier: use the .msg field name")
        if self.kind not in _KINDS:
            raise CdrError(f"field {self.name}: kind {self.kind!r} is not one of {sorted(_KINDS)}")
        if not 0 <= self.count <= 4096:
            raise CdrError(f"field {self.name}: count {self.count} must be 0 (scalar) or an array length 1..4096")

    @property
    def size(self) -> int:
        """Size in bytes of one element."""
        return _KINDS[self.kind][1]

    @property
    def nbytes(self) -> int:
        """Size in bytes of the whole field."""
        return self.size * max(self.count, 1)


@dataclass(frozen=True)
class Layout:
    """The wire layout of one PX4 message type at one RIHS01 type hash.

    Parameters
    ----------
    type_name : str
        The message type as in the key expression without ``px4_msgs::msg::dds_::`` and the trailing ``_``
        (``VehicleOdometry``).
    type_hash : str
        The 64 lowercase hex digits after ``RIHS01_`` in PX4's key expressions for this layout.
    fields : tuple of Field
        The fields in ``.msg`` order.
    source : str
        Where the layout was taken from and how it was checked (free text, for the error messages).

    Attributes
    ----------
    offsets : tuple of int
        Each field's offset in the CDR body (after the 4-byte header).
    body_size : int
        Bytes from the start of the body to the end of the last field.
    struct_size : int
        uORB's ``o_size``: the fields' sizes summed, rounded up to the largest alignment.
    payload_size : int
        What PX4 sends: ``4 + struct_size + PX4_TRAILING_PAD``.
    """

    type_name: str
    type_hash: str
    fields: tuple[Field, ...]
    source: str = ""
    offsets: tuple[int, ...] = field(init=False, repr=False)
    body_size: int = field(init=False, repr=False)
    struct_size: int = field(init=False, repr=False)
    payload_size: int = field(init=False, repr=False)
    _struct: struct.Struct = field(init=False, repr=False, compare=False)
    _gaps: tuple[tuple[int, int], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.type_name.isidentifier():
            raise CdrError(f"layout type name {self.type_name!r} must be the message type, e.g. 'VehicleOdometry'")
        if len(self.type_hash) != 64 or not set(self.type_hash) <= _HEX:
            raise CdrError(
                f"layout {self.type_name}: type hash {self.type_hash!r} must be the 64 lowercase hex digits after "
                "RIHS01_ in PX4's key expression"
            )
        if not self.fields:
            raise CdrError(f"layout {self.type_name}: give its fields in .msg order")
        names = [f.name for f in self.fields]
        if len(set(names)) != len(names):
            raise CdrError(f"layout {self.type_name}: field names repeat: {names}")
        offsets: list[int] = []
        gaps: list[tuple[int, int]] = []
        fmt = ["<"]
        pos = 0
        for f in self.fields:
            aligned = -(-pos // f.size) * f.size
            if aligned > pos:
                gaps.append((pos, aligned))
                fmt.append(f"{aligned - pos}x")
            offsets.append(aligned)
            code = _KINDS[f.kind][0]
            fmt.append(f"{f.count}{code}" if f.count else code)
            pos = aligned + f.nbytes
        align = max(f.size for f in self.fields)
        struct_size = -(-sum(f.nbytes for f in self.fields) // align) * align
        object.__setattr__(self, "offsets", tuple(offsets))
        object.__setattr__(self, "body_size", pos)
        object.__setattr__(self, "struct_size", struct_size)
        object.__setattr__(self, "payload_size", len(CDR_HEADER) + struct_size + PX4_TRAILING_PAD)
        object.__setattr__(self, "_struct", struct.Struct("".join(fmt)))
        object.__setattr__(self, "_gaps", tuple(gaps))
        if self.payload_size < len(CDR_HEADER) + self.body_size:
            raise CdrError(f"layout {self.type_name}: fields longer than the payload PX4 sends; check the .msg")

    @property
    def names(self) -> tuple[str, ...]:
        """The field names in ``.msg`` order."""
        return tuple(f.name for f in self.fields)

    @property
    def padding_size(self) -> int:
        """Bytes of a PX4-sized payload that belong to no field (alignment gaps and the trailing bytes)."""
        return self.padding_size_with(PX4_TRAILING_PAD)

    def size_with(self, trailing: int) -> int:
        """Payload size with ``trailing`` bytes past ``struct_size``; a :class:`CdrError` if the fields do not fit."""
        size = len(CDR_HEADER) + self.struct_size + trailing
        if not 0 <= trailing <= PX4_TRAILING_PAD or size < len(CDR_HEADER) + self.body_size:
            raise CdrError(
                f"{self.type_name}: trailing {trailing} must be 0..{PX4_TRAILING_PAD} and leave room for every "
                f"field (at least {max(0, self.body_size - self.struct_size)})"
            )
        return size

    def padding_size_with(self, trailing: int) -> int:
        """Bytes that belong to no field in a payload with ``trailing`` bytes past ``struct_size``."""
        return self.size_with(trailing) - len(CDR_HEADER) - sum(f.nbytes for f in self.fields)

    def field_named(self, name: str) -> Field:
        """The field called ``name``; a :class:`CdrError` naming the known fields if there is none."""
        for f in self.fields:
            if f.name == name:
                return f
        raise CdrError(f"{self.type_name} has no field {name!r}; its fields are {list(self.names)}")


def _f(name: str, kind: str, count: int = 0) -> Field:
    return Field(name, kind, count)


_TS = (_f("timestamp", "uint64"), _f("timestamp_sample", "uint64"))
_RECORDED = "PX4 main 02e73e3b; sizes and values checked against tests/data/px4-zenoh/px4-zenoh-capture.json.gz"
_FROM_TOKEN = "PX4 main 02e73e3b (hash from its liveliness token; fields from its .msg, no payload recorded)"

_LAYOUT_LIST: tuple[Layout, ...] = (
    Layout(
        "OffboardControlMode",
        "e87463f252f320d2f197d1feadd643b8645e5ef53a2b158dccfdf11372e00f9f",
        (
            _f("timestamp", "uint64"),
            *(
                _f(n, "bool")
                for n in (
                    "position",
                    "velocity",
                    "acceleration",
                    "attitude",
                    "body_rate",
                    "thrust_and_torque",
                    "direct_actuator",
                )
            ),
        ),
        _FROM_TOKEN,
    ),
    Layout(
        "VehicleThrustSetpoint",
        "5b8b4a61e95ed82423c5fc0f84ecf29f9826a133865b9ffffa1be73977bff738",
        (*_TS, _f("xyz", "float32", 3)),
        _FROM_TOKEN,
    ),
    Layout(
        "VehicleTorqueSetpoint",
        "d7b656099f58e33581992e4935818baf4ae9d7b0b2d28e03e9a67a21c8e1cb0e",
        (*_TS, _f("xyz", "float32", 3)),
        _RECORDED + " (no allocation_policy in this build)",
    ),
    Layout(
        "ActuatorMotors",
        "78573ab1d26b08f3f494a16476cc896af5f8dceb64f6f723b4a2533ff2fbd321",
        (*_TS, _f("reversible_flags", "uint16"), _f("control", "float32", 12)),
        _FROM_TOKEN,
    ),
    Layout(
        "VehicleAngularVelocity",
        "a9085b1ed1b428c4e7a6c7f5564f3c0b026de1c5791c3362dd1982092a7699da",
        (*_TS, _f("xyz", "float32", 3), _f("xyz_derivative", "float32", 3)),
        _RECORDED,
    ),
    Layout(
        "VehicleOdometry",
        "4295b96ad312084aa35c84bdcec65ba2f57eb4f6a293d57d52d95acbe99ff817",
        (
            *_TS,
            _f("pose_frame", "uint8"),
            _f("position", "float32", 3),
            _f("q", "float32", 4),
            _f("velocity_frame", "uint8"),
            _f("velocity", "float32", 3),
            _f("angular_velocity", "float32", 3),
            _f("position_variance", "float32", 3),
            _f("orientation_variance", "float32", 3),
            _f("velocity_variance", "float32", 3),
            _f("reset_counter", "uint8"),
            _f("quality", "int8"),
        ),
        _RECORDED,
    ),
    Layout(
        "VehicleControlMode",
        "edb7e835846bc77720fa87a0fb0a150051d02f0a5fad41168031a73a49ba527c",
        (
            _f("timestamp", "uint64"),
            *(
                _f(n, "bool")
                for n in (
                    "flag_armed",
                    "flag_multicopter_position_control_enabled",
                    "flag_control_manual_enabled",
                    "flag_control_auto_enabled",
                    "flag_control_offboard_enabled",
                    "flag_control_position_enabled",
                    "flag_control_velocity_enabled",
                    "flag_control_altitude_enabled",
                    "flag_control_climb_rate_enabled",
                    "flag_control_acceleration_enabled",
                    "flag_control_attitude_enabled",
                    "flag_control_rates_enabled",
                    "flag_control_allocation_enabled",
                    "flag_control_termination_enabled",
                )
            ),
            _f("source_id", "uint8"),
        ),
        _RECORDED + " (14 flags: no rates_indi, no neural)",
    ),
    Layout(
        "VehicleStatus",
        "b98c704379561e2bfa2a83902bea00bb14357240659617df3a8be1e209747e97",
        (
            _f("timestamp", "uint64"),
            _f("armed_time", "uint64"),
            _f("takeoff_time", "uint64"),
            _f("arming_state", "uint8"),
            _f("latest_arming_reason", "uint8"),
            _f("latest_disarming_reason", "uint8"),
            _f("nav_state_timestamp", "uint64"),
            _f("nav_state_user_intention", "uint8"),
            _f("nav_state", "uint8"),
            _f("executor_in_charge", "uint8"),
            _f("valid_nav_states_mask", "uint32"),
            _f("can_set_nav_states_mask", "uint32"),
            _f("failure_detector_status", "uint16"),
            _f("hil_state", "uint8"),
            _f("vehicle_type", "uint8"),
            _f("failsafe", "bool"),
            _f("failsafe_and_user_took_over", "bool"),
            _f("failsafe_defer_state", "uint8"),
            _f("gcs_connection_lost", "bool"),
            _f("gcs_connection_lost_counter", "uint8"),
            _f("high_latency_data_link_lost", "bool"),
            _f("is_vtol", "bool"),
            _f("is_vtol_tailsitter", "bool"),
            _f("in_transition_mode", "bool"),
            _f("in_transition_to_fw", "bool"),
            _f("system_type", "uint8"),
            _f("system_id", "uint8"),
            _f("component_id", "uint8"),
            _f("safety_button_available", "bool"),
            _f("safety_off", "bool"),
            _f("power_input_valid", "bool"),
            _f("usb_connected", "bool"),
            # Seven bools where the later .msg has eight (open drone id x2, parachute x2, avoidance x2,
            # rc_calibration_in_progress, calibration_enabled): the recorded pre_flight_checks_pass, the one field
            # that turns 0 -> 1 (5.5 s after boot), is at body offset 80. Which one is gone was not determined.
            _f("unresolved_flags", "bool", 7),
            _f("pre_flight_checks_pass", "bool"),
        ),
        _RECORDED + " (no emergency_declared; 7 flags before pre_flight_checks_pass)",
    ),
)

LAYOUTS: Mapping[str, Layout] = MappingProxyType({lay.type_hash: lay for lay in _LAYOUT_LIST})
"""Every layout this code knows, by RIHS01 type hash (64 lowercase hex digits)."""


def layout_for(type_name: str, type_hash: str) -> Layout:
    """The layout of ``type_name`` at ``type_hash`` (with or without the ``RIHS01_`` prefix).

    Raises
    ------
    UnknownLayoutError
        The hash is not in :data:`LAYOUTS`, or it names another type; the message names the type, the hash and
        what to do.
    """
    digest = type_hash.removeprefix("RIHS01_").lower()
    lay = LAYOUTS.get(digest)
    if lay is not None and lay.type_name == type_name:
        return lay
    known = sorted(f"RIHS01_{h}" for h, lay2 in LAYOUTS.items() if lay2.type_name == type_name)
    if lay is not None:
        raise UnknownLayoutError(
            f"type hash RIHS01_{digest} is {lay.type_name}'s here, but the key says {type_name}: the key or the "
            "layout table is wrong"
        )
    also = f" (known hashes of {type_name}: {', '.join(known)})" if known else ""
    raise UnknownLayoutError(
        f"PX4 message {type_name} with type hash RIHS01_{digest} is not known to this version of the app{also}: "
        "this PX4's message layout differs from the ones this app was checked against (PX4 main 02e73e3b). Fly "
        "this PX4 over MAVLink, or add the layout of its msg/" + type_name + ".msg to LAYOUTS in "
        "offboard/zenoh/cdr.py and check it against a payload recorded from this PX4"
    )


def zeros(layout: Layout) -> dict[str, Any]:
    """Every field of ``layout`` at zero (``False``, ``0``, ``0.0``, arrays of them), to update and :func:`encode`."""
    out: dict[str, Any] = {}
    for f in layout.fields:
        zero: Any = False if f.kind == "bool" else 0.0 if f.kind in _FLOAT_KINDS else 0
        out[f.name] = (zero,) * f.count if f.count else zero
    return out


def _allowed(allow_nonfinite: bool | Collection[str], name: str) -> bool:
    if isinstance(allow_nonfinite, bool):
        return allow_nonfinite
    return name in allow_nonfinite


def _nonfinite_error(layout: Layout, bad: list[str], verb: str) -> NonFiniteError:
    return NonFiniteError(
        f"{layout.type_name}: non-finite value in {', '.join(bad)} ({verb}); pass allow_nonfinite with these "
        "field names where PX4 gives NaN a meaning (invalid, or 'stop the motors')",
        tuple(bad),
    )


def decode(layout: Layout, payload: bytes, *, allow_nonfinite: bool | Collection[str] = False) -> dict[str, Any]:
    """Decode one PX4 payload (4-byte header + CDR body + padding) into ``{field name: value}``.

    Parameters
    ----------
    layout : Layout
        The layout the key's type hash names (:func:`layout_for`).
    payload : bytes
        The Zenoh sample's payload.
    allow_nonfinite : bool or collection of str
        Float fields that may be NaN or infinite (``True``: all). PX4 marks invalid values with NaN; the caller
        decides which it can take.

    Raises
    ------
    CdrError
        Not a little-endian CDR payload, shorter than the fields, or longer than PX4 sends for this type.
    NonFiniteError
        A float field outside ``allow_nonfinite`` is NaN or infinite.
    """
    data = bytes(payload)
    if len(data) < len(CDR_HEADER) + layout.body_size:
        raise CdrError(
            f"{layout.type_name}: payload of {len(data)} bytes is shorter than its fields need "
            f"({len(CDR_HEADER) + layout.body_size}): truncated, or another type on this key"
        )
    if len(data) > layout.payload_size:
        raise CdrError(
            f"{layout.type_name}: payload of {len(data)} bytes is longer than PX4 sends for it "
            f"({layout.payload_size}): another message layout on this key? check the key's type hash"
        )
    if data[:4] != CDR_HEADER:
        raise CdrError(
            f"{layout.type_name}: encapsulation header {data[:4].hex(' ')} is not CDR little-endian (00 01 00 00)"
        )
    flat = layout._struct.unpack_from(data, len(CDR_HEADER))
    out: dict[str, Any] = {}
    bad: list[str] = []
    i = 0
    for f in layout.fields:
        if f.count:
            value: Any = tuple(flat[i : i + f.count])
            i += f.count
        else:
            value = flat[i]
            i += 1
        if f.kind in _FLOAT_KINDS and not _allowed(allow_nonfinite, f.name):
            values = value if f.count else (value,)
            if not all(math.isfinite(v) for v in values):
                bad.append(f.name)
        out[f.name] = value
    if bad:
        raise _nonfinite_error(layout, bad, "received")
    return out


def padding_of(layout: Layout, payload: bytes) -> bytes:
    """The bytes of ``payload`` that belong to no field (gaps, then the tail), for :func:`encode`'s ``padding``.

    PX4 leaves stack bytes there; a payload re-encoded with them is byte for byte the one received.
    """
    data = bytes(payload)
    trailing = len(data) - len(CDR_HEADER) - layout.struct_size
    try:
        layout.size_with(trailing)
    except CdrError as exc:
        raise CdrError(
            f"{layout.type_name}: padding needs a payload of {len(CDR_HEADER) + layout.struct_size} + 0.."
            f"{PX4_TRAILING_PAD} bytes, got {len(data)}"
        ) from exc
    body = data[len(CDR_HEADER) :]
    return b"".join(body[a:b] for a, b in layout._gaps) + body[layout.body_size :]


def _flatten(layout: Layout, values: Mapping[str, Any], allow_nonfinite: bool | Collection[str]) -> list[Any]:
    missing = [n for n in layout.names if n not in values]
    extra = sorted(set(values) - set(layout.names))
    if missing or extra:
        parts = []
        if missing:
            parts.append(f"missing {missing}")
        if extra:
            parts.append(f"unknown {extra}")
        raise CdrError(
            f"{layout.type_name}: {'; '.join(parts)}: give every field (start from zeros(layout)); "
            f"its fields are {list(layout.names)}"
        )
    flat: list[Any] = []
    bad: list[str] = []
    for f in layout.fields:
        value = values[f.name]
        if f.count:
            if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
                raise CdrError(f"{layout.type_name}.{f.name}: give {f.count} values, not {value!r}")
            items = list(value)
            if len(items) != f.count:
                raise CdrError(f"{layout.type_name}.{f.name}: give {f.count} values, got {len(items)}")
        else:
            items = [value]
        for item in items:
            if f.kind == "bool":
                if item not in (True, False):  # also 0 and 1, numpy bools
                    raise CdrError(f"{layout.type_name}.{f.name}: {item!r} is not a bool")
                flat.append(bool(item))
            elif f.kind in _INT_KINDS:
                if isinstance(item, float) or not hasattr(item, "__index__"):
                    raise CdrError(f"{layout.type_name}.{f.name}: {item!r} is not an integer")
                flat.append(int(item))
            else:
                try:
                    x = float(item)
                except (TypeError, ValueError) as exc:
                    raise CdrError(f"{layout.type_name}.{f.name}: {item!r} is not a number") from exc
                if not math.isfinite(x) and not _allowed(allow_nonfinite, f.name) and f.name not in bad:
                    bad.append(f.name)
                flat.append(x)
    if bad:
        raise _nonfinite_error(layout, bad, "refused to send")
    return flat


def encode(
    layout: Layout,
    values: Mapping[str, Any],
    *,
    padding: bytes | None = None,
    trailing: int = PX4_TRAILING_PAD,
    allow_nonfinite: bool | Collection[str] = False,
) -> bytes:
    """Encode ``values`` (every field of ``layout``) into ``4 + struct_size + trailing`` bytes.

    The default is what PX4 sends (:attr:`Layout.payload_size`, as an emulated PX4 must); what the app sends to
    a PX4 takes ``trailing=SEND_TRAILING_PAD``, which later PX4 builds accept too.

    Parameters
    ----------
    layout : Layout
        The layout the receiving PX4's type hash names.
    values : mapping
        ``{field name: value}`` with every field (see :func:`zeros`).
    padding : bytes, optional
        :meth:`Layout.padding_size_with` bytes for the gaps and the tail (:func:`padding_of`); zeros when
        omitted.
    trailing : int
        Bytes past ``struct_size``: 0..24 leaving room for every field (:data:`PX4_TRAILING_PAD`,
        :data:`SEND_TRAILING_PAD`).
    allow_nonfinite : bool or collection of str
        Float fields that may be NaN or infinite; any other non-finite value is refused (never sent).

    Raises
    ------
    CdrError
        A field missing, unknown, of the wrong length or type, out of its integer range, or too large for a
        float32; or ``padding`` of the wrong length.
    NonFiniteError
        A non-finite float outside ``allow_nonfinite``.
    """
    flat = _flatten(layout, values, allow_nonfinite)
    try:
        body = layout._struct.pack(*flat)
    except (struct.error, OverflowError) as exc:
        raise CdrError(f"{layout.type_name}: a value is out of its field's range ({exc}); check the values") from exc
    size = layout.padding_size_with(trailing)
    pad = bytes(size) if padding is None else bytes(padding)
    if len(pad) != size:
        raise CdrError(f"{layout.type_name}: padding must be {size} bytes, got {len(pad)}")
    if layout._gaps:
        parts = []
        prev = 0
        used = 0
        for a, b in layout._gaps:
            parts.append(body[prev:a])
            parts.append(pad[used : used + b - a])
            used += b - a
            prev = b
        parts.append(body[prev:])
        body = b"".join(parts)
        pad = pad[used:]
    return CDR_HEADER + body + pad


@dataclass(frozen=True)
class Attachment:
    """The attachment PX4 (and rmw_zenoh) puts on each sample.

    Parameters
    ----------
    sequence : int
        Per-publisher sequence number (int64), counting from 1.
    px4_time_us : int
        PX4's clock when it sent the sample [µs] (int64).
    gid : bytes
        The 16-byte publisher id (PX4: the guid of its node name).
    """

    sequence: int
    px4_time_us: int
    gid: bytes

    def __post_init__(self) -> None:
        if len(self.gid) != 16:
            raise CdrError(f"attachment gid must be 16 bytes, got {len(self.gid)}")
        for name in ("sequence", "px4_time_us"):
            v = getattr(self, name)
            if not -(2**63) <= v < 2**63:
                raise CdrError(f"attachment {name} {v} does not fit an int64")


_ATT = struct.Struct("<qqB16s")


def encode_attachment(att: Attachment) -> bytes:
    """The 33 bytes of ``att``: int64 sequence, int64 PX4 time [µs], uint8 16, the 16-byte gid."""
    return _ATT.pack(att.sequence, att.px4_time_us, 16, att.gid)


def decode_attachment(data: bytes | None) -> Attachment:
    """Decode PX4's 33-byte attachment; a :class:`CdrError` if it is absent or not of that form."""
    if data is None:
        raise CdrError("sample has no attachment (PX4 attaches 33 bytes to every sample)")
    raw = bytes(data)
    if len(raw) != ATTACHMENT_SIZE:
        raise CdrError(f"attachment of {len(raw)} bytes, PX4's has {ATTACHMENT_SIZE}")
    seq, t_us, n, gid = _ATT.unpack(raw)
    if n != 16:
        raise CdrError(f"attachment gid length byte is {n}, PX4's is 16")
    return Attachment(seq, t_us, gid)
