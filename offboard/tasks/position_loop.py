"""The position loop (PID, world NED) that picks the thrust z_ρ [N] and η* [rad] for the hover-like tasks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

from offboard.physics.params import ParameterError
from offboard.physics.rotations import Vec3, rotation_matrix, wrap_angle

__all__ = ["PositionGains", "PositionLoop", "attitude_for_force"]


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
    fx, fy, fz = float(force[0]), float(force[1]), float(force[2])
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
    sphi = -by if -by < 1.0 else 1.0  # max(−1, min(1, −b_y)), as the builtins compare
    phi = math.asin(sphi if sphi > -1.0 else -1.0)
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
    attitude_ratio : float
        The horizontal loop runs on the desired body's attitude, so its natural frequency √kp_xy [rad/s] is kept
        at most ω_att / ``attitude_ratio``, ω_att = min √(K_P,ii / N_ii) over roll and pitch [rad/s]: a slow
        desired body (large N) gets a proportionally slower horizontal loop (:meth:`for_attitude`). The default
        2.5 leaves the gains as they are down to ω_att = 3.7 rad/s (N = 1 I with K_P = 16 N m/rad: 4 rad/s);
        0 turns the cap off.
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
    attitude_ratio: float = 2.5

    def __post_init__(self) -> None:
        for name in ("kp_xy", "kd_xy", "ki_xy", "kp_z", "kd_z", "ki_z", "integral_limit", "max_tilt", "max_accel",
                     "attitude_ratio"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v < 0.0:
                raise ParameterError(f"position loop {name} must be finite and >= 0, got {getattr(self, name)!r}")
        if not 0.0 < self.max_tilt < 1.2:
            raise ParameterError(f"max_tilt must be in (0, 1.2) rad, got {self.max_tilt}")

    def for_attitude(self, omega_att: float) -> tuple[PositionGains, float]:
        """These gains with the horizontal ones slowed for a desired attitude of natural frequency ``omega_att``
        [rad/s] (see ``attitude_ratio``), and the frequency scale s ≤ 1 used: kp_xy·s², kd_xy·s, ki_xy·s³ (the
        same loop shape, s times slower). Unchanged (s = 1) when ``attitude_ratio`` is 0 or the attitude is fast
        enough."""
        w = math.sqrt(self.kp_xy)
        if self.attitude_ratio <= 0.0 or w <= 0.0 or not math.isfinite(omega_att) or omega_att <= 0.0:
            return self, 1.0
        s = min(1.0, omega_att / (self.attitude_ratio * w))
        if s >= 1.0:
            return self, 1.0
        return replace(self, kp_xy=self.kp_xy * s * s, kd_xy=self.kd_xy * s, ki_xy=self.ki_xy * s ** 3), s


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
        # written out per axis in plain floats: the operations, and their order, of the loop over the axes
        # (min / max as the builtins compare, so every result keeps its bits)
        g = self.gains
        if self._t is None:
            dt = 0.0
        else:
            dt = t - self._t
            dt = 0.0 if dt < 0.0 else dt
            dt = 0.1 if dt > 0.1 else dt
        self._t = t
        body_damping = self.ff / self.mass  # k̄_T / m_d [1/s]
        integral = self.integral
        amax = g.max_accel
        acc = [0.0, 0.0, 0.0]
        kp, kd, ki = g.kp_xy, g.kd_xy, g.ki_xy
        for i in range(3):
            if i == 2:
                kd_z = g.kd_z - body_damping
                kp, kd, ki = g.kp_z, 0.0 if kd_z < 0.0 else kd_z, g.ki_z
            e = float(target[i]) - float(position[i])
            de = float(target_velocity[i]) - float(velocity[i])
            if ki > 0.0 and not freeze[i]:
                lim = g.integral_limit / ki
                v = integral[i] + e * dt
                v = -lim if -lim > v else v
                integral[i] = lim if lim < v else v
            a = kp * e + kd * de + ki * integral[i]
            a = -amax if -amax > a else a
            acc[i] = amax if amax < a else a
        m = self.mass
        force = (m * acc[0], m * acc[1], m * (acc[2] - self.gravity))
        self.last_force = force
        eta, _ = attitude_for_force(force, yaw, g.max_tilt)
        # G₁ = −R(η) e₃, the third column of rotation_matrix(euler) alone
        phi, theta, psi = euler
        sf, cf = math.sin(phi), math.cos(phi)
        st, ct = math.sin(theta), math.cos(theta)
        sp, cp = math.sin(psi), math.cos(psi)
        g0, g1, g2 = -(cf * st * cp + sf * sp), -(cf * st * sp - sf * cp), -(cf * ct)
        zr = force[0] * g0 + force[1] * g1 + force[2] * g2
        zr += self.ff * (g0 * target_velocity[0] + g1 * target_velocity[1] + g2 * target_velocity[2])
        zr = 0.0 if zr < 0.0 else zr
        mt = self.max_thrust
        return mt if mt < zr else zr, eta


def _ramp(start: Sequence[float], goal: Sequence[float], speed: float, elapsed: float) -> tuple[Vec3, Vec3]:
    """Point and velocity of a straight constant-speed path from start to goal after ``elapsed`` [s]."""
    d = [float(goal[i]) - float(start[i]) for i in range(3)]
    L = math.sqrt(sum(x * x for x in d))
    if L < 1e-9 or speed <= 0.0 or speed * elapsed >= L:
        return (float(goal[0]), float(goal[1]), float(goal[2])), (0.0, 0.0, 0.0)
    s = speed * elapsed / L
    u = [x / L * speed for x in d]
    return (start[0] + s * d[0], start[1] + s * d[1], start[2] + s * d[2]), (u[0], u[1], u[2])
