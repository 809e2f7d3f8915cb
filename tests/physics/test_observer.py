"""Tests of the momentum-based wrench observer (offboard/physics/observer.py).

The "vehicle" here is an independent fine-step RK4 rigid body (numpy, quaternion attitude), sampled at 250 Hz
with zero-order-hold thrust and torque, like the app sees a real vehicle.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.physics.observer import ObserverParams, WrenchObserver
from offboard.physics.params import ParameterError, VehicleParams
from offboard.physics.rotations import quat_to_rotation

VP = VehicleParams(1.0, ((0.025, 0.001, 0.0), (0.001, 0.027, 0.0), (0.0, 0.0, 0.03)))
DRAG = np.array([0.5, 0.5, 0.5])


def _deriv(s, thrust, torque, f_e, t_e):
    v, q, w = s[3:6], s[6:10], s[10:13]
    R = np.array(quat_to_rotation(q))
    acc = (-thrust * R[:, 2] + f_e - DRAG * v) / VP.mass + np.array([0.0, 0.0, VP.gravity])
    J = np.array(VP.inertia)
    wd = np.linalg.solve(J, -np.cross(w, J @ w) + torque + t_e)
    qw, qx, qy, qz = q
    qd = 0.5 * np.array([
        -qx * w[0] - qy * w[1] - qz * w[2],
        qw * w[0] + qy * w[2] - qz * w[1],
        qw * w[1] - qx * w[2] + qz * w[0],
        qw * w[2] + qx * w[1] - qy * w[0],
    ])
    return np.concatenate([v, acc, qd, wd])


def fly(wrench, seconds, observer, noise=0.0, seed=0, sample_hz=250.0, sub=4):
    """Hover-ish flight with a slow attitude wobble; returns times, true wrenches and estimates."""
    rng = np.random.default_rng(seed)
    s = np.zeros(13)
    s[6] = 1.0
    dt = 1.0 / sample_hz
    out = []
    for k in range(int(seconds * sample_hz)):
        t = k * dt
        thrust = VP.mass * VP.gravity * (1.0 + 0.05 * math.sin(2.0 * t))
        torque = np.array([0.02 * math.sin(3.0 * t), 0.015 * math.cos(2.5 * t), 0.01 * math.sin(1.0 * t)])
        f_e, t_e = wrench(t)
        for _ in range(sub):
            h = dt / sub
            k1 = _deriv(s, thrust, torque, f_e, t_e)
            k2 = _deriv(s + 0.5 * h * k1, thrust, torque, f_e, t_e)
            k3 = _deriv(s + 0.5 * h * k2, thrust, torque, f_e, t_e)
            k4 = _deriv(s + h * k3, thrust, torque, f_e, t_e)
            s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            s[6:10] /= np.linalg.norm(s[6:10])
        R = np.array(quat_to_rotation(s[6:10]))
        v = s[3:6] + noise * rng.standard_normal(3)
        w = s[10:13] + noise * rng.standard_normal(3)
        est = observer.update(t + dt, tuple(v), tuple(w), tuple(R[:, 2]), thrust, tuple(torque))
        out.append((t + dt, np.concatenate(wrench(t + dt)), np.array([*est.force, *est.torque]), est.valid))
    return out


def _const(t):
    return np.array([1.5, -0.8, -2.0]), np.array([0.05, -0.03, 0.02])


@pytest.mark.parametrize("bandwidth", [5.0, 10.0, 20.0])
def test_constant_wrench_recovered_after_four_time_constants(bandwidth):
    obs = WrenchObserver(VP, ObserverParams(bandwidth, bandwidth, drag=tuple(DRAG)))
    rows = fly(_const, 4.0 / bandwidth + 0.1, obs)
    _t, true, est, valid = rows[-1]
    assert valid
    assert np.all(np.abs(est - true) <= 0.05 * np.abs(true) + 1e-3)


def test_step_wrench_follows_first_order_response():
    k = 10.0
    t_step = 1.0

    def step(t):
        on = 1.0 if t >= t_step else 0.0
        return np.array([0.0, 0.0, 3.0 * on]), np.array([0.1 * on, 0.0, 0.0])

    obs = WrenchObserver(VP, ObserverParams(k, k, drag=tuple(DRAG)))
    rows = fly(step, t_step + 4.0 / k + 0.05, obs)
    for t, _true, est, valid in rows:
        if t > t_step + 0.02:
            expected = 1.0 - math.exp(-k * (t - t_step))
            assert valid
            assert est[2] == pytest.approx(3.0 * expected, abs=0.05 * 3.0)
            assert est[3] == pytest.approx(0.1 * expected, abs=0.05 * 0.1)
    assert abs(rows[-1][2][2] - 3.0) <= 0.05 * 3.0


def test_invalid_until_converged_and_after_a_gap():
    obs = WrenchObserver(VP, ObserverParams(10.0, 10.0, max_gap=0.05))
    assert not obs.update(0.0, (0, 0, 0), (0, 0, 0), (0, 0, 1), 9.81, (0, 0, 0)).valid
    t = 0.0
    for _ in range(150):
        t += 0.004
        est = obs.update(t, (0, 0, 0), (0, 0, 0), (0, 0, 1), 9.81, (0, 0, 0))
    assert est.valid and np.allclose(est.force, 0.0, atol=1e-9)
    assert not obs.update(t + 0.2, (0, 0, 0), (0, 0, 0), (0, 0, 1), 9.81, (0, 0, 0)).valid  # stale gap
    assert not obs.update(t + 0.204, (0, 0, 0), (0, 0, 0), (0, 0, 1), 9.81, (0, 0, 0)).valid
    assert not obs.update(t + 0.208, (math.nan, 0, 0), (0, 0, 0), (0, 0, 1), 9.81, (0, 0, 0)).valid


def test_bias_calibration_removes_a_thrust_model_error():
    """A 5 % thrust-model error reads as a constant force; calibration in free hover removes it."""
    obs = WrenchObserver(VP, ObserverParams(10.0, 10.0, drag=tuple(DRAG)))
    t = 0.0
    obs.start_bias_calibration()
    for _ in range(500):
        t += 0.004
        # The vehicle hovers (true thrust m g) but the observer is told 5 % more.
        obs.update(t, (0, 0, 0), (0, 0, 0), (0, 0, 1), 1.05 * 9.81, (0, 0, 0))
    bias_f, _ = obs.finish_bias_calibration()
    assert bias_f[2] == pytest.approx(0.05 * 9.81, rel=5e-3)  # averaged from 4/K on: 98 % converged at the start
    est = obs.update(t + 0.004, (0, 0, 0), (0, 0, 0), (0, 0, 1), 1.05 * 9.81, (0, 0, 0))
    assert np.allclose(est.force, 0.0, atol=3e-3)
    with pytest.raises(RuntimeError, match="no valid sample"):
        obs.finish_bias_calibration()


def test_noise_behaviour_matches_prediction():
    """Velocity / rate noise σ at 250 Hz: the estimate's spread is m K σ (force) and J K σ (torque).

    The residual low-passes the differenced momentum: r ≈ (m α/dt) [n_k − α Σ (1−α)^j n_(k−j−1)] with
    α = 1 − e^(−K dt) ≈ K dt, whose standard deviation is ≈ m K σ. Measured figures are in the README.
    """
    k, sigma = 10.0, 0.01
    obs = WrenchObserver(VP, ObserverParams(k, k, drag=tuple(DRAG)))
    rows = fly(_const, 3.0, obs, noise=sigma, seed=1)
    err = np.array([e - tr for t, tr, e, v in rows if t > 1.0])
    std = err.std(axis=0)
    assert np.all(np.abs(std[:3] / (VP.mass * k * sigma) - 1.0) < 0.25)
    jdiag = np.diag(np.array(VP.inertia))
    assert np.all(np.abs(std[3:] / (jdiag * k * sigma) - 1.0) < 0.25)
    assert np.all(np.abs(err.mean(axis=0)[:3]) < 0.1 * VP.mass * k * sigma)  # no bias from noise


@pytest.mark.parametrize("kw", [{"bandwidth_force": 0.0}, {"bandwidth_torque": math.nan}, {"max_gap": -1.0},
                                {"drag": (0.1, -0.1, 0.0)}])
def test_bad_parameters_refused(kw):
    with pytest.raises(ParameterError):
        ObserverParams(**kw)


def test_force_and_torque_residuals_follow_their_own_bandwidths():
    """The app's setting (force 10 rad/s, torque 50 rad/s): each step recovered at its own bandwidth, within 5 %
    after four of its time constants; valid from 4 / min(K) on."""
    kf, kt, t_step = 10.0, 50.0, 1.0

    def step(t):
        on = 1.0 if t >= t_step else 0.0
        return np.array([0.0, 0.0, 3.0 * on]), np.array([0.0, -0.6 * on, 0.0])

    obs = WrenchObserver(VP, ObserverParams(kf, kt, drag=tuple(DRAG)))
    rows = fly(step, t_step + 4.0 / kf + 0.05, obs)
    assert not [r for r in rows if r[0] < 4.0 / kf - 0.01 and r[3]]  # invalid before 4/min(K)
    torque_done = [r for r in rows if r[0] >= t_step + 4.0 / kt]
    assert abs(torque_done[0][2][4] + 0.6) <= 0.05 * 0.6  # torque: 4 x 20 ms after the step
    # the force residual is 5 x slower: at that time it is on its own first-order response, far from 3 N
    t_then = torque_done[0][0]
    assert torque_done[0][2][2] == pytest.approx(3.0 * (1.0 - math.exp(-kf * (t_then - t_step))), abs=0.05 * 3.0)
    assert torque_done[0][2][2] < 0.7 * 3.0
    force_done = [r for r in rows if r[0] >= t_step + 4.0 / kf]
    assert abs(force_done[0][2][2] - 3.0) <= 0.05 * 3.0


@pytest.mark.parametrize("sample_hz", [50.0, 250.0])
def test_noise_spread_does_not_depend_on_the_sample_rate(sample_hz):
    """m K σ and J K σ hold at the position rate (50 Hz) as at the attitude rate (250 Hz), torque at 50 rad/s."""
    kf, kt, sigma = 10.0, 50.0, 0.005
    obs = WrenchObserver(VP, ObserverParams(kf, kt, drag=tuple(DRAG)))
    rows = fly(_const, 4.0, obs, noise=sigma, seed=3, sample_hz=sample_hz, sub=max(1, int(1000 / sample_hz)))
    err = np.array([e - tr for t, tr, e, v in rows if t > 1.0])
    std = err.std(axis=0)
    assert np.all(np.abs(std[:3] / (VP.mass * kf * sigma) - 1.0) < 0.3)
    jdiag = np.diag(np.array(VP.inertia))
    assert np.all(np.abs(std[3:] / (jdiag * kt * sigma) - 1.0) < 0.3)
