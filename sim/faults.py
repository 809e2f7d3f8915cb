"""Per-link fault injection on the simulated clock: loss, latency, jitter, duplication, reordering, cuts.

Specification string (command line ``--fault ROLE:SPEC``, or a scenario file's ``[faults.ROLE]`` table)::

    loss=0.1,latency=0.05,jitter=0.02,dup=0.05,reorder=0.1,cut=10-12,cut=30-31

* ``loss`` probability [0, 1] that a packet is dropped;
* ``latency`` [s] added to every packet, ``jitter`` [s] an extra uniform delay in [0, jitter];
* ``dup`` probability that a packet is delivered twice;
* ``reorder`` probability that a packet is held back by ``reorder_gap`` [s] (default 20 ms) so later ones
  overtake it;
* ``inorder=1``: the delays never reorder packets (each is released no earlier than the one before it): jitter
  as a varying delay only, as on a link that keeps order;
* ``cut=A-B`` drops everything while the simulated time is in [A, B) [s]; :meth:`FaultInjector.cut` adds a cut
  at run time.

Times are simulated seconds: a run with ``--speedup`` sees the same faults as one in real time. The injector is
pure (it returns release times; the emulator's delay queue delivers), seeded by ``random.Random(seed)``.
"""

from __future__ import annotations

import math
import random
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["FaultInjector", "FaultSpec", "FaultStats", "parse_fault_spec"]


@dataclass(frozen=True)
class FaultSpec:
    """Faults of one link direction (see the module docstring for units)."""

    loss: float = 0.0
    latency: float = 0.0
    jitter: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_gap: float = 0.02
    in_order: bool = False
    cuts: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        for k in ("loss", "duplicate", "reorder"):
            v = getattr(self, k)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"fault {k} must be a probability in [0, 1], got {v!r}")
        for k in ("latency", "jitter", "reorder_gap"):
            v = getattr(self, k)
            if not (math.isfinite(v) and 0.0 <= v <= 60.0):
                raise ValueError(f"fault {k} must be a time in [0, 60] s, got {v!r}")
        for a, b in self.cuts:
            if not (math.isfinite(a) and math.isfinite(b) and 0.0 <= a < b):
                raise ValueError(f"fault cut must be START-END with 0 <= START < END [s], got {a}-{b}")

    @property
    def active(self) -> bool:
        return bool(self.loss or self.latency or self.jitter or self.duplicate or self.reorder or self.cuts)


_KEYS = {"loss": "loss", "latency": "latency", "jitter": "jitter", "dup": "duplicate", "duplicate": "duplicate",
         "reorder": "reorder", "reorder_gap": "reorder_gap", "inorder": "in_order"}


def parse_fault_spec(spec: str | Mapping[str, Any]) -> FaultSpec:
    """A :class:`FaultSpec` from ``"loss=0.1,cut=3-4"`` or a mapping with the same keys (``cut`` a list).

    Raises
    ------
    ValueError
        Unknown key or bad value (the message lists the keys).
    """
    items: list[tuple[str, Any]] = []
    if isinstance(spec, str):
        for part in filter(None, (p.strip() for p in spec.split(","))):
            if "=" not in part:
                raise ValueError(f"fault item {part!r} must be KEY=VALUE; keys: {sorted(_KEYS)} and cut=START-END")
            k, v = part.split("=", 1)
            items.append((k.strip(), v.strip()))
    else:
        for k, v in spec.items():
            if k in ("cut", "cuts") and isinstance(v, list | tuple):
                items.extend(("cut", x) for x in v)
            else:
                items.append((k, v))
    kw: dict[str, Any] = {}
    cuts: list[tuple[float, float]] = []
    for k, v in items:
        if k in ("cut", "cuts"):
            try:
                if isinstance(v, str):
                    a, b = v.split("-", 1)
                else:
                    a, b = v
                cuts.append((float(a), float(b)))
            except (ValueError, TypeError):
                raise ValueError(f"fault cut must be START-END in seconds, got {v!r}") from None
        elif k == "inorder":
            if str(v).strip().lower() not in ("0", "1", "true", "false"):
                raise ValueError(f"fault inorder must be 0 or 1, got {v!r}")
            kw["in_order"] = str(v).strip().lower() in ("1", "true")
        elif k in _KEYS:
            try:
                kw[_KEYS[k]] = float(v)
            except (TypeError, ValueError):
                raise ValueError(f"fault {k} must be a number, got {v!r}") from None
        else:
            raise ValueError(f"unknown fault key {k!r}; keys: {sorted(_KEYS)} and cut=START-END")
    return FaultSpec(**kw, cuts=tuple(cuts))


@dataclass
class FaultStats:
    """What the injector did."""

    passed: int = 0
    lost: int = 0
    cut: int = 0
    duplicated: int = 0
    reordered: int = 0
    delayed: int = 0  # released later than sent (latency, jitter, reordering)


@dataclass
class FaultInjector:
    """Applies a :class:`FaultSpec` to packets; :meth:`process` returns their release times (simulated [s])."""

    spec: FaultSpec
    rng: random.Random
    stats: FaultStats = field(default_factory=FaultStats)
    extra_cuts: list[tuple[float, float]] = field(default_factory=list)
    _last_release: float = -math.inf

    def cut(self, start: float, end: float) -> None:
        """Add a link cut over [start, end) [s] at run time."""
        if not (math.isfinite(start) and math.isfinite(end) and end > start):
            raise ValueError(f"cut needs START < END [s], got {start}-{end}")
        self.extra_cuts.append((start, end))

    def is_cut(self, now: float) -> bool:
        return any(a <= now < b for a, b in self.spec.cuts) or any(a <= now < b for a, b in self.extra_cuts)

    def process(self, now: float) -> list[float]:
        """Release times [s] of one packet sent at ``now``: [] if lost or cut, two entries if duplicated."""
        s = self.spec
        if self.is_cut(now):
            self.stats.cut += 1
            return []
        r = self.rng
        if s.loss and r.random() < s.loss:
            self.stats.lost += 1
            return []
        t = now + s.latency + (r.uniform(0.0, s.jitter) if s.jitter else 0.0)
        if s.reorder and r.random() < s.reorder:
            t += s.reorder_gap
            self.stats.reordered += 1
        if s.in_order:
            t = max(t, self._last_release)
            self._last_release = t
        if t > now:
            self.stats.delayed += 1
        out = [t]
        if s.duplicate and r.random() < s.duplicate:
            out.append(t + (r.uniform(0.0, s.jitter) if s.jitter else 0.0))
            self.stats.duplicated += 1
        self.stats.passed += 1
        return out
