"""The motor model of offboard/motors.py: reported outputs → applied (ρ, τ̄), and the rotors' lag."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.config.airframe import load_airframe
from offboard.config.paths import config_dir
from offboard.output.actuator import ActuatorMixer
from offboard.output.thrust import ThrustModel
from offboard.telemetry.motors import MotorModel, WrenchLag, pwm_to_command
from sim.rotors import QuadRotors

AF = load_airframe(config_dir() / "vehicles/quad_x.toml")


def test_pwm_maps_1000_2000_to_0_1_and_clips():
    assert pwm_to_command(1000) == 0.0
    assert pwm_to_command(1500) == pytest.approx(0.5)
    assert pwm_to_command(2000) == 1.0
    assert pwm_to_command(900) == 0.0
    assert pwm_to_command(2100) == 1.0
    assert pwm_to_command(float("nan")) == 0.0


def test_equal_commands_give_collective_thrust_of_the_thrust_model_and_no_torque():
    m = MotorModel(AF)
    tm = ThrustModel.from_airframe(AF)
    for x in (0.0, 0.3, 0.62, 1.0):
        rho, tq = m.wrench([x] * 4)
        assert rho == pytest.approx(tm.thrust(x), rel=1e-12, abs=1e-12)
        assert np.allclose(tq, 0.0, atol=1e-12)


def test_motor_model_matches_the_emulated_rotors_and_the_mixer():
    m = MotorModel(AF)
    mixer = ActuatorMixer(AF)
    rotors = QuadRotors.from_airframe(AF)
    for controls in ((0.1, -0.05, 0.2, 0.55), (-0.2, 0.1, -0.3, 0.4), (0.0, 0.0, 0.0, 0.7)):
        x = np.clip(mixer.motors(controls), 0.0, 1.0)
        rho, tq = m.wrench(list(x))
        rho_m, tq_m = mixer.wrench(controls)
        assert rho == pytest.approx(rho_m, abs=1e-9)
        assert np.allclose(tq, tq_m, atol=1e-9)
        for _ in range(400):  # settle the emulator's motor lag on the same commands
            rotors.step(0.001, list(x))
        rho_e, tq_e = rotors.wrench()
        assert rho == pytest.approx(rho_e, abs=1e-6)
        assert np.allclose(tq, tq_e, atol=1e-6)
        pwm = [1000 + 1000 * v for v in x]
        rho_p, tq_p = m.wrench_from_pwm(pwm)
        assert rho_p == pytest.approx(rho, abs=1e-9)
        assert np.allclose(tq_p, tq, atol=1e-9)


def test_too_few_commands_are_refused():
    with pytest.raises(ValueError, match="4 rotors"):
        MotorModel(AF).wrench([0.5, 0.5])


def test_lag_mean_over_interval_is_exact_for_a_held_step():
    tau = 0.02
    lag = WrenchLag(tau)
    lag.update(0.0, 0.0, (0.0, 0.0, 0.0))
    dt = 0.004
    t = 0.0
    y_end = 0.0
    for _ in range(50):
        t0 = t
        t += dt
        mean, tq = lag.update(t, 10.0, (1.0, 0.0, -1.0))
        # the exact mean of 10 (1 − e^{−s/τ}) over (t0, t]
        exact = 10.0 - 10.0 * tau / dt * (math.exp(-t0 / tau) - math.exp(-t / tau))
        assert mean == pytest.approx(exact, rel=1e-12)
        assert tq[0] == pytest.approx(exact / 10.0, rel=1e-12)
        assert tq[2] == pytest.approx(-exact / 10.0, rel=1e-12)
        y_end = 10.0 * (1.0 - math.exp(-t / tau))
    assert y_end == pytest.approx(10.0, rel=1e-4)
    assert mean == pytest.approx(10.0, rel=1e-3)


def test_lag_without_time_constant_or_after_reset_passes_the_target_through():
    lag = WrenchLag(0.0)
    assert lag.update(0.0, 3.0, (0.1, 0.2, 0.3)) == (3.0, (0.1, 0.2, 0.3))
    assert lag.update(0.01, 5.0, (0.0, 0.0, 0.0)) == (5.0, (0.0, 0.0, 0.0))
    lag = WrenchLag(0.02)
    lag.update(0.0, 0.0, (0.0, 0.0, 0.0))
    lag.reset()
    assert lag.update(0.01, 7.0, (0.0, 0.0, 0.0))[0] == 7.0
    with pytest.raises(ValueError):
        WrenchLag(-1.0)
