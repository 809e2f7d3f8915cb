"""Typed reading of values from parsed TOML tables (scenario files, scripted wrenches).

TOML has real types; a value of the wrong type is an error here, never converted: ``known_wrench = "false"``
is a string, not the boolean false, and ``mass = true`` is not a number. Every function raises
:class:`~offboard.physics.params.ParameterError` with a message that names ``where`` (the file and table), the key,
the expected type and what was found.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from offboard.physics.params import ParameterError

__all__ = [
    "array_of_tables",
    "boolean",
    "integer",
    "matrix3",
    "number",
    "string",
    "table",
    "toml_type",
    "vector",
]


def toml_type(v: Any) -> str:
    """The TOML name of a parsed value's type (for messages)."""
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, int):
        return "an integer"
    if isinstance(v, float):
        return "a float"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, Mapping):
        return "a table"
    if isinstance(v, list | tuple):
        return f"an array of {len(v)}"
    return f"a {type(v).__name__}"


def _fail(where: str, key: str, expected: str, v: Any) -> ParameterError:
    return ParameterError(f"{where}: {key} must be {expected}, got {v!r} ({toml_type(v)})")


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def number(where: str, key: str, v: Any, *, positive: bool = False, nonneg: bool = False, unit: str = "") -> float:
    """A finite TOML number (integer or float, not a boolean or a string) as a float.

    Parameters
    ----------
    where : str
        File and table, e.g. ``"config/scenarios/fig6.toml [contact]"``.
    key : str
        The key.
    v : any
        The parsed value.
    positive, nonneg : bool
        Also require > 0, or >= 0.
    unit : str
        Unit for the message, e.g. ``"s"``.
    """
    rule = " > 0" if positive else (" >= 0" if nonneg else "")
    expected = f"a finite number{rule}" + (f" [{unit}]" if unit else "")
    if not _is_number(v):
        raise _fail(where, key, expected, v)
    f = float(v)
    if not math.isfinite(f) or (positive and f <= 0.0) or (nonneg and f < 0.0):
        raise _fail(where, key, expected, v)
    return f


def integer(where: str, key: str, v: Any, *, minimum: int | None = None) -> int:
    """A TOML integer (not a float, not a boolean), optionally ``>= minimum``."""
    expected = "an integer" + (f" >= {minimum}" if minimum is not None else "")
    if not isinstance(v, int) or isinstance(v, bool) or (minimum is not None and v < minimum):
        raise _fail(where, key, expected, v)
    return v


def boolean(where: str, key: str, v: Any) -> bool:
    """A real TOML boolean (``true`` / ``false``, unquoted)."""
    if not isinstance(v, bool):
        raise _fail(where, key, "a boolean (true or false, unquoted)", v)
    return v


def string(where: str, key: str, v: Any, *, choices: tuple[str, ...] | None = None) -> str:
    """A TOML string, optionally one of ``choices``."""
    if not isinstance(v, str) or (choices is not None and v not in choices):
        expected = "a string" if choices is None else "one of the strings " + ", ".join(repr(c) for c in choices)
        raise _fail(where, key, expected, v)
    return v


def vector(where: str, key: str, v: Any, n: int = 3, *, unit: str = "") -> tuple[float, ...]:
    """An array of ``n`` finite TOML numbers as a tuple of floats."""
    expected = f"an array of {n} finite numbers" + (f" [{unit}]" if unit else "")
    if not isinstance(v, list | tuple) or len(v) != n or not all(_is_number(x) and math.isfinite(x) for x in v):
        raise _fail(where, key, expected, v)
    return tuple(float(x) for x in v)


Matrix3Value = float | tuple[float, ...] | tuple[tuple[float, ...], ...]


def matrix3(where: str, key: str, v: Any, *, unit: str = "") -> Matrix3Value:
    """A 3×3 matrix as TOML gives it: a number (times I), 3 numbers (diagonal), 9 numbers or 3 rows of 3.

    Only the types are checked here; symmetry and definiteness are checked by the dataclass that takes it.
    """
    expected = "a number, an array of 3 or 9 numbers, or 3 arrays of 3 numbers" + (f" [{unit}]" if unit else "")
    if _is_number(v) and math.isfinite(v):
        return float(v)
    if isinstance(v, list | tuple):
        if len(v) in (3, 9) and all(_is_number(x) and math.isfinite(x) for x in v):
            return tuple(float(x) for x in v)
        if len(v) == 3 and all(isinstance(r, list | tuple) and len(r) == 3 for r in v) and all(
                _is_number(x) and math.isfinite(x) for r in v for x in r):
            return tuple(tuple(float(x) for x in r) for r in v)
    raise _fail(where, key, expected, v)


def table(where: str, key: str, v: Any, allowed: set[str] | None = None) -> Mapping[str, Any]:
    """A TOML table whose keys are all in ``allowed`` (a misspelt key is an error)."""
    if not isinstance(v, Mapping):
        raise _fail(where, key, "a table", v)
    if allowed is not None:
        unknown = set(v) - allowed
        if unknown:
            raise ParameterError(f"{where}: unknown key(s) {sorted(unknown)} in {key}; allowed: {sorted(allowed)}")
    return v


def array_of_tables(where: str, key: str, v: Any) -> list[Mapping[str, Any]]:
    """A TOML array of tables (``[[key]]``)."""
    if not isinstance(v, list) or not all(isinstance(t, Mapping) for t in v):
        raise _fail(where, key, f"an array of tables ([[{key}]])", v)
    return list(v)
