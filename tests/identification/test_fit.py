"""Tests of the rate-loop and hover-thrust fits (offboard/identification.py) on synthetic flight data."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.identification.fit import fit_first_order, fit_hover_thrust, rise_time_63


def _first_order_log(tau, rate_hz=250.0, seconds=1.5, amp=0.5, noise=0.0, seed=0, jitter=0.0):
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    t = np.cumsum(np.full(int(seconds * rate_hz), dt) * (1.0 + jitter * rng.uniform(-1, 1, int(seconds * rate_hz))))
    u = np.where(t >= 0.3, amp, 0.0)
    y = np.zeros_like(t)
    for k in range(1, t.size):
        a = math.exp(-(t[k] - t[k - 1]) / tau)
        y[k] = a * y[k - 1] + (1 - a) * u[k - 1]
    return t, u, y + noise * rng.standard_normal(t.size)


@given(st.floats(0.02, 0.6), st.floats(0.0, 0.2))
def test_first_order_time_constant_recovered(tau, jitter):
    t, u, y = _first_order_log(tau, seconds=0.3 + 6 * tau, jitter=jitter)
    fit = fit_first_order(t, u, y)
    assert fit.time_constant == pytest.approx(tau, rel=1e-3)
    assert fit.r_squared > 0.9999


def test_noisy_fit_within_five_percent():
    t, u, y = _first_order_log(0.075, noise=0.02, seed=3)
    fit = fit_first_order(t, u, y)
    assert fit.time_constant == pytest.approx(0.075, rel=0.05)
    assert 0.9 < fit.r_squared < 1.0
    assert fit.rms_error == pytest.approx(0.02, rel=0.2)


def test_rise_time_of_first_order_is_its_time_constant():
    t, u, y = _first_order_log(0.4, rate_hz=1000.0, seconds=3.0)
    assert rise_time_63(t, u, y) == pytest.approx(0.4, rel=0.01)


def test_rise_time_of_a_second_order_loop_and_negative_steps():
    """A critically damped 2nd-order loop (ω_n = 40 rad/s): 63 % at 2.15/ω_n; a negative step works the same."""
    dt = 1e-3
    t = np.arange(0, 1.0, dt)
    u = np.where(t >= 0.2, -0.3, 0.0)
    y = np.zeros_like(t)
    yd = 0.0
    wn = 40.0
    for k in range(1, t.size):
        ydd = wn * wn * (u[k - 1] - y[k - 1]) - 2 * wn * yd
        yd += ydd * dt
        y[k] = y[k - 1] + yd * dt
    assert rise_time_63(t, u, y) == pytest.approx(2.146 / wn, rel=0.03)


@pytest.mark.parametrize(
    ("args", "msg"),
    [
        (([0, 1, 2], [0, 1, 1], [0, 0, 1]), "at least 5"),
        (([0, 1, 2, 3, 4], [1, 1, 1, 1, 1], [0, 0, 0, 0, 0]), "never changes"),
        (([0, 1, 1, 3, 4], [0, 1, 1, 1, 1], [0, 0, 0, 0, 0]), "strictly increasing"),
        (([0, 1, 2, 3, 4], [0, 1, 1, math.nan, 1], [0, 0, 0, 0, 0]), "finite"),
    ],
)
def test_bad_logs_refused(args, msg):
    with pytest.raises(ValueError, match=msg):
        fit_first_order(*args)


def test_rise_time_refuses_a_step_never_reached():
    with pytest.raises(ValueError, match="never reached"):
        rise_time_63([0, 1, 2, 3, 4, 5], [0, 1, 1, 1, 1, 1], [0, 0, 0.1, 0.2, 0.3, 0.4])


def test_hover_thrust_recovered_from_a_wobbling_hover():
    rng = np.random.default_rng(2)
    dt = 0.004
    t = np.arange(0, 10, dt)
    hover_true, g = 0.361, 9.81
    c = g / hover_true
    x = hover_true * (1 + 0.05 * np.sin(1.3 * t)) + 0.01 * rng.standard_normal(t.size)
    tilt = np.cos(0.1 * np.sin(0.7 * t)) * np.cos(0.08 * np.cos(0.5 * t))
    vz = np.zeros_like(t)
    for k in range(1, t.size):
        acc = g - c * x[k - 1] * 0.5 * (tilt[k] + tilt[k - 1]) - 0.5 * vz[k - 1]
        vz[k] = vz[k - 1] + acc * dt
    fit = fit_hover_thrust(t, x, tilt, vz + 0.005 * rng.standard_normal(t.size), g, drag_per_mass=0.5)
    assert fit.hover_thrust == pytest.approx(hover_true, rel=0.01)


def test_hover_thrust_refuses_data_without_lift():
    t = np.arange(0, 1, 0.01)
    with pytest.raises(ValueError, match="zero throughout"):
        fit_hover_thrust(t, np.zeros_like(t), np.ones_like(t), 9.81 * t)
