"""The emulated autopilot's inner loops: PX4-normalised mixer, body-rate PID, attitude and position loops.

Frames: world NED, body FRD, quaternions (w, x, y, z) body → world. Torques [N m] body FRD, thrust [N] along −z_b.

Mixer
-----
PX4 builds an effectiveness matrix from the rotor geometry, inverts it and normalises it. :class:`Mixer` does the
same from the vehicle file: the physical inverse ``A⁻¹`` (rotor thrust per unit (ρ, τ_x, τ_y, τ_z)) expressed in
relative rotor thrust (fraction of ``max_thrust``), with the roll and pitch columns scaled together so that the
larger column norm is √(n/2), the yaw column so that its largest entry is 1 and the thrust column so that its
entries average 1. For the 1 kg quad X of ``quad_x.toml`` this gives exactly PX4's 4001 mix
``u1 = −0.707 r + 0.707 p + y + T`` … (see ``docs/autopilot-facts.md``), and one normalised unit is 2.0 N m of roll or
pitch, 0.32 N m of yaw and 20 N of thrust. The relative thrust u_i is turned into the motor command x_i through
the inverse of the thrust curve f x² + (1 − f) x (PX4's THR_MDL_FAC). Saturation: roll/pitch are kept (scaled
down only if their spread exceeds the range), the collective is shifted to fit them, and yaw gets what is left.

Rate loop
---------
PID per axis on the body rates, run at ``rate_hz`` (default 500 Hz) with the torque held between runs. The
proportional gain is *calibrated* at construction (bisection on a one-axis model with the vehicle's inertia,
its motor lag and the same sample rates) so that the 63 % rise time of a small rate step equals the
personality's time constant (vehicle file ``[rate_loop]``); the integral gain is ``Kp / (10 T_c)``. Measured on
the full emulator (rigid body + rotors + mixer, hovering, 0.2 rad/s steps; ``tests/sim/test_autopilot_rate_loop``
asserts ±15 % and prints them), for ``quad_x.toml``:

===========  ==============  ==============  ==============
personality  roll [s]        pitch [s]       yaw [s]
===========  ==============  ==============  ==============
px4          0.076 (0.075)   0.076 (0.075)   0.401 (0.40)
ardupilot    0.031 (0.030)   0.031 (0.030)   0.151 (0.15)
===========  ==============  ==============  ==============

(targets in brackets; the extra ~1 ms is the step arriving within the 2 ms control period). ArduPilot's real loop
integrates body-rate inputs into an attitude target; the emulator feeds them to the rate loop directly, with the
time constants measured on ArduPilot SITL.

Realistic world (the emulator's default, :class:`sim.sensors.RealWorld`): the loop is given a *lag* and a *dead
time* per axis instead. The gain is calibrated so that the loop's own step response, read as a first order plus
dead time by the two-point method (T = 1.5 (t₆₃ − t₂₈), d = t₆₃ − T), has that lag (:func:`calibrate_fopdt`),
behind a delay line on the rate setpoint of the given dead time (the realistic world's file sets both so that
the end-to-end response is the measured one, docs/realworld.md).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from offboard.config.airframe import Airframe
from offboard.physics.rotations import Quat, Vec3, quat_from_euler

__all__ = ["AttitudeController", "Mixer", "PX4YawRate", "PositionController", "RateController", "calibrate_fopdt",
           "calibrate_rate_gain"]


class Mixer:
    """PX4-style normalised quad mixer built from the vehicle geometry (see the module docstring).

    Parameters
    ----------
    airframe : Airframe
        Rotor positions, spins, max thrust, torque coefficient and thrust model factor.
    """

    def __init__(self, airframe: Airframe) -> None:
        n = 4
        tmax = airframe.max_thrust
        A = np.zeros((4, 4))  # rows: rho, tau_x, tau_y, tau_z; columns: rotor thrust [N]
        for i, ((rx, ry, _rz), s) in enumerate(zip(airframe.rotor_positions, airframe.rotor_spin, strict=True)):
            A[:, i] = (1.0, -ry, rx, s * airframe.torque_coefficient)
        M = np.linalg.inv(A * tmax)  # relative thrust per unit (rho [N], tau [N m]); rows rotors
        roll, pitch, yaw, thr = M[:, 1], M[:, 2], M[:, 3], M[:, 0]
        rp_scale = math.sqrt(n / 2.0) / max(np.linalg.norm(roll), np.linalg.norm(pitch))
        yaw_scale = 1.0 / float(np.max(np.abs(yaw)))
        thr_scale = 1.0 / float(np.mean(thr))
        self._set_columns(np.column_stack([roll * rp_scale, pitch * rp_scale, yaw * yaw_scale, thr * thr_scale]),
                          airframe.thrust_model_factor)
        # physical value of one normalised unit: torque [N m] per unit r, p, y; thrust [N] per unit T
        self.unit_roll = rp_scale
        self.unit_pitch = rp_scale
        self.unit_yaw = yaw_scale
        self.unit_thrust = thr_scale
        self.max_thrust = tmax

    @classmethod
    def from_columns(cls, columns: np.ndarray, thrust_model_factor: float) -> Mixer:
        """A mixer of the given normalised columns (4 rows, one per motor: roll, pitch, yaw, thrust), with the
        same saturation as the airframe's; ``unit_*`` and ``max_thrust`` are NaN (no physical scale is known)."""
        m = cls.__new__(cls)
        m._set_columns(np.asarray(columns, dtype=float), thrust_model_factor)
        m.unit_roll = m.unit_pitch = m.unit_yaw = m.unit_thrust = m.max_thrust = math.nan
        return m

    def _set_columns(self, columns: np.ndarray, thrust_model_factor: float) -> None:
        if columns.shape != (4, 4) or not np.all(np.isfinite(columns)):
            raise ValueError(f"mixer columns must be a finite 4 x 4 matrix (motors x roll, pitch, yaw, thrust), "
                             f"got shape {columns.shape}")
        self.columns = columns
        self._c = tuple(tuple(float(v) for v in row) for row in columns)
        self._f = thrust_model_factor

    def hover_thrust(self, mass: float, gravity: float) -> float:
        """Normalised collective [0..1] that balances ``m g`` (PX4 SIH: 0.4905 for the 1 kg quad)."""
        return mass * gravity / self.unit_thrust

    def wrench_to_normalized(self, thrust: float, torque: Vec3) -> tuple[float, float, float, float]:
        """(r, p, y, T) normalised from thrust ρ [N] and body torque [N m]."""
        return (torque[0] / self.unit_roll, torque[1] / self.unit_pitch, torque[2] / self.unit_yaw,
                thrust / self.unit_thrust)

    def mix(self, r: float, p: float, y: float, T: float) -> tuple[list[float], list[float]]:
        """Motor commands x_i [0..1] and relative thrusts u_i [0..1] for normalised r, p, y, T (saturated)."""
        (c00, c01, c02, c03), (c10, c11, c12, c13), (c20, c21, c22, c23), (c30, c31, c32, c33) = self._c
        # the four motors written out: the same arithmetic, comparisons and tie order as min(), max() and the loops
        rp0, rp1, rp2, rp3 = c00 * r + c01 * p, c10 * r + c11 * p, c20 * r + c21 * p, c30 * r + c31 * p
        lo = rp0
        if rp1 < lo:
            lo = rp1
        if rp2 < lo:
            lo = rp2
        if rp3 < lo:
            lo = rp3
        hi = rp0
        if rp1 > hi:
            hi = rp1
        if rp2 > hi:
            hi = rp2
        if rp3 > hi:
            hi = rp3
        span = hi - lo
        if span > 1.0:
            k = 1.0 / span
            rp0, rp1, rp2, rp3 = rp0 * k, rp1 * k, rp2 * k, rp3 * k
            lo, hi = lo * k, hi * k
        # collective shift so that roll/pitch fit in [0, 1]
        if -lo > T:
            T = -lo
        elif 1.0 - hi < T:
            T = 1.0 - hi
        b0, b1, b2, b3 = rp0 + c03 * T, rp1 + c13 * T, rp2 + c23 * T, rp3 + c33 * T
        # yaw gets the largest fraction that keeps every motor in range
        k = 1.0
        for base, cy in ((b0, c02), (b1, c12), (b2, c22), (b3, c32)):
            d = cy * y
            if d > 0.0 and base + d > 1.0:
                k = min(k, (1.0 - base) / d)
            elif d < 0.0 and base + d < 0.0:
                k = min(k, -base / d)
        k = max(k, 0.0)
        u = [_unit(b0 + c02 * y * k), _unit(b1 + c12 * y * k), _unit(b2 + c22 * y * k), _unit(b3 + c32 * y * k)]
        f = self._f
        if f <= 1e-9:
            return u, u
        b = 1.0 - f
        x = [2.0 * v / (b + math.sqrt(b * b + 4.0 * f * v)) if v > 0.0 else 0.0 for v in u]
        return x, u


def _unit(v: float) -> float:
    """``min(1.0, max(0.0, v))``, as those builtins compare (NaN and −0.0 give 0.0)."""
    v = v if v > 0.0 else 0.0
    return v if v < 1.0 else 1.0


def _rise_time(kp: float, ki: float, J: float, tau_m: float, dt: float, n_ctrl: int, step: float = 0.2) -> float:
    """63 % rise time [s] of a one-axis rate loop (PI at dt*n_ctrl, motor lag tau_m, inertia J)."""
    a = math.exp(-dt / tau_m) if tau_m > 0.0 else 0.0
    w = 0.0
    tau = 0.0  # actual torque after the motor lag
    cmd = 0.0
    integ = 0.0
    target = 0.632 * step
    prev_t, prev_w = 0.0, 0.0
    hc = dt * n_ctrl
    for k in range(int(3.0 / dt)):
        if k % n_ctrl == 0:
            e = step - w
            integ += ki * e * hc
            cmd = kp * e + integ
        tau = cmd + (tau - cmd) * a
        w += tau / J * dt
        t = (k + 1) * dt
        if w >= target:
            return prev_t + (target - prev_w) / (w - prev_w) * (t - prev_t)
        prev_t, prev_w = t, w
    return math.inf


def _step_response(kp: float, ki: float, J: float, tau_m: float, dt: float, n_ctrl: int,
                   horizon: float, until: float = math.inf) -> list[float]:
    """Unit-step response (rate [rad/s] at each physics step) of the one-axis loop of :func:`_rise_time`, over
    ``horizon`` [s] or up to the first sample ≥ ``until`` (what a crossing of any level up to it needs: the
    two-point method stops at 63.2 %, a tenth of the horizon its bisection used to simulate)."""
    a = math.exp(-dt / tau_m) if tau_m > 0.0 else 0.0
    w = tau = cmd = integ = 0.0
    hc = dt * n_ctrl
    out = []
    for k in range(int(horizon / dt)):
        if k % n_ctrl == 0:
            e = 1.0 - w
            integ += ki * e * hc
            cmd = kp * e + integ
        tau = cmd + (tau - cmd) * a
        w += tau / J * dt
        out.append(w)
        if w >= until:
            break
    return out


_T28, _T63 = 0.283, 0.632  # the two-point method's levels, of the final value


def _two_point(resp: list[float], dt: float) -> tuple[float, float]:
    """(lag T, dead time d) [s] of a unit-step response by the two-point method (28.3 % and 63.2 % times)."""
    def cross(level: float) -> float:
        prev = 0.0
        for k, y in enumerate(resp):
            if y >= level:
                return (k + (level - prev) / (y - prev)) * dt if y != prev else (k + 1) * dt
            prev = y
        return math.inf
    t28, t63 = cross(_T28), cross(_T63)
    lag = 1.5 * (t63 - t28)
    return lag, t63 - lag


@lru_cache(maxsize=64)
def calibrate_fopdt(J: float, tau_m: float, lag: float, dt: float, n_ctrl: int) -> tuple[float, float]:
    """(Kp [N m s/rad], d_shape [s]): the gain whose loop reads as a first order of lag ``lag`` [s] by the
    two-point method, and the dead time that reading shows (Ki = Kp / (10 · 63 % rise time))."""
    lo, hi = 1e-4 * J / lag, 1e3 * J / lag
    for _ in range(50):
        mid = math.sqrt(lo * hi)
        resp = _step_response(mid, 0.0, J, tau_m, dt, n_ctrl, 20.0 * lag + 0.2, _T63)
        if _two_point(resp, dt)[0] > lag:
            lo = mid
        else:
            hi = mid
    kp = math.sqrt(lo * hi)
    _, d = _two_point(_step_response(kp, 0.0, J, tau_m, dt, n_ctrl, 20.0 * lag + 0.2, _T63), dt)
    return kp, max(d, 0.0)


@lru_cache(maxsize=64)
def calibrate_rate_gain(J: float, tau_m: float, time_constant: float, dt: float, n_ctrl: int) -> float:
    """Proportional rate gain Kp [N m s/rad] whose 63 % rise time equals ``time_constant`` [s].

    The plant is one body axis of inertia ``J`` [kg m²] behind a first-order motor lag ``tau_m`` [s], physics
    step ``dt`` [s], controller every ``n_ctrl`` steps, Ki = Kp / (10 T_c).
    """
    lo, hi = 1e-4 * J / time_constant, 1e3 * J / time_constant
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        tr = _rise_time(mid, mid / (10.0 * time_constant), J, tau_m, dt, n_ctrl)
        if tr > time_constant:
            lo = mid
        else:
            hi = mid
    return math.sqrt(lo * hi)


@dataclass
class _Axis:
    kp: float
    ki: float
    integ: float = 0.0
    limit: float = 1.0  # integrator limit [N m]


class RateController:
    """Body-rate PI loop per axis, gains calibrated to the personality's closed-loop time constants.

    Parameters
    ----------
    airframe : Airframe
        Inertia (diagonal used), motor lag.
    time_constants : Vec3
        Target 63 % rise times [s] (roll, pitch, yaw).
    dt : float
        Physics step [s].
    n_ctrl : int
        The loop runs every ``n_ctrl`` physics steps.
    """

    def __init__(self, airframe: Airframe, time_constants: Vec3, dt: float, n_ctrl: int,
                 dead_times: Vec3 | None = None) -> None:
        J = airframe.inertia
        self.hc = dt * n_ctrl
        self.time_constants = tuple(time_constants)
        self.delay_lines: list[deque[float]] = []
        if dead_times is None:  # the ideal loop: a 63 % rise time per axis, no dead time
            self.axes = [
                _Axis(kp, kp / (10.0 * tc), limit=0.3)
                for kp, tc in (
                    (calibrate_rate_gain(J[i][i], airframe.motor_time_constant, tc, dt, n_ctrl), tc)
                    for i, tc in enumerate(time_constants)
                )
            ]
            self.shape_dead_times: Vec3 = (0.0, 0.0, 0.0)
            return
        axes, shape = [], []
        for i, lag in enumerate(time_constants):  # realistic: lag by the two-point reading, then a delay line
            kp, d_shape = calibrate_fopdt(J[i][i], airframe.motor_time_constant, lag, dt, n_ctrl)
            axes.append(_Axis(kp, kp / (10.0 * (lag + d_shape)), limit=0.3))
            shape.append(d_shape)
            n = max(round(dead_times[i] / self.hc), 0)
            self.delay_lines.append(deque([0.0] * n))
        self.axes = axes
        self.shape_dead_times = (shape[0], shape[1], shape[2])

    def reset(self) -> None:
        """Zero the integrators (on the ground, at arming)."""
        for a in self.axes:
            a.integ = 0.0

    def update(self, sp: Vec3, rates: Vec3, integrate: bool = True) -> Vec3:
        """Body torque [N m] (FRD) for rate setpoint ``sp`` and measured ``rates`` [rad/s]."""
        if self.delay_lines:  # the setpoint each axis's loop acts on: the one of its dead time ago
            delayed = []
            for line, x in zip(self.delay_lines, sp, strict=True):
                if line:
                    line.append(x)
                    x = line.popleft()
                delayed.append(x)
            sp = (delayed[0], delayed[1], delayed[2])
        h = self.hc
        a0, a1, a2 = self.axes
        s0, s1, s2 = sp
        w0, w1, w2 = rates
        e0, e1, e2 = s0 - w0, s1 - w1, s2 - w2
        if integrate:  # the three axes written out (the same arithmetic as a loop over them)
            a0.integ = _clamp(a0.integ + a0.ki * e0 * h, a0.limit)
            a1.integ = _clamp(a1.integ + a1.ki * e1 * h, a1.limit)
            a2.integ = _clamp(a2.integ + a2.ki * e2 * h, a2.limit)
        return (a0.kp * e0 + a0.integ, a1.kp * e1 + a1.integ, a2.kp * e2 + a2.integ)


class PX4YawRate:
    """A rate loop whose yaw axis is PX4 main's own mc_rate_control, the other two axes those of ``base``.

    Yaw is PX4's ``RateControl::update`` in the allocator's normalised units: u = K (P e + ∫ K I e dt) with
    e = ψ̇* − ψ̇ [rad/s], the integrator updated after the output with PX4's factor 1 − (e / 400°/s)² and clamped
    to ±MC_YR_INT_LIM; then ``MulticopterRateControl``'s yaw-torque low-pass (an AlphaFilter at
    MC_YAW_TQ_CUTOFF); returned in N m through the mixer's torque per normalised yaw unit (the allocator's scale,
    ``Mixer.unit_yaw``). A loop calibrated to a yaw *lag* (:class:`RateController`) buys the filter's delay with
    less gain: on PX4's SIH quad it realised 0.79 of the yaw acceleration the app asked, where the real PX4
    realised 0.99 (docs/verify.md). Roll and pitch stay ``base``'s: calibrated, they already match the real
    PX4's there (0.78–0.85 against 0.80).

    Parameters
    ----------
    base : RateController
        The loop of roll and pitch (its yaw axis is not used).
    unit_yaw : float
        Body yaw torque [N m] of one normalised yaw unit.
    h : float
        Loop period [s].
    gains : 5 floats
        MC_YAWRATE_P, MC_YAWRATE_I, MC_YAWRATE_K, MC_YR_INT_LIM (normalised), MC_YAW_TQ_CUTOFF [Hz] (0: no
        filter). PX4 main's defaults, as read from the SITL: (0.2, 0.1, 1.0, 0.3, 2.0); D and FF are 0 there.
    """

    def __init__(self, base: RateController, unit_yaw: float, h: float,
                 gains: tuple[float, float, float, float, float]) -> None:
        p, i, k, int_lim, cutoff = gains
        if not (math.isfinite(unit_yaw) and unit_yaw > 0.0 and math.isfinite(h) and h > 0.0):
            raise ValueError(f"PX4YawRate needs unit_yaw > 0 N m and h > 0 s, got {unit_yaw!r}, {h!r}")
        self.base = base
        self.unit_yaw = unit_yaw
        self.h = h
        self.kp = k * p
        self.ki = k * i
        self.int_lim = int_lim
        self.alpha = h / (1.0 / (2.0 * math.pi * cutoff) + h) if cutoff > 0.0 else 1.0  # PX4's AlphaFilter
        self.time_constants = base.time_constants
        self.shape_dead_times = base.shape_dead_times
        self.integ = 0.0  # normalised
        self.out = 0.0  # the filtered yaw torque, normalised

    def reset(self) -> None:
        """Zero the integrators and the yaw filter (on the ground, at arming)."""
        self.base.reset()
        self.integ = 0.0
        self.out = 0.0

    def update(self, sp: Vec3, rates: Vec3, integrate: bool = True) -> Vec3:
        """Body torque [N m] (FRD) for rate setpoint ``sp`` and measured ``rates`` [rad/s]."""
        tx, ty, _ = self.base.update(sp, rates, integrate)
        e = sp[2] - rates[2]
        u = self.kp * e + self.integ
        if integrate:
            f = e / _PX4_I_FACTOR_RATE
            f = max(0.0, 1.0 - f * f)
            self.integ = _clamp(self.integ + f * self.ki * e * self.h, self.int_lim)
        self.out += self.alpha * (u - self.out)
        return (tx, ty, self.out * self.unit_yaw)


_PX4_I_FACTOR_RATE = math.radians(400.0)  # rad/s: PX4's integrator factor falls to 0 at this rate error


def _clamp(x: float, limit: float) -> float:
    """``x`` limited to [−limit, limit] (an integrator's anti-windup)."""
    if x > limit:
        return limit
    if x < -limit:
        return -limit
    return x


class AttitudeController:
    """Quaternion attitude P loop → body-rate setpoint (PX4's MC_*_P, ArduPilot's ATC_ANG_*_P).

    Parameters
    ----------
    gains : Vec3
        P gains [1/s] roll, pitch, yaw.
    rate_limits : Vec3
        Rate setpoint limits [rad/s].
    """

    def __init__(self, gains: Vec3, rate_limits: Vec3) -> None:
        self.gains = gains
        self.limits = rate_limits

    def update(self, q: Quat, q_sp: Quat, feedforward: Vec3 = (0.0, 0.0, 0.0)) -> Vec3:
        """Rate setpoint [rad/s] (body FRD) that turns ``q`` towards ``q_sp`` (both body → world)."""
        w, x, y, z = q
        a, b, c, d = q_sp
        # q_err = q⁻¹ ⊗ q_sp (body-frame error)
        ew = w * a + x * b + y * c + z * d
        ex = w * b - x * a - y * d + z * c
        ey = w * c + x * d - y * a - z * b
        ez = w * d - x * c + y * b - z * a
        if ew < 0.0:
            ex, ey, ez = -ex, -ey, -ez
        out = []
        for g, lim, e, ff in zip(self.gains, self.limits, (ex, ey, ez), feedforward, strict=True):
            v = 2.0 * g * e + ff
            out.append(lim if v > lim else (-lim if v < -lim else v))
        return (out[0], out[1], out[2])


@dataclass
class PositionGains:
    """Position / velocity loop gains (PX4 MPC_* style)."""

    pos_xy: float = 0.95  # 1/s
    pos_z: float = 1.0  # 1/s
    vel_xy_p: float = 1.8  # 1/s
    vel_xy_i: float = 0.4  # 1/s²
    vel_z_p: float = 4.0  # 1/s
    vel_z_i: float = 2.0  # 1/s²
    vel_xy_max: float = 5.0  # m/s
    vel_up_max: float = 3.0  # m/s
    vel_down_max: float = 1.5  # m/s
    acc_xy_max: float = 5.0  # m/s²
    tilt_max: float = math.radians(35.0)


class PositionController:
    """Position → velocity → acceleration → (attitude, collective) for hold, brake, land and loiter.

    Parameters
    ----------
    mass, gravity : float
        [kg], [m/s²].
    hover_thrust : float
        Normalised collective the autopilot *believes* hovers (its parameter, e.g. MPC_THR_HOVER); the vertical
        integrator corrects the error.
    unit_thrust : float
        Physical thrust [N] of one normalised unit (from the mixer).
    gains : PositionGains
    """

    def __init__(self, mass: float, gravity: float, hover_thrust: float, gains: PositionGains | None = None) -> None:
        self.m = mass
        self.g = gravity
        self.hover_thrust = hover_thrust
        self.gains = gains or PositionGains()
        self.ix = self.iy = self.iz = 0.0

    def reset(self) -> None:
        self.ix = self.iy = self.iz = 0.0

    def velocity_setpoint(self, pos: Vec3, pos_sp: Vec3) -> Vec3:
        """Velocity setpoint [m/s] NED from the position error, limited."""
        g = self.gains
        vx = g.pos_xy * (pos_sp[0] - pos[0])
        vy = g.pos_xy * (pos_sp[1] - pos[1])
        vz = g.pos_z * (pos_sp[2] - pos[2])
        n = math.hypot(vx, vy)
        if n > g.vel_xy_max:
            vx, vy = vx * g.vel_xy_max / n, vy * g.vel_xy_max / n
        vz = max(-g.vel_up_max, min(g.vel_down_max, vz))
        return (vx, vy, vz)

    def attitude_thrust(self, vel: Vec3, vel_sp: Vec3, yaw_sp: float, h: float,
                        acc_ff: Vec3 = (0.0, 0.0, 0.0)) -> tuple[Quat, float]:
        """Attitude setpoint (quaternion) and normalised collective for a velocity setpoint, loop period ``h``."""
        g = self.gains
        ex, ey, ez = vel_sp[0] - vel[0], vel_sp[1] - vel[1], vel_sp[2] - vel[2]
        self.ix = max(-2.0, min(2.0, self.ix + g.vel_xy_i * ex * h))
        self.iy = max(-2.0, min(2.0, self.iy + g.vel_xy_i * ey * h))
        self.iz = max(-4.0, min(4.0, self.iz + g.vel_z_i * ez * h))
        ax = g.vel_xy_p * ex + self.ix + acc_ff[0]
        ay = g.vel_xy_p * ey + self.iy + acc_ff[1]
        az = g.vel_z_p * ez + self.iz + acc_ff[2]
        n = math.hypot(ax, ay)
        if n > g.acc_xy_max:
            ax, ay = ax * g.acc_xy_max / n, ay * g.acc_xy_max / n
        # specific thrust per unit mass, NED: f = a − g e3 (points up, i.e. negative z)
        fx, fy, fz = ax, ay, min(az - self.g, -0.1 * self.g)
        # tilt limit
        horiz = math.hypot(fx, fy)
        max_h = -fz * math.tan(g.tilt_max)
        if horiz > max_h:
            fx, fy = fx * max_h / horiz, fy * max_h / horiz
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        # body z axis (down) in world = −f/|f|, expressed in the heading frame
        cpsi, spsi = math.cos(yaw_sp), math.sin(yaw_sp)
        ux, uy, uz = -fx / norm, -fy / norm, -fz / norm
        hx = cpsi * ux + spsi * uy
        hy = -spsi * ux + cpsi * uy
        phi = math.asin(max(-1.0, min(1.0, -hy)))
        theta = math.atan2(hx, uz)
        q_sp = quat_from_euler((phi, theta, yaw_sp))
        collective = self.hover_thrust * norm / self.g
        return q_sp, max(0.0, min(1.0, collective))
