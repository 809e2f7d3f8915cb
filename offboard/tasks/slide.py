"""The paper's Sec. V task: approach the ceiling, make contact with the tool tip, push and slide in +x.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

from offboard.physics.params import ParameterError
from offboard.physics.rotations import Vec3, rotation_matrix
from offboard.tasks.base import TaskInput, TaskOutput
from offboard.tasks.hover import HoverTask
from offboard.tasks.position_loop import PositionLoop

__all__ = ["SlideParams", "SlideTask", "tip_position"]


# ---------------------------------------------------------------------------------------------------- slide
@dataclass(frozen=True)
class SlideParams:
    """Parameters of the slide task (``config/tasks/slide.toml``).

    Parameters
    ----------
    ceiling_height : float
        Height [m] of the ceiling above home (the emulator's ceiling world uses the same value).
    tool_offset : Vec3
        d [m], the tool tip relative to the CoG, body FRD (paper: (0.2, 0, −0.2)).
    approach_gap : float
        Gap [m] between tip and ceiling at the point where the approach starts.
    approach_speed : float
        Upward speed [m/s] of the approach.
    contact_force : float
        Normal force [N] above which the sensor reports contact.
    abort_distance : float
        Abort when the tip is this far [m] past the expected ceiling without contact.
    push_thrust : float
        z_ρ during contact, in units of m g (paper: 2).
    slide_speed : float
        Slide speed [m/s] in +x, 0 < v ≤ max_slide_speed.
    slide_length : float
        Slide distance [m] in +x.
    max_slide_speed : float
        Upper bound [m/s] allowed for slide_speed (default 0.5).
    contact_loss_timeout : float
        Abort when contact is lost for longer than this [s].
    settle_time : float
        Time [s] pushing at rest before the slide starts.
    max_pitch : float
        Bound [rad] of |θ*| from the speed loop.
    speed_gain, speed_integral : float
        Speed loop gains [1/s], [1/s²].
    pitch_integral : float
        Gain [1/s] of the integral that shifts η*_θ until the body's pitch matches the speed loop's demand
        (removes the steady tilt the contact torque gives the compliant body).
    """

    ceiling_height: float = 1.5
    tool_offset: Vec3 = (0.2, 0.0, -0.2)
    approach_gap: float = 0.25
    approach_speed: float = 0.15
    contact_force: float = 0.5
    abort_distance: float = 0.15
    push_thrust: float = 1.3
    slide_speed: float = 0.2
    slide_length: float = 1.0
    max_slide_speed: float = 0.5
    contact_loss_timeout: float = 0.5
    settle_time: float = 1.0
    max_pitch: float = 0.3
    speed_gain: float = 0.6
    speed_integral: float = 0.2
    pitch_integral: float = 0.5

    def __post_init__(self) -> None:
        def chk(name: str, lo: float, hi: float) -> None:
            v = getattr(self, name)
            try:
                f = float(v)
            except (TypeError, ValueError):
                raise ParameterError(f"slide task {name} must be a number, got {v!r}") from None
            if not (math.isfinite(f) and lo <= f <= hi):
                raise ParameterError(f"slide task {name} must be in [{lo:g}, {hi:g}], got {v!r}")
            object.__setattr__(self, name, f)

        chk("ceiling_height", 0.5, 50.0)
        chk("approach_gap", 0.05, 2.0)
        chk("approach_speed", 0.01, 0.5)
        chk("contact_force", 0.01, 50.0)
        chk("abort_distance", 0.01, 1.0)
        chk("push_thrust", 1.01, 3.0)
        chk("max_slide_speed", 0.01, 2.0)
        chk("slide_speed", 0.01, self.max_slide_speed)
        chk("slide_length", 0.0, 100.0)
        chk("contact_loss_timeout", 0.05, 5.0)
        chk("settle_time", 0.0, 10.0)
        chk("max_pitch", 0.01, 0.6)
        chk("speed_gain", 0.0, 20.0)
        chk("speed_integral", 0.0, 20.0)
        chk("pitch_integral", 0.0, 50.0)
        d = tuple(float(x) for x in self.tool_offset)
        if len(d) != 3 or not all(math.isfinite(x) for x in d):
            raise ParameterError(f"slide task tool_offset must be 3 finite numbers [m], got {self.tool_offset!r}")
        if d[2] >= 0.0:
            raise ParameterError(f"slide task tool_offset z must be < 0 (tip above the CoG, body FRD), got {d[2]}")
        object.__setattr__(self, "tool_offset", d)


def tip_position(position: Sequence[float], euler: Sequence[float], offset: Sequence[float]) -> Vec3:
    """Tool-tip position [m] NED: x + R(η) d."""
    R = rotation_matrix(euler)
    d = offset
    return tuple(position[i] + R[i][0] * d[0] + R[i][1] * d[1] + R[i][2] * d[2] for i in range(3))  # type: ignore[return-value]


class SlideTask:
    """Paper Sec. V: contact the ceiling with the tool tip, push and slide in +x, bounded (see module docstring).

    ``drag`` [N s/m] is the vehicle's known linear drag along x (vehicle file), used as speed feed-forward.

    Phases: ``takeoff``/``goto`` (hover task to the approach point) → ``approach`` → ``push`` → ``slide`` →
    ``stop`` → ``release`` → done ("complete"); or done with "abort: …".
    """

    name = "slide"

    def __init__(
        self, loop: PositionLoop, params: SlideParams, home_z: float = 0.0, yaw: float | None = None,
        duration: float | None = None, drag: float = 0.0,
    ) -> None:
        if not (math.isfinite(drag) and drag >= 0.0):
            raise ParameterError(f"slide task drag feed-forward must be >= 0 N s/m, got {drag}")
        self.drag = float(drag)
        self.loop = loop
        self.p = params
        self.home_z = float(home_z)
        self.ceiling_z = self.home_z - params.ceiling_height
        self.yaw = yaw
        self.duration = duration
        self.phase = "start"
        self.hover: HoverTask | None = None
        self._t_phase = 0.0
        self._x_start = 0.0
        self._y_hold = 0.0
        self._approach_from: Vec3 = (0.0, 0.0, 0.0)
        self._v_int = 0.0
        self._pitch_int = 0.0
        self._last_contact: float | None = None
        self._t_prev: float | None = None
        self._stall_since: float | None = None
        self.max_slide_speed_seen = 0.0
        self.contact_time = 0.0
        self.max_contact_force = 0.0
        self.slid = 0.0

    hover_figures = False

    @property
    def heading(self) -> float | None:
        """ψ* [rad] the slide keeps."""
        return self.yaw

    def set_heading(self, yaw: float) -> str:
        """Refused: the tool slides along +x, so the heading is fixed."""
        return "IDA_ATT_Y refused: the slide task keeps its heading (the tool slides along +x)"

    @property
    def reached_at(self) -> float | None:
        """While climbing to the start point: when its hover point was reached; None otherwise."""
        return self.hover.reach.reached_at if self.hover is not None and self.phase == "goto" else None

    @property
    def approach_z(self) -> float:
        """NED z [m] of the CoG with the tip ``approach_gap`` below the ceiling (level attitude)."""
        return self.ceiling_z + self.p.approach_gap - self.p.tool_offset[2]

    def _set(self, phase: str, t: float) -> None:
        self.phase = phase
        self._t_phase = t

    def _contact(self, inp: TaskInput, tip: Vec3) -> bool:
        if inp.contact_force is not None:
            return inp.contact_force >= self.p.contact_force
        # No sensor: the tip has stopped at the expected ceiling while pushing up.
        near = tip[2] <= self.ceiling_z + 0.03
        if near and abs(inp.velocity[2]) < 0.05:
            if self._stall_since is None:
                self._stall_since = inp.t
            return inp.t - self._stall_since >= 0.2
        self._stall_since = None
        return False

    def _out(self, z_rho: float, eta: Vec3, target: Vec3, contact: bool, done: bool = False,
             reason: str = "") -> TaskOutput:
        return TaskOutput((z_rho, 0.0, 0.0, 0.0), eta, self.phase, target, self.phase != "start", done, reason,
                          contact)

    def update(self, inp: TaskInput) -> TaskOutput:
        """One cycle of the slide task at vehicle time ``inp.t``."""
        p = self.p
        dt = 0.0 if self._t_prev is None else max(0.0, min(inp.t - self._t_prev, 0.1))
        self._t_prev = inp.t
        if self.yaw is None:
            self.yaw = inp.euler[2]
        tip = tip_position(inp.position, inp.euler, p.tool_offset)
        contact = self._contact(inp, tip)
        if contact:
            self._last_contact = inp.t
            self.contact_time += dt
        if inp.contact_force is not None:
            self.max_contact_force = max(self.max_contact_force, inp.contact_force)

        if self.phase == "start":
            target = (inp.position[0], inp.position[1], self.approach_z)
            self.hover = HoverTask(self.loop, self.home_z, p.ceiling_height, target, self.yaw)
            self._set("goto", inp.t)
        if self.phase == "goto":
            assert self.hover is not None
            out = self.hover.update(inp)
            if out.hover_reached:
                self._approach_from = out.target
                self._set("approach", inp.t)
            else:
                return replace(out, phase="goto", hover_reached=False, in_contact=contact)
        if self.phase == "approach":
            if contact:
                self._x_start = inp.position[0]
                self._y_hold = self._approach_from[1]
                self._v_int = 0.0
                self._pitch_int = 0.0
                self._set("push", inp.t)
            elif tip[2] < self.ceiling_z - p.abort_distance:
                return self._abort(inp, f"abort: no contact within {p.abort_distance:g} m past the expected ceiling "
                                   f"at {p.ceiling_height:g} m above home")
            else:
                x0, y0, z0 = self._approach_from
                ref = (x0, y0, z0 - p.approach_speed * (inp.t - self._t_phase))
                zr, eta = self.loop.update(inp.t, inp.position, inp.velocity, inp.euler, ref,
                                           (0.0, 0.0, -p.approach_speed), self.yaw, (False, False, True))
                return self._out(zr, eta, ref, contact)
        if self.phase in ("push", "slide", "stop"):
            if not contact and self._last_contact is not None and inp.t - self._last_contact > p.contact_loss_timeout:
                return self._abort(inp, f"abort: contact lost for more than {p.contact_loss_timeout:g} s")
            self.slid = inp.position[0] - self._x_start
            if self.phase == "push" and inp.t - self._t_phase >= p.settle_time:
                self._set("slide", inp.t)
            if self.phase == "slide":
                self.max_slide_speed_seen = max(self.max_slide_speed_seen, inp.velocity[0])
                if inp.velocity[0] > p.max_slide_speed:
                    return self._abort(inp, f"abort: slide speed {inp.velocity[0]:.2f} m/s above the bound "
                                       f"{p.max_slide_speed:g} m/s")
                if self.slid >= p.slide_length - 0.5 * max(inp.velocity[0], 0.0):  # ~0.5 s to stop
                    self._set("stop", inp.t)
            if self.phase == "stop" and inp.t - self._t_phase >= 1.5:
                self._set("release", inp.t)
                self._approach_from = (inp.position[0], self._y_hold, self.approach_z)
                self.loop.reset()
            else:
                v_ref = p.slide_speed if self.phase == "slide" else 0.0
                return self._push(inp, v_ref, dt, contact)
        if self.phase == "release":
            ref = self._approach_from
            zr, eta = self.loop.update(inp.t, inp.position, inp.velocity, inp.euler, ref, (0.0, 0.0, 0.0), self.yaw)
            held = math.dist(inp.position, ref) < 0.1 and math.sqrt(sum(v * v for v in inp.velocity)) < 0.2
            if held and inp.t - self._t_phase > 1.0:
                return self._out(zr, eta, ref, contact, True, "complete")
            return self._out(zr, eta, ref, contact)
        if self.phase == "hold":
            ref = self._approach_from
            zr, eta = self.loop.update(inp.t, inp.position, inp.velocity, inp.euler, ref, (0.0, 0.0, 0.0), self.yaw)
            return self._out(zr, eta, ref, contact, True, self._reason)
        raise AssertionError(self.phase)

    def _push(self, inp: TaskInput, v_ref: float, dt: float, contact: bool) -> TaskOutput:
        """Constant push thrust; θ* from a PI on the x speed; φ* from a PD on y."""
        p = self.p
        m, g = self.loop.mass, self.loop.gravity
        rho = p.push_thrust * m * g
        ev = v_ref - inp.velocity[0]
        if p.speed_integral > 0.0:
            lim = 0.5 * g / p.speed_integral
            self._v_int = min(max(self._v_int + ev * dt, -lim), lim)
        # feed-forward: the vehicle's known aerodynamic drag at the reference speed (friction is left to the PI)
        ax = p.speed_gain * ev + p.speed_integral * self._v_int + self.drag * v_ref / m
        gl = self.loop.gains
        ay = gl.kp_xy * (self._y_hold - inp.position[1]) - gl.kd_xy * inp.velocity[1]
        # the horizontal force is the thrust's horizontal part: ρ sin(tilt)
        sx = max(-1.0, min(1.0, m * ax / rho))
        sy = max(-1.0, min(1.0, m * ay / rho))
        theta_cmd = max(-p.max_pitch, min(p.max_pitch, -math.asin(sx)))
        # The contact torque tilts the compliant body away from η* (K_P⁻¹ τ_e at rest): an integral on the
        # pitch error moves η*_θ until the body's pitch is the one the speed loop asked for.
        lim = 0.5 * p.max_pitch
        self._pitch_int = min(max(self._pitch_int + p.pitch_integral * (theta_cmd - inp.euler[1]) * dt, -lim), lim)
        theta = max(-p.max_pitch, min(p.max_pitch, theta_cmd + self._pitch_int))
        phi = max(-p.max_pitch, min(p.max_pitch, math.asin(sy)))
        assert self.yaw is not None
        target = (self._x_start + (self.slid if self.phase != "slide" else inp.position[0] - self._x_start),
                  self._y_hold, inp.position[2])
        return self._out(rho, (phi, theta, self.yaw), target, contact)

    def _abort(self, inp: TaskInput, reason: str) -> TaskOutput:
        self._reason = reason
        self._set("hold", inp.t)
        self._approach_from = (inp.position[0], inp.position[1], self.approach_z)
        self.loop.reset()
        ref = self._approach_from
        assert self.yaw is not None
        zr, eta = self.loop.update(inp.t, inp.position, inp.velocity, inp.euler, ref, (0.0, 0.0, 0.0), self.yaw)
        return self._out(zr, eta, ref, False, True, reason)
