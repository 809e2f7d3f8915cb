"""What the emulated autopilot measures and reports: the realistic estimate error, or optional noise, latency,
estimator wander; the F/T sensor.

* :class:`RealWorld` / :class:`RealisticEstimator` (the emulator's default, ``--ideal`` turns it off): the
  estimate of a GPS-aided autopilot, per personality (``config/realworld/<autopilot>.toml``, every
  figure's source in docs/realworld.md). Per world axis the position error (estimate − truth) is the response of
  a second-order fusion filter (natural frequency ``bandwidth``, damping ``damping``) to a GPS error that changes
  only at the GPS fixes (``fix_rate``): a slow wander (Gauss–Markov, ``wander``, ``wander_tau``) plus a faster
  fix error (Gauss–Markov, ``fix_noise``, ``fix_tau``). The velocity error is the derivative of that position
  error (the filter's second state: integrating the estimated velocity gives the estimated position), not an
  independent noise. Attitude error: a small Gauss–Markov rotation; rate noise: white. The autopilot's own loops
  see this estimate at once; what it reports on MAVLink is ``latency`` older. It also gives the accuracy the
  autopilot reports (ESTIMATOR_STATUS / EKF_STATUS_REPORT). Every draw comes from the emulator's seeded
  generator, once per control-loop period of simulated time, so a lockstep flight repeats bit for bit.

* :class:`Estimator` turns the true state into the *estimate* the autopilot controls with and reports on MAVLink
  (ATTITUDE, LOCAL_POSITION_NED, ODOMETRY, ...): Gaussian noise on attitude [rad], rates [rad/s], position [m]
  and velocity [m/s]; a latency [s] (the estimate is the state of ``latency`` seconds ago); and an
  Ornstein–Uhlenbeck *wander* of the position (standard deviation ``wander`` [m], correlation time
  ``wander_tau`` [s]) like PX4 SIH's GPS-aided estimate, which strays 0.5–1 m from the truth. All off by default.
* :class:`ForceTorqueSensor`: the simulated force/torque sensor at the tool. It publishes MAVLink
  DEBUG_FLOAT_ARRAY (#350) with ``name = "FT_SENSOR"``, ``array_id = 1``, ``time_usec`` = simulated time [µs],
  ``data[0:3]`` = force [N] and ``data[3:6]`` = torque [N m]: the wrench applied BY the environment ON the tool,
  measured at the tool tip, in body FRD axes: the ceiling contact of eqs. 44–45 (no tip torque) plus any scripted
  ``[[tool_wrench]]`` of the world file (a force at the tip and a couple). To get the wrench at the CoG in the
  paper's form (46): f_e = R f (world NED) and τ_e = c + d × f (body FRD) with d the tool offset and c the
  measured couple data[3:6]. Default rate 100 Hz; sent as component 158 (MAV_COMP_ID_PERIPHERAL) of system 1.
"""

from __future__ import annotations

import math
import random
import tomllib
from collections import deque
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from offboard.physics.rotations import Quat, Vec3, quat_multiply
from sim.autopilot.core import Estimate

__all__ = ["Estimator", "ForceTorqueSensor", "RealWorld", "RealisticEstimator", "SensorParams", "load_real_world"]


@dataclass(frozen=True)
class SensorParams:
    """Noise standard deviations, latency and wander (SI units; 0 = off)."""

    attitude_noise: float = 0.0  # rad
    rate_noise: float = 0.0  # rad/s
    position_noise: float = 0.0  # m
    velocity_noise: float = 0.0  # m/s
    latency: float = 0.0  # s
    wander: float = 0.0  # m (standard deviation of the position wander)
    wander_tau: float = 20.0  # s
    ft_noise: float = 0.0  # N and N m

    def __post_init__(self) -> None:
        for k, v in self.__dict__.items():
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"sensor {k} must be finite and >= 0, got {v!r}")
        if self.wander_tau <= 0.0:
            raise ValueError("sensor wander_tau must be > 0 [s]")
        if self.latency > 1.0:
            raise ValueError(f"sensor latency must be <= 1 s, got {self.latency}")

    @classmethod
    def noisy(cls) -> SensorParams:
        """Typical small noise (a calm SITL)."""
        return cls(attitude_noise=0.002, rate_noise=0.005, position_noise=0.01, velocity_noise=0.01, ft_noise=0.05)


class Estimator:
    """Estimate = delayed, noisy, wandering truth (see the module docstring).

    Parameters
    ----------
    params : SensorParams
    rng : random.Random
        Seeded generator (``--seed``).
    """

    def __init__(self, params: SensorParams, rng: random.Random) -> None:
        self.p = params
        self.rng = rng
        self.wx = self.wy = self.wz = 0.0
        self._hist: deque[tuple[float, Estimate]] = deque()
        self._last_t: float | None = None
        self.exact = not (params.attitude_noise or params.rate_noise or params.position_noise
                          or params.velocity_noise or params.latency or params.wander)
        self.reported: Estimate | None = None  # what MAVLink reports: here the same as the autopilot's estimate

    def accuracy(self) -> tuple[float, float, float]:
        """(horizontal position [m], vertical position [m], velocity [m/s]) accuracy the autopilot reports."""
        p = self.p
        return (math.hypot(p.wander, p.position_noise), math.hypot(0.3 * p.wander, p.position_noise),
                p.velocity_noise)

    def test_ratios(self) -> tuple[float, float, float]:
        """(velocity, horizontal position, vertical position) innovation test ratios (0 with no error model)."""
        return (0.0, 0.0, 0.0)

    def update(self, t: float, pos: Vec3, vel: Vec3, q: Quat, rates: Vec3) -> Estimate:
        """Estimate at time ``t`` [s] from the true state (call at the control rate)."""
        self.reported = self._update(t, pos, vel, q, rates)
        return self.reported

    def _update(self, t: float, pos: Vec3, vel: Vec3, q: Quat, rates: Vec3) -> Estimate:
        if self.exact:
            return Estimate(pos, vel, q, rates)
        p, g = self.p, self.rng.gauss
        if p.wander:
            h = 0.0 if self._last_t is None else t - self._last_t
            a = math.exp(-h / p.wander_tau)
            s = p.wander * math.sqrt(max(0.0, 1.0 - a * a))
            self.wx, self.wy, self.wz = a * self.wx + s * g(0, 1), a * self.wy + s * g(0, 1), \
                a * self.wz + 0.3 * s * g(0, 1)
        self._last_t = t
        pn, vn, an, rn = p.position_noise, p.velocity_noise, p.attitude_noise, p.rate_noise
        pos_e = (pos[0] + self.wx + (g(0, pn) if pn else 0.0), pos[1] + self.wy + (g(0, pn) if pn else 0.0),
                 pos[2] + self.wz + (g(0, pn) if pn else 0.0))
        vel_e = (vel[0] + (g(0, vn) if vn else 0.0), vel[1] + (g(0, vn) if vn else 0.0),
                 vel[2] + (g(0, vn) if vn else 0.0))
        if an:
            dq = (1.0, 0.5 * g(0, an), 0.5 * g(0, an), 0.5 * g(0, an))
            qe = quat_multiply(q, dq)
            n = math.sqrt(sum(v * v for v in qe))
            q_e: Quat = (qe[0] / n, qe[1] / n, qe[2] / n, qe[3] / n)
        else:
            q_e = q
        rates_e = (rates[0] + g(0, rn), rates[1] + g(0, rn), rates[2] + g(0, rn)) if rn else rates
        est = Estimate(pos_e, vel_e, q_e, rates_e)
        if not p.latency:
            return est
        self._hist.append((t, est))
        out = self._hist[0][1]
        while self._hist and self._hist[0][0] <= t - p.latency:
            out = self._hist.popleft()[1]
        return out


def _vec(name: str, v: Any, lo: float, hi: float) -> tuple[float, float, float]:
    vals = [v] * 3 if isinstance(v, int | float) and not isinstance(v, bool) else v
    try:
        t = tuple(float(x) for x in vals)
    except (TypeError, ValueError):
        raise ValueError(f"real world {name} must be a number or 3 numbers, got {v!r}") from None
    if len(t) != 3 or not all(math.isfinite(x) and lo <= x <= hi for x in t):
        raise ValueError(f"real world {name} must be 3 numbers in [{lo:g}, {hi:g}], got {v!r}")
    return (t[0], t[1], t[2])


@dataclass(frozen=True)
class RealWorld:
    """The realistic world of one personality (``config/realworld/<autopilot>.toml``; SI units).

    Estimate (``[estimate]``; per world axis x, y, z NED where 3 numbers are given):

    fix_rate : float
        GPS fixes per second [Hz]: the GPS error changes only then.
    wander, wander_tau : 3 floats [m], float [s]
        Slow GPS error: Gauss–Markov standard deviation and correlation time.
    fix_noise, fix_tau : 3 floats [m], float [s]
        Faster GPS error between fixes: standard deviation and correlation time.
    bandwidth : 3 floats [rad/s]
        Natural frequency of the fusion filter per axis; ``damping`` its damping ratio.
    attitude_noise, attitude_tau : float [rad], float [s]
        Gauss–Markov error of each attitude axis.
    rate_noise : 3 floats [rad/s]
        White noise on the body rates (body FRD).
    latency : float [s]
        Age of what MAVLink reports (ATTITUDE …) against the estimate the autopilot flies on.
    accuracy_h, accuracy_v : float [m]
        The horizontal / vertical position accuracy the autopilot reports (ESTIMATOR_STATUS).

    Telemetry (``[telemetry]``): ``jitter`` [s], the largest offset of a streamed message from its slot (uniform).

    Rate loop (``[rate_loop]``; roll, pitch, yaw): ``lag`` [s] and ``dead_time`` [s] *end to end*, as the app's
    ``offboard identify`` fits them (setpoint stamp → reported rate). The emulator builds its loop from
    ``loop_lag`` [s] (the lag of the loop's own step response by the two-point method; default ``lag``) and a delay
    line on the rate setpoint of ``dead_time − pipeline``: ``pipeline`` [s] is the dead time the least-squares
    fit reads end to end with no delay line at all (the loop's shape: motor lag, PID, sampling; the report
    latency; the client's compute time), measured by ``make realworld`` — so no delay is counted twice
    (docs/realworld.md). ``px4_yaw_rate`` (PX4 only; default none): the yaw axis as PX4 main's own rate
    controller instead, MC_YAWRATE_P, MC_YAWRATE_I, MC_YAWRATE_K, MC_YR_INT_LIM and MC_YAW_TQ_CUTOFF [Hz]
    (:class:`sim.autopilot.control.PX4YawRate`; ``config/realworld/px4_sih.toml``).

    A file may start from another: ``base = "px4.toml"`` (relative to the file) takes every key of that file,
    and this file's keys replace them one by one.
    """

    name: str = "ideal"
    fix_rate: float = 5.0
    wander: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wander_tau: float = 30.0
    fix_noise: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fix_tau: float = 1.0
    bandwidth: tuple[float, float, float] = (1.0, 1.0, 1.0)
    damping: float = 0.8
    attitude_noise: float = 0.0
    attitude_tau: float = 1.0
    rate_noise: tuple[float, float, float] = (0.0, 0.0, 0.0)
    latency: float = 0.0
    accuracy_h: float = 0.0
    accuracy_v: float = 0.0
    jitter: float = 0.0
    lag: tuple[float, float, float] | None = None
    dead_time: tuple[float, float, float] = (0.0, 0.0, 0.0)
    loop_lag: tuple[float, float, float] | None = None
    pipeline: tuple[float, float, float] = (0.0, 0.0, 0.0)
    px4_yaw_rate: tuple[float, float, float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.px4_yaw_rate is not None:
            v = self.px4_yaw_rate
            ok = isinstance(v, list | tuple) and len(v) == 5 and all(
                isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in v)
            if not ok or not (0.0 <= v[0] <= 10.0 and 0.0 <= v[1] <= 10.0 and 0.0 < v[2] <= 10.0
                              and 0.0 <= v[3] <= 10.0 and 0.0 <= v[4] <= 1000.0):
                raise ValueError("real world px4_yaw_rate must be [MC_YAWRATE_P, MC_YAWRATE_I, MC_YAWRATE_K, "
                                 "MC_YR_INT_LIM, MC_YAW_TQ_CUTOFF Hz] with P, I, INT_LIM in [0, 10], K in (0, 10] "
                                 f"and the cutoff in [0, 1000] (0: no filter), e.g. [0.2, 0.1, 1.0, 0.3, 2.0]; "
                                 f"got {v!r}")
            object.__setattr__(self, "px4_yaw_rate", tuple(float(x) for x in v))
        for name in ("wander", "fix_noise", "rate_noise", "dead_time", "pipeline"):
            object.__setattr__(self, name, _vec(name, getattr(self, name), 0.0, 10.0))
        object.__setattr__(self, "bandwidth", _vec("bandwidth", self.bandwidth, 0.01, 100.0))
        if self.lag is not None:
            object.__setattr__(self, "lag", _vec("lag", self.lag, 0.005, 2.0))
        if self.loop_lag is not None:
            object.__setattr__(self, "loop_lag", _vec("loop_lag", self.loop_lag, 0.005, 2.0))
        for name, lo, hi in (("fix_rate", 0.1, 100.0), ("wander_tau", 0.1, 1e4), ("fix_tau", 0.01, 1e3),
                             ("damping", 0.05, 5.0), ("attitude_noise", 0.0, 0.5), ("attitude_tau", 0.01, 100.0),
                             ("latency", 0.0, 0.2), ("accuracy_h", 0.0, 100.0), ("accuracy_v", 0.0, 100.0),
                             ("jitter", 0.0, 0.05)):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"real world {name} must be in [{lo:g}, {hi:g}], got {v!r}")
            object.__setattr__(self, name, float(v))

    def rate_loop(self) -> tuple[tuple[float, float, float], tuple[float, float, float]] | None:
        """(two-point lag [s], delay line [s]) per axis the emulated rate loop is built with; None without ``lag``.

        The delay line is the end-to-end dead time less what the fit reads without one (``pipeline``)."""
        if self.lag is None:
            return None
        d, p = self.dead_time, self.pipeline
        line = (max(d[0] - p[0], 0.0), max(d[1] - p[1], 0.0), max(d[2] - p[2], 0.0))
        return (self.loop_lag or self.lag, line)


_SECTIONS = {"estimate": ("fix_rate", "wander", "wander_tau", "fix_noise", "fix_tau", "bandwidth", "damping",
                          "attitude_noise", "attitude_tau", "rate_noise", "latency", "accuracy_h", "accuracy_v"),
             "telemetry": ("jitter",), "rate_loop": ("lag", "dead_time", "loop_lag", "pipeline", "px4_yaw_rate")}


def load_real_world(path: str | Path) -> RealWorld:
    """Read a realistic-world file (sections ``[estimate]``, ``[telemetry]``, ``[rate_loop]``; see :class:`RealWorld`).

    Raises
    ------
    ValueError
        Missing file, bad TOML, an unknown section or key, or a value out of range (the message names it).
    """
    p = Path(path)
    kw = _real_world_keys(p, ())
    assert {f.name for f in fields(RealWorld)} >= set(kw)
    try:
        return RealWorld(**kw)
    except ValueError as exc:
        raise ValueError(f"real world file {p}: {exc}") from None


def _real_world_keys(p: Path, seen: tuple[Path, ...]) -> dict[str, Any]:
    """The RealWorld keywords of file ``p``: its ``base`` file's (recursively), replaced key by key by its own."""
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"real world file {p} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"real world file {p} is not valid TOML: {exc}") from None
    base = data.pop("base", None)
    kw: dict[str, Any] = {}
    if base is not None:
        if not isinstance(base, str):
            raise ValueError(f"real world file {p}: base must be a file name (e.g. \"px4.toml\"), got {base!r}")
        bp = (p.parent / base).resolve()
        if bp in seen or bp == p.resolve():
            raise ValueError(f"real world file {p}: base {base!r} starts a cycle of files")
        kw = _real_world_keys(bp, (*seen, p.resolve()))
    kw["name"] = str(data.pop("name", p.stem))
    data.pop("description", None)
    for sec, table in data.items():
        if sec not in _SECTIONS or not isinstance(table, dict):
            raise ValueError(f"real world file {p}: unknown section [{sec}]; known: {sorted(_SECTIONS)}")
        for k, v in table.items():
            if k not in _SECTIONS[sec]:
                raise ValueError(f"real world file {p} [{sec}]: unknown key {k!r}; known: {_SECTIONS[sec]}")
            kw[k] = v
    return kw


class _GaussMarkov:
    """First-order Gauss–Markov process of standard deviation ``sigma`` and correlation time ``tau`` [s]."""

    def __init__(self, sigma: float, tau: float, rng: random.Random) -> None:
        self.sigma, self.tau, self.rng = sigma, tau, rng
        self.x = rng.gauss(0.0, sigma) if sigma > 0.0 else 0.0

    def advance(self, h: float) -> float:
        if self.sigma > 0.0:
            a = math.exp(-h / self.tau)
            self.x = a * self.x + self.sigma * math.sqrt(1.0 - a * a) * self.rng.gauss(0.0, 1.0)
        return self.x


class RealisticEstimator:
    """The estimate of a GPS-aided autopilot (see the module docstring and :class:`RealWorld`).

    Parameters
    ----------
    world : RealWorld
    rng : random.Random
        The emulator's seeded generator for the estimate.
    """

    def __init__(self, world: RealWorld, rng: random.Random) -> None:
        self.w = world
        self.rng = rng
        self.exact = False
        self._slow = [_GaussMarkov(world.wander[i], world.wander_tau, rng) for i in range(3)]
        self._fast = [_GaussMarkov(world.fix_noise[i], world.fix_tau, rng) for i in range(3)]
        self._att = [_GaussMarkov(world.attitude_noise, world.attitude_tau, rng) for _ in range(3)]
        self.gps = [self._slow[i].x + self._fast[i].x for i in range(3)]  # GPS error of the last fix [m]
        self.p_err = list(self.gps)  # position error of the estimate [m], world NED
        self.v_err = [0.0, 0.0, 0.0]  # its derivative [m/s]
        self._t: float | None = None
        self._next_fix = 0.0
        self._hist: deque[tuple[float, Estimate]] = deque()
        self.reported: Estimate | None = None
        # per axis, the fusion filter's wn² and 2 ζ wn [1/s², 1/s] (computed as update's expression groups them)
        bw = world.bandwidth
        self._k = tuple(bw[i] * bw[i] for i in range(3))
        self._c = tuple(2.0 * world.damping * bw[i] for i in range(3))
        self._rate_noisy = max(world.rate_noise) > 0.0
        # the attitude error's factors (exp(−h/τ), σ √(1 − a²)) by step h [s]: a control period takes few values
        self._att_factors: dict[float, tuple[float, float]] = {}

    def update(self, t: float, pos: Vec3, vel: Vec3, q: Quat, rates: Vec3) -> Estimate:
        """The autopilot's estimate at ``t`` [s] (call once per control-loop period); sets :attr:`reported`."""
        w, g = self.w, self.rng.gauss
        h = 0.0 if self._t is None else min(max(t - self._t, 0.0), 0.1)
        self._t = t
        if t >= self._next_fix:  # a GPS fix: the GPS error moves on
            dt_fix = 1.0 / w.fix_rate
            self.gps = [self._slow[i].advance(dt_fix) + self._fast[i].advance(dt_fix) for i in range(3)]
            self._next_fix = t + dt_fix if self._next_fix <= t - dt_fix else self._next_fix + dt_fix
        # the fusion filter per axis: p'' = wn² (gps − p) − 2 ζ wn p'; the velocity error is p'
        gp, pe, ve, kk, cc = self.gps, self.p_err, self.v_err, self._k, self._c
        v0 = ve[0] + (kk[0] * (gp[0] - pe[0]) - cc[0] * ve[0]) * h
        v1 = ve[1] + (kk[1] * (gp[1] - pe[1]) - cc[1] * ve[1]) * h
        v2 = ve[2] + (kk[2] * (gp[2] - pe[2]) - cc[2] * ve[2]) * h
        p0 = pe[0] + v0 * h
        p1 = pe[1] + v1 * h
        p2 = pe[2] + v2 * h
        ve[0], ve[1], ve[2] = v0, v1, v2
        pe[0], pe[1], pe[2] = p0, p1, p2
        pos_e = (pos[0] + p0, pos[1] + p1, pos[2] + p2)
        vel_e = (vel[0] + v0, vel[1] + v1, vel[2] + v2)
        if w.attitude_noise:
            # the three Gauss–Markov attitude errors (_GaussMarkov.advance, written out: the same numbers and draws)
            fac = self._att_factors.get(h)
            if fac is None:
                if len(self._att_factors) > 64:
                    self._att_factors.clear()
                a = math.exp(-h / w.attitude_tau)
                fac = self._att_factors[h] = (a, w.attitude_noise * math.sqrt(1.0 - a * a))
            a, sg = fac
            m0, m1, m2 = self._att
            m0.x = a0 = a * m0.x + sg * g(0.0, 1.0)
            m1.x = a1 = a * m1.x + sg * g(0.0, 1.0)
            m2.x = a2 = a * m2.x + sg * g(0.0, 1.0)
            # q ⊗ (1, a/2) (offboard.physics.rotations.quat_multiply), normalised
            qw, qx, qy, qz = q
            bx, by, bz = 0.5 * a0, 0.5 * a1, 0.5 * a2
            ew = qw * 1.0 - qx * bx - qy * by - qz * bz
            ex = qw * bx + qx * 1.0 + qy * bz - qz * by
            ey = qw * by - qx * bz + qy * 1.0 + qz * bx
            ez = qw * bz + qx * by - qy * bx + qz * 1.0
            n = math.sqrt(ew * ew + ex * ex + ey * ey + ez * ez)
            q_e: Quat = (ew / n, ex / n, ey / n, ez / n)
        else:
            q_e = q
        if self._rate_noisy:
            rn = w.rate_noise
            rates_e = (rates[0] + g(0.0, rn[0]), rates[1] + g(0.0, rn[1]), rates[2] + g(0.0, rn[2]))
        else:
            rates_e = rates
        est = Estimate(pos_e, vel_e, q_e, rates_e)
        if w.latency <= 0.0:
            self.reported = est
            return est
        self._hist.append((t, est))
        out = self._hist[0][1]
        while self._hist and self._hist[0][0] <= t - w.latency + 1e-9:
            out = self._hist.popleft()[1]
        self.reported = out
        return est

    def accuracy(self) -> tuple[float, float, float]:
        """(horizontal position [m], vertical position [m], velocity [m/s]) accuracy the autopilot reports."""
        w = self.w
        return (w.accuracy_h, w.accuracy_v, math.hypot(*(w.bandwidth[i] * w.fix_noise[i] for i in range(2))))

    def test_ratios(self) -> tuple[float, float, float]:
        """(velocity, horizontal position, vertical position) innovation test ratios: (innovation / (5 σ))²,
        σ the fix error (PX4's gate is 5 σ; ArduPilot reports the same kind of normalised ratio, < 1 passes)."""
        w, gp, pe = self.w, self.gps, self.p_err
        sh = max(math.hypot(w.fix_noise[0], w.fix_noise[1]), 1e-3)
        sv = max(w.fix_noise[2], 1e-3)
        rh = (math.hypot(gp[0] - pe[0], gp[1] - pe[1]) / (5.0 * sh)) ** 2
        rv = (abs(gp[2] - pe[2]) / (5.0 * sv)) ** 2
        vel = math.sqrt(sum(v * v for v in self.v_err)) / max(5.0 * self.accuracy()[2], 1e-3)
        return (vel * vel, rh, rv)


class ForceTorqueSensor:
    """The tool's force/torque sensor (see the module docstring for the MAVLink message and frames)."""

    def __init__(self, noise: float, rng: random.Random) -> None:
        self.noise = noise
        self.rng = rng

    def measure(self, force_tip_body: Vec3, torque_tip_body: Vec3 = (0.0, 0.0, 0.0)
                ) -> tuple[float, float, float, float, float, float]:
        """(fx, fy, fz [N], tx, ty, tz [N m]) at the tip, body FRD, applied by the environment on the tool."""
        f, c = force_tip_body, torque_tip_body
        n = self.noise
        if not n:
            return (f[0], f[1], f[2], c[0], c[1], c[2])
        g = self.rng.gauss
        return (f[0] + g(0, n), f[1] + g(0, n), f[2] + g(0, n), c[0] + g(0, n), c[1] + g(0, n), c[2] + g(0, n))
