"""Acceptance: with --wrench sensor a scripted 1 N m, 1 s roll impulse gives the response the desired inertia
predicts, N φ̈ + K̄_R φ̇ + K_P φ = τ_e: a bigger N gives a smaller peak roll (paper Fig. 4).

The impulse is applied through the tool (emulator ``[[tool_wrench]]``) so that the force/torque sensor measures it;
attitude and altitude are held (no position loop tilting η*) and the torque goes out directly (--output actuator,
PX4 1.13). Measured (speedup 3): peak roll 0.089 / 0.18 / 0.23 rad for N = 0.3 / 1 / 3 I against the model's
0.062 / 0.057 / 0.044 rad. The cancellation of a *step* torque lags by the motor time constant (20 ms), the sensor
period and the loop period; the 1 N m that acts uncancelled meanwhile on J = 0.025 kg m² leaves the body with
~1 rad/s, which the desired body then carries with its own (large) N: the bigger N, the bigger the peak. The
paper's ideal actuation has no such lag. Kept as a strict xfail until the emulator's wrench has a finite onset
(or the vehicle a faster actuator); it then has to pass as written.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.app.emulator_harness import Truth, fly_subprocess, start_emulator

pytestmark = pytest.mark.e2e
KP, KR_N1 = 16.0, 8.0


def model_peak_roll(n: float, kr: float, kp: float, torque: float = 1.0, length: float = 1.0) -> float:
    """Largest |φ| [rad] of N φ̈ + K̄_R φ̇ + K_P φ = τ for a torque pulse."""
    dt, x, v, t, peak = 1e-4, 0.0, 0.0, 0.0, 0.0
    while t < length + 10.0:
        u = torque if t < length else 0.0
        v += (u - kr * v - kp * x) / n * dt
        x += v * dt
        t += dt
        peak = max(peak, abs(x))
    return peak


async def _flight(tmp_path, n):
    kr = 2.0 * math.sqrt(KP * n)
    d = tmp_path / f"n{n}"
    d.mkdir()
    async with start_emulator("--speedup", "3", "--truth-rate", "200", "--px4-version", "1.13", "--world",
                              "tests/app/worlds/roll_impulse_tool.toml") as emu:
        truth = Truth()
        await truth.open(emu.truth_url)
        code, summary, err = await fly_subprocess(
            ["--connect", emu.api_url, "--task-file", "tests/app/worlds/hold_attitude.toml", "--arm",
             "--output", "actuator", "--wrench", "sensor",
             "--desired-inertia", f"{n},{n},{n}", "--stiffness", f"{KP},{KP},4", "--damping-rot",
             f"{kr},{kr},{2 * math.sqrt(4 * n)}"], d)
        truth.close()
    assert code == 0, summary.get("exit_reason", err[-2000:])
    t = np.array([s.t for s in truth.samples])
    roll = np.array([truth.euler(s)[0] for s in truth.samples])
    window = (t >= 15.0) & (t <= 21.0)
    return float(np.max(np.abs(roll[window]))), model_peak_roll(n, kr, KP)


@pytest.mark.xfail(strict=True, reason="step torque cancellation lags by the actuator/sensor delays (see docstring)")
async def test_roll_impulse_follows_desired_inertia(tmp_path):
    peaks = {}
    for n in (0.3, 1.0, 3.0):
        got, want = await _flight(tmp_path, n)
        print(f"N = {n}: peak roll {got:.4f} rad (model {want:.4f})")
        peaks[n] = got
        assert got == pytest.approx(want, rel=0.25)
    assert peaks[0.3] > peaks[1.0] > peaks[3.0]
