"""Setpoint conversions: thrust model, rate-loop model, actuator mixer (against the plant's rotors), warnings."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.config.airframe import load_airframe
from offboard.output.actuator import ActuatorMixer
from offboard.output.rates import PiRateSetpoint, RateSetpointModel, desired_poles, rate_loop_warnings
from offboard.output.thrust import SetpointError, ThrustModel
from offboard.physics.params import DesiredPhysics, ParameterError

ROOT = Path(__file__).resolve().parents[2]
AIRFRAME = load_airframe(ROOT / "config/vehicles/quad_x_ideal.toml")  # the 63 % rise times, no dead time

finite = st.floats(-1e3, 1e3, allow_nan=False)
rates = st.tuples(*(st.floats(-5, 5),) * 3)
torques = st.tuples(*(st.floats(-2, 2),) * 3)


# ---------------------------------------------------------------------------------------------------- thrust
@given(st.floats(0.0, 1.0), st.floats(0.0, 20.0))
def test_thrust_model_round_trip(f, rho):
    m = ThrustModel(5.0, f)
    sp = m.normalize(rho)
    assert 0.0 <= sp.normalized <= 1.0
    assert not sp.saturated
    assert m.thrust(sp.normalized) == pytest.approx(rho, abs=1e-9)


def test_thrust_model_linear_hover_value():
    # PX4 SIH: 4 x 5 N, linear: hover of 1 kg at 9.81/20.
    assert ThrustModel.from_airframe(AIRFRAME).normalize(9.81).normalized == pytest.approx(0.4905)


def test_thrust_model_quadratic_hover():
    m = ThrustModel(5.0, 1.0)  # fraction = x^2
    assert m.normalize(5.0).normalized == pytest.approx(0.5)


@given(st.floats(0.1, 0.9), st.floats(0.0, 1.0))
def test_thrust_model_from_hover_parameter_hovers(hover, f):
    m = ThrustModel.from_hover(1.3, 9.81, hover, f)
    assert m.normalize(1.3 * 9.81).normalized == pytest.approx(hover, rel=1e-9)


@pytest.mark.parametrize(("rho", "sent", "clipped"), [(25.0, 1.0, 5.0), (-2.0, 0.0, -2.0)])
def test_thrust_saturation_is_reported(rho, sent, clipped):
    sp = ThrustModel(5.0, 0.3).normalize(rho)
    assert sp.saturated
    assert sp.normalized == sent
    assert sp.clipped == pytest.approx(clipped)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_thrust_refuses_non_finite(bad):
    with pytest.raises(SetpointError):
        ThrustModel(5.0).normalize(bad)


def test_thrust_model_validation():
    with pytest.raises(ParameterError, match="thrust_model_factor"):
        ThrustModel(5.0, 1.5)
    with pytest.raises(ParameterError, match="hover thrust"):
        ThrustModel.from_hover(1.0, 9.81, 1.2)


# ---------------------------------------------------------------------------------------------------- rates
def _rate_model() -> RateSetpointModel:
    return RateSetpointModel(AIRFRAME.inertia, AIRFRAME.rate_time_constants("px4"), max_rate=(50.0, 50.0, 50.0))


@given(torques, rates)
def test_rate_setpoint_round_trip(tq, w):
    m = _rate_model()
    sp = m.rate_setpoint(tq, w)
    assert not sp.saturated
    np.testing.assert_allclose(m.torque(sp.rates, w), tq, atol=1e-9)


def test_rate_setpoint_matches_first_order_rate_loop():
    """Under ω̇ = (ω_sp − ω)/T_r, the rate setpoint realises J ω̇ + ω × Jω = τ̄ (the rigid body's own response)."""
    m = _rate_model()
    J = np.array(AIRFRAME.inertia)
    w = np.array([0.3, -0.5, 1.0])
    tq = np.array([0.05, -0.02, 0.01])
    sp = np.array(m.rate_setpoint(tq, w).rates)
    wdot = (sp - w) / np.array(AIRFRAME.rate_time_constants("px4"))
    np.testing.assert_allclose(J @ wdot + np.cross(w, J @ w), tq, atol=1e-12)


def test_rate_setpoint_signs_and_per_axis_time_constant():
    m = _rate_model()
    sp = m.rate_setpoint((0.01, 0.0, 0.01), (0.0, 0.0, 0.0)).rates
    # positive roll torque -> positive roll rate; yaw T_r is 0.4/0.075 times larger, inertia 0.03 vs 0.025.
    assert sp[0] == pytest.approx(0.075 * 0.01 / 0.025)
    assert sp[2] == pytest.approx(0.4 * 0.01 / 0.030)
    assert sp[1] == 0.0


def test_rate_saturation_is_reported():
    m = RateSetpointModel(AIRFRAME.inertia, (0.075, 0.075, 0.4), max_rate=(1.0, 1.0, 1.0))
    sp = m.rate_setpoint((10.0, -10.0, 0.0), (0.0, 0.0, 0.0))
    assert sp.saturated
    assert sp.rates[:2] == (1.0, -1.0)
    assert sp.clipped[0] > 0 > sp.clipped[1]


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_rate_setpoint_refuses_non_finite(bad):
    with pytest.raises(SetpointError):
        _rate_model().rate_setpoint((bad, 0.0, 0.0), (0.0, 0.0, 0.0))
    with pytest.raises(SetpointError):
        _rate_model().rate_setpoint((0.0, 0.0, 0.0), (0.0, bad, 0.0))


def test_rate_model_validation():
    with pytest.raises(ParameterError, match="T_r"):
        RateSetpointModel(AIRFRAME.inertia, (0.075, 0.0, 0.4))


# ---------------------------------------------------------------------------------------------------- actuator
def test_mixer_is_px4_quad_x():
    m = ActuatorMixer(AIRFRAME)
    s = 0.70710678
    expected = np.array([[-s, s, 1, 1], [s, -s, 1, 1], [s, s, -1, 1], [-s, -s, -1, 1]])
    np.testing.assert_allclose(m.mixer, expected, atol=1e-6)


@given(rho=st.floats(2.0, 18.0), roll=st.floats(-0.3, 0.3))
def test_mixer_keeps_the_quad_x_symmetry_to_the_last_bit(rho, roll):
    """The allocation and the mixer's inverse are exact where the geometry is (Gauss–Jordan in plain floats): no
    torque gives exactly zero roll, pitch and yaw, a roll torque alone no pitch or yaw. (np.linalg.pinv's SVD gave
    entries up to 10 ulp off, hence controls of ~1e-16 at hover that changed with the CPU's BLAS kernel.)"""
    m = ActuatorMixer(AIRFRAME)
    assert m.normalize(rho, (0.0, 0.0, 0.0)).controls[:3] == (0.0, 0.0, 0.0)
    c = m.normalize(rho, (roll, 0.0, 0.0)).controls
    assert c[1:3] == (0.0, 0.0)
    assert m.normalize(rho, (-roll, 0.0, 0.0)).controls[0] == -c[0]


def test_mixer_refuses_a_geometry_without_independent_torques():
    from dataclasses import replace

    flat = replace(AIRFRAME, rotor_positions=((0.1, 0.1, 0.0), (0.1, -0.1, 0.0), (-0.1, 0.1, 0.0), (-0.1, -0.1, 0.0)),
                   rotor_spin=(1.0, 1.0, -1.0, -1.0))  # yaw and pitch torques are the same rotor pattern
    with pytest.raises(ParameterError, match="rotor positions"):
        ActuatorMixer(flat)


def test_actuator_signs_frd():
    m = ActuatorMixer(AIRFRAME)
    c = m.normalize(10.0, (0.1, 0.0, 0.0)).controls
    assert c[0] > 0 and abs(c[1]) < 1e-12 and abs(c[2]) < 1e-12
    motors = m.motors(c)
    # positive roll = right side down: left rotors (RL #2, FL #3) push harder than right ones (FR #1, RR #4)
    assert motors[1] > motors[0] and motors[2] > motors[3]
    motors = m.motors(m.normalize(10.0, (0.0, 0.1, 0.0)).controls)  # nose up: front rotors (#1, #3) harder
    assert motors[0] > motors[1] and motors[2] > motors[3]
    motors = m.motors(m.normalize(10.0, (0.0, 0.0, 0.05)).controls)  # yaw right: CCW rotors (#1, #2) harder
    assert motors[0] > motors[2] and motors[1] > motors[3]


@pytest.mark.parametrize("f", [0.0, 0.4, 1.0])
@given(rho=st.floats(8.0, 14.0), tq=st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(-0.04, 0.04)))
def test_actuator_round_trip_against_plant_rotors(f, rho, tq):
    """The mixer's motor commands, fed to the plant's rotor model, produce the requested wrench."""
    from dataclasses import replace

    from sim.rotors import QuadRotors

    af = replace(AIRFRAME, thrust_model_factor=f, motor_time_constant=0.0)
    m = ActuatorMixer(af)
    sp = m.normalize(rho, tq)
    assert not sp.saturated
    rotors = QuadRotors.from_airframe(af)
    rotors.step(0.01, m.motors(sp.controls))
    got_rho, got_tq = rotors.wrench()
    assert got_rho == pytest.approx(rho, abs=1e-9)
    np.testing.assert_allclose(got_tq, tq, atol=1e-9)
    np.testing.assert_allclose(m.wrench(sp.controls)[1], tq, atol=1e-9)


@given(rho=st.floats(-5.0, 40.0), tq=st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-2, 2)))
def test_actuator_saturation_stays_in_range_and_reports(rho, tq):
    m = ActuatorMixer(AIRFRAME)
    sp = m.normalize(rho, tq)
    r, p, y, t = sp.controls
    assert -1 <= r <= 1 and -1 <= p <= 1 and -1 <= y <= 1 and 0 <= t <= 1
    assert all(-1e-9 <= x <= 1 + 1e-9 for x in m.motors(sp.controls))
    req = np.array([rho, *tq])
    got = np.array([sp.thrust, *sp.torque])
    if sp.saturated:
        np.testing.assert_allclose(got + np.array([sp.clipped_thrust, *sp.clipped_torque]), req, atol=1e-6)
    else:
        np.testing.assert_allclose(got, req, atol=1e-6)
    # roll/pitch keep their direction when they are scaled
    if abs(tq[0]) + abs(tq[1]) > 1e-6 and abs(sp.torque[0]) + abs(sp.torque[1]) > 1e-6:
        ang_req = math.atan2(tq[1], tq[0])
        ang_got = math.atan2(sp.torque[1], sp.torque[0])
        assert abs(math.remainder(ang_req - ang_got, 2 * math.pi)) < 1e-6


def test_actuator_keeps_roll_pitch_before_thrust():
    m = ActuatorMixer(AIRFRAME)
    sp = m.normalize(19.5, (0.5, 0.0, 0.0))
    assert sp.saturated
    assert sp.torque[0] == pytest.approx(0.5, abs=1e-9)
    assert sp.clipped_thrust > 0.0


def test_actuator_refuses_non_finite():
    with pytest.raises(SetpointError):
        ActuatorMixer(AIRFRAME).normalize(10.0, (0.0, math.nan, 0.0))


# ---------------------------------------------------------------------------------------------------- warnings
def _desired(n: float, kp=(16.0, 16.0, 4.0)) -> DesiredPhysics:
    return DesiredPhysics(1.0, (n, n, n), kp, 2.0, tuple(2 * math.sqrt(k * n) for k in kp))


def test_poles_of_critically_damped_body():
    (p1, p2), _, (y1, _y2) = desired_poles(_desired(1.0))
    assert p1 == pytest.approx(-4.0, abs=1e-6) and p2 == pytest.approx(-4.0, abs=1e-6)
    assert y1 == pytest.approx(-2.0, abs=1e-6)


def test_rate_loop_warning_when_desired_body_too_fast():
    tc = AIRFRAME.rate_time_constants("px4")
    assert rate_loop_warnings(_desired(1.0), tc) == []
    w = rate_loop_warnings(_desired(0.05), tc)  # sqrt(16/0.05) ~ 18 rad/s > 1/0.075
    axes = {x.axis for x in w}
    assert {"roll", "pitch"} <= axes
    assert "faster than the autopilot's rate loop" in w[0].message


def _pi_loop_response(conv, torque_fn, seconds=2.0, h=0.004, T=0.075, Ti=0.75, J=0.025, sub=20):
    """A PI rate loop (k_p = J/T, k_i = k_p/T_i) on one axis of a rigid body, fed by ``conv`` every h."""
    kp, ki = J / T, J / T / Ti
    w, integ, t = 0.0, 0.0, 0.0
    achieved, wanted = [], []
    for _ in range(round(seconds / h)):
        tq = torque_fn(t)
        sp = conv.rate_setpoint((tq, 0.0, 0.0), (w, 0.0, 0.0), t).rates[0]
        w0 = w
        for _ in range(sub):
            e = sp - w
            integ += ki * e * h / sub
            w += (kp * e + integ) / J * h / sub
        achieved.append(J * (w - w0) / h)
        wanted.append(tq)
        t += h
    return np.array(achieved), np.array(wanted)


def test_pi_rate_setpoint_cancels_the_autopilot_integrator():
    """Against a PI rate loop, the replica integrator + ZOH correction realise the asked torque; without them the
    integrator adds torque (the body would lose damping)."""
    model = RateSetpointModel((0.025, 0.025, 0.03), (0.075, 0.075, 0.4), max_rate=(50.0, 50.0, 50.0))
    def torque(t):
        return 0.02 * math.sin(2.0 * t) + (0.01 if t > 0.5 else 0.0)
    good = PiRateSetpoint(model, (0.75, 0.75, 4.0), sample_period=0.004)
    ach, want = _pi_loop_response(good, torque)
    err_good = np.max(np.abs(ach[50:] - want[50:]))
    naive = PiRateSetpoint(model, None)
    ach2, _ = _pi_loop_response(naive, torque)
    err_naive = np.max(np.abs(ach2[50:] - want[50:]))
    assert err_good < 0.1 * 0.03  # within 10 % of the torque amplitude
    assert err_naive > 3 * err_good


def test_pi_rate_setpoint_reset_and_refusal():
    model = RateSetpointModel((0.025, 0.025, 0.03), (0.075, 0.075, 0.4))
    c = PiRateSetpoint(model, (0.75, 0.75, 4.0))
    c.rate_setpoint((0.01, 0, 0), (0, 0, 0), 0.0)
    c.rate_setpoint((0.01, 0, 0), (0, 0, 0), 0.1)
    assert c.integral[0] > 0
    c.reset()
    assert c.integral == [0.0, 0.0, 0.0]
    with pytest.raises(SetpointError):
        c.rate_setpoint((math.nan, 0, 0), (0, 0, 0), 0.2)
    with pytest.raises(ParameterError):
        PiRateSetpoint(model, (0.75, 0.0, 4.0))


# ---------------------------------------------------------------- closed-form saturation scales of the mixer
def _bisect(ok, iters: int = 60) -> float:
    lo, hi = 0.0, 1.0
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


@given(st.floats(-6.0, 6.0), st.floats(-6.0, 6.0), st.floats(-1.0, 1.0), st.floats(0.0, 25.0))
def test_mixer_saturation_scales_equal_the_bisection_of_their_definition(tx, ty, tz, rho):
    from offboard.output.actuator import _rp_scale, _yaw_scale

    mixer = ActuatorMixer(AIRFRAME)
    tmax = mixer.thrust_model.total_max
    b = np.array(mixer._motors_for(1.0, (0.0, 0.0, 0.0)))
    rp = np.array(mixer._motors_for(0.0, (tx, ty, 0.0)))
    yw = np.array(mixer._motors_for(0.0, (0.0, 0.0, tz)))

    def rp_fits(k):
        v = k * rp
        return max(0.0, float(np.max(-v / b))) <= min(tmax, float(np.min((1.0 - v) / b))) + 1e-12

    k_rp = 1.0 if rp_fits(1.0) else _rp_scale(b, rp, tmax)  # as ActuatorMixer.normalize calls it
    assert rp_fits(k_rp)
    # the same motor fractions to 1e-9 (the bisection's fit test has a 1e-12 slack, the closed form none)
    assert abs(k_rp - (_bisect(rp_fits) if k_rp < 1.0 else 1.0)) * float(np.max(np.abs(rp))) <= 1e-9
    lo = max(0.0, float(np.max(-k_rp * rp / b)))
    g = b * min(max(rho, lo), min(tmax, float(np.min((1.0 - k_rp * rp) / b)))) + k_rp * rp

    def yaw_fits(k):
        f = g + k * yw
        return bool(np.all(f >= -1e-12) and np.all(f <= 1.0 + 1e-12))

    k_y = 1.0 if yaw_fits(1.0) else _yaw_scale(g, yw)
    assert yaw_fits(k_y)
    assert abs(k_y - (_bisect(yaw_fits) if k_y < 1.0 else 1.0)) * float(np.max(np.abs(yw))) <= 1e-9
