"""Tests of the ZYX Euler / quaternion helpers (offboard/physics/rotations.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.physics import rotations as rot

angles = st.tuples(st.floats(-3.0, 3.0), st.floats(-1.5, 1.5), st.floats(-3.14159, 3.14159))
rates = st.tuples(*(st.floats(-5.0, 5.0) for _ in range(3)))


def _rx(a):
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def _ry(a):
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def _rz(a):
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


@given(angles)
def test_rotation_matrix_is_zyx(eta):
    expected = _rz(eta[2]) @ _ry(eta[1]) @ _rx(eta[0])
    assert np.allclose(rot.rotation_matrix(eta), expected, atol=1e-12)
    assert np.allclose(rot.quat_to_rotation(rot.quat_from_euler(eta)), expected, atol=1e-12)


@given(angles)
def test_euler_quaternion_round_trip(eta):
    back = rot.euler_from_quat(rot.quat_from_euler(eta))
    assert np.allclose(rot.rotation_matrix(back), rot.rotation_matrix(eta), atol=1e-9)


@given(angles, rates)
def test_T_maps_body_rates_to_euler_rates(eta, w):
    """η̇ = T ω, checked by differentiating R(η(t)) numerically: Rᵀ Ṙ = S(ω)."""
    T = np.array(rot.euler_rate_matrix(eta))
    eta_dot = T @ np.array(w)
    h = 1e-6
    Rp = np.array(rot.rotation_matrix(np.array(eta) + h * eta_dot))
    Rm = np.array(rot.rotation_matrix(np.array(eta) - h * eta_dot))
    R = np.array(rot.rotation_matrix(eta))
    S = R.T @ (Rp - Rm) / (2 * h)
    assert np.allclose([S[2, 1], S[0, 2], S[1, 0]], w, atol=1e-5 * (1 + max(map(abs, w))) / math.cos(eta[1]) ** 2)
    assert np.allclose(np.array(rot.euler_rate_matrix_inverse(eta)) @ T, np.eye(3), atol=1e-9 / math.cos(eta[1]) ** 2)


@given(angles, rates)
def test_T_dot_is_time_derivative(eta, eta_dot):
    h = 1e-6
    Tp = np.array(rot.euler_rate_matrix(np.array(eta) + h * np.array(eta_dot)))
    Tm = np.array(rot.euler_rate_matrix(np.array(eta) - h * np.array(eta_dot)))
    c = math.cos(eta[1])
    assert np.allclose(rot.euler_rate_matrix_dot(eta, eta_dot), (Tp - Tm) / (2 * h), atol=1e-4 / c**4)


@pytest.mark.parametrize(
    ("a", "w"),
    [(0.0, 0.0), (math.pi, math.pi), (-math.pi, math.pi), (3 * math.pi, math.pi), (7.0, 7.0 - 2 * math.pi),
     (-7.0, -7.0 + 2 * math.pi), (1e-18, 1e-18)],
)
def test_wrap_angle(a, w):
    assert rot.wrap_angle(a) == pytest.approx(w, abs=1e-12)


@given(st.floats(-100.0, 100.0))
def test_wrap_angle_range(a):
    w = rot.wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9) and math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)


def test_degenerate_quaternion_refused():
    with pytest.raises(ValueError, match="unit"):
        rot.euler_from_quat((0.0, 0.0, 0.0, 0.0))
