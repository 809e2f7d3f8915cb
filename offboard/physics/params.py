"""Validated parameters of the real vehicle and of the desired physical body (paper Secs. III–IV).

Every constructor checks its values and raises :class:`ParameterError` with a message that names the
parameter, the rule it broke and what to change. Matrices are stored as tuples of tuples of floats
(row-major, 3×3); they may be given as 3 numbers (a diagonal), 9 numbers (row-major) or a 3×3 nested
sequence.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from offboard.physics.rotations import Mat3, Vec3

__all__ = [
    "DesiredPhysics",
    "ParameterError",
    "VehicleParams",
    "as_matrix3",
    "as_vector3",
    "check_compatible",
]


class ParameterError(ValueError):
    """A physical or controller parameter is invalid; the message says which and how to fix it."""


def _positive(name: str, value: float, unit: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number [{unit}], got {value!r}") from None
    if not math.isfinite(v) or v <= 0.0:
        raise ParameterError(f"{name} must be finite and > 0 [{unit}], got {value!r}: choose a positive value")
    return v


def _only_numbers(name: str, value: object, what: str) -> None:
    """Refuse booleans and strings anywhere in ``value`` (numpy would read ``true`` as 1.0 and ``"2"`` as 2.0): a
    TOML ``drag = [0.5, true, 0.5]`` or ``["0.5", ...]`` is a mistake to name, not a number to use."""
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, np.ndarray):
            if v.dtype.kind not in "iuf":
                raise ParameterError(f"{name} must be {what}, got {value!r}")
        elif isinstance(v, bool | np.bool_ | str | bytes):
            raise ParameterError(f"{name} must be {what}, got {value!r}")
        elif isinstance(v, list | tuple):
            stack.extend(v)


def as_vector3(name: str, value: Sequence[float] | float) -> Vec3:
    """Three finite floats from a sequence of 3 numbers; raises :class:`ParameterError` otherwise (booleans and
    strings included)."""
    _only_numbers(name, value, "3 numbers")
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be 3 numbers, got {value!r}") from None
    if arr.size != 3:
        raise ParameterError(f"{name} must be 3 numbers, got {arr.size}: {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite, got {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def as_matrix3(name: str, value: Sequence[float] | Sequence[Sequence[float]] | float) -> Mat3:
    """A 3×3 matrix from a scalar (times identity), 3 numbers (diagonal), 9 numbers or a 3×3 sequence (of numbers:
    booleans and strings are refused)."""
    _only_numbers(name, value, "a number, 3 numbers, 9 numbers or a 3x3 matrix")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number, 3 numbers, 9 numbers or a 3x3 matrix, got {value!r}") from None
    if arr.ndim == 0:
        arr = float(arr) * np.eye(3)
    elif arr.size == 3 and arr.ndim == 1:
        arr = np.diag(arr)
    elif arr.size == 9:
        arr = arr.reshape(3, 3)
    else:
        raise ParameterError(
            f"{name} must be a number, 3 numbers (diagonal), 9 numbers or a 3x3 matrix, got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite, got {arr.tolist()}")
    return tuple(tuple(float(x) for x in row) for row in arr)  # type: ignore[return-value]


def _spd(name: str, m: Mat3, unit: str) -> Mat3:
    a = np.array(m)
    if not np.allclose(a, a.T, rtol=1e-9, atol=1e-12):
        raise ParameterError(f"{name} must be symmetric [{unit}], got {a.tolist()}: make it equal to its transpose")
    eig = np.linalg.eigvalsh(a)
    if eig.min() <= 0.0:
        raise ParameterError(
            f"{name} must be positive definite [{unit}]; its smallest eigenvalue is {eig.min():.6g}: "
            "use a matrix whose eigenvalues are all > 0 (e.g. a positive diagonal)"
        )
    return m


@dataclass(frozen=True)
class VehicleParams:
    """The real quadrotor as the controller models it (paper eqs. 6–8).

    Parameters
    ----------
    mass : float
        Mass m [kg], > 0.
    inertia : 3×3, 3 or 9 numbers
        Inertia J [kg m²] about the CoG in body FRD; symmetric positive definite.
    k_d : float
        Precompensation damping k_d [1/s] of eq. (8), > 0 (paper: 1).
    gravity : float
        Gravity g [m/s²], > 0, along +z of the NED world frame.
    """

    mass: float
    inertia: Mat3
    k_d: float = 1.0
    gravity: float = 9.81

    def __post_init__(self) -> None:
        object.__setattr__(self, "mass", _positive("vehicle mass m", self.mass, "kg"))
        object.__setattr__(self, "k_d", _positive("precompensation gain k_d", self.k_d, "1/s"))
        object.__setattr__(self, "gravity", _positive("gravity g", self.gravity, "m/s^2"))
        j = _spd("vehicle inertia J", as_matrix3("vehicle inertia J", self.inertia), "kg m^2")
        object.__setattr__(self, "inertia", j)


@dataclass(frozen=True)
class DesiredPhysics:
    """The body the controlled quadrotor should behave as (paper eqs. 17–19, 28, 36, 42).

    Parameters
    ----------
    mass : float
        Desired mass m_d [kg], > 0.
    inertia : 3×3, 3 or 9 numbers
        Desired rotational inertia N [kg m²] for the Euler-angle dynamics ``N η̈ = …``; SPD.
    stiffness : 3×3, 3 or 9 numbers
        K_P [N m/rad] of the rotational potential ``½ (η − η*)ᵀ K_P (η − η*)``; SPD.
    attitude : 3 numbers
        Desired attitude η* = (φ*, θ*, ψ*) [rad], ZYX, where the rotational potential is minimal.
    damping_thrust : float
        k̄_T [N s/m], damping along the thrust axis, > 0.
    damping_rot : 3×3, 3 or 9 numbers
        K̄_R [N m s/rad], rotational damping; SPD, and K̄_R − k_d N must be SPD (checked with the
        vehicle in :func:`check_compatible`).
    """

    mass: float
    inertia: Mat3
    stiffness: Mat3
    damping_thrust: float
    damping_rot: Mat3
    attitude: Vec3 = field(default=(0.0, 0.0, 0.0))

    def __post_init__(self) -> None:
        object.__setattr__(self, "mass", _positive("desired mass m_d", self.mass, "kg"))
        object.__setattr__(
            self, "damping_thrust", _positive("thrust damping k_T_bar", self.damping_thrust, "N s/m")
        )
        for attr, label, unit in (
            ("inertia", "desired inertia N", "kg m^2"),
            ("stiffness", "rotational stiffness K_P", "N m/rad"),
            ("damping_rot", "rotational damping K_R_bar", "N m s/rad"),
        ):
            object.__setattr__(self, attr, _spd(label, as_matrix3(label, getattr(self, attr)), unit))
        att = as_vector3("desired attitude eta*", self.attitude)
        if abs(att[1]) >= 1.2:
            raise ParameterError(
                f"desired pitch theta* = {att[1]:.3f} rad is too close to the Euler singularity at +-pi/2 "
                "(Remark 2): keep |theta*| < 1.2 rad"
            )
        if abs(att[0]) >= 1.2:
            raise ParameterError(f"desired roll phi* = {att[0]:.3f} rad is too large: keep |phi*| < 1.2 rad")
        object.__setattr__(self, "attitude", att)


def check_compatible(vehicle: VehicleParams, desired: DesiredPhysics) -> None:
    """Raise :class:`ParameterError` unless K̄_R − k_d N is positive definite (needed by eq. 36).

    Otherwise K_R = N⁻¹(K̄_R − k_d N)N⁻¹ of eq. (36) is not positive definite and the damping
    injection (32) would inject energy.
    """
    a = np.array(desired.damping_rot) - vehicle.k_d * np.array(desired.inertia)
    eig = np.linalg.eigvalsh(0.5 * (a + a.T))
    if eig.min() <= 0.0:
        raise ParameterError(
            "K_R_bar - k_d N must be positive definite (eq. 36), but its smallest eigenvalue is "
            f"{eig.min():.6g} with k_d = {vehicle.k_d:g}: raise the rotational damping K_R_bar above "
            f"k_d N (e.g. > {vehicle.k_d * np.linalg.eigvalsh(np.array(desired.inertia)).max():.6g} on each axis), "
            "lower the desired inertia N, or lower k_d"
        )
