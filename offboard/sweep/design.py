"""Designs of a sweep: which values each swept input takes, on a grid or at random.

An input is named by its dotted path in the inputs document (a scenario file, a desired-physics file, a flight's
settings; see :mod:`offboard.sweep.document`), e.g. ``desired.mass``, ``contact.ceiling.height`` or
``desired.damping_rot[2]`` (one element of an array). A spec says its values::

    0.5,1,2            a list (each item a TOML value: 1, 0.5, true, "text", [1, 1, 1]; a bare word is a string)
    lin:A:B:N          N values evenly spaced from A to B (both included)
    log:A:B:N          N values evenly spaced in log from A to B (A, B > 0)
    int:A:B            the integers A, A + 1, ..., B (seeds, counts)

A grid (:func:`grid`) takes every combination, the first input varying slowest. A random design
(:func:`random_design`) draws N cases with one seeded generator: ``lin:A:B`` uniformly in [A, B], ``log:A:B``
log-uniformly, ``int:A:B`` uniformly among the integers, a list uniformly among its items (N of ``lin``/``log``
may be left out and is ignored).
"""

from __future__ import annotations

import itertools
import math
import re
import tomllib
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Axis", "DesignError", "grid", "parse_axis", "random_design"]

_PATH = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\[\d+\])*(\.[A-Za-z_][A-Za-z0-9_]*(\[\d+\])*)*$")


class DesignError(ValueError):
    """A spec or a design is invalid; the message says what to write instead."""


@dataclass(frozen=True)
class Axis:
    """One swept input.

    Attributes
    ----------
    path : str
        Dotted path of the input (``desired.mass``).
    kind : str
        ``"list"``, ``"lin"``, ``"log"`` or ``"int"``.
    values : tuple
        The grid values (for ``lin``/``log`` without N: the two ends).
    low, high : float
        The range of ``lin``, ``log`` and ``int`` (NaN for a list).
    count : int or None
        N of ``lin:A:B:N`` / ``log:A:B:N``; None when left out (a range for a random design only).
    """

    path: str
    kind: str
    values: tuple[Any, ...]
    low: float = math.nan
    high: float = math.nan
    count: int | None = None

    @property
    def log(self) -> bool:
        """True for a log-spaced axis (plots use a log scale)."""
        return self.kind == "log"


def _toml_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.:=\-]*", text):
            return text  # a bare word: a string
        raise DesignError(f"cannot read {text!r} as a value: write a number, true/false, \"text\" or [a, b, c]") \
            from None


def _split_items(text: str) -> list[str]:
    """Split at the commas outside brackets and quotes."""
    items, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        elif ch == "," and depth == 0:
            items.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    items.append("".join(cur).strip())
    return items


def _number(spec: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise DesignError(f"{spec}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise DesignError(f"{spec}: {text!r} must be finite")
    return v


def parse_axis(text: str) -> Axis:
    """An :class:`Axis` from ``NAME=SPEC`` (see the module docstring).

    Raises
    ------
    DesignError
        For a missing ``=``, a bad path, an unknown range kind, a bad count, a log range through zero, an empty list.
    """
    if "=" not in text:
        raise DesignError(f"--grid {text!r}: write NAME=SPEC, e.g. desired.mass=0.5,1,2 or desired.mass=log:0.25:4:9")
    path, spec = (s.strip() for s in text.split("=", 1))
    if not _PATH.match(path):
        raise DesignError(f"--grid {text!r}: {path!r} is not a dotted path such as desired.mass or "
                          "desired.damping_rot[2]")
    where = f"--grid {path}"
    head = spec.split(":", 1)[0]
    if head in ("lin", "log", "int") and ":" in spec:
        parts = spec.split(":")[1:]
        if head == "int":
            if len(parts) != 2:
                raise DesignError(f"{where}: write int:A:B (the integers A..B)")
            a, b = (int(_number(where, p)) for p in parts)
            if b < a:
                raise DesignError(f"{where}: int:A:B needs A <= B, got {a} > {b}")
            return Axis(path, "int", tuple(range(a, b + 1)), float(a), float(b))
        if len(parts) not in (2, 3):
            raise DesignError(f"{where}: write {head}:A:B:N (N values from A to B)")
        a, b = _number(where, parts[0]), _number(where, parts[1])
        if head == "log" and (a <= 0.0 or b <= 0.0):
            raise DesignError(f"{where}: log:A:B:N needs A > 0 and B > 0, got {a:g}, {b:g}; use lin: for a range "
                              "through zero")
        if len(parts) == 2:
            return Axis(path, head, (a, b), a, b)
        count = _number(where, parts[2])
        if count != int(count) or count < 1:
            raise DesignError(f"{where}: N must be an integer >= 1, got {parts[2]!r}")
        n = int(count)
        vals = np.linspace(a, b, n) if head == "lin" else np.geomspace(a, b, n)
        if n == 1:
            vals = np.array([a])
        # The ends exactly as written (geomspace's may round off by an ulp).
        out = [float(v) for v in vals]
        out[0] = a
        if n > 1:
            out[-1] = b
        return Axis(path, head, tuple(out), a, b, n)
    items = _split_items(spec)
    if not spec.strip() or any(not i for i in items):
        raise DesignError(f"{where}: empty value in {spec!r}; write values separated by commas")
    return Axis(path, "list", tuple(_toml_value(i) for i in items))


def grid(axes: list[Axis]) -> list[dict[str, Any]]:
    """Every combination of the axes' values (the first axis varying slowest), as ``{path: value}`` dicts.

    Raises
    ------
    DesignError
        If a ``lin``/``log`` axis has no count (it gives a range, not grid points) or two axes share a path.
    """
    _check_paths(axes)
    for a in axes:
        if a.kind in ("lin", "log") and a.count is None:
            raise DesignError(f"--grid {a.path}: a grid needs the number of points, {a.kind}:A:B:N")
    return [dict(zip([a.path for a in axes], combo, strict=True))
            for combo in itertools.product(*(a.values for a in axes))]


def random_design(axes: list[Axis], n: int, seed: int) -> list[dict[str, Any]]:
    """``n`` cases drawn with ``numpy.random.default_rng(seed)`` (see the module docstring).

    Raises
    ------
    DesignError
        For ``n`` < 1 or two axes with the same path.
    """
    _check_paths(axes)
    if n < 1:
        raise DesignError(f"--random needs N >= 1, got {n}")
    rng = np.random.default_rng(seed)
    cols: dict[str, list[Any]] = {}
    for a in axes:
        if a.kind == "lin":
            cols[a.path] = [float(v) for v in rng.uniform(a.low, a.high, n)]
        elif a.kind == "log":
            cols[a.path] = [float(v) for v in np.exp(rng.uniform(math.log(a.low), math.log(a.high), n))]
        elif a.kind == "int":
            cols[a.path] = [int(v) for v in rng.integers(int(a.low), int(a.high) + 1, n)]
        else:
            cols[a.path] = [a.values[int(i)] for i in rng.integers(0, len(a.values), n)]
    return [{p: cols[p][i] for p in cols} for i in range(n)]


def _check_paths(axes: list[Axis]) -> None:
    seen: set[str] = set()
    for a in axes:
        if a.path in seen:
            raise DesignError(f"--grid {a.path} is given twice: give each input once")
        seen.add(a.path)
