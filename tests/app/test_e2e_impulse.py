"""Acceptance: with --wrench sensor a scripted 1 N m, 1 s roll impulse gives the response the desired inertia
predicts, N φ̈ + K̄_R φ̇ + K_P φ = τ_e: a bigger N gives a smaller peak roll (paper Fig. 4).

This needs the emulator's FT_SENSOR to measure the scripted wrench (a wrench applied through the tool); today it
reports only the ceiling contact, so the controller sees no τ_e and the desired inertia multiplies the torque
instead of resisting it (notes.md). The test is a strict xfail until the emulator reports it.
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
    async with start_emulator("--speedup", "4", "--truth-rate", "200", "--world",
                              "tests/app/worlds/roll_impulse.toml") as emu:
        truth = Truth()
        await truth.open(emu.truth_url)
        code, summary, err = await fly_subprocess(
            ["--connect", emu.api_url, "--task", "hover", "--arm", "--duration", "15", "--wrench", "sensor",
             "--desired-inertia", f"{n},{n},{n}", "--stiffness", f"{KP},{KP},4", "--damping-rot",
             f"{kr},{kr},{2 * math.sqrt(4 * n)}"], d)
        truth.close()
    assert code == 0, summary.get("exit_reason", err[-2000:])
    t = np.array([s.t for s in truth.samples])
    roll = np.array([truth.euler(s)[0] for s in truth.samples])
    window = (t >= 15.0) & (t <= 21.0)
    return float(np.max(np.abs(roll[window]))), model_peak_roll(n, kr, KP)


@pytest.mark.xfail(strict=True, reason="emulator FT_SENSOR does not report scripted wrenches (see module docstring)")
async def test_roll_impulse_follows_desired_inertia(tmp_path):
    peaks = {}
    for n in (0.3, 1.0, 3.0):
        got, want = await _flight(tmp_path, n)
        print(f"N = {n}: peak roll {got:.4f} rad (model {want:.4f})")
        peaks[n] = got
        assert got == pytest.approx(want, rel=0.25)
    assert peaks[0.3] > peaks[1.0] > peaks[3.0]
