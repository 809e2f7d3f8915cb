"""The verification flight: η* steps per rotational axis and z_ρ steps along thrust, from a held hover.

``offboard verify`` (:mod:`offboard.cli.verify`) flies this task, then fits the closed loop the law promises
(:mod:`offboard.verification`) on the record. Sequence (phase names as logged in the CSV ``phase`` column)::

    takeoff / goto / hold      HoverTask climbs to (or flies to) the hover point and reaches it
    verify_settle              position hold until steady (rates, speed below the settle limits)
    verify_<axis>_<k>          k = 1 … 4·repeats: η* on <axis> (roll, pitch, yaw) is the position loop's η* plus
                               (+A, 0, −A, 0, …) · the axis's amplitude, one level per window: every window
                               is one step (up, down, down, up, …); it lasts at least ``min_window`` and until
                               the axis has settled on its η* for ``settle_hold`` (never settled within
                               ``window_timeout`` → done, "abort: verify: … never settled …")
    verify_recenter_<axis>     position hold until steady again
    verify_thrust_<k>          k = 1 … 2·thrust_pairs: z_ρ held at the hover's z_ρ + Δz (odd k) or − Δz (even k)
                               for ``thrust_window`` · (m_d / k̄_T) seconds (vertical loop off, its integral
                               kept); η* from the horizontal position hold
    verify_recenter_thrust     position hold until steady after each pair
    verify_done                position hold until steady, then done, "complete"

Why the position loop stays on during the rotational steps: η* is a *recorded* input of the fit (the CSV's
``att_*`` columns, exactly what the law used), so it need not be a clean step; a clean step on roll held for the
seconds a slow desired body needs to settle (N = 3 I: about 3 s) would drift the vehicle metres sideways. The
step is the offset's jump, and the loop keeps the vehicle near its hover point.

Sizing: the roll/pitch amplitude is ``tilt_fraction`` of the flight's tilt limit (the loop's ``max_tilt``, i.e.
``--max-tilt`` when lower), at most ``amplitude``; yaw's is ``amplitude[2]``, at most ``yaw_limit`` when the
flight gives one (the outputs through the vehicle's mixer: the step whose onset torque, with the motor lead's
kick, is 0.8 of the rotors' yaw authority at hover; :func:`offboard.flight.assembly.yaw_step_limit`), so that the
rotors' drag torque does not clip the step's onset, which the fit's linear loop would read as another body.
Δz is the smallest of
``thrust_fraction`` · m g, half the thrust margin above and below the hover thrust, and the Δz whose steady climb
rate Δz · τ_T / m covers ``max_travel`` over one window (τ_T = m_d / k̄_T, read from the loop's feed-forward
m k̄_T / m_d).

Frames: positions world NED [m], Euler ZYX [rad], body rates FRD [rad/s], z_ρ [N], times on the vehicle clock [s].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from offboard.physics.params import ParameterError
from offboard.physics.rotations import Vec3, wrap_angle
from offboard.tasks.base import TaskInput, TaskOutput
from offboard.tasks.hover import HoverTask

__all__ = ["AXES", "VerifyParams", "VerifyTask", "settling_time", "thrust_step", "window_phase"]

AXES = ("roll", "pitch", "yaw")
LEVELS = (1.0, 0.0, -1.0, 0.0)  # η* offset per window, in units of the amplitude: up, down, down, up


def window_phase(axis: str, k: int) -> str:
    """The CSV phase name of window ``k`` (1-based) of ``axis`` (roll, pitch, yaw or thrust)."""
    return f"verify_{axis}_{k}"


def _number(name: str, v: Any, lo: float, hi: float, open_lo: bool = False) -> float:
    ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    if not ok or v > hi or v < lo or (open_lo and v <= lo):
        raise ParameterError(f"verify {name} must be a number in {'(' if open_lo else '['}{lo:g}, {hi:g}], got {v!r}")
    return float(v)


@dataclass(frozen=True)
class VerifyParams:
    """Parameters of the verification flight (``[verify]`` of a task file; ``offboard verify`` flags).

    Parameters
    ----------
    repeats : int
        Cycles of (+A, 0, −A, 0) per rotational axis, in [1, 10]: 4·repeats windows per axis, 2·repeats steps in
        each direction.
    axes : tuple of str
        The rotational axes stepped, a subset of ("roll", "pitch", "yaw"); empty: only the thrust steps.
    amplitude : Vec3
        Largest η* step [rad] per axis (roll, pitch, yaw), each in (0, 0.6].
    tilt_fraction : float
        Roll/pitch amplitude as a fraction of the flight's tilt limit, in (0, 0.6].
    window : Vec3 or None
        Length [s] of every rotational window per axis (roll, pitch, yaw), each in [0.5, 60]; ``offboard verify``
        sets it from the desired body (1.5 × its 5 % settling time + 1 s). None: each window lasts until the axis
        has settled on its η* (the rule below) — on a clean estimate; on a GPS-aided one the position hold moves
        η* at each fix and the rule may never hold.
    min_window : float
        Shortest rotational window [s] of the settle rule, in [0.2, 30].
    settle_tolerance : float
        A window has settled when |η − η*| < settle_tolerance · A (at least ``settle_floor``) on its axis …, in
        (0, 0.5] …
    settle_floor : float
        … [rad], in (0, 0.2] …
    settle_rate : float
        … and |ω| < settle_rate [rad/s] on that axis, in (0, 2], both low-passed over ``settle_filter`` [s] (on a
        GPS-aided estimate the position hold moves η* by some 0.05 rad at each fix, and the body follows it late)
        …
    settle_filter : float
        … [s], in [0, 5] …
    settle_hold : float
        … for settle_hold [s] without a break, in [0, 10].
    window_timeout : float
        Longest window [s]; a window not settled by then ends the task ("abort: verify: … never settled"), in
        [1, 120].
    thrust_pairs : int
        Pairs of z_ρ windows (+Δz, −Δz), in [0, 10]; 0 skips the translational part.
    thrust_fraction : float
        Largest Δz as a fraction of the hover thrust m g, in (0, 0.5].
    thrust_window : float
        Length of a z_ρ window in desired thrust-axis time constants m_d / k̄_T, in [2, 20], clipped to
        [0.5, 6] s.
    max_travel : float
        Largest climb or descent [m] along thrust in one z_ρ window, in (0, 3].
    steady_speed : float
        Hover counts as steady (before, between and after the steps) below this speed [m/s], low-passed over 1 s
        as the reach rule's, in (0, 2] (0.3 m/s, the reach rule's, stopped a PX4-like flight at 0.31 m/s) …
    steady_rate : float
        … and below this body rate [rad/s] on every axis, low-passed over 0.5 s as ``offboard identify``'s settle
        rule (whose 0.2 rad/s a GPS-aided hover meets), in (0, 2] …
    steady_hold : float
        … for steady_hold [s], in [0, 10].
    steady_timeout : float
        Longest wait [s] for a steady hover; beyond it, "abort: verify: not steady …", in [1, 300].
    """

    repeats: int = 2
    axes: tuple[str, ...] = AXES
    window: Vec3 | None = None
    amplitude: Vec3 = (0.12, 0.12, 0.3)
    tilt_fraction: float = 0.3
    min_window: float = 2.0
    settle_tolerance: float = 0.1
    settle_floor: float = 0.03
    settle_rate: float = 0.1
    settle_filter: float = 0.3
    settle_hold: float = 0.75
    window_timeout: float = 20.0
    thrust_pairs: int = 3
    thrust_fraction: float = 0.1
    thrust_window: float = 6.0
    max_travel: float = 0.5
    steady_speed: float = 0.4
    steady_rate: float = 0.2
    steady_hold: float = 1.0
    steady_timeout: float = 30.0

    def __post_init__(self) -> None:
        for name, lo, hi in (("repeats", 1, 10), ("thrust_pairs", 0, 10)):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
                raise ParameterError(f"verify {name} must be an integer in [{lo}, {hi}], got {v!r}")
        axes = tuple(self.axes) if not isinstance(self.axes, str) else (self.axes,)
        if any(a not in AXES for a in axes) or len(set(axes)) != len(axes):
            raise ParameterError(f"verify axes must be distinct names among {', '.join(AXES)}, got {self.axes!r}")
        object.__setattr__(self, "axes", tuple(a for a in AXES if a in axes))
        amp = self.amplitude
        try:
            a3 = tuple(float(x) for x in amp)
        except (TypeError, ValueError):
            raise ParameterError(f"verify amplitude must be 3 angles [rad] (roll, pitch, yaw), got {amp!r}") from None
        if len(a3) != 3 or not all(math.isfinite(x) and 0.0 < x <= 0.6 for x in a3):
            raise ParameterError(f"verify amplitude must be 3 angles in (0, 0.6] rad (roll, pitch, yaw), got {amp!r}")
        object.__setattr__(self, "amplitude", a3)
        if self.window is not None:
            try:
                w3 = tuple(float(x) for x in self.window)
            except (TypeError, ValueError):
                raise ParameterError(f"verify window must be 3 lengths [s] (roll, pitch, yaw), got "
                                     f"{self.window!r}") from None
            if len(w3) != 3 or not all(math.isfinite(x) and 0.5 <= x <= 60.0 for x in w3):
                raise ParameterError(f"verify window must be 3 lengths in [0.5, 60] s, got {self.window!r}")
            object.__setattr__(self, "window", w3)
        for name, lo, hi, open_lo in (
            ("tilt_fraction", 0.0, 0.6, True), ("min_window", 0.2, 30.0, False),
            ("settle_tolerance", 0.0, 0.5, True), ("settle_floor", 0.0, 0.2, True), ("settle_rate", 0.0, 2.0, True),
            ("settle_filter", 0.0, 5.0, False), ("settle_hold", 0.0, 10.0, False),
            ("window_timeout", 1.0, 120.0, False), ("thrust_fraction", 0.0, 0.5, True),
            ("thrust_window", 2.0, 20.0, False), ("max_travel", 0.0, 3.0, True), ("steady_speed", 0.0, 2.0, True),
            ("steady_rate", 0.0, 2.0, True), ("steady_hold", 0.0, 10.0, False), ("steady_timeout", 1.0, 300.0, False),
        ):
            object.__setattr__(self, name, _number(name, getattr(self, name), lo, hi, open_lo))
        if self.window_timeout <= self.min_window + self.settle_hold:
            raise ParameterError(f"verify window_timeout ({self.window_timeout:g} s) must exceed min_window + "
                                 f"settle_hold ({self.min_window + self.settle_hold:g} s): raise it")
        if not self.axes and self.thrust_pairs == 0:
            raise ParameterError("verify: no rotational axis and thrust_pairs = 0 leave nothing to verify")


def thrust_step(mass: float, gravity: float, max_thrust: float, tau_t: float, window: float,
                params: VerifyParams) -> float:
    """Δz [N] of the z_ρ steps (see the module docstring): the smallest of the fraction of m g, half the thrust
    margins, and the step whose climb over one window of ``window`` [s] at time constant ``tau_t`` [s] is
    ``params.max_travel``."""
    hover = mass * gravity
    travel = params.max_travel * mass / max(tau_t * max(window - tau_t, 0.5 * window), 1e-6)
    return max(min(params.thrust_fraction * hover, 0.5 * (max_thrust - hover), 0.5 * hover, travel), 0.0)


def settling_time(a0: float, a1: float, band: float = 0.05) -> float:
    """Time [s] after which the unit step response of η̈ = −a₁ η̇ − a₀ (η − 1) stays within ``band`` of 1
    (a₀ = K_P/N [1/s²], a₁ = K̄_R/N [1/s]); inf beyond 600 s."""
    if not (a0 > 0.0 and a1 > 0.0):
        return math.inf
    dt = min(0.002, 0.02 / math.sqrt(a0), 0.2 / a1)
    x = v = 0.0
    t = last_out = 0.0
    while t < 600.0:
        # semi-implicit Euler at a small step (the settling time to about dt)
        v += (-a1 * v - a0 * (x - 1.0)) * dt
        x += v * dt
        t += dt
        if abs(x - 1.0) > band:
            last_out = t
        elif t - last_out > 10.0 / math.sqrt(a0) + 5.0 / a1:  # long enough inside: settled at last_out
            return last_out
    return math.inf


class _Steady:
    """A condition held for a time without a break (vehicle clock)."""

    def __init__(self) -> None:
        self.since: float | None = None

    def update(self, t: float, ok: bool, hold: float) -> bool:
        if not ok:
            self.since = None
            return False
        if self.since is None:
            self.since = t
        return t - self.since >= hold


class VerifyTask:
    """η* and z_ρ steps from a held hover, for ``offboard verify`` (sequence: the module docstring).

    Parameters
    ----------
    hover : HoverTask
        Take-off / position hold (its loop gives the horizontal hold and the hover z_ρ).
    params : VerifyParams
    """

    name = "verify"
    hover_figures = False

    def __init__(self, hover: HoverTask, params: VerifyParams | None = None, yaw_limit: float | None = None) -> None:
        self.hover = hover
        self.loop = hover.loop
        self.p = params or VerifyParams()
        lp = self.loop
        tilt = lp.gains.max_tilt
        a = self.p.amplitude
        yaw = a[2] if yaw_limit is None or not yaw_limit > 0.0 else min(a[2], yaw_limit)
        self.amplitudes: Vec3 = (min(a[0], self.p.tilt_fraction * tilt), min(a[1], self.p.tilt_fraction * tilt), yaw)
        self.tau_t = lp.mass / lp.ff if lp.ff > 0.0 else math.inf  # m_d / k̄_T [s]
        self.thrust_len = min(max(self.p.thrust_window * self.tau_t, 0.5), 6.0) if math.isfinite(self.tau_t) else 6.0
        self.dz = thrust_step(lp.mass, lp.gravity, lp.max_thrust, self.tau_t, self.thrust_len, self.p)
        self._plan = self._make_plan()
        self._i = -1  # index in the plan; -1: reaching the hover point
        self._t_phase = 0.0
        self._steady = _Steady()
        self._settled = _Steady()
        self._lp: tuple[float, float] | None = None
        self._lp_t: float | None = None
        self._speed_lp: float | None = None
        self._rate_lp: float | None = None
        self._rate_t: float | None = None
        self._t_last: float | None = None
        self._prev_euler: Vec3 | None = None
        self._base_yaw: float | None = None
        self._z_hover: float | None = None  # low-passed z_ρ of the position hold [N]
        self._z_ref: float | None = None  # z_ρ the thrust windows step around [N]
        self._z_integral: float | None = None
        self.windows: list[tuple[str, float, float]] = []  # (phase, start, end) flown, vehicle time [s]
        self.yaw: float | None = None

    # ------------------------------------------------------------------ plan
    def _make_plan(self) -> list[tuple[str, str, float]]:
        """(phase, kind, level) in order; kind: steady, rot:<i>, thrust."""
        plan: list[tuple[str, str, float]] = [("verify_settle", "steady", 0.0)]
        for axis in self.p.axes:
            i = AXES.index(axis)
            for k in range(4 * self.p.repeats):
                plan.append((window_phase(axis, k + 1), f"rot:{i}", LEVELS[k % 4]))
            plan.append((f"verify_recenter_{axis}", "steady", 0.0))
        if self.dz > 0.0:
            for k in range(self.p.thrust_pairs):
                plan.append((window_phase("thrust", 2 * k + 1), "thrust", 1.0))
                plan.append((window_phase("thrust", 2 * k + 2), "thrust", -1.0))
                plan.append(("verify_recenter_thrust", "steady", 0.0))
        plan.append(("verify_done", "steady", 0.0))
        return plan

    @property
    def phases(self) -> list[str]:
        """Every phase of the plan, in order."""
        return [ph for ph, _, _ in self._plan]

    # ------------------------------------------------------------------ Task protocol
    @property
    def heading(self) -> float | None:
        """ψ* [rad] of the hover the steps are taken around."""
        return self._base_yaw if self._base_yaw is not None else self.hover.yaw

    def set_heading(self, yaw: float) -> str:
        """Refused once the steps have begun (a heading change would be an unrecorded yaw step)."""
        if self._i >= 1:
            return "the heading is fixed while verify steps are flown"
        self.hover.yaw = yaw
        self._base_yaw = None
        return ""

    @property
    def reached_at(self) -> float | None:
        """None: the task ends by itself (``--duration`` does not apply)."""
        return None

    def update(self, inp: TaskInput) -> TaskOutput:
        """One cycle at vehicle time ``inp.t``."""
        rates = self._rates(inp)
        speed = self._speed(inp)
        if self._i < 0:
            out = self.hover.update(inp)
            if not out.hover_reached or out.done:
                return replace(out, hover_reached=False)
            self._base_yaw = self.hover.yaw
            self._next(inp.t)
        phase, kind, level = self._plan[self._i]
        el = inp.t - self._t_phase
        if kind == "steady":
            return self._steady_cycle(inp, phase, el, speed, rates)
        if kind == "thrust":
            return self._thrust_cycle(inp, phase, el, level)
        return self._rot_cycle(inp, phase, el, int(kind[4:]), level, rates)

    # ------------------------------------------------------------------ parts
    def _hold(self, inp: TaskInput, yaw: float) -> TaskOutput:
        self.hover.yaw = yaw
        return self.hover.update(inp)

    def _steady_cycle(self, inp: TaskInput, phase: str, el: float, speed: float, rates: Vec3) -> TaskOutput:
        assert self._base_yaw is not None
        out = self._hold(inp, self._base_yaw)
        zr = out.z[0]
        self._z_hover = zr if self._z_hover is None else self._z_hover + 0.05 * (zr - self._z_hover)
        p = self.p
        rate = self._rate_lowpass(inp.t, max(abs(w) for w in rates))
        ok = speed < p.steady_speed and rate < p.steady_rate and el >= 0.5
        if self._steady.update(inp.t, ok, p.steady_hold):
            if phase == "verify_done":
                return replace(out, phase=phase, hover_reached=False, done=True, reason="complete")
            self._z_ref = self._z_hover
            self._next(inp.t)
        elif el > p.steady_timeout:
            return replace(out, phase=phase, hover_reached=False, done=True,
                           reason=f"abort: verify: not steady within {p.steady_timeout:g} s in {phase} (speed "
                                  f"{speed:.2f} m/s, limit {p.steady_speed:g}; low-passed largest body rate "
                                  f"{rate:.2f} rad/s, limit {p.steady_rate:g})")
        return replace(out, phase=phase, hover_reached=False)

    def _rot_cycle(self, inp: TaskInput, phase: str, el: float, axis: int, level: float,
                   rates: Vec3) -> TaskOutput:
        assert self._base_yaw is not None
        amp = self.amplitudes[axis]
        yaw = wrap_angle(self._base_yaw + (level * amp if axis == 2 else 0.0))
        out = self._hold(inp, yaw)
        eta = list(out.attitude)
        if axis < 2:
            lim = self.loop.gains.max_tilt
            eta[axis] = min(max(eta[axis] + level * amp, -lim), lim)
        p = self.p
        err, rate = self._filtered(inp.t, abs(wrap_angle(inp.euler[axis] - eta[axis])), abs(rates[axis]))
        limit = max(p.settle_tolerance * amp, p.settle_floor)
        ok = err < limit and rate < p.settle_rate and el >= p.min_window
        res = TaskOutput(out.z, (eta[0], eta[1], eta[2]), phase, out.target, False)
        if p.window is not None:  # fixed lengths from the desired body
            if el >= p.window[axis]:
                self._next(inp.t)
            return res
        if self._settled.update(inp.t, ok, p.settle_hold):
            self._next(inp.t)
        elif el > p.window_timeout:
            return replace(res, done=True,
                           reason=f"abort: verify: {phase} ({AXES[axis]} step to {level * amp:+.3f} rad) never "
                                  f"settled within {p.window_timeout:g} s (low-passed |eta - eta*| {err:.3f} rad, "
                                  f"limit {limit:.3f}; |rate| {rate:.3f} rad/s, limit {p.settle_rate:g})")
        return res

    def _thrust_cycle(self, inp: TaskInput, phase: str, el: float, level: float) -> TaskOutput:
        assert self._base_yaw is not None and self._z_ref is not None
        integral = self.loop.integral[2]
        out = self._hold(inp, self._base_yaw)
        self.loop.integral[2] = integral  # the vertical loop is off: its integral is kept for the hover after
        zr = min(max(self._z_ref + level * self.dz, 0.0), self.loop.max_thrust)
        if el >= self.thrust_len:
            self._next(inp.t)
        return TaskOutput((zr, 0.0, 0.0, 0.0), out.attitude, phase, out.target, False)

    def _filtered(self, t: float, err: float, rate: float) -> tuple[float, float]:
        """|η − η*| [rad] and |ω| [rad/s] of the stepped axis through a first-order low-pass (reset per window)."""
        if self._lp is None or self._lp_t is None:
            self._lp = (err, rate)
        else:
            tau = self.p.settle_filter
            a = 1.0 if tau <= 0.0 else 1.0 - math.exp(-min(max(t - self._lp_t, 0.0), 1.0) / tau)
            self._lp = (self._lp[0] + a * (err - self._lp[0]), self._lp[1] + a * (rate - self._lp[1]))
        self._lp_t = t
        return self._lp

    def _next(self, t: float) -> None:
        if 0 <= self._i < len(self._plan):
            ph = self._plan[self._i][0]
            if ph.startswith("verify_") and self._plan[self._i][1] != "steady":
                self.windows.append((ph, self._t_phase, t))
        self._i += 1
        self._t_phase = t
        self._steady = _Steady()
        self._settled = _Steady()
        self._lp = None
        self._lp_t = None

    # ------------------------------------------------------------------ measurements
    def _rates(self, inp: TaskInput) -> Vec3:
        if inp.rates is not None:
            return inp.rates
        prev, self._prev_euler = self._prev_euler, inp.euler
        dt = inp.t - self._t_last if self._t_last is not None else 0.0
        if prev is None or dt <= 0.0:
            return (0.0, 0.0, 0.0)
        d = [wrap_angle(a - b) / dt for a, b in zip(inp.euler, prev, strict=True)]
        return (d[0], d[1], d[2])

    def _rate_lowpass(self, t: float, rate: float) -> float:
        """The largest |ω| [rad/s] through a 0.5 s first-order low-pass (vehicle time)."""
        if self._rate_lp is None or self._rate_t is None:
            self._rate_lp = rate
        else:
            self._rate_lp += (1.0 - math.exp(-min(max(t - self._rate_t, 0.0), 1.0) / 0.5)) * (rate - self._rate_lp)
        self._rate_t = t
        return self._rate_lp

    def _speed(self, inp: TaskInput) -> float:
        v = math.sqrt(sum(x * x for x in inp.velocity))
        dt = inp.t - self._t_last if self._t_last is not None else 0.0
        self._t_last = inp.t
        if self._speed_lp is None:
            self._speed_lp = v
        else:
            self._speed_lp += (1.0 - math.exp(-min(max(dt, 0.0), 1.0) / 1.0)) * (v - self._speed_lp)
        return self._speed_lp

