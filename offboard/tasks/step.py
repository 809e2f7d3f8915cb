"""η* steps from a settled hover, for checking the desired rotational body.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import replace

from offboard.physics.params import ParameterError
from offboard.physics.rotations import Vec3, wrap_angle
from offboard.tasks.base import TaskInput, TaskOutput
from offboard.tasks.hover import HoverTask

__all__ = ["StepTask"]


# ---------------------------------------------------------------------------------------------------- steps
class StepTask:
    """Attitude steps of η* while holding altitude: the desired body's step response, measured in flight.

    First the hover task reaches its point; then, at ``t_i`` seconds after that, η* becomes the hover attitude
    plus ``offset_i`` (roll, pitch, yaw [rad]). Meanwhile only the altitude is held (z_ρ from the vertical PID,
    divided by cos φ cos θ); horizontally the vehicle drifts with its tilt. After ``hold`` seconds past the last
    step it hovers again and ends ("complete").

    Parameters
    ----------
    hover : HoverTask
        Take-off / hover part (its position loop is reused for the altitude).
    steps : sequence of (t [s], (Δφ, Δθ, Δψ) [rad])
        Times after the hover point and attitude offsets, increasing in time.
    hold : float
        Seconds after the last step before returning to hover.
    """

    name = "step"

    def __init__(self, hover: HoverTask, steps: Sequence[tuple[float, Sequence[float]]], hold: float = 3.0) -> None:
        ts = [float(t) for t, _ in steps]
        if not steps or any(b <= a for a, b in itertools.pairwise(ts)) or ts[0] < 0.0:
            raise ParameterError(f"step task: steps must be (t, offset) with increasing t >= 0, got {steps!r}")
        for _, off in steps:
            o = tuple(float(x) for x in off)
            if len(o) != 3 or not all(math.isfinite(x) for x in o) or abs(o[0]) > 0.5 or abs(o[1]) > 0.5:
                raise ParameterError(
                    f"step task: offsets must be 3 finite angles with |roll|, |pitch| <= 0.5 rad; got {off!r}")
        self.hover = hover
        self.loop = hover.loop
        self.steps = [(float(t), tuple(float(x) for x in o)) for t, o in steps]
        self.hold = float(hold)
        self.base: Vec3 | None = None
        self.t0: float | None = None
        self.alt_target = 0.0
        self.current: Vec3 = (0.0, 0.0, 0.0)

    hover_figures = False

    @property
    def heading(self) -> float | None:
        """ψ* [rad] the steps are taken around."""
        return self.base[2] if self.base is not None else self.hover.yaw

    def set_heading(self, yaw: float) -> str:
        """Turn to heading ``yaw`` [rad] (the hover part and the steps' base); "" (accepted)."""
        self.hover.yaw = yaw
        if self.base is not None:
            self.base = (self.base[0], self.base[1], yaw)
        return ""

    @property
    def reached_at(self) -> float | None:
        """None: the step task ends by itself (``--duration`` does not apply)."""
        return None

    def update(self, inp: TaskInput) -> TaskOutput:
        """One cycle at vehicle time ``inp.t``."""
        if self.t0 is None:
            out = self.hover.update(inp)
            if not out.hover_reached:
                return replace(out, hover_reached=False)
            assert self.hover.target is not None and self.hover.yaw is not None
            self.t0 = inp.t
            self.base = (0.0, 0.0, self.hover.yaw)
            self.alt_target = self.hover.target[2]
        assert self.base is not None
        el = inp.t - self.t0
        end = self.steps[-1][0] + self.hold
        if el >= end:
            self.hover.target = (inp.position[0], inp.position[1], self.alt_target)
            self.hover._start = (inp.t, inp.position)
            out = self.hover.update(inp)
            done = el >= end + 3.0
            return replace(out, phase="hover", hover_reached=False, done=done, reason="complete" if done else "")
        off = (0.0, 0.0, 0.0)
        for t, o in self.steps:
            if el >= t:
                off = o  # type: ignore[assignment]
        eta = (self.base[0] + off[0], self.base[1] + off[1], wrap_angle(self.base[2] + off[2]))
        self.current = eta
        ref = (inp.position[0], inp.position[1], self.alt_target)
        self.loop.update(inp.t, inp.position, inp.velocity, inp.euler, ref, (0.0, 0.0, 0.0), eta[2],
                         (True, True, False))
        # only the altitude is held: the thrust whose vertical part is the loop's vertical force
        c = math.cos(inp.euler[0]) * math.cos(inp.euler[1])
        zr = min(max(-self.loop.last_force[2] / max(c, 0.5), 0.0), self.loop.max_thrust)
        return TaskOutput((zr, 0.0, 0.0, 0.0), eta, "step", ref, False)
