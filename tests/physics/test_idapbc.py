"""Tests of the IDA-PBC law (offboard/physics/idapbc.py) against the paper's equations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.physics.idapbc import ControllerInputError, IdaPbcController
from offboard.physics.params import DesiredPhysics, ParameterError, VehicleParams
from offboard.physics.rotations import euler_rate_matrix, euler_rate_matrix_dot, rotation_matrix
from tests.physics.reference_idapbc import reference_damping_matrix, reference_law
from tests.physics.strategies import desired_bodies, states, vehicles

VEHICLE = VehicleParams(1.0, (0.025, 0.025, 0.03), k_d=1.0)
SLIDE = DesiredPhysics(0.5, (1, 1, 1), (5.5, 5.5, 5.5), 10.0, (50, 50, 50), (0.0, -0.15, 0.0))


def _plant_euler_acceleration(vp: VehicleParams, euler, rates, torque_body, torque_ext) -> np.ndarray:
    """η̈ of the rigid body (6) under a body torque: Ṫ ω + T J⁻¹(−ω × Jω + τ̄ + τ_e)."""
    J = np.array(vp.inertia)
    w = np.asarray(rates, float)
    wdot = np.linalg.solve(J, -np.cross(w, J @ w) + np.asarray(torque_body) + np.asarray(torque_ext))
    T = np.array(euler_rate_matrix(euler))
    eta_dot = T @ w
    return np.array(euler_rate_matrix_dot(euler, eta_dot)) @ w + T @ wdot


@given(st.data())
def test_precompensation_turns_rigid_body_into_eq10(data):
    """(8) with (9) corrected turns (6) into η̈ = −k_d η̇ + τ + τ_e (10), to rounding."""
    vp = data.draw(vehicles())
    ctrl = IdaPbcController(vp, data.draw(desired_bodies(vp)))
    s = data.draw(states())
    out = ctrl.step(**s)
    eta_ddot = _plant_euler_acceleration(vp, s["euler"], s["rates"], out.torque, s["torque_ext"])
    expected = -vp.k_d * np.array(out.euler_rates) + np.array(out.tau) + np.array(s["torque_ext"])
    scale = 1.0 + np.abs(expected).max()
    assert np.allclose(eta_ddot, expected, rtol=0, atol=1e-9 * scale)


@given(st.data())
def test_fast_law_equals_literal_equations(data):
    """The reduced code equals a literal matrix evaluation of (8), (9) corrected, (29), (32), (36), (38), (40)."""
    vp = data.draw(vehicles())
    dp = data.draw(desired_bodies(vp))
    s = data.draw(states())
    out = IdaPbcController(vp, dp).step(**s)
    u, tau_bar = reference_law(vp, dp, s["position"], s["velocity"], s["euler"], s["rates"],
                               s["force_ext"], s["torque_ext"], s["z"])
    got_u = np.array([out.thrust, *out.tau])
    assert np.allclose(got_u, u, rtol=1e-9, atol=1e-9 * (1 + np.abs(u).max()))
    assert np.allclose(out.torque, tau_bar, rtol=1e-9, atol=1e-9 * (1 + np.abs(tau_bar).max()))


@given(st.data())
def test_damping_matrix_is_eq35_with_eq36(data):
    """R_d of (34) with the gains (36) is blockdiag(k̄_T G₁G₁ᵀ, K̄_R) (eq. 35 as corrected in
    docs/conventions.md), and the controller's reported dissipation is q̇ᵀ R_d q̇ with that literal R_d."""
    vp = data.draw(vehicles())
    dp = data.draw(desired_bodies(vp))
    s = data.draw(states())
    eta = s["euler"]
    Rd = reference_damping_matrix(vp, dp, eta)
    G1 = -np.array(rotation_matrix(eta))[:, 2]
    expected = np.zeros((6, 6))
    expected[0:3, 0:3] = dp.damping_thrust * np.outer(G1, G1)
    expected[3:6, 3:6] = np.array(dp.damping_rot)
    assert np.allclose(Rd, expected, atol=1e-9 * (1 + np.abs(expected).max()))
    assert np.linalg.eigvalsh(0.5 * (Rd + Rd.T)).min() >= -1e-9
    out = IdaPbcController(vp, dp).step(**s)
    q_dot = np.concatenate([s["velocity"], out.euler_rates])
    literal = float(q_dot @ Rd @ q_dot)
    assert out.dissipation == pytest.approx(literal, rel=1e-9, abs=1e-9)


def _closed_loop_rhs(vp: VehicleParams, ctrl: IdaPbcController, s: dict) -> dict:
    """Time derivative of (x, v, η, ω) of the true rigid body (6)-(7), no drag, under the law and the given wrench."""
    out = ctrl.step(**s)
    R = np.array(rotation_matrix(s["euler"]))
    acc = (-out.thrust * R[:, 2] + np.array(s["force_ext"])) / vp.mass + np.array([0.0, 0.0, vp.gravity])
    J = np.array(vp.inertia)
    w = np.array(s["rates"])
    wdot = np.linalg.solve(J, -np.cross(w, J @ w) + np.array(out.torque) + np.array(s["torque_ext"]))
    return {"position": np.array(s["velocity"]), "velocity": acc, "euler": np.array(out.euler_rates), "rates": wdot}


@given(st.data())
def test_energy_balance_of_the_ports(data):
    """Along the closed loop, dH_d/dt = −dissipation + power_z + power_ext (Prop. 2), by central differences."""
    vp = data.draw(vehicles())
    dp = data.draw(desired_bodies(vp))
    ctrl = IdaPbcController(vp, dp)
    s = data.draw(states())
    s["euler"] = (s["euler"][0], s["euler"][1], 0.3)  # away from the yaw wrap for the finite difference
    out = ctrl.step(**s)
    rhs = _closed_loop_rhs(vp, ctrl, s)
    h = 1e-6

    def shifted(sign: float) -> dict:
        t = dict(s)
        for k, d in rhs.items():
            t[k] = tuple(np.array(s[k]) + sign * h * d)
        return t

    hdot = (ctrl.step(**shifted(1.0)).hamiltonian - ctrl.step(**shifted(-1.0)).hamiltonian) / (2 * h)
    balance = -out.dissipation + out.power_z + out.power_ext
    scale = 1.0 + abs(out.dissipation) + abs(out.power_z) + abs(out.power_ext)
    assert out.dissipation >= 0.0
    assert hdot == pytest.approx(balance, abs=2e-5 * scale)


def test_yaw_error_wraps_across_pi():
    """A heading that crosses ±π gives a small, continuous error, not a 2π spin (docs/conventions.md item 6)."""
    dp = DesiredPhysics(1.0, (1, 1, 1), (2, 2, 2), 5.0, (5, 5, 5), (0.0, 0.0, math.pi - 0.02))
    ctrl = IdaPbcController(VEHICLE, dp)
    base = {"position": (0, 0, 0), "velocity": (0, 0, 0), "rates": (0, 0, 0)}
    psis = np.linspace(math.pi - 0.05, math.pi + 0.05, 41)
    outs = [ctrl.step(euler=(0.0, 0.0, float((p + math.pi) % (2 * math.pi) - math.pi)), **base) for p in psis]
    taus = np.array([o.tau[2] for o in outs])
    potentials = np.array([o.potential for o in outs])
    errors = psis - (math.pi - 0.02)
    assert np.allclose(taus, -2.0 * errors, atol=1e-9)  # τ_ψ = −N⁻¹K_P e_ψ, e_ψ wrapped
    assert np.allclose(potentials, 0.5 * 2.0 * errors**2, atol=1e-12)
    assert np.abs(np.diff(taus)).max() < 0.01


@pytest.mark.parametrize("theta", [math.pi / 2 - 1e-12, math.pi / 2, -math.pi / 2, 1.5, 2.0, -1.45])
def test_guard_band_keeps_output_finite_and_bounded(theta):
    """Near θ = ±π/2 (Remark 2) the output stays finite, bounded, and is flagged."""
    ctrl = IdaPbcController(VEHICLE, SLIDE)
    out = ctrl.step((0, 0, 0), (1, 0, 0), (0.3, theta, 0.5), (1.0, -1.0, 0.5))
    assert out.in_guard
    assert all(math.isfinite(v) for v in (out.thrust, *out.torque, out.hamiltonian))
    assert max(abs(t) for t in out.torque) < 20.0  # N m: vehicle torques stay physical


def test_outside_guard_band_not_flagged():
    out = IdaPbcController(VEHICLE, SLIDE).step((0, 0, 0), (0, 0, 0), (0.0, 1.3, 0.0), (0, 0, 0))
    assert not out.in_guard


@pytest.mark.parametrize("field", ["position", "velocity", "euler", "rates", "force_ext", "torque_ext", "z"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_is_refused(field, bad):
    ctrl = IdaPbcController(VEHICLE, SLIDE)
    args = {"position": [0.0] * 3, "velocity": [0.0] * 3, "euler": [0.0] * 3, "rates": [0.0] * 3,
            "force_ext": [0.0] * 3, "torque_ext": [0.0] * 3, "z": [9.81, 0.0, 0.0, 0.0]}
    args[field][1] = bad
    with pytest.raises(ControllerInputError, match=field):
        ctrl.step(**args)


def test_hover_balance_for_any_desired_mass():
    """z_ρ = m g balances gravity at rest for any m_d (docs/conventions.md 'Hover'); level and at η* no torque."""
    for md in (0.3, 1.0, 4.0):
        dp = DesiredPhysics(md, (1, 1, 1), (2, 2, 2), 5.0, (5, 5, 5))
        out = IdaPbcController(VEHICLE, dp).step((0, 0, -2), (0, 0, 0), (0, 0, 0), (0, 0, 0), z=(9.81, 0, 0, 0))
        assert out.thrust == pytest.approx(9.81)
        assert np.allclose(out.torque, 0.0)


def test_free_fall_thrust_follows_desired_mass():
    """Falling at v_z with z = 0: ρ = k̄_T (m/m_d) v_z, so a heavier desired body gets less braking thrust."""
    outs = []
    for md in (0.5, 1.0, 2.0):
        dp = DesiredPhysics(md, (1, 1, 1), (2, 2, 2), 50.0, (5, 5, 5))
        outs.append(IdaPbcController(VEHICLE, dp).step((0, 0, 0), (0, 0, 0.2), (0, 0, 0), (0, 0, 0)).thrust)
    assert outs == pytest.approx([50 * 2 * 0.2, 50 * 1 * 0.2, 50 * 0.5 * 0.2])


def test_set_desired_swaps_law_and_refuses_incompatible():
    ctrl = IdaPbcController(VEHICLE, SLIDE)
    s = ((0, 0, 0), (0.1, 0, 0.1), (0.05, -0.1, 0.2), (0.1, 0.2, 0.0))
    before = ctrl.step(*s)
    heavy = DesiredPhysics(2.0, (3, 3, 3), (5.5, 5.5, 5.5), 10.0, (50, 50, 50), (0.0, -0.15, 0.0))
    ctrl.set_desired(heavy)
    assert ctrl.step(*s) == IdaPbcController(VEHICLE, heavy).step(*s)
    bad = DesiredPhysics(2.0, (3, 3, 3), (5.5, 5.5, 5.5), 10.0, (2, 2, 2))  # K_R_bar - k_d N < 0
    with pytest.raises(ParameterError, match=r"eq\. 36"):
        ctrl.set_desired(bad)
    assert ctrl.desired is heavy
    assert ctrl.step(*s) != before


def test_set_attitude_equals_a_new_body_with_that_attitude():
    ctrl = IdaPbcController(VEHICLE, SLIDE)
    s = ((0, 0, 0), (0.1, 0, 0.1), (0.05, -0.1, 0.2), (0.1, 0.2, 0.0))
    ctrl.set_attitude((0.1, -0.2, 3.0))
    fresh = IdaPbcController(VEHICLE, DesiredPhysics(0.5, (1, 1, 1), (5.5, 5.5, 5.5), 10.0, (50, 50, 50),
                                                     (0.1, -0.2, 3.0)))
    assert ctrl.step(*s) == fresh.step(*s)
    assert ctrl.desired.attitude == (0.1, -0.2, 3.0) and ctrl.desired.mass == 0.5
    for bad in ((0.0, 1.3, 0.0), (math.nan, 0, 0), (0, 0), "abc"):
        with pytest.raises(ParameterError, match="desired attitude"):
            ctrl.set_attitude(bad)
    assert ctrl.desired.attitude == (0.1, -0.2, 3.0)


def test_numpy_inputs_accepted():
    ctrl = IdaPbcController(VEHICLE, SLIDE)
    a = ctrl.step(np.zeros(3), np.array([0.1, 0.0, 0.0]), np.array([0.0, -0.1, 0.0]), np.zeros(3))
    b = ctrl.step((0, 0, 0), (0.1, 0, 0), (0, -0.1, 0), (0, 0, 0))
    assert a.thrust == pytest.approx(b.thrust) and np.allclose(a.torque, b.torque)


@pytest.mark.parametrize(("field", "value", "size"), [("position", (0.0, 0.0), 3), ("z", (1.0, 0.0, 0.0), 4),
                                                    ("rates", "abc", 3), ("euler", None, 3)])
def test_wrong_shape_input_is_refused_with_its_name(field, value, size):
    args = {"position": (0, 0, 0), "velocity": (0, 0, 0), "euler": (0, 0, 0), "rates": (0, 0, 0)}
    args[field] = value
    with pytest.raises(ControllerInputError, match=f"{field} must be {size} numbers"):
        IdaPbcController(VEHICLE, SLIDE).step(**args)


@pytest.mark.parametrize("guard", [0.0, -0.1, 0.6, math.nan])
def test_bad_pitch_guard_refused(guard):
    with pytest.raises(ParameterError, match="pitch_guard"):
        IdaPbcController(VEHICLE, SLIDE, pitch_guard=guard)
