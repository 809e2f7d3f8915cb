"""The inputs document of a sweep case: nested TOML-like tables, changed by dotted paths, and its hash.

A case is its *resolved* inputs: the base document (a scenario file, or a flight's task, desired body and
emulator settings) with the design's values written in at their paths. :func:`set_path` writes one value
(``desired.mass``, ``contact.ceiling.height``, ``desired.damping_rot[2]``); :func:`case_key` hashes the resolved
document with the package version, so a case run once is found again (resume) and a result of another version
is never taken for this one's.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from offboard.physics.params import ParameterError

__all__ = ["PathError", "canonical_json", "case_key", "get_path", "read_toml", "set_path", "with_values"]

_STEP = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)")


class PathError(KeyError):
    """A path names no value of the document (or the wrong kind of value); the message lists what is there."""

    def __str__(self) -> str:
        return str(self.args[0])


def _steps(path: str) -> list[str | int]:
    out: list[str | int] = []
    for part in path.split("."):
        m = _STEP.fullmatch(part)
        if m is None:
            raise PathError(f"{path!r} is not a dotted path such as desired.mass or desired.damping_rot[2]")
        out.append(m.group(1))
        out.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return out


def get_path(doc: Mapping[str, Any], path: str) -> Any:
    """The value at ``path`` (PathError if there is none)."""
    cur: Any = doc
    for step in _steps(path):
        try:
            cur = cur[step]
        except (KeyError, IndexError, TypeError):
            raise PathError(f"{path!r}: no value there") from None
    return cur


def set_path(doc: dict[str, Any], path: str, value: Any, known: Mapping[str, set[str]] | None = None) -> None:
    """Write ``value`` at ``path`` in place; missing tables are created.

    ``known`` maps a table's path (``""`` for the top, ``"desired"``, ``"contact.ceiling"``) to the keys it may
    hold, so that a misspelt key is refused here with the list of the valid ones (the document's own validation
    would refuse it too, but only with the file's point of view). An element ``[i]`` must exist (an array of the
    base document) and is replaced; a whole array or table may be replaced by a value of the same shape only.

    Raises
    ------
    PathError
        For an unknown key (with ``known``), an index out of range, or a step through a value that is not a table.
    """
    steps = _steps(path)
    cur: Any = doc
    table = ""
    for i, step in enumerate(steps):
        last = i == len(steps) - 1
        if isinstance(step, int):
            if not isinstance(cur, list) or not -len(cur) <= step < len(cur):
                size = len(cur) if isinstance(cur, list) else "no"
                raise PathError(f"{path!r}: index [{step}] is outside the array ({size} elements in the base "
                                "document); give the whole array instead, e.g. [1.0, 1.0, 1.0]")
            if last:
                cur[step] = value
                return
            cur = cur[step]
            continue
        if not isinstance(cur, dict):
            raise PathError(f"{path!r}: {table or 'the top'} is not a table")
        if known is not None and table in known and step not in known[table]:
            where = f"[{table}]" if table else "the top level"
            raise PathError(f"{path!r}: {step!r} is not a key of {where}; valid: {', '.join(sorted(known[table]))}")
        if last:
            cur[step] = value
            return
        if step not in cur:
            cur[step] = {}
        cur = cur[step]
        table = f"{table}.{step}" if table else step


def with_values(base: Mapping[str, Any], values: Mapping[str, Any],
                known: Mapping[str, set[str]] | None = None) -> dict[str, Any]:
    """A deep copy of ``base`` with every ``{path: value}`` of ``values`` written in (in the given order)."""
    doc = copy.deepcopy(dict(base))
    for path, value in values.items():
        set_path(doc, path, copy.deepcopy(value), known)
    return doc


def _plain(v: Any) -> Any:
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return repr(v)
    if isinstance(v, bool | int | float | str) or v is None:
        return v
    return str(v)  # dates and times of TOML


def canonical_json(doc: Any) -> str:
    """JSON with sorted keys and no spaces: equal documents give equal text (floats as Python's repr)."""
    return json.dumps(_plain(doc), sort_keys=True, separators=(",", ":"), allow_nan=False)


def case_key(kind: str, doc: Mapping[str, Any], seed: int, version: str) -> str:
    """The case's key: 16 hex digits of SHA-256 over the sweep kind, the resolved document, the seed, the version."""
    text = canonical_json({"kind": kind, "inputs": doc, "seed": int(seed), "version": version})
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """A sweep's input file ``path`` as a dict; :class:`ParameterError` naming ``what`` when it is missing or bad."""
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError(f"{what} {path} not found") from None
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ParameterError(f"cannot read the {what} {path}: {exc}") from None
