"""What every task takes and returns each control cycle (:class:`TaskInput`, :class:`TaskOutput`), and the reach rule.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from offboard.physics.params import ParameterError
from offboard.physics.rotations import Vec3

__all__ = ["LEGACY_REACH", "ReachParams", "Task", "TaskInput", "TaskOutput", "YawHeading"]


# ---------------------------------------------------------------------------------------------------- I/O types
@dataclass(slots=True)
class TaskInput:
    """What an outer loop sees at one control cycle.

    Built once per cycle, so a plain slots dataclass rather than a frozen one (~0.2 µs to build instead of ~0.9 µs
    on CPython 3.11); immutable by convention: tasks read it, nothing assigns its fields (not hashable).

    Attributes
    ----------
    t : float
        Vehicle time [s].
    position, velocity : Vec3
        CoG position [m] and velocity [m/s], local NED.
    euler : Vec3
        η = (φ, θ, ψ) [rad], ZYX.
    contact_force : float or None
        Normal force [N] the ceiling exerts on the tool (world +z, i.e. pushing the vehicle down), from the
        force/torque sensor; None when no sensor is available.
    landed : bool or None
        The autopilot's landed state (EXTENDED_SYS_STATE), None when unknown.
    rates : Vec3 or None
        Body rates ω = (p, q, r) [rad/s], body FRD, from ATTITUDE; None when unknown.
    """

    t: float
    position: Vec3
    velocity: Vec3
    euler: Vec3
    contact_force: float | None = None
    landed: bool | None = None
    rates: Vec3 | None = None


@dataclass(frozen=True)
class TaskOutput:
    """What an outer loop asks of the controller for one cycle.

    Attributes
    ----------
    z : tuple of 4 floats
        (z_ρ [N], z_τ [rad/s²] × 3) for the controller's high-level input.
    attitude : Vec3
        η* [rad] of the rotational potential (42).
    phase : str
        Name of the task phase (logged).
    target : Vec3
        Position reference [m] of this cycle (NED), for the error figures.
    hover_reached : bool
        The task's hover point has been reached (``--duration`` counts from the first True).
    done : bool
        The task has ended; ``reason`` says how.
    reason : str
        "" while running; e.g. "complete", "landed", "abort: no contact …".
    in_contact : bool
        The tool is in contact with the ceiling (slide task).
    body_rates : Vec3 or None
        A body-rate setpoint (p, q, r) [rad/s] body FRD sent *instead of* the one the IDA-PBC torque would give
        (``--output rates`` only; the thrust still comes from the controller). For the identification task's rate
        steps; None (the default) in every other task.
    """

    z: tuple[float, float, float, float]
    attitude: Vec3
    phase: str
    target: Vec3
    hover_reached: bool = False
    done: bool = False
    reason: str = ""
    in_contact: bool = False
    body_rates: Vec3 | None = None


@dataclass(frozen=True)
class ReachParams:
    """When a task's point counts as reached, and how long it may take (``[reach]`` of a task file).

    The rule judges a *filtered* estimate: the position error (estimate − target, world NED) and the velocity
    estimate each pass through a first-order low-pass of time constant ``filter_time``; the point is reached
    once the filtered distance stays below ``tolerance`` and the filtered speed below ``speed`` for ``settle``
    seconds without a break. A GPS-aided estimate (PX4 SIH: position spread 0.10 / 0.28 / 0.05 m, velocity
    spread 0.09 / 0.24 / 0.09 m/s in a hover, docs/realworld.md) jumps at each GPS fusion: the raw 0.1 m /
    0.2 m/s rule of the clean emulator held there in 1.3 % of the samples and a flight waited 94 s or for ever.
    The defaults are met by such an estimate (measured in docs/realworld.md) and by ArduPilot's (7 cm) at once.

    Parameters
    ----------
    tolerance : float
        Largest filtered distance [m] from the target, in (0, 20].
    speed : float
        Largest filtered speed [m/s], in (0, 5].
    settle : float
        Time [s] both must hold without a break, in [0, 30].
    filter_time : float
        Time constant [s] of the low-pass, in [0, 10]; 0 judges each raw sample (the rule before issue 12).
    timeout : float
        Longest time [s, vehicle clock] from the task's start to reach the point, in [1, 3600]; beyond it the
        task ends with "timeout: …" (exit code 3) saying which limit was not met.
    """

    tolerance: float = 0.5
    speed: float = 0.3
    settle: float = 1.0
    filter_time: float = 1.0
    timeout: float = 60.0

    def __post_init__(self) -> None:
        for name, lo, hi, open_lo in (("tolerance", 0.0, 20.0, True), ("speed", 0.0, 5.0, True),
                                      ("settle", 0.0, 30.0, False), ("filter_time", 0.0, 10.0, False),
                                      ("timeout", 1.0, 3600.0, False)):
            v = getattr(self, name)
            ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            if not ok or v > hi or v < lo or (open_lo and v <= lo):
                raise ParameterError(f"reach {name} must be a number in {'(' if open_lo else '['}{lo:g}, {hi:g}], "
                                     f"got {v!r}")
            object.__setattr__(self, name, float(v))


LEGACY_REACH = ReachParams(tolerance=0.1, speed=0.2, settle=1.0, filter_time=0.0, timeout=3600.0)
"""The raw-sample rule of the clean emulator (0.1 m, 0.2 m/s for 1 s), as flown before issue 12."""


class _Reach:
    """Tracks when a point has been held within a tolerance for a settling time (rule: :class:`ReachParams`)."""

    def __init__(self, params: ReachParams | None = None) -> None:
        self.p = params or ReachParams()
        self.since: float | None = None
        self.reached_at: float | None = None
        self._t: float | None = None
        self._err: list[float] | None = None  # filtered position error [m], world NED
        self._vel: list[float] | None = None  # filtered velocity [m/s], world NED
        self.distance = math.inf  # last judged distance [m] and speed [m/s]
        self.speed_seen = math.inf
        self.best_distance = math.inf  # smallest judged distance and speed since the start
        self.best_speed = math.inf

    @property
    def tolerance(self) -> float:
        return self.p.tolerance

    def update(self, t: float, pos: Sequence[float], vel: Sequence[float], target: Sequence[float]) -> bool:
        if self.reached_at is not None:
            return True
        p = self.p
        if p.filter_time <= 0.0:  # the raw rule, exactly as before (golden flights replay it bit for bit)
            err = math.dist(pos, target)
            spd = math.sqrt(sum(v * v for v in vel))
        else:
            e = [float(pos[i]) - float(target[i]) for i in range(3)]
            v = [float(x) for x in vel]
            if self._err is None or self._vel is None or self._t is None:
                self._err, self._vel = e, v
            else:
                a = 1.0 - math.exp(-min(max(t - self._t, 0.0), 1.0) / p.filter_time)
                self._err = [x + a * (y - x) for x, y in zip(self._err, e, strict=True)]
                self._vel = [x + a * (y - x) for x, y in zip(self._vel, v, strict=True)]
            self._t = t
            err = math.sqrt(sum(x * x for x in self._err))
            spd = math.sqrt(sum(x * x for x in self._vel))
        self.distance, self.speed_seen = err, spd
        self.best_distance = min(self.best_distance, err)
        self.best_speed = min(self.best_speed, spd)
        ok = err < p.tolerance and spd < p.speed
        if not ok:
            self.since = None
            return False
        if self.since is None:
            self.since = t
        if t - self.since >= p.settle:
            self.reached_at = t
            return True
        return False

    def why_not(self) -> str:
        """What the rule has not met, for a timeout message."""
        p = self.p
        return (f"filtered distance {self.distance:.2f} m (limit {p.tolerance:g} m, best {self.best_distance:.2f} m), "
                f"filtered speed {self.speed_seen:.2f} m/s (limit {p.speed:g} m/s, best {self.best_speed:.2f} m/s), "
                f"for {p.settle:g} s")


class Task(Protocol):
    """What the control cycle and the supervisor need of an outer loop (every task in :mod:`offboard.tasks`).

    Attributes
    ----------
    name : str
        The task's name (``--task``), logged.
    hover_figures : bool
        The run's hover error is measured while this task's output says ``hover_reached``.
    heading : float or None
        ψ* [rad] the task holds (``IDA_ATT_Y`` reads it); None when the task has no heading target.
    reached_at : float or None
        Vehicle time [s] from which ``--duration`` counts (the hover point first reached); None: the task ends
        by itself.
    """

    name: str
    hover_figures: bool

    @property
    def heading(self) -> float | None: ...

    @property
    def reached_at(self) -> float | None: ...

    def update(self, inp: TaskInput) -> TaskOutput:
        """One cycle at vehicle time ``inp.t`` [s]: z and η* for the controller."""
        ...

    def set_heading(self, yaw: float) -> str:
        """Hold heading ``yaw`` [rad] from the next cycle; "" when accepted, else the reason it is refused."""
        ...


class YawHeading:
    """For a task whose heading target is its ``yaw`` [rad] (None until it has begun), turnable in flight."""

    yaw: float | None

    @property
    def heading(self) -> float | None:
        """ψ* [rad] the task holds."""
        return self.yaw

    def set_heading(self, yaw: float) -> str:
        """Hold heading ``yaw`` [rad] from the next cycle; "" (accepted)."""
        self.yaw = yaw
        return ""
