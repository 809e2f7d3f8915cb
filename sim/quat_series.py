"""Rotations of quaternion *time series* (numpy): the vectorised counterparts of :mod:`offboard.physics.rotations`.

The control loop works on plain floats (:func:`offboard.physics.rotations.euler_from_quat`,
:func:`~offboard.physics.rotations.quat_to_rotation`); the post-processing of a run (Euler angles of every
sample, tool-tip kinematics) works on arrays of samples and uses these. Same conventions: quaternions
(w, x, y, z) rotate body FRD vectors into the world NED frame; η = (φ, θ, ψ) are ZYX Euler angles [rad].
"""

from __future__ import annotations

import numpy as np

__all__ = ["euler_from_quats", "rotations_from_quats"]


def _components(quaternions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    q = np.asarray(quaternions, dtype=float)
    if q.ndim != 2 or q.shape[1] != 4:
        raise ValueError(f"quaternions must be an (n, 4) array of (w, x, y, z), got shape {q.shape}")
    return q[:, 0], q[:, 1], q[:, 2], q[:, 3]


def euler_from_quats(quaternions: np.ndarray) -> np.ndarray:
    """ZYX Euler angles of unit quaternions, vectorised :func:`offboard.physics.rotations.euler_from_quat`.

    Parameters
    ----------
    quaternions : (n, 4) array
        Unit quaternions (w, x, y, z), body FRD → world NED.

    Returns
    -------
    (n, 3) array
        (φ, θ, ψ) [rad]; θ is clamped to [−π/2, π/2] against rounding, φ and ψ lie in (−π, π].
    """
    w, x, y, z = _components(quaternions)
    sinp = np.clip(2.0 * (w * y - z * x), -1.0, 1.0)
    return np.column_stack((
        np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)),
        np.arcsin(sinp),
        np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)),
    ))


def rotations_from_quats(quaternions: np.ndarray) -> np.ndarray:
    """Body-to-world rotation matrices R, ``v_world = R @ v_body``, of an (n, 4) array of unit quaternions
    (w, x, y, z): the vectorised :func:`offboard.physics.rotations.quat_to_rotation`; returns (n, 3, 3)."""
    w, x, y, z = _components(quaternions)
    R = np.empty((len(w), 3, 3))
    R[:, 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[:, 0, 1] = 2.0 * (x * y - w * z)
    R[:, 0, 2] = 2.0 * (x * z + w * y)
    R[:, 1, 0] = 2.0 * (x * y + w * z)
    R[:, 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[:, 1, 2] = 2.0 * (y * z - w * x)
    R[:, 2, 0] = 2.0 * (x * z - w * y)
    R[:, 2, 1] = 2.0 * (y * z + w * x)
    R[:, 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R
