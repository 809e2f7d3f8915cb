"""Closed loop of the plant and the IDA-PBC law (sim.closed_loop) against the paper's target dynamics (41)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from offboard.physics.idapbc import IdaPbcController
from offboard.physics.params import DesiredPhysics, VehicleParams
from offboard.physics.rotations import euler_rate_matrix, rotation_matrix
from sim.closed_loop import simulate
from sim.rigid_body import BodyState, RigidBody, RigidBodyParams
from sim.wrenches import SineWrench, sum_wrenches

M, G, KD = 1.0, 9.81, 1.0
J = ((0.025, 0.001, 0.0), (0.001, 0.027, -0.0005), (0.0, -0.0005, 0.032))
VEHICLE = VehicleParams(M, J, KD, G)

BODIES = [
    DesiredPhysics(0.5, (0.3, 0.5, 0.4), (2.0, 3.0, 1.5), 20.0, (5.0, 6.0, 4.0), (0.05, -0.1, 0.2)),
    DesiredPhysics(2.0, ((1.0, 0.2, 0.0), (0.2, 1.5, 0.1), (0.0, 0.1, 0.8)), (4.0, 4.0, 2.0), 8.0,
                   (6.0, 6.0, 5.0), (0.0, 0.0, 0.0)),
    DesiredPhysics(1.0, (1.0, 1.0, 1.0), (2.0, 2.0, 2.0), 50.0, (5.0, 5.0, 5.0), (0.0, -0.15, 0.0)),
]

# A known, smooth, time-varying external wrench (given to both plant and controller) and a time-varying z.
WRENCH = sum_wrenches(
    SineWrench(0.7, force_world=(0.8, -0.5, 1.2), torque_body=(0.03, -0.02, 0.01)),
    SineWrench(1.9, force_world=(-0.3, 0.4, 0.2), torque_body=(-0.01, 0.015, 0.02), phase=0.4),
)


def z_of_t(t: float) -> tuple[float, float, float, float]:
    return (M * G + 1.5 * math.sin(1.3 * t), 0.2 * math.cos(0.9 * t), -0.3 * math.sin(0.5 * t), 0.1 * math.sin(t))


def target_rhs(des: DesiredPhysics):
    """Closed loop (41) in (x, ẋ, η, η̇) (notes.md): the desired body integrated on its own."""
    md = des.mass
    N = np.array(des.inertia)
    Ninv = np.linalg.inv(N)
    KP = np.array(des.stiffness)
    KR = np.array(des.damping_rot)
    eta_star = np.array(des.attitude)

    def rhs(t, y):
        v, eta, deta = y[3:6], y[6:9], y[9:12]  # position y[0:3] does not enter (41)
        (fe, te) = WRENCH(t, None, None, None, None)
        fe, te = np.array(fe), np.array(te)
        zr, *zt = z_of_t(t)
        G1 = -np.array(rotation_matrix(eta))[:, 2]
        P = np.outer(G1, G1)
        acc = (md * G * np.array([0.0, 0.0, 1.0]) - des.damping_thrust * P @ v + P @ fe
               + (md / M) * (np.eye(3) - P) @ fe + (md / M) * G1 * zr) / md
        e = eta - eta_star
        e[2] = (e[2] + math.pi) % (2 * math.pi) - math.pi
        ddeta = Ninv @ (-KP @ e - KR @ deta + te) + np.array(zt)
        return np.concatenate((v, acc, deta, ddeta))

    return rhs


S0 = BodyState.from_euler(position=(0.3, -0.2, -1.0), velocity=(0.5, -0.3, 0.2), euler=(0.2, -0.1, 0.3),
                          rates=(0.4, -0.3, 0.2))


@pytest.mark.parametrize("des", BODIES, ids=["light-anisotropic", "heavy-full-N", "fig3-like"])
def test_continuous_closed_loop_equals_target_dynamics_41(des):
    ctrl = IdaPbcController(VEHICLE, des)
    body = RigidBody(RigidBodyParams(M, J, drag=(0.0, 0.0, 0.0), gravity=G), S0)
    res = simulate(body, ctrl, 5.0, control_dt=1e-3, wrench=WRENCH, known_wrench=True, z=z_of_t, continuous=True)
    eta0 = np.array(S0.euler())
    deta0 = np.array(euler_rate_matrix(eta0)) @ np.array(S0.rates)
    y0 = np.concatenate((S0.position, S0.velocity, eta0, deta0))
    sol = solve_ivp(target_rhs(des), (0.0, 5.0), y0, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
    ref = sol.sol(res.t)
    pos_err = np.max(np.abs(res.position - ref[0:3].T))
    ang_err = np.max(np.abs(res.euler - ref[6:9].T))
    assert pos_err <= 1e-6, pos_err
    assert ang_err <= 1e-6, ang_err
    # The run is not trivial: the body moved and turned.
    assert np.ptp(res.position, axis=0).max() > 0.5 and np.ptp(res.euler, axis=0).max() > 0.1


def test_unknown_wrench_breaks_the_match():
    """The same comparison fails when the controller is not told the wrench: the test can fail."""
    des = BODIES[0]
    ctrl = IdaPbcController(VEHICLE, des)
    body = RigidBody(RigidBodyParams(M, J, gravity=G), S0)
    res = simulate(body, ctrl, 2.0, control_dt=1e-3, wrench=WRENCH, known_wrench=False, z=z_of_t, continuous=True)
    eta0 = np.array(S0.euler())
    y0 = np.concatenate((S0.position, S0.velocity, eta0, np.array(euler_rate_matrix(eta0)) @ np.array(S0.rates)))
    sol = solve_ivp(target_rhs(des), (0.0, 2.0), y0, method="DOP853", rtol=1e-10, atol=1e-10, dense_output=True)
    assert np.max(np.abs(res.position - sol.sol(res.t)[0:3].T)) > 1e-3


DESIRED = st.builds(
    lambda md, n, kp, kt, extra, att: DesiredPhysics(md, n, kp, kt, tuple(KD * a + b for a, b in zip(n, extra,
                                                                                                       strict=True)),
                                                      att),
    st.floats(0.3, 3.0),
    st.tuples(*[st.floats(0.1, 3.0)] * 3),
    st.tuples(*[st.floats(0.5, 10.0)] * 3),
    st.floats(1.0, 50.0),
    st.tuples(*[st.floats(0.5, 10.0)] * 3),
    st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-1.0, 1.0)),
)
STATES = st.builds(
    lambda v, e, w: BodyState.from_euler(velocity=v, euler=e, rates=w),
    st.tuples(*[st.floats(-3.0, 3.0)] * 3),
    st.tuples(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(-2.5, 2.5)),
    st.tuples(*[st.floats(-2.0, 2.0)] * 3),
)


@settings(max_examples=25)
@given(des=DESIRED, s0=STATES)
def test_energy_never_increases_under_continuous_control(des, s0):
    """z = 0, w_e = 0 (drag on: it dissipates): H_d of (19) is non-increasing, Prop. 2."""
    ctrl = IdaPbcController(VEHICLE, des)
    body = RigidBody(RigidBodyParams(M, J, drag=(0.5, 0.5, 0.5), gravity=G), s0)
    res = simulate(body, ctrl, 1.0, control_dt=2e-3, continuous=True)
    dH = np.diff(res.hamiltonian)
    scale = 1.0 + np.max(np.abs(res.hamiltonian))
    assert np.max(dH) <= 1e-10 * scale, np.max(dH)
    # and it is consistent with the reported dissipation D: over the run H_d falls by at least ∫ D dt (drag only
    # adds loss). Trapezoid quadrature, so allow 2 % for its error on the fastest modes drawn here.
    loss = np.sum(0.5 * (res.dissipation[1:] + res.dissipation[:-1]) * np.diff(res.t))
    assert res.hamiltonian[0] - res.hamiltonian[-1] >= 0.98 * loss - 1e-10 * scale


def _energy_run(des, continuous, drag):
    s0 = BodyState.from_euler(velocity=(1.0, -0.5, 0.5), euler=(0.3, -0.3, 0.5), rates=(1.0, -1.0, 0.5))
    body = RigidBody(RigidBodyParams(M, J, drag=(drag, drag, drag), gravity=G), s0)
    return simulate(body, IdaPbcController(VEHICLE, des), 3.0, control_dt=1e-3, continuous=continuous)


ZOH_BODIES = (
    BODIES[0],
    BODIES[2],
    DesiredPhysics(0.5, (0.3, 0.3, 0.3), (2.0, 2.0, 2.0), 50.0, (5.0, 5.0, 5.0)),
    DesiredPhysics(0.5, (0.1, 0.1, 0.1), (5.5, 5.5, 5.5), 10.0, (50.0, 50.0, 50.0), (0.0, -0.15, 0.0)),
)


def test_energy_departures_with_1khz_zero_order_hold(capsys):
    """Sampled at 1 kHz (ZOH), z = 0, w_e = 0: the largest change of H_d over one control step, and how far
    the sampled H_d departs from the continuous-control H_d along the run (drag on and off)."""
    worst_dH = -np.inf
    worst_gap = worst_rel = 0.0
    for des in ZOH_BODIES:
        for drag in (0.0, 0.5):
            zoh = _energy_run(des, False, drag)
            cont = _energy_run(des, True, drag)
            worst_dH = max(worst_dH, float(np.max(np.diff(zoh.hamiltonian))))
            gap = float(np.max(np.abs(zoh.hamiltonian - cont.hamiltonian)))
            worst_gap = max(worst_gap, gap)
            worst_rel = max(worst_rel, gap / float(np.ptp(cont.hamiltonian)))
            assert zoh.hamiltonian[-1] < zoh.hamiltonian[0] - 1.0  # it dissipates overall
    with capsys.disabled():
        print(f"\n[1 kHz ZOH] max change of H_d over one control step: {worst_dH:+.3e} J "
              f"(negative: it never rose); max |H_d(ZOH) - H_d(continuous)|: {worst_gap:.3e} J "
              f"({100 * worst_rel:.2f} % of the energy range of the run)")
    assert worst_dH <= 0.0
    assert 0.0 < worst_gap < 0.1 and worst_rel < 0.01


def test_zoh_converges_to_continuous():
    des = BODIES[0]
    runs = {}
    for label, cont in (("zoh", False), ("cont", True)):
        body = RigidBody(RigidBodyParams(M, J, drag=(0.5, 0.5, 0.5), gravity=G), S0)
        runs[label] = simulate(body, IdaPbcController(VEHICLE, des), 2.0, control_dt=1e-3, wrench=WRENCH,
                               z=z_of_t, continuous=cont)
    err = np.max(np.abs(runs["zoh"].euler - runs["cont"].euler))
    assert 1e-7 < err < 2e-3


def test_substeps_and_input_validation():
    des = BODIES[2]
    a = simulate(RigidBody(RigidBodyParams(M, J, gravity=G), S0), IdaPbcController(VEHICLE, des), 0.5,
                 control_dt=2e-3, physics_substeps=4)
    assert a.t[-1] == pytest.approx(0.5) and len(a.t) == 251
    with pytest.raises(ValueError, match="physics_substeps"):
        simulate(RigidBody(RigidBodyParams(M, J)), IdaPbcController(VEHICLE, des), 0.1, physics_substeps=0)
    with pytest.raises(ValueError, match="z must be"):
        simulate(RigidBody(RigidBodyParams(M, J)), IdaPbcController(VEHICLE, des), 0.1, z=(1.0, 2.0))
