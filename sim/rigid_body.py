"""Quaternion rigid body of a quadrotor: the plant of paper eqs. (6)–(7), independent of the controller.

Equations (world frame NED, body frame FRD, origin at the centre of mass)::

    ẋ = v                                               position x [m], velocity v [m/s], world NED
    m v̇ = −ρ R e₃ + m g e₃ − drag ∘ v + f_e             thrust ρ [N] along −z_b, f_e [N] world NED
    q̇ = ½ q ⊗ (0, ω)                                     unit quaternion q = (w, x, y, z), body → world
    J ω̇ = −ω × Jω + τ̄ + τ_e                              body rates ω [rad/s], torques [N m], body FRD

``drag`` is a linear aerodynamic drag per *world* axis [N s/m] (paper Sec. V: k_drag = 0.5).

Integration is fixed-step classical RK4 on the 13 states; the quaternion is renormalised after every step.
The external wrench is a callable of the state, evaluated at every RK4 stage (contact forces depend on the
tool-tip position and velocity)::

    wrench(t, position, velocity, quaternion, rates) -> (force_world, torque_body)

with ``force_world`` [N] in world NED applied at the centre of mass and ``torque_body`` [N m] in body FRD about
the centre of mass (all arguments and results are tuples of floats). A ground contact, for instance, is just
another such callable (see :func:`sim.wrenches.sum_wrenches`). Optional fast path: if the callable also has a
method ``wrench_flat(t, s)`` taking the 13 flat states (position, velocity, quaternion, rates), :meth:`RigidBody.step`
calls that instead (it must return the same values; :class:`sim.contact.ToolContact` has one).

The inner loop is hand-unrolled scalar float code: numpy operations on 3-vectors cost about 1 µs each, which
would dominate the cost of a step.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from offboard.config.airframe import Airframe
from offboard.physics.params import ParameterError, VehicleParams, as_vector3
from offboard.physics.rotations import Mat3, Quat, Vec3, euler_from_quat, quat_from_euler, quat_to_rotation

__all__ = [
    "BodyState",
    "ControlFunction",
    "RigidBody",
    "RigidBodyParams",
    "Wrench",
    "WrenchFunction",
    "flat_wrench",
    "time_invariant",
]

Wrench = tuple[Vec3, Vec3]
"""(force [N] world NED at the CoG, torque [N m] body FRD about the CoG)."""

WrenchFunction = Callable[[float, Vec3, Vec3, Quat, Vec3], Wrench]
"""``wrench(t, position, velocity, quaternion, rates) -> (force_world, torque_body)``."""

ControlFunction = Callable[[float, Vec3, Vec3, Quat, Vec3, Vec3, Vec3], tuple[float, Vec3]]
"""``control(t, position, velocity, quaternion, rates, force_ext, torque_ext) -> (thrust, torque_body)``.

Evaluated at every RK4 stage by :meth:`RigidBody.step_controlled` (continuous control); ``force_ext`` and
``torque_ext`` are the external wrench at that stage (what a perfect wrench sensor would report)."""

_ZERO3: Vec3 = (0.0, 0.0, 0.0)
_PACK5 = struct.Struct("<5d").pack  # a step's inputs (dt, thrust, torque) as bytes: compared bit for bit
_PACK13 = struct.Struct("<13d").pack  # the 13 flat states as bytes


@dataclass(frozen=True)
class RigidBodyParams:
    """Mass properties and aerodynamic drag of the plant.

    Parameters
    ----------
    mass : float
        m [kg], > 0.
    inertia : 3×3, 3 or 9 numbers
        J [kg m²] about the CoG in body FRD; symmetric positive definite (full matrices are supported).
    drag : 3 numbers
        Linear aerodynamic drag per world axis [N s/m], ≥ 0; force = −drag ∘ v (world NED).
    gravity : float
        g [m/s²], > 0, along +z of the NED world frame.
    """

    mass: float
    inertia: Mat3
    drag: Vec3 = field(default=(0.0, 0.0, 0.0))
    gravity: float = 9.81

    def __post_init__(self) -> None:
        # Reuse the controller's validation of m, J and g (k_d is irrelevant to the plant).
        vp = VehicleParams(self.mass, self.inertia, 1.0, self.gravity)
        object.__setattr__(self, "mass", vp.mass)
        object.__setattr__(self, "inertia", vp.inertia)
        object.__setattr__(self, "gravity", vp.gravity)
        drag = as_vector3("rigid body drag", self.drag)
        if min(drag) < 0.0:
            raise ParameterError(f"rigid body drag must be >= 0 on every world axis [N s/m], got {drag}")
        object.__setattr__(self, "drag", drag)

    @classmethod
    def from_airframe(cls, airframe: Airframe, *, drag: Sequence[float] | None = None) -> RigidBodyParams:
        """Mass, inertia, drag and gravity of a vehicle file; ``drag`` [N s/m] overrides the file's."""
        return cls(airframe.mass, airframe.inertia, airframe.drag if drag is None else tuple(drag), airframe.gravity)

    @property
    def inertia_inverse(self) -> Mat3:
        """J⁻¹ [1/(kg m²)], body FRD."""
        inv = np.linalg.inv(np.array(self.inertia))
        return tuple(tuple(float(x) for x in row) for row in inv)  # type: ignore[return-value]


def _finite3(name: str, v: Sequence[float]) -> Vec3:
    try:
        t = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 numbers, got {v!r}") from None
    if len(t) != 3 or not all(math.isfinite(x) for x in t):
        raise ValueError(f"{name} must be 3 finite numbers, got {v!r}")
    return t  # type: ignore[return-value]


@dataclass(frozen=True)
class BodyState:
    """State of the rigid body.

    Parameters
    ----------
    position : 3 floats
        CoG position [m], world NED.
    velocity : 3 floats
        CoG velocity [m/s], world NED.
    quaternion : 4 floats
        Attitude (w, x, y, z), body → world; normalised at construction (must not be zero).
    rates : 3 floats
        Angular velocity ω [rad/s] of the body w.r.t. the world, in body FRD.
    """

    position: Vec3 = _ZERO3
    velocity: Vec3 = _ZERO3
    quaternion: Quat = (1.0, 0.0, 0.0, 0.0)
    rates: Vec3 = _ZERO3

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _finite3("position", self.position))
        object.__setattr__(self, "velocity", _finite3("velocity", self.velocity))
        object.__setattr__(self, "rates", _finite3("rates", self.rates))
        try:
            q = tuple(float(x) for x in self.quaternion)
        except (TypeError, ValueError):
            raise ValueError(f"quaternion must be 4 numbers (w, x, y, z), got {self.quaternion!r}") from None
        n = math.sqrt(sum(x * x for x in q)) if len(q) == 4 else float("nan")
        if not (math.isfinite(n) and n > 1e-12):
            raise ValueError(f"quaternion must be 4 finite numbers (w, x, y, z) with a non-zero norm, got {q!r}")
        object.__setattr__(self, "quaternion", (q[0] / n, q[1] / n, q[2] / n, q[3] / n))

    @classmethod
    def from_euler(
        cls,
        position: Sequence[float] = _ZERO3,
        velocity: Sequence[float] = _ZERO3,
        euler: Sequence[float] = _ZERO3,
        rates: Sequence[float] = _ZERO3,
    ) -> BodyState:
        """State with the attitude given as ZYX Euler angles η = (φ, θ, ψ) [rad]."""
        return cls(tuple(position), tuple(velocity), quat_from_euler(euler), tuple(rates))  # type: ignore[arg-type]

    def euler(self) -> Vec3:
        """ZYX Euler angles η = (φ, θ, ψ) [rad] of the attitude."""
        return euler_from_quat(self.quaternion)

    def rotation(self) -> Mat3:
        """Body → world rotation matrix R."""
        return quat_to_rotation(self.quaternion)

    def as_flat(self) -> tuple[float, ...]:
        """The 13 states (position, velocity, quaternion, rates) as one tuple."""
        return (*self.position, *self.velocity, *self.quaternion, *self.rates)


def _deriv(
    c: tuple[float, ...],
    s: Sequence[float],
    rho: float, u0: float, u1: float, u2: float,
    f: Sequence[float], e: Sequence[float],
) -> tuple[float, ...]:
    """Right-hand side of the 13 state equations (all scalar arithmetic).

    ``c`` = (1/m, g, drag_x, drag_y, drag_z, J (9, row-major), J⁻¹ (9, row-major)); ``s`` the 13 states;
    ρ [N]; τ̄ = (u0, u1, u2) [N m] body; ``f`` [N] world and ``e`` [N m] body the external wrench.
    """
    (im, g, dx, dy, dz, j00, j01, j02, j10, j11, j12, j20, j21, j22,
     i00, i01, i02, i10, i11, i12, i20, i21, i22) = c
    _, _, _, vx, vy, vz, qw, qx, qy, qz, wp, wq, wr = s
    f0, f1, f2 = f
    e0, e1, e2 = e
    # R e3 (third column of R(q)): the body z axis in world coordinates.
    b0 = 2.0 * (qx * qz + qw * qy)
    b1 = 2.0 * (qy * qz - qw * qx)
    b2 = 1.0 - 2.0 * (qx * qx + qy * qy)
    # J ω̇ = τ̄ + τ_e − ω × Jω
    h0 = j00 * wp + j01 * wq + j02 * wr
    h1 = j10 * wp + j11 * wq + j12 * wr
    h2 = j20 * wp + j21 * wq + j22 * wr
    m0 = u0 + e0 - (wq * h2 - wr * h1)
    m1 = u1 + e1 - (wr * h0 - wp * h2)
    m2 = u2 + e2 - (wp * h1 - wq * h0)
    return (
        vx, vy, vz,
        im * (-rho * b0 - dx * vx + f0),
        im * (-rho * b1 - dy * vy + f1),
        im * (-rho * b2 - dz * vz + f2) + g,
        # q̇ = ½ q ⊗ (0, ω)
        -0.5 * (qx * wp + qy * wq + qz * wr),
        0.5 * (qw * wp + qy * wr - qz * wq),
        0.5 * (qw * wq + qz * wp - qx * wr),
        0.5 * (qw * wr + qx * wq - qy * wp),
        i00 * m0 + i01 * m1 + i02 * m2,
        i10 * m0 + i11 * m1 + i12 * m2,
        i20 * m0 + i21 * m1 + i22 * m2,
    )


def _axpy(s: Sequence[float], h: float, k: Sequence[float]) -> tuple[float, ...]:
    """s + h k for 13-tuples, unrolled."""
    (x0, x1, x2, x3, x4, x5, x6, x7, x8, x9, x10, x11, x12) = s
    (a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12) = k
    return (x0 + h * a0, x1 + h * a1, x2 + h * a2, x3 + h * a3, x4 + h * a4, x5 + h * a5, x6 + h * a6,
            x7 + h * a7, x8 + h * a8, x9 + h * a9, x10 + h * a10, x11 + h * a11, x12 + h * a12)


def _finish(s: Sequence[float], h: float, k1: Sequence[float], k2: Sequence[float], k3: Sequence[float],
            k4: Sequence[float]) -> tuple[float, ...]:
    """The RK4 combination s + h/6 (k1 + 2 k2 + 2 k3 + k4), quaternion renormalised."""
    (x0, x1, x2, x3, x4, x5, x6, x7, x8, x9, x10, x11, x12) = s
    (a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12) = k1
    (b0, b1, b2, b3, b4, b5, b6, b7, b8, b9, b10, b11, b12) = k2
    (c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11, c12) = k3
    (d0, d1, d2, d3, d4, d5, d6, d7, d8, d9, d10, d11, d12) = k4
    h6 = h / 6.0
    qw = x6 + h6 * (a6 + 2.0 * (b6 + c6) + d6)
    qx = x7 + h6 * (a7 + 2.0 * (b7 + c7) + d7)
    qy = x8 + h6 * (a8 + 2.0 * (b8 + c8) + d8)
    qz = x9 + h6 * (a9 + 2.0 * (b9 + c9) + d9)
    n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return (
        x0 + h6 * (a0 + 2.0 * (b0 + c0) + d0),
        x1 + h6 * (a1 + 2.0 * (b1 + c1) + d1),
        x2 + h6 * (a2 + 2.0 * (b2 + c2) + d2),
        x3 + h6 * (a3 + 2.0 * (b3 + c3) + d3),
        x4 + h6 * (a4 + 2.0 * (b4 + c4) + d4),
        x5 + h6 * (a5 + 2.0 * (b5 + c5) + d5),
        qw * n, qx * n, qy * n, qz * n,
        x10 + h6 * (a10 + 2.0 * (b10 + c10) + d10),
        x11 + h6 * (a11 + 2.0 * (b11 + c11) + d11),
        x12 + h6 * (a12 + 2.0 * (b12 + c12) + d12),
    )


def _rk4_held(
    c: tuple[float, ...],
    s: Sequence[float],
    t: float,
    h: float,
    rho: float, u0: float, u1: float, u2: float,
    flat: Callable[[float, Sequence[float]], Wrench] | None,
    now: Wrench | None,
    free_z: tuple[float, float] | None = None,
) -> tuple[float, ...]:
    """One RK4 step with the inputs held and the derivative written out for each of the 4 stages.

    Same equations as :func:`_deriv` (this is the fast path of :meth:`RigidBody.step`). ``flat(t, s13)`` is the
    external wrench on the 13 flat states (``None``: no wrench); ``now`` its value at (t, s) if already known;
    ``free_z`` = (lo, hi) the CoG heights [m] (world NED z) at which ``flat`` is exactly zero whatever the rest of
    the state: a stage whose z lies in [lo, hi] is given the zero wrench without a call (the same numbers).
    """
    (im, g, dx, dy, dz, j00, j01, j02, j10, j11, j12, j20, j21, j22,
     i00, i01, i02, i10, i11, i12, i20, i21, i22) = c
    (x0, x1, x2, x3, x4, x5, x6, x7, x8, x9, x10, x11, x12) = s
    hh = 0.5 * h
    # The state of the current stage.
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, wp, wq, wr = s
    f0 = f1 = f2 = e0 = e1 = e2 = 0.0
    zlo, zhi = free_z if free_z is not None else (math.inf, -math.inf)  # the empty range: always evaluated
    th = t + hh  # the stage times t, t + h/2 (twice), t + h
    t1 = t + h
    # The four stages written out (the loop over them cost a tenth of the step): each evaluates the wrench at its
    # state (a z in free_z, far from every surface of the wrench, is given the exact zero without a call; a NaN z is
    # evaluated), the derivative, adds it with its RK4 weight to S (as S += 1.0 * k, 2.0 * k from 0.0: the same
    # numbers) and steps to the next stage's state.
    # stage 1
    if flat is not None:
        if now is not None:
            (f0, f1, f2), (e0, e1, e2) = now
        elif zlo <= pz <= zhi:
            f0 = f1 = f2 = e0 = e1 = e2 = 0.0
        else:
            (f0, f1, f2), (e0, e1, e2) = flat(t, (px, py, pz, vx, vy, vz, qw, qx, qy, qz, wp, wq, wr))
    b0 = 2.0 * (qx * qz + qw * qy)
    b1 = 2.0 * (qy * qz - qw * qx)
    b2 = 1.0 - 2.0 * (qx * qx + qy * qy)
    h0 = j00 * wp + j01 * wq + j02 * wr
    h1 = j10 * wp + j11 * wq + j12 * wr
    h2 = j20 * wp + j21 * wq + j22 * wr
    m0 = u0 + e0 - (wq * h2 - wr * h1)
    m1 = u1 + e1 - (wr * h0 - wp * h2)
    m2 = u2 + e2 - (wp * h1 - wq * h0)
    k3 = im * (-rho * b0 - dx * vx + f0)
    k4 = im * (-rho * b1 - dy * vy + f1)
    k5 = im * (-rho * b2 - dz * vz + f2) + g
    k6 = -0.5 * (qx * wp + qy * wq + qz * wr)
    k7 = 0.5 * (qw * wp + qy * wr - qz * wq)
    k8 = 0.5 * (qw * wq + qz * wp - qx * wr)
    k9 = 0.5 * (qw * wr + qx * wq - qy * wp)
    k10 = i00 * m0 + i01 * m1 + i02 * m2
    k11 = i10 * m0 + i11 * m1 + i12 * m2
    k12 = i20 * m0 + i21 * m1 + i22 * m2
    S0 = 0.0 + vx
    S1 = 0.0 + vy
    S2 = 0.0 + vz
    S3 = 0.0 + k3
    S4 = 0.0 + k4
    S5 = 0.0 + k5
    S6 = 0.0 + k6
    S7 = 0.0 + k7
    S8 = 0.0 + k8
    S9 = 0.0 + k9
    S10 = 0.0 + k10
    S11 = 0.0 + k11
    S12 = 0.0 + k12
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, wp, wq, wr = (
        x0 + hh * vx, x1 + hh * vy, x2 + hh * vz, x3 + hh * k3,
        x4 + hh * k4, x5 + hh * k5, x6 + hh * k6, x7 + hh * k7,
        x8 + hh * k8, x9 + hh * k9, x10 + hh * k10, x11 + hh * k11,
        x12 + hh * k12,
    )
    # stage 2
    if flat is not None:
        if zlo <= pz <= zhi:
            f0 = f1 = f2 = e0 = e1 = e2 = 0.0
        else:
            (f0, f1, f2), (e0, e1, e2) = flat(th, (px, py, pz, vx, vy, vz, qw, qx, qy, qz, wp, wq, wr))
    b0 = 2.0 * (qx * qz + qw * qy)
    b1 = 2.0 * (qy * qz - qw * qx)
    b2 = 1.0 - 2.0 * (qx * qx + qy * qy)
    h0 = j00 * wp + j01 * wq + j02 * wr
    h1 = j10 * wp + j11 * wq + j12 * wr
    h2 = j20 * wp + j21 * wq + j22 * wr
    m0 = u0 + e0 - (wq * h2 - wr * h1)
    m1 = u1 + e1 - (wr * h0 - wp * h2)
    m2 = u2 + e2 - (wp * h1 - wq * h0)
    k3 = im * (-rho * b0 - dx * vx + f0)
    k4 = im * (-rho * b1 - dy * vy + f1)
    k5 = im * (-rho * b2 - dz * vz + f2) + g
    k6 = -0.5 * (qx * wp + qy * wq + qz * wr)
    k7 = 0.5 * (qw * wp + qy * wr - qz * wq)
    k8 = 0.5 * (qw * wq + qz * wp - qx * wr)
    k9 = 0.5 * (qw * wr + qx * wq - qy * wp)
    k10 = i00 * m0 + i01 * m1 + i02 * m2
    k11 = i10 * m0 + i11 * m1 + i12 * m2
    k12 = i20 * m0 + i21 * m1 + i22 * m2
    S0 += 2.0 * vx
    S1 += 2.0 * vy
    S2 += 2.0 * vz
    S3 += 2.0 * k3
    S4 += 2.0 * k4
    S5 += 2.0 * k5
    S6 += 2.0 * k6
    S7 += 2.0 * k7
    S8 += 2.0 * k8
    S9 += 2.0 * k9
    S10 += 2.0 * k10
    S11 += 2.0 * k11
    S12 += 2.0 * k12
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, wp, wq, wr = (
        x0 + hh * vx, x1 + hh * vy, x2 + hh * vz, x3 + hh * k3,
        x4 + hh * k4, x5 + hh * k5, x6 + hh * k6, x7 + hh * k7,
        x8 + hh * k8, x9 + hh * k9, x10 + hh * k10, x11 + hh * k11,
        x12 + hh * k12,
    )
    # stage 3
    if flat is not None:
        if zlo <= pz <= zhi:
            f0 = f1 = f2 = e0 = e1 = e2 = 0.0
        else:
            (f0, f1, f2), (e0, e1, e2) = flat(th, (px, py, pz, vx, vy, vz, qw, qx, qy, qz, wp, wq, wr))
    b0 = 2.0 * (qx * qz + qw * qy)
    b1 = 2.0 * (qy * qz - qw * qx)
    b2 = 1.0 - 2.0 * (qx * qx + qy * qy)
    h0 = j00 * wp + j01 * wq + j02 * wr
    h1 = j10 * wp + j11 * wq + j12 * wr
    h2 = j20 * wp + j21 * wq + j22 * wr
    m0 = u0 + e0 - (wq * h2 - wr * h1)
    m1 = u1 + e1 - (wr * h0 - wp * h2)
    m2 = u2 + e2 - (wp * h1 - wq * h0)
    k3 = im * (-rho * b0 - dx * vx + f0)
    k4 = im * (-rho * b1 - dy * vy + f1)
    k5 = im * (-rho * b2 - dz * vz + f2) + g
    k6 = -0.5 * (qx * wp + qy * wq + qz * wr)
    k7 = 0.5 * (qw * wp + qy * wr - qz * wq)
    k8 = 0.5 * (qw * wq + qz * wp - qx * wr)
    k9 = 0.5 * (qw * wr + qx * wq - qy * wp)
    k10 = i00 * m0 + i01 * m1 + i02 * m2
    k11 = i10 * m0 + i11 * m1 + i12 * m2
    k12 = i20 * m0 + i21 * m1 + i22 * m2
    S0 += 2.0 * vx
    S1 += 2.0 * vy
    S2 += 2.0 * vz
    S3 += 2.0 * k3
    S4 += 2.0 * k4
    S5 += 2.0 * k5
    S6 += 2.0 * k6
    S7 += 2.0 * k7
    S8 += 2.0 * k8
    S9 += 2.0 * k9
    S10 += 2.0 * k10
    S11 += 2.0 * k11
    S12 += 2.0 * k12
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, wp, wq, wr = (
        x0 + h * vx, x1 + h * vy, x2 + h * vz, x3 + h * k3,
        x4 + h * k4, x5 + h * k5, x6 + h * k6, x7 + h * k7,
        x8 + h * k8, x9 + h * k9, x10 + h * k10, x11 + h * k11,
        x12 + h * k12,
    )
    # stage 4
    if flat is not None:
        if zlo <= pz <= zhi:
            f0 = f1 = f2 = e0 = e1 = e2 = 0.0
        else:
            (f0, f1, f2), (e0, e1, e2) = flat(t1, (px, py, pz, vx, vy, vz, qw, qx, qy, qz, wp, wq, wr))
    b0 = 2.0 * (qx * qz + qw * qy)
    b1 = 2.0 * (qy * qz - qw * qx)
    b2 = 1.0 - 2.0 * (qx * qx + qy * qy)
    h0 = j00 * wp + j01 * wq + j02 * wr
    h1 = j10 * wp + j11 * wq + j12 * wr
    h2 = j20 * wp + j21 * wq + j22 * wr
    m0 = u0 + e0 - (wq * h2 - wr * h1)
    m1 = u1 + e1 - (wr * h0 - wp * h2)
    m2 = u2 + e2 - (wp * h1 - wq * h0)
    k3 = im * (-rho * b0 - dx * vx + f0)
    k4 = im * (-rho * b1 - dy * vy + f1)
    k5 = im * (-rho * b2 - dz * vz + f2) + g
    k6 = -0.5 * (qx * wp + qy * wq + qz * wr)
    k7 = 0.5 * (qw * wp + qy * wr - qz * wq)
    k8 = 0.5 * (qw * wq + qz * wp - qx * wr)
    k9 = 0.5 * (qw * wr + qx * wq - qy * wp)
    k10 = i00 * m0 + i01 * m1 + i02 * m2
    k11 = i10 * m0 + i11 * m1 + i12 * m2
    k12 = i20 * m0 + i21 * m1 + i22 * m2
    S0 += vx
    S1 += vy
    S2 += vz
    S3 += k3
    S4 += k4
    S5 += k5
    S6 += k6
    S7 += k7
    S8 += k8
    S9 += k9
    S10 += k10
    S11 += k11
    S12 += k12
    h6 = h / 6.0
    qw = x6 + h6 * S6
    qx = x7 + h6 * S7
    qy = x8 + h6 * S8
    qz = x9 + h6 * S9
    n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return (x0 + h6 * S0, x1 + h6 * S1, x2 + h6 * S2, x3 + h6 * S3, x4 + h6 * S4, x5 + h6 * S5,
            qw * n, qx * n, qy * n, qz * n, x10 + h6 * S10, x11 + h6 * S11, x12 + h6 * S12)


def _rk4_held_diag(
    c: tuple[float, ...],
    s: Sequence[float],
    t: float,
    h: float,
    rho: float, u0: float, u1: float, u2: float,
    flat: Callable[[float, Sequence[float]], Wrench] | None,
    now: Wrench | None,
    free_z: tuple[float, float] | None = None,
) -> tuple[float, ...]:
    """:func:`_rk4_held` for a diagonal J (and J⁻¹): their zero products left out.

    The final state is the same, bit for bit: a left-out term is a product with +0.0, so the derivative's values
    differ at most in the sign of an exact zero; every stage sum starts from +0.0 (so it never keeps a −0.0), and
    the new state is the old one plus h/6 times those sums. (A non-finite rate, where 0 · ∞ would be NaN, makes
    the state non-finite either way.)
    """
    im, g, dx, dy, dz = c[0], c[1], c[2], c[3], c[4]
    j00, j11, j22, i00, i11, i22 = c[5], c[9], c[13], c[14], c[18], c[22]  # the diagonals of J and J⁻¹
    (x0, x1, x2, x3, x4, x5, x6, x7, x8, x9, x10, x11, x12) = s
    hh = 0.5 * h
    # The state of the current stage.
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, wp, wq, wr = s
    f0 = f1 = f2 = e0 = e1 = e2 = 0.0
    zlo, zhi = free_z if free_z is not None else (math.inf, -math.inf)  # the empty range: always evaluated
    th = t + hh  # the stage times t, t + h/2 (twice), t + h
    t1 = t + h
    # The four stages written out (the loop over them cost a tenth of the step): each evaluates the wrench at its
    # state (a z in free_z, far from every surface of the wrench, is given the exact zero without a call; a NaN z is
    # evaluated), the derivative, adds it with its RK4 weight to S (as S += 1.0 * k, 2.0 * k from 0.0: the same
    # numbers) and steps to the next stage's state.
    # stage 1
    if flat is not None:
        if now is not None:
            (f0, f1, f2), (e0, e1, e2) = now
        elif zlo <= pz <= zhi:
            f0 = f1 = f2 = e0 = e1 = e2 = 0.0
        else:
            (f0, f1, f2), (e0, e1, e2) = flat(t, (px, py, pz, vx, vy, vz, qw, qx, qy, qz, wp, wq, wr))
    b0 = 2.0 * (qx * qz + qw * qy)
    b1 = 2.0 * (qy * qz - qw * qx)
    b2 = 1.0 - 2.0 * (qx * qx + qy * qy)
    h0 = j00 * wp
    h1 = j11 * wq
    h2 = j22 * wr
    m0 = u0 + e0 - (wq * h2 - wr * h1)
    m1 = u1 + e1 - (wr * h0 - wp * h2)
    m2 = u2 + e2 - (wp * h1 - wq * h0)
    k3 = im * (-rho * b0 - dx * vx + f0)
    k4 = im * (-rho * b1 - dy * vy + f1)
    k5 = im * (-rho * b2 - dz * vz + f2) + g
    k6 = -0.5 * (qx * wp + qy * wq + qz * wr)
    k7 = 0.5 * (qw * wp + qy * wr - qz * wq)
    k8 = 0.5 * (qw * wq + qz * wp - qx * wr)
    k9 = 0.5 * (qw * wr + qx * wq - qy * wp)
    k10 = i00 * m0
    k11 = i11 * m1
    k12 = i22 * m2
    S0 = 0.0 + vx
    S1 = 0.0 + vy
    S2 = 0.0 + vz
    S3 = 0.0 + k3
    S4 = 0.0 + k4
    S5 = 0.0 + k5
    S6 = 0.0 + k6
    S7 = 0.0 + k7
    S8 = 0.0 + k8
    S9 = 0.0 + k9
    S10 = 0.0 + k10
    S11 = 0.0 + k11
    S12 = 0.0 + k12
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, wp, wq, wr = (
        x0 + hh * vx, x1 + hh * vy, x2 + hh * vz, x3 + hh * k3,
        x4 + hh * k4, x5 + hh * k5, x6 + hh * k6, x7 + hh * k7,
        x8 + hh * k8, x9 + hh * k9, x10 + hh * k10, x11 + hh * k11,
        x12 + hh * k12,
    )
    # stage 2
    if flat is not None:
        if zlo <= pz <= zhi:
            f0 = f1 = f2 = e0 = e1 = e2 = 0.0
        else:
            (f0, f1, f2), (e0, e1, e2) = flat(th, (px, py, pz, vx, vy, vz, qw, qx, qy, qz, wp, wq, wr))
    b0 = 2.0 * (qx * qz + qw * qy)
    b1 = 2.0 * (qy * qz - qw * qx)
    b2 = 1.0 - 2.0 * (qx * qx + qy * qy)
    h0 = j00 * wp
    h1 = j11 * wq
    h2 = j22 * wr
    m0 = u0 + e0 - (wq * h2 - wr * h1)
    m1 = u1 + e1 - (wr * h0 - wp * h2)
    m2 = u2 + e2 - (wp * h1 - wq * h0)
    k3 = im * (-rho * b0 - dx * vx + f0)
    k4 = im * (-rho * b1 - dy * vy + f1)
    k5 = im * (-rho * b2 - dz * vz + f2) + g
    k6 = -0.5 * (qx * wp + qy * wq + qz * wr)
    k7 = 0.5 * (qw * wp + qy * wr - qz * wq)
    k8 = 0.5 * (qw * wq + qz * wp - qx * wr)
    k9 = 0.5 * (qw * wr + qx * wq - qy * wp)
    k10 = i00 * m0
    k11 = i11 * m1
    k12 = i22 * m2
    S0 += 2.0 * vx
    S1 += 2.0 * vy
    S2 += 2.0 * vz
    S3 += 2.0 * k3
    S4 += 2.0 * k4
    S5 += 2.0 * k5
    S6 += 2.0 * k6
    S7 += 2.0 * k7
    S8 += 2.0 * k8
    S9 += 2.0 * k9
    S10 += 2.0 * k10
    S11 += 2.0 * k11
    S12 += 2.0 * k12
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, wp, wq, wr = (
        x0 + hh * vx, x1 + hh * vy, x2 + hh * vz, x3 + hh * k3,
        x4 + hh * k4, x5 + hh * k5, x6 + hh * k6, x7 + hh * k7,
        x8 + hh * k8, x9 + hh * k9, x10 + hh * k10, x11 + hh * k11,
        x12 + hh * k12,
    )
    # stage 3
    if flat is not None:
        if zlo <= pz <= zhi:
            f0 = f1 = f2 = e0 = e1 = e2 = 0.0
        else:
            (f0, f1, f2), (e0, e1, e2) = flat(th, (px, py, pz, vx, vy, vz, qw, qx, qy, qz, wp, wq, wr))
    b0 = 2.0 * (qx * qz + qw * qy)
    b1 = 2.0 * (qy * qz - qw * qx)
    b2 = 1.0 - 2.0 * (qx * qx + qy * qy)
    h0 = j00 * wp
    h1 = j11 * wq
    h2 = j22 * wr
    m0 = u0 + e0 - (wq * h2 - wr * h1)
    m1 = u1 + e1 - (wr * h0 - wp * h2)
    m2 = u2 + e2 - (wp * h1 - wq * h0)
    k3 = im * (-rho * b0 - dx * vx + f0)
    k4 = im * (-rho * b1 - dy * vy + f1)
    k5 = im * (-rho * b2 - dz * vz + f2) + g
    k6 = -0.5 * (qx * wp + qy * wq + qz * wr)
    k7 = 0.5 * (qw * wp + qy * wr - qz * wq)
    k8 = 0.5 * (qw * wq + qz * wp - qx * wr)
    k9 = 0.5 * (qw * wr + qx * wq - qy * wp)
    k10 = i00 * m0
    k11 = i11 * m1
    k12 = i22 * m2
    S0 += 2.0 * vx
    S1 += 2.0 * vy
    S2 += 2.0 * vz
    S3 += 2.0 * k3
    S4 += 2.0 * k4
    S5 += 2.0 * k5
    S6 += 2.0 * k6
    S7 += 2.0 * k7
    S8 += 2.0 * k8
    S9 += 2.0 * k9
    S10 += 2.0 * k10
    S11 += 2.0 * k11
    S12 += 2.0 * k12
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, wp, wq, wr = (
        x0 + h * vx, x1 + h * vy, x2 + h * vz, x3 + h * k3,
        x4 + h * k4, x5 + h * k5, x6 + h * k6, x7 + h * k7,
        x8 + h * k8, x9 + h * k9, x10 + h * k10, x11 + h * k11,
        x12 + h * k12,
    )
    # stage 4
    if flat is not None:
        if zlo <= pz <= zhi:
            f0 = f1 = f2 = e0 = e1 = e2 = 0.0
        else:
            (f0, f1, f2), (e0, e1, e2) = flat(t1, (px, py, pz, vx, vy, vz, qw, qx, qy, qz, wp, wq, wr))
    b0 = 2.0 * (qx * qz + qw * qy)
    b1 = 2.0 * (qy * qz - qw * qx)
    b2 = 1.0 - 2.0 * (qx * qx + qy * qy)
    h0 = j00 * wp
    h1 = j11 * wq
    h2 = j22 * wr
    m0 = u0 + e0 - (wq * h2 - wr * h1)
    m1 = u1 + e1 - (wr * h0 - wp * h2)
    m2 = u2 + e2 - (wp * h1 - wq * h0)
    k3 = im * (-rho * b0 - dx * vx + f0)
    k4 = im * (-rho * b1 - dy * vy + f1)
    k5 = im * (-rho * b2 - dz * vz + f2) + g
    k6 = -0.5 * (qx * wp + qy * wq + qz * wr)
    k7 = 0.5 * (qw * wp + qy * wr - qz * wq)
    k8 = 0.5 * (qw * wq + qz * wp - qx * wr)
    k9 = 0.5 * (qw * wr + qx * wq - qy * wp)
    k10 = i00 * m0
    k11 = i11 * m1
    k12 = i22 * m2
    S0 += vx
    S1 += vy
    S2 += vz
    S3 += k3
    S4 += k4
    S5 += k5
    S6 += k6
    S7 += k7
    S8 += k8
    S9 += k9
    S10 += k10
    S11 += k11
    S12 += k12
    h6 = h / 6.0
    qw = x6 + h6 * S6
    qx = x7 + h6 * S7
    qy = x8 + h6 * S8
    qz = x9 + h6 * S9
    n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return (x0 + h6 * S0, x1 + h6 * S1, x2 + h6 * S2, x3 + h6 * S3, x4 + h6 * S4, x5 + h6 * S5,
            qw * n, qx * n, qy * n, qz * n, x10 + h6 * S10, x11 + h6 * S11, x12 + h6 * S12)


def time_invariant(wrench: object) -> bool:
    """True when ``wrench`` (a wrench callable, or None for no wrench) does not depend on time: None, or a callable
    whose attribute ``time_invariant`` is true (:class:`sim.ground.Ground`, :class:`sim.contact.ToolContact`, the
    angular damping and their sums). Anything else (scripted loads, unknown callables) is taken to depend on it."""
    return wrench is None or getattr(wrench, "time_invariant", False) is True


def flat_wrench(
    wrench: WrenchFunction | None,
) -> tuple[Callable[[float, Sequence[float]], Wrench] | None, tuple[float, float] | None]:
    """(``flat(t, s13)``, ``free_z``) of a wrench callable, as :func:`_rk4_held` takes them.

    ``flat`` is the callable's own ``wrench_flat`` if it has one, else a wrapper that splits the 13 flat states;
    ``free_z`` its attribute of that name if it has one: (lo, hi), the CoG heights [m] (world NED z) at which the
    wrench is exactly zero (e.g. :class:`sim.ground.Ground` above its floor), else None. ``(None, None)`` for
    ``None``.
    """
    if wrench is None:
        return None, None
    flat = getattr(wrench, "wrench_flat", None)
    if flat is None:
        def flat(ts: float, y: Sequence[float]) -> Wrench:
            return wrench(ts, (y[0], y[1], y[2]), (y[3], y[4], y[5]), (y[6], y[7], y[8], y[9]), (y[10], y[11], y[12]))
    free = getattr(wrench, "free_z", None)
    return flat, (None if free is None else (float(free[0]), float(free[1])))


class RigidBody:
    """The quadrotor's rigid body, integrated with fixed-step RK4.

    Parameters
    ----------
    params : RigidBodyParams
        Mass, inertia, drag and gravity.
    state : BodyState, optional
        Initial state (default: at the origin, level, at rest).
    time : float
        Initial simulation time [s] (passed to wrench and control callables).

    Notes
    -----
    :attr:`state` builds a validated :class:`BodyState`; inner loops may read the raw 13-tuple :attr:`flat`.
    """

    def __init__(self, params: RigidBodyParams, state: BodyState | None = None, time: float = 0.0) -> None:
        self.params = params
        J = params.inertia
        Ji = params.inertia_inverse
        self._c = (
            1.0 / params.mass, params.gravity, *params.drag,
            *J[0], *J[1], *J[2], *Ji[0], *Ji[1], *Ji[2],
        )
        self.time = float(time)
        self._s: tuple[float, ...] = (state or BodyState()).as_flat()
        off = (J[0][1], J[0][2], J[1][0], J[1][2], J[2][0], J[2][1], Ji[0][1], Ji[0][2], Ji[1][0], Ji[1][2], Ji[2][0],
               Ji[2][1])
        self._rk4 = _rk4_held_diag if all(x == 0.0 for x in off) else _rk4_held  # a diagonal J: its fast path
        # the last wrench stepped with, and its flat-state form and zero range (see flat_wrench), kept across steps
        self._wkey: object = None
        self._wflat: Callable[[float, Sequence[float]], Wrench] | None = None
        self._wfree: tuple[float, float] | None = None
        self._wstatic = False  # the wrench does not depend on time (see time_invariant)
        # At rest: (the state, the packed step inputs) of a step that gave back the state bit for bit (see step)
        self._rest: tuple[tuple[float, ...], bytes] | None = None

    # ------------------------------------------------------------------ state access
    @property
    def state(self) -> BodyState:
        """Current state (a new validated :class:`BodyState`)."""
        s = self._s
        return BodyState(s[0:3], s[3:6], s[6:10], s[10:13])  # type: ignore[arg-type]

    @state.setter
    def state(self, value: BodyState) -> None:
        self._s = value.as_flat()
        self._rest = None

    @property
    def flat(self) -> tuple[float, ...]:
        """Current state as 13 floats: position (3), velocity (3), quaternion (4), rates (3)."""
        return self._s

    # ------------------------------------------------------------------ dynamics
    def acceleration(
        self,
        thrust: float,
        torque_body: Sequence[float],
        force_ext: Sequence[float] = _ZERO3,
        torque_ext: Sequence[float] = _ZERO3,
    ) -> tuple[Vec3, Vec3]:
        """Linear acceleration [m/s²] (world NED) and angular acceleration ω̇ [rad/s²] (body FRD) now.

        The accelerometer's specific force is ``Rᵀ (a − g e₃)`` (body FRD).
        """
        u0, u1, u2 = torque_body
        d = _deriv(self._c, self._s, float(thrust), u0, u1, u2, tuple(force_ext), tuple(torque_ext))
        return (d[3], d[4], d[5]), (d[10], d[11], d[12])

    def step(
        self,
        dt: float,
        thrust: float,
        torque_body: Sequence[float],
        wrench: WrenchFunction | None = None,
        wrench_now: Wrench | None = None,
    ) -> None:
        """Advance by ``dt`` [s] with thrust ρ [N] (along −z_b) and body torque τ̄ [N m] (FRD) held constant.

        ``wrench(t, position, velocity, quaternion, rates) -> (force_world, torque_body)`` is evaluated at
        each of the four RK4 stages; ``None`` means no external wrench. ``wrench_now``, if given, must be
        ``wrench`` at the current time and state (a caller that already evaluated it saves one evaluation).
        """
        u0, u1, u2 = torque_body
        if wrench is not self._wkey:  # the same wrench as the last step (the usual case) is not looked at again
            self._wflat, self._wfree = flat_wrench(wrench)
            self._wstatic = time_invariant(wrench)
            self._wkey = wrench
            self._rest = None
        h = float(dt)
        t = self.time
        s = self._s
        rho = float(thrust)
        # A body at rest (disarmed on the floor): the step is a function of the state and these inputs alone when the
        # wrench does not depend on time, so when the last step gave back its own state bit for bit and the state and
        # inputs are again those, this step gives it back too: only the clock advances. Compared as packed doubles
        # (bit for bit: -0.0 is not +0.0; a non-finite input never comes to rest, _commit refuses it). In motion
        # this costs one test and one tuple comparison per step.
        rest = self._rest
        if rest is not None:
            if rest[0] is s and wrench_now is None and rest[1] == _PACK5(h, rho, u0, u1, u2):
                self.time = t + h
                return
            self._rest = None
        new = self._rk4(self._c, s, t, h, rho, u0, u1, u2, self._wflat, wrench_now, self._wfree)
        self._commit(new, t + h)
        if new == s and self._wstatic and wrench_now is None and _PACK13(*new) == _PACK13(*s):
            self._s = s
            self._rest = (s, _PACK5(h, rho, u0, u1, u2))

    def step_controlled(
        self,
        dt: float,
        control: ControlFunction,
        wrench: WrenchFunction | None = None,
    ) -> None:
        """Advance by ``dt`` [s] with the control evaluated at every RK4 stage (continuous control).

        ``control(t, position, velocity, quaternion, rates, force_ext, torque_ext) -> (thrust, torque_body)``
        receives the external wrench of the same stage (``(0,0,0)`` twice when ``wrench`` is ``None``).
        """
        h = float(dt)
        hh = 0.5 * h
        c = self._c
        t = self.time
        s = self._s
        ks = []
        for ts, y in ((t, s), (t + hh, None), (t + hh, None), (t + h, None)):
            if y is None:
                y = _axpy(s, h if len(ks) == 3 else hh, ks[-1])
            pos, vel, quat, rates = (y[0], y[1], y[2]), (y[3], y[4], y[5]), (y[6], y[7], y[8], y[9]), (
                y[10], y[11], y[12])
            f, e = (_ZERO3, _ZERO3) if wrench is None else wrench(ts, pos, vel, quat, rates)
            rho, (u0, u1, u2) = control(ts, pos, vel, quat, rates, f, e)
            ks.append(_deriv(c, y, float(rho), u0, u1, u2, f, e))
        self._commit(_finish(s, h, *ks), t + h)

    def _commit(self, new: tuple[float, ...], t: float) -> None:
        # One sum is cheaper than 13 checks: it is NaN or infinite if any state is (or on a ~1e308 overflow).
        if not math.isfinite(sum(new)):
            raise FloatingPointError(
                f"rigid body state became non-finite at t = {t:.6g} s (inputs or step size too large)"
            )
        self._s = new
        self.time = t

    # ------------------------------------------------------------------ energies (tests, monitoring)
    def kinetic_energy(self) -> float:
        """½ m |v|² + ½ ωᵀ J ω [J]."""
        s = self._s
        J = self.params.inertia
        w = s[10:13]
        jw = [sum(J[i][k] * w[k] for k in range(3)) for i in range(3)]
        return 0.5 * self.params.mass * (s[3] ** 2 + s[4] ** 2 + s[5] ** 2) + 0.5 * sum(
            w[i] * jw[i] for i in range(3)
        )

    def angular_momentum_world(self) -> Vec3:
        """Angular momentum R J ω [kg m²/s] about the CoG in world NED axes."""
        s = self._s
        J = self.params.inertia
        w = s[10:13]
        jw = [sum(J[i][k] * w[k] for k in range(3)) for i in range(3)]
        R = quat_to_rotation(s[6:10])
        return tuple(sum(R[i][k] * jw[k] for k in range(3)) for i in range(3))  # type: ignore[return-value]
