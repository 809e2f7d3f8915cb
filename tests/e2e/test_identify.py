"""Acceptance of ``offboard identify`` (issues #5 and #12) against the realistic emulator, both personalities.

* The identification flight (take off, steady hover on the GPS-like estimate, body-rate doublets per axis, back to
  hover between them) recovers the realistic world's end-to-end dead time and lag per axis
  (config/realworld/<autopilot>.toml: the SITL figures, docs/realworld.md) within 10 %, writes both into a copy of
  the vehicle file, and the η* step flight of ``test_steps`` flown with the PX4 file meets the 10 % rise-time
  bound of the desired body (N = I; ``STEP_INERTIAS``).
* Limits so tight that the first step trips them: the task aborts, the app leaves to the autopilot's hold and
  nothing is written.

Time: every flight here is in lockstep (tests/e2e/harness.py ``start_vehicle``): the emulator's simulated time
waits for the app's answer to each ATTITUDE, the latency model (link, rate loop, the app's compute time) is in
simulated time, and a flight repeats bit for bit whatever the machine's load. The figures are taken on the truth
link, which is TCP so that a descheduled test process loses no sample (``Truth.close`` checks the record is whole).
"""

from __future__ import annotations

import asyncio
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from offboard.config.airframe import load_airframe
from offboard.config.paths import config_dir
from sim.sensors import load_real_world
from tests.e2e.harness import PX4_HOLD, ROOT, Truth, fly_subprocess, lockstep_app_args, start_vehicle
from tests.e2e.test_steps import (
    FLIGHT_WALL_TIMEOUT,
    STEPS,
    measured_rise_time,
    model_rise_time,
    stop_after_the_figures,
)
from tests.prefork import spawn_module

pytestmark = pytest.mark.e2e
AXES = ("roll", "pitch", "yaw")
# N / I of the step flights. N = 1 only: test_e2e_steps flies 0.3, 1 and 3 with the shipped constants, which the
# identified ones are within 7 % of; each more costs ~15 s of a 2-core suite. (0.3, 1.0, 3.0) runs them all.
STEP_INERTIAS = (1.0,)


async def _identify(tmp_path: Path, autopilot: str, *extra: str):
    """``offboard identify --connect … --arm --vehicle COPY --write --json`` in its own process; (rc, doc, err, …)."""
    d = tmp_path / f"identify-{autopilot}"
    d.mkdir()
    vehicle = d / "vehicle.toml"
    shutil.copy(ROOT / "config/vehicles/quad_x.toml", vehicle)
    async with start_vehicle("--autopilot", autopilot, "--truth-rate", "100") as emu:
        truth = await Truth.open(emu.truth_url)
        cmd = ["identify", *lockstep_app_args(["--connect", emu.api_url]), "--arm", "--vehicle", str(vehicle),
               "--write", "--json", "--log-dir", str(d), "--no-status", *extra]
        if autopilot == "ardupilot":
            cmd.append("--set-guid-options")
        proc = await spawn_module("offboard.cli", cmd, cwd=ROOT)
        out, err = await asyncio.wait_for(proc.communicate(), 300.0)
        truth.close()
    doc = json.loads(out) if out.strip() else {}
    return proc.returncode, doc, err.decode(), vehicle, truth


async def _step_flight(tmp_path: Path, autopilot: str, vehicle: Path, n: float):
    """The η* step flight of test_e2e_steps (N = n I, K_P = diag(16, 16, 4), K̄_R = 2√K_P) with ``vehicle``, stopped
    as test_steps stops it once its figures are flown (the rises read here end before that)."""
    kp = (16.0, 16.0, 4.0)
    kr = tuple(2.0 * math.sqrt(k) for k in kp)
    args = ["--task", "step", "--arm", "--output", "rates", "--vehicle", str(vehicle), "--desired-inertia",
            f"{n},{n},{n}", "--stiffness", ",".join(map(str, kp)), "--damping-rot", ",".join(map(str, kr))]
    if autopilot == "ardupilot":
        args.append("--set-guid-options")
    d = tmp_path / f"steps-{autopilot}-{n}"
    d.mkdir()
    async with start_vehicle("--autopilot", autopilot, "--truth-rate", "250") as emu:
        truth = await Truth.open(emu.truth_url)
        code, summary, err = await fly_subprocess(["--connect", emu.api_url, *args], d,
                                                  timeout=FLIGHT_WALL_TIMEOUT, stop=stop_after_the_figures(truth))
        truth.close()
    return n, code, summary, err, truth, kp, kr


def _check_identification(autopilot: str, code: int, doc: dict, err: str, vehicle: Path, truth: Truth) -> None:
    assert code == 0, f"{autopilot}: exit {code}: {err[-2000:]}"
    assert doc["flight"]["exit_reason"] == "task identify: complete"
    assert doc["autopilot"] == autopilot and doc["method"] == "step windows"
    written = doc["written"]
    rw = load_real_world(config_dir() / "realworld" / f"{autopilot}.toml")  # the realistic world's own figures
    assert rw.lag is not None
    for i, axis in enumerate(AXES):
        f = doc["rate_loop"][axis]
        print(f"{autopilot} {axis}: dead time {f['delay_s']:.4f} s (world {rw.dead_time[i]:.3f}), lag "
              f"{f['time_constant_s']:.4f} s (world {rw.lag[i]:.3f}), R^2 {f['r_squared']:.3f}")
        assert f["delay_s"] == pytest.approx(rw.dead_time[i], rel=0.10), axis
        assert f["time_constant_s"] == pytest.approx(rw.lag[i], rel=0.10), axis
        assert f["r_squared"] > 0.9 and f["windows"] == 2
        assert written["values"][i] == pytest.approx(f["time_constant_s"], abs=1e-5)
        assert written["dead_times"][i] == pytest.approx(f["delay_s"], abs=1e-5)
    af = load_airframe(vehicle)  # still a valid vehicle file, the other autopilot's constants untouched
    shipped = load_airframe(ROOT / "config/vehicles/quad_x.toml")
    other = "ardupilot" if autopilot == "px4" else "px4"
    assert af.rate_time_constants(other) == shipped.rate_time_constants(other)
    assert af.rate_dead_times(other) == shipped.rate_dead_times(other)
    assert tuple(af.rate_time_constants(autopilot)) == pytest.approx(written["values"])
    assert tuple(af.rate_dead_times(autopilot)) == pytest.approx(written["dead_times"])
    text = vehicle.read_text()
    assert "# kg  (paper Sec. V: m = 1 kg)" in text and "# The autopilot's body-rate loop" in text  # comments kept
    hover, r2 = doc["hover_thrust"]["value"], doc["hover_thrust"]["r_squared"]
    print(f"{autopilot}: hover thrust {hover:.4f} (true 0.4905), R^2 {r2:.3f}")
    assert hover == pytest.approx(0.4905, rel=0.01)  # Mixer.hover_thrust of quad_x.toml
    # the PX4-like estimate's vertical velocity error (0.09 m/s, ~1 s correlated) dominates its differentiated
    # acceleration, so R² is meaningless there (the value still is within 1 %); ArduPilot's is clean enough
    assert r2 > 0.5 or autopilot == "px4"
    # the vehicle stayed inside the task's abort limits while it flew (truth, from the hover point on)
    flying = [s for s in truth.samples if s.position[2] < -1.9]
    assert flying
    p0 = flying[0].position
    # the task's 1 m excursion limit is on the estimate; the PX4-like one wanders up to ~1 m from the truth
    assert max(math.hypot(s.position[0] - p0[0], s.position[1] - p0[1]) for s in flying) < (2.0 if autopilot == "px4"
                                                                                            else 1.0)
    tilt = max(math.acos(min(1.0, math.cos(truth.euler(s)[0]) * math.cos(truth.euler(s)[1]))) for s in flying)
    assert tilt < 0.35


async def test_identify_both_personalities_then_fly_steps_with_the_written_file(tmp_path):
    c2, d2, e2, v2, t2 = await _identify(tmp_path, "ardupilot")
    _check_identification("ardupilot", c2, d2, e2, v2, t2)
    c1, d1, e1, v1, t1 = await _identify(tmp_path, "px4")
    _check_identification("px4", c1, d1, e1, v1, t1)
    # the desired body's step response, flown with the identified PX4 time constants
    flights = await asyncio.gather(*(_step_flight(tmp_path, "px4", v1, n) for n in STEP_INERTIAS))
    for n, code, summary, err, truth, kp, kr in flights:
        assert code == 0, f"N = {n}: {summary.get('exit_reason')} {err[-2000:]}"
        t0 = next(t for t, phase in summary["phases"] if phase == "step")
        t = np.array([s.t for s in truth.samples])
        eul = np.array([truth.euler(s) for s in truth.samples])
        yaw = np.unwrap(eul[:, 2])
        (t_roll, d_roll), _, (t_yaw, d_yaw), _ = STEPS
        roll_rise = measured_rise_time(t, eul[:, 0], t0 + t_roll, d_roll[0], target=d_roll[0])
        yaw_rise = measured_rise_time(t, yaw, t0 + t_yaw, d_yaw[2])
        roll_m, yaw_m = model_rise_time(n, kr[0], kp[0]), model_rise_time(n, kr[2], kp[2])
        print(f"px4 with identified T_r, N = {n}: roll rise {roll_rise:.3f} s (model {roll_m:.3f}, "
              f"{100 * (roll_rise / roll_m - 1):+.1f} %), yaw rise {yaw_rise:.3f} s (model {yaw_m:.3f}, "
              f"{100 * (yaw_rise / yaw_m - 1):+.1f} %)")
        assert roll_rise == pytest.approx(roll_m, rel=0.10), f"N = {n}: roll"
        assert yaw_rise == pytest.approx(yaw_m, rel=0.10), f"N = {n}: yaw"


async def test_limits_tripped_by_the_first_step_abort_to_hold_and_write_nothing(tmp_path):
    task = tmp_path / "tight.toml"
    text = (ROOT / "config/tasks/identify.toml").read_text().replace("max_rate = 2.0 ", "max_rate = 0.3 ")
    assert "max_rate = 0.3 " in text
    task.write_text(text)
    code, doc, err, vehicle, truth = await _identify(tmp_path, "px4", "--task-file", str(task))
    assert code == 3, err[-2000:]
    reason = doc["flight"]["exit_reason"]
    assert reason.startswith("task identify: abort: roll rate") and "beyond the limit 0.3 rad/s" in reason
    assert "during step_roll_1" in reason
    assert doc["written"] is None
    assert vehicle.read_text() == (ROOT / "config/vehicles/quad_x.toml").read_text()
    assert "the flight did not complete" in err
    # handed back to PX4 Hold, still in the air
    after = [s for s in truth.samples if s.custom_mode == PX4_HOLD and s.armed]
    assert after and after[-1].position[2] < -1.0
