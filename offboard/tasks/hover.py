"""Hover: hold a point (world NED); from the ground, first climb to the requested altitude.
"""

from __future__ import annotations

import math

from offboard.physics.params import ParameterError
from offboard.physics.rotations import Vec3
from offboard.tasks.base import ReachParams, TaskInput, TaskOutput, YawHeading, _Reach
from offboard.tasks.position_loop import PositionLoop, _ramp

__all__ = ["HoverTask"]


# ---------------------------------------------------------------------------------------------------- hover
class HoverTask(YawHeading):
    """Hold a position; first take off to ``altitude`` when started on the ground.

    Parameters
    ----------
    loop : PositionLoop
    home_z : float
        NED z [m] of home (ground level).
    altitude : float
        Hover height [m] above home when taking off, or when no ``target`` is given and the vehicle is on the
        ground.
    target : Vec3 or None
        Position to hold [m] NED; None: the position at the first update (at ``altitude`` if on the ground).
    yaw : float or None
        ψ* [rad]; None: the heading at the first update.
    duration : float or None
        Seconds of vehicle time to hold after the hover point is reached, then ``done`` ("complete").
    climb_speed : float
        Speed [m/s] of the reference towards the hover point.
    on_ground_height : float
        The vehicle counts as on the ground when less than this [m] above home (or the autopilot says landed).
    reach : ReachParams or None
        When the hover point counts as reached and how long that may take (None: the defaults); not reached
        within ``reach.timeout`` of the first update → done, "timeout: …" (exit code 3).
    """

    name = "hover"

    def __init__(
        self, loop: PositionLoop, home_z: float = 0.0, altitude: float = 2.0, target: Vec3 | None = None,
        yaw: float | None = None, duration: float | None = None, climb_speed: float = 1.0,
        on_ground_height: float = 0.3, reach: ReachParams | None = None,
    ) -> None:
        if not (math.isfinite(altitude) and 0.3 <= altitude <= 100.0):
            raise ParameterError(f"--altitude must be between 0.3 and 100 m, got {altitude}")
        if duration is not None and not (math.isfinite(duration) and duration >= 0.0):
            raise ParameterError(f"--duration must be >= 0 s, got {duration}")
        self.loop = loop
        self.home_z = float(home_z)
        self.altitude = float(altitude)
        self.target = target
        self.yaw = yaw
        self.duration = duration
        self.climb_speed = float(climb_speed)
        self.on_ground_height = float(on_ground_height)
        self.reach = _Reach(reach)
        self._start: tuple[float, Vec3] | None = None
        self.took_off = False
        self.airborne = False

    hover_figures = True  # the run's hover error is measured while this task holds its point

    @property
    def reached_at(self) -> float | None:
        """Vehicle time [s] the hover point was first reached (``--duration`` counts from it), or None."""
        return self.reach.reached_at

    def _begin(self, inp: TaskInput) -> None:
        on_ground = bool(inp.landed) or (self.home_z - inp.position[2]) < self.on_ground_height
        self.took_off = on_ground
        self.airborne = not on_ground
        if self.target is None:
            z = self.home_z - self.altitude if on_ground else inp.position[2]
            self.target = (inp.position[0], inp.position[1], z)
        if self.yaw is None:
            self.yaw = inp.euler[2]
        self._start = (inp.t, inp.position)

    def update(self, inp: TaskInput) -> TaskOutput:
        """One cycle of the hover task at vehicle time ``inp.t``."""
        if self._start is None:
            self._begin(inp)
        assert self._start is not None and self.target is not None and self.yaw is not None
        t0, p0 = self._start
        ref, vref = _ramp(p0, self.target, self.climb_speed, inp.t - t0)
        if not self.airborne and (self.home_z - inp.position[2]) > self.on_ground_height and not inp.landed:
            self.airborne = True
        freeze = (not self.airborne,) * 3
        zr, eta = self.loop.update(inp.t, inp.position, inp.velocity, inp.euler, ref, vref, self.yaw, freeze)
        reached = self.reach.update(inp.t, inp.position, inp.velocity, self.target)
        done = (
            reached and self.duration is not None and self.reach.reached_at is not None
            and inp.t - self.reach.reached_at >= self.duration
        )
        phase = "takeoff" if not reached and self.took_off else ("hold" if reached else "goto")
        if not reached and inp.t - t0 > self.reach.p.timeout:
            return TaskOutput((zr, 0.0, 0.0, 0.0), eta, phase, ref, False, True, self.timeout_reason(inp.t - t0))
        return TaskOutput((zr, 0.0, 0.0, 0.0), eta, phase, ref, reached, done, "complete" if done else "")

    def timeout_reason(self, elapsed: float) -> str:
        """The reason of a reach timeout after ``elapsed`` [s]: what the reach rule has not met."""
        assert self.target is not None
        where = "take-off" if self.took_off else "goto"
        return (f"timeout: the hover point {tuple(round(x, 2) for x in self.target)} was not reached within "
                f"{self.reach.p.timeout:g} s ({where}, {elapsed:.1f} s): {self.reach.why_not()}")
