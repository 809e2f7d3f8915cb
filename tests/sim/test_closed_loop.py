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
from offboard.physics.rotations import (
    euler_from_quat,
    euler_rate_matrix,
    quat_from_euler,
    quat_to_rotation,
    rotation_matrix,
)
from sim.closed_loop import ClosedLoopDivergedError, ClosedLoopFailsafeError, simulate
from sim.quat_series import euler_from_quats, rotations_from_quats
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
    """Closed loop (41) in (x, ẋ, η, η̇) (docs/conventions.md): the desired body integrated on its own."""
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

# Large attitudes: pitch up to ~0.8 rad, and a desired heading ψ* = −3.0 rad across ±π from a start at ψ = ±3 rad,
# so the yaw crosses ±π (the plant's ψ wraps, the target's does not).
TILTED = DesiredPhysics(1.0, (0.6, 0.8, 0.5), (3.0, 3.0, 2.0), 15.0, (5.0, 5.0, 4.0), (0.0, 0.55, -3.0))
S_TILTED_UP = BodyState.from_euler(position=(0.0, 0.0, -1.0), velocity=(0.3, 0.2, -0.1), euler=(0.3, 0.78, 3.0),
                                   rates=(0.2, 0.3, 1.2))
S_TILTED_DOWN = BodyState.from_euler(position=(0.0, 0.0, -1.0), velocity=(0.3, 0.2, -0.1),
                                     euler=(-0.2, -0.7, -3.05), rates=(0.1, -0.4, -1.0))


def _wrapped(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@pytest.mark.parametrize(
    "des, s0, large",
    [(BODIES[0], S0, False), (BODIES[1], S0, False), (BODIES[2], S0, False),
     (TILTED, S_TILTED_UP, True), (TILTED, S_TILTED_DOWN, True)],
    ids=["light-anisotropic", "heavy-full-N", "fig3-like", "pitch-0.78-yaw-across-pi", "pitch-minus-0.7-yaw-across-pi"],
)
def test_continuous_closed_loop_equals_target_dynamics_41(des, s0, large):
    """Test 5b: plant (6)-(7) + the law inside RK4 agrees with (41) integrated on its own, to 1e-6 over 5 s.
    ψ is compared wrapped to (−π, π] (the plant's Euler angles come from its quaternion)."""
    ctrl = IdaPbcController(VEHICLE, des)
    body = RigidBody(RigidBodyParams(M, J, drag=(0.0, 0.0, 0.0), gravity=G), s0)
    res = simulate(body, ctrl, 5.0, control_dt=1e-3, wrench=WRENCH, known_wrench=True, z=z_of_t, continuous=True)
    eta0 = np.array(s0.euler())
    deta0 = np.array(euler_rate_matrix(eta0)) @ np.array(s0.rates)
    y0 = np.concatenate((s0.position, s0.velocity, eta0, deta0))
    sol = solve_ivp(target_rhs(des), (0.0, 5.0), y0, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
    ref = sol.sol(res.t)
    pos_err = np.max(np.abs(res.position - ref[0:3].T))
    d_eta = res.euler - ref[6:9].T
    d_eta[:, 2] = _wrapped(d_eta[:, 2])
    ang_err = np.max(np.abs(d_eta))
    assert pos_err <= 1e-6, pos_err
    assert ang_err <= 1e-6, ang_err
    # The run is not trivial: the body moved and turned.
    assert np.ptp(res.position, axis=0).max() > 0.5 and np.ptp(res.euler, axis=0).max() > 0.1
    if large:
        assert np.max(np.abs(res.euler[:, 1])) >= 0.7
        assert ref[8].max() > np.pi or ref[8].min() < -np.pi  # the target's yaw crossed ±π ...
        assert np.max(np.abs(np.diff(res.euler[:, 2]))) > np.pi  # ... and the plant's wrapped yaw jumped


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


@pytest.mark.parametrize("drag", [0.0, 0.5])
@settings(max_examples=20, deadline=None)
@given(des=DESIRED, s0=STATES)
def test_energy_never_increases_under_continuous_control(drag, des, s0):
    """Test 5c: z = 0, w_e = 0: H_d of (19) is non-increasing (Prop. 2), without drag (R_d of (35) alone
    dissipates) and with the plant's drag (it only adds loss)."""
    ctrl = IdaPbcController(VEHICLE, des)
    body = RigidBody(RigidBodyParams(M, J, drag=(drag, drag, drag), gravity=G), s0)
    res = simulate(body, ctrl, 1.0, control_dt=2e-3, continuous=True)
    dH = np.diff(res.hamiltonian)
    scale = 1.0 + np.max(np.abs(res.hamiltonian))
    assert np.max(dH) <= 1e-10 * scale, np.max(dH)
    # and it is consistent with the reported dissipation D: over the run H_d falls by at least ∫ D dt (drag only
    # adds loss; without drag by exactly ∫ D dt). Trapezoid quadrature, so allow 2 % for its error on the fastest
    # modes drawn here.
    loss = np.sum(0.5 * (res.dissipation[1:] + res.dissipation[:-1]) * np.diff(res.t))
    drop = res.hamiltonian[0] - res.hamiltonian[-1]
    assert drop >= 0.98 * loss - 1e-10 * scale
    if drag == 0.0:
        assert drop <= 1.02 * loss + 1e-10 * scale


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
    with pytest.raises(ValueError, match="shorter than one control period"):
        simulate(RigidBody(RigidBodyParams(M, J)), IdaPbcController(VEHICLE, des), 5e-4, control_dt=1e-3)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="duration"):
            simulate(RigidBody(RigidBodyParams(M, J)), IdaPbcController(VEHICLE, des), bad)


def test_a_plant_the_controller_does_not_model_is_refused_unless_allowed():
    des = DesiredPhysics(1.0, (1.0, 1.0, 1.0), (2.0, 2.0, 2.0), 50.0, (5.0, 5.0, 5.0))  # level
    ctrl = IdaPbcController(VEHICLE, des)
    for params, what in ((RigidBodyParams(1.2, J, gravity=G), "mass"),
                         (RigidBodyParams(M, (0.03, 0.03, 0.04), gravity=G), "inertia"),
                         (RigidBodyParams(M, J, gravity=9.7), "gravity")):
        with pytest.raises(ValueError, match=rf"{what} .*allow_model_mismatch=True"):
            simulate(RigidBody(params, S0), ctrl, 0.1)
    # Robustness test: allowed, and the 20 % heavier plant then sinks where the nominal one hovers.
    hover = (M * G, 0.0, 0.0, 0.0)
    heavy = simulate(RigidBody(RigidBodyParams(1.2, J, gravity=G)), ctrl, 1.0, z=hover, allow_model_mismatch=True)
    nominal = simulate(RigidBody(RigidBodyParams(M, J, gravity=G)), ctrl, 1.0, z=hover)
    assert abs(nominal.position[-1, 2]) < 1e-9 and heavy.position[-1, 2] > 0.01


def test_divergence_raises_with_the_time_it_happened():
    """A desired body far too fast for the 1 kHz hold (k̄_T/m_d = 5e10 1/s) blows up; the error says when."""
    fast = DesiredPhysics(1e-9, (1.0, 1.0, 1.0), (2.0, 2.0, 2.0), 50.0, (5.0, 5.0, 5.0))
    body = RigidBody(RigidBodyParams(M, J, gravity=G))
    with pytest.raises(ClosedLoopDivergedError, match="diverged at t = ") as info:
        simulate(body, IdaPbcController(VEHICLE, fast), 1.0)
    assert 0.0 < info.value.t < 1.0 and isinstance(info.value, FloatingPointError)
    assert info.value.cause is not None


def test_generalised_input_is_recorded():
    res = simulate(RigidBody(RigidBodyParams(M, J, gravity=G), S0), IdaPbcController(VEHICLE, BODIES[0]), 0.05)
    ctrl = IdaPbcController(VEHICLE, BODIES[0])
    i = 17
    out = ctrl.step(res.position[i], res.velocity[i], res.euler[i], res.rates[i], (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                    (0.0, 0.0, 0.0, 0.0))
    assert res.tau[i] == pytest.approx(out.tau, rel=1e-12, abs=1e-12)
    assert res.torque[i] == pytest.approx(out.torque, rel=1e-12, abs=1e-12)


def test_sampled_mode_commands_what_the_apps_cycle_commands():
    """Each sample goes through offboard.flight.cycle.ControlCycle with the ideal adapter and the fixed-input task:
    an independent cycle fed the recorded sample gives the setpoint the plant was given, bit for bit."""
    from offboard.flight.cycle import ControlCycle
    from offboard.output.adapters import IdealOutput
    from offboard.tasks.fixed import FixedInputTask
    from offboard.telemetry.state import HEARTBEAT, POSITION, Attitude, LocalPosition, TelemetryState
    from offboard.telemetry.wrench import NoWrench

    des = BODIES[0]
    zc = (M * G + 0.3, 0.1, -0.2, 0.05)
    res = simulate(RigidBody(RigidBodyParams(M, J, drag=(0.5, 0.5, 0.5), gravity=G), S0),
                   IdaPbcController(VEHICLE, des), 0.2, known_wrench=False, z=zc)
    cycle = ControlCycle(IdaPbcController(VEHICLE, des), IdealOutput(), NoWrench(), max_tilt=1.0)
    cycle.task = FixedInputTask(zc, des.attitude)
    cycle.start_task()
    for i in (0, 17, 123, len(res.t) - 1):
        t = float(res.t[i])
        state = TelemetryState({POSITION: 1e-3, HEARTBEAT: 1.0})
        state.position = LocalPosition(t, tuple(res.position[i]), tuple(res.velocity[i]))
        state.stamp(POSITION, t)
        state.stamp(HEARTBEAT, t)
        quat = tuple(float(v) for v in res.quaternion[i])
        rec = cycle.step(Attitude(t, euler_from_quat(quat), tuple(res.rates[i])), state)
        assert rec.setpoint == (res.thrust[i], *res.torque[i])  # type: ignore[union-attr]
        assert rec.hamiltonian == res.hamiltonian[i] and rec.phase == "fixed"  # type: ignore[union-attr]


def test_the_euler_guard_band_stops_a_sampled_run_as_the_app_would():
    """Pitch 83 deg is inside the guard band (Remark 2): the cycle fails safe, so the sampled run stops there with
    the cycle's reason; the continuous law (no cycle) flags it and goes on."""
    s0 = BodyState.from_euler(position=(0.0, 0.0, -1.0), euler=(0.0, 1.45, 0.0))
    des = BODIES[2]
    with pytest.raises(ClosedLoopFailsafeError, match="Euler guard band") as info:
        simulate(RigidBody(RigidBodyParams(M, J, gravity=G), s0), IdaPbcController(VEHICLE, des), 0.05)
    assert info.value.t == 0.0 and "guard band" in info.value.reason
    assert isinstance(info.value, ClosedLoopDivergedError)  # callers that stop on a run that cannot go on
    cont = simulate(RigidBody(RigidBodyParams(M, J, gravity=G), s0), IdaPbcController(VEHICLE, des), 0.002,
                    continuous=True)
    assert cont.in_guard[0]


def test_max_tilt_is_the_cycles_tilt_check():
    s0 = BodyState.from_euler(position=(0.0, 0.0, -1.0), euler=(0.5, 0.0, 0.0))
    des = BODIES[2]
    with pytest.raises(ClosedLoopFailsafeError, match=r"tilt 29 deg beyond 1\.5 x the limit 17"):
        simulate(RigidBody(RigidBodyParams(M, J, gravity=G), s0), IdaPbcController(VEHICLE, des), 0.05,
                 max_tilt=0.3)
    ok = simulate(RigidBody(RigidBodyParams(M, J, gravity=G), s0), IdaPbcController(VEHICLE, des), 0.05)
    assert not ok.in_guard.any()  # the default limit (pi) never cuts a run


@settings(max_examples=30)
@given(st.tuples(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1)))
def test_vectorised_rotations_equal_the_scalar_ones(euler):
    q = np.array([quat_from_euler(euler), quat_from_euler((euler[0], -euler[1], euler[2]))])
    e = euler_from_quats(q)
    R = rotations_from_quats(q)
    for k in range(2):
        assert e[k] == pytest.approx(euler_from_quat(q[k]), abs=1e-12)
        assert R[k] == pytest.approx(np.array(quat_to_rotation(q[k])), abs=1e-15)
    with pytest.raises(ValueError, match=r"\(n, 4\)"):
        euler_from_quats(np.zeros((3, 3)))
