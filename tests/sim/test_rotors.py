"""Tests of the quad-X rotor model (sim.rotors)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.config.airframe import load_airframe
from offboard.physics.params import ParameterError
from sim.rotors import QuadRotors, RotorParams

ROOT = Path(__file__).resolve().parents[2]
AF = load_airframe(ROOT / "config/vehicles/quad_x.toml")


def _steady(rotors: QuadRotors, commands) -> tuple[float, tuple[float, float, float]]:
    for _ in range(200):
        rotors.step(0.01, commands)
    return rotors.wrench()


def test_hover_command_gives_mg_and_no_torque():
    rotors = QuadRotors.from_airframe(AF)
    hover = rotors.hover_commands(AF.mass, AF.gravity)
    assert all(0.0 < x < 1.0 for x in hover)
    rho, tau = _steady(rotors, hover)
    assert rho == pytest.approx(AF.mass * AF.gravity, rel=1e-12)
    assert np.allclose(tau, 0.0, atol=1e-12)


def test_hover_command_exact_with_thrust_curve_and_offset_cog():
    # CoG 2 cm behind the rotor centre: the front rotors must work less.
    pos = tuple((x + 0.02, y, z) for x, y, z in AF.rotor_positions)
    p = RotorParams(pos, AF.rotor_spin, 5.0, 0.016, 0.02, thrust_model_factor=0.6)
    rotors = QuadRotors(p)
    hover = rotors.hover_commands(1.0, 9.81)
    rho, tau = _steady(rotors, hover)
    assert rho == pytest.approx(9.81, rel=1e-12)
    assert np.allclose(tau, 0.0, atol=1e-12)
    front = [t for t, (x, _, _) in zip(rotors.thrusts, pos, strict=True) if x > 0.1]
    rear = [t for t, (x, _, _) in zip(rotors.thrusts, pos, strict=True) if x < 0.1]
    assert max(front) < min(rear)


def test_pure_roll_command_gives_positive_roll_torque_right_side_down():
    rotors = QuadRotors.from_airframe(AF)
    hover = rotors.hover_commands(AF.mass, AF.gravity)
    # More thrust on the left rotors (y < 0 in FRD), less on the right: the right side goes down.
    delta = [0.05 if y < 0 else -0.05 for _, y, _ in AF.rotor_positions]
    rho, tau = _steady(rotors, [h + d for h, d in zip(hover, delta, strict=True)])
    assert rho == pytest.approx(AF.mass * AF.gravity, rel=1e-12)
    assert tau[0] > 0.0
    assert tau[0] == pytest.approx(4 * 0.05 * AF.max_thrust * 0.141421, rel=1e-9)
    assert abs(tau[1]) < 1e-12 and abs(tau[2]) < 1e-12


def test_pitch_and_yaw_signs():
    rotors = QuadRotors.from_airframe(AF)
    hover = rotors.hover_commands(AF.mass, AF.gravity)
    front = [0.05 if x > 0 else -0.05 for x, _, _ in AF.rotor_positions]
    _, tau = _steady(rotors, [h + d for h, d in zip(hover, front, strict=True)])
    assert tau[1] > 0.0 and abs(tau[0]) < 1e-12 and abs(tau[2]) < 1e-12  # nose up
    ccw = [0.05 if s > 0 else -0.05 for s in AF.rotor_spin]
    _, tau = _steady(rotors, [h + d for h, d in zip(hover, ccw, strict=True)])
    # CCW rotors' reaction torque is +z FRD: nose to the right.
    assert tau[2] == pytest.approx(4 * 0.05 * AF.max_thrust * AF.torque_coefficient, rel=1e-9)
    assert abs(tau[0]) < 1e-12 and abs(tau[1]) < 1e-12


def test_wrench_matches_cross_product_sum():
    rng = np.random.default_rng(3)
    pos = rng.normal(scale=0.2, size=(4, 3))
    p = RotorParams(tuple(map(tuple, pos)), (1, -1, 1, -1), 6.0, 0.02)
    rotors = QuadRotors(p, commands=rng.uniform(0, 1, 4))
    rho, tau = rotors.wrench()
    T = np.array(rotors.thrusts)
    expect = sum(np.cross(pos[i], (0.0, 0.0, -T[i])) for i in range(4))
    expect = expect + np.array([0.0, 0.0, 0.02 * (T[0] - T[1] + T[2] - T[3])])
    assert rho == pytest.approx(T.sum())
    assert np.allclose(tau, expect, atol=1e-14)
    assert np.allclose(p.allocation_matrix() @ T, [rho, *tau], atol=1e-14)


def test_saturation_and_non_finite_commands():
    rotors = QuadRotors.from_airframe(AF)
    rotors.step(1.0, (2.0, -1.0, 0.5, 1.0))
    assert rotors.commands == (1.0, 0.0, 0.5, 1.0)
    with pytest.raises(ValueError, match="finite"):
        rotors.step(0.01, (0.5, float("nan"), 0.5, 0.5))
    with pytest.raises(ValueError, match="4 motor commands"):
        rotors.step(0.01, (0.5, 0.5))


def test_motor_lag_is_exact_exponential():
    p = RotorParams.from_airframe(AF)
    a, b = QuadRotors(p), QuadRotors(p)
    a.step(0.05, (1.0, 1.0, 1.0, 1.0))
    for _ in range(10):
        b.step(0.005, (1.0, 1.0, 1.0, 1.0))
    expect = AF.max_thrust * (1.0 - math.exp(-0.05 / AF.motor_time_constant))
    assert a.thrusts[0] == pytest.approx(expect, rel=1e-13)
    assert b.thrusts[0] == pytest.approx(expect, rel=1e-12)
    instant = QuadRotors(RotorParams(AF.rotor_positions, AF.rotor_spin, 5.0, 0.016, 0.0))
    instant.step(1e-6, (0.5, 0.5, 0.5, 0.5))
    assert instant.thrusts == (2.5, 2.5, 2.5, 2.5)


@given(f=st.floats(0.0, 1.0), x=st.floats(0.0, 1.0))
def test_thrust_curve_inverse(f, x):
    p = RotorParams(AF.rotor_positions, AF.rotor_spin, 5.0, 0.016, thrust_model_factor=f)
    y = p.thrust_fraction(x)
    assert y == pytest.approx(f * x * x + (1 - f) * x)
    assert p.command_for_thrust(5.0 * y) == pytest.approx(x, abs=1e-9)


def test_parameter_validation():
    with pytest.raises(ParameterError, match="thrust_model_factor"):
        RotorParams(AF.rotor_positions, AF.rotor_spin, 5.0, 0.016, thrust_model_factor=1.5)
    with pytest.raises(ParameterError, match="max_thrust"):
        RotorParams(AF.rotor_positions, AF.rotor_spin, 0.0, 0.016)
    with pytest.raises(ParameterError, match="spin"):
        RotorParams(AF.rotor_positions, (1, 1, 0, -1), 5.0, 0.016)
    # Two of each spin, as offboard.config.airframe requires (three CCW rotors cannot cancel their yaw torque).
    for spin in ((1, 1, 1, -1), (-1, -1, -1, -1), (1, 1, 1, 1)):
        with pytest.raises(ParameterError, match="two of each"):
            RotorParams(AF.rotor_positions, spin, 5.0, 0.016)
    with pytest.raises(ParameterError, match="spin"):
        RotorParams(AF.rotor_positions, ("a", 1, -1, -1), 5.0, 0.016)
    with pytest.raises(ValueError, match="cannot hover"):
        QuadRotors.from_airframe(AF).hover_commands(3.0)


@pytest.mark.parametrize("dt", [0.0, -0.01, float("nan"), float("inf"), "soon", None])
def test_step_refuses_a_bad_time_step(dt):
    rotors = QuadRotors.from_airframe(AF)
    before = rotors.thrusts
    with pytest.raises(ValueError, match="dt"):
        rotors.step(dt, (0.5, 0.5, 0.5, 0.5))
    assert rotors.thrusts == before  # nothing changed


def test_commands_changed_in_place_act_at_the_next_step():
    """The rotors keep the last commands' thrusts while the commands repeat (the autopilot runs every n_ctrl steps),
    compared by value: a caller's list changed in place after a step is not mistaken for the same commands."""
    lagged, fresh = QuadRotors.from_airframe(AF), QuadRotors.from_airframe(AF)
    cmds = [0.2, 0.4, 0.6, 0.8]
    for k in range(40):
        if k == 20:
            cmds[1] = 0.9  # in place
        lagged.step(0.001, cmds)
        fresh.step(0.001, tuple(cmds) if k % 2 else list(cmds))  # a new object every step
        assert lagged.thrusts == fresh.thrusts
    assert lagged.commands == (0.2, 0.9, 0.6, 0.8)
