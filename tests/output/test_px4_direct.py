"""The torque and motor outputs (offboard/output/px4_direct.py): the torque asked is the torque the rotors deliver
through PX4's allocator, the body's damping and the measured gain are accounted for, nothing else is sent."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.config.airframe import load_airframe
from offboard.config.paths import config_dir
from offboard.output.actuator import ActuatorMixer
from offboard.output.adapters import OutputRefusedError
from offboard.output.px4_allocator import Px4Mix, Px4RotorGeometry
from offboard.output.px4_direct import MotorsOutput, TorqueOutput
from offboard.physics.idapbc import ControlOutput
from offboard.tasks.base import TaskOutput
from tests.output.test_px4_allocator import sih_params

SIH = load_airframe(config_dir() / "vehicles" / "px4_sih_quad.toml")


def law(thrust: float, torque: tuple[float, float, float]) -> ControlOutput:
    z = (0.0, 0.0, 0.0)
    return ControlOutput(thrust=thrust, torque=torque, tau=z, euler_rates=z, hamiltonian=0.0, kinetic=0.0,
                         potential=0.0, power_z=0.0, power_ext=0.0, dissipation=0.0, in_guard=False)


HOLD = TaskOutput(z=(0.0, 0.0, 0.0, 0.0), attitude=(0.0, 0.0, 0.0), phase="hold", target=(0.0, 0.0, 0.0))


def delivered(af, fractions) -> tuple[float, np.ndarray]:
    """What SIH's physics makes of motor fractions u: T_i = T_max u_i at the vehicle's rotors (sih.cpp)."""
    t = np.array(fractions) * af.max_thrust
    pos = np.array(af.rotor_positions)
    tau = np.array([-(pos[:, 1] * t).sum(), (pos[:, 0] * t).sum(), (np.array(af.rotor_spin) * t).sum()
                    * af.torque_coefficient])
    return float(t.sum()), tau


def outputs(af=SIH, **kw):
    mixer = ActuatorMixer(af)
    px4 = Px4Mix(Px4RotorGeometry.from_params(sih_params()), af.rotor_positions, af.rotor_spin)
    return (TorqueOutput(mixer, px4, 0.9 * 4 * af.max_thrust, **kw), MotorsOutput(mixer, px4, 0.9 * 4 * af.max_thrust,
                                                                                   **kw), px4)


@given(st.floats(6.0, 14.0), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.03, 0.03))
def test_the_torque_asked_is_the_torque_delivered(rho, tx, ty, tz):
    torque_out, motors_out, px4 = outputs()
    sp = torque_out.convert(law(rho, (tx, ty, tz)), (0.0, 0.0, 0.0), 1.0, HOLD)
    assert sp.kind == "torque" and not sp.saturated and sp.finite
    u = px4.fractions(sp.values)  # what PX4's allocator outputs for the normalised controls sent
    thrust, tau = delivered(SIH, u)
    assert thrust == pytest.approx(rho, abs=1e-9)
    assert np.allclose(tau, (tx, ty, tz), atol=1e-9)
    got_rho, got_tau = torque_out.applied(sp)
    assert got_rho == pytest.approx(rho, abs=1e-9) and np.allclose(got_tau, (tx, ty, tz), atol=1e-9)
    m = motors_out.convert(law(rho, (tx, ty, tz)), (0.0, 0.0, 0.0), 1.0, HOLD)
    assert m.kind == "motors" and np.allclose(m.values, px4.px4_order(u), atol=1e-9)


def test_the_body_damping_is_added_back_and_the_gain_taken_out():
    """Asking τ̄ at body rate ω: the rotors give (τ̄ + d ω) / g, so the body (damped by d ω, gain g) gets τ̄."""
    af = dataclasses.replace(SIH, torque_gain=(0.8, 1.25, 1.0))
    torque_out, _, px4 = outputs(af, damping=af.angular_damping, gain=af.torque_gain)
    w = (2.0, -1.0, 0.5)
    sp = torque_out.convert(law(9.81, (0.1, 0.05, 0.01)), w, 1.0, HOLD)
    _, tau = delivered(af, px4.fractions(sp.values))
    d, g = af.angular_damping, af.torque_gain
    body = tau * np.array(g) - np.array(d) * np.array(w)
    assert np.allclose(body, (0.1, 0.05, 0.01), atol=1e-9)


def test_beyond_authority_is_reported_and_stays_in_range():
    torque_out, motors_out, _ = outputs()
    sp = torque_out.convert(law(30.0, (5.0, 0.0, 0.0)), (0.0, 0.0, 0.0), 1.0, HOLD)
    assert sp.saturated and sp.finite and 0.0 <= sp.values[3] <= 1.0
    m = motors_out.convert(law(30.0, (5.0, 0.0, 0.0)), (0.0, 0.0, 0.0), 1.0, HOLD)
    assert m.saturated and all(0.0 <= v <= 1.0 for v in m.values)


def test_body_rates_of_a_task_are_refused_and_neutral_is_zero():
    torque_out, motors_out, _ = outputs()
    rates = dataclasses.replace(HOLD, body_rates=(0.1, 0.0, 0.0))
    for out in (torque_out, motors_out):
        with pytest.raises(OutputRefusedError, match="body rates"):
            out.convert(law(9.81, (0.0, 0.0, 0.0)), (0.0, 0.0, 0.0), 1.0, rates)
        n = out.neutral(2.0)
        assert n.neutral and n.values == (0.0, 0.0, 0.0, 0.0) and out.applied(n) == (0.0, (0.0, 0.0, 0.0))


def test_hover_thrust_is_a_quarter_of_each_motor():
    torque_out, motors_out, _ = outputs()
    m = motors_out.convert(law(SIH.mass * SIH.gravity, (0.0, 0.0, 0.0)), (0.0, 0.0, 0.0), 1.0, HOLD)
    assert all(v == pytest.approx(SIH.mass * SIH.gravity / 4.0 / SIH.max_thrust) for v in m.values)
    sp = torque_out.convert(law(SIH.mass * SIH.gravity, (0.0, 0.0, 0.0)), (0.0, 0.0, 0.0), 1.0, HOLD)
    assert sp.values[3] == pytest.approx(0.4905) and max(abs(v) for v in sp.values[:3]) < 1e-12
    assert not math.isnan(sp.values[0])
