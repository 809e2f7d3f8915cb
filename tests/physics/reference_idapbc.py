"""A literal, matrix-by-matrix implementation of the paper's printed law, for checking the fast controller.

Every line names its equation. Slow (numpy on small matrices) and deliberately free of the algebraic
reductions that :mod:`offboard.physics.idapbc` uses. Eq. (9) is taken with the corrected sign of docs/conventions.md:
``Q = −Ṫ T⁻¹ + T J⁻¹ S(ω) J T⁻¹``.
"""

from __future__ import annotations

import numpy as np

from offboard.physics.params import DesiredPhysics, VehicleParams
from offboard.physics.rotations import euler_rate_matrix, euler_rate_matrix_dot, rotation_matrix, wrap_angle


def skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def reference_law(vp: VehicleParams, dp: DesiredPhysics, x, v, eta, omega, f_e, tau_e, z):
    """Return (u = (ρ, τ), τ̄) of eqs. (40) and (8) for one state."""
    x, v, eta, omega = (np.asarray(a, float) for a in (x, v, eta, omega))
    f_e, tau_e, z = (np.asarray(a, float) for a in (f_e, tau_e, z))
    m, g, kd = vp.mass, vp.gravity, vp.k_d
    J = np.array(vp.inertia)
    md = dp.mass
    N = np.array(dp.inertia)
    KP = np.array(dp.stiffness)
    KRb = np.array(dp.damping_rot)
    I3 = np.eye(3)

    R = np.array(rotation_matrix(eta))
    T = np.array(euler_rate_matrix(eta))
    eta_dot = T @ omega
    Tdot = np.array(euler_rate_matrix_dot(eta, eta_dot))

    # (11), (18): inertia matrices; (14): input matrix.
    M = np.block([[m * I3, np.zeros((3, 3))], [np.zeros((3, 3)), I3]])
    Md = np.block([[md * I3, np.zeros((3, 3))], [np.zeros((3, 3)), N]])
    G1 = -R @ np.array([0.0, 0.0, 1.0])
    G = np.zeros((6, 4))
    G[0:3, 0] = G1
    G[3:6, 1:4] = I3
    Gplus = np.linalg.inv(G.T @ G) @ G.T

    # (13), (28), (42): gradients of H and H_d with respect to q (yaw error wrapped).
    e = eta - np.array(dp.attitude)
    e[2] = wrap_angle(e[2])
    dH_dq = np.array([0.0, 0.0, -m * g, 0.0, 0.0, 0.0])
    dHd_dq = np.concatenate([[0.0, 0.0, -md * g], KP @ e])
    q_dot = np.concatenate([v, eta_dot])
    dHd_dpbar = q_dot  # M_d^{-1} p_bar with p_bar = M_d q_dot

    Mi = np.linalg.inv(M)
    Mdi = np.linalg.inv(Md)
    # (29)
    u_es = Gplus @ (dH_dq - M @ Mdi @ dHd_dq)
    # (36)
    kT = (m / md) ** 2 * dp.damping_thrust
    Ni = np.linalg.inv(N)
    KR = Ni @ (KRb - kd * N) @ Ni
    Kv = np.zeros((4, 4))
    Kv[0, 0] = kT
    Kv[1:4, 1:4] = KR
    # (32)
    y1 = G.T @ Mi.T @ Md.T @ dHd_dpbar
    u_di = -Kv @ y1
    # (38)
    w_e = np.concatenate([f_e, tau_e])
    v1 = Gplus @ (M @ Mdi @ (np.eye(6) - Md @ Mi) @ w_e) + z
    # (40)
    u = u_es + u_di + v1
    tau = u[1:4]
    # (9) corrected, (8)
    Ti = np.linalg.inv(T)
    Ji = np.linalg.inv(J)
    Q = -Tdot @ Ti + T @ Ji @ skew(omega) @ J @ Ti
    tau_bar = J @ Ti @ ((-kd * I3 + Q) @ eta_dot + tau + (I3 - T @ Ji) @ tau_e)
    return u, tau_bar


def reference_damping_matrix(vp: VehicleParams, dp: DesiredPhysics, eta) -> np.ndarray:
    """R_d of eq. (34) with the gains (36) and R = blockdiag(0, k_d I) (docs/conventions.md item 5)."""
    m, kd = vp.mass, vp.k_d
    md = dp.mass
    N = np.array(dp.inertia)
    I3 = np.eye(3)
    M = np.block([[m * I3, np.zeros((3, 3))], [np.zeros((3, 3)), I3]])
    Md = np.block([[md * I3, np.zeros((3, 3))], [np.zeros((3, 3)), N]])
    R = np.array(rotation_matrix(eta))
    G = np.zeros((6, 4))
    G[0:3, 0] = -R[:, 2]
    G[3:6, 1:4] = I3
    Ni = np.linalg.inv(N)
    Kv = np.zeros((4, 4))
    Kv[0, 0] = (m / md) ** 2 * dp.damping_thrust
    Kv[1:4, 1:4] = Ni @ (np.array(dp.damping_rot) - kd * N) @ Ni
    Rp = np.zeros((6, 6))
    Rp[3:6, 3:6] = kd * I3
    Mi = np.linalg.inv(M)
    return Md @ Mi @ Rp + Md @ Mi @ G @ Kv @ G.T @ Mi.T @ Md.T
