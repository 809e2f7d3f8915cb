"""The paper's Sec. V task: approach the ceiling, make contact with the tool tip, push and slide in +x."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import ClassVar

from offboard.physics.params import ParameterError
from offboard.physics.rotations import Vec3, euler_rate_matrix, rotation_matrix
from offboard.tasks.base import ReachParams, TaskInput, TaskOutput, _Reach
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
    speed_filter : float
        Time constant [s] of the low-pass the ``max_slide_speed`` abort judges the x speed through (0: raw):
        a GPS-aided velocity estimate jumps by 0.1–0.3 m/s at its fixes, which is not the vehicle running away.
    max_slide_speed : float
        Bound [m/s] of slide_speed, and of the (low-passed) x speed in every phase in contact (push, slide,
        stop): beyond it the task aborts to the hold (default 0.5).
    overrun : float
        Distance [m] past ``slide_length`` at which a slide that does not stop aborts to the hold.
    stop_lead : float
        The stop starts when the slid distance plus ``stop_lead`` [s] × the x speed reaches ``slide_length``, in
        [0, 5]: the time the speed loop takes to stop a body the contact holds (0.5 s, the default, on the ideal
        emulator; about 1 s on a GPS-aided estimate, where the slides ran 0.10–0.20 m past 1 m with 0.5 s).
        A stop that ends short of ``slide_length`` − ``stop_lead`` × ``slide_speed`` (where a stop begun at the
        nominal speed starts: a fast run in contact brought it forward) ends the task in an abort, not "complete".
    contact_loss_timeout : float
        Abort when contact is lost for longer than this [s].
    settle_time : float
        Time [s] pushing at rest before the slide starts.
    max_pitch : float
        Bound [rad] of |θ*| from the speed loop.
    speed_gain, speed_integral : float
        Speed loop gains [1/s], [1/s²].
    y_hold_gain : float
        Fraction, in [0, 1], of the position loop's xy gains (``kp_xy``, ``kd_xy``) that holds y in contact (1,
        the default: the hover's). In contact every roll turns the body: the tip's reaction then has a yaw arm
        (0.2 m × the normal force × sin φ), which a quad near full thrust cannot out-yaw. On a GPS-aided
        estimate, whose velocity jumps at its fixes, the hover's gains roll the body by ±0.13 rad; 0.15 of them
        keeps the yaw within 0.3 rad in most slides (docs/realworld.md).
    pitch_integral : float
        Gain [1/s] of the integral that shifts η*_θ until the body's pitch matches the speed loop's demand
        (removes the steady tilt the contact torque gives the compliant body).
    contact_damping : float
        c [1/s], in [0, 100]: rotational damping injected through the law's port in contact (push, slide, stop),
        z_τ = −c η̇ on roll and pitch: the desired body's damping there becomes K̄_R + c N, and the port only takes
        energy out (z_τ · η̇ ≤ 0). The tip's impact and its bounces give the body a rate faster than the wrench
        reaches the law (sensor period, rotor lag; beyond the rotors' authority at an impact), and the desired
        body, N ≫ J, keeps that rate for N / K̄_R seconds: 0.13 s at N = I, K̄_R = 8, a 0.1–0.2 rad swing that
        tilts the push into the speed bound. A rate loop between the law and the rotors damps it on its own
        (``--output rates``); straight into the allocator nothing does. 0 (the default): none.
    contact_thrust_filter : float
        τ [s], in [0, 10]: in contact the push gives back the law's thrust-axis damping of the estimate's speed
        along the thrust, low-passed over τ (z_ρ + k̄_T m / m_d × that speed). The ceiling holds the tip, so the
        slow part of that speed is the estimate's error (a GPS-aided vertical velocity off by 0.1–0.15 m/s for
        seconds), and k̄_T = 10 N s/m turned it into ±1.5 N of push: the normal force wandered 0.6–4.1 N, its
        torque tilting the compliant body into the speed bound, or the contact lost. The impact's fast bounce is
        still damped. 0 (the default): none.
    """

    ceiling_height: float = 1.5
    tool_offset: Vec3 = (0.2, 0.0, -0.2)
    approach_gap: float = 0.25
    approach_speed: float = 0.15
    contact_force: float = 0.5
    abort_distance: float = 0.4
    push_thrust: float = 1.3
    slide_speed: float = 0.2
    slide_length: float = 1.0
    max_slide_speed: float = 0.5
    contact_loss_timeout: float = 0.5
    settle_time: float = 1.0
    max_pitch: float = 0.3
    speed_gain: float = 0.6
    speed_integral: float = 0.2
    y_hold_gain: float = 1.0
    pitch_integral: float = 0.5
    speed_filter: float = 0.3
    overrun: float = 0.2
    stop_lead: float = 0.5
    contact_damping: float = 0.0
    contact_thrust_filter: float = 0.0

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
        chk("y_hold_gain", 0.0, 1.0)
        chk("speed_filter", 0.0, 5.0)
        chk("overrun", 0.01, 10.0)
        chk("stop_lead", 0.0, 5.0)
        chk("pitch_integral", 0.0, 50.0)
        chk("contact_damping", 0.0, 100.0)
        chk("contact_thrust_filter", 0.0, 10.0)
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


@dataclass
class _ContactWatch:
    """Contact seen by the slide: when it was last seen and the figures of the flight.

    Attributes
    ----------
    last : float or None
        Vehicle time [s] contact was last seen; None before the first contact.
    stall_since : float or None
        Vehicle time [s] the tip stopped at the ceiling (no sensor); None while it moves or is away from it.
    time : float
        Time [s] spent in contact.
    max_force : float
        Largest sensor contact force [N] seen.
    """

    last: float | None = None
    stall_since: float | None = None
    time: float = 0.0
    max_force: float = 0.0


@dataclass
class _PushState:
    """The hold line and integrators of the push, slide and stop phases, set at first contact.

    Attributes
    ----------
    x_start : float
        x [m] NED of the CoG at contact; the slide is measured from it.
    y_hold : float
        y [m] NED held during contact.
    v_int : float
        Integral [m] of the x speed error.
    pitch_int : float
        Shift [rad] of η*_θ that removes the steady contact tilt.
    thrust_speed : float
        The estimate's speed [m/s] along the thrust, low-passed (``contact_thrust_filter``).
    """

    x_start: float = 0.0
    y_hold: float = 0.0
    v_int: float = 0.0
    pitch_int: float = 0.0
    thrust_speed: float = 0.0


class SlideTask:
    """Paper Sec. V: contact the ceiling with the tool tip, push and slide in +x, within the bounds of its params.

    Phases: ``goto`` (hover task to the approach point) → ``approach`` → ``push`` → ``slide`` → ``stop`` →
    ``release`` → done ("complete"); or ``hold`` at the approach height, done with "abort: …".

    Parameters
    ----------
    loop : PositionLoop
        The position loop of the approach, release and hold, and the gains of the push's y loop.
    params : SlideParams
        The slide's geometry, speeds and bounds.
    home_z : float
        Home's NED z [m] (the ceiling is ``params.ceiling_height`` above it).
    yaw : float or None
        ψ* [rad] kept throughout; None: the heading at the first cycle.
    duration : float or None
        Unused by the slide (it ends when the slide is complete); kept for the task protocol.
    drag : float
        The vehicle's known linear drag [N s/m] along x (vehicle file), used as speed feed-forward.
    """

    name = "slide"

    def __init__(
        self, loop: PositionLoop, params: SlideParams, home_z: float = 0.0, yaw: float | None = None,
        duration: float | None = None, drag: float = 0.0, reach: ReachParams | None = None,
    ) -> None:
        if not (math.isfinite(drag) and drag >= 0.0):
            raise ParameterError(f"slide task drag feed-forward must be >= 0 N s/m, got {drag}")
        self.drag = float(drag)
        self.reach_params = reach or ReachParams()
        self._release_reach = _Reach(self.reach_params)
        self.loop = loop
        self.p = params
        self.home_z = float(home_z)
        self.ceiling_z = self.home_z - params.ceiling_height
        self.yaw = yaw
        self.duration = duration
        self.phase = "start"
        self.hover: HoverTask | None = None
        self._t_phase = 0.0
        self._t_prev: float | None = None
        # The point the current phase starts from or holds: approach start, release point, abort hold point.
        self._anchor: Vec3 = (0.0, 0.0, 0.0)
        self._seen = _ContactWatch()
        self._push_state = _PushState()
        self._reason = ""
        self.max_slide_speed_seen = 0.0
        self.slid = 0.0
        self._vx = 0.0  # the x speed [m/s] the abort judges (low-passed), and its time [s]
        self._vx_t: float | None = None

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

    @property
    def contact_time(self) -> float:
        """Time [s] the tool has been in contact."""
        return self._seen.time

    @property
    def max_contact_force(self) -> float:
        """Largest contact force [N] the sensor reported (0 without a sensor)."""
        return self._seen.max_force

    # ------------------------------------------------------------------ one cycle
    def update(self, inp: TaskInput) -> TaskOutput:
        """One cycle of the slide task at vehicle time ``inp.t``.

        Each phase's step returns the cycle's output, or None when it has just handed over to the next phase,
        whose step then runs in the same cycle.
        """
        dt = self._advance_clock(inp.t)
        if self.yaw is None:
            self.yaw = inp.euler[2]
        tip = tip_position(inp.position, inp.euler, self.p.tool_offset)
        contact = self._watch_contact(inp, tip, dt)
        out = None
        while out is None:
            step = self._STEPS.get(self.phase)
            if step is None:
                raise AssertionError(self.phase)
            out = step(self, inp, tip, dt, contact)
        return out

    def _advance_clock(self, t: float) -> float:
        """The time [s] since the previous cycle, clamped to [0, 0.1] (0 at the first)."""
        dt = 0.0 if self._t_prev is None else max(0.0, min(t - self._t_prev, 0.1))
        self._t_prev = t
        return dt

    def _watch_contact(self, inp: TaskInput, tip: Vec3, dt: float) -> bool:
        """Whether the tool is in contact this cycle, recording when it was and the time [s] and force [N] of it."""
        contact = self._contact(inp, tip)
        seen = self._seen
        if contact:
            seen.last = inp.t
            seen.time += dt
        if inp.contact_force is not None:
            seen.max_force = max(seen.max_force, inp.contact_force)
        return contact

    def _contact(self, inp: TaskInput, tip: Vec3) -> bool:
        """Contact from the sensor's force [N]; without a sensor, the tip [m] stopped at the ceiling for 0.2 s."""
        if inp.contact_force is not None:
            return inp.contact_force >= self.p.contact_force
        # No sensor: the tip has stopped at the expected ceiling while pushing up.
        seen = self._seen
        near = tip[2] <= self.ceiling_z + 0.03
        if near and abs(inp.velocity[2]) < 0.05:
            if seen.stall_since is None:
                seen.stall_since = inp.t
            return inp.t - seen.stall_since >= 0.2
        seen.stall_since = None
        return False

    def _set(self, phase: str, t: float) -> None:
        self.phase = phase
        self._t_phase = t

    def _out(self, z_rho: float, eta: Vec3, target: Vec3, contact: bool, done: bool = False,
             reason: str = "") -> TaskOutput:
        return TaskOutput((z_rho, 0.0, 0.0, 0.0), eta, self.phase, target, self.phase != "start", done, reason,
                          contact)

    def phase_timeout(self, phase: str) -> float:
        """Longest time [s, vehicle clock] of the approach or the slide: twice its nominal length plus 5 s."""
        p = self.p
        if phase == "approach":
            return 2.0 * (p.approach_gap + p.abort_distance) / p.approach_speed + 5.0
        return 2.0 * p.slide_length / p.slide_speed + 5.0

    # ------------------------------------------------------------------ phases
    def _start(self, inp: TaskInput, tip: Vec3, dt: float, contact: bool) -> TaskOutput | None:
        """First cycle: a hover task to the approach point straight above (below the ceiling)."""
        target = (inp.position[0], inp.position[1], self.approach_z)
        self.hover = HoverTask(self.loop, self.home_z, self.p.ceiling_height, target, self.yaw,
                               reach=self.reach_params)
        self._set("goto", inp.t)
        return None

    def _goto(self, inp: TaskInput, tip: Vec3, dt: float, contact: bool) -> TaskOutput | None:
        """Fly the hover task to the approach point; once there, start the approach from it."""
        assert self.hover is not None
        out = self.hover.update(inp)
        if not out.hover_reached:
            return replace(out, phase="goto", hover_reached=False, in_contact=contact)
        self._anchor = out.target
        self._set("approach", inp.t)
        return None

    def _approach(self, inp: TaskInput, tip: Vec3, dt: float, contact: bool) -> TaskOutput | None:
        """Climb at ``approach_speed`` [m/s] until contact (then push); abort when the tip is far past the ceiling."""
        p = self.p
        if contact:
            self._push_state = _PushState(x_start=inp.position[0], y_hold=self._anchor[1])
            self._set("push", inp.t)
            return None
        if tip[2] < self.ceiling_z - p.abort_distance:
            return self._abort(inp, f"abort: no contact within {p.abort_distance:g} m past the expected ceiling "
                               f"at {p.ceiling_height:g} m above home")
        limit = self.phase_timeout("approach")
        if inp.t - self._t_phase > limit:
            return self._abort(inp, f"timeout: no contact within {limit:.3g} s of approach at {p.approach_speed:g} m/s "
                               f"(tip {self.ceiling_z - tip[2]:+.2f} m from the expected ceiling)")
        x0, y0, z0 = self._anchor
        ref = (x0, y0, z0 - p.approach_speed * (inp.t - self._t_phase))
        zr, eta = self.loop.update(inp.t, inp.position, inp.velocity, inp.euler, ref,
                                   (0.0, 0.0, -p.approach_speed), self.yaw, (False, False, True))
        return self._out(zr, eta, ref, contact)

    def _in_contact(self, inp: TaskInput, tip: Vec3, dt: float, contact: bool) -> TaskOutput | None:
        """Push, slide and stop: push at a reference x speed [m/s]; abort on lost contact; release after the stop."""
        p = self.p
        last = self._seen.last
        if not contact and last is not None and inp.t - last > p.contact_loss_timeout:
            return self._abort(inp, f"abort: contact lost for more than {p.contact_loss_timeout:g} s")
        self.slid = inp.position[0] - self._push_state.x_start
        if self.phase == "push" and inp.t - self._t_phase >= p.settle_time:
            self._set("slide", inp.t)
        if self.phase == "slide" and inp.t - self._t_phase > self.phase_timeout("slide"):
            return self._abort(inp, f"timeout: slid {self.slid:.2f} m of {p.slide_length:g} m within "
                               f"{self.phase_timeout('slide'):.3g} s")
        aborted = self._watch_speed(inp)  # push, slide and stop alike: a vehicle running away in contact
        if aborted is not None:
            return aborted
        if self.phase == "slide" and self.slid >= p.slide_length - p.stop_lead * max(inp.velocity[0], 0.0):
            self._set("stop", inp.t)
        if self.phase == "stop" and self.slid > p.slide_length + p.overrun:
            return self._abort(inp, f"abort: slid {self.slid:.2f} m, past the slide length {p.slide_length:g} m "
                               f"by more than {p.overrun:g} m")
        if self.phase == "stop" and inp.t - self._t_phase >= 1.5:
            short = p.slide_length - p.stop_lead * p.slide_speed  # where a stop begun at the nominal speed starts
            if self.slid < short:  # a fast run in contact brought the stop forward: not a slide of the length asked
                return self._abort(inp, f"abort: stopped after {self.slid:.2f} m of the slide length "
                                   f"{p.slide_length:g} m (an x speed up to {self.max_slide_speed_seen:.2f} m/s "
                                   f"brought the stop forward)")
            self._set("release", inp.t)
            self._anchor = (inp.position[0], self._push_state.y_hold, self.approach_z)
            self.loop.reset()
            return None
        v_ref = p.slide_speed if self.phase == "slide" else 0.0
        return self._push(inp, v_ref, dt, contact)

    def _watch_speed(self, inp: TaskInput) -> TaskOutput | None:
        """In contact (push, slide, stop): abort above ``max_slide_speed`` [m/s] of the low-passed x speed."""
        p = self.p
        vx = inp.velocity[0]
        if p.speed_filter > 0.0 and self._vx_t is not None:
            a = 1.0 - math.exp(-min(max(inp.t - self._vx_t, 0.0), 1.0) / p.speed_filter)
            vx = self._vx + a * (vx - self._vx)
        self._vx, self._vx_t = vx, inp.t
        self.max_slide_speed_seen = max(self.max_slide_speed_seen, vx)
        if abs(vx) > p.max_slide_speed:
            return self._abort(inp, f"abort: x speed {vx:+.2f} m/s in {self.phase} beyond the bound "
                               f"{p.max_slide_speed:g} m/s" + (f" (filtered {p.speed_filter:g} s)"
                                                                if p.speed_filter > 0.0 else ""))
        return None

    def _release(self, inp: TaskInput, tip: Vec3, dt: float, contact: bool) -> TaskOutput | None:
        """Back to the approach height; complete once held there (0.1 m, 0.2 m/s) for more than 1 s."""
        ref = self._anchor
        zr, eta = self.loop.update(inp.t, inp.position, inp.velocity, inp.euler, ref, (0.0, 0.0, 0.0), self.yaw)
        if self.reach_params.filter_time <= 0.0:  # the raw rule flown before issue 12 (golden flights)
            held = math.dist(inp.position, ref) < 0.1 and math.sqrt(sum(v * v for v in inp.velocity)) < 0.2
        else:
            held = self._release_reach.update(inp.t, inp.position, inp.velocity, ref)
        if held and inp.t - self._t_phase > 1.0:
            return self._out(zr, eta, ref, contact, True, "complete")
        if inp.t - self._t_phase > self.reach_params.timeout:
            return self._out(zr, eta, ref, contact, True, (
                f"timeout: released, but the approach height was not held within {self.reach_params.timeout:g} s: "
                f"{self._release_reach.why_not()}"))
        return self._out(zr, eta, ref, contact)

    def _hold(self, inp: TaskInput, tip: Vec3, dt: float, contact: bool) -> TaskOutput | None:
        """After an abort: hold the point at the approach height, done with the abort's reason."""
        ref = self._anchor
        zr, eta = self.loop.update(inp.t, inp.position, inp.velocity, inp.euler, ref, (0.0, 0.0, 0.0), self.yaw)
        return self._out(zr, eta, ref, contact, True, self._reason)

    _STEPS: ClassVar[dict[str, Callable[..., TaskOutput | None]]] = {
        "start": _start, "goto": _goto, "approach": _approach, "push": _in_contact, "slide": _in_contact,
        "stop": _in_contact, "release": _release, "hold": _hold,
    }

    def _push(self, inp: TaskInput, v_ref: float, dt: float, contact: bool) -> TaskOutput:
        """Constant push thrust; θ* from a PI on the x speed; φ* from a PD on y."""
        p = self.p
        st = self._push_state
        m, g = self.loop.mass, self.loop.gravity
        rho = p.push_thrust * m * g
        if p.contact_thrust_filter > 0.0:
            # the law damps the speed along the thrust G₁ = −R e₃ by k̄_T; held by the ceiling, its slow part is the
            # estimate's error: give that part back
            R = rotation_matrix(inp.euler)
            v = inp.velocity
            vg = -(R[0][2] * v[0] + R[1][2] * v[1] + R[2][2] * v[2])
            st.thrust_speed += (1.0 - math.exp(-dt / p.contact_thrust_filter)) * (vg - st.thrust_speed)
            rho = min(max(rho + self.loop.ff * st.thrust_speed, 0.5 * m * g), self.loop.max_thrust)
        ev = v_ref - inp.velocity[0]
        if p.speed_integral > 0.0:
            lim = 0.5 * g / p.speed_integral
            st.v_int = min(max(st.v_int + ev * dt, -lim), lim)
        # feed-forward: the vehicle's known aerodynamic drag at the reference speed (friction is left to the PI)
        ax = p.speed_gain * ev + p.speed_integral * st.v_int + self.drag * v_ref / m
        gl = self.loop.gains
        ay = p.y_hold_gain * (gl.kp_xy * (st.y_hold - inp.position[1]) - gl.kd_xy * inp.velocity[1])
        # The world acceleration in the body's heading frame (its actual yaw, not ψ*: in contact the tip's
        # friction and the wall's reaction turn the body, and a tilt acts along the heading the body has).
        c, s_ = math.cos(inp.euler[2]), math.sin(inp.euler[2])
        ax, ay = c * ax + s_ * ay, -s_ * ax + c * ay
        # the horizontal force is the thrust's horizontal part: ρ sin(tilt)
        sx = max(-1.0, min(1.0, m * ax / rho))
        sy = max(-1.0, min(1.0, m * ay / rho))
        theta_cmd = max(-p.max_pitch, min(p.max_pitch, -math.asin(sx)))
        # The contact torque tilts the compliant body away from η* (K_P⁻¹ τ_e at rest): an integral on the
        # pitch error moves η*_θ until the body's pitch is the one the speed loop asked for.
        lim = 0.5 * p.max_pitch
        st.pitch_int = min(max(st.pitch_int + p.pitch_integral * (theta_cmd - inp.euler[1]) * dt, -lim), lim)
        theta = max(-p.max_pitch, min(p.max_pitch, theta_cmd + st.pitch_int))
        phi = max(-p.max_pitch, min(p.max_pitch, math.asin(sy)))
        assert self.yaw is not None
        target = (st.x_start + (self.slid if self.phase != "slide" else inp.position[0] - st.x_start),
                  st.y_hold, inp.position[2])
        out = self._out(rho, (phi, theta, self.yaw), target, contact)
        if p.contact_damping > 0.0 and inp.rates is not None:
            # z_τ = −c η̇ on roll and pitch (η̇ = T(η) ω): damping through the port, which only takes energy out
            tm = euler_rate_matrix(inp.euler)
            w = inp.rates
            ed = [tm[i][0] * w[0] + tm[i][1] * w[1] + tm[i][2] * w[2] for i in range(2)]
            out = replace(out, z=(rho, -p.contact_damping * ed[0], -p.contact_damping * ed[1], 0.0))
        return out

    def _abort(self, inp: TaskInput, reason: str) -> TaskOutput:
        """Hold the point at the approach height above the vehicle, done with ``reason``."""
        self._reason = reason
        self._set("hold", inp.t)
        self._anchor = (inp.position[0], inp.position[1], self.approach_z)
        self.loop.reset()
        ref = self._anchor
        assert self.yaw is not None
        zr, eta = self.loop.update(inp.t, inp.position, inp.velocity, inp.euler, ref, (0.0, 0.0, 0.0), self.yaw)
        return self._out(zr, eta, ref, False, True, reason)
