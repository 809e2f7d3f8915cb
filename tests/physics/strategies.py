"""Hypothesis strategies for states and desired bodies shared by the physics tests."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from offboard.physics.params import DesiredPhysics, VehicleParams

finite = {"allow_nan": False, "allow_infinity": False}


def vec3(lo: float, hi: float) -> st.SearchStrategy[tuple[float, float, float]]:
    return st.tuples(*(st.floats(lo, hi, **finite) for _ in range(3)))


@st.composite
def spd_matrix(draw, lo: float, hi: float, coupled: bool = True) -> tuple:
    """A symmetric positive definite 3x3 with eigenvalues in [lo, hi] (random rotation if coupled)."""
    eig = np.array(draw(vec3(lo, hi)))
    if coupled:
        a = np.array(draw(st.tuples(*(st.floats(-1, 1, **finite) for _ in range(9))))).reshape(3, 3)
        q, _ = np.linalg.qr(a + 3.0 * np.eye(3))
    else:
        q = np.eye(3)
    m = q @ np.diag(eig) @ q.T
    m = 0.5 * (m + m.T)
    return tuple(tuple(float(x) for x in row) for row in m)


@st.composite
def vehicles(draw) -> VehicleParams:
    J = draw(spd_matrix(0.005, 0.2, coupled=draw(st.booleans())))
    return VehicleParams(draw(st.floats(0.3, 5.0)), J, draw(st.floats(0.2, 3.0)))


@st.composite
def desired_bodies(draw, vehicle: VehicleParams) -> DesiredPhysics:
    N = np.array(draw(spd_matrix(0.05, 5.0, coupled=draw(st.booleans()))))
    extra = np.array(draw(spd_matrix(0.1, 20.0)))
    KRb = vehicle.k_d * N + extra  # K_R_bar - k_d N = extra > 0 (eq. 36)
    return DesiredPhysics(
        mass=draw(st.floats(0.1, 5.0)),
        inertia=N,
        stiffness=draw(spd_matrix(0.5, 30.0)),
        damping_thrust=draw(st.floats(0.5, 60.0)),
        damping_rot=KRb,
        attitude=(draw(st.floats(-0.5, 0.5)), draw(st.floats(-0.5, 0.5)), draw(st.floats(-3.14, 3.14))),
    )


@st.composite
def states(draw) -> dict:
    return {
        "position": draw(vec3(-50.0, 50.0)),
        "velocity": draw(vec3(-8.0, 8.0)),
        "euler": (draw(st.floats(-1.2, 1.2)), draw(st.floats(-1.2, 1.2)), draw(st.floats(-3.14159, 3.14159))),
        "rates": draw(vec3(-4.0, 4.0)),
        "force_ext": draw(vec3(-20.0, 20.0)),
        "torque_ext": draw(vec3(-2.0, 2.0)),
        "z": (draw(st.floats(0.0, 30.0)), *draw(vec3(-5.0, 5.0))),
    }
