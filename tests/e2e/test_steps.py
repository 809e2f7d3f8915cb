"""Acceptance: η* steps through --output rates follow the desired-body model N η̈ + K̄_R η̇ + K_P (η − η*) = 0.

K_P = diag(16, 16, 4), K̄_R = 2√K_P (critical for N = I); steps of 0.15 rad in roll and 0.5 rad in yaw for
N = 0.3, 1 and 3 I; the 10–90 % rise time measured on the emulator's ground truth must be within 10 % of the
model's.
"""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest

from tests.e2e.harness import IDEAL, IDEAL_VEHICLE, Truth, fly_subprocess, start_vehicle

pytestmark = pytest.mark.e2e
EXTRA: list[str] = []


def model_rise_time(n: float, d: float, k: float) -> float:
    """10–90 % rise time [s] of N η̈ + D η̇ + K η = K (unit step), integrated finely."""
    dt = 1e-4
    x, v, t = 0.0, 0.0, 0.0
    t10 = None
    while t < 30.0:
        a = (k * (1.0 - x) - d * v) / n
        v += a * dt
        x += v * dt
        t += dt
        if t10 is None and x >= 0.1:
            t10 = t
        if x >= 0.9:
            return t - t10  # type: ignore[operator]
    raise AssertionError("model never reached 90 %")


def measured_rise_time(t: np.ndarray, y: np.ndarray, t_step: float, amplitude: float,
                       target: float | None = None) -> float:
    """10–90 % rise time [s] of y after a step of ``amplitude`` at ``t_step`` (y relative to its pre-step value).

    With ``target`` (the value η* steps to) the step is taken from the pre-step value to it: on a GPS-aided
    estimate the hover's attitude before the step is not η*'s, and the body moves from where it is."""
    pre = y[(t < t_step) & (t > t_step - 0.3)]
    base = float(np.mean(pre)) if pre.size else float(y[0])
    if target is not None:
        amplitude = target - base
    r = (y - base) / amplitude
    after = t >= t_step
    i10 = np.argmax(after & (r >= 0.1))
    i90 = np.argmax(after & (r >= 0.9))
    assert r[i90] >= 0.9 and i90 > i10, "the response never reached 90 % of the step"

    def cross(i: int, level: float) -> float:  # linear interpolation between samples
        return float(t[i - 1] + (level - r[i - 1]) / (r[i] - r[i - 1]) * (t[i] - t[i - 1]))

    return cross(i90, 0.9) - cross(i10, 0.1)


async def _flight(tmp_path, n, ideal=False):
    """One flight of config/tasks/step.toml with N = n I, the app in its own process (``ideal``: the clean world)."""
    kp = (16.0, 16.0, 4.0)
    kr = tuple(2.0 * math.sqrt(k) for k in kp)
    args = ["--task", "step", "--arm", "--output", "rates", *EXTRA, "--desired-inertia", f"{n},{n},{n}",
            "--stiffness", ",".join(map(str, kp)), "--damping-rot", ",".join(map(str, kr)),
            *(IDEAL_VEHICLE if ideal else ())]
    async with start_vehicle(*(IDEAL if ideal else ()), "--truth-rate", "250") as emu:
        truth = await Truth.open(emu.truth_url)
        d = tmp_path / f"n{n}"
        d.mkdir()
        code, summary, err = await fly_subprocess(["--connect", emu.api_url, *args], d)
        truth.close()
    return n, kp, kr, (summary, err), code, truth


STEPS = ((1.0, (0.15, 0.0, 0.0)), (5.0, (0.0, 0.0, 0.0)), (9.0, (0.0, 0.0, 0.5)), (15.0, (0.0, 0.0, 0.0)))


def _rise_times(n, kp, kr, app, truth):
    summary, _ = app
    t0 = next(t for t, phase in summary["phases"] if phase == "step")
    t = np.array([s.t for s in truth.samples])
    eul = np.array([truth.euler(s) for s in truth.samples])
    yaw = np.unwrap(eul[:, 2])
    (t_roll, d_roll), _, (t_yaw, d_yaw), _ = STEPS  # config/tasks/step.toml
    got = (measured_rise_time(t, eul[:, 0], t0 + t_roll, d_roll[0], target=d_roll[0]),  # η*_φ = 0 + the offset
           measured_rise_time(t, yaw, t0 + t_yaw, d_yaw[2]))
    want = (model_rise_time(n, kr[0], kp[0]), model_rise_time(n, kr[2], kp[2]))
    late = (t > t0 + t_yaw + 5.0) & (t < t0 + 15.0)
    yaw_final_err = abs(np.mean(yaw[late]) - (yaw[t < t0 + t_yaw][-1] + d_yaw[2]))
    return got, want, yaw_final_err


async def test_attitude_steps_follow_desired_body(tmp_path):
    """The three desired inertias fly at the same time, each against its own emulator (lockstep).

    N = 0.3 and 1 I on the realistic PX4-like world (GPS-like estimate, rate loop with dead time, the dead-time
    compensated conversion); N = 3 I on the ideal world: its slow attitude lets the position loop ride the
    estimate's jumps in the take-off (0.5–0.65 m/s filtered in 2 of 5 seeds, docs/realworld-figures.md), so its
    realistic figure is `make realworld`'s, not a test's."""
    flights = await asyncio.gather(*(_flight(tmp_path, n, ideal=n >= 3.0) for n in (0.3, 1.0, 3.0)))
    for n, kp, kr, app, code, truth in flights:
        assert code == 0, f"N = {n}: {app[0].get('exit_reason')} {app[1][-2000:]}"
        (roll, yaw), (roll_m, yaw_m), yaw_err = _rise_times(n, kp, kr, app, truth)
        print(f"N = {n}: roll rise {roll:.3f} s (model {roll_m:.3f}, {100 * (roll / roll_m - 1):+.1f} %), "
              f"yaw rise {yaw:.3f} s (model {yaw_m:.3f}, {100 * (yaw / yaw_m - 1):+.1f} %)")
        assert roll == pytest.approx(roll_m, rel=0.10), f"N = {n}: roll"
        assert yaw == pytest.approx(yaw_m, rel=0.10), f"N = {n}: yaw"
        assert yaw_err < 0.03  # settles on η* (no steady error from the rate-loop conversion)
