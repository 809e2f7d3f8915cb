"""Rotations: ZYX Euler angles, rotation matrices, the Euler-rate map T(η) and quaternions.

Conventions (see ``docs/conventions.md``):

* World frame NED, body frame FRD.
* η = (φ, θ, ψ) are ZYX (yaw-pitch-roll) Euler angles [rad]; ``R(η) = Rz(ψ) Ry(θ) Rx(φ)`` maps body
  vectors to world vectors.
* ``η̇ = T(η) ω`` with ω the body rates (FRD) [rad/s].
* Quaternions are (w, x, y, z), unit norm, and rotate body vectors into the world frame (MAVLink order).

All functions take and return plain Python floats and tuples: they are used inside the control loop,
where per-element numpy indexing would dominate the cost. They accept any sequence (lists, tuples,
numpy arrays).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]
Quat = tuple[float, float, float, float]

_PI = math.pi
_TWO_PI = 2.0 * math.pi


def wrap_angle(a: float) -> float:
    """Wrap an angle [rad] to the interval (−π, π]."""
    if -_PI < a <= _PI:
        return a
    w = math.fmod(a + _PI, _TWO_PI)
    if w <= 0.0:
        w += _TWO_PI
    return w - _PI


def rotation_matrix(euler: Sequence[float]) -> Mat3:
    """Body-to-world rotation matrix ``R(η) = Rz(ψ) Ry(θ) Rx(φ)`` for ZYX Euler angles [rad]."""
    phi, theta, psi = euler
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    return (
        (ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp),
        (ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp),
        (-st, sf * ct, cf * ct),
    )


def euler_rate_matrix(euler: Sequence[float]) -> Mat3:
    """``T(η)`` such that ``η̇ = T(η) ω`` (ω body rates FRD). Singular at θ = ±π/2."""
    phi, theta, _ = euler
    sf, cf = math.sin(phi), math.cos(phi)
    ct = math.cos(theta)
    tt = math.tan(theta)
    return ((1.0, sf * tt, cf * tt), (0.0, cf, -sf), (0.0, sf / ct, cf / ct))


def euler_rate_matrix_inverse(euler: Sequence[float]) -> Mat3:
    """``T(η)⁻¹`` such that ``ω = T⁻¹ η̇``; defined for every attitude."""
    phi, theta, _ = euler
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    return ((1.0, 0.0, -st), (0.0, cf, sf * ct), (0.0, -sf, cf * ct))


def euler_rate_matrix_dot(euler: Sequence[float], euler_rates: Sequence[float]) -> Mat3:
    """Time derivative ``Ṫ(η, η̇)`` of :func:`euler_rate_matrix`."""
    phi, theta, _ = euler
    dphi, dtheta, _ = euler_rates
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    tt = st / ct
    sec2 = 1.0 / (ct * ct)
    return (
        (0.0, cf * dphi * tt + sf * dtheta * sec2, -sf * dphi * tt + cf * dtheta * sec2),
        (0.0, -sf * dphi, -cf * dphi),
        (0.0, cf * dphi / ct + sf * st * dtheta * sec2, -sf * dphi / ct + cf * st * dtheta * sec2),
    )


def quat_from_euler(euler: Sequence[float]) -> Quat:
    """Unit quaternion (w, x, y, z) of the ZYX Euler angles [rad] (body-to-world)."""
    phi, theta, psi = euler
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_from_quat(q: Sequence[float]) -> Vec3:
    """ZYX Euler angles (φ, θ, ψ) [rad] of a quaternion (w, x, y, z); it need not be normalised.

    θ is clamped to [−π/2, π/2] against rounding; ψ and φ lie in (−π, π].
    """
    w, x, y, z = q
    n = w * w + x * x + y * y + z * z
    if n <= 0.0 or not math.isfinite(n):
        raise ValueError(f"quaternion {tuple(q)} has no direction; expected a unit (w, x, y, z)")
    s = 2.0 / n
    sinp = s * (w * y - z * x)
    sinp = 1.0 if sinp > 1.0 else (-1.0 if sinp < -1.0 else sinp)
    phi = math.atan2(s * (w * x + y * z), 1.0 - s * (x * x + y * y))
    theta = math.asin(sinp)
    psi = math.atan2(s * (w * z + x * y), 1.0 - s * (y * y + z * z))
    return (phi, theta, psi)


def quat_to_rotation(q: Sequence[float]) -> Mat3:
    """Body-to-world rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return (
        (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
        (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
        (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)),
    )


def quat_multiply(a: Sequence[float], b: Sequence[float]) -> Quat:
    """Hamilton product ``a ⊗ b`` of quaternions (w, x, y, z)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )
