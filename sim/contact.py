"""A rigid tool on the quadrotor sliding on a ceiling: the hybrid contact model of paper eqs. (44)–(46).

Geometry (world NED, body FRD): the tool tip is at the fixed offset ``d`` from the CoG in body axes (paper:
d = (0.2, 0, −0.2) m, forward and above). Its world position is ``t = x + R d`` and its world velocity
``ṫ = v + R (ω × d)``. The ceiling is the surface ``z = p_z(x)`` (the "proxy" of the paper): everything with
``z < p_z`` is inside the ceiling (up is −z in NED).

Contact force on the tip, world NED, only while ``t_z ≤ p_z(t_x)`` (zero otherwise)::

    f_z = k_wall (p_z − t_z)            (44)  ≥ 0: pushes the tip down, out of the ceiling
    f_x = −μ ṫ_x                        (45)  viscous friction on the tip's x velocity
    f_y = 0

The paper writes (45) with the CoG's x velocity q̇₁; this module uses the tip's x velocity by default
(``friction_velocity="tip"``: the friction acts where the tip slides) and offers ``"cog"`` for the paper's
literal form. As in the paper the reaction is along the world z axis only, also on a rough profile.

Mapped to the CoG by (46): ``f_e = f_t`` (world) and ``τ_e = d × (Rᵀ f_t)`` (body FRD); the tip torque is 0.

Ceilings
--------
:class:`FlatCeiling` is ``p_z = const``. :class:`RoughCeiling` adds a *bulge* (the surface comes 3 cm
towards the vehicle, i.e. p_z increases by ``amplitude`` in NED) and later a *dent* (3 cm away from it, p_z
decreases), each a smooth raised-cosine bump ``a ½ (1 + cos(π (x − c)/w))`` for |x − c| < w, zero elsewhere:
the profile and its slope are continuous.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from offboard.physics.params import ParameterError, as_vector3
from offboard.physics.rotations import Quat, Vec3
from sim.quat_series import rotations_from_quats

__all__ = [
    "ContactParams",
    "ContactReading",
    "FlatCeiling",
    "RoughCeiling",
    "ToolContact",
]

_ZERO3: Vec3 = (0.0, 0.0, 0.0)


def _finite(name: str, v: float, *, positive: bool = False, nonneg: bool = False) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number, got {v!r}") from None
    if not math.isfinite(f) or (positive and f <= 0.0) or (nonneg and f < 0.0):
        rule = " and > 0" if positive else (" and >= 0" if nonneg else "")
        raise ParameterError(f"{name} must be finite{rule}, got {v!r}")
    return f


@dataclass(frozen=True)
class FlatCeiling:
    """A flat ceiling at height ``z = height`` [m] (world NED; paper Fig. 6: −0.2 m)."""

    height: float = -0.2

    def __post_init__(self) -> None:
        object.__setattr__(self, "height", _finite("ceiling height", self.height))

    def __call__(self, x: float) -> float:
        """Ceiling height p_z [m] (NED) above the world x position ``x`` [m]."""
        return self.height


@dataclass(frozen=True)
class RoughCeiling:
    """A ceiling at ``height`` with a smooth bulge then a smooth dent (paper Fig. 7).

    Parameters
    ----------
    height : float
        Nominal height p_z [m], world NED (negative is above the origin).
    bulge_x, dent_x : float
        World x [m] of the centres of the bulge and of the dent.
    amplitude : float
        Depth [m] of both (paper: 3 cm); the bulge raises p_z (towards the vehicle), the dent lowers it.
    half_width : float
        Half-length [m] along x of each raised-cosine bump; the bumps must not overlap.
    """

    height: float = -0.2
    bulge_x: float = 4.0
    dent_x: float = 9.0
    amplitude: float = 0.03
    half_width: float = 0.5

    def __post_init__(self) -> None:
        for name in ("height", "bulge_x", "dent_x"):
            object.__setattr__(self, name, _finite(f"rough ceiling {name}", getattr(self, name)))
        object.__setattr__(self, "amplitude", _finite("rough ceiling amplitude", self.amplitude, nonneg=True))
        object.__setattr__(self, "half_width", _finite("rough ceiling half_width", self.half_width, positive=True))
        if abs(self.dent_x - self.bulge_x) < 2.0 * self.half_width:
            raise ParameterError(
                f"rough ceiling: bulge at x = {self.bulge_x} m and dent at x = {self.dent_x} m overlap with "
                f"half_width = {self.half_width} m: move them at least 2 half-widths apart"
            )

    def __call__(self, x: float) -> float:
        """Ceiling height p_z [m] (NED) above the world x position ``x`` [m]."""
        w = self.half_width
        u = x - self.bulge_x
        if -w < u < w:
            return self.height + self.amplitude * 0.5 * (1.0 + math.cos(math.pi * u / w))
        u = x - self.dent_x
        if -w < u < w:
            return self.height - self.amplitude * 0.5 * (1.0 + math.cos(math.pi * u / w))
        return self.height


@dataclass(frozen=True)
class ContactParams:
    """The tool and the contact law.

    Parameters
    ----------
    tool_offset : 3 floats
        d [m], tool tip relative to the CoG in body FRD (paper: (0.2, 0, −0.2)).
    stiffness : float
        k_wall [N/m] of (44), > 0 (paper: 2000).
    friction : float
        μ [N s/m] of the viscous friction (45), ≥ 0 (paper: 0.1).
    friction_velocity : str
        ``"tip"`` (default): friction on the tip's world x velocity; ``"cog"``: on the CoG's (the paper's q̇₁).
    """

    tool_offset: Vec3 = field(default=(0.2, 0.0, -0.2))
    stiffness: float = 2000.0
    friction: float = 0.1
    friction_velocity: str = "tip"

    def __post_init__(self) -> None:
        object.__setattr__(self, "tool_offset", as_vector3("tool offset d", self.tool_offset))
        object.__setattr__(self, "stiffness", _finite("contact stiffness k_wall", self.stiffness, positive=True))
        object.__setattr__(self, "friction", _finite("contact friction mu", self.friction, nonneg=True))
        if self.friction_velocity not in ("tip", "cog"):
            raise ParameterError(f"friction_velocity must be 'tip' or 'cog', got {self.friction_velocity!r}")


class ContactReading(NamedTuple):
    """The contact at one state.

    Attributes
    ----------
    in_contact : bool
        True while t_z ≤ p_z(t_x).
    penetration : float
        max(0, p_z − t_z) [m], how far the tip is inside the ceiling.
    gap : float
        t_z − p_z [m] (positive: the tip is below the ceiling, out of contact).
    tip_position, tip_velocity : Vec3
        Tool tip [m], [m/s], world NED.
    surface_z : float
        p_z(t_x) [m], world NED.
    force_tip_world : Vec3
        f_t [N], the contact force on the tip, world NED (what a force sensor at the tip measures, in world axes).
    force_tip_body : Vec3
        Rᵀ f_t [N], the same in body FRD (the force/torque sensor's frame); the tip torque is zero.
    force_world : Vec3
        f_e = f_t [N] at the CoG, world NED (46).
    torque_body : Vec3
        τ_e = d × (Rᵀ f_t) [N m] about the CoG, body FRD (46).
    """

    in_contact: bool
    penetration: float
    gap: float
    tip_position: Vec3
    tip_velocity: Vec3
    surface_z: float
    force_tip_world: Vec3
    force_tip_body: Vec3
    force_world: Vec3
    torque_body: Vec3


class ToolContact:
    """Hybrid tool-tip / ceiling contact; an instance is a wrench callable for :class:`sim.rigid_body.RigidBody`.

    Parameters
    ----------
    params : ContactParams
        Tool offset and contact law.
    ceiling : callable
        ``p_z(x)`` [m] (world NED) of the world x [m]; e.g. :class:`FlatCeiling` or :class:`RoughCeiling`.
    """

    time_invariant = True  # a fixed ceiling: the wrench depends on the state only (sim.rigid_body.time_invariant)

    def __init__(self, params: ContactParams, ceiling: FlatCeiling | RoughCeiling) -> None:
        self.params = params
        self.ceiling = ceiling
        self._flat = ceiling.height if isinstance(ceiling, FlatCeiling) else None
        self._tip_friction = params.friction_velocity == "tip"
        self._d = params.tool_offset
        self._k = params.stiffness
        self._mu = params.friction

    def __call__(
        self, t: float, position: Sequence[float], velocity: Sequence[float], quaternion: Quat, rates: Sequence[float]
    ) -> tuple[Vec3, Vec3]:
        """Contact wrench (f_e [N] world NED, τ_e [N m] body FRD) at the CoG; zeros out of contact."""
        return self.wrench_flat(t, (position[0], 0.0, position[2], velocity[0], 0.0, 0.0, *quaternion, *rates))

    def wrench_flat(self, t: float, s: Sequence[float]) -> tuple[Vec3, Vec3]:
        """:meth:`__call__` on the 13 flat states (position, velocity, quaternion, rates) of the rigid body.

        :class:`sim.rigid_body.RigidBody` uses this when present: it saves building four tuples per RK4 stage.
        """
        px, _, pz, vx, _, _, w, x, y, z, wp, wq, wr = s
        d0, d1, d2 = self._d
        # Rows 0 and 2 of R(q).
        r20 = 2.0 * (x * z - w * y)
        r21 = 2.0 * (y * z + w * x)
        r22 = 1.0 - 2.0 * (x * x + y * y)
        tz = pz + r20 * d0 + r21 * d1 + r22 * d2
        r00 = 1.0 - 2.0 * (y * y + z * z)
        r01 = 2.0 * (x * y - w * z)
        r02 = 2.0 * (x * z + w * y)
        surf = self.ceiling(px + r00 * d0 + r01 * d1 + r02 * d2) if self._flat is None else self._flat
        if tz > surf:
            return _ZERO3, _ZERO3
        fz = self._k * (surf - tz)
        if self._tip_friction:
            # ω × d (body), then its world x component.
            vx += r00 * (wq * d2 - wr * d1) + r01 * (wr * d0 - wp * d2) + r02 * (wp * d1 - wq * d0)
        fx = -self._mu * vx
        # Rᵀ f with f = (fx, 0, fz): needs columns of R, i.e. rows 0 and 2 (row 1 multiplies f_y = 0).
        b0 = r00 * fx + r20 * fz
        b1 = r01 * fx + r21 * fz
        b2 = r02 * fx + r22 * fz
        return (fx, 0.0, fz), (d1 * b2 - d2 * b1, d2 * b0 - d0 * b2, d0 * b1 - d1 * b0)

    def reading(
        self,
        position: Sequence[float],
        velocity: Sequence[float],
        quaternion: Quat,
        rates: Sequence[float],
    ) -> ContactReading:
        """Everything about the contact at one state (tip kinematics, penetration, tip and CoG wrenches)."""
        w, x, y, z = quaternion
        R = (
            (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
            (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
            (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)),
        )
        d = self.params.tool_offset
        wp, wq, wr = rates
        wxd = (wq * d[2] - wr * d[1], wr * d[0] - wp * d[2], wp * d[1] - wq * d[0])
        tip = tuple(position[i] + sum(R[i][k] * d[k] for k in range(3)) for i in range(3))
        tipv = tuple(velocity[i] + sum(R[i][k] * wxd[k] for k in range(3)) for i in range(3))
        surf = self.ceiling(tip[0])
        gap = tip[2] - surf
        f, tau = self(0.0, position, velocity, quaternion, rates)
        fb = tuple(sum(R[k][i] * f[k] for k in range(3)) for i in range(3))
        return ContactReading(
            in_contact=gap <= 0.0,
            penetration=max(0.0, -gap),
            gap=gap,
            tip_position=tip,  # type: ignore[arg-type]
            tip_velocity=tipv,  # type: ignore[arg-type]
            surface_z=surf,
            force_tip_world=f,
            force_tip_body=fb,  # type: ignore[arg-type]
            force_world=f,
            torque_body=tau,
        )

    def readings(
        self,
        position: np.ndarray,
        velocity: np.ndarray,
        quaternion: np.ndarray,
        rates: np.ndarray,
    ) -> dict[str, np.ndarray]:
        """:meth:`reading` vectorised over n samples of a run (the same law as :meth:`wrench_flat`).

        Parameters
        ----------
        position, velocity : (n, 3) arrays
            CoG position [m] and velocity [m/s], world NED.
        quaternion : (n, 4) array
            Attitude (w, x, y, z), body FRD → world NED.
        rates : (n, 3) array
            Body rates ω [rad/s], body FRD.

        Returns
        -------
        dict of (n,) arrays
            ``tip_x``, ``tip_z`` [m] and ``tip_vx``, ``tip_vz`` [m/s] (tool tip, world NED); ``surface_z`` p_z(t_x)
            [m]; ``gap`` t_z − p_z [m]; ``penetration`` max(0, p_z − t_z) [m]; ``in_contact`` (bool, t_z ≤ p_z);
            ``force_x``, ``force_z`` [N], the contact force on the tip (= f_e at the CoG), world NED.
        """
        p = self.params
        d = np.array(p.tool_offset)
        R = rotations_from_quats(quaternion)
        pos = np.asarray(position, dtype=float)
        vel = np.asarray(velocity, dtype=float)
        tip = pos + R @ d
        tip_v = vel + np.einsum("nij,nj->ni", R, np.cross(np.asarray(rates, dtype=float), d))
        n = len(tip)
        if self._flat is not None:
            surf = np.full(n, self._flat)
        else:
            surf = np.fromiter((self.ceiling(float(v)) for v in tip[:, 0]), float, n)
        gap = tip[:, 2] - surf
        inside = gap <= 0.0
        pen = np.where(inside, -gap, 0.0)
        vx = tip_v[:, 0] if self._tip_friction else vel[:, 0]
        return {
            "tip_x": tip[:, 0],
            "tip_z": tip[:, 2],
            "tip_vx": tip_v[:, 0],
            "tip_vz": tip_v[:, 2],
            "surface_z": surf,
            "gap": gap,
            "penetration": pen,
            "in_contact": inside,
            "force_x": np.where(inside, -self._mu * vx, 0.0),
            "force_z": self._k * pen,
        }

    def tip_z(self, position: Sequence[float], quaternion: Quat) -> float:
        """Tool-tip z [m], world NED."""
        w, x, y, z = quaternion
        d0, d1, d2 = self.params.tool_offset
        return position[2] + 2.0 * (x * z - w * y) * d0 + 2.0 * (y * z + w * x) * d1 + (
            1.0 - 2.0 * (x * x + y * y)) * d2
