"""Outer loops that drive the reshaped quadrotor through the controller's high-level input z and its η*.

The IDA-PBC law cannot shape a translational potential (notes.md): in closed loop

    ẍ = g e₃ − (k̄_T / m_d) P ẋ + G₁ z_ρ / m        (P = G₁G₁ᵀ, G₁ = −R e₃; with f_e compensated or zero)
    N η̈ = −K_P (η − η*) − K̄_R η̇ + τ_e + N z_τ

so position is held by choosing the thrust part z_ρ [N] and the desired attitude η* [rad] of the potential (42).
:class:`PositionLoop` is a PID on position (world NED) with anti-windup that returns the world force
``F = m (a_des − g e₃)``; η* turns the body's thrust axis −z_b along F at the wanted yaw, and
``z_ρ = F · G₁ + (m k̄_T / m_d) G₁ · v_ref`` (the second term cancels the desired body's thrust-axis damping only
on the *commanded* velocity, so the body stays damped with respect to the reference). The integral removes the
altitude offset a few per cent of thrust-model error would leave.

Tasks (all take the vehicle time as an argument; none touches a clock or a socket):

* :class:`HoverTask` — hold the current or a given position; started on the ground it first climbs to the
  requested altitude along a bounded-speed reference.
* :class:`SlideTask` — paper Sec. V: climb below the ceiling, approach it slowly until the tool tip touches (force
  sensor, or the tip stopping at the expected ceiling), push with a constant z_ρ and slide in +x at a bounded speed
  (the pitch η*_θ comes from a speed loop) for a bounded length, then release and hold below the ceiling. Aborts
  (``done`` with a reason) when no contact is made within ``abort_distance`` past the expected ceiling or when the
  contact is lost for longer than ``contact_loss_timeout``.
* :class:`LandTask` — descend at a bounded speed, detect touch-down, ramp the thrust to zero.

Frames: positions/velocities world NED [m, m/s] in the autopilot's local frame; heights "above home" are positive
up (so the NED z of a ceiling at height h is ``home_z − h``); η ZYX [rad].
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

from offboard.physics.params import ParameterError
from offboard.physics.rotations import Vec3, rotation_matrix, wrap_angle

__all__ = [
    "HoverTask",
    "LandTask",
    "PositionGains",
    "PositionLoop",
    "SlideParams",
    "SlideTask",
    "StepTask",
    "TaskInput",
    "TaskOutput",
    "attitude_for_force",
    "tip_position",
]


# ---------------------------------------------------------------------------------------------------- I/O types
@dataclass(frozen=True)
class TaskInput:
    """What an outer loop sees at one control cycle.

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


# ---------------------------------------------------------------------------------------------------- helpers
def attitude_for_force(force: Sequence[float], yaw: float, max_tilt: float) -> tuple[Vec3, float]:
    """η* = (φ*, θ*, ψ*) that points the thrust axis −z_b along a world force, tilt-limited.

    Parameters
    ----------
    force : 3 floats
        Desired thrust force [N], world NED (upwards is −z).
    yaw : float
        ψ* [rad].
    max_tilt : float
        Largest angle [rad] between −z_b and the world's up axis.

    Returns
    -------
    (η*, tilt)
        ZYX Euler angles [rad] and the tilt [rad] actually used (≤ max_tilt).
    """
    fx, fy, fz = (float(v) for v in force)
    up = -fz
    horiz = math.hypot(fx, fy)
    if up <= 1e-6:  # asking for a force that does not point up: stay level rather than flip
        up, fx, fy, horiz = 1.0, 0.0, 0.0, 0.0
    tilt = math.atan2(horiz, up)
    if tilt > max_tilt:
        s = math.tan(max_tilt) * up / horiz
        fx, fy, tilt = fx * s, fy * s, max_tilt
    # body z axis b3 = −F/|F| expressed in the yaw frame: (sθ cφ, −sφ, cθ cφ)
    c, s_ = math.cos(yaw), math.sin(yaw)
    bx = -(c * fx + s_ * fy)
    by = -(-s_ * fx + c * fy)
    bz = up
    n = math.sqrt(bx * bx + by * by + bz * bz)
    bx, by, bz = bx / n, by / n, bz / n
    phi = math.asin(max(-1.0, min(1.0, -by)))
    theta = math.atan2(bx, bz)
    return (phi, theta, wrap_angle(yaw)), tilt


def _thrust_axis(euler: Sequence[float]) -> Vec3:
    """G₁ = −R(η) e₃: the direction of the thrust in world NED."""
    R = rotation_matrix(euler)
    return (-R[0][2], -R[1][2], -R[2][2])


# ---------------------------------------------------------------------------------------------------- position loop
@dataclass(frozen=True)
class PositionGains:
    """Gains and limits of :class:`PositionLoop` (per world axis x/y and z).

    Parameters
    ----------
    kp_xy, kd_xy, ki_xy : float
        Horizontal stiffness [1/s²], damping [1/s], integral [1/s³] (acceleration per metre of error).
    kp_z, kd_z, ki_z : float
        Vertical gains, same units. ``kd_z`` is the total vertical damping: the desired body's own thrust-axis
        damping k̄_T/m_d is subtracted from it (not below 0), so the vertical response does not depend on k̄_T.
    integral_limit : float
        Largest acceleration [m/s²] the integral may contribute per axis (anti-windup).
    max_tilt : float
        Largest tilt [rad] of the thrust axis.
    max_accel : float
        Largest commanded acceleration [m/s²] per axis before the tilt limit.
    """

    kp_xy: float = 2.2
    kd_xy: float = 2.6
    ki_xy: float = 0.6
    kp_z: float = 6.5
    kd_z: float = 4.5
    ki_z: float = 3.0
    integral_limit: float = 2.5
    max_tilt: float = 0.45
    max_accel: float = 5.0

    def __post_init__(self) -> None:
        for name in ("kp_xy", "kd_xy", "ki_xy", "kp_z", "kd_z", "ki_z", "integral_limit", "max_tilt", "max_accel"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v < 0.0:
                raise ParameterError(f"position loop {name} must be finite and >= 0, got {getattr(self, name)!r}")
        if not 0.0 < self.max_tilt < 1.2:
            raise ParameterError(f"max_tilt must be in (0, 1.2) rad, got {self.max_tilt}")


class PositionLoop:
    """PID on position → (z_ρ, η*) for the reshaped body (see the module docstring).

    Parameters
    ----------
    mass : float
        Real vehicle mass m [kg] (z_ρ enters the closed loop as G₁ z_ρ / m).
    gravity : float
        g [m/s²].
    thrust_damping_ff : float
        m k̄_T / m_d [N s/m]: the desired body's thrust-axis damping, cancelled on the reference velocity.
    max_thrust : float
        Largest z_ρ [N] (the vehicle's total thrust).
    gains : PositionGains
    """

    def __init__(
        self, mass: float, gravity: float, thrust_damping_ff: float, max_thrust: float,
        gains: PositionGains | None = None,
    ) -> None:
        self.mass = float(mass)
        self.gravity = float(gravity)
        self.ff = float(thrust_damping_ff)
        self.max_thrust = float(max_thrust)
        self.gains = gains or PositionGains()
        self.integral = [0.0, 0.0, 0.0]  # ∫ error dt [m s]
        self._t: float | None = None
        self.last_force: Vec3 = (0.0, 0.0, -self.mass * self.gravity)  # F of the last update [N], world NED

    def reset(self) -> None:
        """Forget the integral and the time of the last update."""
        self.integral = [0.0, 0.0, 0.0]
        self._t = None

    def update(
        self,
        t: float,
        position: Sequence[float],
        velocity: Sequence[float],
        euler: Sequence[float],
        target: Sequence[float],
        target_velocity: Sequence[float] = (0.0, 0.0, 0.0),
        yaw: float = 0.0,
        freeze: Sequence[bool] = (False, False, False),
    ) -> tuple[float, Vec3]:
        """One cycle: (z_ρ [N], η* [rad]) for a position/velocity reference (NED) and yaw ψ* [rad].

        ``freeze`` stops the integral per axis (e.g. while the vehicle sits on the ground).
        """
        g = self.gains
        dt = 0.0 if self._t is None else min(max(t - self._t, 0.0), 0.1)
        self._t = t
        acc = [0.0, 0.0, 0.0]
        body_damping = self.ff / self.mass  # k̄_T / m_d [1/s]
        for i in range(3):
            if i == 2:
                kp, kd, ki = g.kp_z, max(g.kd_z - body_damping, 0.0), g.ki_z
            else:
                kp, kd, ki = g.kp_xy, g.kd_xy, g.ki_xy
            e = float(target[i]) - float(position[i])
            de = float(target_velocity[i]) - float(velocity[i])
            if ki > 0.0 and not freeze[i]:
                lim = g.integral_limit / ki
                self.integral[i] = min(max(self.integral[i] + e * dt, -lim), lim)
            a = kp * e + kd * de + ki * self.integral[i]
            acc[i] = min(max(a, -g.max_accel), g.max_accel)
        m = self.mass
        force = (m * acc[0], m * acc[1], m * (acc[2] - self.gravity))
        self.last_force = force
        eta, _ = attitude_for_force(force, yaw, g.max_tilt)
        g1 = _thrust_axis(euler)
        zr = force[0] * g1[0] + force[1] * g1[1] + force[2] * g1[2]
        zr += self.ff * (g1[0] * target_velocity[0] + g1[1] * target_velocity[1] + g1[2] * target_velocity[2])
        return min(max(zr, 0.0), self.max_thrust), eta


def _ramp(start: Sequence[float], goal: Sequence[float], speed: float, elapsed: float) -> tuple[Vec3, Vec3]:
    """Point and velocity of a straight constant-speed path from start to goal after ``elapsed`` [s]."""
    d = [float(goal[i]) - float(start[i]) for i in range(3)]
    L = math.sqrt(sum(x * x for x in d))
    if L < 1e-9 or speed <= 0.0 or speed * elapsed >= L:
        return (float(goal[0]), float(goal[1]), float(goal[2])), (0.0, 0.0, 0.0)
    s = speed * elapsed / L
    u = [x / L * speed for x in d]
    return (start[0] + s * d[0], start[1] + s * d[1], start[2] + s * d[2]), (u[0], u[1], u[2])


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


# ---------------------------------------------------------------------------------------------------- hover
class HoverTask:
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
    """

    name = "hover"

    def __init__(
        self, loop: PositionLoop, home_z: float = 0.0, altitude: float = 2.0, target: Vec3 | None = None,
        yaw: float | None = None, duration: float | None = None, climb_speed: float = 1.0,
        on_ground_height: float = 0.3,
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
        self.reach = _Reach()
        self._start: tuple[float, Vec3] | None = None
        self.took_off = False
        self.airborne = False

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
        return TaskOutput((zr, 0.0, 0.0, 0.0), eta, phase, ref, reached, done, "complete" if done else "")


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


# ---------------------------------------------------------------------------------------------------- land
class LandTask:
    """Descend at ``speed`` [m/s] from where it starts, detect touch-down, ramp the thrust to zero.

    Touch-down: the autopilot says landed, or the vertical speed stays below 0.1 m/s for 1 s while the reference
    is at least 0.3 m below the vehicle.
    """

    name = "land"

    def __init__(self, loop: PositionLoop, home_z: float = 0.0, speed: float = 0.5, yaw: float | None = None) -> None:
        if not (math.isfinite(speed) and 0.05 <= speed <= 2.0):
            raise ParameterError(f"land speed must be in [0.05, 2] m/s, got {speed}")
        self.loop = loop
        self.home_z = float(home_z)
        self.speed = float(speed)
        self.yaw = yaw
        self._start: tuple[float, Vec3] | None = None
        self._still_since: float | None = None
        self._touch: tuple[float, float] | None = None  # (time, z_rho at touch-down)

    def update(self, inp: TaskInput) -> TaskOutput:
        """One cycle of the land task at vehicle time ``inp.t``."""
        if self._start is None:
            self._start = (inp.t, inp.position)
            if self.yaw is None:
                self.yaw = inp.euler[2]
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
        return TaskOutput((zr, 0.0, 0.0, 0.0), eta, "descend", ref, True)

