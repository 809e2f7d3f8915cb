"""η* steps from a settled hover, for checking the desired rotational body.

A step response says how the desired body N η̈ + K̄_R η̇ + K_P (η − η*) = 0 behaves only if the body is at rest on
η* when the step comes: the hover's last attitude (its position loop tilts the body; on a GPS-aided estimate by
0.05–0.08 rad) decays on the desired body's own time scale, which for N = 3 I is seconds. :class:`StepSettle`
waits for that rest before the first step.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

from offboard.physics.params import ParameterError
from offboard.physics.rotations import Vec3, wrap_angle
from offboard.tasks.base import TaskInput, TaskOutput
from offboard.tasks.hover import HoverTask

__all__ = ["StepSettle", "StepTask"]


@dataclass(frozen=True)
class StepSettle:
    """When the body counts as at rest on the hover attitude, before the first step (``[step_settle]``).

    After the hover point is reached, η* becomes the level hover attitude (φ* = θ* = 0, the hover's ψ*) with only
    the altitude held, and the steps' clock starts once, on every axis, the low-passed error |η − η*| is below
    ``tolerance`` and the low-passed body rate |ω| below ``rate`` for ``hold`` seconds without a break. Not at
    rest within ``timeout`` seconds of vehicle time: the task ends, "abort: step: not at rest …" (exit code 3),
    naming the axis and the figures. The errors and rates are low-passed *signed* (a gyro's white noise averages
    out, a slow swing does not).

    Parameters
    ----------
    wait : bool
        Wait for rest before the steps (config/tasks/step.toml: true). False: the steps count from the hover point
        (the rule flown before; the default of a task file without ``[step_settle]``, e.g. the golden recordings').
    tolerance : float
        Largest low-passed |η − η*| [rad] per axis, in (0, 0.2].
    rate : float
        Largest low-passed |ω| [rad/s] per axis (body FRD), in (0, 1].
    filter_time : float
        Time constant [s] of the low-pass, in [0, 2] (0: raw samples).
    hold : float
        Time [s] both must hold, in [0, 10].
    timeout : float
        Longest wait [s, vehicle clock] from the hover point, in [1, 600].
    """

    wait: bool = False
    tolerance: float = 0.005
    rate: float = 0.02
    filter_time: float = 0.3
    hold: float = 0.5
    timeout: float = 20.0

    def __post_init__(self) -> None:
        if not isinstance(self.wait, bool):
            raise ParameterError(f"step_settle wait must be true or false, got {self.wait!r}")
        for name, lo, hi, open_lo in (("tolerance", 0.0, 0.2, True), ("rate", 0.0, 1.0, True),
                                      ("filter_time", 0.0, 2.0, False), ("hold", 0.0, 10.0, False),
                                      ("timeout", 1.0, 600.0, False)):
            v = getattr(self, name)
            ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            if not ok or v > hi or v < lo or (open_lo and v <= lo):
                raise ParameterError(f"step_settle {name} must be a number in {'(' if open_lo else '['}{lo:g}, "
                                     f"{hi:g}], got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.timeout <= self.hold:
            raise ParameterError(f"step_settle timeout ({self.timeout:g} s) must exceed hold ({self.hold:g} s)")


class _Rest:
    """The rest rule of :class:`StepSettle`: signed low-passes of η − η* and ω, and how long they held."""

    def __init__(self, p: StepSettle) -> None:
        self.p = p
        self.err: list[float] | None = None
        self.rate: list[float] = [0.0, 0.0, 0.0]
        self.t: float | None = None
        self.since: float | None = None

    def update(self, t: float, err: Vec3, rates: Vec3 | None) -> bool:
        """Whether the body has been at rest for ``hold`` seconds at vehicle time ``t`` [s] (never without rates)."""
        w = rates if rates is not None else (0.0, 0.0, 0.0)
        if self.err is None or self.t is None:
            self.err, self.rate = list(err), list(w)
        else:
            tau = self.p.filter_time
            a = 1.0 if tau <= 0.0 else 1.0 - math.exp(-min(max(t - self.t, 0.0), 1.0) / tau)
            for i in range(3):
                self.err[i] += a * (err[i] - self.err[i])
                self.rate[i] += a * (w[i] - self.rate[i])
        self.t = t
        ok = (rates is not None and all(abs(e) < self.p.tolerance for e in self.err)
              and all(abs(r) < self.p.rate for r in self.rate))
        if not ok:
            self.since = None
            return False
        if self.since is None:
            self.since = t
        return t - self.since >= self.p.hold

    def why_not(self) -> str:
        """The axis farthest from rest and its figures, for the abort's reason."""
        assert self.err is not None
        names = ("roll", "pitch", "yaw")
        err = self.err
        i = max(range(3), key=lambda k: max(abs(err[k]) / self.p.tolerance, abs(self.rate[k]) / self.p.rate))
        return (f"{names[i]}: low-passed |eta - eta*| {abs(self.err[i]):.4f} rad (limit {self.p.tolerance:g}), "
                f"|rate| {abs(self.rate[i]):.4f} rad/s (limit {self.p.rate:g})")


# ---------------------------------------------------------------------------------------------------- steps
class StepTask:
    """Attitude steps of η* while holding altitude: the desired body's step response, measured in flight.

    First the hover task reaches its point; then η* becomes the level hover attitude (0, 0, ψ*) and, with
    ``settle.wait``, the task waits in phase ``step_settle`` until the body is at rest on it (:class:`StepSettle`;
    not at rest within its timeout: done, "abort: step: not at rest …"). The steps' clock starts then (phase
    ``step``): at ``t_i`` seconds η* becomes the hover attitude plus ``offset_i`` (roll, pitch, yaw [rad]).
    Meanwhile only the altitude is held (z_ρ from the vertical PID, divided by cos φ cos θ); horizontally the
    vehicle drifts with its tilt. After ``hold`` seconds past the last step it hovers again and ends ("complete").

    Parameters
    ----------
    hover : HoverTask
        Take-off / hover part (its position loop is reused for the altitude).
    steps : sequence of (t [s], (Δφ, Δθ, Δψ) [rad])
        Times after the steps' clock starts (the hover point, or the rest after it) and attitude offsets,
        increasing in time.
    hold : float
        Seconds after the last step before returning to hover.
    settle : StepSettle or None
        The rest rule before the steps; None: ``StepSettle()`` (no wait).
    """

    name = "step"

    def __init__(self, hover: HoverTask, steps: Sequence[tuple[float, Sequence[float]]], hold: float = 3.0,
                 settle: StepSettle | None = None) -> None:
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
        self.settle = settle or StepSettle()
        self._rest = _Rest(self.settle)
        self.base: Vec3 | None = None
        self.t_reached: float | None = None  # vehicle time [s] the hover point was reached
        self.t0: float | None = None  # vehicle time [s] the steps' clock started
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
        if self.t_reached is None:
            out = self.hover.update(inp)
            if not out.hover_reached:
                return replace(out, hover_reached=False)
            assert self.hover.target is not None and self.hover.yaw is not None
            self.t_reached = inp.t
            self.base = (0.0, 0.0, self.hover.yaw)
            self.alt_target = self.hover.target[2]
            if not self.settle.wait:
                self.t0 = inp.t
        assert self.base is not None
        if self.t0 is None:
            return self._settle(inp)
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
        return self._hold_altitude(inp, eta, "step")

    def _settle(self, inp: TaskInput) -> TaskOutput:
        """Phase ``step_settle``: η* the level hover attitude until the body rests on it; the steps' clock then."""
        assert self.base is not None and self.t_reached is not None
        eta = self.base
        self.current = eta
        err = tuple(wrap_angle(inp.euler[i] - eta[i]) for i in range(3))
        if self._rest.update(inp.t, err, inp.rates):  # type: ignore[arg-type]
            self.t0 = inp.t
            return self._hold_altitude(inp, eta, "step")
        out = self._hold_altitude(inp, eta, "step_settle")
        if inp.t - self.t_reached > self.settle.timeout:
            return replace(out, done=True, reason=f"abort: step: not at rest on the hover attitude within "
                                                  f"{self.settle.timeout:g} s ({self._rest.why_not()})")
        return out

    def _hold_altitude(self, inp: TaskInput, eta: Vec3, phase: str) -> TaskOutput:
        """η* = ``eta`` [rad] with the altitude held (z_ρ [N] from the vertical loop, divided by cos φ cos θ)."""
        ref = (inp.position[0], inp.position[1], self.alt_target)
        self.loop.update(inp.t, inp.position, inp.velocity, inp.euler, ref, (0.0, 0.0, 0.0), eta[2],
                         (True, True, False))
        # only the altitude is held: the thrust whose vertical part is the loop's vertical force
        c = math.cos(inp.euler[0]) * math.cos(inp.euler[1])
        zr = min(max(-self.loop.last_force[2] / max(c, 0.5), 0.0), self.loop.max_thrust)
        return TaskOutput((zr, 0.0, 0.0, 0.0), eta, phase, ref, False)
