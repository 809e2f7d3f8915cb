"""What the emulated autopilot measures and reports: optional noise, latency, estimator wander; the F/T sensor.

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
from collections import deque
from dataclasses import dataclass

from offboard.physics.rotations import Quat, Vec3, quat_multiply
from sim.autopilot.core import Estimate

__all__ = ["Estimator", "ForceTorqueSensor", "SensorParams"]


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

    def update(self, t: float, pos: Vec3, vel: Vec3, q: Quat, rates: Vec3) -> Estimate:
        """Estimate at time ``t`` [s] from the true state (call at the control rate)."""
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
