"""The emulated autopilot's parameter table (MAVLink parameter protocol semantics).

Each parameter has a MAVLink type (REAL32 or INT32), a default and a valid range. The table keeps insertion
order, which gives the ``param_index`` / ``param_count`` of PARAM_VALUE. On the wire PX4 packs INT32 values
bytewise into the float field, ArduPilot casts them: :func:`to_wire` / :func:`from_wire` do either.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

__all__ = ["INT32", "REAL32", "ParamSpec", "ParamTable", "from_wire", "to_wire"]

REAL32 = 9  # MAV_PARAM_TYPE_REAL32
INT32 = 6  # MAV_PARAM_TYPE_INT32


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name (≤ 16 chars), MAVLink type, default, inclusive range, one-line doc with unit."""

    name: str
    ptype: int
    default: float
    lo: float
    hi: float
    doc: str = ""

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= 16:
            raise ValueError(f"parameter name {self.name!r} must have 1..16 characters")
        if self.ptype not in (REAL32, INT32):
            raise ValueError(f"parameter {self.name}: type must be REAL32 (9) or INT32 (6)")
        if not (self.lo <= self.default <= self.hi):
            raise ValueError(f"parameter {self.name}: default {self.default} outside [{self.lo}, {self.hi}]")


class ParamTable:
    """Ordered parameter values with validation."""

    def __init__(self, specs: list[ParamSpec]) -> None:
        self.specs = {s.name: s for s in specs}
        if len(self.specs) != len(specs):
            raise ValueError("duplicate parameter names")
        self.names = [s.name for s in specs]
        self.values: dict[str, float] = {s.name: float(s.default) for s in specs}

    def __len__(self) -> int:
        return len(self.names)

    def __contains__(self, name: str) -> bool:
        return name in self.values

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def index(self, name: str) -> int:
        return self.names.index(name)

    def set(self, name: str, value: float) -> str | None:
        """Set ``name`` to ``value``; returns None on success or the reason of the refusal."""
        spec = self.specs.get(name)
        if spec is None:
            return f"unknown parameter {name!r}"
        try:
            v = float(value)
        except (TypeError, ValueError):
            return f"{name}: not a number"
        if not math.isfinite(v):
            return f"{name}: value must be finite"
        if spec.ptype == INT32:
            if v != round(v):
                return f"{name}: integer parameter, got {v}"
            v = float(round(v))
        if not spec.lo <= v <= spec.hi:
            return f"{name}: {v:g} outside [{spec.lo:g}, {spec.hi:g}]"
        self.values[name] = v
        return None


def to_wire(value: float, ptype: int, bytewise: bool) -> float:
    """The float carried in PARAM_VALUE.param_value (PX4: INT32 bytes reinterpreted as float)."""
    if ptype == INT32 and bytewise:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def from_wire(value: float, ptype: int, bytewise: bool) -> float:
    """Inverse of :func:`to_wire` for PARAM_SET.param_value (``ptype`` as sent by the client)."""
    if ptype in (INT32, 5, 4, 3, 2, 1) and bytewise:  # INT32, UINT32, INT16, UINT16, INT8, UINT8
        raw = struct.pack("<f", value)
        return float(struct.unpack("<i", raw)[0]) if ptype == INT32 else float(struct.unpack("<I", raw)[0])
    return float(value)
