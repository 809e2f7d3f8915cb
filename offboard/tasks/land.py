"""Land: descend at a bounded speed, detect touch-down, ramp the thrust to zero.
"""

from __future__ import annotations

import math

from offboard.physics.params import ParameterError
from offboard.physics.rotations import Vec3
from offboard.tasks.base import TaskInput, TaskOutput, YawHeading
from offboard.tasks.position_loop import PositionLoop

__all__ = ["LandTask"]


# ---------------------------------------------------------------------------------------------------- land
class LandTask(YawHeading):
    """Descend at ``speed`` [m/s] from where it starts, detect touch-down, ramp the thrust to zero.

    Touch-down: the autopilot says landed, or the vertical speed stays below 0.1 m/s for 1 s while the reference
    is at least 0.3 m below the vehicle. No touch-down within ``timeout`` [s, vehicle clock] of the start (None:
    twice the time the descent from the start height above home needs, plus 10 s) → done, "timeout: …" (exit 3).
    """

    name = "land"

    def __init__(self, loop: PositionLoop, home_z: float = 0.0, speed: float = 0.5, yaw: float | None = None,
                 timeout: float | None = None) -> None:
        if not (math.isfinite(speed) and 0.05 <= speed <= 2.0):
            raise ParameterError(f"land speed must be in [0.05, 2] m/s, got {speed}")
        if timeout is not None and not (math.isfinite(timeout) and 1.0 <= timeout <= 3600.0):
            raise ParameterError(f"land timeout must be in [1, 3600] s, got {timeout}")
        self.timeout = timeout
        self.loop = loop
        self.home_z = float(home_z)
        self.speed = float(speed)
        self.yaw = yaw
        self._start: tuple[float, Vec3] | None = None
        self._still_since: float | None = None
        self._touch: tuple[float, float] | None = None  # (time, z_rho at touch-down)

    hover_figures = False

    @property
    def reached_at(self) -> float | None:
        """None: landing ends by itself."""
        return None

    def update(self, inp: TaskInput) -> TaskOutput:
        """One cycle of the land task at vehicle time ``inp.t``."""
        if self._start is None:
            self._start = (inp.t, inp.position)
            if self.yaw is None:
                self.yaw = inp.euler[2]
            if self.timeout is None:
                self.timeout = 2.0 * max(self.home_z - inp.position[2], 0.0) / self.speed + 10.0
        t0, p0 = self._start
        assert self.yaw is not None
        zref = p0[2] + self.speed * (inp.t - t0)
        ref = (p0[0], p0[1], zref)
        vref = (0.0, 0.0, self.speed)
        if self._touch is not None:
            tt, z0 = self._touch
            frac = max(0.0, 1.0 - (inp.t - tt) / 1.0)
            eta = (0.0, 0.0, self.yaw)
            done = frac == 0.0
            return TaskOutput((z0 * frac, 0.0, 0.0, 0.0), eta, "touchdown", inp.position, True, done,
                              "landed" if done else "")
        zr, eta = self.loop.update(inp.t, inp.position, inp.velocity, inp.euler, ref, vref, self.yaw,
                                   (False, False, True))
        still = abs(inp.velocity[2]) < 0.1 and zref - inp.position[2] > 0.3
        if still:
            self._still_since = inp.t if self._still_since is None else self._still_since
        else:
            self._still_since = None
        if inp.landed or (self._still_since is not None and inp.t - self._still_since >= 1.0):
            self._touch = (inp.t, min(zr, self.loop.mass * self.loop.gravity))
        elif self.timeout is not None and inp.t - t0 > self.timeout:
            return TaskOutput((zr, 0.0, 0.0, 0.0), eta, "descend", ref, True, True, (
                f"timeout: no touch-down within {self.timeout:.3g} s (height {self.home_z - inp.position[2]:.2f} m "
                f"above home, vertical speed {inp.velocity[2]:+.2f} m/s; touch-down needs the autopilot's landed "
                "state or < 0.1 m/s for 1 s)"))
        return TaskOutput((zr, 0.0, 0.0, 0.0), eta, "descend", ref, True)
