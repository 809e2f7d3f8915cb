"""Ground contact of the vehicle: a stiff, damped floor at z = 0 (home level, world NED) under the CoG.

A wrench callable for :class:`sim.rigid_body.RigidBody` (force [N] world NED at the CoG, torque [N m] body FRD):
while the CoG is below the floor (z > 0 in NED) the floor pushes up with ``k z + c ż`` (never pulls), damps the
horizontal velocity (``c_xy``, the legs' friction) and levels the body (``k_tilt``, ``c_rot``), as landing gear
standing on the ground would. Out of contact it is exactly zero.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

from offboard.physics.rotations import Quat, Vec3

__all__ = ["Ground"]

_ZERO: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Ground:
    """Floor at ``height`` [m] (world NED z) with stiffness [N/m], damping [N s/m] and levelling gains."""

    height: float = 0.0
    stiffness: float = 3000.0
    damping: float = 120.0
    friction: float = 8.0
    tilt_stiffness: float = 60.0  # N m/rad: legs ~0.15 m apart on a 3000 N/m floor
    rot_damping: float = 2.0
    time_invariant: ClassVar[bool] = True  # the wrench depends on the state only (sim.rigid_body.time_invariant)

    def __post_init__(self) -> None:
        for k in ("height", "stiffness", "damping", "friction", "tilt_stiffness", "rot_damping"):
            v = getattr(self, k)
            if not math.isfinite(v) or (k != "height" and v < 0.0):
                raise ValueError(f"ground {k} must be finite (and >= 0), got {v!r}")

    @property
    def free_z(self) -> tuple[float, float]:
        """(lo, hi) [m]: the CoG heights (world NED z) at which the floor's wrench is exactly zero, z ≤ height
        (used by :class:`sim.rigid_body.RigidBody` to skip the call far from the floor)."""
        return (-math.inf, self.height)

    def wrench_flat(self, t: float, s: Sequence[float]) -> tuple[Vec3, Vec3]:
        """The floor's wrench on the 13 flat rigid-body states (position, velocity, quaternion, rates)."""
        pen = s[2] - self.height
        if pen <= 0.0:
            return _ZERO, _ZERO
        fz = -(self.stiffness * pen + self.damping * s[5])
        if fz > 0.0:
            fz = 0.0  # the floor pushes, never pulls
        w, x, y, z = s[6], s[7], s[8], s[9]
        # body z axis in world (third column of R): its horizontal part is the tilt; torque levels it
        zx = 2.0 * (x * z + w * y)
        zy = 2.0 * (y * z - w * x)
        k = self.tilt_stiffness
        c = self.rot_damping
        # small-angle: roll ≈ −zy, pitch ≈ zx (NED / FRD)
        return (
            (-self.friction * s[3], -self.friction * s[4], fz),
            (k * zy - c * s[10], -k * zx - c * s[11], -c * s[12]),
        )

    def __call__(self, t: float, position: Vec3, velocity: Vec3, quaternion: Quat, rates: Vec3) -> tuple[Vec3, Vec3]:
        """Floor force [N] world NED at the CoG and levelling torque [N m] body FRD (zeros out of contact)."""
        if position[2] - self.height <= 0.0:
            return _ZERO, _ZERO
        return self.wrench_flat(t, (*position, *velocity, *quaternion, *rates))

    def in_contact(self, position: Vec3) -> bool:
        """True while the CoG is at or below the floor (within 1 cm)."""
        return position[2] > self.height - 0.01
