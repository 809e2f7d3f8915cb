"""``--output torque`` and ``--output motors``: the app flies the emulator's PX4 main over its Zenoh bridge (the app
the router, the emulated PX4's zenoh client connecting to it), MAVLink beside it for modes, arming and telemetry.

Realistic PX4-like world, lockstep: a hover on each path; the η* steps of config/tasks/step.toml for N = 0.3 / 1 /
3 I with the roll rise within 5 % of the desired-body model started from the state at the step, acting on the
attitude the law was given (no rate-loop model on this path); a stalled Zenoh flow and a vehicle without a Zenoh
session.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable

import pytest

from tests.e2e.harness import ZENOH_PX4, Truth, fly_subprocess, start_vehicle, zenoh_endpoint
from tests.e2e.test_steps import FLIGHT_WALL_TIMEOUT, _rise_times, stop_after_the_figures

pytestmark = pytest.mark.e2e

KP = (16.0, 16.0, 4.0)
KR = (8.0, 8.0, 4.0)  # 2 sqrt(K_P): critical for N = I


async def _fly(tmp_path, name: str, output: str, app_args: list[str], emu_args: tuple[str, ...] = (),
               stop: Callable[[Truth], Awaitable[None]] | None = None):
    """One flight on ``output`` against its own emulated PX4 main with a Zenoh side; (code, summary, stderr,
    truth). ``stop``: of the truth, when the app is to be stopped (:func:`fly_subprocess`)."""
    ep = zenoh_endpoint()
    async with start_vehicle(*ZENOH_PX4, "--zenoh", ep, "--truth-rate", "250", *emu_args) as emu:
        truth = await Truth.open(emu.truth_url)
        d = tmp_path / name
        d.mkdir()
        code, summary, err = await fly_subprocess(
            ["--connect", emu.api_url, "--arm", "--output", output, "--zenoh", ep, *app_args], d,
            timeout=FLIGHT_WALL_TIMEOUT, stop=None if stop is None else stop(truth))
        truth.close()
    return code, summary, err, truth


async def test_hover_on_the_torque_and_the_motor_path(tmp_path):
    """Both paths hold the hover within the bounds the rates path meets on this world (1.0 m of the estimate's
    hold point, docs/realworld-figures.md); PX4 shows its rate controller bypassed; every setpoint went over Zenoh."""
    flights = await asyncio.gather(*(
        _fly(tmp_path, out, out, ["--task", "hover", "--duration", "3"]) for out in ("torque", "motors")))
    for out, (code, summary, err, truth) in zip(("torque", "motors"), flights, strict=True):
        assert code == 0, f"{out}: {summary.get('exit_reason')} {err[-2000:]}"
        assert summary["position_error_max_m"] < 1.0, out
        z = summary["zenoh"]
        assert z["setpoints"] > 500 and z["refused"] == 0 and z["rate_samples"] > 500, (out, z)
        assert z["publishers"]["offboard_control_mode"]["errors"] == 0
        assert ("allocator on (vehicle_control_mode)" if out == "torque" else
                "allocator off: the motors take the app allocation") in err, out
        assert summary["missed_cycles"] == 0
        assert max(abs(s.position[2] - truth.samples[-1].position[2]) for s in truth.samples[-100:]) < 0.2


@pytest.mark.parametrize("n", [0.3, 1.0, 3.0])
async def test_steps_follow_the_desired_body_on_the_torque_path(tmp_path, n):
    """Roll rise within 5 % of the desired-body model N η̈ + K̄_R η̇ + K_P (η − η*) = 0, on the truth, with the
    motor-lag lead at 100 rad/s (the rotors' 20 ms lag alone made N = 3 I 4.7 % fast on the ideal world, 1.1 % with
    it), on the realistic PX4-like world. The step comes once the body rests on the hover attitude
    (config/tasks/step.toml [step_settle]) and the model is started from the truth's η, η̇ at the step, its
    potential on the attitude the law was given (tests/e2e/test_steps.py ``_rise_times``): before, the N = 3 I step
    met the hover's tilt still decaying (pre-step roll 0.018–0.031 rad, −6 … −16 % read against a model from rest),
    and the estimate's few-mrad attitude error moves the overdamped N = 0.3 I rise on the truth by up to 9 %.
    The flight stops once the figures are flown (test_steps ``stop_after_the_figures``)."""
    args = ["--task", "step", "--desired-inertia", f"{n},{n},{n}", "--stiffness", ",".join(map(str, KP)),
            "--damping-rot", ",".join(map(str, KR)), "--motor-lead", "100"]
    code, summary, err, truth = await _fly(tmp_path, f"n{n}", "torque", args, stop=stop_after_the_figures)
    assert code == 0, f"{summary.get('exit_reason')} {err[-2000:]}"
    (roll, yaw), (roll_m, yaw_m), _ = _rise_times(n, KP, KR, (summary, err), truth)
    print(f"N = {n}: roll rise {roll:.3f} s (model {roll_m:.3f}, {100 * (roll / roll_m - 1):+.1f} %), "
          f"yaw rise {yaw:.3f} s (model {yaw_m:.3f}, {100 * (yaw / yaw_m - 1):+.1f} %)")
    assert roll == pytest.approx(roll_m, rel=0.05)
    assert yaw == pytest.approx(yaw_m, rel=0.10)


async def test_a_vehicle_without_a_zenoh_session_is_refused_before_arming(tmp_path):
    """PX4 main without its zenoh module running: exit 2 naming the fix, nothing armed."""
    async with start_vehicle(*ZENOH_PX4) as emu:
        d = tmp_path / "none"
        d.mkdir()
        code, summary, err = await fly_subprocess(
            ["--connect", emu.api_url, "--arm", "--output", "torque", "--zenoh", zenoh_endpoint(),
             "--zenoh-timeout", "2", "--task", "hover", "--duration", "1"], d)
    assert code == 2, err[-2000:]
    assert "no PX4 zenoh session seen" in summary["exit_reason"] and "zenoh start" in summary["exit_reason"]
    assert "arming" not in err


async def test_ardupilot_refuses_the_torque_path(tmp_path):
    async with start_vehicle("--autopilot", "ardupilot") as emu:
        code, summary, err = await fly_subprocess(
            ["--connect", emu.api_url, "--arm", "--output", "torque", "--task", "hover", "--set-guid-options"],
            tmp_path)
    assert code == 2 and "ArduPilot has no thrust/torque or motor input" in summary["exit_reason"], err[-2000:]


async def test_a_stalled_router_link_fails_safe_within_the_staleness_limit(tmp_path):
    """From 12 s of vehicle time the emulated router stops forwarding to PX4 (the measured DROP trap): PX4's
    outputs still flow, but its echo of the app's torque setpoints stops, and the app fails safe within the limit
    (0.25 s of vehicle time), before PX4's own COM_OF_LOSS_T (1 s) would act.

    The stall comes in the steady hold, 4.75 s after the hover point (7.25 s of vehicle time in this world); at 25 s,
    as before, the flight hovered 13 s more before it, which nothing here reads."""
    stall = 12.0
    code, summary, err, truth = await _fly(
        tmp_path, "stall", "torque", ["--task", "hover", "--duration", "60"], ("--fault", f"zenoh:stall={stall}"))
    assert code == 3, f"{summary.get('exit_reason')} {err[-2000:]}"
    assert "PX4 has taken none of the app's torque setpoints" in summary["exit_reason"]
    with open(summary["csv"]) as fh:
        last_t = float(fh.readlines()[-1].split(",", 1)[0])
    assert stall < last_t <= stall + 0.25 + 0.02, last_t  # the last control step: the limit plus a sample or so
    assert summary["zenoh"]["echoed_setpoints"] > 1000  # 250 Hz from the take-off at 3 s: 2250 before the stall
    held = next(s for s in truth.samples if s.t >= stall - 1.0)  # in the hold, before the stall
    assert truth.samples[-1].custom_mode != held.custom_mode  # left OFFBOARD
