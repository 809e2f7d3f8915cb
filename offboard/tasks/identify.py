"""The identification task: small body-rate steps per axis flown from a safe, settled hover (``offboard identify``).

Sequence (phase names as logged in the CSV ``phase`` column and the summary's ``phases``)::

    takeoff / goto             HoverTask climbs to (or flies to) the hover point
    settle                     hover attitude hold until the hover is *steady* for ``settle_hold`` seconds
                               (speed, tilt, body rate and position error below the settle limits); not steady
                               within ``settle_timeout`` → done, "abort: refused: not in a steady hover …"
    step_<axis>_<k>            the excitation on one axis (k = 1 … repeats): ``body_rates`` sent directly,
                               doublet (+A for L, −A for L, then 0 for L) or step-and-return (+A for L, 0 for L);
                               the sign alternates between repeats so that the drifts cancel; the other two
                               axes get the rate of an attitude hold towards the hover's η* (below)
    return_<axis>_<k>          back to the hover attitude and point (IDA-PBC attitude hold of the HoverTask) for
                               at least ``settle_time`` and until steady again
    ... roll, pitch, yaw ...   then done, "complete"

On any excursion beyond the abort limits once the hover point has been reached (tilt, body rate, horizontal
distance or height from the hover point) the task ends at once: done, reason "abort: …", and the app leaves to the
autopilot's hold (PX4 Hold, ArduPilot BRAKE → LAND).

What the other two axes get during a step: neither a plain zero rate nor the IDA-PBC-derived rate, but the
rate of a proportional attitude hold towards the hover task's η* (``hold_gain`` [1/s] per axis, the autopilot's
own attitude-loop structure, ω_j = k_j (η*_j − η_j)). The fit of one axis needs only that axis's setpoint and
response, and the autopilot's rate loops are per axis, so what the other axes get does not enter it — but it
decides whether the vehicle stays put. Measured against the emulator: with zero rate on roll and pitch the
3.6 s yaw doublet drifted 1 m off the hover point (a residual tilt of 0.02 rad is 0.2 m/s² with nothing to
correct it) and tripped the excursion limit, at 2× real time on both personalities. The IDA-PBC-derived rate
would go through the rate-loop model that is being identified (its T_r and integrator replica), and the app's
hook takes all three rates from the task anyway (it resets its replica while it does). ``hold_gain = 0`` on an
axis sends it a zero rate.

The body rates for the settle and abort checks are the input's ``rates`` when :class:`~offboard.tasks.TaskInput`
carries them, else ω = T(η)⁻¹ η̇ from the Euler angles of two successive cycles. A doublet's peak attitude
change is about A · L (:meth:`IdentifyParams.peak_tilt`): keep it well below ``max_tilt``.

Frames: positions world NED [m] in the autopilot's local frame, Euler ZYX [rad], body rates body FRD [rad/s],
times on the vehicle clock [s].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from offboard.physics.params import ParameterError
from offboard.physics.rotations import Vec3, euler_rate_matrix_inverse, wrap_angle
from offboard.tasks.base import TaskInput, TaskOutput
from offboard.tasks.hover import HoverTask

__all__ = ["AXES", "IdentifyParams", "IdentifyTask", "body_rates_from_euler", "step_phases"]

AXES = ("roll", "pitch", "yaw")
SHAPES = ("doublet", "step")


def _vec3(name: str, v: Any, lo: float, hi: float, unit: str) -> Vec3:
    """A number or 3 numbers in [lo, hi] as a Vec3 (a single number applies to every axis)."""
    vals = [v] * 3 if isinstance(v, int | float) and not isinstance(v, bool) else v
    try:
        t = tuple(float(x) for x in vals)
    except (TypeError, ValueError):
        raise ParameterError(f"identify {name} must be a number or 3 numbers (roll, pitch, yaw) [{unit}], "
                             f"got {v!r}") from None
    if len(t) != 3 or not all(math.isfinite(x) and lo <= x <= hi for x in t):
        raise ParameterError(f"identify {name} must be 3 numbers in [{lo:g}, {hi:g}] {unit} (roll, pitch, yaw), "
                             f"got {v!r}")
    return (t[0], t[1], t[2])


@dataclass(frozen=True)
class IdentifyParams:
    """Parameters of the identification flight (``[identify]`` of ``config/tasks/identify.toml``).

    Parameters
    ----------
    amplitude : Vec3
        Body-rate step amplitude A [rad/s] per axis (roll, pitch, yaw), in [0, 2]; 0 skips that axis.
    step_length : Vec3
        L [s] per axis, in [0.05, 5]: each part of the excitation lasts L (about 4 of the axis's expected 63 %
        rise times lets the response settle within a part).
    shape : str
        "doublet" (+A, −A, 0, each L) or "step" (+A, 0, each L: step and return).
    repeats : int
        Excitations per axis, 1 … 10 (the sign alternates).
    settle_time : float
        Least time [s] back in the hover attitude hold between two excitations, in [0.2, 30].
    settle_hold : float
        Time [s] the settle limits must hold without a break to count as a steady hover, in [0.1, 10].
    settle_timeout : float
        Longest wait [s] for a steady hover (after reaching the hover point, and after each excitation), in
        [1, 120]; beyond it the task ends with "abort: …".
    reach_timeout : float
        Longest time [s] from the start for the hover task to reach its hover point, in [5, 600].
    settle_speed : float
        Largest filtered speed [m/s] of a steady hover: the drift bound (over one excitation the vehicle moves
        about speed × 3 L, which must stay inside ``max_excursion``), not a precision figure.
    settle_tilt : float
        Largest filtered tilt [rad] of a steady hover. The stepped axis gets no attitude hold during its
        excitation, so a tilt at its start is held for the whole excitation and accelerates the vehicle sideways
        (g × tilt: at 0.08 rad and 0.9 s of roll doublet, 0.7 m/s and 0.3 m); 0.12 let one PX4-like run leave
        the excursion limit, 0.06 refused one in five (docs/realworld.md).
    settle_rate : float
        Largest filtered body rate [rad/s] (any axis) of a steady hover (each window starts near rest; the fit
        simulates from the first measured rate, so a rate at the start does not bias it).
    settle_position : float
        Largest filtered distance [m] from the hover point of a steady hover (the excursion limits keep their
        margin).
    settle_filter : float
        Time constant [s] of the first-order low-pass each settle figure is judged through, in [0, 5]: a GPS-aided
        estimate jumps at every fix (PX4 SIH: 0.24 m/s velocity spread), and the raw figures of such an estimate
        never held the old 0.15 m/s / 0.2 m limits for 0.5 s (identify refused on SITL). 0: raw samples.
    max_tilt : float
        Abort limit [rad] on the tilt (angle of the thrust axis from vertical), in (0, 0.8].
    max_rate : float
        Abort limit [rad/s] on any body rate, above the largest amplitude.
    max_excursion : float
        Abort limit [m] on the horizontal distance from the hover point: a hover on a GPS-aided estimate swings
        0.5–0.7 m (PX4 SIH: 0.68 m from the estimate), and an excitation adds its own drift.
    max_vertical : float
        Abort limit [m] on the height difference from the hover point.
    hold_gain : Vec3
        Gain k [1/s] per axis, in [0, 10], of the attitude hold the axes *not* being stepped get
        (ω_j = k_j (η*_j − η_j), clamped to ``hold_rate``); 0 sends that axis a zero rate.
    hold_rate : float
        Largest rate [rad/s] of that hold, in (0, 2].
    """

    amplitude: Vec3 = (0.5, 0.5, 0.4)
    step_length: Vec3 = (0.3, 0.3, 1.2)
    shape: str = "doublet"
    repeats: int = 2
    settle_time: float = 1.5
    settle_hold: float = 0.5
    settle_timeout: float = 20.0
    reach_timeout: float = 120.0
    settle_speed: float = 0.4
    settle_tilt: float = 0.08
    settle_rate: float = 0.2
    settle_position: float = 0.4
    settle_filter: float = 0.5
    max_tilt: float = 0.35
    max_rate: float = 2.0
    max_excursion: float = 1.5
    max_vertical: float = 0.5
    hold_gain: Vec3 = (4.0, 4.0, 1.5)
    hold_rate: float = 0.5

    def __post_init__(self) -> None:
        amp = _vec3("amplitude", self.amplitude, 0.0, 2.0, "rad/s")
        if max(amp) <= 0.0:
            raise ParameterError("identify amplitude is 0 on every axis: give at least one axis a step [rad/s]")
        object.__setattr__(self, "amplitude", amp)
        length = _vec3("step_length", self.step_length, 0.05, 5.0, "s")
        object.__setattr__(self, "step_length", length)
        object.__setattr__(self, "hold_gain", _vec3("hold_gain", self.hold_gain, 0.0, 10.0, "1/s"))
        if self.shape not in SHAPES:
            raise ParameterError(f"identify shape must be one of {', '.join(SHAPES)}, got {self.shape!r}")
        if isinstance(self.repeats, bool) or not isinstance(self.repeats, int) or not 1 <= self.repeats <= 10:
            raise ParameterError(f"identify repeats must be an integer in 1..10, got {self.repeats!r}")

        def chk(name: str, lo: float, hi: float, unit: str) -> float:
            v = getattr(self, name)
            try:
                f = float(v)
            except (TypeError, ValueError):
                raise ParameterError(f"identify {name} must be a number [{unit}], got {v!r}") from None
            if isinstance(v, bool) or not (math.isfinite(f) and lo <= f <= hi):
                raise ParameterError(f"identify {name} must be in [{lo:g}, {hi:g}] {unit}, got {v!r}")
            object.__setattr__(self, name, f)
            return f

        chk("settle_time", 0.2, 30.0, "s")
        chk("settle_hold", 0.1, 10.0, "s")
        chk("settle_timeout", 1.0, 120.0, "s")
        chk("reach_timeout", 5.0, 600.0, "s")
        chk("settle_speed", 0.01, 2.0, "m/s")
        chk("settle_filter", 0.0, 5.0, "s")
        tilt = chk("settle_tilt", 0.005, 0.5, "rad")
        rate = chk("settle_rate", 0.005, 2.0, "rad/s")
        pos = chk("settle_position", 0.01, 5.0, "m")
        max_tilt = chk("max_tilt", 0.01, 0.8, "rad")
        max_rate = chk("max_rate", 0.01, 6.0, "rad/s")
        max_exc = chk("max_excursion", 0.01, 20.0, "m")
        chk("max_vertical", 0.01, 10.0, "m")
        chk("hold_rate", 0.01, 2.0, "rad/s")
        if tilt >= max_tilt:
            raise ParameterError(f"identify settle_tilt {tilt:g} rad must be below max_tilt {max_tilt:g} rad "
                                 "(a steady hover must be inside the abort limits)")
        if rate >= max_rate:
            raise ParameterError(f"identify settle_rate {rate:g} rad/s must be below max_rate {max_rate:g} rad/s")
        if pos >= max_exc:
            raise ParameterError(f"identify settle_position {pos:g} m must be below max_excursion {max_exc:g} m")
        if self.settle_position >= self.max_vertical:
            raise ParameterError(f"identify settle_position {pos:g} m must be below max_vertical "
                                 f"{self.max_vertical:g} m")

    def peak_tilt(self, axis: int) -> float:
        """Attitude change [rad] one excitation of ``axis`` would give with an ideal rate loop: A · L."""
        return self.amplitude[axis] * self.step_length[axis]

    def excitation(self, axis: int, elapsed: float, sign: float = 1.0) -> float | None:
        """Rate setpoint [rad/s] of ``axis`` at ``elapsed`` [s] into its excitation; None once it is over."""
        a, L = sign * self.amplitude[axis], self.step_length[axis]
        parts = (a, -a, 0.0) if self.shape == "doublet" else (a, 0.0)
        k = int(elapsed // L) if elapsed >= 0.0 else 0
        return parts[k] if k < len(parts) else None


def step_phases(params: IdentifyParams) -> list[tuple[str, int, int]]:
    """(phase name, axis index, repeat number) of every excitation, in flight order (axes with A = 0 skipped)."""
    return [(f"step_{AXES[i]}_{k}", i, k) for i in range(3) if params.amplitude[i] > 0.0
            for k in range(1, params.repeats + 1)]


def body_rates_from_euler(euler: Vec3, euler_prev: Vec3, dt: float) -> Vec3:
    """Body rates ω [rad/s] (FRD) from two ZYX Euler samples ``dt`` [s] apart: ω = T(η)⁻¹ η̇ at the midpoint."""
    rate = ((euler[0] - euler_prev[0]) / dt, (euler[1] - euler_prev[1]) / dt,
            wrap_angle(euler[2] - euler_prev[2]) / dt)
    mid = (0.5 * (euler[0] + euler_prev[0]), 0.5 * (euler[1] + euler_prev[1]), 0.0)
    W = euler_rate_matrix_inverse(mid)
    return (W[0][0] * rate[0] + W[0][1] * rate[1] + W[0][2] * rate[2],
            W[1][0] * rate[0] + W[1][1] * rate[1] + W[1][2] * rate[2],
            W[2][0] * rate[0] + W[2][1] * rate[1] + W[2][2] * rate[2])


class IdentifyTask:
    """Rate steps per axis in a steady hover, with refusal and abort limits (see the module docstring).

    Parameters
    ----------
    hover : HoverTask
        Take-off / hover part; it holds the hover point and attitude between the excitations and gives z_ρ
        (the thrust) throughout.
    params : IdentifyParams
    """

    name = "identify"

    def __init__(self, hover: HoverTask, params: IdentifyParams) -> None:
        if not isinstance(params, IdentifyParams):
            raise ParameterError(f"identify task needs IdentifyParams, got {type(params).__name__}")
        self.hover = hover
        self.p = params
        self.plan = step_phases(params)
        self.phase = "start"
        self.index = 0  # next / current excitation in self.plan
        self.t_start: float | None = None
        self.t_phase = 0.0
        self.steady_since: float | None = None
        self.hover_point: Vec3 | None = None
        self.windows: list[tuple[str, float, float]] = []  # (phase, start, end) [s] of the excitations flown
        self.reason = ""
        self._prev: tuple[float, Vec3] | None = None
        self._figures: tuple[float, float, float, float] | None = None  # filtered (speed, tilt, rate, distance)
        self._fig_t: float | None = None
        self._rates: Vec3 = (0.0, 0.0, 0.0)

    hover_figures = False
    heading = None  # no heading target: the excitations need the hover attitude

    def set_heading(self, yaw: float) -> str:
        """Refused: the identification flies from its own hover attitude."""
        return f"IDA_ATT_Y refused: task {self.name} has no heading target"

    @property
    def reached_at(self) -> float | None:
        """None: the identification ends by itself."""
        return None

    # ------------------------------------------------------------------ measurements
    def _measure_rates(self, inp: TaskInput) -> Vec3:
        """Body rates [rad/s]: the input's own when it has them, else from the Euler angles of two cycles."""
        given = getattr(inp, "rates", None)
        if given is not None:
            self._rates = (float(given[0]), float(given[1]), float(given[2]))
        elif self._prev is not None and inp.t - self._prev[0] > 1e-4:
            self._rates = body_rates_from_euler(inp.euler, self._prev[1], inp.t - self._prev[0])
        self._prev = (inp.t, inp.euler)
        return self._rates

    @staticmethod
    def _tilt(euler: Vec3) -> float:
        return math.acos(max(-1.0, min(1.0, math.cos(euler[0]) * math.cos(euler[1]))))

    def _steady(self, inp: TaskInput, rates: Vec3) -> bool:
        """Filtered speed, tilt, body rate and position error all within the settle limits."""
        p = self.p
        assert self.hover_point is not None
        raw = (math.sqrt(sum(v * v for v in inp.velocity)), self._tilt(inp.euler), max(abs(w) for w in rates),
               math.dist(inp.position, self.hover_point))
        if self._figures is None or self._fig_t is None or p.settle_filter <= 0.0:
            self._figures = raw
        else:
            a = 1.0 - math.exp(-min(max(inp.t - self._fig_t, 0.0), 1.0) / p.settle_filter)
            f = self._figures
            self._figures = (f[0] + a * (raw[0] - f[0]), f[1] + a * (raw[1] - f[1]), f[2] + a * (raw[2] - f[2]),
                             f[3] + a * (raw[3] - f[3]))
        self._fig_t = inp.t
        speed, tilt, rate, dist = self._figures
        return speed < p.settle_speed and tilt < p.settle_tilt and rate < p.settle_rate and dist < p.settle_position

    def _why_unsteady(self) -> str:
        """The filtered settle figures last seen, each with its limit."""
        p = self.p
        if self._figures is None:
            return "no figures yet"
        s, t, r, d = self._figures
        return (f"seen speed {s:.2f} m/s (< {p.settle_speed:g}), tilt {t:.3f} rad (< {p.settle_tilt:g}), rate "
                f"{r:.3f} rad/s (< {p.settle_rate:g}), position {d:.2f} m (< {p.settle_position:g})")

    def _excursion(self, inp: TaskInput, rates: Vec3) -> str | None:
        """The first abort limit exceeded, as a message; None when all hold."""
        p = self.p
        assert self.hover_point is not None
        tilt = self._tilt(inp.euler)
        if tilt > p.max_tilt:
            return f"tilt {tilt:.3f} rad beyond the limit {p.max_tilt:g} rad"
        i = max(range(3), key=lambda k: abs(rates[k]))
        if abs(rates[i]) > p.max_rate:
            return f"{AXES[i]} rate {rates[i]:+.2f} rad/s beyond the limit {p.max_rate:g} rad/s"
        h = math.hypot(inp.position[0] - self.hover_point[0], inp.position[1] - self.hover_point[1])
        if h > p.max_excursion:
            return f"{h:.2f} m from the hover point horizontally, beyond the limit {p.max_excursion:g} m"
        dz = inp.position[2] - self.hover_point[2]
        if abs(dz) > p.max_vertical:
            return f"{abs(dz):.2f} m {'below' if dz > 0 else 'above'} the hover point, beyond {p.max_vertical:g} m"
        return None

    # ------------------------------------------------------------------ the task
    def _set(self, phase: str, t: float) -> None:
        self.phase = phase
        self.t_phase = t
        self.steady_since = None

    def _end(self, out: TaskOutput, t: float, reason: str) -> TaskOutput:
        self.reason = reason
        if self.windows and math.isnan(self.windows[-1][2]):  # ended during an excitation: close its window
            self.windows[-1] = (self.windows[-1][0], self.windows[-1][1], t)
        self.phase = "done"
        return replace(out, phase="abort" if reason.startswith("abort") else "done", done=True, reason=reason,
                       body_rates=None)

    def _hold_steady(self, inp: TaskInput, rates: Vec3, least: float) -> bool:
        """True once steady for ``settle_hold`` s, at least ``least`` s into the phase."""
        if not self._steady(inp, rates):
            self.steady_since = None
            return False
        if self.steady_since is None:
            self.steady_since = inp.t
        return inp.t - self.t_phase >= least and inp.t - self.steady_since >= self.p.settle_hold

    def update(self, inp: TaskInput) -> TaskOutput:
        """One cycle at vehicle time ``inp.t`` [s]."""
        p = self.p
        rates = self._measure_rates(inp)
        if self.t_start is None:
            self.t_start = inp.t
        out = self.hover.update(inp)  # z_ρ and the hover attitude hold, every cycle
        if self.phase == "done":
            return replace(out, phase="done", done=True, reason=self.reason)
        if self.phase == "start":
            if not out.hover_reached:
                if inp.t - self.t_start > p.reach_timeout:
                    return self._end(out, inp.t, f"abort: refused: not in a steady hover: the hover point was not "
                                                 f"reached within reach_timeout {p.reach_timeout:g} s")
                return replace(out, hover_reached=False)
            self.hover_point = self.hover.target
            self._set("settle", inp.t)
        out = replace(out, hover_reached=False)
        why = self._excursion(inp, rates)
        if why is not None:
            return self._end(out, inp.t, f"abort: {why} during {self.phase}")
        if self.phase == "settle" or self.phase.startswith("return_"):
            if self._hold_steady(inp, rates, 0.0 if self.phase == "settle" else p.settle_time):
                if self.index >= len(self.plan):
                    return self._end(out, inp.t, "complete")
                self._set(self.plan[self.index][0], inp.t)
                self.windows.append((self.phase, inp.t, math.nan))
            elif inp.t - self.t_phase > p.settle_timeout + (0.0 if self.phase == "settle" else p.settle_time):
                if self.phase == "settle":
                    return self._end(out, inp.t, (
                        f"abort: refused: not in a steady hover within settle_timeout {p.settle_timeout:g} s "
                        f"(limits: speed {p.settle_speed:g} m/s, tilt {p.settle_tilt:g} rad, rate "
                        f"{p.settle_rate:g} rad/s, position {p.settle_position:g} m, for {p.settle_hold:g} s, "
                        f"filtered {p.settle_filter:g} s; {self._why_unsteady()})"))
                return self._end(out, inp.t, f"abort: not steady again within {p.settle_timeout:g} s in {self.phase} "
                                             f"({self._why_unsteady()})")
            else:
                return replace(out, phase=self.phase)
        # an excitation
        name, axis, k = self.plan[self.index]
        sign = 1.0 if k % 2 == 1 else -1.0
        u = p.excitation(axis, inp.t - self.t_phase, sign)
        if u is None:
            self.windows[-1] = (name, self.windows[-1][1], inp.t)
            self.index += 1
            self._set(f"return_{AXES[axis]}_{k}", inp.t)
            return replace(out, phase=self.phase)
        sp = [0.0, 0.0, 0.0]
        for j in range(3):
            if j == axis:
                sp[j] = u
            else:  # attitude hold towards the hover's η* on the axes not being stepped
                err = out.attitude[j] - inp.euler[j]
                if j == 2:
                    err = wrap_angle(err)
                sp[j] = max(-p.hold_rate, min(p.hold_rate, p.hold_gain[j] * err))
        return replace(out, phase=name, body_rates=(sp[0], sp[1], sp[2]))
