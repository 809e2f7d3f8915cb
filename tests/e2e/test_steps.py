"""Acceptance: η* steps through --output rates follow the desired-body model N η̈ + K̄_R η̇ + K_P (η − η*) = 0.

K_P = diag(16, 16, 4), K̄_R = 2√K_P (critical for N = I); steps of 0.15 rad in roll and 0.5 rad in yaw for
N = 0.3, 1 and 3 I, from the body at rest on the hover attitude (config/tasks/step.toml [step_settle]); the 10–90 %
rise time measured on the emulator's ground truth must be within 10 % of the model's, the model integrated from
the truth's η and η̇ at the step, acting on the attitude the law was given, and its rise read the same way
(:func:`model_rise_time_from`, :func:`_rise_times`).
"""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest

from offboard.physics.rotations import euler_rate_matrix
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


def model_response(t: np.ndarray, n: float, d: float, k: float, target: float, y0: float, v0: float,
                   offset: np.ndarray | None = None) -> np.ndarray:
    """η [rad] at the times ``t`` [s] (increasing; t[0] the start) of the desired-body model
    N η̈ + D η̇ + K (η + e − target) = 0 from η = ``y0``, η̇ = ``v0`` [rad/s] at t[0] (RK4, steps ≤ 1 ms).

    ``offset`` e [rad] at the times ``t`` (default 0) is an error of the attitude the law is given (estimate −
    truth, linear between samples): the law's potential acts on the attitude it is told, η + e."""
    e = np.zeros(len(t)) if offset is None else np.asarray(offset, float)
    out = np.empty(len(t))
    x, v = float(y0), float(v0)
    out[0] = x

    def acc(xx: float, vv: float, ee: float) -> float:
        return (k * (target - xx - ee) - d * vv) / n

    for i in range(1, len(t)):
        m = max(1, math.ceil((t[i] - t[i - 1]) / 1e-3))
        h = (t[i] - t[i - 1]) / m
        for j in range(m):
            e0 = e[i - 1] + (e[i] - e[i - 1]) * j / m
            e1 = e[i - 1] + (e[i] - e[i - 1]) * (j + 0.5) / m
            e2 = e[i - 1] + (e[i] - e[i - 1]) * (j + 1) / m
            a1 = acc(x, v, e0)
            x2, v2 = x + 0.5 * h * v, v + 0.5 * h * a1
            a2 = acc(x2, v2, e1)
            x3, v3 = x + 0.5 * h * v2, v + 0.5 * h * a2
            a3 = acc(x3, v3, e1)
            x4, v4 = x + h * v3, v + h * a3
            a4 = acc(x4, v4, e2)
            x, v = x + h * (v + 2 * v2 + 2 * v3 + v4) / 6, v + h * (a1 + 2 * a2 + 2 * a3 + a4) / 6
        out[i] = x
    return out


def model_rise_time_from(t: np.ndarray, y: np.ndarray, rate: np.ndarray, t_step: float, amplitude: float,
                         n: float, d: float, k: float, target: float | None = None,
                         offset: np.ndarray | None = None) -> float:
    """10–90 % rise time [s] of the desired-body model started from the *measured* state at the step, read
    exactly as :func:`measured_rise_time` reads ``y``.

    The model's η replaces ``y`` from the first sample at or after ``t_step``, started there from y and the
    measured η̇ ``rate`` [rad/s] (both per sample of ``t``), towards η* = ``target`` (else the attitude the law held
    before the step plus ``amplitude``), and read with the same ``amplitude`` / ``target`` as y; before the step it
    is y itself, so both rises share the base they are read from. A body
    still moving at the step (a hover's tilt decaying) then moves the model as it moves the vehicle, and what is
    left between the two is what the vehicle does that the desired body does not. ``offset``: see
    :func:`model_response` (at the samples of ``t``)."""
    i0 = int(np.argmax(t >= t_step))
    e = None if offset is None else np.asarray(offset, float)
    eta_star = target
    if eta_star is None:  # η* (in the law's attitude, y + e) = where the law held the body before, plus the step
        pre = (t < t_step) & (t > t_step - 0.3)
        held = y + (0.0 if e is None else e)
        eta_star = (float(np.mean(held[pre])) if pre.any() else float(held[0])) + amplitude
    ym = np.array(y, float)
    ym[i0:] = model_response(t[i0:], n, d, k, eta_star, float(y[i0]), float(rate[i0]), None if e is None else e[i0:])
    return measured_rise_time(t, ym, t_step, amplitude, target=target)  # read as y is read


def euler_rates(eul: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """η̇ [rad/s] (ZYX) per sample from η [rad] and the body rates ω [rad/s] (body FRD): η̇ = T(η) ω."""
    return np.array([np.array(euler_rate_matrix(e)) @ w for e, w in zip(eul, rates, strict=True)])


STEPS = ((1.0, (0.15, 0.0, 0.0)), (5.0, (0.0, 0.0, 0.0)), (9.0, (0.0, 0.0, 0.5)), (15.0, (0.0, 0.0, 0.0)))
LAST_READ = 15.0
"""s after the steps' clock starts: the last instant a figure of the step flights reads (the yaw's settled value
over 14–15 s, :func:`_rise_times`). The task flies on to 20 s (config/tasks/step.toml ``step_hold``) and back to
hover, which nothing reads: the flights are stopped at :func:`stop_after_the_figures` (in lockstep what came
before is the same bit for bit)."""
STOP_MARGIN = 0.05  # s of simulated time flown past LAST_READ before the app is stopped
FLIGHT_WALL_TIMEOUT = 300.0  # s of wall time (fly_subprocess's default): no stop if the step takes longer to come


def _truth_yaw(d: dict[str, float]) -> float:
    """ψ [rad] (ZYX) of a TRUTH dict (:meth:`Truth.now`)."""
    return math.atan2(2 * (d["qw"] * d["qz"] + d["qx"] * d["qy"]), 1 - 2 * (d["qy"] ** 2 + d["qz"] ** 2))


def stop_after_the_figures(truth: Truth):
    """``stop`` of :func:`fly_subprocess` for a flight of config/tasks/step.toml: once the truth's yaw has moved by
    half the yaw step (``STEPS[2]``, 0.5 rad at 9 s) from where it stood before take-off, plus ``LAST_READ`` − 9 s
    (+ ``STOP_MARGIN``). The yaw cannot cross that half before its step (the hover holds ψ* within 2°, the roll step
    is roll only), so the stop comes after ``LAST_READ`` of the steps' clock, whenever that clock started (the body's
    rest after the hover point: seconds that depend on N). Without the step within the timeout: no stop."""
    t_yaw, (_, _, d_yaw) = STEPS[2]
    yaw0 = truth.euler(truth.samples[0])[2]
    return truth.until_after(lambda d: abs(math.remainder(_truth_yaw(d) - yaw0, 2 * math.pi)) >= 0.5 * abs(d_yaw),
                             LAST_READ - t_yaw + STOP_MARGIN, timeout=FLIGHT_WALL_TIMEOUT)


async def _flight(tmp_path, n, ideal=False):
    """One flight of config/tasks/step.toml with N = n I, the app in its own process (``ideal``: the clean world),
    stopped once the figures are flown (:func:`stop_after_the_figures`)."""
    kp = (16.0, 16.0, 4.0)
    kr = tuple(2.0 * math.sqrt(k) for k in kp)
    args = ["--task", "step", "--arm", "--output", "rates", *EXTRA, "--desired-inertia", f"{n},{n},{n}",
            "--stiffness", ",".join(map(str, kp)), "--damping-rot", ",".join(map(str, kr)),
            *(IDEAL_VEHICLE if ideal else ())]
    async with start_vehicle(*(IDEAL if ideal else ()), "--truth-rate", "250") as emu:
        truth = await Truth.open(emu.truth_url)
        d = tmp_path / f"n{n}"
        d.mkdir()
        code, summary, err = await fly_subprocess(["--connect", emu.api_url, *args], d,
                                                  timeout=FLIGHT_WALL_TIMEOUT, stop=stop_after_the_figures(truth))
        truth.close()
    return n, kp, kr, (summary, err), code, truth



def estimate_error(summary: dict, t: np.ndarray, eul: np.ndarray) -> np.ndarray:
    """e = the app's attitude estimate − the truth [rad] (roll, pitch, unwrapped yaw) at the truth's times ``t``:
    the estimate from the flight's CSV (the attitude the law was given), interpolated."""
    log = np.genfromtxt(summary["csv"], delimiter=",", names=True, usecols=("t", "roll", "pitch", "yaw"))
    truth = np.column_stack([eul[:, 0], eul[:, 1], np.unwrap(eul[:, 2])])
    est = np.column_stack([np.interp(t, log["t"], log[k]) for k in ("roll", "pitch")]
                          + [np.interp(t, log["t"], np.unwrap(log["yaw"]))])
    e = est - truth
    e[:, 2] -= 2 * np.pi * np.round(np.median(e[:, 2]) / (2 * np.pi))  # the two unwraps may start a turn apart
    return e


def _rise_times(n, kp, kr, app, truth):
    """((roll, yaw) rise on the truth, (roll, yaw) rise of the desired-body model, the yaw's final error [rad]).

    The model starts from the truth's η and η̇ at each step (the claim: the vehicle moves as the desired body moves
    from where it is), with its potential acting on the attitude the law was given (the estimate, η + e): on a
    GPS-aided estimate e is a few mrad for seconds, which the law cannot see and which moved the N = 0.3 I rise,
    overdamped and slow into its 90 % level, by up to 9 % on the truth (docs/px4-zenoh.md)."""
    summary, _ = app
    t0 = next(t for t, phase in summary["phases"] if phase == "step")
    t = np.array([s.t for s in truth.samples])
    eul = np.array([truth.euler(s) for s in truth.samples])
    deta = euler_rates(eul, np.array([s.rates for s in truth.samples]))
    e = estimate_error(summary, t, eul)
    yaw = np.unwrap(eul[:, 2])
    (t_roll, d_roll), _, (t_yaw, d_yaw), _ = STEPS  # config/tasks/step.toml
    got = (measured_rise_time(t, eul[:, 0], t0 + t_roll, d_roll[0], target=d_roll[0]),  # η*_φ = 0 + the offset
           measured_rise_time(t, yaw, t0 + t_yaw, d_yaw[2]))
    want = (model_rise_time_from(t, eul[:, 0], deta[:, 0], t0 + t_roll, d_roll[0], n, kr[0], kp[0],
                                 target=d_roll[0], offset=e[:, 0]),
            model_rise_time_from(t, yaw, deta[:, 2], t0 + t_yaw, d_yaw[2], n, kr[2], kp[2], offset=e[:, 2]))
    late = (t > t0 + LAST_READ - 1.0) & (t < t0 + LAST_READ)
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
        print(f"N = {n}: roll rise {roll:.3f} s (model from the state at the step {roll_m:.3f}, from rest "
              f"{model_rise_time(n, kr[0], kp[0]):.3f}: {100 * (roll / roll_m - 1):+.1f} %), yaw rise {yaw:.3f} s "
              f"(model {yaw_m:.3f}, from rest {model_rise_time(n, kr[2], kp[2]):.3f}: "
              f"{100 * (yaw / yaw_m - 1):+.1f} %)")
        assert roll == pytest.approx(roll_m, rel=0.10), f"N = {n}: roll"
        assert yaw == pytest.approx(yaw_m, rel=0.10), f"N = {n}: yaw"
        assert yaw_err < 0.03  # settles on η* (no steady error from the rate-loop conversion)
