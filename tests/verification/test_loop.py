"""The law's sampled, delayed loop (offboard/verification/loop.py) against an independent simulation of it, and
the rotational fit in that loop on synthetic records: exact recovery, no bias under noise, interval coverage."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from offboard.output.motor_lead import MotorLagCompensator, MotorLeadParams
from offboard.verification.fit import Window, fit_rotation, jackknife
from offboard.verification.loop import LoopTiming, SampledLoop

T = 0.004  # s, 250 Hz
SUB = 8  # sub-steps per cycle of the independent simulation (dead times on its 0.5 ms grid)
LEVELS = [0.1, 0.0, -0.1, 0.0]


def law_windows(a0: float, a1: float, timing: LoopTiming, levels: list[float], rng: np.random.Generator,
                noise: float = 0.0, bias: float = 0.0, length: float = 3.0) -> list[Window]:
    """η windows of the law u_k = −a₁ η̇_k − a₀ (η_k − η*_k − β), evaluated once per cycle on the state then,
    held, acting on η̈ from θ after the cycle through the lag T_l: simulated exactly on sub-steps (expm of the
    plant with the lag, the input constant on each), sampled at the cycles, white noise added. With
    ``timing.lead`` the law's output goes through the app's own MotorLagCompensator (c_k, held) and then the
    rotors' lag T_m, ahead of θ and T_l."""
    h = T / SUB
    lag = timing.lag
    tm = timing.lead.time_constant if timing.lead is not None else 0.0
    a = np.zeros((5, 5))  # (η, η̇, w, v, u), u constant over a sub-step: v the rotors' lag, w the lag T_l
    a[0, 1] = 1.0
    src = 4  # the stage the next one is driven by: the held input, then v, then w
    if tm > 0.0:
        a[3, 3], a[3, src] = -1.0 / tm, 1.0 / tm
        src = 3
    if lag > 0.0:
        a[2, 2], a[2, src] = -1.0 / lag, 1.0 / lag
        src = 2
    a[1, src] = 1.0
    step = expm(a * h)
    d = round(timing.dead_time / h)
    lead = MotorLagCompensator(timing.lead) if timing.lead is not None else None
    x = np.zeros(4)
    queue = [0.0] * d  # the input of each sub-step to come, d sub-steps late
    n = round(length / T)
    eta_sp = [0.0] * n + [lv for lv in levels for _ in range(n)]  # a settled hold, then the windows
    rows = []
    for i, level in enumerate(eta_sp):
        rows.append((i * T, x[0], level))  # the cycle's state and the η* the law applies to it
        u = -a1 * x[1] - a0 * (x[0] - level - bias)
        if lead is not None:  # committed as given: no saturation here
            u = lead.step(i * T, (u, 0.0, 0.0)).torque[0]
            lead.commit((u, 0.0, 0.0))
        queue.extend([u] * SUB)
        for _ in range(SUB):
            x = (step @ np.r_[x, queue.pop(0)])[:4]
    arr = np.array(rows)
    out = []
    for k in range(len(levels)):
        sl = slice((k + 1) * n - 1, (k + 2) * n)  # from the last row before the step
        y = arr[sl, 1] + noise * rng.standard_normal(n + 1)
        out.append(Window(f"verify_roll_{k + 1}", arr[sl, 0], y, arr[sl, 2].reshape(-1, 1)))
    return out


def loop_windows(a0: float, a1: float, timing: LoopTiming, levels: list[float], rng: np.random.Generator,
                 noise: float, length: float = 2.0) -> list[Window]:
    """As :func:`law_windows` (β = 0), the response from SampledLoop itself (equal to it: the test below)."""
    n = round(length / T)
    eta_sp = np.array([0.0] * n + [lv for lv in levels for _ in range(n)])
    loop = SampledLoop(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([0.0, 1.0]), np.array([a0, a1]), timing)
    y = loop.forced(a0 * eta_sp, eta_sp.size)
    t = T * np.arange(eta_sp.size)
    out = []
    for k in range(len(levels)):
        sl = slice((k + 1) * n - 1, (k + 2) * n)
        out.append(Window(f"verify_roll_{k + 1}", t[sl], y[sl] + noise * rng.standard_normal(n + 1),
                          eta_sp[sl].reshape(-1, 1)))
    return out


def test_the_discrete_loop_equals_the_sub_stepped_law():
    """SampledLoop's response to an η* step (θ = 6 ms: one whole period and a remainder, lag 15 ms) equals the
    sub-stepped simulation of the same law to 1e-9 rad."""
    timing = LoopTiming(T, 0.006, 0.015)
    a0, a1 = 16.0 / 0.3, 8.0 / 0.3
    ws = law_windows(a0, a1, timing, [0.1], np.random.default_rng(0), length=1.0)
    w = ws[0]
    loop = SampledLoop(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([0.0, 1.0]), np.array([a0, a1]), timing)
    k = w.t.size
    y = loop.forced(a0 * w.inputs[:, 0], k) + loop.free(loop.initial(np.zeros(2), a0 * w.inputs[0, 0]), k)
    assert np.max(np.abs(y - w.y)) < 1e-9


@pytest.mark.parametrize(("theta", "lag"), [(0.0, 0.0), (0.006, 0.015), (0.02, 0.0)])
def test_rotation_recovery_in_the_loop(theta, lag):
    """N = 0.3 I (a₁ = 27 1/s: where the loop's delay matters most): the continuous fit is biased by the delay,
    the fit in the known loop recovers a₀, a₁ and β to 1e-4."""
    timing = LoopTiming(T, theta, lag)
    a0, a1 = 16.0 / 0.3, 8.0 / 0.3
    ws = law_windows(a0, a1, timing, LEVELS, np.random.default_rng(1), bias=0.003)
    f = fit_rotation(ws, (16.0, 8.0), timing=timing)
    assert f.a0 == pytest.approx(a0, rel=1e-4)
    assert f.a1 == pytest.approx(a1, rel=1e-4)
    assert f.bias == pytest.approx(0.003, abs=1e-5)
    if theta + lag > 0.0:
        assert abs(fit_rotation(ws, (16.0, 8.0)).a0 / a0 - 1.0) > 0.02


def test_rotation_in_the_loop_unbiased_and_its_interval_covers():
    """3 mrad of white noise on η, N = 0.3 I in a loop of θ = 6 ms and T_l = 15 ms: over 10 records the mean of
    N̂/N is within 3 standard errors of 1 (+0.5 %), and the 95 % jackknife interval over 4 windows covers the
    truth in at least 8 (a true 95 % gives fewer with probability 1.2 %)."""
    rng = np.random.default_rng(2)
    timing = LoopTiming(T, 0.006, 0.015)
    kp, n, kr = 16.0, 0.3, 8.0
    a0, a1 = kp / n, kr / n
    est, hits = [], 0
    for _ in range(10):
        ws = loop_windows(a0, a1, timing, LEVELS, rng, noise=0.003)
        f = fit_rotation(ws, (a0, a1), timing=timing)
        _, hw = jackknife(ws, lambda sub, f=f: np.array([kp / fit_rotation(sub, (f.a0, f.a1), timing=timing).a0]),
                          np.array([kp / f.a0]))
        est.append(kp / f.a0 / n)
        hits += abs(kp / f.a0 - n) <= hw[0]
    mean, sem = np.mean(est), np.std(est, ddof=1) / math.sqrt(len(est))
    assert abs(mean - 1.0) < 3.0 * sem + 0.005, (mean, sem)
    assert hits >= 8, hits


LEAD = MotorLeadParams(0.02, 100.0, max_deficit=1e3)  # the rotors' 20 ms, the lead as flown; no clamp reached


@pytest.mark.parametrize(("theta", "lag"), [(0.0, 0.0), (0.006, 0.0029), (0.001, 0.0)])
def test_the_loop_with_the_motor_lead_equals_the_app_lead_sub_stepped(theta, lag):
    """With ``lead`` the held value is the app's MotorLagCompensator output and the rotors' lag comes first:
    SampledLoop's step response equals the sub-stepped simulation through the app's own lead to 1e-9 rad."""
    timing = LoopTiming(T, theta, lag, LEAD)
    a0, a1 = 4.0 / 0.3, 4.0 / 0.3
    (w,) = law_windows(a0, a1, timing, [0.1], np.random.default_rng(0), length=1.0)
    loop = SampledLoop(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([0.0, 1.0]), np.array([a0, a1]), timing)
    k = w.t.size
    y = loop.forced(a0 * w.inputs[:, 0], k) + loop.free(loop.initial(np.zeros(2), a0 * w.inputs[0, 0]), k)
    assert np.max(np.abs(y - w.y)) < 1e-9


def test_the_lead_in_the_model_recovers_the_body_that_a_dead_time_and_lag_misread():
    """N = 0.3 I, K_P = K̄_R = 4 (the torque path's yaw): the loop with the lead recovers a₀, a₁ to 1e-4; the same
    record fitted as if the actuation were the lead's no-mean-delay response read as 1 ms of dead time and 2.9 ms
    of lag (what the timing fit read in flight) is biased by more than 1 %."""
    timing = LoopTiming(T, 0.0, 0.0, LEAD)
    a0, a1 = 4.0 / 0.3, 4.0 / 0.3
    ws = law_windows(a0, a1, timing, LEVELS, np.random.default_rng(0), length=2.0)
    f = fit_rotation(ws, (4.0, 4.0), timing=timing)
    assert f.a0 == pytest.approx(a0, rel=1e-4)
    assert f.a1 == pytest.approx(a1, rel=1e-4)
    misread = fit_rotation(ws, (4.0, 4.0), timing=LoopTiming(T, 0.001, 0.0029))
    assert abs(a0 / misread.a0 - 1.0) > 0.01


def test_a_lead_on_instant_rotors_is_no_lead():
    assert LoopTiming(T, 0.0, 0.0, MotorLeadParams(0.0, 100.0)).lead is None


def test_bad_timing_is_refused():
    with pytest.raises(ValueError, match="period"):
        LoopTiming(0.0)
    with pytest.raises(ValueError, match="dead_time"):
        LoopTiming(T, -0.001)
    with pytest.raises(ValueError, match="lag"):
        LoopTiming(T, 0.0, math.nan)
    assert LoopTiming(T, 0.003, 0.01).delay == pytest.approx(0.015)
