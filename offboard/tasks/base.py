"""What every task takes and returns each control cycle (:class:`TaskInput`, :class:`TaskOutput`), and the reach rule.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from offboard.physics.rotations import Vec3

__all__ = ["Task", "TaskInput", "TaskOutput", "YawHeading"]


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


@dataclass
class _Reach:
    """Tracks when a point has been held within a tolerance for a settling time."""

    tolerance: float = 0.1
    speed: float = 0.2
    settle: float = 1.0
    since: float | None = None
    reached_at: float | None = None

    def update(self, t: float, pos: Sequence[float], vel: Sequence[float], target: Sequence[float]) -> bool:
        if self.reached_at is not None:
            return True
        err = math.dist(pos, target)
        ok = err < self.tolerance and math.sqrt(sum(v * v for v in vel)) < self.speed
        if not ok:
            self.since = None
            return False
        if self.since is None:
            self.since = t
        if t - self.since >= self.settle:
            self.reached_at = t
            return True
        return False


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
