"""Scripted external wrenches (disturbances) and helpers to combine wrench callables.

Every wrench here is a callable ``wrench(t, position, velocity, quaternion, rates) -> (force_world,
torque_body)`` as :class:`sim.rigid_body.RigidBody` expects: force [N] in world NED at the CoG, torque [N m]
in body FRD about the CoG.

Scenario files describe scripted wrenches as a list of tables (see :func:`wrench_from_table`)::

    [[wrench]]
    kind = "pulse"          # constant force/torque over [start, start + duration)
    start = 1.0             # s
    duration = 1.0          # s
    torque_body = [1.0, 0.0, 0.0]   # N m, body FRD (paper Fig. 4: 1 N m about b_x for 1 s)
    force_world = [0.0, 0.0, 0.0]   # N, world NED

    [[wrench]]
    kind = "sine"           # amplitude * sin(2 pi frequency t + phase) on every component
    frequency = 0.5         # Hz
    phase = 0.0             # rad
    force_world = [0.5, 0.0, 0.0]
    torque_body = [0.0, 0.02, 0.0]
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from offboard.physics.params import ParameterError, as_vector3
from offboard.physics.rotations import Quat, Vec3
from sim import tomlcheck
from sim.rigid_body import WrenchFunction

__all__ = [
    "AngularDamping",
    "SineWrench",
    "WrenchPulse",
    "WrenchSum",
    "angular_damping",
    "sum_wrenches",
    "wrench_from_table",
    "wrenches_from_tables",
    "zero_wrench",
]

_ZERO3: Vec3 = (0.0, 0.0, 0.0)


def zero_wrench(t: float, position: Vec3, velocity: Vec3, quaternion: Quat, rates: Vec3) -> tuple[Vec3, Vec3]:
    """No external wrench."""
    return _ZERO3, _ZERO3


@dataclass(frozen=True)
class WrenchPulse:
    """A constant wrench applied over ``[start, start + duration)`` [s], zero otherwise.

    Parameters
    ----------
    start, duration : float
        Start time and length [s]; duration > 0.
    force_world : 3 floats
        Force [N], world NED, at the CoG.
    torque_body : 3 floats
        Torque [N m], body FRD, about the CoG.
    """

    start: float
    duration: float
    force_world: Vec3 = field(default=_ZERO3)
    torque_body: Vec3 = field(default=_ZERO3)

    def __post_init__(self) -> None:
        try:
            start, duration = float(self.start), float(self.duration)
        except (TypeError, ValueError):
            raise ParameterError(f"wrench pulse start and duration must be numbers [s], got {self.start!r}, "
                                 f"{self.duration!r}") from None
        _check_times(start, duration)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "duration", duration)
        object.__setattr__(self, "force_world", as_vector3("pulse force_world", self.force_world))
        object.__setattr__(self, "torque_body", as_vector3("pulse torque_body", self.torque_body))

    def __call__(self, t: float, position: Vec3, velocity: Vec3, quaternion: Quat, rates: Vec3) -> tuple[Vec3, Vec3]:
        """The wrench at time ``t`` [s]."""
        if self.start <= t < self.start + self.duration:
            return self.force_world, self.torque_body
        return _ZERO3, _ZERO3


@dataclass(frozen=True)
class SineWrench:
    """``(force_world, torque_body) · sin(2π frequency t + phase)`` (smooth, for tests and disturbances)."""

    frequency: float
    force_world: Vec3 = field(default=_ZERO3)
    torque_body: Vec3 = field(default=_ZERO3)
    phase: float = 0.0

    def __post_init__(self) -> None:
        try:
            f = float(self.frequency)
        except (TypeError, ValueError):
            raise ParameterError(f"sine wrench frequency must be a number [Hz], got {self.frequency!r}") from None
        if not (math.isfinite(f) and f >= 0.0):
            raise ParameterError(f"sine wrench frequency must be finite and >= 0 [Hz], got {self.frequency!r}")
        object.__setattr__(self, "frequency", f)
        try:
            ph = float(self.phase)
        except (TypeError, ValueError):
            raise ParameterError(f"sine wrench phase must be a number [rad], got {self.phase!r}") from None
        if not math.isfinite(ph):
            raise ParameterError(f"sine wrench phase must be finite [rad], got {self.phase!r}")
        object.__setattr__(self, "phase", ph)
        object.__setattr__(self, "force_world", as_vector3("sine force_world", self.force_world))
        object.__setattr__(self, "torque_body", as_vector3("sine torque_body", self.torque_body))

    def __call__(self, t: float, position: Vec3, velocity: Vec3, quaternion: Quat, rates: Vec3) -> tuple[Vec3, Vec3]:
        """The wrench at time ``t`` [s]."""
        s = math.sin(2.0 * math.pi * self.frequency * t + self.phase)
        f, e = self.force_world, self.torque_body
        return (s * f[0], s * f[1], s * f[2]), (s * e[0], s * e[1], s * e[2])


def _check_times(start: float, duration: float) -> None:
    if not (math.isfinite(start) and math.isfinite(duration) and duration > 0.0):
        raise ParameterError(f"wrench pulse needs a finite start and a duration > 0 [s], got {start!r}, {duration!r}")


class WrenchSum:
    """The sum of several wrench callables; also offers the flat-state fast path ``wrench_flat(t, s)``.

    Parts with their own ``wrench_flat`` (e.g. :class:`sim.contact.ToolContact`) are called through it.
    """

    def __init__(self, parts: Sequence[WrenchFunction]) -> None:
        self.parts = tuple(parts)
        self._flat = tuple(getattr(p, "wrench_flat", None) for p in self.parts)
        frees = [getattr(p, "free_z", None) for p in self.parts]
        # (lo, hi) [m]: the CoG heights (world NED z) at which every part, so the sum, is exactly zero (None: no
        # such range known; see sim.rigid_body.flat_wrench)
        self.free_z: tuple[float, float] | None = None if any(f is None for f in frees) else (
            max(float(f[0]) for f in frees), min(float(f[1]) for f in frees))  # type: ignore[index]
        # True when every part's wrench depends on the state only (sim.rigid_body.time_invariant)
        self.time_invariant = all(getattr(p, "time_invariant", False) is True for p in self.parts)

    def __call__(self, t: float, position: Vec3, velocity: Vec3, quaternion: Quat, rates: Vec3) -> tuple[Vec3, Vec3]:
        """Summed (force [N] world NED, torque [N m] body FRD)."""
        f0 = f1 = f2 = e0 = e1 = e2 = 0.0
        for fn in self.parts:
            (a, b, c), (d, e, g) = fn(t, position, velocity, quaternion, rates)
            f0 += a
            f1 += b
            f2 += c
            e0 += d
            e1 += e
            e2 += g
        return (f0, f1, f2), (e0, e1, e2)

    def wrench_flat(self, t: float, s: Sequence[float]) -> tuple[Vec3, Vec3]:
        """:meth:`__call__` on the 13 flat rigid-body states (position, velocity, quaternion, rates)."""
        f0 = f1 = f2 = e0 = e1 = e2 = 0.0
        args = None
        for fn, flat in zip(self.parts, self._flat, strict=True):
            if flat is not None:
                (a, b, c), (d, e, g) = flat(t, s)
            else:
                if args is None:
                    args = ((s[0], s[1], s[2]), (s[3], s[4], s[5]), (s[6], s[7], s[8], s[9]), (s[10], s[11], s[12]))
                (a, b, c), (d, e, g) = fn(t, *args)
            f0 += a
            f1 += b
            f2 += c
            e0 += d
            e1 += e
            e2 += g
        return (f0, f1, f2), (e0, e1, e2)


class AngularDamping:
    """The air's damping of the rotation: torque −d ∘ ω [N m] body FRD (the vehicle file's ``[body]
    angular_damping`` d [N m s/rad]; PX4 SIH's SIH_KDW), with the flat-state fast path."""

    time_invariant = True  # the wrench depends on the state only (sim.rigid_body.time_invariant)

    def __init__(self, damping: Sequence[float]) -> None:
        self.d = (float(damping[0]), float(damping[1]), float(damping[2]))

    def __call__(self, t: float, position: Vec3, velocity: Vec3, quaternion: Quat, rates: Vec3) -> tuple[Vec3, Vec3]:
        d = self.d
        return (0.0, 0.0, 0.0), (-d[0] * rates[0], -d[1] * rates[1], -d[2] * rates[2])

    def wrench_flat(self, t: float, s: Sequence[float]) -> tuple[Vec3, Vec3]:
        d = self.d
        return (0.0, 0.0, 0.0), (-d[0] * s[10], -d[1] * s[11], -d[2] * s[12])


def angular_damping(damping: Sequence[float]) -> AngularDamping | None:
    """The damping wrench of ``damping`` [N m s/rad] per body axis; None when it is zero (nothing added)."""
    return AngularDamping(damping) if any(float(x) != 0.0 for x in damping) else None


def sum_wrenches(*wrenches: WrenchFunction | None) -> WrenchFunction | None:
    """One wrench callable that adds several (``None`` entries are skipped; no entries gives ``None``).

    A single entry is returned as is; several give a :class:`WrenchSum`.
    """
    fns = [w for w in wrenches if w is not None]
    if not fns:
        return None
    if len(fns) == 1:
        return fns[0]
    return WrenchSum(fns)


_KINDS = ("constant", "pulse", "sine")


def wrench_from_table(table: Mapping[str, Any], where: str = "[[wrench]]") -> WrenchFunction:
    """Build one scripted wrench from a scenario-file table (keys: see the module docstring).

    ``kind = "constant"`` applies ``force_world`` and ``torque_body`` at all times. Values must have their TOML
    types (numbers are numbers, not strings or booleans).

    Parameters
    ----------
    table : mapping
        The parsed ``[[wrench]]`` table.
    where : str
        File and table for the messages, e.g. ``"fig4.toml [[wrench]] #1"``.

    Raises
    ------
    ParameterError
        For an unknown kind or key, a missing key, or a value of the wrong type or range (the message names
        ``where`` and the key).
    """
    tomlcheck.table(where, "the wrench table", table)
    kind = tomlcheck.string(where, "kind", table.get("kind"), choices=_KINDS)
    allowed = {"kind", "force_world", "torque_body"} | (
        {"start", "duration"} if kind == "pulse" else ({"frequency", "phase"} if kind == "sine" else set())
    )
    unknown = set(table) - allowed
    if unknown:
        raise ParameterError(
            f"{where}: wrench of kind {kind!r}: unknown key(s) {sorted(unknown)}; allowed: {sorted(allowed)}"
        )
    f = tomlcheck.vector(where, "force_world", table.get("force_world", _ZERO3), unit="N, world NED")
    e = tomlcheck.vector(where, "torque_body", table.get("torque_body", _ZERO3), unit="N m, body FRD")
    for key in (("start", "duration") if kind == "pulse" else (("frequency",) if kind == "sine" else ())):
        if key not in table:
            raise ParameterError(f"{where}: wrench of kind {kind!r} needs the key {key!r}")
    if kind == "pulse":
        return WrenchPulse(tomlcheck.number(where, "start", table["start"], unit="s"),
                           tomlcheck.number(where, "duration", table["duration"], positive=True, unit="s"), f, e)
    if kind == "sine":
        return SineWrench(tomlcheck.number(where, "frequency", table["frequency"], nonneg=True, unit="Hz"), f, e,
                          tomlcheck.number(where, "phase", table.get("phase", 0.0), unit="rad"))
    force, torque = as_vector3("wrench force_world", f), as_vector3("wrench torque_body", e)
    return lambda t, x, v, q, w: (force, torque)


def wrenches_from_tables(tables: Sequence[Mapping[str, Any]], where: str = "") -> WrenchFunction | None:
    """The sum of the scripted wrenches of a scenario file's ``[[wrench]]`` list (``None`` if empty).

    ``where`` (the file) prefixes the messages, with the table's number: ``"fig4.toml [[wrench]] #1"``.
    """
    return sum_wrenches(*(wrench_from_table(t, f"{where} [[wrench]] #{i + 1}".strip())
                          for i, t in enumerate(tables)))
